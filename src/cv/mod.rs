//! OpenCV adapter: image file I/O and contours. The only module (with `calib` importers that
//! need none) that touches `opencv` types; everything it returns is a plain [`crate::image`] type.

use crate::image::{DepthImage, Image, LabelImage, RgbImage};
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
    #[error("opencv: {0}")]
    OpenCv(String),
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

fn imread(path: &Path, flags: i32) -> Result<Mat, ImageError> {
    let p = path.to_str().ok_or_else(|| ImageError::Unreadable { path: path.to_owned() })?;
    if !path.is_file() {
        return Err(ImageError::Unreadable { path: path.to_owned() });
    }
    let m = imgcodecs::imread(p, flags).map_err(|_| ImageError::Unreadable { path: path.to_owned() })?;
    if m.empty() {
        return Err(ImageError::Unreadable { path: path.to_owned() });
    }
    Ok(m)
}

fn mat_bytes(m: &Mat) -> Result<Vec<u8>, ImageError> {
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().map_err(cv_err)?
    };
    Ok(m.data_bytes().map_err(cv_err)?.to_vec())
}

/// Reads a colour image (PNG/JPEG, any depth OpenCV reads) as 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage, ImageError> {
    let bgr = imread(path, imgcodecs::IMREAD_COLOR)?;
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB).map_err(cv_err)?;
    let (w, h) = (rgb.cols() as u32, rgb.rows() as u32);
    Ok(Image {
        width: w,
        height: h,
        channels: 3,
        data: mat_bytes(&rgb)?,
    })
}

/// Reads a 16-bit single-channel depth PNG. 8-bit or multi-channel files are an error.
pub fn read_depth(path: &Path) -> Result<DepthImage, ImageError> {
    let m = imread(path, imgcodecs::IMREAD_UNCHANGED)?;
    if m.typ() != CV_16UC1 {
        return Err(ImageError::WrongType {
            path: path.to_owned(),
            expected: "16-bit 1-channel depth PNG",
            found: type_name(m.typ()),
        });
    }
    let bytes = mat_bytes(&m)?;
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
    let m = imread(path, imgcodecs::IMREAD_UNCHANGED)?;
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

fn mat_from_bytes(w: u32, h: u32, typ: i32, bytes: &[u8]) -> Result<Mat, ImageError> {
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
    let buf = Vector::<u8>::from_slice(bytes);
    let bgr = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(cv_err)?;
    if bgr.empty() {
        return Err(ImageError::OpenCv("cannot decode image bytes".into()));
    }
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB).map_err(cv_err)?;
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

pub mod contour;
