//! 2D human parsing and person detection — the only `ort` user.
//!
//! Per camera, a colour image becomes a label mask of canonical [`Part`](crate::parts::Part) ids at
//! colour resolution ([`Parser`]) and person boxes in colour pixels ([`Detector`]).
//!
//! - [`SpecParser`] / [`SpecDetector`]: ONNX models described by a YAML spec ([`spec`]); the
//!   defaults are `models/bodypix.yaml` (BodyPix MobileNetV1 0.50, 24 parts with left/right) and
//!   `models/yolox_nano.yaml` (YOLOX-Nano, COCO person).
//! - [`MaskParser`]: the `masks` backend, label images supplied by the caller (a recording's
//!   precomputed or ground-truth masks).
//! - [`runtime`]: finds ONNX Runtime (never panics when it is missing), session pools, threads.
//! - [`parse_views`]: all cameras of a frame in parallel (rayon).
//!
//! ```no_run
//! use bodyfuse::parse::{self, Parser, Detector, RuntimeConfig};
//! # fn main() -> Result<(), parse::ParseError> {
//! let rt = RuntimeConfig::default();
//! let parser = parse::SpecParser::from_spec_file(&parse::find_model_file("bodypix.yaml")?, &rt)?;
//! let detector = parse::SpecDetector::from_spec_file(&parse::find_model_file("yolox_nano.yaml")?, &rt)?;
//! # let image = bodyfuse::image::RgbImage::new(640, 480, 3);
//! let labels = parser.parse(&image, None)?;
//! let boxes = detector.detect(&image)?;
//! # Ok(()) }
//! ```

pub mod crops;
pub mod masks;
pub mod model;
pub mod runtime;
pub mod soft;
pub mod spec;
pub mod tensor;

pub use crops::{ParseMode, ParsingConfig, PersonLabels};
pub use masks::{boxes_from_instances, InstanceBoxDetector, MaskParser};
pub use model::{SpecDetector, SpecParser};
pub use runtime::{ExecutionProvider, RuntimeConfig};
pub use soft::SoftLabelImage;
pub use spec::{DetectorSpec, ParserSpec};

use crate::image::{LabelImage, RgbImage};
use crate::parts::Part;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A detected person: `[x0, y0, x1, y1]` in colour-image pixels (edges), and a score in 0..1.
/// Serialises as `{"box": [x0, y0, x1, y1], "score": s}`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PersonBox {
    #[serde(rename = "box")]
    pub box_px: [f32; 4],
    pub score: f32,
}

/// Errors of the parsing stage; every variant names what it is about.
#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    #[error("ONNX Runtime library not found; looked at: {}. Run tools/setup.sh, set ORT_DYLIB_PATH, or give the path in the config", fmt_paths(.searched))]
    RuntimeNotFound { searched: Vec<PathBuf> },
    #[error("{path}: cannot load ONNX Runtime: {message}")]
    RuntimeLoad { path: PathBuf, message: String },
    #[error("{path}: cannot read model spec: {message}")]
    SpecIo { path: PathBuf, message: String },
    #[error("{path}: model spec field `{field}`: {message}")]
    Spec { path: PathBuf, field: String, message: String },
    #[error("parse config `{field}`: {message}")]
    Config { field: String, message: String },
    #[error("model file {path}: cannot load: {message}")]
    ModelLoad { path: PathBuf, message: String },
    #[error("model file {path} does not match its spec: {message}")]
    ModelMismatch { path: PathBuf, message: String },
    #[error("model {path}: inference failed: {message}")]
    Inference { path: PathBuf, message: String },
    #[error("bad input image: {message}")]
    BadImage { message: String },
    #[error("the `masks` parser needs a label mask for this image, and none was given")]
    MissingMasks,
    #[error("the `gt` detector needs a person-instance mask for this image, and none was given")]
    MissingInstances,
    #[error("bad label mask: {message}")]
    MaskFormat { message: String },
    #[error("cannot find {name}; looked at: {}", fmt_paths(.searched))]
    ModelFileNotFound { name: String, searched: Vec<PathBuf> },
}

fn fmt_paths(p: &[PathBuf]) -> String {
    p.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
}

/// Colour image → canonical part labels at colour resolution.
pub trait Parser: Send + Sync {
    fn name(&self) -> &str;
    /// `masks`: a precomputed label image for this view, used by the `masks` backend only.
    fn parse(&self, image: &RgbImage, masks: Option<&LabelImage>) -> Result<LabelImage, ParseError>;
    /// Labels and, where the parser has probabilities, soft labels ([`soft`]) of one image.
    /// Parsers without probabilities (the `masks` backend) give their labels and no soft labels.
    fn parse_soft(&self, image: &RgbImage, masks: Option<&LabelImage>) -> Result<SoftParse, ParseError> {
        Ok(SoftParse {
            labels: self.parse(image, masks)?,
            soft: None,
        })
    }
    /// Whether the labels carry left/right (false for Pascal-Person-Part models, whose limbs are
    /// written as the left part).
    fn has_left_right(&self) -> bool {
        true
    }
    /// Per-person (top-down) parsing, [`crops`]: one crop per box, labels with the box's
    /// instance. Parsers without a model (the `masks` backend) return their whole-frame labels
    /// and no instances.
    fn parse_persons(
        &self,
        image: &RgbImage,
        boxes: &[PersonBox],
        cfg: &ParsingConfig,
        masks: Option<&LabelImage>,
    ) -> Result<PersonLabels, ParseError> {
        let _ = (boxes, cfg);
        Ok(PersonLabels {
            labels: self.parse(image, masks)?,
            instances: None,
        })
    }
}

/// What [`Parser::parse_soft`] gives: the hard labels and, if the parser has them, the soft ones.
#[derive(Clone, Debug, PartialEq)]
pub struct SoftParse {
    pub labels: LabelImage,
    pub soft: Option<SoftLabelImage>,
}

/// Colour image → person boxes in colour pixels.
pub trait Detector: Send + Sync {
    fn name(&self) -> &str;
    fn detect(&self, image: &RgbImage) -> Result<Vec<PersonBox>, ParseError>;
    /// [`Self::detect`] on one camera's view, given the view's person-instance mask when the
    /// frame source has one (a recording's ground truth). Model detectors ignore the mask;
    /// [`InstanceBoxDetector`] needs it.
    fn detect_view(&self, image: &RgbImage, instances: Option<&LabelImage>) -> Result<Vec<PersonBox>, ParseError> {
        let _ = instances;
        self.detect(image)
    }
}

/// Which parser to run: the default BodyPix spec, a spec file, or the `masks` backend.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ParserChoice {
    BodyPix,
    Spec(PathBuf),
    Masks,
}

impl std::str::FromStr for ParserChoice {
    type Err = std::convert::Infallible;
    /// `bodypix`, `masks`, or a path to a spec YAML.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "bodypix" => ParserChoice::BodyPix,
            "masks" => ParserChoice::Masks,
            p => ParserChoice::Spec(PathBuf::from(p)),
        })
    }
}

/// Folders searched for `models/`: the current directory, then the executable's ancestors.
pub fn find_model_file(name: &str) -> Result<PathBuf, ParseError> {
    let mut searched = Vec::new();
    for root in runtime::default_search_roots() {
        let p = root.join("models").join(name);
        if p.is_file() {
            return Ok(p);
        }
        searched.push(p);
    }
    Err(ParseError::ModelFileNotFound {
        name: name.to_owned(),
        searched,
    })
}

/// Builds the chosen parser.
pub fn open_parser(choice: &ParserChoice, runtime: &RuntimeConfig) -> Result<Box<dyn Parser>, ParseError> {
    Ok(match choice {
        ParserChoice::Masks => Box::new(MaskParser::new()),
        ParserChoice::BodyPix => Box::new(SpecParser::from_spec_file(&find_model_file("bodypix.yaml")?, runtime)?),
        ParserChoice::Spec(p) => Box::new(SpecParser::from_spec_file(p, runtime)?),
    })
}

/// Builds a detector from a spec file (None = `models/yolox_nano.yaml`).
pub fn open_detector(spec: Option<&Path>, runtime: &RuntimeConfig) -> Result<SpecDetector, ParseError> {
    match spec {
        Some(p) => SpecDetector::from_spec_file(p, runtime),
        None => SpecDetector::from_spec_file(&find_model_file("yolox_nano.yaml")?, runtime),
    }
}

/// One camera's input for [`parse_views`].
#[derive(Clone, Copy, Debug)]
pub struct ViewInput<'a> {
    pub color: &'a RgbImage,
    pub masks: Option<&'a LabelImage>,
}

/// One camera's result.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewParse {
    pub labels: LabelImage,
    pub boxes: Vec<PersonBox>,
}

/// Parses (and detects in) every view in parallel; one result per view, in order, so one failing
/// camera does not stop the others.
pub fn parse_views(parser: &dyn Parser, detector: Option<&dyn Detector>, views: &[ViewInput]) -> Vec<Result<ViewParse, ParseError>> {
    views
        .par_iter()
        .map(|v| -> Result<ViewParse, ParseError> {
            let (labels, boxes) = rayon::join(
                || parser.parse(v.color, v.masks),
                || detector.map(|d| d.detect(v.color)).unwrap_or_else(|| Ok(Vec::new())),
            );
            Ok(ViewParse {
                labels: labels?,
                boxes: boxes?,
            })
        })
        .collect()
}

/// The colour image with part colours blended in (`alpha` = part colour weight) and boxes drawn.
pub fn overlay(image: &RgbImage, labels: &LabelImage, boxes: &[PersonBox], alpha: f32) -> RgbImage {
    let mut out = image.clone();
    if labels.width == image.width && labels.height == image.height && image.channels == 3 {
        for (px, l) in out.data.chunks_exact_mut(3).zip(&labels.data) {
            if let Some(p) = Part::from_u8(*l).filter(|p| *p != Part::Background) {
                let c = p.colour();
                for k in 0..3 {
                    px[k] = (px[k] as f32 * (1.0 - alpha) + c[k] as f32 * alpha).round() as u8;
                }
            }
        }
    }
    let (w, h) = (out.width as i64, out.height as i64);
    for b in boxes {
        let [x0, y0, x1, y1] = b.box_px.map(|v| v.round() as i64);
        let mut put = |x: i64, y: i64| {
            if x >= 0 && y >= 0 && x < w && y < h {
                let i = ((y * w + x) * 3) as usize;
                out.data[i..i + 3].copy_from_slice(&[255, 255, 255]);
            }
        };
        for t in 0..2 {
            for x in x0..=x1 {
                put(x, y0 + t);
                put(x, y1 - t);
            }
            for y in y0..=y1 {
                put(x0 + t, y);
                put(x1 - t, y);
            }
        }
    }
    out
}
