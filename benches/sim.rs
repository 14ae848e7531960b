//! Simulator rendering speed on the shipped sample's scene (3 RGB-D cameras, 2 clothed Anny
//! people, clutter, robot arm; colour 640×480 at 2× supersampling, depth 512×424).
//!
//! Run: `cargo bench --bench sim` (rayon uses every core).

use bodyfuse::body::BodyModel;
use bodyfuse::sim::{SimConfig, Simulator};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use std::path::PathBuf;

fn bench(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg = SimConfig::load(&root.join("examples/sample/sim.yaml")).expect("examples/sample/sim.yaml");
    let model = BodyModel::load_npz(&root.join("models/anny/anny.npz")).expect("models/anny/anny.npz");
    let sim = Simulator::new(&cfg, model).expect("sample scene");
    let mut g = c.benchmark_group("sim");
    g.sample_size(10);
    g.throughput(Throughput::Elements(sim.rig.cameras.len() as u64));
    g.bench_function("render_frame_sample_3cams", |b| {
        b.iter(|| black_box(sim.render_frame(black_box(1))))
    });
    let persons = sim.persons_at(1);
    g.bench_function("pose_and_clothe_2_people", |b| {
        b.iter(|| black_box(sim.scene_at(1, &sim.persons_at(black_box(1)))))
    });
    let scene = sim.scene_at(1, &persons);
    let cam = &sim.rig.cameras[0];
    let rays = bodyfuse::sim::raster::ray_table(&cam.depth);
    let depth_from_world = cam.world_from_depth().inverse();
    g.throughput(Throughput::Elements(scene.num_triangles() as u64));
    g.bench_function("rasterize_depth_512x424", |b| {
        b.iter(|| {
            black_box(bodyfuse::sim::raster::rasterize(
                &scene,
                &cam.depth,
                &depth_from_world,
                &rays,
                &Default::default(),
            ))
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
