//! Body-model forward pass, with and without derivatives, on an SMPL-X-size random model
//! (10475 vertices, 55 joints, 486 pose-corrective features, 10 + 10 shape/expression directions;
//! generated here, no licensed data) and on the shipped Anny model.
//!
//! Run: `cargo bench --bench body` (single-threaded: the body code uses no threads).

use bodyfuse::body::labels::is_body_joint;
use bodyfuse::body::synthetic::SyntheticSpec;
use bodyfuse::body::{BodyJacobian, BodyModel, BodyParams, JacobianRequest, VertexSet};
use bodyfuse::geom::Vector3;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::path::PathBuf;

/// Every joint rotated (so every pose-corrective feature is active), some shape, a translation.
fn random_pose(model: &BodyModel) -> BodyParams {
    let mut p = BodyParams::zeros(model);
    for (j, r) in p.pose.iter_mut().enumerate() {
        let s = j as f64 + 1.0;
        *r = Vector3::new((s * 0.7).sin(), (s * 1.3).cos(), (s * 0.37).sin()) * 0.3;
    }
    for (b, x) in p.betas.iter_mut().enumerate() {
        *x = ((b as f64 + 1.0) * 0.9).sin();
    }
    p.transl = Vector3::new(0.1, -0.2, 1.5);
    p
}

/// Body-only pose: hands, jaw and eyes at rest (their correctives are skipped).
fn body_only_pose(model: &BodyModel) -> BodyParams {
    let mut p = random_pose(model);
    for r in p.pose.iter_mut().skip(22) {
        *r = Vector3::zeros();
    }
    p
}

fn subset(model: &BodyModel, n: usize) -> Vec<usize> {
    let step = model.num_vertices() / n;
    (0..n).map(|k| k * step).collect()
}

fn bench_model(c: &mut Criterion, name: &str, model: &BodyModel) {
    let params = random_pose(model);
    let mut g = c.benchmark_group(format!("body/{name}"));
    g.throughput(Throughput::Elements(model.num_vertices() as u64));
    g.bench_function("forward", |b| b.iter(|| black_box(model.forward(black_box(&params)))));
    if model.num_joints() == 55 {
        let body = body_only_pose(model);
        g.bench_function("forward_body_only_pose", |b| b.iter(|| black_box(model.forward(black_box(&body)))));
    }
    g.bench_function("forward_joints_only", |b| {
        b.iter(|| black_box(model.forward_joints(black_box(&params))))
    });
    let all_joints: Vec<usize> = (0..model.num_joints()).collect();
    let body_joints: Vec<usize> = all_joints
        .iter()
        .copied()
        .filter(|&j| is_body_joint(&model.joint_names()[j]))
        .collect();
    for n in [1000usize, 3000] {
        let vertices = subset(model, n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("forward_subset", n), &vertices, |b, v| {
            b.iter(|| black_box(model.forward_vertices(black_box(&params), VertexSet::Subset(v))))
        });
        let request = JacobianRequest {
            vertices: Some(vertices.clone()),
            free_joints: all_joints.clone(),
            betas: true,
            transl: true,
        };
        let mut jac = BodyJacobian {
            n_params: 0,
            d_vertices: Vec::new(),
            d_joints: Vec::new(),
        };
        g.bench_with_input(BenchmarkId::new("jacobian_subset_all_joints", n), &request, |b, r| {
            b.iter(|| black_box(model.forward_with_jacobian_into(black_box(&params), r, &mut jac).ok()))
        });
        let request = JacobianRequest {
            vertices: Some(vertices.clone()),
            free_joints: body_joints.clone(),
            betas: true,
            transl: true,
        };
        g.bench_with_input(BenchmarkId::new("jacobian_subset_body_joints", n), &request, |b, r| {
            b.iter(|| black_box(model.forward_with_jacobian_into(black_box(&params), r, &mut jac).ok()))
        });
    }
    g.throughput(Throughput::Elements(model.num_vertices() as u64));
    let request = JacobianRequest {
        vertices: None,
        free_joints: all_joints,
        betas: true,
        transl: true,
    };
    g.bench_function("jacobian_all_vertices_all_joints", |b| {
        b.iter(|| black_box(model.forward_with_jacobian(black_box(&params), &request)))
    });
    g.finish();
}

/// The five LBS steps one by one (where the forward pass spends its time).
fn bench_steps(c: &mut Criterion, name: &str, model: &BodyModel) {
    use bodyfuse::body::lbs;
    let params = random_pose(model);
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
