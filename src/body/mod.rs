//! TEMPORARY stand-in written on the `fit` branch, to the HELPERS.md contract, so the fitter can
//! be developed before the `body` branch lands. On merge, the `body` branch's version replaces
//! this file entirely (take theirs). Dense-weight LBS without pose correctives (Anny has none).

use crate::geom::{Isometry3, Matrix3, Point3, Vector3};
use crate::parts::Part;
use ndarray::{Array1, Array2, Array3};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    #[error("{path}: cannot read body model: {message}")]
    Read { path: PathBuf, message: String },
    #[error("body model: {message}")]
    Format { message: String },
}

#[derive(Clone, Debug, PartialEq)]
pub struct BodyParams {
    pub betas: Vec<f64>,
    pub pose: Vec<Vector3>,
    pub transl: Vector3,
}

impl BodyParams {
    pub fn zeros(model: &BodyModel) -> BodyParams {
        BodyParams { betas: vec![0.0; model.num_betas()], pose: vec![Vector3::zeros(); model.num_joints()], transl: Vector3::zeros() }
    }
}

#[derive(Clone, Debug)]
pub struct BodyOutput {
    pub vertices: Vec<Point3>,
    pub joints: Vec<Point3>,
    pub world_from_joint: Vec<Isometry3>,
}

#[derive(Clone, Debug, Default)]
pub struct JacobianRequest {
    pub vertices: Option<Vec<usize>>,
    pub free_joints: Vec<usize>,
    pub betas: bool,
    pub transl: bool,
}

#[derive(Clone, Debug)]
pub struct BodyJacobian {
    pub n_params: usize,
    pub d_vertices: Vec<f64>,
    pub d_joints: Vec<f64>,
}

#[derive(Clone, Debug)]
pub struct BodyModel {
    v_template: Vec<Vector3>,
    /// [V][3][B]
    shapedirs: Vec<f64>,
    j_template: Vec<Vector3>,
    /// [J][3][B]
    j_shapedirs: Vec<f64>,
    /// Sparse skinning weights per vertex.
    weights: Vec<Vec<(usize, f64)>>,
    parents: Vec<Option<usize>>,
    faces: Vec<[u32; 3]>,
    vertex_parts: Vec<Part>,
    joint_names: Vec<String>,
    num_betas: usize,
}

fn skew(v: &Vector3) -> Matrix3 {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Right Jacobian of SO(3) at axis-angle `r`: R(r + d) ≈ R(r) exp([J_r d]×).
pub fn so3_right_jacobian(r: &Vector3) -> Matrix3 {
    let phi = r.norm();
    let k = skew(r);
    if phi < 1e-6 {
        return Matrix3::identity() - 0.5 * k;
    }
    let a = (1.0 - phi.cos()) / (phi * phi);
    let b = (phi - phi.sin()) / (phi * phi * phi);
    Matrix3::identity() - a * k + b * k * k
}

const ANNY_NAMES: &str = "root pelvis.L upperleg01.L upperleg02.L lowerleg01.L lowerleg02.L foot.L toe1-1.L toe1-2.L toe2-1.L toe2-2.L toe2-3.L toe3-1.L toe3-2.L toe3-3.L toe4-1.L toe4-2.L toe4-3.L toe5-1.L toe5-2.L toe5-3.L pelvis.R upperleg01.R upperleg02.R lowerleg01.R lowerleg02.R foot.R toe1-1.R toe1-2.R toe2-1.R toe2-2.R toe2-3.R toe3-1.R toe3-2.R toe3-3.R toe4-1.R toe4-2.R toe4-3.R toe5-1.R toe5-2.R toe5-3.R spine05 spine04 spine03 spine02 spine01 clavicle.L shoulder01.L upperarm01.L upperarm02.L lowerarm01.L lowerarm02.L wrist.L finger1-1.L finger1-2.L finger1-3.L metacarpal1.L finger2-1.L finger2-2.L finger2-3.L metacarpal2.L finger3-1.L finger3-2.L finger3-3.L metacarpal3.L finger4-1.L finger4-2.L finger4-3.L metacarpal4.L finger5-1.L finger5-2.L finger5-3.L clavicle.R shoulder01.R upperarm01.R upperarm02.R lowerarm01.R lowerarm02.R wrist.R finger1-1.R finger1-2.R finger1-3.R metacarpal1.R finger2-1.R finger2-2.R finger2-3.R metacarpal2.R finger3-1.R finger3-2.R finger3-3.R metacarpal3.R finger4-1.R finger4-2.R finger4-3.R metacarpal4.R finger5-1.R finger5-2.R finger5-3.R neck01 neck02 neck03 head eye.L eye.R";

impl BodyModel {
    pub fn load_npz(path: &Path) -> Result<BodyModel, BodyError> {
        let f = std::fs::File::open(path).map_err(|e| BodyError::Read { path: path.to_owned(), message: e.to_string() })?;
        Self::from_npz_reader(std::io::BufReader::new(f)).map_err(|e| BodyError::Read { path: path.to_owned(), message: e.to_string() })
    }

    pub fn from_npz_reader<R: Read + Seek>(r: R) -> Result<BodyModel, BodyError> {
        let fe = |m: String| BodyError::Format { message: m };
        let mut z = ndarray_npy::NpzReader::new(r).map_err(|e| fe(e.to_string()))?;
        macro_rules! get {
            ($name:expr, $arr:ty) => {{
                let a: Result<$arr, _> = z.by_name($name);
                match a {
                    Ok(a) => a.mapv(|x: f32| x as f64),
                    Err(e) => return Err(fe(format!("{}: {e}", $name))),
                }
            }};
        }
        let vt: Array2<f64> = get!("v_template", Array2<f32>);
        let sd: Array3<f64> = get!("shapedirs", Array3<f32>);
        let jt: Array2<f64> = get!("J_template", Array2<f32>);
        let jsd: Array3<f64> = get!("J_shapedirs", Array3<f32>);
        let w: Array2<f64> = get!("weights", Array2<f32>);
        let f: Array2<i32> = z.by_name("f").map_err(|e| fe(format!("f: {e}")))?;
        let kt: Array2<i64> = z.by_name("kintree_table").map_err(|e| fe(format!("kintree_table: {e}")))?;
        let vp: Array1<u8> = z.by_name("vertex_part_fine").map_err(|e| fe(format!("vertex_part_fine: {e}")))?;
        let nv = vt.nrows();
        let nj = jt.nrows();
        let nb = sd.shape()[2];
        let v_template = (0..nv).map(|i| Vector3::new(vt[[i, 0]], vt[[i, 1]], vt[[i, 2]])).collect();
        let j_template = (0..nj).map(|i| Vector3::new(jt[[i, 0]], jt[[i, 1]], jt[[i, 2]])).collect();
        let shapedirs = sd.iter().copied().collect();
        let j_shapedirs = jsd.iter().copied().collect();
        let weights = (0..nv).map(|i| (0..nj).filter(|&j| w[[i, j]].abs() > 1e-8).map(|j| (j, w[[i, j]])).collect()).collect();
        let parents = (0..nj).map(|j| if kt[[0, j]] < 0 || kt[[0, j]] as usize >= nj { None } else { Some(kt[[0, j]] as usize) }).collect();
        let faces = (0..f.nrows()).map(|i| [f[[i, 0]] as u32, f[[i, 1]] as u32, f[[i, 2]] as u32]).collect();
        // npz fine order: head neck torso upper_arm_L ... foot_R; neck folds into head.
        let vertex_parts = vp.iter().map(|&p| if p <= 1 { Part::Head } else { Part::from_u8(p).unwrap_or(Part::Torso) }).collect();
        let names: Vec<String> = ANNY_NAMES.split(' ').map(String::from).collect();
        let joint_names = if names.len() == nj { names } else { (0..nj).map(|j| format!("joint{j}")).collect() };
        Ok(BodyModel { v_template, shapedirs, j_template, j_shapedirs, weights, parents, faces, vertex_parts, joint_names, num_betas: nb })
    }

    pub fn num_vertices(&self) -> usize {
        self.v_template.len()
    }
    pub fn num_joints(&self) -> usize {
        self.j_template.len()
    }
    pub fn num_betas(&self) -> usize {
        self.num_betas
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
    pub fn vertex_parts(&self) -> &[Part] {
        &self.vertex_parts
    }

    fn shaped_vertex(&self, i: usize, betas: &[f64]) -> Vector3 {
        let nb = self.num_betas;
        let mut v = self.v_template[i];
        for (b, &beta) in betas.iter().enumerate().take(nb) {
            for c in 0..3 {
                v[c] += self.shapedirs[(i * 3 + c) * nb + b] * beta;
            }
        }
        v
    }

    fn rest_joints(&self, betas: &[f64]) -> Vec<Vector3> {
        let nb = self.num_betas;
        (0..self.num_joints())
            .map(|j| {
                let mut v = self.j_template[j];
                for (b, &beta) in betas.iter().enumerate().take(nb) {
                    for c in 0..3 {
                        v[c] += self.j_shapedirs[(j * 3 + c) * nb + b] * beta;
                    }
                }
                v
            })
            .collect()
    }

    /// World rotations and positions of every joint (positions include transl).
    fn chain(&self, p: &BodyParams, rest: &[Vector3]) -> (Vec<Matrix3>, Vec<Vector3>, Vec<Matrix3>) {
        let nj = self.num_joints();
        let mut rw = vec![Matrix3::identity(); nj];
        let mut pw = vec![Vector3::zeros(); nj];
        let mut rl = vec![Matrix3::identity(); nj];
        for j in 0..nj {
            rl[j] = crate::geom::rotation_from_axis_angle(&p.pose.get(j).copied().unwrap_or_else(Vector3::zeros));
            match self.parents[j] {
                None => {
                    rw[j] = rl[j];
                    pw[j] = rest[j] + p.transl;
                }
                Some(pa) => {
                    rw[j] = rw[pa] * rl[j];
                    pw[j] = pw[pa] + rw[pa] * (rest[j] - rest[pa]);
                }
            }
        }
        (rw, pw, rl)
    }

    pub fn forward(&self, p: &BodyParams) -> BodyOutput {
        let rest = self.rest_joints(&p.betas);
        let (rw, pw, _) = self.chain(p, &rest);
        let vertices = (0..self.num_vertices())
            .map(|i| {
                let vs = self.shaped_vertex(i, &p.betas);
                let mut x = Vector3::zeros();
                for &(j, w) in &self.weights[i] {
                    x += w * (rw[j] * (vs - rest[j]) + pw[j]);
                }
                Point3::from(x)
            })
            .collect();
        let world_from_joint = (0..self.num_joints()).map(|j| crate::geom::isometry_from_rt(&rw[j], &pw[j])).collect();
        BodyOutput { vertices, joints: pw.iter().map(|v| Point3::from(*v)).collect(), world_from_joint }
    }

    pub fn forward_with_jacobian(&self, p: &BodyParams, req: &JacobianRequest) -> (BodyOutput, BodyJacobian) {
        let nj = self.num_joints();
        let nb = if req.betas { self.num_betas } else { 0 };
        let nf = req.free_joints.len();
        let n_params = 3 * nf + nb + if req.transl { 3 } else { 0 };
        let rest = self.rest_joints(&p.betas);
        let (rw, pw, _) = self.chain(p, &rest);
        let mut free_index = vec![usize::MAX; nj];
        for (k, &j) in req.free_joints.iter().enumerate() {
            if j < nj {
                free_index[j] = k;
            }
        }
        // Angular-velocity maps per free joint: ω = rw[k] J_r(θ_k) δ.
        let omega: Vec<Matrix3> = req
            .free_joints
            .iter()
            .map(|&j| rw[j] * so3_right_jacobian(&p.pose.get(j).copied().unwrap_or_else(Vector3::zeros)))
            .collect();
        // Shape derivatives of joint rest and world positions: [J][3][nb].
        let mut d_rest = vec![0.0; nj * 3 * nb];
        let mut d_pw = vec![0.0; nj * 3 * nb];
        if nb > 0 {
            for j in 0..nj {
                for c in 0..3 {
                    for b in 0..nb {
                        d_rest[(j * 3 + c) * nb + b] = self.j_shapedirs[(j * 3 + c) * self.num_betas + b];
                    }
                }
                match self.parents[j] {
                    None => {
                        for k in 0..3 * nb {
                            d_pw[j * 3 * nb + k] = d_rest[j * 3 * nb + k];
                        }
                    }
                    Some(pa) => {
                        for b in 0..nb {
                            let dj = Vector3::new(
                                d_rest[(j * 3) * nb + b] - d_rest[(pa * 3) * nb + b],
                                d_rest[(j * 3 + 1) * nb + b] - d_rest[(pa * 3 + 1) * nb + b],
                                d_rest[(j * 3 + 2) * nb + b] - d_rest[(pa * 3 + 2) * nb + b],
                            );
                            let r = rw[pa] * dj;
                            for c in 0..3 {
                                d_pw[(j * 3 + c) * nb + b] = d_pw[(pa * 3 + c) * nb + b] + r[c];
                            }
                        }
                    }
                }
            }
        }
        let idx: Vec<usize> = match &req.vertices {
            Some(v) => v.iter().copied().filter(|&i| i < self.num_vertices()).collect(),
            None => (0..self.num_vertices()).collect(),
        };
        // Vertices of the request only (in request order), joints all.
        let vertices = idx
            .iter()
            .map(|&i| {
                let vs = self.shaped_vertex(i, &p.betas);
                let mut x = Vector3::zeros();
                for &(j, w) in &self.weights[i] {
                    x += w * (rw[j] * (vs - rest[j]) + pw[j]);
                }
                Point3::from(x)
            })
            .collect();
        let world_from_joint = (0..nj).map(|j| crate::geom::isometry_from_rt(&rw[j], &pw[j])).collect();
        let out = BodyOutput { vertices, joints: pw.iter().map(|v| Point3::from(*v)).collect(), world_from_joint };
        let mut d_vertices = vec![0.0; idx.len() * 3 * n_params];
        let mut acc_w = vec![0.0; nf];
        let mut acc_x = vec![Vector3::zeros(); nf];
        for (r, &i) in idx.iter().enumerate() {
            let vs = self.shaped_vertex(i, &p.betas);
            acc_w.iter_mut().for_each(|x| *x = 0.0);
            acc_x.iter_mut().for_each(|x| *x = Vector3::zeros());
            let row = &mut d_vertices[r * 3 * n_params..(r + 1) * 3 * n_params];
            for &(j, w) in &self.weights[i] {
                let xj = rw[j] * (vs - rest[j]) + pw[j];
                let mut a = Some(j);
                while let Some(k) = a {
                    if free_index[k] != usize::MAX {
                        acc_w[free_index[k]] += w;
                        acc_x[free_index[k]] += w * xj;
                    }
                    a = self.parents[k];
                }
                if nb > 0 {
                    for b in 0..nb {
                        let s = Vector3::new(
                            self.shapedirs[(i * 3) * self.num_betas + b] - d_rest[(j * 3) * nb + b],
                            self.shapedirs[(i * 3 + 1) * self.num_betas + b] - d_rest[(j * 3 + 1) * nb + b],
                            self.shapedirs[(i * 3 + 2) * self.num_betas + b] - d_rest[(j * 3 + 2) * nb + b],
                        );
                        let d = rw[j] * s;
                        for c in 0..3 {
                            row[c * n_params + 3 * nf + b] += w * (d[c] + d_pw[(j * 3 + c) * nb + b]);
                        }
                    }
                }
            }
            for (k, &jk) in req.free_joints.iter().enumerate() {
                if acc_w[k] == 0.0 {
                    continue;
                }
                let lever = acc_x[k] - acc_w[k] * pw[jk];
                let m = -skew(&lever) * omega[k];
                for c in 0..3 {
                    for d in 0..3 {
                        row[c * n_params + 3 * k + d] = m[(c, d)];
                    }
                }
            }
            if req.transl {
                for c in 0..3 {
                    row[c * n_params + 3 * nf + nb + c] = 1.0;
                }
            }
        }
        let mut d_joints = vec![0.0; nj * 3 * n_params];
        for j in 0..nj {
            let row = &mut d_joints[j * 3 * n_params..(j + 1) * 3 * n_params];
            let mut a = self.parents[j];
            while let Some(k) = a {
                if free_index[k] != usize::MAX {
                    let m = -skew(&(pw[j] - pw[k])) * omega[free_index[k]];
                    for c in 0..3 {
                        for d in 0..3 {
                            row[c * n_params + 3 * free_index[k] + d] = m[(c, d)];
                        }
                    }
                }
                a = self.parents[k];
            }
            for b in 0..nb {
                for c in 0..3 {
                    row[c * n_params + 3 * nf + b] = d_pw[(j * 3 + c) * nb + b];
                }
            }
            if req.transl {
                for c in 0..3 {
                    row[c * n_params + 3 * nf + nb + c] = 1.0;
                }
            }
        }
        (out, BodyJacobian { n_params, d_vertices, d_joints })
    }
}
