//! The evaluator of a run against a recording's ground truth: seed 003's segmentation metrics
//! (with and without multi-view refinement, and after the fit's label refinement), person
//! counts, assignment and centroid errors, identity switches of the tracks, and the body fit's
//! V2V / J2J / PA-MPJPE / completed-cloud errors. Fed one [`FrameResult`] and its
//! [`FrameTruth`] at a time; [`Evaluator::finish`] gives the [`Metrics`] (`metrics.json`) and
//! [`table`] their Markdown (`metrics.md`).

use crate::body::BodyModel;
use crate::cloud::NO_PERSON;
use crate::eval::seg::{match_persons, seg_metrics, true_centroids, CentroidErrors, Confusion, MeanStd, PersonCentroids, SegMetrics};
use crate::fit::FrameFit;
use crate::geom::Point3;
use crate::parts::{Part, NUM_PARTS};
use crate::pipeline::FrameResult;
use crate::recording::{GtFrame, Recording};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, HashSet};

#[derive(Serialize, Default)]
pub struct Metrics {
    pub recording: String,
    pub parser: String,
    pub detector: String,
    pub frames: usize,
    pub segmentation: Segmentation,
    pub persons: PersonsSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitMetrics>,
    pub timing: Timing,
    pub notes: Vec<String>,
}

/// Centroid error summary in metres.
#[derive(Serialize, Default)]
pub struct CentroidSummary {
    pub body: MeanStd,
    pub per_part: BTreeMap<String, MeanStd>,
}

#[derive(Serialize, Default)]
pub struct PersonsSummary {
    /// Persons in the ground truth, summed over the evaluated frames.
    #[serde(rename = "true")]
    pub true_: usize,
    /// Persons fusion found, summed over the evaluated frames.
    pub found: usize,
    /// Found persons matched to a true one (body centroids within 0.5 m).
    pub matched: usize,
    /// Persons with visible points in the ground truth.
    pub visible: usize,
    /// Frames where found == true.
    pub frames_exact: usize,
    /// Identity switches (CLEAR-MOT IDSW): a true person matched to a different track id than
    /// at its previous match.
    pub identity_switches: usize,
    /// Distinct track ids given to matched persons, and distinct true persons matched.
    pub tracks_matched: usize,
    pub true_persons_matched: usize,
    /// Of the truly-body points (ground-truth part and person), the fraction fusion gave to the
    /// found person matched to their true person (a person fusion missed or split counts
    /// wrong): how well overlapping people are told apart.
    pub assignment_recall: f64,
    /// Of the points fusion gave to a matched person, the fraction that truly belong to it.
    pub assignment_precision: f64,
    #[serde(skip)]
    assign_counts: [usize; 3],
    pub centroid_error_m: CentroidSummary,
}

#[derive(Serialize, Default)]
pub struct Segmentation {
    pub with_mvr: SegMetrics,
    pub without_mvr: SegMetrics,
    /// After the body-model fit: every fused body point relabelled from the fitted mesh (§3.6).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refined: Option<SegMetrics>,
    /// What the refinement did to the points the parser labelled as body, by their true class.
    pub mvr_effect: MvrEffect,
}

/// Points the parser labelled as body, split by truth (body / background) and by what MVR did.
#[derive(Serialize, Default)]
pub struct MvrEffect {
    pub true_body_kept: u64,
    pub true_body_removed: u64,
    pub true_background_kept: u64,
    pub true_background_removed: u64,
    /// Points the parser labelled background that are truly body (MVR cannot recover them).
    pub true_body_missed_by_parser: u64,
}

#[derive(Serialize, Default)]
pub struct Timing {
    pub fuse_ms_mean: f64,
    pub fuse_ms_max: f64,
    pub frame_ms_mean: f64,
}

/// Body-model fit against the ground-truth bodies (mean Euclidean errors, mm).
#[derive(Serialize, Default)]
pub struct FitMetrics {
    pub model: String,
    pub persons_fitted: usize,
    pub persons_failed: usize,
    /// Fitted persons matched to a ground-truth body (vertex centroids within 0.5 m).
    pub persons_matched: usize,
    v2v_mm_median: Option<f64>,
    v2v_mm_mean: Option<f64>,
    j2j_mm_median: Option<f64>,
    j2j_mm_mean: Option<f64>,
    pub pa_mpjpe_mm_median: Option<f64>,
    /// SegFit's reported metric (RMS of per-coordinate errors = RMS distance / √3), for comparison with its paper.
    segfit_v2v_rms_per_coordinate_mm_median: Option<f64>,
    /// Seed 002: completed cloud (5000 points sampled on the fitted surface) vs the true body's vertices.
    completed_p2v_mm_median: Option<f64>,
    completed_v2p_mm_median: Option<f64>,
    completed_chamfer_m2_median: Option<f64>,
    pub fit_ms_median: Option<f64>,
    pub fit_cpu_ms_median: Option<f64>,
    /// V2V of every matched fit (mm), in frame order: the medians above hide how many fits fail.
    pub v2v_mm_per_fit: Vec<f64>,
    /// Per matched fit (same order), the three parts with the largest mean vertex error, as
    /// "part:mm": says whether a bad fit is one limb, a side swap or the whole body.
    pub worst_parts_per_fit: Vec<String>,
    pub notes: Vec<String>,
}

pub fn table(m: &Metrics) -> String {
    let mut s = String::new();
    let f = |x: f64| format!("{x:6.2}");
    s.push_str(&format!(
        "# bodyfuse eval: {} — parser {}, detector {}, {} frame(s)\n\n",
        m.recording, m.parser, m.detector, m.frames
    ));
    s.push_str("Binary view (seed 003 Table II):\n\n| MVR | Body | Bkgd | GA | AP | F1 | mIoU |\n|---|---|---|---|---|---|---|\n");
    for (name, x) in [("yes", &m.segmentation.with_mvr), ("no", &m.segmentation.without_mvr)] {
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} |\n",
            f(x.body_iou),
            f(x.background_iou),
            f(x.binary.global_accuracy),
            f(x.binary.average_precision),
            f(x.binary.f1),
            f(x.binary.miou)
        ));
    }
    s.push_str("\nPascal-Person-Part classes (seed 003 Table III), IoU %:\n\n| MVR | head | torso | upper arms | lower arms | upper legs | lower legs | bkgd | GA | AP | F1 | mIoU |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (name, x) in [("yes", &m.segmentation.with_mvr), ("no", &m.segmentation.without_mvr)] {
        let g = |k: &str| x.pascal.per_class_iou.get(k).map(|v| f(*v)).unwrap_or_else(|| "   -  ".into());
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            g("head"),
            g("torso"),
            g("upper_arms"),
            g("lower_arms"),
            g("upper_legs"),
            g("lower_legs"),
            g("background"),
            f(x.pascal.global_accuracy),
            f(x.pascal.average_precision),
            f(x.pascal.f1),
            f(x.pascal.miou)
        ));
    }
    s.push_str("\nCanonical parts (with left/right), IoU % with MVR / without:\n\n| part | MVR | no MVR |\n|---|---|---|\n");
    for p in Part::ALL {
        let a = m.segmentation.with_mvr.per_class_iou.get(p.name());
        let b = m.segmentation.without_mvr.per_class_iou.get(p.name());
        if a.is_some() || b.is_some() {
            s.push_str(&format!(
                "| {} | {} | {} |\n",
                p.name(),
                a.map(|v| f(*v)).unwrap_or_default(),
                b.map(|v| f(*v)).unwrap_or_default()
            ));
        }
    }
    s.push_str(&format!(
        "\ncanonical mIoU {:.2} (MVR) vs {:.2}; GA {:.2} vs {:.2}; AP {:.2} vs {:.2}; F1 {:.2} vs {:.2}\n",
        m.segmentation.with_mvr.miou,
        m.segmentation.without_mvr.miou,
        m.segmentation.with_mvr.global_accuracy,
        m.segmentation.without_mvr.global_accuracy,
        m.segmentation.with_mvr.average_precision,
        m.segmentation.without_mvr.average_precision,
        m.segmentation.with_mvr.f1,
        m.segmentation.without_mvr.f1
    ));
    let p = &m.persons;
    s.push_str(&format!(
        "\nPersons: {} found / {} true ({} visible), {} matched; frames with the right count: {}/{}; body points given to the right person {:.1} % (precision {:.1} %)\n",
        p.found,
        p.true_,
        p.visible,
        p.matched,
        p.frames_exact,
        m.frames,
        100.0 * p.assignment_recall,
        100.0 * p.assignment_precision
    ));
    s.push_str(&format!(
        "\nTracking: {} identity switch(es); {} track(s) for {} true person(s)\n",
        p.identity_switches, p.tracks_matched, p.true_persons_matched
    ));
    s.push_str("\nCentroid error (m), matched persons (seed 003 Table IV analogue; 3D distance to the centroid of the true visible points):\n\n| centroid | mean | std | n |\n|---|---|---|---|\n");
    s.push_str(&format!(
        "| body | {:.3} | {:.3} | {} |\n",
        p.centroid_error_m.body.mean, p.centroid_error_m.body.std, p.centroid_error_m.body.n
    ));
    for part in Part::body() {
        if let Some(e) = p.centroid_error_m.per_part.get(part.name()) {
            s.push_str(&format!("| {} | {:.3} | {:.3} | {} |\n", part.name(), e.mean, e.std, e.n));
        }
    }
    if let Some(r) = &m.segmentation.refined {
        s.push_str(&format!(
            "\nAfter the body-model fit (labels refined from the fitted mesh): canonical mIoU {:.2} (vs {:.2} with MVR), Body IoU {:.2}, Pascal mIoU {:.2}, limb points on the wrong side {:.1} % (vs {:.1} %)\n",
            r.miou, m.segmentation.with_mvr.miou, r.body_iou, r.pascal.miou, r.side_swapped_percent, m.segmentation.with_mvr.side_swapped_percent
        ));
    }
    if let Some(fm) = &m.fit {
        let o = |x: Option<f64>| x.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into());
        s.push_str(&format!(
            "\nBody fit ({}): {} fitted, {} failed, {} matched to ground truth\n\n| V2V median | V2V mean | J2J median | J2J mean | PA-MPJPE median | SegFit-metric V2V | completed p2v / v2p | fit ms median (CPU) |\n|---|---|---|---|---|---|---|---|\n| {} | {} | {} | {} | {} | {} | {} / {} | {} ({}) |\n",
            fm.model,
            fm.persons_fitted,
            fm.persons_failed,
            fm.persons_matched,
            o(fm.v2v_mm_median),
            o(fm.v2v_mm_mean),
            o(fm.j2j_mm_median),
            o(fm.j2j_mm_mean),
            o(fm.pa_mpjpe_mm_median),
            o(fm.segfit_v2v_rms_per_coordinate_mm_median),
            o(fm.completed_p2v_mm_median),
            o(fm.completed_v2p_mm_median),
            o(fm.fit_ms_median),
            o(fm.fit_cpu_ms_median)
        ));
    }
    s.push_str(&format!(
        "\nFusion time per frame: mean {:.2} ms, max {:.2} ms (whole frame job {:.0} ms)\n",
        m.timing.fuse_ms_mean, m.timing.fuse_ms_max, m.timing.frame_ms_mean
    ));
    s
}

/// The ground truth of one frame set: per point of the frame result (view order), its true
/// (part, person), where known; and the true bodies.
pub struct FrameTruth {
    pub points: Vec<Option<(u8, u16)>>,
    pub bodies: Result<GtFrame, String>,
    pub notes: Vec<String>,
}

impl FrameTruth {
    /// Reads the truth of `r`'s points (through each point's depth pixel) from the recording.
    pub fn from_recording(rec: &Recording, r: &FrameResult) -> FrameTruth {
        let frame = r.report.frame;
        let mut notes = Vec::new();
        let mut out = Vec::with_capacity(r.views.iter().map(|v| v.points.len()).sum());
        for v in &r.views {
            let gt = rec
                .gt_depth_parts(v.camera_index, v.frame_index)
                .and_then(|p| rec.gt_depth_instances(v.camera_index, v.frame_index).map(|i| (p, i)));
            match gt {
                Ok((parts, inst)) => {
                    for &px in &v.depth_pixels {
                        let (part, k) = (parts.data.get(px as usize).copied(), inst.data.get(px as usize).copied());
                        out.push(match (part, k) {
                            (Some(p), Some(k)) => Some((
                                if (p as usize) < NUM_PARTS { p } else { 0 },
                                if k == 0 { NO_PERSON } else { k as u16 - 1 },
                            )),
                            _ => None,
                        });
                    }
                }
                Err(e) => {
                    notes.push(format!(
                        "frame {frame} camera {}: no ground-truth depth labels ({e}); its points are not evaluated",
                        v.camera_index
                    ));
                    out.extend(std::iter::repeat_n(None, v.points.len()));
                }
            }
        }
        FrameTruth {
            points: out,
            bodies: rec.gt_bodies(frame).map_err(|e| e.to_string()),
            notes,
        }
    }
}

#[derive(Default)]
struct FitAccumulator {
    v2v: Vec<f64>,
    j2j: Vec<f64>,
    pa: Vec<f64>,
    segfit: Vec<f64>,
    p2v: Vec<f64>,
    v2p: Vec<f64>,
    chamfer: Vec<f64>,
    ms: Vec<f64>,
    cpu_ms: Vec<f64>,
}

/// Accumulates the metrics of a run, frame by frame.
pub struct Evaluator<'m> {
    model: Option<&'m BodyModel>,
    m: Metrics,
    with: Confusion,
    without: Confusion,
    refined: Confusion,
    fit_acc: FitAccumulator,
    fit_m: FitMetrics,
    cerr: CentroidErrors,
    fuse_sum: f64,
    frame_sum: f64,
    /// True person → the track id it was last matched to.
    last_track: HashMap<u16, u16>,
    tracks_seen: HashSet<u16>,
    truths_seen: HashSet<u16>,
}

impl<'m> Evaluator<'m> {
    /// `model`: the body model the fits are of (None: the fit did not run).
    pub fn new(recording: &str, parser: &str, detector: &str, model: Option<(&'m BodyModel, String)>) -> Evaluator<'m> {
        Evaluator {
            fit_m: FitMetrics {
                model: model.as_ref().map(|m| m.1.clone()).unwrap_or_default(),
                ..Default::default()
            },
            model: model.map(|m| m.0),
            m: Metrics {
                recording: recording.to_owned(),
                parser: parser.to_owned(),
                detector: detector.to_owned(),
                ..Default::default()
            },
            with: Confusion::new(NUM_PARTS),
            without: Confusion::new(NUM_PARTS),
            refined: Confusion::new(NUM_PARTS),
            fit_acc: FitAccumulator::default(),
            cerr: CentroidErrors::default(),
            fuse_sum: 0.0,
            frame_sum: 0.0,
            last_track: HashMap::new(),
            tracks_seen: HashSet::new(),
            truths_seen: HashSet::new(),
        }
    }

    /// Adds one frame set.
    pub fn add(&mut self, r: &FrameResult, truth: &FrameTruth) {
        let i = r.report.frame;
        self.m.frames += 1;
        self.m.notes.extend(truth.notes.iter().cloned());
        self.fuse_sum += r.report.times.fuse_ms;
        self.frame_sum += r.report.times.total_ms;
        self.m.timing.fuse_ms_max = self.m.timing.fuse_ms_max.max(r.report.times.fuse_ms);
        if let Some(fits) = &r.fits {
            for (_, res) in &fits.persons {
                match res {
                    Ok(_) => self.fit_m.persons_fitted += 1,
                    Err(e) => {
                        self.fit_m.persons_failed += 1;
                        self.fit_m.notes.push(format!("frame {i}: {e}"));
                    }
                }
            }
            match (&truth.bodies, self.model) {
                (Ok(gt), Some(model)) => score_fits(model, fits, gt, &mut self.fit_acc, &mut self.fit_m),
                (Err(e), _) => self.fit_m.notes.push(format!("frame {i}: no ground-truth bodies ({e})")),
                _ => {}
            }
        }
        let (pts, tl) = self.add_segmentation(r, truth);
        self.add_persons(r, truth, &pts, &tl);
    }

    /// Confusions with / without MVR / refined; returns the evaluated points and their truth.
    fn add_segmentation(&mut self, r: &FrameResult, truth: &FrameTruth) -> (Vec<[f32; 3]>, Vec<(u8, u16)>) {
        let raw = r.raw_cloud();
        let refined = r.refined.as_ref().map(|c| &c.points);
        let mut pts = Vec::new();
        let mut tl = Vec::new();
        for (pi, ((f, w), t)) in r.cloud.points.iter().zip(&raw.points).zip(&truth.points).enumerate() {
            let Some(t) = t else { continue };
            self.with.add(t.0, f.part);
            self.without.add(t.0, w.part);
            if let Some(rp) = refined.and_then(|c| c.get(pi)) {
                self.refined.add(t.0, rp.part);
            }
            let e = &mut self.m.segmentation.mvr_effect;
            match (w.part != 0, t.0 != 0, f.part != 0) {
                (true, true, true) => e.true_body_kept += 1,
                (true, true, false) => e.true_body_removed += 1,
                (true, false, true) => e.true_background_kept += 1,
                (true, false, false) => e.true_background_removed += 1,
                (false, true, _) => e.true_body_missed_by_parser += 1,
                _ => {}
            }
            pts.push(f.p_world);
            tl.push(*t);
        }
        (pts, tl)
    }

    /// Person counts, assignment, centroid errors and identity switches.
    fn add_persons(&mut self, r: &FrameResult, truth: &FrameTruth, pts: &[[f32; 3]], tl: &[(u8, u16)]) {
        let tc = true_centroids(pts, tl, 20);
        let persons = &r.fusion.persons;
        let n_true = match &truth.bodies {
            Ok(g) => g.persons.len(),
            Err(_) => tc.len(),
        };
        let p = &mut self.m.persons;
        p.true_ += n_true;
        p.visible += tc.len();
        p.found += persons.len();
        if persons.len() == n_true {
            p.frames_exact += 1;
        }
        let found: Vec<PersonCentroids> = persons
            .iter()
            .map(|p| PersonCentroids {
                body: p.centroid,
                parts: p.centroids.iter().map(|c| (c.part, c.p_world)).collect(),
            })
            .collect();
        let matches = match_persons(&found.iter().map(|f| f.body).collect::<Vec<_>>(), &tc, 0.5);
        p.matched += matches.len();
        for &(fi, k) in &matches {
            let track = persons[fi].id;
            if let Some(prev) = self.last_track.insert(k, track) {
                if prev != track {
                    p.identity_switches += 1;
                }
            }
            self.tracks_seen.insert(track);
            self.truths_seen.insert(k);
        }
        // Person assignment: (true body points, of them given to their matched person, points
        // given to a matched person).
        let person_of_true: HashMap<u16, u16> = matches.iter().map(|&(fi, k)| (k, persons[fi].id)).collect();
        let matched_found: HashSet<u16> = matches.iter().map(|&(fi, _)| persons[fi].id).collect();
        let c = &mut p.assign_counts;
        for (f, t) in r.cloud.points.iter().zip(&truth.points) {
            let Some((part, person)) = t else { continue };
            if *part != 0 && *person != NO_PERSON {
                c[0] += 1;
                if person_of_true.get(person) == Some(&f.person) {
                    c[1] += 1;
                }
            }
            if matched_found.contains(&f.person) {
                c[2] += 1;
            }
        }
        for (fi, k) in matches {
            self.cerr.add(&found[fi], &tc[&k]);
        }
    }

    /// The metrics of every frame added.
    pub fn finish(mut self) -> Metrics {
        let n = self.m.frames.max(1) as f64;
        self.m.timing.fuse_ms_mean = self.fuse_sum / n;
        self.m.timing.frame_ms_mean = self.frame_sum / n;
        self.m.segmentation.with_mvr = seg_metrics(&self.with);
        self.m.segmentation.without_mvr = seg_metrics(&self.without);
        if self.model.is_some() {
            self.m.segmentation.refined = Some(seg_metrics(&self.refined));
            let med = |v: &[f64]| crate::eval::body::median(v);
            let (a, f) = (&self.fit_acc, &mut self.fit_m);
            f.v2v_mm_median = med(&a.v2v);
            f.v2v_mm_mean = mean_of(&a.v2v);
            f.v2v_mm_per_fit = a.v2v.iter().map(|v| (v * 10.0).round() / 10.0).collect();
            f.j2j_mm_median = med(&a.j2j);
            f.j2j_mm_mean = mean_of(&a.j2j);
            f.pa_mpjpe_mm_median = med(&a.pa);
            f.segfit_v2v_rms_per_coordinate_mm_median = med(&a.segfit);
            f.completed_p2v_mm_median = med(&a.p2v);
            f.completed_v2p_mm_median = med(&a.v2p);
            f.completed_chamfer_m2_median = med(&a.chamfer);
            f.fit_ms_median = med(&a.ms);
            f.fit_cpu_ms_median = med(&a.cpu_ms);
            self.m.fit = Some(std::mem::take(&mut self.fit_m));
        }
        let p = &mut self.m.persons;
        let c = p.assign_counts;
        p.assignment_recall = c[1] as f64 / c[0].max(1) as f64;
        p.assignment_precision = c[1] as f64 / c[2].max(1) as f64;
        p.tracks_matched = self.tracks_seen.len();
        p.true_persons_matched = self.truths_seen.len();
        let (per_part, body) = self.cerr.summary();
        p.centroid_error_m = CentroidSummary { body, per_part };
        self.m
    }
}

fn mean_of(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn vertex_centroid(v: &[Point3]) -> Point3 {
    crate::fuse::mean_point(v.iter().copied()).unwrap_or_else(Point3::origin)
}

/// The `n` parts with the largest mean vertex error of `est` against `gt`, as "part:mm" joined by
/// spaces (largest first).
fn worst_parts(model: &BodyModel, est: &[Point3], gt: &[Point3], n: usize) -> String {
    let mut sum = [0.0f64; crate::parts::NUM_PARTS];
    let mut count = [0usize; crate::parts::NUM_PARTS];
    for ((a, b), part) in est.iter().zip(gt).zip(model.vertex_parts()) {
        sum[*part as usize] += (a - b).norm();
        count[*part as usize] += 1;
    }
    let mut by_part: Vec<(f64, crate::parts::Part)> = crate::parts::Part::ALL
        .iter()
        .filter(|p| count[**p as usize] > 0)
        .map(|p| (1e3 * sum[*p as usize] / count[*p as usize] as f64, *p))
        .collect();
    by_part.sort_by(|a, b| b.0.total_cmp(&a.0));
    by_part
        .iter()
        .take(n)
        .map(|(e, p)| format!("{}:{e:.0}", p.name()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Compares one frame's fits with the ground-truth bodies and accumulates the errors.
fn score_fits(model: &BodyModel, fits: &FrameFit, gt: &GtFrame, acc: &mut FitAccumulator, m: &mut FitMetrics) {
    use crate::eval::body::{cloud_distances, j2j_mm, pa_mpjpe_mm, segfit_rms_per_coordinate_mm, v2v_mm};
    let body_joints = crate::fit::body_joint_indices(model);
    let truth: Vec<(Point3, &Vec<Point3>, Option<&Vec<Point3>>)> = gt
        .persons
        .iter()
        .filter_map(|p| p.vertices.as_ref().map(|v| (vertex_centroid(v), v, p.npz_joints.as_ref())))
        .collect();
    let mut used = vec![false; truth.len()];
    for (k, r) in &fits.persons {
        let f = match r {
            Ok(f) => f,
            Err(_) => continue,
        };
        acc.ms.push(f.report.time_ms);
        if let Some(c) = f.report.cpu_ms {
            acc.cpu_ms.push(c);
        }
        let c = vertex_centroid(&f.output.vertices);
        let best = truth
            .iter()
            .enumerate()
            .filter(|(j, _)| !used[*j])
            .map(|(j, t)| (j, (t.0 - c).norm()))
            .filter(|(_, d)| *d < 0.5)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let Some((j, _)) = best else {
            m.notes
                .push(format!("frame {}: fitted person {k} matches no ground-truth body", gt.frame));
            continue;
        };
        used[j] = true;
        let (_, gv, gj) = truth[j];
        match v2v_mm(&f.output.vertices, gv) {
            Ok(e) => {
                m.persons_matched += 1;
                acc.v2v.push(e);
                m.worst_parts_per_fit.push(worst_parts(model, &f.output.vertices, gv, 3));
                if let Ok(e) = segfit_rms_per_coordinate_mm(&f.output.vertices, gv) {
                    acc.segfit.push(e);
                }
            }
            Err(e) => {
                m.notes.push(format!(
                    "frame {}: person {k}: V2V not computed ({e}); is the ground truth from another body model?",
                    gt.frame
                ));
                continue;
            }
        }
        if let Some(gj) = gj {
            if let Ok(e) = j2j_mm(&f.output.joints, gj, Some(&body_joints)) {
                acc.j2j.push(e);
            }
            let est: Vec<Point3> = body_joints.iter().filter_map(|&i| f.output.joints.get(i).copied()).collect();
            let tru: Vec<Point3> = body_joints.iter().filter_map(|&i| gj.get(i).copied()).collect();
            if let Ok(e) = pa_mpjpe_mm(&est, &tru) {
                acc.pa.push(e);
            }
        }
        let samples = crate::fit::sample::sample_surface(&f.output.vertices, model.faces(), model.vertex_parts(), 5000, *k as u64);
        let pts: Vec<Point3> = samples.iter().map(|s| s.p).collect();
        if let Ok(d) = cloud_distances(&pts, gv) {
            acc.p2v.push(d.p2v_mean_mm);
            acc.v2p.push(d.v2p_mean_mm);
            acc.chamfer.push(d.chamfer_m2);
        }
    }
}
