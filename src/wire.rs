//! The binary encoding of a [`ViewResult`] on the network (issue 16: camera node → fusion node).
//!
//! A camera node sends one message per view result; the fusion node decodes it with
//! [`decode_view`]. Messages from the network are untrusted: every size and count is checked
//! against [`DecodeLimits`] and against the bytes that are actually left *before* anything is
//! allocated, and every failure is a [`WireError`] naming the field (never a panic). The decoded
//! view takes at most 1.5 × the payload's length in memory (a box: 80 bytes on the wire, 120 in
//! memory; a point 16 bytes on the wire, 20 in memory), plus under 200 KiB for notes, whose in-memory size is far above
//! their smallest encoding (a note without text is its kind byte) but whose count is bounded by
//! [`DecodeLimits::max_notes`]. [`check_against_rig`] then checks that the view comes from a
//! camera the rig knows.
//!
//! # Message format, versions 1 and 2
//!
//! All numbers little-endian; `f32`/`f64` are IEEE 754 bit patterns; no padding, no alignment.
//! `str` is a `u32` byte length followed by that many bytes of UTF-8. Sections follow each other
//! in the order of the table; a message with bytes after its last section is refused.
//!
//! | Section | Bytes | Field | Type | Notes |
//! |---|---|---|---|---|
//! | header | 4 | magic | `b"BFVR"` | refused otherwise ([`WireError::BadMagic`]) |
//! | | 2 | version | `u16` | `1`, or `2` for a view with soft labels; any other is [`WireError::UnsupportedVersion`] |
//! | | 2 | flags | `u16` | bit 0: `timestamp_s` present; bit 1: `boxes` present; bit 2: person column constant; bit 3: camera column constant; bit 4: soft labels present (set exactly in version 2, which needs N > 0); other bits must be 0 |
//! | | 8 | camera_index | `u64` | index of the camera in the rig |
//! | | 8 | frame | `u64` | frame set index |
//! | | 8 | frame_index | `u64` | the camera's own frame index |
//! | | 8 | timestamp_s | `f64` | finite; all bits 0 when flag bit 0 is clear |
//! | | 4 | n_points (N) | `u32` | ≤ `max_points` |
//! | | 4 | n_depth_pixels (M) | `u32` | ≤ `max_points` |
//! | | 4 | n_detections (D) | `u32` | ≤ `max_detections` |
//! | | 4 | n_notes (K) | `u32` | ≤ `max_notes` |
//! | | 4 + len | camera_id | `str` | ≤ `max_string_bytes` |
//! | points (struct of arrays) | 12·N | p_world | `[f32; 3]` × N | x, y, z of point 0, then point 1, …; finite |
//! | | 3·N | rgb | `[u8; 3]` × N | |
//! | | N | part | `u8` × N | < `parts::NUM_PARTS` |
//! | | 2·N, or 2 | person | `u16` × N | `0xFFFF` = no person; one `u16` for all when flag bit 2 |
//! | | N, or 1 | camera | `u8` × N | one `u8` for all when flag bit 3 |
//! | soft labels (only if flag bit 4) | 3·N | parts | `[u8; 3]` × N | [`SoftLabel::parts`]; each < `parts::NUM_PARTS` |
//! | | 3·N | probs | `[u8; 3]` × N | [`SoftLabel::probs_u8`] |
//! | | N | person | `u8` × N | [`SoftLabel::person_u8`] |
//! | | N | cos_view | `u8` × N | [`SoftPoint::cos_view_u8`] |
//! | | N | edge_distance_px | `u8` × N | [`SoftPoint::edge_distance_px`] |
//! | depth pixels | 4·M | depth_pixels | `u32` × M | `v · width + u` |
//! | detections | 20·D | box_px, score | `[f32; 4]`, `f32` | per detection; finite |
//! | times | 32 | parse_ms, backproject_ms, boxes_ms, total_ms | `f64` × 4 | |
//! | boxes (only if flag bit 1) | 1 | camera_index | `u8` | |
//! | | 32 | contours, without_detection, without_depth, outliers | `u64` × 4 | |
//! | | 4 | n_boxes (B) | `u32` | ≤ `max_boxes` |
//! | | per box: 72 | p_min, p_max, p_mean | `[f64; 3]` × 3 | finite |
//! | | 4 + 4 | n_centres (C), n_cameras (E) | `u32`, `u32` | C ≤ `max_centres_per_box`, E ≤ 256 |
//! | | 50·C | part, p_world, pixel, detection, camera_index | `u8`, `[f64; 3]`, `[f64; 2]`, `u64`, `u8` | per centre; part < `NUM_PARTS`, detection < D, finite |
//! | | E | cameras | `u8` × E | |
//! | | 4 | n_view_notes (V) | `u32` | ≤ `max_notes` |
//! | | per view note | camera_index, message | `u8`, `str` | |
//! | notes | per note: 1 | kind | `u8` | 0 source, 1 no_colour, 2 no_depth, 3 parser, 4 detector, 5 back_projection, 6 no_valid_depth, 7 boxes, 8 fusion |
//! | | per note | fields | `str` … | kinds 3 and 4: name then message; 6: none; others: message |
//!
//! A column is sent as one value exactly when the view has points and all of them share that
//! value (a camera stage's points all have `person = 0xFFFF` and its own camera index), so a
//! camera stage's view of N points costs 20·N bytes (16 per point, 4 per depth pixel) plus
//! about 100 bytes and its detections, boxes and notes: the sample recording's 99 000-point
//! views are 1.98 MB (JSON: 10.6 MB).
//!
//! The encoding is canonical: a view has one encoding, so `encode_view(&decode_view(b)?) == b`
//! for every message `b` that is accepted.
//!
//! The values the fusion stage indexes arrays with or does geometry on are checked as well:
//! a part id must be a canonical part, a centre's detection must be one of the message's
//! detections, and coordinates must be finite (a NaN would poison k-d trees and boxes).
//!
//! # Versioning
//! The version is bumped whenever the layout changes (a field added to [`ViewResult`] or one of
//! its parts, or a new [`CameraNote`] kind: the encoder matches every kind exhaustively, so the
//! compiler points here). This build reads versions 1 and 2 (2 = 1 plus the soft-label
//! section) and writes 1 for views without soft labels; a node of any other version is refused
//! with [`WireError::UnsupportedVersion`], naming the version it sent.

use crate::calib::Rig;
use crate::cloud::{LabelledPoint, SoftLabel, SoftPoint, SOFT_TOP_K};
use crate::fuse::{PartCentre, PersonBox3, ViewBoxResult, ViewBoxes, ViewNote};
use crate::geom::Point3;
use crate::parse::PersonBox;
use crate::parts::NUM_PARTS;
use crate::pipeline::{CameraNote, CameraTimes, ViewResult};

/// The first four bytes of every view message.
pub const MAGIC: [u8; 4] = *b"BFVR";
/// The newest format version this build writes and reads: version 1 and the soft-label section
/// (flag bit 4). A view without soft labels is written as version 1, byte for byte as before,
/// so nodes of either version exchange such views.
pub const VERSION: u16 = 2;
/// The version of views without soft labels.
pub const VERSION_WITHOUT_SOFT: u16 = 1;

/// Flag bit: the message holds `timestamp_s`.
const FLAG_TIMESTAMP: u16 = 1 << 0;
/// Flag bit: the message holds the view boxes section.
const FLAG_BOXES: u16 = 1 << 1;
/// Flag bit: every point has the same `person` (a camera stage's points all have
/// `NO_PERSON`), sent once instead of per point.
const FLAG_PERSON_CONSTANT: u16 = 1 << 2;
/// Flag bit: every point has the same `camera` (a camera stage's points all have its own).
const FLAG_CAMERA_CONSTANT: u16 = 1 << 3;
/// Flag bit (version 2 only, and there always set): the soft-label section follows the points.
const FLAG_SOFT: u16 = 1 << 4;
const KNOWN_FLAGS: u16 = FLAG_TIMESTAMP | FLAG_BOXES | FLAG_PERSON_CONSTANT | FLAG_CAMERA_CONSTANT | FLAG_SOFT;
/// Bytes per point of the soft-label section: parts 3, probabilities 3, person, cos, edge.
pub const SOFT_POINT_BYTES: usize = 2 * SOFT_TOP_K + 3;

/// Bytes of the fixed part of the header (magic to n_notes, before camera_id).
const HEADER_BYTES: usize = 4 + 2 + 2 + 8 * 4 + 4 * 4;
/// Bytes per point in the point block with every column sent in full: p_world 12, rgb 3,
/// part 1, person 2, camera 1. A camera stage's view sends person and camera once (16 per point).
pub const POINT_BYTES: usize = 19;
const DETECTION_BYTES: usize = 20;
const TIMES_BYTES: usize = 32;
/// A box without centres or cameras: 9 f64 and two counts.
const BOX_MIN_BYTES: usize = 72 + 8;
const CENTRE_BYTES: usize = 1 + 24 + 16 + 8 + 1;
/// A view note with an empty message: camera index and the string's length.
const VIEW_NOTE_MIN_BYTES: usize = 1 + 4;
/// A note of a kind without fields is its kind byte alone.
const NOTE_MIN_BYTES: usize = 1;
/// Most cameras a box can list (they are `u8` camera indices).
const MAX_BOX_CAMERAS: usize = 256;

/// Bounds on what [`decode_view`] accepts. The defaults are generous for real cameras (a 4K
/// depth camera gives at most 8.3 M points; these rigs give 50–300 k) and keep one message
/// below a few hundred MB of memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Largest payload (bytes), checked first. Default 256 MiB.
    pub max_message_bytes: usize,
    /// Most points, and most depth pixels. Default 5 M (about 115 MB on the wire).
    pub max_points: usize,
    /// Most person detections. Default 256.
    pub max_detections: usize,
    /// Most single-view 3D boxes. Default 256.
    pub max_boxes: usize,
    /// Most part centres in one box. Default 4096.
    pub max_centres_per_box: usize,
    /// Most notes, and most view-box notes. Default 1024.
    pub max_notes: usize,
    /// Longest string (camera id, note text), in bytes. Default 64 KiB.
    pub max_string_bytes: usize,
}

impl DecodeLimits {
    pub const DEFAULT: DecodeLimits = DecodeLimits {
        max_message_bytes: 256 << 20,
        max_points: 5_000_000,
        max_detections: 256,
        max_boxes: 256,
        max_centres_per_box: 4096,
        max_notes: 1024,
        max_string_bytes: 64 << 10,
    };
}

impl Default for DecodeLimits {
    fn default() -> Self {
        DecodeLimits::DEFAULT
    }
}

/// Why a message was refused (or, for [`WireError::TooLargeToEncode`], could not be written).
/// Field names are the paths of the table in the module doc (`boxes.boxes[2].centres`).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("not a bodyfuse view message: starts with {found:02x?}, expected \"BFVR\"")]
    BadMagic { found: [u8; 4] },
    #[error("view message format version {found}; this build reads versions 1 to {supported}")]
    UnsupportedVersion { found: u16, supported: u16 },
    #[error("view message cut short in `{field}`: needs {needed} bytes, {available} left")]
    Truncated { field: String, needed: u64, available: u64 },
    #[error("`{field}` claims {claimed} entries, which need at least {needed} bytes; only {available} left")]
    CountExceedsPayload {
        field: String,
        claimed: u64,
        needed: u64,
        available: u64,
    },
    #[error("`{field}` is {claimed}, over the limit of {limit}")]
    OverLimit { field: String, claimed: u64, limit: u64 },
    #[error("{count} bytes after the end of the view message")]
    TrailingBytes { count: u64 },
    #[error("`{field}` is not valid UTF-8")]
    BadUtf8 { field: String },
    #[error("`{field}` has the value {value}, which is not allowed: {reason}")]
    BadValue { field: String, value: u64, reason: &'static str },
    #[error("`{field}` is not a finite number")]
    NotFinite { field: String },
    #[error("the view has {points} points and {soft} soft labels; soft labels are one per point or none")]
    SoftLength { points: u64, soft: u64 },
    #[error("`{field}` has {count} entries; the format holds at most {} (u32)", u32::MAX)]
    TooLargeToEncode { field: &'static str, count: u64 },
    #[error("view from camera {camera_index} `{camera_id}`, which the rig does not have (rig cameras: {rig_cameras})")]
    UnknownCamera {
        camera_index: u64,
        camera_id: String,
        rig_cameras: String,
    },
    #[error("`{field}` is {value} in a view from camera {camera_index}")]
    WrongCamera { field: String, value: u64, camera_index: u64 },
}

// ---------------------------------------------------------------------------------------------
// Encoding

/// Encodes `view` (format version [`VERSION`], see the module doc).
///
/// # Panics
/// When a list or string of `view` has more than `u32::MAX` entries (4 G points, a 4 GiB
/// string), which a camera stage cannot make (its points are bounded by the depth image, itself
/// bounded by [`crate::limits::Limits::max_image_pixels`]). [`try_encode_view`] returns that
/// case as an error instead.
pub fn encode_view(view: &ViewResult) -> Vec<u8> {
    match try_encode_view(view) {
        Ok(b) => b,
        Err(e) => panic!("cannot encode view result: {e}"),
    }
}

/// [`encode_view`] returning the one thing that can go wrong (a count over `u32::MAX`) as
/// [`WireError::TooLargeToEncode`].
pub fn try_encode_view(view: &ViewResult) -> Result<Vec<u8>, WireError> {
    let n = count32("points", view.points.len())?;
    let m = count32("depth_pixels", view.depth_pixels.len())?;
    let d = count32("detections", view.detections.len())?;
    let k = count32("notes", view.notes.len())?;
    let has_soft = !view.soft.is_empty();
    if has_soft && view.soft.len() != view.points.len() {
        return Err(WireError::SoftLength {
            points: view.points.len() as u64,
            soft: view.soft.len() as u64,
        });
    }
    let mut w = Vec::with_capacity(encoded_len_estimate(view));
    w.extend_from_slice(&MAGIC);
    put_u16(&mut w, if has_soft { VERSION } else { VERSION_WITHOUT_SOFT });
    let mut flags = 0;
    if has_soft {
        flags |= FLAG_SOFT;
    }
    if view.timestamp_s.is_some() {
        flags |= FLAG_TIMESTAMP;
    }
    if view.boxes.is_some() {
        flags |= FLAG_BOXES;
    }
    // A column whose values are all the same is sent once (canonical: whenever it is so).
    let person_constant = constant_column(&view.points, |p| p.person);
    let camera_constant = constant_column(&view.points, |p| p.camera);
    if person_constant {
        flags |= FLAG_PERSON_CONSTANT;
    }
    if camera_constant {
        flags |= FLAG_CAMERA_CONSTANT;
    }
    put_u16(&mut w, flags);
    put_u64(&mut w, view.camera_index as u64);
    put_u64(&mut w, view.frame as u64);
    put_u64(&mut w, view.frame_index as u64);
    put_f64(&mut w, view.timestamp_s.unwrap_or(0.0));
    put_u32(&mut w, n);
    put_u32(&mut w, m);
    put_u32(&mut w, d);
    put_u32(&mut w, k);
    put_str(&mut w, "camera_id", &view.camera_id)?;

    // Point block, one array per field: each array is a tight loop over the points, and the
    // arrays of similar values (positions, then colours, …) compress well if a transport does.
    let pts = &view.points;
    for p in pts {
        for c in p.p_world {
            put_f32(&mut w, c);
        }
    }
    for p in pts {
        w.extend_from_slice(&p.rgb);
    }
    w.extend(pts.iter().map(|p| p.part));
    if person_constant {
        put_u16(&mut w, pts[0].person);
    } else {
        for p in pts {
            put_u16(&mut w, p.person);
        }
    }
    if camera_constant {
        w.push(pts[0].camera);
    } else {
        w.extend(pts.iter().map(|p| p.camera));
    }
    if has_soft {
        put_soft(&mut w, &view.soft);
    }
    for &px in &view.depth_pixels {
        put_u32(&mut w, px);
    }
    for det in &view.detections {
        for c in det.box_px {
            put_f32(&mut w, c);
        }
        put_f32(&mut w, det.score);
    }
    let t = &view.times;
    for x in [t.parse_ms, t.backproject_ms, t.boxes_ms, t.total_ms] {
        put_f64(&mut w, x);
    }
    if let Some(b) = &view.boxes {
        put_boxes(&mut w, b)?;
    }
    for note in &view.notes {
        put_note(&mut w, note)?;
    }
    Ok(w)
}

/// True when `points` is not empty and `f` is the same for all of them.
fn constant_column<T: PartialEq>(points: &[LabelledPoint], f: impl Fn(&LabelledPoint) -> T) -> bool {
    match points.first() {
        Some(first) => {
            let v = f(first);
            points.iter().all(|p| f(p) == v)
        }
        None => false,
    }
}

/// The buffer's initial capacity: the encoded size with every point column in full and notes
/// guessed at 16 bytes each (an upper bound for a camera stage's views, whose notes are few).
fn encoded_len_estimate(view: &ViewResult) -> usize {
    let boxes = view.boxes.as_ref().map_or(0, |b| {
        1 + 32
            + 4
            + b.boxes
                .boxes
                .iter()
                .map(|x| BOX_MIN_BYTES + CENTRE_BYTES * x.centres.len() + x.cameras.len())
                .sum::<usize>()
            + 4
            + b.notes.iter().map(|n| VIEW_NOTE_MIN_BYTES + n.message.len()).sum::<usize>()
    });
    HEADER_BYTES
        + 4
        + view.camera_id.len()
        + POINT_BYTES * view.points.len()
        + SOFT_POINT_BYTES * view.soft.len()
        + 4 * view.depth_pixels.len()
        + DETECTION_BYTES * view.detections.len()
        + TIMES_BYTES
        + boxes
        + view.notes.len() * 16
}

/// The soft-label section, one array per field like the point block.
fn put_soft(w: &mut Vec<u8>, soft: &[SoftPoint]) {
    for s in soft {
        w.extend_from_slice(&s.label.parts);
    }
    for s in soft {
        w.extend_from_slice(&s.label.probs_u8);
    }
    w.extend(soft.iter().map(|s| s.label.person_u8));
    w.extend(soft.iter().map(|s| s.cos_view_u8));
    w.extend(soft.iter().map(|s| s.edge_distance_px));
}

fn put_boxes(w: &mut Vec<u8>, b: &ViewBoxResult) -> Result<(), WireError> {
    let vb = &b.boxes;
    w.push(vb.camera_index);
    for c in [vb.contours, vb.without_detection, vb.without_depth, vb.outliers] {
        put_u64(w, c as u64);
    }
    put_u32(w, count32("boxes.boxes", vb.boxes.len())?);
    for x in &vb.boxes {
        for p in [&x.p_min, &x.p_max, &x.p_mean] {
            put_point3(w, p);
        }
        put_u32(w, count32("boxes.boxes[].centres", x.centres.len())?);
        put_u32(w, count32("boxes.boxes[].cameras", x.cameras.len())?);
        for c in &x.centres {
            w.push(c.part);
            put_point3(w, &c.p_world);
            put_f64(w, c.pixel[0]);
            put_f64(w, c.pixel[1]);
            put_u64(w, c.detection as u64);
            w.push(c.camera_index);
        }
        w.extend_from_slice(&x.cameras);
    }
    put_u32(w, count32("boxes.notes", b.notes.len())?);
    for n in &b.notes {
        w.push(n.camera_index);
        put_str(w, "boxes.notes[].message", &n.message)?;
    }
    Ok(())
}

/// A note: its kind byte, then its strings. The match is exhaustive on purpose: a new kind of
/// note does not compile until it has a kind byte here (and the format a new version).
fn put_note(w: &mut Vec<u8>, note: &CameraNote) -> Result<(), WireError> {
    const F: &str = "notes[].message";
    match note {
        CameraNote::Source { message } => {
            w.push(0);
            put_str(w, F, message)
        }
        CameraNote::NoColour { message } => {
            w.push(1);
            put_str(w, F, message)
        }
        CameraNote::NoDepth { message } => {
            w.push(2);
            put_str(w, F, message)
        }
        CameraNote::Parser { parser, message } => {
            w.push(3);
            put_str(w, "notes[].parser", parser)?;
            put_str(w, F, message)
        }
        CameraNote::Detector { detector, message } => {
            w.push(4);
            put_str(w, "notes[].detector", detector)?;
            put_str(w, F, message)
        }
        CameraNote::BackProjection { message } => {
            w.push(5);
            put_str(w, F, message)
        }
        CameraNote::NoValidDepth => {
            w.push(6);
            Ok(())
        }
        CameraNote::Boxes { message } => {
            w.push(7);
            put_str(w, F, message)
        }
        CameraNote::Fusion { message } => {
            w.push(8);
            put_str(w, F, message)
        }
    }
}

fn count32(field: &'static str, n: usize) -> Result<u32, WireError> {
    u32::try_from(n).map_err(|_| WireError::TooLargeToEncode { field, count: n as u64 })
}

fn put_u16(w: &mut Vec<u8>, x: u16) {
    w.extend_from_slice(&x.to_le_bytes());
}
fn put_u32(w: &mut Vec<u8>, x: u32) {
    w.extend_from_slice(&x.to_le_bytes());
}
fn put_u64(w: &mut Vec<u8>, x: u64) {
    w.extend_from_slice(&x.to_le_bytes());
}
fn put_f32(w: &mut Vec<u8>, x: f32) {
    w.extend_from_slice(&x.to_le_bytes());
}
fn put_f64(w: &mut Vec<u8>, x: f64) {
    w.extend_from_slice(&x.to_le_bytes());
}
fn put_point3(w: &mut Vec<u8>, p: &Point3) {
    for k in 0..3 {
        put_f64(w, p[k]);
    }
}
fn put_str(w: &mut Vec<u8>, field: &'static str, s: &str) -> Result<(), WireError> {
    put_u32(w, count32(field, s.len())?);
    w.extend_from_slice(s.as_bytes());
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Decoding

/// Decodes one view message (see the module doc), checking it against `limits`. The whole
/// payload must be one message: bytes after it are [`WireError::TrailingBytes`].
pub fn decode_view(bytes: &[u8], limits: &DecodeLimits) -> Result<ViewResult, WireError> {
    if bytes.len() > limits.max_message_bytes {
        return Err(WireError::OverLimit {
            field: "message bytes".into(),
            claimed: bytes.len() as u64,
            limit: limits.max_message_bytes as u64,
        });
    }
    let mut r = Reader { buf: bytes, pos: 0 };
    let magic = r.array::<4>("magic")?;
    if magic != MAGIC {
        return Err(WireError::BadMagic { found: magic });
    }
    let version = r.u16("version")?;
    if version != VERSION && version != VERSION_WITHOUT_SOFT {
        return Err(WireError::UnsupportedVersion {
            found: version,
            supported: VERSION,
        });
    }
    let flags = r.u16("flags")?;
    if flags & !KNOWN_FLAGS != 0 {
        return Err(WireError::BadValue {
            field: "flags".into(),
            value: flags as u64,
            reason: "unknown flag bits set",
        });
    }
    let has_soft = flags & FLAG_SOFT != 0;
    if has_soft != (version == VERSION) {
        return Err(WireError::BadValue {
            field: "flags".into(),
            value: flags as u64,
            reason: "bit 4 (soft labels) is set exactly in version 2 messages",
        });
    }
    let camera_index = r.usize("camera_index")?;
    let frame = r.usize("frame")?;
    let frame_index = r.usize("frame_index")?;
    let timestamp = r.f64("timestamp_s")?;
    let timestamp_s = if flags & FLAG_TIMESTAMP != 0 {
        finite("timestamp_s", timestamp)?;
        Some(timestamp)
    } else if timestamp.to_bits() != 0 {
        // One encoding per view: the bytes of an absent timestamp are zero, so that
        // `encode_view(&decode_view(b)?) == b` for every message accepted.
        return Err(WireError::BadValue {
            field: "timestamp_s".into(),
            value: timestamp.to_bits(),
            reason: "must be 0 when flag bit 0 (timestamp present) is clear",
        });
    } else {
        None
    };

    // The header's counts, each checked against its limit and — with everything that must
    // follow it at least — against the bytes left, before any block is read or allocated.
    let n = r.u32("n_points")? as usize;
    let m = r.u32("n_depth_pixels")? as usize;
    let d = r.u32("n_detections")? as usize;
    let k = r.u32("n_notes")? as usize;
    let person_constant = flags & FLAG_PERSON_CONSTANT != 0;
    let camera_constant = flags & FLAG_CAMERA_CONSTANT != 0;
    if (person_constant || camera_constant) && n == 0 {
        return Err(WireError::BadValue {
            field: "flags".into(),
            value: flags as u64,
            reason: "a constant point column in a view without points",
        });
    }
    if has_soft && n == 0 {
        return Err(WireError::BadValue {
            field: "flags".into(),
            value: flags as u64,
            reason: "soft labels in a view without points (such a view is version 1)",
        });
    }
    // A constant column costs its one value in total instead of its size per point.
    let point_bytes = POINT_BYTES - if person_constant { 2 } else { 0 } - if camera_constant { 1 } else { 0 }
        + if has_soft { SOFT_POINT_BYTES } else { 0 };
    let constant_bytes = if person_constant { 2 } else { 0 } + if camera_constant { 1 } else { 0 };
    let header_counts = [
        ("points", n, limits.max_points, point_bytes),
        ("depth_pixels", m, limits.max_points, 4),
        ("detections", d, limits.max_detections, DETECTION_BYTES),
        ("notes", k, limits.max_notes, NOTE_MIN_BYTES),
    ];
    // The camera id's length prefix and the times section follow the header whatever the counts.
    let mut needed: u64 = 4 + TIMES_BYTES as u64 + constant_bytes;
    for (field, claimed, limit, bytes_each) in header_counts {
        check_limit(field, claimed, limit)?;
        needed += claimed as u64 * bytes_each as u64;
        if needed > r.remaining() as u64 {
            return Err(WireError::CountExceedsPayload {
                field: field.into(),
                claimed: claimed as u64,
                needed,
                available: r.remaining() as u64,
            });
        }
    }
    let camera_id = r.string("camera_id", limits)?;

    let pos = r.take(n * 12, "points.p_world")?;
    let rgb = r.take(n * 3, "points.rgb")?;
    let part = r.take(n, "points.part")?;
    // A constant column's one value is read for every point (stride 0).
    let (person, person_stride) = if person_constant {
        (r.take(2, "points.person")?, 0)
    } else {
        (r.take(n * 2, "points.person")?, 2)
    };
    let (camera, camera_stride) = if camera_constant {
        (r.take(1, "points.camera")?, 0)
    } else {
        (r.take(n, "points.camera")?, 1)
    };
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        // In bounds: each block above holds exactly n entries (or the one constant value).
        let pos = &pos[12 * i..12 * i + 12];
        let rgb = &rgb[3 * i..3 * i + 3];
        let part = part[i];
        let person = &person[person_stride * i..person_stride * i + 2];
        let camera = camera[camera_stride * i];
        let p_world = [f32_at(pos, 0), f32_at(pos, 4), f32_at(pos, 8)];
        if !p_world.iter().all(|c| c.is_finite()) {
            return Err(WireError::NotFinite {
                field: format!("points.p_world[{i}]"),
            });
        }
        if part as usize >= NUM_PARTS {
            return Err(bad_part(format!("points.part[{i}]"), part));
        }
        points.push(LabelledPoint {
            p_world,
            rgb: [rgb[0], rgb[1], rgb[2]],
            part,
            person: u16::from_le_bytes([person[0], person[1]]),
            camera,
        });
    }

    // One encoding per view: a constant column sent in full is refused.
    if !person_constant && constant_column(&points, |p| p.person) {
        return Err(non_canonical("points.person", points[0].person as u64));
    }
    if !camera_constant && constant_column(&points, |p| p.camera) {
        return Err(non_canonical("points.camera", points[0].camera as u64));
    }

    let soft = if has_soft { read_soft(&mut r, n)? } else { Vec::new() };

    let depth_pixels = r
        .take(m * 4, "depth_pixels")?
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();

    let mut detections = Vec::with_capacity(d);
    for (i, c) in r.take(d * DETECTION_BYTES, "detections")?.chunks_exact(DETECTION_BYTES).enumerate() {
        let det = PersonBox {
            box_px: [f32_at(c, 0), f32_at(c, 4), f32_at(c, 8), f32_at(c, 12)],
            score: f32_at(c, 16),
        };
        if !(det.box_px.iter().all(|x| x.is_finite()) && det.score.is_finite()) {
            return Err(WireError::NotFinite {
                field: format!("detections[{i}]"),
            });
        }
        detections.push(det);
    }

    let times = CameraTimes {
        parse_ms: r.f64("times.parse_ms")?,
        backproject_ms: r.f64("times.backproject_ms")?,
        boxes_ms: r.f64("times.boxes_ms")?,
        total_ms: r.f64("times.total_ms")?,
    };

    let boxes = if flags & FLAG_BOXES != 0 {
        Some(read_boxes(&mut r, limits, d)?)
    } else {
        None
    };

    // Notes are pushed as they are decoded (no capacity from the count: a note's in-memory
    // size is far above its 1-byte minimum on the wire); the count is bounded by the limit.
    let mut notes = Vec::new();
    for i in 0..k {
        notes.push(read_note(&mut r, limits, i)?);
    }

    if r.remaining() != 0 {
        return Err(WireError::TrailingBytes {
            count: r.remaining() as u64,
        });
    }
    Ok(ViewResult {
        camera_index,
        camera_id,
        frame,
        frame_index,
        timestamp_s,
        points,
        depth_pixels,
        soft,
        detections,
        boxes,
        times,
        notes,
    })
}

/// The soft-label section of `n` points (its size was checked with the header's counts).
fn read_soft(r: &mut Reader, n: usize) -> Result<Vec<SoftPoint>, WireError> {
    let parts = r.take(n * SOFT_TOP_K, "soft.parts")?;
    let probs = r.take(n * SOFT_TOP_K, "soft.probs")?;
    let person = r.take(n, "soft.person")?;
    let cos = r.take(n, "soft.cos_view")?;
    let edge = r.take(n, "soft.edge_distance_px")?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut label = SoftLabel {
            person_u8: person[i],
            ..SoftLabel::default()
        };
        label.parts.copy_from_slice(&parts[SOFT_TOP_K * i..SOFT_TOP_K * (i + 1)]);
        label.probs_u8.copy_from_slice(&probs[SOFT_TOP_K * i..SOFT_TOP_K * (i + 1)]);
        if let Some(&p) = label.parts.iter().find(|p| **p as usize >= NUM_PARTS) {
            return Err(bad_part(format!("soft.parts[{i}]"), p));
        }
        out.push(SoftPoint {
            label,
            cos_view_u8: cos[i],
            edge_distance_px: edge[i],
        });
    }
    Ok(out)
}

fn read_boxes(r: &mut Reader, limits: &DecodeLimits, n_detections: usize) -> Result<ViewBoxResult, WireError> {
    let camera_index = r.u8("boxes.camera_index")?;
    let contours = r.usize("boxes.contours")?;
    let without_detection = r.usize("boxes.without_detection")?;
    let without_depth = r.usize("boxes.without_depth")?;
    let outliers = r.usize("boxes.outliers")?;
    // Each box is at least BOX_MIN_BYTES, and the notes' count (4 bytes) follows the boxes.
    let n_boxes = r.count("boxes.boxes", limits.max_boxes, BOX_MIN_BYTES, 4)?;
    let mut boxes = Vec::with_capacity(n_boxes);
    for b in 0..n_boxes {
        let p_min = r.point3(|| format!("boxes.boxes[{b}].p_min"))?;
        let p_max = r.point3(|| format!("boxes.boxes[{b}].p_max"))?;
        let p_mean = r.point3(|| format!("boxes.boxes[{b}].p_mean"))?;
        let n_centres = r.u32("boxes.boxes[].n_centres")? as usize;
        let n_cameras = r.u32("boxes.boxes[].n_cameras")? as usize;
        let block = r.block("boxes.boxes[].centres", n_centres, limits.max_centres_per_box, CENTRE_BYTES)?;
        let mut centres = Vec::with_capacity(n_centres);
        for (i, c) in block.chunks_exact(CENTRE_BYTES).enumerate() {
            let field = || format!("boxes.boxes[{b}].centres[{i}]");
            let part = c[0];
            if part as usize >= NUM_PARTS {
                return Err(bad_part(field() + ".part", part));
            }
            let p_world = Point3::new(f64_at(c, 1), f64_at(c, 9), f64_at(c, 17));
            let pixel = [f64_at(c, 25), f64_at(c, 33)];
            if !(p_world.iter().all(|x| x.is_finite()) && pixel.iter().all(|x| x.is_finite())) {
                return Err(WireError::NotFinite { field: field() });
            }
            let detection = u64_at(c, 41);
            // The fusion stage looks the centre's detection up in the view's detections.
            if detection >= n_detections as u64 {
                return Err(WireError::BadValue {
                    field: field() + ".detection",
                    value: detection,
                    reason: "not one of the message's detections",
                });
            }
            centres.push(PartCentre {
                part,
                p_world,
                pixel,
                detection: detection as usize,
                camera_index: c[49],
            });
        }
        let cameras = r.block("boxes.boxes[].cameras", n_cameras, MAX_BOX_CAMERAS, 1)?.to_vec();
        boxes.push(PersonBox3 {
            p_min,
            p_max,
            p_mean,
            centres,
            cameras,
        });
    }
    let n_notes = r.count("boxes.notes", limits.max_notes, VIEW_NOTE_MIN_BYTES, 0)?;
    let mut notes = Vec::with_capacity(n_notes);
    for _ in 0..n_notes {
        let camera_index = r.u8("boxes.notes[].camera_index")?;
        let message = r.string("boxes.notes[].message", limits)?;
        notes.push(ViewNote { camera_index, message });
    }
    Ok(ViewBoxResult {
        boxes: ViewBoxes {
            camera_index,
            boxes,
            contours,
            without_detection,
            without_depth,
            outliers,
        },
        notes,
    })
}

fn read_note(r: &mut Reader, limits: &DecodeLimits, i: usize) -> Result<CameraNote, WireError> {
    const F: &str = "notes[].message";
    let kind = r.u8("notes[].kind")?;
    Ok(match kind {
        0 => CameraNote::Source {
            message: r.string(F, limits)?,
        },
        1 => CameraNote::NoColour {
            message: r.string(F, limits)?,
        },
        2 => CameraNote::NoDepth {
            message: r.string(F, limits)?,
        },
        3 => CameraNote::Parser {
            parser: r.string("notes[].parser", limits)?,
            message: r.string(F, limits)?,
        },
        4 => CameraNote::Detector {
            detector: r.string("notes[].detector", limits)?,
            message: r.string(F, limits)?,
        },
        5 => CameraNote::BackProjection {
            message: r.string(F, limits)?,
        },
        6 => CameraNote::NoValidDepth,
        7 => CameraNote::Boxes {
            message: r.string(F, limits)?,
        },
        8 => CameraNote::Fusion {
            message: r.string(F, limits)?,
        },
        _ => {
            return Err(WireError::BadValue {
                field: format!("notes[{i}].kind"),
                value: kind as u64,
                reason: "unknown note kind",
            })
        }
    })
}

fn check_limit(field: &str, claimed: usize, limit: usize) -> Result<(), WireError> {
    if claimed > limit {
        return Err(WireError::OverLimit {
            field: field.into(),
            claimed: claimed as u64,
            limit: limit as u64,
        });
    }
    Ok(())
}

fn finite(field: &str, x: f64) -> Result<(), WireError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(WireError::NotFinite { field: field.into() })
    }
}

fn non_canonical(field: &str, value: u64) -> WireError {
    WireError::BadValue {
        field: field.into(),
        value,
        reason: "every point has this value: the column must be sent once (its constant flag)",
    }
}

fn bad_part(field: String, part: u8) -> WireError {
    WireError::BadValue {
        field,
        value: part as u64,
        reason: "not a canonical part id",
    }
}

// Fixed-offset reads inside a slice whose length the caller has already checked (`chunks_exact`
// of the right size), so the indexing cannot fail.
fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}
fn f64_at(b: &[u8], i: usize) -> f64 {
    f64::from_bits(u64_at(b, i))
}

/// A cursor over the payload; every read checks the bytes left first.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next `n` bytes, or [`WireError::Truncated`] naming `field`.
    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], WireError> {
        if n > self.remaining() {
            return Err(WireError::Truncated {
                field: field.into(),
                needed: n as u64,
                available: self.remaining() as u64,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, field: &str) -> Result<[u8; N], WireError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, field)?);
        Ok(a)
    }

    fn u8(&mut self, field: &str) -> Result<u8, WireError> {
        Ok(self.array::<1>(field)?[0])
    }
    fn u16(&mut self, field: &str) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }
    fn u32(&mut self, field: &str) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }
    fn u64(&mut self, field: &str) -> Result<u64, WireError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }
    fn f64(&mut self, field: &str) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(self.array(field)?))
    }

    /// A `u64` that must fit this platform's `usize`.
    fn usize(&mut self, field: &str) -> Result<usize, WireError> {
        let v = self.u64(field)?;
        usize::try_from(v).map_err(|_| WireError::BadValue {
            field: field.into(),
            value: v,
            reason: "does not fit this platform's usize",
        })
    }

    /// Three finite `f64`; `field` is made only on an error.
    fn point3(&mut self, field: impl Fn() -> String) -> Result<Point3, WireError> {
        let b = self.take(24, "boxes.boxes[] corner")?;
        let p = Point3::new(f64_at(b, 0), f64_at(b, 8), f64_at(b, 16));
        if !p.iter().all(|x| x.is_finite()) {
            return Err(WireError::NotFinite { field: field() });
        }
        Ok(p)
    }

    /// A `u32` count of entries at least `min_bytes` each and followed by at least `after`
    /// bytes, checked against `limit` and against the bytes left.
    fn count(&mut self, field: &str, limit: usize, min_bytes: usize, after: usize) -> Result<usize, WireError> {
        let n = self.u32(field)? as usize;
        check_limit(field, n, limit)?;
        let needed = n as u64 * min_bytes as u64 + after as u64;
        if needed > self.remaining() as u64 {
            return Err(WireError::CountExceedsPayload {
                field: field.into(),
                claimed: n as u64,
                needed,
                available: self.remaining() as u64,
            });
        }
        Ok(n)
    }

    /// The next `n` entries of `bytes_each` bytes, `n` checked against `limit` and the bytes
    /// left (as [`Reader::count`], for a count read earlier).
    fn block(&mut self, field: &str, n: usize, limit: usize, bytes_each: usize) -> Result<&'a [u8], WireError> {
        check_limit(field, n, limit)?;
        let needed = n as u64 * bytes_each as u64;
        if needed > self.remaining() as u64 {
            return Err(WireError::CountExceedsPayload {
                field: field.into(),
                claimed: n as u64,
                needed,
                available: self.remaining() as u64,
            });
        }
        self.take(n * bytes_each, field)
    }

    /// A length-prefixed UTF-8 string of at most `limits.max_string_bytes`.
    fn string(&mut self, field: &str, limits: &DecodeLimits) -> Result<String, WireError> {
        let len = self.u32(field)? as usize;
        check_limit(field, len, limits.max_string_bytes)?;
        let b = self.take(len, field)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(s.to_owned()),
            Err(_) => Err(WireError::BadUtf8 { field: field.into() }),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The rig check

/// Checks that a decoded view comes from a camera of `rig`: its index is in the rig, its id is
/// that camera's, and the camera index stored in its points and boxes is its own (the fusion
/// stage attributes points and notes by them). Views of unknown cameras are refused as
/// [`WireError::UnknownCamera`], so the caller can count them per sender.
pub fn check_against_rig(view: &ViewResult, rig: &Rig) -> Result<(), WireError> {
    let known = rig.cameras.get(view.camera_index).is_some_and(|c| c.id == view.camera_id);
    if !known {
        return Err(WireError::UnknownCamera {
            camera_index: view.camera_index as u64,
            camera_id: view.camera_id.clone(),
            rig_cameras: rig.cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", "),
        });
    }
    // The camera stage stores the index as a u8 (saturating); a rig has at most 256 cameras.
    let own = view.camera_index.min(u8::MAX as usize) as u8;
    let wrong = |field: String, value: u8| WireError::WrongCamera {
        field,
        value: value as u64,
        camera_index: view.camera_index as u64,
    };
    if let Some(i) = view.points.iter().position(|p| p.camera != own) {
        return Err(wrong(format!("points.camera[{i}]"), view.points[i].camera));
    }
    if let Some(b) = &view.boxes {
        if b.boxes.camera_index != own {
            return Err(wrong("boxes.camera_index".into(), b.boxes.camera_index));
        }
        for (j, x) in b.boxes.boxes.iter().enumerate() {
            if let Some(i) = x.centres.iter().position(|c| c.camera_index != own) {
                return Err(wrong(
                    format!("boxes.boxes[{j}].centres[{i}].camera_index"),
                    x.centres[i].camera_index,
                ));
            }
        }
    }
    Ok(())
}
