//! One vocabulary of geometric types for the whole crate.
//!
//! Conventions (stated once, used everywhere):
//! - Units: metres and radians. Depth images store integer units (`depth_units_per_m`).
//! - Camera frames are OpenCV optical frames: x right, y down, z forward (out of the lens).
//! - A transform named `a_from_b` maps coordinates in frame `b` to frame `a`, so
//!   `p_world = world_from_cam * p_cam` reads right to left.
//! - Pixel coordinates: (u, v) with u to the right and v down; the centre of the top-left
//!   pixel is (0, 0) (OpenCV's convention).
//! - Left/right of a body part is the person's own left/right.

pub type Real = f64;
pub type Point3 = nalgebra::Point3<f64>;
pub type Vector3 = nalgebra::Vector3<f64>;
pub type Point2 = nalgebra::Point2<f64>;
pub type Vector2 = nalgebra::Vector2<f64>;
pub type Matrix3 = nalgebra::Matrix3<f64>;
pub type Matrix4 = nalgebra::Matrix4<f64>;
pub type Rotation3 = nalgebra::Rotation3<f64>;
pub type UnitQuaternion = nalgebra::UnitQuaternion<f64>;
/// A rigid transform. Name values `a_from_b`.
pub type Isometry3 = nalgebra::Isometry3<f64>;

/// Rodrigues / axis-angle vector (radians) to rotation matrix.
pub fn rotation_from_axis_angle(r: &Vector3) -> Matrix3 {
    Rotation3::new(*r).into_inner()
}

/// Builds an isometry from a rotation matrix that the caller has already validated.
pub fn isometry_from_rt(rotation: &Matrix3, translation: &Vector3) -> Isometry3 {
    let rot = Rotation3::from_matrix_unchecked(*rotation);
    Isometry3::from_parts(
        nalgebra::Translation3::from(*translation),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Largest absolute entry of `R^T R - I`, and the determinant: a rotation has ~0 and +1.
pub fn rotation_defect(r: &Matrix3) -> (f64, f64) {
    let e = r.transpose() * r - Matrix3::identity();
    (e.abs().max(), r.determinant())
}

/// Tolerance used when validating rotation matrices read from user files.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// True when `r` is a proper rotation within [`ROTATION_TOLERANCE`].
pub fn is_rotation(r: &Matrix3) -> bool {
    let (orth, det) = rotation_defect(r);
    r.iter().all(|x| x.is_finite()) && orth < ROTATION_TOLERANCE && (det - 1.0).abs() < ROTATION_TOLERANCE
}

/// Converts a validated 4x4 homogeneous matrix into an isometry (None when it is not rigid).
pub fn isometry_from_matrix4(m: &Matrix4) -> Option<Isometry3> {
    let r: Matrix3 = m.fixed_view::<3, 3>(0, 0).into_owned();
    let t: Vector3 = m.fixed_view::<3, 1>(0, 3).into_owned();
    let bottom_ok = (m[(3, 0)].abs() + m[(3, 1)].abs() + m[(3, 2)].abs() + (m[(3, 3)] - 1.0).abs()) < 1e-6;
    if !bottom_ok || !is_rotation(&r) || !t.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(isometry_from_rt(&r, &t))
}
