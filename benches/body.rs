//! Body-model forward pass, with and without derivatives, on an SMPL-X-size random model
//! (10475 vertices, 55 joints, 486 pose-corrective features, 10 + 10 shape/expression directions;
//! generated here, no licensed data) and on the shipped Anny model.
//!
//! Run: `cargo bench --bench body` (single-threaded: the body code uses no threads).

use bodyfuse::body::labels::is_body_joint;
use bodyfuse::body::synthetic::SyntheticSpec;
use bodyfuse::body::{BodyJacobian, BodyModel, BodyParams, JacobianRequest, PosePrecision, VertexSet};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use std::path::PathBuf;

/// The `bodyfuse model bench` parameter sets: every joint rotated, and body joints only (hands,
/// jaw, eyes at rest: their correctives are skipped) — the fitter's case.
fn poses(model: &BodyModel) -> (BodyParams, BodyParams) {
    bodyfuse::body::synthetic::bench_params(model)
}

/// Prints what each case reads and the floor that sets at this machine's measured bandwidth.
fn print_floors(name: &str, model: &BodyModel) {
    let dram = bodyfuse::body::cost::read_bandwidth(256 << 20, 3);
    let (full, body) = poses(model);
    let vertices = subset(model, 2000);
    eprintln!("{name}: one-thread read bandwidth {:.1} GB/s (DRAM)", dram / 1e9);
    for (what, p) in [("every joint rotated", &full), ("body-only pose", &body)] {
        for set in [VertexSet::All, VertexSet::Subset(&vertices)] {
            let b = bodyfuse::body::cost::forward_bytes(model, p, set);
            eprintln!(
                "  forward, {} vertices, {what}: reads {:.1} MB of directions -> floor {:.3} ms at DRAM bandwidth",
                set.len(model),
                b.total() as f64 / 1e6,
                b.total() as f64 / dram * 1e3
            );
        }
    }
}

fn subset(model: &BodyModel, n: usize) -> Vec<usize> {
    let step = model.num_vertices() / n;
    (0..n).map(|k| k * step).collect()
}

fn bench_model(c: &mut Criterion, name: &str, model: &BodyModel) {
    print_floors(name, model);
    let (full, body) = poses(model);
    let has_body_only = full != body;
    let vertices = subset(model, 2000);
    let mut g = c.benchmark_group(format!("body/{name}"));
    let mut cases = vec![("full_pose", &full)];
    if has_body_only {
        cases.push(("body_only_pose", &body));
    }
    for (what, p) in &cases {
        g.throughput(Throughput::Elements(model.num_vertices() as u64));
        g.bench_function(format!("forward_{what}"), |b| b.iter(|| black_box(model.forward(black_box(p)))));
        g.throughput(Throughput::Elements(vertices.len() as u64));
        g.bench_function(format!("forward_2000_vertices_{what}"), |b| {
            b.iter(|| black_box(model.forward_vertices(black_box(p), VertexSet::Subset(&vertices))))
        });
    }
    if model.num_pose_features() > 0 {
        let half = model
            .clone()
            .with_pose_precision(PosePrecision::F16)
            .expect("synthetic directions fit f16");
        for (what, p) in &cases {
            g.throughput(Throughput::Elements(model.num_vertices() as u64));
            g.bench_function(format!("f16_forward_{what}"), |b| b.iter(|| black_box(half.forward(black_box(p)))));
        }
    }
    g.bench_function("forward_joints_only", |b| {
        b.iter(|| black_box(model.forward_joints(black_box(&full))))
    });
    let all_joints: Vec<usize> = (0..model.num_joints()).collect();
    let body_joints: Vec<usize> = all_joints
        .iter()
        .copied()
        .filter(|&j| is_body_joint(&model.joint_names()[j]))
        .collect();
    let mut jac = BodyJacobian::default();
    g.throughput(Throughput::Elements(vertices.len() as u64));
    for (what, free_joints, p) in [
        ("all_joints_full_pose", &all_joints, &full),
        ("body_joints_body_only_pose", &body_joints, &body),
    ] {
        let request = JacobianRequest {
            vertices: Some(vertices.clone()),
            free_joints: free_joints.clone(),
            betas: true,
            transl: true,
        };
        g.bench_function(format!("jacobian_2000_vertices_{what}"), |b| {
            b.iter(|| black_box(model.forward_with_jacobian_into(black_box(p), &request, &mut jac).ok()))
        });
    }
    g.finish();
}

/// The five LBS steps one by one (where the forward pass spends its time).
fn bench_steps(c: &mut Criterion, name: &str, model: &BodyModel) {
    use bodyfuse::body::lbs;
    let (params, _) = poses(model);
    let coeffs = lbs::shape_coefficients(model, &params);
    let rotations = lbs::joint_rotations(model, &params);
    let joints = lbs::joints_from_shape(model, &coeffs);
    let v_shaped = lbs::shape_blend(model, &coeffs, VertexSet::All);
    let chain = lbs::rigid_chain(model, &rotations, &joints);
    let mut g = c.benchmark_group(format!("body_steps/{name}"));
    g.bench_function("1_shape_blend", |b| {
        b.iter(|| black_box(lbs::shape_blend(model, black_box(&coeffs), VertexSet::All)))
    });
    g.bench_function("2_joints_from_shape", |b| {
        b.iter(|| black_box(lbs::joints_from_shape(model, black_box(&coeffs))))
    });
    g.bench_function("3_pose_blend", |b| {
        b.iter(|| {
            let mut v = v_shaped.clone();
            lbs::pose_blend(model, black_box(&rotations), VertexSet::All, &mut v);
            black_box(v)
        })
    });
    g.bench_function("4_rigid_chain", |b| {
        b.iter(|| black_box(lbs::rigid_chain(model, black_box(&rotations), &joints)))
    });
    g.bench_function("5_skin", |b| {
        b.iter(|| black_box(lbs::skin(model, black_box(&chain), VertexSet::All, &v_shaped, &params.transl)))
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    let smplx = BodyModel::synthetic(&SyntheticSpec::smplx_size(1));
    bench_steps(c, "smplx_size", &smplx);
    bench_model(c, "smplx_size", &smplx);
    let anny_path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz");
    match BodyModel::load_npz(&anny_path) {
        Ok(anny) => bench_model(c, "anny", &anny),
        Err(e) => eprintln!("skipping the Anny benches: {e}"),
    }
}

criterion_group! {
    name = body;
    config = Criterion::default().sample_size(30).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(body);
