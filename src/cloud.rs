//! Labelled point clouds and binary PLY I/O.
//!
//! A fused point is `[x, y, z, part, person_id, camera]` in the world frame (metres), plus
//! colour. `person` is [`NO_PERSON`] when the point belongs to nobody.

use crate::geom::Point3;
use crate::limits::Limits;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// `person` value of a point that belongs to no person.
pub const NO_PERSON: u16 = u16::MAX;

/// Slots of a [`SoftLabel`]: the most probable body parts kept per pixel or point.
pub const SOFT_TOP_K: usize = 3;

/// A parser's compact part distribution at one pixel (or a point back-projected from it):
/// P(person) and the [`SOFT_TOP_K`] most probable canonical body parts given a person, each
/// probability quantised to 1/255. Unused slots have part 0 and probability 0; the mass the
/// slots leave is spread evenly over the other body parts when it is read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SoftLabel {
    /// Canonical body part ids (1..NUM_PARTS), most probable first; 0 = unused slot.
    pub parts: [u8; SOFT_TOP_K],
    /// P(part | person) × 255 of each slot.
    pub probs_u8: [u8; SOFT_TOP_K],
    /// P(person) × 255.
    pub person_u8: u8,
}

impl SoftLabel {
    /// The distribution of a hard label (a parser without probabilities): certain.
    pub fn certain(part: u8) -> SoftLabel {
        if part == 0 {
            return SoftLabel::default();
        }
        SoftLabel {
            parts: [part, 0, 0],
            probs_u8: [255, 0, 0],
            person_u8: 255,
        }
    }
}

/// A point's soft label and what says how far its view can be trusted there, made by the
/// camera stage (see [`crate::fuse::soft`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SoftPoint {
    pub label: SoftLabel,
    /// |cos| of the angle between the surface normal and the depth camera's ray × 255;
    /// 0 = the colour camera did not see the point (no evidence).
    pub cos_view_u8: u8,
    /// Distance of the point's depth pixel to the nearest depth edge, in depth pixels (capped
    /// at 255).
    pub edge_distance_px: u8,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LabelledPoint {
    pub p_world: [f32; 3],
    pub rgb: [u8; 3],
    /// Canonical part id ([`crate::parts::Part`]); 0 = background / unlabelled.
    pub part: u8,
    /// Person instance id, or [`NO_PERSON`].
    pub person: u16,
    /// Index of the camera (in the rig) that saw the point.
    pub camera: u8,
}

impl LabelledPoint {
    pub fn point(&self) -> Point3 {
        Point3::new(self.p_world[0] as f64, self.p_world[1] as f64, self.p_world[2] as f64)
    }
}

/// A labelled cloud (struct of points; order is meaningful to callers that index it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelledCloud {
    pub points: Vec<LabelledPoint>,
}

#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    #[error("{path}: cannot read/write: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a supported PLY file: {message}")]
    Format { path: PathBuf, message: String },
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum PlyType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl PlyType {
    fn parse(s: &str) -> Option<PlyType> {
        Some(match s {
            "char" | "int8" => PlyType::I8,
            "uchar" | "uint8" => PlyType::U8,
            "short" | "int16" => PlyType::I16,
            "ushort" | "uint16" => PlyType::U16,
            "int" | "int32" => PlyType::I32,
            "uint" | "uint32" => PlyType::U32,
            "float" | "float32" => PlyType::F32,
            "double" | "float64" => PlyType::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            PlyType::I8 | PlyType::U8 => 1,
            PlyType::I16 | PlyType::U16 => 2,
            PlyType::I32 | PlyType::U32 | PlyType::F32 => 4,
            PlyType::F64 => 8,
        }
    }
    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            PlyType::I8 => b[0] as i8 as f64,
            PlyType::U8 => b[0] as f64,
            PlyType::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            PlyType::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            PlyType::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

impl LabelledCloud {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Writes binary little-endian PLY with properties
    /// `x y z` (float), `red green blue` (uchar), `part` (uchar), `person` (ushort), `camera` (uchar).
    pub fn write_ply(&self, path: &Path) -> Result<(), PlyError> {
        let io = |source| PlyError::Io {
            path: path.to_owned(),
            source,
        };
        let file = std::fs::File::create(path).map_err(io)?;
        let mut w = std::io::BufWriter::new(file);
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment bodyfuse labelled cloud: world frame, metres; part = canonical part id, person = instance ({NO_PERSON} = none)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar part\nproperty ushort person\nproperty uchar camera\nend_header\n",
            self.points.len()
        );
        w.write_all(header.as_bytes()).map_err(io)?;
        let mut buf = Vec::with_capacity(self.points.len() * 19);
        for p in &self.points {
            for c in p.p_world {
                buf.extend_from_slice(&c.to_le_bytes());
            }
            buf.extend_from_slice(&p.rgb);
            buf.push(p.part);
            buf.extend_from_slice(&p.person.to_le_bytes());
            buf.push(p.camera);
        }
        w.write_all(&buf).map_err(io)?;
        w.flush().map_err(io)
    }

    /// Reads a binary little-endian or ASCII PLY vertex element. `x y z` are required; colour
    /// (`red green blue`), `part` (or `label`), `person` (or `person_id`) and `camera` are
    /// optional (missing: 0 / [`NO_PERSON`] / 0).
    pub fn read_ply(path: &Path) -> Result<LabelledCloud, PlyError> {
        let io = |source| PlyError::Io {
            path: path.to_owned(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        Self::read_ply_from(BufReader::new(file), len, path, &Limits::default())
    }

    /// Reads PLY from `r`, which holds `len_bytes` bytes; `path` names the source in errors.
    /// The header's vertex count is checked against `limits.max_ply_vertices` and against what
    /// the bytes after the header can hold before anything is reserved; the header itself is
    /// read no further than 64 KiB.
    pub fn read_ply_from<R: BufRead>(mut r: R, len_bytes: u64, path: &Path, limits: &Limits) -> Result<LabelledCloud, PlyError> {
        const MAX_HEADER_BYTES: u64 = 64 << 10;
        let io = |source| PlyError::Io {
            path: path.to_owned(),
            source,
        };
        let fmt = |message: String| PlyError::Format {
            path: path.to_owned(),
            message,
        };
        let mut header_bytes = 0u64;
        let mut line = String::new();
        let mut next_line = |r: &mut R, line: &mut String| -> Result<usize, PlyError> {
            line.clear();
            let n = r
                .by_ref()
                .take(MAX_HEADER_BYTES + 1 - header_bytes.min(MAX_HEADER_BYTES))
                .read_line(line);
            let n = n.map_err(|e| fmt(format!("header is not text: {e}")))?;
            header_bytes += n as u64;
            if header_bytes > MAX_HEADER_BYTES {
                return Err(fmt(format!("header is longer than {MAX_HEADER_BYTES} bytes")));
            }
            Ok(n)
        };
        next_line(&mut r, &mut line)?;
        if line.trim() != "ply" {
            return Err(fmt("missing 'ply' magic line".into()));
        }
        let mut ascii = false;
        let mut n_vertex: Option<u64> = None;
        let mut in_vertex = false;
        let mut props: Vec<(String, PlyType)> = Vec::new();
        let mut elements_before_vertex = false;
        loop {
            if next_line(&mut r, &mut line)? == 0 {
                return Err(fmt("header has no 'end_header'".into()));
            }
            let toks: Vec<&str> = line.split_whitespace().collect();
            match toks.as_slice() {
                ["end_header"] => break,
                ["format", "ascii", _] => ascii = true,
                ["format", "binary_little_endian", _] => ascii = false,
                ["format", f, _] => return Err(fmt(format!("format '{f}' is not supported (binary_little_endian or ascii)"))),
                ["element", "vertex", n] => {
                    if n_vertex.is_some() {
                        return Err(fmt("more than one 'element vertex'".into()));
                    }
                    n_vertex = Some(n.parse().map_err(|_| fmt(format!("bad vertex count '{n}'")))?);
                    in_vertex = true;
                }
                ["element", ..] => {
                    if n_vertex.is_none() {
                        elements_before_vertex = true;
                    }
                    in_vertex = false;
                }
                ["property", "list", ..] if in_vertex => return Err(fmt("list properties on vertices are not supported".into())),
                ["property", ty, name] if in_vertex => {
                    let t = PlyType::parse(ty).ok_or_else(|| fmt(format!("unknown property type '{ty}' of '{name}'")))?;
                    props.push((name.to_string(), t));
                }
                _ => {}
            }
        }
        if elements_before_vertex {
            return Err(fmt("the vertex element must come first".into()));
        }
        let n = n_vertex.ok_or_else(|| fmt("no 'element vertex'".into()))?;
        let find = |names: &[&str]| props.iter().position(|(p, _)| names.contains(&p.as_str()));
        let (ix, iy, iz) = match (find(&["x"]), find(&["y"]), find(&["z"])) {
            (Some(a), Some(b), Some(c)) => (a, b, c),
            _ => return Err(fmt("vertex element lacks x, y or z".into())),
        };
        let row_size: usize = props.iter().map(|(_, t)| t.size()).sum();
        // What the rest of the file can hold: a binary row is `row_size` bytes, an ASCII row at
        // least one digit and one separator per property.
        let body_bytes = len_bytes.saturating_sub(header_bytes);
        let min_row_bytes = if ascii { 2 * props.len() as u64 } else { row_size as u64 };
        let can_hold = body_bytes / min_row_bytes.max(1);
        if n > limits.max_ply_vertices {
            return Err(fmt(format!(
                "header claims {n} vertices, over the limit of {}",
                limits.max_ply_vertices
            )));
        }
        if n > can_hold {
            return Err(fmt(format!(
                "header claims {n} vertices but the {body_bytes} bytes after it hold at most {can_hold} (truncated file?)"
            )));
        }
        let n = n as usize;
        let ired = find(&["red", "r"]);
        let igreen = find(&["green", "g"]);
        let iblue = find(&["blue", "b"]);
        let ipart = find(&["part", "label"]);
        let iperson = find(&["person", "person_id"]);
        let icam = find(&["camera"]);
        let mut values = vec![0.0f64; props.len()];
        let mut points = Vec::with_capacity(n);
        let mut row = vec![0u8; row_size];
        let mut text = String::new();
        if ascii {
            // Only what `n` rows can use is read: 64 characters per number is more than any
            // number needs, so a huge file behind a small count is not read into memory.
            let need = (n as u64)
                .saturating_mul(props.len() as u64)
                .saturating_mul(64)
                .saturating_add(4096);
            r.by_ref().take(body_bytes.min(need)).read_to_string(&mut text).map_err(io)?;
        }
        let mut ascii_tokens = text.split_whitespace();
        for k in 0..n {
            if ascii {
                for (j, v) in values.iter_mut().enumerate() {
                    let tok = ascii_tokens.next().ok_or_else(|| fmt(format!("vertex {k}: file ends early")))?;
                    *v = tok
                        .parse()
                        .map_err(|_| fmt(format!("vertex {k}, property '{}': bad number '{tok}'", props[j].0)))?;
                }
            } else {
                r.read_exact(&mut row).map_err(|e| fmt(format!("vertex {k} of {n}: {e}")))?;
                let mut off = 0;
                for (j, (_, t)) in props.iter().enumerate() {
                    values[j] = t.read_le(&row[off..off + t.size()]);
                    off += t.size();
                }
            }
            let p = [values[ix] as f32, values[iy] as f32, values[iz] as f32];
            if !p.iter().all(|c| c.is_finite()) {
                return Err(fmt(format!("vertex {k}: coordinate is not finite")));
            }
            let get_u8 = |i: Option<usize>| i.map(|i| values[i].clamp(0.0, 255.0) as u8).unwrap_or(0);
            points.push(LabelledPoint {
                p_world: p,
                rgb: [get_u8(ired), get_u8(igreen), get_u8(iblue)],
                part: get_u8(ipart),
                person: iperson.map(|i| values[i].clamp(0.0, 65535.0) as u16).unwrap_or(NO_PERSON),
                camera: get_u8(icam),
            });
        }
        Ok(LabelledCloud { points })
    }
}
