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
        self.len_of(model.num_vertices)
    }
    /// Length for a model of `num_vertices` vertices.
    pub fn len_of(&self, num_vertices: usize) -> usize {
        match self {
            VertexSet::All => num_vertices,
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

/// Number of shape directions a shape blend with `coeffs` reads (the non-zero coefficients).
pub fn shape_columns_read(coeffs: &[f64]) -> usize {
    coeffs.iter().filter(|&&c| c != 0.0).count()
}

/// Step 1 — shape blend: rest vertices of this shape, `[3 · set.len()]` (x, y, z per vertex).
/// Reads only the directions of non-zero coefficients (exact: a zero coefficient adds nothing).
pub fn shape_blend(model: &BodyModel, coeffs: &[f64], set: VertexSet) -> Vec<f64> {
    let stride = model.num_betas + model.num_expression;
    let rows = 3 * model.num_vertices;
    let n = set.len(model);
    let mut out = vec![0.0; 3 * n];
    match set {
        VertexSet::All => out.copy_from_slice(&model.v_template),
        VertexSet::Subset(s) => {
            for (k, &i) in s.iter().enumerate() {
                out[3 * k..3 * k + 3].copy_from_slice(&model.v_template[3 * i..3 * i + 3]);
            }
        }
    }
    let nb = model.num_betas;
    if let VertexSet::Subset(s) = set {
        if coeffs.iter().skip(nb).take(stride - nb).all(|&c| c == 0.0) {
            // Identity betas only (no expression): each vertex's rows of the vertex-major copy are
            // contiguous, so a sparse subset reads only its own bytes (same sums, same order).
            let active: Vec<(usize, f64)> = coeffs.iter().take(nb).copied().enumerate().filter(|&(_, c)| c != 0.0).collect();
            // One vertex at a time, its three coordinates as three independent sums (each line of
            // the rows is fetched once; same order as the all-vertices path: b ascending).
            for (k, &i) in s.iter().enumerate() {
                let rows = &model.beta_dirs_by_vertex[3 * i * nb..3 * (i + 1) * nb];
                let (r0, r1, r2) = (&rows[..nb], &rows[nb..2 * nb], &rows[2 * nb..]);
                let mut a = [out[3 * k], out[3 * k + 1], out[3 * k + 2]];
                for &(b, coeff) in &active {
                    a[0] += r0[b] as f64 * coeff;
                    a[1] += r1[b] as f64 * coeff;
                    a[2] += r2[b] as f64 * coeff;
                }
                out[3 * k..3 * k + 3].copy_from_slice(&a);
            }
            return out;
        }
    }
    for (b, &coeff) in coeffs.iter().enumerate().take(stride) {
        if coeff == 0.0 {
            continue;
        }
        let dir = &model.shapedirs[b * rows..(b + 1) * rows];
        match set {
            VertexSet::All => {
                for (o, &d) in out.iter_mut().zip(dir) {
                    *o += d as f64 * coeff;
                }
            }
            VertexSet::Subset(s) => {
                for (k, &i) in s.iter().enumerate() {
                    for c in 0..3 {
                        out[3 * k + c] += dir[3 * i + c] as f64 * coeff;
                    }
                }
            }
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

/// Step 3 — pose-corrective blend, in place: `v_shaped` (for `set`) becomes `v_posed`.
/// Joints at rest (all 9 features exactly zero) and blocks that are zero in the file are skipped
/// (exact; see [`super::posedirs`]).
pub fn pose_blend(model: &BodyModel, rotations: &[Matrix3], set: VertexSet, v_shaped: &mut [f64]) {
    if model.num_pose_features == 0 {
        return;
    }
    let plan = super::posedirs::PosePlan::new(&pose_features(rotations));
    model.posedirs.add_offsets(&plan, set, v_shaped);
}

/// The slow reference of step 3: the dense product over every feature in `f64`, straight from the
/// file layout (for tests of the fast path; reads every feature, rotated or not).
pub fn pose_blend_reference(model: &BodyModel, rotations: &[Matrix3], set: VertexSet, v_shaped: &mut [f64]) {
    let p = model.num_pose_features;
    if p == 0 {
        return;
    }
    let features = pose_features(rotations);
    let dense = model.posedirs.to_vertex_major();
    for k in 0..set.len(model) {
        let i = set.index(k);
        for c in 0..3 {
            let row = &dense[(3 * i + c) * p..(3 * i + c + 1) * p];
            v_shaped[3 * k + c] += row.iter().zip(&features).map(|(&d, &f)| d as f64 * f as f64).sum::<f64>();
        }
    }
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
