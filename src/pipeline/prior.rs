//! The tracked body as a prior (issue 17 item 3): the previous frame set's trusted fits,
//! predicted forward (constant position), rendered into every view's depth camera with
//! occlusion between people ([`crate::render`]). A view point the parser labelled as a body
//! part that no predicted body explains — its pixel's rendered surface is not at its depth,
//! and it is farther than `max_body_distance_m` from every predicted body — but that lies
//! within `max_reach_m` of one (a limb label spilling onto furniture, an instrument, an
//! occluder next to a known person) becomes background. Points beyond the reach of every
//! predicted body are left to the parser: they may be a person the prior does not know yet.
//!
//! With `parts` on, each point of the fused cloud within `part_distance_m` of its person's
//! predicted body also takes its part from that body ([`take_parts`]): its parser's part where
//! a vertex of that part (either side) lies within `part_keep_radius_m` beyond the nearest
//! vertex, with the body's side, else the nearest vertex's part. The parser's labels bleed
//! across part boundaries and swap sides; a trusted fit of the previous frame set places both
//! where the body was. The fit still reads the parser's parts.
//!
//! Guards against feedback (the fusion stage applies them): no prior on the first frame set or
//! for a new track (there is no previous fit), none from a fit that fails the trust gate
//! ([`PriorConfig::trusts`]), and none next frame set for a track whose prior explained less
//! than `min_explained_fraction` of its person's fused body points this frame set (the data
//! disagree with the prior: the track re-initialises from the parser alone).

use super::camera::ViewResult;
use super::track::TrackId;
use crate::body::BodyModel;
use crate::calib::Rig;
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::fit::FitReport;
use crate::geom::{Point3, Vector3};
use crate::parts::Part;
use crate::render::{render_bodies, BodyRender, FittedBody};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use serde::{Deserialize, Serialize};

/// Settings of the prior (`prior` in the pipeline config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorConfig {
    /// On by default (docs/results.md, "The tracked body as a prior").
    pub enabled: bool,
    /// A point within this of its pixel's rendered surface (along the depth camera's axis, m)
    /// is explained by the body seen there.
    pub depth_tolerance_m: f64,
    /// A point within this of a predicted body's vertices (m) is explained by that body.
    pub max_body_distance_m: f64,
    /// Unexplained body points within this of a predicted body (m) become background; farther
    /// ones are left alone (they may be a person without a prior).
    pub max_reach_m: f64,
    /// Trust gate of the fit a prior comes from: median data residual at most this (m)…
    pub max_fit_residual_m: f64,
    /// …and at most this fraction of its points relabelled by the fit.
    pub max_relabelled_fraction: f64,
    /// A track whose prior explained less than this fraction of its person's fused body points
    /// gets no prior next frame set.
    pub min_explained_fraction: f64,
    /// Explained body points take their part from the predicted body (see the module docs).
    pub parts: bool,
    /// Only points within this of the predicted body's vertices (m) take its part.
    pub part_distance_m: f64,
    /// A point keeps its parser's part (with the body's side) when a vertex of that part lies
    /// within this (m) beyond its nearest vertex.
    pub part_keep_radius_m: f64,
    /// With `parts`: background points within this of a predicted body (m) join its person
    /// with its part (beside a foot only above the body's soles: below them lies the floor);
    /// 0 = off.
    pub claim_distance_m: f64,
}

impl Default for PriorConfig {
    fn default() -> Self {
        PriorConfig {
            enabled: true,
            depth_tolerance_m: 0.05,
            max_body_distance_m: 0.15,
            max_reach_m: 0.4,
            max_fit_residual_m: 0.03,
            max_relabelled_fraction: 0.4,
            min_explained_fraction: 0.5,
            parts: true,
            part_distance_m: 0.1,
            part_keep_radius_m: 0.0,
            claim_distance_m: 0.05,
        }
    }
}

impl PriorConfig {
    /// Whether a fit may serve as next frame set's prior (the pseudo labels' gate).
    pub fn trusts(&self, report: &FitReport) -> bool {
        self.trusts_figures(report.residual_median_m, report.relabelled_fraction)
    }

    /// The same gate on a fit's median residual (m) and relabelled fraction.
    pub fn trusts_figures(&self, residual_median_m: f64, relabelled_fraction: f64) -> bool {
        residual_median_m <= self.max_fit_residual_m && relabelled_fraction <= self.max_relabelled_fraction
    }

    /// Checks every field; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("depth_tolerance_m", self.depth_tolerance_m),
            ("max_body_distance_m", self.max_body_distance_m),
            ("max_reach_m", self.max_reach_m),
            ("max_fit_residual_m", self.max_fit_residual_m),
            ("part_distance_m", self.part_distance_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name}: must be > 0, got {v}"));
            }
        }
        if self.max_reach_m < self.max_body_distance_m {
            return Err(format!(
                "max_reach_m: must be ≥ max_body_distance_m ({}), got {}",
                self.max_body_distance_m, self.max_reach_m
            ));
        }
        for (name, v) in [
            ("part_keep_radius_m", self.part_keep_radius_m),
            ("claim_distance_m", self.claim_distance_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name}: must be ≥ 0, got {v}"));
            }
        }
        for (name, v) in [
            ("max_relabelled_fraction", self.max_relabelled_fraction),
            ("min_explained_fraction", self.min_explained_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name}: must be in 0..=1, got {v}"));
            }
        }
        Ok(())
    }
}

/// One tracked person's predicted body.
#[derive(Clone, Debug)]
pub struct PriorBody {
    pub person: TrackId,
    /// Predicted mesh vertices (world frame, the model's vertex order).
    pub vertices: Vec<Point3>,
}

/// What the prior did in one frame set.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PriorStats {
    /// Predicted bodies rendered.
    pub bodies: usize,
    /// View points labelled as a body part by the parser.
    pub body_points: usize,
    /// Of those, points no predicted body explains that became background.
    pub dropped: usize,
    /// Of those, fused points whose part the predicted bodies changed (`parts`).
    #[serde(default)]
    pub relabelled: usize,
    /// Fused background points a predicted body claimed (`parts`).
    #[serde(default)]
    pub claimed: usize,
    /// Tracks whose prior explained too little this frame set: it changed nothing, and they
    /// get no prior next frame set.
    pub reinitialised: Vec<TrackId>,
    /// Per predicted body: how well it explains the data.
    pub agreement: Vec<BodyAgreement>,
}

/// The predicted bodies' vertices in one k-d tree: which body has a vertex within
/// `radius_m` of a point.
struct VertexTree {
    radius_m: f64,
    tree: ImmutableKdTree<f64, u64, 3, 32>,
    body_of: Vec<usize>,
}

impl VertexTree {
    fn new(bodies: &[PriorBody], radius_m: f64) -> VertexTree {
        let mut pts: Vec<[f64; 3]> = Vec::new();
        let mut body_of = Vec::new();
        for (b, body) in bodies.iter().enumerate() {
            pts.extend(body.vertices.iter().map(|v| [v.x, v.y, v.z]));
            body_of.extend(std::iter::repeat_n(b, body.vertices.len()));
        }
        VertexTree {
            radius_m,
            tree: ImmutableKdTree::new_from_slice(&pts),
            body_of,
        }
    }

    /// The body with the nearest vertex to `p`, if that vertex lies within `radius_m`.
    fn nearest_body(&self, p: &Point3) -> Option<usize> {
        if self.body_of.is_empty() {
            return None;
        }
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
        (nn.distance <= self.radius_m * self.radius_m).then(|| self.body_of[nn.item as usize])
    }

    /// Whether a vertex of any body lies within `radius_m` of `p`.
    fn near(&self, p: &Point3) -> bool {
        self.nearest_body(p).is_some()
    }
}

/// One predicted body's agreement with this frame set's data.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BodyAgreement {
    pub person: TrackId,
    /// Body points (all views) within `max_reach_m` of the body's box, nearest to it.
    pub body_points: usize,
    /// Fraction of those the body explains.
    pub explained_fraction: f64,
}

/// Where a body point stands with respect to the predicted bodies.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Explanation {
    /// Body `b` explains it.
    Explained(usize),
    /// No body explains it; body `b` is the nearest within reach.
    Unexplained(usize),
    /// No body is within reach.
    OutOfReach,
}

/// The predicted bodies' boxes grown by the reach, with their centroids.
struct Reach {
    lo: Vec<Point3>,
    hi: Vec<Point3>,
    centroid: Vec<Point3>,
}

impl Reach {
    fn new(bodies: &[PriorBody], reach_m: f64) -> Reach {
        let mut r = Reach {
            lo: Vec::new(),
            hi: Vec::new(),
            centroid: Vec::new(),
        };
        for b in bodies {
            let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
            let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
            let mut sum = nalgebra::Vector3::zeros();
            for v in &b.vertices {
                lo = lo.inf(v);
                hi = hi.sup(v);
                sum += v.coords;
            }
            let grow = nalgebra::Vector3::repeat(reach_m);
            r.lo.push(lo - grow);
            r.hi.push(hi + grow);
            r.centroid.push(Point3::from(sum / b.vertices.len().max(1) as f64));
        }
        r
    }

    /// The body whose grown box holds `p` and whose centroid is nearest.
    fn nearest(&self, p: &Point3) -> Option<usize> {
        (0..self.lo.len())
            .filter(|&b| (0..3).all(|a| p[a] >= self.lo[b][a] && p[a] <= self.hi[b][a]))
            .min_by(|&a, &b| {
                (self.centroid[a] - p)
                    .norm_squared()
                    .total_cmp(&(self.centroid[b] - p).norm_squared())
            })
    }
}

/// Applies the prior to the views' points in place (see the module docs); `bodies` are the
/// predicted bodies of `model`. Views of cameras not in `rig` are left alone. A body that
/// explains less than `min_explained_fraction` of the body points nearest to it changes
/// nothing and is listed in [`PriorStats::reinitialised`].
pub fn apply_prior(model: &BodyModel, rig: &Rig, bodies: &[PriorBody], views: &mut [ViewResult], cfg: &PriorConfig) -> PriorStats {
    if bodies.is_empty() {
        return PriorStats::default();
    }
    let renders = render_views(model, rig, bodies, views);
    apply_prior_with_renders(bodies, &renders, views, cfg)
}

/// A view's rendered predicted bodies and the pose of its depth camera.
pub struct ViewRender {
    pub render: BodyRender,
    pub world_from_depth: crate::geom::Isometry3,
}

/// The predicted bodies rendered into each view's depth camera (None: camera not in the rig).
fn render_views(model: &BodyModel, rig: &Rig, bodies: &[PriorBody], views: &[ViewResult]) -> Vec<Option<ViewRender>> {
    let fitted: Vec<FittedBody> = bodies
        .iter()
        .map(|b| FittedBody {
            person: b.person,
            vertices: &b.vertices,
        })
        .collect();
    use rayon::prelude::*;
    views
        .par_iter()
        .map(|v| {
            let cam = rig.cameras.get(v.camera_index)?;
            let world_from_depth = cam.world_from_depth();
            let render = render_bodies(model, &fitted, &cam.depth, &world_from_depth);
            Some(ViewRender { render, world_from_depth })
        })
        .collect()
}

/// [`apply_prior`] with the views' renders given (`renders[i]` belongs to `views[i]`).
pub fn apply_prior_with_renders(
    bodies: &[PriorBody],
    renders: &[Option<ViewRender>],
    views: &mut [ViewResult],
    cfg: &PriorConfig,
) -> PriorStats {
    let mut stats = PriorStats {
        bodies: bodies.len(),
        ..Default::default()
    };
    if bodies.is_empty() {
        return stats;
    }
    let explanations = explain_views(bodies, renders, views, cfg);
    let mut counts = vec![[0usize; 2]; bodies.len()];
    for e in explanations.iter().flatten() {
        match e {
            Explanation::Explained(b) => counts[*b][1] += 1,
            Explanation::Unexplained(b) => counts[*b][0] += 1,
            Explanation::OutOfReach => {}
        }
    }
    let mut agrees = vec![true; bodies.len()];
    for (b, [unexplained, explained]) in counts.iter().enumerate() {
        let total = unexplained + explained;
        let fraction = if total == 0 { 1.0 } else { *explained as f64 / total as f64 };
        agrees[b] = fraction >= cfg.min_explained_fraction;
        if !agrees[b] {
            stats.reinitialised.push(bodies[b].person);
        }
        stats.agreement.push(BodyAgreement {
            person: bodies[b].person,
            body_points: total,
            explained_fraction: fraction,
        });
    }
    for (view, expl) in views.iter_mut().zip(&explanations) {
        let body_points = view.points.iter_mut().filter(|p| p.part != 0);
        for (p, e) in body_points.zip(expl) {
            stats.body_points += 1;
            if let Explanation::Unexplained(b) = e {
                if agrees[*b] {
                    p.part = 0;
                    p.person = NO_PERSON;
                    stats.dropped += 1;
                }
            }
        }
    }
    stats
}

/// What [`take_parts`] changed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartsTaken {
    /// Body points whose part changed.
    pub relabelled: usize,
    /// Background points claimed by a body.
    pub claimed: usize,
}

/// The part half (`parts`), on the fused cloud after tracking (person ids are track ids):
/// each body point of a predicted body's person within `part_distance_m` of it takes its part
/// with the body's side (see [`BodyTree::part_at`]), and background points within
/// `claim_distance_m` of a body join its person (the nearest body's, see
/// [`BodyTree::claim`]). The fit reads the parser's parts (the fused persons' clouds), so a
/// wrong fit cannot confirm itself through the labels it gave.
pub fn take_parts(cloud: &mut LabelledCloud, bodies: &[PriorBody], vertex_parts: &[Part], cfg: &PriorConfig) -> PartsTaken {
    use rayon::prelude::*;
    let grow_m = cfg.part_distance_m.max(cfg.claim_distance_m);
    let trees: Vec<Option<BodyTree>> = bodies.par_iter().map(|b| BodyTree::new(b, vertex_parts, grow_m)).collect();
    let mut taken = PartsTaken::default();
    // Body points: their own person's body.
    let relabel: Vec<Option<u8>> = cloud
        .points
        .par_iter()
        .map(|p| {
            if p.part == 0 {
                return None;
            }
            let b = bodies.iter().position(|b| b.person == p.person)?;
            let part = trees[b].as_ref()?.part_at(&p.point(), p.part, cfg)?;
            (part as u8 != p.part).then_some(part as u8)
        })
        .collect();
    for (p, r) in cloud.points.iter_mut().zip(relabel) {
        if let Some(part) = r {
            p.part = part;
            taken.relabelled += 1;
        }
    }
    // Background points: the nearest body that claims them.
    if cfg.claim_distance_m > 0.0 {
        let claims: Vec<Option<(u8, TrackId)>> = cloud
            .points
            .par_iter()
            .map(|p| {
                if p.person != NO_PERSON || p.part != 0 {
                    return None;
                }
                let q = p.point();
                let claims = trees
                    .iter()
                    .zip(bodies)
                    .filter_map(|(t, b)| Some((t.as_ref()?.claim(&q, cfg.claim_distance_m)?, b.person)));
                claims
                    .min_by(|a, b| a.0 .1.total_cmp(&b.0 .1))
                    .map(|((part, _), person)| (part as u8, person))
            })
            .collect();
        for (p, c) in cloud.points.iter_mut().zip(claims) {
            if let Some((part, person)) = c {
                p.part = part;
                p.person = person;
                taken.claimed += 1;
            }
        }
    }
    taken
}

/// How far above its soles (m) a point beside a foot must lie to be claimed.
const SOLE_CLEARANCE_M: f64 = 0.04;

/// One predicted body's vertices in a k-d tree, with their parts.
struct BodyTree<'a> {
    tree: ImmutableKdTree<f64, u64, 3, 32>,
    parts: &'a [Part],
    /// The vertices' box grown by the largest distance asked for: nothing outside is near.
    lo: Point3,
    hi: Point3,
    /// The body's feet-to-head axis and the height of its soles along it (None: the model's
    /// parts do not name a head and feet; feet then claim nothing).
    soles: Option<(Vector3, f64)>,
}

impl<'a> BodyTree<'a> {
    /// None when the body has no vertices.
    fn new(body: &PriorBody, parts: &'a [Part], grow_m: f64) -> Option<BodyTree<'a>> {
        if body.vertices.is_empty() {
            return None;
        }
        let pts: Vec<[f64; 3]> = body.vertices.iter().map(|v| [v.x, v.y, v.z]).collect();
        let grow = Vector3::repeat(grow_m);
        let lo = body.vertices.iter().fold(Point3::from(grow * f64::INFINITY), |a, v| a.inf(v)) - grow;
        let hi = body.vertices.iter().fold(Point3::from(grow * f64::NEG_INFINITY), |a, v| a.sup(v)) + grow;
        Some(BodyTree {
            tree: ImmutableKdTree::new_from_slice(&pts),
            parts,
            lo,
            hi,
            soles: soles_of(body, parts),
        })
    }

    /// The nearest vertex to `p` (index, distance in m), if `p` lies in the grown box.
    fn nearest(&self, p: &Point3) -> Option<(usize, f64)> {
        if (0..3).any(|k| p[k] < self.lo[k] || p[k] > self.hi[k]) {
            return None;
        }
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
        Some((nn.item as usize, nn.distance.sqrt()))
    }

    fn part(&self, vertex: usize) -> Part {
        self.parts.get(vertex).copied().unwrap_or(Part::Background)
    }

    /// The body's part for a point labelled `parser_part` within `part_distance_m` of it: the
    /// nearest vertex's part, or, where a vertex of the parser's Pascal group lies within
    /// `part_keep_radius_m` beyond the nearest, the nearest such vertex's part (the parser's
    /// part with the body's side). None beyond `part_distance_m` or on a vertex without part.
    fn part_at(&self, p: &Point3, parser_part: u8, cfg: &PriorConfig) -> Option<Part> {
        let (v, d) = self.nearest(p)?;
        if d > cfg.part_distance_m {
            return None;
        }
        let nearest = self.part(v);
        let want = Part::from_u8(parser_part).unwrap_or(Part::Background);
        if cfg.part_keep_radius_m > 0.0 && want != Part::Background && nearest.pascal() != want.pascal() {
            let r = d + cfg.part_keep_radius_m;
            let kept = self
                .tree
                .within_unsorted::<SquaredEuclidean>(&[p.x, p.y, p.z], r * r)
                .into_iter()
                .filter(|n| self.part(n.item as usize).pascal() == want.pascal())
                .min_by(|a, b| a.distance.total_cmp(&b.distance));
            if let Some(n) = kept {
                return Some(self.part(n.item as usize));
            }
        }
        (nearest != Part::Background).then_some(nearest)
    }

    /// The nearest vertex's part and its distance (m), when a background point at `p` is
    /// claimed: within `max_distance_m` and more than `SOLE_CLEARANCE_M` above the soles (below
    /// lies the floor; a body without soles claims nothing beside its feet).
    fn claim(&self, p: &Point3, max_distance_m: f64) -> Option<(Part, f64)> {
        let above_soles = self.soles.map(|(up, sole)| p.coords.dot(&up) > sole + SOLE_CLEARANCE_M);
        if above_soles == Some(false) {
            return None;
        }
        let (v, d) = self.nearest(p)?;
        let part = self.part(v);
        let foot = matches!(part, Part::FootLeft | Part::FootRight);
        (d <= max_distance_m && part != Part::Background && (!foot || above_soles.is_some())).then_some((part, d))
    }
}

/// A body's feet-to-head axis (head centroid minus feet centroid) and the lowest foot vertex's
/// height along it; None when the parts name no head or no feet.
fn soles_of(body: &PriorBody, parts: &[Part]) -> Option<(Vector3, f64)> {
    let is_foot = |p: Part| matches!(p, Part::FootLeft | Part::FootRight);
    let mean = |want: &dyn Fn(Part) -> bool| {
        let vs: Vec<Vector3> = body
            .vertices
            .iter()
            .zip(parts)
            .filter(|(_, p)| want(**p))
            .map(|(v, _)| v.coords)
            .collect();
        (!vs.is_empty()).then(|| vs.iter().sum::<Vector3>() / vs.len() as f64)
    };
    let up = (mean(&|p| p == Part::Head)? - mean(&is_foot)?).try_normalize(1e-9)?;
    let sole = body
        .vertices
        .iter()
        .zip(parts)
        .filter(|(_, p)| is_foot(**p))
        .map(|(v, _)| v.coords.dot(&up))
        .fold(f64::INFINITY, f64::min);
    Some((up, sole))
}

/// Per view, per body point (in order): how the predicted bodies explain it.
fn explain_views(bodies: &[PriorBody], renders: &[Option<ViewRender>], views: &[ViewResult], cfg: &PriorConfig) -> Vec<Vec<Explanation>> {
    let near = VertexTree::new(bodies, cfg.max_body_distance_m);
    let reach = Reach::new(bodies, cfg.max_reach_m);
    use rayon::prelude::*;
    let explain_view = |i: usize, view: &ViewResult| -> Vec<Explanation> {
        let body_points: Vec<(&LabelledPoint, &u32)> = view.points.iter().zip(&view.depth_pixels).filter(|(p, _)| p.part != 0).collect();
        let Some(Some(vr)) = renders.get(i) else {
            return vec![Explanation::OutOfReach; body_points.len()];
        };
        let seen = ViewGeometry {
            render: &vr.render,
            depth_from_world: vr.world_from_depth.inverse(),
        };
        let explain = |p: &LabelledPoint, px: usize| {
            let p_world = p.point();
            let by_depth = seen
                .explains(&p_world, px, cfg.depth_tolerance_m)
                .and_then(|person| bodies.iter().position(|b| b.person == person));
            if let Some(b) = by_depth.or_else(|| near.nearest_body(&p_world)) {
                return Explanation::Explained(b);
            }
            match reach.nearest(&p_world) {
                Some(b) => Explanation::Unexplained(b),
                None => Explanation::OutOfReach,
            }
        };
        body_points.par_iter().map(|(p, &px)| explain(p, px as usize)).collect()
    };
    views.par_iter().enumerate().map(|(i, v)| explain_view(i, v)).collect()
}

/// The rendered bodies of one view and the view's depth camera pose.
struct ViewGeometry<'a> {
    render: &'a BodyRender,
    depth_from_world: crate::geom::Isometry3,
}

impl ViewGeometry<'_> {
    /// The person whose rendered surface at pixel `px` lies within `tolerance_m` of `p_world`
    /// in depth, if any.
    fn explains(&self, p_world: &Point3, px: usize, tolerance_m: f64) -> Option<TrackId> {
        let (&z_m, &instance) = self.render.z_m.get(px).zip(self.render.instances.data.get(px))?;
        if instance == 0 || z_m <= 0.0 {
            return None;
        }
        let p_depth = self.depth_from_world * p_world;
        ((p_depth.z - z_m as f64).abs() <= tolerance_m).then_some(instance as TrackId - 1)
    }
}

/// The fraction of `points`' body points within `max_distance_m` of `body`'s vertices; None
/// when there are no body points.
pub fn explained_fraction(body: &PriorBody, points: &[LabelledPoint], max_distance_m: f64) -> Option<f64> {
    use rayon::prelude::*;
    let body_points: Vec<Point3> = points.iter().filter(|p| p.part != 0).map(|p| p.point()).collect();
    if body_points.is_empty() {
        return None;
    }
    // Most points lie in a cell that holds a vertex; only the others need the search.
    let cells = FilledCells::new(&body.vertices, max_distance_m);
    let rest: Vec<&Point3> = body_points.par_iter().filter(|p| !cells.holds(p)).collect();
    let far = if rest.is_empty() {
        0
    } else {
        let tree = VertexTree::new(std::slice::from_ref(body), max_distance_m);
        rest.par_iter().filter(|p| !tree.near(p)).count()
    };
    Some((body_points.len() - far) as f64 / body_points.len() as f64)
}

/// The cells of a grid of side `radius / √3` that hold a vertex: any point of such a cell lies
/// within the radius of that vertex (the cell's diagonal is the radius), so a point in one is
/// near the vertices without a search.
struct FilledCells {
    side_m: f64,
    cells: std::collections::HashSet<[i64; 3]>,
}

impl FilledCells {
    fn new(vertices: &[Point3], radius_m: f64) -> FilledCells {
        // A hair under the diagonal, so that rounding cannot admit a point beyond the radius.
        let side_m = radius_m / 3f64.sqrt() * (1.0 - 1e-9);
        let mut out = FilledCells {
            side_m,
            cells: Default::default(),
        };
        if side_m > 0.0 {
            out.cells = vertices.iter().filter_map(|v| out.cell(v)).collect();
        }
        out
    }

    fn cell(&self, p: &Point3) -> Option<[i64; 3]> {
        let k = |x: f64| (x / self.side_m).floor();
        let c = [k(p.x), k(p.y), k(p.z)];
        c.iter().all(|x| x.is_finite() && x.abs() < 1e15).then(|| c.map(|x| x as i64))
    }

    fn holds(&self, p: &Point3) -> bool {
        self.cell(p).is_some_and(|c| self.cells.contains(&c))
    }
}

/// A fit that may become a prior body.
#[derive(Clone, Copy, Debug)]
pub struct PriorCandidate<'a> {
    pub person: TrackId,
    pub residual_median_m: f64,
    pub relabelled_fraction: f64,
    /// The fitted vertices (world frame).
    pub vertices: &'a [Point3],
}

/// Next frame set's predicted bodies (constant position): the trusted candidates, except those
/// of `reinitialised` tracks.
pub fn next_prior<'a>(
    cfg: &PriorConfig,
    candidates: impl IntoIterator<Item = PriorCandidate<'a>>,
    reinitialised: &[TrackId],
) -> Vec<PriorBody> {
    candidates
        .into_iter()
        .filter(|c| !reinitialised.contains(&c.person))
        .filter(|c| cfg.trusts_figures(c.residual_median_m, c.relabelled_fraction))
        .map(|c| PriorBody {
            person: c.person,
            vertices: c.vertices.to_vec(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::LabelImage;

    /// A body: a 0.3 m cube of vertices (5 cm apart) centred at `centre`.
    fn cube_body(person: TrackId, centre: Point3) -> PriorBody {
        let mut vertices = Vec::new();
        for i in 0..7 {
            for j in 0..7 {
                for k in 0..7 {
                    let o = nalgebra::Vector3::new(i as f64, j as f64, k as f64) * 0.05 - nalgebra::Vector3::repeat(0.15);
                    vertices.push(centre + o);
                }
            }
        }
        PriorBody { person, vertices }
    }

    #[test]
    fn the_explained_fraction_counts_the_points_within_the_distance_of_a_vertex() {
        // Against a brute-force count, for points on, near and far from a body (the grid's fast
        // accept must never admit a point beyond the distance).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let body = cube_body(0, Point3::new(0.4, -0.2, 1.0));
        for radius_m in [0.03, 0.06, 0.15] {
            let points: Vec<LabelledPoint> = (0..3000)
                .map(|_| {
                    point(
                        [0.4, -0.2, 1.0].map(|c| c + rng.random_range(-0.35f32..0.35)),
                        1 + rng.random_range(0..3),
                    )
                })
                .collect();
            let near = |p: &LabelledPoint| body.vertices.iter().any(|v| (v - p.point()).norm() <= radius_m);
            let want = points.iter().filter(|p| near(p)).count() as f64 / points.len() as f64;
            let got = explained_fraction(&body, &points, radius_m).unwrap();
            assert!((got - want).abs() < 1e-12, "radius {radius_m}: {got} vs brute force {want}");
            assert!(want > 0.05 && want < 0.95, "radius {radius_m}: the points test both sides ({want})");
        }
        assert_eq!(explained_fraction(&body, &[point([0.0; 3], 0)], 0.15), None);
    }

    fn point(p: [f32; 3], part: u8) -> LabelledPoint {
        LabelledPoint {
            p_world: p,
            rgb: [0; 3],
            part,
            person: 0,
            camera: 0,
        }
    }

    fn view(points: Vec<LabelledPoint>) -> ViewResult {
        ViewResult {
            depth_pixels: vec![0; points.len()],
            points,
            ..Default::default()
        }
    }

    /// A 1×1 render that covers nothing.
    fn empty_render() -> Option<ViewRender> {
        Some(ViewRender {
            render: BodyRender {
                width: 1,
                height: 1,
                parts: LabelImage::new(1, 1, 1),
                instances: LabelImage::new(1, 1, 1),
                z_m: vec![0.0],
            },
            world_from_depth: crate::geom::Isometry3::identity(),
        })
    }

    /// On-body points at the cube's surface, then the clutter points.
    fn views_with(clutter: &[[f32; 3]], on_body: usize) -> Vec<ViewResult> {
        let mut points: Vec<LabelledPoint> = (0..on_body)
            .map(|i| point([0.15, -0.15 + 0.3 * i as f32 / on_body as f32, 0.0], 5))
            .collect();
        points.extend(clutter.iter().map(|&p| point(p, 7)));
        vec![view(points)]
    }

    #[test]
    fn clutter_near_a_body_but_unexplained_is_dropped_and_points_on_it_are_kept() {
        let cfg = PriorConfig {
            enabled: true,
            ..Default::default()
        };
        let bodies = [cube_body(3, Point3::origin())];
        // 0.3 m from the cube's face: beyond max_body_distance_m, within max_reach_m.
        // 3 m away: out of reach (maybe a person without a prior), left alone.
        let mut views = views_with(&[[0.45, 0.0, 0.0], [3.0, 0.0, 0.0]], 20);
        let stats = apply_prior_with_renders(&bodies, &[empty_render()], &mut views, &cfg);
        let pts = &views[0].points;
        assert_eq!(stats.dropped, 1);
        assert!(stats.reinitialised.is_empty());
        assert!(pts[..20].iter().all(|p| p.part == 5), "points on the body keep their labels");
        assert_eq!(
            (pts[20].part, pts[20].person),
            (0, NO_PERSON),
            "clutter next to the body became background"
        );
        assert_eq!(pts[21].part, 7, "points out of every body's reach are left to the parser");
    }

    #[test]
    fn a_rendered_surface_at_the_points_depth_explains_it() {
        let cfg = PriorConfig::default();
        let body = cube_body(3, Point3::new(0.0, 0.0, 1.0));
        let mut views = views_with(&[[0.45, 0.0, 1.0]], 20);
        for p in views[0].points[..20].iter_mut() {
            p.p_world[2] = 1.0;
        }
        // The depth camera sits at the world origin; pixel 0 sees person 3's surface at z 1 m.
        let mut vr = empty_render();
        if let Some(v) = vr.as_mut() {
            v.render.instances.data[0] = 4;
            v.render.z_m[0] = 1.0;
        }
        let stats = apply_prior_with_renders(std::slice::from_ref(&body), &[vr], &mut views, &cfg);
        assert_eq!(stats.dropped, 0);
        assert_eq!(views[0].points[20].part, 7);
    }

    #[test]
    fn a_persons_points_take_its_predicted_bodys_part_and_side() {
        let cfg = PriorConfig::default();
        let body = cube_body(3, Point3::origin());
        // The cube's x > 0 half is the right upper leg, the rest the torso.
        let vertex_parts: Vec<Part> = body
            .vertices
            .iter()
            .map(|v| if v.x > 0.01 { Part::UpperLegRight } else { Part::Torso })
            .collect();
        let of = |p: [f32; 3], part: Part, person| LabelledPoint {
            person,
            ..point(p, part as u8)
        };
        let mut cloud = LabelledCloud {
            points: vec![
                // On the right leg, labelled left leg (a swapped side) and hand (bleeding).
                of([0.15, 0.0, 0.0], Part::UpperLegLeft, 3),
                of([0.15, 0.05, 0.0], Part::HandLeft, 3),
                // On the torso, labelled torso: kept.
                of([-0.15, 0.0, 0.0], Part::Torso, 3),
                // 0.15 m off the body: beyond part_distance_m, the parser's part stays.
                of([0.3, 0.0, 0.0], Part::HandLeft, 3),
                // Another person's point on the body, and a background point: left alone.
                of([0.15, 0.0, 0.0], Part::UpperLegLeft, 4),
                // Background on the body (claimed) and 0.1 m off it (left alone).
                of([-0.15, 0.02, 0.0], Part::Background, NO_PERSON),
                of([-0.25, 0.0, 0.0], Part::Background, NO_PERSON),
            ],
        };
        let taken = take_parts(&mut cloud, std::slice::from_ref(&body), &vertex_parts, &cfg);
        let parts: Vec<u8> = cloud.points.iter().map(|p| p.part).collect();
        let want = [
            Part::UpperLegRight,
            Part::UpperLegRight,
            Part::Torso,
            Part::HandLeft,
            Part::UpperLegLeft,
            Part::Torso,
            Part::Background,
        ];
        assert_eq!(parts, want.map(|p| p as u8));
        assert_eq!(taken, PartsTaken { relabelled: 2, claimed: 1 });
        assert_eq!((cloud.points[5].person, cloud.points[6].person), (3, NO_PERSON));
    }

    #[test]
    fn background_beside_a_foot_is_claimed_only_above_the_soles() {
        let cfg = PriorConfig::default();
        let body = cube_body(3, Point3::origin());
        // Head on top, feet at the bottom (z −0.15 and −0.10), torso between.
        let vertex_parts: Vec<Part> = body
            .vertices
            .iter()
            .map(|v| match v.z {
                z if z > 0.09 => Part::Head,
                z if z < -0.09 => Part::FootLeft,
                _ => Part::Torso,
            })
            .collect();
        let bg = |p: [f32; 3]| LabelledPoint {
            person: NO_PERSON,
            ..point(p, 0)
        };
        // Beside the foot at the soles' height (the floor), beside it 5 cm higher, beside the torso.
        let mut cloud = LabelledCloud {
            points: vec![bg([0.17, 0.0, -0.15]), bg([0.17, 0.0, -0.10]), bg([0.17, 0.0, 0.0])],
        };
        let taken = take_parts(&mut cloud, std::slice::from_ref(&body), &vertex_parts, &cfg);
        let parts: Vec<u8> = cloud.points.iter().map(|p| p.part).collect();
        assert_eq!(parts, [Part::Background, Part::FootLeft, Part::Torso].map(|p| p as u8));
        assert_eq!(taken.claimed, 2);
    }

    #[test]
    fn no_prior_bodies_change_nothing() {
        let cfg = PriorConfig::default();
        let mut views = views_with(&[[0.6, 0.0, 0.0]], 20);
        let before = views[0].points.clone();
        let stats = apply_prior_with_renders(&[], &[empty_render()], &mut views, &cfg);
        assert_eq!((stats.bodies, stats.dropped), (0, 0));
        assert_eq!(views[0].points, before);
    }

    #[test]
    fn a_body_the_data_disagree_with_changes_nothing_and_is_reinitialised() {
        let cfg = PriorConfig::default();
        let bodies = [cube_body(3, Point3::origin())];
        // Most body points lie 0.3 m off the predicted body: the fit is wrong, not the data.
        let clutter: Vec<[f32; 3]> = (0..30).map(|i| [0.45, 0.01 * i as f32, 0.0]).collect();
        let mut views = views_with(&clutter, 5);
        let stats = apply_prior_with_renders(&bodies, &[empty_render()], &mut views, &cfg);
        assert_eq!(stats.dropped, 0);
        assert_eq!(stats.reinitialised, vec![3]);
        let next = next_prior(
            &cfg,
            [PriorCandidate {
                person: 3,
                residual_median_m: 0.01,
                relabelled_fraction: 0.1,
                vertices: &bodies[0].vertices,
            }],
            &stats.reinitialised,
        );
        assert!(next.is_empty(), "a re-initialised track gets no prior next frame set");
    }

    #[test]
    fn only_trusted_fits_become_priors() {
        let cfg = PriorConfig::default();
        let body = cube_body(1, Point3::origin());
        let candidate = |person, residual_median_m, relabelled_fraction| PriorCandidate {
            person,
            residual_median_m,
            relabelled_fraction,
            vertices: &body.vertices,
        };
        let next = next_prior(
            &cfg,
            [candidate(1, 0.01, 0.1), candidate(2, 0.08, 0.1), candidate(3, 0.01, 0.5)],
            &[],
        );
        assert_eq!(next.iter().map(|b| b.person).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn the_config_rejects_bad_fields_by_name() {
        let bad = PriorConfig {
            max_reach_m: 0.1,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("max_reach_m"));
        let bad = PriorConfig {
            min_explained_fraction: 1.5,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("min_explained_fraction"));
        assert!(PriorConfig::default().validate().is_ok());
    }
}
