//! Linear blend skinning: the five steps of smplx's `lbs.py`, one function each.
//!
//! 1. [`shape_blend`]: `v_shaped = v_template + shapedirs · β`
//! 2. [`joints_from_shape`]: `J = J_template + J_shapedirs · β` (= `J_regressor · v_shaped`)
//! 3. [`pose_blend`]: `v_posed = v_shaped + posedirs · vec(R_j − I)_{j ≥ 1}`
//! 4. [`rigid_chain`]: world transform of every joint along the kinematic tree
//! 5. [`skin`]: `v = Σ_j w_ij A_j v_posed_i`, `A_j = G_j · [I | −J_j]`
//!
//! Every vertex step takes a [`VertexSet`], so the fitter can pose just the vertices it uses.
//! Big arrays (shape and pose directions) are `f32`; accumulation and the chain are `f64`.

use super::{BodyModel, BodyOutput, BodyParams};
use crate::geom::{Isometry3, Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use nalgebra::Translation3;

/// The vertices a step computes: all of them, or a subset (outputs follow the subset's order).
#[derive(Clone, Copy, Debug)]
pub enum VertexSet<'a> {
    All,
    Subset(&'a [usize]),
}

impl VertexSet<'_> {
    pub fn len(&self, model: &BodyModel) -> usize {
        match self {
            VertexSet::All => model.num_vertices,
            VertexSet::Subset(s) => s.len(),
        }
    }
    pub fn is_empty(&self, model: &BodyModel) -> bool {
        self.len(model) == 0
    }
    /// Model vertex index of output slot `k`.
    #[inline]
    pub fn index(&self, k: usize) -> usize {
        match self {
            VertexSet::All => k,
            VertexSet::Subset(s) => s[k],
        }
    }
}

/// The full shape-coefficient vector (betas then expression), zero-padded to the model's size.
pub fn shape_coefficients(model: &BodyModel, params: &BodyParams) -> Vec<f64> {
    let n = model.num_betas + model.num_expression;
    let mut c = vec![0.0; n];
    for (dst, src) in c.iter_mut().zip(&params.betas) {
        *dst = *src;
    }
    c
}

/// Rotation matrix of every joint (joints missing from `params.pose` are unrotated).
pub fn joint_rotations(model: &BodyModel, params: &BodyParams) -> Vec<Matrix3> {
    (0..model.num_joints)
        .map(|j| params.pose.get(j).map_or_else(Matrix3::identity, super::rodrigues::rotation))
        .collect()
}

/// Number of leading coefficients that can be non-zero (zero tail skipped).
fn active_len(coeffs: &[f64]) -> usize {
    coeffs.iter().rposition(|&c| c != 0.0).map_or(0, |p| p + 1)
}

/// `base + Σ_b dirs[b] · coeffs[b]` with four partial sums (the sum is latency-bound otherwise).
#[inline]
fn blend_row(base: f64, dirs: &[f32], coeffs: &[f64]) -> f64 {
    let n = dirs.len().min(coeffs.len());
    let (dirs, coeffs) = (&dirs[..n], &coeffs[..n]);
    let mut acc = [0.0f64; 4];
    let blocks = n / 4;
    for k in 0..blocks {
        for l in 0..4 {
            acc[l] += dirs[4 * k + l] as f64 * coeffs[4 * k + l];
        }
    }
    let mut tail = base;
    for k in 4 * blocks..n {
        tail += dirs[k] as f64 * coeffs[k];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Step 1 — shape blend: rest vertices of this shape, `[3 · set.len()]` (x, y, z per vertex).
pub fn shape_blend(model: &BodyModel, coeffs: &[f64], set: VertexSet) -> Vec<f64> {
    let stride = model.num_betas + model.num_expression;
    let active = active_len(&coeffs[..stride.min(coeffs.len())]);
    let n = set.len(model);
    let mut out = vec![0.0; 3 * n];
    if active == 0 {
        for k in 0..n {
            let i = set.index(k);
            out[3 * k..3 * k + 3].copy_from_slice(&model.v_template[3 * i..3 * i + 3]);
        }
        return out;
    }
    for k in 0..n {
        let i = set.index(k);
        for c in 0..3 {
            let row = 3 * i + c;
            out[3 * k + c] = blend_row(model.v_template[row], &model.shapedirs[row * stride..row * stride + active], coeffs);
        }
    }
    out
}

/// Step 2 — joints from shape (rest pose): `J_template + J_shapedirs · coeffs`.
pub fn joints_from_shape(model: &BodyModel, coeffs: &[f64]) -> Vec<Vector3> {
    let stride = model.num_betas + model.num_expression;
    let active = active_len(&coeffs[..stride.min(coeffs.len())]);
    (0..model.num_joints)
        .map(|j| {
            Vector3::from_fn(|c, _| {
                let row = 3 * j + c;
                let dirs = &model.j_shapedirs[row * stride..row * stride + active];
                model.j_template[row] + dirs.iter().zip(coeffs).map(|(d, b)| d * b).sum::<f64>()
            })
        })
        .collect()
}

/// Pose-corrective features `vec(R_j − I)` (row-major) of joints `1..J`, as `f32`.
pub fn pose_features(rotations: &[Matrix3]) -> Vec<f32> {
    let mut f = Vec::with_capacity(9 * rotations.len().saturating_sub(1));
    for r in rotations.iter().skip(1) {
        for a in 0..3 {
            for b in 0..3 {
                let ident = if a == b { 1.0 } else { 0.0 };
                f.push((r[(a, b)] - ident) as f32);
            }
        }
    }
    f
}

/// Ranges of features that are not all zero (unrotated joints contribute nothing and are skipped).
pub(crate) fn active_feature_ranges(features: &[f32]) -> Vec<(usize, usize)> {
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    for (j, block) in features.chunks_exact(9).enumerate() {
        if block.iter().any(|&x| x != 0.0) {
            let (s, e) = (9 * j, 9 * j + 9);
            match ranges.last_mut() {
                Some(last) if last.1 == s => last.1 = e,
                _ => ranges.push((s, e)),
            }
        }
    }
    ranges
}

/// Dot product with 16 independent accumulators over fixed-size blocks (vectorises without
/// bounds checks; the pose blend is bandwidth-bound).
#[inline]
pub(crate) fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    const W: usize = 16;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; W];
    let blocks = n / W;
    for k in 0..blocks {
        let (Ok(x), Ok(y)) = (
            <&[f32; W]>::try_from(&a[k * W..k * W + W]),
            <&[f32; W]>::try_from(&b[k * W..k * W + W]),
        ) else {
            unreachable!("slices of length W")
        };
        for l in 0..W {
            acc[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0f32;
    for k in blocks * W..n {
        tail += a[k] * b[k];
    }
    acc.iter().sum::<f32>() + tail
}

/// Step 3 — pose-corrective blend, in place: `v_shaped` (for `set`) becomes `v_posed`.
pub fn pose_blend(model: &BodyModel, rotations: &[Matrix3], set: VertexSet, v_shaped: &mut [f64]) {
    let p = model.num_pose_features;
    if p == 0 {
        return;
    }
    let features = pose_features(rotations);
    let ranges = active_feature_ranges(&features);
    if ranges.is_empty() {
        return;
    }
    for k in 0..set.len(model) {
        let i = set.index(k);
        for c in 0..3 {
            v_shaped[3 * k + c] += pose_offset(model, 3 * i + c, &features, &ranges);
        }
    }
}

/// The pose-corrective offset of one vertex coordinate (`row` = 3 · vertex + coordinate).
#[inline]
pub(crate) fn pose_offset(model: &BodyModel, row: usize, features: &[f32], ranges: &[(usize, usize)]) -> f64 {
    let p = model.num_pose_features;
    let dirs = &model.posedirs[row * p..(row + 1) * p];
    let delta: f32 = ranges.iter().map(|&(s, e)| dot_f32(&dirs[s..e], &features[s..e])).sum();
    delta as f64
}

/// World transforms of the kinematic chain.
#[derive(Clone, Debug)]
pub struct ChainTransforms {
    /// `G_j` rotation: the joint frame's orientation in the world (before `transl`).
    pub rotation: Vec<Matrix3>,
    /// `G_j` translation: the posed joint position (before `transl`).
    pub joint: Vec<Vector3>,
    /// `A_j = G_j · [I | −J_j]` as a row-major 3×4 matrix: maps a rest-pose point to its posed place.
    pub skin: Vec<[f64; 12]>,
}

/// Step 4 — rigid kinematic chain: `G_root = [R_0 | J_0]`, `G_j = G_parent · [R_j | J_j − J_parent]`.
pub fn rigid_chain(model: &BodyModel, rotations: &[Matrix3], joints_rest: &[Vector3]) -> ChainTransforms {
    let n = model.num_joints;
    let mut rotation = vec![Matrix3::identity(); n];
    let mut joint = vec![Vector3::zeros(); n];
    for &j in &model.order {
        match model.parents[j] {
            None => {
                rotation[j] = rotations[j];
                joint[j] = joints_rest[j];
            }
            Some(p) => {
                rotation[j] = rotation[p] * rotations[j];
                joint[j] = rotation[p] * (joints_rest[j] - joints_rest[p]) + joint[p];
            }
        }
    }
    let skin = (0..n)
        .map(|j| {
            let q = &rotation[j];
            let t = joint[j] - q * joints_rest[j];
            [
                q[(0, 0)],
                q[(0, 1)],
                q[(0, 2)],
                t.x,
                q[(1, 0)],
                q[(1, 1)],
                q[(1, 2)],
                t.y,
                q[(2, 0)],
                q[(2, 1)],
                q[(2, 2)],
                t.z,
            ]
        })
        .collect();
    ChainTransforms { rotation, joint, skin }
}

/// The blended 3×4 transform `Σ_j w_ij A_j` of model vertex `i`.
#[inline]
pub(crate) fn blended_transform(model: &BodyModel, chain: &ChainTransforms, i: usize) -> [f64; 12] {
    let mut t = [0.0; 12];
    for (j, w) in model.weights.row(i) {
        let a = &chain.skin[j];
        for k in 0..12 {
            t[k] += w * a[k];
        }
    }
    t
}

#[inline]
pub(crate) fn apply_3x4(t: &[f64; 12], v: &[f64]) -> Vector3 {
    Vector3::new(
        t[0] * v[0] + t[1] * v[1] + t[2] * v[2] + t[3],
        t[4] * v[0] + t[5] * v[1] + t[6] * v[2] + t[7],
        t[8] * v[0] + t[9] * v[1] + t[10] * v[2] + t[11],
    )
}

/// Step 5 — skinning: `v_i = Σ_j w_ij A_j v_posed_i + transl`.
pub fn skin(model: &BodyModel, chain: &ChainTransforms, set: VertexSet, v_posed: &[f64], transl: &Vector3) -> Vec<Point3> {
    (0..set.len(model))
        .map(|k| {
            let t = blended_transform(model, chain, set.index(k));
            Point3::from(apply_3x4(&t, &v_posed[3 * k..3 * k + 3]) + transl)
        })
        .collect()
}

/// Posed joints and per-joint world frames (with `transl`).
pub(crate) fn joint_outputs(chain: &ChainTransforms, transl: &Vector3) -> (Vec<Point3>, Vec<Isometry3>) {
    let joints = chain.joint.iter().map(|j| Point3::from(j + transl)).collect();
    let frames = chain
        .rotation
        .iter()
        .zip(&chain.joint)
        .map(|(q, j)| {
            let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*q));
            Isometry3::from_parts(Translation3::from(j + transl), rot)
        })
        .collect();
    (joints, frames)
}

impl BodyModel {
    /// The forward pass: all vertices, joints and joint frames for `params`.
    pub fn forward(&self, params: &BodyParams) -> BodyOutput {
        self.forward_vertices(params, VertexSet::All)
    }

    /// The forward pass for a subset of vertices (outputs in `set` order; joints are all computed).
    pub fn forward_vertices(&self, params: &BodyParams, set: VertexSet) -> BodyOutput {
        let coeffs = shape_coefficients(self, params);
        let rotations = joint_rotations(self, params);
        let mut v = shape_blend(self, &coeffs, set);
        let joints_rest = joints_from_shape(self, &coeffs);
        pose_blend(self, &rotations, set, &mut v);
        let chain = rigid_chain(self, &rotations, &joints_rest);
        let vertices = skin(self, &chain, set, &v, &params.transl);
        let (joints, world_from_joint) = joint_outputs(&chain, &params.transl);
        BodyOutput {
            vertices,
            joints,
            world_from_joint,
        }
    }

    /// Joints only (no vertex work): posed joint positions with `transl`.
    pub fn forward_joints(&self, params: &BodyParams) -> Vec<Point3> {
        let coeffs = shape_coefficients(self, params);
        let rotations = joint_rotations(self, params);
        let chain = rigid_chain(self, &rotations, &joints_from_shape(self, &coeffs));
        chain.joint.iter().map(|j| Point3::from(j + params.transl)).collect()
    }

    /// Rest-pose vertices of a shape (step 1 only), e.g. for a T-pose / A-pose mesh.
    pub fn shaped_vertices(&self, params: &BodyParams) -> Vec<Point3> {
        let v = shape_blend(self, &shape_coefficients(self, params), VertexSet::All);
        v.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect()
    }
}
