//! Contours of label regions (OpenCV `findContours`, `moments`, `pointPolygonTest`), returned as
//! plain types. Used by the single-view box creator (seed 003, Algorithm 1).
//!
//! Pixel convention: (x, y) = (u, v), the centre of the top-left pixel at (0, 0).

use super::{cv_err, mat_from_bytes, ImageError};
use crate::image::LabelImage;
use opencv::core::{Point, Point2f, Vector, CV_8UC1};
use opencv::imgproc;

/// One outer contour of a connected region of equal label.
#[derive(Clone, Debug, PartialEq)]
pub struct Contour {
    /// The label of the region.
    pub label: u8,
    /// Contour vertices in image pixels (OpenCV `CHAIN_APPROX_SIMPLE` order).
    pub points: Vec<[i32; 2]>,
    /// Area enclosed by the contour polygon (OpenCV contour moments' m00), pixels².
    pub area_px: f64,
    /// Centre of mass of the contour polygon (m10/m00, m01/m00); the mean vertex when the
    /// polygon is degenerate (a line or a single pixel, m00 = 0).
    pub centre_of_mass: [f64; 2],
    /// Axis-aligned bounds of the vertices: x0, y0, x1, y1 (inclusive).
    pub bounds: [i32; 4],
}

fn to_cv_points(points: &[[i32; 2]]) -> Vector<Point> {
    points.iter().map(|p| Point::new(p[0], p[1])).collect()
}

/// Per-label axis-aligned bounds (x0, y0, x1, y1 inclusive) of every label present in `labels`;
/// `None` for labels absent. One pass over the image.
pub fn label_bounds(labels: &LabelImage) -> Vec<Option<[u32; 4]>> {
    let mut b: Vec<Option<[u32; 4]>> = vec![None; 256];
    let w = labels.width as usize;
    if w == 0 {
        return b;
    }
    for (v, row) in labels.data.chunks_exact(w * labels.channels.max(1) as usize).enumerate() {
        let v = v as u32;
        for (u, &l) in row.iter().step_by(labels.channels.max(1) as usize).enumerate() {
            let u = u as u32;
            let e = &mut b[l as usize];
            match e {
                None => *e = Some([u, v, u, v]),
                Some(bb) => {
                    bb[0] = bb[0].min(u);
                    bb[1] = bb[1].min(v);
                    bb[2] = bb[2].max(u);
                    bb[3] = bb[3].max(v);
                }
            }
        }
    }
    b
}

/// Outer contours (`RETR_EXTERNAL`) of the regions of `labels` equal to `label`, restricted to the
/// region `roi` = x0, y0, x1, y1 (inclusive; `None` = whole image; use [`label_bounds`] to get the
/// tightest one). Holes are not returned. Coordinates are in full-image pixels.
pub fn find_label_contours(labels: &LabelImage, label: u8, roi: Option<[u32; 4]>) -> Result<Vec<Contour>, ImageError> {
    let (w, h) = (labels.width, labels.height);
    if w == 0 || h == 0 {
        return Ok(Vec::new());
    }
    let [x0, y0, x1, y1] = roi.unwrap_or([0, 0, w - 1, h - 1]);
    let (x1, y1) = (x1.min(w - 1), y1.min(h - 1));
    if x0 > x1 || y0 > y1 {
        return Ok(Vec::new());
    }
    // Binary mask of the ROI with a 1-pixel zero border, so regions touching the ROI edge close.
    let (rw, rh) = (x1 - x0 + 1 + 2, y1 - y0 + 1 + 2);
    let mut mask = vec![0u8; (rw * rh) as usize];
    let c = labels.channels.max(1) as usize;
    for y in y0..=y1 {
        let src = &labels.data[(y as usize * w as usize) * c..(y as usize * w as usize + w as usize) * c];
        let dst_row = ((y - y0 + 1) * rw) as usize;
        for x in x0..=x1 {
            if src[x as usize * c] == label {
                mask[dst_row + (x - x0 + 1) as usize] = 255;
            }
        }
    }
    let m = mat_from_bytes(rw, rh, CV_8UC1, &mask)?;
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let offset = Point::new(x0 as i32 - 1, y0 as i32 - 1);
    imgproc::find_contours(&m, &mut contours, imgproc::RETR_EXTERNAL, imgproc::CHAIN_APPROX_SIMPLE, offset).map_err(cv_err)?;
    let mut out = Vec::with_capacity(contours.len());
    for cv_pts in contours.iter() {
        if cv_pts.is_empty() {
            continue;
        }
        let mo = imgproc::moments(&cv_pts, false).map_err(cv_err)?;
        let points: Vec<[i32; 2]> = cv_pts.iter().map(|p| [p.x, p.y]).collect();
        let n = points.len() as f64;
        let centre_of_mass = if mo.m00.abs() > 1e-9 {
            [mo.m10 / mo.m00, mo.m01 / mo.m00]
        } else {
            let (sx, sy) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0] as f64, a.1 + p[1] as f64));
            [sx / n, sy / n]
        };
        let mut bounds = [i32::MAX, i32::MAX, i32::MIN, i32::MIN];
        for p in &points {
            bounds[0] = bounds[0].min(p[0]);
            bounds[1] = bounds[1].min(p[1]);
            bounds[2] = bounds[2].max(p[0]);
            bounds[3] = bounds[3].max(p[1]);
        }
        out.push(Contour {
            label,
            points,
            area_px: mo.m00.abs(),
            centre_of_mass,
            bounds,
        });
    }
    Ok(out)
}

/// OpenCV `pointPolygonTest` with distance: > 0 inside, 0 on the contour, < 0 outside; the
/// magnitude is the distance to the nearest contour edge in pixels.
pub fn point_polygon_test(contour: &Contour, x: f64, y: f64) -> Result<f64, ImageError> {
    if contour.points.is_empty() {
        return Ok(f64::NEG_INFINITY);
    }
    let pts = to_cv_points(&contour.points);
    imgproc::point_polygon_test(&pts, Point2f::new(x as f32, y as f32), true).map_err(cv_err)
}
