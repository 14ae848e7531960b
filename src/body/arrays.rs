//! [`ModelArrays`]: a body model as plain arrays in the SMPL-X layout, and its one-time conversion
//! (validated, joints-from-shape precomputed) into a [`BodyModel`].

use super::labels;
use super::{BodyError, BodyModel, HandPca, KeypointRegressor, Landmarks, SparseRows};
use crate::parts::Part;

/// A body model's arrays, as read from a file (shapes in the SMPL-X layout, flattened row-major).
#[derive(Clone, Debug, Default)]
pub struct ModelArrays {
    /// `v_template`, `V × 3`.
    pub v_template: Vec<f64>,
    /// `f`, triangles.
    pub faces: Vec<[u32; 3]>,
    /// `shapedirs`, `V × 3 × S` (shape then expression directions).
    pub shapedirs: Vec<f32>,
    pub num_shape_coeffs: usize,
    /// How many of the `S` shape columns are identity betas (the rest are expression); `None` = infer.
    pub num_betas: Option<usize>,
    /// `posedirs`, `V × 3 × P`, `P = 9 (J − 1)` or 0.
    pub posedirs: Vec<f32>,
    pub num_pose_features: usize,
    /// Parents from `kintree_table` (row 0 indexed by row 1).
    pub parents: Vec<Option<usize>>,
    /// `weights`, `V × J`.
    pub weights: SparseRows,
    /// `J_regressor`, `J × V`.
    pub joint_regressor: Option<SparseRows>,
    /// `J_template` (`J × 3`) and `J_shapedirs` (`J × 3 × S`): joints straight from shape.
    pub j_template: Option<Vec<f64>>,
    pub j_shapedirs: Option<Vec<f64>>,
    pub joint_names: Option<Vec<String>>,
    pub vertex_parts: Option<Vec<Part>>,
    pub hand_pca: Option<HandPca>,
    pub landmarks: Option<Landmarks>,
    pub keypoints: Option<KeypointRegressor>,
}

fn invalid(key: &str, message: impl Into<String>) -> BodyError {
    BodyError::Invalid {
        key: key.into(),
        message: message.into(),
    }
}

fn shape_err(key: &str, found: Vec<usize>, expected: impl Into<String>) -> BodyError {
    BodyError::Shape {
        key: key.into(),
        found,
        expected: expected.into(),
    }
}

fn check_finite<T: Copy + Into<f64>>(key: &str, values: &[T]) -> Result<(), BodyError> {
    match values.iter().position(|v| !(*v).into().is_finite()) {
        Some(index) => Err(BodyError::NotFinite { key: key.into(), index }),
        None => Ok(()),
    }
}

/// Checks that `parents` is one tree rooted at joint 0; returns a parents-first order.
pub fn kinematic_order(parents: &[Option<usize>]) -> Result<Vec<usize>, BodyError> {
    let key = "kintree_table";
    let n = parents.len();
    if n == 0 {
        return Err(invalid(key, "no joints"));
    }
    let roots: Vec<usize> = (0..n).filter(|&j| parents[j].is_none()).collect();
    if roots != [0] {
        return Err(invalid(key, format!("must have exactly one root, joint 0; roots are {roots:?}")));
    }
    let mut children = vec![Vec::new(); n];
    for (j, p) in parents.iter().enumerate() {
        if let Some(p) = *p {
            if p >= n {
                return Err(invalid(key, format!("joint {j} has parent {p}, out of range (J = {n})")));
            }
            children[p].push(j);
        }
    }
    let mut order = Vec::with_capacity(n);
    let mut stack = vec![0usize];
    while let Some(j) = stack.pop() {
        order.push(j);
        stack.extend(children[j].iter().rev());
    }
    if order.len() != n {
        let reached: std::collections::HashSet<usize> = order.iter().copied().collect();
        let lost: Vec<usize> = (0..n).filter(|j| !reached.contains(j)).take(8).collect();
        return Err(invalid(
            key,
            format!("not a tree: joints {lost:?} are on a cycle or not connected to the root"),
        ));
    }
    Ok(order)
}

fn check_sparse(key: &str, m: &SparseRows, rows: usize, cols: usize) -> Result<(), BodyError> {
    if m.num_rows() != rows || m.num_cols != cols {
        return Err(shape_err(key, vec![m.num_rows(), m.num_cols], format!("[{rows}, {cols}]")));
    }
    if let Some(&c) = m.cols.iter().find(|&&c| c as usize >= cols) {
        return Err(invalid(key, format!("column index {c} out of range ({cols} columns)")));
    }
    check_finite(key, &m.vals)
}

impl BodyModel {
    /// Validates `arrays` (every error names its key) and converts them once into the forward
    /// pass's layout: vertex-major `f32` directions, sparse weights, joints from shape.
    pub fn from_arrays(a: ModelArrays) -> Result<BodyModel, BodyError> {
        let nv = a.v_template.len() / 3;
        if a.v_template.len() != 3 * nv || nv == 0 {
            return Err(shape_err("v_template", vec![a.v_template.len()], "[V, 3] with V > 0"));
        }
        check_finite("v_template", &a.v_template)?;
        let order = kinematic_order(&a.parents)?;
        let nj = a.parents.len();
        if let Some(bad) = a.faces.iter().flatten().find(|&&i| i as usize >= nv) {
            return Err(invalid("f", format!("vertex index {bad} out of range (V = {nv})")));
        }
        let s = a.num_shape_coeffs;
        if a.shapedirs.len() != 3 * nv * s {
            return Err(shape_err(
                "shapedirs",
                vec![a.shapedirs.len()],
                format!("[{nv}, 3, S] with S = {s}"),
            ));
        }
        check_finite("shapedirs", &a.shapedirs)?;
        let p = a.num_pose_features;
        if p != 0 && p != 9 * (nj - 1) {
            return Err(shape_err(
                "posedirs",
                vec![nv, 3, p],
                format!("[{nv}, 3, {}] (9 per non-root joint) or [{nv}, 3, 0]", 9 * (nj - 1)),
            ));
        }
        if a.posedirs.len() != 3 * nv * p {
            return Err(shape_err("posedirs", vec![a.posedirs.len()], format!("[{nv}, 3, {p}]")));
        }
        check_finite("posedirs", &a.posedirs)?;
        check_sparse("weights", &a.weights, nv, nj)?;
        if let Some(v) = (0..nv).find(|&v| a.weights.indptr[v] == a.weights.indptr[v + 1]) {
            return Err(invalid("weights", format!("vertex {v} has no skinning weight")));
        }
        if let Some(r) = &a.joint_regressor {
            check_sparse("J_regressor", r, nj, nv)?;
        }

        // Joints from shape: J_template + J_shapedirs · β, precomputed from J_regressor when absent.
        let j_template = match (&a.j_template, &a.joint_regressor) {
            (Some(t), _) => {
                if t.len() != 3 * nj {
                    return Err(shape_err("J_template", vec![t.len()], format!("[{nj}, 3]")));
                }
                check_finite("J_template", t)?;
                t.clone()
            }
            (None, Some(r)) => regress(r, nj, 1, |row, _| a.v_template[row]),
            (None, None) => return Err(BodyError::MissingKey { key: "J_regressor".into() }),
        };
        let j_shapedirs = match (&a.j_shapedirs, &a.joint_regressor) {
            (Some(d), _) => {
                if d.len() != 3 * nj * s {
                    return Err(shape_err("J_shapedirs", vec![d.len()], format!("[{nj}, 3, {s}]")));
                }
                check_finite("J_shapedirs", d)?;
                d.clone()
            }
            (None, Some(r)) => regress(r, nj, s, |row, b| a.shapedirs[row * s + b] as f64),
            (None, None) if s == 0 => Vec::new(),
            (None, None) => return Err(BodyError::MissingKey { key: "J_shapedirs".into() }),
        };

        let num_betas = match a.num_betas {
            Some(b) if b > s => return Err(invalid("num_betas", format!("{b} betas but shapedirs has {s} columns"))),
            Some(b) => b,
            // smplx's rule for SMPL-X: 300 shape + expression in v1.1 files, 10 + 10 in older ones.
            None if nj == 55 && s >= 400 => 300,
            None if nj == 55 && s == 20 => 10,
            None => s,
        };

        let joint_names = match a.joint_names {
            Some(n) if n.len() == nj => n,
            Some(n) => return Err(shape_err("joint_names", vec![n.len()], format!("[{nj}]"))),
            None => labels::default_joint_names(nj),
        };
        let (vertex_parts, vertex_parts_source) = match a.vertex_parts {
            Some(parts) if parts.len() == nv => (parts, "file (vertex_part_fine)".to_string()),
            Some(parts) => return Err(shape_err("vertex_part_fine", vec![parts.len()], format!("[{nv}]"))),
            None => (
                labels::parts_from_weights(&a.weights, &joint_names),
                "skinning weights + joint names".to_string(),
            ),
        };
        if let Some(lm) = &a.landmarks {
            if let Some(bad) = lm.face_index.iter().find(|&&f| f as usize >= a.faces.len()) {
                return Err(invalid(
                    "lmk_faces_idx",
                    format!("face index {bad} out of range ({} faces)", a.faces.len()),
                ));
            }
        }
        if let Some(k) = &a.keypoints {
            if k.names.len() != k.regressor.num_rows() {
                return Err(shape_err(
                    "coco_names",
                    vec![k.names.len()],
                    format!("[{}] (one per coco_regressor row)", k.regressor.num_rows()),
                ));
            }
            check_sparse("coco_regressor", &k.regressor, k.regressor.num_rows(), nv)?;
        }

        let mut is_ancestor = vec![false; nj * nj];
        for j in 0..nj {
            let mut m = Some(j);
            while let Some(k) = m {
                is_ancestor[k * nj + j] = true;
                m = a.parents[k];
            }
        }

        Ok(BodyModel {
            num_vertices: nv,
            num_joints: nj,
            num_betas,
            num_expression: s - num_betas,
            v_template: a.v_template,
            shapedirs: transpose_f32(&a.shapedirs, 3 * nv, s),
            beta_dirs_by_vertex: a
                .shapedirs
                .chunks_exact(s.max(1))
                .flat_map(|row| row[..num_betas].iter().copied())
                .collect(),
            j_template,
            j_shapedirs,
            posedirs: super::PoseDirs::from_vertex_major_grouped(&a.posedirs, nv, p / 9, &pose_groups(&joint_names, p / 9)),
            num_pose_features: p,
            weights: a.weights,
            parents: a.parents,
            order,
            is_ancestor,
            faces: a.faces,
            joint_names,
            vertex_parts,
            vertex_parts_source,
            joint_regressor: a.joint_regressor,
            hand_pca: a.hand_pca,
            landmarks: a.landmarks,
            keypoints: a.keypoints,
        })
    }
}

/// `out[(3 j + c) * cols + b] = Σ_v R[j, v] · value(3 v + c, b)`.
fn regress(r: &SparseRows, nj: usize, cols: usize, value: impl Fn(usize, usize) -> f64) -> Vec<f64> {
    let mut out = vec![0.0; 3 * nj * cols];
    for j in 0..nj {
        for (v, w) in r.row(j) {
            for c in 0..3 {
                for b in 0..cols {
                    out[(3 * j + c) * cols + b] += w * value(3 * v + c, b);
                }
            }
        }
    }
    out
}

/// Row-major `rows × cols` → row-major `cols × rows`.
pub(crate) fn transpose_f32(src: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = src[r * cols + c];
        }
    }
    out
}

/// Groups of consecutive pose-corrective blocks (block `j` = joint `j + 1`) that are all body
/// joints or all not ([`labels::is_body_joint`]: hands, jaw and eyes are not), stored apart so a
/// body-only pose reads one contiguous stream. More than 8 alternations: one group.
fn pose_groups(joint_names: &[String], num_blocks: usize) -> Vec<(usize, usize)> {
    let body = |j: usize| joint_names.get(j + 1).is_some_and(|n| labels::is_body_joint(n));
    let mut groups: Vec<(usize, usize)> = Vec::new();
    for j in 0..num_blocks {
        match groups.last_mut() {
            Some(g) if body(g.0) == body(j) => g.1 = j + 1,
            _ => groups.push((j, j + 1)),
        }
    }
    if groups.len() > 8 {
        return vec![(0, num_blocks)];
    }
    groups
}
