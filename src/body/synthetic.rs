//! Random SMPL-X-layout body models (seeded): for benchmarks at SMPL-X size and for tests that need
//! a model with pose correctives and expression directions. No licensed data: every array is random
//! but structurally valid (a tree with parents before children, positive weights on nearby joints
//! summing to one, an affine joint regressor).

use super::arrays::ModelArrays;
use super::labels::default_joint_names;
use super::{BodyModel, SparseRows};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Sizes of a random model.
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSpec {
    pub num_vertices: usize,
    pub num_joints: usize,
    pub num_betas: usize,
    pub num_expression: usize,
    /// Include dense pose correctives (`9 (J − 1)` features).
    pub pose_correctives: bool,
    /// Skinning weights per vertex (1..=this many nearest joints).
    pub max_weights_per_vertex: usize,
    pub seed: u64,
}

impl SyntheticSpec {
    /// SMPL-X sizes: 10475 vertices, 55 joints, 10 betas + 10 expression, 486 pose features.
    pub fn smplx_size(seed: u64) -> SyntheticSpec {
        SyntheticSpec {
            num_vertices: 10475,
            num_joints: 55,
            num_betas: 10,
            num_expression: 10,
            pose_correctives: true,
            max_weights_per_vertex: 4,
            seed,
        }
    }
    /// A small model for tests.
    pub fn small(seed: u64) -> SyntheticSpec {
        SyntheticSpec {
            num_vertices: 200,
            num_joints: 12,
            num_betas: 5,
            num_expression: 3,
            pose_correctives: true,
            max_weights_per_vertex: 4,
            seed,
        }
    }
}

/// The arrays of a random model (see the module docs).
pub fn random_arrays(spec: &SyntheticSpec) -> ModelArrays {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let (nv, nj) = (spec.num_vertices.max(1), spec.num_joints.max(1));
    let mut parents = vec![None];
    let mut joints = vec![[0.0f64; 3]];
    for j in 1..nj {
        let p = rng.random_range(j.saturating_sub(4)..j);
        parents.push(Some(p));
        let off: Vec<f64> = (0..3).map(|_| 0.12 * rng.sample::<f64, _>(StandardNormal)).collect();
        joints.push([joints[p][0] + off[0], joints[p][1] + off[1], joints[p][2] + off[2]]);
    }
    let mut v_template = Vec::with_capacity(3 * nv);
    let mut indptr = vec![0usize];
    let mut cols = Vec::new();
    let mut vals = Vec::new();
    for _ in 0..nv {
        let home = rng.random_range(0..nj);
        let v: Vec<f64> = (0..3)
            .map(|c| joints[home][c] + 0.05 * rng.sample::<f64, _>(StandardNormal))
            .collect();
        v_template.extend_from_slice(&v);
        let mut by_dist: Vec<(f64, usize)> = (0..nj)
            .map(|j| ((0..3).map(|c| (joints[j][c] - v[c]).powi(2)).sum::<f64>(), j))
            .collect();
        by_dist.sort_by(|a, b| a.0.total_cmp(&b.0));
        let k = rng.random_range(1..=spec.max_weights_per_vertex.clamp(1, nj));
        let raw: Vec<f64> = (0..k).map(|_| rng.random_range(0.05..1.0)).collect();
        let total: f64 = raw.iter().sum();
        let mut chosen: Vec<(usize, f64)> = by_dist[..k].iter().zip(&raw).map(|(&(_, j), &w)| (j, w / total)).collect();
        chosen.sort_by_key(|c| c.0);
        for (j, w) in chosen {
            cols.push(j as u32);
            vals.push(w);
        }
        indptr.push(cols.len());
    }
    let s = spec.num_betas + spec.num_expression;
    let shapedirs: Vec<f32> = (0..3 * nv * s)
        .map(|_| (0.01 * rng.sample::<f64, _>(StandardNormal)) as f32)
        .collect();
    let p = if spec.pose_correctives { 9 * (nj - 1) } else { 0 };
    let posedirs: Vec<f32> = (0..3 * nv * p)
        .map(|_| (0.002 * rng.sample::<f64, _>(StandardNormal)) as f32)
        .collect();
    // Affine joint regressor: each joint averages a few random vertices.
    let mut r_indptr = vec![0usize];
    let mut r_cols = Vec::new();
    let mut r_vals = Vec::new();
    for _ in 0..nj {
        let k = rng.random_range(1..=8usize.min(nv));
        let mut picked: Vec<usize> = (0..k).map(|_| rng.random_range(0..nv)).collect();
        picked.sort_unstable();
        picked.dedup();
        let w = 1.0 / picked.len() as f64;
        for v in picked {
            r_cols.push(v as u32);
            r_vals.push(w);
        }
        r_indptr.push(r_cols.len());
    }
    let nf = (2 * nv).min(20_000);
    let faces = (0..nf)
        .map(|_| {
            [
                rng.random_range(0..nv) as u32,
                rng.random_range(0..nv) as u32,
                rng.random_range(0..nv) as u32,
            ]
        })
        .collect();
    ModelArrays {
        v_template,
        faces,
        shapedirs,
        num_shape_coeffs: s,
        num_betas: Some(spec.num_betas),
        posedirs,
        num_pose_features: p,
        parents,
        weights: SparseRows {
            num_cols: nj,
            indptr,
            cols,
            vals,
        },
        joint_regressor: Some(SparseRows {
            num_cols: nv,
            indptr: r_indptr,
            cols: r_cols,
            vals: r_vals,
        }),
        joint_names: Some(default_joint_names(nj)),
        ..Default::default()
    }
}

impl BodyModel {
    /// A random SMPL-X-layout model (see [`SyntheticSpec`]); valid by construction.
    pub fn synthetic(spec: &SyntheticSpec) -> BodyModel {
        match BodyModel::from_arrays(random_arrays(spec)) {
            Ok(m) => m,
            Err(e) => unreachable!("synthetic model is valid by construction: {e}"),
        }
    }
}

/// The bench parameter sets: a reproducible "random pose" (every joint rotated, ~0.3 rad per
/// component, some shape) and the same with every non-body joint (hands, jaw, eyes) at rest —
/// the fitter's case.
pub fn bench_params(m: &BodyModel) -> (super::BodyParams, super::BodyParams) {
    let mut p = super::BodyParams::zeros(m);
    for (j, r) in p.pose.iter_mut().enumerate() {
        let s = j as f64 + 1.0;
        *r = crate::geom::Vector3::new((s * 0.7).sin(), (s * 1.3).cos(), (s * 0.37).sin()) * 0.3;
    }
    for (b, x) in p.betas.iter_mut().enumerate() {
        *x = ((b as f64 + 1.0) * 0.9).sin();
    }
    p.transl = crate::geom::Vector3::new(0.1, -0.2, 1.5);
    let mut body = p.clone();
    for (j, r) in body.pose.iter_mut().enumerate() {
        if !crate::body::labels::is_body_joint(&m.joint_names()[j]) {
            *r = crate::geom::Vector3::zeros();
        }
    }
    (p, body)
}
