//! The per-frame job as a library object, split where a network splits it:
//!
//! ```text
//! FrameInput ─┬─ CameraStage 0: colour → Parser + Detector → back-projection → Algorithm 1 ─→ ViewResult ─┐
//!             ├─ CameraStage 1: …                                                          ─→ ViewResult ─┼─ FusionStage: fuse → track → fit → refine ─→ FrameResult
//!             └─ CameraStage n: …                                                          ─→ ViewResult ─┘
//! ```
//!
//! - [`camera::CameraStage`] (one per camera) needs only its camera's calibration, the parser
//!   and the detector; its [`camera::ViewResult`] is self-contained and serialisable.
//! - [`fusion::FusionStage`] needs the rig and the body model; it keeps the tracks
//!   ([`track::Tracker`]) from one frame set to the next.
//! - [`Pipeline`] composes them: [`Pipeline::step`] runs the cameras in parallel (rayon), then
//!   the fusion stage. [`crate::service`] runs the two halves on different threads so that the
//!   cameras of frame set t+1 are parsed while frame set t is fitted.
//!
//! Ground truth enters only through the parser / detector and the frame source: a
//! [`source::RecordingSource`] asked for it supplies the recording's ground-truth part and
//! instance masks with each view, which [`crate::parse::MaskParser`] and
//! [`crate::parse::InstanceBoxDetector`] read. Every data problem becomes a note in the
//! [`FrameReport`]; only a bad configuration is an error.

pub mod camera;
pub mod fusion;
pub mod prior;
pub mod source;
pub mod track;

pub use camera::{CameraConfig, CameraInput, CameraNote, CameraOutput, CameraStage, CameraTimes, ViewImages, ViewResult};
pub use fusion::{FitStage, FusionStage};
pub use prior::{PriorConfig, PriorStats};
pub use source::{RecordingSource, TruthInputs};
pub use track::{TrackConfig, TrackId, Tracker};

use crate::calib::Rig;
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::depth_edges::DepthEdgeConfig;
use crate::fit::{FitError, FitResult, FrameFit};
use crate::fuse::{FuseConfig, FuseError, FusionOutput, FusionStats};
use crate::parse::{Detector, Parser, ParsingConfig};
use crate::project::DepthLimits;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Pipeline settings (the `run.yaml` file; see `examples/run.yaml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Depth accepted by back-projection.
    pub depth_limits: DepthLimits,
    /// Depth pixels at depth discontinuities (flying / mixed pixels) dropped before
    /// back-projection ([`crate::depth_edges`]).
    pub depth_edges: DepthEdgeConfig,
    /// Whole-frame or per-person (top-down) parsing ([`crate::parse::crops`]).
    pub parsing: ParsingConfig,
    /// Detections scoring below this are ignored.
    pub min_detection_score: f32,
    /// Multi-view fusion.
    pub fusion: FuseConfig,
    /// Tracking persons across frame sets.
    pub tracking: TrackConfig,
    /// Relabel the fused cloud from the fitted bodies (when the fit runs).
    pub refine_labels: bool,
    /// Voxel edge for the background part of the written scene cloud; 0 = full resolution.
    pub scene_voxel_size_m: f64,
    /// The tracked bodies (previous frame set's trusted fits) as a prior on the parser's labels.
    pub prior: PriorConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            depth_limits: DepthLimits::default(),
            depth_edges: DepthEdgeConfig::default(),
            parsing: ParsingConfig::default(),
            min_detection_score: 0.3,
            fusion: FuseConfig::default(),
            tracking: TrackConfig::default(),
            refine_labels: true,
            scene_voxel_size_m: 0.02,
            prior: PriorConfig::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("pipeline config field `{field}`: {message}")]
    Config { field: &'static str, message: String },
    #[error("pipeline config is not valid YAML for this format: {message}")]
    Parse { message: String },
    #[error(transparent)]
    Fuse(#[from] FuseError),
    #[error(transparent)]
    Fit(#[from] FitError),
}

impl PipelineConfig {
    pub fn validate(&self) -> Result<(), PipelineError> {
        let l = &self.depth_limits;
        if !(l.min_depth_m.is_finite() && l.max_depth_m.is_finite() && l.min_depth_m >= 0.0 && l.max_depth_m > l.min_depth_m) {
            return Err(PipelineError::Config {
                field: "depth_limits",
                message: format!("need 0 ≤ min_depth_m < max_depth_m, got {} and {}", l.min_depth_m, l.max_depth_m),
            });
        }
        if !(0.0..=1.0).contains(&self.min_detection_score) {
            return Err(PipelineError::Config {
                field: "min_detection_score",
                message: format!("must be in 0..=1, got {}", self.min_detection_score),
            });
        }
        if !(self.scene_voxel_size_m.is_finite() && self.scene_voxel_size_m >= 0.0) {
            return Err(PipelineError::Config {
                field: "scene_voxel_size_m",
                message: format!("must be ≥ 0, got {}", self.scene_voxel_size_m),
            });
        }
        self.depth_edges.validate().map_err(|message| PipelineError::Config {
            field: "depth_edges",
            message,
        })?;
        self.parsing
            .validate()
            .map_err(|message| PipelineError::Config { field: "parsing", message })?;
        self.tracking.validate().map_err(|message| PipelineError::Config {
            field: "tracking",
            message,
        })?;
        self.prior
            .validate()
            .map_err(|message| PipelineError::Config { field: "prior", message })?;
        self.fusion.validate()?;
        Ok(())
    }

    /// Parses and validates YAML config text.
    pub fn from_yaml_str(text: &str) -> Result<PipelineConfig, PipelineError> {
        let cfg: PipelineConfig = serde_norway::from_str(text).map_err(|e| PipelineError::Parse { message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The part of the config a camera stage uses.
    pub fn camera(&self) -> CameraConfig {
        CameraConfig {
            depth_limits: self.depth_limits.clone(),
            depth_edges: self.depth_edges,
            parsing: self.parsing.clone(),
            min_detection_score: self.min_detection_score,
            fusion: self.fusion.clone(),
        }
    }
}

/// What happened in one camera.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct CameraReport {
    pub camera_index: usize,
    pub camera_id: String,
    /// Back-projected points.
    pub points: usize,
    /// Of which labelled as a body part by the parser.
    pub body_points: usize,
    pub detections: usize,
    /// Single-view person boxes made by Algorithm 1.
    pub boxes: usize,
    /// Problems and remarks (empty when all went well).
    pub notes: Vec<String>,
}

impl CameraReport {
    pub fn of(v: &ViewResult) -> CameraReport {
        CameraReport {
            camera_index: v.camera_index,
            camera_id: v.camera_id.clone(),
            points: v.points.len(),
            body_points: v.body_points(),
            detections: v.detections.len(),
            boxes: 0,
            notes: v.notes.iter().map(|n| n.to_string()).collect(),
        }
    }
}

/// Milliseconds spent per stage. Camera-stage figures are the slowest camera's.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct StageTimes {
    pub parse_ms: f64,
    pub backproject_ms: f64,
    /// Algorithm 1 (in the camera stage).
    pub boxes_ms: f64,
    /// The slowest camera's whole stage.
    pub camera_ms: f64,
    /// Fusion stages 2–4.
    pub fuse_ms: f64,
    pub fit_ms: f64,
    pub refine_ms: f64,
    /// The tracked-body prior (stage 0 of the fusion stage).
    #[serde(default)]
    pub prior_ms: f64,
    /// The whole fusion stage (fusion, tracking, fit, refinement).
    pub fusion_stage_ms: f64,
    /// Camera stage + fusion stage: the frame set's latency when nothing waits.
    pub total_ms: f64,
}

/// One person's fit, in the frame report.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PersonFitSummary {
    pub track_id: TrackId,
    pub ok: bool,
    pub residual_median_mm: f64,
    pub residual_rms_mm: f64,
    pub iterations: usize,
    pub time_ms: f64,
    pub warm_started: bool,
    /// Why the fit failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl PersonFitSummary {
    pub fn of(track_id: TrackId, r: &Result<FitResult, FitError>) -> PersonFitSummary {
        match r {
            Ok(f) => PersonFitSummary {
                track_id,
                ok: true,
                residual_median_mm: f.report.residual_median_m * 1e3,
                residual_rms_mm: f.report.residual_rms_m * 1e3,
                iterations: f.report.iterations,
                time_ms: f.report.time_ms,
                warm_started: f.report.warm_started,
                error: None,
            },
            Err(e) => PersonFitSummary {
                track_id,
                error: Some(e.to_string()),
                ..Default::default()
            },
        }
    }
}

/// What happened in one frame set.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FrameReport {
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub cameras: Vec<CameraReport>,
    pub persons: usize,
    /// The track id of each person (in the order of the frame's persons).
    pub tracks: Vec<TrackId>,
    /// Notes about the frame as a whole.
    pub notes: Vec<String>,
    pub fusion: FusionStats,
    /// Per person: the fit (when the fit runs).
    pub fits: Vec<PersonFitSummary>,
    /// What the tracked-body prior did (when it is on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PriorStats>,
    pub times: StageTimes,
}

impl FrameReport {
    /// True when no camera gave points (every view failed).
    pub fn all_views_failed(&self) -> bool {
        self.cameras.iter().all(|c| c.points == 0)
    }
}

/// Everything the frame job produced. Person ids everywhere (`fusion.persons[i].id`, the
/// clouds' `person`, `fits`) are track ids.
#[derive(Debug, Default)]
pub struct FrameResult {
    pub report: FrameReport,
    pub views: Vec<ViewResult>,
    /// The images behind each view (same order; empty when the views came over a network).
    pub images: Vec<ViewImages>,
    pub fusion: FusionOutput,
    /// The fused full-resolution cloud: every view's points in view order, fused labels.
    pub cloud: LabelledCloud,
    pub fits: Option<FrameFit>,
    /// `cloud` relabelled from the fitted bodies (when the fit ran and `refine_labels` is on).
    pub refined: Option<LabelledCloud>,
}

impl FrameResult {
    /// The input clouds concatenated with the parser's labels (no refinement: the baseline).
    pub fn raw_cloud(&self) -> LabelledCloud {
        LabelledCloud {
            points: self.views.iter().flat_map(|v| v.points.iter().copied()).collect(),
        }
    }

    /// The cloud to write: the background down-sampled on `scene_voxel_size_m`, then each
    /// person's (down-sampled, filtered) cloud.
    pub fn scene_cloud(&self, scene_voxel_size_m: f64) -> LabelledCloud {
        let background: Vec<LabelledPoint> = self.cloud.points.iter().filter(|p| p.person == NO_PERSON).copied().collect();
        let mut points = crate::fuse::voxel::voxel_downsample(&background, scene_voxel_size_m).points;
        for p in &self.fusion.persons {
            points.extend_from_slice(&p.cloud.points);
        }
        LabelledCloud { points }
    }

    /// The fit of track `id`, if it succeeded.
    pub fn fit_of(&self, id: TrackId) -> Option<&FitResult> {
        self.fits.as_ref()?.persons.iter().find(|(k, _)| *k == id)?.1.as_ref().ok()
    }
}

/// One frame set as a source delivers it.
#[derive(Debug, Default)]
pub struct FrameInput {
    pub index: usize,
    pub timestamp_s: Option<f64>,
    /// One entry per camera that delivered something (rig order is not required).
    pub views: Vec<CameraInput>,
}

impl From<crate::recording::FrameSet> for FrameInput {
    fn from(f: crate::recording::FrameSet) -> Self {
        FrameInput {
            index: f.index,
            timestamp_s: f.timestamp_s,
            views: f.views.into_iter().map(CameraInput::from).collect(),
        }
    }
}

/// The camera stages' output for one frame set (what the fusion stage takes).
#[derive(Debug, Default)]
pub struct CameraSet {
    pub index: usize,
    pub timestamp_s: Option<f64>,
    pub outputs: Vec<CameraOutput>,
}

/// The whole per-frame job: one camera stage per rig camera and the fusion stage.
pub struct Pipeline<'a> {
    cameras: Vec<CameraStage<'a>>,
    fusion: FusionStage<'a>,
}

impl<'a> Pipeline<'a> {
    /// A pipeline for `rig`; `fit` = None runs fusion and tracking only.
    pub fn new(
        rig: &Rig,
        parser: &'a dyn Parser,
        detector: &'a dyn Detector,
        cfg: PipelineConfig,
        fit: Option<FitStage<'a>>,
    ) -> Result<Self, PipelineError> {
        cfg.validate()?;
        let cameras = rig
            .cameras
            .iter()
            .enumerate()
            .map(|(i, c)| CameraStage::new(i, c.clone(), parser, detector, cfg.camera()))
            .collect();
        Ok(Pipeline {
            cameras,
            fusion: FusionStage::new(rig.clone(), cfg, fit),
        })
    }

    pub fn camera_stages(&self) -> &[CameraStage<'a>] {
        &self.cameras
    }

    pub fn fusion_stage(&self) -> &FusionStage<'a> {
        &self.fusion
    }

    /// The two halves, for running them on different threads.
    pub fn split(&mut self) -> (&[CameraStage<'a>], &mut FusionStage<'a>) {
        (&self.cameras, &mut self.fusion)
    }

    /// One frame set through the whole job.
    pub fn step(&mut self, input: FrameInput) -> Result<FrameResult, PipelineError> {
        let set = run_cameras(&self.cameras, input);
        fuse_set(&mut self.fusion, set)
    }
}

/// The camera stages of one frame set, cameras in parallel. A view of a camera the rig does not
/// have becomes a note-only result.
pub fn run_cameras(stages: &[CameraStage], input: FrameInput) -> CameraSet {
    let index = input.index;
    let outputs = input
        .views
        .into_par_iter()
        .map(|v| match stages.get(v.camera_index) {
            Some(s) => s.process(index, v),
            None => CameraOutput {
                result: ViewResult {
                    camera_index: v.camera_index,
                    frame: index,
                    notes: vec![CameraNote::Source {
                        message: format!("camera index {} is not in the rig ({} cameras)", v.camera_index, stages.len()),
                    }],
                    ..Default::default()
                },
                images: ViewImages::default(),
            },
        })
        .collect();
    CameraSet {
        index,
        timestamp_s: input.timestamp_s,
        outputs,
    }
}

/// The fusion stage on one frame set's camera outputs.
pub fn fuse_set(fusion: &mut FusionStage, set: CameraSet) -> Result<FrameResult, PipelineError> {
    let (views, images): (Vec<ViewResult>, Vec<ViewImages>) = set.outputs.into_iter().map(|o| (o.result, o.images)).unzip();
    fusion.step(set.index, set.timestamp_s, views, images)
}
