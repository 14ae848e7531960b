//! Image compression for the viewer stream: colour images as JPEG, depth images as 16-bit PNG.
//!
//! A 10-camera full-HD frame is about 89 MiB as raw RGB; JPEG at quality 85 brings a camera
//! image to a few hundred KiB. Encoding goes through OpenCV's `imencode` (already a dependency
//! through `crate::cv`), so the `rerun` crate needs no image-codec feature.

use crate::image::{DepthImage, RgbImage};
use opencv::core::{Mat, MatTraitManual, Scalar, Vector, CV_16UC1, CV_8UC3};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::VectorToVec;

/// JPEG quality (0–100) of the colour images sent to the viewer.
pub const JPEG_QUALITY: i32 = 85;

#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("cannot encode a {width}x{height} image with {channels} channel(s) and {len} samples as {format}")]
    BadBuffer {
        format: &'static str,
        width: u32,
        height: u32,
        channels: u32,
        len: usize,
    },
    #[error("opencv could not encode a {width}x{height} image as {format}: {message}")]
    OpenCv {
        format: &'static str,
        width: u32,
        height: u32,
        message: String,
    },
}

fn mat_from_bytes(width: u32, height: u32, typ: i32, bytes: &[u8], format: &'static str) -> Result<Mat, EncodeError> {
    let cv = |e: opencv::Error| EncodeError::OpenCv {
        format,
        width,
        height,
        message: e.to_string(),
    };
    let mut m = Mat::new_rows_cols_with_default(height as i32, width as i32, typ, Scalar::all(0.0)).map_err(cv)?;
    let dst = m.data_bytes_mut().map_err(cv)?;
    if dst.len() != bytes.len() {
        return Err(EncodeError::OpenCv {
            format,
            width,
            height,
            message: format!("buffer of {} bytes for an image of {} bytes", bytes.len(), dst.len()),
        });
    }
    dst.copy_from_slice(bytes);
    Ok(m)
}

fn imencode(ext: &str, m: &Mat, params: &[i32], format: &'static str, width: u32, height: u32) -> Result<Vec<u8>, EncodeError> {
    let mut buf = Vector::<u8>::new();
    let ok = imgcodecs::imencode(ext, m, &mut buf, &Vector::from_slice(params)).map_err(|e| EncodeError::OpenCv {
        format,
        width,
        height,
        message: e.to_string(),
    })?;
    if !ok {
        return Err(EncodeError::OpenCv {
            format,
            width,
            height,
            message: "imencode returned false".into(),
        });
    }
    Ok(buf.to_vec())
}

/// Encodes an 8-bit RGB image as JPEG.
pub fn jpeg(img: &RgbImage, quality: i32) -> Result<Vec<u8>, EncodeError> {
    let (w, h) = (img.width, img.height);
    if img.channels != 3 || img.data.len() != w as usize * h as usize * 3 || w == 0 || h == 0 {
        return Err(EncodeError::BadBuffer {
            format: "JPEG",
            width: w,
            height: h,
            channels: img.channels,
            len: img.data.len(),
        });
    }
    let rgb = mat_from_bytes(w, h, CV_8UC3, &img.data, "JPEG")?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR).map_err(|e| EncodeError::OpenCv {
        format: "JPEG",
        width: w,
        height: h,
        message: e.to_string(),
    })?;
    imencode(
        ".jpg",
        &bgr,
        &[imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100)],
        "JPEG",
        w,
        h,
    )
}

/// Encodes a uint16 depth image as a lossless 16-bit PNG (fast compression level).
pub fn png16(img: &DepthImage) -> Result<Vec<u8>, EncodeError> {
    let (w, h) = (img.width, img.height);
    if img.channels != 1 || img.data.len() != w as usize * h as usize || w == 0 || h == 0 {
        return Err(EncodeError::BadBuffer {
            format: "PNG",
            width: w,
            height: h,
            channels: img.channels,
            len: img.data.len(),
        });
    }
    let bytes: Vec<u8> = img.data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    let m = mat_from_bytes(w, h, CV_16UC1, &bytes, "PNG")?;
    imencode(".png", &m, &[imgcodecs::IMWRITE_PNG_COMPRESSION, 1], "PNG", w, h)
}
