//! Parser and detector latency at the default input sizes (640x480 photo: BodyPix 481x353,
//! YOLOX-Nano 416x416), the logit upsampling + argmax alone, and 3-camera frame sets
//! (parser + detector per camera, cameras in parallel) for session/thread layouts.
//! Run: `cargo bench --bench parse` (needs .ort/, see tools/setup.sh).

use bodyfuse::cv;
use bodyfuse::image::RgbImage;
use bodyfuse::parse::spec::Layout;
use bodyfuse::parse::tensor::{decode_parts, Grid, PartDecode};
use bodyfuse::parse::{parse_views, Detector, RuntimeConfig, SpecDetector, SpecParser, ViewInput};
use criterion::{criterion_group, criterion_main, Criterion};
use std::path::PathBuf;
use std::time::Duration;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn images() -> Vec<RgbImage> {
    [
        "pexels-fauxels-3184419.jpg",
        "pexels-jack-sparrow-4046265.jpg",
        "pexels-karolina-grabowska-4378882.jpg",
    ]
    .iter()
    .map(|n| cv::read_rgb(&root().join("tests/data/parse").join(n)).expect("test photo"))
    .collect()
}

fn models(intra_threads: usize, sessions: usize) -> (SpecParser, SpecDetector) {
    let rt = RuntimeConfig {
        intra_threads,
        sessions_per_model: sessions,
        ..RuntimeConfig::default()
    };
    (
        SpecParser::from_spec_file(&root().join("models/bodypix.yaml"), &rt).expect("bodypix"),
        SpecDetector::from_spec_file(&root().join("models/yolox_nano.yaml"), &rt).expect("yolox"),
    )
}

fn bench(c: &mut Criterion) {
    let imgs = images();
    let img = &imgs[0];
    for threads in [1usize, 2] {
        let (p, d) = models(threads, 1);
        c.bench_function(&format!("bodypix_640x480_{threads}thr"), |b| {
            b.iter(|| p.parse_rgb(img).expect("parse"))
        });
        c.bench_function(&format!("yolox_nano_640x480_{threads}thr"), |b| {
            b.iter(|| d.detect_rgb(img).expect("detect"))
        });
        if threads == 1 {
            // Upsampling + argmax alone, on the real BodyPix outputs of the photo.
            let (input, out) = p.run_raw(img).expect("raw");
            let logits = Grid::from_tensor(&out[0].shape, &out[0].data, Layout::Nhwc).expect("grid");
            let person = Grid::from_tensor(&out[1].shape, &out[1].data, Layout::Nhwc).expect("grid");
            let parts = p.spec.class_parts();
            let dec = PartDecode {
                class_parts: &parts,
                person_logit_threshold: 0.0,
                min_class_probability: None,
                alignment: p.spec.output.grid_alignment,
            };
            c.bench_function("bodypix_decode_upsample_argmax_640x480", |b| {
                b.iter(|| decode_parts(&logits, Some(&person), &input.geometry, &dec))
            });
        }
    }
    let views: Vec<ViewInput> = imgs.iter().map(|c| ViewInput { color: c, masks: None }).collect();
    for (threads, sessions) in [(1usize, 1usize), (1, 3), (2, 1)] {
        let (p, d) = models(threads, sessions);
        c.bench_function(&format!("frameset_3cams_parse_detect_{threads}thr_{sessions}sess"), |b| {
            b.iter(|| {
                let r = parse_views(&p, Some(&d as &dyn Detector), &views);
                assert!(r.iter().all(|r| r.is_ok()));
                r
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);
