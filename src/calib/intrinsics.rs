//! Intrinsic calibration from chessboard photos (`bodyfuse calib intrinsics`), and the
//! intrinsics file it writes (`cam.yaml`).
//!
//! `cam.yaml` holds a rig camera entry (`camera:`, the same fields as one item of `rig.yaml`'s
//! `cameras`, with the identity pose, ready to paste) and what the calibration measured
//! (`calibration:`: board, lens model, `rms_px`, per-image RMS, the images where the board was
//! not found).

use super::board::{Board, BoardCorners};
use super::camera::PinholeCamera;
use super::rig::{CalibError, CameraSpec, IntrinsicsSpec, PoseSpec, RgbdCamera, RigSpec};
use crate::cv::calib::{calibrate_camera, detect_chessboard, CvCalibError, LensModel};
use crate::cv::ImageError;
use crate::geom::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors of the intrinsic calibration; each names the image or says what to capture.
#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    #[error("no image matches '{pattern}'")]
    NoImages { pattern: String },
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error("{path}: {width}x{height}, but the first image is {expected_width}x{expected_height}: one camera's images only")]
    SizeMismatch {
        path: PathBuf,
        width: u32,
        height: u32,
        expected_width: u32,
        expected_height: u32,
    },
    #[error("the {board} board was found in {found} of {total} image(s); at least {needed} are needed: take {more} more, with the whole board in view, at different distances and tilts, covering the image corners")]
    TooFewImages {
        board: String,
        found: usize,
        total: usize,
        needed: usize,
        more: usize,
    },
    #[error("camera calibration: {0}")]
    Cv(#[from] CvCalibError),
    #[error("camera calibration gave unusable intrinsics ({message}); take more images at different tilts")]
    Unusable { message: String },
}

/// Settings of [`calibrate_intrinsics`].
#[derive(Clone, Debug)]
pub struct IntrinsicsOptions {
    pub board: Board,
    pub model: LensModel,
    /// Fewest images with the board found.
    pub min_images: usize,
}

/// One image's contribution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageRms {
    pub path: String,
    pub rms_px: f64,
}

/// What the calibration measured (the `calibration:` section of `cam.yaml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsReport {
    /// `<cols>x<rows>` inner corners.
    pub board: String,
    pub square_m: f64,
    /// `plumb_bob` or `rational`.
    pub model: String,
    /// Overall RMS reprojection error, pixels.
    pub rms_px: f64,
    pub per_image: Vec<ImageRms>,
    #[serde(default)]
    pub board_not_found: Vec<String>,
    #[serde(default)]
    pub notes: Vec<String>,
}

/// The result of an intrinsic calibration.
#[derive(Clone, Debug)]
pub struct IntrinsicsCalibration {
    pub camera: PinholeCamera,
    pub report: IntrinsicsReport,
    /// Board pose per used image (same order as `report.per_image`).
    pub cam_from_board: Vec<Isometry3>,
}

/// `cam.yaml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsFile {
    pub camera: CameraSpec,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<IntrinsicsReport>,
}

impl IntrinsicsFile {
    /// A registered RGB-D camera entry with the identity pose.
    pub fn new(id: &str, camera: &PinholeCamera, report: Option<IntrinsicsReport>) -> Self {
        IntrinsicsFile {
            camera: CameraSpec {
                id: id.to_owned(),
                color: IntrinsicsSpec::from_camera(camera),
                depth: None,
                depth_units_per_m: 1000.0,
                world_from_camera: PoseSpec::identity(),
            },
            calibration: report,
        }
    }

    pub fn to_yaml(&self) -> String {
        let body = serde_norway::to_string(self).unwrap_or_default();
        format!("# bodyfuse calib intrinsics: `camera` is a rig.yaml camera entry (paste it under `cameras:` and set world_from_camera)\n{body}")
    }

    /// Reads and validates `cam.yaml` (the camera entry as strictly as in a rig file).
    pub fn load(path: &Path) -> Result<(IntrinsicsFile, RgbdCamera), CalibError> {
        let text = crate::limits::read_text_capped(path, crate::limits::Limits::default().max_text_file_bytes).map_err(|source| {
            CalibError::Io {
                path: path.to_owned(),
                source,
            }
        })?;
        let file: IntrinsicsFile = serde_norway::from_str(&text).map_err(|e| CalibError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let rig = RigSpec {
            world_frame: None,
            world_up: None,
            cameras: vec![file.camera.clone()],
        }
        .validate(path)?;
        let cam = rig.cameras.into_iter().next().ok_or_else(|| CalibError::Format {
            path: path.to_owned(),
            message: "no camera".into(),
        })?;
        Ok((file, cam))
    }
}

/// Expands a file-name glob (`*` and `?` in the last path component only) to sorted paths;
/// a pattern without wildcards is returned as it is.
pub fn expand_glob(pattern: &str) -> Vec<PathBuf> {
    let p = Path::new(pattern);
    let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    if !name.contains(['*', '?']) {
        return vec![p.to_owned()];
    }
    let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.path().is_file() && wildcard_match(&name, &e.file_name().to_string_lossy()))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn wildcard_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    // dp[j]: pattern prefix matches name prefix of length j.
    let mut dp = vec![false; n.len() + 1];
    dp[0] = true;
    for pc in p {
        let mut next = vec![false; n.len() + 1];
        for j in 0..=n.len() {
            next[j] = match pc {
                '*' => dp[j] || (j > 0 && next[j - 1]),
                '?' => j > 0 && dp[j - 1],
                c => j > 0 && dp[j - 1] && n[j - 1] == c,
            };
        }
        dp = next;
    }
    dp[n.len()]
}

/// A detected view of one image.
#[derive(Clone, Debug)]
pub struct ImageDetection {
    pub path: PathBuf,
    /// None when the board was not found.
    pub corners: Option<BoardCorners>,
}

/// Detects the board in every image; all images must have the same size (returned).
pub fn detect_in_images(paths: &[PathBuf], board: &Board) -> Result<(Vec<ImageDetection>, u32, u32), IntrinsicsError> {
    let mut out = Vec::with_capacity(paths.len());
    let mut size: Option<(u32, u32)> = None;
    for path in paths {
        let img = crate::cv::read_rgb(path)?;
        match size {
            None => size = Some((img.width, img.height)),
            Some((w, h)) if (w, h) != (img.width, img.height) => {
                return Err(IntrinsicsError::SizeMismatch {
                    path: path.clone(),
                    width: img.width,
                    height: img.height,
                    expected_width: w,
                    expected_height: h,
                })
            }
            Some(_) => {}
        }
        out.push(ImageDetection {
            path: path.clone(),
            corners: detect_chessboard(&img, board)?,
        });
    }
    let (w, h) = size.unwrap_or((0, 0));
    Ok((out, w, h))
}

/// Calibrates from detections (`calibrateCamera`), with the per-image RMS and notes on weak
/// image sets (every board face-on).
pub fn calibrate_intrinsics(
    detections: &[ImageDetection],
    width: u32,
    height: u32,
    opts: &IntrinsicsOptions,
) -> Result<IntrinsicsCalibration, IntrinsicsError> {
    let found: Vec<(&ImageDetection, &BoardCorners)> = detections.iter().filter_map(|d| d.corners.as_ref().map(|c| (d, c))).collect();
    let needed = opts.min_images.max(3);
    if found.len() < needed {
        return Err(IntrinsicsError::TooFewImages {
            board: opts.board.name(),
            found: found.len(),
            total: detections.len(),
            needed,
            more: needed - found.len(),
        });
    }
    let views: Vec<BoardCorners> = found.iter().map(|(_, c)| (*c).clone()).collect();
    let cal = calibrate_camera(&opts.board, &views, width, height, opts.model)?;
    let cam = &cal.camera;
    if !(cam.fx.is_finite() && cam.fy.is_finite() && cam.fx > 0.0 && cam.fy > 0.0 && cal.rms_px.is_finite()) {
        return Err(IntrinsicsError::Unusable {
            message: format!("fx {}, fy {}, rms {} px", cam.fx, cam.fy, cal.rms_px),
        });
    }
    let mut notes = Vec::new();
    let max_tilt_deg = cal
        .cam_from_board
        .iter()
        .map(|p| (p.rotation * Vector3::z()).angle(&Vector3::z()).to_degrees())
        .map(|a| a.min(180.0 - a))
        .fold(0.0, f64::max);
    if max_tilt_deg < 10.0 {
        notes.push(format!(
            "every board view is within {max_tilt_deg:.0}° of face-on: the focal length is poorly fixed; take views tilted 20–45° about both axes"
        ));
    }
    let report = IntrinsicsReport {
        board: opts.board.name(),
        square_m: opts.board.square_m,
        model: match opts.model {
            LensModel::PlumbBob => "plumb_bob".into(),
            LensModel::Rational => "rational".into(),
        },
        rms_px: cal.rms_px,
        per_image: found
            .iter()
            .zip(&cal.per_view_rms_px)
            .map(|((d, _), r)| ImageRms {
                path: d.path.display().to_string(),
                rms_px: *r,
            })
            .collect(),
        board_not_found: detections
            .iter()
            .filter(|d| d.corners.is_none())
            .map(|d| d.path.display().to_string())
            .collect(),
        notes,
    };
    Ok(IntrinsicsCalibration {
        camera: cal.camera,
        report,
        cam_from_board: cal.cam_from_board,
    })
}
