//! Multi-view fusion (seed 003 §III-C): per-view part clouds + person detections → one
//! body-part-labelled cloud per person, with part centroids and a PCA ellipsoid per part.
//!
//! The stages, each a plain function over plain types:
//! 1. [`boxes::single_view_boxes`] — Algorithm 1: contours of each part region
//!    ([`crate::cv::contour`]), centre of mass, [`boxes::iterate_to_center`] when it falls outside
//!    its contour, [`boxes::mean_depth`] around it, the detection box that holds it, to world; per
//!    person the part centres far from the centre are removed ([`boxes::remove_outliers`], relaxed
//!    for lower arms/legs, hands and feet) and a box `[p_min, p_max, p_mean]` is made.
//! 2. [`boxes::merge_boxes`] — boxes of all views merged into one [`PersonBox3`] per person.
//! 3. [`label::label_points`] — every body-labelled point is given the person whose box (grown by
//!    `box_margin_m`) holds it; points in no box are outliers (relabelled background).
//! 4. per person: multi-view label completion (below), [`voxel::voxel_downsample`] and,
//!    when enabled, the statistical outlier filter ([`outlier::grid_outlier_mask`]; removed
//!    points are relabelled background), then [`person::part_centroids`] and
//!    [`person::part_ellipsoids`]; a person without a head/torso core is dropped.
//!
//! Each view's points are read in full once (the body-point and unseen-point indices,
//! [`boxes::body_and_unseen_indices`]); later stages visit only those. Down-sampling and the
//! filter work on dense grids over the person's bounds (no hashing, no k-d tree).
//!
//! Where this departs from seed 003, and why (measurements in `docs/results.md`):
//! - `meanDepth` takes the *median* of the part's depths in the window, and `removeOutliers`
//!   measures from the *median* of the centres: labels bleed past silhouettes onto the wall
//!   behind, and one such centre drags a mean far enough to split a person in two.
//! - Overlapping boxes of people close together ([`OverlapRule::PartAware`], the default;
//!   [`OverlapRule::NearestBoxCentre`] is the paper's rule): in 2D, a part centre inside several
//!   detections goes to the one where that part usually sits in a person's box, refined by depth
//!   (who is in front shows in depth, not in 2D); in 3D, a point inside several persons' boxes
//!   goes to the person whose centroid of the same part (from the points only their box holds) is
//!   nearest. `tests/fuse.rs` checks it against the nearest-box-centre rule on two people
//!   0.45 m apart.
//! - Merging across views clusters the view boxes closest pair first (the paper merges box by
//!   box), so a partial view joins the person it is nearest to before a neighbour can take it,
//!   and lets a partial or duplicate view join the person whose box holds most of its centres
//!   (see [`boxes::merge_boxes`]).
//! - With [`OverlapRule::PartAware`], a point inside several person boxes is first restricted
//!   to the persons whose detections in its own view hold its pixel (persons not detected in
//!   that view stay candidates).
//! - The boxes are grown by a margin (`box_margin_m`): part centres lie inside the body.
//! - Label completion (`label_transfer_cell_m`, multi-view): a point its own colour camera did
//!   not see (outside the colour image — a Kinect's depth field of view is wider — or hidden
//!   from it: no colour, no label) inside a person's box takes the majority part of the body
//!   points *other* cameras put in the same cell. Most body points a parser misses are such
//!   points: seen by the depth camera but not by the colour camera.
//! - A person needs a core: `min_core_points` head or torso points and a head or torso part
//!   region among its Algorithm 1 centres, so an object that the parser takes for arms or feet
//!   (a robot arm), and the detector for a person, is not a person.
//!
//! [`fuse_views`] runs all of it. Without multi-view refinement (`mvr: false`) the fused cloud is
//! the plain concatenation of the views (the seed's baseline) and no persons are separated.

pub mod boxes;
pub mod label;
pub mod outlier;
pub mod person;
pub mod pieces;
pub mod proj32;
pub mod soft;
pub mod synthetic;
pub mod voxel;

use crate::calib::RgbdCamera;
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::geom::{Point3, Vector3};
use crate::image::LabelImage;
use serde::{Deserialize, Serialize};

pub use boxes::{PartCentre, PersonBox3, ViewBoxes};
pub use label::{OverlapRule, PointAssignment};
pub use person::{PartCentroid, PartEllipsoid, PersonOutput};
pub use soft::{LabelFusion, SoftFusionConfig};

/// Errors of the fusion stage (only configuration can be wrong: data problems are notes).
#[derive(Debug, thiserror::Error)]
pub enum FuseError {
    #[error("fusion config field `{field}`: {message}")]
    Config { field: &'static str, message: String },
    #[error("view of camera {camera_index}: {message}")]
    View { camera_index: u8, message: String },
}

/// Statistical outlier filter settings (PCL's `StatisticalOutlierRemoval`): a point is removed
/// when its mean distance to its `k` nearest neighbours exceeds the mean of that statistic over
/// the person's cloud by more than `std_ratio` standard deviations.
///
/// Off by default. The box assignment has already removed what is far from a person. What is
/// left near the surface is mostly flying pixels, which belong to the surface they came from, so
/// the filter removes as much true body as false.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutlierConfig {
    /// Run the filter.
    pub enabled: bool,
    /// Neighbours per point.
    pub k: usize,
    /// Threshold in standard deviations above the mean neighbour distance.
    pub std_ratio: f64,
    /// Points whose mean neighbour distance is below this are always kept (metres).
    pub min_threshold_m: f64,
    /// The filter runs on the person's cloud down-sampled to cells of this size (metres; 0 = on
    /// the `voxel_size_m` cloud itself) and each point takes its cell's verdict: the cost falls
    /// with the cell count (a person at 640×480 has ~20k 1-cm voxels, ~5k 2-cm cells).
    pub cell_m: f64,
}

impl Default for OutlierConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            k: 8,
            std_ratio: 3.0,
            min_threshold_m: 0.08,
            cell_m: 0.02,
        }
    }
}

/// Fusion settings. All distances in metres, areas in pixels².
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FuseConfig {
    /// Multi-view box refinement (seed 003 MVR). Off: the views are only concatenated.
    pub mvr: bool,
    /// Part contours smaller than this are ignored by the box creator (segmentation specks).
    pub min_contour_area_px: f64,
    /// Half-size of the window `meanDepth` averages over (pixels); doubled up to 3 times when the
    /// window holds no valid depth of the part.
    pub mean_depth_radius_px: u32,
    /// A part centre farther than this from its person's mean is an outlier (Algorithm 1).
    pub max_part_distance_m: f64,
    /// The relaxed bound for lower arms, hands, lower legs and feet.
    pub max_lower_limb_distance_m: f64,
    /// Growth of each 3D box beyond its part centres (centres lie inside the body's surface).
    pub box_margin_m: f64,
    /// Boxes of different views whose means are closer than this are the same person.
    pub merge_distance_m: f64,
    /// ...or, for boxes that have parts in common, whose centres of those parts are closer than
    /// this (median over the shared parts).
    pub merge_part_distance_m: f64,
    /// How points inside several persons' boxes are assigned.
    pub overlap: OverlapRule,
    /// Part-aware rule only: a part region inside several detection boxes goes to the detection
    /// that the rest of its depth-continuous piece of the view went to ([`pieces`]).
    pub pieces: bool,
    /// Voxel edge for the per-person down-sampling; 0 disables it.
    pub voxel_size_m: f64,
    /// Statistical outlier filter on each person's (down-sampled) cloud.
    pub outlier: OutlierConfig,
    /// A person with fewer fused points than this is dropped (a spurious box).
    pub min_person_points: usize,
    /// A person needs at least this many head or torso points (its core), and a head or torso
    /// part region among its part centres: limbs alone are not a person (an occluder the parser
    /// took for arms or feet); 0 disables the test.
    pub min_core_points: usize,
    /// Multi-view label completion: a point its own colour camera did not see (no colour and no
    /// label: `rgb = [0, 0, 0]`, background) inside a person's box takes the majority part of that
    /// person's body points from *other* cameras in the same cell of this size (metres) — the
    /// surface another view labelled. 0 disables it.
    pub label_transfer_cell_m: f64,
    /// A part needs this many points for a centroid and an ellipsoid.
    pub min_part_points: usize,
    /// Ellipsoid semi-axes are this many standard deviations along each principal axis.
    pub ellipsoid_sigma: f64,
    /// Where the fused points' part labels come from: each view's argmax (`hard`) or the
    /// views' part distributions fused per cell (`soft`, [`soft`]; the camera stage then keeps
    /// the parser's probabilities).
    pub labels: LabelFusion,
    /// Soft label fusion's settings.
    pub soft: SoftFusionConfig,
}

impl Default for FuseConfig {
    fn default() -> Self {
        Self {
            mvr: true,
            min_contour_area_px: 20.0,
            mean_depth_radius_px: 3,
            max_part_distance_m: 1.1,
            max_lower_limb_distance_m: 1.5,
            box_margin_m: 0.35,
            merge_distance_m: 0.6,
            merge_part_distance_m: 0.35,
            overlap: OverlapRule::PartAware,
            pieces: true,
            voxel_size_m: 0.01,
            outlier: OutlierConfig::default(),
            min_person_points: 50,
            min_core_points: 50,
            label_transfer_cell_m: 0.015,
            min_part_points: 10,
            ellipsoid_sigma: 2.0,
            labels: LabelFusion::Hard,
            soft: SoftFusionConfig::default(),
        }
    }
}

impl FuseConfig {
    /// Checks every field once; the stages trust a validated config.
    pub fn validate(&self) -> Result<(), FuseError> {
        let pos = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(FuseError::Config {
                    field,
                    message: format!("must be a positive finite number, got {v}"),
                })
            }
        };
        let nonneg = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(FuseError::Config {
                    field,
                    message: format!("must be a finite number ≥ 0, got {v}"),
                })
            }
        };
        nonneg("min_contour_area_px", self.min_contour_area_px)?;
        pos("max_part_distance_m", self.max_part_distance_m)?;
        pos("max_lower_limb_distance_m", self.max_lower_limb_distance_m)?;
        nonneg("box_margin_m", self.box_margin_m)?;
        pos("merge_distance_m", self.merge_distance_m)?;
        pos("merge_part_distance_m", self.merge_part_distance_m)?;
        nonneg("label_transfer_cell_m", self.label_transfer_cell_m)?;
        nonneg("voxel_size_m", self.voxel_size_m)?;
        pos("ellipsoid_sigma", self.ellipsoid_sigma)?;
        if self.max_lower_limb_distance_m < self.max_part_distance_m {
            return Err(FuseError::Config {
                field: "max_lower_limb_distance_m",
                message: format!("is the relaxed bound: must be ≥ max_part_distance_m ({})", self.max_part_distance_m),
            });
        }
        if self.mean_depth_radius_px == 0 || self.mean_depth_radius_px > 64 {
            return Err(FuseError::Config {
                field: "mean_depth_radius_px",
                message: format!("must be 1..=64, got {}", self.mean_depth_radius_px),
            });
        }
        if self.outlier.enabled {
            if self.outlier.k == 0 || self.outlier.k > 64 {
                return Err(FuseError::Config {
                    field: "outlier.k",
                    message: format!("must be 1..=64, got {}", self.outlier.k),
                });
            }
            pos("outlier.std_ratio", self.outlier.std_ratio)?;
            nonneg("outlier.min_threshold_m", self.outlier.min_threshold_m)?;
            nonneg("outlier.cell_m", self.outlier.cell_m)?;
        }
        self.soft
            .validate()
            .map_err(|(field, message)| FuseError::Config { field, message })?;
        if self.min_part_points < 3 {
            return Err(FuseError::Config {
                field: "min_part_points",
                message: format!("must be ≥ 3 (a PCA needs 3 points), got {}", self.min_part_points),
            });
        }
        Ok(())
    }
}

/// One camera's input to fusion.
#[derive(Clone, Copy, Debug)]
pub struct ViewInput<'a> {
    /// Index of the camera in the rig (the `camera` field of its points).
    pub camera_index: u8,
    pub camera: &'a RgbdCamera,
    /// Part labels at colour-camera resolution (canonical part ids). `None`: the parser gave
    /// nothing; the view's points still take part but make no boxes.
    pub labels: Option<&'a LabelImage>,
    /// Person detections in colour-image pixels: x0, y0, x1, y1.
    pub detections: &'a [[f32; 4]],
    /// This view's back-projected points in the world frame, labelled by the colour camera.
    pub points: &'a [LabelledPoint],
    /// Soft labels of the points (one per point), for `labels: soft`; empty: the points' hard
    /// labels count as certain.
    pub soft: &'a [crate::cloud::SoftPoint],
}

/// Something about one view worth telling the user (not an error: fusion went on).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewNote {
    pub camera_index: u8,
    pub message: String,
}

/// Counts of what fusion did (for reports and tests).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FusionStats {
    pub input_points: usize,
    pub body_points_in: usize,
    /// Body-labelled points in no box: relabelled background.
    pub outside_boxes: usize,
    /// Body-labelled points held by several boxes (resolved by the overlap rule).
    pub ambiguous: usize,
    /// Points removed by the statistical outlier filter (relabelled background).
    pub outlier_filtered: usize,
    /// Points of dropped persons (fewer than `min_person_points`, or no core: `min_core_points`).
    pub dropped_person_points: usize,
    /// Persons dropped so.
    pub dropped_persons: usize,
    /// Points their own colour camera did not see that took another view's label (label
    /// completion, `label_transfer_cell_m`).
    pub label_transferred: usize,
    /// Body points whose part soft label fusion changed (`labels: soft`).
    #[serde(default)]
    pub soft_relabelled: usize,
    /// Body points soft label fusion made outliers (`soft.background_wins`).
    #[serde(default)]
    pub soft_to_background: usize,
    pub body_points_out: usize,
    /// Milliseconds in Algorithm 1 (all views), box merging, point labelling, per-person outputs.
    pub boxes_ms: f64,
    pub merge_ms: f64,
    pub label_ms: f64,
    pub persons_ms: f64,
    /// Milliseconds in soft label fusion.
    #[serde(default)]
    pub soft_ms: f64,
}

/// Result of fusing one frame set.
#[derive(Clone, Debug, Default)]
pub struct FusionOutput {
    /// Per view (same order as the input): the single-view boxes of Algorithm 1.
    pub view_boxes: Vec<ViewBoxes>,
    /// The merged 3D box of each person (index = person id).
    pub boxes: Vec<PersonBox3>,
    /// The final label of every input point whose label changed or that belongs to a person
    /// (points not listed keep their input label and belong to nobody).
    pub assignments: Vec<PointAssignment>,
    /// One entry per person (id = index), in the same order as `boxes`.
    pub persons: Vec<PersonOutput>,
    pub notes: Vec<ViewNote>,
    pub stats: FusionStats,
}

impl FusionOutput {
    /// The fused full-resolution cloud: every view's points concatenated in input order, with the
    /// fused part and person labels applied.
    pub fn labelled_cloud(&self, views: &[ViewInput]) -> LabelledCloud {
        let mut offsets = Vec::with_capacity(views.len());
        let mut points = Vec::with_capacity(views.iter().map(|v| v.points.len()).sum());
        for v in views {
            offsets.push(points.len());
            points.extend(v.points.iter().map(|p| LabelledPoint { person: NO_PERSON, ..*p }));
        }
        for a in &self.assignments {
            if let Some(p) = offsets.get(a.view as usize).and_then(|o| points.get_mut(o + a.index as usize)) {
                p.part = a.part;
                p.person = a.person;
            }
        }
        LabelledCloud { points }
    }
}

/// Fuses one frame set of views (see the module docs): [`view_boxes`] on every view, then
/// [`fuse_with_view_boxes`]. `views` may be empty, hold views without labels or points, or see
/// nobody: the result is then empty with notes saying why.
pub fn fuse_views(views: &[ViewInput], cfg: &FuseConfig) -> Result<FusionOutput, FuseError> {
    cfg.validate()?;
    use rayon::prelude::*;
    if !cfg.mvr {
        return fuse_with_view_boxes(views, Vec::new(), cfg);
    }
    let t = std::time::Instant::now();
    let local: Vec<ViewBoxResult> = views.par_iter().map(|v| view_boxes(v, cfg)).collect();
    let boxes_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut out = fuse_with_view_boxes(views, local, cfg)?;
    out.stats.boxes_ms = boxes_ms;
    Ok(out)
}

/// Stage 1 of one view on its own (Algorithm 1): the view's single-view person boxes and the
/// notes they raised. Needs nothing from the other views, so it runs where the camera is (the
/// camera stage of [`crate::pipeline`]); the result is serialisable.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewBoxResult {
    pub boxes: ViewBoxes,
    pub notes: Vec<ViewNote>,
}

/// Algorithm 1 on one view (see [`ViewBoxResult`]). `cfg` must be validated.
pub fn view_boxes(view: &ViewInput, cfg: &FuseConfig) -> ViewBoxResult {
    let body = boxes::body_indices(view.points);
    let (boxes, notes) = boxes::single_view_boxes_indexed(view, &body, cfg);
    ViewBoxResult { boxes, notes }
}

/// Stages 2–4 (merging, point labels, persons) given each view's stage-1 result, in view order
/// (`view_boxes` is ignored without MVR). A view without a stage-1 result makes no boxes.
pub fn fuse_with_view_boxes(views: &[ViewInput], view_boxes: Vec<ViewBoxResult>, cfg: &FuseConfig) -> Result<FusionOutput, FuseError> {
    cfg.validate()?;
    let mut out = FusionOutput::default();
    out.stats.input_points = views.iter().map(|v| v.points.len()).sum();
    use rayon::prelude::*;
    if !cfg.mvr {
        out.stats.body_points_in = views.par_iter().map(|v| v.points.iter().filter(|p| p.part != 0).count()).sum();
        out.stats.body_points_out = out.stats.body_points_in;
        return Ok(out);
    }
    let ms = |t: std::time::Instant| t.elapsed().as_secs_f64() * 1e3;
    // The one full pass over each view's points: body points and points no colour camera saw.
    let transfer = cfg.label_transfer_cell_m > 0.0;
    let indices: Vec<(Vec<u32>, Vec<u32>)> = views
        .par_iter()
        .map(|v| {
            if transfer {
                boxes::body_and_unseen_indices(v.points)
            } else {
                (boxes::body_indices(v.points), Vec::new())
            }
        })
        .collect();
    let mut local = view_boxes.into_iter();
    let mut body_idx = Vec::with_capacity(views.len());
    let mut unseen_idx = Vec::with_capacity(views.len());
    for (v, (body, unseen)) in views.iter().zip(indices) {
        let r = local.next().unwrap_or_else(|| ViewBoxResult {
            boxes: ViewBoxes {
                camera_index: v.camera_index,
                ..Default::default()
            },
            notes: Vec::new(),
        });
        out.view_boxes.push(r.boxes);
        out.notes.extend(r.notes);
        out.stats.body_points_in += body.len();
        body_idx.push(body);
        unseen_idx.push(unseen);
    }
    // 2. Merge across views.
    let t = std::time::Instant::now();
    out.boxes = boxes::merge_boxes(&out.view_boxes, cfg);
    out.stats.merge_ms = ms(t);
    if out.boxes.is_empty() && out.stats.body_points_in > 0 {
        out.notes.push(ViewNote {
            camera_index: u8::MAX,
            message: format!(
                "no person box in any view: all {} body-labelled points are treated as outliers",
                out.stats.body_points_in
            ),
        });
    }
    // 3. Per-point person labels.
    let t = std::time::Instant::now();
    let labelled = label::label_points_indexed(views, &body_idx, &out.boxes, cfg);
    out.stats.label_ms = ms(t);
    out.stats.outside_boxes = labelled.outside;
    out.stats.ambiguous = labelled.ambiguous;
    let mut labelled = labelled;
    if cfg.labels == LabelFusion::Soft {
        let t = std::time::Instant::now();
        let s = soft::relabel_soft(views, &mut labelled.assignments, &out.boxes, cfg);
        out.stats.soft_relabelled = s.relabelled;
        out.stats.soft_to_background = s.to_background;
        out.stats.soft_ms = ms(t);
    }
    // 4. Per person: down-sample, filter, centroids, ellipsoids.
    let t = std::time::Instant::now();
    let unseen = if transfer {
        label::unseen_by_person(views, &unseen_idx, &out.boxes, cfg)
    } else {
        Vec::new()
    };
    let (persons, assignments, counts) = person::build_persons(views, &out.boxes, labelled.assignments, &unseen, cfg);
    out.stats.persons_ms = ms(t);
    out.stats.outlier_filtered = counts.filtered;
    out.stats.dropped_person_points = counts.dropped;
    out.stats.dropped_persons = counts.dropped_persons;
    out.stats.label_transferred = counts.transferred;
    out.stats.body_points_out = assignments.iter().filter(|a| a.person != NO_PERSON).count();
    out.boxes = persons.iter().map(|p| p.bbox.clone()).collect();
    out.persons = persons;
    out.assignments = assignments;
    Ok(out)
}

/// Mean of points (None when empty).
pub(crate) fn mean_point(points: impl Iterator<Item = Point3>) -> Option<Point3> {
    let mut s = Vector3::zeros();
    let mut n = 0usize;
    for p in points {
        s += p.coords;
        n += 1;
    }
    (n > 0).then(|| Point3::from(s / n as f64))
}
