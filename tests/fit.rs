//! Fitter tests: pure pieces (kernels, Umeyama, metrics, sampling, side resolution) as property
//! tests, then ground-truth-first fits on synthetic clouds of the shipped body model, and the
//! `fit` command (`--synthetic`, `--gt-bodies`) checked against figures computed here.

use approx::assert_relative_eq;
use bodyfuse::body::{BodyModel, BodyParams, JacobianRequest};
use bodyfuse::cloud::{LabelledCloud, LabelledPoint};
use bodyfuse::eval::body as metrics;
use bodyfuse::fit::{self, synth, Ablation, FitConfig, FitError, RobustKernel};
use bodyfuse::geom::{Point3, Rotation3, Vector3};
use bodyfuse::parts::Part;
use proptest::prelude::*;
use std::path::PathBuf;
use std::sync::OnceLock;

fn model() -> &'static BodyModel {
    static M: OnceLock<BodyModel> = OnceLock::new();
    M.get_or_init(|| {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz");
        BodyModel::load_npz(&p).unwrap_or_else(|e| panic!("the shipped model {} must load: {e}", p.display()))
    })
}

proptest! {
    #[test]
    fn kernels_are_weights_in_unit_interval(r in 0.0f64..2.0, s in 0.001f64..0.5) {
        for k in [RobustKernel::L2, RobustKernel::Huber, RobustKernel::GemanMcClure] {
            let w = k.weight(r, s);
            prop_assert!(w > 0.0 && w <= 1.0 + 1e-12);
            prop_assert!(k.rho(r, s) >= 0.0);
            prop_assert!(k.rho(r, s) <= 0.5 * r * r + 1e-12);
        }
        // Huber is L2 below δ and linear above, continuous at δ.
        if r <= s { prop_assert!((RobustKernel::Huber.rho(r, s) - 0.5 * r * r).abs() < 1e-15); }
        prop_assert!((RobustKernel::Huber.rho(s * (1.0 + 1e-9), s) - RobustKernel::Huber.rho(s, s)).abs() < 1e-9);
        // IRLS weight is ρ'(r)/r: check against a finite difference.
        let h = 1e-6;
        for k in [RobustKernel::Huber, RobustKernel::GemanMcClure] {
            let rr = r + 0.01;
            let d = (k.rho(rr + h, s) - k.rho(rr - h, s)) / (2.0 * h);
            prop_assert!((d / rr - k.weight(rr, s)).abs() < 1e-4 * (1.0 + k.weight(rr, s)));
        }
    }

    #[test]
    fn umeyama_recovers_a_similarity(ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0,
                                      tx in -2.0f64..2.0, s in 0.5f64..2.0, seed in 0u64..1000) {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let r = Rotation3::new(Vector3::new(ax, ay, az)).into_inner();
        let t = Vector3::new(tx, -tx * 0.5, 0.3);
        let src: Vec<Point3> = (0..12).map(|_| Point3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))).collect();
        let dst: Vec<Point3> = src.iter().map(|p| Point3::from(s * (r * p.coords) + t)).collect();
        let sim = metrics::umeyama(&src, &dst, None, true).unwrap();
        prop_assert!((sim.scale - s).abs() < 1e-8);
        prop_assert!((sim.rotation - r).abs().max() < 1e-8);
        prop_assert!((sim.translation - t).norm() < 1e-8);
        let rigid = metrics::umeyama(&src, &src.iter().map(|p| Point3::from(r * p.coords + t)).collect::<Vec<_>>(), None, false).unwrap();
        prop_assert!((rigid.rotation - r).abs().max() < 1e-8);
        // PA-MPJPE is invariant to a similarity of the estimate.
        prop_assert!(metrics::pa_mpjpe_mm(&dst, &src).unwrap() < 1e-6);
    }
}

#[test]
fn metric_values() {
    let a = vec![Point3::new(0.0, 0.0, 0.0), Point3::new(1.0, 0.0, 0.0)];
    let b = vec![Point3::new(0.003, 0.004, 0.0), Point3::new(1.0, 0.0, 0.010)];
    assert_relative_eq!(metrics::v2v_mm(&a, &b).unwrap(), 7.5, epsilon = 1e-9);
    // RMS distance = sqrt((25+100)/2) mm; SegFit's figure divides by √3.
    assert_relative_eq!(
        metrics::segfit_rms_per_coordinate_mm(&a, &b).unwrap(),
        (62.5f64).sqrt() / 3f64.sqrt(),
        epsilon = 1e-9
    );
    assert_relative_eq!(metrics::j2j_mm(&a, &b, Some(&[1])).unwrap(), 10.0, epsilon = 1e-9);
    assert!(metrics::v2v_mm(&a, &b[..1]).is_err());
    let shifted: Vec<Point3> = a.iter().map(|p| p + Vector3::new(0.0, 0.0, 0.002)).collect();
    let d = metrics::cloud_distances(&shifted, &a).unwrap();
    assert_relative_eq!(d.d_p2v_m2, 4e-6, epsilon = 1e-12);
    assert_relative_eq!(d.chamfer_m2, 8e-6, epsilon = 1e-12);
    assert_relative_eq!(d.p2v_mean_mm, 2.0, epsilon = 1e-6);
    let seg = metrics::point_segmentation(&[1, 1, 2, 2], &[1, 2, 2, 2]).unwrap();
    // class 1: I=1, U=2; class 2: I=2, U=3.
    assert_relative_eq!(seg.miou, (0.5 + 2.0 / 3.0) / 2.0, epsilon = 1e-12);
    assert_relative_eq!(seg.accuracy, 0.75, epsilon = 1e-12);
}

#[test]
fn surface_sampling_is_uniform_by_area() {
    // Two triangles, areas 0.5 and 1.5 (ratio 1:3).
    let v = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 0.0, 0.0),
        Point3::new(0.0, 1.0, 0.0),
        Point3::new(3.0, 0.0, 1.0),
        Point3::new(3.0, 1.0, 1.0),
        Point3::new(3.0, 0.0, 4.0),
    ];
    let f = vec![[0, 1, 2], [3, 4, 5]];
    let parts = vec![Part::Head, Part::Head, Part::Head, Part::Torso, Part::Torso, Part::Torso];
    let s = fit::sample::sample_surface(&v, &f, &parts, 20000, 5);
    assert_eq!(s.len(), 20000);
    let second = s.iter().filter(|x| x.part == Part::Torso).count() as f64 / s.len() as f64;
    assert!((second - 0.75).abs() < 0.015, "share on the 3x larger triangle: {second}");
    for x in &s {
        if x.part == Part::Head {
            assert!(x.p.z.abs() < 1e-12 && x.p.x >= -1e-12 && x.p.y >= -1e-12 && x.p.x + x.p.y <= 1.0 + 1e-12);
        } else {
            assert!((x.p.x - 3.0).abs() < 1e-12);
        }
    }
    // Uniform inside a triangle: the mean is the centroid.
    let head: Vec<&fit::sample::SurfaceSample> = s.iter().filter(|x| x.part == Part::Head).collect();
    let mx = head.iter().map(|x| x.p.x).sum::<f64>() / head.len() as f64;
    assert!((mx - 1.0 / 3.0).abs() < 0.01, "{mx}");
}

#[test]
fn two_means_splits_two_blobs() {
    let mut pts = Vec::new();
    for i in 0..50 {
        let e = (i as f64 * 0.37).sin() * 0.02;
        pts.push(Point3::new(-0.3 + e, e, 0.0));
        pts.push(Point3::new(0.3 - e, e, 0.01));
    }
    let idx: Vec<usize> = (0..pts.len()).collect();
    let (a, b) = fit::sides::two_means(&pts, &idx);
    assert_eq!(a.len(), 50);
    assert_eq!(b.len(), 50);
    let sa = pts[a[0]].x.signum();
    assert!(a.iter().all(|&i| pts[i].x.signum() == sa) && b.iter().all(|&i| pts[i].x.signum() == -sa));
}

#[test]
fn model_jacobian_matches_finite_differences() {
    let m = model();
    let free = fit::body_joint_indices(m);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    let p = synth::sample_params(m, &free, &synth::SynthConfig::default(), &mut rng);
    let verts = vec![10, 5000, 9000, m.num_vertices() - 1];
    let req = JacobianRequest {
        vertices: Some(verts.clone()),
        free_joints: free.clone(),
        betas: true,
        transl: true,
    };
    let (_, jac) = m.forward_with_jacobian(&p, &req);
    let pos = |q: &BodyParams| -> Vec<Point3> {
        let out = m.forward(q);
        verts.iter().map(|&v| out.vertices[v]).collect()
    };
    let h = 1e-6;
    let nf = free.len();
    // Check a few parameters of each kind: joint axis-angle components, betas, transl.
    let checks: Vec<usize> = vec![0, 1, 5, 3 * (nf / 2), 3 * nf - 1, 3 * nf, 3 * nf + 3, jac.n_params - 1];
    for &c in &checks {
        let mut a = p.clone();
        let mut b = p.clone();
        if c < 3 * nf {
            a.pose[free[c / 3]][c % 3] += h;
            b.pose[free[c / 3]][c % 3] -= h;
        } else if c < 3 * nf + m.num_betas() {
            a.betas[c - 3 * nf] += h;
            b.betas[c - 3 * nf] -= h;
        } else {
            a.transl[c - 3 * nf - m.num_betas()] += h;
            b.transl[c - 3 * nf - m.num_betas()] -= h;
        }
        let (pa, pb) = (pos(&a), pos(&b));
        for r in 0..verts.len() {
            for k in 0..3 {
                let fd = (pa[r][k] - pb[r][k]) / (2.0 * h);
                let an = jac.d_vertices[(r * 3 + k) * jac.n_params + c];
                assert!(
                    (fd - an).abs() < 1e-5,
                    "param {c} vertex {} axis {k}: fd {fd} vs jacobian {an}",
                    verts[r]
                );
            }
        }
    }
}

fn fit_synth(cfg: &FitConfig, scfg: &synth::SynthConfig, n: usize, seed: u64) -> Vec<(f64, f64, f64, f64, fit::FitReport)> {
    let m = model();
    let joints = fit::body_joint_indices(m);
    let fitter = fit::Fitter::new(m, cfg.clone()).unwrap();
    synth::persons(m, &joints, scfg, n, seed)
        .iter()
        .map(|sp| {
            let r = fitter.fit(&sp.points, None, &[], 0).unwrap();
            let v2v = metrics::v2v_mm(&r.output.vertices, &sp.gt.vertices).unwrap();
            let j2j = metrics::j2j_mm(&r.output.joints, &sp.gt.joints, Some(&joints)).unwrap();
            let before: Vec<u8> = sp.points.iter().map(|p| p.part).collect();
            let mb = metrics::point_segmentation(&before, &sp.gt_labels).unwrap().miou;
            let ma = metrics::point_segmentation(&r.refined_labels, &sp.gt_labels).unwrap().miou;
            (v2v, j2j, mb, ma, r.report)
        })
        .collect()
}

#[test]
fn fits_synthetic_persons_accurately() {
    let res = fit_synth(&FitConfig::default(), &synth::SynthConfig::default(), 4, 11);
    let mut v2v: Vec<f64> = res.iter().map(|r| r.0).collect();
    let mut j2j: Vec<f64> = res.iter().map(|r| r.1).collect();
    v2v.sort_by(f64::total_cmp);
    j2j.sort_by(f64::total_cmp);
    eprintln!("v2v {v2v:?} j2j {j2j:?}");
    assert!(metrics::median(&v2v).unwrap() < 25.0, "median V2V {v2v:?}");
    assert!(metrics::median(&j2j).unwrap() < 20.0, "median J2J {j2j:?}");
    for (_, _, before, after, rep) in &res {
        assert!(after > before, "refined mIoU {after} not above {before}");
        assert!(
            rep.residual_median_m < 0.01 && rep.iterations > 0 && rep.points_used > 300,
            "{rep:?}"
        );
    }
}

#[test]
fn asymmetric_term_inflates_the_body_less_under_clothing() {
    // Torso, upper arms and legs under 0–4 cm of clothing (touching in places, folds between);
    // the truth is the naked body. The symmetric fit puts the torso surface into the clothing;
    // the asymmetric one stays nearer the body (mean signed offset of the fitted torso along
    // the true outward normals).
    let m = model();
    let joints = fit::body_joint_indices(m);
    let scfg = synth::SynthConfig {
        clothing_offset_m: 0.04,
        ..Default::default()
    };
    let persons = synth::persons(m, &joints, &scfg, 3, 5);
    let torso_offset_mm = |outside_weight: f64| {
        let cfg = FitConfig {
            data: bodyfuse::fit::DataTermConfig {
                outside_weight: outside_weight,
                ..Default::default()
            },
            ..Default::default()
        };
        let fitter = fit::Fitter::new(m, cfg).unwrap();
        let mut offsets = Vec::new();
        for sp in &persons {
            let r = fitter.fit(&sp.points, None, &[], 0).unwrap();
            let normals = fit::sample::vertex_normals(&sp.gt.vertices, m.faces());
            let (mut sum, mut n) = (0.0, 0.0);
            for (i, part) in m.vertex_parts().iter().enumerate() {
                if *part == Part::Torso {
                    sum += (r.output.vertices[i] - sp.gt.vertices[i]).dot(&normals[i]);
                    n += 1.0;
                }
            }
            offsets.push(1e3 * sum / n);
        }
        metrics::median(&offsets).unwrap()
    };
    let symmetric = torso_offset_mm(1.0);
    let asymmetric = torso_offset_mm(FitConfig::default().data.outside_weight);
    eprintln!("clothed cloud: torso offset symmetric {symmetric:.1} mm, asymmetric {asymmetric:.1} mm");
    assert!(symmetric > 8.0, "the symmetric fit should sit in the clothing: {symmetric}");
    assert!(asymmetric < symmetric - 4.0, "asymmetric {asymmetric} vs symmetric {symmetric}");
}

#[test]
fn refinement_trusts_a_reliable_class_and_corrects_a_noisy_one() {
    // Torso vertices along x in [0, 1], head vertices along x in [2, 3] (y = z = 0).
    let mut vertices = Vec::new();
    let mut parts = Vec::new();
    for i in 0..=100 {
        vertices.push(Point3::new(i as f64 * 0.01, 0.0, 0.0));
        parts.push(Part::Torso);
        vertices.push(Point3::new(2.0 + i as f64 * 0.01, 0.0, 0.0));
        parts.push(Part::Head);
    }
    let (t, h) = (Part::Torso as u8, Part::Head as u8);
    let mut pts = Vec::new();
    let mut input = Vec::new();
    // 20 torso points on the torso, 1 torso point on the head (a fit error there).
    for i in 0..20 {
        pts.push(Vector3::new(i as f64 * 0.05, 0.01, 0.0));
        input.push(t);
    }
    pts.push(Vector3::new(2.5, 0.01, 0.0));
    input.push(t);
    // Head labels: 5 on the head, 5 bleeding onto the torso (a noisy parser).
    for i in 0..5 {
        pts.push(Vector3::new(2.1 + i as f64 * 0.1, 0.01, 0.0));
        input.push(h);
        pts.push(Vector3::new(0.1 + i as f64 * 0.1, 0.01, 0.0));
        input.push(h);
    }
    // Far from the body: one of the noisy class, one of the trusted class.
    pts.push(Vector3::new(1.5, 0.5, 0.0));
    input.push(h);
    pts.push(Vector3::new(0.5, 0.5, 0.0));
    input.push(t);
    let rule = fit::Refinement {
        keep_radius_m: 0.03,
        max_distance_m: 0.1,
        explain_distance_m: f64::INFINITY,
        trust_agreement: 0.9,
        unsided: false,
    };
    let out = fit::refine_labels(&vertices, &parts, &pts, &input, &rule);
    assert!(out[..20].iter().all(|&l| l == t));
    assert_eq!(out[20], t, "a trusted class keeps its label where the fit disagrees");
    for k in 0..5 {
        assert_eq!(out[21 + 2 * k], h);
        assert_eq!(out[22 + 2 * k], t, "an unreliable class takes the fit's label");
    }
    assert_eq!(out[31], 0, "far from the body, unreliable class: not the body");
    assert_eq!(out[32], t, "far from the body, trusted class: kept");
    // SegFit's rule (trust nothing): the torso point on the head becomes head.
    let segfit = fit::Refinement {
        trust_agreement: 2.0,
        ..rule
    };
    assert_eq!(fit::refine_labels(&vertices, &parts, &pts, &input, &segfit)[20], h);
    // A head label 6 cm off the torso, where the fit confirms nothing: the fit does not explain
    // it, so it keeps its label (SegFit's rule gives it the nearest part); 2 cm off, the fit
    // explains it and relabels it.
    let off = [Vector3::new(0.5, 0.06, 0.0), Vector3::new(0.5, 0.02, 0.0)];
    let explain = fit::Refinement {
        explain_distance_m: 0.05,
        ..segfit
    };
    assert_eq!(fit::refine_labels(&vertices, &parts, &off, &[h, h], &explain), vec![h, t]);
    assert_eq!(fit::refine_labels(&vertices, &parts, &off, &[h, h], &segfit), vec![t, t]);
}

#[test]
fn background_points_on_a_fitted_body_take_its_part_except_beside_the_feet() {
    let mut vertices = Vec::new();
    let mut parts = Vec::new();
    for i in 0..=100 {
        vertices.push(Point3::new(i as f64 * 0.01, 0.0, 1.0));
        parts.push(Part::Torso);
    }
    for i in 0..=20 {
        vertices.push(Point3::new(2.0 + i as f64 * 0.01, 0.0, 0.05));
        parts.push(Part::FootLeft);
    }
    let pts = vec![
        Vector3::new(0.5, 0.02, 1.0),  // 2 cm off the torso: claimed
        Vector3::new(0.5, 0.0, 1.05),  // 5 cm off: not
        Vector3::new(2.1, 0.0, 0.03),  // 2 cm beside a sole: floor, not claimed
        Vector3::new(-3.0, 0.0, 1.0),  // far outside the body's bounds
        Vector3::new(0.999, 0.0, 1.0), // on the torso's last vertex
    ];
    let t = Part::Torso as u8;
    let parts_of = |c: Vec<Option<(u8, f64)>>| c.into_iter().map(|c| c.map_or(0, |(p, _)| p)).collect::<Vec<u8>>();
    let claimed = fit::claim_background(&vertices, &parts, &pts, 0.03);
    assert!((claimed[0].unwrap().1 - 0.02).abs() < 1e-9, "the distance to the claiming vertex");
    assert_eq!(parts_of(claimed), vec![t, 0, 0, 0, t]);
    assert_eq!(parts_of(fit::claim_background(&vertices, &parts, &pts, 0.0)), vec![0; 5], "0 = off");
    assert_eq!(
        parts_of(fit::claim_background(&[], &[], &pts, 0.03)),
        vec![0; 5],
        "no body: nothing claimed"
    );
}

#[test]
fn block_sparse_gauss_newton_matrix_equals_the_dense_product() {
    // 5 joint blocks + 4 dense columns; rows touch random subsets of the joints.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (np, rows) = (5 * 3 + 4, 200);
    let mut at = nalgebra::DMatrix::<f64>::zeros(np, rows);
    for r in 0..rows {
        let mask: u8 = rng.random();
        for q in 0..5 {
            if mask & (1 << q) != 0 {
                for a in 0..3 {
                    at[(3 * q + a, r)] = rng.random_range(-1.0..1.0);
                }
            }
        }
        for c in 15..np {
            at[(c, r)] = rng.random_range(-1.0..1.0);
        }
    }
    let dense = &at * at.transpose();
    let sparse = fit::gram_block_sparse(&at, 5);
    assert!((dense - sparse).abs().max() < 1e-12);
}

#[test]
fn example_fit_config_documents_the_defaults() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/fit.yaml")).unwrap();
    let cfg: FitConfig = serde_norway::from_str(&text).unwrap();
    assert_eq!(cfg, FitConfig::default(), "examples/fit.yaml documents the defaults");
    cfg.validate().unwrap();
}

#[test]
fn resolves_sides_for_a_parser_without_sides() {
    let scfg = synth::SynthConfig {
        drop_sides: true,
        ..Default::default()
    };
    let res = fit_synth(&FitConfig::default(), &scfg, 3, 21);
    let v2v: Vec<f64> = res.iter().map(|r| r.0).collect();
    eprintln!("v2v without sides {v2v:?}");
    assert!(res.iter().all(|r| r.4.sides_resolved && r.4.hypotheses == 4));
    assert!(metrics::median(&v2v).unwrap() < 35.0, "{v2v:?}");
}

#[test]
fn centroid_only_is_worse_than_the_full_fit_and_no_parts_runs() {
    let scfg = synth::SynthConfig::default();
    let full = fit_synth(&FitConfig::default(), &scfg, 2, 31);
    let only = fit_synth(
        &FitConfig {
            research: bodyfuse::fit::ResearchConfig {
                ablation: Ablation::CentroidOnly,
                ..Default::default()
            },
            ..Default::default()
        },
        &scfg,
        2,
        31,
    );
    for (f, o) in full.iter().zip(&only) {
        assert!(o.0 > f.0, "centroid-only V2V {} should exceed full {}", o.0, f.0);
        assert_eq!(o.4.iterations, 0);
    }
    let np = fit_synth(
        &FitConfig {
            research: bodyfuse::fit::ResearchConfig {
                ablation: Ablation::NoParts,
                ..Default::default()
            },
            ..Default::default()
        },
        &scfg,
        1,
        31,
    );
    assert_eq!(np[0].4.hypotheses, 4);
}

#[test]
fn the_kept_hypothesis_carries_the_refined_labels_of_its_own_body() {
    // The fitter refines labels only on the fits it keeps: after the side test (two fits) and
    // the limb test (a re-fit per limb), the labels and the relabelled fraction it returns must
    // be the kept body's own, for a cold fit, a warm fit and a re-fit.
    let m = model();
    let joints = fit::body_joint_indices(m);
    let sp = &synth::persons(m, &joints, &synth::SynthConfig::default(), 1, 5)[0];
    let cfg = FitConfig::default();
    let fitter = fit::Fitter::new(m, cfg.clone()).unwrap();
    let pts: Vec<Vector3> = sp.points.iter().map(|p| p.point().coords).collect();
    let input: Vec<u8> = sp.points.iter().map(|p| p.part).collect();
    let check = |what: &str, r: &fit::FitResult, unsided: bool| {
        assert_eq!(r.refined_labels.len(), sp.points.len(), "{what}");
        let changed = r.refined_labels.iter().zip(&input).filter(|(a, b)| a != b).count();
        let fraction = changed as f64 / input.len() as f64;
        assert_eq!(r.report.relabelled_fraction, fraction, "{what}");
        if r.report.relabel_refits == 0 {
            // Refined from the input labels: recomputing on the kept body gives the same.
            let own = fit::refine_labels(&r.output.vertices, m.vertex_parts(), &pts, &input, &cfg.refinement_rule(unsided));
            assert_eq!(r.refined_labels, own, "{what}: the labels are not the kept body's");
        }
    };
    let cold = fitter.fit(&sp.points, None, &[], 0).unwrap();
    assert_eq!(cold.report.side_test_scores.len(), 2, "the side test did not run");
    assert!(cold.report.limb_test_scores.len() > 1, "the limb test did not run");
    check("cold", &cold, cold.report.sides_resolved);
    let warm = fitter.fit(&sp.points, Some(&sp.gt_params), &[], 0).unwrap();
    check("warm", &warm, warm.report.sides_resolved);
    let refit = fitter.refit(&sp.points, &cold, &[], 0, 2, None).unwrap();
    check("refit", &refit, refit.report.sides_resolved);
}

#[test]
fn warm_start_from_the_truth_stays_at_the_truth() {
    let m = model();
    let joints = fit::body_joint_indices(m);
    let sp = &synth::persons(m, &joints, &synth::SynthConfig::default(), 1, 41)[0];
    let r = fit::fit_person(m, &sp.points, &FitConfig::default(), Some(&sp.gt_params)).unwrap();
    assert!(r.report.warm_started);
    let v2v = metrics::v2v_mm(&r.output.vertices, &sp.gt.vertices).unwrap();
    assert!(v2v < 15.0, "{v2v}");
}

/// Two synthetic persons (random shape and pose, default noise) `spacing_m` apart along x.
fn two_synthetic_persons(seed: u64, spacing_m: f64) -> Vec<synth::SynthPerson> {
    let m = model();
    let joints = fit::body_joint_indices(m);
    let scfg = synth::SynthConfig::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    (0..2u16)
        .map(|k| {
            let mut p = synth::sample_params(m, &joints, &scfg, &mut rng);
            p.transl = Vector3::new(spacing_m * k as f64, 0.0, 0.0);
            synth::render(m, &p, &scfg, &mut rng, k)
        })
        .collect()
}

#[test]
fn fits_two_persons_of_a_frame() {
    let m = model();
    let gts = two_synthetic_persons(51, 0.9);
    let inputs: Vec<fit::PersonInput> = gts
        .iter()
        .enumerate()
        .map(|(k, sp)| fit::PersonInput {
            person: k as u16,
            points: sp.points.clone(),
            warm_start: None,
        })
        .collect();
    let frame = fit::fit_frame(m, &inputs, &FitConfig::default()).unwrap();
    assert_eq!(frame.persons.len(), 2);
    for ((id, r), gt) in frame.persons.iter().zip(&gts) {
        let r = r.as_ref().unwrap();
        let v2v = metrics::v2v_mm(&r.output.vertices, &gt.gt.vertices).unwrap();
        eprintln!(
            "person {id}: v2v {v2v:.1} mm, refitted {}, report {:?}",
            frame.refitted_for_contact, r.report
        );
        assert!(v2v < 40.0, "person {id}: {v2v}");
    }
}

#[test]
fn errors_name_the_problem() {
    let m = model();
    let few: Vec<LabelledPoint> = (0..10)
        .map(|i| LabelledPoint {
            p_world: [i as f32 * 0.01, 0.0, 0.0],
            rgb: [0; 3],
            part: 2,
            person: 0,
            camera: 0,
        })
        .collect();
    match fit::fit_person(m, &few, &FitConfig::default(), None) {
        Err(FitError::TooFewPoints { have: 10, .. }) => {}
        other => panic!("expected TooFewPoints, got {other:?}"),
    }
    let bad = FitConfig {
        data: bodyfuse::fit::DataTermConfig {
            robust_scale_m: -1.0,
            ..Default::default()
        },
        ..Default::default()
    };
    let e = fit::fit_person(m, &few, &bad, None).unwrap_err();
    assert!(e.to_string().contains("robust_scale_m"), "{e}");
    for (cfg, field) in [
        (
            FitConfig {
                data: bodyfuse::fit::DataTermConfig {
                    outside_weight: 0.0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "data.outside_weight",
        ),
        (
            FitConfig {
                data: bodyfuse::fit::DataTermConfig {
                    outside_band_m: -0.01,
                    ..Default::default()
                },
                ..Default::default()
            },
            "data.outside_band_m",
        ),
        (
            FitConfig {
                multi_person: bodyfuse::fit::MultiPersonConfig {
                    contact_outer_iterations: 0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "multi_person.contact_outer_iterations",
        ),
        (
            FitConfig {
                refinement: bodyfuse::fit::RefinementConfig {
                    trust_agreement: f64::NAN,
                    ..Default::default()
                },
                ..Default::default()
            },
            "refinement.trust_agreement",
        ),
    ] {
        let e = cfg.validate().unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let one_part: Vec<LabelledPoint> = (0..100)
        .map(|i| LabelledPoint {
            p_world: [(i % 10) as f32 * 0.01, (i / 10) as f32 * 0.01, 0.0],
            rgb: [0; 3],
            part: 2,
            person: 0,
            camera: 0,
        })
        .collect();
    assert!(matches!(
        fit::fit_person(m, &one_part, &FitConfig::default(), None),
        Err(FitError::TooFewParts { have: 1, .. })
    ));
    let cfg: Result<FitConfig, _> = serde_norway::from_str("max_points_per_part: 10\nno_such_field: 1\n");
    assert!(cfg.is_err());
}

#[test]
fn cli_fits_a_cloud_and_writes_everything() {
    let m = model();
    let joints = fit::body_joint_indices(m);
    let sp = &synth::persons(m, &joints, &synth::SynthConfig::default(), 1, 61)[0];
    let dir = tempfile::tempdir().unwrap();
    let cloud = dir.path().join("cloud.ply");
    LabelledCloud { points: sp.points.clone() }.write_ply(&cloud).unwrap();
    let out = dir.path().join("out");
    let args = bodyfuse::cli::fit::FitArgs {
        cloud: Some(cloud),
        model: Some(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz")),
        out: out.clone(),
        config: None,
        ablation: None,
        optimiser: None,
        synthetic: None,
        seed: 1,
        drop_sides: false,
        synth_config: None,
        gt_bodies: None,
        completed_samples: 2000,
    };
    bodyfuse::cli::fit::run(args).unwrap();
    let params: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("person_0.params.json")).unwrap()).unwrap();
    for k in ["global_orient", "body_pose", "betas", "transl"] {
        assert!(params.get(k).is_some(), "{k}");
    }
    assert_eq!(params["body_pose"].as_array().unwrap().len(), m.num_joints() - 1);
    let refined = LabelledCloud::read_ply(&out.join("refined_labels.ply")).unwrap();
    assert_eq!(refined.len(), sp.points.len());
    let completed = LabelledCloud::read_ply(&out.join("person_0.completed.ply")).unwrap();
    assert_eq!(completed.len(), 2000);
    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("person_0.report.json")).unwrap()).unwrap();
    assert!(report["iterations"].as_u64().unwrap() > 0 && report["time_ms"].as_f64().unwrap() > 0.0);
    for f in ["person_0.mesh.ply", "person_0.mesh.obj", "person_0.params.npz", "report.json"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The fitted transl is near the truth's.
    let t = params["transl"].as_array().unwrap();
    let d = (0..3)
        .map(|k| (t[k].as_f64().unwrap() - sp.gt_params.transl[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d < 0.1, "transl off by {d} m");
}

/// 600 poses of the simulator's sampler, and the default fitter without and with the pose
/// prior learned from them.
fn fitters_with_and_without_prior() -> (Vec<BodyParams>, Vec<usize>, fit::Fitter<'static>, fit::Fitter<'static>) {
    let m = model();
    let (samples, labels): (Vec<BodyParams>, Vec<usize>) = bodyfuse::sim::people::sample_poses(m, &Default::default(), 600, 3)
        .unwrap()
        .into_iter()
        .unzip();
    let prior = fit::PosePrior::learn_mixture(&samples, &labels, &fit::body_joint_indices(m), 0.15).unwrap();
    assert_eq!(prior.samples, 600);
    let plain = fit::Fitter::new(m, FitConfig::default()).unwrap();
    let with_prior = fit::Fitter::new(m, FitConfig::default()).unwrap().with_pose_prior(prior).unwrap();
    (samples, labels, plain, with_prior)
}

/// The points of a cloud but those of the left forearm and hand (a forearm no camera sees).
fn without_left_forearm(points: &[LabelledPoint]) -> Vec<LabelledPoint> {
    points
        .iter()
        .filter(|p| p.part != Part::LowerArmLeft as u8 && p.part != Part::HandLeft as u8)
        .copied()
        .collect()
}

/// A forearm and hand no camera sees: the learned pose prior holds them where people hold
/// them (the sampler's poses), the rest-pose regulariser alone leaves them far off.
#[test]
fn pose_prior_places_an_unseen_forearm() {
    use rand::SeedableRng;
    let m = model();
    let (samples, labels, plain, with_prior) = fitters_with_and_without_prior();
    let wrist = m.joint_index("wrist.L").unwrap();
    let elbow = m.joint_index("lowerarm01.L").unwrap();
    let scfg = synth::SynthConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut err_plain, mut err_prior) = (Vec::new(), Vec::new());
    // Three standing and three walking people, different persons and instants.
    let standing = bodyfuse::sim::people::pose_label_of(bodyfuse::sim::PoseKind::Standing, false);
    let walking = bodyfuse::sim::people::pose_label_of(bodyfuse::sim::PoseKind::Walking, false);
    let picks: Vec<usize> = [standing, walking]
        .iter()
        .flat_map(|&l| {
            let labels = &labels;
            (0..samples.len()).filter(move |&i| labels[i] == l).step_by(9).take(3)
        })
        .collect();
    assert_eq!(picks.len(), 6);
    for (k, &i) in picks.iter().enumerate() {
        let mut gt = samples[i].clone();
        gt.pose[0] = Vector3::new(0.0, 0.0, 0.4 * k as f64);
        let sp = synth::render(m, &gt, &scfg, &mut rng, 0);
        let seen = without_left_forearm(&sp.points);
        for (fitter, errs) in [(&plain, &mut err_plain), (&with_prior, &mut err_prior)] {
            let r = fitter.fit(&seen, None, &[], 0).unwrap();
            let e = (r.output.joints[wrist] - sp.gt.joints[wrist]).norm() * 1e3;
            errs.push(e);
            assert!((r.output.joints[elbow] - sp.gt.joints[elbow]).norm() < 0.08, "the elbow is seen");
        }
    }
    let (a, b) = (metrics::median(&err_plain).unwrap(), metrics::median(&err_prior).unwrap());
    eprintln!("unseen wrist error (mm): rest-pose prior {err_plain:.0?}, learned prior {err_prior:.0?}");
    assert!(
        b < 0.5 * a && b < 50.0,
        "median wrist error: rest-pose prior {a:.0} mm, learned prior {b:.0} mm"
    );
}

/// Tracking: a forearm seen in the last frame (the warm start, bent off the prior's usual pose)
/// and lost in this one is held near its last pose: it drifts towards the prior's pose much
/// less than without the hold (measured: wrist 105 mm median off its last place, 191 mm
/// without; a stronger hold costs accuracy on the simulated recordings, whose poses come from
/// the prior's own sampler).
#[test]
fn a_forearm_the_cameras_lose_is_held_near_its_last_pose() {
    use rand::SeedableRng;
    let m = model();
    let (samples, _, _, held) = fitters_with_and_without_prior();
    let cfg = FitConfig {
        priors: bodyfuse::fit::PriorsConfig {
            hold_unseen_weight: 0.0,
            ..Default::default()
        },
        ..FitConfig::default()
    };
    let prior = held.pose_prior().unwrap().clone();
    let free = fit::Fitter::new(m, cfg).unwrap().with_pose_prior(prior).unwrap();
    let elbow = m.joint_index("lowerarm01.L").unwrap();
    let wrist = m.joint_index("wrist.L").unwrap();
    let scfg = synth::SynthConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let (mut err_held, mut err_free) = (Vec::new(), Vec::new());
    for k in 0..4 {
        let mut gt = samples[40 * k].clone();
        gt.pose[0] = Vector3::new(0.0, 0.0, 0.5 * k as f64);
        gt.pose[elbow] += Vector3::new(0.0, 1.1, 0.0);
        let sp = synth::render(m, &gt, &scfg, &mut rng, 0);
        let lost = without_left_forearm(&sp.points);
        for (fitter, errs) in [(&held, &mut err_held), (&free, &mut err_free)] {
            let r = fitter.fit(&lost, Some(&gt), &[], 0).unwrap();
            errs.push((r.output.joints[wrist] - sp.gt.joints[wrist]).norm() * 1e3);
        }
    }
    let (a, b) = (metrics::median(&err_free).unwrap(), metrics::median(&err_held).unwrap());
    eprintln!("lost forearm, wrist error (mm): free {err_free:.0?}, held {err_held:.0?}");
    assert!(b < 0.7 * a && b < 150.0, "median wrist error: free {a:.0} mm, held {b:.0} mm");
}

/// Where the cameras see every limb, the data decides: the learned prior (whose poses differ
/// from these random ones) costs little accuracy, because its share falls with coverage.
#[test]
fn pose_prior_does_not_override_seen_limbs() {
    let m = model();
    let joints = fit::body_joint_indices(m);
    let (_, _, plain, with_prior) = fitters_with_and_without_prior();
    let persons = synth::persons(m, &joints, &synth::SynthConfig::default(), 6, 21);
    let v2v = |f: &fit::Fitter| -> f64 {
        let e: Vec<f64> = persons
            .iter()
            .map(|sp| metrics::v2v_mm(&f.fit(&sp.points, None, &[], 0).unwrap().output.vertices, &sp.gt.vertices).unwrap())
            .collect();
        metrics::median(&e).unwrap()
    };
    let (a, b) = (v2v(&plain), v2v(&with_prior));
    eprintln!("random poses, every limb seen: V2V median {a:.1} mm without the prior, {b:.1} mm with it");
    assert!(b < a + 6.0 && b < 25.0, "V2V median {a:.1} mm without the prior, {b:.1} mm with it");
}

// The learned pose prior's statistics.
fn prior_params(nj: usize, f: impl Fn(usize) -> Vector3) -> BodyParams {
    BodyParams {
        betas: vec![],
        pose: (0..nj).map(f).collect(),
        transl: Vector3::zeros(),
    }
}

#[test]
fn pose_prior_learns_mean_and_spread() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let s: Vec<BodyParams> = (0..400)
        .map(|_| {
            let (t, u): (f64, f64) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            prior_params(3, |j| {
                if j == 1 {
                    Vector3::new(0.5 + 0.2 * t, 0.0, 0.0)
                } else {
                    Vector3::new(0.0, 0.1 * u, 0.0)
                }
            })
        })
        .collect();
    let p = fit::PosePrior::learn(&s, &[0, 1, 2], 0.01).unwrap();
    assert_eq!(p.joints, vec![1, 2]);
    assert!((p.mean_of(1).unwrap().x - 0.5).abs() < 0.02, "{:?}", p.mean);
    // One standard deviation along joint 1's x is ~1 in Mahalanobis units; the same angle on
    // an axis the samples never move is far less likely.
    let sd = (s.iter().map(|q| (q.pose[1].x - 0.5).powi(2)).sum::<f64>() / 399.0).sqrt();
    let mut a = p.mean.clone();
    a.insert(0, Vector3::zeros());
    let mut b = a.clone();
    a[1].x += sd;
    b[1].z += sd;
    let (ma, mb) = (p.mahalanobis2(&a), p.mahalanobis2(&b));
    assert!((ma - 1.0).abs() < 0.15, "{ma}");
    assert!(mb > 50.0 * ma, "{ma} {mb}");
}

#[test]
fn pose_prior_rejects_degenerate_input() {
    assert!(fit::PosePrior::learn(&[], &[1], 0.1).is_err());
    let s = vec![prior_params(2, |_| Vector3::zeros()); 3];
    assert!(fit::PosePrior::learn(&s, &[1], 0.0).is_err());
    // Constant samples are fine: the floor makes the covariance invertible.
    assert!(fit::PosePrior::learn(&s, &[1], 0.1).is_ok());
}

#[test]
fn pose_prior_mixture_picks_the_family_the_seen_joints_show() {
    use rand::{Rng, SeedableRng};
    // Two families: joint 1 at +0.5 rad with joint 2 at +0.3, or joint 1 at −0.5 with joint 2 at −0.3.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let mut samples = Vec::new();
    let mut labels = Vec::new();
    for i in 0..400 {
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        let (e1, e2): (f64, f64) = (rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05));
        samples.push(prior_params(3, |j| match j {
            1 => Vector3::new(0.5 * s + e1, 0.0, 0.0),
            2 => Vector3::new(0.0, 0.3 * s + e2, 0.0),
            _ => Vector3::zeros(),
        }));
        labels.push(i % 2);
    }
    let p = fit::PosePrior::learn_mixture(&samples, &labels, &[1, 2], 0.02).unwrap();
    assert_eq!(p.components.len(), 2);
    // The single Gaussian's mean is between the families.
    assert!(p.mean_of(2).unwrap().y.abs() < 0.05);
    // Joint 1 seen at −0.5, joint 2 unseen (still at zero): the "−" family, whose joint 2 is at −0.3.
    let pose = vec![Vector3::zeros(), Vector3::new(-0.5, 0.0, 0.0), Vector3::zeros()];
    let k = p.select_seen(&pose, &[true, false]).unwrap();
    assert!((p.components[k].mean[1].y + 0.3).abs() < 0.02, "{:?}", p.components[k].mean);
    let (r, _, constant) = p.term(Some(k), &pose);
    assert!((r[4] - 0.3).abs() < 0.02 && constant >= 0.0, "{r:?} {constant}");
    // Mismatched labels are refused.
    assert!(fit::PosePrior::learn_mixture(&samples, &labels[1..], &[1, 2], 0.02).is_err());
}

/// Where two people touch, fusion can give one person's shin and foot to the other: the
/// holder's fit leaves them unexplained, the person without that limb claims them and is fitted
/// again (`limb_claim_reach_m`); without the claim its shin is left where the prior puts it.
#[test]
fn a_shin_fusion_gave_to_the_neighbour_is_claimed_back() {
    let m = model();
    let ankle = m.joint_index("foot.R").unwrap();
    let gts = two_synthetic_persons(77, 0.7);
    let mut clouds: Vec<Vec<LabelledPoint>> = gts.iter().map(|sp| sp.points.clone()).collect();
    // Person 0's right shin and foot went to person 1.
    let moved = |p: &LabelledPoint| p.part == Part::LowerLegRight as u8 || p.part == Part::FootRight as u8;
    let (gone, kept): (Vec<LabelledPoint>, Vec<LabelledPoint>) = clouds[0].iter().partition(|p| moved(p));
    assert!(gone.len() > 100, "the test needs a visible shin: {}", gone.len());
    clouds[0] = kept;
    clouds[1].extend(gone.iter().map(|p| LabelledPoint { person: 1, ..*p }));
    let inputs: Vec<fit::PersonInput> = clouds
        .into_iter()
        .enumerate()
        .map(|(k, points)| fit::PersonInput {
            person: k as u16,
            points,
            warm_start: None,
        })
        .collect();
    let run = |reach: f64| {
        let cfg = FitConfig {
            multi_person: bodyfuse::fit::MultiPersonConfig {
                limb_claim_reach_m: reach,
                ..Default::default()
            },
            ..Default::default()
        };
        let frame = fit::fit_frame(m, &inputs, &cfg).unwrap();
        let fits: Vec<&fit::FitResult> = frame.persons.iter().map(|(_, r)| r.as_ref().unwrap()).collect();
        let ankle_mm = (fits[0].output.joints[ankle] - gts[0].gt.joints[ankle]).norm() * 1e3;
        let v2v1 = metrics::v2v_mm(&fits[1].output.vertices, &gts[1].gt.vertices).unwrap();
        (frame.claims, ankle_mm, v2v1)
    };
    let (claims, with, v2v1) = run(FitConfig::default().multi_person.limb_claim_reach_m);
    let (none, without, v2v1_without) = run(0.0);
    eprintln!(
        "person 0 right ankle: {with:.0} mm with claims {claims:?}, {without:.0} mm without; person 1 V2V {v2v1:.1} / {v2v1_without:.1} mm"
    );
    assert!(none.is_empty());
    assert!(
        claims
            .iter()
            .any(|c| c.from == 1 && c.to == 0 && c.part == Part::LowerLegRight as u8),
        "{claims:?}"
    );
    assert!(claims.iter().all(|c| c.from == 1 && c.to == 0), "{claims:?}");
    assert!(
        with < 60.0 && with < 0.5 * without,
        "ankle {with:.0} mm with claims, {without:.0} without"
    );
    assert!(v2v1 < v2v1_without + 5.0, "the donor's fit: {v2v1:.1} vs {v2v1_without:.1} mm");
    // The next frame, warm from this one, fusion again giving the shin away: the claimant is
    // fitted from its last fit too (which holds the shin where the claim put it) and from its
    // part centroids, and keeps the lower objective; either way the shin stays where the claim
    // put it. (With the side and limb tests the cold fit finds it as well, 3 mm, and may win.)
    let first = fit::fit_frame(m, &inputs, &FitConfig::default()).unwrap();
    let next: Vec<fit::PersonInput> = inputs
        .iter()
        .zip(&first.persons)
        .map(|(p, (_, r))| fit::PersonInput {
            warm_start: Some(r.as_ref().unwrap().params.clone()),
            ..p.clone()
        })
        .collect();
    let frame = fit::fit_frame(m, &next, &FitConfig::default()).unwrap();
    let claimant = frame.persons[0].1.as_ref().unwrap();
    let ankle_next = (claimant.output.joints[ankle] - gts[0].gt.joints[ankle]).norm() * 1e3;
    eprintln!("next frame: ankle {ankle_next:.0} mm, warm {}", claimant.report.warm_started);
    assert!(frame.claims.iter().any(|c| c.to == 0 && c.part == Part::LowerLegRight as u8));
    assert!(
        ankle_next < 60.0,
        "ankle {ankle_next:.0} mm (warm: {})",
        claimant.report.warm_started
    );
}

/// Data cost of a body against labelled points, of the fitter's form: the mean over the
/// labelled points of 2 ρ(d) with the configured robust kernel and scale, where d is the
/// distance to the nearest vertex of the point's own part. (The fitter's own figure uses a
/// subsample and point-to-plane residuals and is not public.)
fn part_data_cost(m: &BodyModel, vertices: &[Point3], points: &[LabelledPoint], cfg: &FitConfig) -> f64 {
    let mut by_part: Vec<Vec<Point3>> = vec![Vec::new(); 256];
    for (v, part) in vertices.iter().zip(m.vertex_parts()) {
        by_part[*part as usize].push(*v);
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for p in points.iter().filter(|p| p.part != 0) {
        let q = p.point();
        let d = by_part[p.part as usize]
            .iter()
            .map(|v| (v - q).norm())
            .fold(f64::INFINITY, f64::min);
        if d.is_finite() {
            sum += 2.0 * cfg.data.kernel.rho(d, cfg.data.robust_scale_m);
            n += 1;
        }
    }
    sum / n.max(1) as f64
}

#[test]
fn a_stray_limb_triggers_the_median_centroid_start_and_the_lower_data_cost_is_kept() {
    // Two thirds of a copy of the left leg's points 50 cm in front of it (an occluder the parser
    // took for a leg, a neighbour's leg): the leg parts' mean centroids move off their medians,
    // and a cold fit also starts from the medians (`robust_start_m`); each start is fitted in
    // full and the fit with the lower data cost is kept. Checked on the first stage (where the
    // rule acts; the second stage re-fits the kept one): the kept fit is the mean start's own
    // fit, unchanged, or a fit whose data cost is lower than that one's. The simulated
    // two-person scene where the second start matters is in tests/pipeline.rs.
    let m = model();
    let joints = fit::body_joint_indices(m);
    let scfg = synth::SynthConfig::default();
    const STRAY_M: f32 = 0.5;
    let mut rows = Vec::new();
    for seed in [3u64, 5, 8] {
        let sp = &synth::persons(m, &joints, &scfg, 1, seed)[0];
        let mut points = sp.points.clone();
        let leg = [Part::UpperLegLeft, Part::LowerLegLeft, Part::FootLeft].map(|p| p as u8);
        let shin: Vec<LabelledPoint> = points.iter().filter(|p| leg.contains(&p.part)).copied().collect();
        assert!(shin.len() > 100, "seed {seed}: the test needs a visible leg ({})", shin.len());
        points.extend(shin.iter().enumerate().filter(|(i, _)| i % 3 != 0).map(|(_, p)| {
            let mut q = *p;
            q.p_world[1] -= STRAY_M;
            q
        }));
        let first_stage = |robust_start_m: f64| {
            let cfg = FitConfig {
                research: bodyfuse::fit::ResearchConfig {
                    robust_start_m: robust_start_m,
                    ..Default::default()
                },
                ..Default::default()
            };
            let outer = cfg.optimiser.outer_iterations;
            let r = fit::Fitter::new(m, cfg.clone())
                .unwrap()
                .fit_rounds(&points, None, &[], 0, outer, false, false)
                .unwrap();
            let cost = part_data_cost(m, &r.output.vertices, &points, &cfg);
            (r, cost)
        };
        let (pair, pair_cost) = first_stage(FitConfig::default().research.robust_start_m);
        let (mean_only, mean_cost) = first_stage(0.0);
        assert_eq!(pair.report.hypotheses, 2, "seed {seed}: the median start was not tried");
        assert_eq!(mean_only.report.hypotheses, 1);
        let chosen = pair.report.chosen_hypothesis;
        // The rule itself, on the fitter's own data costs: the kept start has the lowest.
        let costs = &pair.report.start_data_costs;
        assert_eq!(costs.len(), 2, "seed {seed}: {costs:?}");
        let lowest = (0..costs.len()).min_by(|&a, &b| costs[a].total_cmp(&costs[b])).unwrap();
        assert_eq!(
            chosen, lowest,
            "seed {seed}: kept start {chosen}, the lowest data cost is start {lowest} ({costs:?})"
        );
        match chosen {
            // The mean start won: its fit is kept as it is.
            0 => assert_eq!(pair.params, mean_only.params, "seed {seed}: the kept mean-start fit was changed"),
            // The median start won: its fit explains the points better than the mean start's.
            1 => assert!(
                pair_cost < mean_cost,
                "seed {seed}: kept the median start's fit (data cost {pair_cost:.3e}) over the mean start's ({mean_cost:.3e})"
            ),
            h => panic!("seed {seed}: hypothesis {h} of 2"),
        }
        let v2v = metrics::v2v_mm(&pair.output.vertices, &sp.gt.vertices).unwrap();
        let v2v_mean = metrics::v2v_mm(&mean_only.output.vertices, &sp.gt.vertices).unwrap();
        rows.push((seed, chosen, pair_cost, mean_cost, v2v, v2v_mean));
    }
    eprintln!("seed, start kept, data cost kept / mean start's, V2V mm kept / mean start's: {rows:?}");
    assert!(
        rows.iter().any(|r| r.1 == 1),
        "no seed kept the median start: the test no longer tests the rule"
    );
    for (seed, _, _, _, v2v, _) in &rows {
        assert!(*v2v < 25.0, "seed {seed}: V2V {v2v:.1} mm");
    }
    // Clean clouds do not trigger it.
    let sp = &synth::persons(
        m,
        &joints,
        &synth::SynthConfig {
            wrong_label_fraction: 0.0,
            outlier_fraction: 0.0,
            ..scfg
        },
        1,
        3,
    )[0];
    // (Sides as labelled: the side test's side-free fit has starts of its own.)
    let cfg = FitConfig {
        research: bodyfuse::fit::ResearchConfig {
            sides: bodyfuse::fit::SideMode::AsLabelled,
            ..Default::default()
        },
        ..Default::default()
    };
    let r = fit::Fitter::new(m, cfg).unwrap().fit(&sp.points, None, &[], 0).unwrap();
    assert_eq!(r.report.hypotheses, 1);
}

// ---------------------------------------------------------------- the `fit` command

fn bodyfuse(cwd: &std::path::Path, args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .current_dir(cwd)
        .args(args)
        .output()
        .unwrap()
}

fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

#[test]
fn cli_fit_synthetic_fits_the_seeded_persons_and_summarises_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = bodyfuse(
        dir.path(),
        &[
            "fit".as_ref(),
            "--synthetic".as_ref(),
            "2".as_ref(),
            "--seed".as_ref(),
            "4".as_ref(),
            "--completed-samples".as_ref(),
            "500".as_ref(),
            "--out".as_ref(),
            "syn".as_ref(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = read_json(&dir.path().join("syn/metrics.json"));
    let persons = m["persons"].as_array().unwrap();
    assert_eq!(persons.len(), 2);
    assert_eq!(
        (m["summary"]["persons"].as_u64(), m["summary"]["persons_fitted"].as_u64()),
        (Some(2), Some(2))
    );
    // The persons fitted are the seed's: their input label accuracy is that of
    // synth::persons(.., 2, seed 4) made here.
    let truth = synth::persons(model(), &fit::body_joint_indices(model()), &synth::SynthConfig::default(), 2, 4);
    for (p, sp) in persons.iter().zip(&truth) {
        let pred: Vec<u8> = sp.points.iter().map(|q| q.part).collect();
        let acc = metrics::point_segmentation(&pred, &sp.gt_labels).unwrap().accuracy;
        assert_relative_eq!(p["accuracy_before"].as_f64().unwrap(), acc, epsilon = 1e-12);
    }
    // The summary is the statistics of the per-person figures, printed as written.
    let v2v: Vec<f64> = persons.iter().map(|p| p["v2v_mm"].as_f64().unwrap()).collect();
    let s = &m["summary"]["v2v_mm"];
    assert_relative_eq!(s["mean"].as_f64().unwrap(), (v2v[0] + v2v[1]) / 2.0, epsilon = 1e-9);
    assert_relative_eq!(s["max"].as_f64().unwrap(), v2v[0].max(v2v[1]), epsilon = 1e-9);
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(printed["v2v_mm"], m["summary"]["v2v_mm"]);
    assert_eq!(printed["persons_fitted"], 2);
    // Measured 11.4 and 15.7 mm V2V.
    assert!(v2v.iter().all(|&v| v < 25.0), "V2V {v2v:?} mm");
}

#[path = "common/mesh_ply.rs"]
mod mesh_ply;
use mesh_ply::read_mesh_vertices;

fn npz_points(path: &std::path::Path, key: &str) -> ndarray::Array2<f64> {
    let mut z = ndarray_npy::NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    z.by_name(key).unwrap()
}

#[test]
fn cli_fit_compares_each_person_with_its_own_ground_truth_body() {
    // The sample's ground-truth labelled cloud (two people) and bodies of frame 0.
    let frames = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/sample/ground_truth/frames");
    let (cloud, bodies) = (frames.join("000000_points.ply"), frames.join("000000_bodies.npz"));
    let dir = tempfile::tempdir().unwrap();
    let out = bodyfuse(
        dir.path(),
        &[
            "fit".as_ref(),
            cloud.as_os_str(),
            "--gt-bodies".as_ref(),
            bodies.as_os_str(),
            "--completed-samples".as_ref(),
            "500".as_ref(),
            "--out".as_ref(),
            "gt".as_ref(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let report = read_json(&dir.path().join("gt/report.json"));
    let persons = report["persons"].as_array().unwrap();
    assert_eq!(persons.len(), 2);
    for p in persons {
        let k = p["person"].as_u64().unwrap();
        assert!(stdout.contains(&format!("person {k}: vs ground truth")), "{stdout}");
        // The V2V reported is the one between this person's mesh and this person's truth.
        let mesh = read_mesh_vertices(&dir.path().join(format!("gt/person_{k}.mesh.ply")));
        let truth: Vec<Point3> = npz_points(&bodies, &format!("vertices_{k}"))
            .rows()
            .into_iter()
            .map(|r| Point3::new(r[0], r[1], r[2]))
            .collect();
        let v2v = metrics::v2v_mm(&mesh, &truth).unwrap();
        let reported = p["ground_truth"]["v2v_mm"].as_f64().unwrap();
        assert!(
            (reported - v2v).abs() < 0.01,
            "person {k}: reported V2V {reported} mm, mesh vs truth {v2v} mm"
        );
        // Measured 15.1 and 24.1 mm.
        assert!(reported < 35.0, "person {k}: V2V {reported:.1} mm");
        for key in ["j2j_mm", "pa_mpjpe_mm", "v2v_segfit_rms_per_coordinate_mm"] {
            assert!(
                p["ground_truth"][key].as_f64().is_some_and(|x| x > 0.0 && x < 50.0),
                "person {k}: {key} {}",
                p["ground_truth"]
            );
        }
    }
    // A truth file without person 1's joints is an error naming the array.
    let partial = dir.path().join("partial.npz");
    {
        let mut w = ndarray_npy::NpzWriter::new(std::fs::File::create(&partial).unwrap());
        for key in ["vertices_0", "joints_0", "vertices_1"] {
            w.add_array(key, &npz_points(&bodies, key)).unwrap();
        }
        w.finish().unwrap();
    }
    let out = bodyfuse(
        dir.path(),
        &[
            "fit".as_ref(),
            cloud.as_os_str(),
            "--gt-bodies".as_ref(),
            partial.as_os_str(),
            "--completed-samples".as_ref(),
            "100".as_ref(),
            "--out".as_ref(),
            "partial".as_ref(),
        ],
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("joints_1") && stderr.contains("partial.npz"), "{stderr}");
}
