//! Loading body models from `.npz` in the SMPL-X key layout.
//!
//! Required: `v_template` (V×3), `f` (F×3), `shapedirs` (V×3×S), `posedirs` (V×3×P, P = 9(J−1) or 0),
//! `weights` (V×J), `kintree_table` (2×J), and `J_regressor` (J×V) unless `J_template` (J×3) and
//! `J_shapedirs` (J×3×S) give the joints from shape directly. Any float dtype, any integer dtype.
//! A dense matrix `K` (`weights`, `J_regressor`, `coco_regressor`) may instead be stored as CSR:
//! `K_csr_indptr`, `K_csr_indices`, `K_csr_data`, `K_csr_shape` (scipy's names; the shipped Anny
//! file does this).
//!
//! Optional, read when present: `num_betas` (how many shape columns are identity betas),
//! `joint_names` and `part_names_fine` (numpy unicode/bytes arrays), `vertex_part_fine`,
//! hand PCA (`hands_components{l,r}`, `hands_mean{l,r}`), landmarks (`lmk_faces_idx`,
//! `lmk_bary_coords`), `coco_regressor` + `coco_names`. Keys this loader does not use (e.g. the
//! pickled `joint2num` object arrays of SMPL-X files, which a Rust npz reader cannot decode) are
//! never read, so they cannot fail a load; an optional key that cannot be decoded is skipped.

use super::arrays::ModelArrays;
use super::labels::part_from_label_name;
use super::{BodyError, BodyModel, HandPca, KeypointRegressor, Landmarks, SparseRows};
use crate::parts::Part;
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::{NpzReader, ReadDataError, ReadableElement};
use py_literal::Value as PyValue;
use std::io::{Read, Seek};
use std::path::Path;

/// A numpy fixed-width string element (`<U<n>` UTF-32 or `|S<n>` bytes).
#[derive(Clone, Debug, Default)]
struct NpyString(String);

impl ReadableElement for NpyString {
    fn read_to_end_exact_vec<R: Read>(mut reader: R, type_desc: &PyValue, len: usize) -> Result<Vec<Self>, ReadDataError> {
        let PyValue::String(desc) = type_desc else {
            return Err(ReadDataError::WrongDescriptor(type_desc.clone()));
        };
        let body = desc.trim_start_matches(['<', '>', '|', '=']);
        let big_endian = desc.starts_with('>');
        let (kind, width) = body.split_at(body.len().min(1));
        let width: usize = width.parse().map_err(|_| ReadDataError::WrongDescriptor(type_desc.clone()))?;
        let unit = match kind {
            "U" => 4,
            "S" | "a" => 1,
            _ => return Err(ReadDataError::WrongDescriptor(type_desc.clone())),
        };
        let mut bytes = vec![0u8; len * width * unit];
        reader.read_exact(&mut bytes).map_err(|_| ReadDataError::MissingData)?;
        let mut extra = Vec::new();
        reader.read_to_end(&mut extra)?;
        if !extra.is_empty() {
            return Err(ReadDataError::ExtraBytes(extra.len()));
        }
        let mut out = Vec::with_capacity(len);
        for item in bytes.chunks_exact((width * unit).max(1)).take(len) {
            let s: String = if unit == 4 {
                item.chunks_exact(4)
                    .map(|c| {
                        let b = [c[0], c[1], c[2], c[3]];
                        if big_endian {
                            u32::from_be_bytes(b)
                        } else {
                            u32::from_le_bytes(b)
                        }
                    })
                    .take_while(|&u| u != 0)
                    .map(|u| char::from_u32(u).unwrap_or(char::REPLACEMENT_CHARACTER))
                    .collect()
            } else {
                String::from_utf8_lossy(item.split(|&b| b == 0).next().unwrap_or(&[])).into_owned()
            };
            out.push(NpyString(s));
        }
        if width == 0 {
            out.resize(len, NpyString::default());
        }
        Ok(out)
    }
}

/// An open npz archive with key-naming errors.
struct Archive<R: Read + Seek> {
    npz: NpzReader<R>,
    names: Vec<String>,
}

macro_rules! try_dtypes {
    ($npz:expr, $key:expr, $conv:expr, $($t:ty),+) => {{
        let mut last = String::new();
        let mut result = None;
        $(
            if result.is_none() {
                match $npz.by_name::<ndarray::OwnedRepr<$t>, IxDyn>($key) {
                    Ok(a) => result = Some(a.mapv($conv)),
                    Err(e) => last = e.to_string(),
                }
            }
        )+
        result.ok_or(last)
    }};
}

impl<R: Read + Seek> Archive<R> {
    fn new(reader: R) -> Result<Self, BodyError> {
        let mut npz = NpzReader::new(reader).map_err(|e| BodyError::Archive { message: e.to_string() })?;
        let names = npz.names().map_err(|e| BodyError::Archive { message: e.to_string() })?;
        Ok(Archive { npz, names })
    }

    fn has(&self, key: &str) -> bool {
        self.names.iter().any(|n| n == key)
    }

    fn require(&self, key: &str) -> Result<(), BodyError> {
        if self.has(key) {
            Ok(())
        } else {
            Err(BodyError::MissingKey { key: key.into() })
        }
    }

    /// Any float or integer array as f64.
    fn floats(&mut self, key: &str) -> Result<ArrayD<f64>, BodyError> {
        self.require(key)?;
        try_dtypes!(self.npz, key, |x| x as f64, f64, f32, i64, i32, u32, u64, i16, u16, i8, u8)
            .map_err(|message| BodyError::Read { key: key.into(), message })
    }

    /// Any float array as f32 (big arrays), integers as well.
    fn floats32(&mut self, key: &str) -> Result<ArrayD<f32>, BodyError> {
        self.require(key)?;
        try_dtypes!(self.npz, key, |x| x as f32, f32, f64, i64, i32, u32, u64, i16, u16, i8, u8)
            .map_err(|message| BodyError::Read { key: key.into(), message })
    }

    /// Any integer array as i64 (floats holding integers are accepted too).
    fn ints(&mut self, key: &str) -> Result<ArrayD<i64>, BodyError> {
        self.require(key)?;
        match try_dtypes!(self.npz, key, |x| x as i64, i64, i32, u32, i16, u16, i8, u8) {
            Ok(a) => Ok(a),
            Err(_) => {
                let u = try_dtypes!(self.npz, key, |x| x, u64).ok();
                if let Some(u) = u {
                    // uint64 kintree tables mark the root with 2^64 − 1 or 2^32 − 1: keep them out of range.
                    return Ok(u.mapv(|x| i64::try_from(x).unwrap_or(-1)));
                }
                let f = self.floats(key)?;
                if let Some(i) = f.iter().position(|x| x.fract() != 0.0) {
                    return Err(BodyError::Invalid {
                        key: key.into(),
                        message: format!(
                            "expected integers, found {} at flat index {i}",
                            f.as_slice_memory_order().map_or(0.0, |s| s[i])
                        ),
                    });
                }
                Ok(f.mapv(|x| x as i64))
            }
        }
    }

    fn strings(&mut self, key: &str) -> Result<Vec<String>, BodyError> {
        self.require(key)?;
        self.npz
            .by_name::<ndarray::OwnedRepr<NpyString>, IxDyn>(key)
            .map(|a| a.iter().map(|s| s.0.clone()).collect())
            .map_err(|e| BodyError::Read {
                key: key.into(),
                message: e.to_string(),
            })
    }

    /// A 2-D matrix stored dense under `key` or as `key_csr_*`; `None` when neither is present.
    fn matrix(&mut self, key: &str) -> Result<Option<SparseRows>, BodyError> {
        if self.has(key) {
            let a = self.floats(key)?;
            let shape = a.shape().to_vec();
            if shape.len() != 2 {
                return Err(BodyError::Shape {
                    key: key.into(),
                    found: shape,
                    expected: "a 2-D matrix".into(),
                });
            }
            let std = a.as_standard_layout();
            let dense = std.as_slice().unwrap_or(&[]);
            if let Some(index) = dense.iter().position(|x| !x.is_finite()) {
                return Err(BodyError::NotFinite { key: key.into(), index });
            }
            return Ok(Some(SparseRows::from_dense(dense, shape[0], shape[1])));
        }
        let k = |s: &str| format!("{key}_csr_{s}");
        if !self.has(&k("indptr")) {
            return Ok(None);
        }
        let shape = self.ints(&k("shape"))?;
        let shape: Vec<i64> = shape.iter().copied().collect();
        if shape.len() != 2 || shape.iter().any(|&d| d < 0) {
            return Err(BodyError::Shape {
                key: k("shape"),
                found: vec![shape.len()],
                expected: "two non-negative entries".into(),
            });
        }
        let (rows, cols) = (shape[0] as usize, shape[1] as usize);
        let indptr: Vec<i64> = self.ints(&k("indptr"))?.iter().copied().collect();
        let indices: Vec<i64> = self.ints(&k("indices"))?.iter().copied().collect();
        let data: Vec<f64> = self.floats(&k("data"))?.iter().copied().collect();
        if indptr.len() != rows + 1 {
            return Err(BodyError::Shape {
                key: k("indptr"),
                found: vec![indptr.len()],
                expected: format!("[{}]", rows + 1),
            });
        }
        if indices.len() != data.len() {
            return Err(BodyError::Shape {
                key: k("indices"),
                found: vec![indices.len()],
                expected: format!("[{}] like {}", data.len(), k("data")),
            });
        }
        let monotone = indptr.first() == Some(&0) && indptr.windows(2).all(|w| w[0] <= w[1]) && indptr.last() == Some(&(data.len() as i64));
        if !monotone {
            return Err(BodyError::Invalid {
                key: k("indptr"),
                message: "not a non-decreasing 0..nnz index".into(),
            });
        }
        if let Some(&bad) = indices.iter().find(|&&c| c < 0 || c as usize >= cols) {
            return Err(BodyError::Invalid {
                key: k("indices"),
                message: format!("column {bad} out of range ({cols} columns)"),
            });
        }
        if let Some(index) = data.iter().position(|x| !x.is_finite()) {
            return Err(BodyError::NotFinite { key: k("data"), index });
        }
        Ok(Some(SparseRows {
            num_cols: cols,
            indptr: indptr.iter().map(|&i| i as usize).collect(),
            cols: indices.iter().map(|&c| c as u32).collect(),
            vals: data,
        }))
    }
}

fn expect_shape(key: &str, found: &[usize], expected: &[Option<usize>]) -> Result<(), BodyError> {
    let ok = found.len() == expected.len() && found.iter().zip(expected).all(|(f, e)| e.is_none_or(|e| e == *f));
    if ok {
        return Ok(());
    }
    let exp: Vec<String> = expected.iter().map(|e| e.map_or("*".to_string(), |e| e.to_string())).collect();
    Err(BodyError::Shape {
        key: key.into(),
        found: found.to_vec(),
        expected: format!("[{}]", exp.join(", ")),
    })
}

fn flat<T: Clone>(a: &ArrayD<T>) -> Vec<T> {
    a.iter().cloned().collect()
}

fn finite(key: &str, a: &[f64]) -> Result<(), BodyError> {
    match a.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(BodyError::NotFinite { key: key.into(), index }),
        None => Ok(()),
    }
}

/// Parents from a `kintree_table` (row 0: parent ids, row 1: joint ids). Root markers: any value
/// outside `0..J` that is negative or ≥ 2^31 (SMPL files use −1 or 2^32 − 1).
fn parents_from_kintree(table: &ArrayD<i64>) -> Result<Vec<Option<usize>>, BodyError> {
    let key = "kintree_table";
    let shape = table.shape();
    if shape.len() != 2 || shape[0] != 2 || shape[1] == 0 {
        return Err(BodyError::Shape {
            key: key.into(),
            found: shape.to_vec(),
            expected: "[2, J]".into(),
        });
    }
    let nj = shape[1];
    let mut parents = vec![None; nj];
    let mut seen = vec![false; nj];
    for c in 0..nj {
        let parent = table[[0, c].as_slice()];
        let child = table[[1, c].as_slice()];
        if child < 0 || child as usize >= nj || seen[child as usize] {
            return Err(BodyError::Invalid {
                key: key.into(),
                message: format!("row 1 must list each joint 0..{nj} once; column {c} has {child}"),
            });
        }
        seen[child as usize] = true;
        parents[child as usize] = if parent >= 0 && (parent as usize) < nj {
            Some(parent as usize)
        } else if parent < 0 || parent >= (1 << 31) {
            None
        } else {
            return Err(BodyError::Invalid {
                key: key.into(),
                message: format!("joint {child} has parent {parent}, out of range (J = {nj})"),
            });
        };
    }
    Ok(parents)
}

impl BodyModel {
    /// Loads a body model `.npz` (SMPL, SMPL+H, SMPL-X, or the Anny export in `models/anny/`).
    pub fn load_npz(path: &Path) -> Result<BodyModel, BodyError> {
        let file = std::fs::File::open(path).map_err(|source| BodyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        BodyModel::from_npz_reader(std::io::BufReader::new(file)).map_err(|e| BodyError::InFile {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// Loads a body model from npz bytes.
    pub fn from_npz_reader<R: Read + Seek>(reader: R) -> Result<BodyModel, BodyError> {
        let mut ar = Archive::new(reader)?;
        BodyModel::from_arrays(read_arrays(&mut ar)?)
    }
}

fn read_arrays<R: Read + Seek>(ar: &mut Archive<R>) -> Result<ModelArrays, BodyError> {
    let v = ar.floats("v_template")?;
    expect_shape("v_template", v.shape(), &[None, Some(3)])?;
    let nv = v.shape()[0];
    let v_template = flat(&v);

    let f = ar.ints("f")?;
    expect_shape("f", f.shape(), &[None, Some(3)])?;
    if let Some(&bad) = f.iter().find(|&&i| i < 0 || i as usize >= nv) {
        return Err(BodyError::Invalid {
            key: "f".into(),
            message: format!("vertex index {bad} out of range (V = {nv})"),
        });
    }
    let faces: Vec<[u32; 3]> = flat(&f).chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();

    let parents = parents_from_kintree(&ar.ints("kintree_table")?)?;
    let nj = parents.len();

    let sd = ar.floats32("shapedirs")?;
    expect_shape("shapedirs", sd.shape(), &[Some(nv), Some(3), None])?;
    let num_shape_coeffs = sd.shape()[2];
    let shapedirs = flat(&sd);
    drop(sd);

    let pd = ar.floats32("posedirs")?;
    let pd_shape = pd.shape().to_vec();
    let (posedirs, num_pose_features) = if pd_shape.len() == 3 && pd_shape[0] == nv && pd_shape[1] == 3 {
        (flat(&pd), pd_shape[2])
    } else if pd_shape.len() == 2 && pd_shape[1] == 3 * nv {
        // (P, 3V), smplx's in-memory layout: transpose to vertex-major.
        let p = pd_shape[0];
        let std = pd.as_standard_layout();
        let s = std.as_slice().unwrap_or(&[]);
        let mut out = vec![0f32; 3 * nv * p];
        for r in 0..p {
            for c in 0..3 * nv {
                out[c * p + r] = s[r * 3 * nv + c];
            }
        }
        (out, p)
    } else {
        return Err(BodyError::Shape {
            key: "posedirs".into(),
            found: pd_shape,
            expected: format!("[{nv}, 3, P] or [P, {}]", 3 * nv),
        });
    };
    drop(pd);

    let weights = ar.matrix("weights")?.ok_or(BodyError::MissingKey { key: "weights".into() })?;
    if weights.num_rows() != nv || weights.num_cols != nj {
        return Err(BodyError::Shape {
            key: "weights".into(),
            found: vec![weights.num_rows(), weights.num_cols],
            expected: format!("[{nv}, {nj}]"),
        });
    }
    let joint_regressor = ar.matrix("J_regressor")?;

    let j_template = if ar.has("J_template") {
        let t = ar.floats("J_template")?;
        expect_shape("J_template", t.shape(), &[Some(nj), Some(3)])?;
        Some(flat(&t))
    } else {
        None
    };
    let j_shapedirs = if ar.has("J_shapedirs") {
        let t = ar.floats("J_shapedirs")?;
        expect_shape("J_shapedirs", t.shape(), &[Some(nj), Some(3), Some(num_shape_coeffs)])?;
        Some(flat(&t))
    } else {
        None
    };
    if joint_regressor.is_none() && (j_template.is_none() || (j_shapedirs.is_none() && num_shape_coeffs > 0)) {
        return Err(BodyError::MissingKey { key: "J_regressor".into() });
    }

    let num_betas = if ar.has("num_betas") {
        let n = ar.ints("num_betas")?;
        match n.iter().next() {
            Some(&b) if n.len() == 1 && b >= 0 => Some(b as usize),
            _ => {
                return Err(BodyError::Invalid {
                    key: "num_betas".into(),
                    message: "expected one non-negative integer".into(),
                })
            }
        }
    } else {
        None
    };

    // Optional, non-fatal when undecodable (e.g. pickled object arrays).
    let joint_names = if ar.has("joint_names") {
        ar.strings("joint_names").ok()
    } else {
        None
    };

    let vertex_parts = if ar.has("vertex_part_fine") {
        let labels = ar.ints("vertex_part_fine")?;
        expect_shape("vertex_part_fine", labels.shape(), &[Some(nv)])?;
        let names = if ar.has("part_names_fine") {
            Some(ar.strings("part_names_fine")?)
        } else {
            None
        };
        let lut: Vec<Part> = match names {
            Some(names) => names
                .iter()
                .map(|n| {
                    part_from_label_name(n).ok_or_else(|| BodyError::Invalid {
                        key: "part_names_fine".into(),
                        message: format!("`{n}` is not a known body part"),
                    })
                })
                .collect::<Result<_, _>>()?,
            None => Part::ALL.to_vec(),
        };
        let mut parts = Vec::with_capacity(nv);
        for (i, &l) in labels.iter().enumerate() {
            match usize::try_from(l).ok().and_then(|l| lut.get(l)) {
                Some(&p) => parts.push(p),
                None => {
                    return Err(BodyError::Invalid {
                        key: "vertex_part_fine".into(),
                        message: format!("vertex {i} has label {l}, not among {} part names", lut.len()),
                    })
                }
            }
        }
        Some(parts)
    } else {
        None
    };

    let hand_pca = read_hand_pca(ar)?;
    let landmarks = if ar.has("lmk_faces_idx") && ar.has("lmk_bary_coords") {
        let idx = ar.ints("lmk_faces_idx")?;
        let bary = ar.floats("lmk_bary_coords")?;
        let n = idx.len();
        expect_shape("lmk_bary_coords", bary.shape(), &[Some(n), Some(3)])?;
        if let Some(&bad) = idx.iter().find(|&&i| i < 0 || i as usize >= faces.len()) {
            return Err(BodyError::Invalid {
                key: "lmk_faces_idx".into(),
                message: format!("face index {bad} out of range ({} faces)", faces.len()),
            });
        }
        let b = flat(&bary);
        finite("lmk_bary_coords", &b)?;
        Some(Landmarks {
            face_index: idx.iter().map(|&i| i as u32).collect(),
            barycentric: b.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        })
    } else {
        None
    };
    let keypoints = match ar.matrix("coco_regressor")? {
        Some(regressor) => {
            let names = if ar.has("coco_names") {
                ar.strings("coco_names").ok()
            } else {
                None
            };
            let names = names.unwrap_or_else(|| (0..regressor.num_rows()).map(|i| format!("keypoint_{i}")).collect());
            if names.len() != regressor.num_rows() || regressor.num_cols != nv {
                return Err(BodyError::Shape {
                    key: "coco_regressor".into(),
                    found: vec![regressor.num_rows(), regressor.num_cols],
                    expected: format!("[{}, {nv}]", names.len()),
                });
            }
            Some(KeypointRegressor { names, regressor })
        }
        None => None,
    };

    Ok(ModelArrays {
        v_template,
        faces,
        shapedirs,
        num_shape_coeffs,
        num_betas,
        posedirs,
        num_pose_features,
        parents,
        weights,
        joint_regressor,
        j_template,
        j_shapedirs,
        joint_names,
        vertex_parts,
        hand_pca,
        landmarks,
        keypoints,
    })
}

fn read_hand_pca<R: Read + Seek>(ar: &mut Archive<R>) -> Result<Option<HandPca>, BodyError> {
    let keys = ["hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr"];
    if !keys.iter().all(|k| ar.has(k)) {
        return Ok(None);
    }
    let cl = ar.floats(keys[0])?;
    let k = cl.shape().first().copied().unwrap_or(0);
    expect_shape(keys[0], cl.shape(), &[Some(k), Some(45)])?;
    let cr = ar.floats(keys[1])?;
    expect_shape(keys[1], cr.shape(), &[Some(k), Some(45)])?;
    let ml = ar.floats(keys[2])?;
    expect_shape(keys[2], ml.shape(), &[Some(45)])?;
    let mr = ar.floats(keys[3])?;
    expect_shape(keys[3], mr.shape(), &[Some(45)])?;
    let out = HandPca {
        components_left: flat(&cl),
        components_right: flat(&cr),
        mean_left: flat(&ml),
        mean_right: flat(&mr),
        num_components: k,
    };
    for (key, a) in keys
        .iter()
        .zip([&out.components_left, &out.components_right, &out.mean_left, &out.mean_right])
    {
        finite(key, a)?;
    }
    Ok(Some(out))
}
