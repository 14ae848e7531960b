//! Back-projection: depth pixels → 3D points in the world, with colour and part labels sampled
//! from the colour camera under an occlusion test.
//!
//! Per depth pixel (u, v) with value d ≠ 0:
//! 1. `z = d / depth_units_per_m`; skipped unless `min_depth_m ≤ z ≤ max_depth_m`.
//! 2. `p_depth = z · ray(u, v)` where `ray` is the undistorted ray `(x/z, y/z, 1)` of the depth
//!    camera (precomputed once per camera: [`Backprojector`] caches the table).
//! 3. `p_world = world_from_depth · p_depth`, `p_color = color_from_depth · p_depth`.
//! 4. `p_color` is projected into the colour camera (with its distortion). When depth and
//!    colour are separate cameras, a point can be hidden from the colour camera by a nearer
//!    surface: every point's colour-camera depth is splatted into a z-buffer over the colour
//!    image (cells of about one depth pixel's footprint, dilated by `dilate_cells` to close
//!    gaps); a point gets colour/label only when its colour-camera depth `z` is within
//!    `abs_tolerance_m + rel_tolerance · z + slope · reach` of the nearest depth of its cell,
//!    where `slope` is the change of `z` per depth pixel on the point's own surface (per image
//!    axis the smaller of the two one-sided differences, so a depth edge next to the point does
//!    not count) and `reach` the z-buffer window's extent in depth pixels times `slope_factor`:
//!    obliquely seen surfaces are not hidden by themselves, while a point behind a nearer
//!    surface is. A point outside the colour image, or hidden, keeps `rgb = [0, 0, 0]` and
//!    `part = 0` (and is still returned).
//!
//! For a registered camera (depth already in colour-camera pixels) no occlusion is possible and
//! colour/label are read at the same pixel.
//!
//! Output order: depth pixels in row-major order (deterministic); [`Backprojected::depth_pixels`]
//! gives each point's source pixel index `v · width + u`.

use crate::calib::{PinholeCamera, RgbdCamera};
use crate::cloud::{LabelledPoint, NO_PERSON};
use crate::geom::{Isometry3, Point2, Point3};
use crate::image::{min_filter, DepthImage, LabelImage, RgbImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// Valid depth range; depth outside it (and 0) is skipped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthLimits {
    /// Nearest accepted depth along the optical axis, metres.
    pub min_depth_m: f64,
    /// Farthest accepted depth along the optical axis, metres.
    pub max_depth_m: f64,
}

impl Default for DepthLimits {
    fn default() -> Self {
        DepthLimits {
            min_depth_m: 0.2,
            max_depth_m: 8.0,
        }
    }
}

/// Occlusion test settings for separate depth/colour cameras.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OcclusionOptions {
    /// Constant part of the tolerance between a point's colour-camera depth and the nearest
    /// depth seen at its colour pixel, metres.
    pub abs_tolerance_m: f64,
    /// Part of the tolerance proportional to the point's colour-camera depth (unitless).
    pub rel_tolerance: f64,
    /// Dilation of the z-buffer in cells (closes gaps between splatted depth samples).
    pub dilate_cells: u32,
    /// Multiplier of the slope allowance (1 = the surface's own depth change across the window).
    pub slope_factor: f64,
}

impl Default for OcclusionOptions {
    fn default() -> Self {
        OcclusionOptions {
            abs_tolerance_m: 0.02,
            rel_tolerance: 0.01,
            dilate_cells: 1,
            slope_factor: 1.25,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    #[error("camera '{camera}': depth image is {found_w}x{found_h}, the rig's depth camera is {expected_w}x{expected_h}")]
    DepthSize {
        camera: String,
        expected_w: u32,
        expected_h: u32,
        found_w: u32,
        found_h: u32,
    },
    #[error("camera '{camera}': colour image is {found_w}x{found_h}, the rig's colour camera is {expected_w}x{expected_h}")]
    ColorSize {
        camera: String,
        expected_w: u32,
        expected_h: u32,
        found_w: u32,
        found_h: u32,
    },
    #[error("camera '{camera}': {what} image has {found} channel(s), expected {expected}")]
    Channels {
        camera: String,
        what: &'static str,
        expected: u32,
        found: u32,
    },
    #[error("depth limits are invalid: min_depth_m = {min_depth_m}, max_depth_m = {max_depth_m}")]
    Limits { min_depth_m: f64, max_depth_m: f64 },
}

/// Back-projected points of one view with their source depth pixels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Backprojected {
    pub points: Vec<LabelledPoint>,
    /// Per point: index `v · depth_width + u` of the depth pixel it came from.
    pub depth_pixels: Vec<u32>,
    /// Per point: true when the point is visible in the colour camera (inside the image and
    /// not occluded), i.e. its colour/label were sampled.
    pub color_visible: Vec<bool>,
}

/// Undistorted ray table of a camera: `(x/z, y/z)` per pixel, row-major. A pixel whose ray
/// does not project back onto it (outside the region where the distortion is invertible) gets
/// NaN and yields no point.
fn compute_ray_table(cam: &PinholeCamera) -> Vec<[f32; 2]> {
    let w = cam.width as usize;
    let mut table = vec![[0.0f32; 2]; w * cam.height as usize];
    table.par_chunks_mut(w.max(1)).enumerate().for_each(|(v, row)| {
        for (u, r) in row.iter_mut().enumerate() {
            let uv = Point2::new(u as f64, v as f64);
            let ray = cam.ray(&uv);
            let ok = ray.x.is_finite()
                && ray.y.is_finite()
                && cam
                    .project_unchecked(&Point3::new(ray.x, ray.y, 1.0))
                    .is_ok_and(|back| (back - uv).norm() < 0.01);
            *r = if ok { [ray.x as f32, ray.y as f32] } else { [f32::NAN, f32::NAN] };
        }
    });
    table
}

type RayKey = (u32, u32, [u64; 12]);

fn ray_key(cam: &PinholeCamera) -> RayKey {
    let mut k = [0u64; 12];
    k[0] = cam.fx.to_bits();
    k[1] = cam.fy.to_bits();
    k[2] = cam.cx.to_bits();
    k[3] = cam.cy.to_bits();
    for (i, d) in cam.dist.iter().enumerate() {
        k[4 + i] = d.to_bits();
    }
    (cam.width, cam.height, k)
}

/// Per-pixel tables of a camera (its rays), computed once per exact set of intrinsics and
/// shared by every caller; at most 64 cameras are kept. One `static` per kind of table.
pub(crate) struct RayTables<T>(OnceLock<Mutex<HashMap<RayKey, Arc<Vec<T>>>>>);

impl<T> RayTables<T> {
    pub(crate) const fn new() -> Self {
        RayTables(OnceLock::new())
    }

    /// `cam`'s table, from `compute` the first time.
    pub(crate) fn get(&self, cam: &PinholeCamera, compute: impl FnOnce(&PinholeCamera) -> Vec<T>) -> Arc<Vec<T>> {
        let cache = self.0.get_or_init(|| Mutex::new(HashMap::new()));
        let key = ray_key(cam);
        if let Ok(map) = cache.lock() {
            if let Some(t) = map.get(&key) {
                return t.clone();
            }
        }
        let table = Arc::new(compute(cam));
        if let Ok(mut map) = cache.lock() {
            if map.len() >= 64 {
                map.clear();
            }
            map.insert(key, table.clone());
        }
        table
    }
}

/// Ray tables shared across calls of [`backproject`] (keyed by the exact intrinsics).
fn cached_ray_table(cam: &PinholeCamera) -> Arc<Vec<[f32; 2]>> {
    static TABLES: RayTables<[f32; 2]> = RayTables::new();
    TABLES.get(cam, compute_ray_table)
}

/// Back-projection for one RGB-D camera with its ray table precomputed.
#[derive(Clone, Debug)]
pub struct Backprojector {
    camera: RgbdCamera,
    rays: Arc<Vec<[f32; 2]>>,
    world_from_depth: Isometry3,
    pub occlusion: OcclusionOptions,
    /// z-buffer cell size in colour pixels (≈ one depth pixel's footprint).
    cell_px: u32,
    /// Colour pixels per depth pixel (focal-length ratio).
    ratio: f64,
}

/// Per-point data of the first pass.
#[derive(Clone, Copy)]
struct Sample {
    pixel: u32,
    p_world: [f32; 3],
    /// Colour pixel (u, v) and colour-camera depth, or u = NaN when not in the colour image.
    uv: [f32; 2],
    z_color: f32,
}

impl Backprojector {
    pub fn new(camera: &RgbdCamera) -> Self {
        let rays = cached_ray_table(&camera.depth);
        let ratio = (camera.color.fx / camera.depth.fx).max(camera.color.fy / camera.depth.fy);
        let cell_px = ratio.round().clamp(1.0, 64.0) as u32;
        Backprojector {
            camera: camera.clone(),
            rays,
            world_from_depth: camera.world_from_depth(),
            occlusion: OcclusionOptions::default(),
            cell_px,
            ratio,
        }
    }

    pub fn with_occlusion(mut self, occlusion: OcclusionOptions) -> Self {
        self.occlusion = occlusion;
        self
    }

    pub fn camera(&self) -> &RgbdCamera {
        &self.camera
    }

    /// Undistorted ray `(x/z, y/z)` of depth pixel index `v · width + u`.
    pub fn ray(&self, pixel: usize) -> Option<[f32; 2]> {
        self.rays.get(pixel).copied()
    }

    /// Back-projects one view; see the module documentation.
    pub fn run(
        &self,
        depth: &DepthImage,
        color: Option<&RgbImage>,
        labels: Option<&LabelImage>,
        limits: &DepthLimits,
        camera_index: u8,
    ) -> Result<Backprojected, ProjectError> {
        let cam = &self.camera;
        let id = || cam.id.clone();
        if depth.width != cam.depth.width || depth.height != cam.depth.height {
            return Err(ProjectError::DepthSize {
                camera: id(),
                expected_w: cam.depth.width,
                expected_h: cam.depth.height,
                found_w: depth.width,
                found_h: depth.height,
            });
        }
        if depth.channels != 1 {
            return Err(ProjectError::Channels {
                camera: id(),
                what: "depth",
                expected: 1,
                found: depth.channels,
            });
        }
        if let Some(c) = color {
            if c.width != cam.color.width || c.height != cam.color.height {
                return Err(ProjectError::ColorSize {
                    camera: id(),
                    expected_w: cam.color.width,
                    expected_h: cam.color.height,
                    found_w: c.width,
                    found_h: c.height,
                });
            }
            if c.channels != 3 {
                return Err(ProjectError::Channels {
                    camera: id(),
                    what: "colour",
                    expected: 3,
                    found: c.channels,
                });
            }
        }
        if let Some(l) = labels {
            if l.channels != 1 {
                return Err(ProjectError::Channels {
                    camera: id(),
                    what: "label",
                    expected: 1,
                    found: l.channels,
                });
            }
        }
        if !(limits.min_depth_m.is_finite()
            && limits.max_depth_m.is_finite()
            && limits.min_depth_m >= 0.0
            && limits.min_depth_m <= limits.max_depth_m)
        {
            return Err(ProjectError::Limits {
                min_depth_m: limits.min_depth_m,
                max_depth_m: limits.max_depth_m,
            });
        }

        let w = depth.width as usize;
        let units = cam.depth_units_per_m;
        // Integer depth-value limits (inclusive) so the inner loop compares integers.
        let dmin = (limits.min_depth_m * units).ceil().max(1.0);
        let dmax = (limits.max_depth_m * units).floor().min(u16::MAX as f64);
        if dmin > dmax {
            return Ok(Backprojected::default());
        }
        let (dmin, dmax) = (dmin as u16, dmax as u16);
        let inv_units = 1.0 / units;
        // Rotation matrices: cheaper per point than quaternion rotation.
        let (wfd_r, wfd_t) = (
            self.world_from_depth.rotation.to_rotation_matrix().into_inner(),
            self.world_from_depth.translation.vector,
        );
        let (cfd_r, cfd_t) = (
            cam.color_from_depth.rotation.to_rotation_matrix().into_inner(),
            cam.color_from_depth.translation.vector,
        );
        let want_color = color.is_some() || labels.is_some();
        let registered = cam.registered;

        // Single pass when no occlusion test is needed (registered camera, or no colour/labels).
        if registered || !want_color {
            let (lsx, lsy) = match labels {
                Some(l) => (l.width as f32 / cam.color.width as f32, l.height as f32 / cam.color.height as f32),
                None => (1.0, 1.0),
            };
            let rows: Vec<(Vec<LabelledPoint>, Vec<u32>)> = depth
                .data
                .par_chunks(w.max(1))
                .enumerate()
                .map(|(v, row)| {
                    let mut pts = Vec::with_capacity(row.len());
                    let mut pix = Vec::with_capacity(row.len());
                    let lv = labels.map(|l| (((v as f32 + 0.5) * lsy) as u32).min(l.height.saturating_sub(1)));
                    for (u, &d) in row.iter().enumerate() {
                        if d < dmin || d > dmax {
                            continue;
                        }
                        let pixel = v * w + u;
                        let r = self.rays[pixel];
                        if r[0].is_nan() {
                            continue;
                        }
                        let z = d as f64 * inv_units;
                        let pw = wfd_r * Point3::new(r[0] as f64 * z, r[1] as f64 * z, z) + wfd_t;
                        let mut p = LabelledPoint {
                            p_world: [pw.x as f32, pw.y as f32, pw.z as f32],
                            rgb: [0, 0, 0],
                            part: 0,
                            person: NO_PERSON,
                            camera: camera_index,
                        };
                        if let Some(c) = color {
                            let i = pixel * 3;
                            p.rgb = [c.data[i], c.data[i + 1], c.data[i + 2]];
                        }
                        if let (Some(l), Some(lv)) = (labels, lv) {
                            let lu = (((u as f32 + 0.5) * lsx) as u32).min(l.width.saturating_sub(1));
                            p.part = l.get(lu, lv);
                        }
                        pts.push(p);
                        pix.push(pixel as u32);
                    }
                    (pts, pix)
                })
                .collect();
            let n: usize = rows.iter().map(|r| r.0.len()).sum();
            let mut out = Backprojected {
                points: Vec::with_capacity(n),
                depth_pixels: Vec::with_capacity(n),
                color_visible: Vec::new(),
            };
            for (pts, pix) in rows {
                out.points.extend_from_slice(&pts);
                out.depth_pixels.extend_from_slice(&pix);
            }
            out.color_visible = vec![want_color; n];
            return Ok(out);
        }

        // Pass 1: points and their colour-camera pixels, per row in parallel.
        let need_zimg = want_color && !registered;
        let h = depth.height as usize;
        // Per depth pixel: the point's colour-camera depth (NaN = no point), for the slope term.
        let mut z_img = vec![f32::NAN; if need_zimg { w * h } else { h }];
        let zrow_len = if need_zimg { w.max(1) } else { 1 };
        let rows: Vec<Vec<Sample>> = depth
            .data
            .par_chunks(w.max(1))
            .zip(z_img.par_chunks_mut(zrow_len))
            .enumerate()
            .map(|(v, (row, zrow))| {
                let mut out = Vec::new();
                for (u, &d) in row.iter().enumerate() {
                    if d < dmin || d > dmax {
                        continue;
                    }
                    let pixel = v * w + u;
                    let r = self.rays[pixel];
                    if r[0].is_nan() {
                        continue;
                    }
                    let z = d as f64 * inv_units;
                    let p_depth = Point3::new(r[0] as f64 * z, r[1] as f64 * z, z);
                    let pw = wfd_r * p_depth + wfd_t;
                    let mut s = Sample {
                        pixel: pixel as u32,
                        p_world: [pw.x as f32, pw.y as f32, pw.z as f32],
                        uv: [f32::NAN, f32::NAN],
                        z_color: 0.0,
                    };
                    if want_color {
                        if registered {
                            s.uv = [u as f32, v as f32];
                            s.z_color = z as f32;
                        } else {
                            let pc = cfd_r * p_depth + cfd_t;
                            zrow[u] = pc.z as f32;
                            if let Ok(uv) = cam.color.project(&pc) {
                                s.uv = [uv.x as f32, uv.y as f32];
                                s.z_color = pc.z as f32;
                            }
                        }
                    }
                    out.push(s);
                }
                out
            })
            .collect();
        let n: usize = rows.iter().map(|r| r.len()).sum();
        let mut samples = Vec::with_capacity(n);
        for r in rows {
            samples.extend(r);
        }

        // Pass 2: z-buffer over colour-camera cells (separate cameras only).
        let cell = self.cell_px;
        let (gw, gh) = (cam.color.width.div_ceil(cell) as usize, cam.color.height.div_ceil(cell) as usize);
        let cell_of = |uv: [f32; 2]| -> usize {
            let cu = (((uv[0] + 0.5).max(0.0) as u32) / cell).min(gw as u32 - 1) as usize;
            let cv = (((uv[1] + 0.5).max(0.0) as u32) / cell).min(gh as u32 - 1) as usize;
            cv * gw + cu
        };
        let zbuf: Option<Vec<f32>> = if want_color && !registered {
            let buf: Vec<AtomicU32> = (0..gw * gh).map(|_| AtomicU32::new(f32::INFINITY.to_bits())).collect();
            samples.par_iter().for_each(|s| {
                if !s.uv[0].is_nan() {
                    // Positive floats order like their bit patterns.
                    buf[cell_of(s.uv)].fetch_min(s.z_color.to_bits(), Ordering::Relaxed);
                }
            });
            let raw: Vec<f32> = buf.into_iter().map(|a| f32::from_bits(a.into_inner())).collect();
            Some(min_filter(&raw, gw, gh, self.occlusion.dilate_cells as usize))
        } else {
            None
        };

        // Pass 3: visibility, colour and labels.
        let occ = self.occlusion;
        let (lsx, lsy) = match labels {
            Some(l) => (l.width as f32 / cam.color.width as f32, l.height as f32 / cam.color.height as f32),
            None => (1.0, 1.0),
        };
        // The z-buffer window's extent in depth pixels: (dilation + 1) cells.
        let reach = (occ.slope_factor * (occ.dilate_cells as f64 + 1.0) * self.cell_px as f64 / self.ratio.max(1e-6)) as f32;
        let (points, color_visible): (Vec<LabelledPoint>, Vec<bool>) = samples
            .par_iter()
            .map(|s| {
                let mut p = LabelledPoint {
                    p_world: s.p_world,
                    rgb: [0, 0, 0],
                    part: 0,
                    person: NO_PERSON,
                    camera: camera_index,
                };
                let mut visible = false;
                if !s.uv[0].is_nan() {
                    visible = match &zbuf {
                        Some(zb) => {
                            let slope = surface_slope(&z_img, w, h, s.pixel as usize, s.z_color);
                            let tol = occ.abs_tolerance_m as f32 + occ.rel_tolerance as f32 * s.z_color + reach * slope;
                            s.z_color <= zb[cell_of(s.uv)] + tol
                        }
                        None => true,
                    };
                    if visible {
                        let (cu, cv) = ((s.uv[0] + 0.5) as u32, (s.uv[1] + 0.5) as u32);
                        if let Some(c) = color {
                            let cu = cu.min(c.width - 1);
                            let cv = cv.min(c.height - 1);
                            let px = c.pixel(cu, cv);
                            p.rgb = [px[0], px[1], px[2]];
                        }
                        if let Some(l) = labels {
                            let lu = ((s.uv[0] + 0.5) * lsx).max(0.0) as u32;
                            let lv = ((s.uv[1] + 0.5) * lsy).max(0.0) as u32;
                            p.part = l.get(lu.min(l.width.saturating_sub(1)), lv.min(l.height.saturating_sub(1)));
                        }
                    }
                }
                (p, visible)
            })
            .unzip();
        let depth_pixels = samples.par_iter().map(|s| s.pixel).collect();
        Ok(Backprojected {
            points,
            depth_pixels,
            color_visible,
        })
    }
}

/// Change of colour-camera depth per depth pixel on the surface at `pixel`: per axis the
/// smaller one-sided difference (ignores a depth edge on one side), the larger of the two axes.
fn surface_slope(z_img: &[f32], w: usize, h: usize, pixel: usize, z: f32) -> f32 {
    let (u, v) = (pixel % w, pixel / w);
    let diff = |ok: bool, idx: usize| -> f32 {
        if !ok {
            return f32::INFINITY;
        }
        let zn = z_img[idx];
        if zn.is_nan() {
            f32::INFINITY
        } else {
            (zn - z).abs()
        }
    };
    let sx = diff(u > 0, pixel.wrapping_sub(1)).min(diff(u + 1 < w, pixel + 1));
    let sy = diff(v > 0, pixel.wrapping_sub(w)).min(diff(v + 1 < h, pixel + w));
    let fin = |x: f32| if x.is_finite() { x } else { 0.0 };
    fin(sx).max(fin(sy))
}

/// Back-projects one view (the pipeline contract). Ray tables are cached across calls.
pub fn backproject(
    camera: &RgbdCamera,
    depth: &DepthImage,
    color: Option<&RgbImage>,
    labels: Option<&LabelImage>,
    limits: &DepthLimits,
    camera_index: u8,
) -> Result<Vec<LabelledPoint>, ProjectError> {
    Ok(Backprojector::new(camera).run(depth, color, labels, limits, camera_index)?.points)
}

/// As [`backproject`], also returning each point's depth pixel index `v · width + u`.
pub fn backproject_with_pixels(
    camera: &RgbdCamera,
    depth: &DepthImage,
    color: Option<&RgbImage>,
    labels: Option<&LabelImage>,
    limits: &DepthLimits,
    camera_index: u8,
) -> Result<(Vec<LabelledPoint>, Vec<u32>), ProjectError> {
    let b = Backprojector::new(camera).run(depth, color, labels, limits, camera_index)?;
    Ok((b.points, b.depth_pixels))
}

/// Projects a world point into a camera's colour image (None when behind or outside).
pub fn project_world_to_color(camera: &RgbdCamera, p_world: &Point3) -> Option<Point2> {
    let p_color = camera.color_from_world() * p_world;
    camera.color.project(&p_color).ok()
}

/// Projects a world point into a camera's depth image (None when behind or outside).
pub fn project_world_to_depth(camera: &RgbdCamera, p_world: &Point3) -> Option<Point2> {
    let p_depth = camera.world_from_depth().inverse() * p_world;
    camera.depth.project(&p_depth).ok()
}
