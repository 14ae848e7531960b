//! Recorded multi-view RGB-D frames on disk.
//!
//! # Layout (written by `sim`, by converters, or by hand)
//! ```text
//! <rec>/rig.yaml                                 calib::Rig format
//! <rec>/recording.yaml                           optional: { frames: N, fps: 30.0, note: "..." }
//! <rec>/<cam_id>/color/<frame:06>.png|.jpg       colour image of the COLOUR camera
//! <rec>/<cam_id>/depth/<frame:06>.png            uint16 depth of the DEPTH camera (depth_units_per_m)
//! <rec>/<cam_id>/timestamps.txt                  optional: lines "<frame_index> <timestamp_s>"
//! <rec>/<cam_id>/masks/<frame:06>.png            optional part masks (canonical Part ids, colour pixels)
//! <rec>/ground_truth/<cam_id>/parts/<frame:06>.png
//! <rec>/ground_truth/<cam_id>/instances/<frame:06>.png
//! <rec>/ground_truth/<cam_id>/depth_parts/<frame:06>.png
//! <rec>/ground_truth/<cam_id>/depth_instances/<frame:06>.png
//! <rec>/ground_truth/frames/<frame:06>.json      {"frame":i,"persons":[{"id":k,"model":..,"params":{..},"joints":[[x,y,z],..]}]}
//! <rec>/ground_truth/frames/<frame:06>_bodies.npz   "vertices_<k>", "joints_<k>" (world frame)
//! <rec>/ground_truth/frames/<frame:06>_points.ply   world-frame labelled points the depth cameras saw
//! ```
//! Frame indices start at 0. The number of frames is `recording.yaml`'s `frames`, or else one
//! past the largest index found in any camera's `color/` or `depth/` folder.
//!
//! # CMU Panoptic Kinoptic extracts
//! A folder holding `kcalibration_<seq>.json` with `color_<k>.png` (or `.jpg`) / `depth_<k>.png` (k = sensor
//! index, zero-padded to five digits) is read as a one-frame recording: the rig comes from the
//! calibration ([`crate::calib::import::import_panoptic`]), camera k of the rig is sensor k of
//! the file. Indices may start at 0 or at 1 (detected from the files present).
//!
//! Missing or unreadable images are reported per camera and frame inside the [`FrameSet`]
//! (each view's `color`/`depth` is a `Result`); the other views go on.

use crate::body::npz::CheckedNpz;
use crate::calib::import::{import_panoptic, ImportError};
use crate::calib::{CalibError, Rig};
use crate::cloud::{LabelledCloud, PlyError};
use crate::cv::{self, ImageError};
use crate::geom::Point3;
use crate::image::{DepthImage, LabelImage, RgbImage};
use crate::limits::Limits;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `recording.yaml`: optional metadata.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordingInfo {
    /// Number of frame sets (indices 0..frames). Absent: counted from the files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<usize>,
    /// Nominal frame rate (frames per second).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl RecordingInfo {
    /// Parses and checks `recording.yaml` text (nesting depth before parsing, then `frames`
    /// within [`Limits::max_frames`] and a positive `fps`).
    pub fn from_yaml_str(text: &str, limits: &Limits) -> Result<RecordingInfo, String> {
        crate::limits::check_yaml_depth(text, limits.max_yaml_depth)?;
        let info: RecordingInfo = serde_norway::from_str(text).map_err(|e| e.to_string())?;
        if let Some(n) = info.frames {
            if n > limits.max_frames {
                return Err(format!("frames: {n} is over the limit of {} frames", limits.max_frames));
            }
        }
        if let Some(fps) = info.fps {
            if !(fps.is_finite() && fps > 0.0) {
                return Err(format!("fps must be positive, got {fps}"));
            }
        }
        Ok(info)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: not a recording: {message}")]
    NotARecording { path: PathBuf, message: String },
    #[error("{path}: its frames are messages of a stream (a ROS 2 bag), not image files")]
    NotFiles { path: PathBuf },
    #[error("{path}: cannot read: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Rig(#[from] CalibError),
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error("{path}: invalid recording.yaml: {message}")]
    Info { path: PathBuf, message: String },
    #[error("{path}: line {line}: {message}")]
    Timestamps { path: PathBuf, line: usize, message: String },
    #[error("camera '{camera}', frame {frame}: {source}")]
    Image { camera: String, frame: usize, source: ImageError },
    #[error("camera '{camera}', frame {frame}: no frame within {tolerance_s} s of t = {time_s} s")]
    NoFrameNearTime {
        camera: String,
        frame: usize,
        time_s: f64,
        tolerance_s: f64,
    },
    #[error("camera '{camera}': no timestamps.txt (needed for timestamp synchronisation)")]
    NoTimestamps { camera: String },
    #[error("frame {frame} is out of range (the recording has {num_frames} frame(s))")]
    FrameOutOfRange { frame: usize, num_frames: usize },
    #[error("camera index {camera_index} is out of range (the rig has {num_cameras} camera(s))")]
    CameraOutOfRange { camera_index: usize, num_cameras: usize },
    #[error("{path}: no ground truth here: {message}")]
    NoGroundTruth { path: PathBuf, message: String },
    #[error("{path}: invalid ground truth: {message}")]
    GroundTruth { path: PathBuf, message: String },
    #[error(transparent)]
    Ply(#[from] PlyError),
}

/// How frame sets are formed.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum SyncMode {
    /// All cameras' frame `i`.
    #[default]
    Index,
    /// Frame `i` of `reference_camera`, and for every other camera the frame whose timestamp is
    /// nearest to it, when within `tolerance_s`.
    Timestamp { reference_camera: usize, tolerance_s: f64 },
}

/// One camera's images of a frame set.
#[derive(Debug)]
pub struct ViewFrame {
    /// Index of the camera in the rig.
    pub camera_index: usize,
    /// The camera's own frame index used (differs from the set's index under timestamp sync).
    pub frame_index: usize,
    pub timestamp_s: Option<f64>,
    pub color: Result<RgbImage, RecordingError>,
    pub depth: Result<DepthImage, RecordingError>,
    /// Precomputed part masks, when the recording has them.
    pub masks: Option<LabelImage>,
    /// Set when a mask file exists but cannot be read.
    pub mask_error: Option<RecordingError>,
}

impl ViewFrame {
    /// True when both colour and depth were read.
    pub fn is_complete(&self) -> bool {
        self.color.is_ok() && self.depth.is_ok()
    }
    /// Problems of this view (empty when complete).
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if let Err(e) = &self.color {
            p.push(e.to_string());
        }
        if let Err(e) = &self.depth {
            p.push(e.to_string());
        }
        if let Some(e) = &self.mask_error {
            p.push(e.to_string());
        }
        p
    }
}

/// All cameras' images of one synchronised instant.
#[derive(Debug)]
pub struct FrameSet {
    pub index: usize,
    pub timestamp_s: Option<f64>,
    /// One entry per rig camera, in rig order.
    pub views: Vec<ViewFrame>,
}

impl FrameSet {
    /// Every problem of every view, one line each (camera and frame named).
    pub fn problems(&self) -> Vec<String> {
        self.views.iter().flat_map(|v| v.problems()).collect()
    }
}

/// Ground truth of one person in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GtPerson {
    pub id: u32,
    /// Body model name (e.g. "anny").
    pub model: String,
    /// SMPL-X-named parameter arrays as written (e.g. `betas`, `global_orient`, `body_pose`, `transl`).
    pub params: BTreeMap<String, serde_json::Value>,
    /// Joints from the JSON, world frame.
    pub joints: Vec<Point3>,
    /// Vertices from `<frame>_bodies.npz` (`vertices_<id>`), world frame, when present.
    pub vertices: Option<Vec<Point3>>,
    /// Joints from `<frame>_bodies.npz` (`joints_<id>`), when present.
    pub npz_joints: Option<Vec<Point3>>,
    /// Any other per-person fields of the JSON (e.g. the simulator's `girth_scale`, `pose_kind`).
    pub extra: BTreeMap<String, serde_json::Value>,
}

impl GtPerson {
    /// A parameter array flattened to numbers (row-major), or None when absent or not numeric.
    pub fn param_flat(&self, name: &str) -> Option<Vec<f64>> {
        fn flatten(v: &serde_json::Value, out: &mut Vec<f64>) -> bool {
            match v {
                serde_json::Value::Number(n) => n.as_f64().map(|x| out.push(x)).is_some(),
                serde_json::Value::Array(a) => a.iter().all(|x| flatten(x, out)),
                _ => false,
            }
        }
        let mut out = Vec::new();
        flatten(self.params.get(name)?, &mut out).then_some(out)
    }
}

/// Ground truth bodies of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GtFrame {
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub persons: Vec<GtPerson>,
}

#[derive(Deserialize)]
struct GtFrameJson {
    #[serde(default)]
    frame: Option<usize>,
    #[serde(default)]
    timestamp_s: Option<f64>,
    #[serde(default)]
    persons: Vec<GtPersonJson>,
}

#[derive(Deserialize)]
struct GtPersonJson {
    id: u32,
    #[serde(default)]
    model: String,
    #[serde(default)]
    params: BTreeMap<String, serde_json::Value>,
    #[serde(default)]
    joints: Vec<[f64; 3]>,
    #[serde(flatten)]
    extra: BTreeMap<String, serde_json::Value>,
}

/// Why a camera has no frame in a timestamp-synchronised set.
#[derive(Clone, Copy, Debug)]
enum Miss {
    NoTimestamps,
    NotNear { time_s: f64, tolerance_s: f64 },
}

#[derive(Clone, Debug)]
enum Layout {
    Native,
    /// Panoptic extract: per camera, the colour and depth file.
    Panoptic {
        color: Vec<PathBuf>,
        depth: Vec<PathBuf>,
    },
    /// Frames come from a stream (a ROS 2 bag), not from files.
    Stream,
}

/// An opened recording: the rig, the frame count and per-camera timestamps; images are read
/// on demand by [`Recording::frame`].
#[derive(Clone, Debug)]
pub struct Recording {
    root: PathBuf,
    rig: Rig,
    info: RecordingInfo,
    num_frames: usize,
    layout: Layout,
    /// Per camera: (frame index, timestamp) sorted by frame index, when timestamps.txt exists.
    timestamps: Vec<Option<Vec<(usize, f64)>>>,
    /// Limits the images and ground-truth files are read under.
    limits: Limits,
}

fn frame_name(i: usize) -> String {
    format!("{i:06}")
}

/// Largest frame index among files `<dir>/<digits>.<ext>`, with that file's path (digit runs
/// too long for an index count as the largest possible).
fn max_index_in(dir: &Path) -> Option<(usize, PathBuf)> {
    let rd = std::fs::read_dir(dir).ok()?;
    rd.filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name();
            let name = name.to_str()?;
            let (stem, _ext) = name.split_once('.')?;
            if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
                return None;
            }
            Some((stem.parse::<usize>().unwrap_or(usize::MAX), e.path()))
        })
        .max_by(|a, b| a.0.cmp(&b.0).then_with(|| b.1.cmp(&a.1)))
}

fn parse_timestamps(path: &Path) -> Result<Vec<(usize, f64)>, RecordingError> {
    let text = crate::limits::read_text_capped(path, Limits::DEFAULT.max_text_file_bytes).map_err(|source| RecordingError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |message: String| RecordingError::Timestamps {
            path: path.to_owned(),
            line: k + 1,
            message,
        };
        let mut it = line.split_whitespace();
        let (a, b) = match (it.next(), it.next(), it.next()) {
            (Some(a), Some(b), None) => (a, b),
            _ => return Err(bad(format!("expected '<frame_index> <timestamp_s>', got '{line}'"))),
        };
        let i: usize = a.parse().map_err(|_| bad(format!("bad frame index '{a}'")))?;
        let t: f64 = b.parse().map_err(|_| bad(format!("bad timestamp '{b}'")))?;
        if !t.is_finite() {
            return Err(bad(format!("timestamp '{b}' is not finite")));
        }
        out.push((i, t));
    }
    out.sort_by_key(|x| x.0);
    Ok(out)
}

/// Finds `<dir>/kcalibration_*.json` (the first in name order).
fn find_panoptic_calibration(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("kcalibration") && n.ends_with(".json"))
        })
        .collect();
    found.sort();
    found.into_iter().next()
}

impl Recording {
    /// Opens a recording folder (the layout above) or a Panoptic Kinoptic extract.
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        Self::open_with(path, &Limits::default())
    }

    /// [`Recording::open`] under explicit limits (e.g. a larger
    /// [`Limits::max_frames_without_info`] when the caller names the frames it wants).
    pub fn open_with(path: &Path, limits: &Limits) -> Result<Recording, RecordingError> {
        if !path.is_dir() {
            return Err(RecordingError::NotARecording {
                path: path.to_owned(),
                message: "not a folder".into(),
            });
        }
        let rig_path = path.join("rig.yaml");
        if rig_path.is_file() {
            return Self::open_native(path, Rig::load_with(&rig_path, limits)?, limits);
        }
        if let Some(calib) = find_panoptic_calibration(path) {
            return Self::open_panoptic(path, &calib, limits);
        }
        Err(RecordingError::NotARecording {
            path: path.to_owned(),
            message: "neither rig.yaml (bodyfuse recording) nor kcalibration_<seq>.json (Panoptic Kinoptic extract) is here".into(),
        })
    }

    fn open_native(path: &Path, rig: Rig, limits: &Limits) -> Result<Recording, RecordingError> {
        let info_path = path.join("recording.yaml");
        let info: RecordingInfo = if info_path.is_file() {
            let text = crate::limits::read_text_capped(&info_path, limits.max_text_file_bytes).map_err(|source| RecordingError::Io {
                path: info_path.clone(),
                source,
            })?;
            RecordingInfo::from_yaml_str(&text, limits).map_err(|message| RecordingError::Info {
                path: info_path.clone(),
                message,
            })?
        } else {
            RecordingInfo::default()
        };
        let mut timestamps = Vec::with_capacity(rig.cameras.len());
        for c in &rig.cameras {
            let p = path.join(&c.id).join("timestamps.txt");
            timestamps.push(if p.is_file() { Some(parse_timestamps(&p)?) } else { None });
        }
        let num_frames = match info.frames {
            Some(n) => n,
            None => {
                // (frame count, the file that sets it)
                let mut n: Option<(usize, PathBuf)> = None;
                for c in &rig.cameras {
                    for sub in ["color", "depth"] {
                        if let Some((m, file)) = max_index_in(&path.join(&c.id).join(sub)) {
                            if n.as_ref().is_none_or(|(k, _)| m >= *k) {
                                n = Some((m.saturating_add(1), file));
                            }
                        }
                    }
                }
                let Some((n, file)) = n else {
                    return Err(RecordingError::NotARecording {
                        path: path.to_owned(),
                        message: "no frames found in any <camera>/color or <camera>/depth folder (and no recording.yaml 'frames')".into(),
                    });
                };
                if n > limits.max_frames_without_info {
                    return Err(RecordingError::NotARecording {
                        path: file,
                        message: format!(
                            "this file name makes {n} frames, over the limit of {} without recording.yaml; remove the stray file or write recording.yaml with 'frames'",
                            limits.max_frames_without_info
                        ),
                    });
                }
                n
            }
        };
        Ok(Recording {
            root: path.to_owned(),
            rig,
            info,
            num_frames,
            layout: Layout::Native,
            timestamps,
            limits: *limits,
        })
    }

    fn open_panoptic(path: &Path, calib: &Path, limits: &Limits) -> Result<Recording, RecordingError> {
        let rig = import_panoptic(calib)?;
        let n = rig.cameras.len();
        let exists = |k: usize| {
            ["color_{k}.png", "color_{k}.jpg", "depth_{k}.png"]
                .iter()
                .any(|f| path.join(f.replace("{k}", &format!("{k:05}"))).is_file())
        };
        let offset = if exists(0) || !exists(1) { 0 } else { 1 };
        let color = (0..n)
            .map(|k| {
                let png = path.join(format!("color_{:05}.png", k + offset));
                let jpg = path.join(format!("color_{:05}.jpg", k + offset));
                if !png.is_file() && jpg.is_file() {
                    jpg
                } else {
                    png
                }
            })
            .collect();
        let depth = (0..n).map(|k| path.join(format!("depth_{:05}.png", k + offset))).collect();
        Ok(Recording {
            root: path.to_owned(),
            rig,
            info: RecordingInfo {
                frames: Some(1),
                fps: None,
                note: Some(format!("CMU Panoptic Kinoptic extract ({})", calib.display())),
            },
            num_frames: 1,
            layout: Layout::Panoptic { color, depth },
            timestamps: vec![None; n],
            limits: *limits,
        })
    }

    /// The same recording read under another rig with the same camera ids in the same order
    /// (e.g. checking an older calibration against the images); None when the ids differ.
    pub fn with_rig(mut self, rig: Rig) -> Option<Recording> {
        let same = rig.cameras.len() == self.rig.cameras.len() && rig.cameras.iter().zip(&self.rig.cameras).all(|(a, b)| a.id == b.id);
        same.then(|| {
            self.rig = rig;
            self
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn rig(&self) -> &Rig {
        &self.rig
    }
    pub fn info(&self) -> &RecordingInfo {
        &self.info
    }
    pub fn num_frames(&self) -> usize {
        self.num_frames
    }
    pub fn num_cameras(&self) -> usize {
        self.rig.cameras.len()
    }
    pub fn is_panoptic(&self) -> bool {
        matches!(self.layout, Layout::Panoptic { .. })
    }
    /// Per-camera timestamps `(frame_index, t_s)` sorted by frame index, when present.
    pub fn timestamps(&self, camera_index: usize) -> Option<&[(usize, f64)]> {
        self.timestamps.get(camera_index)?.as_deref()
    }

    fn camera_id(&self, camera_index: usize) -> Result<&str, RecordingError> {
        self.rig
            .cameras
            .get(camera_index)
            .map(|c| c.id.as_str())
            .ok_or(RecordingError::CameraOutOfRange {
                camera_index,
                num_cameras: self.rig.cameras.len(),
            })
    }

    /// Path of a camera's colour image of a frame (PNG, else JPG/JPEG when that exists).
    pub fn color_path(&self, camera_index: usize, frame: usize) -> Result<PathBuf, RecordingError> {
        let id = self.camera_id(camera_index)?;
        self.check_files()?;
        if let Layout::Panoptic { color, .. } = &self.layout {
            return Ok(color[camera_index].clone());
        }
        let dir = self.root.join(id).join("color");
        let png = dir.join(format!("{}.png", frame_name(frame)));
        if png.is_file() {
            return Ok(png);
        }
        for ext in ["jpg", "jpeg"] {
            let p = dir.join(format!("{}.{ext}", frame_name(frame)));
            if p.is_file() {
                return Ok(p);
            }
        }
        Ok(png)
    }

    /// Path of a camera's depth image of a frame.
    pub fn depth_path(&self, camera_index: usize, frame: usize) -> Result<PathBuf, RecordingError> {
        let id = self.camera_id(camera_index)?;
        self.check_files()?;
        if let Layout::Panoptic { depth, .. } = &self.layout {
            return Ok(depth[camera_index].clone());
        }
        Ok(self.root.join(id).join("depth").join(format!("{}.png", frame_name(frame))))
    }

    fn check_files(&self) -> Result<(), RecordingError> {
        match self.layout {
            Layout::Stream => Err(RecordingError::NotFiles { path: self.root.clone() }),
            _ => Ok(()),
        }
    }

    /// A recording whose frame sets come from a stream (a ROS 2 bag, [`crate::bag`]): its rig,
    /// frame count and rate; reading its frames as files is an error.
    pub fn stream(root: &Path, rig: Rig, num_frames: usize, fps: f64) -> Recording {
        let n = rig.cameras.len();
        Recording {
            root: root.to_owned(),
            rig,
            info: RecordingInfo {
                frames: Some(num_frames),
                fps: Some(fps),
                note: Some("a ROS 2 bag".into()),
            },
            num_frames,
            layout: Layout::Stream,
            timestamps: vec![None; n],
            limits: Limits::DEFAULT,
        }
    }

    /// One camera's images of frame `frame` (no other camera is read).
    pub fn read_camera_frame(&self, camera_index: usize, frame: usize) -> Result<ViewFrame, RecordingError> {
        self.camera_id(camera_index)?;
        self.check_files()?;
        if frame >= self.num_frames {
            return Err(RecordingError::FrameOutOfRange {
                frame,
                num_frames: self.num_frames,
            });
        }
        Ok(self.read_view(camera_index, frame))
    }

    /// The recording's timestamp of a camera's frame (timestamps.txt), if it has one.
    pub fn timestamp_of(&self, camera_index: usize, frame: usize) -> Option<f64> {
        let ts = self.timestamps(camera_index)?;
        ts.binary_search_by_key(&frame, |x| x.0).ok().map(|k| ts[k].1)
    }

    /// The frame set of all cameras' frame `index`.
    pub fn frame(&self, index: usize) -> Result<FrameSet, RecordingError> {
        self.frame_synced(index, SyncMode::Index)
    }

    /// The frame set `index` under a synchronisation mode (see [`SyncMode`]). Per-view read
    /// failures are inside the views; an out-of-range index or a bad mode is an error.
    pub fn frame_synced(&self, index: usize, mode: SyncMode) -> Result<FrameSet, RecordingError> {
        if index >= self.num_frames {
            return Err(RecordingError::FrameOutOfRange {
                frame: index,
                num_frames: self.num_frames,
            });
        }
        let n = self.rig.cameras.len();
        // Per camera: which frame index to read, or why none.
        let (timestamp_s, picks): (Option<f64>, Vec<Result<usize, Miss>>) = match mode {
            SyncMode::Index => ((0..n).find_map(|c| self.timestamp_of(c, index)), vec![Ok(index); n]),
            SyncMode::Timestamp {
                reference_camera,
                tolerance_s,
            } => {
                let ref_id = self.camera_id(reference_camera)?.to_owned();
                let Some(t) = self.timestamp_of(reference_camera, index) else {
                    return Err(RecordingError::NoTimestamps { camera: ref_id });
                };
                let picks = (0..n)
                    .map(|c| {
                        if c == reference_camera {
                            return Ok(index);
                        }
                        let ts = self.timestamps(c).ok_or(Miss::NoTimestamps)?;
                        let best = ts.iter().min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()));
                        match best {
                            Some(&(i, tb)) if (tb - t).abs() <= tolerance_s => Ok(i),
                            _ => Err(Miss::NotNear { time_s: t, tolerance_s }),
                        }
                    })
                    .collect();
                (Some(t), picks)
            }
        };
        let views = picks
            .into_par_iter()
            .enumerate()
            .map(|(c, pick)| match pick {
                Ok(fi) => self.read_view(c, fi),
                Err(m) => {
                    let err = || {
                        let camera = self.rig.cameras[c].id.clone();
                        match m {
                            Miss::NoTimestamps => RecordingError::NoTimestamps { camera },
                            Miss::NotNear { time_s, tolerance_s } => RecordingError::NoFrameNearTime {
                                camera,
                                frame: index,
                                time_s,
                                tolerance_s,
                            },
                        }
                    };
                    ViewFrame {
                        camera_index: c,
                        frame_index: index,
                        timestamp_s: None,
                        color: Err(err()),
                        depth: Err(err()),
                        masks: None,
                        mask_error: None,
                    }
                }
            })
            .collect();
        Ok(FrameSet { index, timestamp_s, views })
    }

    fn read_view(&self, c: usize, fi: usize) -> ViewFrame {
        let id = self.rig.cameras[c].id.clone();
        let img_err = |source: ImageError| RecordingError::Image {
            camera: id.clone(),
            frame: fi,
            source,
        };
        let color = self
            .color_path(c, fi)
            .and_then(|p| cv::read_rgb_with(&p, &self.limits).map_err(img_err));
        let depth = self
            .depth_path(c, fi)
            .and_then(|p| cv::read_depth_with(&p, &self.limits).map_err(img_err));
        let (mut masks, mut mask_error) = (None, None);
        if let Layout::Native = self.layout {
            let mp = self.root.join(&id).join("masks").join(format!("{}.png", frame_name(fi)));
            if mp.is_file() {
                match cv::read_labels_with(&mp, &self.limits) {
                    Ok(m) => masks = Some(m),
                    Err(e) => mask_error = Some(img_err(e)),
                }
            }
        }
        ViewFrame {
            camera_index: c,
            frame_index: fi,
            timestamp_s: self.timestamp_of(c, fi),
            color,
            depth,
            masks,
            mask_error,
        }
    }

    /// Reads one camera's colour image of a frame.
    pub fn read_color(&self, camera_index: usize, frame: usize) -> Result<RgbImage, RecordingError> {
        let id = self.camera_id(camera_index)?.to_owned();
        cv::read_rgb_with(&self.color_path(camera_index, frame)?, &self.limits).map_err(|source| RecordingError::Image {
            camera: id,
            frame,
            source,
        })
    }

    /// Reads one camera's depth image of a frame.
    pub fn read_depth(&self, camera_index: usize, frame: usize) -> Result<DepthImage, RecordingError> {
        let id = self.camera_id(camera_index)?.to_owned();
        cv::read_depth_with(&self.depth_path(camera_index, frame)?, &self.limits).map_err(|source| RecordingError::Image {
            camera: id,
            frame,
            source,
        })
    }

    // ---- ground truth ----

    fn gt_dir(&self) -> PathBuf {
        self.root.join("ground_truth")
    }

    /// True when the recording has a `ground_truth/` folder.
    pub fn has_ground_truth(&self) -> bool {
        self.gt_dir().is_dir()
    }

    fn gt_image(&self, camera_index: usize, kind: &str, frame: usize) -> Result<LabelImage, RecordingError> {
        let id = self.camera_id(camera_index)?.to_owned();
        let p = self.gt_dir().join(&id).join(kind).join(format!("{}.png", frame_name(frame)));
        cv::read_labels_with(&p, &self.limits).map_err(|source| RecordingError::Image { camera: id, frame, source })
    }

    /// Ground-truth canonical part ids in the colour camera's pixels (0 = not a person).
    pub fn gt_parts(&self, camera_index: usize, frame: usize) -> Result<LabelImage, RecordingError> {
        self.gt_image(camera_index, "parts", frame)
    }
    /// Ground-truth person instances in the colour camera's pixels (0 = none, k+1 = person k).
    pub fn gt_instances(&self, camera_index: usize, frame: usize) -> Result<LabelImage, RecordingError> {
        self.gt_image(camera_index, "instances", frame)
    }
    /// Ground-truth part ids in the depth camera's pixels.
    pub fn gt_depth_parts(&self, camera_index: usize, frame: usize) -> Result<LabelImage, RecordingError> {
        self.gt_image(camera_index, "depth_parts", frame)
    }
    /// Ground-truth person instances in the depth camera's pixels.
    pub fn gt_depth_instances(&self, camera_index: usize, frame: usize) -> Result<LabelImage, RecordingError> {
        self.gt_image(camera_index, "depth_instances", frame)
    }

    /// Ground-truth labelled world points of a frame (`<frame>_points.ply`).
    pub fn gt_points(&self, frame: usize) -> Result<LabelledCloud, RecordingError> {
        let p = self.gt_dir().join("frames").join(format!("{}_points.ply", frame_name(frame)));
        if !p.is_file() {
            return Err(RecordingError::NoGroundTruth {
                path: p,
                message: "file not found".into(),
            });
        }
        Ok(LabelledCloud::read_ply(&p)?)
    }

    /// Ground-truth bodies of a frame: the JSON, plus vertices/joints from the NPZ when present.
    pub fn gt_bodies(&self, frame: usize) -> Result<GtFrame, RecordingError> {
        let dir = self.gt_dir().join("frames");
        let jp = dir.join(format!("{}.json", frame_name(frame)));
        if !jp.is_file() {
            return Err(RecordingError::NoGroundTruth {
                path: jp,
                message: "file not found".into(),
            });
        }
        let text = crate::limits::read_text_capped(&jp, self.limits.max_text_file_bytes)
            .map_err(|source| RecordingError::Io { path: jp.clone(), source })?;
        let j: GtFrameJson = serde_json::from_str(&text).map_err(|e| RecordingError::GroundTruth {
            path: jp.clone(),
            message: e.to_string(),
        })?;
        if let Some(f) = j.frame {
            if f != frame {
                return Err(RecordingError::GroundTruth {
                    path: jp,
                    message: format!("'frame' is {f}, expected {frame}"),
                });
            }
        }
        let np = dir.join(format!("{}_bodies.npz", frame_name(frame)));
        let mut npz = if np.is_file() {
            let f = std::fs::File::open(&np).map_err(|source| RecordingError::Io { path: np.clone(), source })?;
            Some(
                CheckedNpz::new(std::io::BufReader::new(f), &self.limits)
                    .map_err(|message| RecordingError::GroundTruth { path: np.clone(), message })?,
            )
        } else {
            None
        };
        let mut persons = Vec::with_capacity(j.persons.len());
        for p in j.persons {
            let (mut vertices, mut npz_joints) = (None, None);
            if let Some(z) = npz.as_mut() {
                vertices = read_points_npz(z, &format!("vertices_{}", p.id), &np)?;
                npz_joints = read_points_npz(z, &format!("joints_{}", p.id), &np)?;
            }
            persons.push(GtPerson {
                id: p.id,
                model: p.model,
                params: p.params,
                joints: p.joints.iter().map(|q| Point3::new(q[0], q[1], q[2])).collect(),
                vertices,
                npz_joints,
                extra: p.extra,
            });
        }
        Ok(GtFrame {
            frame,
            timestamp_s: j.timestamp_s,
            persons,
        })
    }
}

/// Reads an N×3 array (any float or integer dtype) from an NPZ; None when the name is absent.
fn read_points_npz<R: std::io::Read + std::io::Seek>(
    z: &mut CheckedNpz<R>,
    name: &str,
    path: &Path,
) -> Result<Option<Vec<Point3>>, RecordingError> {
    if !z.has(name) {
        return Ok(None);
    }
    let bad = |m: String| RecordingError::GroundTruth {
        path: path.to_owned(),
        message: format!("array '{name}': {m}"),
    };
    let a = z.read_f64(name).map_err(bad)?;
    if a.ndim() != 2 || a.shape()[1] != 3 {
        return Err(bad(format!("expected N×3, got shape {:?}", a.shape())));
    }
    let flat: Vec<f64> = a.iter().copied().collect();
    Ok(Some(flat.chunks_exact(3).map(|r| Point3::new(r[0], r[1], r[2])).collect()))
}
