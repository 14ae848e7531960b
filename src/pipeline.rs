//! The per-frame job: parse and detect in every camera (rayon) → back-project → fuse → per-person
//! outputs, with a [`FrameReport`] saying what happened in each camera. A camera that fails
//! (unreadable image, parser error, no depth) is reported and the others go on.
//!
//! ```text
//! FrameSet ─┬─ camera 0: colour → Parser → labels ─┐
//!           │            colour → Detector → boxes  ├─ backproject(depth, colour, labels) ─┐
//!           ├─ camera 1: …                          │                                      ├─ fuse_views ─ persons ─ (fitter)
//!           └─ camera n: …                          ┘                                      ┘
//! ```
//!
//! The body-model fitter (issue 7) is called per person on [`FrameResult::fusion`]'s
//! `persons` (each a [`crate::fuse::PersonOutput`]: labelled cloud + part centroids): see
//! [`PersonStage`].

use crate::calib::RgbdCamera;
use crate::cloud::{LabelledCloud, LabelledPoint};
use crate::fuse::{fuse_views, FuseConfig, FuseError, FusionOutput, FusionStats, PersonOutput, ViewInput};
use crate::image::{LabelImage, RgbImage};
use crate::parse::{Detector, Parser, PersonBox};
use crate::project::{backproject_with_pixels, DepthLimits};
use crate::recording::{FrameSet, Recording};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Where person boxes come from.
pub enum DetectorSource<'a> {
    /// A detection model run on each colour image.
    Model(&'a dyn Detector),
    /// The recording's ground-truth instance masks (`ground_truth/<cam>/instances/`): the box of
    /// each person's pixels. For upper-bound evaluations with ground-truth masks.
    GroundTruth,
}

/// Pipeline settings (the `run.yaml` file; see `examples/run.yaml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Depth accepted by back-projection.
    pub depth_limits: DepthLimits,
    /// Detections scoring below this are ignored.
    pub min_detection_score: f32,
    /// Multi-view fusion.
    pub fusion: FuseConfig,
    /// Voxel edge for the background part of the written scene cloud; 0 = full resolution.
    pub scene_voxel_size_m: f64,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            depth_limits: DepthLimits::default(),
            min_detection_score: 0.3,
            fusion: FuseConfig::default(),
            scene_voxel_size_m: 0.02,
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
        self.fusion.validate()?;
        Ok(())
    }

    /// Parses and validates YAML config text.
    pub fn from_yaml_str(text: &str) -> Result<PipelineConfig, PipelineError> {
        let cfg: PipelineConfig = serde_norway::from_str(text).map_err(|e| PipelineError::Parse { message: e.to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// What happened in one camera.
#[derive(Clone, Debug, Default, Serialize)]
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

/// Milliseconds spent per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    pub parse_ms: f64,
    pub backproject_ms: f64,
    pub fuse_ms: f64,
    pub total_ms: f64,
}

/// What happened in one frame set.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FrameReport {
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub cameras: Vec<CameraReport>,
    pub persons: usize,
    /// Notes about the frame as a whole.
    pub notes: Vec<String>,
    pub fusion: FusionStats,
    pub times: StageTimes,
}

/// One camera's data after parsing and back-projection.
#[derive(Clone, Debug, Default)]
pub struct ViewData {
    pub camera_index: usize,
    pub color: Option<RgbImage>,
    pub labels: Option<LabelImage>,
    pub detections: Vec<PersonBox>,
    pub points: Vec<LabelledPoint>,
    /// Depth pixel index (v · width + u) of each point.
    pub depth_pixels: Vec<u32>,
}

/// Everything the frame job produced.
#[derive(Clone, Debug, Default)]
pub struct FrameResult {
    pub report: FrameReport,
    pub views: Vec<ViewData>,
    pub fusion: FusionOutput,
}

impl FrameResult {
    fn inputs<'a>(&'a self, rig: &'a [RgbdCamera], boxes: &'a [Vec<[f32; 4]>]) -> Vec<ViewInput<'a>> {
        self.views
            .iter()
            .zip(boxes)
            .filter_map(|(v, b)| {
                rig.get(v.camera_index).map(|camera| ViewInput {
                    camera_index: v.camera_index as u8,
                    camera,
                    labels: v.labels.as_ref(),
                    detections: b,
                    points: &v.points,
                })
            })
            .collect()
    }
    fn boxes(&self) -> Vec<Vec<[f32; 4]>> {
        self.views.iter().map(|v| v.detections.iter().map(|d| d.box_px).collect()).collect()
    }
    /// The fused full-resolution cloud (every view's points, fused labels), in view order.
    pub fn labelled_cloud(&self, rig: &[RgbdCamera]) -> LabelledCloud {
        let b = self.boxes();
        self.fusion.labelled_cloud(&self.inputs(rig, &b))
    }
    /// The input clouds concatenated with the parser's labels (no refinement: the baseline).
    pub fn raw_cloud(&self) -> LabelledCloud {
        LabelledCloud {
            points: self.views.iter().flat_map(|v| v.points.iter().copied()).collect(),
        }
    }
    /// The cloud to write: the background down-sampled on `scene_voxel_size_m`, then each
    /// person's (down-sampled, filtered) cloud.
    pub fn scene_cloud(&self, rig: &[RgbdCamera], scene_voxel_size_m: f64) -> LabelledCloud {
        self.scene_cloud_from(self.labelled_cloud(rig), scene_voxel_size_m)
    }

    /// [`Self::scene_cloud`] from this frame's [`Self::labelled_cloud`] already made.
    pub fn scene_cloud_from(&self, full: LabelledCloud, scene_voxel_size_m: f64) -> LabelledCloud {
        let background: Vec<LabelledPoint> = full.points.into_iter().filter(|p| p.person == crate::cloud::NO_PERSON).collect();
        let mut points = crate::fuse::voxel::voxel_downsample(&background, scene_voxel_size_m).points;
        for p in &self.fusion.persons {
            points.extend_from_slice(&p.cloud.points);
        }
        LabelledCloud { points }
    }
}

/// A step run on each fused person after fusion (the body-model fitter's slot): it gets the
/// person and returns a note for the frame report, or an error that is reported and skipped.
pub trait PersonStage: Sync {
    fn name(&self) -> &str;
    fn run(&self, frame: usize, person: &PersonOutput) -> Result<String, String>;
}

/// Person boxes from a ground-truth instance mask: the pixel bounds of each instance k+1 → box k.
pub fn boxes_from_instances(instances: &LabelImage) -> Vec<PersonBox> {
    let mut b: Vec<Option<[f32; 4]>> = vec![None; 256];
    let w = instances.width.max(1);
    for (i, &k) in instances.data.iter().enumerate() {
        if k == 0 {
            continue;
        }
        let (x, y) = ((i as u32 % w) as f32, (i as u32 / w) as f32);
        let e = &mut b[k as usize];
        *e = Some(match e {
            None => [x, y, x + 1.0, y + 1.0],
            Some(q) => [q[0].min(x), q[1].min(y), q[2].max(x + 1.0), q[3].max(y + 1.0)],
        });
    }
    b.into_iter().flatten().map(|box_px| PersonBox { box_px, score: 1.0 }).collect()
}

/// Runs the frame job on one frame set of `rec`. Only a bad configuration is an error; every
/// data problem becomes a note in the report.
pub fn process_frame(
    rec: &Recording,
    frame: FrameSet,
    parser: &dyn Parser,
    detector: &DetectorSource,
    cfg: &PipelineConfig,
    person_stages: &[&dyn PersonStage],
) -> Result<FrameResult, PipelineError> {
    let t0 = Instant::now();
    let rig = &rec.rig().cameras;
    let index = frame.index;
    let timestamp_s = frame.timestamp_s;
    // Per camera: parse, detect, back-project (cameras in parallel).
    let per_cam: Vec<(ViewData, CameraReport, f64, f64)> = frame
        .views
        .into_par_iter()
        .map(|vf| {
            let ci = vf.camera_index;
            let mut report = CameraReport {
                camera_index: ci,
                camera_id: rig.get(ci).map(|c| c.id.clone()).unwrap_or_default(),
                ..Default::default()
            };
            let mut data = ViewData {
                camera_index: ci,
                ..Default::default()
            };
            let Some(camera) = rig.get(ci) else {
                report.notes.push(format!("camera index {ci} is not in the rig"));
                return (data, report, 0.0, 0.0);
            };
            if let Some(e) = &vf.mask_error {
                report.notes.push(e.to_string());
            }
            let tp = Instant::now();
            let color = match vf.color {
                Ok(c) => Some(c),
                Err(e) => {
                    report.notes.push(format!("no colour image: {e}"));
                    None
                }
            };
            let masks = if parser.name() == "masks" {
                match vf.masks {
                    Some(m) => Some(m),
                    None => match rec.gt_parts(ci, vf.frame_index) {
                        Ok(m) => Some(m),
                        Err(e) => {
                            report.notes.push(format!("masks parser: no masks/ and no ground-truth parts: {e}"));
                            None
                        }
                    },
                }
            } else {
                None
            };
            if let Some(c) = &color {
                let (labels, dets) = rayon::join(
                    || -> Result<LabelImage, String> {
                        if parser.name() == "masks" && masks.is_none() {
                            return Err("no masks for this view".into());
                        }
                        let l = parser.parse(c, masks.as_ref()).map_err(|e| e.to_string())?;
                        if (l.width, l.height) != (camera.color.width, camera.color.height) {
                            return Err(format!(
                                "labels are {}x{}, the colour camera is {}x{}",
                                l.width, l.height, camera.color.width, camera.color.height
                            ));
                        }
                        Ok(l)
                    },
                    || match detector {
                        DetectorSource::Model(d) => d.detect(c).map_err(|e| e.to_string()),
                        DetectorSource::GroundTruth => rec
                            .gt_instances(ci, vf.frame_index)
                            .map(|m| boxes_from_instances(&m))
                            .map_err(|e| e.to_string()),
                    },
                );
                let labels = match labels {
                    Ok(l) => Some(l),
                    Err(e) => {
                        report.notes.push(format!("parser `{}` gave no labels: {e}", parser.name()));
                        None
                    }
                };
                data.labels = labels;
                match dets {
                    Ok(d) => data.detections = d.into_iter().filter(|b| b.score >= cfg.min_detection_score).collect(),
                    Err(e) => report.notes.push(format!("detector: {e}")),
                }
            }
            let parse_ms = tp.elapsed().as_secs_f64() * 1e3;
            let tb = Instant::now();
            match vf.depth {
                Ok(depth) => {
                    match backproject_with_pixels(camera, &depth, color.as_ref(), data.labels.as_ref(), &cfg.depth_limits, ci as u8) {
                        Ok((points, px)) => {
                            if points.is_empty() {
                                report.notes.push("no valid depth in this view".into());
                            }
                            data.points = points;
                            data.depth_pixels = px;
                        }
                        Err(e) => report.notes.push(format!("back-projection: {e}")),
                    }
                }
                Err(e) => report.notes.push(format!("no depth image: {e}")),
            }
            let bp_ms = tb.elapsed().as_secs_f64() * 1e3;
            report.points = data.points.len();
            report.body_points = data.points.iter().filter(|p| p.part != 0).count();
            report.detections = data.detections.len();
            data.color = color;
            (data, report, parse_ms, bp_ms)
        })
        .collect();
    let mut result = FrameResult {
        report: FrameReport {
            frame: index,
            timestamp_s,
            ..Default::default()
        },
        ..Default::default()
    };
    for (d, r, pm, bm) in per_cam {
        result.report.times.parse_ms = result.report.times.parse_ms.max(pm);
        result.report.times.backproject_ms = result.report.times.backproject_ms.max(bm);
        result.views.push(d);
        result.report.cameras.push(r);
    }
    // Fusion.
    let tf = Instant::now();
    let boxes = result.boxes();
    let fusion = fuse_views(&result.inputs(rig, &boxes), &cfg.fusion)?;
    result.report.times.fuse_ms = tf.elapsed().as_secs_f64() * 1e3;
    for n in &fusion.notes {
        match result.report.cameras.iter_mut().find(|c| c.camera_index == n.camera_index as usize) {
            Some(c) => c.notes.push(n.message.clone()),
            None => result.report.notes.push(n.message.clone()),
        }
    }
    for vb in &fusion.view_boxes {
        if let Some(c) = result
            .report
            .cameras
            .iter_mut()
            .find(|c| c.camera_index == vb.camera_index as usize)
        {
            c.boxes = vb.boxes.len();
        }
    }
    result.report.persons = fusion.persons.len();
    result.report.fusion = fusion.stats.clone();
    if fusion.persons.is_empty() {
        result.report.notes.push("no person found in this frame".into());
    }
    // Per-person stages (the fitter's place).
    for stage in person_stages {
        for p in &fusion.persons {
            match stage.run(index, p) {
                Ok(note) => result.report.notes.push(format!("{} person {}: {note}", stage.name(), p.id)),
                Err(e) => result.report.notes.push(format!("{} person {} failed: {e}", stage.name(), p.id)),
            }
        }
    }
    result.fusion = fusion;
    result.report.times.total_ms = t0.elapsed().as_secs_f64() * 1e3;
    Ok(result)
}
