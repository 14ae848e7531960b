//! Kinect-like depth error model, applied to the exact depth of a [`Visibility`] buffer.
//!
//! Per pixel, in this order (all off with `enabled: false`, which leaves the exact depth
//! rounded to the depth unit):
//! 1. Depth edges: a pixel whose 4-neighbour differs by more than `edge_relative_jump · z`
//!    (or sees nothing) becomes a flying pixel (a depth between it and that neighbour) with
//!    `flying_pixel_prob`, or reads no return with `edge_dropout_prob`.
//! 2. Missing returns: the returned signal `IR reflectivity · cos(incidence) / z²` below
//!    `min_signal` reads 0; between `min_signal` and `full_signal` a return has a linearly
//!    rising probability (dark clothing, hair and grazing surfaces drop out).
//! 3. Axial noise: Gaussian, σ = a + b·(z − 0.4)² + c·θ²/(π/2 − θ)² (Nguyen et al. 2012).
//! 4. Isolated random dropouts; the sensor's range limits; quantisation to `units_per_m`.

use super::config::DepthNoiseConfig;
use super::raster::{RenderScene, Visibility, NO_TRIANGLE};
use crate::image::DepthImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Sensor range and units.
#[derive(Clone, Copy, Debug)]
pub struct DepthSensor {
    pub min_depth_m: f64,
    pub max_depth_m: f64,
    pub units_per_m: f64,
}

/// Axial noise σ in metres at depth `z_m` and incidence angle `theta` (radians).
pub fn axial_sigma_m(cfg: &DepthNoiseConfig, z_m: f64, theta: f64) -> f64 {
    let th = theta.clamp(0.0, 1.45);
    let half_pi = std::f64::consts::FRAC_PI_2;
    cfg.axial_sigma_base_m
        + cfg.axial_sigma_quadratic_per_m * (z_m - 0.4).powi(2)
        + cfg.axial_sigma_angle_m * th * th / (half_pi - th).powi(2)
}

/// The measured depth image.
pub fn measure(scene: &RenderScene, vis: &Visibility, cfg: &DepthNoiseConfig, sensor: &DepthSensor, seed: u64) -> DepthImage {
    let (w, h) = (vis.width as usize, vis.height as usize);
    let mut out = DepthImage::new(vis.width, vis.height, 1);
    let z_at = |u: isize, v: isize| -> f64 {
        if u < 0 || v < 0 || u >= w as isize || v >= h as isize {
            return f64::NAN;
        }
        let i = v as usize * w + u as usize;
        if vis.tri[i] == NO_TRIANGLE {
            0.0
        } else {
            vis.z_m[i] as f64
        }
    };
    out.data.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(v as u64);
        for (u, out_px) in row.iter_mut().enumerate() {
            let i = v * w + u;
            if vis.tri[i] == NO_TRIANGLE {
                continue;
            }
            let mut z = vis.z_m[i] as f64;
            if cfg.enabled {
                // 1. Edges.
                let mut worst: Option<f64> = None;
                let mut worst_jump = 0.0;
                for (du, dv) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                    let zn = z_at(u as isize + du, v as isize + dv);
                    if zn.is_nan() {
                        continue;
                    }
                    let jump = if zn == 0.0 { f64::INFINITY } else { (zn - z).abs() };
                    if jump > cfg.edge_relative_jump * z && jump > worst_jump {
                        worst_jump = jump;
                        worst = Some(zn);
                    }
                }
                if let Some(zn) = worst {
                    let r: f64 = rng.random();
                    if r < cfg.edge_dropout_prob || (r < cfg.edge_dropout_prob + cfg.flying_pixel_prob && zn == 0.0) {
                        continue;
                    } else if r < cfg.edge_dropout_prob + cfg.flying_pixel_prob {
                        let a: f64 = rng.random_range(0.15..0.85);
                        z += a * (zn - z);
                    }
                }
                // 2. Returned signal.
                let tri = vis.tri[i] as usize;
                let ir = scene.materials[scene.tri_material[tri] as usize].ir_reflectivity as f64;
                let cos_i = (vis.cos_incidence[i] as f64).clamp(0.0, 1.0);
                let signal = ir * cos_i / (z * z);
                let p_return = if cfg.full_signal > cfg.min_signal {
                    ((signal - cfg.min_signal) / (cfg.full_signal - cfg.min_signal)).clamp(0.0, 1.0)
                } else if signal >= cfg.min_signal {
                    1.0
                } else {
                    0.0
                };
                if rng.random::<f64>() >= p_return {
                    continue;
                }
                // 3. Axial noise.
                let sigma = axial_sigma_m(cfg, z, cos_i.acos());
                let g: f64 = StandardNormal.sample(&mut rng);
                z += sigma * g;
                // 4. Random dropouts.
                if rng.random::<f64>() < cfg.random_dropout_prob {
                    continue;
                }
            }
            if z < sensor.min_depth_m || z > sensor.max_depth_m {
                continue;
            }
            *out_px = (z * sensor.units_per_m).round().clamp(0.0, 65535.0) as u16;
        }
    });
    out
}
