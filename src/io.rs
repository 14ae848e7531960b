//! Output writers: clouds (PLY), meshes (PLY, OBJ), body parameters (npz, JSON), reports
//! (JSON, JSON lines). Every file is written to a temporary name beside its destination and
//! renamed into place, so an interrupted run never leaves a half-written file under the final
//! name (a rename within a folder is atomic on POSIX file systems).

use crate::body::{BodyModel, SmplxParams};
use crate::cloud::{LabelledCloud, LabelledPoint};
use crate::fit::FitResult;
use crate::geom::Point3;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{path}: cannot write: {message}")]
    Write { path: PathBuf, message: String },
    #[error("{path}: cannot read: {message}")]
    Read { path: PathBuf, message: String },
}

fn werr(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// The temporary name a file is written under before it is renamed to `path`.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.partial"))
}

/// Writes `path` atomically: `write` fills a buffered temporary file, which is synced and
/// renamed to `path`; on any error the temporary file is removed and `path` is untouched.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), IoError> {
    let tmp = temp_path(path);
    let result = (|| -> std::io::Result<()> {
        let f = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(f);
        write(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        werr(path, e)
    })
}

/// Writes bytes atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    write_atomic(path, |w| w.write_all(bytes))
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), IoError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| werr(path, e))?;
    write_bytes(path, text.as_bytes())
}

/// A labelled cloud as binary PLY (see [`LabelledCloud::write_ply`]), atomically.
pub fn write_cloud_ply(path: &Path, cloud: &LabelledCloud) -> Result<(), IoError> {
    let tmp = temp_path(path);
    cloud.write_ply(&tmp).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        werr(path, e)
    })?;
    std::fs::rename(&tmp, path).map_err(|e| werr(path, e))
}

/// Binary PLY mesh (float x y z, uchar-count int vertex_indices faces), atomically.
pub fn write_mesh_ply(path: &Path, vertices: &[Point3], faces: &[[u32; 3]]) -> Result<(), IoError> {
    let mut buf = Vec::with_capacity(300 + vertices.len() * 12 + faces.len() * 13);
    buf.extend_from_slice(
        format!(
            "ply\nformat binary_little_endian 1.0\ncomment bodyfuse fitted body, world frame, metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            vertices.len(),
            faces.len()
        )
        .as_bytes(),
    );
    for v in vertices {
        for c in [v.x as f32, v.y as f32, v.z as f32] {
            buf.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in faces {
        buf.push(3);
        for &i in f {
            buf.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    write_bytes(path, &buf)
}

/// Wavefront OBJ mesh, atomically.
pub fn write_mesh_obj(path: &Path, vertices: &[Point3], faces: &[[u32; 3]]) -> Result<(), IoError> {
    write_atomic(path, |w| {
        writeln!(w, "# bodyfuse fitted body, world frame, metres")?;
        for v in vertices {
            writeln!(w, "v {:.6} {:.6} {:.6}", v.x, v.y, v.z)?;
        }
        for f in faces {
            writeln!(w, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1)?;
        }
        Ok(())
    })
}

/// The parameter arrays of a fit in the model's named layout (SMPL-X: `global_orient` (1, 3),
/// `body_pose` (21, 3), `jaw_pose`, `leye_pose`, `reye_pose` (1, 3), `left_hand_pose`,
/// `right_hand_pose` (15, 3), `betas` (1, B), `expression` (1, E), `transl` (1, 3); other models
/// `global_orient` and `body_pose` (J − 1, 3)), as the `smplx` package loads them.
pub fn smplx_arrays(model: &BodyModel, p: &crate::body::BodyParams) -> Vec<(&'static str, Vec<usize>, Vec<f64>)> {
    let s = SmplxParams::from_body_params(model, p);
    let mut out = Vec::new();
    for (name, joints) in crate::body::pose_blocks(model) {
        out.push((name, vec![joints, 3], s.block(name).to_vec()));
    }
    out.push(("betas", vec![1, s.betas.len()], s.betas.clone()));
    if !s.expression.is_empty() {
        out.push(("expression", vec![1, s.expression.len()], s.expression.clone()));
    }
    out.push(("transl", vec![1, 3], s.transl.clone()));
    out
}

/// The parameters as JSON: the arrays of [`smplx_arrays`], pose blocks as lists of axis-angle
/// triples (`global_orient`, `betas`, `expression`, `transl` flat), plus `model` and the
/// model's `joint_names`. `bodyfuse model forward --params` reads it back.
pub fn params_json(model: &BodyModel, p: &crate::body::BodyParams) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    m.insert("model".into(), "bodyfuse-fit".into());
    for (name, shape, data) in smplx_arrays(model, p) {
        let v = if shape[1] == 3 && name != "global_orient" && name != "transl" {
            serde_json::json!(data.chunks(3).collect::<Vec<_>>())
        } else {
            serde_json::json!(data)
        };
        m.insert(name.into(), v);
    }
    m.insert("joint_names".into(), serde_json::json!(model.joint_names()));
    serde_json::Value::Object(m)
}

/// The parameters of a fit as an npz (see [`smplx_arrays`]), atomically.
pub fn write_params_npz(path: &Path, model: &BodyModel, p: &crate::body::BodyParams) -> Result<(), IoError> {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut z = ndarray_npy::NpzWriter::new(&mut buf);
        for (name, shape, data) in smplx_arrays(model, p) {
            let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(&shape), data).map_err(|e| werr(path, e))?;
            z.add_array(name, &a).map_err(|e| werr(path, e))?;
        }
        z.finish().map_err(|e| werr(path, e))?;
    }
    write_bytes(path, &buf.into_inner())
}

/// Reads a parameter npz as written by [`write_params_npz`] (or by the `smplx` tooling with the
/// same array names): every known array, flattened. Unknown arrays are ignored.
pub fn read_params_npz(path: &Path) -> Result<SmplxParams, IoError> {
    let rerr = |e: &dyn std::fmt::Display| IoError::Read {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let f = std::fs::File::open(path).map_err(|e| rerr(&e))?;
    let mut z = ndarray_npy::NpzReader::new(f).map_err(|e| rerr(&e))?;
    let names: Vec<String> = z.names().map_err(|e| rerr(&e))?;
    let mut out = SmplxParams::default();
    for name in names {
        let key = name.trim_end_matches(".npy").to_owned();
        let a: ndarray::ArrayD<f64> = z.by_name(&name).map_err(|e| rerr(&format!("array `{key}`: {e}")))?;
        let v: Vec<f64> = a.iter().copied().collect();
        match key.as_str() {
            "betas" => out.betas = v,
            "expression" => out.expression = v,
            "transl" => out.transl = v,
            "full_pose" => out.full_pose = v,
            k => {
                if let Some(b) = out.block_mut(k) {
                    *b = v;
                }
            }
        }
    }
    Ok(out)
}

/// A fitted person's files in `dir`, named by track id: `person_<id>.params.json` (SMPL-X-named
/// arrays, read back by `bodyfuse model forward --params`), `.params.npz`, `.mesh.ply`,
/// `.mesh.obj`, `.completed.ply` (`completed_samples` points on the fitted surface, labelled by
/// part) and `.report.json`.
pub fn write_person_fit(model: &BodyModel, dir: &Path, track_id: u16, r: &FitResult, completed_samples: usize) -> Result<(), IoError> {
    let stem = dir.join(format!("person_{track_id}"));
    write_json(&stem.with_extension("params.json"), &params_json(model, &r.params))?;
    write_params_npz(&stem.with_extension("params.npz"), model, &r.params)?;
    write_mesh_ply(&stem.with_extension("mesh.ply"), &r.output.vertices, model.faces())?;
    write_mesh_obj(&stem.with_extension("mesh.obj"), &r.output.vertices, model.faces())?;
    let samples = crate::fit::sample::sample_surface(
        &r.output.vertices,
        model.faces(),
        model.vertex_parts(),
        completed_samples,
        track_id as u64,
    );
    let completed = LabelledCloud {
        points: samples
            .iter()
            .map(|s| LabelledPoint {
                p_world: [s.p.x as f32, s.p.y as f32, s.p.z as f32],
                rgb: s.part.colour(),
                part: s.part as u8,
                person: track_id,
                camera: 0,
            })
            .collect(),
    };
    write_cloud_ply(&stem.with_extension("completed.ply"), &completed)?;
    write_json(&stem.with_extension("report.json"), &r.report)
}

/// A report written as it goes: one JSON line per frame appended to `<path>` (each line is
/// complete once written: a reader skips a torn last line), so an interrupted run keeps every
/// frame it finished.
pub struct JsonLines {
    path: PathBuf,
    file: std::fs::File,
}

impl JsonLines {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<JsonLines, IoError> {
        let file = std::fs::File::create(path).map_err(|e| werr(path, e))?;
        Ok(JsonLines {
            path: path.to_owned(),
            file,
        })
    }

    /// Appends one value as a line and flushes it to the file.
    pub fn append<T: serde::Serialize>(&mut self, value: &T) -> Result<(), IoError> {
        let mut line = serde_json::to_vec(value).map_err(|e| werr(&self.path, e))?;
        line.push(b'\n');
        self.file.write_all(&line).map_err(|e| werr(&self.path, e))?;
        self.file.flush().map_err(|e| werr(&self.path, e))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}
