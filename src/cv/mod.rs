//! OpenCV adapter: image file I/O and contours. The only module (with `calib` importers that
//! need none) that touches `opencv` types; everything it returns is a plain [`crate::image`] type.
//!
//! Image files are PNG or JPEG. Before any pixel is decoded, the header's size is checked against
//! [`Limits`] (an image bomb is refused for the cost of reading its file) and the file must be
//! complete (PNG `IEND`, JPEG end-of-image marker): the decoders only warn on truncated files.

use crate::image::{DepthImage, Image, LabelImage, RgbImage};
use crate::limits::Limits;
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, MatTraitManual, Scalar, Vector, CV_16UC1, CV_8UC1, CV_8UC3};
use opencv::imgcodecs;
use opencv::imgproc;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("{path}: cannot read image (missing, unreadable or not an image)")]
    Unreadable { path: PathBuf },
    #[error("{path}: expected {expected}, found {found}")]
    WrongType {
        path: PathBuf,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: cannot write image: {message}")]
    Write { path: PathBuf, message: String },
    #[error("{path}: {width}x{height} image is over the limit of {max_pixels} pixels ({max_side_px} per side); not decoded")]
    TooLarge {
        path: PathBuf,
        width: u64,
        height: u64,
        max_pixels: u64,
        max_side_px: u32,
    },
    #[error("{path}: truncated {format} ({message})")]
    Truncated {
        path: PathBuf,
        format: &'static str,
        message: String,
    },
    #[error("{path}: not a PNG or JPEG image: {message}")]
    NotAnImage { path: PathBuf, message: String },
    #[error("opencv: {0}")]
    OpenCv(String),
}

/// Image container formats the adapter decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Png,
    Jpeg,
}

impl ImageFormat {
    fn name(self) -> &'static str {
        match self {
            ImageFormat::Png => "PNG",
            ImageFormat::Jpeg => "JPEG",
        }
    }
}

/// What an image file's header says, read without decoding any pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageHeader {
    pub format: ImageFormat,
    pub width: u32,
    pub height: u32,
}

/// Reads the format and dimensions from PNG (IHDR) or JPEG (the first SOFn frame header)
/// bytes, and checks that the data is complete: a PNG must end with its IEND chunk and a JPEG
/// with its end-of-image marker (trailing zero padding allowed). Decoders only warn on truncated
/// files and return partly grey images, so that check is made here.
pub fn image_header(bytes: &[u8]) -> Result<ImageHeader, String> {
    const PNG_SIG: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    if bytes.starts_with(&PNG_SIG) {
        if bytes.len() < 24 || &bytes[12..16] != b"IHDR" {
            return Err("truncated: no IHDR chunk".into());
        }
        let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
        let (width, height) = (be(16), be(20));
        const IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
        if !bytes.ends_with(&IEND) {
            return Err("truncated: the file does not end with the IEND chunk".into());
        }
        return Ok(ImageHeader {
            format: ImageFormat::Png,
            width,
            height,
        });
    }
    if bytes.starts_with(&[0xff, 0xd8]) {
        let mut k = 2;
        let dims = loop {
            // Markers: 0xFF (fill 0xFF bytes) then the marker code.
            while k < bytes.len() && bytes[k] != 0xff {
                k += 1;
            }
            while k < bytes.len() && bytes[k] == 0xff {
                k += 1;
            }
            let Some(&m) = bytes.get(k) else {
                return Err("truncated: no frame header (SOF marker)".into());
            };
            k += 1;
            match m {
                0x01 | 0xd0..=0xd7 => continue,
                0xd9 | 0xda => return Err("no frame header (SOF marker) before the image data".into()),
                _ => {}
            }
            let Some(seg) = bytes.get(k..k + 2) else {
                return Err("truncated inside a marker segment".into());
            };
            let len = u16::from_be_bytes([seg[0], seg[1]]) as usize;
            if len < 2 {
                return Err(format!("marker 0x{m:02X} has a bad length {len}"));
            }
            if matches!(m, 0xc0..=0xcf) && !matches!(m, 0xc4 | 0xc8 | 0xcc) {
                let Some(f) = bytes.get(k + 2..k + 7) else {
                    return Err("truncated inside the frame header".into());
                };
                break (u16::from_be_bytes([f[3], f[4]]) as u32, u16::from_be_bytes([f[1], f[2]]) as u32);
            }
            k += len;
        };
        let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
        if end < 4 || bytes[end - 2..end] != [0xff, 0xd9] {
            return Err("truncated: the file does not end with the end-of-image marker (FFD9)".into());
        }
        return Ok(ImageHeader {
            format: ImageFormat::Jpeg,
            width: dims.0,
            height: dims.1,
        });
    }
    Err("unknown signature".into())
}

/// Checks an encoded image against the limits from its header alone; returns the header.
pub fn check_encoded(path: &Path, bytes: &[u8], limits: &Limits) -> Result<ImageHeader, ImageError> {
    let h = image_header(bytes).map_err(|message| match message.strip_prefix("truncated: ") {
        Some(m) => ImageError::Truncated {
            path: path.to_owned(),
            format: if bytes.starts_with(&[0xff, 0xd8]) { "JPEG" } else { "PNG" },
            message: m.to_string(),
        },
        None => ImageError::NotAnImage {
            path: path.to_owned(),
            message,
        },
    })?;
    let (w, h_px) = (h.width as u64, h.height as u64);
    if w == 0 || h_px == 0 {
        return Err(ImageError::NotAnImage {
            path: path.to_owned(),
            message: format!("{} header gives a {w}x{h_px} image", h.format.name()),
        });
    }
    if w * h_px > limits.max_image_pixels || h.width > limits.max_image_side_px || h.height > limits.max_image_side_px {
        return Err(ImageError::TooLarge {
            path: path.to_owned(),
            width: w,
            height: h_px,
            max_pixels: limits.max_image_pixels,
            max_side_px: limits.max_image_side_px,
        });
    }
    Ok(h)
}

fn cv_err(e: opencv::Error) -> ImageError {
    ImageError::OpenCv(e.to_string())
}

fn type_name(t: i32) -> String {
    match t {
        x if x == CV_8UC1 => "8-bit 1-channel".into(),
        x if x == CV_8UC3 => "8-bit 3-channel".into(),
        x if x == CV_16UC1 => "16-bit 1-channel".into(),
        x => format!("OpenCV type {x}"),
    }
}

/// Reads and decodes an image file: the header is checked against the limits (size,
/// completeness) before any pixel is decoded, so an image bomb costs only its file read.
fn imread_with(path: &Path, flags: i32, limits: &Limits) -> Result<Mat, ImageError> {
    let unreadable = || ImageError::Unreadable { path: path.to_owned() };
    let meta = std::fs::metadata(path).map_err(|_| unreadable())?;
    if !meta.is_file() {
        return Err(unreadable());
    }
    // No encoded image of an accepted size is larger than its raw pixels (16-bit RGBA) plus
    // container overhead.
    let max_file_bytes = limits.max_image_pixels.saturating_mul(8).saturating_add(1 << 20);
    if meta.len() > max_file_bytes {
        return Err(ImageError::NotAnImage {
            path: path.to_owned(),
            message: format!("{} bytes is more than an image within the limits can take", meta.len()),
        });
    }
    let bytes = std::fs::read(path).map_err(|_| unreadable())?;
    decode_checked(path, &bytes, flags, limits)
}

/// Decodes checked bytes (see [`check_encoded`]) with OpenCV.
fn decode_checked(path: &Path, bytes: &[u8], flags: i32, limits: &Limits) -> Result<Mat, ImageError> {
    check_encoded(path, bytes, limits)?;
    let buf = Vector::<u8>::from_slice(bytes);
    let m = imgcodecs::imdecode(&buf, flags).map_err(|_| ImageError::Unreadable { path: path.to_owned() })?;
    if m.empty() {
        return Err(ImageError::Unreadable { path: path.to_owned() });
    }
    Ok(m)
}

fn mat_bytes(m: &Mat) -> Result<Vec<u8>, ImageError> {
    if m.is_continuous() {
        return Ok(m.data_bytes().map_err(cv_err)?.to_vec());
    }
    let c = m.try_clone().map_err(cv_err)?;
    Ok(c.data_bytes().map_err(cv_err)?.to_vec())
}

/// Reads a colour image (PNG/JPEG, any depth OpenCV reads) as 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage, ImageError> {
    read_rgb_with(path, &Limits::default())
}

/// [`read_rgb`] under explicit limits.
pub fn read_rgb_with(path: &Path, limits: &Limits) -> Result<RgbImage, ImageError> {
    bgr_to_rgb(imread_with(path, imgcodecs::IMREAD_COLOR, limits)?)
}

/// Reads a 16-bit single-channel depth PNG. 8-bit or multi-channel files are an error.
pub fn read_depth(path: &Path) -> Result<DepthImage, ImageError> {
    read_depth_with(path, &Limits::default())
}

/// [`read_depth`] under explicit limits.
pub fn read_depth_with(path: &Path, limits: &Limits) -> Result<DepthImage, ImageError> {
    depth_from_mat(path, &imread_with(path, imgcodecs::IMREAD_UNCHANGED, limits)?)
}

fn depth_from_mat(path: &Path, m: &Mat) -> Result<DepthImage, ImageError> {
    if m.typ() != CV_16UC1 {
        return Err(ImageError::WrongType {
            path: path.to_owned(),
            expected: "16-bit 1-channel depth PNG",
            found: type_name(m.typ()),
        });
    }
    let bytes = mat_bytes(m)?;
    let data = bytes.chunks_exact(2).map(|b| u16::from_ne_bytes([b[0], b[1]])).collect();
    Ok(Image {
        width: m.cols() as u32,
        height: m.rows() as u32,
        channels: 1,
        data,
    })
}

/// Reads an 8-bit single-channel label PNG (part ids or instance ids).
pub fn read_labels(path: &Path) -> Result<LabelImage, ImageError> {
    read_labels_with(path, &Limits::default())
}

/// [`read_labels`] under explicit limits.
pub fn read_labels_with(path: &Path, limits: &Limits) -> Result<LabelImage, ImageError> {
    let m = imread_with(path, imgcodecs::IMREAD_UNCHANGED, limits)?;
    if m.typ() != CV_8UC1 {
        return Err(ImageError::WrongType {
            path: path.to_owned(),
            expected: "8-bit 1-channel label PNG",
            found: type_name(m.typ()),
        });
    }
    Ok(Image {
        width: m.cols() as u32,
        height: m.rows() as u32,
        channels: 1,
        data: mat_bytes(&m)?,
    })
}

fn write_mat(path: &Path, m: &Mat) -> Result<(), ImageError> {
    let p = path.to_str().ok_or_else(|| ImageError::Write {
        path: path.to_owned(),
        message: "path is not UTF-8".into(),
    })?;
    let ok = imgcodecs::imwrite(p, m, &Vector::new()).map_err(|e| ImageError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    if !ok {
        return Err(ImageError::Write {
            path: path.to_owned(),
            message: "OpenCV refused to write (unknown extension or unwritable)".into(),
        });
    }
    Ok(())
}

pub(crate) fn mat_from_bytes(w: u32, h: u32, typ: i32, bytes: &[u8]) -> Result<Mat, ImageError> {
    let mut m = Mat::new_rows_cols_with_default(h as i32, w as i32, typ, Scalar::all(0.0)).map_err(cv_err)?;
    let dst = m.data_bytes_mut().map_err(cv_err)?;
    if dst.len() != bytes.len() {
        return Err(ImageError::OpenCv(format!(
            "buffer of {} bytes for a {w}x{h} image of {} bytes",
            bytes.len(),
            dst.len()
        )));
    }
    dst.copy_from_slice(bytes);
    Ok(m)
}

/// Writes an RGB image (PNG or JPEG by extension).
pub fn write_rgb(path: &Path, img: &RgbImage) -> Result<(), ImageError> {
    let rgb = mat_from_bytes(img.width, img.height, CV_8UC3, &img.data)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR).map_err(cv_err)?;
    write_mat(path, &bgr)
}

/// Writes a 16-bit depth PNG.
pub fn write_depth(path: &Path, img: &DepthImage) -> Result<(), ImageError> {
    let bytes: Vec<u8> = img.data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    write_mat(path, &mat_from_bytes(img.width, img.height, CV_16UC1, &bytes)?)
}

/// Writes an 8-bit single-channel PNG.
pub fn write_labels(path: &Path, img: &LabelImage) -> Result<(), ImageError> {
    write_mat(path, &mat_from_bytes(img.width, img.height, CV_8UC1, &img.data)?)
}

/// Decodes an encoded image (PNG/JPEG bytes) to RGB; for images embedded in other files.
pub fn decode_rgb(bytes: &[u8]) -> Result<RgbImage, ImageError> {
    decode_rgb_with(bytes, Path::new("(image bytes)"), &Limits::default())
}

/// [`decode_rgb`] under explicit limits; `path` names the source in errors.
pub fn decode_rgb_with(bytes: &[u8], path: &Path, limits: &Limits) -> Result<RgbImage, ImageError> {
    let bgr = decode_checked(path, bytes, imgcodecs::IMREAD_COLOR, limits)?;
    bgr_to_rgb(bgr)
}

/// Decodes encoded 16-bit single-channel depth bytes (for the fuzz harness and embedded images).
pub fn decode_depth_with(bytes: &[u8], path: &Path, limits: &Limits) -> Result<DepthImage, ImageError> {
    depth_from_mat(path, &decode_checked(path, bytes, imgcodecs::IMREAD_UNCHANGED, limits)?)
}

/// BGR → RGB; the BGR image is freed before the pixels are copied out, so at most two copies
/// of the image are alive at once.
fn bgr_to_rgb(bgr: Mat) -> Result<RgbImage, ImageError> {
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB).map_err(cv_err)?;
    drop(bgr);
    Ok(Image {
        width: rgb.cols() as u32,
        height: rgb.rows() as u32,
        channels: 3,
        data: mat_bytes(&rgb)?,
    })
}

/// Resizes an RGB image with bilinear interpolation (for model inputs).
pub fn resize_rgb(img: &RgbImage, width: u32, height: u32) -> Result<RgbImage, ImageError> {
    let src = mat_from_bytes(img.width, img.height, CV_8UC3, &img.data)?;
    let mut dst = Mat::default();
    imgproc::resize(
        &src,
        &mut dst,
        opencv::core::Size::new(width as i32, height as i32),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )
    .map_err(cv_err)?;
    Ok(Image {
        width,
        height,
        channels: 3,
        data: mat_bytes(&dst)?,
    })
}

pub mod calib;
pub mod contour;
