//! Axis-angle (Rodrigues) vector → rotation matrix, with its exact derivative.
//!
//! `R(r) = I + a(φ) K + b(φ) K²` with `K = [r]×`, `φ = |r|`, `a = sin φ / φ`,
//! `b = (1 − cos φ) / φ²`. Below [`SMALL_ANGLE`] the coefficients and their derivatives use
//! Taylor series, so both the rotation and its derivative are exact (to rounding) at and near 0.

use crate::geom::{Matrix3, Vector3};

/// Angle (radians) below which the series expansions are used.
const SMALL_ANGLE: f64 = 1e-2;

/// `[v]×`, the cross-product matrix (`[v]× w = v × w`).
#[inline]
pub fn skew(v: &Vector3) -> Matrix3 {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The vector of a skew-symmetric matrix (`vee(skew(v)) = v`); the symmetric part is dropped.
#[inline]
pub fn vee(m: &Matrix3) -> Vector3 {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// `(a, b, a'/φ, b'/φ)` for `φ² = theta2`.
#[inline]
fn coefficients(theta2: f64) -> (f64, f64, f64, f64) {
    let phi = theta2.sqrt();
    if phi < SMALL_ANGLE {
        let t2 = theta2;
        let t4 = t2 * t2;
        (
            1.0 - t2 / 6.0 + t4 / 120.0,
            0.5 - t2 / 24.0 + t4 / 720.0,
            -1.0 / 3.0 + t2 / 30.0 - t4 / 840.0,
            -1.0 / 12.0 + t2 / 180.0 - t4 / 6720.0,
        )
    } else {
        let (s, c) = phi.sin_cos();
        // 1 − cos φ without cancellation.
        let half_sin = (0.5 * phi).sin();
        let one_minus_cos = 2.0 * half_sin * half_sin;
        let a = s / phi;
        let b = one_minus_cos / theta2;
        let da = (phi * c - s) / (theta2 * phi);
        let db = (phi * s - 2.0 * one_minus_cos) / (theta2 * theta2);
        (a, b, da, db)
    }
}

/// Rotation matrix of an axis-angle vector.
#[inline]
pub fn rotation(r: &Vector3) -> Matrix3 {
    let (a, b, _, _) = coefficients(r.norm_squared());
    let k = skew(r);
    Matrix3::identity() + k * a + k * k * b
}

/// Rotation matrix and its three partial derivatives `∂R/∂r_a` (a = x, y, z).
#[inline]
pub fn rotation_and_derivatives(r: &Vector3) -> (Matrix3, [Matrix3; 3]) {
    let (a, b, da, db) = coefficients(r.norm_squared());
    let k = skew(r);
    let k2 = k * k;
    let rot = Matrix3::identity() + k * a + k2 * b;
    let mut d = [Matrix3::zeros(); 3];
    for (axis, out) in d.iter_mut().enumerate() {
        let dk = skew(&Vector3::ith(axis, 1.0));
        // d(φ)/dr_a = r_a / φ, so d(a)/dr_a = (a'/φ) r_a.
        *out = k * (da * r[axis]) + dk * a + k2 * (db * r[axis]) + (dk * k + k * dk) * b;
    }
    (rot, d)
}
