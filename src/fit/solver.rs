//! The per-person fitter: precomputed model state, the centroid stage, the full robust stage
//! (Levenberg-Marquardt or Adam) and label refinement.

use super::prior::PosePrior;
use super::sides::needs_side_resolution;
use super::{Ablation, FitConfig, FitError, FitReport, FitResult, FreeSpace, Optimiser, PendingRefinement, ResidualKind, SideMode};
use crate::body::{BodyModel, BodyOutput, BodyParams, JacobianRequest};
use crate::cloud::LabelledPoint;
use crate::eval::body::umeyama;
use crate::fit::sample::vertex_normals;
use crate::geom::{Matrix3, Point3, Rotation3, Vector3};
use crate::parts::{Part, PascalPart, Side, NUM_PARTS, NUM_PASCAL_PARTS};

/// Match classes: canonical part ids 0..15 (0 = every part), then 15 + Pascal group id (both
/// sides of a limb, for clouds without sides).
const NUM_CLASSES: usize = NUM_PARTS + NUM_PASCAL_PARTS;

fn pascal_class(p: Part) -> usize {
    NUM_PARTS + p.pascal() as usize
}
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::{DMatrix, DVector};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::time::Instant;

type Tree = ImmutableKdTree<f64, u64, 3, 32>;

/// Whether some part's mean centroid lies more than `min_shift_m` from its coordinate-wise
/// median (`FitConfig::robust_start_m`).
fn means_off_medians(mean: &[Option<(Vector3, usize)>], median: &[Option<(Vector3, usize)>], min_shift_m: f64) -> bool {
    mean.iter()
        .zip(median)
        .any(|(a, b)| matches!((a, b), (Some(a), Some(b)) if (a.0 - b.0).norm() > min_shift_m))
}

/// Labelled points a side test scores at most (an even stride over the person's).
const SIDE_TEST_POINTS: usize = 3000;

/// The settings of one stage of a fit ([`Fitter::fit_rounds`]).
#[derive(Clone, Copy, Debug)]
struct Rounds<'s> {
    /// Correspondence rounds of the full stage.
    outer: usize,
    /// Use the pose prior's mixture components (else its single Gaussian).
    mixture: bool,
    /// The warm start is the previous frame's fit: unseen joints hold it.
    hold: bool,
    /// Limb points match either side's vertices of their Pascal group.
    unsided: bool,
    /// The depth views: vertices in their free space are pulled out of it
    /// (`free_space_fit_weight`).
    seen: Option<&'s FreeSpace>,
}

/// The canonical part of every point (an unknown id reads as background).
fn part_labels(points: &[LabelledPoint]) -> Vec<Part> {
    points.iter().map(|p| Part::from_u8(p.part).unwrap_or(Part::Background)).collect()
}

/// Points per part for measuring its coverage.
const COVER_POINTS: usize = 400;
/// A model anchor counts as seen with a point of its part this close (m).
const COVER_RADIUS_M: f64 = 0.05;
/// The coverage of a part all cameras see well (clothing and noise keep it below 1).
const COVER_FULL: f64 = 0.8;
/// Points reaching this fraction of a segment's length (90th percentile) see all of it.
const EXTENT_FULL: f64 = 0.8;
/// The pose prior's residual scale on a joint whose part is fully seen (its weight share is the square).
const PRIOR_MIN_SCALE: f64 = 0.1;

fn tree_of(points: &[Vector3]) -> Tree {
    let pts: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
    ImmutableKdTree::new_from_slice(&pts)
}

/// Anny body joints (root first), then SMPL-X's; names missing from the model are skipped.
const ANNY_BODY: [&str; 26] = [
    "root",
    "spine05",
    "spine04",
    "spine03",
    "spine02",
    "spine01",
    "neck01",
    "head",
    "clavicle.L",
    "shoulder01.L",
    "upperarm01.L",
    "lowerarm01.L",
    "wrist.L",
    "clavicle.R",
    "shoulder01.R",
    "upperarm01.R",
    "lowerarm01.R",
    "wrist.R",
    "upperleg01.L",
    "lowerleg01.L",
    "foot.L",
    "upperleg01.R",
    "lowerleg01.R",
    "foot.R",
    "neck02",
    "neck03",
];
/// SMPL-X body joints: the first 22 kinematic joints (pelvis … wrists).
const SMPLX_BODY: &[&str] = crate::body::labels::SMPLX_JOINT_NAMES.split_at(22).0;

fn joints_by_name(model: &BodyModel, names: &[&str]) -> Vec<usize> {
    let jn = model.joint_names();
    names.iter().filter_map(|n| jn.iter().position(|m| m == n)).collect()
}

/// The free joints when the configuration names none: the model's body joints, root first.
pub(crate) fn default_free_joints(model: &BodyModel) -> Vec<usize> {
    let mut v = joints_by_name(model, &ANNY_BODY[..24]);
    if v.len() < 10 {
        v = joints_by_name(model, SMPLX_BODY);
    }
    if v.len() < 10 {
        v = (0..model.num_joints().min(22)).collect();
    }
    if let Some(k) = v.iter().position(|&j| j == 0) {
        v.remove(k);
    }
    v.insert(0, 0);
    v
}

/// Joint-angle magnitude limit (rad) by joint name: a frame-independent pose prior.
fn joint_limit(name: &str) -> f64 {
    let n = name.to_ascii_lowercase();
    if n == "root" || n == "pelvis" {
        f64::INFINITY
    } else if n.starts_with("spine") {
        0.5
    } else if n.starts_with("neck") || n == "head" {
        0.7
    } else if n.starts_with("clavicle") || n.contains("collar") {
        0.4
    } else if n.starts_with("shoulder01") {
        0.5
    } else if n.starts_with("upperarm") || n.contains("shoulder") {
        2.6
    } else if n.starts_with("lowerarm") || n.contains("elbow") {
        2.6
    } else if n.starts_with("wrist") {
        1.2
    } else if n.starts_with("upperleg") || n.contains("hip") {
        2.2
    } else if n.starts_with("lowerleg") || n.contains("knee") {
        2.6
    } else if n.starts_with("foot") || n.contains("ankle") {
        1.0
    } else {
        1.5
    }
}

/// Another person's fitted body, fixed while this one is re-fitted with the penetration penalty.
#[derive(Clone, Debug)]
pub struct OtherBody {
    pub vertices: Vec<Point3>,
    pub normals: Vec<Vector3>,
}

/// Precomputed per-model state.
pub struct Fitter<'m> {
    model: &'m BodyModel,
    cfg: FitConfig,
    free_joints: Vec<usize>,
    limits: Vec<f64>,
    /// Correspondence candidates per canonical part id (index 0: every part, for NoParts).
    anchors: Vec<Vec<usize>>,
    /// Vertices whose mean stands for a part's centroid.
    centroid_vertices: Vec<Vec<usize>>,
    rest: BodyOutput,
    n_params: usize,
    n_betas: usize,
    /// The learned pose prior, if any, and each free joint's slot in it.
    prior: Option<PosePrior>,
    prior_slots: Vec<Option<usize>>,
    /// The canonical part each free joint moves (most skinning weight), for the prior's
    /// per-joint observation scale.
    joint_parts: Vec<usize>,
    /// Per free joint: the free joints whose nearest free ancestor it is (the far end of the
    /// segment it rotates), for the prior's extent scale.
    segment_ends: Vec<Vec<usize>>,
}

/// The pose prior's state for one correspondence round.
struct PriorTerm {
    /// Residual scale per free joint (see [`Fitter::prior_scale`]).
    scale: Vec<f64>,
    /// The mixture component in use (`None`: the single Gaussian).
    component: Option<usize>,
    /// Per free joint when holding (else empty): its share of the hold, the prior's (see
    /// [`FitConfig::hold_unseen_weight`]).
    hold: Vec<f64>,
}

/// One data/penalty row: model vertex `vertex` against `target`.
#[derive(Clone, Copy, Debug)]
struct Corr {
    vertex: usize,
    target: Vector3,
    normal: Vector3,
    /// Term weight (already divided by the term's count).
    weight: f64,
    /// Hinge (penetration): only counts while (x - target)·normal < 0; not robustified.
    hinge: bool,
    /// Data row (counted in the residual report).
    data: bool,
    /// Weight factor when the cloud point lies outside the surface beyond the noise band
    /// (1 = symmetric; the clothing stage uses `outside_weight`).
    outside_weight: f64,
}

struct Prepared<'s> {
    /// Subsampled points: position and part id used for matching (0 = any part).
    pts: Vec<(Vector3, usize)>,
    /// Per canonical part: up to `COVER_POINTS` of its points, to measure how much of the part
    /// the cameras saw (see [`Fitter::prior_scale`]).
    cover_pts: Vec<Vec<Vector3>>,
    /// Use the prior's mixture components (else its single Gaussian).
    mixture: bool,
    /// The warm start is the previous frame's fit: joints the cameras do not see hold it.
    hold: bool,
    /// The depth views whose free space the fit keeps out of (`free_space_fit_weight`).
    seen: Option<&'s FreeSpace>,
}

/// What the second stage of a fit inherits from the first.
#[derive(Clone, Copy)]
struct Stage2<'s> {
    /// The warm start is the previous frame's fit.
    hold: bool,
    /// The first stage used the pose prior's mixture already.
    mixture_done: bool,
    seen: Option<&'s FreeSpace>,
}

impl<'m> Fitter<'m> {
    pub fn new(model: &'m BodyModel, cfg: FitConfig) -> Result<Fitter<'m>, FitError> {
        cfg.validate()?;
        if model.num_vertices() == 0 || model.num_joints() == 0 {
            return Err(FitError::Model {
                message: "the model has no vertices or joints".into(),
            });
        }
        let free_joints = match &cfg.research.free_joints {
            None => default_free_joints(model),
            Some(names) => {
                let mut v = vec![0];
                for n in names {
                    match model.joint_names().iter().position(|m| m == n) {
                        Some(0) => {}
                        Some(j) => v.push(j),
                        None => {
                            return Err(FitError::Config {
                                field: "free_joints",
                                message: format!("the model has no joint named '{n}'"),
                            })
                        }
                    }
                }
                v
            }
        };
        let limits = free_joints.iter().map(|&j| joint_limit(&model.joint_names()[j])).collect();
        let rest = model.forward(&BodyParams::zeros(model));
        let parts = model.vertex_parts();
        // Voxel-decimated anchors per part at rest.
        let mut anchors = vec![Vec::new(); NUM_PARTS];
        let mut seen = std::collections::HashSet::new();
        for (i, v) in rest.vertices.iter().enumerate() {
            let p = parts.get(i).copied().unwrap_or(Part::Background) as usize;
            if p == 0 {
                continue;
            }
            let key = (
                p,
                (v.x / cfg.data.anchor_voxel_m).floor() as i64,
                (v.y / cfg.data.anchor_voxel_m).floor() as i64,
                (v.z / cfg.data.anchor_voxel_m).floor() as i64,
            );
            if seen.insert(key) {
                anchors[p].push(i);
            }
        }
        let all: Vec<usize> = anchors[1..].iter().flatten().copied().collect();
        anchors[0] = all;
        anchors.resize(NUM_CLASSES, Vec::new());
        for p in Part::body() {
            let a = anchors[*p as usize].clone();
            anchors[pascal_class(*p)].extend(a);
        }
        let centroid_vertices = (0..NUM_CLASSES)
            .map(|p| {
                let a = &anchors[p];
                let step = (a.len() / 48).max(1);
                a.iter().step_by(step).copied().collect()
            })
            .collect();
        let n_betas = if cfg.research.fit_betas { model.num_betas() } else { 0 };
        let n_params = 3 * free_joints.len() + n_betas + 3;
        let segment_ends: Vec<Vec<usize>> = free_joints
            .iter()
            .map(|&j| {
                free_joints
                    .iter()
                    .copied()
                    .filter(|&c| {
                        let mut a = model.parents()[c];
                        while let Some(k) = a {
                            if free_joints.contains(&k) {
                                return k == j;
                            }
                            a = model.parents()[k];
                        }
                        false
                    })
                    .collect()
            })
            .collect();
        let joint_parts = {
            let mut mass = vec![[0.0f64; NUM_PARTS]; model.num_joints()];
            let w = model.skinning_weights();
            for v in 0..w.num_rows().min(parts.len()) {
                for (j, x) in w.row(v) {
                    if let Some(m) = mass.get_mut(j) {
                        m[parts[v] as usize] += x;
                    }
                }
            }
            free_joints
                .iter()
                .map(|&j| (1..NUM_PARTS).max_by(|&a, &b| mass[j][a].total_cmp(&mass[j][b])).unwrap_or(0))
                .collect()
        };
        Ok(Fitter {
            model,
            cfg,
            free_joints,
            limits,
            anchors,
            centroid_vertices,
            rest,
            n_params,
            n_betas,
            prior: None,
            prior_slots: Vec::new(),
            joint_parts,
            segment_ends,
        })
    }

    /// Adds a learned pose prior (weighted by `pose_prior_weight`; the centroid stage also pulls
    /// towards its mean instead of the rest pose). Fails when it names joints the model lacks.
    pub fn with_pose_prior(mut self, prior: PosePrior) -> Result<Self, FitError> {
        let nj = self.model.num_joints();
        if prior.joints.iter().any(|&j| j >= nj) || prior.precision.nrows() != 3 * prior.joints.len() {
            return Err(FitError::Model {
                message: format!(
                    "the pose prior covers {} joints that do not all exist in this {nj}-joint model",
                    prior.joints.len()
                ),
            });
        }
        self.prior_slots = self
            .free_joints
            .iter()
            .map(|&j| if j == 0 { None } else { prior.joints.iter().position(|&k| k == j) })
            .collect();
        self.prior = Some(prior);
        Ok(self)
    }

    pub fn pose_prior(&self) -> Option<&PosePrior> {
        self.prior.as_ref()
    }

    /// The rest-pose reference of the centroid stage: the prior's mean, else zero.
    fn reference_pose(&self, j: usize) -> Vector3 {
        self.prior.as_ref().and_then(|p| p.mean_of(j)).unwrap_or_else(Vector3::zeros)
    }

    /// Per covered joint of the prior: the residual scale of its free joint (1 if not free).
    fn slot_scale(&self, prior: &PosePrior, scale: &[f64]) -> Vec<f64> {
        let mut slot_scale = vec![1.0; prior.joints.len()];
        for (q, s) in self.prior_slots.iter().enumerate() {
            if let Some(k) = *s {
                slot_scale[k] = scale.get(q).copied().unwrap_or(1.0);
            }
        }
        slot_scale
    }

    /// Adds the prior's cost `w (θ−μ)ᵀP(θ−μ)`, and with `hg` its gradient and Gauss-Newton block.
    /// `term.scale` (per free joint, see [`Fitter::prior_scale`]) multiplies each joint's θ − μ.
    fn add_pose_prior(&self, p: &BodyParams, term: &PriorTerm, hg: Option<(&mut DMatrix<f64>, &mut DVector<f64>)>, cost: &mut f64) {
        let (Some(prior), w) = (&self.prior, self.cfg.priors.pose_prior_weight) else {
            return;
        };
        if w <= 0.0 {
            return;
        }
        let (mut r, precision, constant) = prior.term(term.component, &p.pose);
        let slot_scale = self.slot_scale(prior, &term.scale);
        for (k, f) in slot_scale.iter().enumerate() {
            for a in 0..3 {
                r[3 * k + a] *= f;
            }
        }
        let pr = precision * &r;
        *cost += w * (r.dot(&pr) + constant);
        if let Some((h, g)) = hg {
            for (q1, s1) in self.prior_slots.iter().enumerate() {
                let Some(k1) = *s1 else { continue };
                let f1 = slot_scale[k1];
                for a in 0..3 {
                    g[3 * q1 + a] += w * f1 * pr[3 * k1 + a];
                }
                for (q2, s2) in self.prior_slots.iter().enumerate() {
                    let Some(k2) = *s2 else { continue };
                    let f = w * f1 * slot_scale[k2];
                    for a in 0..3 {
                        for b in 0..3 {
                            h[(3 * q1 + a, 3 * q2 + b)] += f * precision[(3 * k1 + a, 3 * k2 + b)];
                        }
                    }
                }
            }
        }
    }

    pub fn config(&self) -> &FitConfig {
        &self.cfg
    }
    pub fn free_joints(&self) -> &[usize] {
        &self.free_joints
    }
    pub fn model(&self) -> &BodyModel {
        self.model
    }

    fn request(&self, vertices: Vec<usize>, with_betas: bool) -> JacobianRequest {
        JacobianRequest {
            vertices: Some(vertices),
            free_joints: self.free_joints.clone(),
            betas: with_betas && self.n_betas > 0,
            transl: true,
        }
    }

    fn apply_step(&self, p: &BodyParams, dx: &DVector<f64>, with_betas: bool) -> BodyParams {
        let mut q = p.clone();
        let nf = self.free_joints.len();
        for (k, &j) in self.free_joints.iter().enumerate() {
            q.pose[j] += Vector3::new(dx[3 * k], dx[3 * k + 1], dx[3 * k + 2]);
        }
        let nb = if with_betas { self.n_betas } else { 0 };
        for b in 0..nb {
            q.betas[b] += dx[3 * nf + b];
        }
        let o = 3 * nf + nb;
        q.transl += Vector3::new(dx[o], dx[o + 1], dx[o + 2]);
        q
    }

    /// Parameters with the model rotated by `rotation` about the root joint and moved so that
    /// R·(x − J₀) + J₀ + transl maps the rest model's x onto `rotation·x + t`.
    fn global_params(&self, base: &BodyParams, rotation: &Matrix3, t: &Vector3) -> BodyParams {
        let mut p = base.clone();
        let j0 = self.rest.joints[0].coords;
        p.pose[0] = Rotation3::from_matrix_unchecked(*rotation).scaled_axis();
        p.transl = t + rotation * j0 - j0;
        p
    }

    fn prepare(&self, pts: &[Vector3], classes: &[usize], use_parts: bool) -> Prepared<'static> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.cfg.optimiser.seed);
        let mut by_part: Vec<Vec<usize>> = vec![Vec::new(); NUM_CLASSES];
        for (i, &k) in classes.iter().enumerate() {
            if use_parts && (k == 0 || self.anchors[k].is_empty()) {
                continue;
            }
            by_part[if use_parts { k } else { 0 }].push(i);
        }
        let mut out = Vec::new();
        for (k, ix) in by_part.iter_mut().enumerate() {
            ix.shuffle(&mut rng);
            let n = if !use_parts {
                self.cfg.data.max_points_per_part * 14
            } else if k >= NUM_PARTS {
                self.cfg.data.max_points_per_part * 2
            } else {
                self.cfg.data.max_points_per_part
            };
            for &i in ix.iter().take(n) {
                out.push((pts[i], k));
            }
        }
        let mut cover_pts: Vec<Vec<Vector3>> = vec![Vec::new(); NUM_PARTS];
        for (ix, k) in by_part.iter().zip(0..) {
            let targets: Vec<usize> = if k == 0 {
                (1..NUM_PARTS).collect()
            } else if k < NUM_PARTS {
                vec![k]
            } else if let Some(g) = PascalPart::from_u8((k - NUM_PARTS) as u8) {
                let l = g.canonical_left();
                vec![l as usize, l.mirrored() as usize]
            } else {
                vec![]
            };
            for t in targets {
                cover_pts[t].extend(ix.iter().take(COVER_POINTS).map(|&i| pts[i]));
            }
        }
        Prepared {
            pts: out,
            cover_pts,
            mixture: false,
            hold: false,
            seen: None,
        }
    }

    /// Fits one person. `others` are fixed bodies for the penetration penalty; `person` only
    /// names the person in errors.
    pub fn fit(
        &self,
        points: &[LabelledPoint],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
    ) -> Result<FitResult, FitError> {
        self.fit_seen(points, warm, others, person, None)
    }

    /// [`Fitter::fit`] with the frame set's depth views, whose free space the side and limb
    /// tests count against a body (see [`FreeSpace`]).
    pub fn fit_seen(
        &self,
        points: &[LabelledPoint],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
        seen: Option<&FreeSpace>,
    ) -> Result<FitResult, FitError> {
        let (t0, cpu0) = (Instant::now(), thread_cpu_ns());
        let labels = part_labels(points);
        let full = self.cfg.research.ablation == Ablation::Full;
        let testing = self.cfg.research.sides == SideMode::Test && full && !needs_side_resolution(&labels);
        let pts: Vec<Vector3> = points.iter().map(|p| p.point().coords).collect();
        let limbs = self.cfg.research.limb_test && full;
        let mut fit = if testing {
            self.side_test(points, &pts, &labels, warm, others, person, seen)?
        } else {
            self.fit_sided(points, warm, others, person, self.unsided_for(&labels), seen)?
        };
        if limbs {
            fit = self.limb_test(points, &pts, &labels, fit, others, person, seen);
        }
        let mut fit = self.refined(fit, points);
        fit.report.seen_through_fraction = self.seen_through_of(&fit.output, seen);
        if testing || limbs {
            // Every hypothesis' time counts.
            fit.report.time_ms = t0.elapsed().as_secs_f64() * 1e3;
            fit.report.cpu_ms = match (cpu0, thread_cpu_ns()) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / 1e6),
                _ => None,
            };
        }
        Ok(fit)
    }

    /// The side test ([`SideMode::Test`]) of `points` (positions `pts`, labels `labels`): the
    /// fit as labelled and, where it is cold or the cameras saw through it, a side-free fit;
    /// the lower score is kept. A failure of one leaves the other.
    #[allow(clippy::too_many_arguments)]
    fn side_test(
        &self,
        points: &[LabelledPoint],
        pts: &[Vector3],
        labels: &[Part],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
        seen: Option<&FreeSpace>,
    ) -> Result<FitResult, FitError> {
        let mut a = match self.fit_sided(points, warm, others, person, false, seen) {
            Ok(a) => a,
            Err(_) => return self.fit_sided(points, warm, others, person, true, seen),
        };
        let free_a = self.seen_through(&a.output, seen);
        if warm.is_some() && seen.is_some() && free_a < self.cfg.research.side_test_min_seen_through {
            return Ok(a);
        }
        let Ok(mut b) = self.fit_sided(points, warm, others, person, true, seen) else {
            return Ok(a);
        };
        let free_b = self.seen_through(&b.output, seen);
        let scores = vec![
            self.test_score(&a.output, pts, labels, free_a),
            self.test_score(&b.output, pts, labels, free_b),
        ];
        a.report.side_test_scores = scores.clone();
        b.report.side_test_scores = scores.clone();
        Ok(if scores[1] < scores[0] * (1.0 - self.cfg.research.side_test_margin) {
            b
        } else {
            a
        })
    }

    /// The limb test ([`super::ResearchConfig::limb_test`]) on the fit `best` of `points`
    /// (positions `pts`, labels `labels`).
    #[allow(clippy::too_many_arguments)]
    fn limb_test(
        &self,
        points: &[LabelledPoint],
        pts: &[Vector3],
        labels: &[Part],
        mut best: FitResult,
        others: &[OtherBody],
        person: usize,
        seen: Option<&FreeSpace>,
    ) -> FitResult {
        use Part::*;
        const LIMBS: [[Part; 3]; 4] = [
            [UpperArmLeft, LowerArmLeft, HandLeft],
            [UpperArmRight, LowerArmRight, HandRight],
            [UpperLegLeft, LowerLegLeft, FootLeft],
            [UpperLegRight, LowerLegRight, FootRight],
        ];
        let mut best_score = self.test_score(&best.output, pts, labels, self.seen_through(&best.output, seen));
        let mut scores = vec![best_score];
        let mut kept = 0;
        for limb in LIMBS {
            // The free joints that move the limb's parts most.
            let joints: Vec<usize> = self
                .free_joints
                .iter()
                .zip(&self.joint_parts)
                .filter(|(_, &part)| limb.iter().any(|l| *l as usize == part))
                .map(|(&j, _)| j)
                .collect();
            if joints.is_empty() {
                continue;
            }
            // Only limbs the cameras saw through (where there are depth views to say so).
            if let (Some(fs), true) = (seen, best.report.warm_started) {
                let anchors: Vec<usize> = limb.iter().flat_map(|p| self.anchors[*p as usize].iter().copied()).collect();
                if fs.seen_through_fraction(&best.output.vertices, &anchors) < self.cfg.research.limb_test_min_seen_through {
                    scores.push(f64::NAN);
                    continue;
                }
            }
            let mut start = best.params.clone();
            for &j in &joints {
                start.pose[j] = self.reference_pose(j);
            }
            let rounds = Rounds {
                outer: self.cfg.multi_person.contact_outer_iterations,
                mixture: true,
                hold: false,
                unsided: best.report.sides_resolved,
                seen,
            };
            let Ok(mut refit) = self.rounds(points, Some(&start), others, person, rounds) else {
                scores.push(f64::INFINITY);
                continue;
            };
            let s = self.test_score(&refit.output, pts, labels, self.seen_through(&refit.output, seen));
            scores.push(s);
            if s < best_score * (1.0 - self.cfg.research.limb_test_margin) {
                refit.report.follows(&best.report);
                refit.report.warm_started = best.report.warm_started;
                best = refit;
                best_score = s;
                kept += 1;
            }
        }
        best.report.limb_test_scores = scores;
        best.report.limbs_refitted = kept;
        best
    }

    /// [`Fitter::fit`] with the sides as given: `unsided` — limb points match either side.
    fn fit_sided(
        &self,
        points: &[LabelledPoint],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
        unsided: bool,
        seen: Option<&FreeSpace>,
    ) -> Result<FitResult, FitError> {
        let hold = warm.is_some();
        let outer = match warm {
            Some(_) => self.cfg.optimiser.warm_outer_iterations,
            None => self.cfg.optimiser.outer_iterations,
        };
        // A warm fit starts at the previous frame's pose, whose mixture component is a safe
        // pick: with `warm_single_stage` it uses the mixture at once and re-fits only for labels.
        let single = warm.is_some() && self.cfg.optimiser.warm_single_stage;
        let first = self.rounds(
            points,
            warm,
            others,
            person,
            Rounds {
                outer,
                mixture: single,
                hold,
                unsided,
                seen,
            },
        )?;
        self.second_stage(
            points,
            first,
            others,
            person,
            Stage2 {
                hold,
                mixture_done: single,
                seen,
            },
        )
    }

    /// Whether the configured side mode lets limb points match either side for these labels.
    fn unsided_for(&self, labels: &[Part]) -> bool {
        self.cfg.research.ablation != Ablation::NoParts
            && match self.cfg.research.sides {
                SideMode::Auto | SideMode::Test => needs_side_resolution(labels),
                SideMode::Resolve => true,
                SideMode::AsLabelled => false,
            }
    }

    /// The fraction of the body's anchor vertices that a depth camera saw through (None
    /// without depth views).
    fn seen_through_of(&self, out: &BodyOutput, seen: Option<&FreeSpace>) -> Option<f64> {
        seen.map(|fs| fs.seen_through_fraction(&out.vertices, &self.anchors[0]))
    }

    /// [`Fitter::seen_through_of`], 0 without depth views.
    fn seen_through(&self, out: &BodyOutput, seen: Option<&FreeSpace>) -> f64 {
        self.seen_through_of(out, seen).unwrap_or(0.0)
    }

    /// The score of the side and limb tests (lower is better): [`Fitter::side_test_score`] plus
    /// `free_space_weight` times `seen_through` ([`Fitter::seen_through`] of the same body).
    fn test_score(&self, out: &BodyOutput, pts: &[Vector3], labels: &[Part], seen_through: f64) -> f64 {
        self.side_test_score(out, pts, labels) + self.cfg.research.free_space_weight * seen_through
    }

    /// The positions of class `k`'s anchor vertices in `out`, and their k-d tree.
    fn anchor_tree(&self, out: &BodyOutput, k: usize) -> (Vec<Vector3>, Tree) {
        let pos: Vec<Vector3> = self.anchors[k].iter().map(|&a| out.vertices[a].coords).collect();
        let tree = tree_of(&pos);
        (pos, tree)
    }

    /// The side test's score of a fitted body (lower is better; see
    /// [`super::ResearchConfig::side_test_weight`]) over at most `SIDE_TEST_POINTS` of the
    /// labelled points (an even stride).
    fn side_test_score(&self, out: &BodyOutput, pts: &[Vector3], labels: &[Part]) -> f64 {
        let delta2 = self.cfg.data.robust_scale_m.powi(2);
        let vparts = self.model.vertex_parts();
        let labelled: Vec<usize> = (0..pts.len()).filter(|&i| labels[i] != Part::Background).collect();
        let step = labelled.len().div_ceil(SIDE_TEST_POINTS).max(1);
        let mut by_group: Vec<Vec<usize>> = vec![Vec::new(); NUM_CLASSES];
        for &i in labelled.iter().step_by(step) {
            by_group[pascal_class(labels[i])].push(i);
        }
        let (mut sum, mut n) = (0.0, 0usize);
        for (k, ix) in by_group.iter().enumerate() {
            if ix.is_empty() || self.anchors[k].is_empty() {
                continue;
            }
            let (_, tree) = self.anchor_tree(out, k);
            for &i in ix {
                let q = pts[i];
                let nn = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
                let vertex_side = vparts.get(self.anchors[k][nn.item as usize]).map_or(Side::Centre, |p| p.side());
                let label_side = labels[i].side();
                let mismatch = vertex_side != Side::Centre && label_side != Side::Centre && vertex_side != label_side;
                sum += nn.distance / (nn.distance + delta2) + if mismatch { self.cfg.research.side_test_weight } else { 0.0 };
                n += 1;
            }
        }
        sum / n.max(1) as f64
    }

    /// The second stage, warm from the first: SegFit's refinement fed back (§3.6 → §3.5) —
    /// when the refinement changed many labels (a noisy parser) the re-fit is on the refined
    /// labels — and the pose prior's mixture component that the seen joints of the first fit
    /// point to (the first stage uses the prior's single Gaussian: a family picked from a rough
    /// or mislabelled pose would hold the hidden limbs in the wrong one).
    fn second_stage(
        &self,
        points: &[LabelledPoint],
        first: FitResult,
        others: &[OtherBody],
        person: usize,
        stage: Stage2,
    ) -> Result<FitResult, FitError> {
        let first = self.refined(first, points);
        // The centroid-only ablation has no full fit, so no re-fit either.
        let relabel = self.cfg.research.ablation != Ablation::CentroidOnly
            && first.report.relabelled_fraction >= self.cfg.refinement.relabel_refit_min_fraction
            && first.refined_labels.len() == points.len();
        let Stage2 { hold, mixture_done, seen } = stage;
        let mixture = !mixture_done
            && self.cfg.priors.pose_prior_weight > 0.0
            && self.cfg.research.ablation != Ablation::CentroidOnly
            && self.prior.as_ref().is_some_and(|p| !p.components.is_empty());
        if !relabel && !mixture {
            return Ok(first);
        }
        let relabelled: Vec<LabelledPoint>;
        let input = if relabel {
            relabelled = points
                .iter()
                .zip(&first.refined_labels)
                .map(|(p, &part)| LabelledPoint { part, ..*p })
                .collect();
            &relabelled[..]
        } else {
            points
        };
        // Refined labels carry the sides the first fit gave them; `resolve` keeps re-deriving them.
        let unsided = first.report.sides_resolved && (!relabel || self.cfg.research.sides == SideMode::Resolve);
        let rounds = Rounds {
            outer: self.cfg.multi_person.contact_outer_iterations,
            mixture: true,
            hold,
            unsided,
            seen,
        };
        let Ok(mut second) = self.rounds(input, Some(&first.params), others, person, rounds) else {
            return Ok(first);
        };
        let r = &mut second.report;
        r.follows(&first.report);
        r.relabel_refits += usize::from(relabel);
        Ok(second)
    }

    /// Anchor vertices of `vertices` (a fitted body of this model) inside one of `others`.
    pub fn penetrating_vertices(&self, vertices: &[Point3], others: &[OtherBody]) -> usize {
        count_penetrating(vertices, &self.anchors[0], others)
    }

    /// One stage of [`Fitter::fit`] with `outer` correspondence rounds in the full stage (e.g.
    /// fewer for a warm-started contact re-fit); `mixture`: use the pose prior's mixture
    /// components (else its single Gaussian); `hold`: `warm` stems from the previous frame, and
    /// joints the cameras do not see stay near it (see [`FitConfig::hold_unseen_weight`]).
    pub fn fit_rounds(
        &self,
        points: &[LabelledPoint],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
        outer: usize,
        mixture: bool,
        hold: bool,
    ) -> Result<FitResult, FitError> {
        let unsided = self.unsided_for(&part_labels(points));
        let rounds = Rounds {
            outer,
            mixture,
            hold,
            unsided,
            seen: None,
        };
        Ok(self.refined(self.rounds(points, warm, others, person, rounds)?, points))
    }

    /// A warm re-fit from `from` (one stage of `outer` rounds, the pose prior's mixture), with
    /// the sides as `from` had them (see [`SideMode::Test`]): contact and limb-claim re-fits.
    pub fn refit(
        &self,
        points: &[LabelledPoint],
        from: &FitResult,
        others: &[OtherBody],
        person: usize,
        outer: usize,
        seen: Option<&FreeSpace>,
    ) -> Result<FitResult, FitError> {
        let rounds = Rounds {
            outer,
            mixture: true,
            hold: from.report.warm_started,
            unsided: from.report.sides_resolved,
            seen,
        };
        let mut r = self.refined(self.rounds(points, Some(&from.params), others, person, rounds)?, points);
        r.report.side_test_scores = from.report.side_test_scores.clone();
        r.report.seen_through_fraction = self.seen_through_of(&r.output, seen);
        Ok(r)
    }

    /// One stage (see [`Fitter::fit_rounds`]).
    fn rounds(
        &self,
        points: &[LabelledPoint],
        warm: Option<&BodyParams>,
        others: &[OtherBody],
        person: usize,
        rounds: Rounds,
    ) -> Result<FitResult, FitError> {
        let Rounds {
            outer,
            mixture,
            hold,
            unsided,
            seen,
        } = rounds;
        let t0 = Instant::now();
        let cpu0 = thread_cpu_ns();
        let pts: Vec<Vector3> = points.iter().map(|p| p.point().coords).collect();
        let labels = part_labels(points);
        let use_parts = self.cfg.research.ablation != Ablation::NoParts;
        let labelled = labels.iter().filter(|p| **p != Part::Background).count();
        let usable = if use_parts { labelled } else { points.len() };
        if usable < 30 {
            return Err(FitError::TooFewPoints {
                person,
                have: usable,
                need: 30,
            });
        }
        let warm = warm.filter(|w| w.pose.len() == self.model.num_joints() && w.betas.len() == self.model.num_betas());
        // Without sides, limb points match either side's vertices of their Pascal group.
        let unsided = use_parts && unsided;
        let classes: Vec<usize> = labels
            .iter()
            .map(|&p| {
                if p == Part::Background {
                    0
                } else if unsided {
                    pascal_class(p)
                } else {
                    p as usize
                }
            })
            .collect();
        let mut prep = self.prepare(&pts, &classes, use_parts);
        prep.mixture = mixture;
        prep.seen = seen;
        prep.hold = hold && warm.is_some();
        let ti = Instant::now();
        let mut centroid_iterations = 0;
        let mut robust_pair = false;
        let mut inits: Vec<BodyParams> = if let Some(w) = warm {
            vec![w.clone()]
        } else {
            match self.cfg.research.ablation {
                Ablation::NoParts => self.orientation_starts(&prep),
                Ablation::NoCentroidInit => vec![self.centroid_translation_only(&prep)],
                Ablation::Full | Ablation::CentroidOnly => {
                    let mean = Self::part_centroids(&pts, &classes, false);
                    let (p, it) = self.centroid_init(&pts, &mean, person)?;
                    centroid_iterations += it;
                    let mut v = vec![p];
                    // A second start from the parts' median centroids where stray labels pull
                    // a part's mean away from its median (`robust_start_m`): both are fitted
                    // in full and the fit with the lower data cost is kept.
                    if self.cfg.research.robust_start_m > 0.0 && self.cfg.research.ablation == Ablation::Full && !unsided {
                        let median = Self::part_centroids(&pts, &classes, true);
                        if means_off_medians(&mean, &median, self.cfg.research.robust_start_m) {
                            if let Ok((q, it)) = self.centroid_init(&pts, &median, person) {
                                centroid_iterations += it;
                                v.push(q);
                                robust_pair = true;
                            }
                        }
                    }
                    v
                }
            }
        };
        if unsided && warm.is_none() && inits.len() == 1 {
            // Centroids of both-sided groups leave the facing direction open: four yaw starts.
            let c = prep.pts.iter().map(|p| p.0).sum::<Vector3>() / prep.pts.len().max(1) as f64;
            let base = inits[0].clone();
            let up = crate::geom::rotation_from_axis_angle(&base.pose[0]) * self.model_up();
            inits = (0..4)
                .map(|k| self.rotate_about(&base, &up, k as f64 * std::f64::consts::FRAC_PI_2, &c))
                .collect();
        }
        let init_ms = ti.elapsed().as_secs_f64() * 1e3;
        let mut iterations = 0;
        let hypotheses = inits.len();
        let centroid_only = self.cfg.research.ablation == Ablation::CentroidOnly && warm.is_none();
        // Screen several starts with a short fit; the best one continues.
        let mut chosen = 0;
        // The robust pair (full ablation only): each start is fitted in full and the better fit
        // is kept as it is.
        let mut screened: Option<(BodyParams, Vec<Corr>)> = None;
        let mut start_data_costs = Vec::new();
        let start = if inits.len() > 1 {
            let mut best: Option<(f64, usize, BodyParams, Vec<Corr>)> = None;
            for (h, init) in inits.iter().enumerate() {
                let (p, _, it, corr) = if centroid_only {
                    (init.clone(), 0.0, 0, Vec::new())
                } else if robust_pair {
                    self.full_fit(init, &prep, others, outer)
                } else {
                    self.full_fit(init, &prep, others, self.cfg.optimiser.screen_outer_iterations.min(outer))
                };
                iterations += it;
                let corr = if corr.is_empty() {
                    self.correspondences(&prep, &[], &self.model.forward(&p), 1.0)
                } else {
                    corr
                };
                let dc = self.data_cost(&p, &corr);
                start_data_costs.push(if finite_params(&p) { dc } else { f64::INFINITY });
                if finite_params(&p) && best.as_ref().is_none_or(|b| dc < b.0) {
                    best = Some((dc, h, p, corr));
                }
            }
            let (_, h, p, corr) = best.ok_or(FitError::Diverged { person })?;
            chosen = h;
            if robust_pair {
                screened = Some((p.clone(), corr));
            }
            p
        } else {
            inits.swap_remove(0)
        };
        let (params, corr) = if let Some(done) = screened {
            done
        } else if centroid_only {
            let corr = self.correspondences(&prep, &[], &self.model.forward(&start), 1.0);
            (start, corr)
        } else {
            let (p, _, it, corr) = self.full_fit(&start, &prep, others, outer);
            iterations += it;
            (p, corr)
        };
        if !finite_params(&params) {
            return Err(FitError::Diverged { person });
        }
        let output = self.model.forward(&params);
        // Residual report over the data rows.
        let mut res: Vec<f64> = corr
            .iter()
            .filter(|c| c.data)
            .map(|c| {
                let d = output.vertices[c.vertex].coords - c.target;
                match self.cfg.data.residual {
                    ResidualKind::PointToPlane => c.normal.dot(&d).abs(),
                    ResidualKind::PointToVertex => d.norm(),
                }
            })
            .collect();
        let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len().max(1) as f64).sqrt();
        res.sort_by(|a, b| a.total_cmp(b));
        let med = res.get(res.len() / 2).copied().unwrap_or(0.0);
        let pending = PendingRefinement {
            labels: points.iter().map(|p| p.part).collect(),
            unsided,
        };
        let penetrating = count_penetrating(&output.vertices, &self.anchors[0], others);
        let final_term = self.prior_term(&prep, &output, &params);
        let final_cost = self.cost_only(&params, warm.unwrap_or(&params), &final_term, &corr);
        let unseen_joints = if self.prior.is_some() {
            final_term
                .scale
                .iter()
                .zip(&self.prior_slots)
                .filter(|(&f, slot)| slot.is_some() && f * f >= 0.25)
                .count()
        } else {
            0
        };
        let report = FitReport {
            residual_rms_m: rms,
            residual_median_m: med,
            final_cost,
            iterations,
            centroid_iterations,
            time_ms: t0.elapsed().as_secs_f64() * 1e3,
            cpu_ms: match (cpu0, thread_cpu_ns()) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / 1e6),
                _ => None,
            },
            init_ms,
            points_total: points.len(),
            points_used: corr.iter().filter(|c| c.data).count(),
            hypotheses,
            chosen_hypothesis: chosen,
            start_data_costs,
            sides_resolved: unsided,
            side_test_scores: Vec::new(),
            limb_test_scores: Vec::new(),
            limbs_refitted: 0,
            warm_started: warm.is_some(),
            seen_through_fraction: None,
            // Set by the refinement (`Fitter::refined`).
            relabelled_fraction: f64::NAN,
            penetrating_vertices: penetrating,
            unseen_joints,
            relabel_refits: 0,
        };
        Ok(FitResult {
            params,
            output,
            refined_labels: Vec::new(),
            report,
            pending_refinement: Some(pending),
        })
    }

    /// `fit` (a fit of `points`) with its labels refined from the fitted body (§3.6, see
    /// [`refine_labels`]) where that is still pending, and the fraction of `points` whose label
    /// the refinement changed.
    fn refined(&self, mut fit: FitResult, points: &[LabelledPoint]) -> FitResult {
        let Some(pending) = fit.pending_refinement.take() else {
            return fit;
        };
        let pts: Vec<Vector3> = points.iter().map(|p| p.point().coords).collect();
        let rule = self.cfg.refinement_rule(pending.unsided);
        fit.refined_labels = refine_labels(&fit.output.vertices, self.model.vertex_parts(), &pts, &pending.labels, &rule);
        let changed = fit.refined_labels.iter().zip(points).filter(|(a, b)| **a != b.part).count();
        fit.report.relabelled_fraction = changed as f64 / points.len().max(1) as f64;
        fit
    }

    /// The same body rotated by `angle` about the world axis `up` through `c`.
    fn rotate_about(&self, p: &BodyParams, up: &Vector3, angle: f64, c: &Vector3) -> BodyParams {
        let ry = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(*up), angle).into_inner();
        let out = self.model.forward(p);
        let j0 = out.joints[0].coords - p.transl;
        let rg = crate::geom::rotation_from_axis_angle(&p.pose[0]);
        let mut q = p.clone();
        q.pose[0] = Rotation3::from_matrix_unchecked(ry * rg).scaled_axis();
        q.transl = ry * (j0 + p.transl - c) + c - j0;
        q
    }

    /// Per match class: the centroid of its points and their count (≥ 5 points). `robust`: the
    /// coordinate-wise median instead of the mean (a limb's centroid that stray labels — a
    /// neighbour's shin, an occluder — pull away from the limb).
    fn part_centroids(pts: &[Vector3], classes: &[usize], robust: bool) -> Vec<Option<(Vector3, usize)>> {
        if robust {
            let mut by: Vec<[Vec<f64>; 3]> = vec![[Vec::new(), Vec::new(), Vec::new()]; NUM_CLASSES];
            for (p, &k) in pts.iter().zip(classes) {
                for (d, c) in by[k].iter_mut().enumerate() {
                    c.push(p[d]);
                }
            }
            return by
                .into_iter()
                .enumerate()
                .map(|(k, mut c)| {
                    let n = c[0].len();
                    if k == 0 || n < 5 {
                        return None;
                    }
                    let mut m = Vector3::zeros();
                    for (d, v) in c.iter_mut().enumerate() {
                        v.sort_by(f64::total_cmp);
                        m[d] = v[n / 2];
                    }
                    Some((m, n))
                })
                .collect();
        }
        let mut sum = vec![(Vector3::zeros(), 0usize); NUM_CLASSES];
        for (p, &k) in pts.iter().zip(classes) {
            sum[k].0 += p;
            sum[k].1 += 1;
        }
        sum.into_iter()
            .enumerate()
            .map(|(k, (s, n))| if k > 0 && n >= 5 { Some((s / n as f64, n)) } else { None })
            .collect()
    }

    fn part_weight(k: usize) -> f64 {
        let k = if k >= NUM_PARTS {
            PascalPart::from_u8((k - NUM_PARTS) as u8).map_or(0, |g| g.canonical_left() as usize)
        } else {
            k
        };
        match Part::from_u8(k as u8).unwrap_or(Part::Background) {
            Part::Torso => 3.0,
            Part::Head => 2.0,
            Part::UpperLegLeft | Part::UpperLegRight => 1.5,
            Part::LowerLegLeft | Part::LowerLegRight | Part::UpperArmLeft | Part::UpperArmRight => 1.0,
            _ => 0.5,
        }
    }

    /// §3.4: Kabsch on part centroids for R₀, t₀, then LM on the centroid residuals alone for a
    /// rough pose (shape held).
    fn centroid_init(&self, pts: &[Vector3], cents: &[Option<(Vector3, usize)>], person: usize) -> Result<(BodyParams, usize), FitError> {
        let present: Vec<usize> = (1..NUM_CLASSES)
            .filter(|&k| cents[k].is_some() && !self.centroid_vertices[k].is_empty())
            .collect();
        if present.len() < 3 {
            return Err(FitError::TooFewParts {
                person,
                have: present.len(),
                need: 3,
            });
        }
        let model_c = |out: &[Point3], k: usize| -> Vector3 {
            let cv = &self.centroid_vertices[k];
            cv.iter().map(|&i| out[i].coords).sum::<Vector3>() / cv.len() as f64
        };
        let src: Vec<Point3> = present.iter().map(|&k| Point3::from(model_c(&self.rest.vertices, k))).collect();
        let dst: Vec<Point3> = present
            .iter()
            .map(|&k| Point3::from(cents[k].map(|c| c.0).unwrap_or_default()))
            .collect();
        let w: Vec<f64> = present.iter().map(|&k| Self::part_weight(k)).collect();
        let base = BodyParams::zeros(self.model);
        let mut params = match umeyama(&src, &dst, Some(&w), false) {
            Some(s) => self.global_params(&base, &s.rotation, &s.translation),
            None => self.centroid_translation_only_from(pts),
        };
        // Rough pose from the centroids.
        let mut verts = Vec::new();
        let mut spans = Vec::new();
        for &k in &present {
            let s = verts.len();
            verts.extend_from_slice(&self.centroid_vertices[k]);
            spans.push((k, s, verts.len()));
        }
        let wsum: f64 = present.iter().map(|&k| Self::part_weight(k)).sum();
        let lin = |p: &BodyParams| -> (f64, DMatrix<f64>, DVector<f64>) {
            let (out, jac) = self.model.forward_with_jacobian(p, &self.request(verts.clone(), false));
            let np = jac.n_params;
            let sub = |r: usize| -> Vector3 {
                if out.vertices.len() == verts.len() {
                    out.vertices[r].coords
                } else {
                    out.vertices[verts[r]].coords
                }
            };
            let mut h = DMatrix::<f64>::zeros(np, np);
            let mut g = DVector::<f64>::zeros(np);
            let mut cost = 0.0;
            for &(k, s, e) in &spans {
                let n = (e - s) as f64;
                let wk = Self::part_weight(k) / wsum;
                let mut c = Vector3::zeros();
                let mut jrow = DMatrix::<f64>::zeros(3, np);
                for r in s..e {
                    c += sub(r);
                    for a in 0..3 {
                        for q in 0..np {
                            jrow[(a, q)] += jac.d_vertices[(r * 3 + a) * np + q];
                        }
                    }
                }
                c /= n;
                jrow /= n;
                let resid = c - cents[k].map(|x| x.0).unwrap_or_default();
                cost += wk * resid.norm_squared();
                h += wk * jrow.transpose() * &jrow;
                g += wk * jrow.transpose() * DVector::from_column_slice(resid.as_slice());
            }
            for (q, &j) in self.free_joints.iter().enumerate().skip(1) {
                let th = p.pose[j] - self.reference_pose(j);
                cost += self.cfg.priors.centroid_pose_reg_weight * th.norm_squared();
                for a in 0..3 {
                    h[(3 * q + a, 3 * q + a)] += self.cfg.priors.centroid_pose_reg_weight;
                    g[3 * q + a] += self.cfg.priors.centroid_pose_reg_weight * th[a];
                }
            }
            self.add_limits(p, &mut h, &mut g, &mut cost);
            (cost, h, g)
        };
        let (mut cost, mut h, mut g) = lin(&params);
        let mut mu = 1e-3;
        let mut its = 0;
        for _ in 0..self.cfg.optimiser.centroid_iterations {
            its += 1;
            let before = cost;
            let accepted = lm_step(&mut params, &mut cost, &mut h, &mut g, &mut mu, |p, dx| {
                let q = self.apply_step(p, dx, false);
                let (c, h, g) = lin(&q);
                (q, c, Some((h, g)))
            });
            if !accepted || before - cost < self.cfg.optimiser.rel_tolerance * before {
                break;
            }
        }
        Ok((params, its))
    }

    fn centroid_translation_only_from(&self, pts: &[Vector3]) -> BodyParams {
        let c = pts.iter().sum::<Vector3>() / pts.len().max(1) as f64;
        let mc = self.rest.vertices.iter().map(|v| v.coords).sum::<Vector3>() / self.rest.vertices.len() as f64;
        let mut p = BodyParams::zeros(self.model);
        p.transl = c - mc;
        p
    }

    fn centroid_translation_only(&self, prep: &Prepared) -> BodyParams {
        let pts: Vec<Vector3> = prep.pts.iter().map(|p| p.0).collect();
        self.centroid_translation_only_from(&pts)
    }

    /// Four starts rotated about the vertical axis (the model's up axis = the rest body's longest
    /// extent), each centred on the cloud.
    fn orientation_starts(&self, prep: &Prepared) -> Vec<BodyParams> {
        let pts: Vec<Vector3> = prep.pts.iter().map(|p| p.0).collect();
        let c = pts.iter().sum::<Vector3>() / pts.len().max(1) as f64;
        let mc = self.rest.vertices.iter().map(|v| v.coords).sum::<Vector3>() / self.rest.vertices.len() as f64;
        let up = self.model_up();
        let base = BodyParams::zeros(self.model);
        (0..4)
            .map(|k| {
                let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(up), k as f64 * std::f64::consts::FRAC_PI_2).into_inner();
                self.global_params(&base, &r, &(c - r * mc))
            })
            .collect()
    }

    fn model_up(&self) -> Vector3 {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in &self.rest.vertices {
            lo = lo.inf(&v.coords);
            hi = hi.sup(&v.coords);
        }
        let e = hi - lo;
        let k = e.imax();
        let mut up = Vector3::zeros();
        up[k] = 1.0;
        up
    }

    /// Correspondences for the data term (each point → nearest same-part anchor), the optional
    /// bidirectional term and the penetration hinge against `others`.
    fn correspondences(&self, prep: &Prepared, others: &[OtherBody], out: &BodyOutput, outside_weight: f64) -> Vec<Corr> {
        let normals = vertex_normals(&out.vertices, self.model.faces());
        let mut corr = Vec::with_capacity(prep.pts.len());
        let n_data = prep.pts.len().max(1) as f64;
        let mut by_part: Vec<Vec<usize>> = vec![Vec::new(); NUM_CLASSES];
        for (i, (_, k)) in prep.pts.iter().enumerate() {
            by_part[*k].push(i);
        }
        for (k, ix) in by_part.iter().enumerate() {
            if ix.is_empty() || self.anchors[k].is_empty() {
                continue;
            }
            let (anchor_pos, tree) = self.anchor_tree(out, k);
            for &i in ix {
                let q = prep.pts[i].0;
                let nn = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
                let v = self.anchors[k][nn.item as usize];
                corr.push(Corr {
                    vertex: v,
                    target: q,
                    normal: normals[v],
                    weight: 1.0 / n_data,
                    hinge: false,
                    data: true,
                    outside_weight,
                });
            }
            if self.cfg.data.bidirectional_weight > 0.0 {
                let cloud: Vec<Vector3> = ix.iter().map(|&i| prep.pts[i].0).collect();
                let ctree = tree_of(&cloud);
                let max2 = self.cfg.data.bidirectional_max_m * self.cfg.data.bidirectional_max_m;
                let mut rows = Vec::new();
                for (ai, &a) in self.anchors[k].iter().enumerate() {
                    let x = anchor_pos[ai];
                    let nn = ctree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z]);
                    if nn.distance < max2 {
                        rows.push(Corr {
                            vertex: a,
                            target: cloud[nn.item as usize],
                            normal: normals[a],
                            weight: 0.0,
                            hinge: false,
                            data: false,
                            outside_weight: 1.0,
                        });
                    }
                }
                let nb = rows.len().max(1) as f64;
                for mut r in rows {
                    r.weight = self.cfg.data.bidirectional_weight / nb;
                    corr.push(r);
                }
            }
        }
        if self.cfg.multi_person.penetration_weight > 0.0 {
            for o in others {
                if o.vertices.is_empty() {
                    continue;
                }
                let opos: Vec<Vector3> = o.vertices.iter().map(|v| v.coords).collect();
                let tree = tree_of(&opos);
                let mut rows = Vec::new();
                for &a in &self.anchors[0] {
                    let x = out.vertices[a].coords;
                    let nn = tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z]);
                    let b = nn.item as usize;
                    let n = o.normals.get(b).copied().unwrap_or_default();
                    if nn.distance < PENETRATION_NEAREST_M * PENETRATION_NEAREST_M && (x - opos[b]).dot(&n) < 0.0 {
                        rows.push(Corr {
                            vertex: a,
                            target: opos[b],
                            normal: n,
                            weight: 0.0,
                            hinge: true,
                            data: false,
                            outside_weight: 1.0,
                        });
                    }
                }
                let nr = rows.len().max(1) as f64;
                for mut r in rows {
                    r.weight = self.cfg.multi_person.penetration_weight / nr.max(50.0);
                    corr.push(r);
                }
            }
        }
        if let (Some(fs), true) = (prep.seen, self.cfg.research.free_space_fit_weight > 0.0) {
            corr.extend(self.free_space_rows(fs, out));
        }
        corr
    }

    /// Free-space rows: every anchor vertex that a depth camera saw through is pulled, as a
    /// hinge, towards the nearest point at its depth behind a pixel that did not see through
    /// it (within `free_space_radius_px`), until it passes that point.
    fn free_space_rows(&self, fs: &FreeSpace, out: &BodyOutput) -> Vec<Corr> {
        let mut rows = Vec::new();
        for &a in &self.anchors[0] {
            let x = out.vertices[a];
            for exit in fs.exits(&x, self.cfg.research.free_space_radius_px as i64) {
                let to_exit = exit - x;
                let Some(n) = to_exit.try_normalize(1e-9) else { continue };
                rows.push(Corr {
                    vertex: a,
                    target: exit.coords,
                    normal: n,
                    weight: 0.0,
                    hinge: true,
                    data: false,
                    outside_weight: 1.0,
                });
            }
        }
        let w = self.cfg.research.free_space_fit_weight / self.anchors[0].len().max(1) as f64;
        rows.iter_mut().for_each(|r| r.weight = w);
        rows
    }

    /// Weight factor of a data row by side: a cloud point more than `outside_band_m` outside the
    /// body surface (the vertex behind it along the outward normal, e < 0) may be clothing or
    /// hair and counts with `outside_weight`; a point inside the body (the body is too big there)
    /// or within the band (sensor noise) counts fully.
    fn side_factor(&self, c: &Corr, e_plane: f64) -> f64 {
        if c.data && e_plane < -self.cfg.data.outside_band_m {
            c.outside_weight
        } else {
            1.0
        }
    }

    fn row_residual(&self, c: &Corr, x: &Vector3) -> (f64, Vector3) {
        let d = x - c.target;
        (c.normal.dot(&d), d)
    }

    /// Robust data + bidirectional + hinge cost at given vertex positions.
    fn rows_cost(&self, corr: &[Corr], pos: &dyn Fn(usize) -> Vector3) -> f64 {
        let s = self.cfg.data.robust_scale_m;
        let mut cost = 0.0;
        for (r, c) in corr.iter().enumerate() {
            let (e_plane, d) = self.row_residual(c, &pos(r));
            if c.hinge {
                if e_plane < 0.0 {
                    cost += c.weight * e_plane * e_plane;
                }
                continue;
            }
            let e = match self.cfg.data.residual {
                ResidualKind::PointToPlane => e_plane.abs(),
                ResidualKind::PointToVertex => d.norm(),
            };
            cost += c.weight * self.side_factor(c, e_plane) * 2.0 * self.cfg.data.kernel.rho(e, s);
        }
        cost
    }

    /// The weight of ‖θ_j − θ₀_j‖² for free joint `q`: `pose_reg_weight`, plus, when holding,
    /// `hold_unseen_weight` times the joint's prior share (its residual scale squared).
    fn joint_reg_weight(&self, q: usize, ps: &PriorTerm) -> f64 {
        let hold = self.cfg.priors.hold_unseen_weight * ps.hold.get(q).copied().unwrap_or(0.0);
        self.cfg.priors.pose_reg_weight + hold
    }

    fn prior_cost(&self, p: &BodyParams, p0: &BodyParams, ps: &PriorTerm) -> f64 {
        let mut cost = 0.0;
        for (q, &j) in self.free_joints.iter().enumerate().skip(1) {
            cost += self.joint_reg_weight(q, ps) * (p.pose[j] - p0.pose[j]).norm_squared();
            let n = p.pose[j].norm();
            if n > self.limits[q] {
                cost += self.cfg.priors.joint_limit_weight * (n - self.limits[q]).powi(2);
            }
        }
        for b in 0..self.n_betas {
            cost += self.cfg.priors.shape_reg_weight * p.betas[b] * p.betas[b];
        }
        self.add_pose_prior(p, ps, None, &mut cost);
        cost
    }

    fn add_limits(&self, p: &BodyParams, h: &mut DMatrix<f64>, g: &mut DVector<f64>, cost: &mut f64) {
        for (q, &j) in self.free_joints.iter().enumerate().skip(1) {
            let th = p.pose[j];
            let n = th.norm();
            if n > self.limits[q] && n > 0.0 {
                let r = n - self.limits[q];
                let u = th / n;
                let w = self.cfg.priors.joint_limit_weight;
                *cost += w * r * r;
                for a in 0..3 {
                    g[3 * q + a] += w * r * u[a];
                    for b in 0..3 {
                        h[(3 * q + a, 3 * q + b)] += w * u[a] * u[b];
                    }
                }
            }
        }
    }

    fn unique_vertices(corr: &[Corr]) -> (Vec<usize>, Vec<usize>) {
        let mut map = std::collections::HashMap::new();
        let mut verts = Vec::new();
        let rows = corr
            .iter()
            .map(|c| {
                *map.entry(c.vertex).or_insert_with(|| {
                    verts.push(c.vertex);
                    verts.len() - 1
                })
            })
            .collect();
        (verts, rows)
    }

    fn subset_positions(&self, p: &BodyParams, verts: &[usize]) -> Vec<Vector3> {
        let out = self.model.forward_vertices(p, crate::body::VertexSet::Subset(verts));
        if out.vertices.len() == verts.len() {
            out.vertices.iter().map(|v| v.coords).collect()
        } else {
            verts.iter().map(|&v| out.vertices[v].coords).collect()
        }
    }

    fn cost_only(&self, p: &BodyParams, p0: &BodyParams, ps: &PriorTerm, corr: &[Corr]) -> f64 {
        let (verts, rows) = Self::unique_vertices(corr);
        let pos = self.subset_positions(p, &verts);
        self.rows_cost(corr, &|r| pos[rows[r]]) + self.prior_cost(p, p0, ps)
    }

    fn data_cost(&self, p: &BodyParams, corr: &[Corr]) -> f64 {
        let data: Vec<Corr> = corr.iter().filter(|c| c.data).copied().collect();
        let (verts, rows) = Self::unique_vertices(&data);
        let pos = self.subset_positions(p, &verts);
        self.rows_cost(&data, &|r| pos[rows[r]])
    }

    /// Linearises the objective at `p`: (cost, H, g) with H = JᵀWJ + priors, g = JᵀWr + priors.
    fn linearise(&self, p: &BodyParams, p0: &BodyParams, ps: &PriorTerm, corr: &[Corr]) -> (f64, DMatrix<f64>, DVector<f64>) {
        let (verts, rows) = Self::unique_vertices(corr);
        let tj = mark();
        let (out, jac) = self.model.forward_with_jacobian(p, &self.request(verts.clone(), true));
        prof(2, tj);
        let ta = mark();
        let np = self.n_params;
        debug_assert_eq!(jac.n_params, np);
        let pos = |r: usize| -> Vector3 {
            let i = rows[r];
            if out.vertices.len() == verts.len() {
                out.vertices[i].coords
            } else {
                out.vertices[verts[i]].coords
            }
        };
        let s = self.cfg.data.robust_scale_m;
        let plane = self.cfg.data.residual == ResidualKind::PointToPlane;
        let n_rows: usize = corr.iter().map(|c| if plane || c.hinge { 1 } else { 3 }).sum();
        // Aᵀ (np × rows, column-major): each residual row is one contiguous column.
        let mut at = DMatrix::<f64>::zeros(np, n_rows);
        let mut b = DVector::<f64>::zeros(n_rows);
        let mut cost = 0.0;
        let mut row = 0;
        for (r, c) in corr.iter().enumerate() {
            let x = pos(r);
            let (e_plane, d) = self.row_residual(c, &x);
            let jv = &jac.d_vertices[rows[r] * 3 * np..(rows[r] + 1) * 3 * np];
            if c.hinge || plane {
                let (w, e) = if c.hinge {
                    if e_plane >= 0.0 {
                        row += 1;
                        continue;
                    }
                    cost += c.weight * e_plane * e_plane;
                    (c.weight, e_plane)
                } else {
                    let f = self.side_factor(c, e_plane);
                    let w = f * self.cfg.data.kernel.weight(e_plane, s);
                    cost += c.weight * f * 2.0 * self.cfg.data.kernel.rho(e_plane, s);
                    (c.weight * w, e_plane)
                };
                let sw = w.sqrt();
                let col = at.column_mut(row);
                for (q, out) in col.into_iter().enumerate() {
                    *out = sw * (c.normal.x * jv[q] + c.normal.y * jv[np + q] + c.normal.z * jv[2 * np + q]);
                }
                b[row] = sw * e;
                row += 1;
            } else {
                let dn = d.norm();
                let f = self.side_factor(c, e_plane);
                let w = c.weight * f * self.cfg.data.kernel.weight(dn, s);
                cost += c.weight * f * 2.0 * self.cfg.data.kernel.rho(dn, s);
                let sw = w.sqrt();
                for k in 0..3 {
                    let col = at.column_mut(row);
                    for (q, out) in col.into_iter().enumerate() {
                        *out = sw * jv[k * np + q];
                    }
                    b[row] = sw * d[k];
                    row += 1;
                }
            }
        }
        let mut h = self.gauss_newton_matrix(&at);
        let mut g = &at * &b;
        cost += self.prior_cost(p, p0, ps);
        // Priors (the limit hinge adds its own cost in add_limits, so subtract it from prior_cost's).
        let nf = self.free_joints.len();
        for (q, &j) in self.free_joints.iter().enumerate().skip(1) {
            let dth = p.pose[j] - p0.pose[j];
            let wq = self.joint_reg_weight(q, ps);
            for k in 0..3 {
                h[(3 * q + k, 3 * q + k)] += wq;
                g[3 * q + k] += wq * dth[k];
            }
        }
        for bi in 0..self.n_betas {
            h[(3 * nf + bi, 3 * nf + bi)] += self.cfg.priors.shape_reg_weight;
            g[3 * nf + bi] += self.cfg.priors.shape_reg_weight * p.betas[bi];
        }
        let mut dummy = 0.0;
        self.add_limits(p, &mut h, &mut g, &mut dummy);
        self.add_pose_prior(p, ps, Some((&mut h, &mut g)), &mut dummy);
        prof(3, ta);
        (cost, h, g)
    }

    fn gauss_newton_matrix(&self, at: &DMatrix<f64>) -> DMatrix<f64> {
        gram_block_sparse(at, self.free_joints.len())
    }

    /// §3.5: the full robust fit. Returns (params, cost, iterations, last correspondences).
    fn full_fit(&self, init: &BodyParams, prep: &Prepared, others: &[OtherBody], outer: usize) -> (BodyParams, f64, usize, Vec<Corr>) {
        match self.cfg.optimiser.kind {
            Optimiser::LevenbergMarquardt => self.full_fit_lm(init, prep, others, outer),
            Optimiser::Adam => self.full_fit_adam(init, prep, others, outer),
        }
    }

    /// Per canonical part: the fraction of its centroid vertices (at the current fit `out`) with a
    /// prepared point of the part within `radius_m` — how much of the part the cameras saw.
    fn part_coverage(&self, prep: &Prepared, out: &BodyOutput, radius_m: f64) -> [f64; NUM_PARTS] {
        let mut cov = [0.0; NUM_PARTS];
        let by_part = &prep.cover_pts;
        let r2 = radius_m * radius_m;
        for p in 1..NUM_PARTS {
            // The part's centroid vertices: 48–96 anchors spread over the part.
            let a = &self.centroid_vertices[p];
            if a.is_empty() || by_part[p].is_empty() {
                continue;
            }
            let tree = tree_of(&by_part[p]);
            let hit = a
                .iter()
                .filter(|&&v| {
                    let x = out.vertices[v].coords;
                    tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z]).distance < r2
                })
                .count();
            cov[p] = hit as f64 / a.len() as f64;
        }
        cov
    }

    /// Per free joint: how much the pose prior counts at the fit `out` — the data decides where
    /// it exists, the prior fills in where it does not. 1 where no camera saw the joint's part,
    /// falling to `PRIOR_MIN_SCALE` as (a) the part's surface coverage reaches `COVER_FULL` and
    /// (b) its points reach the far end of the segment the joint rotates (90th percentile of
    /// their position along the bone): the top half of an upper arm, seen above an occluder,
    /// fixes the shoulder's position but not where the elbow points.
    /// The prior's per-joint scales at the fit and, for a mixture, the component that the seen
    /// joints (weight share below ¼) point to: held for one correspondence round.
    fn prior_term(&self, prep: &Prepared, out: &BodyOutput, p: &BodyParams) -> PriorTerm {
        let scale = self.prior_scale(prep, out);
        let component = self.prior.as_ref().filter(|_| prep.mixture).and_then(|prior| {
            let seen: Vec<bool> = self.slot_scale(prior, &scale).iter().map(|&f| f < 0.5).collect();
            prior.select_seen(&p.pose, &seen)
        });
        // The hold's share per joint is the prior's (see `hold_unseen_weight`).
        let hold = if prep.hold && self.prior.is_some() && self.cfg.priors.hold_unseen_weight > 0.0 {
            scale.iter().map(|s| s * s).collect()
        } else {
            Vec::new()
        };
        PriorTerm { scale, component, hold }
    }

    fn prior_scale(&self, prep: &Prepared, out: &BodyOutput) -> Vec<f64> {
        if self.prior.is_none() {
            return vec![1.0; self.free_joints.len()];
        }
        let cov = self.part_coverage(prep, out, COVER_RADIUS_M);
        self.free_joints
            .iter()
            .enumerate()
            .map(|(q, &j)| {
                let p = self.joint_parts[q];
                let by_cover = 1.0 - cov[p] / COVER_FULL;
                let ends = &self.segment_ends[q];
                let by_extent = if ends.is_empty() || prep.cover_pts[p].is_empty() {
                    0.0
                } else {
                    let a = out.joints[j].coords;
                    let b = ends.iter().map(|&c| out.joints[c].coords).sum::<Vector3>() / ends.len() as f64;
                    let d = b - a;
                    let l2 = d.norm_squared();
                    if l2 < 1e-4 {
                        0.0
                    } else {
                        let mut t: Vec<f64> = prep.cover_pts[p].iter().map(|x| (x - a).dot(&d) / l2).collect();
                        let k = (t.len() * 9 / 10).min(t.len() - 1);
                        let (_, t90, _) = t.select_nth_unstable_by(k, f64::total_cmp);
                        1.0 - (*t90 / EXTENT_FULL).clamp(0.0, 1.0)
                    }
                };
                // A weight share: the residual scale is its square root.
                by_cover.max(by_extent).clamp(PRIOR_MIN_SCALE * PRIOR_MIN_SCALE, 1.0).sqrt()
            })
            .collect()
    }

    fn full_fit_lm(&self, init: &BodyParams, prep: &Prepared, others: &[OtherBody], outer: usize) -> (BodyParams, f64, usize, Vec<Corr>) {
        let p0 = init.clone();
        let mut p = init.clone();
        let mut corr = Vec::new();
        let mut its = 0;
        let mut mu = 1e-4;
        let mut cost = f64::INFINITY;
        // Symmetric rounds until converged, then the clothing rounds (points outside the body
        // down-weighted) from the converged fit: asymmetry from the start slows the alignment
        // while most points are still far from the body.
        let clothing = if self.cfg.data.outside_weight < 1.0 {
            self.cfg.data.clothing_rounds
        } else {
            0
        };
        for stage in [(outer.max(1), 1.0), (clothing, self.cfg.data.outside_weight)] {
            let (rounds, outside_weight) = stage;
            for _ in 0..rounds {
                let tf = mark();
                let out = self.model.forward(&p);
                prof(0, tf);
                let tc = mark();
                corr = self.correspondences(prep, others, &out, outside_weight);
                prof(1, tc);
                if corr.is_empty() {
                    break;
                }
                let ps = self.prior_term(prep, &out, &p);
                let (c, mut h, mut g) = self.linearise(&p, &p0, &ps, &corr);
                cost = c;
                let cost_at_round_start = c;
                for inner in 0..self.cfg.optimiser.inner_iterations {
                    its += 1;
                    // Trial steps are judged by their cost alone; the linearisation is only
                    // computed where another step of this round follows.
                    let accepted = lm_step(&mut p, &mut cost, &mut h, &mut g, &mut mu, |p, dx| {
                        let q = self.apply_step(p, dx, true);
                        let c = self.cost_only(&q, &p0, &ps, &corr);
                        (q, c, None)
                    });
                    if !accepted {
                        break;
                    }
                    if inner + 1 < self.cfg.optimiser.inner_iterations {
                        let (c, h2, g2) = self.linearise(&p, &p0, &ps, &corr);
                        cost = c;
                        h = h2;
                        g = g2;
                    }
                }
                if (cost_at_round_start - cost).abs() < self.cfg.optimiser.rel_tolerance * cost_at_round_start {
                    break;
                }
            }
        }
        (p, cost, its, corr)
    }

    fn full_fit_adam(&self, init: &BodyParams, prep: &Prepared, others: &[OtherBody], outer: usize) -> (BodyParams, f64, usize, Vec<Corr>) {
        let p0 = init.clone();
        let mut p = init.clone();
        let np = self.n_params;
        let (mut m, mut v) = (DVector::<f64>::zeros(np), DVector::<f64>::zeros(np));
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
        let mut corr = Vec::new();
        let mut cost = f64::INFINITY;
        let mut t = 0;
        for _ in 0..outer.max(1) {
            let out = self.model.forward(&p);
            corr = self.correspondences(prep, others, &out, 1.0);
            let ps = self.prior_term(prep, &out, &p);
            for _ in 0..self.cfg.optimiser.inner_iterations {
                t += 1;
                let (c, _h, g) = self.linearise(&p, &p0, &ps, &corr);
                cost = c;
                // The objective is Σ w r²; its gradient is 2g.
                let grad = 2.0 * g;
                m = b1 * &m + (1.0 - b1) * &grad;
                v = b2 * &v + (1.0 - b2) * grad.component_mul(&grad);
                let mh = &m / (1.0 - b1.powi(t as i32));
                let vh = &v / (1.0 - b2.powi(t as i32));
                let dx = -self.cfg.optimiser.adam_lr * mh.component_div(&vh.map(|x| x.sqrt() + eps));
                p = self.apply_step(&p, &dx, true);
            }
        }
        (p, cost, t, corr)
    }
}

/// H = A·Aᵀ for residual rows given as the columns of `at`, whose first `joint_blocks`
/// triples of parameters are the free joints' axis-angles, block-sparse: a vertex moves only
/// with the free joints of its kinematic chain, so rows are grouped by which joints' columns
/// are non-zero and each group contributes a small dense product over its own columns
/// (shape and translation columns are in every group). Equal to the dense product up to
/// rounding; about ten times fewer operations for a body.
pub fn gram_block_sparse(at: &DMatrix<f64>, joint_blocks: usize) -> DMatrix<f64> {
    let np = at.nrows();
    let nj = joint_blocks.min(np / 3);
    if nj > 64 || at.ncols() < 64 {
        return at * at.transpose();
    }
    let mut groups: std::collections::HashMap<u64, Vec<usize>> = std::collections::HashMap::new();
    for (r, col) in at.column_iter().enumerate() {
        let mut mask = 0u64;
        for q in 0..nj {
            if col[3 * q] != 0.0 || col[3 * q + 1] != 0.0 || col[3 * q + 2] != 0.0 {
                mask |= 1 << q;
            }
        }
        groups.entry(mask).or_default().push(r);
    }
    let mut h = DMatrix::<f64>::zeros(np, np);
    for (mask, rows) in groups {
        let cols: Vec<usize> = (0..nj)
            .filter(|q| mask & (1 << q) != 0)
            .flat_map(|q| [3 * q, 3 * q + 1, 3 * q + 2])
            .chain(3 * nj..np)
            .collect();
        let k = cols.len();
        let mut sub = DMatrix::<f64>::zeros(k, rows.len());
        for (c, &r) in rows.iter().enumerate() {
            let src = at.column(r);
            for (i, &ci) in cols.iter().enumerate() {
                sub[(i, c)] = src[ci];
            }
        }
        let hs = &sub * sub.transpose();
        for (i, &ci) in cols.iter().enumerate() {
            for (j, &cj) in cols.iter().enumerate() {
                h[(ci, cj)] += hs[(i, j)];
            }
        }
    }
    h
}

/// CPU time of the calling thread (ns), from /proc/thread-self/schedstat (Linux); `None`
/// elsewhere. Fit times on a loaded machine are reported both as wall and as CPU time.
pub fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// A vertex penetrates another body when that body's nearest vertex lies within this distance
/// (m) and the vertex is behind that vertex's surface normal. kiddo's distances are squared.
const PENETRATION_NEAREST_M: f64 = 0.01;

thread_local! {
    static PROFILE: std::cell::RefCell<[f64; 4]> = const { std::cell::RefCell::new([0.0; 4]) };
}

/// Whether the fitter profiles its rounds (off by default: each mark reads /proc).
static PROFILING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Switches the per-round profiling of [`take_profile`] on or off (process-wide; `bodyfuse fit`
/// switches it on to print where the time goes).
pub fn set_profiling(on: bool) {
    PROFILING.store(on, std::sync::atomic::Ordering::Relaxed);
}

fn profiling() -> bool {
    PROFILING.load(std::sync::atomic::Ordering::Relaxed)
}

/// A profiling mark: thread CPU ns when available, else wall.
#[derive(Clone, Copy)]
struct Mark(Option<u64>, Instant);

fn mark() -> Mark {
    Mark(if profiling() { thread_cpu_ns() } else { None }, Instant::now())
}

fn prof(slot: usize, since: Mark) {
    if !profiling() {
        return;
    }
    let ms = match (since.0, thread_cpu_ns()) {
        (Some(a), Some(b)) => b.saturating_sub(a) as f64 / 1e6,
        _ => since.1.elapsed().as_secs_f64() * 1e3,
    };
    PROFILE.with(|p| p.borrow_mut()[slot] += ms);
}

/// Accumulated CPU ms of this thread's fits: [full forward, correspondences, jacobian, assembly+solve]; reset on read.
pub fn take_profile() -> [f64; 4] {
    PROFILE.with(|p| std::mem::take(&mut *p.borrow_mut()))
}

fn finite_params(p: &BodyParams) -> bool {
    p.pose.iter().all(|v| v.iter().all(|x| x.is_finite()))
        && p.transl.iter().all(|x| x.is_finite())
        && p.betas.iter().all(|x| x.is_finite())
}

/// One Levenberg-Marquardt step: up to six damping tries (μ ×10 after each rejected or singular
/// try, ×0.3 after an accepted one). `try_step(p, dx)` returns the stepped parameters, their
/// cost and optionally their Gauss-Newton matrix and gradient; an accepted step (cost not
/// larger) replaces `p` and `cost` (and `h`, `g` when given; else the caller re-linearises).
/// Returns whether a step was accepted.
fn lm_step(
    p: &mut BodyParams,
    cost: &mut f64,
    h: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
    mu: &mut f64,
    mut try_step: impl FnMut(&BodyParams, &DVector<f64>) -> (BodyParams, f64, Option<(DMatrix<f64>, DVector<f64>)>),
) -> bool {
    for _try in 0..6 {
        let Some(dx) = solve_damped(h, g, *mu) else {
            *mu *= 10.0;
            continue;
        };
        let (q, c2, lin) = try_step(p, &dx);
        if c2 <= *cost {
            *p = q;
            *cost = c2;
            if let Some((h2, g2)) = lin {
                *h = h2;
                *g = g2;
            }
            *mu = (*mu * 0.3).max(1e-8);
            return true;
        }
        *mu *= 10.0;
    }
    false
}

fn solve_damped(h: &DMatrix<f64>, g: &DVector<f64>, mu: f64) -> Option<DVector<f64>> {
    let n = h.nrows();
    let mut a = h.clone();
    for i in 0..n {
        a[(i, i)] += mu * (h[(i, i)].abs() + 1e-9) + 1e-12;
    }
    let chol = a.cholesky()?;
    let dx = -chol.solve(g);
    if dx.iter().all(|x| x.is_finite()) {
        Some(dx)
    } else {
        None
    }
}

/// How [`refine_labels`] relabels a person's points from the fitted body (§3.6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refinement {
    /// A point keeps its input label when a fitted vertex of that part lies within this distance
    /// (m) beyond its nearest vertex and the point is within `max_distance_m` of the body; 0 =
    /// SegFit's plain nearest-vertex relabelling.
    pub keep_radius_m: f64,
    /// Points farther than this from the fitted body become 0 (not the body; m).
    pub max_distance_m: f64,
    /// A point farther than this from its nearest fitted vertex (m) that the fit does not
    /// confirm keeps its input label instead of taking the nearest vertex's part: the fit does
    /// not explain it (a limb fitted off its points), so the nearest part is a guess. Infinite =
    /// always the nearest part (SegFit).
    pub explain_distance_m: f64,
    /// An input class whose points agree with the fit (as for `keep_radius_m`) at least this often is trusted: its points keep their label where the
    /// fit disagrees or is far (the disagreement is then the fit's error, e.g. at a badly
    /// fitted hand).
    /// A class below it (a noisy parser: bleeding labels, swapped sides) takes the fit's label.
    /// Above 1 = trust no class (SegFit's rule).
    pub trust_agreement: f64,
    /// The input has no left/right: a kept label takes the side of the nearest vertex.
    pub unsided: bool,
}

/// §3.6, made label-aware: every point takes the part of its nearest fitted vertex, except
/// that a point whose input label occurs among the fitted vertices within `keep_radius_m` beyond
/// its nearest one (and that lies within `max_distance_m` of the body) keeps it (with the side of the nearest such vertex when the input had no sides), a point of
/// a trusted input class (see [`Refinement::trust_agreement`]) keeps its label, and any other
/// point farther than `max_distance_m` from the body becomes 0 (not the body). With
/// `keep_radius_m = 0`, no trusted class and an infinite `max_distance_m` this is SegFit's
/// plain nearest-vertex rule.
pub fn refine_labels(vertices: &[Point3], vertex_parts: &[Part], pts: &[Vector3], input: &[u8], rule: &Refinement) -> Vec<u8> {
    if vertices.is_empty() {
        return vec![0; pts.len()];
    }
    let vpos: Vec<Vector3> = vertices.iter().map(|v| v.coords).collect();
    let tree = tree_of(&vpos);
    let part_of = |i: u64| vertex_parts.get(i as usize).copied().unwrap_or(Part::Background);
    // Pass 1: the nearest vertex of each point and whether its input part is near.
    use rayon::prelude::*;
    let near: Vec<(Part, f64, Option<Part>, Part)> = pts
        .par_iter()
        .enumerate()
        .map(|(k, q)| {
            let qa = [q.x, q.y, q.z];
            let nn = tree.nearest_one::<SquaredEuclidean>(&qa);
            let want = input.get(k).and_then(|&l| Part::from_u8(l)).unwrap_or(Part::Background);
            let matches = |p: Part| if rule.unsided { p.pascal() == want.pascal() } else { p == want };
            let same = if want == Part::Background || rule.keep_radius_m <= 0.0 {
                None
            } else if matches(part_of(nn.item)) {
                Some(part_of(nn.item))
            } else if nn.distance.sqrt() > rule.max_distance_m {
                // Off the body: nothing there confirms the label.
                None
            } else {
                // Within `keep_radius_m` of the nearest vertex's distance: a point on clothing
                // lies off the naked body, and its own part is as near as any.
                let r = nn.distance.sqrt() + rule.keep_radius_m;
                tree.within_unsorted::<SquaredEuclidean>(&qa, r * r)
                    .iter()
                    .filter(|n| matches(part_of(n.item)))
                    .min_by(|a, b| a.distance.total_cmp(&b.distance))
                    .map(|b| part_of(b.item))
            };
            (part_of(nn.item), nn.distance.sqrt(), same, want)
        })
        .collect();
    let mut total = [0usize; NUM_PARTS];
    let mut agree = [0usize; NUM_PARTS];
    for (_, _, same, want) in &near {
        total[*want as usize] += 1;
        agree[*want as usize] += same.is_some() as usize;
    }
    let trusted: Vec<bool> = (0..NUM_PARTS)
        .map(|c| c != 0 && total[c] > 0 && agree[c] as f64 >= rule.trust_agreement * total[c] as f64)
        .collect();
    near.iter()
        .map(|&(nearest, d, same, want)| {
            if d > rule.max_distance_m && !trusted[want as usize] {
                0
            } else if let Some(p) = same {
                p as u8
            } else if trusted[want as usize] && !rule.unsided {
                want as u8
            } else if d > rule.explain_distance_m && !rule.unsided {
                want as u8
            } else {
                nearest as u8
            }
        })
        .collect()
}

/// The other half of §3.6's "every cloud point": a point the parser left as background that lies
/// on a fitted body (its nearest fitted vertex within `max_distance_m`) takes that vertex's part
/// — the silhouette pixels a colour camera labelled background while its depth camera saw the
/// person. Feet claim nothing (beside a sole lies the floor). Returns per point the part and the
/// distance to that vertex (`None`: not claimed), so that a point near two bodies can go to the
/// nearer. `max_distance_m` ≤ 0 claims nothing.
pub fn claim_background(vertices: &[Point3], vertex_parts: &[Part], pts: &[Vector3], max_distance_m: f64) -> Vec<Option<(u8, f64)>> {
    if vertices.is_empty() || max_distance_m <= 0.0 || pts.is_empty() {
        return vec![None; pts.len()];
    }
    let vpos: Vec<Vector3> = vertices.iter().map(|v| v.coords).collect();
    let (mut lo, mut hi) = (vpos[0], vpos[0]);
    for v in &vpos {
        lo = lo.inf(v);
        hi = hi.sup(v);
    }
    let grow = Vector3::repeat(max_distance_m);
    let (lo, hi) = (lo - grow, hi + grow);
    let tree = tree_of(&vpos);
    let r2 = max_distance_m * max_distance_m;
    use rayon::prelude::*;
    pts.par_iter()
        .map(|q| {
            if (0..3).any(|k| q[k] < lo[k] || q[k] > hi[k]) {
                return None;
            }
            let nn = tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
            match vertex_parts.get(nn.item as usize) {
                // Feet stand on the floor: a background point beside a sole is floor.
                Some(&p) if nn.distance <= r2 && p != Part::Background && !matches!(p, Part::FootLeft | Part::FootRight) => {
                    Some((p as u8, nn.distance.sqrt()))
                }
                _ => None,
            }
        })
        .collect()
}

/// Vertices (of the anchor subset) lying inside another body: nearest other vertex within 1 cm
/// behind its surface normal.
fn count_penetrating(vertices: &[Point3], anchors: &[usize], others: &[OtherBody]) -> usize {
    let mut n = 0;
    for o in others {
        if o.vertices.is_empty() {
            continue;
        }
        let opos: Vec<Vector3> = o.vertices.iter().map(|v| v.coords).collect();
        let tree = tree_of(&opos);
        for &a in anchors {
            let x = vertices[a].coords;
            let nn = tree.nearest_one::<SquaredEuclidean>(&[x.x, x.y, x.z]);
            let b = nn.item as usize;
            if nn.distance < PENETRATION_NEAREST_M * PENETRATION_NEAREST_M
                && (x - opos[b]).dot(&o.normals.get(b).copied().unwrap_or_default()) < 0.0
            {
                n += 1;
            }
        }
    }
    n
}
