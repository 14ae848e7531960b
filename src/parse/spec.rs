//! YAML model specs: how to feed an ONNX model and how to read its outputs.
//!
//! A spec is a small YAML file beside (or pointing at) an `.onnx` file. `model` is resolved relative
//! to the spec file's folder. Every struct denies unknown fields; [`ParserSpec::load`] and
//! [`DetectorSpec::load`] validate once, and the model is checked against the spec when its session
//! starts (see [`crate::parse::model`]).
//!
//! Input tensor value for a pixel channel `p` (0..255, in the spec's colour order):
//! `(p * scale - mean[c]) / std[c]`, with `mean`/`std` given in the model's channel order.

use crate::limits::Limits;
use crate::parse::ParseError;
use crate::parts::{Part, PascalPart};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Memory layout of a 4-D image tensor (batch 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// [1, C, H, W]
    Nchw,
    /// [1, H, W, C]
    Nhwc,
}

/// Channel order the model expects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColourOrder {
    Rgb,
    Bgr,
}

/// How the colour image is brought to the input size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResizeMode {
    /// Scale each axis independently to the input size (aspect may change slightly).
    #[default]
    Stretch,
    /// Keep the aspect ratio; the image sits at the top-left, the bottom/right are `pad_value`.
    Letterbox,
}

/// Input size: fixed (`{ width: 416, height: 416 }`), or chosen per image by a stride rule
/// (`{ long_side: 481, stride: 16, offset: 1 }`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum InputSize {
    /// The model takes exactly `width` × `height`.
    Fixed { width: u32, height: u32 },
    /// Each side becomes `stride * k + offset` (k ≥ 1), the image scaled so that its longer side is
    /// about `long_side` pixels (BodyPix: stride 16, offset 1, e.g. 640×480 → 481×353).
    Dynamic { long_side: u32, stride: u32, offset: u32 },
}

impl InputSize {
    /// Model input (width, height) for a colour image of `width` × `height`.
    pub fn for_image(&self, width: u32, height: u32) -> (u32, u32) {
        match *self {
            InputSize::Fixed { width, height } => (width, height),
            InputSize::Dynamic { long_side, stride, offset } => {
                let s = long_side as f64 / width.max(height).max(1) as f64;
                let side = |n: u32| {
                    let k = ((n as f64 * s - offset as f64) / stride as f64).round().max(1.0) as u32;
                    k * stride + offset
                };
                (side(width), side(height))
            }
        }
    }
}

/// Per-channel normalisation: `(pixel * scale - mean) / std`, model channel order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Normalise {
    /// Multiplies the 0..255 pixel value first (1/255 for 0..1 inputs, 1/127.5 for BodyPix).
    pub scale: f32,
    /// Subtracted after scaling, per model channel.
    pub mean: [f32; 3],
    /// Divides last, per model channel (must be non-zero).
    pub std: [f32; 3],
}

impl Default for Normalise {
    fn default() -> Self {
        Self {
            scale: 1.0,
            mean: [0.0; 3],
            std: [1.0; 3],
        }
    }
}

/// The image input of a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSpec {
    /// Input tensor name in the ONNX graph.
    pub name: String,
    pub layout: Layout,
    pub colour: ColourOrder,
    pub size: InputSize,
    #[serde(default)]
    pub resize: ResizeMode,
    /// Pixel value (0..255, all channels) of letterbox padding; normalised like image pixels.
    #[serde(default = "default_pad")]
    pub pad_value: u8,
    #[serde(default)]
    pub normalise: Normalise,
}

fn default_pad() -> u8 {
    114
}

/// How an output grid's cells line up with input pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GridAlignment {
    /// Cell i is centred on input pixel `i * (in - 1) / (cells - 1)` (BodyPix's `16k + 1` inputs).
    Corners,
    /// Cell i covers input pixels `[i, i + 1) * in / cells` (half-pixel centres; most CNNs).
    #[default]
    Centers,
}

/// A separate person/foreground logit (sigmoid > threshold = person).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonLogitSpec {
    /// Output tensor name.
    pub name: String,
    /// Channel of that output holding the logit.
    #[serde(default)]
    pub channel: usize,
    /// Probability threshold (0..1) after the sigmoid.
    #[serde(default = "default_half")]
    pub threshold: f32,
}

fn default_half() -> f32 {
    0.5
}

/// Part-logit output of a parser and its decoding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartOutputSpec {
    /// Output tensor of per-class logits (or scores), one channel per entry of `classes`.
    pub logits: String,
    /// Layout of the logit tensor(s) (the person logit uses the same layout).
    pub layout: Layout,
    #[serde(default)]
    pub grid_alignment: GridAlignment,
    /// Optional person logit; without it, the argmax class alone decides (map a background class).
    #[serde(default)]
    pub person: Option<PersonLogitSpec>,
    /// Optional: a pixel whose best class has softmax probability below this becomes background.
    /// Without it only the argmax is taken (softmax does not change the argmax).
    #[serde(default)]
    pub min_class_probability: Option<f32>,
}

/// What a model class becomes: a canonical part (with side), or a Pascal-Person-Part group for
/// models without left/right (written as the group's left part, see [`PascalPart::canonical_left`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PartTarget {
    Part(Part),
    Group(PascalPart),
}

impl Serialize for PartTarget {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(match self {
            PartTarget::Part(p) => p.name(),
            PartTarget::Group(g) => g.name(),
        })
    }
}

impl<'de> Deserialize<'de> for PartTarget {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        if let Some(p) = Part::from_name(&name) {
            return Ok(PartTarget::Part(p));
        }
        if let Some(g) = PascalPart::from_name(&name) {
            return Ok(PartTarget::Group(g));
        }
        let all: Vec<&str> = Part::ALL
            .iter()
            .map(|p| p.name())
            .chain(PascalPart::ALL[3..].iter().map(|g| g.name()))
            .collect();
        Err(serde::de::Error::custom(format!(
            "unknown part `{name}`; expected one of {}",
            all.join(", ")
        )))
    }
}

impl PartTarget {
    pub fn part(self) -> Part {
        match self {
            PartTarget::Part(p) => p,
            PartTarget::Group(g) => g.canonical_left(),
        }
    }
    /// True when this target carries a body side (or needs none: head, torso, background).
    pub fn has_side(self) -> bool {
        match self {
            PartTarget::Part(_) => true,
            PartTarget::Group(g) => matches!(g, PascalPart::Background | PascalPart::Head | PascalPart::Torso),
        }
    }
}

/// One model class, in channel order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassSpec {
    /// The model's own class name (documentation and error messages).
    pub name: String,
    /// Canonical part (`head`, `upper_arm_left`, ..., `background`) or Pascal group (`upper_arms`, ...).
    pub part: PartTarget,
}

/// A human-parsing model spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParserSpec {
    pub name: String,
    /// ONNX file; relative paths are relative to the spec file's folder.
    pub model: PathBuf,
    pub input: InputSpec,
    pub output: PartOutputSpec,
    /// Model classes in channel order.
    pub classes: Vec<ClassSpec>,
}

/// Grid decoding of an anchor-free detector output [1, anchors, 4 + objectness + classes].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorOutputSpec {
    /// Output tensor name.
    pub name: String,
    /// Grid strides in output order (YOLOX: 8, 16, 32); cells run row-major per stride.
    pub strides: Vec<u32>,
    /// Number of classes after the box and objectness columns.
    pub num_classes: usize,
    /// The class index that is "person" (COCO: 0).
    #[serde(default)]
    pub person_class: usize,
    /// Whether column 4 is an objectness score (score = objectness × class score).
    #[serde(default = "default_true")]
    pub objectness: bool,
    /// Whether the scores still need a sigmoid (YOLOX exports already apply it).
    #[serde(default)]
    pub apply_sigmoid: bool,
    /// Minimum person score to keep a box.
    #[serde(default = "default_score")]
    pub score_threshold: f32,
    /// Boxes overlapping a better one by more than this IoU are dropped.
    #[serde(default = "default_iou")]
    pub nms_iou: f32,
    /// At most this many boxes per image.
    #[serde(default = "default_max_det")]
    pub max_detections: usize,
}

fn default_true() -> bool {
    true
}
fn default_score() -> f32 {
    0.3
}
fn default_iou() -> f32 {
    0.45
}
fn default_max_det() -> usize {
    100
}

/// A person-detector model spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorSpec {
    pub name: String,
    /// ONNX file; relative paths are relative to the spec file's folder.
    pub model: PathBuf,
    pub input: InputSpec,
    pub output: DetectorOutputSpec,
}

fn spec_err(path: &Path, field: &str, message: impl Into<String>) -> ParseError {
    ParseError::Spec {
        path: path.to_owned(),
        field: field.to_owned(),
        message: message.into(),
    }
}

fn read_yaml<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ParseError> {
    let limits = Limits::default();
    let text = crate::limits::read_text_capped(path, limits.max_text_file_bytes).map_err(|e| ParseError::SpecIo {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    crate::limits::check_yaml_depth(&text, limits.max_yaml_depth).map_err(|m| spec_err(path, "(yaml)", m))?;
    serde_norway::from_str(&text).map_err(|e| spec_err(path, "(yaml)", e.to_string()))
}

fn resolve_model(path: &Path, model: &Path) -> PathBuf {
    if model.is_absolute() {
        model.to_owned()
    } else {
        path.parent().unwrap_or(Path::new(".")).join(model)
    }
}

impl InputSpec {
    fn validate(&self, path: &Path) -> Result<(), ParseError> {
        if self.name.trim().is_empty() {
            return Err(spec_err(path, "input.name", "must not be empty"));
        }
        match self.size {
            InputSize::Fixed { width, height } if width == 0 || height == 0 => {
                return Err(spec_err(
                    path,
                    "input.size.fixed",
                    format!("{width}x{height}: both sides must be > 0"),
                ));
            }
            InputSize::Dynamic { long_side, stride, .. } if stride == 0 || long_side == 0 => {
                return Err(spec_err(path, "input.size.dynamic", "stride and long_side must be > 0"));
            }
            _ => {}
        }
        // The model's input tensor (and its activations) grow with the square of these sides.
        let max = Limits::DEFAULT.max_model_input_side_px;
        let sides: &[(&str, u32)] = match &self.size {
            InputSize::Fixed { width, height } => &[("input.size.width", *width), ("input.size.height", *height)],
            InputSize::Dynamic { long_side, stride, offset } => &[
                ("input.size.long_side", *long_side),
                ("input.size.stride", *stride),
                ("input.size.offset", *offset),
            ],
        };
        if let Some((field, v)) = sides.iter().find(|(_, v)| *v > max) {
            return Err(spec_err(path, field, format!("{v} pixels is over the limit of {max}")));
        }
        let n = &self.normalise;
        if !n.scale.is_finite() || n.scale == 0.0 {
            return Err(spec_err(
                path,
                "input.normalise.scale",
                format!("{} must be finite and non-zero", n.scale),
            ));
        }
        if n.std.iter().any(|s| !s.is_finite() || *s == 0.0) || n.mean.iter().any(|m| !m.is_finite()) {
            return Err(spec_err(path, "input.normalise", "std must be finite and non-zero, mean finite"));
        }
        Ok(())
    }
}

fn check_prob(path: &Path, field: &str, v: f32) -> Result<(), ParseError> {
    if !(v > 0.0 && v < 1.0) {
        return Err(spec_err(path, field, format!("{v} must be in (0, 1)")));
    }
    Ok(())
}

impl ParserSpec {
    /// Reads and validates a parser spec; `model` becomes an absolute-or-spec-relative path.
    pub fn load(path: &Path) -> Result<ParserSpec, ParseError> {
        let mut spec: ParserSpec = read_yaml(path)?;
        spec.validate(path)?;
        spec.model = resolve_model(path, &spec.model);
        Ok(spec)
    }

    /// Checks the spec's own consistency (the model is checked when its session starts).
    pub fn validate(&self, path: &Path) -> Result<(), ParseError> {
        self.input.validate(path)?;
        if self.output.logits.trim().is_empty() {
            return Err(spec_err(path, "output.logits", "must not be empty"));
        }
        if self.classes.is_empty() {
            return Err(spec_err(path, "classes", "at least one class is needed"));
        }
        if self.classes.len() > 255 {
            return Err(spec_err(path, "classes", format!("{} classes; at most 255", self.classes.len())));
        }
        if let Some(p) = &self.output.person {
            check_prob(path, "output.person.threshold", p.threshold)?;
            if p.name.trim().is_empty() {
                return Err(spec_err(path, "output.person.name", "must not be empty"));
            }
        } else if !self.classes.iter().any(|c| c.part.part() == Part::Background) {
            return Err(spec_err(
                path,
                "classes",
                "without output.person, one class must map to `background` (otherwise every pixel is a person)",
            ));
        }
        if let Some(p) = self.output.min_class_probability {
            check_prob(path, "output.min_class_probability", p)?;
        }
        Ok(())
    }

    /// Canonical part id of each model class.
    pub fn class_parts(&self) -> Vec<u8> {
        self.classes.iter().map(|c| c.part.part().id()).collect()
    }

    /// True when every body class carries its side (BodyPix, LIP, ATR; not Pascal-Person-Part).
    pub fn has_left_right(&self) -> bool {
        self.classes.iter().all(|c| c.part.has_side())
    }
}

impl DetectorSpec {
    /// Reads and validates a detector spec.
    pub fn load(path: &Path) -> Result<DetectorSpec, ParseError> {
        let mut spec: DetectorSpec = read_yaml(path)?;
        spec.validate(path)?;
        spec.model = resolve_model(path, &spec.model);
        Ok(spec)
    }

    pub fn validate(&self, path: &Path) -> Result<(), ParseError> {
        self.input.validate(path)?;
        let o = &self.output;
        if o.strides.is_empty() || o.strides.contains(&0) {
            return Err(spec_err(path, "output.strides", "need at least one stride, all > 0"));
        }
        if o.num_classes == 0 || o.person_class >= o.num_classes {
            return Err(spec_err(
                path,
                "output.person_class",
                format!("{} must be < num_classes {}", o.person_class, o.num_classes),
            ));
        }
        check_prob(path, "output.score_threshold", o.score_threshold)?;
        check_prob(path, "output.nms_iou", o.nms_iou)?;
        if o.max_detections == 0 {
            return Err(spec_err(path, "output.max_detections", "must be > 0"));
        }
        if let InputSize::Fixed { width, height } = self.input.size {
            if let Some(s) = o.strides.iter().find(|s| width % **s != 0 || height % **s != 0) {
                return Err(spec_err(
                    path,
                    "output.strides",
                    format!("input {width}x{height} is not a multiple of stride {s}"),
                ));
            }
        }
        Ok(())
    }

    /// Number of grid cells (rows of the output) for an input of `width` × `height`.
    pub fn num_anchors(&self, width: u32, height: u32) -> usize {
        self.output.strides.iter().map(|s| ((width / s) * (height / s)) as usize).sum()
    }
}
