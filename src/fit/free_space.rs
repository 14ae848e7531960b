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
    fn sees_through(&self, p_world: &Point3, tolerance_m: f64, margin_px: i64) -> bool {
        let p = self.depth_from_world * p_world;
        let Ok(uv) = self.camera.project(&p) else {
            return false;
        };
        let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
        self.free_around(u, v, p.z + tolerance_m, margin_px)
    }

    /// Whether every pixel within `margin_px` of (u, v) measured depth beyond `z_m`: a vertex
    /// at a silhouette, whose pixel may miss the body by a pixel, is not seen through.
    fn free_around(&self, u: i64, v: i64, z_m: f64, margin_px: i64) -> bool {
        (-margin_px..=margin_px).all(|dv| (-margin_px..=margin_px).all(|du| self.free_at(u + du, v + dv, z_m)))
    }

    /// Whether pixel (u, v) measured depth beyond `z_m` (no measurement, or outside: no).
    fn free_at(&self, u: i64, v: i64, z_m: f64) -> bool {
        let (w, h) = (self.camera.width as i64, self.camera.height as i64);
        if u < 0 || v < 0 || u >= w || v >= h {
            return false;
        }
        let z = self.z_m[(v * w + u) as usize];
        z > 0.0 && z as f64 > z_m
    }

    /// Where `p_world` would leave the space this camera saw through: at the same depth,
    /// behind the nearest pixel within `radius_px` (Chebyshev rings, nearest first in image
    /// distance) that did not measure depth beyond it. None when the camera did not see through
    /// the point, or no such pixel is that near.
    fn exit(&self, p_world: &Point3, tolerance_m: f64, margin_px: i64, radius_px: i64) -> Option<Point3> {
        let p = self.depth_from_world * p_world;
        let uv = self.camera.project(&p).ok()?;
        let (u0, v0) = (uv.x.round() as i64, uv.y.round() as i64);
        let z = p.z + tolerance_m;
        if !self.free_around(u0, v0, z, margin_px) {
            return None;
        }
        for r in 1..=radius_px {
            let mut best: Option<(i64, i64, i64)> = None;
            for dv in -r..=r {
                for du in -r..=r {
                    if du.abs().max(dv.abs()) != r || self.free_at(u0 + du, v0 + dv, z) {
                        continue;
                    }
                    let (u, v) = (u0 + du, v0 + dv);
                    if u < 0 || v < 0 || u >= self.camera.width as i64 || v >= self.camera.height as i64 {
                        continue;
                    }
                    let d2 = du * du + dv * dv;
                    if best.is_none_or(|b| d2 < b.2) {
                        best = Some((u, v, d2));
                    }
                }
            }
            if let Some((u, v, _)) = best {
                let q_depth = self.camera.unproject(&crate::geom::Point2::new(u as f64, v as f64), p.z);
                return Some(self.depth_from_world.inverse() * q_depth);
            }
        }
        None
    }
}

/// The frame set's depth views.
#[derive(Clone, Debug)]
pub struct FreeSpace {
    pub views: Vec<DepthView>,
    /// Measured depth must lie this far beyond a vertex (m) for the camera to have seen
    /// through it (depth noise, clothing and the silhouette's mixed pixels stay below it).
    pub tolerance_m: f64,
    /// The fit's free-space term ([`FreeSpace::exits`]) pulls a vertex only where every pixel
    /// within this many of its own (depth pixels) saw through it: a vertex at a silhouette,
    /// whose pixel may miss the body by a pixel, is not pulled.
    pub margin_px: u32,
}

impl FreeSpace {
    /// The fraction of `vertices[i]` for `i` in `subset` that some camera saw through.
    pub fn seen_through_fraction(&self, vertices: &[Point3], subset: &[usize]) -> f64 {
        let hit = subset
            .iter()
            .filter_map(|&i| vertices.get(i))
            .filter(|v| self.views.iter().any(|view| view.sees_through(v, self.tolerance_m, 0)))
            .count();
        hit as f64 / subset.len().max(1) as f64
    }

    /// Per camera that saw through `p_world`: the nearest point at the same depth behind a
    /// pixel within `radius_px` that did not (see the free-space term of the fit,
    /// [`super::ResearchConfig::free_space_fit_weight`]).
    pub fn exits(&self, p_world: &Point3, radius_px: i64) -> Vec<Point3> {
        self.views
            .iter()
            .filter_map(|v| v.exit(p_world, self.tolerance_m, self.margin_px as i64, radius_px))
            .collect()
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
            margin_px: 0,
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
    fn a_vertex_in_free_space_exits_beside_the_nearest_occupied_pixel_at_its_depth() {
        // The wall at 3 m, and a post in front of it (1.5 m) from column 40 on.
        let mut fs = wall();
        for v in 0..48 {
            for u in 40..64 {
                fs.views[0].z_m[v * 64 + u] = 1.5;
            }
        }
        // Column 36 (u = 50 x / z + 31.5), 2 m away: 4 px from the post.
        let x = Point3::new(4.5 * 2.0 / 50.0, 0.0, 2.0);
        let exits = fs.exits(&x, 10);
        assert_eq!(exits.len(), 1);
        let e = exits[0];
        assert!((e.z - 2.0).abs() < 1e-9, "{e:?}");
        let u = 50.0 * e.x / e.z + 31.5;
        assert!((u - 40.0).abs() < 1e-9, "exit column {u}");
        // Too far from the post for the radius: no exit; behind the post: not in free space.
        assert!(fs.exits(&x, 3).is_empty());
        assert!(fs.exits(&Point3::new(0.5, 0.0, 2.0), 10).is_empty());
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
