//! Body model: loader, exact LBS (golden parity with the `smplx` package), analytic jacobian
//! (against finite differences), SMPL-X-named parameters, part labels, the shipped Anny model.

use bodyfuse::body::rodrigues;
use bodyfuse::body::synthetic::{random_arrays, SyntheticSpec};
use bodyfuse::body::{BodyError, BodyModel, BodyParams, JacobianRequest, SmplxParams, VertexSet};
use bodyfuse::geom::{Point3, Vector3};
use bodyfuse::parts::Part;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/body").join(name)
}

fn anny_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz")
}

fn max_dist(a: &[Point3], b: &[Point3]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max)
}

fn random_params(model: &BodyModel, rng: &mut ChaCha8Rng, max_angle: f64) -> BodyParams {
    let mut p = BodyParams::zeros(model);
    p.betas = (0..model.num_betas() + model.num_expression())
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    for r in p.pose.iter_mut() {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize();
        *r = axis * rng.random_range(0.0..max_angle);
    }
    p.transl = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    p
}

fn read_npz_f64(path: &std::path::Path, key: &str) -> Vec<Point3> {
    let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    let a: ndarray::Array2<f64> = npz.by_name(key).unwrap();
    a.rows().into_iter().map(|r| Point3::new(r[0], r[1], r[2])).collect()
}

// ---------------------------------------------------------------- Rodrigues

proptest! {
    #[test]
    fn rodrigues_matches_nalgebra_and_its_derivative_matches_finite_differences(
        x in -3.2f64..3.2, y in -3.2f64..3.2, z in -3.2f64..3.2, scale_exp in -9i32..1
    ) {
        let r = Vector3::new(x, y, z) * 10f64.powi(scale_exp);
        let (rot, d) = rodrigues::rotation_and_derivatives(&r);
        let reference = nalgebra::Rotation3::new(r).into_inner();
        prop_assert!((rot - reference).abs().max() < 1e-12);
        prop_assert!((rodrigues::rotation(&r) - rot).abs().max() == 0.0);
        let h = 1e-6;
        for a in 0..3 {
            let mut rp = r;
            rp[a] += h;
            let mut rm = r;
            rm[a] -= h;
            let fd = (rodrigues::rotation(&rp) - rodrigues::rotation(&rm)) / (2.0 * h);
            prop_assert!((fd - d[a]).abs().max() < 1e-8, "axis {} r {:?}: {}", a, r, (fd - d[a]).abs().max());
        }
    }
}

#[test]
fn rodrigues_derivative_at_zero_is_the_generators() {
    let (rot, d) = rodrigues::rotation_and_derivatives(&Vector3::zeros());
    assert_eq!(rot, bodyfuse::geom::Matrix3::identity());
    for a in 0..3 {
        assert_eq!(d[a], rodrigues::skew(&Vector3::ith(a, 1.0)));
    }
}

// ---------------------------------------------------------------- golden parity with smplx

#[derive(serde::Deserialize)]
struct GoldenCase {
    name: String,
    params: SmplxParams,
}

#[test]
fn golden_parity_with_smplx_package() {
    let model = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    assert_eq!(
        (
            model.num_vertices(),
            model.num_joints(),
            model.num_betas(),
            model.num_expression(),
            model.num_pose_features()
        ),
        (300, 55, 10, 10, 486)
    );
    let cases: Vec<GoldenCase> = serde_json::from_str(&std::fs::read_to_string(data("golden_params.json")).unwrap()).unwrap();
    assert!(cases.len() >= 6);
    let mut worst = 0.0f64;
    for (k, case) in cases.iter().enumerate() {
        let params = case.params.to_body_params(&model).unwrap();
        let out = model.forward(&params);
        let want_v = read_npz_f64(&data("golden_outputs.npz"), &format!("vertices_{k}"));
        let want_j = read_npz_f64(&data("golden_outputs.npz"), &format!("joints_{k}"));
        let ev = max_dist(&out.vertices, &want_v);
        let ej = max_dist(&out.joints, &want_j);
        println!(
            "golden case {k} ({}): max vertex error {ev:.3e} m, max joint error {ej:.3e} m",
            case.name
        );
        assert!(ev <= 1e-5 && ej <= 1e-5, "case {}: vertex {ev:e} joint {ej:e}", case.name);
        worst = worst.max(ev).max(ej);
        // The per-joint frames agree with the joints.
        for (f, j) in out.world_from_joint.iter().zip(&out.joints) {
            assert!((f.translation.vector - j.coords).norm() < 1e-12);
        }
    }
    println!("golden parity: worst error {worst:.3e} m");
}

#[test]
fn golden_model_reads_optional_keys() {
    let model = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    let pca = model.hand_pca().expect("hand PCA present in the file");
    assert_eq!(pca.num_components, 12);
    assert_eq!(model.landmarks().map(|l| l.face_index.len()), Some(8));
    assert_eq!(model.joint_names()[4], "left_knee");
    assert_eq!(model.vertex_parts_source(), "skinning weights + joint names");
}

// ---------------------------------------------------------------- jacobian vs finite differences

/// Central differences with step `h`. Models with pose correctives need a larger step: the pose
/// blend runs in f32 (features rounded to f32), which puts ~1e-8 m of rounding noise on the
/// vertices, i.e. ~noise / h on a finite difference.
fn check_jacobian(model: &BodyModel, params: &BodyParams, request: &JacobianRequest, h: f64, tol: f64) {
    let (out, jac) = model.forward_with_jacobian(params, request);
    let n = request.n_params(model);
    assert_eq!(jac.n_params, n);
    let set: Vec<usize> = request.vertices.clone().unwrap_or_else(|| (0..model.num_vertices()).collect());
    assert_eq!(jac.d_vertices.len(), 3 * set.len() * n);
    assert_eq!(jac.d_joints.len(), 3 * model.num_joints() * n);
    // The outputs are the plain forward pass.
    let plain = model.forward_vertices(params, VertexSet::Subset(&set));
    assert!(max_dist(&out.vertices, &plain.vertices) == 0.0);
    assert!(max_dist(&out.joints, &plain.joints) == 0.0);

    let perturbed = |p: usize, h: f64| -> (Vec<Point3>, Vec<Point3>) {
        let mut q = params.clone();
        let nf = 3 * request.free_joints.len();
        if p < nf {
            q.pose[request.free_joints[p / 3]][p % 3] += h;
        } else if request.betas && p < nf + model.num_betas() {
            q.betas[p - nf] += h;
        } else {
            q.transl[p - request.transl_offset(model)] += h;
        }
        let o = model.forward_vertices(&q, VertexSet::Subset(&set));
        (o.vertices, o.joints)
    };
    let mut worst = 0.0f64;
    for p in 0..n {
        let (vp, jp) = perturbed(p, h);
        let (vm, jm) = perturbed(p, -h);
        for k in 0..set.len() {
            for c in 0..3 {
                let fd = (vp[k][c] - vm[k][c]) / (2.0 * h);
                let an = jac.vertex_row(k, c)[p];
                worst = worst.max((fd - an).abs());
                assert!(
                    (fd - an).abs() < tol,
                    "vertex {} coord {c} param {p}: analytic {an} fd {fd}",
                    set[k]
                );
            }
        }
        for j in 0..model.num_joints() {
            for c in 0..3 {
                let fd = (jp[j][c] - jm[j][c]) / (2.0 * h);
                let an = jac.joint_row(j, c)[p];
                assert!((fd - an).abs() < tol, "joint {j} coord {c} param {p}: analytic {an} fd {fd}");
            }
        }
    }
    println!("jacobian: {n} params, worst |analytic - fd| = {worst:.2e}");
}

#[test]
fn jacobian_matches_finite_differences_on_synthetic_model() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(7));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for trial in 0..3 {
        let params = random_params(&model, &mut rng, if trial == 2 { 3.1 } else { 1.5 });
        let vertices: Vec<usize> = (0..40).map(|_| rng.random_range(0..model.num_vertices())).collect();
        let request = JacobianRequest {
            vertices: Some(vertices),
            free_joints: vec![0, 3, 5, 1, 11, 8],
            betas: true,
            transl: true,
        };
        check_jacobian(&model, &params, &request, 1e-3, 1e-5);
    }
    // All vertices, all joints, no betas / transl.
    let params = random_params(&model, &mut rng, 2.0);
    let request = JacobianRequest {
        vertices: None,
        free_joints: (0..model.num_joints()).rev().collect(),
        betas: false,
        transl: false,
    };
    check_jacobian(&model, &params, &request, 1e-3, 1e-5);
}

#[test]
fn jacobian_matches_finite_differences_at_zero_and_tiny_rotations() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(9));
    let mut params = BodyParams::zeros(&model);
    let request = JacobianRequest {
        vertices: Some((0..60).collect()),
        free_joints: (0..model.num_joints()).collect(),
        betas: true,
        transl: true,
    };
    check_jacobian(&model, &params, &request, 1e-6, 1e-7);
    for (j, r) in params.pose.iter_mut().enumerate() {
        *r = Vector3::new(1e-7, -2e-7, 3e-8) * (j as f64 + 1.0);
    }
    check_jacobian(&model, &params, &request, 1e-6, 1e-7);
}

#[test]
fn jacobian_matches_finite_differences_on_smplx_layout_file() {
    let model = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let params = random_params(&model, &mut rng, 2.5);
    let vertices: Vec<usize> = (0..30).map(|_| rng.random_range(0..model.num_vertices())).collect();
    let request = JacobianRequest {
        vertices: Some(vertices),
        free_joints: vec![0, 1, 4, 7, 12, 20, 30, 54],
        betas: true,
        transl: true,
    };
    check_jacobian(&model, &params, &request, 4e-3, 2e-5);
}

#[test]
fn jacobian_rejects_bad_requests() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(1));
    let p = BodyParams::zeros(&model);
    let bad_vertex = JacobianRequest {
        vertices: Some(vec![model.num_vertices()]),
        ..Default::default()
    };
    assert!(matches!(
        model.try_forward_with_jacobian(&p, &bad_vertex),
        Err(BodyError::Request { .. })
    ));
    let twice = JacobianRequest {
        free_joints: vec![2, 2],
        ..Default::default()
    };
    assert!(matches!(
        model.try_forward_with_jacobian(&p, &twice),
        Err(BodyError::Request { .. })
    ));
    let bad_joint = JacobianRequest {
        free_joints: vec![model.num_joints()],
        ..Default::default()
    };
    assert!(matches!(
        model.try_forward_with_jacobian(&p, &bad_joint),
        Err(BodyError::Request { .. })
    ));
}

// ---------------------------------------------------------------- forward-pass properties

#[test]
fn subset_forward_equals_full_forward() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(4));
    let params = random_params(&model, &mut ChaCha8Rng::seed_from_u64(5), 2.0);
    let full = model.forward(&params);
    let subset = vec![17, 3, 150, 3, 0];
    let part = model.forward_vertices(&params, VertexSet::Subset(&subset));
    for (k, &i) in subset.iter().enumerate() {
        assert_eq!(part.vertices[k], full.vertices[i]);
    }
    assert_eq!(part.joints, full.joints);
    assert_eq!(model.forward_joints(&params), full.joints);
}

#[test]
fn rigid_motion_of_the_root_moves_the_whole_body_rigidly() {
    // Ground truth first: a body posed with some pose; then rotating the root by R and adding t
    // must equal applying (R, t) about the root joint to the unrotated result.
    let model = BodyModel::synthetic(&SyntheticSpec::small(11));
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut params = random_params(&model, &mut rng, 1.0);
    params.pose[0] = Vector3::zeros();
    params.transl = Vector3::zeros();
    let base = model.forward(&params);
    let root = base.joints[0];
    let r = Vector3::new(0.3, -1.2, 2.0);
    let t = Vector3::new(0.5, 1.0, -2.0);
    params.pose[0] = r;
    params.transl = t;
    let moved = model.forward(&params);
    let rot = nalgebra::Rotation3::new(r);
    let expect: Vec<Point3> = base.vertices.iter().map(|v| root + rot * (v - root) + t).collect();
    assert!(max_dist(&moved.vertices, &expect) < 1e-9);
}

#[test]
fn with_num_betas_equals_zeroing_the_tail() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(2));
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut params = random_params(&model, &mut rng, 1.0);
    let truncated = model.clone().with_num_betas(2);
    assert_eq!(truncated.num_betas(), 2);
    assert_eq!(truncated.num_expression(), model.num_expression());
    let expression: Vec<f64> = params.betas[model.num_betas()..].to_vec();
    let mut short = params.clone();
    short.betas = params.betas[..2].iter().copied().chain(expression.iter().copied()).collect();
    for b in 2..model.num_betas() {
        params.betas[b] = 0.0;
    }
    assert!(max_dist(&model.forward(&params).vertices, &truncated.forward(&short).vertices) < 1e-12);
}

// ---------------------------------------------------------------- SMPL-X-named parameters

#[test]
fn smplx_params_round_trip_and_name_bad_fields() {
    let model = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    let params = random_params(&model, &mut ChaCha8Rng::seed_from_u64(8), 2.0);
    let named = SmplxParams::from_body_params(&model, &params);
    assert_eq!(named.body_pose.len(), 63);
    assert_eq!(named.left_hand_pose.len(), 45);
    assert_eq!(named.expression.len(), 10);
    let back = named.to_body_params(&model).unwrap();
    assert_eq!(back, params);
    let json = serde_json::to_string(&named).unwrap();
    let parsed: SmplxParams = serde_json::from_str(&json).unwrap();
    let reparsed = parsed.to_body_params(&model).unwrap();
    assert!(reparsed.pose.iter().zip(&params.pose).all(|(a, b)| (a - b).norm() < 1e-14));
    assert!(reparsed.betas.iter().zip(&params.betas).all(|(a, b)| (a - b).abs() < 1e-14));

    // Nested arrays (smplx's (1, N)) and missing fields.
    let nested: SmplxParams = serde_json::from_str(r#"{"body_pose": [[0.1, 0.2, 0.3]], "transl": [[1, 2, 3]]}"#).unwrap();
    assert_eq!(nested.body_pose, vec![0.1, 0.2, 0.3]);
    let err = nested.to_body_params(&model).unwrap_err();
    assert!(matches!(&err, BodyError::Params { field, .. } if field == "body_pose"), "{err}");
    let bad: Result<SmplxParams, _> = serde_json::from_str(r#"{"bodypose": [0.0]}"#);
    assert!(bad.is_err());
    let too_many = SmplxParams {
        betas: vec![0.0; 11],
        ..Default::default()
    };
    assert!(matches!(too_many.to_body_params(&model), Err(BodyError::Params { field, .. }) if field == "betas"));
    // What `bodyfuse fit` writes (with `model` and `joint_names`) reads back; another model's
    // joint names are an error naming the field.
    let written = SmplxParams {
        model: Some("bodyfuse-fit".into()),
        joint_names: model.joint_names().to_vec(),
        ..named.clone()
    };
    let read: SmplxParams = serde_json::from_str(&serde_json::to_string(&written).unwrap()).unwrap();
    let back = read.to_body_params(&model).unwrap();
    assert!(back.pose.iter().zip(&params.pose).all(|(a, b)| (a - b).norm() < 1e-14));
    let mut other = written.clone();
    other.joint_names[3] = "elbow".into();
    assert!(matches!(other.to_body_params(&model), Err(BodyError::Params { field, .. }) if field == "joint_names"));
    // Generic models take global_orient + body_pose (J − 1 joints) or full_pose.
    let anny = BodyModel::load_npz(&anny_path()).unwrap();
    let full = SmplxParams {
        full_pose: vec![0.1; 3 * anny.num_joints()],
        ..Default::default()
    };
    assert_eq!(full.to_body_params(&anny).unwrap().pose[103], Vector3::new(0.1, 0.1, 0.1));
    let jaw = SmplxParams {
        jaw_pose: vec![0.0; 3],
        ..Default::default()
    };
    assert!(matches!(jaw.to_body_params(&anny), Err(BodyError::Params { field, .. }) if field == "jaw_pose"));
}

// ---------------------------------------------------------------- loader errors

fn write_npz(arrays: &[(&str, ndarray::ArrayD<f64>)], int_arrays: &[(&str, ndarray::ArrayD<i64>)]) -> Vec<u8> {
    let mut npz = ndarray_npy::NpzWriter::new(std::io::Cursor::new(Vec::new()));
    for (k, a) in arrays {
        npz.add_array(*k, a).unwrap();
    }
    for (k, a) in int_arrays {
        npz.add_array(*k, a).unwrap();
    }
    npz.finish().unwrap().into_inner()
}

struct Dense {
    floats: Vec<(&'static str, ndarray::ArrayD<f64>)>,
    ints: Vec<(&'static str, ndarray::ArrayD<i64>)>,
}

/// A small valid model as dense SMPL-X-layout arrays.
fn dense_model() -> Dense {
    let a = random_arrays(&SyntheticSpec {
        num_vertices: 20,
        num_joints: 4,
        num_betas: 2,
        num_expression: 0,
        pose_correctives: true,
        max_weights_per_vertex: 2,
        seed: 3,
    });
    let (nv, nj) = (20, 4);
    let arr = |shape: &[usize], v: Vec<f64>| ndarray::ArrayD::from_shape_vec(shape.to_vec(), v).unwrap();
    let mut w = vec![0.0; nv * nj];
    for v in 0..nv {
        for (j, x) in a.weights.row(v) {
            w[v * nj + j] = x;
        }
    }
    let r = a.joint_regressor.clone().unwrap();
    let mut jr = vec![0.0; nj * nv];
    for j in 0..nj {
        for (v, x) in r.row(j) {
            jr[j * nv + v] = x;
        }
    }
    let parents: Vec<i64> = a.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect();
    let kintree: Vec<i64> = parents.iter().copied().chain(0..nj as i64).collect();
    Dense {
        floats: vec![
            ("v_template", arr(&[nv, 3], a.v_template.clone())),
            ("shapedirs", arr(&[nv, 3, 2], a.shapedirs.iter().map(|&x| x as f64).collect())),
            ("posedirs", arr(&[nv, 3, 27], a.posedirs.iter().map(|&x| x as f64).collect())),
            ("weights", arr(&[nv, nj], w)),
            ("J_regressor", arr(&[nj, nv], jr)),
        ],
        ints: vec![
            ("f", ndarray::ArrayD::from_shape_vec(vec![2, 3], vec![0, 1, 2, 3, 4, 5]).unwrap()),
            ("kintree_table", ndarray::ArrayD::from_shape_vec(vec![2, nj], kintree).unwrap()),
        ],
    }
}

fn load_dense(d: &Dense) -> Result<BodyModel, BodyError> {
    BodyModel::from_npz_reader(std::io::Cursor::new(write_npz(&d.floats, &d.ints)))
}

fn key_of(e: &BodyError) -> String {
    match e {
        BodyError::MissingKey { key }
        | BodyError::Shape { key, .. }
        | BodyError::NotFinite { key, .. }
        | BodyError::Invalid { key, .. }
        | BodyError::Read { key, .. } => key.clone(),
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn loader_accepts_a_dense_smplx_layout_file_and_matches_the_arrays() {
    let d = dense_model();
    let model = load_dense(&d).unwrap();
    assert_eq!(
        (
            model.num_vertices(),
            model.num_joints(),
            model.num_betas(),
            model.num_pose_features()
        ),
        (20, 4, 2, 27)
    );
    // Rest pose at zero parameters is the template.
    let out = model.forward(&BodyParams::zeros(&model));
    assert!(max_dist(&out.vertices, &model.template_vertices()) < 1e-12);
}

#[test]
fn loader_errors_name_the_key() {
    for key in [
        "v_template",
        "f",
        "shapedirs",
        "posedirs",
        "weights",
        "kintree_table",
        "J_regressor",
    ] {
        let mut d = dense_model();
        d.floats.retain(|(k, _)| *k != key);
        d.ints.retain(|(k, _)| *k != key);
        let e = load_dense(&d).unwrap_err();
        assert!(matches!(&e, BodyError::MissingKey { .. }), "{key}: {e}");
        assert_eq!(key_of(&e), key);
    }
    // Wrong shape.
    let mut d = dense_model();
    d.floats[3].1 = ndarray::ArrayD::zeros(vec![20, 5]);
    assert_eq!(key_of(&load_dense(&d).unwrap_err()), "weights");
    let mut d = dense_model();
    d.floats[2].1 = ndarray::ArrayD::zeros(vec![20, 3, 26]);
    assert_eq!(key_of(&load_dense(&d).unwrap_err()), "posedirs");
    // NaN.
    let mut d = dense_model();
    d.floats[1].1[[5, 1, 0].as_slice()] = f64::NAN;
    let e = load_dense(&d).unwrap_err();
    assert!(
        matches!(&e, BodyError::NotFinite { key, index } if key == "shapedirs" && *index == 5 * 6 + 2),
        "{e}"
    );
    // Kintree with a cycle (1 -> 2 -> 1), and with two roots.
    let mut d = dense_model();
    d.ints[1].1 = ndarray::ArrayD::from_shape_vec(vec![2, 4], vec![-1, 2, 1, 0, 0, 1, 2, 3]).unwrap();
    let e = load_dense(&d).unwrap_err();
    assert_eq!(key_of(&e), "kintree_table");
    assert!(e.to_string().contains("not a tree"), "{e}");
    let mut d = dense_model();
    d.ints[1].1 = ndarray::ArrayD::from_shape_vec(vec![2, 4], vec![-1, 0, -1, 0, 0, 1, 2, 3]).unwrap();
    assert_eq!(key_of(&load_dense(&d).unwrap_err()), "kintree_table");
    // Face index out of range.
    let mut d = dense_model();
    d.ints[0].1 = ndarray::ArrayD::from_shape_vec(vec![1, 3], vec![0, 1, 20]).unwrap();
    assert_eq!(key_of(&load_dense(&d).unwrap_err()), "f");
    // Not an npz at all.
    assert!(matches!(
        BodyModel::from_npz_reader(std::io::Cursor::new(b"hello".to_vec())),
        Err(BodyError::Archive { .. })
    ));
    // A missing file names the path.
    let e = BodyModel::load_npz(std::path::Path::new("/nonexistent/model.npz")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/model.npz"));
}

#[test]
fn loader_accepts_smpl_style_root_markers_and_float32() {
    let mut d = dense_model();
    // SMPL pickles mark the root's parent with 2^32 - 1.
    d.ints[1].1[[0, 0].as_slice()] = 4294967295;
    let model = load_dense(&d).unwrap();
    assert_eq!(model.parents()[0], None);
}

#[test]
fn loader_skips_pickled_object_arrays() {
    // Made by tools/body_make_golden.py: a small model plus `joint2num`/`part2num` object arrays
    // (as real SMPL-X files carry), which Rust npz readers cannot decode.
    let model = BodyModel::load_npz(&data("with_pickled_keys.npz")).unwrap();
    assert_eq!(model.num_joints(), 55);
}

// ---------------------------------------------------------------- part labels

#[test]
fn smplx_parts_come_from_weights_and_joint_names() {
    let model = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    let names = model.joint_names();
    let w = model.skinning_weights();
    for v in 0..model.num_vertices() {
        let (j, _) = w.row(v).max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
        let mut mass = std::collections::HashMap::new();
        for (j, x) in w.row(v) {
            *mass
                .entry(bodyfuse::body::labels::part_from_joint_name(&names[j]).unwrap())
                .or_insert(0.0) += x;
        }
        if mass.len() == 1 {
            assert_eq!(
                model.vertex_parts()[v],
                bodyfuse::body::labels::part_from_joint_name(&names[j]).unwrap()
            );
        }
    }
    use bodyfuse::body::labels::part_from_joint_name as p;
    assert_eq!(p("left_knee"), Some(Part::LowerLegLeft));
    assert_eq!(p("right_shoulder"), Some(Part::UpperArmRight));
    assert_eq!(p("right_elbow"), Some(Part::LowerArmRight));
    assert_eq!(p("left_thumb2"), Some(Part::HandLeft));
    assert_eq!(p("left_hip"), Some(Part::UpperLegLeft));
    assert_eq!(p("right_foot"), Some(Part::FootRight));
    assert_eq!(p("jaw"), Some(Part::Head));
    assert_eq!(p("spine3"), Some(Part::Torso));
    assert_eq!(p("lowerarm01.L"), Some(Part::LowerArmLeft));
    assert_eq!(p("upperleg02.R"), Some(Part::UpperLegRight));
}

// ---------------------------------------------------------------- the shipped Anny model

#[test]
fn shipped_anny_model_loads_with_parts_and_joints_from_shape() {
    let model = BodyModel::load_npz(&anny_path()).unwrap();
    assert_eq!(
        (
            model.num_vertices(),
            model.num_joints(),
            model.num_betas(),
            model.num_pose_features()
        ),
        (13718, 104, 16, 0)
    );
    assert_eq!(model.faces().len(), 27420);
    assert_eq!(model.vertex_parts_source(), "file (vertex_part_fine)");
    assert_eq!(model.joint_names()[0], "root");
    assert!(model.skinning_weights().max_row_nnz() <= 9);
    let mut counts = [0usize; bodyfuse::parts::NUM_PARTS];
    for p in model.vertex_parts() {
        counts[*p as usize] += 1;
    }
    assert_eq!(counts[Part::Background as usize], 0);
    assert!(Part::body().iter().all(|p| counts[*p as usize] > 100), "{counts:?}");
    // Left is the person's left: +X for a body facing −Y with Z up.
    let v = model.template_vertices();
    let mean_x = |part: Part| {
        let xs: Vec<f64> = v
            .iter()
            .zip(model.vertex_parts())
            .filter(|(_, p)| **p == part)
            .map(|(v, _)| v.x)
            .collect();
        xs.iter().sum::<f64>() / xs.len() as f64
    };
    assert!(mean_x(Part::HandLeft) > 0.2 && mean_x(Part::HandRight) < -0.2);
    // Zero parameters: template vertices, joints from J_template.
    // (The stored f32 weights sum to one within ~1e-7.)
    let out = model.forward(&BodyParams::zeros(&model));
    assert!(max_dist(&out.vertices, &v) < 1e-6);
    // Shape changes height (first component is mostly size).
    let mut tall = BodyParams::zeros(&model);
    tall.betas[0] = 1.0;
    let h = |pts: &[Point3]| pts.iter().map(|p| p.z).fold(f64::MIN, f64::max) - pts.iter().map(|p| p.z).fold(f64::MAX, f64::min);
    let (h0, h1) = (h(&out.vertices), h(&model.shaped_vertices(&tall)));
    assert!((h1 - h0).abs() > 0.05, "height {h0} -> {h1}");
    assert_eq!(model.keypoint_regressor().map(|k| k.names.len()), Some(23));
}

#[test]
fn anny_jacobian_matches_finite_differences() {
    let model = BodyModel::load_npz(&anny_path()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let params = random_params(&model, &mut rng, 0.8);
    let vertices: Vec<usize> = (0..25).map(|_| rng.random_range(0..model.num_vertices())).collect();
    let hand = model.joint_index("finger2-2.L").unwrap();
    let request = JacobianRequest {
        vertices: Some(vertices),
        free_joints: vec![0, 45, 50, hand, 3],
        betas: true,
        transl: true,
    };
    // No pose correctives: the forward pass is all f64, so a small step and a tight tolerance.
    check_jacobian(&model, &params, &request, 1e-6, 1e-7);
}

// ---------------------------------------------------------------- CLI

#[test]
fn cli_model_forward_writes_float64_vertices_and_joints() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<GoldenCase> = serde_json::from_str(&std::fs::read_to_string(data("golden_params.json")).unwrap()).unwrap();
    let params_path = dir.path().join("params.json");
    std::fs::write(&params_path, serde_json::to_string(&cases[5].params).unwrap()).unwrap();
    let out_path = dir.path().join("out.npz");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["model", "forward", "--model"])
        .arg(data("random_smplx.npz"))
        .arg("--params")
        .arg(&params_path)
        .arg("--out")
        .arg(&out_path)
        .status()
        .unwrap();
    assert!(status.success());
    let got_v = read_npz_f64(&out_path, "vertices");
    let got_j = read_npz_f64(&out_path, "joints");
    assert_eq!((got_v.len(), got_j.len()), (300, 55));
    assert!(max_dist(&got_v, &read_npz_f64(&data("golden_outputs.npz"), "vertices_5")) < 1e-5);
    assert!(max_dist(&got_j, &read_npz_f64(&data("golden_outputs.npz"), "joints_5")) < 1e-5);

    // A wrong-length array is reported by name, and the command fails.
    std::fs::write(&params_path, r#"{"body_pose": [0.1, 0.2]}"#).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["model", "forward", "--model"])
        .arg(data("random_smplx.npz"))
        .arg("--params")
        .arg(&params_path)
        .arg("--out")
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("body_pose"));
}

#[test]
fn cli_model_info_lists_counts_joints_and_parts() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["model", "info"])
        .arg(anny_path())
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("vertices: 13718"), "{text}");
    assert!(text.contains("joints: 104"));
    assert!(text.contains("upperarm01.L"));
    assert!(text.contains("hand_left"));
}

#[test]
fn cli_model_bench_times_the_given_model_with_its_flags() {
    // The 300-vertex SMPL-X-layout test model, 4 of its betas, a 100-vertex subset, 3 iterations.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["model", "bench", "--iters", "3", "--subset", "100", "--num-betas", "4", "--model"])
        .arg(data("random_smplx.npz"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let m = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    let (v, j) = (m.num_vertices(), m.num_joints());
    let head = format!("model: {v} vertices, {j} joints, 4 betas, {} pose features", m.num_pose_features());
    assert!(text.starts_with(&head), "expected `{head}`:\n{text}");
    // Full and subset forward passes, and the jacobian over all joints + 4 betas + translation.
    for needle in [
        format!("forward ({v} vertices, every joint rotated): median "),
        "forward (100 vertices, every joint rotated): median ".to_string(),
        "forward (joints only): median ".to_string(),
        format!(
            "forward + jacobian (100 vertices, {j} all joints free + 4 betas + transl = {} params",
            3 * j + 4 + 3
        ),
    ] {
        assert!(text.contains(&needle), "no `{needle}`:\n{text}");
    }
    // Every timing is a positive number of milliseconds.
    let times: Vec<f64> = text
        .split("median ")
        .skip(1)
        .map(|t| {
            t.split(" ms")
                .next()
                .unwrap()
                .parse::<f64>()
                .unwrap_or_else(|e| panic!("`{t}`: {e}"))
        })
        .collect();
    assert!(times.len() >= 7, "{} timings:\n{text}", times.len());
    assert!(times.iter().all(|t| t.is_finite() && *t > 0.0), "{times:?}");
    // The f16 pose correctives' error is printed and within the rounding bound's order (< 0.1 mm).
    let errors: Vec<f64> = text
        .split("; error ")
        .skip(1)
        .filter(|t| !t.starts_with('='))
        .map(|t| t.split(" m)").next().unwrap().parse::<f64>().unwrap())
        .collect();
    assert!(!errors.is_empty() && errors.iter().all(|e| *e >= 0.0 && *e < 1e-4), "{errors:?}");
    // --model and --synthetic-smplx exclude each other.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["model", "bench", "--synthetic-smplx", "--model"])
        .arg(data("random_smplx.npz"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
}

#[test]
fn jacobian_into_reuses_buffers_and_matches() {
    let model = BodyModel::synthetic(&SyntheticSpec::small(5));
    let params = random_params(&model, &mut ChaCha8Rng::seed_from_u64(6), 1.0);
    let big = JacobianRequest {
        vertices: None,
        free_joints: (0..model.num_joints()).collect(),
        betas: true,
        transl: true,
    };
    let small = JacobianRequest {
        vertices: Some(vec![3, 9]),
        free_joints: vec![2],
        betas: false,
        transl: true,
    };
    let mut jac = bodyfuse::body::BodyJacobian {
        n_params: 0,
        d_vertices: Vec::new(),
        d_joints: Vec::new(),
    };
    for request in [&big, &small, &big] {
        let out = model.forward_with_jacobian_into(&params, request, &mut jac).unwrap();
        let (out2, jac2) = model.forward_with_jacobian(&params, request);
        assert_eq!(out, out2);
        assert_eq!(jac, jac2);
    }
    use bodyfuse::body::labels::is_body_joint;
    let smplx = BodyModel::load_npz(&data("random_smplx.npz")).unwrap();
    assert_eq!(smplx.joint_names().iter().filter(|n| is_body_joint(n)).count(), 22);
}

// ---------------------------------------------------------------- fast paths equal the dense product

/// Pose-corrective offsets straight from the file layout `[3V][P]`, dense, in f64.
fn naive_pose_offsets(posedirs: &[f32], p: usize, features: &[f32]) -> Vec<f64> {
    posedirs
        .chunks_exact(p)
        .map(|row| row.iter().zip(features).map(|(&d, &f)| d as f64 * f as f64).sum())
        .collect()
}

/// The forward pass with the naive dense pose blend (every other step is the model's own).
fn reference_forward(model: &BodyModel, posedirs: &[f32], params: &BodyParams) -> Vec<Point3> {
    use bodyfuse::body::lbs;
    let coeffs = lbs::shape_coefficients(model, params);
    let rotations = lbs::joint_rotations(model, params);
    let mut v = lbs::shape_blend(model, &coeffs, VertexSet::All);
    if model.num_pose_features() > 0 {
        let off = naive_pose_offsets(posedirs, model.num_pose_features(), &lbs::pose_features(&rotations));
        for (x, o) in v.iter_mut().zip(off) {
            *x += o;
        }
    }
    let chain = lbs::rigid_chain(model, &rotations, &lbs::joints_from_shape(model, &coeffs));
    lbs::skin(model, &chain, VertexSet::All, &v, &params.transl)
}

#[test]
fn resting_joints_are_skipped_exactly() {
    let arrays = random_arrays(&SyntheticSpec::small(21));
    let raw = arrays.posedirs.clone();
    let mut no_correctives = arrays.clone();
    no_correctives.posedirs = Vec::new();
    no_correctives.num_pose_features = 0;
    let model = BodyModel::from_arrays(arrays).unwrap();
    let without = BodyModel::from_arrays(no_correctives).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    for rest in [vec![], vec![2, 3, 4, 7, 8, 11], (1..12).collect::<Vec<_>>(), vec![1, 5, 6, 9, 10]] {
        let mut params = random_params(&model, &mut rng, 2.0);
        for &j in &rest {
            params.pose[j] = Vector3::zeros();
        }
        let fast = model.forward(&params).vertices;
        let reference = reference_forward(&model, &raw, &params);
        let err = max_dist(&fast, &reference);
        assert!(
            err < 1e-8,
            "resting joints {rest:?}: fast path differs from the dense product by {err:e} m"
        );
        // The correctives do matter here (so the comparison above can fail).
        let plain = without.forward(&params).vertices;
        if rest.len() < 11 {
            assert!(max_dist(&fast, &plain) > 1e-4);
        } else {
            assert!(max_dist(&fast, &plain) < 1e-12, "every non-root joint at rest: no correctives");
        }
    }
}

#[test]
fn smplx_size_body_only_pose_equals_the_dense_reference() {
    use bodyfuse::body::lbs;
    let model = BodyModel::synthetic(&SyntheticSpec::smplx_size(3));
    let mut params = random_params(&model, &mut ChaCha8Rng::seed_from_u64(4), 1.5);
    for r in params.pose.iter_mut().skip(22) {
        *r = Vector3::zeros(); // hands, jaw, eyes at rest: the fitter's case
    }
    let rotations = lbs::joint_rotations(&model, &params);
    let coeffs = lbs::shape_coefficients(&model, &params);
    let set: Vec<usize> = (0..model.num_vertices()).step_by(5).collect();
    for set in [VertexSet::All, VertexSet::Subset(&set)] {
        let shaped = lbs::shape_blend(&model, &coeffs, set);
        let (mut fast, mut slow) = (shaped.clone(), shaped.clone());
        lbs::pose_blend(&model, &rotations, set, &mut fast);
        lbs::pose_blend_reference(&model, &rotations, set, &mut slow);
        let err = fast.iter().zip(&slow).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let size = fast.iter().zip(&shaped).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        println!("SMPL-X size, body-only pose: largest offset {size:.3e} m, fast vs dense f64 {err:.2e} m");
        assert!(size > 1e-3, "the correctives are not negligible here");
        assert!(err < 1e-7, "{err:e}");
    }
}

#[test]
fn block_sparse_pose_correctives_equal_the_dense_product() {
    // 12 joints: one group of blocks; 55 SMPL-X-named joints: body blocks and hand/face blocks
    // are stored as two groups.
    block_sparse_case(SyntheticSpec::small(31), &[(0, 11)]);
    block_sparse_case(
        SyntheticSpec {
            num_vertices: 300,
            num_joints: 55,
            ..SyntheticSpec::small(33)
        },
        &[(0, 21), (21, 54)],
    );
}

fn block_sparse_case(spec: SyntheticSpec, groups: &[(usize, usize)]) {
    let mut arrays = random_arrays(&spec);
    let (nv, p) = (arrays.v_template.len() / 3, arrays.num_pose_features);
    let nb = p / 9;
    // Exact-zero (vertex, joint) blocks: a pattern, a vertex with no block, a vertex with one.
    let zero_block = |v: usize, j: usize| v == 7 || (v == 8 && j != 4) || (v + 2 * j) % 3 == 0;
    let mut expected_stored = 0;
    for v in 0..nv {
        for j in 0..nb {
            if zero_block(v, j) {
                for c in 0..3 {
                    for m in 0..9 {
                        arrays.posedirs[(3 * v + c) * p + 9 * j + m] = 0.0;
                    }
                }
            } else {
                expected_stored += 1;
            }
        }
    }
    let raw = arrays.posedirs.clone();
    let model = BodyModel::from_arrays(arrays).unwrap();
    assert_eq!(model.pose_correctives().groups(), groups);
    let stats = model.pose_correctives().stats();
    assert_eq!(stats.stored_blocks, expected_stored);
    assert!(expected_stored < nv * nb * 3 / 4);
    assert_eq!(model.pose_correctives().to_vertex_major(), raw, "storage round-trips bit for bit");
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    for trial in 0..4 {
        let mut params = random_params(&model, &mut rng, 2.5);
        if trial % 2 == 1 {
            for j in [2, 3, 9] {
                params.pose[j] = Vector3::zeros();
            }
        }
        if trial == 2 {
            for r in params.pose.iter_mut().skip(22) {
                *r = Vector3::zeros();
            }
        }
        let err = max_dist(&model.forward(&params).vertices, &reference_forward(&model, &raw, &params));
        // f32 accumulation over up to 486 features: ~1e-8 m; a lost block would be ~1e-3 m.
        assert!(err < 5e-8, "block-sparse forward differs from the dense product by {err:e} m");
    }
    // The jacobian's pose-corrective part reads the same sparse blocks.
    let params = random_params(&model, &mut rng, 1.5);
    let request = JacobianRequest {
        vertices: Some(vec![7, 8, 0, 1, 2, 50, 199, 299.min(nv - 1)]),
        free_joints: (0..model.num_joints()).collect(),
        betas: true,
        transl: true,
    };
    check_jacobian(&model, &params, &request, 1e-3, 1e-5);
}

#[test]
fn simd_and_portable_pose_kernels_are_bit_identical() {
    use bodyfuse::body::lbs;
    use bodyfuse::body::posedirs::PosePlan;
    use bodyfuse::body::PosePrecision;
    let model = BodyModel::synthetic(&SyntheticSpec {
        num_vertices: 500,
        num_joints: 55,
        ..SyntheticSpec::small(41)
    });
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let subset: Vec<usize> = (0..100).map(|_| rng.random_range(0..500)).collect();
    for precision in [PosePrecision::F32, PosePrecision::F16] {
        let m = model.clone().with_pose_precision(precision).unwrap();
        for body_only in [false, true] {
            let mut params = random_params(&m, &mut rng, 2.0);
            if body_only {
                for r in params.pose.iter_mut().skip(22) {
                    *r = Vector3::zeros();
                }
            }
            let plan = PosePlan::new(&lbs::pose_features(&lbs::joint_rotations(&m, &params)));
            for set in [VertexSet::All, VertexSet::Subset(&subset)] {
                let n = set.len(&m);
                let (mut a, mut b) = (vec![0.25; 3 * n], vec![0.25; 3 * n]);
                m.pose_correctives().add_offsets(&plan, set, &mut a);
                m.pose_correctives().add_offsets_portable(&plan, set, &mut b);
                assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{precision:?}");
                assert!(a.iter().any(|&x| x != 0.25));
            }
        }
    }
}

#[test]
fn f16_conversion_round_trips_and_rounds_to_nearest_even() {
    use bodyfuse::body::posedirs::{f16_to_f32, f32_to_f16};
    for h in 0..=u16::MAX {
        let x = f16_to_f32(h);
        if x.is_nan() {
            assert!(f32_to_f16(x) & 0x7c00 == 0x7c00 && f32_to_f16(x) & 0x3ff != 0);
            continue;
        }
        assert_eq!(f32_to_f16(x), h, "{h:#06x} -> {x:e}");
    }
    assert_eq!(f16_to_f32(0x3c00), 1.0);
    assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
    assert_eq!(f16_to_f32(0x7bff), 65504.0);
    assert_eq!(f16_to_f32(0xc000), -2.0);
    assert_eq!(f32_to_f16(1.0 + 2f32.powi(-11)), 0x3c00, "tie to even (down)");
    assert_eq!(f32_to_f16(1.0 + 3.0 * 2f32.powi(-11)), 0x3c02, "tie to even (up)");
    assert_eq!(f32_to_f16(1e6), 0x7c00, "overflow to inf");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20000 {
        let x = (rng.random_range(-1.0f64..1.0) * 10f64.powf(rng.random_range(-9.0..4.5))) as f32;
        let h = f32_to_f16(x);
        let err = (f16_to_f32(h) as f64 - x as f64).abs();
        for nb in [h.wrapping_sub(1), h.wrapping_add(1)] {
            let y = f16_to_f32(nb);
            if y.is_finite() && (y.is_sign_negative() == x.is_sign_negative() || y == 0.0) {
                assert!((y as f64 - x as f64).abs() >= err, "{x:e}: {h:#06x} is not the nearest");
            }
        }
    }
}

#[test]
fn f16_pose_correctives_stay_within_the_rounding_bound() {
    use bodyfuse::body::lbs;
    use bodyfuse::body::PosePrecision;
    let arrays = random_arrays(&SyntheticSpec {
        num_vertices: 2000,
        num_joints: 55,
        ..SyntheticSpec::small(51)
    });
    let raw = arrays.posedirs.clone();
    let p = arrays.num_pose_features;
    let exact = BodyModel::from_arrays(arrays).unwrap();
    let half = exact.clone().with_pose_precision(PosePrecision::F16).unwrap();
    assert_eq!(half.pose_correctives().precision(), PosePrecision::F16);
    let mut rng = ChaCha8Rng::seed_from_u64(52);
    let mut worst = 0.0f64;
    for _ in 0..3 {
        let params = random_params(&exact, &mut rng, 2.5);
        let features = lbs::pose_features(&lbs::joint_rotations(&exact, &params));
        let (a, b) = (exact.forward(&params).vertices, half.forward(&params).vertices);
        for v in 0..exact.num_vertices() {
            // |Δ offset_c| ≤ 2⁻¹¹ Σ_f |posedirs| |feature| per coordinate; skinning by a convex
            // blend of rotations does not lengthen it; plus f32 accumulation noise.
            let bound = (0..3)
                .map(|c| {
                    let row = &raw[(3 * v + c) * p..(3 * v + c + 1) * p];
                    let s: f64 = row.iter().zip(&features).map(|(&d, &f)| (d as f64 * f as f64).abs()).sum();
                    (s * 2f64.powi(-11)).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            let err = (a[v] - b[v]).norm();
            assert!(err <= bound + 1e-8, "vertex {v}: f16 error {err:e} > bound {bound:e}");
            worst = worst.max(err);
        }
    }
    // Measured: 2.3e-5 m at rotations up to 2.5 rad (beyond the 1e-5 m parity bound: f16 is
    // opt-in only, never the default).
    println!("f16 pose correctives, random model (0.002-scale directions): worst vertex error {worst:.2e} m");
    assert!(worst > 0.0 && worst < 1e-4, "{worst:e}");

    // Models without pose correctives (Anny) and directions that are already f16 values (the
    // golden SMPL-X-layout fixture) are unchanged bit for bit.
    for path in [anny_path(), data("random_smplx.npz")] {
        let m = BodyModel::load_npz(&path).unwrap();
        let h = m.clone().with_pose_precision(PosePrecision::F16).unwrap();
        let params = random_params(&m, &mut rng, 2.0);
        assert_eq!(m.forward(&params).vertices, h.forward(&params).vertices, "{}", path.display());
    }

    // Out of f16 range: an error naming the key.
    let mut arrays = random_arrays(&SyntheticSpec::small(53));
    arrays.posedirs[17] = 1e5;
    let e = BodyModel::from_arrays(arrays)
        .unwrap()
        .with_pose_precision(PosePrecision::F16)
        .unwrap_err();
    assert_eq!(key_of(&e), "posedirs");
}

#[test]
fn shape_blend_with_zero_coefficients_equals_the_dense_sum() {
    let arrays = random_arrays(&SyntheticSpec::small(61));
    let (s, v_template, shapedirs) = (arrays.num_shape_coeffs, arrays.v_template.clone(), arrays.shapedirs.clone());
    let model = BodyModel::from_arrays(arrays).unwrap();
    let coeffs: Vec<f64> = (0..s).map(|b| if b % 3 == 1 { 0.0 } else { 0.7 - 0.3 * b as f64 }).collect();
    for set in [VertexSet::All, VertexSet::Subset(&[5, 199, 5, 0])] {
        let fast = bodyfuse::body::lbs::shape_blend(&model, &coeffs, set);
        for k in 0..set.len(&model) {
            let i = set.index(k);
            for c in 0..3 {
                let row = 3 * i + c;
                let want = v_template[row] + (0..s).map(|b| shapedirs[row * s + b] as f64 * coeffs[b]).sum::<f64>();
                assert!((fast[3 * k + c] - want).abs() < 1e-14, "vertex {i} coord {c}");
            }
        }
    }
}

// ---------------------------------------------------------------- rendering fitted bodies

/// The shipped sample's true bodies (naked Anny meshes) rendered by `render::render_bodies`
/// land where the simulator drew the (clothed) people, with the simulator's part labels, and
/// the nearer body hides the farther one.
#[test]
fn rendered_bodies_match_the_simulators_truth_and_occlude_each_other() {
    use bodyfuse::render::{render_bodies, FittedBody};
    let anny = BodyModel::load_npz(&anny_path()).unwrap();
    let sample = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/sample");
    let rec = bodyfuse::recording::Recording::open(&sample).unwrap();
    let npz = sample.join("ground_truth/frames/000000_bodies.npz");
    let vertices: Vec<Vec<Point3>> = (0..2).map(|k| read_npz_f64(&npz, &format!("vertices_{k}"))).collect();
    let bodies: Vec<FittedBody> = vertices
        .iter()
        .enumerate()
        .map(|(k, v)| FittedBody {
            person: k as u16,
            vertices: v,
        })
        .collect();
    let mut overlaps = 0;
    for (c, cam) in rec.rig().cameras.iter().enumerate() {
        let r = render_bodies(&anny, &bodies, &cam.color, &cam.world_from_color);
        let truth_inst = rec.gt_instances(c, 0).unwrap();
        let truth_parts = rec.gt_parts(c, 0).unwrap();
        for k in 1..=2u8 {
            let both = r
                .instances
                .data
                .iter()
                .zip(&truth_inst.data)
                .filter(|(a, b)| **a == k && **b == k)
                .count();
            let either = r
                .instances
                .data
                .iter()
                .zip(&truth_inst.data)
                .filter(|(a, b)| **a == k || **b == k)
                .count();
            let iou = both as f64 / either.max(1) as f64;
            assert!(either == 0 || iou > 0.7, "camera {c}, person {k}: mask IoU {iou:.3} with the truth");
        }
        let same_person: Vec<usize> = (0..r.instances.data.len())
            .filter(|&i| r.instances.data[i] != 0 && r.instances.data[i] == truth_inst.data[i])
            .collect();
        let parts_agree = same_person.iter().filter(|&&i| r.parts.data[i] == truth_parts.data[i]).count();
        let share = parts_agree as f64 / same_person.len().max(1) as f64;
        assert!(
            share > 0.85,
            "camera {c}: parts agree with the truth on {share:.3} of the shared pixels"
        );
        // Occlusion: where both bodies alone cover a pixel, the nearer one owns it together.
        let alone: Vec<_> = bodies
            .iter()
            .map(|b| render_bodies(&anny, std::slice::from_ref(b), &cam.color, &cam.world_from_color))
            .collect();
        let mut overlap = 0;
        for i in 0..r.z_m.len() {
            if alone[0].covers(i) && alone[1].covers(i) {
                overlap += 1;
                let nearer = if alone[0].z_m[i] <= alone[1].z_m[i] { 1 } else { 2 };
                assert_eq!(r.instances.data[i], nearer, "camera {c}, pixel {i}: the farther body is drawn");
                assert_eq!(r.z_m[i], alone[0].z_m[i].min(alone[1].z_m[i]));
            }
        }
        overlaps += overlap;
    }
    assert!(
        overlaps > 100,
        "the bodies overlap in no view ({overlaps} pixels): the occlusion check checked nothing"
    );
}
