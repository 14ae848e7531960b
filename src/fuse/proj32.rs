//! Single-precision world → pixel projection for the per-point loops of fusion (Algorithm 1's
//! colour-camera samples, the cross-view tests): the same model as
//! [`crate::calib::PinholeCamera::project_unchecked`] (OpenCV plumb-bob distortion, rational
//! terms included) in `f32` with the pose folded into one 3×4 matrix.

use crate::calib::PinholeCamera;
use crate::geom::Isometry3;

/// A camera's `cam_from_world` pose and intrinsics in `f32`.
#[derive(Clone, Copy, Debug)]
pub struct Projector32 {
    r: [[f32; 3]; 3],
    t: [f32; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    dist: [f32; 8],
    distorted: bool,
    rational: bool,
    pub width: u32,
    pub height: u32,
}

impl Projector32 {
    /// `cam_from_world`: the camera's pose inverse (world → this camera's optical frame).
    pub fn new(cam: &PinholeCamera, cam_from_world: &Isometry3) -> Projector32 {
        let m = cam_from_world.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = cam_from_world.translation.vector;
        let mut r = [[0.0f32; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)] as f32;
            }
        }
        let dist = cam.dist.map(|d| d as f32);
        Projector32 {
            r,
            t: [t.x as f32, t.y as f32, t.z as f32],
            fx: cam.fx as f32,
            fy: cam.fy as f32,
            cx: cam.cx as f32,
            cy: cam.cy as f32,
            dist,
            distorted: dist.iter().any(|&d| d != 0.0),
            rational: dist[5..].iter().any(|&d| d != 0.0),
            width: cam.width,
            height: cam.height,
        }
    }

    /// The point in the camera frame.
    #[inline(always)]
    pub fn to_cam(&self, p: &[f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    /// Depth (camera-frame z) of a world point.
    #[inline(always)]
    pub fn depth(&self, p: &[f32; 3]) -> f32 {
        let r = &self.r[2];
        r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + self.t[2]
    }

    /// Pixel (u, v) and depth z of a world point; `None` behind (or at) the camera. The pixel may
    /// lie outside the image.
    #[inline(always)]
    pub fn project(&self, p: &[f32; 3]) -> Option<(f32, f32, f32)> {
        let q = self.to_cam(p);
        if q[2] <= 1e-6 {
            return None;
        }
        let (x, y) = (q[0] / q[2], q[1] / q[2]);
        let (xd, yd) = if self.distorted {
            let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
            let r2 = x * x + y * y;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let mut radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
            if self.rational {
                radial /= 1.0 + k4 * r2 + k5 * r4 + k6 * r6;
            }
            (
                x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
            )
        } else {
            (x, y)
        };
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy, q[2]))
    }
}
