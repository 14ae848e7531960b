//! SegFit-style body fitting (seed 000 §3.4–3.6).
//!
//! Per person: part-centroid initialisation (global rotation + translation by weighted Kabsch
//! on part centroids, then a rough pose from the centroids alone), a full robust per-part fit
//! (one-sided point-to-plane distance from every subsampled cloud point to the same part's model
//! surface, Huber/Geman-McClure via IRLS, pose regularisation to the initial pose, a weak shape
//! prior, joint-angle limits, optional bidirectional term) solved with Levenberg-Marquardt on the
//! body model's analytic jacobian, then label refinement (nearest fitted vertex's part) and a
//! completed cloud sampled uniformly on the fitted surface. Several persons of a frame are fitted
//! in parallel, then re-fitted with a penetration penalty where their bodies interpenetrate.
//!
//! Entry points: [`fit_person`], [`fit_frame`], and [`Fitter`] (the precomputed per-model state
//! that both use; build it once per model and configuration when fitting many clouds).

pub mod free_space;
mod multi;
pub mod prior;
pub mod relabel;
pub mod robust;
pub mod sample;
pub mod sides;
mod solver;
pub mod synth;

pub use free_space::{DepthView, FreeSpace};
pub use multi::{fit_frame, fit_frame_seen, fit_frame_with, split_by_person, FrameFit, LimbClaim, PersonInput};
pub use prior::{PosePrior, PriorError};
pub use relabel::refine_frame_cloud;
pub use robust::RobustKernel;
pub use solver::{
    claim_background, gram_block_sparse, refine_labels, set_profiling, take_profile, thread_cpu_ns, Fitter, OtherBody, Refinement,
};

use crate::body::{BodyModel, BodyOutput, BodyParams};
use crate::cloud::LabelledPoint;
use serde::{Deserialize, Serialize};

/// The optimiser of both stages.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Optimiser {
    /// Levenberg-Marquardt on the analytic jacobian (default).
    LevenbergMarquardt,
    /// Adam on the same objective's gradient (SegFit's optimiser; for comparison).
    Adam,
}

/// Which data residual each cloud point contributes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResidualKind {
    /// Distance along the corresponding vertex's normal (point-to-plane; default).
    PointToPlane,
    /// Full 3D distance to the corresponding vertex (SegFit's point-to-vertex Chamfer).
    PointToVertex,
}

/// Ablations of seed 000 Table 2.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Ablation {
    /// Centroid initialisation + full per-part fit (the method).
    Full,
    /// No body parts: every point may match any vertex; four orientation starts about the
    /// vertical axis, the best final cost wins.
    NoParts,
    /// Body parts but no centroid initialisation (rest pose, identity orientation, centroid
    /// translation).
    NoCentroidInit,
    /// Only the centroid initialisation (no full fit).
    CentroidOnly,
}

/// How limb sides are obtained.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SideMode {
    /// Resolve sides when the cloud has limb labels but no right-side label.
    Auto,
    /// Trust the labels' sides.
    AsLabelled,
    /// Always re-derive sides from the geometry (two hypotheses, the better fit wins).
    Resolve,
    /// Where the labels have sides, fit twice — trusting them and re-deriving them from the
    /// geometry — and keep the fit with the lower side test score (see
    /// [`ResearchConfig::side_test_weight`]): a parser that hands some of a limb's points to
    /// the other side pulls a sided fit's limb away, while a side-free fit follows the points.
    /// Labels without sides are resolved as with `auto`. The default.
    Test,
}

/// Fitter configuration (`fit.yaml`, see `examples/fit.yaml`), in sections. All weights refer to
/// a data term that is the mean over points of the squared (robust) distance in m², so a weight
/// reads as "m² per unit of the prior".
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// The data term: which points, which residual, how robust, clothing.
    pub data: DataTermConfig,
    /// Priors and regularisers (weights in m² per unit of the prior; see [`FitConfig`]).
    pub priors: PriorsConfig,
    /// The optimiser and its iteration counts.
    pub optimiser: OptimiserConfig,
    /// Several persons in one frame: penetration between bodies, limbs fusion gave to the wrong person.
    pub multi_person: MultiPersonConfig,
    /// Label refinement from the fitted body (seed 000 §3.6), and the re-fit on refined labels.
    pub refinement: RefinementConfig,
    /// Switches for ablations and experiments (the defaults are the method).
    pub research: ResearchConfig,
}

/// The data term: which points, which residual, how robust, clothing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataTermConfig {
    /// Cloud points kept per part for the data term (random, seeded).
    pub max_points_per_part: usize,
    /// Voxel size (m) for decimating each part's model vertices into correspondence candidates.
    pub anchor_voxel_m: f64,
    pub residual: ResidualKind,
    pub kernel: RobustKernel,
    /// Robust kernel scale δ (m) (Huber's δ, Geman-McClure's σ).
    pub robust_scale_m: f64,
    /// Weight of a cloud point lying outside the fitted surface relative to one inside it
    /// (asymmetric data term, as for clothed scans: clothing and hair lie outside the body, so
    /// the naked body is fitted to the inner envelope of the cloud); 1 = symmetric.
    pub outside_weight: f64,
    /// Points up to this far outside the surface count fully (the depth noise band, m).
    pub outside_band_m: f64,
    /// Correspondence rounds with the asymmetric weighting, after the symmetric rounds have
    /// converged (0 = symmetric only).
    pub clothing_rounds: usize,
    /// Weight of the model-to-cloud direction (seed 001 eq. 9); 0 = one-sided (default).
    pub bidirectional_weight: f64,
    /// A model anchor only counts in the bidirectional term when its nearest same-part cloud
    /// point is closer than this (m): the cloud is partial, unseen model surface must not pull.
    pub bidirectional_max_m: f64,
}

impl Default for DataTermConfig {
    fn default() -> Self {
        DataTermConfig {
            max_points_per_part: 64,
            anchor_voxel_m: 0.015,
            residual: ResidualKind::PointToPlane,
            kernel: RobustKernel::GemanMcClure,
            robust_scale_m: 0.04,
            outside_weight: 0.3,
            outside_band_m: 0.0,
            clothing_rounds: 2,
            bidirectional_weight: 0.0,
            bidirectional_max_m: 0.05,
        }
    }
}

/// Priors and regularisers (weights in m² per unit of the prior; see [`FitConfig`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorsConfig {
    /// Weight of ‖θ − θ₀‖² over the body joints (θ₀ = the initialisation / warm start).
    pub pose_reg_weight: f64,
    /// Weight of the learned pose prior's squared Mahalanobis distance (see [`PosePrior`]; only
    /// when the fitter is given one, e.g. learned from the simulator's pose sampler): holds
    /// joints no camera constrains near a natural pose instead of the rest pose. Each joint's
    /// share falls with the coverage of its part (to 0.01 for a fully seen part: residual scale
    /// 0.1): the data decides where it exists.
    pub pose_prior_weight: f64,
    /// Fits warm-started from the previous frame: extra weight of ‖θ_j − θ_j,previous‖² per body
    /// joint, times the learned pose prior's share for that joint (1 for a joint whose segment
    /// no camera sees, 0.01 for a fully seen one): a limb the cameras lost keeps its last pose
    /// instead of drifting to the prior's; 0 = off (only with a pose prior).
    pub hold_unseen_weight: f64,
    /// Weight of ‖β‖² (weak: a strong shape prior pulls the fitted shape towards the mean and
    /// costs accuracy).
    pub shape_reg_weight: f64,
    /// Weight of the joint-limit hinge (‖θ_j‖ beyond its limit, squared).
    pub joint_limit_weight: f64,
    /// Weight of the rest-pose prior in the centroid stage.
    pub centroid_pose_reg_weight: f64,
}

impl Default for PriorsConfig {
    fn default() -> Self {
        PriorsConfig {
            pose_reg_weight: 2e-5,
            pose_prior_weight: 1e-5,
            hold_unseen_weight: 1e-3,
            shape_reg_weight: 1e-6,
            joint_limit_weight: 1e-2,
            centroid_pose_reg_weight: 1e-3,
        }
    }
}

/// The optimiser and its iteration counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimiserConfig {
    /// Correspondence updates (ICP rounds) of the full fit.
    pub outer_iterations: usize,
    /// Correspondence updates of the full fit when it is warm-started (from its track's
    /// previous fit: it starts near the answer).
    pub warm_outer_iterations: usize,
    /// A warm fit uses the pose prior's mixture from its first stage and runs the second stage
    /// only to re-fit on refined labels (a cold fit picks the mixture component in a second stage).
    pub warm_single_stage: bool,
    /// Correspondence updates of the short fit that screens several starts (four facing
    /// directions without sides, four orientations without parts); the best start continues.
    pub screen_outer_iterations: usize,
    /// Optimiser iterations per correspondence update.
    pub inner_iterations: usize,
    /// Optimiser iterations of the centroid stage.
    pub centroid_iterations: usize,
    pub kind: Optimiser,
    /// Adam's learning rate (Adam only).
    pub adam_lr: f64,
    /// Stop when a step changes the cost by less than this fraction.
    pub rel_tolerance: f64,
    /// Seed of the point subsampling.
    pub seed: u64,
}

impl Default for OptimiserConfig {
    fn default() -> Self {
        OptimiserConfig {
            outer_iterations: 6,
            warm_outer_iterations: 3,
            warm_single_stage: false,
            screen_outer_iterations: 6,
            inner_iterations: 2,
            centroid_iterations: 6,
            kind: Optimiser::LevenbergMarquardt,
            adam_lr: 0.02,
            rel_tolerance: 1e-4,
            seed: 7,
        }
    }
}

/// Several persons in one frame: penetration between bodies, limbs fusion gave to the wrong person.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MultiPersonConfig {
    /// Weight of the penetration penalty between persons (hinge on inside distance).
    pub penetration_weight: f64,
    /// A person is re-fitted with the penetration penalty when at least this many of its
    /// anchor vertices lie inside another person's first-round body.
    pub contact_min_vertices: usize,
    /// Correspondence rounds of that warm-started contact re-fit.
    pub contact_outer_iterations: usize,
    /// Multi-person frames: a limb part's points that the person holding them does not explain
    /// (farther than `limb_unexplained_m` from its fitted part) go to another person who has
    /// none of that part, when their centroid is within this distance of that person's parent
    /// part (and nearer to it than to the holder's); 0 disables. Where two people touch,
    /// fusion can give one person's shin to the other.
    pub limb_claim_reach_m: f64,
    /// See `limb_claim_reach_m`.
    pub limb_unexplained_m: f64,
}

impl Default for MultiPersonConfig {
    fn default() -> Self {
        MultiPersonConfig {
            penetration_weight: 1.0,
            contact_min_vertices: 10,
            contact_outer_iterations: 3,
            limb_claim_reach_m: 0.35,
            limb_unexplained_m: 0.08,
        }
    }
}

/// Label refinement from the fitted body (seed 000 §3.6), and the re-fit on refined labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefinementConfig {
    /// Label refinement: a point keeps its input label when a fitted vertex of that part lies
    /// within this distance (m) beyond its nearest vertex (a point on clothing lies off the
    /// naked body) and the point is within `max_distance_m` of the body; 0 = SegFit's
    /// plain nearest-vertex relabelling.
    pub keep_radius_m: f64,
    /// Label refinement of a frame's cloud (`run`, `eval`; `fit` has no background points):
    /// background points within this distance of a fitted body (m) take its nearest vertex's
    /// part, the nearest body's when several claim one (see [`claim_background`]); 0 = off.
    pub claim_distance_m: f64,
    /// Label refinement: points farther than this from the fitted body are relabelled 0 (m),
    /// except those of trusted classes.
    pub max_distance_m: f64,
    /// Label refinement: a point farther than this from the fitted body (m) whose label the fit
    /// does not confirm keeps it rather than take the nearest vertex's part (see
    /// [`Refinement::explain_distance_m`]); infinite = SegFit's nearest-vertex rule.
    pub explain_distance_m: f64,
    /// Label refinement: input classes that agree with the fit at least this often keep their
    /// labels where the fit disagrees (see [`Refinement::trust_agreement`]); > 1 trusts none.
    pub trust_agreement: f64,
    /// Fit once more, warm, on the refined labels when the refinement changed at least this
    /// fraction of the person's labels (a noisy parser); above 1 = never.
    pub relabel_refit_min_fraction: f64,
}

impl Default for RefinementConfig {
    fn default() -> Self {
        RefinementConfig {
            keep_radius_m: 0.03,
            claim_distance_m: 0.03,
            max_distance_m: 0.10,
            explain_distance_m: 0.05,
            trust_agreement: 0.9,
            relabel_refit_min_fraction: 0.1,
        }
    }
}

/// Switches for ablations and experiments (the defaults are the method).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResearchConfig {
    pub ablation: Ablation,
    pub sides: SideMode,
    /// Cold fits (no warm start, full ablation): when some part's mean and coordinate-wise
    /// median centroids are farther apart than this (m) — stray labels, a neighbour's limb or an
    /// occluder, pull the mean off the part — a second start from the median centroids is
    /// fitted too and the fit with the lower data cost is kept; 0 = off.
    pub robust_start_m: f64,
    /// With `sides: test`: the score of a fit is the mean over the person's labelled points of
    /// the Geman-McClure cost d²/(d² + δ²) (δ = `data.robust_scale_m`) of the distance d to the
    /// nearest fitted vertex of the point's part group (a limb's two sides together), plus this
    /// for every point whose nearest vertex is on the other side from its label.
    pub side_test_weight: f64,
    /// The side-free fit is kept only when its score is lower than the sided fit's by more
    /// than this fraction.
    pub side_test_margin: f64,
    /// After the fit, each limb (arm or leg, from the shoulder or hip) is reset to the pose
    /// prior's mean (the rest pose without a prior) and re-fitted warm; the re-fit is kept
    /// where its side test score (see `side_test_weight`) is lower by more than
    /// `limb_test_margin` (a fraction): a limb that stray labels pulled away gets a start
    /// near the body.
    pub limb_test: bool,
    /// See `limb_test`.
    pub limb_test_margin: f64,
    /// With depth views, a warm-started fit's limb is tested only when at least this fraction
    /// of its vertices was seen through (see `free_space_weight`); 0 = every limb. Cold fits
    /// test every limb.
    pub limb_test_min_seen_through: f64,
    /// With depth views, a warm-started side test fits without sides only when at least this
    /// fraction of the fit as labelled was seen through; 0 = always. Cold fits always do.
    pub side_test_min_seen_through: f64,
    /// The side and limb tests add this times the fraction of the body's vertices that a
    /// depth camera saw through ([`FreeSpace`]; where the caller gives the depth views).
    pub free_space_weight: f64,
    /// A camera saw through a vertex when its measured depth lies this far beyond it (m).
    pub free_space_tolerance_m: f64,
    /// Weight of the fit's free-space term (m² per unit, as the data term; 0 = off): with
    /// depth views, every vertex a camera saw through is pulled sideways, at its depth, to
    /// the nearest pixel within `free_space_radius_px` that did not see through it (a hinge:
    /// no pull once it is out).
    pub free_space_fit_weight: f64,
    /// See `free_space_fit_weight` (depth pixels).
    pub free_space_radius_px: u32,
    /// The free-space term pulls a vertex only where every depth pixel within this many of the
    /// vertex's pixel measured beyond it (silhouette vertices may miss the body by a pixel).
    pub free_space_margin_px: u32,
    /// Fit the shape coefficients (else they stay at the warm start / zero).
    pub fit_betas: bool,
    /// Free joints by name (global orient is always the root); `None` = the model's body joints.
    pub free_joints: Option<Vec<String>>,
}

impl Default for ResearchConfig {
    fn default() -> Self {
        ResearchConfig {
            ablation: Ablation::Full,
            sides: SideMode::Test,
            robust_start_m: 0.05,
            side_test_weight: 0.5,
            side_test_margin: 0.02,
            limb_test: true,
            limb_test_margin: 0.01,
            limb_test_min_seen_through: 0.05,
            side_test_min_seen_through: 0.04,
            free_space_weight: 2.0,
            free_space_tolerance_m: 0.1,
            free_space_fit_weight: 0.0,
            free_space_radius_px: 20,
            free_space_margin_px: 1,
            fit_betas: true,
            free_joints: None,
        }
    }
}

impl FitConfig {
    /// The label-refinement rule of this configuration (`unsided`: the input had no sides).
    pub fn refinement_rule(&self, unsided: bool) -> Refinement {
        Refinement {
            keep_radius_m: self.refinement.keep_radius_m,
            max_distance_m: self.refinement.max_distance_m,
            explain_distance_m: self.refinement.explain_distance_m,
            trust_agreement: self.refinement.trust_agreement,
            unsided,
        }
    }

    /// Checks every field once; the error names the field.
    pub fn validate(&self) -> Result<(), FitError> {
        let bad = |field: &'static str, message: &str| {
            Err(FitError::Config {
                field,
                message: message.to_string(),
            })
        };
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if self.data.max_points_per_part == 0 {
            return bad("data.max_points_per_part", "must be at least 1");
        }
        if !pos(self.data.anchor_voxel_m) {
            return bad("data.anchor_voxel_m", "must be a positive length");
        }
        if !(self.data.outside_weight > 0.0 && self.data.outside_weight <= 1.0) {
            return bad("data.outside_weight", "must be in (0, 1]");
        }
        if !nonneg(self.data.outside_band_m) {
            return bad("data.outside_band_m", "must be a non-negative length");
        }
        if !pos(self.data.robust_scale_m) {
            return bad("data.robust_scale_m", "must be a positive length");
        }
        for (f, v) in [
            ("priors.pose_reg_weight", self.priors.pose_reg_weight),
            ("priors.pose_prior_weight", self.priors.pose_prior_weight),
            ("priors.hold_unseen_weight", self.priors.hold_unseen_weight),
            ("priors.shape_reg_weight", self.priors.shape_reg_weight),
            ("priors.joint_limit_weight", self.priors.joint_limit_weight),
            ("data.bidirectional_weight", self.data.bidirectional_weight),
            ("multi_person.penetration_weight", self.multi_person.penetration_weight),
            ("priors.centroid_pose_reg_weight", self.priors.centroid_pose_reg_weight),
            ("optimiser.rel_tolerance", self.optimiser.rel_tolerance),
            ("research.robust_start_m", self.research.robust_start_m),
            ("research.side_test_weight", self.research.side_test_weight),
            ("research.side_test_margin", self.research.side_test_margin),
            ("research.limb_test_margin", self.research.limb_test_margin),
            ("research.limb_test_min_seen_through", self.research.limb_test_min_seen_through),
            ("research.side_test_min_seen_through", self.research.side_test_min_seen_through),
            ("research.free_space_weight", self.research.free_space_weight),
            ("research.free_space_tolerance_m", self.research.free_space_tolerance_m),
            ("research.free_space_fit_weight", self.research.free_space_fit_weight),
        ] {
            if !nonneg(v) {
                return bad(f, "must be finite and non-negative");
            }
        }
        if !nonneg(self.refinement.relabel_refit_min_fraction) {
            return bad(
                "refinement.relabel_refit_min_fraction",
                "must be a non-negative fraction (above 1: never)",
            );
        }
        if !nonneg(self.refinement.trust_agreement) {
            return bad(
                "refinement.trust_agreement",
                "must be a non-negative fraction (above 1: trust no class)",
            );
        }
        if !nonneg(self.refinement.claim_distance_m) {
            return bad("refinement.claim_distance_m", "must be a non-negative length");
        }
        if !nonneg(self.multi_person.limb_claim_reach_m) || !self.multi_person.limb_claim_reach_m.is_finite() {
            return bad(
                "multi_person.limb_claim_reach_m",
                "must be a non-negative finite length (0 disables)",
            );
        }
        if !pos(self.multi_person.limb_unexplained_m) {
            return bad("multi_person.limb_unexplained_m", "must be a positive length");
        }
        if !nonneg(self.refinement.keep_radius_m) {
            return bad("refinement.keep_radius_m", "must be a non-negative length");
        }
        if !(self.refinement.explain_distance_m > 0.0) {
            return bad("refinement.explain_distance_m", "must be a positive length (may be infinite)");
        }
        if !(self.refinement.max_distance_m > 0.0) {
            return bad("refinement.max_distance_m", "must be a positive length (may be infinite)");
        }
        if !pos(self.data.bidirectional_max_m) {
            return bad("data.bidirectional_max_m", "must be a positive length");
        }
        if self.optimiser.kind == Optimiser::Adam && !pos(self.optimiser.adam_lr) {
            return bad("optimiser.adam_lr", "must be positive");
        }
        if self.optimiser.warm_outer_iterations == 0 {
            return bad("optimiser.warm_outer_iterations", "must be at least 1");
        }
        if self.multi_person.contact_outer_iterations == 0 {
            return bad("multi_person.contact_outer_iterations", "must be at least 1");
        }
        if self.optimiser.inner_iterations == 0 {
            return bad("optimiser.inner_iterations", "must be at least 1");
        }
        Ok(())
    }
}

/// What one person's fit did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// RMS of the data residuals (point-to-surface, m) at the end, over the points used.
    pub residual_rms_m: f64,
    /// Median of the same residuals (m).
    pub residual_median_m: f64,
    /// Final value of the full objective.
    pub final_cost: f64,
    /// Optimiser iterations of the full stage (all hypotheses).
    pub iterations: usize,
    /// Optimiser iterations of the centroid stage (all hypotheses).
    pub centroid_iterations: usize,
    /// Wall time of the whole fit (ms).
    pub time_ms: f64,
    /// CPU time of the fit's thread (ms; Linux), the figure that does not depend on the machine's load.
    pub cpu_ms: Option<f64>,
    /// Wall time of the initialisation (ms).
    pub init_ms: f64,
    /// Points of the person / points used in the data term.
    pub points_total: usize,
    pub points_used: usize,
    /// Number of initial hypotheses tried (side hypotheses or orientation starts).
    pub hypotheses: usize,
    /// Index of the hypothesis that won.
    pub chosen_hypothesis: usize,
    /// With several hypotheses: each one's data cost after its (screening or full) fit, in
    /// hypothesis order (infinite for one that diverged); the lowest wins.
    #[serde(default)]
    pub start_data_costs: Vec<f64>,
    /// Whether the sides were re-derived from the geometry.
    pub sides_resolved: bool,
    /// With `sides: test`: the side test scores of the fit as labelled and of the fit with the
    /// sides re-derived, in that order (the lower won); empty when the test did not run.
    #[serde(default)]
    pub side_test_scores: Vec<f64>,
    /// With `limb_test`: the score of the fit before the limb test, then of each limb's
    /// re-fit in the order left arm, right arm, left leg, right leg (see
    /// [`ResearchConfig::limb_test`]), and how many re-fits were kept.
    #[serde(default)]
    pub limb_test_scores: Vec<f64>,
    #[serde(default)]
    pub limbs_refitted: usize,
    /// Whether the warm start was used.
    pub warm_started: bool,
    /// Fraction of the fitted body's anchor vertices lying in space a depth camera saw
    /// through ([`FreeSpace`]); None without depth views.
    #[serde(default)]
    pub seen_through_fraction: Option<f64>,
    /// Fraction of the person's points whose label the refinement changed.
    pub relabelled_fraction: f64,
    /// Vertices of this body inside another person's body at the end (multi-person only).
    pub penetrating_vertices: usize,
    /// Re-fits on the refined labels (see [`FitConfig::relabel_refit_min_fraction`]).
    pub relabel_refits: usize,
    /// Body joints whose segment the cameras saw poorly (the pose prior's share ≥ ¼ at the
    /// end of the fit): their pose comes mostly from the prior.
    pub unseen_joints: usize,
}

impl FitReport {
    /// This report is of a warm-started re-fit that followed `first` (a contact or relabel
    /// re-fit): times and iterations add up, the initialisation facts are the first fit's.
    pub fn follows(&mut self, first: &FitReport) {
        self.time_ms += first.time_ms;
        self.cpu_ms = match (self.cpu_ms, first.cpu_ms) {
            (Some(a), Some(b)) => Some(a + b),
            _ => None,
        };
        self.iterations += first.iterations;
        self.init_ms = first.init_ms;
        self.centroid_iterations = first.centroid_iterations;
        self.hypotheses = first.hypotheses;
        self.chosen_hypothesis = first.chosen_hypothesis;
        self.sides_resolved = first.sides_resolved;
        self.side_test_scores = first.side_test_scores.clone();
        self.limb_test_scores = first.limb_test_scores.clone();
        self.limbs_refitted = first.limbs_refitted;
        self.warm_started = first.warm_started;
        self.relabel_refits += first.relabel_refits;
    }
}

/// One fitted person.
#[derive(Clone, Debug)]
pub struct FitResult {
    pub params: BodyParams,
    pub output: BodyOutput,
    /// The refined canonical part id of every input point (same order as the input).
    pub refined_labels: Vec<u8>,
    pub report: FitReport,
    /// What the refinement of this fit reads while it is still to be done: the fitter refines
    /// only the fits it keeps (each refinement queries every point against the body), so the
    /// hypotheses it discards are never refined.
    pending_refinement: Option<PendingRefinement>,
}

/// The input of a fit's label refinement (see [`FitResult`]).
#[derive(Clone, Debug)]
struct PendingRefinement {
    /// The labels the stage fitted (the refined labels of the first stage in a re-fit on them).
    labels: Vec<u8>,
    /// Limb labels matched either side in that stage.
    unsided: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("fit config: field `{field}`: {message}")]
    Config { field: &'static str, message: String },
    #[error("person {person}: only {have} usable labelled points (need at least {need})")]
    TooFewPoints { person: usize, have: usize, need: usize },
    #[error("person {person}: only {have} body parts have points (need at least {need} for the initialisation)")]
    TooFewParts { person: usize, have: usize, need: usize },
    #[error("body model: {message}")]
    Model { message: String },
    #[error("person {person}: the fit diverged (non-finite parameters)")]
    Diverged { person: usize },
}

/// Fits the body model to one person's labelled points (world frame). `warm_start` (e.g. the
/// previous frame's fit) replaces the centroid initialisation.
pub fn fit_person(
    model: &BodyModel,
    points: &[LabelledPoint],
    config: &FitConfig,
    warm_start: Option<&BodyParams>,
) -> Result<FitResult, FitError> {
    let fitter = Fitter::new(model, config.clone())?;
    fitter.fit(points, warm_start, &[], 0)
}

/// The model joint indices the fitter treats as "body joints" (the free ones, root included) —
/// also the natural set for J2J (fingers, toes, eyes and jaw are held at rest).
pub fn body_joint_indices(model: &BodyModel) -> Vec<usize> {
    solver::default_free_joints(model)
}

/// The production fitter for `model`: with the pose prior learned from the simulator's pose
/// sampler when `pose_prior_weight` > 0 (2000 poses, fixed seed: deterministic; a mixture with
/// one component per pose family). A model the sampler cannot pose (joint names it does not
/// know) is fitted without the prior; the second value then says why.
pub fn production_fitter<'m>(model: &'m BodyModel, cfg: &FitConfig) -> Result<(Fitter<'m>, Option<String>), FitError> {
    let fitter = Fitter::new(model, cfg.clone())?;
    if cfg.priors.pose_prior_weight <= 0.0 {
        return Ok((fitter, None));
    }
    let samples = match crate::sim::people::sample_poses(model, &crate::sim::config::PeopleConfig::default(), 2000, 17) {
        Ok(s) => s,
        Err(e) => return Ok((fitter, Some(format!("fitting without the learned pose prior: {e}")))),
    };
    let (poses, labels): (Vec<_>, Vec<_>) = samples.into_iter().unzip();
    let joints = body_joint_indices(model);
    let prior = PosePrior::learn_mixture(&poses, &labels, &joints, 0.15).map_err(|e| FitError::Config {
        field: "pose_prior_weight",
        message: format!("cannot learn the pose prior: {e}"),
    })?;
    Ok((fitter.with_pose_prior(prior)?, None))
}
