//! The rig file (`rig.yaml`): every camera's intrinsics and pose in one world frame.
//!
//! File format (see README.md "Rig format"): a YAML mapping
//! ```yaml
//! world_frame: "floor, z up"        # free text, optional
//! cameras:
//!   - id: cam0
//!     color:                          # colour camera intrinsics (pixels)
//!       width: 640
//!       height: 480
//!       fx: 525.0
//!       fy: 525.0
//!       cx: 319.5
//!       cy: 239.5
//!       distortion: { model: plumb_bob, coeffs: [k1, k2, p1, p2, k3] }   # optional
//!     depth:                          # optional: a separate depth camera (Kinect v2 / Azure)
//!       intrinsics: { width: 512, height: 424, fx: .., fy: .., cx: .., cy: .. }
//!       color_from_depth: { rotation: [[1,0,0],[0,1,0],[0,0,1]], translation: [0.052, 0, 0] }
//!     depth_units_per_m: 1000.0       # uint16 depth value per metre (1000 = millimetres)
//!     world_from_camera:              # pose of the COLOUR camera's optical frame in the world
//!       rotation: [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]   # row-major
//!       translation: [x, y, z]        # metres
//! ```
//! Without `depth`, the depth image is registered to the colour camera (same intrinsics/pose).

use super::camera::{DistortionModel, PinholeCamera};
use crate::geom::{is_rotation, isometry_from_rt, rotation_defect, Isometry3, Matrix3, Vector3};
use crate::limits::{plain_name_problem, Limits};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors of reading and validating rigs. Each names the file, camera and field.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a valid rig file: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: camera '{camera}': field '{field}': {message}")]
    Invalid {
        path: PathBuf,
        camera: String,
        field: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
}

/// A rotation + translation as written in YAML files (row-major 3x3 rotation, metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

impl PoseSpec {
    pub fn from_isometry(iso: &Isometry3) -> Self {
        let r = iso.rotation.to_rotation_matrix().into_inner();
        let t = iso.translation.vector;
        PoseSpec {
            rotation: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
            ],
            translation: [t.x, t.y, t.z],
        }
    }
    pub fn rotation_matrix(&self) -> Matrix3 {
        let r = &self.rotation;
        Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
    }
    pub fn identity() -> Self {
        PoseSpec {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.0; 3],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DistortionSpec {
    pub model: DistortionModel,
    #[serde(default)]
    pub coeffs: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<DistortionSpec>,
}

impl IntrinsicsSpec {
    pub fn from_camera(c: &PinholeCamera) -> Self {
        let distortion = if c.has_distortion() {
            let n = if c.dist[5..].iter().any(|d| *d != 0.0) { 8 } else { 5 };
            Some(DistortionSpec {
                model: DistortionModel::PlumbBob,
                coeffs: c.dist[..n].to_vec(),
            })
        } else {
            None
        };
        IntrinsicsSpec {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthSpec {
    pub intrinsics: IntrinsicsSpec,
    pub color_from_depth: PoseSpec,
}

fn default_depth_units() -> f64 {
    1000.0
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub id: String,
    pub color: IntrinsicsSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthSpec>,
    #[serde(default = "default_depth_units")]
    pub depth_units_per_m: f64,
    pub world_from_camera: PoseSpec,
}

/// The YAML document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RigSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_frame: Option<String>,
    /// The world's up direction (a vector in world coordinates, e.g. `[0, 0, 1]` for a z-up
    /// floor frame, `[0, -1, 0]` for CMU Panoptic's y-down world); absent = z up. The viewer
    /// shows the scene upright by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_up: Option<[f64; 3]>,
    pub cameras: Vec<CameraSpec>,
}

/// One validated RGB-D camera.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdCamera {
    pub id: String,
    pub color: PinholeCamera,
    pub depth: PinholeCamera,
    /// Maps depth-camera coordinates to colour-camera coordinates (identity when registered).
    pub color_from_depth: Isometry3,
    /// Pose of the colour camera in the world.
    pub world_from_color: Isometry3,
    /// uint16 depth value per metre.
    pub depth_units_per_m: f64,
    /// True when depth and colour are the same camera (registered depth).
    pub registered: bool,
}

impl RgbdCamera {
    pub fn world_from_depth(&self) -> Isometry3 {
        self.world_from_color * self.color_from_depth
    }
    pub fn color_from_world(&self) -> Isometry3 {
        self.world_from_color.inverse()
    }
    /// Camera centre of the colour camera in the world.
    pub fn color_centre_world(&self) -> crate::geom::Point3 {
        crate::geom::Point3::from(self.world_from_color.translation.vector)
    }
    /// Back to a spec (for writing).
    pub fn to_spec(&self) -> CameraSpec {
        CameraSpec {
            id: self.id.clone(),
            color: IntrinsicsSpec::from_camera(&self.color),
            depth: if self.registered {
                None
            } else {
                Some(DepthSpec {
                    intrinsics: IntrinsicsSpec::from_camera(&self.depth),
                    color_from_depth: PoseSpec::from_isometry(&self.color_from_depth),
                })
            },
            depth_units_per_m: self.depth_units_per_m,
            world_from_camera: PoseSpec::from_isometry(&self.world_from_color),
        }
    }
}

/// A validated rig: the type the core uses.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    pub world_frame: Option<String>,
    /// The world's up direction, unit length (default z up).
    pub world_up: [f64; 3],
    pub cameras: Vec<RgbdCamera>,
}

impl Rig {
    pub fn camera(&self, id: &str) -> Option<&RgbdCamera> {
        self.cameras.iter().find(|c| c.id == id)
    }

    /// Reads and validates a rig YAML file.
    pub fn load(path: &Path) -> Result<Rig, CalibError> {
        Self::load_with(path, &Limits::default())
    }

    /// [`Rig::load`] under explicit limits.
    pub fn load_with(path: &Path, limits: &Limits) -> Result<Rig, CalibError> {
        let text = crate::limits::read_text_capped(path, limits.max_text_file_bytes).map_err(|source| CalibError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_yaml_str_with(&text, path, limits)
    }

    /// Parses and validates rig YAML; `path` is used in error messages only.
    pub fn from_yaml_str(text: &str, path: &Path) -> Result<Rig, CalibError> {
        Self::from_yaml_str_with(text, path, &Limits::default())
    }

    /// [`Rig::from_yaml_str`] under explicit limits: the nesting depth is checked before the YAML
    /// parser runs, sizes and values after.
    pub fn from_yaml_str_with(text: &str, path: &Path, limits: &Limits) -> Result<Rig, CalibError> {
        crate::limits::check_yaml_depth(text, limits.max_yaml_depth).map_err(|message| CalibError::Parse {
            path: path.to_owned(),
            message,
        })?;
        let spec: RigSpec = serde_norway::from_str(text).map_err(|e| CalibError::Parse {
            path: path.to_owned(),
            message: name_camera_in_message(text, e.to_string()),
        })?;
        spec.validate_with(path, limits)
    }

    pub fn to_spec(&self) -> RigSpec {
        RigSpec {
            world_frame: self.world_frame.clone(),
            world_up: (self.world_up != [0.0, 0.0, 1.0]).then_some(self.world_up),
            cameras: self.cameras.iter().map(|c| c.to_spec()).collect(),
        }
    }

    pub fn to_yaml(&self) -> String {
        // Serialising plain structs of numbers and strings cannot fail.
        serde_norway::to_string(&self.to_spec()).unwrap_or_default()
    }

    pub fn save(&self, path: &Path) -> Result<(), CalibError> {
        std::fs::write(path, self.to_yaml()).map_err(|source| CalibError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// A human-readable summary (what `bodyfuse calib check` prints).
    pub fn summary(&self) -> String {
        let mut s = format!("{} camera(s)\n", self.cameras.len());
        for c in &self.cameras {
            let t = c.world_from_color.translation.vector;
            let fwd = c.world_from_color.rotation * Vector3::z();
            s += &format!(
                "  {}: colour {}x{} f=({:.1},{:.1}) c=({:.1},{:.1}){}; depth {}; {} units/m; centre ({:.3}, {:.3}, {:.3}) m, looking ({:.2}, {:.2}, {:.2})\n",
                c.id,
                c.color.width,
                c.color.height,
                c.color.fx,
                c.color.fy,
                c.color.cx,
                c.color.cy,
                if c.color.has_distortion() { " distorted" } else { "" },
                if c.registered {
                    "registered to colour".to_string()
                } else {
                    let b = c.color_from_depth.translation.vector.norm();
                    format!("{}x{} f=({:.1},{:.1}), {:.1} mm from colour", c.depth.width, c.depth.height, c.depth.fx, c.depth.fy, b * 1000.0)
                },
                c.depth_units_per_m,
                t.x,
                t.y,
                t.z,
                fwd.x,
                fwd.y,
                fwd.z
            );
        }
        s
    }
}

/// Serde's messages locate errors as `cameras[N].field: ...`; prefix the camera's id when the
/// document has one there, so the message names camera and field.
fn name_camera_in_message(text: &str, message: String) -> String {
    let Some(rest) = message.strip_prefix("cameras[") else {
        return message;
    };
    let Some(n) = rest.split(']').next().and_then(|n| n.parse::<usize>().ok()) else {
        return message;
    };
    let id = serde_norway::from_str::<serde_norway::Value>(text)
        .ok()
        .and_then(|v| v.get("cameras")?.get(n)?.get("id")?.as_str().map(|s| s.to_string()));
    match id {
        Some(id) => format!("camera '{id}': {message}"),
        None => message,
    }
}

fn invalid(path: &Path, camera: &str, field: &str, message: impl Into<String>) -> CalibError {
    CalibError::Invalid {
        path: path.to_owned(),
        camera: camera.to_owned(),
        field: field.to_owned(),
        message: message.into(),
    }
}

impl IntrinsicsSpec {
    /// Validates into a camera; `field` is the YAML path prefix used in errors (e.g. `color`).
    pub fn validate(&self, path: &Path, camera: &str, field: &str) -> Result<PinholeCamera, CalibError> {
        self.validate_with(path, camera, field, &Limits::default())
    }

    /// [`IntrinsicsSpec::validate`] under explicit limits (image size, focal length).
    pub fn validate_with(&self, path: &Path, camera: &str, field: &str, limits: &Limits) -> Result<PinholeCamera, CalibError> {
        let side = limits.max_image_side_px;
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if v > side {
                return Err(invalid(
                    path,
                    camera,
                    &format!("{field}.{name}"),
                    format!("{v} pixels is over the limit of {side}"),
                ));
            }
        }
        let pixels = self.width as u64 * self.height as u64;
        if pixels > limits.max_image_pixels {
            return Err(invalid(
                path,
                camera,
                &format!("{field}.width/height"),
                format!(
                    "{}x{} is {pixels} pixels, over the limit of {}",
                    self.width, self.height, limits.max_image_pixels
                ),
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(invalid(
                path,
                camera,
                &format!("{field}.width/height"),
                format!("image size must be positive, got {}x{}", self.width, self.height),
            ));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    path,
                    camera,
                    &format!("{field}.{name}"),
                    format!("focal length must be positive and finite, got {v}"),
                ));
            }
            if v > limits.max_focal_px {
                return Err(invalid(
                    path,
                    camera,
                    &format!("{field}.{name}"),
                    format!("focal length {v} px is over the limit of {} px", limits.max_focal_px),
                ));
            }
        }
        for (name, v, lim) in [("cx", self.cx, self.width), ("cy", self.cy, self.height)] {
            if !v.is_finite() || v < -0.5 || v > lim as f64 {
                return Err(invalid(
                    path,
                    camera,
                    &format!("{field}.{name}"),
                    format!("principal point {v} is outside the image (0..{lim})"),
                ));
            }
        }
        let mut cam = PinholeCamera::new(self.width, self.height, self.fx, self.fy, self.cx, self.cy);
        if let Some(d) = &self.distortion {
            if let Some(bad) = d.coeffs.iter().find(|c| !c.is_finite() || c.abs() > 1.0e6) {
                return Err(invalid(
                    path,
                    camera,
                    &format!("{field}.distortion.coeffs"),
                    format!("coefficient {bad} is not finite or over 1e6 in magnitude"),
                ));
            }
            match d.model {
                DistortionModel::None => {
                    if d.coeffs.iter().any(|c| *c != 0.0) {
                        return Err(invalid(
                            path,
                            camera,
                            &format!("{field}.distortion"),
                            "model 'none' with non-zero coefficients",
                        ));
                    }
                }
                DistortionModel::PlumbBob => {
                    if ![4, 5, 8].contains(&d.coeffs.len()) {
                        return Err(invalid(
                            path,
                            camera,
                            &format!("{field}.distortion.coeffs"),
                            format!(
                                "plumb_bob takes 4, 5 or 8 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {}",
                                d.coeffs.len()
                            ),
                        ));
                    }
                    cam = cam.with_distortion(&d.coeffs);
                }
            }
        }
        Ok(cam)
    }
}

impl PoseSpec {
    /// Validates into an isometry; a rotation that is not a rotation is an error.
    pub fn validate(&self, path: &Path, camera: &str, field: &str) -> Result<Isometry3, CalibError> {
        self.validate_with(path, camera, field, &Limits::default())
    }

    /// [`PoseSpec::validate`] under explicit limits (translation).
    pub fn validate_with(&self, path: &Path, camera: &str, field: &str, limits: &Limits) -> Result<Isometry3, CalibError> {
        let r = self.rotation_matrix();
        if !is_rotation(&r) {
            let (orth, det) = rotation_defect(&r);
            return Err(invalid(
                path,
                camera,
                &format!("{field}.rotation"),
                format!("not a rotation matrix (max |RᵀR − I| = {orth:.2e}, det = {det:.6})"),
            ));
        }
        let t = Vector3::new(self.translation[0], self.translation[1], self.translation[2]);
        if !t.iter().all(|x| x.is_finite()) {
            return Err(invalid(path, camera, &format!("{field}.translation"), "translation is not finite"));
        }
        if t.norm() > limits.max_translation_m {
            return Err(invalid(
                path,
                camera,
                &format!("{field}.translation"),
                format!(
                    "{:.3e} m from the origin is over the limit of {} m",
                    t.norm(),
                    limits.max_translation_m
                ),
            ));
        }
        Ok(isometry_from_rt(&r, &t))
    }
}

impl RigSpec {
    pub fn validate(&self, path: &Path) -> Result<Rig, CalibError> {
        self.validate_with(path, &Limits::default())
    }

    /// Validates every camera (each error names file, camera and field) under explicit limits.
    pub fn validate_with(&self, path: &Path, limits: &Limits) -> Result<Rig, CalibError> {
        if self.cameras.is_empty() {
            return Err(CalibError::Format {
                path: path.to_owned(),
                message: "the rig has no cameras".into(),
            });
        }
        if self.cameras.len() > limits.max_cameras {
            return Err(CalibError::Format {
                path: path.to_owned(),
                message: format!(
                    "the rig has {} cameras, over the limit of {}",
                    self.cameras.len(),
                    limits.max_cameras
                ),
            });
        }
        let mut cameras = Vec::with_capacity(self.cameras.len());
        for (i, c) in self.cameras.iter().enumerate() {
            // Camera ids name folders of a recording (`<rec>/<id>/color/..`): plain names only.
            if let Some(problem) = plain_name_problem(&c.id, limits.max_camera_id_len) {
                let shown: String = c.id.chars().take(limits.max_camera_id_len).collect();
                let id = if shown.trim().is_empty() { format!("#{i}") } else { shown };
                return Err(invalid(path, &id, "id", format!("camera id {problem}")));
            }
            let id = c.id.clone();
            if self.cameras[..i].iter().any(|o| o.id == c.id) {
                return Err(invalid(path, &id, "id", "duplicate camera id"));
            }
            let color = c.color.validate_with(path, &id, "color", limits)?;
            let (depth, color_from_depth, registered) = match &c.depth {
                Some(d) => (
                    d.intrinsics.validate_with(path, &id, "depth.intrinsics", limits)?,
                    d.color_from_depth.validate_with(path, &id, "depth.color_from_depth", limits)?,
                    false,
                ),
                None => (color.clone(), Isometry3::identity(), true),
            };
            let u = c.depth_units_per_m;
            if !(u.is_finite() && u >= limits.min_depth_units_per_m && u <= limits.max_depth_units_per_m) {
                return Err(invalid(
                    path,
                    &id,
                    "depth_units_per_m",
                    format!(
                        "must be within {}..={} (1000 = millimetres), got {u}",
                        limits.min_depth_units_per_m, limits.max_depth_units_per_m
                    ),
                ));
            }
            let world_from_color = c.world_from_camera.validate_with(path, &id, "world_from_camera", limits)?;
            cameras.push(RgbdCamera {
                id,
                color,
                depth,
                color_from_depth,
                world_from_color,
                depth_units_per_m: c.depth_units_per_m,
                registered,
            });
        }
        let world_up = match self.world_up {
            None => [0.0, 0.0, 1.0],
            Some(u) => {
                let n = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
                if !(n.is_finite() && n > 1e-9) {
                    return Err(CalibError::Parse {
                        path: path.to_owned(),
                        message: format!("world_up: must be a finite non-zero vector, got {u:?}"),
                    });
                }
                [u[0] / n, u[1] / n, u[2] / n]
            }
        };
        Ok(Rig {
            world_frame: self.world_frame.clone(),
            world_up,
            cameras,
        })
    }
}
