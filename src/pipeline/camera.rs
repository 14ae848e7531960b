//! The camera stage: one camera's images of a frame set → a self-contained [`ViewResult`]
//! (labelled world points, person detections, the view's single-view 3D boxes, timings, typed
//! notes). It needs only its own camera's calibration, so it runs where the camera is; the
//! result is serialisable and is all the fusion stage needs from this camera.
//!
//! ```text
//! colour ─┬─ Parser ───→ labels ─┐
//!         └─ Detector ─→ boxes  ─┼─ backproject(depth, colour, labels) ─→ points ─→ Algorithm 1 ─→ ViewResult
//! depth ─────────────────────────┘
//! ```

use crate::calib::RgbdCamera;
use crate::cloud::{LabelledPoint, SoftPoint, NO_PERSON};
use crate::depth_edges::{filter_depth_edges, DepthEdgeConfig};
use crate::fuse::proj32::Projector32;
use crate::fuse::soft::{view_soft_points, SoftView};
use crate::fuse::LabelFusion;
use crate::fuse::{FuseConfig, ViewBoxResult, ViewInput};
use crate::image::{DepthImage, LabelImage, RgbImage};
use crate::parse::SoftLabelImage;
use crate::parse::{Detector, ParseMode, Parser, ParsingConfig, PersonBox};
use crate::project::{backproject_with_pixels, DepthLimits};
use crate::recording::ViewFrame;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// One camera's images of a frame set, as a frame source delivers them. A missing or unreadable
/// image is an `Err` with the reason (the stage reports it and goes on).
#[derive(Debug, Default)]
pub struct CameraInput {
    /// Index of the camera in the rig.
    pub camera_index: usize,
    /// The camera's own frame index (differs from the frame set's under timestamp sync).
    pub frame_index: usize,
    pub timestamp_s: Option<f64>,
    pub color: Option<Result<RgbImage, String>>,
    pub depth: Option<Result<DepthImage, String>>,
    /// Precomputed part labels for this view (a recording's `masks/`, or its ground-truth parts
    /// when the source is asked for them): what the `masks` parser reads.
    pub masks: Option<LabelImage>,
    /// Person-instance mask (ground truth; value k+1 = person k): what the `gt` detector reads.
    pub instances: Option<LabelImage>,
    /// Problems the source met reading this view's optional files.
    pub problems: Vec<String>,
}

impl From<ViewFrame> for CameraInput {
    fn from(v: ViewFrame) -> Self {
        CameraInput {
            camera_index: v.camera_index,
            frame_index: v.frame_index,
            timestamp_s: v.timestamp_s,
            color: Some(v.color.map_err(|e| e.to_string())),
            depth: Some(v.depth.map_err(|e| e.to_string())),
            masks: v.masks,
            instances: None,
            problems: v.mask_error.map(|e| vec![e.to_string()]).unwrap_or_default(),
        }
    }
}

/// Something that went wrong or is worth knowing in one camera's view (the stage went on).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CameraNote {
    /// The frame source had a problem with this view's files.
    Source {
        message: String,
    },
    NoColour {
        message: String,
    },
    NoDepth {
        message: String,
    },
    /// The parser failed or gave labels of the wrong size: the view's points stay unlabelled.
    Parser {
        parser: String,
        message: String,
    },
    Detector {
        detector: String,
        message: String,
    },
    BackProjection {
        message: String,
    },
    /// The depth image held no depth within the limits.
    NoValidDepth,
    /// Something Algorithm 1 found in this view (e.g. part regions in no detection box).
    Boxes {
        message: String,
    },
    /// Fusion's remark about this view.
    Fusion {
        message: String,
    },
}

impl std::fmt::Display for CameraNote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraNote::Source { message } | CameraNote::Boxes { message } | CameraNote::Fusion { message } => f.write_str(message),
            CameraNote::NoColour { message } => write!(f, "no colour image: {message}"),
            CameraNote::NoDepth { message } => write!(f, "no depth image: {message}"),
            CameraNote::Parser { parser, message } => write!(f, "parser `{parser}` gave no labels: {message}"),
            CameraNote::Detector { detector, message } => write!(f, "detector `{detector}`: {message}"),
            CameraNote::BackProjection { message } => write!(f, "back-projection: {message}"),
            CameraNote::NoValidDepth => f.write_str("no valid depth in this view"),
        }
    }
}

/// Milliseconds spent in one camera's stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraTimes {
    /// Parsing and detection (run side by side).
    pub parse_ms: f64,
    pub backproject_ms: f64,
    /// Algorithm 1 on this view.
    pub boxes_ms: f64,
    pub total_ms: f64,
}

/// One camera's result for one frame set: everything the fusion stage needs from this camera,
/// and serialisable (it is what a camera node sends).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewResult {
    pub camera_index: usize,
    pub camera_id: String,
    /// The frame set's index.
    pub frame: usize,
    /// The camera's own frame index.
    pub frame_index: usize,
    pub timestamp_s: Option<f64>,
    /// Back-projected points in the world frame, labelled by the parser.
    pub points: Vec<LabelledPoint>,
    /// Depth pixel index (v · width + u) of each point.
    pub depth_pixels: Vec<u32>,
    /// Soft label of each point (`fusion.labels: soft`; empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub soft: Vec<SoftPoint>,
    /// Person detections kept (score ≥ `min_detection_score`), colour pixels.
    pub detections: Vec<PersonBox>,
    /// Algorithm 1's single-view boxes (None when the view had no labels or MVR is off).
    pub boxes: Option<ViewBoxResult>,
    pub times: CameraTimes,
    pub notes: Vec<CameraNote>,
}

impl ViewResult {
    /// Points the parser labelled as a body part.
    pub fn body_points(&self) -> usize {
        self.points.iter().filter(|p| p.part != 0).count()
    }
}

/// The images behind a [`ViewResult`], kept where the camera stage ran (for the viewer and
/// pseudo-labels); not part of what is sent on.
#[derive(Clone, Debug, Default)]
pub struct ViewImages {
    pub color: Option<RgbImage>,
    pub labels: Option<LabelImage>,
    pub depth: Option<DepthImage>,
}

/// What [`CameraStage::process`] returns.
#[derive(Clone, Debug, Default)]
pub struct CameraOutput {
    pub result: ViewResult,
    pub images: ViewImages,
}

/// Settings of the camera stage (part of [`super::PipelineConfig`]).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    pub depth_limits: DepthLimits,
    /// Depth-edge filter applied to the depth image before back-projection.
    pub depth_edges: DepthEdgeConfig,
    /// Whole-frame or per-person parsing.
    pub parsing: ParsingConfig,
    pub min_detection_score: f32,
    /// The fusion settings Algorithm 1 reads (validated).
    pub fusion: FuseConfig,
}

/// The camera stage of one camera.
pub struct CameraStage<'a> {
    camera_index: usize,
    camera: RgbdCamera,
    parser: &'a dyn Parser,
    detector: &'a dyn Detector,
    cfg: CameraConfig,
}

impl<'a> CameraStage<'a> {
    /// A stage for rig camera `camera_index` (`camera`'s calibration). `cfg.fusion` must be
    /// validated (see [`super::PipelineConfig::validate`]).
    pub fn new(camera_index: usize, camera: RgbdCamera, parser: &'a dyn Parser, detector: &'a dyn Detector, cfg: CameraConfig) -> Self {
        CameraStage {
            camera_index,
            camera,
            parser,
            detector,
            cfg,
        }
    }

    pub fn camera(&self) -> &RgbdCamera {
        &self.camera
    }

    pub fn camera_index(&self) -> usize {
        self.camera_index
    }

    /// Runs the stage on one view of frame set `frame`. Never fails: every problem becomes a
    /// [`CameraNote`] and the result holds what could be made.
    pub fn process(&self, frame: usize, input: CameraInput) -> CameraOutput {
        let t0 = Instant::now();
        let mut r = ViewResult {
            camera_index: self.camera_index,
            camera_id: self.camera.id.clone(),
            frame,
            frame_index: input.frame_index,
            timestamp_s: input.timestamp_s,
            ..Default::default()
        };
        r.notes
            .extend(input.problems.into_iter().map(|message| CameraNote::Source { message }));
        let color = match input.color {
            Some(Ok(c)) => Some(c),
            Some(Err(message)) => {
                r.notes.push(CameraNote::NoColour { message });
                None
            }
            None => None,
        };
        let tp = Instant::now();
        let parsed = color
            .as_ref()
            .and_then(|c| self.parse_and_detect(c, input.masks.as_ref(), input.instances.as_ref(), &mut r));
        let (labels, crop_instances, soft_labels) = match parsed {
            Some(p) => (Some(p.labels), p.instances, p.soft),
            None => (None, None, None),
        };
        r.times.parse_ms = ms(tp);
        let tb = Instant::now();
        let depth = match input.depth {
            Some(Ok(d)) => Some(d),
            Some(Err(message)) => {
                r.notes.push(CameraNote::NoDepth { message });
                None
            }
            None => {
                r.notes.push(CameraNote::NoDepth {
                    message: "the source gave none".into(),
                });
                None
            }
        };
        if let Some(d) = &depth {
            let cam_u8 = self.camera_index.min(u8::MAX as usize) as u8;
            let filtered = self.cfg.depth_edges.enabled.then(|| filter_depth_edges(d, &self.cfg.depth_edges).0);
            let d = filtered.as_ref().unwrap_or(d);
            match backproject_with_pixels(&self.camera, d, color.as_ref(), labels.as_ref(), &self.cfg.depth_limits, cam_u8) {
                Ok((points, px)) => {
                    if points.is_empty() {
                        r.notes.push(CameraNote::NoValidDepth);
                    }
                    r.points = points;
                    r.depth_pixels = px;
                    if self.cfg.fusion.labels == LabelFusion::Soft && labels.is_some() {
                        r.soft = view_soft_points(&SoftView {
                            camera: &self.camera,
                            depth: d,
                            points: &r.points,
                            depth_pixels: &r.depth_pixels,
                            soft: soft_labels.as_ref(),
                            relative_jump: self.cfg.depth_edges.relative_jump,
                            viewing_angle: self.cfg.fusion.soft.viewing_angle,
                            edge_distance: self.cfg.fusion.soft.edge_ramp_px > 0,
                        });
                    }
                    if let Some(inst) = crop_instances.as_ref().filter(|_| self.cfg.parsing.use_instances) {
                        tag_detections(&self.camera, inst, &mut r.points);
                    }
                }
                Err(e) => r.notes.push(CameraNote::BackProjection { message: e.to_string() }),
            }
        }
        r.times.backproject_ms = ms(tb);
        if self.cfg.fusion.mvr && labels.is_some() {
            let tb = Instant::now();
            let detections: Vec<[f32; 4]> = r.detections.iter().map(|d| d.box_px).collect();
            let view = ViewInput {
                camera_index: self.camera_index.min(u8::MAX as usize) as u8,
                camera: &self.camera,
                labels: labels.as_ref(),
                detections: &detections,
                points: &r.points,
                soft: &r.soft,
            };
            let b = crate::fuse::view_boxes(&view, &self.cfg.fusion);
            r.boxes = Some(b);
            r.times.boxes_ms = ms(tb);
        }
        r.times.total_ms = ms(t0);
        CameraOutput {
            result: r,
            images: ViewImages { color, labels, depth },
        }
    }

    /// Parser and detector (side by side for whole-frame parsing; detector first for per-person
    /// parsing); the labels (checked against the colour camera's size), the kept detections
    /// written into `r`.
    fn parse_and_detect(
        &self,
        color: &RgbImage,
        masks: Option<&LabelImage>,
        instances: Option<&LabelImage>,
        r: &mut ViewResult,
    ) -> Option<ParsedView> {
        let (w, h) = (self.camera.color.width, self.camera.color.height);
        let check = |l: LabelImage| -> Result<LabelImage, String> {
            if (l.width, l.height) != (w, h) {
                return Err(format!("labels are {}x{}, the colour camera is {w}x{h}", l.width, l.height));
            }
            Ok(l)
        };
        let min_score = self.cfg.min_detection_score;
        let soft = self.cfg.fusion.labels == LabelFusion::Soft;
        let (labels, dets) = match self.cfg.parsing.mode.for_image(color.width, color.height, &self.cfg.parsing) {
            ParseMode::WholeFrame => rayon::join(
                || {
                    if soft {
                        let p = self.parser.parse_soft(color, masks).map_err(|e| e.to_string())?;
                        let soft = p.soft.filter(|s| (s.width, s.height) == (w, h));
                        return Ok(ParsedView {
                            labels: check(p.labels)?,
                            instances: None,
                            soft,
                        });
                    }
                    let l = self.parser.parse(color, masks).map_err(|e| e.to_string());
                    l.and_then(check).map(|labels| ParsedView {
                        labels,
                        instances: None,
                        soft: None,
                    })
                },
                || self.detector.detect_view(color, instances),
            ),
            ParseMode::PerPerson | ParseMode::Auto => {
                let dets = self.detector.detect_view(color, instances);
                let kept: Vec<PersonBox> = dets
                    .as_ref()
                    .map(|d| d.iter().filter(|b| b.score >= min_score).copied().collect())
                    .unwrap_or_default();
                let labels = self
                    .parser
                    .parse_persons(color, &kept, &self.cfg.parsing, masks)
                    .map_err(|e| e.to_string())
                    .and_then(|p| {
                        Ok(ParsedView {
                            labels: check(p.labels)?,
                            instances: p.instances,
                            soft: None,
                        })
                    });
                (labels, dets)
            }
        };
        match dets {
            Ok(d) => r.detections = d.into_iter().filter(|b| b.score >= min_score).collect(),
            Err(e) => r.notes.push(CameraNote::Detector {
                detector: self.detector.name().to_owned(),
                message: e.to_string(),
            }),
        }
        match labels {
            Ok(l) => Some(l),
            Err(message) => {
                r.notes.push(CameraNote::Parser {
                    parser: self.parser.name().to_owned(),
                    message,
                });
                None
            }
        }
    }
}

/// What the parser gave for one view: labels, the crops' instances (per-person parsing) and
/// soft labels (`fusion.labels: soft`, whole-frame parsing with a model parser).
struct ParsedView {
    labels: LabelImage,
    instances: Option<LabelImage>,
    soft: Option<SoftLabelImage>,
}

/// Per-person parsing: each body-labelled point takes the index of the detection whose crop
/// labelled its colour pixel (`person` = detection index in this view; [`NO_PERSON`] where no
/// crop did). Fusion reads it as the point's detection.
fn tag_detections(camera: &RgbdCamera, instances: &LabelImage, points: &mut [LabelledPoint]) {
    let proj = Projector32::new(&camera.color, &camera.color_from_world());
    for p in points.iter_mut().filter(|p| p.part != 0) {
        let inst = proj
            .project(&p.p_world)
            .and_then(|(u, v, _)| instances.get_nearest(u as f64, v as f64))
            .unwrap_or(0);
        p.person = if inst == 0 { NO_PERSON } else { inst as u16 - 1 };
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
