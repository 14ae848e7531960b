//! Ground-truth-first synthetic clouds for testing and benchmarking the fitter without the
//! simulator: sample body parameters (adult shapes, varied poses), pose the model, sample its
//! surface uniformly, keep what a ring of virtual depth cameras sees (facing normal + a z-buffer
//! at the cameras' resolution for self-occlusion), add Gaussian noise, wrong labels and outliers.
//! Everything is seeded and deterministic.

use super::sample::sample_surface;
use crate::body::{BodyModel, BodyOutput, BodyParams};
use crate::cloud::LabelledPoint;
use crate::geom::{Point3, Rotation3, Vector3};
use crate::parts::Part;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// How a synthetic cloud is made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthConfig {
    /// Number of cameras on a ring around the person, looking at its centre.
    pub cameras: usize,
    pub camera_distance_m: f64,
    pub camera_height_m: f64,
    /// Focal length and image size of each virtual camera (z-buffer resolution).
    pub focal_px: f64,
    pub width_px: usize,
    pub height_px: usize,
    /// Surface samples before visibility.
    pub surface_samples: usize,
    /// Depth noise σ (m), isotropic.
    pub noise_sigma_m: f64,
    /// Clothing: samples of the torso, upper arms and legs are pushed out along the surface
    /// normal by up to this much (m; 0 = a naked body): the offset varies smoothly between 0
    /// (cloth touching the body) and the maximum (folds, loose cloth) with a 0.2 m wavelength.
    /// The ground truth stays the naked body.
    pub clothing_offset_m: f64,
    /// Fraction of points given a wrong (random other) body part.
    pub wrong_label_fraction: f64,
    /// Outliers added, as a fraction of the visible points, uniform in the body's box + 0.2 m.
    pub outlier_fraction: f64,
    /// Standard deviation of the random joint angles (rad) of the limbs; spine/neck get a third.
    pub pose_sigma_rad: f64,
    /// Remove left/right from limb labels (as a Pascal-Person-Part parser would: all limbs
    /// become the left canonical part).
    pub drop_sides: bool,
    /// Adult body height range (m) for the shape sampling.
    pub min_height_m: f64,
    pub max_height_m: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            cameras: 3,
            camera_distance_m: 3.0,
            camera_height_m: 1.2,
            focal_px: 500.0,
            width_px: 640,
            height_px: 480,
            surface_samples: 20000,
            noise_sigma_m: 0.005,
            clothing_offset_m: 0.0,
            wrong_label_fraction: 0.03,
            outlier_fraction: 0.02,
            pose_sigma_rad: 0.35,
            drop_sides: false,
            min_height_m: 1.55,
            max_height_m: 1.95,
        }
    }
}

/// A synthetic person: ground truth and what the cameras saw.
#[derive(Clone, Debug)]
pub struct SynthPerson {
    pub gt_params: BodyParams,
    pub gt: BodyOutput,
    pub points: Vec<LabelledPoint>,
    /// The true part of every point (0 for outliers).
    pub gt_labels: Vec<u8>,
}

/// Height (extent along the model's longest rest axis) of a body with these betas at rest.
pub fn body_height_m(model: &BodyModel, betas: &[f64]) -> f64 {
    let mut p = BodyParams::zeros(model);
    let n = p.betas.len().min(betas.len());
    p.betas[..n].copy_from_slice(&betas[..n]);
    let out = model.forward(&p);
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in &out.vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    (hi - lo).max()
}

fn up_axis(model: &BodyModel) -> Vector3 {
    let out = model.forward(&BodyParams::zeros(model));
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in &out.vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let mut u = Vector3::zeros();
    u[(hi - lo).imax()] = 1.0;
    u
}

/// Samples adult shapes (the first coefficient is mostly size; it is drawn so the height is in
/// range, the others from N(0, 0.5²)) and a random pose of the given free joints (the root's
/// yaw is uniform, the limbs N(0, σ²) per axis-angle component).
pub fn sample_params(model: &BodyModel, free_joints: &[usize], cfg: &SynthConfig, rng: &mut impl Rng) -> BodyParams {
    let mut p = BodyParams::zeros(model);
    let n01 = Normal::new(0.0, 1.0).unwrap_or_else(|_| unreachable!());
    let nb = p.betas.len();
    let mut best = (f64::INFINITY, vec![0.0; nb]);
    for _ in 0..30 {
        let betas: Vec<f64> = (0..nb)
            .map(|b| if b == 0 { n01.sample(rng) } else { 0.5 * n01.sample(rng) })
            .collect();
        let h = body_height_m(model, &betas);
        let miss = if h < cfg.min_height_m {
            cfg.min_height_m - h
        } else if h > cfg.max_height_m {
            h - cfg.max_height_m
        } else {
            0.0
        };
        if miss < best.0 {
            best = (miss, betas);
        }
        if miss == 0.0 {
            break;
        }
    }
    p.betas = best.1;
    let names = model.joint_names();
    for &j in free_joints.iter().filter(|&&j| j != 0) {
        let n = names[j].to_ascii_lowercase();
        let s =
            if n.starts_with("spine") || n.starts_with("neck") || n == "head" || n.starts_with("clavicle") || n.starts_with("shoulder01") {
                cfg.pose_sigma_rad / 3.0
            } else {
                cfg.pose_sigma_rad
            };
        p.pose[j] = Vector3::new(s * n01.sample(rng), s * n01.sample(rng), s * n01.sample(rng));
    }
    let up = up_axis(model);
    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
    p.pose[0] = up * yaw + Vector3::new(0.05 * n01.sample(rng), 0.05 * n01.sample(rng), 0.05 * n01.sample(rng));
    p.transl = Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), 0.0);
    p
}

/// Poses `params` and renders the cloud the cameras see.
pub fn render(model: &BodyModel, params: &BodyParams, cfg: &SynthConfig, rng: &mut impl Rng, person: u16) -> SynthPerson {
    let gt = model.forward(params);
    let samples = sample_surface(&gt.vertices, model.faces(), model.vertex_parts(), cfg.surface_samples, rng.random());
    let up = up_axis(model);
    let centre = gt.vertices.iter().map(|v| v.coords).sum::<Vector3>() / gt.vertices.len().max(1) as f64;
    // A horizontal reference direction orthogonal to up.
    let h0 = if up.x.abs() < 0.9 {
        up.cross(&Vector3::x()).normalize()
    } else {
        up.cross(&Vector3::y()).normalize()
    };
    let phase = rng.random_range(0.0..std::f64::consts::TAU);
    let floor = gt.vertices.iter().map(|v| v.coords.dot(&up)).fold(f64::INFINITY, f64::min);
    let mut seen_by: Vec<Option<u8>> = vec![None; samples.len()];
    for c in 0..cfg.cameras {
        let ang = phase + c as f64 * std::f64::consts::TAU / cfg.cameras.max(1) as f64;
        let dir = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(up), ang) * h0;
        let centre_h = centre - up * centre.dot(&up);
        let eye = centre_h + dir * cfg.camera_distance_m + up * (floor + cfg.camera_height_m);
        // Camera frame: z towards the centre, x horizontal, y down.
        let z = (centre - eye).normalize();
        let x = z.cross(&(-up)).normalize();
        let y = z.cross(&x);
        let (w, h) = (cfg.width_px, cfg.height_px);
        let mut zbuf = vec![f64::INFINITY; w * h];
        let proj = |p: &Point3| -> Option<(usize, f64)> {
            let d = p.coords - eye;
            let (xc, yc, zc) = (d.dot(&x), d.dot(&y), d.dot(&z));
            if zc <= 0.1 {
                return None;
            }
            let u = cfg.focal_px * xc / zc + w as f64 / 2.0;
            let v = cfg.focal_px * yc / zc + h as f64 / 2.0;
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                return None;
            }
            Some((v as usize * w + u as usize, zc))
        };
        let vis: Vec<Option<(usize, f64)>> = samples
            .iter()
            .map(|s| {
                if s.normal.dot(&(eye - s.p.coords)) > 0.0 {
                    proj(&s.p)
                } else {
                    None
                }
            })
            .collect();
        for (pix, zc) in vis.iter().flatten() {
            if *zc < zbuf[*pix] {
                zbuf[*pix] = *zc;
            }
        }
        for (i, v) in vis.iter().enumerate() {
            if let Some((pix, zc)) = v {
                if *zc <= zbuf[*pix] + 0.015 && seen_by[i].is_none() {
                    seen_by[i] = Some(c as u8);
                }
            }
        }
    }
    let noise = Normal::new(0.0, cfg.noise_sigma_m.max(0.0)).unwrap_or_else(|_| unreachable!());
    let body_parts = Part::body();
    let mut points = Vec::new();
    let mut gt_labels = Vec::new();
    let relabel = |p: Part| -> u8 {
        let p = if cfg.drop_sides && p.side() == crate::parts::Side::Right {
            p.mirrored()
        } else {
            p
        };
        p as u8
    };
    for (s, cam) in samples.iter().zip(&seen_by) {
        let Some(cam) = cam else { continue };
        let clothed = matches!(
            s.part,
            Part::Torso
                | Part::UpperArmLeft
                | Part::UpperArmRight
                | Part::UpperLegLeft
                | Part::UpperLegRight
                | Part::LowerLegLeft
                | Part::LowerLegRight
        );
        let offset = if clothed {
            let w = std::f64::consts::TAU / 0.2;
            let p = s.p.coords;
            let f = 0.5 + 0.5 * (w * p.x + 1.0).sin() * (w * p.y + 2.0).sin() * (w * p.z).cos();
            cfg.clothing_offset_m * f * s.normal
        } else {
            Vector3::zeros()
        };
        let q = s.p.coords + offset + Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng));
        let mut part = s.part;
        if rng.random::<f64>() < cfg.wrong_label_fraction {
            let k = rng.random_range(0..body_parts.len());
            part = body_parts[k];
        }
        points.push(LabelledPoint {
            p_world: [q.x as f32, q.y as f32, q.z as f32],
            rgb: [128, 128, 128],
            part: relabel(part),
            person,
            camera: *cam,
        });
        gt_labels.push(s.part as u8);
    }
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in &gt.vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let n_out = (points.len() as f64 * cfg.outlier_fraction).round() as usize;
    for _ in 0..n_out {
        let q = Vector3::new(
            rng.random_range(lo.x - 0.2..hi.x + 0.2),
            rng.random_range(lo.y - 0.2..hi.y + 0.2),
            rng.random_range(lo.z - 0.2..hi.z + 0.2),
        );
        let part = body_parts[rng.random_range(0..body_parts.len())];
        points.push(LabelledPoint {
            p_world: [q.x as f32, q.y as f32, q.z as f32],
            rgb: [255, 0, 0],
            part: relabel(part),
            person,
            camera: 0,
        });
        gt_labels.push(0);
    }
    SynthPerson {
        gt_params: params.clone(),
        gt,
        points,
        gt_labels,
    }
}

/// `n` synthetic persons from one seed.
pub fn persons(model: &BodyModel, free_joints: &[usize], cfg: &SynthConfig, n: usize, seed: u64) -> Vec<SynthPerson> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let p = sample_params(model, free_joints, cfg, &mut rng);
            render(model, &p, cfg, &mut rng, i as u16)
        })
        .collect()
}
