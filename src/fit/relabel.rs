//! A frame's fused cloud relabelled from the fitted bodies (seed 000 §3.6), for the whole scene:
//! limb points a claim moved between persons move at full resolution too, each fitted person's
//! points take the fit's labels ([`super::refine_labels`]), and background points on a fitted
//! body are claimed by it ([`super::claim_background`]).

use super::{claim_background, refine_labels, FitConfig, FrameFit};
use crate::body::BodyModel;
use crate::cloud::{LabelledCloud, NO_PERSON};
use crate::geom::Vector3;
use std::collections::HashSet;

/// The fused full-resolution cloud `fused` (person ids as in `fits`) after refinement.
/// `claim_cell_m` is the cell size that carries a moved limb point's claim to the
/// full-resolution points around it: the fusion's down-sampling voxel (the moved points are
/// down-sampled ones).
pub fn refine_frame_cloud(model: &BodyModel, cfg: &FitConfig, fused: &LabelledCloud, fits: &FrameFit, claim_cell_m: f64) -> LabelledCloud {
    let mut cloud = fused.clone();
    move_claimed_points(&mut cloud, fits, claim_cell_m);
    // Persons from `cloud` (after the claims), parts and positions from `fused`.
    for (k, r) in &fits.persons {
        let Ok(f) = r else { continue };
        let idx: Vec<usize> = (0..fused.points.len()).filter(|&i| cloud.points[i].person == *k).collect();
        let pts: Vec<Vector3> = idx.iter().map(|&i| fused.points[i].point().coords).collect();
        let input: Vec<u8> = idx.iter().map(|&i| fused.points[i].part).collect();
        let rule = cfg.refinement_rule(f.report.sides_resolved);
        let out = refine_labels(&f.output.vertices, model.vertex_parts(), &pts, &input, &rule);
        for (&i, l) in idx.iter().zip(out) {
            cloud.points[i].part = l;
        }
    }
    claim_background_points(model, cfg, fused, &mut cloud, fits);
    cloud
}

/// Limb points the fit moved between persons: the full-resolution points of the same person
/// and part within one cell of a moved point move with it.
fn move_claimed_points(cloud: &mut LabelledCloud, fits: &FrameFit, cell_m: f64) {
    let inv = 1.0 / cell_m.max(1e-3) as f32;
    let key = |p: &[f32; 3]| {
        [
            (p[0] * inv).floor() as i32,
            (p[1] * inv).floor() as i32,
            (p[2] * inv).floor() as i32,
        ]
    };
    for c in &fits.claims {
        let cells: HashSet<[i32; 3]> = c.points.iter().map(key).collect();
        for p in cloud.points.iter_mut().filter(|p| p.person == c.from && p.part == c.part) {
            let k = key(&p.p_world);
            let near = (-1..=1).any(|dx| (-1..=1).any(|dy| (-1..=1).any(|dz| cells.contains(&[k[0] + dx, k[1] + dy, k[2] + dz]))));
            if near {
                p.person = c.to;
            }
        }
    }
}

/// Background points on a fitted body: each to the nearest body that claims it.
fn claim_background_points(model: &BodyModel, cfg: &FitConfig, fused: &LabelledCloud, cloud: &mut LabelledCloud, fits: &FrameFit) {
    let bg: Vec<usize> = (0..fused.points.len())
        .filter(|&i| fused.points[i].person == NO_PERSON && fused.points[i].part == 0)
        .collect();
    let pts: Vec<Vector3> = bg.iter().map(|&i| fused.points[i].point().coords).collect();
    let mut best: Vec<Option<(u8, f64, u16)>> = vec![None; bg.len()];
    for (k, r) in &fits.persons {
        let Ok(f) = r else { continue };
        let claimed = claim_background(&f.output.vertices, model.vertex_parts(), &pts, cfg.refinement.claim_distance_m);
        for (b, c) in best.iter_mut().zip(claimed) {
            if let Some((part, d)) = c {
                if b.is_none_or(|(_, bd, _)| d < bd) {
                    *b = Some((part, d, *k));
                }
            }
        }
    }
    for (&i, b) in bg.iter().zip(best) {
        if let Some((part, _, k)) = b {
            cloud.points[i].part = part;
            cloud.points[i].person = k;
        }
    }
}
