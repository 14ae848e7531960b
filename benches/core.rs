//! Back-projection speed: `cargo bench --bench core`.
//! Three views: two registered 640x480 cameras and one Kinect-v2-like camera (512x424 depth,
//! 1920x1080 colour, separate cameras, distortion, occlusion z-buffer), every depth pixel valid.

use bodyfuse::calib::{PinholeCamera, RgbdCamera};
use bodyfuse::geom::{isometry_from_rt, Isometry3, Matrix3, Vector3};
use bodyfuse::image::Image;
use bodyfuse::project::{Backprojector, DepthLimits};
use criterion::{criterion_group, criterion_main, Criterion};

fn cameras() -> Vec<RgbdCamera> {
    let reg = |id: &str| {
        let c = PinholeCamera::new(640, 480, 525.0, 525.0, 319.5, 239.5).with_distortion(&[0.05, -0.1, 0.0, 0.0, 0.02]);
        RgbdCamera {
            id: id.into(),
            depth: c.clone(),
            color: c,
            color_from_depth: Isometry3::identity(),
            world_from_color: Isometry3::identity(),
            depth_units_per_m: 1000.0,
            registered: true,
        }
    };
    let kinect = RgbdCamera {
        id: "kinect".into(),
        color: PinholeCamera::new(1920, 1080, 1060.0, 1060.0, 959.5, 539.5).with_distortion(&[0.045, -0.05, 0.001, -0.0008, 0.006]),
        depth: PinholeCamera::new(512, 424, 365.0, 365.0, 255.5, 211.5).with_distortion(&[0.09, -0.27, 0.0, 0.0, 0.09]),
        color_from_depth: isometry_from_rt(&Matrix3::identity(), &Vector3::new(0.052, 0.0, 0.0)),
        world_from_color: Isometry3::identity(),
        depth_units_per_m: 1000.0,
        registered: false,
    };
    vec![reg("a"), reg("b"), kinect]
}

/// Process CPU time (user + system) in seconds from /proc/self/stat (10 ms resolution): on a
/// shared, loaded machine wall time says little, CPU time per call on one thread does.
fn cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let (ut, st): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((ut + st) / 100.0)
}

fn bench(c: &mut Criterion) {
    let cams = cameras();
    let bps: Vec<Backprojector> = cams.iter().map(Backprojector::new).collect();
    let inputs: Vec<_> = cams
        .iter()
        .map(|cam| {
            let mut depth = Image::new(cam.depth.width, cam.depth.height, 1);
            for v in 0..cam.depth.height {
                for u in 0..cam.depth.width {
                    depth.set(u, v, 1500 + ((u * 7 + v * 3) % 800) as u16);
                }
            }
            let rgb = Image::filled(cam.color.width, cam.color.height, 3, 128u8);
            let labels = Image::filled(cam.color.width, cam.color.height, 1, 2u8);
            (depth, rgb, labels)
        })
        .collect();
    let limits = DepthLimits::default();
    // Single-thread CPU time per call (printed once).
    if let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        pool.install(|| {
            for (k, (bp, (d, rgb, l))) in bps.iter().zip(&inputs).enumerate() {
                let n_iter = 30;
                let t0 = cpu_time_s();
                for _ in 0..n_iter {
                    std::hint::black_box(bp.run(d, Some(rgb), Some(l), &limits, k as u8).map(|r| r.points.len()).unwrap_or(0));
                }
                if let (Some(a), Some(b)) = (t0, cpu_time_s()) {
                    println!(
                        "single-thread CPU time per call, camera '{}': {:.1} ms",
                        cams[k].id,
                        (b - a) * 1e3 / n_iter as f64
                    );
                }
            }
        });
    }
    c.bench_function("backproject 2x640x480 registered + kinect 512x424->1920x1080", |b| {
        b.iter(|| {
            let mut n = 0;
            for (k, (bp, (d, rgb, l))) in bps.iter().zip(&inputs).enumerate() {
                n += bp.run(d, Some(rgb), Some(l), &limits, k as u8).map(|r| r.points.len()).unwrap_or(0);
            }
            n
        })
    });
    c.bench_function("backproject kinect 512x424 -> 1920x1080 (occlusion)", |b| {
        let (d, rgb, l) = &inputs[2];
        b.iter(|| bps[2].run(d, Some(rgb), Some(l), &limits, 2).map(|r| r.points.len()).unwrap_or(0))
    });
    c.bench_function("ray table 640x480 with distortion", |b| b.iter(|| cams[0].depth.ray_table().len()));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
