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
    /// boxes by distance to their centres. 3D: the person whose centroid of the *same part* is
    /// nearest, that centroid computed from the person's points that no other box holds (a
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
    let margin = cfg.box_margin_m;
    let nb = boxes.len();
    // Pass 1 (parallel over views): single-box points, and per (person, part) sums of them.
    let per_view: Vec<(Vec<PointAssignment>, Vec<[f64; 4]>)> = views
        .par_iter()
        .enumerate()
        .map(|(vi, v)| {
            let mut sums = vec![[0.0f64; 4]; nb * NUM_PARTS];
            let mut out = Vec::new();
            for (i, p) in v.points.iter().enumerate() {
                if p.part == 0 {
                    continue;
                }
                let mut found = NO_PERSON;
                for (b, bx) in boxes.iter().enumerate() {
                    if bx.contains(&p.p_world, margin) {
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
    let centroid = |b: usize, part: u8| -> Option<[f64; 3]> {
        let s = sums.get(b * NUM_PARTS + part as usize)?;
        (s[3] > 0.0).then(|| [s[0] / s[3], s[1] / s[3], s[2] / s[3]])
    };
    let d2 = |p: &[f32; 3], c: [f64; 3]| (0..3).map(|k| (p[k] as f64 - c[k]).powi(2)).sum::<f64>();
    // Pass 2: the ambiguous points.
    let mut outside = 0;
    let mut ambiguous = 0;
    for a in assignments.iter_mut() {
        if a.person == NO_PERSON {
            outside += 1;
            continue;
        }
        if a.person != AMBIGUOUS {
            continue;
        }
        ambiguous += 1;
        let p = &views[a.view as usize].points[a.index as usize];
        let candidates: Vec<usize> = (0..nb).filter(|&b| boxes[b].contains(&p.p_world, margin)).collect();
        let by_part = cfg.overlap == OverlapRule::PartAware && candidates.iter().all(|&b| centroid(b, p.part).is_some());
        let best = candidates.iter().copied().min_by(|&x, &y| {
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
    }
    Labelled {
        assignments,
        outside,
        ambiguous,
    }
}
