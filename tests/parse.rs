//! Parsing and detection: spec adapter layouts (tiny ONNX models), spec/model validation, the
//! runtime library search, the masks backend, and the shipped models on real photos.

use bodyfuse::cv;
use bodyfuse::image::{LabelImage, RgbImage};
use bodyfuse::parse::runtime::{resolve_library, RuntimeConfig};
use bodyfuse::parse::spec::{GridAlignment, InputSize, InputSpec, Layout, ResizeMode};
use bodyfuse::parse::tensor::{
    axis_taps, decode_boxes, decode_parts, decode_parts_window, nms, prepare_input, BoxDecode, Grid, InputGeometry, PartDecode,
};
use bodyfuse::parse::{
    self, Detector, MaskParser, ParseError, ParseMode, Parser, ParsingConfig, PersonBox, SpecDetector, SpecParser, ViewInput,
};
use bodyfuse::parts::Part;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}
fn data(name: &str) -> PathBuf {
    root().join("tests/data/parse").join(name)
}

/// A deterministic 8x6 image whose channels differ at every pixel (no argmax ties).
fn pattern_image() -> RgbImage {
    let (w, h) = (8u32, 6u32);
    let mut img = RgbImage::new(w, h, 3);
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            let px = img.pixel_mut(u, v);
            px[0] = ((i * 37 + 11) % 251) as u8;
            px[1] = ((i * 91 + 3) % 241) as u8;
            px[2] = ((i * 53 + 29) % 239) as u8;
        }
    }
    img
}

fn write_spec(dir: &Path, name: &str, yaml: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, yaml).unwrap();
    p
}

const NORM: &str = "normalise: { scale: 0.00392156862745098, mean: [0.25, 0.5, 0.125], std: [0.5, 0.25, 2.0] }";

fn norm(p: u8, c: usize) -> f32 {
    let (mean, std) = ([0.25f32, 0.5, 0.125], [0.5f32, 0.25, 2.0]);
    (p as f32 * 0.00392156862745098f32 - mean[c]) / std[c]
}

fn nchw_spec(dir: &Path, logits: &str, classes: &str, extra_input: &str) -> PathBuf {
    let yaml = format!(
        "name: tiny_nchw\nmodel: {}\ninput:\n  name: pixels\n  layout: nchw\n  colour: rgb\n  size: {{ width: 8, height: 6 }}\n  {NORM}\n{extra_input}output:\n  logits: {logits}\n  layout: nchw\nclasses:\n{classes}",
        data("tiny_nchw.onnx").display()
    );
    write_spec(dir, "tiny_nchw.yaml", &yaml)
}

const ECHO3: &str = "  - { name: c0, part: background }\n  - { name: c1, part: head }\n  - { name: c2, part: torso }\n";
const CLS4: &str = "  - { name: bg, part: background }\n  - { name: r, part: head }\n  - { name: g, part: torso }\n  - { name: b, part: upper_arm_left }\n";

#[test]
fn nchw_rgb_input_tensor_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let p = SpecParser::from_spec_file(&nchw_spec(dir.path(), "echo", ECHO3, ""), &RuntimeConfig::default()).unwrap();
    let img = pattern_image();
    let (input, out) = p.run_raw(&img).unwrap();
    assert_eq!(input.shape, [1, 3, 6, 8]);
    assert_eq!(out[0].shape, vec![1, 3, 6, 8]);
    for c in 0..3 {
        for v in 0..6u32 {
            for u in 0..8u32 {
                let got = out[0].data[c * 48 + (v * 8 + u) as usize];
                assert_eq!(got, norm(img.pixel(u, v)[c], c), "channel {c} pixel ({u},{v})");
            }
        }
    }
}

fn expected_argmax(img: &RgbImage, order: [usize; 3], parts: [Part; 4]) -> Vec<u8> {
    (0..img.len_pixels())
        .map(|i| {
            let px = &img.data[i * 3..i * 3 + 3];
            let vals: Vec<f32> = (0..3).map(|c| norm(px[order[c]], c)).collect();
            let (mut best, mut bv) = (0usize, 0.0f32);
            for (c, v) in vals.iter().enumerate() {
                if *v > bv {
                    bv = *v;
                    best = c + 1;
                }
            }
            parts[best].id()
        })
        .collect()
}

#[test]
fn nchw_rgb_argmax_maps_classes_to_parts() {
    let dir = tempfile::tempdir().unwrap();
    let p = SpecParser::from_spec_file(&nchw_spec(dir.path(), "logits", CLS4, ""), &RuntimeConfig::default()).unwrap();
    let img = pattern_image();
    let labels = p.parse(&img, None).unwrap();
    assert_eq!((labels.width, labels.height, labels.channels), (8, 6, 1));
    let expected = expected_argmax(&img, [0, 1, 2], [Part::Background, Part::Head, Part::Torso, Part::UpperArmLeft]);
    assert_eq!(labels.data, expected);
    // The pattern reaches every class, so a swapped channel order could not pass.
    for part in [Part::Background, Part::Head, Part::Torso, Part::UpperArmLeft] {
        assert!(expected.contains(&part.id()), "{part:?} never wins: pattern too weak");
    }
}

fn nhwc_spec(dir: &Path, size: &str, logits: &str, person: &str, classes: &str) -> PathBuf {
    let yaml = format!(
        "name: tiny_nhwc\nmodel: {}\ninput:\n  name: image\n  layout: nhwc\n  colour: bgr\n  size: {size}\n  {NORM}\noutput:\n  logits: {logits}\n  layout: nhwc\n{person}classes:\n{classes}",
        data("tiny_nhwc.onnx").display()
    );
    write_spec(dir, "tiny_nhwc.yaml", &yaml)
}

#[test]
fn nhwc_bgr_dynamic_input_and_person_logit() {
    let dir = tempfile::tempdir().unwrap();
    let rt = RuntimeConfig::default();
    let img = pattern_image();
    // Echo: NHWC, model channel c = image channel 2 - c.
    let spec = nhwc_spec(dir.path(), "{ long_side: 8, stride: 1, offset: 0 }", "echo", "", ECHO3);
    let p = SpecParser::from_spec_file(&spec, &rt).unwrap();
    let (input, out) = p.run_raw(&img).unwrap();
    assert_eq!(input.shape, [1, 6, 8, 3]);
    for i in 0..48 {
        for c in 0..3 {
            assert_eq!(out[0].data[i * 3 + c], norm(img.data[i * 3 + 2 - c], c), "pixel {i} channel {c}");
        }
    }
    // Person logit = sum of the normalised channels; threshold 0.5 means logit > 0.
    let spec = nhwc_spec(
        dir.path(),
        "{ long_side: 8, stride: 1, offset: 0 }",
        "logits",
        "  person: { name: person, threshold: 0.5 }\n",
        CLS4,
    );
    let p = SpecParser::from_spec_file(&spec, &rt).unwrap();
    let labels = p.parse(&img, None).unwrap();
    let parts = [Part::Background, Part::Head, Part::Torso, Part::UpperArmLeft];
    let argmax = expected_argmax(&img, [2, 1, 0], parts);
    let mut n_bg = 0;
    for i in 0..48 {
        let px = &img.data[i * 3..i * 3 + 3];
        let sum: f32 = (0..3).map(|c| norm(px[2 - c], c)).sum();
        let want = if sum > 0.0 { argmax[i] } else { 0 };
        n_bg += (want == 0) as usize;
        assert_eq!(labels.data[i], want, "pixel {i}, person logit {sum}");
    }
    assert!(n_bg > 0 && n_bg < 48, "pattern must have person and non-person pixels ({n_bg})");
}

#[test]
fn dynamic_size_follows_the_stride_rule() {
    let dir = tempfile::tempdir().unwrap();
    let spec = nhwc_spec(dir.path(), "{ long_side: 33, stride: 16, offset: 1 }", "echo", "", ECHO3);
    let p = SpecParser::from_spec_file(&spec, &RuntimeConfig::default()).unwrap();
    let (input, out) = p.run_raw(&pattern_image()).unwrap();
    assert_eq!(input.shape, [1, 17, 33, 3]);
    assert_eq!(out[0].shape, vec![1, 17, 33, 3]);
    // BodyPix-style sizes for common frames.
    let s = InputSize::Dynamic {
        long_side: 481,
        stride: 16,
        offset: 1,
    };
    assert_eq!(s.for_image(640, 480), (481, 353));
    assert_eq!(s.for_image(1920, 1080), (481, 273));
    for (w, h) in [(640, 480), (1280, 720), (100, 37)] {
        let (a, b) = s.for_image(w, h);
        assert_eq!((a % 16, b % 16), (1, 1));
    }
}

#[test]
fn letterbox_pads_bottom_right_with_normalised_pad_value() {
    let spec = InputSpec {
        name: "x".into(),
        layout: Layout::Nchw,
        colour: bodyfuse::parse::spec::ColourOrder::Bgr,
        size: InputSize::Fixed { width: 16, height: 16 },
        resize: ResizeMode::Letterbox,
        pad_value: 114,
        normalise: Default::default(),
    };
    let img = RgbImage::filled(8, 4, 3, 7);
    let t = prepare_input(&spec, &img).unwrap();
    assert_eq!((t.geometry.content_width, t.geometry.content_height), (16, 8));
    assert_eq!(t.geometry.scale_x, 2.0);
    for c in 0..3 {
        for y in 0..16 {
            for x in 0..16 {
                let want = if y < 8 { 7.0 } else { 114.0 };
                assert_eq!(t.data[c * 256 + y * 16 + x], want, "c{c} ({x},{y})");
            }
        }
    }
}

fn spec_error(yaml: &str) -> ParseError {
    let dir = tempfile::tempdir().unwrap();
    let p = write_spec(dir.path(), "bad.yaml", yaml);
    match bodyfuse::parse::ParserSpec::load(&p) {
        Ok(_) => panic!("spec accepted:\n{yaml}"),
        Err(e) => e,
    }
}

#[test]
fn spec_validation_errors_name_the_field() {
    let good = std::fs::read_to_string(root().join("models/bodypix.yaml")).unwrap();
    bodyfuse::parse::ParserSpec::load(&root().join("models/bodypix.yaml")).unwrap();
    let cases = [
        (
            good.replace("resize: stretch", "resize: stretch\n  colour_space: srgb"),
            "colour_space",
        ),
        (good.replace("std: [1.0, 1.0, 1.0]", "std: [1.0, 0.0, 1.0]"), "input.normalise"),
        (good.replace("threshold: 0.5", "threshold: 1.5"), "output.person.threshold"),
        (good.replace("layout: nhwc            # [1, H, W, 3]", "layout: hwc"), "hwc"),
        (good.replace("part: foot_right", "part: tail"), "tail"),
        (good.replace("offset: 1 }", "offset: 1, pad: 2 }"), "InputSize"),
        (
            good.replace("  person: { name: segments, channel: 0, threshold: 0.5 }", ""),
            "background",
        ),
    ];
    for (yaml, needle) in cases {
        let e = spec_error(&yaml);
        assert!(matches!(e, ParseError::Spec { .. }), "{e}");
        assert!(e.to_string().contains(needle), "error `{e}` should mention `{needle}`");
    }
    let e = spec_error("name: x\nmodel: m.onnx\ninput: {name: a, layout: nchw, colour: rgb, size: {width: 4, height: 4}}\noutput: {logits: y, layout: nchw}\nclasses: []\n");
    assert!(e.to_string().contains("classes"), "{e}");
    // Every shipped and example spec loads.
    for s in ["bodypix.yaml", "schp_pascal.yaml", "lip.yaml", "atr.yaml"] {
        let spec = bodyfuse::parse::ParserSpec::load(&root().join("models").join(s)).unwrap_or_else(|e| panic!("{s}: {e}"));
        // Only BodyPix gives every class a side; LIP/ATR have side-less clothing classes (pants, gloves).
        assert_eq!(spec.has_left_right(), s == "bodypix.yaml", "{s}");
    }
    assert_eq!(
        bodyfuse::parse::ParserSpec::load(&root().join("models/lip.yaml"))
            .unwrap()
            .classes
            .len(),
        20
    );
    assert_eq!(
        bodyfuse::parse::ParserSpec::load(&root().join("models/atr.yaml"))
            .unwrap()
            .classes
            .len(),
        18
    );
    assert_eq!(
        bodyfuse::parse::ParserSpec::load(&root().join("models/schp_pascal.yaml"))
            .unwrap()
            .classes
            .len(),
        7
    );
    bodyfuse::parse::DetectorSpec::load(&root().join("models/yolox_nano.yaml")).unwrap();
}

#[test]
fn model_is_checked_against_its_spec_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let rt = RuntimeConfig::default();
    let base = nchw_spec(dir.path(), "logits", CLS4, "");
    let text = std::fs::read_to_string(&base).unwrap();
    let cases = [
        (text.replace("name: pixels", "name: image"), "not a model input"),
        (text.replace("layout: nchw\n  colour", "layout: nhwc\n  colour"), "channels"),
        (text.replace("width: 8, height: 6", "width: 6, height: 8"), "fixed size"),
        (text.replace("logits: logits", "logits: scores"), "not a model output"),
        (text.replace("  - { name: b, part: upper_arm_left }\n", ""), "3 classes"),
        (
            text.replace("size: { width: 8, height: 6 }", "size: { long_side: 8, stride: 1, offset: 0 }"),
            "static size",
        ),
    ];
    for (yaml, needle) in cases {
        let p = write_spec(dir.path(), "case.yaml", &yaml);
        match SpecParser::from_spec_file(&p, &rt) {
            Ok(_) => panic!("accepted a mismatching spec (expected `{needle}`)"),
            Err(e) => {
                assert!(matches!(e, ParseError::ModelMismatch { .. }), "{e}");
                assert!(e.to_string().contains(needle), "`{e}` should mention `{needle}`");
            }
        }
    }
    let p = write_spec(dir.path(), "missing.yaml", &text.replace("tiny_nchw.onnx", "no_such_model.onnx"));
    assert!(matches!(SpecParser::from_spec_file(&p, &rt), Err(ParseError::ModelLoad { .. })));
}

#[test]
fn runtime_library_resolution() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere/libonnxruntime.so.1.31.1");
    match resolve_library(Some(&missing), None, &[]) {
        Err(ParseError::RuntimeNotFound { searched }) => assert_eq!(searched, vec![missing.clone()]),
        other => panic!("{other:?}"),
    }
    match resolve_library(None, Some(missing.clone().into_os_string()), &[dir.path().to_owned()]) {
        Err(ParseError::RuntimeNotFound { searched }) => assert_eq!(searched, vec![missing.clone()]),
        other => panic!("{other:?}"),
    }
    let e = resolve_library(None, None, &[dir.path().to_owned()]).unwrap_err();
    assert!(e.to_string().contains(".ort/onnxruntime/capi"), "{e}");
    // The repository layout is found from a root or an ancestor given as a root.
    let capi = dir.path().join("repo/.ort/onnxruntime/capi");
    std::fs::create_dir_all(&capi).unwrap();
    std::fs::write(capi.join("libonnxruntime.so.1.31.1"), b"x").unwrap();
    let found = resolve_library(None, None, &[dir.path().to_owned(), dir.path().join("repo")]).unwrap();
    assert_eq!(found, capi.join("libonnxruntime.so.1.31.1"));
}

#[test]
fn cli_reports_a_missing_or_broken_runtime_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("libonnxruntime.so.1.31.1");
    std::fs::write(&broken, b"not a library").unwrap();
    for (lib, needle) in [
        (dir.path().join("absent.so"), "ONNX Runtime library not found"),
        (broken, "cannot load ONNX Runtime"),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
            .current_dir(dir.path())
            .env("ORT_DYLIB_PATH", &lib)
            .args([
                "parse",
                data("pexels-fauxels-3184419.jpg").to_str().unwrap(),
                "--out",
                "out",
                "--spec",
            ])
            .arg(root().join("models/bodypix.yaml"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(stderr.contains(needle), "stderr: {stderr}");
        assert!(!stderr.contains("panicked"), "stderr: {stderr}");
    }
}

#[test]
fn masks_backend_checks_and_passes_labels() {
    let img = RgbImage::new(4, 3, 3);
    let mut m = LabelImage::new(4, 3, 1);
    m.data[5] = Part::Head.id();
    m.data[6] = Part::FootRight.id();
    let p = MaskParser::new();
    assert_eq!(p.parse(&img, Some(&m)).unwrap(), m);
    assert!(matches!(p.parse(&img, None), Err(ParseError::MissingMasks)));
    assert!(matches!(
        p.parse(&RgbImage::new(5, 3, 3), Some(&m)),
        Err(ParseError::MaskFormat { .. })
    ));
    let mut bad = m.clone();
    bad.data[0] = 15;
    assert!(p.parse(&img, Some(&bad)).unwrap_err().to_string().contains("(0, 0)"));
    // Pascal ids (0..6) remapped to canonical parts.
    let pascal = MaskParser::with_remap(&[0, 1, 2, 3, 5, 9, 11]).unwrap();
    let mut pm = LabelImage::new(4, 3, 1);
    pm.data[1] = 4;
    pm.data[2] = 6;
    let out = pascal.parse(&img, Some(&pm)).unwrap();
    assert_eq!(
        (out.data[1], out.data[2], out.data[0]),
        (Part::LowerArmLeft.id(), Part::LowerLegLeft.id(), 0)
    );
    pm.data[3] = 7;
    assert!(pascal.parse(&img, Some(&pm)).is_err());
}

#[test]
fn bilinear_taps_and_box_decode() {
    // Corners alignment: 33 input px, 3 cells (stride 16); an image the same size as the input.
    let t = axis_taps(33, 1.0, 33, 3, GridAlignment::Corners);
    assert_eq!((t[0].i0, t[0].w1), (0, 0.0));
    assert_eq!((t[8].i0, t[8].i1, t[8].w1), (0, 1, 0.5));
    assert_eq!((t[16].i0, t[16].w1), (1, 0.0));
    assert_eq!((t[32].i0, t[32].i1, t[32].w1), (2, 2, 0.0));
    // Centers alignment, 2x upsampling: pixel 1 sits at cell 0.25.
    let t = axis_taps(8, 1.0, 8, 4, GridAlignment::Centers);
    assert_eq!((t[1].i0, t[1].i1, t[1].w1), (0, 1, 0.25));
    assert_eq!(t[0].w1, 0.0);

    // Box decode on a 32x32 letterboxed input of a 64x32 image (scale 0.5).
    let spec = InputSpec {
        name: "x".into(),
        layout: Layout::Nchw,
        colour: bodyfuse::parse::spec::ColourOrder::Bgr,
        size: InputSize::Fixed { width: 32, height: 32 },
        resize: ResizeMode::Letterbox,
        pad_value: 114,
        normalise: Default::default(),
    };
    let g = InputGeometry::new(&spec, 64, 32);
    assert_eq!((g.content_width, g.content_height, g.scale_x), (32, 16, 0.5));
    let strides = [8u32, 16];
    let cols = 4 + 1 + 2;
    let mut rows = vec![0f32; (16 + 4) * cols];
    // Stride-8 cell (gx 1, gy 0): centre (1.5 * 8, 0.5 * 8) = (12, 4), size 8 x 4 input px.
    let r = &mut rows[cols..2 * cols];
    r.copy_from_slice(&[0.5, 0.5, 0.0, (0.5f32).ln(), 0.9, 0.8, 0.1]);
    // A class-1 (not person) detection elsewhere is ignored.
    rows[17 * cols..18 * cols].copy_from_slice(&[0.5, 0.5, 0.0, 0.0, 0.9, 0.1, 0.9]);
    let d = BoxDecode {
        strides: &strides,
        num_classes: 2,
        person_class: 0,
        objectness: true,
        apply_sigmoid: false,
        score_threshold: 0.3,
        nms_iou: 0.45,
        max_detections: 10,
    };
    let boxes = decode_boxes(&rows, &g, &d).unwrap();
    assert_eq!(boxes.len(), 1);
    let b = boxes[0];
    assert!((b.score - 0.72).abs() < 1e-6);
    let want = [16.0, 4.0, 32.0, 12.0];
    for k in 0..4 {
        assert!((b.box_px[k] - want[k]).abs() < 1e-4, "{:?} vs {want:?}", b.box_px);
    }
    assert!(decode_boxes(&rows[..cols * 5], &g, &d).is_none());
    // NMS keeps the better of two overlapping boxes and a separate one.
    let kept = nms(
        vec![
            PersonBox {
                box_px: [0.0, 0.0, 10.0, 10.0],
                score: 0.5,
            },
            PersonBox {
                box_px: [1.0, 0.0, 11.0, 10.0],
                score: 0.9,
            },
            PersonBox {
                box_px: [20.0, 0.0, 30.0, 10.0],
                score: 0.4,
            },
        ],
        0.45,
        10,
    );
    assert_eq!(kept.iter().map(|b| b.score).collect::<Vec<_>>(), vec![0.9, 0.4]);
    let json = serde_json::to_string(&kept[0]).unwrap();
    assert_eq!(json, r#"{"box":[1.0,0.0,11.0,10.0],"score":0.9}"#);
}

// ---- The shipped models on real photos ----

fn models() -> &'static (SpecParser, SpecDetector) {
    static M: OnceLock<(SpecParser, SpecDetector)> = OnceLock::new();
    M.get_or_init(|| {
        let rt = RuntimeConfig {
            intra_threads: 2,
            ..RuntimeConfig::default()
        };
        (
            SpecParser::from_spec_file(&root().join("models/bodypix.yaml"), &rt).unwrap(),
            SpecDetector::from_spec_file(&root().join("models/yolox_nano.yaml"), &rt).unwrap(),
        )
    })
}

fn centroid_v(labels: &LabelImage, b: &[f32; 4], parts: &[Part]) -> Option<(f64, usize)> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in b[1].max(0.0) as u32..(b[3] as u32).min(labels.height) {
        for u in b[0].max(0.0) as u32..(b[2] as u32).min(labels.width) {
            if parts.iter().any(|p| p.id() == labels.get(u, v)) {
                s += v as f64;
                n += 1;
            }
        }
    }
    (n > 0).then(|| (s / n as f64, n))
}

#[test]
fn detector_finds_the_people_in_the_photos() {
    let (_, det) = models();
    for (name, n) in [
        ("pexels-fauxels-3184419.jpg", 5),
        ("pexels-jack-sparrow-4046265.jpg", 2),
        ("pexels-karolina-grabowska-4378882.jpg", 1),
    ] {
        let img = cv::read_rgb(&data(name)).unwrap();
        let boxes = det.detect(&img).unwrap();
        let strong: Vec<_> = boxes.iter().filter(|b| b.score > 0.5).collect();
        assert_eq!(strong.len(), n, "{name}: {boxes:?}");
        for b in &boxes {
            let [x0, y0, x1, y1] = b.box_px;
            assert!(
                0.0 <= x0 && x0 < x1 && x1 <= img.width as f32 && 0.0 <= y0 && y0 < y1 && y1 <= img.height as f32,
                "{b:?}"
            );
            // A person box is tall or roughly square, at least 20% of the image height.
            assert!(y1 - y0 > 0.2 * img.height as f32, "{name}: {b:?}");
        }
    }
}

#[test]
fn parser_labels_each_person_head_above_torso_above_legs() {
    let (parser, det) = models();
    let img = cv::read_rgb(&data("pexels-fauxels-3184419.jpg")).unwrap();
    let labels = parser.parse(&img, None).unwrap();
    assert_eq!((labels.width, labels.height), (img.width, img.height));
    assert!(labels.data.iter().all(|l| (*l as usize) < bodyfuse::parts::NUM_PARTS));
    let boxes: Vec<_> = det.detect(&img).unwrap().into_iter().filter(|b| b.score > 0.5).collect();
    assert_eq!(boxes.len(), 5);
    let legs = [
        Part::UpperLegLeft,
        Part::UpperLegRight,
        Part::LowerLegLeft,
        Part::LowerLegRight,
        Part::FootLeft,
        Part::FootRight,
    ];
    let mut with_legs = 0;
    for b in &boxes {
        let area = ((b.box_px[2] - b.box_px[0]) * (b.box_px[3] - b.box_px[1])) as f64;
        let (_, n_person) = centroid_v(&labels, &b.box_px, Part::body()).unwrap();
        let frac = n_person as f64 / area;
        eprintln!("box {:?}: person fraction {frac:.2}", b.box_px);
        assert!(frac > 0.4, "box {:?}: only {:.0}% person", b.box_px, frac * 100.0);
        let (head, _) = centroid_v(&labels, &b.box_px, &[Part::Head]).expect("no head");
        let (torso, _) = centroid_v(&labels, &b.box_px, &[Part::Torso]).expect("no torso");
        assert!(head < torso, "box {:?}: head v {head:.0} not above torso v {torso:.0}", b.box_px);
        if let Some((leg, n)) = centroid_v(&labels, &b.box_px, &legs) {
            if n as f64 > 0.01 * area {
                with_legs += 1;
                assert!(torso < leg, "box {:?}: torso v {torso:.0} not above legs v {leg:.0}", b.box_px);
            }
        }
    }
    assert!(with_legs >= 2, "legs found in only {with_legs} boxes");
    // Smooth masks: the bilinear logit upsampling gives boundaries that are not 16-px blocks
    // (count distinct row-to-row label changes not on the 16-px grid).
    let off_grid = (1..labels.height)
        .filter(|v| v % 16 != 0)
        .any(|v| (0..labels.width).any(|u| labels.get(u, v) != labels.get(u, v - 1)));
    assert!(off_grid);
}

#[test]
fn cameras_in_parallel_match_one_by_one() {
    let (parser, det) = models();
    let imgs: Vec<RgbImage> = [
        "pexels-fauxels-3184419.jpg",
        "pexels-jack-sparrow-4046265.jpg",
        "pexels-karolina-grabowska-4378882.jpg",
    ]
    .iter()
    .map(|n| cv::read_rgb(&data(n)).unwrap())
    .collect();
    let views: Vec<ViewInput> = imgs.iter().map(|c| ViewInput { color: c, masks: None }).collect();
    let results = parse::parse_views(parser, Some(det as &dyn Detector), &views);
    assert_eq!(results.len(), 3);
    for (img, r) in imgs.iter().zip(results) {
        let r = r.unwrap();
        assert_eq!(r.labels, parser.parse(img, None).unwrap());
        assert_eq!(r.boxes, det.detect(img).unwrap());
    }
    // A bad view fails alone.
    let empty = RgbImage::new(0, 0, 3);
    let views = [
        ViewInput {
            color: &imgs[0],
            masks: None,
        },
        ViewInput {
            color: &empty,
            masks: None,
        },
    ];
    let r = parse::parse_views(parser, None, &views);
    assert!(r[0].is_ok() && matches!(r[1], Err(ParseError::BadImage { .. })));
    let short = RgbImage {
        width: 4,
        height: 4,
        channels: 3,
        data: vec![0; 10],
    };
    assert!(matches!(parser.parse(&short, None), Err(ParseError::BadImage { .. })));
    assert!(matches!(det.detect(&short), Err(ParseError::BadImage { .. })));
}

#[test]
fn cli_writes_labels_overlay_and_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .current_dir(root())
        .args([
            "parse",
            data("pexels-karolina-grabowska-4378882.jpg").to_str().unwrap(),
            "--threads",
            "2",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stem = "pexels-karolina-grabowska-4378882";
    let labels = cv::read_labels(&dir.path().join(format!("{stem}_labels.png"))).unwrap();
    assert_eq!((labels.width, labels.height), (640, 480));
    assert!(labels.data.iter().any(|l| *l == Part::Head.id()));
    let overlay = cv::read_rgb(&dir.path().join(format!("{stem}_overlay.png"))).unwrap();
    assert_eq!((overlay.width, overlay.height), (640, 480));
    let boxes: Vec<PersonBox> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(format!("{stem}_boxes.json"))).unwrap()).unwrap();
    assert!(!boxes.is_empty());
}

/// Naive reference: full bilinear interpolation of every channel at every pixel, then argmax.
fn decode_reference(logits: &Grid, person: Option<&Grid>, g: &InputGeometry, parts: &[u8], thr: f32, align: GridAlignment) -> Vec<u8> {
    let tx = axis_taps(g.image_width, g.scale_x, g.input_width, logits.width, align);
    let ty = axis_taps(g.image_height, g.scale_y, g.input_height, logits.height, align);
    let at = |gr: &Grid, x: usize, y: usize, k: usize| gr.data[(y * gr.width + x) * gr.channels + k];
    let lerp = |gr: &Grid, u: usize, v: usize, k: usize| {
        let (a, b) = (ty[v], tx[u]);
        let top = at(gr, b.i0 as usize, a.i0 as usize, k)
            + (at(gr, b.i1 as usize, a.i0 as usize, k) - at(gr, b.i0 as usize, a.i0 as usize, k)) * b.w1;
        let bot = at(gr, b.i0 as usize, a.i1 as usize, k)
            + (at(gr, b.i1 as usize, a.i1 as usize, k) - at(gr, b.i0 as usize, a.i1 as usize, k)) * b.w1;
        (1.0 - a.w1) * top + a.w1 * bot
    };
    let mut out = Vec::new();
    for v in 0..g.image_height as usize {
        for u in 0..g.image_width as usize {
            if let Some(p) = person {
                if lerp(p, u, v, 0) <= thr {
                    out.push(0);
                    continue;
                }
            }
            let vals: Vec<f32> = (0..logits.channels).map(|k| lerp(logits, u, v, k)).collect();
            let best = (0..vals.len()).fold(0, |b, k| if vals[k] > vals[b] { k } else { b });
            out.push(parts[best]);
        }
    }
    out
}

#[test]
fn fast_logit_upsampling_matches_the_naive_reference() {
    let mut seed = 12345u64;
    let mut rnd = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 33) as f32 / (1u64 << 31) as f32) * 8.0 - 4.0
    };
    for (align, iw, ih, gw, gh, w, h) in [
        (GridAlignment::Corners, 65, 49, 5, 4, 80, 60),
        (GridAlignment::Centers, 32, 24, 8, 6, 70, 50),
    ] {
        let c = 6;
        // Smooth-ish logits (a ramp per class plus noise) so that cells agree in places.
        let mut data = Vec::new();
        for y in 0..gh {
            for x in 0..gw {
                for k in 0..c {
                    data.push(rnd() + if (x + y) % c == k { 3.0 } else { 0.0 });
                }
            }
        }
        let logits = Grid {
            width: gw,
            height: gh,
            channels: c,
            data,
        };
        let person = Grid {
            width: gw,
            height: gh,
            channels: 1,
            data: (0..gw * gh).map(|_| rnd()).collect(),
        };
        let g = InputGeometry {
            image_width: w,
            image_height: h,
            input_width: iw,
            input_height: ih,
            content_width: iw,
            content_height: ih,
            scale_x: iw as f64 / w as f64,
            scale_y: ih as f64 / h as f64,
        };
        let parts = [0u8, 1, 2, 3, 9, 13];
        for person in [None, Some(&person)] {
            let d = PartDecode {
                class_parts: &parts,
                person_logit_threshold: 0.0,
                min_class_probability: None,
                alignment: align,
            };
            let fast = decode_parts(&logits, person, &g, &d);
            let slow = decode_reference(&logits, person, &g, &parts, 0.0, align);
            let diff = fast.data.iter().zip(&slow).filter(|(a, b)| a != b).count();
            assert_eq!(diff, 0, "{align:?}: {diff} of {} pixels differ", slow.len());
            assert!(fast.data.iter().collect::<std::collections::HashSet<_>>().len() >= 4);
            // A window decodes to the same labels as that part of the whole image.
            let win = [7u32, 5, w as u32 - 9, h as u32 - 3];
            let part = decode_parts_window(&logits, person, &g, &d, win);
            assert_eq!((part.width, part.height), (win[2] - win[0], win[3] - win[1]));
            for y in 0..part.height {
                for x in 0..part.width {
                    assert_eq!(part.get(x, y), fast.get(x + win[0], y + win[1]), "{align:?} window ({x}, {y})");
                }
            }
        }
    }
}

#[test]
fn cli_names_outputs_uniquely_when_stems_repeat() {
    let dir = tempfile::tempdir().unwrap();
    for cam in ["cam0", "cam1"] {
        std::fs::create_dir_all(dir.path().join(cam).join("color")).unwrap();
        std::fs::copy(
            data("pexels-karolina-grabowska-4378882.jpg"),
            dir.path().join(cam).join("color/000000.jpg"),
        )
        .unwrap();
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .current_dir(root())
        .args(["parse", "--no-detector", "--out"])
        .arg(dir.path().join("out"))
        .arg(dir.path().join("cam0/color/000000.jpg"))
        .arg(dir.path().join("cam1/color/000000.jpg"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for cam in ["cam0", "cam1"] {
        assert!(dir.path().join(format!("out/{cam}_color_000000_labels.png")).is_file(), "{cam}");
    }
}

// ------------------------------------------------ the binary as users run it (ONNX Runtime)

/// The ONNX Runtime library that `tools/setup.sh` installed in the repository's `.ort/`.
fn repo_ort_library() -> PathBuf {
    let dir = root().join(bodyfuse::parse::runtime::REPO_ORT_DIR);
    let mut libs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (run tools/setup.sh)", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so"))
        })
        .collect();
    libs.sort();
    libs.pop().unwrap_or_else(|| panic!("no libonnxruntime.so.* in {}", dir.display()))
}

/// `bodyfuse parse` of one photo through the tiny NCHW model (the cheapest ONNX use), run by
/// `exe` in `cwd` with ORT_DYLIB_PATH as given (None: unset) and `extra` arguments.
fn parse_with(exe: &Path, cwd: &Path, ort_env: Option<&Path>, extra: &[&std::ffi::OsStr]) -> std::process::Output {
    let spec = nchw_spec(cwd, "logits", CLS4, "");
    let mut cmd = std::process::Command::new(exe);
    cmd.current_dir(cwd)
        .env_remove("ORT_DYLIB_PATH")
        .args(["parse", "--no-detector", "--out", "out", "--spec"])
        .arg(&spec)
        .arg(data("pexels-karolina-grabowska-4378882.jpg"))
        .args(extra);
    if let Some(p) = ort_env {
        cmd.env("ORT_DYLIB_PATH", p);
    }
    cmd.output().unwrap()
}

/// The parse succeeded and wrote the labels the same model gives in this process.
fn assert_parsed(out: &std::process::Output, cwd: &Path, how: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{how}: {stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("parser tiny_nchw"), "{how}: {stdout}");
    let written = cv::read_labels(&cwd.join("out/pexels-karolina-grabowska-4378882_labels.png")).unwrap();
    let parser = SpecParser::from_spec_file(&cwd.join("tiny_nchw.yaml"), &RuntimeConfig::default()).unwrap();
    let image = cv::read_rgb(&data("pexels-karolina-grabowska-4378882.jpg")).unwrap();
    assert_eq!(
        written,
        parser.parse(&image, None).unwrap(),
        "{how}: labels differ from the in-process parse"
    );
}

/// A copy of the built binary in a fresh folder with no `.ort/` in it or above it.
fn binary_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    for a in dir.path().ancestors() {
        assert!(
            !a.join(".ort").exists(),
            "{} has a .ort/: the not-found case cannot be tested here",
            a.display()
        );
    }
    let exe = dir.path().join("bin/bodyfuse");
    std::fs::create_dir_all(exe.parent().unwrap()).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_bodyfuse"), &exe).unwrap();
    (dir, exe)
}

#[test]
fn binary_from_another_directory_finds_onnx_runtime_beside_itself() {
    // target/release/bodyfuse run from a temporary folder, without ORT_DYLIB_PATH: the library
    // is found in the repository's .ort/ above the executable.
    let cwd = tempfile::tempdir().unwrap();
    let out = parse_with(Path::new(env!("CARGO_BIN_EXE_bodyfuse")), cwd.path(), None, &[]);
    assert_parsed(&out, cwd.path(), "no ORT_DYLIB_PATH, repository binary");
}

#[test]
fn binary_copied_elsewhere_finds_onnx_runtime_by_env_and_by_flag_and_says_where_it_looked() {
    let (dir, exe) = binary_copy();
    let lib = repo_ort_library();
    let cwd = dir.path().join("work");
    std::fs::create_dir_all(&cwd).unwrap();

    // ORT_DYLIB_PATH.
    let out = parse_with(&exe, &cwd, Some(&lib), &[]);
    assert_parsed(&out, &cwd, "ORT_DYLIB_PATH");
    std::fs::remove_dir_all(cwd.join("out")).unwrap();

    // --ort-library, which also wins over a wrong ORT_DYLIB_PATH.
    let wrong = dir.path().join("no/libonnxruntime.so.1");
    let out = parse_with(&exe, &cwd, Some(&wrong), &["--ort-library".as_ref(), lib.as_os_str()]);
    assert_parsed(&out, &cwd, "--ort-library over a wrong ORT_DYLIB_PATH");
    std::fs::remove_dir_all(cwd.join("out")).unwrap();

    // Neither: a clear error naming every place searched (the working directory's .ort/, the
    // executable's folder and its ancestors), and no panic.
    let out = parse_with(&exe, &cwd, None, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("ONNX Runtime library not found"), "{stderr}");
    let capi = bodyfuse::parse::runtime::REPO_ORT_DIR;
    let exe_dir = exe.parent().unwrap().canonicalize().unwrap();
    for place in [cwd.canonicalize().unwrap(), exe_dir.clone(), exe_dir.parent().unwrap().to_owned()] {
        let looked = place.join(capi);
        assert!(
            stderr.contains(looked.to_str().unwrap()),
            "the error does not name {}: {stderr}",
            looked.display()
        );
    }
    assert!(stderr.contains("ORT_DYLIB_PATH"), "the error does not say how to fix it: {stderr}");
    assert!(!cwd.join("out").exists(), "a failed start left an output folder");
}

#[test]
fn cli_detector_spec_replaces_the_default_detector() {
    // The shipped YOLOX spec with the model path made absolute and at most one detection: the
    // five-person photo gets exactly one box, where the default detector finds several.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(root().join("models/yolox_nano.yaml")).unwrap();
    let model = root().join("models/yolox/yolox_nano.onnx");
    let text = text
        .replace("model: yolox/yolox_nano.onnx", &format!("model: {}", model.display()))
        .replace("max_detections: 100", "max_detections: 1")
        .replace("name: yolox_nano", "name: yolox_one");
    assert!(
        text.contains("max_detections: 1\n") && text.contains("yolox_one"),
        "the shipped spec changed:\n{text}"
    );
    let spec = dir.path().join("one.yaml");
    std::fs::write(&spec, text).unwrap();
    let photo = data("pexels-fauxels-3184419.jpg");
    let run = |extra: &[&std::ffi::OsStr], out: &str| -> Vec<PersonBox> {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
            .current_dir(dir.path())
            .args(["parse", "--out", out, "--spec"])
            .arg(nchw_spec(dir.path(), "logits", CLS4, ""))
            .arg(&photo)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout);
        let boxes: Vec<PersonBox> =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(out).join("pexels-fauxels-3184419_boxes.json")).unwrap())
                .unwrap();
        assert!(stdout.contains(&format!("{} person box(es)", boxes.len())), "{stdout}");
        boxes
    };
    let default = run(&[], "default");
    let one = run(&["--detector-spec".as_ref(), spec.as_os_str()], "one");
    assert!(
        default.len() >= 3,
        "the default detector found {} people in the five-person photo",
        default.len()
    );
    assert_eq!(one.len(), 1, "{one:?}");
    // The one box kept is the default detector's best.
    let best = default.iter().max_by(|a, b| a.score.total_cmp(&b.score)).unwrap();
    let moved = one[0]
        .box_px
        .iter()
        .zip(&best.box_px)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(moved < 0.5, "kept {one:?}, the default's best {best:?}");
    // A detector spec that does not exist is an error naming it.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .current_dir(dir.path())
        .args(["parse", "--out", "x", "--detector-spec", "absent.yaml", "--spec"])
        .arg(nchw_spec(dir.path(), "logits", CLS4, ""))
        .arg(&photo)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("absent.yaml"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn per_person_parsing_labels_each_detection_from_its_own_crop() {
    let (parser, det) = models();
    let img = cv::read_rgb(&data("pexels-fauxels-3184419.jpg")).unwrap();
    let boxes: Vec<_> = det.detect(&img).unwrap().into_iter().filter(|b| b.score > 0.5).collect();
    assert_eq!(boxes.len(), 5);
    let cfg = ParsingConfig {
        mode: ParseMode::PerPerson,
        ..Default::default()
    };
    let out = parser.parse_persons(&img, &boxes, &cfg, None).unwrap();
    assert_eq!((out.labels.width, out.labels.height), (img.width, img.height));
    let inst = out.instances.as_ref().expect("per-person parsing gives instances");
    // Every labelled pixel has an instance and vice versa; instances only inside their box grown
    // by the crop margin.
    for (i, (l, k)) in out.labels.data.iter().zip(&inst.data).enumerate() {
        assert_eq!(*l == 0, *k == 0, "pixel {i}: label {l}, instance {k}");
        if *k > 0 {
            let b = boxes[*k as usize - 1].box_px;
            let (u, v) = ((i as u32 % img.width) as f32, (i as u32 / img.width) as f32);
            let (mx, my) = (0.11 * (b[2] - b[0]), 0.11 * (b[3] - b[1]));
            assert!(u >= b[0] - mx - 1.0 && u <= b[2] + mx + 1.0 && v >= b[1] - my - 1.0 && v <= b[3] + my + 1.0);
        }
    }
    for (k, b) in boxes.iter().enumerate() {
        // The box's own crop labels most of the person pixels inside it, head above torso.
        let mut own = LabelImage::new(img.width, img.height, 1);
        let mut n_in = (0usize, 0usize);
        for (i, (l, q)) in out.labels.data.iter().zip(&inst.data).enumerate() {
            let (u, v) = ((i as u32 % img.width) as f32, (i as u32 / img.width) as f32);
            let inside = u >= b.box_px[0] && u < b.box_px[2] && v >= b.box_px[1] && v < b.box_px[3];
            if *q as usize == k + 1 {
                own.data[i] = *l;
                n_in.0 += inside as usize;
            } else if *q != 0 && inside {
                n_in.1 += 1;
            }
        }
        assert!(
            n_in.0 > 4 * n_in.1,
            "box {k} {:?}: own {} vs other crops {}",
            b.box_px,
            n_in.0,
            n_in.1
        );
        let (head, _) = centroid_v(&own, &b.box_px, &[Part::Head]).expect("no head");
        let (torso, _) = centroid_v(&own, &b.box_px, &[Part::Torso]).expect("no torso");
        assert!(head < torso, "box {k}: head v {head:.0} not above torso v {torso:.0}");
    }
    // One batched run gives the labels of one run per crop.
    let one_by_one = parser
        .parse_persons(
            &img,
            &boxes,
            &ParsingConfig {
                batch: false,
                ..cfg.clone()
            },
            None,
        )
        .unwrap();
    let same = out.labels.data.iter().zip(&one_by_one.labels.data).filter(|(a, b)| a == b).count();
    assert!(same as f64 > 0.999 * out.labels.data.len() as f64, "batched and one by one differ");
    // No boxes: nothing labelled.
    let none = parser.parse_persons(&img, &[], &cfg, None).unwrap();
    assert!(none.labels.data.iter().all(|l| *l == 0));
}
