//! Pinhole camera with OpenCV's radial-tangential ("plumb bob" / rational) distortion.
//!
//! Frames: the camera's optical frame (x right, y down, z forward). Pixels: (u, v), centre of
//! the top-left pixel at (0, 0).

use crate::geom::{Point2, Point3, Vector2};
use serde::{Deserialize, Serialize};

/// Lens distortion models (OpenCV's coefficient order).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum DistortionModel {
    /// No distortion; `coeffs` must be empty or all zero.
    #[default]
    None,
    /// OpenCV radial-tangential: k1, k2, p1, p2[, k3[, k4, k5, k6]] (4, 5 or 8 coefficients).
    PlumbBob,
}

/// Why a projection gave no pixel: an outcome, not an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProjectionReject {
    /// The point is at or behind the image plane (z <= 0).
    BehindCamera,
    /// The pixel falls outside the image.
    OutsideImage,
}

/// Intrinsics of one camera (colour or depth) as validated from a rig file.
#[derive(Clone, Debug, PartialEq)]
pub struct PinholeCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Always 8 entries: k1, k2, p1, p2, k3, k4, k5, k6 (zeros when absent).
    pub dist: [f64; 8],
}

impl PinholeCamera {
    pub fn new(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            dist: [0.0; 8],
        }
    }

    pub fn with_distortion(mut self, coeffs: &[f64]) -> Self {
        self.dist = [0.0; 8];
        for (d, c) in self.dist.iter_mut().zip(coeffs) {
            *d = *c;
        }
        self
    }

    pub fn has_distortion(&self) -> bool {
        self.dist.iter().any(|d| *d != 0.0)
    }

    /// Applies the distortion to normalised coordinates (x/z, y/z).
    pub fn distort(&self, xn: Vector2) -> Vector2 {
        if !self.has_distortion() {
            return xn;
        }
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        Vector2::new(xd, yd)
    }

    /// Inverts [`Self::distort`] by fixed-point iteration (as OpenCV's `undistortPoints`),
    /// refined with a few Gauss-Newton steps so that the round trip is exact to ~1e-12.
    pub fn undistort(&self, xd: Vector2) -> Vector2 {
        if !self.has_distortion() {
            return xd;
        }
        let mut x = xd;
        for _ in 0..20 {
            let d = self.distort(x);
            x += xd - d;
        }
        // Gauss-Newton polish with a numeric Jacobian.
        for _ in 0..3 {
            let r = self.distort(x) - xd;
            if r.norm() < 1e-15 {
                break;
            }
            let h = 1e-7;
            let jx = (self.distort(x + Vector2::new(h, 0.0)) - self.distort(x - Vector2::new(h, 0.0))) / (2.0 * h);
            let jy = (self.distort(x + Vector2::new(0.0, h)) - self.distort(x - Vector2::new(0.0, h))) / (2.0 * h);
            let j = nalgebra::Matrix2::from_columns(&[jx, jy]);
            if let Some(inv) = j.try_inverse() {
                x -= inv * r;
            }
        }
        x
    }

    /// Projects a point in this camera's optical frame to a pixel (no bounds check beyond z > 0).
    pub fn project_unchecked(&self, p_cam: &Point3) -> Result<Point2, ProjectionReject> {
        if p_cam.z <= 1e-9 {
            return Err(ProjectionReject::BehindCamera);
        }
        let xd = self.distort(Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
        Ok(Point2::new(self.fx * xd.x + self.cx, self.fy * xd.y + self.cy))
    }

    /// Projects a point in this camera's optical frame to a pixel inside the image.
    pub fn project(&self, p_cam: &Point3) -> Result<Point2, ProjectionReject> {
        let uv = self.project_unchecked(p_cam)?;
        if self.contains(&uv) {
            Ok(uv)
        } else {
            Err(ProjectionReject::OutsideImage)
        }
    }

    /// True when the pixel (rounded to the nearest pixel centre) lies in the image.
    pub fn contains(&self, uv: &Point2) -> bool {
        uv.x > -0.5 && uv.y > -0.5 && uv.x < self.width as f64 - 0.5 && uv.y < self.height as f64 - 0.5
    }

    /// Normalised, undistorted ray (x/z, y/z, 1) through pixel (u, v).
    pub fn ray(&self, uv: &Point2) -> nalgebra::Vector3<f64> {
        let xd = Vector2::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy);
        let xn = self.undistort(xd);
        nalgebra::Vector3::new(xn.x, xn.y, 1.0)
    }

    /// Back-projects pixel (u, v) at depth `z_m` (along the optical axis) into the camera frame.
    pub fn unproject(&self, uv: &Point2, z_m: f64) -> Point3 {
        Point3::from(self.ray(uv) * z_m)
    }

    /// Per-pixel undistorted rays (x/z, y/z) for every pixel, row-major: a lookup table that
    /// makes back-projection of a whole depth image one multiply per pixel.
    pub fn ray_table(&self) -> Vec<[f32; 2]> {
        let mut table = Vec::with_capacity((self.width * self.height) as usize);
        for v in 0..self.height {
            for u in 0..self.width {
                let r = self.ray(&Point2::new(u as f64, v as f64));
                table.push([r.x as f32, r.y as f32]);
            }
        }
        table
    }

    /// The same camera for an image resized by `(sx, sy)` (e.g. a downsampled mask).
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        let mut c = self.clone();
        c.width = (self.width as f64 * sx).round() as u32;
        c.height = (self.height as f64 * sy).round() as u32;
        c.fx *= sx;
        c.fy *= sy;
        c.cx = (self.cx + 0.5) * sx - 0.5;
        c.cy = (self.cy + 0.5) * sy - 0.5;
        c
    }
}
