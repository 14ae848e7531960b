//! A rayon-parallel CPU z-buffer rasteriser with exact per-pixel depth.
//!
//! How lens distortion is handled: every vertex is projected through the *distorted* camera
//! (`PinholeCamera::project_unchecked`) and triangles are scan-converted between the distorted
//! vertex positions (exact for small triangles; scene geometry is tessellated to ≲ 0.25 m and the
//! body meshes have cm-sized triangles). The z-buffer only decides *which* triangle a pixel sees;
//! the pixel's depth and barycentrics are then recomputed exactly by intersecting the pixel's
//! undistorted ray (`PinholeCamera::ray`, the same one back-projection uses) with that triangle's
//! plane. A plane therefore renders to its analytic depth even through a distorted lens.
//!
//! Vertices far outside the field of view (beyond 1.25 × the image corners' normalised radius,
//! where a distortion polynomial may fold back) are projected with the radial scale at that
//! radius, so large triangles reaching out of the view still cover the image edge; triangles
//! with a vertex closer than the near plane are dropped.

use super::mesh::{Material, Mesh};
use crate::calib::PinholeCamera;
use crate::geom::{Isometry3, Point2, Point3, Vector2, Vector3};
use rayon::prelude::*;

/// The triangles of one frame, flattened from its meshes.
#[derive(Clone, Debug, Default)]
pub struct RenderScene {
    pub positions: Vec<Point3>,
    pub normals: Vec<Vector3>,
    pub tex: Vec<[f32; 3]>,
    pub parts: Vec<u8>,
    pub triangles: Vec<[u32; 3]>,
    pub tri_material: Vec<u16>,
    pub tri_instance: Vec<u16>,
    pub materials: Vec<Material>,
}

impl RenderScene {
    pub fn new(materials: Vec<Material>) -> Self {
        RenderScene {
            materials,
            ..Default::default()
        }
    }

    pub fn add(&mut self, mesh: &Mesh) {
        let off = self.positions.len() as u32;
        self.positions.extend_from_slice(&mesh.positions);
        self.normals.extend_from_slice(&mesh.normals);
        self.tex.extend_from_slice(&mesh.tex);
        self.parts.extend_from_slice(&mesh.parts);
        self.triangles
            .extend(mesh.triangles.iter().map(|t| [t[0] + off, t[1] + off, t[2] + off]));
        self.tri_material.extend(
            mesh.materials
                .iter()
                .map(|m| (*m).min(self.materials.len().saturating_sub(1) as u16)),
        );
        self.tri_instance.extend(std::iter::repeat_n(mesh.instance, mesh.triangles.len()));
    }

    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }
}

/// No triangle at this pixel.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// What each pixel of one camera sees.
#[derive(Clone, Debug)]
pub struct Visibility {
    pub width: u32,
    pub height: u32,
    /// Triangle index per pixel, or [`NO_TRIANGLE`].
    pub tri: Vec<u32>,
    /// Exact depth along the optical axis (camera z, metres); 0 where no triangle.
    pub z_m: Vec<f32>,
    /// Barycentric coordinates of the surface point in its triangle.
    pub bary: Vec<[f32; 3]>,
    /// |cos| of the angle between the pixel's ray and the triangle's face normal.
    pub cos_incidence: Vec<f32>,
}

/// Rendering options.
#[derive(Clone, Copy, Debug)]
pub struct RasterOptions {
    /// Triangles with a vertex closer than this (camera z) are dropped, metres.
    pub near_m: f64,
}

impl Default for RasterOptions {
    fn default() -> Self {
        RasterOptions { near_m: 0.05 }
    }
}

const STRIP_ROWS: u32 = 8;

/// Largest normalised radius at which `camera`'s projection is trusted: 1.25 × the image
/// corners' radius (where the distortion polynomial is still monotonic for camera-like lenses).
fn max_normalised_radius(camera: &PinholeCamera) -> f64 {
    let (w, h) = (camera.width as f64, camera.height as f64);
    let corners = [(-0.5, -0.5), (w - 0.5, -0.5), (-0.5, h - 0.5), (w - 0.5, h - 0.5)];
    let r = corners
        .iter()
        .map(|&(u, v)| camera.ray(&Point2::new(u, v)).xy().norm())
        .fold(0.0, f64::max);
    1.25 * r
}

/// Per-pixel undistorted rays of a camera (x/z, y/z), computed once per camera.
pub fn ray_table(camera: &PinholeCamera) -> Vec<[f64; 2]> {
    let w = camera.width as usize;
    (0..camera.height as usize)
        .into_par_iter()
        .flat_map_iter(|v| {
            (0..w).map(move |u| {
                let r = camera.ray(&Point2::new(u as f64, v as f64));
                [r.x, r.y]
            })
        })
        .collect()
}

/// Renders the visibility of `scene` in `camera` placed at `cam_from_world`. `rays` is
/// [`ray_table`] of the same camera.
pub fn rasterize(
    scene: &RenderScene,
    camera: &PinholeCamera,
    cam_from_world: &Isometry3,
    rays: &[[f64; 2]],
    opts: &RasterOptions,
) -> Visibility {
    let (w, h) = (camera.width, camera.height);
    let r_max = max_normalised_radius(camera);
    // 1. Vertices into the camera frame and through the distorted lens.
    let p_cam: Vec<Point3> = scene.positions.par_iter().map(|p| cam_from_world * p).collect();
    let uv: Vec<Option<[f64; 2]>> = p_cam
        .par_iter()
        .map(|p| {
            if p.z < opts.near_m {
                return None;
            }
            let xn = Vector2::new(p.x / p.z, p.y / p.z);
            let r = xn.norm();
            let xd = if r <= r_max {
                camera.distort(xn)
            } else {
                // Beyond the trusted radius: keep the radial scale of r_max (continuous, monotonic).
                let at_max = camera.distort(xn * (r_max / r));
                xn * (at_max.norm() / r_max)
            };
            Some([camera.fx * xd.x + camera.cx, camera.fy * xd.y + camera.cy])
        })
        .collect();
    // 2. Screen bounding boxes, binned into horizontal strips.
    let n_strips = h.div_ceil(STRIP_ROWS) as usize;
    let boxes: Vec<Option<[u32; 4]>> = scene
        .triangles
        .par_iter()
        .map(|t| {
            let a = uv[t[0] as usize]?;
            let b = uv[t[1] as usize]?;
            let c = uv[t[2] as usize]?;
            let x0 = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
            let x1 = a[0].max(b[0]).max(c[0]).floor().min(w as f64 - 1.0);
            let y0 = a[1].min(b[1]).min(c[1]).ceil().max(0.0);
            let y1 = a[1].max(b[1]).max(c[1]).floor().min(h as f64 - 1.0);
            (x0 <= x1 && y0 <= y1).then_some([x0 as u32, x1 as u32, y0 as u32, y1 as u32])
        })
        .collect();
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); n_strips];
    for (i, b) in boxes.iter().enumerate() {
        if let Some([_, _, y0, y1]) = b {
            for s in (y0 / STRIP_ROWS)..=(y1 / STRIP_ROWS) {
                bins[s as usize].push(i as u32);
            }
        }
    }
    // 3. Scan conversion per strip: nearest triangle by interpolated 1/z.
    let npx = (w * h) as usize;
    let mut tri = vec![NO_TRIANGLE; npx];
    let strip_len = (STRIP_ROWS * w) as usize;
    tri.par_chunks_mut(strip_len)
        .zip(bins.par_iter())
        .enumerate()
        .for_each(|(s, (tri_strip, list))| {
            let row0 = s as u32 * STRIP_ROWS;
            let rows = (tri_strip.len() / w as usize) as u32;
            let mut inv_z = vec![0.0f64; tri_strip.len()];
            for &ti in list {
                let t = scene.triangles[ti as usize];
                let Some([bx0, bx1, by0, by1]) = boxes[ti as usize] else { continue };
                let (Some(a), Some(b), Some(c)) = (uv[t[0] as usize], uv[t[1] as usize], uv[t[2] as usize]) else {
                    continue;
                };
                let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
                if area.abs() < 1e-12 {
                    continue;
                }
                let iz = [
                    1.0 / p_cam[t[0] as usize].z,
                    1.0 / p_cam[t[1] as usize].z,
                    1.0 / p_cam[t[2] as usize].z,
                ];
                let y_lo = by0.max(row0);
                let y_hi = by1.min(row0 + rows - 1);
                for y in y_lo..=y_hi {
                    let py = y as f64;
                    for x in bx0..=bx1 {
                        let px = x as f64;
                        let w0 = ((b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)) / area;
                        let w1 = ((c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)) / area;
                        let w2 = 1.0 - w0 - w1;
                        if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                            continue;
                        }
                        let z_inv = w0 * iz[0] + w1 * iz[1] + w2 * iz[2];
                        let k = ((y - row0) * w + x) as usize;
                        if z_inv > inv_z[k] {
                            inv_z[k] = z_inv;
                            tri_strip[k] = ti;
                        }
                    }
                }
            }
        });
    // 4. Exact depth and barycentrics: the pixel's ray against the visible triangle's plane.
    let mut z_m = vec![0.0f32; npx];
    let mut bary = vec![[0.0f32; 3]; npx];
    let mut cos_incidence = vec![0.0f32; npx];
    z_m.par_iter_mut()
        .zip(bary.par_iter_mut())
        .zip(cos_incidence.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((z, bc), ci))| {
            let ti = tri[i];
            if ti == NO_TRIANGLE {
                return;
            }
            let t = scene.triangles[ti as usize];
            let (a, b, c) = (
                p_cam[t[0] as usize].coords,
                p_cam[t[1] as usize].coords,
                p_cam[t[2] as usize].coords,
            );
            let r = Vector3::new(rays[i][0], rays[i][1], 1.0);
            let n = (b - a).cross(&(c - a));
            let nr = n.dot(&r);
            let n_len = n.norm();
            let mut depth = if nr.abs() > 1e-12 { n.dot(&a) / nr } else { 0.0 };
            if !(depth > 0.0 && depth.is_finite()) {
                // Edge-on triangle: fall back to the mean vertex depth.
                depth = (a.z + b.z + c.z) / 3.0;
            }
            let p = r * depth;
            // Barycentrics by sub-triangle areas (projected onto the normal), clamped into the triangle.
            let nn = if n_len > 0.0 { n / n_len } else { Vector3::z() };
            let area = |p0: &Vector3, p1: &Vector3, p2: &Vector3| (p1 - p0).cross(&(p2 - p0)).dot(&nn);
            let total = area(&a, &b, &c);
            let mut l = if total.abs() > 1e-18 {
                [area(&p, &b, &c) / total, area(&a, &p, &c) / total, area(&a, &b, &p) / total]
            } else {
                [1.0 / 3.0; 3]
            };
            for v in &mut l {
                *v = v.clamp(0.0, 1.0);
            }
            let s = l[0] + l[1] + l[2];
            if s > 0.0 {
                for v in &mut l {
                    *v /= s;
                }
            }
            *z = depth as f32;
            *bc = [l[0] as f32, l[1] as f32, l[2] as f32];
            *ci = if n_len > 0.0 { (nr.abs() / (n_len * r.norm())) as f32 } else { 0.0 };
        });
    Visibility {
        width: w,
        height: h,
        tri,
        z_m,
        bary,
        cos_incidence,
    }
}
