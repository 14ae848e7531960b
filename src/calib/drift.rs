//! Calibration drift from the depth data itself: the static background that neighbouring
//! cameras both see is aligned pairwise (point-to-plane ICP, [`super::icp`]) under the rig's
//! poses; a pair whose clouds need a correction larger than the tolerance is misaligned, and the
//! camera in most misaligned pairs is the one most likely to have moved. Its correction comes
//! from aligning its cloud with all the other cameras' clouds together.
//!
//! With a reference (each camera's background captured when the rig was calibrated), every
//! camera is instead aligned with its own reference: the same viewpoint, so the whole view
//! overlaps and the move is measured directly ([`check_against_reference`]).
//!
//! Either way the estimate says how well the background fixes it ([`Observability`]): a floor
//! alone fixes height, roll and pitch but not a slide or a pan, and a move the background
//! cannot measure is reported as unobservable rather than as a number.

use super::icp::{align_point_to_plane, IcpOptions, IcpResult, Observability, SurfaceCloud, SurfaceIndex};
use super::rig::RgbdCamera;
use crate::geom::{Isometry3, Point3};

/// Settings of the drift check.
#[derive(Clone, Debug)]
pub struct DriftOptions {
    /// Points of camera b within this distance of camera a's cloud (under the rig) make the overlap, metres.
    pub overlap_m: f64,
    /// A pair needs this many overlapping points to be compared.
    pub min_overlap_points: usize,
    /// A pair whose clouds move more than this to align is misaligned, millimetres.
    pub tolerance_mm: f64,
    /// An overlap whose ICP conditioning is below this does not fix all six degrees of freedom
    /// (e.g. only a floor): reported, not used to name a camera.
    pub min_conditioning: f64,
    /// The pairwise alignments (steps along weakly constrained directions refused).
    pub icp: IcpOptions,
    /// The alignment that estimates a camera's move (jointly against the other cameras, or
    /// against its own reference background): only degenerate directions refused, so that it can follow a
    /// move that the overlap constrains only weakly; [`Observability`] says afterwards whether
    /// it could.
    pub correction_icp: IcpOptions,
    /// A move whose weakest direction's observability is below this is reported as unobservable.
    pub min_observability: f64,
}

impl Default for DriftOptions {
    fn default() -> Self {
        DriftOptions {
            overlap_m: 0.1,
            min_overlap_points: 300,
            tolerance_mm: 10.0,
            min_conditioning: 1e-4,
            icp: IcpOptions::default(),
            correction_icp: IcpOptions {
                max_iterations: 100,
                // Only numerically degenerate directions (e.g. exactly planar data) are refused.
                min_direction_ratio: 1e-6,
                ..IcpOptions::default()
            },
            min_observability: 2e-3,
        }
    }
}

/// One camera pair's alignment.
#[derive(Clone, Debug)]
pub struct PairDrift {
    pub a: String,
    pub b: String,
    pub overlap_points: usize,
    /// Mean displacement of b's overlapping points by the correction, millimetres.
    pub misalignment_mm: f64,
    /// Rotation of the correction, degrees.
    pub rotation_deg: f64,
    /// RMS point-to-plane distance after the correction, millimetres.
    pub residual_mm: f64,
    /// False when the overlap's geometry does not fix all six degrees of freedom.
    pub well_posed: bool,
    /// How well the overlap fixes the pair's relative motion; see [`Observability`].
    pub observability: Observability,
}

/// A camera's move as the check estimates it: its corrected pose against the rig's.
#[derive(Clone, Debug)]
pub struct MovedCamera {
    pub id: String,
    pub index: usize,
    /// Mean displacement of the camera's background points by the correction, millimetres.
    pub misalignment_mm: f64,
    /// Displacement of the camera centre from the rig's pose to the corrected one, millimetres.
    pub offset_mm: f64,
    /// Rotation between the rig's pose and the corrected one, degrees.
    pub rotation_deg: f64,
    /// RMS point-to-plane distance after the correction, millimetres.
    pub residual_mm: f64,
    /// The corrected pose of the camera's colour frame.
    pub world_from_color: Isometry3,
    /// How well the aligned background fixes the move; see [`Observability`].
    pub observability: Observability,
    /// False when the background leaves a direction of motion unmeasured (e.g. only floor):
    /// the offset above is then not the camera's move and must not be used.
    pub observable: bool,
}

impl MovedCamera {
    /// The least-constrained motion as text: what a move of 10 mm RMS along it looks like.
    pub fn weakest_motion(&self) -> String {
        let o = &self.observability;
        let t = o.weakest_translation * 1000.0;
        format!(
            "translation [{:.1}, {:.1}, {:.1}] mm with rotation {:.2}° ({:.1} % of it seen)",
            t.x,
            t.y,
            t.z,
            o.weakest_rotation.norm().to_degrees(),
            100.0 * o.weakest.sqrt()
        )
    }
}

/// What the check found.
#[derive(Clone, Debug)]
pub struct DriftReport {
    pub pairs: Vec<PairDrift>,
    /// Per camera (rig order): mean misalignment of its well-posed pairs, millimetres (NaN: none).
    pub camera_score_mm: Vec<f64>,
    /// None when every well-posed pair is within the tolerance.
    pub moved: Option<MovedCamera>,
}

/// Points of `b` within `gate` of `a`.
fn overlap(b: &SurfaceCloud, index_a: &SurfaceIndex, gate: f64) -> Vec<usize> {
    (0..b.len()).filter(|&i| index_a.nearest(&b.points[i]).1 <= gate).collect()
}

fn mean_displacement_mm(points: &[Point3], correction: &Isometry3) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    points.iter().map(|p| (correction * p - p).norm()).sum::<f64>() / points.len() as f64 * 1000.0
}

/// Aligns camera b's background onto camera a's; None when they do not overlap enough.
pub fn pair_drift(ids: (&str, &str), a: &SurfaceCloud, b: &SurfaceCloud, opts: &DriftOptions) -> Option<PairDrift> {
    let index_a = SurfaceIndex::new(a);
    let shared = overlap(b, &index_a, opts.overlap_m.max(opts.icp.initial_gate_m));
    let near = overlap(b, &index_a, opts.overlap_m);
    if near.len() < opts.min_overlap_points {
        return None;
    }
    let src = b.subset(&shared);
    let r = align_point_to_plane(&src, a, &index_a, &opts.icp)?;
    Some(PairDrift {
        a: ids.0.to_owned(),
        b: ids.1.to_owned(),
        overlap_points: near.len(),
        misalignment_mm: mean_displacement_mm(&src.points, &r.target_from_source),
        rotation_deg: r.target_from_source.rotation.angle().to_degrees(),
        residual_mm: r.rms_m * 1000.0,
        well_posed: r.conditioning >= opts.min_conditioning,
        observability: r.observability,
    })
}

/// The drift check over every camera pair. `clouds[i]` is camera i's static background in the
/// world frame under the rig's poses; `world_from_color[i]` the rig's pose of camera i.
pub fn check_drift(ids: &[String], world_from_color: &[Isometry3], clouds: &[SurfaceCloud], opts: &DriftOptions) -> DriftReport {
    let n = ids.len().min(clouds.len()).min(world_from_color.len());
    let mut pairs = Vec::new();
    let mut per_camera: Vec<Vec<f64>> = vec![Vec::new(); n];
    for a in 0..n {
        for b in a + 1..n {
            if let Some(p) = pair_drift((&ids[a], &ids[b]), &clouds[a], &clouds[b], opts) {
                if p.well_posed {
                    per_camera[a].push(p.misalignment_mm);
                    per_camera[b].push(p.misalignment_mm);
                }
                pairs.push(p);
            }
        }
    }
    let camera_score_mm: Vec<f64> = per_camera
        .iter()
        .map(|v| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        })
        .collect();
    let worst_pair = pairs.iter().filter(|p| p.well_posed).map(|p| p.misalignment_mm).fold(0.0, f64::max);
    let moved = if worst_pair > opts.tolerance_mm {
        let suspect = (0..n)
            .filter(|&c| camera_score_mm[c].is_finite())
            .max_by(|&x, &y| camera_score_mm[x].total_cmp(&camera_score_mm[y]));
        suspect.and_then(|c| correct_camera(c, &ids[c], &world_from_color[c], clouds, opts))
    } else {
        None
    };
    DriftReport {
        pairs,
        camera_score_mm,
        moved,
    }
}

/// Aligns camera `c`'s cloud with every other camera's cloud together: its corrected pose.
pub fn correct_camera(
    c: usize,
    id: &str,
    world_from_color: &Isometry3,
    clouds: &[SurfaceCloud],
    opts: &DriftOptions,
) -> Option<MovedCamera> {
    let mut others = SurfaceCloud::default();
    for (k, cl) in clouds.iter().enumerate() {
        if k != c {
            others.extend(cl);
        }
    }
    let index = SurfaceIndex::new(&others);
    let shared = overlap(&clouds[c], &index, opts.correction_icp.initial_gate_m);
    let src = clouds[c].subset(&shared);
    let r = align_point_to_plane(&src, &others, &index, &opts.correction_icp)?;
    // The correction moves the cloud in the world frame: world_true = correction * world_rig.
    let corrected = r.target_from_source * world_from_color;
    Some(moved_camera(id, c, world_from_color, corrected, &src, &r, opts))
}

/// The move from the rig's pose `world_from_color` to `corrected`, with the alignment that found it.
fn moved_camera(
    id: &str,
    index: usize,
    world_from_color: &Isometry3,
    corrected: Isometry3,
    aligned: &SurfaceCloud,
    r: &IcpResult,
    opts: &DriftOptions,
) -> MovedCamera {
    MovedCamera {
        id: id.to_owned(),
        index,
        misalignment_mm: mean_displacement_mm(&aligned.points, &r.target_from_source),
        // The translation of world_from_color is the camera centre in the world.
        offset_mm: (corrected.translation.vector - world_from_color.translation.vector).norm() * 1000.0,
        rotation_deg: (world_from_color.inverse() * corrected).rotation.angle().to_degrees(),
        residual_mm: r.rms_m * 1000.0,
        world_from_color: corrected,
        observability: r.observability,
        observable: r.observability.weakest >= opts.min_observability,
    }
}

/// One camera as the rig being checked has it and as it was when its reference was captured.
#[derive(Clone, Copy, Debug)]
pub struct ReferencedCamera<'a> {
    /// The camera in the rig being checked.
    pub camera: &'a RgbdCamera,
    /// The same camera in the rig of the reference recording (the rig at calibration time).
    pub at_reference: &'a RgbdCamera,
}

/// The drift check against a reference: each camera's current static background `now[i]`
/// aligned onto its own background `reference[i]` captured when the rig was calibrated, both in
/// the camera's depth frame. The same viewpoint sees the same walls and furniture, so the
/// overlap is the whole view and the move comes out in the camera's own frame; the reference
/// rig's pose puts it in the world. The alignment starts from where the checked rig puts the
/// camera, so a rig that already has the move (e.g. a refined one) shows none. Two alignments:
/// the one that refuses weakly constrained steps measures the misalignment (it does not slide
/// along a floor), the unrestricted one estimates the pose. One entry per camera (None: too
/// little overlap to align).
pub fn check_against_reference(
    cameras: &[ReferencedCamera],
    now: &[SurfaceCloud],
    reference: &[SurfaceCloud],
    opts: &DriftOptions,
) -> Vec<Option<MovedCamera>> {
    cameras
        .iter()
        .zip(now.iter().zip(reference))
        .enumerate()
        .map(|(i, (cam, (now, reference)))| camera_against_reference(i, cam, now, reference, opts))
        .collect()
}

fn camera_against_reference(
    index: usize,
    cam: &ReferencedCamera,
    now: &SurfaceCloud,
    reference: &SurfaceCloud,
    opts: &DriftOptions,
) -> Option<MovedCamera> {
    let world_from_ref_depth = cam.at_reference.world_from_depth();
    // The current background placed in the reference depth frame by the checked rig.
    let ref_from_rig = world_from_ref_depth.inverse() * cam.camera.world_from_depth();
    let placed = now.transformed(&ref_from_rig);
    let index_ref = SurfaceIndex::new(reference);
    let detect = align_point_to_plane(&placed, reference, &index_ref, &opts.icp)?;
    let r = align_point_to_plane(&placed, reference, &index_ref, &opts.correction_icp)?;
    let world_from_depth = world_from_ref_depth * r.target_from_source * ref_from_rig;
    let corrected = world_from_depth * cam.camera.color_from_depth.inverse();
    let mut m = moved_camera(&cam.camera.id, index, &cam.camera.world_from_color, corrected, &placed, &r, opts);
    m.misalignment_mm = mean_displacement_mm(&placed.points, &detect.target_from_source);
    Some(m)
}
