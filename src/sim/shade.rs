//! Colour shading and ground-truth label images from a [`Visibility`] buffer.

use super::raster::{RenderScene, Visibility, NO_TRIANGLE};
use crate::geom::{Isometry3, Point3, Vector3};
use crate::image::{LabelImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// Directional lights plus ambient, in the world frame.
#[derive(Clone, Debug)]
pub struct Lighting {
    pub ambient: f32,
    /// (unit direction *towards* the light, intensity).
    pub lights: Vec<(Vector3, f32)>,
    /// A light at the camera (fills what the room lights miss), intensity.
    pub headlight: f32,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            ambient: 0.30,
            lights: vec![
                (Vector3::new(0.35, -0.25, 1.0).normalize(), 0.55),
                (Vector3::new(-0.6, 0.5, 0.6).normalize(), 0.25),
            ],
            headlight: 0.15,
        }
    }
}

fn interp3(v: &[Vector3], t: [u32; 3], b: [f32; 3]) -> Vector3 {
    v[t[0] as usize] * b[0] as f64 + v[t[1] as usize] * b[1] as f64 + v[t[2] as usize] * b[2] as f64
}

/// Shaded linear-ish sRGB colour per pixel (floats in [0, 1]); `background` where nothing is seen.
pub fn shade(scene: &RenderScene, vis: &Visibility, rays: &[[f64; 2]], world_from_cam: &Isometry3, lighting: &Lighting) -> Vec<[f32; 3]> {
    let background = [0.2f32, 0.2, 0.22];
    let cam_centre = Point3::from(world_from_cam.translation.vector);
    (0..vis.tri.len())
        .into_par_iter()
        .map(|i| {
            let ti = vis.tri[i];
            if ti == NO_TRIANGLE {
                return background;
            }
            let t = scene.triangles[ti as usize];
            let b = vis.bary[i];
            let mat = &scene.materials[scene.tri_material[ti as usize] as usize];
            let tex = [0, 1, 2]
                .map(|k| scene.tex[t[0] as usize][k] * b[0] + scene.tex[t[1] as usize][k] * b[1] + scene.tex[t[2] as usize][k] * b[2]);
            let albedo = mat.albedo(tex);
            let p_world = world_from_cam * Point3::new(rays[i][0] * vis.z_m[i] as f64, rays[i][1] * vis.z_m[i] as f64, vis.z_m[i] as f64);
            let to_cam = (cam_centre - p_world).normalize();
            let mut n = interp3(&scene.normals, t, b);
            let nl = n.norm();
            n = if nl > 0.0 { n / nl } else { to_cam };
            if n.dot(&to_cam) < 0.0 {
                n = -n;
            }
            let mut diffuse = lighting.ambient + lighting.headlight * n.dot(&to_cam).max(0.0) as f32;
            let mut spec = 0.0f32;
            for (l, intensity) in &lighting.lights {
                let d = n.dot(l).max(0.0) as f32;
                diffuse += intensity * d;
                if mat.specular > 0.0 && d > 0.0 {
                    let hv = (l + to_cam).normalize();
                    spec += mat.specular * intensity * (n.dot(&hv).max(0.0) as f32).powi(24);
                }
            }
            [0, 1, 2].map(|k| albedo[k] * diffuse + spec)
        })
        .collect()
}

/// Box-downsamples a `factor`-times supersampled float image, applies vignetting and read noise,
/// and quantises to 8-bit RGB.
pub fn finish_color(hi: &[[f32; 3]], width: u32, height: u32, factor: u32, sigma: f64, vignetting: f64, seed: u64) -> RgbImage {
    let hw = (width * factor) as usize;
    let mut out = RgbImage::new(width, height, 3);
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let r_corner2 = cx * cx + cy * cy;
    out.data.par_chunks_mut((width * 3) as usize).enumerate().for_each(|(v, row)| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (v as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let noise = Normal::new(0.0, sigma.max(1e-9)).ok();
        for u in 0..width as usize {
            let mut acc = [0.0f32; 3];
            for dy in 0..factor as usize {
                for dx in 0..factor as usize {
                    let p = hi[(v * factor as usize + dy) * hw + u * factor as usize + dx];
                    for k in 0..3 {
                        acc[k] += p[k];
                    }
                }
            }
            let n = (factor * factor) as f32;
            let r2 = ((u as f64 - cx).powi(2) + (v as f64 - cy).powi(2)) / r_corner2;
            let vig = (1.0 - vignetting * r2) as f32;
            for k in 0..3 {
                let mut val = acc[k] / n * vig * 255.0;
                if sigma > 0.0 {
                    if let Some(nd) = &noise {
                        val += nd.sample(&mut rng) as f32;
                    }
                }
                row[u * 3 + k] = val.round().clamp(0.0, 255.0) as u8;
            }
        }
    });
    out
}

/// Per-pixel (part, instance) at full (possibly supersampled) resolution.
fn raw_labels(scene: &RenderScene, vis: &Visibility) -> Vec<(u8, u8)> {
    vis.tri
        .par_iter()
        .zip(vis.bary.par_iter())
        .map(|(&ti, b)| {
            if ti == NO_TRIANGLE {
                return (0, 0);
            }
            let inst = scene.tri_instance[ti as usize];
            if inst == 0 {
                return (0, 0);
            }
            let t = scene.triangles[ti as usize];
            let k = if b[0] >= b[1] && b[0] >= b[2] {
                0
            } else if b[1] >= b[2] {
                1
            } else {
                2
            };
            (scene.parts[t[k] as usize], inst.min(255) as u8)
        })
        .collect()
}

/// Ground-truth part and instance images at `width × height` from a `factor`-supersampled
/// visibility buffer (majority vote of the sub-samples; ties go to the first).
pub fn label_images(scene: &RenderScene, vis: &Visibility, width: u32, height: u32, factor: u32) -> (LabelImage, LabelImage) {
    let raw = raw_labels(scene, vis);
    let f = factor as usize;
    let hw = width as usize * f;
    let mut parts = LabelImage::new(width, height, 1);
    let mut inst = LabelImage::new(width, height, 1);
    parts
        .data
        .par_chunks_mut(width as usize)
        .zip(inst.data.par_chunks_mut(width as usize))
        .enumerate()
        .for_each(|(v, (prow, irow))| {
            let mut samples: Vec<(u8, u8)> = Vec::with_capacity(f * f);
            for u in 0..width as usize {
                samples.clear();
                for dy in 0..f {
                    for dx in 0..f {
                        samples.push(raw[(v * f + dy) * hw + u * f + dx]);
                    }
                }
                let mut best = samples[0];
                let mut best_n = 0;
                for s in &samples {
                    let n = samples.iter().filter(|x| *x == s).count();
                    if n > best_n {
                        best_n = n;
                        best = *s;
                    }
                }
                prow[u] = best.0;
                irow[u] = best.1;
            }
        });
    (parts, inst)
}

/// A deterministic per-image seed from the recording seed and what is being rendered.
pub fn image_seed(seed: u64, frame: usize, camera: usize, stream: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0000_0000_0000);
    rng.set_stream(((frame as u64) << 24) ^ ((camera as u64) << 8) ^ stream);
    rng.random()
}
