//! The messages bodyfuse nodes exchange besides the view result itself ([`crate::wire`]):
//! the stamp attached to every view message, the per-person message the fusion node publishes,
//! and the RGB-D frame message a capture program publishes for a camera node
//! (`--source zenoh`).
//!
//! # Stamp (the attachment of a view message), version 1: 32 bytes, little-endian
//!
//! | Bytes | Field | Type | Notes |
//! |---|---|---|---|
//! | 4 | magic | `b"BFST"` | |
//! | 2 | version | `u16` | `1` |
//! | 2 | reserved | `u16` | `0` |
//! | 8 | seq | `u64` | the camera node's message count (0, 1, …): gaps are messages lost on the way |
//! | 8 | capture_unix_ns | `u64` | when the node took the frame (Unix time, ns) |
//! | 8 | sent_unix_ns | `u64` | when the node published the view result |
//!
//! # RGB-D frame (`bodyfuse/<site>/cam/<id>/rgbd`), version 1, little-endian
//!
//! | Bytes | Field | Type | Notes |
//! |---|---|---|---|
//! | 4 | magic | `b"BFRD"` | |
//! | 2 | version | `u16` | `1` |
//! | 2 | reserved | `u16` | `0` |
//! | 8 | frame_index | `u64` | the capture program's frame count |
//! | 8 | timestamp_s | `f64` | capture time (any clock shared by the rig's capture programs) |
//! | 4 + C | color | `u32` length + bytes | PNG or JPEG, 8-bit colour |
//! | 4 + D | depth | `u32` length + bytes | 16-bit PNG in the rig camera's `depth_units_per_m` |

use serde::Serialize;
use std::time::{SystemTime, UNIX_EPOCH};

/// Why a stamp or an RGB-D frame message was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MessageError {
    #[error("{what}: {len} bytes, expected {expected}")]
    Length { what: &'static str, len: usize, expected: String },
    #[error("{what}: bad magic (not a bodyfuse {what})")]
    BadMagic { what: &'static str },
    #[error("{what}: version {version}, this node reads version 1")]
    UnsupportedVersion { what: &'static str, version: u16 },
    #[error("{what}: field `{field}`: {message}")]
    Field {
        what: &'static str,
        field: &'static str,
        message: String,
    },
}

/// Unix time now in nanoseconds.
pub fn unix_ns_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The attachment of a view message (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Stamp {
    pub seq: u64,
    pub capture_unix_ns: u64,
    pub sent_unix_ns: u64,
}

const STAMP_MAGIC: &[u8; 4] = b"BFST";
const STAMP_LEN: usize = 32;

impl Stamp {
    pub fn encode(&self) -> [u8; STAMP_LEN] {
        let mut b = [0u8; STAMP_LEN];
        b[..4].copy_from_slice(STAMP_MAGIC);
        b[4..6].copy_from_slice(&1u16.to_le_bytes());
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.capture_unix_ns.to_le_bytes());
        b[24..32].copy_from_slice(&self.sent_unix_ns.to_le_bytes());
        b
    }

    pub fn decode(b: &[u8]) -> Result<Stamp, MessageError> {
        const WHAT: &str = "stamp";
        if b.len() != STAMP_LEN {
            return Err(MessageError::Length {
                what: WHAT,
                len: b.len(),
                expected: STAMP_LEN.to_string(),
            });
        }
        if &b[..4] != STAMP_MAGIC {
            return Err(MessageError::BadMagic { what: WHAT });
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != 1 {
            return Err(MessageError::UnsupportedVersion { what: WHAT, version });
        }
        let u64_at = |k: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[k..k + 8]);
            u64::from_le_bytes(w)
        };
        Ok(Stamp {
            seq: u64_at(8),
            capture_unix_ns: u64_at(16),
            sent_unix_ns: u64_at(24),
        })
    }
}

/// One RGB-D frame from a capture program (see the module doc); the images stay encoded.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    pub frame_index: u64,
    pub timestamp_s: f64,
    pub color: Vec<u8>,
    pub depth: Vec<u8>,
}

const RGBD_MAGIC: &[u8; 4] = b"BFRD";

impl RgbdFrame {
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(32 + self.color.len() + self.depth.len());
        b.extend_from_slice(RGBD_MAGIC);
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        b.extend_from_slice(&self.frame_index.to_le_bytes());
        b.extend_from_slice(&self.timestamp_s.to_le_bytes());
        for part in [&self.color, &self.depth] {
            b.extend_from_slice(&(part.len() as u32).to_le_bytes());
            b.extend_from_slice(part);
        }
        b
    }

    /// Decodes a frame message; the images are checked when they are decoded.
    pub fn decode(b: &[u8]) -> Result<RgbdFrame, MessageError> {
        const WHAT: &str = "RGB-D frame";
        let short = |need: usize| MessageError::Length {
            what: WHAT,
            len: b.len(),
            expected: format!("at least {need}"),
        };
        if b.len() < 28 {
            return Err(short(28));
        }
        if &b[..4] != RGBD_MAGIC {
            return Err(MessageError::BadMagic { what: WHAT });
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != 1 {
            return Err(MessageError::UnsupportedVersion { what: WHAT, version });
        }
        let mut w = [0u8; 8];
        w.copy_from_slice(&b[8..16]);
        let frame_index = u64::from_le_bytes(w);
        w.copy_from_slice(&b[16..24]);
        let timestamp_s = f64::from_le_bytes(w);
        if !timestamp_s.is_finite() {
            return Err(MessageError::Field {
                what: WHAT,
                field: "timestamp_s",
                message: "not finite".into(),
            });
        }
        let mut at = 24;
        let mut take = |field: &'static str| -> Result<Vec<u8>, MessageError> {
            let len_end = at + 4;
            let lb = b.get(at..len_end).ok_or_else(|| short(len_end))?;
            let len = u32::from_le_bytes([lb[0], lb[1], lb[2], lb[3]]) as usize;
            let end = len_end
                .checked_add(len)
                .filter(|&e| e <= b.len())
                .ok_or_else(|| MessageError::Field {
                    what: WHAT,
                    field,
                    message: format!("says {len} bytes, {} left", b.len() - len_end),
                })?;
            at = end;
            Ok(b[len_end..end].to_vec())
        };
        let color = take("color")?;
        let depth = take("depth")?;
        if at != b.len() {
            return Err(MessageError::Length {
                what: WHAT,
                len: b.len(),
                expected: format!("{at} (its sections)"),
            });
        }
        Ok(RgbdFrame {
            frame_index,
            timestamp_s,
            color,
            depth,
        })
    }
}
