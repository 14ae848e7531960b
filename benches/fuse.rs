//! Fusion benchmark: three registered RGB-D cameras at 640×480 seeing box people (rendered once,
//! untimed), fused by `fuse_views` (Algorithm 1 per view, box merging, per-point labelling,
//! per-person voxel down-sampling + statistical outlier filter, centroids, ellipsoids).
//! Target (issue 6): ≤ 10 ms per frame set.
//!
//! `cargo bench --bench fuse` (add `-- --quick` for a short run).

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
    v.iter()
        .zip(d)
        .enumerate()
        .map(|(i, (v, d))| ViewInput {
            camera_index: i as u8,
            camera: &v.camera,
            labels: Some(&v.labels),
            detections: d,
            points: &v.points,
        })
        .collect()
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
        g.bench_function(format!("single_view_boxes_x3/{n}_persons"), |b| {
            b.iter(|| {
                for (k, vi) in inp.iter().enumerate() {
                    black_box(single_view_boxes(k, vi, &cfg));
                }
            })
        });
        let no_filter = FuseConfig {
            outlier: bodyfuse::fuse::OutlierConfig {
                enabled: false,
                ..Default::default()
            },
            ..cfg.clone()
        };
        g.bench_function(format!("fuse_views_no_outlier_filter/{n}_persons"), |b| {
            b.iter(|| black_box(fuse_views(black_box(&inp), &no_filter).expect("fuse")))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
