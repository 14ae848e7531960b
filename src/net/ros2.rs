//! ROS 2 camera data without a ROS install: the CDR encoding of `sensor_msgs/msg/Image` and
//! `sensor_msgs/msg/CameraInfo` (what `rmw_zenoh`, `zenoh-bridge-ros2dds` and ROS 2 bags carry),
//! the two Zenoh key layouts of ROS 2 topics, the conversion of image messages into bodyfuse's
//! images, and the topic mapping file (per rig camera: colour, depth and camera-info topics).
//!
//! Plain Rust, no networking. CDR (OMG XCDR1 as ROS 2 writes it): a 4-byte encapsulation header
//! (`00 01` little-endian, `00 00` big-endian, then 2 option bytes), then the fields in order,
//! each primitive aligned to its own size relative to the end of the header; strings are a
//! `u32` length including the terminating NUL, then the bytes; sequences a `u32` count, then
//! the elements.
//!
//! Accepted encodings: colour `rgb8`, `bgr8`, `rgba8`, `bgra8`; depth `16UC1` / `mono16`
//! (millimetres, REP 118) and `32FC1` (metres; NaN, ±∞ and ≤ 0 are "no return").

use crate::image::{DepthImage, Image, RgbImage};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Why a ROS 2 message could not be read.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RosError {
    #[error("{msg}: cut short reading `{field}` (needs {needed} bytes at offset {offset}, message has {len})")]
    Truncated {
        msg: &'static str,
        field: &'static str,
        needed: usize,
        offset: usize,
        len: usize,
    },
    #[error("{msg}: encapsulation header {found:02x?} is not CDR (00 00 or 00 01)")]
    Encapsulation { msg: &'static str, found: [u8; 2] },
    #[error("{msg}: field `{field}`: {message}")]
    Field {
        msg: &'static str,
        field: &'static str,
        message: String,
    },
}

/// A ROS 2 time stamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RosTime {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosTime {
    pub fn seconds(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `sensor_msgs/msg/Image`, its pixels borrowed from the message.
#[derive(Debug, PartialEq)]
pub struct RosImage<'a> {
    pub stamp: RosTime,
    pub frame_id: String,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

/// `sensor_msgs/msg/CameraInfo` (the fields bodyfuse checks).
#[derive(Debug, PartialEq, Clone)]
pub struct RosCameraInfo {
    pub stamp: RosTime,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// Row-major 3×3 intrinsic matrix.
    pub k: [f64; 9],
}

struct Cdr<'a> {
    msg: &'static str,
    b: &'a [u8],
    /// Offset in `b` (the header's 4 bytes included); alignment is relative to offset 4.
    at: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(msg: &'static str, b: &'a [u8]) -> Result<Cdr<'a>, RosError> {
        if b.len() < 4 {
            return Err(RosError::Truncated {
                msg,
                field: "encapsulation",
                needed: 4,
                offset: 0,
                len: b.len(),
            });
        }
        let little = match [b[0], b[1]] {
            [0, 1] => true,
            [0, 0] => false,
            found => return Err(RosError::Encapsulation { msg, found }),
        };
        Ok(Cdr { msg, b, at: 4, little })
    }

    fn take(&mut self, field: &'static str, n: usize, align: usize) -> Result<&'a [u8], RosError> {
        let rel = self.at - 4;
        let pad = (align - rel % align) % align;
        let start = self.at + pad;
        let end = start.checked_add(n).filter(|&e| e <= self.b.len()).ok_or(RosError::Truncated {
            msg: self.msg,
            field,
            needed: n,
            offset: start,
            len: self.b.len(),
        })?;
        self.at = end;
        Ok(&self.b[start..end])
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, RosError> {
        Ok(self.take(field, 1, 1)?[0])
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, RosError> {
        let s = self.take(field, 4, 4)?;
        let a = [s[0], s[1], s[2], s[3]];
        Ok(if self.little {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    fn i32(&mut self, field: &'static str) -> Result<i32, RosError> {
        Ok(self.u32(field)? as i32)
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, RosError> {
        let s = self.take(field, 8, 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(if self.little {
            f64::from_le_bytes(a)
        } else {
            f64::from_be_bytes(a)
        })
    }

    fn string(&mut self, field: &'static str) -> Result<String, RosError> {
        let n = self.u32(field)? as usize;
        let s = self.take(field, n, 1)?;
        let s = s.strip_suffix(&[0]).unwrap_or(s);
        String::from_utf8(s.to_vec()).map_err(|_| RosError::Field {
            msg: self.msg,
            field,
            message: "not UTF-8".into(),
        })
    }

    /// A `u8[]` sequence, borrowed.
    fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], RosError> {
        let n = self.u32(field)? as usize;
        self.take(field, n, 1)
    }

    fn f64_seq(&mut self, field: &'static str, max: usize) -> Result<Vec<f64>, RosError> {
        let n = self.u32(field)? as usize;
        if n > max {
            return Err(RosError::Field {
                msg: self.msg,
                field,
                message: format!("{n} entries, at most {max} expected"),
            });
        }
        (0..n).map(|_| self.f64(field)).collect()
    }

    fn header(&mut self) -> Result<(RosTime, String), RosError> {
        let sec = self.i32("header.stamp.sec")?;
        let nanosec = self.u32("header.stamp.nanosec")?;
        let frame_id = self.string("header.frame_id")?;
        Ok((RosTime { sec, nanosec }, frame_id))
    }
}

/// Decodes a CDR `sensor_msgs/msg/Image`.
pub fn decode_image(b: &[u8]) -> Result<RosImage<'_>, RosError> {
    const MSG: &str = "sensor_msgs/msg/Image";
    let mut c = Cdr::new(MSG, b)?;
    let (stamp, frame_id) = c.header()?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let encoding = c.string("encoding")?;
    let is_bigendian = c.u8("is_bigendian")? != 0;
    let step = c.u32("step")?;
    let data = c.bytes("data")?;
    Ok(RosImage {
        stamp,
        frame_id,
        height,
        width,
        encoding,
        is_bigendian,
        step,
        data,
    })
}

/// The stamp of a CDR `sensor_msgs/msg/Image` or `CameraInfo` (its header comes first), without
/// decoding the rest.
pub fn decode_stamp(b: &[u8]) -> Result<RosTime, RosError> {
    let mut c = Cdr::new("std_msgs/msg/Header", b)?;
    Ok(RosTime {
        sec: c.i32("header.stamp.sec")?,
        nanosec: c.u32("header.stamp.nanosec")?,
    })
}

/// Decodes a CDR `sensor_msgs/msg/CameraInfo` (up to its `k` matrix).
pub fn decode_camera_info(b: &[u8]) -> Result<RosCameraInfo, RosError> {
    const MSG: &str = "sensor_msgs/msg/CameraInfo";
    let mut c = Cdr::new(MSG, b)?;
    let (stamp, _) = c.header()?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let distortion_model = c.string("distortion_model")?;
    let d = c.f64_seq("d", 64)?;
    let mut k = [0.0; 9];
    for v in &mut k {
        *v = c.f64("k")?;
    }
    Ok(RosCameraInfo {
        stamp,
        height,
        width,
        distortion_model,
        d,
        k,
    })
}

/// Takes the newest colour/depth pair of one camera whose stamps differ by at most
/// `tolerance_s` out of the two queues (stamp, message; oldest first), together with every older
/// message, which can no longer pair with a newer one. None when no pair is within tolerance.
pub fn take_newest_pair<T>(color: &mut Vec<(f64, T)>, depth: &mut Vec<(f64, T)>, tolerance_s: f64) -> Option<((f64, T), (f64, T))> {
    let (ci, di) = color
        .iter()
        .enumerate()
        .rev()
        .find_map(|(ci, c)| depth.iter().rposition(|d| (d.0 - c.0).abs() <= tolerance_s).map(|di| (ci, di)))?;
    let c = color.drain(..=ci).last()?;
    let d = depth.drain(..=di).last()?;
    Some((c, d))
}

/// What an image message must be to be a view of a rig camera.
#[derive(Clone, Copy, Debug)]
pub struct ImageCheck<'a> {
    pub topic: &'a str,
    pub width: u32,
    pub height: u32,
}

fn field_err(field: &'static str, message: String) -> RosError {
    RosError::Field {
        msg: "sensor_msgs/msg/Image",
        field,
        message,
    }
}

/// The rows of `img` as slices of `row_bytes` bytes, after checking sizes against `want`.
fn rows<'a>(img: &RosImage<'a>, want: &ImageCheck, bytes_per_px: usize) -> Result<Vec<&'a [u8]>, RosError> {
    if img.width != want.width || img.height != want.height {
        return Err(field_err(
            "width/height",
            format!(
                "{}×{} on {}, the rig camera is {}×{}",
                img.width, img.height, want.topic, want.width, want.height
            ),
        ));
    }
    let row_bytes = img.width as usize * bytes_per_px;
    let step = img.step as usize;
    if step < row_bytes {
        return Err(field_err("step", format!("{step} bytes per row, {row_bytes} needed")));
    }
    let need = step * (img.height as usize).saturating_sub(1) + row_bytes;
    if img.data.len() < need {
        return Err(field_err(
            "data",
            format!(
                "{} bytes, {need} needed for {}×{} at step {step}",
                img.data.len(),
                img.width,
                img.height
            ),
        ));
    }
    Ok((0..img.height as usize)
        .map(|r| &img.data[r * step..r * step + row_bytes])
        .collect())
}

/// A colour image message as an RGB image.
pub fn to_rgb(img: &RosImage, want: &ImageCheck) -> Result<RgbImage, RosError> {
    let (bpp, order): (usize, [usize; 3]) = match img.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        e => {
            return Err(field_err(
                "encoding",
                format!("`{e}` on {}: colour must be rgb8, bgr8, rgba8 or bgra8", want.topic),
            ))
        }
    };
    let mut data = Vec::with_capacity(img.width as usize * img.height as usize * 3);
    for row in rows(img, want, bpp)? {
        for px in row.chunks_exact(bpp) {
            data.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    Image::from_vec(img.width, img.height, 3, data).ok_or_else(|| field_err("data", "size mismatch".into()))
}

/// A depth image message as bodyfuse depth in `depth_units_per_m` units per metre.
pub fn to_depth(img: &RosImage, want: &ImageCheck, depth_units_per_m: f64) -> Result<DepthImage, RosError> {
    let to_units = |m: f64| -> u16 {
        if m.is_finite() && m > 0.0 {
            (m * depth_units_per_m).round().clamp(0.0, u16::MAX as f64) as u16
        } else {
            0
        }
    };
    let mut data = Vec::with_capacity(img.width as usize * img.height as usize);
    match img.encoding.as_str() {
        "16UC1" | "mono16" => {
            let same_units = (depth_units_per_m - 1000.0).abs() < 1e-9;
            for row in rows(img, want, 2)? {
                for px in row.chunks_exact(2) {
                    let mm = if img.is_bigendian {
                        u16::from_be_bytes([px[0], px[1]])
                    } else {
                        u16::from_le_bytes([px[0], px[1]])
                    };
                    data.push(if same_units { mm } else { to_units(mm as f64 / 1000.0) });
                }
            }
        }
        "32FC1" => {
            for row in rows(img, want, 4)? {
                for px in row.chunks_exact(4) {
                    let a = [px[0], px[1], px[2], px[3]];
                    let m = if img.is_bigendian {
                        f32::from_be_bytes(a)
                    } else {
                        f32::from_le_bytes(a)
                    };
                    data.push(to_units(m as f64));
                }
            }
        }
        e => {
            return Err(field_err(
                "encoding",
                format!("`{e}` on {}: depth must be 16UC1 (mm) or 32FC1 (m)", want.topic),
            ))
        }
    }
    Image::from_vec(img.width, img.height, 1, data).ok_or_else(|| field_err("data", "size mismatch".into()))
}

/// How ROS 2 topics appear as Zenoh keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KeyLayout {
    /// `rmw_zenoh`: `<domain_id>/<topic>/<type>/<type hash>`.
    #[default]
    RmwZenoh,
    /// `zenoh-bridge-ros2dds`: `<topic>` (the bridge's namespace, if any, is part of the topic).
    Bridge,
}

/// The Zenoh key expression to subscribe to for `topic` (a leading `/` is dropped).
pub fn topic_key(layout: KeyLayout, domain_id: u32, topic: &str) -> String {
    let t = topic.trim_start_matches('/');
    match layout {
        KeyLayout::RmwZenoh => format!("{domain_id}/{t}/*/*"),
        KeyLayout::Bridge => t.to_owned(),
    }
}

/// One rig camera's topics.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraTopics {
    /// `sensor_msgs/msg/Image` colour topic.
    pub color: String,
    /// `sensor_msgs/msg/Image` depth topic, registered to the colour camera or in the rig's
    /// depth camera.
    pub depth: String,
    /// `sensor_msgs/msg/CameraInfo` of the colour camera (checked against the rig; optional).
    #[serde(default)]
    pub camera_info: Option<String>,
}

/// The topic mapping file (`--topics mapping.yaml`):
///
/// ```yaml
/// rig: rig.yaml                 # the rig (intrinsics, extrinsics), relative to this file
/// sync_tolerance_s: 0.010       # colour/depth of one camera, and cameras of one frame set
/// layout: rmw_zenoh             # live topics: rmw_zenoh (default) or bridge
/// domain_id: 0                  # ROS_DOMAIN_ID, for rmw_zenoh
/// cameras:                      # one entry per rig camera id
///   cam0: { color: /cam0/color/image_raw, depth: /cam0/depth/image_raw, camera_info: /cam0/color/camera_info }
/// ```
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TopicMap {
    #[serde(default)]
    pub rig: Option<PathBuf>,
    #[serde(default = "default_tolerance")]
    pub sync_tolerance_s: f64,
    #[serde(default)]
    pub layout: KeyLayout,
    #[serde(default)]
    pub domain_id: u32,
    pub cameras: BTreeMap<String, CameraTopics>,
}

fn default_tolerance() -> f64 {
    0.010
}

impl TopicMap {
    /// Reads and checks a mapping file; `rig` becomes a path relative to the working directory.
    pub fn load(path: &Path) -> Result<TopicMap, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut m: TopicMap = serde_norway::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if !(m.sync_tolerance_s.is_finite() && m.sync_tolerance_s >= 0.0) {
            return Err(format!(
                "{}: sync_tolerance_s must be ≥ 0, got {}",
                path.display(),
                m.sync_tolerance_s
            ));
        }
        if m.cameras.is_empty() {
            return Err(format!("{}: `cameras` names no camera", path.display()));
        }
        if let Some(r) = &m.rig {
            if r.is_relative() {
                m.rig = Some(path.parent().unwrap_or(Path::new(".")).join(r));
            }
        }
        Ok(m)
    }

    /// Checks that every mapped camera is a rig camera; returns the rig indices in map order.
    pub fn check_against(&self, rig: &crate::calib::Rig) -> Result<Vec<(usize, &CameraTopics)>, String> {
        self.cameras
            .iter()
            .map(|(id, t)| match rig.cameras.iter().position(|c| &c.id == id) {
                Some(i) => Ok((i, t)),
                None => Err(format!(
                    "topic mapping names camera `{id}`, which the rig does not have (rig cameras: {})",
                    rig.cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
                )),
            })
            .collect()
    }
}

/// Differences between a CameraInfo and the rig camera's colour intrinsics worth a warning.
pub fn camera_info_mismatch(info: &RosCameraInfo, cam: &crate::calib::RgbdCamera) -> Option<String> {
    let c = &cam.color;
    let (fx, fy, cx, cy) = (info.k[0], info.k[4], info.k[2], info.k[5]);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-9);
    if info.width != c.width || info.height != c.height {
        return Some(format!(
            "camera_info is {}×{}, the rig's colour camera {}×{}",
            info.width, info.height, c.width, c.height
        ));
    }
    if rel(fx, c.fx) > 0.01 || rel(fy, c.fy) > 0.01 || (cx - c.cx).abs() > 2.0 || (cy - c.cy).abs() > 2.0 {
        return Some(format!(
            "camera_info K (fx {fx:.1}, fy {fy:.1}, cx {cx:.1}, cy {cy:.1}) differs from the rig's (fx {:.1}, fy {:.1}, cx {:.1}, cy {:.1})",
            c.fx, c.fy, c.cx, c.cy
        ));
    }
    None
}
