//! Soft label fusion (issue 17, item 2): a point's part is taken from the parsers'
//! distributions of every view that saw its cell, not from its own view's argmax.
//!
//! Camera side ([`view_soft_points`]): each point gets its colour pixel's [`SoftLabel`]
//! (P(person) and the top body parts given a person) and two measures of how far its view can
//! be trusted there: the viewing angle (|cos| between the surface normal, from neighbouring depth
//! pixels, and the ray) and the distance of its depth pixel to the nearest depth edge.
//!
//! Fusion side ([`relabel_soft`], between stage 3 and 4 of [`super::fuse_with_view_boxes`]):
//! per cell of `soft.cell_m` and per view, the mean over the view's points in the cell of
//! `w · ln P(part)` (P over background and the body parts: P(background) = 1 − P(person),
//! P(k) = P(person) · P(k | person), floored at `soft.min_probability`; `w` the product of the
//! enabled trust weights); the views' means are summed, and every body point assigned to a
//! person takes the part of the largest sum in its cell. Background points of a view (seen by
//! its colour camera) count as evidence in the cells that body points occupy. With
//! `soft.background_wins`, a cell whose sum favours background makes its body points outliers.
//!
//! One mean per view and cell: a view's points in one cell come from neighbouring pixels of one
//! image and are not independent evidence; the closer camera's larger count is the depth weight's
//! business.

use super::voxel::{voxel_key, FxBuild};
use super::{FuseConfig, PersonBox3, PointAssignment, ViewInput};
use crate::calib::RgbdCamera;
use crate::cloud::{LabelledPoint, SoftLabel, SoftPoint, NO_PERSON, SOFT_TOP_K};
use crate::depth_edges::{edge_mask, DepthEdgeConfig};
use crate::fuse::proj32::Projector32;
use crate::image::DepthImage;
use crate::parse::SoftLabelImage;
use crate::parts::NUM_PARTS;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};

/// Where a fused point's part label comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelFusion {
    /// Each point keeps its own view's argmax label (the parser's hard label).
    #[default]
    Hard,
    /// Per cell, the views' part distributions fused ([`relabel_soft`]).
    Soft,
}

/// Settings of soft label fusion (`fusion.soft`; used when `fusion.labels: soft`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoftFusionConfig {
    /// Edge of the cells in which the views' distributions are fused (metres).
    pub cell_m: f64,
    /// Floor of every probability before its logarithm (a view that gives a part nothing
    /// still only costs `ln(min_probability)` per point).
    pub min_probability: f64,
    /// Depth weight: a point farther than this from its depth camera weighs
    /// `(depth_reference_m / distance)²` (metres; 0 = no depth weight).
    pub depth_reference_m: f64,
    /// Viewing-angle weight: |cos| of the angle between surface normal and ray (floored at
    /// 0.1).
    pub viewing_angle: bool,
    /// Depth-edge weight: a point `d` depth pixels from the nearest depth edge weighs
    /// `min(1, (d + 1) / edge_ramp_px)` (0 = no edge weight). Edges are jumps of more than
    /// `depth_edges.relative_jump` between neighbouring depth pixels, and pixels without depth.
    pub edge_ramp_px: u32,
    /// A cell whose fused distribution favours background makes its body points outliers.
    pub background_wins: bool,
}

impl Default for SoftFusionConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.02,
            min_probability: 0.01,
            depth_reference_m: 0.0,
            viewing_angle: false,
            edge_ramp_px: 0,
            background_wins: false,
        }
    }
}

impl SoftFusionConfig {
    /// Checks the fields (called from [`FuseConfig::validate`]).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(("soft.cell_m", format!("must be a positive number, got {}", self.cell_m)));
        }
        if !(self.min_probability > 0.0 && self.min_probability < 1.0) {
            return Err(("soft.min_probability", format!("must be in (0, 1), got {}", self.min_probability)));
        }
        if !(self.depth_reference_m.is_finite() && self.depth_reference_m >= 0.0) {
            return Err((
                "soft.depth_reference_m",
                format!("must be a finite number ≥ 0, got {}", self.depth_reference_m),
            ));
        }
        if self.edge_ramp_px > 255 {
            return Err(("soft.edge_ramp_px", format!("must be 0..=255, got {}", self.edge_ramp_px)));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Camera side

/// Longest depth-edge distance kept (depth pixels).
const MAX_EDGE_DISTANCE_PX: u8 = u8::MAX;

/// Per depth pixel, the city-block distance to the nearest depth edge or pixel without depth
/// (capped at 255).
pub fn edge_distance_px(depth: &DepthImage, relative_jump: f64) -> Vec<u8> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let cfg = DepthEdgeConfig {
        enabled: true,
        relative_jump,
        radius_px: 0,
    };
    let edges = edge_mask(depth, &cfg);
    let mut d: Vec<u8> = edges
        .iter()
        .zip(&depth.data)
        .map(|(e, z)| if *e || *z == 0 { 0 } else { MAX_EDGE_DISTANCE_PX })
        .collect();
    if d.len() != w * h {
        return vec![MAX_EDGE_DISTANCE_PX; w * h];
    }
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let mut m = d[i];
            if u > 0 {
                m = m.min(d[i - 1].saturating_add(1));
            }
            if v > 0 {
                m = m.min(d[i - w].saturating_add(1));
            }
            d[i] = m;
        }
    }
    for v in (0..h).rev() {
        for u in (0..w).rev() {
            let i = v * w + u;
            let mut m = d[i];
            if u + 1 < w {
                m = m.min(d[i + 1].saturating_add(1));
            }
            if v + 1 < h {
                m = m.min(d[i + w].saturating_add(1));
            }
            d[i] = m;
        }
    }
    d
}

/// What [`view_soft_points`] reads of one view.
pub struct SoftView<'a> {
    pub camera: &'a RgbdCamera,
    /// The depth image the points were back-projected from.
    pub depth: &'a DepthImage,
    pub points: &'a [LabelledPoint],
    /// Depth pixel of each point.
    pub depth_pixels: &'a [u32],
    /// The parser's soft labels; `None`: each seen point's hard label, certain.
    pub soft: Option<&'a SoftLabelImage>,
    /// Jump that makes a depth edge (`depth_edges.relative_jump`).
    pub relative_jump: f64,
    /// Compute the viewing angle (else `cos_view_u8` is 254 for every seen point).
    pub viewing_angle: bool,
    /// Compute the depth-edge distance (else `edge_distance_px` is 255).
    pub edge_distance: bool,
}

/// One [`SoftPoint`] per point of the view (see the module docs). A point its colour camera did
/// not see (`rgb = [0, 0, 0]` and background) gets `cos_view_u8 = 0`: no evidence.
pub fn view_soft_points(v: &SoftView) -> Vec<SoftPoint> {
    let (w, h) = (v.depth.width as usize, v.depth.height as usize);
    let edges = if v.edge_distance {
        edge_distance_px(v.depth, v.relative_jump)
    } else {
        Vec::new()
    };
    let mut index = vec![u32::MAX; if v.viewing_angle { w * h } else { 0 }];
    for (i, &px) in v.depth_pixels.iter().enumerate() {
        if let Some(slot) = index.get_mut(px as usize) {
            *slot = i as u32;
        }
    }
    let centre = v.camera.world_from_depth().translation.vector;
    let centre = [centre.x as f32, centre.y as f32, centre.z as f32];
    let proj = Projector32::new(&v.camera.color, &v.camera.color_from_world());
    let at = |u: i64, vv: i64| -> Option<[f32; 3]> {
        if u < 0 || vv < 0 || u >= w as i64 || vv >= h as i64 {
            return None;
        }
        let i = index[vv as usize * w + u as usize];
        v.points.get(i as usize).map(|p| p.p_world)
    };
    v.points
        .iter()
        .zip(v.depth_pixels)
        .map(|(p, &px)| {
            if p.part == 0 && p.rgb == [0, 0, 0] {
                return SoftPoint::default();
            }
            let label = match v.soft {
                Some(img) => proj
                    .project(&p.p_world)
                    .and_then(|(u, vv, _)| img.get_nearest(u as f64, vv as f64))
                    .unwrap_or_else(|| SoftLabel::certain(p.part)),
                None => SoftLabel::certain(p.part),
            };
            let (u, vv) = ((px as usize % w.max(1)) as i64, (px as usize / w.max(1)) as i64);
            let cos = if v.viewing_angle {
                surface_cos(p.p_world, centre, |du, dv| at(u + du, vv + dv))
            } else {
                1.0
            };
            SoftPoint {
                label,
                cos_view_u8: ((cos.clamp(0.0, 1.0) * 254.0).round() as u8).max(1),
                edge_distance_px: edges.get(px as usize).copied().unwrap_or(MAX_EDGE_DISTANCE_PX),
            }
        })
        .collect()
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Difference of the neighbours of a pixel along one axis (central where both exist).
fn axis_diff(p: [f32; 3], minus: Option<[f32; 3]>, plus: Option<[f32; 3]>) -> Option<[f32; 3]> {
    match (minus, plus) {
        (Some(a), Some(b)) => Some(sub(b, a)),
        (None, Some(b)) => Some(sub(b, p)),
        (Some(a), None) => Some(sub(p, a)),
        (None, None) => None,
    }
}

/// |cos| between the surface normal at `p` (from its neighbours `at(du, dv)`) and the ray from
/// `centre`; 1 where there are too few neighbours for a normal.
fn surface_cos(p: [f32; 3], centre: [f32; 3], at: impl Fn(i64, i64) -> Option<[f32; 3]>) -> f32 {
    let (Some(dx), Some(dy)) = (axis_diff(p, at(-1, 0), at(1, 0)), axis_diff(p, at(0, -1), at(0, 1))) else {
        return 1.0;
    };
    let n = [
        dx[1] * dy[2] - dx[2] * dy[1],
        dx[2] * dy[0] - dx[0] * dy[2],
        dx[0] * dy[1] - dx[1] * dy[0],
    ];
    let r = sub(p, centre);
    let dot = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
    let norm = (n.iter().map(|x| x * x).sum::<f32>() * r.iter().map(|x| x * x).sum::<f32>()).sqrt();
    if norm > 0.0 {
        (dot / norm).abs()
    } else {
        1.0
    }
}

// ---------------------------------------------------------------------------------------------
// Fusion side

/// `ln(i / 255)` for every quantised probability `i` (`ln 0` as a very negative number).
struct LnTable([f32; 256]);

impl LnTable {
    fn new() -> LnTable {
        let mut t = [-1e30f32; 256];
        for (i, v) in t.iter_mut().enumerate().skip(1) {
            *v = (i as f32 / 255.0).ln();
        }
        LnTable(t)
    }
}

/// `ln P` over background and the body parts of one soft label (see the module docs).
pub fn log_probabilities(s: &SoftLabel, min_probability: f32) -> [f32; NUM_PARTS] {
    log_probabilities_with(s, min_probability.ln(), &LnTable::new())
}

/// [`log_probabilities`] with `ln(min_probability)` and the table given (one `ln` per label).
fn log_probabilities_with(s: &SoftLabel, ln_floor: f32, ln: &LnTable) -> [f32; NUM_PARTS] {
    let ln_person = ln.0[s.person_u8 as usize];
    // ln P(k | person) of the slots' parts; the others share what the slots leave.
    let mut ln_q = [f32::NAN; NUM_PARTS];
    let (mut used, mut mass) = (0usize, 0u32);
    for k in 0..SOFT_TOP_K {
        let part = s.parts[k] as usize;
        if part == 0 || part >= NUM_PARTS || !ln_q[part].is_nan() {
            continue;
        }
        ln_q[part] = ln.0[s.probs_u8[k] as usize];
        mass += s.probs_u8[k] as u32;
        used += 1;
    }
    let others = NUM_PARTS - 1 - used;
    let rest = if others > 0 {
        (255.0 - mass as f32).max(0.0) / (255.0 * others as f32)
    } else {
        0.0
    };
    let ln_rest = if rest > 0.0 { rest.ln() } else { -1e30 };
    let mut out = [0f32; NUM_PARTS];
    out[0] = ln.0[255 - s.person_u8 as usize].max(ln_floor);
    for k in 1..NUM_PARTS {
        let q = if ln_q[k].is_nan() { ln_rest } else { ln_q[k] };
        out[k] = (ln_person + q).max(ln_floor);
    }
    out
}

/// The trust weight of one point (enabled factors multiplied); 0 = no evidence.
fn trust_weight(s: &SoftPoint, p: &LabelledPoint, centre: [f32; 3], cfg: &SoftFusionConfig) -> f32 {
    if s.cos_view_u8 == 0 {
        return 0.0;
    }
    let mut w = 1.0f32;
    if cfg.viewing_angle {
        w *= (s.cos_view_u8 as f32 / 254.0).max(0.1);
    }
    if cfg.depth_reference_m > 0.0 {
        let d2: f32 = sub(p.p_world, centre).iter().map(|x| x * x).sum();
        let r2 = (cfg.depth_reference_m * cfg.depth_reference_m) as f32;
        w *= (r2 / d2.max(1e-6)).min(1.0);
    }
    if cfg.edge_ramp_px > 0 {
        w *= ((s.edge_distance_px as f32 + 1.0) / cfg.edge_ramp_px as f32).min(1.0);
    }
    w
}

/// Per (cell, view): Σ w · ln P and the number of points.
#[derive(Clone, Copy)]
struct CellEvidence {
    log_p: [f32; NUM_PARTS],
    n: u32,
    weight: f32,
}

/// What [`relabel_soft`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SoftStats {
    /// Body points whose part changed.
    pub relabelled: usize,
    /// Body points made outliers (their cell favoured background; `background_wins`).
    pub to_background: usize,
}

/// The bounds of all boxes grown by `margin_m` (None without boxes).
fn grown_bounds(boxes: &[PersonBox3], margin_m: f64) -> Option<([f32; 3], [f32; 3])> {
    let mut it = boxes.iter();
    let first = it.next()?;
    let (mut lo, mut hi) = (first.p_min, first.p_max);
    for b in it {
        for k in 0..3 {
            lo[k] = lo[k].min(b.p_min[k]);
            hi[k] = hi[k].max(b.p_max[k]);
        }
    }
    Some((
        [0, 1, 2].map(|k| (lo[k] - margin_m) as f32),
        [0, 1, 2].map(|k| (hi[k] + margin_m) as f32),
    ))
}

fn cell_view_key(p: &[f32; 3], inv: f32, view: usize) -> u64 {
    voxel_key(p, inv).wrapping_mul(64).wrapping_add(view as u64 % 64)
}

/// The soft point of a view's point: its record, or (a view without soft labels) its hard label,
/// certain.
fn soft_of(v: &ViewInput, i: usize) -> Option<SoftPoint> {
    let p = v.points.get(i)?;
    Some(v.soft.get(i).copied().unwrap_or(SoftPoint {
        label: SoftLabel::certain(p.part),
        cos_view_u8: if p.part == 0 && p.rgb == [0, 0, 0] { 0 } else { 254 },
        edge_distance_px: MAX_EDGE_DISTANCE_PX,
    }))
}

/// Relabels the body points assigned to a person from the fused distributions of their cells
/// (module docs). `boxes` bound where background evidence is looked for.
pub fn relabel_soft(views: &[ViewInput], assignments: &mut [PointAssignment], boxes: &[PersonBox3], cfg: &FuseConfig) -> SoftStats {
    let sc = &cfg.soft;
    let inv = (1.0 / sc.cell_m) as f32;
    let floor = sc.min_probability as f32;
    let centres: Vec<[f32; 3]> = views
        .iter()
        .map(|v| {
            let t = v.camera.world_from_depth().translation.vector;
            [t.x as f32, t.y as f32, t.z as f32]
        })
        .collect();
    let ln = LnTable::new();
    let ln_floor = floor.ln();
    let mut cells: HashMap<u64, CellEvidence, FxBuild> = HashMap::with_capacity_and_hasher(assignments.len() / 4 + 1, FxBuild::default());
    let add = |e: &mut CellEvidence, s: &SoftPoint, w: f32| {
        e.n += 1;
        e.weight += w;
        if w > 0.0 {
            for (a, l) in e.log_p.iter_mut().zip(log_probabilities_with(&s.label, ln_floor, &ln)) {
                *a += w * l;
            }
        }
    };
    let empty = CellEvidence {
        log_p: [0.0; NUM_PARTS],
        n: 0,
        weight: 0.0,
    };
    // Body points of persons: they make the cells (`occupied`, whatever the view).
    let mut occupied: HashSet<u64, FxBuild> = HashSet::with_capacity_and_hasher(assignments.len() / 4 + 1, FxBuild::default());
    for a in assignments.iter().filter(|a| a.person != NO_PERSON) {
        let vi = a.view as usize;
        let Some(v) = views.get(vi) else { continue };
        let (Some(p), Some(s)) = (v.points.get(a.index as usize), soft_of(v, a.index as usize)) else {
            continue;
        };
        occupied.insert(voxel_key(&p.p_world, inv));
        let e = cells.entry(cell_view_key(&p.p_world, inv, vi)).or_insert(empty);
        add(e, &s, trust_weight(&s, p, centres[vi], sc));
    }
    // Seen background points inside the persons' boxes: evidence in existing cells only.
    let bounds = grown_bounds(boxes, cfg.box_margin_m);
    for (vi, v) in views.iter().enumerate() {
        for (i, p) in v.points.iter().enumerate() {
            if p.part != 0
                || p.rgb == [0, 0, 0]
                || !bounds.is_some_and(|(lo, hi)| (0..3).all(|k| p.p_world[k] >= lo[k] && p.p_world[k] <= hi[k]))
            {
                continue;
            }
            if !occupied.contains(&voxel_key(&p.p_world, inv)) {
                continue;
            }
            let Some(s) = soft_of(v, i) else { continue };
            let e = cells.entry(cell_view_key(&p.p_world, inv, vi)).or_insert(empty);
            add(e, &s, trust_weight(&s, p, centres[vi], sc));
        }
    }
    let mut stats = SoftStats::default();
    let first = if sc.background_wins { 0 } else { 1 };
    // The fused label of each cell, computed when one of its points first asks (None: no
    // weighted evidence there).
    let mut fused_of: HashMap<u64, Option<u8>, FxBuild> = HashMap::with_capacity_and_hasher(occupied.len(), FxBuild::default());
    let fuse_cell = |p: &[f32; 3]| -> Option<u8> {
        let mut fused = [0f32; NUM_PARTS];
        let mut weight = 0f32;
        for vi in 0..views.len() {
            if let Some(e) = cells.get(&cell_view_key(p, inv, vi)).filter(|e| e.n > 0) {
                weight += e.weight;
                for (f, l) in fused.iter_mut().zip(e.log_p) {
                    *f += l / e.n as f32;
                }
            }
        }
        if weight <= 0.0 {
            return None;
        }
        let best = (first..NUM_PARTS).max_by(|x, y| fused[*x].total_cmp(&fused[*y]).then(y.cmp(x)));
        best.map(|b| b as u8)
    };
    for a in assignments.iter_mut().filter(|a| a.person != NO_PERSON) {
        let Some(p) = views.get(a.view as usize).and_then(|v| v.points.get(a.index as usize)) else {
            continue;
        };
        let cell = voxel_key(&p.p_world, inv);
        let Some(best) = *fused_of.entry(cell).or_insert_with(|| fuse_cell(&p.p_world)) else {
            continue;
        };
        if best == a.part {
            continue;
        }
        if best == 0 {
            stats.to_background += 1;
            a.part = 0;
            a.person = NO_PERSON;
        } else {
            stats.relabelled += 1;
            a.part = best;
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fuse::synthetic::look_at_camera;
    use crate::geom::Point3;
    use crate::parts::Part;

    fn soft(parts: [Part; 2], probs: [f32; 2], person: f32) -> SoftPoint {
        let q = |p: f32| (p * 255.0).round() as u8;
        SoftPoint {
            label: SoftLabel {
                parts: [parts[0] as u8, parts[1] as u8, 0],
                probs_u8: [q(probs[0]), q(probs[1]), 0],
                person_u8: q(person),
            },
            cos_view_u8: 254,
            edge_distance_px: 255,
        }
    }

    /// One view per camera, with its points and their soft labels.
    fn soft_views<'a>(cams: &'a [RgbdCamera], pts: &'a [Vec<LabelledPoint>], sp: &'a [Vec<SoftPoint>]) -> Vec<ViewInput<'a>> {
        (0..pts.len())
            .map(|k| ViewInput {
                camera_index: k as u8,
                camera: &cams[k],
                labels: None,
                detections: &[],
                points: &pts[k],
                soft: &sp[k],
            })
            .collect()
    }

    fn point(x: f32, part: Part, camera: u8) -> LabelledPoint {
        LabelledPoint {
            p_world: [x, 0.0, 1.0],
            rgb: [100, 100, 100],
            part: part as u8,
            person: NO_PERSON,
            camera,
        }
    }

    fn person_box() -> PersonBox3 {
        PersonBox3 {
            p_min: Point3::new(-0.5, -0.5, 0.5),
            p_max: Point3::new(0.5, 0.5, 1.5),
            p_mean: Point3::new(0.0, 0.0, 1.0),
            centres: Vec::new(),
            cameras: vec![0, 1, 2],
        }
    }

    /// Points 0.001 m apart in one 2 cm cell, one view each: view 0 says (barely) left
    /// forearm, views 1 and 2 right forearm with confidence.
    #[test]
    fn a_confident_majority_outweighs_a_hesitant_wrong_view() {
        let cams: Vec<RgbdCamera> = (0..3)
            .map(|k| {
                look_at_camera(
                    &format!("c{k}"),
                    Point3::new(k as f64 - 1.0, -2.0, 1.0),
                    Point3::new(0.0, 0.0, 1.0),
                    64,
                    48,
                )
            })
            .collect();
        let (l, r) = (Part::LowerArmLeft, Part::LowerArmRight);
        let pts = [vec![point(0.001, l, 0)], vec![point(0.002, r, 1)], vec![point(0.003, r, 2)]];
        let sp = [
            vec![soft([l, r], [0.4, 0.35], 0.9)],
            vec![soft([r, l], [0.9, 0.05], 0.9)],
            vec![soft([r, l], [0.8, 0.1], 0.9)],
        ];
        let views = soft_views(&cams, &pts, &sp);
        let mut a: Vec<PointAssignment> = (0..3)
            .map(|k| PointAssignment {
                view: k as u8,
                index: 0,
                part: pts[k][0].part,
                person: 0,
            })
            .collect();
        let cfg = FuseConfig::default();
        let s = relabel_soft(&views, &mut a, &[person_box()], &cfg);
        assert!(a.iter().all(|a| a.part == r as u8), "{a:?}");
        assert_eq!(s.relabelled, 1);
        // Without view 2, the hard labels tie one to one, and view 0 keeps its wrong label; the
        // soft vote still picks the confident view's part.
        let mut a2 = a[..2].to_vec();
        a2[0].part = l as u8;
        relabel_soft(&views[..2], &mut a2, &[person_box()], &cfg);
        assert_eq!(a2[0].part, r as u8);
        // Hard labels only (no soft records): certain labels, so the two views' votes tie and
        // the lower part id (left forearm) wins — a tie a hard vote cannot break.
        let hard: Vec<ViewInput> = views[..2].iter().map(|v| ViewInput { soft: &[], ..*v }).collect();
        let mut a3 = a2.clone();
        a3[0].part = l as u8;
        a3[1].part = r as u8;
        relabel_soft(&hard, &mut a3, &[person_box()], &cfg);
        assert_eq!(a3[0].part, a3[1].part, "one label per cell");
    }

    #[test]
    fn background_evidence_removes_a_body_point_only_when_asked() {
        let cams: Vec<RgbdCamera> = (0..2)
            .map(|k| {
                look_at_camera(
                    &format!("c{k}"),
                    Point3::new(k as f64, -2.0, 1.0),
                    Point3::new(0.0, 0.0, 1.0),
                    64,
                    48,
                )
            })
            .collect();
        let pts = [vec![point(0.001, Part::HandLeft, 0)], vec![point(0.002, Part::Background, 1)]];
        let sp = [
            vec![soft([Part::HandLeft, Part::Torso], [0.9, 0.1], 0.55)],
            vec![soft([Part::HandLeft, Part::Torso], [0.5, 0.5], 0.02)],
        ];
        let views = soft_views(&cams, &pts, &sp);
        let one = PointAssignment {
            view: 0,
            index: 0,
            part: Part::HandLeft as u8,
            person: 0,
        };
        let mut cfg = FuseConfig::default();
        let mut a = vec![one];
        relabel_soft(&views, &mut a, &[person_box()], &cfg);
        assert_eq!((a[0].part, a[0].person), (Part::HandLeft as u8, 0));
        cfg.soft.background_wins = true;
        let s = relabel_soft(&views, &mut a, &[person_box()], &cfg);
        assert_eq!((a[0].part, a[0].person, s.to_background), (0, NO_PERSON, 1));
    }

    #[test]
    fn log_probabilities_spread_the_rest_and_floor() {
        let s = soft([Part::Head, Part::Torso], [0.6, 0.3], 1.0);
        let l = log_probabilities(&s.label, 0.01);
        assert!((l[1] - (0.6f32).ln()).abs() < 0.01);
        assert_eq!(l[0], (0.01f32).ln(), "P(background) = 0 is floored");
        let rest: f32 = 0.1 / 12.0;
        assert!((l[5] - rest.max(0.01).ln()).abs() < 1e-4);
    }

    #[test]
    fn edge_distance_counts_pixels_to_the_nearest_jump_or_hole() {
        let mut d = DepthImage::filled(6, 1, 1, 2000);
        d.data[0] = 0;
        d.data[5] = 4000;
        let e = edge_distance_px(&d, 0.1);
        assert_eq!(e, vec![0, 1, 2, 1, 0, 0]);
    }
}
