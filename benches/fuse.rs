//! Fusion benchmark: three registered RGB-D cameras at 640×480 seeing box people (rendered once,
//! untimed), fused by `fuse_views` (Algorithm 1 per view, box merging, per-point labelling,
//! per-person voxel down-sampling, centroids, ellipsoids; the statistical outlier filter, off by
//! default, in its own line).
//! Target: ≤ 10 ms per frame set.
//!
//! `single_view_boxes_x3_without_pieces` and `depth_pieces_x3` price the depth-continuous pieces.
//! `cargo bench --bench fuse` (add `-- --quick` for a short run). `fuse_views_1_thread` runs
//! the same call in a one-thread rayon pool (the single-core figure).

use bodyfuse::fuse::boxes::single_view_boxes;
use bodyfuse::fuse::synthetic::{render, ring_cameras, BoxPerson, ParserFaults, Scene, SyntheticView};
use bodyfuse::fuse::{fuse_views, FuseConfig, ViewInput};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;

fn scene(n: usize) -> Scene {
    let persons = (0..n)
        .map(|i| {
            let a = i as f64 * 2.1;
            let r = if i == 0 { 0.0 } else { 1.1 };
            BoxPerson::standing(r * a.cos(), r * a.sin(), a, 1.6 + 0.1 * (i % 3) as f64)
        })
        .collect();
    Scene {
        persons,
        clutter: vec![],
        room_half_m: 4.5,
    }
}

fn views(n_persons: usize) -> (Vec<SyntheticView>, Vec<Vec<[f32; 4]>>) {
    let faults = ParserFaults {
        bleed_px: 2,
        depth_noise_m: 0.004,
        ..Default::default()
    };
    let v: Vec<SyntheticView> = ring_cameras(3, 3.5, 640, 480)
        .iter()
        .enumerate()
        .map(|(i, c)| render(&scene(n_persons), c, i as u8, &faults))
        .collect();
    let d = v.iter().map(|v| v.detection_boxes()).collect();
    (v, d)
}

fn inputs<'a>(v: &'a [SyntheticView], d: &'a [Vec<[f32; 4]>]) -> Vec<ViewInput<'a>> {
    bodyfuse::fuse::synthetic::view_inputs(v, d)
}

fn bench(c: &mut Criterion) {
    let cfg = FuseConfig::default();
    let mut g = c.benchmark_group("fuse_3cam_640x480");
    g.sample_size(30);
    for n in [1usize, 3] {
        let (v, d) = views(n);
        let inp = inputs(&v, &d);
        let points: usize = inp.iter().map(|v| v.points.len()).sum();
        let out = fuse_views(&inp, &cfg).expect("fuse");
        eprintln!(
            "{n} person(s): {points} points, {} body, {} persons found, {} output points",
            out.stats.body_points_in,
            out.persons.len(),
            out.persons.iter().map(|p| p.cloud.len()).sum::<usize>()
        );
        g.throughput(Throughput::Elements(points as u64));
        g.bench_function(format!("fuse_views/{n}_persons"), |b| {
            b.iter(|| black_box(fuse_views(black_box(&inp), &cfg).expect("fuse")))
        });
        // Stage times (mean of 20 runs) as fuse_views reports them.
        let mut st = [0.0f64; 4];
        for _ in 0..20 {
            let o = fuse_views(&inp, &cfg).expect("fuse");
            st[0] += o.stats.boxes_ms / 20.0;
            st[1] += o.stats.merge_ms / 20.0;
            st[2] += o.stats.label_ms / 20.0;
            st[3] += o.stats.persons_ms / 20.0;
        }
        eprintln!(
            "{n} person(s) stages (ms, mean of 20): boxes {:.2}, merge {:.3}, label {:.2}, persons {:.2}",
            st[0], st[1], st[2], st[3]
        );
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
        // CPU time per call on one thread (process user + system time over 100 calls): what one
        // core spends, whatever else the machine runs (wall times below depend on the load).
        if let Some(c0) = process_cpu_s() {
            for _ in 0..100 {
                one.install(|| black_box(fuse_views(black_box(&inp), &cfg).expect("fuse")));
            }
            if let Some(c1) = process_cpu_s() {
                eprintln!("{n} person(s): CPU time per fuse_views call, 1 thread: {:.2} ms", (c1 - c0) * 10.0);
            }
            let mut st = [0.0f64; 3];
            for _ in 0..20 {
                let o = one.install(|| fuse_views(&inp, &cfg).expect("fuse"));
                st[0] += o.stats.boxes_ms / 20.0;
                st[1] += o.stats.label_ms / 20.0;
                st[2] += o.stats.persons_ms / 20.0;
            }
            eprintln!(
                "{n} person(s), 1 thread, stages (ms): boxes {:.2}, label {:.2}, persons {:.2}",
                st[0], st[1], st[2]
            );
        }
        g.bench_function(format!("fuse_views_1_thread/{n}_persons"), |b| {
            b.iter(|| one.install(|| black_box(fuse_views(black_box(&inp), &cfg).expect("fuse"))))
        });
        g.bench_function(format!("single_view_boxes_x3/{n}_persons"), |b| {
            b.iter(|| {
                for (k, vi) in inp.iter().enumerate() {
                    black_box(single_view_boxes(k, vi, &cfg));
                }
            })
        });
        g.bench_function(format!("single_view_boxes_x3_without_pieces/{n}_persons"), |b| {
            let off = FuseConfig {
                pieces: false,
                ..cfg.clone()
            };
            b.iter(|| {
                for (k, vi) in inp.iter().enumerate() {
                    black_box(single_view_boxes(k, vi, &off));
                }
            })
        });
        g.bench_function(format!("depth_pieces_x3/{n}_persons"), |b| {
            let body: Vec<Vec<u32>> = inp.iter().map(|v| bodyfuse::fuse::boxes::body_indices(v.points)).collect();
            b.iter(|| {
                for (vi, body) in inp.iter().zip(&body) {
                    black_box(bodyfuse::fuse::pieces::depth_pieces(vi.camera, vi.points, body));
                }
            })
        });
        let with_filter = FuseConfig {
            outlier: bodyfuse::fuse::OutlierConfig {
                enabled: true,
                min_threshold_m: 0.06,
                ..Default::default()
            },
            ..cfg.clone()
        };
        g.bench_function(format!("fuse_views_with_outlier_filter/{n}_persons"), |b| {
            b.iter(|| black_box(fuse_views(black_box(&inp), &with_filter).expect("fuse")))
        });
    }
    g.finish();
}

/// User + system CPU seconds of this process so far (Linux `/proc/self/stat`, 100 ticks/s).
fn process_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = s.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

criterion_group!(benches, bench);
criterion_main!(benches);
