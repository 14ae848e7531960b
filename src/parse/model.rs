//! Spec-driven ONNX models: [`SpecParser`] (part labels) and [`SpecDetector`] (person boxes).
//! Sessions start from a spec and check the graph against it (input name, rank, element type,
//! channel count, fixed sizes; output names, ranks, channel counts) before any image is run.

use crate::image::{LabelImage, RgbImage};
use crate::parse::crops::{crop_region, resample_crop, CropRegion, ParsingConfig, PasteBoard, PersonLabels};
use crate::parse::runtime::{RuntimeConfig, SessionPool};
use crate::parse::soft::decode_soft;
use crate::parse::spec::{DetectorSpec, InputSize, InputSpec, Layout, ParserSpec, ResizeMode};
use crate::parse::tensor::{
    decode_boxes, decode_parts, decode_parts_window, prepare_input, upsample_channel, BoxDecode, Grid, InputGeometry, InputTensor,
    PartDecode,
};
use crate::parse::{Detector, ParseError, Parser, PersonBox, SoftParse};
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
    /// The input's batch dimension is free: [`OnnxModel::run_batch`] may stack images.
    pub batchable: bool,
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
        let batchable = pool.with(|s| {
            s.inputs()
                .iter()
                .find(|i| i.name() == input_name)
                .and_then(|i| tensor_dims(i.dtype()))
                .is_some_and(|(_, dims)| dims.first().is_some_and(|d| *d < 0))
        });
        Ok(OnnxModel {
            pool,
            input_name: input_name.to_owned(),
            outputs,
            batchable,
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

impl OnnxModel {
    /// Runs the model once on inputs of one shape stacked along the batch axis; returns each
    /// input's outputs (batch 1 shapes), in order.
    pub fn run_batch(&self, inputs: &[InputTensor]) -> Result<Vec<Vec<OutputTensor>>, ParseError> {
        let err = |message: String| ParseError::Inference {
            path: self.path().to_owned(),
            message,
        };
        let Some(first) = inputs.first() else { return Ok(Vec::new()) };
        if inputs.iter().any(|i| i.shape != first.shape || i.shape[0] != 1) {
            return Err(err("batched inputs must share one batch-1 shape".into()));
        }
        let n = inputs.len();
        let mut data = Vec::with_capacity(first.data.len() * n);
        for i in inputs {
            data.extend_from_slice(&i.data);
        }
        let mut shape = first.shape;
        shape[0] = n as i64;
        let stacked = InputTensor {
            shape,
            data,
            geometry: first.geometry,
        };
        let out = self.run(&stacked)?;
        let mut per_item: Vec<Vec<OutputTensor>> = vec![Vec::with_capacity(out.len()); n];
        for (name, t) in self.outputs.iter().zip(out) {
            if t.shape.first() != Some(&(n as i64)) || t.data.len() % n != 0 {
                return Err(err(format!("output `{name}` has shape {:?} for a batch of {n}", t.shape)));
            }
            let step = t.data.len() / n;
            let mut one = t.shape.clone();
            one[0] = 1;
            for (k, chunk) in t.data.chunks_exact(step).enumerate() {
                per_item[k].push(OutputTensor {
                    shape: one.clone(),
                    data: chunk.to_vec(),
                });
            }
        }
        Ok(per_item)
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
        let (logits, person) = self.output_grids(&out)?;
        Ok(decode_parts(&logits, person.as_ref(), &input.geometry, &self.part_decode()))
    }

    /// Labels and soft labels of one colour image (one model run; see [`crate::parse::soft`]).
    pub fn parse_soft_rgb(&self, image: &RgbImage) -> Result<SoftParse, ParseError> {
        let (input, out) = self.run_raw(image)?;
        let (logits, person) = self.output_grids(&out)?;
        let decode = self.part_decode();
        let labels = decode_parts(&logits, person.as_ref(), &input.geometry, &decode);
        let soft = decode_soft(&logits, person.as_ref(), &input.geometry, &decode);
        Ok(SoftParse { labels, soft: Some(soft) })
    }

    fn part_decode(&self) -> PartDecode<'_> {
        let o = &self.spec.output;
        let threshold = o.person.as_ref().map_or(0.5, |p| p.threshold);
        PartDecode {
            class_parts: &self.class_parts,
            person_logit_threshold: (threshold / (1.0 - threshold)).ln(),
            min_class_probability: o.min_class_probability,
            alignment: o.grid_alignment,
        }
    }

    /// The logit grid and the person grid (if the spec has one) of one image's outputs, checked.
    fn output_grids(&self, out: &[OutputTensor]) -> Result<(Grid, Option<Grid>), ParseError> {
        let o = &self.spec.output;
        let bad = |name: &str, t: &OutputTensor| ParseError::Inference {
            path: self.model_path().to_owned(),
            message: format!("output `{name}` has shape {:?}, not a [1, ...] 4-D grid", t.shape),
        };
        let first = out.first().ok_or_else(|| ParseError::Inference {
            path: self.model_path().to_owned(),
            message: "the model returned no output".into(),
        })?;
        let logits = Grid::from_tensor(&first.shape, &first.data, o.layout).ok_or_else(|| bad(&o.logits, first))?;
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
                let t = if p.name == o.logits {
                    first
                } else {
                    out.get(1).ok_or_else(|| bad(&p.name, first))?
                };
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
        Ok((logits, person))
    }

    /// Model input size of a crop: the spec's fixed size, or the configured crop size.
    pub fn crop_input_size(&self, cfg: &ParsingConfig) -> (u32, u32) {
        match self.spec.input.size {
            InputSize::Fixed { width, height } => (width, height),
            InputSize::Dynamic { .. } => (cfg.crop_width_px, cfg.crop_height_px),
        }
    }

    /// Per-person parsing (see [`crate::parse::crops`]): one crop per box, in one batched model
    /// run when `cfg.batch` and the model's batch size is free, labels pasted back with the box's
    /// instance (box k → k + 1; at most 255 boxes are parsed).
    pub fn parse_persons_rgb(&self, image: &RgbImage, boxes: &[PersonBox], cfg: &ParsingConfig) -> Result<PersonLabels, ParseError> {
        let (iw, ih) = self.crop_input_size(cfg);
        let mut board = PasteBoard::new(image.width, image.height);
        let boxes = &boxes[..boxes.len().min(255)];
        let regions: Vec<CropRegion> = boxes
            .iter()
            .map(|b| crop_region(b, image.width, image.height, cfg.crop_margin, iw, ih))
            .collect();
        let crop_spec = InputSpec {
            size: InputSize::Fixed { width: iw, height: ih },
            resize: ResizeMode::Stretch,
            ..self.spec.input.clone()
        };
        let inputs: Vec<InputTensor> = regions
            .iter()
            .map(|r| prepare_input(&crop_spec, &resample_crop(image, r, iw, ih)))
            .collect::<Result<_, _>>()?;
        let outputs: Vec<Vec<OutputTensor>> = if cfg.batch && self.model.batchable && inputs.len() > 1 {
            self.model.run_batch(&inputs)?
        } else {
            inputs.iter().map(|i| self.model.run(i)).collect::<Result<_, _>>()?
        };
        let decode = self.part_decode();
        for (k, (r, out)) in regions.iter().zip(&outputs).enumerate() {
            let (logits, person) = self.output_grids(out)?;
            // The region's own pixel grid (its origin is a whole image pixel).
            let (rw, rh) = (r.width.ceil().max(1.0) as u32, r.height.ceil().max(1.0) as u32);
            let geometry = InputGeometry {
                image_width: rw,
                image_height: rh,
                input_width: iw,
                input_height: ih,
                content_width: iw,
                content_height: ih,
                scale_x: iw as f64 / r.width,
                scale_y: ih as f64 / r.height,
            };
            // Only the paste window is decoded (in region pixels), not the aspect padding.
            let (ox, oy) = (r.x0 as i64, r.y0 as i64);
            let to_region = |v: u32, o: i64| (v as i64 - o).max(0) as u32;
            let [px0, py0, px1, py1] = r.paste;
            let window = [to_region(px0, ox), to_region(py0, oy), to_region(px1, ox), to_region(py1, oy)];
            let labels = decode_parts_window(&logits, person.as_ref(), &geometry, &decode, window);
            let person_logit = match &person {
                Some(p) => upsample_channel(p, &geometry, decode.alignment, window),
                None => vec![0.0; labels.data.len()],
            };
            // The window's origin as decode_parts_window clamps it to the region.
            let (wx, wy) = (
                ox + window[0].min(window[2].min(rw)) as i64,
                oy + window[1].min(window[3].min(rh)) as i64,
            );
            let (ww, wh) = (labels.width as i64, labels.height as i64);
            let local = |u: u32, v: u32| -> Option<usize> {
                let (x, y) = (u as i64 - wx, v as i64 - wy);
                (x >= 0 && y >= 0 && x < ww && y < wh).then(|| y as usize * ww as usize + x as usize)
            };
            board.paste(
                r,
                (k + 1) as u8,
                |u, v| local(u, v).map_or(0, |i| labels.data[i]),
                |u, v| local(u, v).map_or(f32::NEG_INFINITY, |i| person_logit[i]),
            );
        }
        Ok(board.finish())
    }
}

impl Parser for SpecParser {
    fn name(&self) -> &str {
        &self.spec.name
    }
    fn parse(&self, image: &RgbImage, _masks: Option<&LabelImage>) -> Result<LabelImage, ParseError> {
        self.parse_rgb(image)
    }
    fn parse_soft(&self, image: &RgbImage, _masks: Option<&LabelImage>) -> Result<SoftParse, ParseError> {
        self.parse_soft_rgb(image)
    }
    fn has_left_right(&self) -> bool {
        self.spec.has_left_right()
    }
    fn parse_persons(
        &self,
        image: &RgbImage,
        boxes: &[PersonBox],
        cfg: &ParsingConfig,
        _masks: Option<&LabelImage>,
    ) -> Result<PersonLabels, ParseError> {
        self.parse_persons_rgb(image, boxes, cfg)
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
