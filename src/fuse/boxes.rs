//! Seed 003 Algorithm 1 (single-view box creator) and the merging of boxes across views.

use super::pieces::NO_PIECE;
use super::{FuseConfig, OverlapRule, ViewInput, ViewNote};
use crate::cloud::NO_PERSON;
use crate::cv::contour::{self, Contour};
use crate::geom::{Point2, Point3};
use crate::image::LabelImage;
use crate::parts::{Part, NUM_PARTS};
use serde::{Deserialize, Serialize};

/// One part region's centre (Algorithm 1's `point`): `[x, y, z, label, id]` plus where it came from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartCentre {
    /// Canonical part id.
    pub part: u8,
    pub p_world: Point3,
    /// Colour-image pixel of the centre (after `iterateToCenter`).
    pub pixel: [f64; 2],
    /// Index of the detection (in its view) that holds the centre.
    pub detection: usize,
    pub camera_index: u8,
}

/// A 3D person box `[p_min, p_max, p_mean]` over the person's part centres (seed 003:
/// `p_mean = (p_min + p_max) / 2`). Membership tests grow it by a margin (see
/// [`PersonBox3::contains`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PersonBox3 {
    pub p_min: Point3,
    pub p_max: Point3,
    pub p_mean: Point3,
    /// The part centres that made the box (after outlier removal).
    pub centres: Vec<PartCentre>,
    /// Cameras whose boxes were merged into this one.
    pub cameras: Vec<u8>,
}

impl PersonBox3 {
    /// Box over the given centres (which must not be empty).
    fn from_centres(centres: Vec<PartCentre>) -> Option<PersonBox3> {
        let first = centres.first()?;
        let mut p_min = first.p_world;
        let mut p_max = first.p_world;
        for c in &centres {
            for k in 0..3 {
                p_min[k] = p_min[k].min(c.p_world[k]);
                p_max[k] = p_max[k].max(c.p_world[k]);
            }
        }
        let p_mean = nalgebra::center(&p_min, &p_max);
        let mut cameras: Vec<u8> = centres.iter().map(|c| c.camera_index).collect();
        cameras.sort_unstable();
        cameras.dedup();
        Some(PersonBox3 {
            p_min,
            p_max,
            p_mean,
            centres,
            cameras,
        })
    }

    /// True when `p` lies in the box grown by `margin_m` on every side.
    #[inline]
    pub fn contains(&self, p: &[f32; 3], margin_m: f64) -> bool {
        (0..3).all(|k| {
            let v = p[k] as f64;
            v >= self.p_min[k] - margin_m && v <= self.p_max[k] + margin_m
        })
    }
}

/// Algorithm 1's output for one view.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewBoxes {
    pub camera_index: u8,
    /// One box per detection that got part centres.
    pub boxes: Vec<PersonBox3>,
    /// Part regions found (contours at least `min_contour_area_px` large).
    pub contours: usize,
    /// Centres held by no detection box (discarded, id = -1).
    pub without_detection: usize,
    /// Centres with no valid depth around them (discarded).
    pub without_depth: usize,
    /// Centres removed as too far from their person's mean.
    pub outliers: usize,
}

/// Per-label bounds (x0, y0, x1, y1 inclusive) of the labels of a part image, as
/// [`contour::label_bounds`] but skipping background 8 pixels at a time (most of a frame is
/// background): one pass. Background (label 0) is not reported (`None`).
pub fn label_bounds(labels: &LabelImage) -> Vec<Option<[u32; 4]>> {
    let c = labels.channels.max(1) as usize;
    let w = labels.width as usize;
    if c != 1 || w == 0 {
        return contour::label_bounds(labels);
    }
    let mut b = [[u32::MAX, u32::MAX, 0u32, 0u32]; 256];
    let mut seen = [false; 256];
    #[inline(always)]
    fn grow(b: &mut [[u32; 4]; 256], seen: &mut [bool; 256], l: u8, x: u32, v: u32) {
        if l != 0 {
            let e = &mut b[l as usize];
            e[0] = e[0].min(x);
            e[1] = e[1].min(v);
            e[2] = e[2].max(x);
            e[3] = e[3].max(v);
            seen[l as usize] = true;
        }
    }
    for (v, row) in labels.data.chunks_exact(w).enumerate() {
        let v = v as u32;
        let mut u = 0usize;
        let mut chunks = row.chunks_exact(8);
        for ch in chunks.by_ref() {
            let word = u64::from_ne_bytes([ch[0], ch[1], ch[2], ch[3], ch[4], ch[5], ch[6], ch[7]]);
            if word != 0 {
                for (j, &l) in ch.iter().enumerate() {
                    grow(&mut b, &mut seen, l, (u + j) as u32, v);
                }
            }
            u += 8;
        }
        for (j, &l) in chunks.remainder().iter().enumerate() {
            grow(&mut b, &mut seen, l, (u + j) as u32, v);
        }
    }
    (0..256).map(|l| (l != 0 && seen[l]).then_some(b[l])).collect::<Vec<_>>()
}

/// Lower arms, hands, lower legs and feet: the parts whose distance bound is relaxed.
pub fn is_lower_limb(part: u8) -> bool {
    use Part::*;
    matches!(
        Part::from_u8(part),
        Some(LowerArmLeft | LowerArmRight | HandLeft | HandRight | LowerLegLeft | LowerLegRight | FootLeft | FootRight)
    )
}

/// Head and torso: a person's core (a person box needs one; two people side by side each have
/// their own).
pub fn is_core(part: u8) -> bool {
    part == Part::Head as u8 || part == Part::Torso as u8
}

/// `iterateToCenter`: the nearest pixel along the horizontal or vertical axis through `centre`
/// for which `inside(x, y)` holds, searching up to `max_steps` pixels each way; when no axis
/// pixel is inside, the contour vertex nearest to the centre (vertices lie on the region).
pub fn iterate_to_center(contour: &Contour, centre: [f64; 2], max_steps: i32, inside: impl Fn(i32, i32) -> bool) -> Option<[f64; 2]> {
    let (cx, cy) = (centre[0].round() as i32, centre[1].round() as i32);
    if inside(cx, cy) {
        return Some([cx as f64, cy as f64]);
    }
    for d in 1..=max_steps.max(1) {
        for (x, y) in [(cx + d, cy), (cx - d, cy), (cx, cy + d), (cx, cy - d)] {
            if inside(x, y) {
                return Some([x as f64, y as f64]);
            }
        }
    }
    contour
        .points
        .iter()
        .min_by(|a, b| {
            let da = (a[0] as f64 - centre[0]).powi(2) + (a[1] as f64 - centre[1]).powi(2);
            let db = (b[0] as f64 - centre[0]).powi(2) + (b[1] as f64 - centre[1]).powi(2);
            da.total_cmp(&db)
        })
        .map(|p| [p[0] as f64, p[1] as f64])
}

/// A body point of one view as seen by its colour camera: pixel (u, v) and colour-camera depth z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelDepth {
    pub u: f32,
    pub v: f32,
    pub z_m: f32,
}

/// `meanDepth`: the depth of the part around `centre` from the samples (of that part) within
/// `radius_px` of it (a square window), the window doubled up to three times when it holds none.
/// Seed 003 takes the mean of the neighbouring depths; this takes their median, because a
/// parser's labels bleed past the silhouette onto whatever is behind, and a mean mixes the
/// person's depth with the wall's (the median does not while most of the window is on the part).
pub fn mean_depth(samples: &[PixelDepth], centre: [f64; 2], radius_px: u32) -> Option<f64> {
    mean_depth_and_piece(samples, &[], centre, radius_px).map(|(z, _)| z)
}

/// [`mean_depth`] and, from the same window, the piece most of the part's samples there belong
/// to among those within a depth step ([`super::pieces::max_depth_step_m`]) of that depth
/// (`pieces`: the piece of each sample; [`NO_PIECE`] when empty or none has one).
pub fn mean_depth_and_piece(samples: &[PixelDepth], pieces: &[u32], centre: [f64; 2], radius_px: u32) -> Option<(f64, u32)> {
    let (cx, cy) = (centre[0] as f32, centre[1] as f32);
    let mut r = radius_px.max(1) as f32;
    let mut window: Vec<(f32, u32)> = Vec::new();
    let with_pieces = pieces.len() == samples.len();
    for _ in 0..4 {
        window.clear();
        window.extend(
            samples
                .iter()
                .enumerate()
                .filter(|(_, p)| (p.u - cx).abs() <= r && (p.v - cy).abs() <= r)
                .map(|(k, p)| (p.z_m, if with_pieces { pieces[k] } else { NO_PIECE })),
        );
        if !window.is_empty() {
            let mut zs: Vec<f32> = window.iter().map(|w| w.0).collect();
            let z = median_f32(&mut zs);
            let step = super::pieces::max_depth_step_m(z);
            let mut votes: Vec<u32> = window
                .iter()
                .filter(|(wz, q)| *q != NO_PIECE && (wz - z).abs() < step)
                .map(|w| w.1)
                .collect();
            votes.sort_unstable();
            let mut best = (0usize, NO_PIECE);
            let mut k = 0;
            while k < votes.len() {
                let n = votes[k..].iter().take_while(|&&q| q == votes[k]).count();
                if n > best.0 {
                    best = (n, votes[k]);
                }
                k += n;
            }
            return Some((z as f64, best.1));
        }
        r *= 2.0;
    }
    None
}

/// Per-person parsing: the detection whose crop labelled most of the part's samples within
/// `radius_px` of `centre` (`tags`: each sample's detection index, [`NO_PERSON`] for none; the
/// window doubled up to three times when it holds no tagged sample).
pub fn crop_detection(samples: &[PixelDepth], tags: &[u16], centre: [f64; 2], radius_px: u32) -> Option<usize> {
    if tags.len() != samples.len() || tags.iter().all(|t| *t == NO_PERSON) {
        return None;
    }
    let (cx, cy) = (centre[0] as f32, centre[1] as f32);
    let mut r = radius_px.max(1) as f32;
    for _ in 0..4 {
        let mut votes: Vec<u16> = samples
            .iter()
            .zip(tags)
            .filter(|(p, t)| **t != NO_PERSON && (p.u - cx).abs() <= r && (p.v - cy).abs() <= r)
            .map(|(_, t)| *t)
            .collect();
        if !votes.is_empty() {
            votes.sort_unstable();
            let mut best = (0usize, NO_PERSON);
            let mut k = 0;
            while k < votes.len() {
                let n = votes[k..].iter().take_while(|&&q| q == votes[k]).count();
                if n > best.0 {
                    best = (n, votes[k]);
                }
                k += n;
            }
            return Some(best.1 as usize);
        }
        r *= 2.0;
    }
    None
}

fn median_f32(v: &mut [f32]) -> f32 {
    let n = v.len();
    let (_, m, _) = v.select_nth_unstable_by(n / 2, |a, b| a.total_cmp(b));
    let hi = *m;
    if n % 2 == 1 {
        hi
    } else {
        let lo = v[..n / 2].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        0.5 * (lo + hi)
    }
}

/// Component-wise median of points (None when empty).
pub fn median_point(points: impl Iterator<Item = Point3>) -> Option<Point3> {
    let mut c: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for p in points {
        for k in 0..3 {
            c[k].push(p[k] as f32);
        }
    }
    if c[0].is_empty() {
        return None;
    }
    let [mut x, mut y, mut z] = c;
    Some(Point3::new(
        median_f32(&mut x) as f64,
        median_f32(&mut y) as f64,
        median_f32(&mut z) as f64,
    ))
}

/// Where a part's centre typically sits in a standing person's detection box, as a fraction of
/// the box height from its top.
pub fn part_layout_v(part: u8) -> f32 {
    use Part::*;
    match Part::from_u8(part) {
        Some(Head) => 0.07,
        Some(Torso) => 0.3,
        Some(UpperArmLeft | UpperArmRight) => 0.28,
        Some(LowerArmLeft | LowerArmRight) => 0.43,
        Some(HandLeft | HandRight) => 0.5,
        Some(UpperLegLeft | UpperLegRight) => 0.6,
        Some(LowerLegLeft | LowerLegRight) => 0.8,
        Some(FootLeft | FootRight) => 0.95,
        _ => 0.5,
    }
}

/// The detection holding a part centre, by `rule`: [`OverlapRule::NearestBoxCentre`] is
/// [`find_nearest_detection`]; [`OverlapRule::PartAware`] picks, of the boxes that contain the
/// point, the one minimising `(u_rel − ½)² + (v_rel − part_layout_v(part))²` in box-normalised
/// coordinates. `None` when no box contains the point.
pub fn find_detection(detections: &[[f32; 4]], point: [f64; 2], part: u8, rule: OverlapRule) -> Option<usize> {
    if rule == OverlapRule::NearestBoxCentre {
        return find_nearest_detection(detections, point);
    }
    let (x, y) = (point[0] as f32, point[1] as f32);
    let ev = part_layout_v(part);
    detections
        .iter()
        .enumerate()
        .filter(|(_, b)| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3])
        .min_by(|(_, a), (_, b)| {
            let score = |b: &[f32; 4]| {
                let (w, h) = ((b[2] - b[0]).max(1.0), (b[3] - b[1]).max(1.0));
                ((x - b[0]) / w - 0.5).powi(2) + ((y - b[1]) / h - ev).powi(2)
            };
            score(a).total_cmp(&score(b))
        })
        .map(|(i, _)| i)
}

fn box_holds(b: &[f32; 4], p: [f64; 2]) -> bool {
    let (x, y) = (p[0] as f32, p[1] as f32);
    x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3]
}

/// `findNearestDetectionIndex`: the detection box (x0, y0, x1, y1) that contains the point;
/// of several, the one whose centre is nearest; `None` (the paper's -1) when none does.
pub fn find_nearest_detection(detections: &[[f32; 4]], point: [f64; 2]) -> Option<usize> {
    let (x, y) = (point[0] as f32, point[1] as f32);
    detections
        .iter()
        .enumerate()
        .filter(|(_, b)| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3])
        .min_by(|(_, a), (_, b)| {
            let d = |b: &[f32; 4]| ((b[0] + b[2]) * 0.5 - x).powi(2) + ((b[1] + b[3]) * 0.5 - y).powi(2);
            d(a).total_cmp(&d(b))
        })
        .map(|(i, _)| i)
}

/// `removeOutliers`: drops the centres farther than `max_part_distance_m`
/// (`max_lower_limb_distance_m` for lower arms/legs, hands, feet) from the person's centre.
/// Seed 003 measures from the mean of the centres; this measures from their component-wise
/// median, which a few wrong centres cannot drag away (with the mean, one centre 3 m off moves
/// the reference by 3/n m and good centres start failing the test). Returns (kept, removed count).
pub fn remove_outliers(centres: Vec<PartCentre>, cfg: &FuseConfig) -> (Vec<PartCentre>, usize) {
    let Some(centre) = median_point(centres.iter().map(|c| c.p_world)) else {
        return (centres, 0);
    };
    let n = centres.len();
    let kept: Vec<PartCentre> = centres
        .into_iter()
        .filter(|c| {
            let bound = if is_lower_limb(c.part) {
                cfg.max_lower_limb_distance_m
            } else {
                cfg.max_part_distance_m
            };
            (c.p_world - centre).norm() <= bound
        })
        .collect();
    let removed = n - kept.len();
    (kept, removed)
}

/// Algorithm 1 for one view. `view_slot` is the view's position in the frame set (for notes the
/// camera index is used). Never fails: problems become notes and an empty result.
pub fn single_view_boxes(_view_slot: usize, view: &ViewInput, cfg: &FuseConfig) -> (ViewBoxes, Vec<ViewNote>) {
    single_view_boxes_indexed(view, &body_indices(view.points), cfg)
}

/// Indices of the body-labelled points (part ≠ 0) of a view: the one full pass over a view's
/// points that fusion makes (the stages after it visit only these).
pub fn body_indices(points: &[crate::cloud::LabelledPoint]) -> Vec<u32> {
    let mut out = Vec::with_capacity(points.len() / 8);
    for (i, p) in points.iter().enumerate() {
        if p.part != 0 {
            out.push(i as u32);
        }
    }
    out
}

/// [`body_indices`] and, in the same pass, the indices of the points the colour camera did not
/// see (background with no colour: `rgb = [0, 0, 0]`, as back-projection leaves a point outside
/// the colour image or hidden from it) — label completion's candidates.
pub fn body_and_unseen_indices(points: &[crate::cloud::LabelledPoint]) -> (Vec<u32>, Vec<u32>) {
    let mut body = Vec::with_capacity(points.len() / 8);
    let mut unseen = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if p.part != 0 {
            body.push(i as u32);
        } else if p.rgb == [0, 0, 0] {
            unseen.push(i as u32);
        }
    }
    (body, unseen)
}

/// [`single_view_boxes`] given the view's [`body_indices`].
pub fn single_view_boxes_indexed(view: &ViewInput, body: &[u32], cfg: &FuseConfig) -> (ViewBoxes, Vec<ViewNote>) {
    let cam = view.camera_index;
    let mut out = ViewBoxes {
        camera_index: cam,
        ..Default::default()
    };
    let mut notes = Vec::new();
    let note = |notes: &mut Vec<ViewNote>, m: String| {
        notes.push(ViewNote {
            camera_index: cam,
            message: m,
        })
    };
    let Some(labels) = view.labels else {
        note(&mut notes, "no part labels for this view: it makes no person box".into());
        return (out, notes);
    };
    if view.points.is_empty() {
        note(&mut notes, "no depth points in this view: it makes no person box".into());
        return (out, notes);
    }
    // The label image's part bounds and the body points as the colour camera sees them
    // (bucketed by part), side by side.
    // With each sample, its depth-continuous piece (`cfg.pieces`, overlapping detections).
    let samples_of = || {
        let proj = super::proj32::Projector32::new(&view.camera.color, &view.camera.color_from_world());
        let mut samples: Vec<Vec<PixelDepth>> = vec![Vec::new(); NUM_PARTS];
        let mut pieces: Vec<Vec<u32>> = vec![Vec::new(); NUM_PARTS];
        let mut tags: Vec<Vec<u16>> = vec![Vec::new(); NUM_PARTS];
        if view.detections.is_empty() {
            return (samples, pieces, tags);
        }
        // Only where detection boxes overlap can a region be held by several.
        let overlapping = view.detections.iter().enumerate().any(|(i, a)| {
            view.detections[i + 1..]
                .iter()
                .any(|b| a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3])
        });
        let piece_of = if cfg.pieces && cfg.overlap == OverlapRule::PartAware && overlapping {
            super::pieces::depth_pieces(view.camera, view.points, body)
        } else {
            Vec::new()
        };
        for (k, &i) in body.iter().enumerate() {
            let Some(p) = view.points.get(i as usize) else { continue };
            if p.part == 0 || p.part as usize >= NUM_PARTS {
                continue;
            }
            if let Some((u, v, z_m)) = proj.project(&p.p_world) {
                samples[p.part as usize].push(PixelDepth { u, v, z_m });
                pieces[p.part as usize].push(piece_of.get(k).copied().unwrap_or(NO_PIECE));
                tags[p.part as usize].push(p.person);
            }
        }
        (samples, pieces, tags)
    };
    let (bounds, (samples, pieces, tags)) = rayon::join(|| label_bounds(labels), samples_of);
    if !(1..NUM_PARTS).any(|p| bounds[p].is_some()) {
        note(&mut notes, "no body part in the part labels (nobody in view)".into());
        return (out, notes);
    }
    if view.detections.is_empty() {
        note(
            &mut notes,
            "the detector found no person: this view's part regions make no box".into(),
        );
        return (out, notes);
    }
    let world_from_color = view.camera.world_from_color;
    let mut per_detection: Vec<Vec<PartCentre>> = vec![Vec::new(); view.detections.len()];
    let mut depths: Vec<Vec<f32>> = vec![Vec::new(); view.detections.len()];
    let mut ambiguous: Vec<(PartCentre, f64, Vec<usize>)> = Vec::new();
    let mut ambiguous_piece: Vec<u32> = Vec::new();
    // Per piece: the detections that unambiguous part centres of the piece went to.
    let mut piece_dets: std::collections::HashMap<u32, Vec<usize>> = std::collections::HashMap::new();
    let (w, h) = (labels.width as i32, labels.height as i32);
    /// What one part's regions gave (the parts run in parallel; merged in part order).
    #[derive(Default)]
    struct PartResult {
        contours: usize,
        without_depth: usize,
        without_detection: usize,
        note: Option<String>,
        assigned: Vec<(usize, PartCentre, f32, u32)>,
        ambiguous: Vec<(PartCentre, f64, Vec<usize>, u32)>,
    }
    let one_part = |part: u8| -> PartResult {
        let mut r = PartResult::default();
        let Some(roi) = bounds[part as usize] else { return r };
        let contours = match contour::find_label_contours(labels, part, Some(roi)) {
            Ok(c) => c,
            Err(e) => {
                r.note = Some(format!("contours of part {}: {e}", part));
                return r;
            }
        };
        for c in contours.iter().filter(|c| c.area_px >= cfg.min_contour_area_px) {
            r.contours += 1;
            let inside = |x: i32, y: i32| {
                x >= 0
                    && y >= 0
                    && x < w
                    && y < h
                    && labels.get(x as u32, y as u32) == part
                    && contour::point_polygon_test(c, x as f64, y as f64)
                        .map(|d| d >= 0.0)
                        .unwrap_or(false)
            };
            let com = c.centre_of_mass;
            let centre = if inside(com[0].round() as i32, com[1].round() as i32) {
                com
            } else {
                let steps = (c.bounds[2] - c.bounds[0]).max(c.bounds[3] - c.bounds[1]) + 1;
                match iterate_to_center(c, com, steps, inside) {
                    Some(p) => p,
                    None => continue,
                }
            };
            let Some((z, piece)) = mean_depth_and_piece(&samples[part as usize], &pieces[part as usize], centre, cfg.mean_depth_radius_px)
            else {
                r.without_depth += 1;
                continue;
            };
            let p_cam = view.camera.color.unproject(&Point2::new(centre[0], centre[1]), z);
            let pc = PartCentre {
                part,
                p_world: world_from_color * p_cam,
                pixel: centre,
                detection: 0,
                camera_index: cam,
            };
            let holders: Vec<usize> = view
                .detections
                .iter()
                .enumerate()
                .filter(|(_, b)| box_holds(b, centre))
                .map(|(i, _)| i)
                .collect();
            let det = match (cfg.overlap, holders.len()) {
                (_, 0) => {
                    r.without_detection += 1;
                    continue;
                }
                (_, 1) => holders[0],
                (OverlapRule::NearestBoxCentre, _) => match find_nearest_detection(view.detections, centre) {
                    Some(d) => d,
                    None => continue,
                },
                // Per-person parsing: the crop that labelled the region decides.
                (OverlapRule::PartAware, _) => {
                    match crop_detection(&samples[part as usize], &tags[part as usize], centre, cfg.mean_depth_radius_px)
                        .filter(|d| holders.contains(d))
                    {
                        Some(d) => d,
                        None => {
                            r.ambiguous.push((pc, z, holders, piece));
                            continue;
                        }
                    }
                }
            };
            r.assigned.push((det, PartCentre { detection: det, ..pc }, z as f32, piece));
        }
        r
    };
    use rayon::prelude::*;
    let results: Vec<PartResult> = (1..NUM_PARTS as u8).into_par_iter().map(one_part).collect();
    for r in results {
        out.contours += r.contours;
        out.without_depth += r.without_depth;
        out.without_detection += r.without_detection;
        if let Some(m) = r.note {
            note(&mut notes, m);
        }
        for (det, pc, z, piece) in r.assigned {
            per_detection[det].push(pc);
            depths[det].push(z);
            if piece != NO_PIECE {
                piece_dets.entry(piece).or_default().push(det);
            }
        }
        for (pc, z, h, piece) in r.ambiguous {
            ambiguous.push((pc, z, h));
            ambiguous_piece.push(piece);
        }
    }
    // Part centres inside several detections (PartAware): scored by the part-layout term of
    // `find_detection` (which decides between people side by side) plus a depth term — who is in
    // front is plain in depth, not in 2D: the centre's depth against the median depth of each
    // detection's centres, on a 1 m scale: one person's centres span up to ~0.8 m in depth when
    // reaching or seen side-on, so a smaller scale would let depth override a clear layout for
    // two people side by side. The medians start from the unambiguous centres (or, for a
    // detection with none, the layout-only assignment) and the assignment is refined three times.
    // With `cfg.pieces`, a piece term: the share of the unambiguous centres of the centre's
    // depth-continuous piece ([`super::pieces`]) that went to another detection (weight 1: a
    // piece whose unambiguous centres agree outweighs layout and depth; a piece split between
    // detections by its unambiguous centres, as where two people touch, weighs each side by
    // its share).
    if !ambiguous.is_empty() {
        let layout = |d: usize, pc: &PartCentre| {
            let b = &view.detections[d];
            let (bw, bh) = ((b[2] - b[0]).max(1.0), (b[3] - b[1]).max(1.0));
            let (x, y) = (pc.pixel[0] as f32, pc.pixel[1] as f32);
            ((x - b[0]) / bw - 0.5).powi(2) + ((y - b[1]) / bh - part_layout_v(pc.part)).powi(2)
        };
        let piece_term = |k: usize, d: usize| -> f32 {
            match ambiguous_piece.get(k).and_then(|q| piece_dets.get(q)) {
                Some(dets) if cfg.pieces => dets.iter().filter(|&&e| e != d).count() as f32 / dets.len() as f32,
                _ => 0.0,
            }
        };
        let pick = |k: usize, med: &[Option<f32>]| -> usize {
            let (pc, z, holders) = &ambiguous[k];
            let score = |d: usize| layout(d, pc) + med[d].map(|m| ((*z as f32 - m) / 1.0).powi(2)).unwrap_or(0.0) + piece_term(k, d);
            holders
                .iter()
                .copied()
                .min_by(|&a, &b| score(a).total_cmp(&score(b)))
                .unwrap_or(holders[0])
        };
        let fixed: Vec<Option<f32>> = depths.iter_mut().map(|d| (!d.is_empty()).then(|| median_f32(d))).collect();
        let none = vec![None; view.detections.len()];
        let mut choice: Vec<usize> = (0..ambiguous.len()).map(|k| pick(k, &none)).collect();
        for _ in 0..3 {
            let mut all: Vec<Vec<f32>> = depths.clone();
            for ((_, z, _), &c) in ambiguous.iter().zip(&choice) {
                all[c].push(*z as f32);
            }
            let med: Vec<Option<f32>> = all
                .iter_mut()
                .zip(&fixed)
                .map(|(d, f)| f.or_else(|| (!d.is_empty()).then(|| median_f32(d))))
                .collect();
            choice = (0..ambiguous.len()).map(|k| pick(k, &med)).collect();
        }
        for ((pc, _, _), det) in ambiguous.into_iter().zip(choice) {
            per_detection[det].push(PartCentre { detection: det, ..pc });
        }
    }
    for centres in per_detection.into_iter().filter(|c| !c.is_empty()) {
        let (kept, removed) = remove_outliers(centres, cfg);
        out.outliers += removed;
        if let Some(b) = PersonBox3::from_centres(kept) {
            out.boxes.push(b);
        }
    }
    if out.boxes.is_empty() {
        note(
            &mut notes,
            format!(
                "no person box: {} part regions, {} outside every detection, {} without depth",
                out.contours, out.without_detection, out.without_depth
            ),
        );
    } else if out.without_detection > 0 {
        note(
            &mut notes,
            format!("{} part regions outside every detection box were discarded", out.without_detection),
        );
    }
    (out, notes)
}

/// Distance from `p` to the box `[lo, hi]` grown by `margin_m` (0 inside).
fn distance_to_box(p: &Point3, lo: &Point3, hi: &Point3, margin_m: f64) -> f64 {
    let mut d2 = 0.0;
    for k in 0..3 {
        let e = (lo[k] - margin_m - p[k]).max(p[k] - hi[k] - margin_m).max(0.0);
        d2 += e * e;
    }
    d2.sqrt()
}

/// Distance of two person boxes and whether it was measured on parts: the median over the parts
/// both hold of the distance between their mean centres of that part (the same part of one
/// person seen from two views differs by about the part's thickness, while box means move with
/// whatever each view saw: a view of the head and shoulders has its mean 0.5 m above a whole
/// body's); the distance of the box means when they share no part.
pub fn box_distance(b: &PersonBox3, c: &PersonBox3) -> (f64, bool) {
    let sums = |bx: &PersonBox3| {
        let mut s = [[0.0f64; 4]; NUM_PARTS];
        for pc in &bx.centres {
            if let Some(e) = s.get_mut(pc.part as usize) {
                for k in 0..3 {
                    e[k] += pc.p_world[k];
                }
                e[3] += 1.0;
            }
        }
        s
    };
    let (sb, sc) = (sums(b), sums(c));
    let mut d: Vec<f64> = sb
        .iter()
        .zip(sc.iter())
        .skip(1)
        .filter(|(x, y)| x[3] > 0.0 && y[3] > 0.0)
        .map(|(x, y)| (0..3).map(|k| (x[k] / x[3] - y[k] / y[3]).powi(2)).sum::<f64>().sqrt())
        .collect();
    if d.is_empty() {
        return ((b.p_mean - c.p_mean).norm(), false);
    }
    d.sort_by(f64::total_cmp);
    let n = d.len();
    (if n % 2 == 1 { d[n / 2] } else { 0.5 * (d[n / 2 - 1] + d[n / 2]) }, true)
}

/// Merges the single-view boxes of all views into one box per person. Seed 003 associates each
/// box's mean with the nearest mean closer than a threshold, box by box; that merges two people
/// standing closer than the threshold and splits a person whose view saw only part of them (a
/// head above someone's shoulder has a mean far from the body's). Here the boxes are clustered
/// closest pair first (agglomerative, on box means), so a view's box joins the person it is
/// nearest to before a farther one can take it:
/// - two clusters join when their means are closer than `merge_distance_m` or their centres of
///   the parts they share closer than `merge_part_distance_m` (see [`box_distance`]; pairs are
///   taken in the order of that distance), at least half of the
///   smaller one's part centres lie in the larger one's box grown by `box_margin_m`, and they
///   share no view;
/// - when no such pair is left, a cluster at least 80 % held by another joins it (a partial or
///   duplicate detection of someone already found), even from a shared view provided the
///   shared views do not both give a head or a torso (a detection split by an occluder).
///
/// Each person's box is then rebuilt from the union of its part centres with the outlier removal
/// applied again.
pub fn merge_boxes(views: &[ViewBoxes], cfg: &FuseConfig) -> Vec<PersonBox3> {
    let m = cfg.box_margin_m;
    // Clusters of view boxes: (box over the union of centres, views in it).
    let mut clusters: Vec<(PersonBox3, Vec<usize>)> = views
        .iter()
        .enumerate()
        .flat_map(|(v, vb)| vb.boxes.iter().map(move |b| (b.clone(), vec![v])))
        .collect();
    // Fraction of `a`'s centres inside `b` grown by the margin.
    let held = |a: &PersonBox3, b: &PersonBox3| {
        let n = a
            .centres
            .iter()
            .filter(|pc| distance_to_box(&pc.p_world, &b.p_min, &b.p_max, m) == 0.0)
            .count();
        n as f64 / a.centres.len().max(1) as f64
    };
    // Two clusters sharing a view may join only as a split detection of one person (e.g. cut by
    // an occluder): the shared views must not give both a head or both a torso.
    let splits = |a: &PersonBox3, b: &PersonBox3| {
        !a.centres
            .iter()
            .filter(|pc| is_core(pc.part))
            .any(|pc| b.centres.iter().any(|q| q.camera_index == pc.camera_index && q.part == pc.part))
    };
    // The rule (0 = same person seen from other views, 1 = a split or duplicate detection, taken
    // only when no rule-0 pair is left) and the distance by which a pair may join, if it may.
    let score = |a: &(PersonBox3, Vec<usize>), b: &(PersonBox3, Vec<usize>)| -> Option<(u8, f64)> {
        let h = match a.0.centres.len().cmp(&b.0.centres.len()) {
            std::cmp::Ordering::Less => held(&a.0, &b.0),
            std::cmp::Ordering::Greater => held(&b.0, &a.0),
            std::cmp::Ordering::Equal => held(&a.0, &b.0).max(held(&b.0, &a.0)),
        };
        let (d, by_parts) = box_distance(&a.0, &b.0);
        // Near by their means, unless the parts they share are clearly apart (twice the part
        // distance: a view's box widened by a stray centre can have its mean near a neighbour's,
        // and hold most of the neighbour's centres); or near by the shared parts.
        let apart = by_parts && d > 2.0 * cfg.merge_part_distance_m;
        let near = ((a.0.p_mean - b.0.p_mean).norm() < cfg.merge_distance_m && !apart) || (by_parts && d < cfg.merge_part_distance_m);
        let shared = a.1.iter().any(|v| b.1.contains(v));
        if !shared && near && h >= 0.5 {
            Some((0, d))
        } else if h >= 0.8 && !apart && (!shared || splits(&a.0, &b.0)) {
            Some((1, d))
        } else {
            None
        }
    };
    let n = clusters.len();
    let mut alive = vec![true; n];
    // Pair scores (i < j), recomputed only for the cluster that grew.
    let mut pair: Vec<Vec<Option<(u8, f64)>>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if j > i { score(&clusters[i], &clusters[j]) } else { None })
                .collect()
        })
        .collect();
    loop {
        let mut best: Option<(u8, f64, usize, usize)> = None;
        for i in (0..n).filter(|&i| alive[i]) {
            for j in (i + 1..n).filter(|&j| alive[j]) {
                if let Some((rule, d)) = pair[i][j] {
                    if best.is_none_or(|(r, bd, _, _)| (rule, d) < (r, bd)) {
                        best = Some((rule, d, i, j));
                    }
                }
            }
        }
        let Some((_, _, i, j)) = best else { break };
        alive[j] = false;
        let bj = std::mem::take(&mut clusters[j].0.centres);
        let vj = std::mem::take(&mut clusters[j].1);
        let (bi, vi) = &mut clusters[i];
        let mut centres = std::mem::take(&mut bi.centres);
        centres.extend(bj);
        if let Some(nb) = PersonBox3::from_centres(centres) {
            *bi = nb;
        }
        vi.extend(vj);
        vi.sort_unstable();
        vi.dedup();
        for x in (0..n).filter(|&x| alive[x] && x != i) {
            let s = score(&clusters[i], &clusters[x]);
            if x > i {
                pair[i][x] = s;
            } else {
                pair[x][i] = s;
            }
        }
    }
    let mut clusters: Vec<(PersonBox3, Vec<usize>)> = clusters.into_iter().zip(alive).filter(|(_, a)| *a).map(|(c, _)| c).collect();
    // Whole-body boxes first (the order persons are numbered in).
    clusters.sort_by(|a, b| b.0.centres.len().cmp(&a.0.centres.len()));
    clusters
        .into_iter()
        .filter_map(|(c, _)| {
            let (kept, _) = remove_outliers(c.centres, cfg);
            PersonBox3::from_centres(kept)
        })
        .collect()
}
