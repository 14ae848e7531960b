//! Calibration from recordings on disk: the board recording for `calib extrinsics` and the
//! people/background recording for the drift check of `calib check --recording`.
//!
//! A board recording is the native recording layout without the poses: `<dir>/<cam>/color/<frame>.png|.jpg`
//! (and optionally `<dir>/<cam>/depth/<frame>.png`), the cameras being the folders with a
//! `color/` folder. Intrinsics come from `--intrinsics <dir>` (`<dir>/<cam>.yaml`, as
//! `calib intrinsics` writes), else from `<dir>/rig.yaml` when there is one, else each camera is
//! calibrated from its own board views.

use super::board::Board;
use super::drift::{check_against_reference, check_drift, DriftOptions, DriftReport, MovedCamera, ReferencedCamera};
use super::extrinsics::{
    calibrate_extrinsics, depth_plane_offset, Extrinsics, ExtrinsicsError, ExtrinsicsOptions, NetworkCamera, Observation,
};
use super::icp::{surface_from_depth, SurfaceCloud};
use super::intrinsics::{calibrate_intrinsics, ImageDetection, IntrinsicsError, IntrinsicsFile, IntrinsicsOptions};
use super::rig::{CalibError, RgbdCamera, Rig};
use crate::cv::calib::{detect_chessboard, solve_pnp, CvCalibError, LensModel};
use crate::cv::ImageError;
use crate::image::DepthImage;
use crate::recording::{Recording, RecordingError};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Errors of calibrating from a recording; each names the camera (and frame or file).
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error("{path}: no camera folders with a color/ folder of <frame>.png|.jpg images")]
    NoCameras { path: PathBuf },
    #[error("{path}: no frames selected for the static background")]
    NoFrames { path: PathBuf },
    #[error(transparent)]
    Rig(CalibError),
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("camera '{camera}': no intrinsics file {path} (write it with `bodyfuse calib intrinsics --out {path}`)")]
    MissingIntrinsics { camera: String, path: PathBuf },
    #[error("camera '{camera}': {source}")]
    Intrinsics { camera: String, source: CalibError },
    #[error("camera '{camera}': no intrinsics given and its own board views do not calibrate it: {source}")]
    SelfCalibration { camera: String, source: IntrinsicsError },
    #[error("camera '{camera}', frame {frame}: {source}")]
    Image { camera: String, frame: usize, source: ImageError },
    #[error("camera '{camera}', frame {frame}: {source}")]
    Cv {
        camera: String,
        frame: usize,
        source: CvCalibError,
    },
    #[error("{path}: the reference recording has no camera '{camera}' (it has: {cameras:?})")]
    NoReferenceCamera {
        path: PathBuf,
        camera: String,
        cameras: Vec<String>,
    },
    #[error("reference camera '{camera}' is not in the recording (cameras: {cameras:?})")]
    UnknownReference { camera: String, cameras: Vec<String> },
    #[error(transparent)]
    Extrinsics(#[from] ExtrinsicsError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// Frame index -> image path for one camera's folder (`<digits>.<ext>`).
fn frames_in(dir: &Path, exts: &[&str]) -> BTreeMap<usize, PathBuf> {
    let mut out = BTreeMap::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some((stem, ext)) = name.split_once('.') else { continue };
            if !stem.is_empty() && stem.bytes().all(|b| b.is_ascii_digit()) && exts.contains(&ext.to_ascii_lowercase().as_str()) {
                if let Ok(i) = stem.parse::<usize>() {
                    out.insert(i, e.path());
                }
            }
        }
    }
    out
}

/// One camera of a board recording.
#[derive(Clone, Debug)]
pub struct BoardCamera {
    pub id: String,
    pub color: BTreeMap<usize, PathBuf>,
    pub depth: BTreeMap<usize, PathBuf>,
}

/// Lists the cameras (sorted by id) of a board recording.
pub fn board_cameras(dir: &Path) -> Result<Vec<BoardCamera>, NetworkError> {
    let rd = std::fs::read_dir(dir).map_err(|source| NetworkError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut out: Vec<BoardCamera> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("color").is_dir())
        .filter_map(|e| {
            let id = e.file_name().to_string_lossy().into_owned();
            let color = frames_in(&e.path().join("color"), &["png", "jpg", "jpeg"]);
            (!color.is_empty()).then(|| BoardCamera {
                depth: frames_in(&e.path().join("depth"), &["png"]),
                id,
                color,
            })
        })
        .collect();
    out.sort_by(|a, b| a.id.cmp(&b.id));
    if out.is_empty() {
        return Err(NetworkError::NoCameras { path: dir.to_owned() });
    }
    Ok(out)
}

/// Settings of [`calibrate_network`].
#[derive(Clone, Debug)]
pub struct NetworkOptions {
    pub board: Board,
    /// Folder of `<cam>.yaml` intrinsics files.
    pub intrinsics_dir: Option<PathBuf>,
    /// Reference camera id (default: the first in name order).
    pub reference: Option<String>,
    pub extrinsics: ExtrinsicsOptions,
}

/// Depth against colour for one camera.
#[derive(Clone, Debug)]
pub struct CameraDepthOffset {
    pub id: String,
    /// Median over the views of each view's median offset, millimetres (positive: depth reads nearer).
    pub median_mm: f64,
    pub views: usize,
}

/// The calibrated rig and the reports.
#[derive(Clone, Debug)]
pub struct NetworkCalibration {
    pub rig: Rig,
    pub extrinsics: Extrinsics,
    pub depth_offsets: Vec<CameraDepthOffset>,
    /// Where the intrinsics came from.
    pub intrinsics_source: String,
    /// (camera, frame) where the board was not found.
    pub not_found: Vec<(String, usize)>,
}

/// Detections per camera: frame -> corners (None: not found).
type Detections = Vec<BTreeMap<usize, Option<super::board::BoardCorners>>>;

fn detect_all(cams: &[BoardCamera], board: &Board) -> Result<Detections, NetworkError> {
    cams.iter()
        .map(|c| {
            c.color
                .iter()
                .map(|(&f, path)| {
                    let img = crate::cv::read_rgb(path).map_err(|source| NetworkError::Image {
                        camera: c.id.clone(),
                        frame: f,
                        source,
                    })?;
                    let det = detect_chessboard(&img, board).map_err(|source| NetworkError::Cv {
                        camera: c.id.clone(),
                        frame: f,
                        source,
                    })?;
                    Ok((f, det))
                })
                .collect()
        })
        .collect()
}

fn image_size(path: &Path) -> Option<(u32, u32)> {
    let bytes = std::fs::read(path).ok()?;
    crate::cv::image_header(&bytes).ok().map(|h| (h.width, h.height))
}

/// The RGB-D cameras (intrinsics, depth) of the recording, and where they came from.
fn load_intrinsics(
    dir: &Path,
    cams: &[BoardCamera],
    dets: &Detections,
    opts: &NetworkOptions,
) -> Result<(Vec<RgbdCamera>, String), NetworkError> {
    if let Some(idir) = &opts.intrinsics_dir {
        let mut out = Vec::new();
        for c in cams {
            let path = idir.join(format!("{}.yaml", c.id));
            if !path.is_file() {
                return Err(NetworkError::MissingIntrinsics {
                    camera: c.id.clone(),
                    path,
                });
            }
            let (_, mut cam) = IntrinsicsFile::load(&path).map_err(|source| NetworkError::Intrinsics {
                camera: c.id.clone(),
                source,
            })?;
            cam.id = c.id.clone();
            out.push(cam);
        }
        return Ok((out, format!("{}", idir.display())));
    }
    let rig_path = dir.join("rig.yaml");
    if rig_path.is_file() {
        let rig = Rig::load(&rig_path).map_err(NetworkError::Rig)?;
        let mut out = Vec::new();
        for c in cams {
            let cam = rig.camera(&c.id).cloned().ok_or_else(|| NetworkError::MissingIntrinsics {
                camera: c.id.clone(),
                path: rig_path.clone(),
            })?;
            out.push(cam);
        }
        return Ok((out, format!("{} (poses ignored)", rig_path.display())));
    }
    let mut out = Vec::new();
    for (c, d) in cams.iter().zip(dets) {
        let detections: Vec<ImageDetection> = d
            .iter()
            .map(|(f, corners)| ImageDetection {
                path: c.color[f].clone(),
                corners: corners.clone(),
            })
            .collect();
        let (w, h) = c.color.values().next().and_then(|p| image_size(p)).unwrap_or((0, 0));
        let iopts = IntrinsicsOptions {
            board: opts.board,
            model: LensModel::PlumbBob,
            min_images: 6,
        };
        let cal = calibrate_intrinsics(&detections, w, h, &iopts).map_err(|source| NetworkError::SelfCalibration {
            camera: c.id.clone(),
            source,
        })?;
        out.push(IntrinsicsFile::new(&c.id, &cal.camera, None).camera);
    }
    let rig = super::rig::RigSpec {
        world_frame: None,
        world_up: None,
        cameras: out,
    }
    .validate(dir)
    .map_err(NetworkError::Rig)?;
    Ok((rig.cameras, "each camera's own board views".into()))
}

/// `bodyfuse calib extrinsics`: detects the board in every image, solves each view's pose,
/// calibrates the network, and measures each RGB-D camera's depth against its colour pose.
pub fn calibrate_network(dir: &Path, opts: &NetworkOptions) -> Result<NetworkCalibration, NetworkError> {
    let cams = board_cameras(dir)?;
    let dets = detect_all(&cams, &opts.board)?;
    let (rgbd, intrinsics_source) = load_intrinsics(dir, &cams, &dets, opts)?;
    let mut observations = Vec::new();
    let mut not_found = Vec::new();
    for (ci, (c, d)) in cams.iter().zip(&dets).enumerate() {
        for (&f, corners) in d {
            let Some(corners) = corners else {
                not_found.push((c.id.clone(), f));
                continue;
            };
            let pose = solve_pnp(&opts.board, corners, &rgbd[ci].color).map_err(|source| NetworkError::Cv {
                camera: c.id.clone(),
                frame: f,
                source,
            })?;
            observations.push(Observation {
                camera: ci,
                frame: f,
                corners: corners.clone(),
                cam_from_board: pose,
            });
        }
    }
    let mut eopts = opts.extrinsics.clone();
    if let Some(r) = &opts.reference {
        eopts.reference = cams.iter().position(|c| &c.id == r).ok_or_else(|| NetworkError::UnknownReference {
            camera: r.clone(),
            cameras: cams.iter().map(|c| c.id.clone()).collect(),
        })?;
    }
    let network: Vec<NetworkCamera> = rgbd
        .iter()
        .map(|c| NetworkCamera {
            id: c.id.clone(),
            intrinsics: c.color.clone(),
        })
        .collect();
    let extrinsics = calibrate_extrinsics(&opts.board, &network, &observations, &eopts)?;
    let mut cameras = rgbd;
    for (c, pose) in cameras.iter_mut().zip(&extrinsics.world_from_cam) {
        c.world_from_color = *pose;
    }
    let (world_frame, world_up) = match eopts.world {
        super::extrinsics::WorldFrame::ReferenceCamera => (
            format!(
                "optical frame of camera '{}' (x right, y down, z forward)",
                cameras[eopts.reference].id
            ),
            [0.0, -1.0, 0.0],
        ),
        super::extrinsics::WorldFrame::FloorBoard { frame } => (
            format!("calibration board on the floor in frame {frame}: origin at its first inner corner, z up"),
            [0.0, 0.0, 1.0],
        ),
    };
    let rig = Rig {
        world_frame: Some(world_frame),
        world_up,
        cameras,
    };
    let depth_offsets = depth_offsets(&cams, &rig, &extrinsics, &opts.board)?;
    Ok(NetworkCalibration {
        rig,
        extrinsics,
        depth_offsets,
        intrinsics_source,
        not_found,
    })
}

fn depth_offsets(cams: &[BoardCamera], rig: &Rig, ext: &Extrinsics, board: &Board) -> Result<Vec<CameraDepthOffset>, NetworkError> {
    let mut out = Vec::new();
    for (c, cam) in cams.iter().zip(&rig.cameras) {
        let mut per_view = Vec::new();
        for (f, world_from_board) in &ext.world_from_board {
            let Some(path) = c.depth.get(f) else { continue };
            // Only the views of this camera that the adjustment used.
            if !ext.used.iter().any(|(id, fr)| id == &c.id && fr == f) {
                continue;
            }
            let depth: DepthImage = crate::cv::read_depth(path).map_err(|source| NetworkError::Image {
                camera: c.id.clone(),
                frame: *f,
                source,
            })?;
            let color_from_board = cam.world_from_color.inverse() * world_from_board;
            if let Some(o) = depth_plane_offset(&depth, cam, &color_from_board, board) {
                per_view.push(o.median_mm);
            }
        }
        if !per_view.is_empty() {
            per_view.sort_by(|a, b| a.total_cmp(b));
            out.push(CameraDepthOffset {
                id: c.id.clone(),
                median_mm: per_view[per_view.len() / 2],
                views: per_view.len(),
            });
        }
    }
    Ok(out)
}

/// Settings of [`recording_drift`].
#[derive(Clone, Debug)]
pub struct RecordingDriftOptions {
    /// Frames whose per-pixel farthest depth makes the static background (people who move are removed).
    pub frames: Vec<usize>,
    /// The same for the reference recording of [`reference_drift`] (empty: all its frames).
    pub reference_frames: Vec<usize>,
    /// Keep every k-th depth pixel.
    pub stride: u32,
    pub max_depth_m: f64,
    pub drift: DriftOptions,
}

impl Default for RecordingDriftOptions {
    fn default() -> Self {
        RecordingDriftOptions {
            frames: Vec::new(),
            reference_frames: Vec::new(),
            stride: 3,
            max_depth_m: 6.0,
            drift: DriftOptions::default(),
        }
    }
}

/// One camera's static background: per pixel the median of the valid depths over the frames
/// (people who move drop out and the depth noise averages down), people masked out with the
/// recording's ground-truth depth instances where it has them; a pixel valid in fewer than half
/// the frames is left out.
pub fn static_background(rec: &Recording, camera: usize, frames: &[usize]) -> Result<DepthImage, NetworkError> {
    let mut stack: Vec<DepthImage> = Vec::with_capacity(frames.len());
    for &f in frames {
        let mut d = rec.read_depth(camera, f)?;
        if rec.has_ground_truth() {
            if let Ok(inst) = rec.gt_depth_instances(camera, f) {
                if inst.width == d.width && inst.height == d.height {
                    mask_dilated(&mut d, &inst, 3);
                }
            }
        }
        if stack.first().is_some_and(|s| (s.width, s.height) != (d.width, d.height)) {
            continue;
        }
        stack.push(d);
    }
    let Some(first) = stack.first() else {
        return Err(NetworkError::NoFrames {
            path: rec.root().to_owned(),
        });
    };
    let mut out = DepthImage::new(first.width, first.height, 1);
    let mut vals = Vec::with_capacity(stack.len());
    for (i, px) in out.data.iter_mut().enumerate() {
        vals.clear();
        vals.extend(stack.iter().map(|d| d.data[i]).filter(|&z| z != 0));
        if 2 * vals.len() >= stack.len() && !vals.is_empty() {
            vals.sort_unstable();
            *px = vals[vals.len() / 2];
        }
    }
    Ok(out)
}

/// Clears the depth of every pixel within `radius` pixels of a non-zero mask pixel (a person and
/// the flying pixels along their outline).
fn mask_dilated(depth: &mut DepthImage, mask: &crate::image::LabelImage, radius: i64) {
    let (w, h) = (mask.width as i64, mask.height as i64);
    let mut clear = vec![false; depth.data.len()];
    for v in 0..h {
        for u in 0..w {
            if mask.get(u as u32, v as u32) == 0 {
                continue;
            }
            for dv in -radius..=radius {
                for du in -radius..=radius {
                    let (x, y) = (u + du, v + dv);
                    if x >= 0 && y >= 0 && x < w && y < h {
                        clear[(y * w + x) as usize] = true;
                    }
                }
            }
        }
    }
    for (z, c) in depth.data.iter_mut().zip(clear) {
        if c {
            *z = 0;
        }
    }
}

/// The drift check on a recording under its own rig.
pub fn recording_drift(rec: &Recording, opts: &RecordingDriftOptions) -> Result<(DriftReport, Vec<SurfaceCloud>), NetworkError> {
    let rig = rec.rig();
    let clouds = background_clouds(rec, &opts.frames, opts, true)?;
    let ids: Vec<String> = rig.cameras.iter().map(|c| c.id.clone()).collect();
    let poses: Vec<_> = rig.cameras.iter().map(|c| c.world_from_color).collect();
    Ok((check_drift(&ids, &poses, &clouds, &opts.drift), clouds))
}

/// Each camera's static background as a surface cloud in its depth frame (`world: false`) or
/// in the world under the recording's rig (`world: true`).
fn background_clouds(
    rec: &Recording,
    frames: &[usize],
    opts: &RecordingDriftOptions,
    world: bool,
) -> Result<Vec<SurfaceCloud>, NetworkError> {
    let frames: Vec<usize> = if frames.is_empty() {
        (0..rec.num_frames()).collect()
    } else {
        frames.to_vec()
    };
    let mut clouds = Vec::new();
    for (c, cam) in rec.rig().cameras.iter().enumerate() {
        let bg = static_background(rec, c, &frames)?;
        let pose = if world {
            cam.world_from_depth()
        } else {
            crate::geom::Isometry3::identity()
        };
        clouds.push(surface_from_depth(&bg, cam, &pose, opts.stride, opts.max_depth_m, |_, _| true));
    }
    Ok(clouds)
}

/// The drift check of `calib check --recording <now> --reference <reference>`: every camera of
/// `now` (under its rig) aligned with the same camera's background in `reference`, a recording
/// of the same room captured when the rig was calibrated (its `rig.yaml` the rig of that time).
/// One entry per camera of `now`'s rig.
pub fn reference_drift(
    now: &Recording,
    reference: &Recording,
    opts: &RecordingDriftOptions,
) -> Result<Vec<Option<MovedCamera>>, NetworkError> {
    let ref_rig = reference.rig();
    let ref_ids: Vec<String> = ref_rig.cameras.iter().map(|c| c.id.clone()).collect();
    let ref_clouds = background_clouds(reference, &opts.reference_frames, opts, false)?;
    let (mut matched, mut cameras) = (Vec::new(), Vec::new());
    for cam in &now.rig().cameras {
        let k = ref_ids
            .iter()
            .position(|id| id == &cam.id)
            .ok_or_else(|| NetworkError::NoReferenceCamera {
                path: reference.root().to_owned(),
                camera: cam.id.clone(),
                cameras: ref_ids.clone(),
            })?;
        matched.push(ref_clouds[k].clone());
        cameras.push(ReferencedCamera {
            camera: cam,
            at_reference: &ref_rig.cameras[k],
        });
    }
    let now_clouds = background_clouds(now, &opts.frames, opts, false)?;
    Ok(check_against_reference(&cameras, &now_clouds, &matched, &opts.drift))
}
