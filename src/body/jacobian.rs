//! Analytic derivatives of posed vertices and joints with respect to pose, shape and translation.
//!
//! With `x_ij = A_j v_posed_i` (vertex `i` moved rigidly by joint `j`), `t_k` the posed joint `k`
//! and `ω_ka = Q_parent(k) · vee(∂R_k/∂θ_ka · R_kᵀ)` the world-frame angular velocity of joint `k`'s
//! axis-angle component `a`:
//! - rigid part: `∂v_i/∂θ_ka = ω_ka × Σ_{j ∈ subtree(k)} w_ij (x_ij − t_k)`;
//!   `∂t_j/∂θ_ka = ω_ka × (t_j − t_k)` for `j` in `subtree(k)`;
//! - pose correctives: `∂v_i/∂θ_ka += M_i · posedirs_i[:, block k] · vec(∂R_k/∂θ_ka)`, with
//!   `M_i = Σ_j w_ij Q_j`;
//! - shape: `∂v_i/∂β_b = M_i s_ib + Σ_j w_ij (∂t_j/∂β_b − Q_j ∂J_j/∂β_b)`, with `∂t_j/∂β_b` carried
//!   down the chain like the joints themselves;
//! - translation: the identity.
//!
//! `∂R/∂θ` is the exact Rodrigues derivative ([`super::rodrigues`]), series-expanded near zero.

use super::lbs::{self, VertexSet};
use super::{BodyError, BodyModel, BodyOutput, BodyParams};
use crate::geom::{Matrix3, Vector3};

/// Which derivatives to compute.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JacobianRequest {
    /// Vertices to pose and differentiate (request order); `None` = all.
    pub vertices: Option<Vec<usize>>,
    /// Joints whose axis-angle is a parameter (3 columns each, in this order).
    pub free_joints: Vec<usize>,
    /// Add the model's `num_betas()` identity betas as parameters (after the joints).
    pub betas: bool,
    /// Add the translation as 3 parameters (last).
    pub transl: bool,
}

impl JacobianRequest {
    /// Number of parameter columns: `3 · free_joints + betas + 3 · transl`.
    pub fn n_params(&self, model: &BodyModel) -> usize {
        3 * self.free_joints.len() + if self.betas { model.num_betas } else { 0 } + if self.transl { 3 } else { 0 }
    }
    /// Column of the first beta (when `betas`).
    pub fn betas_offset(&self) -> usize {
        3 * self.free_joints.len()
    }
    /// Column of the first translation component (when `transl`).
    pub fn transl_offset(&self, model: &BodyModel) -> usize {
        3 * self.free_joints.len() + if self.betas { model.num_betas } else { 0 }
    }
}

/// Derivatives, row-major: `d_vertices[(k * 3 + c) * n_params + p]` is `∂ vertex_k[c] / ∂ param_p`
/// for the k-th requested vertex, `d_joints[(j * 3 + c) * n_params + p]` the same for joint `j`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyJacobian {
    pub n_params: usize,
    pub d_vertices: Vec<f64>,
    pub d_joints: Vec<f64>,
}

impl BodyJacobian {
    /// `∂ vertex_k[c] / ∂ params` (one row of `n_params`).
    pub fn vertex_row(&self, k: usize, c: usize) -> &[f64] {
        &self.d_vertices[(3 * k + c) * self.n_params..(3 * k + c + 1) * self.n_params]
    }
    /// `∂ joint_j[c] / ∂ params`.
    pub fn joint_row(&self, j: usize, c: usize) -> &[f64] {
        &self.d_joints[(3 * j + c) * self.n_params..(3 * j + c + 1) * self.n_params]
    }
}

/// Per free joint: the rotation derivative, flattened row-major, and the world angular velocities.
struct FreeJoint {
    joint: usize,
    d_rot_vec: [[f64; 9]; 3],
    /// `d_rot_lanes[m][a] = d_rot_vec[a][m]` as f32, lane 3 zero (the pose-corrective derivative).
    d_rot_lanes: [[f32; 4]; 9],
    omega: [Vector3; 3],
}

impl BodyModel {
    /// Forward pass plus analytic jacobian (see [`JacobianRequest`]).
    ///
    /// # Panics
    /// When the request names a vertex or joint the model does not have, or a joint twice
    /// (a programming error; use [`BodyModel::try_forward_with_jacobian`] to get an error instead).
    pub fn forward_with_jacobian(&self, params: &BodyParams, request: &JacobianRequest) -> (BodyOutput, BodyJacobian) {
        match self.try_forward_with_jacobian(params, request) {
            Ok(r) => r,
            Err(e) => panic!("{e}"),
        }
    }

    /// [`BodyModel::forward_with_jacobian`] that reports a bad request as an error.
    pub fn try_forward_with_jacobian(
        &self,
        params: &BodyParams,
        request: &JacobianRequest,
    ) -> Result<(BodyOutput, BodyJacobian), BodyError> {
        let mut jac = BodyJacobian {
            n_params: 0,
            d_vertices: Vec::new(),
            d_joints: Vec::new(),
        };
        let out = self.forward_with_jacobian_into(params, request, &mut jac)?;
        Ok((out, jac))
    }

    /// Like [`BodyModel::try_forward_with_jacobian`], writing the derivatives into `jac` and reusing
    /// its buffers: an optimiser calling this every iteration saves the allocation (and the page
    /// faults) of a fresh multi-megabyte jacobian each time.
    pub fn forward_with_jacobian_into(
        &self,
        params: &BodyParams,
        request: &JacobianRequest,
        jac: &mut BodyJacobian,
    ) -> Result<BodyOutput, BodyError> {
        self.check_request(request)?;
        let nj = self.num_joints;
        let set = match &request.vertices {
            Some(v) => VertexSet::Subset(v),
            None => VertexSet::All,
        };
        let n = request.n_params(self);
        let stride = self.num_betas + self.num_expression;
        let nb = if request.betas { self.num_betas } else { 0 };
        let col_betas = request.betas_offset();
        let col_transl = request.transl_offset(self);

        // Forward pass, keeping the intermediates.
        let coeffs = lbs::shape_coefficients(self, params);
        let mut rotations = lbs::joint_rotations(self, params);
        let mut v_posed = lbs::shape_blend(self, &coeffs, set);
        let joints_rest = lbs::joints_from_shape(self, &coeffs);
        let mut free: Vec<FreeJoint> = Vec::with_capacity(request.free_joints.len());
        for &k in &request.free_joints {
            let theta = params.pose.get(k).copied().unwrap_or_else(Vector3::zeros);
            let (rot, d) = super::rodrigues::rotation_and_derivatives(&theta);
            rotations[k] = rot;
            let mut d_rot_vec = [[0.0; 9]; 3];
            for a in 0..3 {
                d_rot_vec[a].copy_from_slice(d[a].transpose().as_slice()); // row-major
            }
            let mut d_rot_lanes = [[0f32; 4]; 9];
            for (m, lanes) in d_rot_lanes.iter_mut().enumerate() {
                for a in 0..3 {
                    lanes[a] = d_rot_vec[a][m] as f32;
                }
            }
            free.push(FreeJoint {
                joint: k,
                d_rot_vec,
                d_rot_lanes,
                omega: [Vector3::zeros(); 3],
            });
        }
        // Steps 3 and 5 run per vertex in the loop below, so each vertex's pose-corrective rows are
        // read once (for its offset and for its derivatives) while they are in cache.
        let p = self.num_pose_features;
        let plan = super::posedirs::PosePlan::new(&if p > 0 { lbs::pose_features(&rotations) } else { Vec::new() });
        let chain = lbs::rigid_chain(self, &rotations, &joints_rest);
        let (joints, world_from_joint) = lbs::joint_outputs(&chain, &params.transl);

        for f in free.iter_mut() {
            let q_parent = self.parents[f.joint].map_or_else(Matrix3::identity, |p| chain.rotation[p]);
            let r_t = rotations[f.joint].transpose();
            for a in 0..3 {
                let d = Matrix3::from_row_slice(&f.d_rot_vec[a]);
                f.omega[a] = q_parent * super::rodrigues::vee(&(d * r_t));
            }
        }
        let mut free_col: Vec<Option<usize>> = vec![None; nj];
        for (q, f) in free.iter().enumerate() {
            free_col[f.joint] = Some(q);
        }
        // Per joint, the free joints among itself and its ancestors (CSR): the rigid part adds a
        // vertex's moved point to each of them.
        let mut free_anc_start = Vec::with_capacity(nj + 1);
        let mut free_anc: Vec<usize> = Vec::new();
        free_anc_start.push(0);
        for j in 0..nj {
            let mut m = Some(j);
            while let Some(a) = m {
                if let Some(q) = free_col[a] {
                    free_anc.push(q);
                }
                m = self.parents[a];
            }
            free_anc_start.push(free_anc.len());
        }

        // Shape derivatives of the posed joints (dt) and of the skinning translations (D).
        let mut dt = vec![Vector3::zeros(); nj * nb];
        let mut d_skin_t = vec![Vector3::zeros(); nj * nb];
        if nb > 0 {
            let dj = |j: usize, b: usize| -> Vector3 { Vector3::from_fn(|c, _| self.j_shapedirs[(3 * j + c) * stride + b]) };
            for &j in &self.order {
                for b in 0..nb {
                    dt[j * nb + b] = match self.parents[j] {
                        None => dj(j, b),
                        Some(p) => chain.rotation[p] * (dj(j, b) - dj(p, b)) + dt[p * nb + b],
                    };
                    d_skin_t[j * nb + b] = dt[j * nb + b] - chain.rotation[j] * dj(j, b);
                }
            }
        }

        // Joints.
        let mut d_joints = std::mem::take(&mut jac.d_joints);
        d_joints.clear();
        d_joints.resize(3 * nj * n, 0.0);
        for j in 0..nj {
            let mut m = Some(j);
            while let Some(k) = m {
                if let Some(q) = free_col[k] {
                    let rel = chain.joint[j] - chain.joint[k];
                    for a in 0..3 {
                        let d = free[q].omega[a].cross(&rel);
                        for c in 0..3 {
                            d_joints[(3 * j + c) * n + 3 * q + a] = d[c];
                        }
                    }
                }
                m = self.parents[k];
            }
            for b in 0..nb {
                for c in 0..3 {
                    d_joints[(3 * j + c) * n + col_betas + b] = dt[j * nb + b][c];
                }
            }
            if request.transl {
                for c in 0..3 {
                    d_joints[(3 * j + c) * n + col_transl + c] = 1.0;
                }
            }
        }

        // Vertices.
        let nv = set.len(self);
        let mut vertices = Vec::with_capacity(nv);
        // Filled vertex by vertex (zeroed while the rows are in cache, not in one big memset).
        let mut d_vertices = std::mem::take(&mut jac.d_vertices);
        d_vertices.clear();
        d_vertices.reserve(3 * nv * n);
        let mut acc = vec![Vector3::zeros(); free.len()];
        let mut wsum = vec![0.0f64; free.len()];
        let mut is_touched = vec![false; free.len()];
        let mut d_skin_sum = vec![Vector3::zeros(); nb];
        let mut touched: Vec<usize> = Vec::with_capacity(free.len());
        #[cfg(target_arch = "x86_64")]
        let use_avx = std::arch::is_x86_feature_detected!("avx");
        #[cfg(not(target_arch = "x86_64"))]
        let use_avx = false;
        for k in 0..nv {
            let i = set.index(k);
            if !plan.ranges.is_empty() {
                if k + 2 < nv {
                    self.posedirs.prefetch(&plan, set.index(k + 2));
                }
                self.posedirs
                    .add_offsets(&plan, VertexSet::Subset(std::slice::from_ref(&i)), &mut v_posed[3 * k..3 * k + 3]);
            }
            let vp = &v_posed[3 * k..3 * k + 3];
            let t = lbs::blended_transform(self, &chain, i);
            vertices.push(crate::geom::Point3::from(lbs::apply_3x4(&t, vp) + params.transl));
            let m_i = Matrix3::new(t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]);
            d_vertices.resize(3 * (k + 1) * n, 0.0);
            let rows = &mut d_vertices[3 * k * n..3 * (k + 1) * n];

            // Rigid part: subtree sums of the per-joint moved points.
            if !free.is_empty() {
                for (j, w) in self.weights.row(i) {
                    let wx = w * lbs::apply_3x4(&chain.skin[j], vp);
                    for &q in &free_anc[free_anc_start[j]..free_anc_start[j + 1]] {
                        if !is_touched[q] {
                            is_touched[q] = true;
                            touched.push(q);
                        }
                        acc[q] += wx;
                        wsum[q] += w;
                    }
                }
                for &q in &touched {
                    let rel = acc[q] - wsum[q] * chain.joint[free[q].joint];
                    for a in 0..3 {
                        let d = free[q].omega[a].cross(&rel);
                        for c in 0..3 {
                            rows[c * n + 3 * q + a] = d[c];
                        }
                    }
                    acc[q] = Vector3::zeros();
                    wsum[q] = 0.0;
                    is_touched[q] = false;
                }
                touched.clear();
            }

            // Pose correctives: M_i · posedirs_i[:, block k] · vec(∂R_k/∂θ_a), in f32 lanes (a = 0..3).
            if p > 0 {
                let m_f32: [f32; 9] = [t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10]].map(|x| x as f32);
                add_pose_corrective_rows(&self.posedirs, i, &free, &m_f32, rows, n, use_avx);
            }

            // Shape: M_i s_ib + Σ_j w_ij (∂t_j/∂β_b − Q_j ∂J_j/∂β_b).
            if nb > 0 {
                d_skin_sum.iter_mut().for_each(|x| *x = Vector3::zeros());
                for (j, w) in self.weights.row(i) {
                    for (acc, d) in d_skin_sum.iter_mut().zip(&d_skin_t[j * nb..(j + 1) * nb]) {
                        *acc += w * d;
                    }
                }
                let nbm = self.num_betas;
                let dirs = &self.beta_dirs_by_vertex[3 * i * nbm..3 * (i + 1) * nbm];
                for (b, sum) in d_skin_sum.iter().enumerate() {
                    let s = Vector3::new(dirs[b] as f64, dirs[nbm + b] as f64, dirs[2 * nbm + b] as f64);
                    let d = m_i * s + sum;
                    for c in 0..3 {
                        rows[c * n + col_betas + b] = d[c];
                    }
                }
            }

            if request.transl {
                for c in 0..3 {
                    rows[c * n + col_transl + c] = 1.0;
                }
            }
        }

        *jac = BodyJacobian {
            n_params: n,
            d_vertices,
            d_joints,
        };
        Ok(BodyOutput {
            vertices,
            joints,
            world_from_joint,
        })
    }

    fn check_request(&self, request: &JacobianRequest) -> Result<(), BodyError> {
        if let Some(v) = &request.vertices {
            if let Some(&bad) = v.iter().find(|&&i| i >= self.num_vertices) {
                return Err(BodyError::Request {
                    message: format!("vertex {bad} out of range (model has {})", self.num_vertices),
                });
            }
        }
        let mut seen = vec![false; self.num_joints];
        for &k in &request.free_joints {
            if k >= self.num_joints {
                return Err(BodyError::Request {
                    message: format!("free joint {k} out of range (model has {})", self.num_joints),
                });
            }
            if seen[k] {
                return Err(BodyError::Request {
                    message: format!("free joint {k} listed twice"),
                });
            }
            seen[k] = true;
        }
        Ok(())
    }
}

/// Adds every free joint's pose-corrective derivative of vertex `i` to its three jacobian rows.
#[inline]
fn add_pose_corrective_rows(
    posedirs: &super::PoseDirs,
    i: usize,
    free: &[FreeJoint],
    m: &[f32; 9],
    rows: &mut [f64],
    n: usize,
    use_avx: bool,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if use_avx {
            // SAFETY: the caller checked that the CPU has AVX.
            unsafe { add_pose_corrective_rows_avx(posedirs, i, free, m, rows, n) };
            return;
        }
    }
    let _ = use_avx;
    add_pose_corrective_rows_generic(posedirs, i, free, m, rows, n);
}

/// The same code compiled with AVX (broadcasts straight from memory; same arithmetic).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn add_pose_corrective_rows_avx(posedirs: &super::PoseDirs, i: usize, free: &[FreeJoint], m: &[f32; 9], rows: &mut [f64], n: usize) {
    add_pose_corrective_rows_generic(posedirs, i, free, m, rows, n)
}

#[inline(always)]
fn add_pose_corrective_rows_generic(posedirs: &super::PoseDirs, i: usize, free: &[FreeJoint], m: &[f32; 9], rows: &mut [f64], n: usize) {
    for (q, f) in free.iter().enumerate() {
        if f.joint == 0 {
            continue;
        }
        // A block that is exactly zero in the file adds nothing.
        posedirs.with_block(i, f.joint - 1, |block| {
            let d = corrective_derivative(block, &f.d_rot_lanes, m);
            for (c, dc) in d.iter().enumerate() {
                for a in 0..3 {
                    rows[c * n + 3 * q + a] += dc[a] as f64;
                }
            }
        });
    }
}

/// `M · P · ∂R`: `P` is one pose-corrective block (`block[3 m + c]`, 3 × 9), `∂R` the 9 × 3 rotation
/// derivative of one joint as lanes (`d[m][a]`, lane 3 zero), `M` the vertex's blended 3 × 3
/// (row-major). Row `c` of the result holds `∂v_c/∂θ_a` in lane `a`. f32, the same multiply-then-add
/// order on every path (SSE on x86-64, plain lanes elsewhere).
#[inline(always)]
fn corrective_derivative(block: &[f32; 27], d: &[[f32; 4]; 9], m: &[f32; 9]) -> [[f32; 4]; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_add_ps, _mm_loadu_ps, _mm_mul_ps, _mm_set1_ps, _mm_setzero_ps, _mm_storeu_ps};
        let mut out = [[0f32; 4]; 3];
        // SAFETY: SSE is part of the x86-64 baseline; every load/store is of a [f32; 4].
        unsafe {
            let mut acc = [_mm_setzero_ps(); 3];
            for (mm, dm) in d.iter().enumerate() {
                let dl = _mm_loadu_ps(dm.as_ptr());
                for (c, a) in acc.iter_mut().enumerate() {
                    *a = _mm_add_ps(*a, _mm_mul_ps(_mm_set1_ps(block[3 * mm + c]), dl));
                }
            }
            for (r, o) in out.iter_mut().enumerate() {
                let mut s = _mm_setzero_ps();
                for (c, a) in acc.iter().enumerate() {
                    s = _mm_add_ps(s, _mm_mul_ps(_mm_set1_ps(m[3 * r + c]), *a));
                }
                _mm_storeu_ps(o.as_mut_ptr(), s);
            }
        }
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut acc = [[0f32; 4]; 3];
        for (mm, dm) in d.iter().enumerate() {
            for c in 0..3 {
                for l in 0..4 {
                    acc[c][l] += block[3 * mm + c] * dm[l];
                }
            }
        }
        let mut out = [[0f32; 4]; 3];
        for r in 0..3 {
            for c in 0..3 {
                for l in 0..4 {
                    out[r][l] += m[3 * r + c] * acc[c][l];
                }
            }
        }
        out
    }
}
