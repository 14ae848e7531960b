//! Per-point person labels from the merged 3D boxes, with the rule for overlapping boxes.

use super::{FuseConfig, PersonBox3, ViewInput};
use crate::cloud::NO_PERSON;
use crate::parts::NUM_PARTS;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How overlapping boxes (people close together) are resolved, in 2D (a part centre inside
/// several detection boxes, Algorithm 1) and in 3D (a point inside several persons' boxes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverlapRule {
    /// Seed 003's rule, in 2D and 3D: the box whose centre is nearest.
    NearestBoxCentre,
    /// Uses which part the point is. 2D: the detection where the part centre sits where that
    /// part sits in a person's box (head near the top, feet at the bottom: see
    /// [`super::boxes::part_layout_v`]), so an occluded person's parts are not split between two
    /// boxes by distance to their centres. 3D: of the persons whose detections in the point's
    /// own view hold its pixel (a person not detected there stays a candidate), the one whose
    /// centroid of the *same part* is nearest, that centroid computed from the person's points that no other box holds (a
    /// skeleton-like prior in the spirit of seed 001: "the label of the closest individual"),
    /// falling back to the nearest box centre when a candidate has no such points.
    #[default]
    PartAware,
}

/// The fused label of one input point: view (position in the frame set), index of the point in
/// that view, its part and person.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct PointAssignment {
    pub view: u8,
    pub index: u32,
    pub part: u8,
    pub person: u16,
}

/// Result of [`label_points`].
#[derive(Clone, Debug, Default)]
pub struct Labelled {
    /// One entry per body-labelled input point (outliers: part 0, [`NO_PERSON`]).
    pub assignments: Vec<PointAssignment>,
    pub outside: usize,
    pub ambiguous: usize,
}

const AMBIGUOUS: u16 = NO_PERSON - 1;

/// Labels every body-labelled point of every view with the person whose box (grown by
/// `box_margin_m`) holds it; see [`OverlapRule`] for points held by several boxes.
pub fn label_points(views: &[ViewInput], boxes: &[PersonBox3], cfg: &FuseConfig) -> Labelled {
    let body: Vec<Vec<u32>> = views.iter().map(|v| super::boxes::body_indices(v.points)).collect();
    label_points_indexed(views, &body, boxes, cfg)
}

/// [`label_points`] given each view's body-point indices ([`super::boxes::body_indices`]).
pub fn label_points_indexed(views: &[ViewInput], body: &[Vec<u32>], boxes: &[PersonBox3], cfg: &FuseConfig) -> Labelled {
    let margin = cfg.box_margin_m;
    let nb = boxes.len();
    // The grown boxes in f32, rounded outwards (the exact test decides the points near a face).
    let grown: Vec<([f32; 3], [f32; 3])> = boxes
        .iter()
        .map(|b| {
            let lo = [b.p_min.x - margin, b.p_min.y - margin, b.p_min.z - margin].map(|v| (v as f32).next_down());
            let hi = [b.p_max.x + margin, b.p_max.y + margin, b.p_max.z + margin].map(|v| (v as f32).next_up());
            (lo, hi)
        })
        .collect();
    // Pass 1 (parallel over views): single-box points, and per (person, part) sums of them.
    let per_view: Vec<(Vec<PointAssignment>, Vec<[f64; 4]>)> = views
        .par_iter()
        .enumerate()
        .map(|(vi, v)| {
            let mut sums = vec![[0.0f64; 4]; nb * NUM_PARTS];
            let idx: &[u32] = body.get(vi).map(|b| b.as_slice()).unwrap_or(&[]);
            let mut out = Vec::with_capacity(idx.len());
            for &i in idx {
                let Some(p) = v.points.get(i as usize) else { continue };
                if p.part == 0 {
                    continue;
                }
                let mut found = NO_PERSON;
                let q = &p.p_world;
                for (b, (bx, (lo, hi))) in boxes.iter().zip(&grown).enumerate() {
                    let near = q[0] >= lo[0] && q[1] >= lo[1] && q[2] >= lo[2] && q[0] <= hi[0] && q[1] <= hi[1] && q[2] <= hi[2];
                    if near && bx.contains(q, margin) {
                        found = if found == NO_PERSON { b as u16 } else { AMBIGUOUS };
                        if found == AMBIGUOUS {
                            break;
                        }
                    }
                }
                if found != NO_PERSON && found != AMBIGUOUS && (p.part as usize) < NUM_PARTS {
                    let s = &mut sums[found as usize * NUM_PARTS + p.part as usize];
                    s[0] += p.p_world[0] as f64;
                    s[1] += p.p_world[1] as f64;
                    s[2] += p.p_world[2] as f64;
                    s[3] += 1.0;
                }
                let part = if found == NO_PERSON { 0 } else { p.part };
                out.push(PointAssignment {
                    view: vi as u8,
                    index: i as u32,
                    part,
                    person: found,
                });
            }
            (out, sums)
        })
        .collect();
    let mut sums = vec![[0.0f64; 4]; nb * NUM_PARTS];
    let mut assignments = Vec::with_capacity(per_view.iter().map(|v| v.0.len()).sum());
    for (a, s) in per_view {
        assignments.extend(a);
        for (t, s) in sums.iter_mut().zip(s) {
            for k in 0..4 {
                t[k] += s[k];
            }
        }
    }
    // The part's centre per person: first from the Algorithm 1 part centres merged into the
    // person's box (one per view that saw the part: reliable even when the boxes overlap almost
    // everywhere, as for two people side by side), else from the points only that box holds.
    let mut box_sums = vec![[0.0f64; 4]; nb * NUM_PARTS];
    for (b, bx) in boxes.iter().enumerate() {
        for c in &bx.centres {
            if let Some(s) = box_sums.get_mut(b * NUM_PARTS + c.part as usize) {
                s[0] += c.p_world.x;
                s[1] += c.p_world.y;
                s[2] += c.p_world.z;
                s[3] += 1.0;
            }
        }
    }
    let centroid = |b: usize, part: u8| -> Option<[f64; 3]> {
        let k = b * NUM_PARTS + part as usize;
        let s = box_sums
            .get(k)
            .filter(|s| s[3] > 0.0)
            .or_else(|| sums.get(k).filter(|s| s[3] > 0.0))?;
        Some([s[0] / s[3], s[1] / s[3], s[2] / s[3]])
    };
    let d2 = |p: &[f32; 3], c: [f64; 3]| (0..3).map(|k| (p[k] as f64 - c[k]).powi(2)).sum::<f64>();
    // 2D evidence (part-aware rule, points in several boxes only): per view and person, the
    // detections of that view whose part centres went into the person. Such a point cannot
    // belong to a person detected in its view whose detections there do not hold its pixel.
    let part_aware = cfg.overlap == OverlapRule::PartAware;
    let det_ids: Vec<Vec<Vec<usize>>> = if part_aware {
        views
            .iter()
            .map(|v| {
                boxes
                    .iter()
                    .map(|b| {
                        let mut d: Vec<usize> = b
                            .centres
                            .iter()
                            .filter(|c| c.camera_index == v.camera_index)
                            .map(|c| c.detection)
                            .collect();
                        d.sort_unstable();
                        d.dedup();
                        d
                    })
                    .collect()
            })
            .collect()
    } else {
        Vec::new()
    };
    let dets: Vec<Vec<Vec<[f32; 4]>>> = det_ids
        .iter()
        .zip(views)
        .map(|(per_box, v)| {
            per_box
                .iter()
                .map(|d| d.iter().filter_map(|&i| v.detections.get(i).copied()).collect())
                .collect()
        })
        .collect();
    let projectors: Vec<super::proj32::Projector32> = if part_aware {
        views
            .iter()
            .map(|v| super::proj32::Projector32::new(&v.camera.color, &v.camera.color_from_world()))
            .collect()
    } else {
        Vec::new()
    };
    // A point whose label came from a detection's crop (per-person parsing: the view point's
    // `person` holds that detection's index) can only go to a person that detection went into.
    let allowed = |view: usize, b: usize, px: Option<(f32, f32, f32)>, det: u16| -> bool {
        let Some(d) = dets.get(view).and_then(|d| d.get(b)) else {
            return true;
        };
        if det != NO_PERSON {
            if let Some(ids) = det_ids.get(view).and_then(|d| d.get(b)).filter(|ids| !ids.is_empty()) {
                return ids.contains(&(det as usize));
            }
        }
        d.is_empty() || px.is_none_or(|(u, v, _)| d.iter().any(|r| u >= r[0] && u <= r[2] && v >= r[1] && v <= r[3]))
    };
    // Pass 2 (parallel): the ambiguous points, with the part centres tabulated once.
    let table: Vec<Option<[f64; 3]>> = (0..nb * NUM_PARTS)
        .map(|k| centroid(k / NUM_PARTS, (k % NUM_PARTS) as u8))
        .collect();
    let centroid = |b: usize, part: u8| -> Option<[f64; 3]> { table.get(b * NUM_PARTS + part as usize).copied().flatten() };
    let (outside, ambiguous) = assignments
        .par_iter_mut()
        .with_min_len(4096)
        .map(|a| {
            if a.person == NO_PERSON {
                return (1usize, 0usize);
            }
            if a.person != AMBIGUOUS {
                return (0, 0);
            }
            let p = &views[a.view as usize].points[a.index as usize];
            let px = projectors.get(a.view as usize).and_then(|pr| pr.project(&p.p_world));
            let in_box = |b: &usize| boxes[*b].contains(&p.p_world, margin);
            let in_2d = (0..nb)
                .filter(in_box)
                .filter(|&b| allowed(a.view as usize, b, px, p.person))
                .count();
            let candidates = (0..nb)
                .filter(in_box)
                .filter(|&b| in_2d == 0 || allowed(a.view as usize, b, px, p.person));
            let by_part = part_aware && candidates.clone().all(|b| centroid(b, p.part).is_some());
            let best = candidates.min_by(|&x, &y| {
                let key = |b: usize| match (by_part, centroid(b, p.part)) {
                    (true, Some(c)) => d2(&p.p_world, c),
                    _ => {
                        let m = &boxes[b].p_mean;
                        d2(&p.p_world, [m.x, m.y, m.z])
                    }
                };
                key(x).total_cmp(&key(y))
            });
            a.person = best.map(|b| b as u16).unwrap_or(NO_PERSON);
            if a.person == NO_PERSON {
                a.part = 0;
            }
            (0, 1)
        })
        .reduce(|| (0, 0), |x, y| (x.0 + y.0, x.1 + y.1));
    Labelled {
        assignments,
        outside,
        ambiguous,
    }
}

/// Label completion's candidates per person: of each view's unseen points (indices into its
/// points, see [`super::boxes::body_and_unseen_indices`]), those inside a person's box grown by
/// `box_margin_m`, as (view, index); a point inside several boxes goes to the nearest box mean.
pub fn unseen_by_person(views: &[ViewInput], unseen: &[Vec<u32>], boxes: &[PersonBox3], cfg: &FuseConfig) -> Vec<Vec<(u8, u32)>> {
    let nb = boxes.len();
    let margin = cfg.box_margin_m;
    let grown: Vec<([f32; 3], [f32; 3], [f32; 3])> = boxes
        .iter()
        .map(|b| {
            let f = |p: &crate::geom::Point3, d: f64| [(p.x + d) as f32, (p.y + d) as f32, (p.z + d) as f32];
            (f(&b.p_min, -margin), f(&b.p_max, margin), f(&b.p_mean, 0.0))
        })
        .collect();
    let per_view: Vec<Vec<Vec<(u8, u32)>>> = views
        .par_iter()
        .enumerate()
        .map(|(vi, v)| {
            let mut out = vec![Vec::new(); nb];
            let idx: &[u32] = unseen.get(vi).map(|u| u.as_slice()).unwrap_or(&[]);
            for &i in idx {
                let Some(p) = v.points.get(i as usize) else { continue };
                let q = &p.p_world;
                let mut best: Option<(usize, f32)> = None;
                for (b, (lo, hi, m)) in grown.iter().enumerate() {
                    if (0..3).all(|k| q[k] >= lo[k] && q[k] <= hi[k]) {
                        let d = (0..3).map(|k| (q[k] - m[k]).powi(2)).sum::<f32>();
                        if best.is_none_or(|(_, bd)| d < bd) {
                            best = Some((b, d));
                        }
                    }
                }
                if let Some((b, _)) = best {
                    out[b].push((vi as u8, i));
                }
            }
            out
        })
        .collect();
    let mut out = vec![Vec::new(); nb];
    for v in per_view {
        for (b, c) in v.into_iter().enumerate() {
            out[b].extend(c);
        }
    }
    out
}
