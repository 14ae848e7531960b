//! Spec-driven ONNX models: [`SpecParser`] (part labels) and [`SpecDetector`] (person boxes).
//! Sessions start from a spec and check the graph against it (input name, rank, element type,
//! channel count, fixed sizes; output names, ranks, channel counts) before any image is run.

use crate::image::{LabelImage, RgbImage};
use crate::parse::runtime::{RuntimeConfig, SessionPool};
use crate::parse::spec::{DetectorSpec, InputSize, InputSpec, Layout, ParserSpec};
use crate::parse::tensor::{decode_boxes, decode_parts, prepare_input, BoxDecode, Grid, InputTensor, PartDecode};
use crate::parse::{Detector, ParseError, Parser, PersonBox};
use ort::session::{OutputSelector, RunOptions, Session};
use ort::value::{TensorElementType, TensorRef, ValueType};
use std::path::{Path, PathBuf};

/// An output tensor copied out of the session: shape and row-major data.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputTensor {
    pub shape: Vec<i64>,
    pub data: Vec<f32>,
}

/// One ONNX model behind a session pool, with the outputs it reads.
pub struct OnnxModel {
    pool: SessionPool,
    input_name: String,
    outputs: Vec<String>,
}

fn tensor_dims(t: &ValueType) -> Option<(TensorElementType, Vec<i64>)> {
    match t {
        ValueType::Tensor { ty, shape, .. } => Some((*ty, shape.to_vec())),
        _ => None,
    }
}

fn mismatch(path: &Path, message: String) -> ParseError {
    ParseError::ModelMismatch {
        path: path.to_owned(),
        message,
    }
}

/// Checks the model's image input against the spec.
fn check_input(path: &Path, session: &Session, spec: &InputSpec) -> Result<(), ParseError> {
    let names: Vec<&str> = session.inputs().iter().map(|i| i.name()).collect();
    let input = session.inputs().iter().find(|i| i.name() == spec.name).ok_or_else(|| {
        mismatch(
            path,
            format!("spec input `{}` is not a model input (model inputs: {names:?})", spec.name),
        )
    })?;
    if names.len() != 1 {
        return Err(mismatch(
            path,
            format!("model has {} inputs {names:?}; bodyfuse feeds exactly one image", names.len()),
        ));
    }
    let (ty, dims) = tensor_dims(input.dtype()).ok_or_else(|| mismatch(path, format!("input `{}` is not a tensor", spec.name)))?;
    if ty != TensorElementType::Float32 {
        return Err(mismatch(path, format!("input `{}` is {ty:?}; float32 is supported", spec.name)));
    }
    if dims.len() != 4 {
        return Err(mismatch(
            path,
            format!(
                "input `{}` has rank {} ({dims:?}); an image input has rank 4",
                spec.name,
                dims.len()
            ),
        ));
    }
    let (c, h, w) = match spec.layout {
        Layout::Nchw => (dims[1], dims[2], dims[3]),
        Layout::Nhwc => (dims[3], dims[1], dims[2]),
    };
    if c != 3 && c >= 0 {
        return Err(mismatch(
            path,
            format!(
                "input `{}` {dims:?} has {c} channels in the spec's {:?} layout; expected 3",
                spec.name, spec.layout
            ),
        ));
    }
    if dims[0] > 1 {
        return Err(mismatch(
            path,
            format!("input `{}` {dims:?} has batch {}; batch 1 is fed", spec.name, dims[0]),
        ));
    }
    match spec.size {
        InputSize::Fixed { width, height } => {
            if (w >= 0 && w != width as i64) || (h >= 0 && h != height as i64) {
                return Err(mismatch(
                    path,
                    format!("input `{}` is {dims:?}; the spec's fixed size is {width}x{height}", spec.name),
                ));
            }
        }
        InputSize::Dynamic { .. } => {
            if w >= 0 || h >= 0 {
                return Err(mismatch(
                    path,
                    format!(
                        "input `{}` has a static size {dims:?}; give the spec a fixed `size: {{ width: .., height: .. }}`",
                        spec.name
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Checks an output exists, is float32, and has the expected rank; returns its dims.
fn check_output(path: &Path, session: &Session, name: &str, rank: usize) -> Result<Vec<i64>, ParseError> {
    let names: Vec<&str> = session.outputs().iter().map(|o| o.name()).collect();
    let out = session.outputs().iter().find(|o| o.name() == name).ok_or_else(|| {
        mismatch(
            path,
            format!("spec output `{name}` is not a model output (model outputs: {names:?})"),
        )
    })?;
    let (ty, dims) = tensor_dims(out.dtype()).ok_or_else(|| mismatch(path, format!("output `{name}` is not a tensor")))?;
    if ty != TensorElementType::Float32 {
        return Err(mismatch(path, format!("output `{name}` is {ty:?}; float32 is supported")));
    }
    if dims.len() != rank {
        return Err(mismatch(
            path,
            format!("output `{name}` has rank {} ({dims:?}); expected {rank}", dims.len()),
        ));
    }
    Ok(dims)
}

impl OnnxModel {
    /// Opens the sessions; `check` validates the graph against the spec with the first session.
    fn open(
        path: &Path,
        runtime: &RuntimeConfig,
        input_name: &str,
        outputs: Vec<String>,
        check: impl FnOnce(&Session) -> Result<(), ParseError>,
    ) -> Result<OnnxModel, ParseError> {
        let pool = SessionPool::open(path, runtime)?;
        pool.with(|s| check(&*s))?;
        Ok(OnnxModel {
            pool,
            input_name: input_name.to_owned(),
            outputs,
        })
    }

    pub fn path(&self) -> &Path {
        &self.pool.model_path
    }

    pub fn num_sessions(&self) -> usize {
        self.pool.len()
    }

    /// Runs the model on a prepared input; returns the spec's outputs in order.
    pub fn run(&self, input: &InputTensor) -> Result<Vec<OutputTensor>, ParseError> {
        let path = self.path().to_owned();
        let err = |e: String| ParseError::Inference {
            path: path.clone(),
            message: e,
        };
        let tensor = TensorRef::from_array_view((input.shape, input.data.as_slice())).map_err(|e| err(e.to_string()))?;
        let mut selector = OutputSelector::no_default();
        for o in &self.outputs {
            selector = selector.with(o.clone());
        }
        let options = RunOptions::new().map_err(|e| err(e.to_string()))?.with_outputs(selector);
        self.pool.with(|session| {
            let out = session
                .run_with_options(ort::inputs![self.input_name.as_str() => tensor], &options)
                .map_err(|e| err(e.to_string()))?;
            self.outputs
                .iter()
                .map(|name| {
                    let v = out
                        .get(name)
                        .ok_or_else(|| err(format!("output `{name}` missing from the results")))?;
                    let (shape, data) = v.try_extract_tensor::<f32>().map_err(|e| err(format!("output `{name}`: {e}")))?;
                    Ok(OutputTensor {
                        shape: shape.to_vec(),
                        data: data.to_vec(),
                    })
                })
                .collect()
        })
    }
}

/// A parser driven by a [`ParserSpec`] (BodyPix by default; SCHP/LIP/ATR exports by their specs).
pub struct SpecParser {
    pub spec: ParserSpec,
    model: OnnxModel,
    class_parts: Vec<u8>,
}

impl SpecParser {
    /// Loads a spec file and starts its model.
    pub fn from_spec_file(spec_path: &Path, runtime: &RuntimeConfig) -> Result<SpecParser, ParseError> {
        SpecParser::new(ParserSpec::load(spec_path)?, runtime)
    }

    /// Starts a model for an already loaded (and validated) spec.
    pub fn new(spec: ParserSpec, runtime: &RuntimeConfig) -> Result<SpecParser, ParseError> {
        let mut outputs = vec![spec.output.logits.clone()];
        if let Some(p) = &spec.output.person {
            if p.name != spec.output.logits {
                outputs.push(p.name.clone());
            }
        }
        let path = spec.model.clone();
        let n_classes = spec.classes.len() as i64;
        let model = OnnxModel::open(&path, runtime, &spec.input.name, outputs, |s| {
            check_input(&path, s, &spec.input)?;
            let channel_dim = |dims: &[i64]| match spec.output.layout {
                Layout::Nchw => dims[1],
                Layout::Nhwc => dims[3],
            };
            let dims = check_output(&path, s, &spec.output.logits, 4)?;
            let c = channel_dim(&dims);
            if c >= 0 && c != n_classes {
                return Err(mismatch(
                    &path,
                    format!(
                        "output `{}` {dims:?} has {c} channels; the spec lists {n_classes} classes",
                        spec.output.logits
                    ),
                ));
            }
            if let Some(p) = &spec.output.person {
                let dims = check_output(&path, s, &p.name, 4)?;
                let c = channel_dim(&dims);
                if c >= 0 && p.channel as i64 >= c {
                    return Err(mismatch(
                        &path,
                        format!("person output `{}` {dims:?} has no channel {}", p.name, p.channel),
                    ));
                }
            }
            Ok(())
        })?;
        let class_parts = spec.class_parts();
        Ok(SpecParser { spec, model, class_parts })
    }

    pub fn model_path(&self) -> &Path {
        self.model.path()
    }

    /// Runs the model and returns the raw outputs (logits, then the person output if separate).
    pub fn run_raw(&self, image: &RgbImage) -> Result<(InputTensor, Vec<OutputTensor>), ParseError> {
        let input = prepare_input(&self.spec.input, image)?;
        let out = self.model.run(&input)?;
        Ok((input, out))
    }

    /// Labels of one colour image (canonical part ids, colour resolution).
    pub fn parse_rgb(&self, image: &RgbImage) -> Result<LabelImage, ParseError> {
        let (input, out) = self.run_raw(image)?;
        let o = &self.spec.output;
        let bad = |name: &str, t: &OutputTensor| ParseError::Inference {
            path: self.model_path().to_owned(),
            message: format!("output `{name}` has shape {:?}, not a [1, ...] 4-D grid", t.shape),
        };
        let logits = Grid::from_tensor(&out[0].shape, &out[0].data, o.layout).ok_or_else(|| bad(&o.logits, &out[0]))?;
        if logits.channels != self.class_parts.len() {
            return Err(ParseError::Inference {
                path: self.model_path().to_owned(),
                message: format!(
                    "output `{}` has {} channels; the spec lists {} classes",
                    o.logits,
                    logits.channels,
                    self.class_parts.len()
                ),
            });
        }
        let person = match &o.person {
            None => None,
            Some(p) => {
                let t = if p.name == o.logits { &out[0] } else { &out[1] };
                let g = Grid::from_tensor(&t.shape, &t.data, o.layout).ok_or_else(|| bad(&p.name, t))?;
                let g = g.select_channel(p.channel).ok_or_else(|| bad(&p.name, t))?;
                if g.width != logits.width || g.height != logits.height {
                    return Err(ParseError::Inference {
                        path: self.model_path().to_owned(),
                        message: format!(
                            "person grid {}x{} differs from the logit grid {}x{}",
                            g.width, g.height, logits.width, logits.height
                        ),
                    });
                }
                Some(g)
            }
        };
        let threshold = o.person.as_ref().map_or(0.5, |p| p.threshold);
        let d = PartDecode {
            class_parts: &self.class_parts,
            person_logit_threshold: (threshold / (1.0 - threshold)).ln(),
            min_class_probability: o.min_class_probability,
            alignment: o.grid_alignment,
        };
        Ok(decode_parts(&logits, person.as_ref(), &input.geometry, &d))
    }
}

impl Parser for SpecParser {
    fn name(&self) -> &str {
        &self.spec.name
    }
    fn parse(&self, image: &RgbImage, _masks: Option<&LabelImage>) -> Result<LabelImage, ParseError> {
        self.parse_rgb(image)
    }
    fn has_left_right(&self) -> bool {
        self.spec.has_left_right()
    }
}

/// A person detector driven by a [`DetectorSpec`] (YOLOX-Nano by default).
pub struct SpecDetector {
    pub spec: DetectorSpec,
    model: OnnxModel,
}

impl SpecDetector {
    pub fn from_spec_file(spec_path: &Path, runtime: &RuntimeConfig) -> Result<SpecDetector, ParseError> {
        SpecDetector::new(DetectorSpec::load(spec_path)?, runtime)
    }

    pub fn new(spec: DetectorSpec, runtime: &RuntimeConfig) -> Result<SpecDetector, ParseError> {
        let path: PathBuf = spec.model.clone();
        let model = OnnxModel::open(&path, runtime, &spec.input.name, vec![spec.output.name.clone()], |s| {
            check_input(&path, s, &spec.input)?;
            let dims = check_output(&path, s, &spec.output.name, 3)?;
            let cols = 4 + spec.output.objectness as i64 + spec.output.num_classes as i64;
            if dims[2] >= 0 && dims[2] != cols {
                return Err(mismatch(
                    &path,
                    format!(
                        "output `{}` {dims:?} has {} columns; the spec implies {cols}",
                        spec.output.name, dims[2]
                    ),
                ));
            }
            if let InputSize::Fixed { width, height } = spec.input.size {
                let n = spec.num_anchors(width, height) as i64;
                if dims[1] >= 0 && dims[1] != n {
                    return Err(mismatch(
                        &path,
                        format!(
                            "output `{}` {dims:?} has {} rows; strides {:?} give {n}",
                            spec.output.name, dims[1], spec.output.strides
                        ),
                    ));
                }
            }
            Ok(())
        })?;
        Ok(SpecDetector { spec, model })
    }

    pub fn model_path(&self) -> &Path {
        self.model.path()
    }

    pub fn detect_rgb(&self, image: &RgbImage) -> Result<Vec<PersonBox>, ParseError> {
        let input = prepare_input(&self.spec.input, image)?;
        let out = self.model.run(&input)?;
        let o = &self.spec.output;
        let d = BoxDecode {
            strides: &o.strides,
            num_classes: o.num_classes,
            person_class: o.person_class,
            objectness: o.objectness,
            apply_sigmoid: o.apply_sigmoid,
            score_threshold: o.score_threshold,
            nms_iou: o.nms_iou,
            max_detections: o.max_detections,
        };
        decode_boxes(&out[0].data, &input.geometry, &d).ok_or_else(|| ParseError::Inference {
            path: self.model_path().to_owned(),
            message: format!(
                "output `{}` shape {:?} does not match strides {:?} for input {:?}",
                o.name, out[0].shape, o.strides, input.shape
            ),
        })
    }
}

impl Detector for SpecDetector {
    fn name(&self) -> &str {
        &self.spec.name
    }
    fn detect(&self, image: &RgbImage) -> Result<Vec<PersonBox>, ParseError> {
        self.detect_rgb(image)
    }
}
