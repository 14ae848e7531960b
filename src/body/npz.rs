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
use crate::limits::Limits;
use crate::parts::Part;
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::{NpzReader, ReadDataError, ReadableElement};
use py_literal::Value as PyValue;
use std::io::{Read, Seek};
use std::path::Path;

pub mod archive;
pub mod inflate;

use archive::NpyHeader;

/// Why an entry's header was refused; `unsupported_dtype` marks entries this crate cannot decode
/// at all (e.g. pickled object arrays), which optional keys skip.
#[derive(Clone, Debug)]
struct EntryProblem {
    message: String,
    unsupported_dtype: bool,
}

/// An npz archive whose entries were checked ([`archive`]) before any is decoded: an array is
/// read only when its npy header is plain, its shape × dtype matches the entry's declared size,
/// and that size is within [`Limits::max_npz_entry_bytes`]; the decoder then reads exactly the
/// declared bytes and refuses an entry that decompresses to more (a zip bomb that lies about its
/// size) after one byte past the end.
pub struct CheckedNpz<R: Read + Seek> {
    npz: NpzReader<R>,
    /// Names without a `.npy` suffix, each with its header or why it was refused.
    entries: Vec<(String, Result<NpyHeader, EntryProblem>)>,
}

impl<R: Read + Seek> CheckedNpz<R> {
    /// Reads the archive's directory and every entry's npy header (a few hundred bytes each).
    pub fn new(mut reader: R, limits: &Limits) -> Result<Self, String> {
        let dir = archive::read_directory(&mut reader)?;
        let mut entries = Vec::with_capacity(dir.len());
        for e in &dir {
            let name = e.name.strip_suffix(".npy").unwrap_or(&e.name).to_string();
            let checked = archive::check_entry(&mut reader, e, limits).map_err(|message| EntryProblem {
                unsupported_dtype: message.contains("is not supported") || message.contains("not a plain"),
                message,
            });
            entries.push((name, checked));
        }
        let npz = NpzReader::new(reader).map_err(|e| e.to_string())?;
        Ok(CheckedNpz { npz, entries })
    }

    /// Entry names (a `.npy` suffix stripped, as numpy does).
    pub fn names(&self) -> Vec<String> {
        self.entries.iter().map(|e| e.0.clone()).collect()
    }

    pub fn has(&self, key: &str) -> bool {
        self.entries.iter().any(|e| e.0 == key)
    }

    /// The checked header of `key`, or why it was refused; None when there is no such entry.
    pub fn header(&self, key: &str) -> Option<Result<&NpyHeader, String>> {
        self.entries
            .iter()
            .find(|e| e.0 == key)
            .map(|(_, h)| h.as_ref().map_err(|p| p.message.clone()))
    }

    /// True when `key` exists but its dtype is one this crate cannot decode.
    fn unsupported(&self, key: &str) -> bool {
        matches!(self.entries.iter().find(|e| e.0 == key), Some((_, Err(p))) if p.unsupported_dtype)
    }

    /// Reads a checked entry as `E` (one of this module's element types).
    fn read<E: ReadableElement>(&mut self, key: &str) -> Result<ArrayD<E>, String> {
        match self.header(key) {
            None => return Err(format!("array '{key}' is not in the archive")),
            Some(Err(message)) => return Err(message),
            Some(Ok(_)) => {}
        }
        self.npz
            .by_name::<ndarray::OwnedRepr<E>, IxDyn>(key)
            .map_err(|e| match e.to_string() {
                m if m.contains("extra bytes") => format!("{m} (the entry decompresses to more than it declares)"),
                m => m,
            })
    }

    /// Any float or integer array as f64.
    pub fn read_f64(&mut self, key: &str) -> Result<ArrayD<f64>, String> {
        unwrap_elements(self.read::<F64Any>(key)?, |x| x.0)
    }
    /// Any float or integer array as f32.
    pub fn read_f32(&mut self, key: &str) -> Result<ArrayD<f32>, String> {
        unwrap_elements(self.read::<F32Any>(key)?, |x| x.0)
    }
    /// Any integer array as i64 (unsigned values above `i64::MAX` become −1; floats holding
    /// integers are accepted).
    pub fn read_i64(&mut self, key: &str) -> Result<ArrayD<i64>, String> {
        unwrap_elements(self.read::<I64Any>(key)?, |x| x.0)
    }
    /// A numpy unicode or bytes string array.
    pub fn read_strings(&mut self, key: &str) -> Result<Vec<String>, String> {
        Ok(self.read::<NpyString>(key)?.iter().map(|s| s.0.clone()).collect())
    }
}

/// Converts a decoded array of wrapper elements to plain numbers. A C-order array is converted
/// in its own allocation (same element size: the standard library collects in place), so
/// a large array is not held twice; Fortran-order arrays are copied.
fn unwrap_elements<E: Clone, T>(a: ArrayD<E>, f: impl Fn(E) -> T) -> Result<ArrayD<T>, String> {
    if !a.is_standard_layout() {
        return Ok(a.mapv(f));
    }
    let shape = a.raw_dim();
    let (v, offset) = a.into_raw_vec_and_offset();
    if offset.unwrap_or(0) != 0 {
        return Err("decoded array has an offset".into());
    }
    let v: Vec<T> = v.into_iter().map(f).collect();
    ArrayD::from_shape_vec(shape, v).map_err(|e| e.to_string())
}

/// A decoded number of any plain numeric dtype.
#[derive(Clone, Copy)]
enum Num {
    F(f64),
    I(i64),
    U(u64),
}

/// Parses a plain numeric dtype: (kind, bytes, big endian).
fn numeric_dtype(type_desc: &PyValue) -> Result<(u8, usize, bool), ReadDataError> {
    let wrong = || ReadDataError::WrongDescriptor(type_desc.clone());
    let PyValue::String(desc) = type_desc else {
        return Err(wrong());
    };
    let big = desc.starts_with('>');
    let body = desc.strip_prefix(['<', '>', '|', '=']).unwrap_or(desc);
    let b = body.as_bytes();
    if b.len() != 2 {
        return Err(wrong());
    }
    let n = (b[1] as char).to_digit(10).ok_or_else(wrong)? as usize;
    match (b[0], n) {
        (b'f', 4 | 8) | (b'i' | b'u', 1 | 2 | 4 | 8) => Ok((b[0], n, big)),
        _ => Err(wrong()),
    }
}

fn decode_num(kind: u8, bytes: &[u8], big: bool) -> Num {
    let mut a = [0u8; 8];
    let n = bytes.len();
    if big {
        a[8 - n..].copy_from_slice(bytes);
        a.reverse();
    } else {
        a[..n].copy_from_slice(bytes);
    }
    let raw = u64::from_le_bytes(a);
    match (kind, n) {
        (b'f', 4) => Num::F(f32::from_bits(raw as u32) as f64),
        (b'f', _) => Num::F(f64::from_bits(raw)),
        (b'i', _) => {
            let shift = 64 - 8 * n as u32;
            Num::I(((raw << shift) as i64) >> shift)
        }
        _ => Num::U(raw),
    }
}

/// Reads exactly `len` elements of a numeric dtype in bounded chunks, converting each, then
/// checks that the stream ends there by reading at most one more byte.
fn read_numbers<R: Read, T>(
    mut reader: R,
    type_desc: &PyValue,
    len: usize,
    conv: impl Fn(Num, usize) -> Result<T, ReadDataError>,
) -> Result<Vec<T>, ReadDataError> {
    let (kind, size, big) = numeric_dtype(type_desc)?;
    // Sizes were checked against the entry's declared size before this is called; the checked
    // product keeps a direct caller from overflowing.
    len.checked_mul(size).ok_or(ReadDataError::MissingData)?;
    let mut out = Vec::with_capacity(len);
    let mut buf = vec![0u8; size * 8192];
    let mut left = len;
    while left > 0 {
        let n = left.min(8192);
        let chunk = &mut buf[..n * size];
        reader.read_exact(chunk).map_err(|_| ReadDataError::MissingData)?;
        for b in chunk.chunks_exact(size) {
            let i = out.len();
            out.push(conv(decode_num(kind, b, big), i)?);
        }
        left -= n;
    }
    let mut one = [0u8; 1];
    if reader.read(&mut one)? != 0 {
        return Err(ReadDataError::ExtraBytes(1));
    }
    Ok(out)
}

#[derive(Clone, Copy, Debug, Default)]
struct F64Any(f64);
#[derive(Clone, Copy, Debug, Default)]
struct F32Any(f32);
#[derive(Clone, Copy, Debug, Default)]
struct I64Any(i64);

impl ReadableElement for F64Any {
    fn read_to_end_exact_vec<R: Read>(reader: R, type_desc: &PyValue, len: usize) -> Result<Vec<Self>, ReadDataError> {
        read_numbers(reader, type_desc, len, |n, _| {
            Ok(F64Any(match n {
                Num::F(x) => x,
                Num::I(x) => x as f64,
                Num::U(x) => x as f64,
            }))
        })
    }
}

impl ReadableElement for F32Any {
    fn read_to_end_exact_vec<R: Read>(reader: R, type_desc: &PyValue, len: usize) -> Result<Vec<Self>, ReadDataError> {
        read_numbers(reader, type_desc, len, |n, _| {
            Ok(F32Any(match n {
                Num::F(x) => x as f32,
                Num::I(x) => x as f32,
                Num::U(x) => x as f32,
            }))
        })
    }
}

#[derive(Debug, thiserror::Error)]
#[error("expected integers, found {value} at flat index {index}")]
struct NotInteger {
    value: f64,
    index: usize,
}

impl ReadableElement for I64Any {
    fn read_to_end_exact_vec<R: Read>(reader: R, type_desc: &PyValue, len: usize) -> Result<Vec<Self>, ReadDataError> {
        read_numbers(reader, type_desc, len, |n, index| match n {
            Num::I(x) => Ok(I64Any(x)),
            // uint64 kintree tables mark the root with 2^64 − 1 or 2^32 − 1: keep them out of range.
            Num::U(x) => Ok(I64Any(i64::try_from(x).unwrap_or(-1))),
            Num::F(x) if x.fract() == 0.0 && x.abs() < 9.0e18 => Ok(I64Any(x as i64)),
            Num::F(value) => Err(ReadDataError::ParseData(Box::new(NotInteger { value, index }))),
        })
    }
}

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
        if width > Limits::DEFAULT.max_npy_string_width {
            return Err(ReadDataError::WrongDescriptor(type_desc.clone()));
        }
        let item = width * unit;
        let mut out = Vec::with_capacity(len);
        let mut buf = vec![0u8; item];
        for _ in 0..len {
            reader.read_exact(&mut buf).map_err(|_| ReadDataError::MissingData)?;
            let s: String = if unit == 4 {
                buf.chunks_exact(4)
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
                String::from_utf8_lossy(buf.split(|&b| b == 0).next().unwrap_or(&[])).into_owned()
            };
            out.push(NpyString(s));
        }
        let mut one = [0u8; 1];
        if reader.read(&mut one)? != 0 {
            return Err(ReadDataError::ExtraBytes(1));
        }
        Ok(out)
    }
}

/// An open npz archive with key-naming errors.
struct Archive<R: Read + Seek> {
    npz: CheckedNpz<R>,
}

impl<R: Read + Seek> Archive<R> {
    fn new(reader: R) -> Result<Self, BodyError> {
        let npz = CheckedNpz::new(reader, &Limits::default()).map_err(|message| BodyError::Archive { message })?;
        Ok(Archive { npz })
    }

    fn has(&self, key: &str) -> bool {
        self.npz.has(key)
    }

    /// True when `key` exists with a dtype this loader cannot decode (optional keys skip it).
    fn undecodable(&self, key: &str) -> bool {
        self.npz.unsupported(key)
    }

    fn require(&self, key: &str) -> Result<(), BodyError> {
        if self.has(key) {
            Ok(())
        } else {
            Err(BodyError::MissingKey { key: key.into() })
        }
    }

    fn read_err(key: &str) -> impl Fn(String) -> BodyError + '_ {
        move |message| BodyError::Read { key: key.into(), message }
    }

    /// Any float or integer array as f64.
    fn floats(&mut self, key: &str) -> Result<ArrayD<f64>, BodyError> {
        self.require(key)?;
        self.npz.read_f64(key).map_err(Self::read_err(key))
    }

    /// Any float array as f32 (big arrays), integers as well.
    fn floats32(&mut self, key: &str) -> Result<ArrayD<f32>, BodyError> {
        self.require(key)?;
        self.npz.read_f32(key).map_err(Self::read_err(key))
    }

    /// Any integer array as i64 (floats holding integers are accepted too).
    fn ints(&mut self, key: &str) -> Result<ArrayD<i64>, BodyError> {
        self.require(key)?;
        self.npz.read_i64(key).map_err(|message| match message.find("expected integers") {
            Some(k) => BodyError::Invalid {
                key: key.into(),
                message: message[k..].to_string(),
            },
            None => BodyError::Read { key: key.into(), message },
        })
    }

    fn strings(&mut self, key: &str) -> Result<Vec<String>, BodyError> {
        self.require(key)?;
        self.npz.read_strings(key).map_err(Self::read_err(key))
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
    let joint_names = if ar.has("joint_names") && !ar.undecodable("joint_names") {
        Some(ar.strings("joint_names")?)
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
            let names = if ar.has("coco_names") && !ar.undecodable("coco_names") {
                Some(ar.strings("coco_names")?)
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
