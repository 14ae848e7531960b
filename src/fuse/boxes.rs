//! Seed 003 Algorithm 1 (single-view box creator) and the merging of boxes across views.

use super::{FuseConfig, ViewInput, ViewNote};
use crate::cv::contour::{self, Contour};
use crate::geom::{Point2, Point3};
use crate::parts::{Part, NUM_PARTS};
use serde::Serialize;

/// One part region's centre (Algorithm 1's `point`): `[x, y, z, label, id]` plus where it came from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize)]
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
        Some(PersonBox3 { p_min, p_max, p_mean, centres, cameras })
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
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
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

/// Lower arms, hands, lower legs and feet: the parts whose distance bound is relaxed.
pub fn is_lower_limb(part: u8) -> bool {
    use Part::*;
    matches!(
        Part::from_u8(part),
        Some(LowerArmLeft | LowerArmRight | HandLeft | HandRight | LowerLegLeft | LowerLegRight | FootLeft | FootRight)
    )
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

/// `meanDepth`: mean colour-camera depth of the samples (of the part) within `radius_px` of
/// `centre` (a square window), the window doubled up to three times when it holds none.
pub fn mean_depth(samples: &[PixelDepth], centre: [f64; 2], radius_px: u32) -> Option<f64> {
    let (cx, cy) = (centre[0] as f32, centre[1] as f32);
    let mut r = radius_px.max(1) as f32;
    for _ in 0..4 {
        let (mut s, mut n) = (0.0f64, 0usize);
        for p in samples {
            if (p.u - cx).abs() <= r && (p.v - cy).abs() <= r {
                s += p.z_m as f64;
                n += 1;
            }
        }
        if n > 0 {
            return Some(s / n as f64);
        }
        r *= 2.0;
    }
    None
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

/// `removeOutliers`: drops the centres farther from their mean than `max_part_distance_m`
/// (`max_lower_limb_distance_m` for lower arms/legs, hands, feet). Returns (kept, removed count).
pub fn remove_outliers(centres: Vec<PartCentre>, cfg: &FuseConfig) -> (Vec<PartCentre>, usize) {
    let Some(mean) = super::mean_point(centres.iter().map(|c| c.p_world)) else {
        return (centres, 0);
    };
    let n = centres.len();
    let kept: Vec<PartCentre> = centres
        .into_iter()
        .filter(|c| {
            let bound = if is_lower_limb(c.part) { cfg.max_lower_limb_distance_m } else { cfg.max_part_distance_m };
            (c.p_world - mean).norm() <= bound
        })
        .collect();
    let removed = n - kept.len();
    (kept, removed)
}

/// Algorithm 1 for one view. `view_slot` is the view's position in the frame set (for notes the
/// camera index is used). Never fails: problems become notes and an empty result.
pub fn single_view_boxes(_view_slot: usize, view: &ViewInput, cfg: &FuseConfig) -> (ViewBoxes, Vec<ViewNote>) {
    let cam = view.camera_index;
    let mut out = ViewBoxes { camera_index: cam, ..Default::default() };
    let mut notes = Vec::new();
    let note = |notes: &mut Vec<ViewNote>, m: String| notes.push(ViewNote { camera_index: cam, message: m });
    let Some(labels) = view.labels else {
        note(&mut notes, "no part labels for this view: it makes no person box".into());
        return (out, notes);
    };
    if view.points.is_empty() {
        note(&mut notes, "no depth points in this view: it makes no person box".into());
        return (out, notes);
    }
    let bounds = contour::label_bounds(labels);
    if !(1..NUM_PARTS).any(|p| bounds[p].is_some()) {
        note(&mut notes, "no body part in the part labels (nobody in view)".into());
        return (out, notes);
    }
    if view.detections.is_empty() {
        note(&mut notes, "the detector found no person: this view's part regions make no box".into());
        return (out, notes);
    }
    // Body points of this view as the colour camera sees them, bucketed by part.
    let color_from_world = view.camera.color_from_world();
    let mut samples: Vec<Vec<PixelDepth>> = vec![Vec::new(); NUM_PARTS];
    for p in view.points {
        if p.part == 0 || p.part as usize >= NUM_PARTS {
            continue;
        }
        let p_cam = color_from_world * p.point();
        if let Ok(uv) = view.camera.color.project_unchecked(&p_cam) {
            samples[p.part as usize].push(PixelDepth { u: uv.x as f32, v: uv.y as f32, z_m: p_cam.z as f32 });
        }
    }
    let world_from_color = view.camera.world_from_color;
    let mut per_detection: Vec<Vec<PartCentre>> = vec![Vec::new(); view.detections.len()];
    let (w, h) = (labels.width as i32, labels.height as i32);
    for part in 1..NUM_PARTS as u8 {
        let Some(roi) = bounds[part as usize] else { continue };
        let contours = match contour::find_label_contours(labels, part, Some(roi)) {
            Ok(c) => c,
            Err(e) => {
                note(&mut notes, format!("contours of part {}: {e}", part));
                continue;
            }
        };
        for c in contours.iter().filter(|c| c.area_px >= cfg.min_contour_area_px) {
            out.contours += 1;
            let inside = |x: i32, y: i32| {
                x >= 0
                    && y >= 0
                    && x < w
                    && y < h
                    && labels.get(x as u32, y as u32) == part
                    && contour::point_polygon_test(c, x as f64, y as f64).map(|d| d >= 0.0).unwrap_or(false)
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
            let Some(z) = mean_depth(&samples[part as usize], centre, cfg.mean_depth_radius_px) else {
                out.without_depth += 1;
                continue;
            };
            let Some(det) = find_nearest_detection(view.detections, centre) else {
                out.without_detection += 1;
                continue;
            };
            let p_cam = view.camera.color.unproject(&Point2::new(centre[0], centre[1]), z);
            per_detection[det].push(PartCentre { part, p_world: world_from_color * p_cam, pixel: centre, detection: det, camera_index: cam });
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
        note(&mut notes, format!("{} part regions outside every detection box were discarded", out.without_detection));
    }
    (out, notes)
}

/// Merges the single-view boxes of all views: views in order, each box joins the cluster whose
/// mean is nearest if closer than `merge_distance_m` (one-to-one within a view, nearest pairs
/// first), else starts a new person. Each person's box is then rebuilt from the union of its
/// part centres with the outlier removal applied again.
pub fn merge_boxes(views: &[ViewBoxes], cfg: &FuseConfig) -> Vec<PersonBox3> {
    let mut clusters: Vec<PersonBox3> = Vec::new();
    for vb in views {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, b) in vb.boxes.iter().enumerate() {
            for (j, c) in clusters.iter().enumerate() {
                let d = (b.p_mean - c.p_mean).norm();
                if d < cfg.merge_distance_m {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut box_used = vec![false; vb.boxes.len()];
        let mut cluster_used = vec![false; clusters.len()];
        let mut joins: Vec<(usize, usize)> = Vec::new();
        for (_, i, j) in pairs {
            if !box_used[i] && !cluster_used[j] {
                box_used[i] = true;
                cluster_used[j] = true;
                joins.push((i, j));
            }
        }
        for (i, j) in joins {
            let mut centres = std::mem::take(&mut clusters[j].centres);
            centres.extend(vb.boxes[i].centres.iter().copied());
            if let Some(b) = PersonBox3::from_centres(centres) {
                clusters[j] = b;
            }
        }
        for (i, b) in vb.boxes.iter().enumerate() {
            if !box_used[i] {
                clusters.push(b.clone());
            }
        }
    }
    clusters
        .into_iter()
        .filter_map(|c| {
            let (kept, _) = remove_outliers(c.centres, cfg);
            PersonBox3::from_centres(kept)
        })
        .collect()
}
