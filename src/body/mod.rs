//! Body models in the SMPL-X key layout and their exact linear-blend-skinning forward pass.
//!
//! The core is I/O free: [`BodyModel`] holds plain arrays, [`BodyModel::forward`] maps
//! [`BodyParams`] (shape coefficients, one axis-angle per joint, translation) to posed vertices,
//! joints and per-joint world transforms, and [`BodyModel::forward_with_jacobian`] adds the
//! analytic derivatives the fitter needs. Loading (`.npz`, SMPL / SMPL+H / SMPL-X / the Anny
//! export shipped in `models/anny/`) lives in [`npz`](self::npz).
//!
//! The forward pass is the five steps of smplx's `lbs.py`, one function each in [`lbs`]:
//! shape blend → joints from shape → pose-corrective blend → rigid kinematic chain → skinning.
//! Joints come from shape directly (`J_template + J_shapedirs · β`, precomputed from
//! `J_regressor` at load when the file does not carry them), never by regressing all vertices.
//!
//! Cost: a posed SMPL-X-size forward pass is memory-bound: it streams the pose correctives of the
//! rotated joints (f32: 27 floats per vertex and joint, 61 MB when all 54 non-root joints rotate).
//! [`posedirs::PoseDirs`] stores them vertex-blocked and block-sparse, body joints apart from
//! hands/jaw/eyes, so joints at rest cost nothing and a body-only pose (the fitter's case: 21
//! joints, 23.8 MB) reads one contiguous stream; exact-zero blocks of a file are dropped at load.
//! Shape directions are stored direction-major and zero coefficients are skipped (SMPL-X v1.1 has
//! 400; a body fit uses 10). `bodyfuse model bench --synthetic-smplx` prints, for every case, the
//! bytes read and the time floor they set at the one-core memory bandwidth it measures. For
//! fitting, pose only the vertices you use ([`VertexSet::Subset`] /
//! `JacobianRequest::vertices`: only their bytes are read), free only the joints you optimise
//! ([`labels::is_body_joint`]), and reuse the jacobian buffers
//! ([`BodyModel::forward_with_jacobian_into`]). [`PosePrecision::F16`] halves the bytes but is
//! not exact (opt-in; measured error in the bench and `tests/body.rs`).
//!
//! Conventions: metres, radians; the model's own frame (SMPL-X: Y up, Anny: Z up);
//! `global_orient`/`transl` place the model in the world. Vertex `i`'s posed position is
//! `Σ_j w_ij · world_from_rest_j · (v_posed_i)` + `transl`.

pub mod arrays;
pub mod cost;
pub mod jacobian;
pub mod labels;
pub mod lbs;
pub mod npz;
pub mod params;
pub mod posedirs;
pub mod rodrigues;
pub mod synthetic;

pub use arrays::ModelArrays;
pub use jacobian::{BodyJacobian, JacobianRequest};
pub use lbs::VertexSet;
pub use params::{pose_blocks, SmplxParams};
pub use posedirs::{PoseDirs, PosePrecision};

use crate::geom::{Isometry3, Point3, Vector3};
use crate::parts::Part;
use std::path::{Path, PathBuf};

/// The shipped default model, relative to the repository root.
pub const DEFAULT_MODEL_RELATIVE_PATH: &str = "models/anny/anny.npz";

/// Where the default model file is: `$BODYFUSE_MODEL` if set, else `models/anny/anny.npz` under the
/// current directory, next to the executable or one of its ancestors (an installed or
/// `target/release` binary), or the source tree this crate was built from.
pub fn default_model_path() -> PathBuf {
    if let Some(p) = std::env::var_os("BODYFUSE_MODEL") {
        return PathBuf::from(p);
    }
    let rel = Path::new(DEFAULT_MODEL_RELATIVE_PATH);
    let mut candidates = vec![rel.to_path_buf()];
    if let Ok(exe) = std::env::current_exe() {
        candidates.extend(exe.ancestors().skip(1).map(|d| d.join(rel)));
    }
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(rel));
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .unwrap_or_else(|| rel.to_path_buf())
}

impl BodyModel {
    /// Loads the default model ([`default_model_path`]).
    pub fn load_default() -> Result<BodyModel, BodyError> {
        BodyModel::load_npz(&default_model_path())
    }
}

/// Errors of the body-model module: every variant names the key / field it is about.
#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    #[error("{path}: cannot open body model: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    InFile { path: PathBuf, source: Box<BodyError> },
    #[error("body model is not a readable npz archive: {message}")]
    Archive { message: String },
    #[error("body model key `{key}` is missing")]
    MissingKey { key: String },
    #[error("body model key `{key}` cannot be read: {message}")]
    Read { key: String, message: String },
    #[error("body model key `{key}` has shape {found:?}, expected {expected}")]
    Shape { key: String, found: Vec<usize>, expected: String },
    #[error("body model key `{key}` has a non-finite value at flat index {index}")]
    NotFinite { key: String, index: usize },
    #[error("body model key `{key}`: {message}")]
    Invalid { key: String, message: String },
    #[error("body parameters: `{field}` {message}")]
    Params { field: String, message: String },
    #[error("jacobian request: {message}")]
    Request { message: String },
}

/// A sparse row-major matrix (CSR): row `r` holds `(cols[k], vals[k])` for `k in indptr[r]..indptr[r+1]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SparseRows {
    pub num_cols: usize,
    pub indptr: Vec<usize>,
    pub cols: Vec<u32>,
    pub vals: Vec<f64>,
}

impl SparseRows {
    pub fn num_rows(&self) -> usize {
        self.indptr.len().saturating_sub(1)
    }
    pub fn nnz(&self) -> usize {
        self.cols.len()
    }
    /// `(column, value)` pairs of row `r`.
    #[inline]
    pub fn row(&self, r: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let span = self.indptr[r]..self.indptr[r + 1];
        self.cols[span.clone()]
            .iter()
            .map(|&c| c as usize)
            .zip(self.vals[span].iter().copied())
    }
    /// Keeps the exact non-zeros of a dense row-major `rows × cols` matrix.
    pub fn from_dense(dense: &[f64], rows: usize, cols: usize) -> SparseRows {
        let mut out = SparseRows {
            num_cols: cols,
            indptr: Vec::with_capacity(rows + 1),
            ..Default::default()
        };
        out.indptr.push(0);
        for r in 0..rows {
            for (c, &v) in dense[r * cols..(r + 1) * cols].iter().enumerate() {
                if v != 0.0 {
                    out.cols.push(c as u32);
                    out.vals.push(v);
                }
            }
            out.indptr.push(out.cols.len());
        }
        out
    }
    /// Largest number of non-zeros in one row.
    pub fn max_row_nnz(&self) -> usize {
        self.indptr.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
    }
}

/// SMPL+H / SMPL-X hand-pose PCA (`hands_components{l,r}`, `hands_mean{l,r}`), read when present.
/// bodyfuse's hand poses are full axis-angle with a flat mean (smplx `use_pca=False,
/// flat_hand_mean=True`); this lets callers convert PCA coefficients themselves.
#[derive(Clone, Debug, PartialEq)]
pub struct HandPca {
    /// `[k][45]` row-major, left hand.
    pub components_left: Vec<f64>,
    pub components_right: Vec<f64>,
    pub mean_left: Vec<f64>,
    pub mean_right: Vec<f64>,
    pub num_components: usize,
}

/// Face landmarks on the mesh (`lmk_faces_idx`, `lmk_bary_coords`), read when present.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmarks {
    pub face_index: Vec<u32>,
    pub barycentric: Vec<[f64; 3]>,
}

/// Keypoints regressed linearly from vertices (e.g. the Anny export's `coco_regressor`).
#[derive(Clone, Debug, PartialEq)]
pub struct KeypointRegressor {
    pub names: Vec<String>,
    /// `K × V`.
    pub regressor: SparseRows,
}

/// A body model in the SMPL-X layout, converted once into the layout the forward pass wants.
#[derive(Clone, Debug)]
pub struct BodyModel {
    pub(crate) num_vertices: usize,
    pub(crate) num_joints: usize,
    /// Identity (shape) coefficients: the first columns of the shape space.
    pub(crate) num_betas: usize,
    /// Expression coefficients (SMPL-X): the columns after the betas.
    pub(crate) num_expression: usize,
    /// Rest vertices, `[3V]`.
    pub(crate) v_template: Vec<f64>,
    /// Shape + expression directions, direction-major `[num_betas + num_expression][3V]`: a shape
    /// blend reads only the directions of its non-zero coefficients, each one contiguous stream.
    pub(crate) shapedirs: Vec<f32>,
    /// The identity-beta directions again, vertex-major `[3V][num_betas]`: the jacobian's betas
    /// block reads one vertex's rows contiguously.
    pub(crate) beta_dirs_by_vertex: Vec<f32>,
    /// Rest joints, `[3J]`.
    pub(crate) j_template: Vec<f64>,
    /// Joint shape directions, `[3J][num_betas + num_expression]`.
    pub(crate) j_shapedirs: Vec<f64>,
    /// Pose correctives, vertex-blocked and block-sparse ([`PoseDirs`]).
    pub(crate) posedirs: PoseDirs,
    /// `9 (J − 1)` (features `vec(R_j − I)` of joints 1..J) or 0 (no correctives, e.g. Anny).
    pub(crate) num_pose_features: usize,
    /// Skinning weights, `V × J`, exact non-zeros only.
    pub(crate) weights: SparseRows,
    pub(crate) parents: Vec<Option<usize>>,
    /// Joints in an order where every parent comes before its children (root first).
    pub(crate) order: Vec<usize>,
    /// `is_ancestor[k * J + j]`: joint `k` is `j` or one of its ancestors.
    pub(crate) is_ancestor: Vec<bool>,
    pub(crate) faces: Vec<[u32; 3]>,
    pub(crate) joint_names: Vec<String>,
    pub(crate) vertex_parts: Vec<Part>,
    /// How the vertex labels were obtained ("file", "skinning weights + joint names").
    pub(crate) vertex_parts_source: String,
    pub(crate) joint_regressor: Option<SparseRows>,
    pub(crate) hand_pca: Option<HandPca>,
    pub(crate) landmarks: Option<Landmarks>,
    pub(crate) keypoints: Option<KeypointRegressor>,
}

/// Parameters of one body. Missing entries count as zero; entries past the model's sizes are ignored
/// (use [`BodyModel::check_params`] to reject them instead).
#[derive(Clone, Debug, PartialEq)]
pub struct BodyParams {
    /// Shape coefficients: `betas[..num_betas()]` are identity betas; for models with expression
    /// directions (SMPL-X), `betas[num_betas()..num_betas() + num_expression()]` are the
    /// expression coefficients.
    pub betas: Vec<f64>,
    /// Axis-angle (radians) per joint, in the model's joint order; `[0]` is the global orientation.
    pub pose: Vec<Vector3>,
    /// Translation added to every vertex and joint (metres).
    pub transl: Vector3,
}

impl BodyParams {
    /// The rest body: zero shape, zero pose, zero translation.
    pub fn zeros(model: &BodyModel) -> BodyParams {
        BodyParams {
            betas: vec![0.0; model.num_betas()],
            pose: vec![Vector3::zeros(); model.num_joints()],
            transl: Vector3::zeros(),
        }
    }
}

/// A posed body.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyOutput {
    /// Posed vertices (all of them, or the requested subset in request order for
    /// [`BodyModel::forward_with_jacobian`] with a vertex subset).
    pub vertices: Vec<Point3>,
    /// Posed joints (all joints).
    pub joints: Vec<Point3>,
    /// Per joint: the joint's frame in the world (rest orientation rotated by the chain; origin at the joint).
    pub world_from_joint: Vec<Isometry3>,
}

impl BodyModel {
    pub fn num_vertices(&self) -> usize {
        self.num_vertices
    }
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }
    /// Identity shape coefficients (the jacobian's "betas" block has this many columns).
    pub fn num_betas(&self) -> usize {
        self.num_betas
    }
    /// Expression coefficients (SMPL-X; 0 for other models).
    pub fn num_expression(&self) -> usize {
        self.num_expression
    }
    /// Number of pose-corrective features (`9 (J − 1)`, or 0 when the model has none).
    pub fn num_pose_features(&self) -> usize {
        self.num_pose_features
    }
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }
    pub fn parents(&self) -> &[Option<usize>] {
        &self.parents
    }
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }
    /// Index of a joint by name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }
    /// Canonical part label of every vertex.
    pub fn vertex_parts(&self) -> &[Part] {
        &self.vertex_parts
    }
    /// Where the vertex labels came from.
    pub fn vertex_parts_source(&self) -> &str {
        &self.vertex_parts_source
    }
    /// Rest-pose template vertices (zero shape).
    pub fn template_vertices(&self) -> Vec<Point3> {
        self.v_template.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect()
    }
    /// Skinning weights (`V × J`, exact non-zeros).
    pub fn skinning_weights(&self) -> &SparseRows {
        &self.weights
    }
    /// The file's `J_regressor` (`J × V`), when it had one.
    pub fn joint_regressor(&self) -> Option<&SparseRows> {
        self.joint_regressor.as_ref()
    }
    pub fn hand_pca(&self) -> Option<&HandPca> {
        self.hand_pca.as_ref()
    }
    pub fn landmarks(&self) -> Option<&Landmarks> {
        self.landmarks.as_ref()
    }
    /// Extra keypoints regressed from vertices (Anny export: 23 COCO-WholeBody-style points).
    pub fn keypoint_regressor(&self) -> Option<&KeypointRegressor> {
        self.keypoints.as_ref()
    }
    /// `true` when joint `ancestor` is `joint` itself or one of its ancestors.
    pub fn is_ancestor_or_self(&self, ancestor: usize, joint: usize) -> bool {
        self.is_ancestor[ancestor * self.num_joints + joint]
    }

    /// Keeps only the first `n` identity betas (like smplx's `num_betas`); expression directions stay.
    /// A smaller shape space makes the shape blend and the jacobian's betas block cheaper.
    pub fn with_num_betas(mut self, n: usize) -> BodyModel {
        let n = n.min(self.num_betas);
        let old = self.num_betas + self.num_expression;
        let keep: Vec<usize> = (0..n).chain(self.num_betas..old).collect();
        let new = keep.len();
        let pick_f64 = |src: &[f64]| -> Vec<f64> {
            src.chunks_exact(old.max(1))
                .flat_map(|row| keep.iter().map(move |&c| row[c]))
                .collect()
        };
        if old > 0 {
            let rows = 3 * self.num_vertices;
            self.shapedirs = keep
                .iter()
                .flat_map(|&c| self.shapedirs[c * rows..(c + 1) * rows].iter().copied())
                .collect();
            self.j_shapedirs = pick_f64(&self.j_shapedirs);
        }
        debug_assert_eq!(self.shapedirs.len(), 3 * self.num_vertices * new);
        self.num_betas = n;
        self.beta_dirs_by_vertex = arrays::transpose_f32(&self.shapedirs[..3 * self.num_vertices * n], n, 3 * self.num_vertices);
        self
    }

    /// The pose-corrective directions (layout, sparsity, precision).
    pub fn pose_correctives(&self) -> &PoseDirs {
        &self.posedirs
    }

    /// Stores the pose correctives in `precision`. [`PosePrecision::F16`] is an explicit opt-in that
    /// halves the bytes a posed forward pass reads but is not exact (see `bodyfuse model bench
    /// --posedirs f16` for its measured error); converting back to `F32` does not undo the rounding.
    pub fn with_pose_precision(mut self, precision: PosePrecision) -> Result<BodyModel, BodyError> {
        self.posedirs = self.posedirs.with_precision(precision).map_err(|message| BodyError::Invalid {
            key: "posedirs".into(),
            message,
        })?;
        Ok(self)
    }

    /// Rejects parameters whose lengths do not fit the model.
    pub fn check_params(&self, params: &BodyParams) -> Result<(), BodyError> {
        let max_betas = self.num_betas + self.num_expression;
        if params.betas.len() > max_betas {
            return Err(BodyError::Params {
                field: "betas".into(),
                message: format!(
                    "has {} entries, the model has {} betas + {} expression",
                    params.betas.len(),
                    self.num_betas,
                    self.num_expression
                ),
            });
        }
        if params.pose.len() > self.num_joints {
            return Err(BodyError::Params {
                field: "pose".into(),
                message: format!("has {} joints, the model has {}", params.pose.len(), self.num_joints),
            });
        }
        let finite = params.betas.iter().all(|b| b.is_finite())
            && params.pose.iter().all(|p| p.iter().all(|x| x.is_finite()))
            && params.transl.iter().all(|x| x.is_finite());
        if !finite {
            return Err(BodyError::Params {
                field: "betas/pose/transl".into(),
                message: "contains a non-finite value".into(),
            });
        }
        Ok(())
    }
}
