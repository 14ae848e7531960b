//! Importers from other calibration formats into a [`Rig`].
//!
//! - EasyMocap (OpenCV FileStorage YAML): `intri.yml` with `K_<name>` (3×3) and `dist_<name>`
//!   (k1 k2 p1 p2 [k3 [k4 k5 k6]]), optional `H_<name>`/`W_<name>` image size; `extri.yml` with
//!   `Rot_<name>` (3×3) or `R_<name>` (Rodrigues 3×1) and `T_<name>` (3×1):
//!   `p_cam = R · p_world + T` (metres). Depth is taken as registered to colour.
//! - CMU Panoptic Kinoptic `kcalibration_<seq>.json`: `sensors[k]` with `K_depth`,
//!   `distCoeffs_depth`, `depth_width/height`, `K_color`, `distCoeffs_color`,
//!   `color_width/height`, 4×4 `M_depth`, `M_color`, `M_world2sensor` (metres).
//!   `M_depth`/`M_color` map each camera's coordinates into the sensor frame, so
//!   `color_from_world = inv(M_color) · M_world2sensor` and `depth_from_world = inv(M_depth) ·
//!   M_world2sensor`; only the first five distortion coefficients are lens distortion. Depth is
//!   uint16 millimetres. Camera k gets the id `kinect_<k:02>` (or the sensor's `name`).
//! - OpenPTrack `camera_poses.yaml`: `poses: { <name>: { translation: {x,y,z}, rotation:
//!   {x,y,z,w} } }`, the pose of each camera's optical frame in the world; intrinsics come from
//!   ROS `camera_info` YAML files `<intrinsics_dir>/<name>.yaml` (image_width, image_height,
//!   camera_matrix.data, distortion_model, distortion_coefficients.data). Depth registered.
//!
//! Every error names the file, the camera and the field; a matrix that is not a rotation is an
//! error (never re-orthonormalised).

use super::camera::DistortionModel;
use super::rig::{CalibError, DistortionSpec, IntrinsicsSpec, PoseSpec, RgbdCamera, Rig};
use crate::geom::{
    is_rotation, isometry_from_matrix4, isometry_from_rt, rotation_defect, rotation_from_axis_angle, Isometry3, Matrix3, Matrix4,
    UnitQuaternion, Vector3, ROTATION_TOLERANCE,
};
use crate::limits::Limits;
use nalgebra::Quaternion;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: line {line}: {message}")]
    Syntax { path: PathBuf, line: usize, message: String },
    #[error("{path}: camera '{camera}': field '{field}': {message}")]
    Field {
        path: PathBuf,
        camera: String,
        field: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error(transparent)]
    Calib(#[from] CalibError),
}

fn read_text(path: &Path) -> Result<String, ImportError> {
    crate::limits::read_text_capped(path, Limits::DEFAULT.max_text_file_bytes).map_err(|source| ImportError::Io {
        path: path.to_owned(),
        source,
    })
}

/// Parses YAML into a value after the nesting-depth check (the parser's cost on deep nesting
/// grows much faster than the text).
fn parse_yaml_value(text: &str, path: &Path) -> Result<serde_norway::Value, ImportError> {
    crate::limits::check_yaml_depth(text, Limits::DEFAULT.max_yaml_depth).map_err(|message| ImportError::Format {
        path: path.to_owned(),
        message,
    })?;
    serde_norway::from_str(text).map_err(|e| ImportError::Syntax {
        path: path.to_owned(),
        line: e.location().map_or(0, |l| l.line()),
        message: e.to_string(),
    })
}

fn field_err(path: &Path, camera: &str, field: &str, message: impl Into<String>) -> ImportError {
    ImportError::Field {
        path: path.to_owned(),
        camera: camera.to_owned(),
        field: field.to_owned(),
        message: message.into(),
    }
}

// ---------------------------------------------------------------------------------------------
// OpenCV FileStorage YAML (the subset OpenCV and EasyMocap write)
// ---------------------------------------------------------------------------------------------

/// A top-level value of an OpenCV FileStorage YAML file.
#[derive(Clone, Debug, PartialEq)]
pub enum FsValue {
    Scalar(String),
    List(Vec<String>),
    Matrix {
        rows: usize,
        cols: usize,
        data: Vec<f64>,
    },
    /// A nested mapping (kept unparsed; the importers do not use any).
    Map,
}

/// The top-level entries of a FileStorage file with the line each starts on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileStorage {
    pub entries: BTreeMap<String, (usize, FsValue)>,
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2 && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\''))) {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

fn strip_comment(line: &str) -> &str {
    // '#' starts a comment when not inside quotes.
    let mut in_q: Option<char> = None;
    for (i, ch) in line.char_indices() {
        match (in_q, ch) {
            (None, '"') | (None, '\'') => in_q = Some(ch),
            (Some(q), c) if c == q => in_q = None,
            (None, '#') => return &line[..i],
            _ => {}
        }
    }
    line
}

fn split_list_items(s: &str) -> Vec<String> {
    s.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(unquote)
        .collect()
}

fn parse_fs_number(tok: &str) -> Option<f64> {
    match tok {
        ".Nan" | ".NaN" | ".nan" => Some(f64::NAN),
        ".Inf" | "+.Inf" | ".inf" => Some(f64::INFINITY),
        "-.Inf" | "-.inf" => Some(f64::NEG_INFINITY),
        t => t.parse().ok(),
    }
}

/// Parses OpenCV FileStorage YAML (`%YAML:1.0` header, `!!opencv-matrix` blocks, scalars and
/// lists). `path` is used in errors.
pub fn parse_opencv_yaml(text: &str, path: &Path) -> Result<FileStorage, ImportError> {
    let lines: Vec<&str> = text.lines().collect();
    let syn = |line: usize, message: String| ImportError::Syntax {
        path: path.to_owned(),
        line,
        message,
    };
    let mut fs = FileStorage::default();
    let mut i = 0;
    // Reads a bracketed list starting in `first` (after the key), possibly spanning lines.
    let read_bracketed = |first: &str, i: &mut usize| -> Result<String, ImportError> {
        let start = *i;
        let mut acc = first.trim().to_string();
        // Only the newly added line is searched for ']' (linear in the list's length).
        let mut closed = acc.contains(']');
        while !closed {
            *i += 1;
            if *i >= lines.len() {
                return Err(syn(start + 1, "unterminated '[' list".into()));
            }
            let next = strip_comment(lines[*i]).trim();
            closed = next.contains(']');
            acc.push(' ');
            acc.push_str(next);
        }
        let open = acc.find('[').ok_or_else(|| syn(start + 1, "expected '['".into()))?;
        let close = acc.rfind(']').ok_or_else(|| syn(start + 1, "expected ']'".into()))?;
        if close < open || !acc[close + 1..].trim().is_empty() {
            return Err(syn(start + 1, format!("unexpected text around the list: '{acc}'")));
        }
        Ok(acc[open + 1..close].to_string())
    };
    while i < lines.len() {
        let raw = strip_comment(lines[i]);
        let t = raw.trim();
        if t.is_empty() || raw.starts_with('%') || t == "---" || t == "..." {
            i += 1;
            continue;
        }
        if raw.starts_with(|c: char| c.is_whitespace()) {
            return Err(syn(i + 1, format!("unexpected indented line '{t}'")));
        }
        let Some((key, rest)) = t.split_once(':') else {
            return Err(syn(i + 1, format!("expected 'key: value', got '{t}'")));
        };
        let key = unquote(key);
        let rest = rest.trim();
        let key_line = i + 1;
        let value = if rest.starts_with("!!opencv-matrix") || rest.starts_with("!opencv-matrix") {
            // Indented block: rows, cols, dt, data.
            let (mut rows, mut cols, mut data): (Option<usize>, Option<usize>, Option<Vec<f64>>) = (None, None, None);
            i += 1;
            while i < lines.len() {
                let l = strip_comment(lines[i]);
                if l.trim().is_empty() {
                    i += 1;
                    continue;
                }
                if !l.starts_with(|c: char| c.is_whitespace()) {
                    break;
                }
                let lt = l.trim();
                let Some((k, v)) = lt.split_once(':') else {
                    return Err(syn(i + 1, format!("expected 'key: value' in the matrix '{key}', got '{lt}'")));
                };
                match k.trim() {
                    "rows" => {
                        rows = Some(
                            v.trim()
                                .parse()
                                .map_err(|_| syn(i + 1, format!("'{key}': bad rows '{}'", v.trim())))?,
                        )
                    }
                    "cols" => {
                        cols = Some(
                            v.trim()
                                .parse()
                                .map_err(|_| syn(i + 1, format!("'{key}': bad cols '{}'", v.trim())))?,
                        )
                    }
                    "dt" => {}
                    "data" => {
                        let line_no = i + 1;
                        let inner = read_bracketed(v, &mut i)?;
                        let mut vals = Vec::new();
                        for tok in split_list_items(&inner) {
                            vals.push(parse_fs_number(&tok).ok_or_else(|| syn(line_no, format!("'{key}': '{tok}' is not a number")))?);
                        }
                        data = Some(vals);
                    }
                    other => return Err(syn(i + 1, format!("'{key}': unknown matrix field '{other}'"))),
                }
                i += 1;
            }
            let (Some(rows), Some(cols), Some(data)) = (rows, cols, data) else {
                return Err(syn(key_line, format!("matrix '{key}' lacks rows, cols or data")));
            };
            if rows.checked_mul(cols) != Some(data.len()) {
                return Err(syn(
                    key_line,
                    format!("matrix '{key}' is {rows}x{cols} but has {} values", data.len()),
                ));
            }
            FsValue::Matrix { rows, cols, data }
        } else if rest.starts_with('[') {
            let inner = read_bracketed(rest, &mut i)?;
            i += 1;
            FsValue::List(split_list_items(&inner))
        } else if rest.is_empty() {
            // A block list ("- item" lines) or a nested mapping.
            i += 1;
            let mut items = Vec::new();
            let mut is_map = false;
            while i < lines.len() {
                let l = strip_comment(lines[i]);
                if l.trim().is_empty() {
                    i += 1;
                    continue;
                }
                if !l.starts_with(|c: char| c.is_whitespace()) && !l.starts_with('-') {
                    break;
                }
                let lt = l.trim();
                if let Some(item) = lt.strip_prefix('-') {
                    items.push(unquote(item));
                } else {
                    is_map = true;
                }
                i += 1;
            }
            if is_map {
                FsValue::Map
            } else {
                FsValue::List(items)
            }
        } else {
            i += 1;
            FsValue::Scalar(unquote(rest))
        };
        if fs.entries.insert(key.clone(), (key_line, value)).is_some() {
            return Err(syn(key_line, format!("duplicate key '{key}'")));
        }
    }
    Ok(fs)
}

impl FileStorage {
    pub fn get(&self, key: &str) -> Option<&FsValue> {
        self.entries.get(key).map(|(_, v)| v)
    }

    /// Camera names: the `names` list, or else the suffixes of keys starting with `prefix`.
    pub fn names(&self, prefix: &str) -> Vec<String> {
        match self.get("names") {
            Some(FsValue::List(l)) => l.clone(),
            Some(FsValue::Scalar(s)) => vec![s.clone()],
            _ => self
                .entries
                .keys()
                .filter_map(|k| k.strip_prefix(prefix))
                .map(|s| s.to_string())
                .collect(),
        }
    }

    fn matrix(&self, path: &Path, camera: &str, key: &str) -> Result<Option<(usize, usize, Vec<f64>)>, ImportError> {
        match self.get(key) {
            None => Ok(None),
            Some(FsValue::Matrix { rows, cols, data }) => {
                if let Some(bad) = data.iter().find(|x| !x.is_finite()) {
                    return Err(field_err(path, camera, key, format!("value {bad} is not finite")));
                }
                Ok(Some((*rows, *cols, data.clone())))
            }
            Some(_) => Err(field_err(path, camera, key, "expected an !!opencv-matrix")),
        }
    }

    fn scalar_u32(&self, path: &Path, camera: &str, key: &str) -> Result<Option<u32>, ImportError> {
        match self.get(key) {
            None => Ok(None),
            Some(FsValue::Scalar(s)) => s
                .parse::<u32>()
                .map(Some)
                .map_err(|_| field_err(path, camera, key, format!("expected a positive integer, got '{s}'"))),
            Some(FsValue::Matrix { data, .. }) if data.len() == 1 && data[0] >= 0.0 && data[0].fract() == 0.0 => Ok(Some(data[0] as u32)),
            Some(_) => Err(field_err(path, camera, key, "expected an integer")),
        }
    }
}

/// Options of the EasyMocap importer.
#[derive(Clone, Debug, PartialEq)]
pub struct EasyMocapOptions {
    /// Image size (width, height) for cameras whose intri.yml has no `W_<name>`/`H_<name>`.
    pub image_size: Option<(u32, u32)>,
    /// uint16 depth value per metre for the (registered) depth images.
    pub depth_units_per_m: f64,
}

impl Default for EasyMocapOptions {
    fn default() -> Self {
        EasyMocapOptions {
            image_size: None,
            depth_units_per_m: 1000.0,
        }
    }
}

fn intrinsics_from_k(
    path: &Path,
    camera: &str,
    field: &str,
    k: &[f64],
    width: u32,
    height: u32,
    dist: Vec<f64>,
) -> Result<IntrinsicsSpec, ImportError> {
    if k.len() != 9 {
        return Err(field_err(
            path,
            camera,
            field,
            format!("expected a 3x3 matrix, got {} values", k.len()),
        ));
    }
    let scale = k[0].abs().max(k[4].abs()).max(1.0);
    if k[3].abs() > 1e-9 * scale || k[6].abs() > 1e-9 || k[7].abs() > 1e-9 || (k[8] - 1.0).abs() > 1e-9 {
        return Err(field_err(
            path,
            camera,
            field,
            format!("not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1]: {k:?}"),
        ));
    }
    if k[1].abs() > 1e-6 * scale {
        return Err(field_err(path, camera, field, format!("skew {} is not supported", k[1])));
    }
    let distortion = if dist.iter().all(|d| *d == 0.0) {
        None
    } else {
        Some(DistortionSpec {
            model: DistortionModel::PlumbBob,
            coeffs: dist,
        })
    };
    Ok(IntrinsicsSpec {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
    })
}

/// Imports an EasyMocap calibration (`intri.yml` + `extri.yml`).
pub fn import_easymocap(intri_path: &Path, extri_path: &Path, opts: &EasyMocapOptions) -> Result<Rig, ImportError> {
    let intri = parse_opencv_yaml(&read_text(intri_path)?, intri_path)?;
    let extri = parse_opencv_yaml(&read_text(extri_path)?, extri_path)?;
    let names = intri.names("K_");
    if names.is_empty() {
        return Err(ImportError::Format {
            path: intri_path.to_owned(),
            message: "no cameras (no 'names' list and no K_<name> matrices)".into(),
        });
    }
    let extri_names = extri.names("T_");
    let mut cameras = Vec::with_capacity(names.len());
    for name in &names {
        if !extri_names.contains(name) {
            return Err(field_err(extri_path, name, "names", "camera is in intri.yml but not in extri.yml"));
        }
        let kf = format!("K_{name}");
        let (_, _, k) = intri
            .matrix(intri_path, name, &kf)?
            .ok_or_else(|| field_err(intri_path, name, &kf, "missing"))?;
        let df = format!("dist_{name}");
        let dist = match intri.matrix(intri_path, name, &df)? {
            Some((r, c, d)) if r == 1 || c == 1 => d,
            Some((r, c, _)) => return Err(field_err(intri_path, name, &df, format!("expected a vector, got a {r}x{c} matrix"))),
            None => Vec::new(),
        };
        let dist = if dist.iter().all(|d| *d == 0.0) { Vec::new() } else { dist };
        if !dist.is_empty() && ![4, 5, 8].contains(&dist.len()) {
            return Err(field_err(
                intri_path,
                name,
                &df,
                format!("expected 4, 5 or 8 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {}", dist.len()),
            ));
        }
        let (w, h) = match (
            intri.scalar_u32(intri_path, name, &format!("W_{name}"))?,
            intri.scalar_u32(intri_path, name, &format!("H_{name}"))?,
        ) {
            (Some(w), Some(h)) => (w, h),
            _ => opts.image_size.ok_or_else(|| {
                field_err(
                    intri_path,
                    name,
                    &format!("W_{name}/H_{name}"),
                    "image size is not in the file; pass it (--image-size WxH)",
                )
            })?,
        };
        let spec = intrinsics_from_k(intri_path, name, &kf, &k, w, h, dist)?;
        let color = spec.validate(intri_path, name, &kf)?;

        let rotf = format!("Rot_{name}");
        let rf = format!("R_{name}");
        let r = if let Some((rr, rc, d)) = extri.matrix(extri_path, name, &rotf)? {
            if (rr, rc) != (3, 3) {
                return Err(field_err(extri_path, name, &rotf, format!("expected 3x3, got {rr}x{rc}")));
            }
            let m = Matrix3::from_row_slice(&d);
            if !is_rotation(&m) {
                let (orth, det) = rotation_defect(&m);
                return Err(field_err(
                    extri_path,
                    name,
                    &rotf,
                    format!("not a rotation matrix (max |RᵀR − I| = {orth:.2e}, det = {det:.6})"),
                ));
            }
            m
        } else if let Some((rr, rc, d)) = extri.matrix(extri_path, name, &rf)? {
            if rr * rc != 3 {
                return Err(field_err(
                    extri_path,
                    name,
                    &rf,
                    format!("expected a Rodrigues 3-vector, got {rr}x{rc}"),
                ));
            }
            rotation_from_axis_angle(&Vector3::new(d[0], d[1], d[2]))
        } else {
            return Err(field_err(extri_path, name, &format!("{rotf}/{rf}"), "missing rotation"));
        };
        let tf = format!("T_{name}");
        let (tr, tc, t) = extri
            .matrix(extri_path, name, &tf)?
            .ok_or_else(|| field_err(extri_path, name, &tf, "missing"))?;
        if tr * tc != 3 {
            return Err(field_err(extri_path, name, &tf, format!("expected a 3-vector, got {tr}x{tc}")));
        }
        let color_from_world = isometry_from_rt(&r, &Vector3::new(t[0], t[1], t[2]));
        cameras.push(RgbdCamera {
            id: name.clone(),
            depth: color.clone(),
            color,
            color_from_depth: Isometry3::identity(),
            world_from_color: color_from_world.inverse(),
            depth_units_per_m: opts.depth_units_per_m,
            registered: true,
        });
    }
    let rig = Rig {
        world_frame: Some(format!("EasyMocap world ({})", extri_path.display())),
        world_up: [0.0, 0.0, 1.0],
        cameras,
    };
    revalidate(rig, intri_path)
}

/// Round-trips a built rig through the YAML validation (the same checks as `Rig::load`).
fn revalidate(rig: Rig, path: &Path) -> Result<Rig, ImportError> {
    Ok(rig.to_spec().validate(path)?)
}

// ---------------------------------------------------------------------------------------------
// CMU Panoptic Kinoptic
// ---------------------------------------------------------------------------------------------

fn json_numbers(v: &serde_json::Value, out: &mut Vec<f64>) -> bool {
    match v {
        serde_json::Value::Number(n) => n.as_f64().map(|x| out.push(x)).is_some(),
        serde_json::Value::Array(a) => a.iter().all(|x| json_numbers(x, out)),
        _ => false,
    }
}

/// Imports a Panoptic Kinoptic `kcalibration_<seq>.json`.
pub fn import_panoptic(path: &Path) -> Result<Rig, ImportError> {
    let text = read_text(path)?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| ImportError::Syntax {
        path: path.to_owned(),
        line: e.line(),
        message: e.to_string(),
    })?;
    let sensors = doc.get("sensors").and_then(|s| s.as_array()).ok_or_else(|| ImportError::Format {
        path: path.to_owned(),
        message: "no 'sensors' array".into(),
    })?;
    if sensors.is_empty() {
        return Err(ImportError::Format {
            path: path.to_owned(),
            message: "'sensors' is empty".into(),
        });
    }
    let mut cameras = Vec::with_capacity(sensors.len());
    for (k, s) in sensors.iter().enumerate() {
        let id = s
            .get("name")
            .and_then(|n| n.as_str())
            .map(|n| n.to_string())
            .unwrap_or_else(|| format!("kinect_{k:02}"));
        let cam = id.as_str();
        let nums = |field: &str, n: Option<usize>| -> Result<Vec<f64>, ImportError> {
            let v = s.get(field).ok_or_else(|| field_err(path, cam, field, "missing"))?;
            let mut out = Vec::new();
            if !json_numbers(v, &mut out) {
                return Err(field_err(path, cam, field, "expected numbers"));
            }
            if let Some(bad) = out.iter().find(|x| !x.is_finite()) {
                return Err(field_err(path, cam, field, format!("value {bad} is not finite")));
            }
            if let Some(n) = n {
                if out.len() != n {
                    return Err(field_err(path, cam, field, format!("expected {n} numbers, got {}", out.len())));
                }
            }
            Ok(out)
        };
        let size = |field: &str| -> Result<u32, ImportError> {
            let v = nums(field, Some(1))?[0];
            if v < 1.0 || v.fract() != 0.0 || v > u32::MAX as f64 {
                return Err(field_err(path, cam, field, format!("expected a positive integer, got {v}")));
            }
            Ok(v as u32)
        };
        let dist5 = |field: &str| -> Result<Vec<f64>, ImportError> {
            let d = nums(field, None)?;
            if d.len() < 5 {
                return Err(field_err(
                    path,
                    cam,
                    field,
                    format!("expected at least 5 coefficients (k1 k2 p1 p2 k3), got {}", d.len()),
                ));
            }
            Ok(d[..5].to_vec())
        };
        let iso = |field: &str| -> Result<Isometry3, ImportError> {
            let m = Matrix4::from_row_slice(&nums(field, Some(16))?);
            isometry_from_matrix4(&m).ok_or_else(|| {
                let r: Matrix3 = m.fixed_view::<3, 3>(0, 0).into_owned();
                let (orth, det) = rotation_defect(&r);
                field_err(
                    path,
                    cam,
                    field,
                    format!(
                        "not a rigid transform (rotation defect {orth:.2e}, det {det:.6}, bottom row {:?})",
                        [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]]
                    ),
                )
            })
        };
        let depth_spec = intrinsics_from_k(
            path,
            cam,
            "K_depth",
            &nums("K_depth", Some(9))?,
            size("depth_width")?,
            size("depth_height")?,
            dist5("distCoeffs_depth")?,
        )?;
        let color_spec = intrinsics_from_k(
            path,
            cam,
            "K_color",
            &nums("K_color", Some(9))?,
            size("color_width")?,
            size("color_height")?,
            dist5("distCoeffs_color")?,
        )?;
        let depth = depth_spec.validate(path, cam, "K_depth")?;
        let color = color_spec.validate(path, cam, "K_color")?;
        let sensor_from_depth = iso("M_depth")?;
        let sensor_from_color = iso("M_color")?;
        let sensor_from_world = iso("M_world2sensor")?;
        let color_from_world = sensor_from_color.inverse() * sensor_from_world;
        let color_from_depth = sensor_from_color.inverse() * sensor_from_depth;
        cameras.push(RgbdCamera {
            id,
            color,
            depth,
            color_from_depth,
            world_from_color: color_from_world.inverse(),
            depth_units_per_m: 1000.0,
            registered: false,
        });
    }
    revalidate(
        Rig {
            world_frame: Some(format!("CMU Panoptic Kinoptic world, metres ({})", path.display())),
            // Panoptic's world is y-down (gravity along +y).
            world_up: [0.0, -1.0, 0.0],
            cameras,
        },
        path,
    )
}

// ---------------------------------------------------------------------------------------------
// OpenPTrack
// ---------------------------------------------------------------------------------------------

fn yaml_f64(v: &serde_norway::Value) -> Option<f64> {
    match v {
        serde_norway::Value::Number(n) => n.as_f64(),
        _ => None,
    }
}

fn yaml_numbers(v: &serde_norway::Value) -> Option<Vec<f64>> {
    match v {
        serde_norway::Value::Sequence(s) => s.iter().map(yaml_f64).collect(),
        _ => None,
    }
}

/// Reads a ROS `camera_info` YAML file into intrinsics.
pub fn read_ros_camera_info(path: &Path, camera: &str) -> Result<IntrinsicsSpec, ImportError> {
    let text = read_text(path)?;
    let doc = parse_yaml_value(&text, path)?;
    let get = |k: &str| doc.get(k).ok_or_else(|| field_err(path, camera, k, "missing"));
    let size = |k: &str| -> Result<u32, ImportError> {
        get(k)?
            .as_u64()
            .filter(|v| *v > 0 && *v <= u32::MAX as u64)
            .map(|v| v as u32)
            .ok_or_else(|| field_err(path, camera, k, "expected a positive integer"))
    };
    let (w, h) = (size("image_width")?, size("image_height")?);
    let k = get("camera_matrix")?
        .get("data")
        .and_then(yaml_numbers)
        .ok_or_else(|| field_err(path, camera, "camera_matrix.data", "expected 9 numbers"))?;
    let model = doc.get("distortion_model").and_then(|m| m.as_str()).unwrap_or("plumb_bob");
    let dist = match doc.get("distortion_coefficients") {
        Some(d) => d
            .get("data")
            .and_then(yaml_numbers)
            .ok_or_else(|| field_err(path, camera, "distortion_coefficients.data", "expected numbers"))?,
        None => Vec::new(),
    };
    if !matches!(model, "plumb_bob" | "rational_polynomial" | "") {
        return Err(field_err(
            path,
            camera,
            "distortion_model",
            format!("'{model}' is not supported (plumb_bob, rational_polynomial)"),
        ));
    }
    let dist = if dist.iter().all(|d| *d == 0.0) { Vec::new() } else { dist };
    if !dist.is_empty() && ![4, 5, 8].contains(&dist.len()) {
        return Err(field_err(
            path,
            camera,
            "distortion_coefficients.data",
            format!("expected 4, 5 or 8 coefficients, got {}", dist.len()),
        ));
    }
    intrinsics_from_k(path, camera, "camera_matrix.data", &k, w, h, dist)
}

/// Imports OpenPTrack `camera_poses.yaml` with intrinsics from `<intrinsics_dir>/<name>.yaml`.
pub fn import_openptrack(poses_path: &Path, intrinsics_dir: &Path, depth_units_per_m: f64) -> Result<Rig, ImportError> {
    let text = read_text(poses_path)?;
    let doc = parse_yaml_value(&text, poses_path)?;
    let poses = doc.get("poses").and_then(|p| p.as_mapping()).ok_or_else(|| ImportError::Format {
        path: poses_path.to_owned(),
        message: "no 'poses' mapping".into(),
    })?;
    if poses.is_empty() {
        return Err(ImportError::Format {
            path: poses_path.to_owned(),
            message: "'poses' is empty".into(),
        });
    }
    let mut cameras = Vec::with_capacity(poses.len());
    for (name, pose) in poses {
        let name = match name {
            serde_norway::Value::String(s) => s.clone(),
            other => serde_norway::to_string(other).unwrap_or_default().trim().to_string(),
        };
        let cam = name.as_str();
        let comp = |group: &str, c: &str| -> Result<f64, ImportError> {
            let f = format!("poses.{cam}.{group}.{c}");
            let v = pose
                .get(group)
                .and_then(|g| g.get(c))
                .ok_or_else(|| field_err(poses_path, cam, &f, "missing"))?;
            yaml_f64(v)
                .filter(|x| x.is_finite())
                .ok_or_else(|| field_err(poses_path, cam, &f, "expected a finite number"))
        };
        let t = Vector3::new(comp("translation", "x")?, comp("translation", "y")?, comp("translation", "z")?);
        let q = Quaternion::new(
            comp("rotation", "w")?,
            comp("rotation", "x")?,
            comp("rotation", "y")?,
            comp("rotation", "z")?,
        );
        let norm = q.norm();
        if (norm - 1.0).abs() > ROTATION_TOLERANCE {
            return Err(field_err(
                poses_path,
                cam,
                &format!("poses.{cam}.rotation"),
                format!("quaternion norm is {norm:.6}, not a rotation"),
            ));
        }
        let world_from_color = Isometry3::from_parts(nalgebra::Translation3::from(t), UnitQuaternion::new_normalize(q));
        // The name becomes a file name under `intrinsics_dir`: a plain name only.
        if let Some(problem) = crate::limits::plain_name_problem(&name, Limits::DEFAULT.max_camera_id_len) {
            return Err(field_err(poses_path, cam, "poses", format!("camera name {problem}")));
        }
        let info_path = intrinsics_dir.join(format!("{name}.yaml"));
        let spec = read_ros_camera_info(&info_path, cam)?;
        let color = spec.validate(&info_path, cam, "camera_matrix")?;
        PoseSpec::from_isometry(&world_from_color).validate(poses_path, cam, &format!("poses.{cam}"))?;
        cameras.push(RgbdCamera {
            id: name.clone(),
            depth: color.clone(),
            color,
            color_from_depth: Isometry3::identity(),
            world_from_color,
            depth_units_per_m,
            registered: true,
        });
    }
    revalidate(
        Rig {
            world_frame: Some(format!("OpenPTrack world ({})", poses_path.display())),
            world_up: [0.0, 0.0, 1.0],
            cameras,
        },
        poses_path,
    )
}
