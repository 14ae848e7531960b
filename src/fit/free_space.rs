//! Free space the depth cameras saw: evidence against a fitted body that the cloud alone does
//! not give.
//!
//! A cloud says where surfaces are; it says nothing against a limb placed where there is none.
//! A depth camera does: a fitted vertex that projects to a pixel whose measured depth lies
//! beyond the vertex by more than `tolerance_m` is in space that camera saw through. A limb
//! that stray labels pulled onto a neighbour, the floor or thin air has many such vertices; a
//! limb hidden behind another person or itself has none (its pixels measure the occluder,
//! nearer than the vertex). The limb and side tests of the fitter (see
//! [`super::ResearchConfig::limb_test`]) add this count to their score.

use crate::calib::camera::PinholeCamera;
use crate::geom::{Isometry3, Point3};

/// One depth camera's measured depth.
#[derive(Clone, Debug)]
pub struct DepthView {
    /// The depth camera's intrinsics (the pixel grid of `z_m`).
    pub camera: PinholeCamera,
    pub depth_from_world: Isometry3,
    /// Measured depth along the optical axis per pixel (row-major, m); 0 = no measurement.
    pub z_m: Vec<f32>,
}

impl DepthView {
    /// A view's depth map from its back-projected points: `p_world[i]` came from depth pixel
    /// `pixels[i]` (v · width + u). Pixels without a point have no measurement.
    pub fn from_points(
        camera: PinholeCamera,
        depth_from_world: Isometry3,
        p_world: impl Iterator<Item = Point3>,
        pixels: &[u32],
    ) -> DepthView {
        let mut z_m = vec![0.0f32; camera.width as usize * camera.height as usize];
        for (p, &px) in p_world.zip(pixels) {
            if let Some(z) = z_m.get_mut(px as usize) {
                *z = (depth_from_world * p).z as f32;
            }
        }
        DepthView {
            camera,
            depth_from_world,
            z_m,
        }
    }

    /// Whether this camera saw through `p_world`: the measured depth at its pixel lies more
    /// than `tolerance_m` beyond it.
    fn sees_through(&self, p_world: &Point3, tolerance_m: f64) -> bool {
        let p = self.depth_from_world * p_world;
        let Ok(uv) = self.camera.project(&p) else {
            return false;
        };
        let (u, v) = (uv.x.round() as usize, uv.y.round() as usize);
        match self.z_m.get(v * self.camera.width as usize + u) {
            Some(&z) if z > 0.0 => z as f64 > p.z + tolerance_m,
            _ => false,
        }
    }
}

/// The frame set's depth views.
#[derive(Clone, Debug)]
pub struct FreeSpace {
    pub views: Vec<DepthView>,
    /// Measured depth must lie this far beyond a vertex (m) for the camera to have seen
    /// through it (depth noise, clothing and the silhouette's mixed pixels stay below it).
    pub tolerance_m: f64,
}

impl FreeSpace {
    /// The fraction of `vertices[i]` for `i` in `subset` that some camera saw through.
    pub fn seen_through_fraction(&self, vertices: &[Point3], subset: &[usize]) -> f64 {
        let hit = subset
            .iter()
            .filter_map(|&i| vertices.get(i))
            .filter(|v| self.views.iter().any(|view| view.sees_through(v, self.tolerance_m)))
            .count();
        hit as f64 / subset.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera at the origin looking down +z at a wall 3 m away.
    fn wall() -> FreeSpace {
        let camera = PinholeCamera::new(64, 48, 50.0, 50.0, 31.5, 23.5);
        let z_m = vec![3.0f32; 64 * 48];
        FreeSpace {
            views: vec![DepthView {
                camera,
                depth_from_world: Isometry3::identity(),
                z_m,
            }],
            tolerance_m: 0.1,
        }
    }

    #[test]
    fn a_vertex_in_front_of_the_wall_is_seen_through_and_one_behind_it_is_hidden() {
        let fs = wall();
        let v = vec![Point3::new(0.0, 0.0, 2.0), Point3::new(0.1, 0.0, 3.5), Point3::new(0.0, 0.0, 2.95)];
        assert_eq!(fs.seen_through_fraction(&v, &[0]), 1.0);
        assert_eq!(fs.seen_through_fraction(&v, &[1]), 0.0);
        // Within the tolerance of the measured surface: on it, not in front of it.
        assert_eq!(fs.seen_through_fraction(&v, &[2]), 0.0);
        assert!((fs.seen_through_fraction(&v, &[0, 1, 2]) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn pixels_without_depth_and_points_outside_the_image_say_nothing() {
        let mut fs = wall();
        fs.views[0].z_m.iter_mut().for_each(|z| *z = 0.0);
        let v = vec![Point3::new(0.0, 0.0, 2.0), Point3::new(50.0, 0.0, 2.0), Point3::new(0.0, 0.0, -1.0)];
        assert_eq!(fs.seen_through_fraction(&v, &[0, 1, 2]), 0.0);
    }

    #[test]
    fn a_depth_map_from_points_holds_their_depth_at_their_pixels() {
        let camera = PinholeCamera::new(4, 3, 2.0, 2.0, 1.5, 1.0);
        let world_from_depth = Isometry3::translation(0.0, 0.0, -1.0);
        let pts = [Point3::new(0.0, 0.0, 1.0), Point3::new(0.5, 0.0, 2.0)];
        let view = DepthView::from_points(camera, world_from_depth.inverse(), pts.iter().copied(), &[5, 7]);
        assert_eq!(view.z_m[5], 2.0);
        assert_eq!(view.z_m[7], 3.0);
        assert_eq!(view.z_m.iter().filter(|z| **z > 0.0).count(), 2);
    }
}
