//! Parser and detector latency at the default input sizes (640x480 photo: BodyPix 481x353,
//! YOLOX-Nano 416x416), the logit upsampling + argmax alone, and 3-camera frame sets
//! (parser + detector per camera, cameras in parallel) for session/thread layouts.
//! Run: `cargo bench --bench parse` (needs .ort/, see tools/setup.sh); `-- cpu` prints only the
//! CPU-time report, which is the meaningful number on a shared machine.
//!
//! Measured 2026-12-13 on the 2-core dev machine under load average 9-13 (other builds running):
//! CPU time per call, 1 intra-op thread: BodyPix parse 39.5 ms (upsample + argmax 5.9 ms of it),
//! YOLOX-Nano 42.0 ms; Python onnxruntime 1.31 on the same machine at the same time: BodyPix
//! (inference only, all outputs) 32.5 ms CPU, YOLOX-Nano 41.5 ms CPU. Wall times were 3-5x the
//! CPU times because of the load, so they are not reported as latencies.

use bodyfuse::cv;
use bodyfuse::image::RgbImage;
use bodyfuse::parse::spec::Layout;
use bodyfuse::parse::tensor::{decode_parts, Grid, PartDecode};
use bodyfuse::parse::{parse_views, Detector, RuntimeConfig, SpecDetector, SpecParser, ViewInput};
use criterion::{criterion_group, Criterion};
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

/// Process CPU time (user + system) in seconds, from /proc/self/stat (Linux; clock ticks of 10 ms).
fn cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// CPU milliseconds per call: on a shared, loaded machine wall time mostly measures the other
/// tenants, CPU time of single-threaded work is what an idle core would take.
fn cpu_ms_per_call(n: usize, mut f: impl FnMut()) -> f64 {
    f();
    let t0 = cpu_s().unwrap_or(0.0);
    for _ in 0..n {
        f();
    }
    (cpu_s().unwrap_or(0.0) - t0) * 1e3 / n as f64
}

fn cpu_report() {
    let imgs = images();
    let (p, d) = models(1, 1);
    let img = &imgs[0];
    let parse_ms = cpu_ms_per_call(40, || drop(p.parse_rgb(img).expect("parse")));
    let det_ms = cpu_ms_per_call(40, || drop(d.detect_rgb(img).expect("detect")));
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
    // Decode runs rows in parallel; pin it to one thread here to get its single-core cost.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    let dec_ms = pool.install(|| cpu_ms_per_call(200, || drop(decode_parts(&logits, Some(&person), &input.geometry, &dec))));
    println!("cpu-time per call, 1 intra-op thread, 640x480 photo: bodypix parse {parse_ms:.1} ms (of which upsample+argmax {dec_ms:.1} ms), yolox-nano detect {det_ms:.1} ms");
    println!(
        "=> 3 cameras (parse + detect each) = {:.0} CPU-ms per frame set: {:.1} frame sets/s on 2 idle cores, {:.1} on 1",
        3.0 * (parse_ms + det_ms),
        2000.0 / (3.0 * (parse_ms + det_ms)),
        1000.0 / (3.0 * (parse_ms + det_ms))
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    targets = bench
}
fn main() {
    // `cargo bench --bench parse -- <filter>` skips the CPU-time report unless the filter is `cpu`.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    if filter.as_deref().is_none_or(|f| f == "cpu") {
        cpu_report();
    }
    if filter.as_deref() != Some("cpu") {
        benches();
        Criterion::default().configure_from_args().final_summary();
    }
}
