//! `bodyfuse run` (the per-frame job on a recording: fused clouds, per-person outputs, a report,
//! an .rrd) and `bodyfuse eval` (seed 003's metrics against a recording's ground truth, with and
//! without the multi-view refinement).

use crate::body::{BodyModel, BodyParams};
use crate::calib::RgbdCamera;
use crate::cloud::NO_PERSON;
use crate::eval::seg::{match_persons, seg_metrics, true_centroids, CentroidErrors, Confusion, MeanStd, PersonCentroids, SegMetrics};
use crate::fit::{FitConfig, FrameFit, PersonInput};
use crate::geom::Point3;
use crate::parse::{open_detector, open_parser, Parser as PartParser, ParserChoice, RuntimeConfig, SpecDetector};
use crate::parts::{Part, NUM_PARTS};
use crate::pipeline::{process_frame, DetectorSource, FrameReport, FrameResult, PipelineConfig};
use crate::recording::Recording;
use crate::viz::{person_colour, CloudColour, Viz, VizEllipsoid};
use anyhow::{bail, Context};
use clap::Args;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Options shared by `run` and `eval`.
#[derive(Args, Debug, Clone)]
pub struct JobArgs {
    /// The recording folder (bodyfuse layout or a Panoptic Kinoptic extract).
    pub recording: PathBuf,
    /// Output folder (default: out/<recording name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Pipeline config YAML (see examples/run.yaml); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Part parser: `bodypix` (default), `masks` (the recording's masks/ or ground-truth parts),
    /// or a parser spec YAML.
    #[arg(long, default_value = "bodypix")]
    pub parser: String,
    /// Person detector: `yolox` (default), `gt` (boxes of the ground-truth instance masks;
    /// the default with `--parser masks` on a recording with ground truth), or a detector spec YAML.
    #[arg(long)]
    pub detector: Option<String>,
    /// Frames: `all` (default), `N`, `A..B` (B excluded), `A..=B`, or a list `a,b,c`.
    #[arg(long, default_value = "all")]
    pub frames: String,
    /// Path of libonnxruntime (else ORT_DYLIB_PATH, then the repository's .ort/).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
    /// Body model for the per-person fit (SMPL-X-layout .npz; default: the shipped Anny model,
    /// or $BODYFUSE_MODEL).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fitter config YAML (fields of `fit::FitConfig`); defaults otherwise.
    #[arg(long)]
    pub fit_config: Option<PathBuf>,
    /// Skip the body-model fit (fusion only).
    #[arg(long)]
    pub no_fit: bool,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub job: JobArgs,
    /// Do not write the .rrd recording.
    #[arg(long)]
    pub no_rrd: bool,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub job: JobArgs,
}

/// Parses a frame selection against `n` frames.
pub fn parse_frames(spec: &str, n: usize) -> anyhow::Result<Vec<usize>> {
    let s = spec.trim();
    let num = |t: &str| {
        t.trim()
            .parse::<usize>()
            .with_context(|| format!("--frames: '{t}' is not a frame index"))
    };
    let v: Vec<usize> = if s == "all" {
        (0..n).collect()
    } else if let Some((a, b)) = s.split_once("..=") {
        (num(a)?..=num(b)?).collect()
    } else if let Some((a, b)) = s.split_once("..") {
        let a = if a.trim().is_empty() { 0 } else { num(a)? };
        let b = if b.trim().is_empty() { n } else { num(b)? };
        (a..b).collect()
    } else {
        s.split(',').map(num).collect::<Result<_, _>>()?
    };
    if let Some(bad) = v.iter().find(|&&f| f >= n) {
        bail!("--frames: frame {bad} is past the recording's last frame ({} frames)", n);
    }
    Ok(v)
}

struct Job {
    rec: Recording,
    cfg: PipelineConfig,
    parser: Box<dyn PartParser>,
    parser_name: String,
    detector_model: Option<SpecDetector>,
    detector_name: String,
    frames: Vec<usize>,
    out: PathBuf,
    fit: Option<FitStage>,
}

/// The body-model fit stage of a job: the model and the validated fitter config.
struct FitStage {
    model: BodyModel,
    /// The model file, for reports.
    model_name: String,
    cfg: FitConfig,
}

impl FitStage {
    fn open(a: &JobArgs) -> anyhow::Result<Option<FitStage>> {
        if a.no_fit {
            return Ok(None);
        }
        let (model, model_name) = match &a.model {
            Some(p) => (
                BodyModel::load_npz(p).with_context(|| format!("loading body model {}", p.display()))?,
                p.display().to_string(),
            ),
            None => (
                BodyModel::load_default().context("loading the default body model (models/anny/anny.npz; pass --model)")?,
                crate::body::default_model_path().display().to_string(),
            ),
        };
        let cfg = match &a.fit_config {
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("reading fit config {}", p.display()))?;
                let c: FitConfig = serde_norway::from_str(&text).with_context(|| format!("fit config {}", p.display()))?;
                c
            }
            None => FitConfig::default(),
        };
        cfg.validate().context("fit config")?;
        Ok(Some(FitStage { model, model_name, cfg }))
    }

    /// Fits every fused person of a frame (in parallel), warm-started from the previous frame's
    /// fit of the nearest person (body centroid within 0.3 m); prints the fits and replaces
    /// `previous` with this frame's for the next call.
    /// The fitter's per-model state, built once per job.
    fn fitter(&self) -> anyhow::Result<crate::fit::Fitter<'_>> {
        super::fitter_with_prior(&self.model, &self.cfg)
    }

    fn fit(
        &self,
        fitter: &crate::fit::Fitter,
        persons: &[crate::fuse::PersonOutput],
        previous: &mut Vec<(Point3, BodyParams)>,
    ) -> anyhow::Result<FrameFit> {
        let inputs: Vec<PersonInput> = persons
            .iter()
            .map(|p| PersonInput {
                person: p.id,
                points: p.cloud.points.clone(),
                warm_start: previous
                    .iter()
                    .map(|(c, params)| ((c - p.centroid).norm(), params))
                    .filter(|(d, _)| *d < 0.3)
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, params)| params.clone()),
            })
            .collect();
        let fits = crate::fit::fit_frame_with(fitter, &inputs);
        print_fits(&fits);
        *previous = warm_starts(persons, &fits);
        Ok(fits)
    }
}

/// Fitted persons of a frame: the fused person's body centroid and its fitted parameters.
fn warm_starts(persons: &[crate::fuse::PersonOutput], fits: &FrameFit) -> Vec<(Point3, BodyParams)> {
    persons
        .iter()
        .zip(&fits.persons)
        .filter_map(|(p, (_, r))| r.as_ref().ok().map(|f| (p.centroid, f.params.clone())))
        .collect()
}

/// A limb claim as a run-report note.
fn claim_note(c: &crate::fit::LimbClaim) -> String {
    format!("fit: {c}")
}

fn print_fits(fits: &FrameFit) {
    for c in &fits.claims {
        println!("    {}", claim_note(c));
    }
    for (k, r) in &fits.persons {
        match r {
            Ok(f) => println!(
                "    fit person {k}: residual median {:.1} mm (rms {:.1} mm), {} iterations, {:.0} ms{}",
                f.report.residual_median_m * 1e3,
                f.report.residual_rms_m * 1e3,
                f.report.iterations,
                f.report.time_ms,
                if f.report.warm_started { " (warm start)" } else { "" }
            ),
            Err(e) => println!("    fit person {k} failed: {e}"),
        }
    }
}

impl Job {
    fn open(a: &JobArgs) -> anyhow::Result<Job> {
        let rec = Recording::open(&a.recording).with_context(|| format!("opening recording {}", a.recording.display()))?;
        let cfg = match &a.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("reading config {}", p.display()))?;
                PipelineConfig::from_yaml_str(&text).with_context(|| format!("config {}", p.display()))?
            }
            None => PipelineConfig::default(),
        };
        cfg.validate()?;
        let runtime = RuntimeConfig {
            ort_library: a.ort_library.clone(),
            ..Default::default()
        };
        let choice: ParserChoice = a.parser.parse().unwrap_or(ParserChoice::BodyPix);
        let parser = open_parser(&choice, &runtime).with_context(|| format!("opening parser '{}'", a.parser))?;
        let det = a.detector.clone().unwrap_or_else(|| {
            if choice == ParserChoice::Masks && rec.has_ground_truth() {
                "gt".into()
            } else {
                "yolox".into()
            }
        });
        let detector_model = match det.as_str() {
            "gt" => {
                if !rec.has_ground_truth() {
                    bail!("--detector gt needs a recording with ground_truth/");
                }
                None
            }
            "yolox" => Some(open_detector(None, &runtime).context("opening the YOLOX detector")?),
            p => Some(open_detector(Some(Path::new(p)), &runtime).with_context(|| format!("opening detector spec {p}"))?),
        };
        let frames = parse_frames(&a.frames, rec.num_frames())?;
        let out = a.out.clone().unwrap_or_else(|| {
            PathBuf::from("out").join(
                a.recording
                    .file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "recording".into()),
            )
        });
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let fit = FitStage::open(a)?;
        Ok(Job {
            fit,
            rec,
            cfg,
            parser_name: a.parser.clone(),
            parser,
            detector_model,
            detector_name: det,
            frames,
            out,
        })
    }

    fn detector(&self) -> DetectorSource<'_> {
        match &self.detector_model {
            Some(d) => DetectorSource::Model(d),
            None => DetectorSource::GroundTruth,
        }
    }

    fn frame(&self, i: usize) -> anyhow::Result<FrameResult> {
        let fs = self.rec.frame(i).with_context(|| format!("reading frame {i}"))?;
        Ok(process_frame(
            &self.rec,
            fs,
            self.parser.as_ref(),
            &self.detector(),
            &self.cfg,
            &[],
        )?)
    }

    fn rig(&self) -> &[RgbdCamera] {
        &self.rec.rig().cameras
    }
}

fn print_report(r: &FrameReport) {
    println!(
        "frame {:>6}: {} person(s), {} body points → {} kept ({} outside boxes, {} in overlaps, {} filtered, {} labelled from other views); parse {:.0} ms, back-project {:.1} ms, fuse {:.1} ms (boxes {:.1}, merge {:.2}, label {:.1}, persons {:.1})",
        r.frame,
        r.persons,
        r.fusion.body_points_in,
        r.fusion.body_points_out,
        r.fusion.outside_boxes,
        r.fusion.ambiguous,
        r.fusion.outlier_filtered,
        r.fusion.label_transferred,
        r.times.parse_ms,
        r.times.backproject_ms,
        r.times.fuse_ms,
        r.fusion.boxes_ms,
        r.fusion.merge_ms,
        r.fusion.label_ms,
        r.fusion.persons_ms
    );
    for c in &r.cameras {
        for n in &c.notes {
            println!("    camera {} ({}): {n}", c.camera_index, c.camera_id);
        }
    }
    for n in &r.notes {
        println!("    {n}");
    }
}

#[derive(Serialize)]
struct PersonsFile<'a> {
    frame: usize,
    persons: &'a [crate::fuse::PersonOutput],
}

/// `bodyfuse run`.
pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let job = Job::open(&a.job)?;
    let frames_dir = job.out.join("frames");
    std::fs::create_dir_all(&frames_dir).with_context(|| format!("creating {}", frames_dir.display()))?;
    println!(
        "{}: {} camera(s), {} frame(s) selected; parser {}, detector {}; output {}",
        job.rec.root().display(),
        job.rig().len(),
        job.frames.len(),
        job.parser_name,
        job.detector_name,
        job.out.display()
    );
    let rrd = job.out.join("bodyfuse.rrd");
    let viz = if a.no_rrd {
        None
    } else {
        let v = Viz::to_file("bodyfuse", &rrd).with_context(|| format!("opening {}", rrd.display()))?;
        v.log_rig(job.rec.rig())?;
        Some(v)
    };
    let mut reports = Vec::new();
    let mut previous: Vec<(Point3, BodyParams)> = Vec::new();
    let fitter = job.fit.as_ref().map(|s| s.fitter()).transpose()?;
    for &i in &job.frames {
        let mut r = job.frame(i)?;
        print_report(&r.report);
        let full = r.labelled_cloud(job.rig());
        let fits = match (&job.fit, &fitter) {
            (Some(stage), Some(fitter)) => {
                let fits = stage.fit(fitter, &r.fusion.persons, &mut previous)?;
                r.report.notes.extend(fits.claims.iter().map(claim_note));
                let dir = frames_dir.join(format!("{i:06}_fits"));
                std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                for (k, res) in &fits.persons {
                    match res {
                        Ok(f) => super::fit::write_person(&stage.model, &dir, *k, f, 5000)?,
                        Err(e) => r.report.notes.push(format!("fit person {k} failed: {e}")),
                    }
                }
                // The refined segmentation (§3.6): the body points after refinement, full
                // resolution.
                let refined = refined_cloud(stage, &full, &fits);
                let body = crate::cloud::LabelledCloud {
                    points: refined
                        .points
                        .into_iter()
                        .filter(|p| p.part != 0 && p.person != NO_PERSON)
                        .collect(),
                };
                let ply = frames_dir.join(format!("{i:06}_refined.ply"));
                body.write_ply(&ply).with_context(|| format!("writing {}", ply.display()))?;
                Some(fits)
            }
            _ => None,
        };
        let cloud = r.scene_cloud_from(full, job.cfg.scene_voxel_size_m);
        let ply = frames_dir.join(format!("{i:06}.ply"));
        cloud.write_ply(&ply).with_context(|| format!("writing {}", ply.display()))?;
        let pj = frames_dir.join(format!("{i:06}_persons.json"));
        let text = serde_json::to_string_pretty(&PersonsFile {
            frame: i,
            persons: &r.fusion.persons,
        })?;
        std::fs::write(&pj, text).with_context(|| format!("writing {}", pj.display()))?;
        if let Some(v) = &viz {
            log_frame(v, job.rig(), &r, &cloud, job.cfg.fusion.box_margin_m)?;
            if let (Some(stage), Some(fits)) = (&job.fit, &fits) {
                for (k, res) in &fits.persons {
                    if let Ok(f) = res {
                        v.log_mesh(
                            &format!("world/persons/{k}/mesh"),
                            &f.output.vertices,
                            stage.model.faces(),
                            Some(stage.model.vertex_parts()),
                        )?;
                    }
                }
            }
        }
        reports.push(r.report);
    }
    let rp = job.out.join("report.json");
    std::fs::write(&rp, serde_json::to_string_pretty(&reports)?).with_context(|| format!("writing {}", rp.display()))?;
    println!(
        "wrote {} fused cloud(s) to {}, report {}",
        reports.len(),
        frames_dir.display(),
        rp.display()
    );
    if let Some(v) = viz {
        v.flush()?;
        println!("wrote {}", rrd.display());
    }
    Ok(())
}

/// A right-handed world_from_axes rotation for an ellipsoid's principal axes.
fn ellipsoid_pose(e: &crate::fuse::PartEllipsoid) -> crate::geom::Isometry3 {
    let mut r = crate::geom::Matrix3::from_columns(&e.axes);
    if r.determinant() < 0.0 {
        r.set_column(2, &(-e.axes[2]));
    }
    crate::geom::isometry_from_rt(&r, &e.centre.coords)
}

fn log_frame(v: &Viz, rig: &[RgbdCamera], r: &FrameResult, cloud: &crate::cloud::LabelledCloud, margin_m: f64) -> anyhow::Result<()> {
    v.set_frame(r.report.frame, r.report.timestamp_s);
    for view in &r.views {
        if let Some(cam) = rig.get(view.camera_index) {
            let boxes: Vec<[f32; 4]> = view.detections.iter().map(|d| d.box_px).collect();
            v.log_camera_images(cam, view.color.as_ref(), None, view.labels.as_ref(), &boxes)?;
        }
    }
    v.log_cloud("world/cloud", &cloud.points, CloudColour::Part, 0.008)?;
    v.clear("world/persons")?;
    for p in &r.fusion.persons {
        let base = format!("world/persons/{}", p.id);
        v.log_cloud(&format!("{base}/cloud"), &p.cloud.points, CloudColour::Person, 0.006)?;
        let cs: Vec<(Part, crate::geom::Point3)> = p
            .centroids
            .iter()
            .filter_map(|c| Part::from_u8(c.part).map(|q| (q, c.p_world)))
            .collect();
        v.log_centroids(&format!("{base}/centroids"), &cs)?;
        let es: Vec<VizEllipsoid> = p
            .ellipsoids
            .iter()
            .filter_map(|e| {
                Part::from_u8(e.part).map(|part| VizEllipsoid {
                    part,
                    centre_world: e.centre,
                    half_sizes_m: e.semi_axes_m,
                    world_from_axes: ellipsoid_pose(e),
                })
            })
            .collect();
        v.log_ellipsoids(&format!("{base}/ellipsoids"), &es)?;
        let m = crate::geom::Vector3::repeat(margin_m);
        v.log_box(
            &format!("{base}/box"),
            &(p.bbox.p_min - m),
            &(p.bbox.p_max + m),
            &format!("person {}", p.id),
            person_colour(p.id),
        )?;
    }
    let mut text = format!("frame {}: {} person(s)", r.report.frame, r.report.persons);
    let mut warn = false;
    for c in &r.report.cameras {
        for n in &c.notes {
            text.push_str(&format!("\ncamera {}: {n}", c.camera_id));
            warn = true;
        }
    }
    for n in &r.report.notes {
        text.push_str(&format!("\n{n}"));
    }
    v.log_text("report", &text, warn)?;
    Ok(())
}

// ------------------------------------------------------------------------------------ eval

/// Centroid error summary in metres.
#[derive(Serialize, Default)]
struct CentroidSummary {
    body: MeanStd,
    per_part: BTreeMap<String, MeanStd>,
}

#[derive(Serialize, Default)]
struct PersonsSummary {
    /// Persons in the ground truth, summed over the evaluated frames.
    #[serde(rename = "true")]
    true_: usize,
    /// Persons fusion found, summed over the evaluated frames.
    found: usize,
    /// Found persons matched to a true one (body centroids within 0.5 m).
    matched: usize,
    /// Persons with visible points in the ground truth.
    visible: usize,
    /// Frames where found == true.
    frames_exact: usize,
    /// Of the truly-body points (ground-truth part and person), the fraction fusion gave to the
    /// found person matched to their true person (a person fusion missed or split counts
    /// wrong): how well overlapping people are told apart.
    assignment_recall: f64,
    /// Of the points fusion gave to a matched person, the fraction that truly belong to it.
    assignment_precision: f64,
    #[serde(skip)]
    assign_counts: [usize; 3],
    centroid_error_m: CentroidSummary,
}

#[derive(Serialize, Default)]
struct Segmentation {
    with_mvr: SegMetrics,
    without_mvr: SegMetrics,
    /// After the body-model fit: every fused body point relabelled from the fitted mesh (§3.6).
    #[serde(skip_serializing_if = "Option::is_none")]
    refined: Option<SegMetrics>,
    /// What the refinement did to the points the parser labelled as body, by their true class.
    mvr_effect: MvrEffect,
}

/// Points the parser labelled as body, split by truth (body / background) and by what MVR did.
#[derive(Serialize, Default)]
struct MvrEffect {
    true_body_kept: u64,
    true_body_removed: u64,
    true_background_kept: u64,
    true_background_removed: u64,
    /// Points the parser labelled background that are truly body (MVR cannot recover them).
    true_body_missed_by_parser: u64,
}

#[derive(Serialize, Default)]
struct Timing {
    fuse_ms_mean: f64,
    fuse_ms_max: f64,
    frame_ms_mean: f64,
}

/// Body-model fit against the ground-truth bodies (mean Euclidean errors, mm).
#[derive(Serialize, Default)]
struct FitMetrics {
    model: String,
    persons_fitted: usize,
    persons_failed: usize,
    /// Fitted persons matched to a ground-truth body (vertex centroids within 0.5 m).
    persons_matched: usize,
    v2v_mm_median: Option<f64>,
    v2v_mm_mean: Option<f64>,
    j2j_mm_median: Option<f64>,
    j2j_mm_mean: Option<f64>,
    pa_mpjpe_mm_median: Option<f64>,
    /// SegFit's reported metric (RMS of per-coordinate errors = RMS distance / √3), for comparison with its paper.
    segfit_v2v_rms_per_coordinate_mm_median: Option<f64>,
    /// Seed 002: completed cloud (5000 points sampled on the fitted surface) vs the true body's vertices.
    completed_p2v_mm_median: Option<f64>,
    completed_v2p_mm_median: Option<f64>,
    completed_chamfer_m2_median: Option<f64>,
    fit_ms_median: Option<f64>,
    fit_cpu_ms_median: Option<f64>,
    notes: Vec<String>,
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

fn mean_of(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn vertex_centroid(v: &[Point3]) -> Point3 {
    let n = v.len().max(1) as f64;
    Point3::from(v.iter().fold(crate::geom::Vector3::zeros(), |a, p| a + p.coords) / n)
}

/// Compares one frame's fits with the ground-truth bodies and accumulates the errors.
fn score_fits(stage: &FitStage, fits: &FrameFit, gt: &crate::recording::GtFrame, acc: &mut FitAccumulator, m: &mut FitMetrics) {
    use crate::eval::body::{cloud_distances, j2j_mm, pa_mpjpe_mm, segfit_rms_per_coordinate_mm, v2v_mm};
    let body_joints = crate::fit::body_joint_indices(&stage.model);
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
        let samples =
            crate::fit::sample::sample_surface(&f.output.vertices, stage.model.faces(), stage.model.vertex_parts(), 5000, *k as u64);
        let pts: Vec<Point3> = samples.iter().map(|s| s.p).collect();
        if let Ok(d) = cloud_distances(&pts, gv) {
            acc.p2v.push(d.p2v_mean_mm);
            acc.v2p.push(d.v2p_mean_mm);
            acc.chamfer.push(d.chamfer_m2);
        }
    }
}

/// The fused cloud's labels after refinement from the fitted meshes: each point of a fitted
/// person takes its label from the fit (the fitter's label-aware nearest-vertex rule), and
/// background points on a fitted body are claimed by it ([`crate::fit::claim_background`]).
fn refined_labels(stage: &FitStage, fused: &crate::cloud::LabelledCloud, fits: &FrameFit) -> Vec<u8> {
    refined_cloud(stage, fused, fits).points.iter().map(|p| p.part).collect()
}

/// [`refined_labels`] as a cloud: the fused cloud with the refined parts, claimed points given
/// the person who claimed them.
fn refined_cloud(stage: &FitStage, fused: &crate::cloud::LabelledCloud, fits: &FrameFit) -> crate::cloud::LabelledCloud {
    let mut cloud = fused.clone();
    // Limb points the fit moved between persons: the full-resolution points of the same person
    // and part within a down-sampling voxel of a moved point move with it.
    for c in &fits.claims {
        let inv = 1.0 / 0.015f32;
        let key = |p: &[f32; 3]| {
            [
                (p[0] * inv).floor() as i32,
                (p[1] * inv).floor() as i32,
                (p[2] * inv).floor() as i32,
            ]
        };
        let cells: std::collections::HashSet<[i32; 3]> = c.points.iter().map(key).collect();
        for p in cloud.points.iter_mut().filter(|p| p.person == c.from && p.part == c.part) {
            let k = key(&p.p_world);
            let near = (-1..=1).any(|dx| (-1..=1).any(|dy| (-1..=1).any(|dz| cells.contains(&[k[0] + dx, k[1] + dy, k[2] + dz]))));
            if near {
                p.person = c.to;
            }
        }
    }
    // Persons from `cloud` (after the claims), parts and positions from `fused`.
    for (k, r) in &fits.persons {
        let Ok(f) = r else { continue };
        let idx: Vec<usize> = (0..fused.points.len()).filter(|&i| cloud.points[i].person == *k).collect();
        let pts: Vec<crate::geom::Vector3> = idx.iter().map(|&i| fused.points[i].point().coords).collect();
        let input: Vec<u8> = idx.iter().map(|&i| fused.points[i].part).collect();
        let rule = stage.cfg.refinement(f.report.sides_resolved);
        let out = crate::fit::refine_labels(&f.output.vertices, stage.model.vertex_parts(), &pts, &input, &rule);
        for (&i, l) in idx.iter().zip(out) {
            cloud.points[i].part = l;
        }
    }
    // Background points on a fitted body: each to the nearest body that claims it.
    let bg: Vec<usize> = (0..fused.points.len())
        .filter(|&i| fused.points[i].person == NO_PERSON && fused.points[i].part == 0)
        .collect();
    let pts: Vec<crate::geom::Vector3> = bg.iter().map(|&i| fused.points[i].point().coords).collect();
    let mut best: Vec<Option<(u8, f64, u16)>> = vec![None; bg.len()];
    for (k, r) in &fits.persons {
        let Ok(f) = r else { continue };
        let claimed = crate::fit::claim_background(
            &f.output.vertices,
            stage.model.vertex_parts(),
            &pts,
            stage.cfg.refine_claim_distance_m,
        );
        for (b, c) in best.iter_mut().zip(claimed) {
            if let Some((part, d)) = c {
                if b.is_none_or(|(_, bd, _)| d < bd) {
                    *b = Some((part, d, *k));
                }
            }
        }
    }
    for (&i, b) in bg.iter().zip(best) {
        if let Some((part, _, k)) = b {
            cloud.points[i].part = part;
            cloud.points[i].person = k;
        }
    }
    cloud
}

#[derive(Serialize, Default)]
struct Metrics {
    recording: String,
    parser: String,
    detector: String,
    frames: usize,
    segmentation: Segmentation,
    persons: PersonsSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    fit: Option<FitMetrics>,
    timing: Timing,
    notes: Vec<String>,
}

/// Per-point ground truth (part, person) of one frame's views, in the frame result's point order.
fn frame_truth(rec: &Recording, frame: usize, r: &FrameResult, notes: &mut Vec<String>) -> Vec<Option<(u8, u16)>> {
    let mut out = Vec::with_capacity(r.views.iter().map(|v| v.points.len()).sum());
    for v in &r.views {
        let gt = rec
            .gt_depth_parts(v.camera_index, frame)
            .and_then(|p| rec.gt_depth_instances(v.camera_index, frame).map(|i| (p, i)));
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
    out
}

fn table(m: &Metrics) -> String {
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

/// `bodyfuse eval`.
pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let job = Job::open(&a.job)?;
    if !job.rec.has_ground_truth() {
        bail!(
            "{}: no ground_truth/ folder: eval needs a recording with ground truth (e.g. from `bodyfuse simulate`)",
            job.rec.root().display()
        );
    }
    let mut with = Confusion::new(NUM_PARTS);
    let mut without = Confusion::new(NUM_PARTS);
    let mut refined = Confusion::new(NUM_PARTS);
    let mut fit_acc = FitAccumulator::default();
    let mut fit_m = FitMetrics {
        model: job.fit.as_ref().map(|s| s.model_name.clone()).unwrap_or_default(),
        ..Default::default()
    };
    let mut previous: Vec<(Point3, BodyParams)> = Vec::new();
    let fitter = job.fit.as_ref().map(|s| s.fitter()).transpose()?;
    let mut cerr = CentroidErrors::default();
    let mut m = Metrics {
        recording: job.rec.root().display().to_string(),
        parser: job.parser_name.clone(),
        detector: job.detector_name.clone(),
        frames: job.frames.len(),
        ..Default::default()
    };
    let (mut fuse_sum, mut frame_sum) = (0.0, 0.0);
    for &i in &job.frames {
        let r = job.frame(i)?;
        print_report(&r.report);
        fuse_sum += r.report.times.fuse_ms;
        frame_sum += r.report.times.total_ms;
        m.timing.fuse_ms_max = m.timing.fuse_ms_max.max(r.report.times.fuse_ms);
        let truth = frame_truth(&job.rec, i, &r, &mut m.notes);
        let fused = r.labelled_cloud(job.rig());
        let raw = r.raw_cloud();
        let refined_parts = match (&job.fit, &fitter) {
            (Some(stage), Some(fitter)) => {
                let fits = stage.fit(fitter, &r.fusion.persons, &mut previous)?;
                for (_, res) in &fits.persons {
                    match res {
                        Ok(_) => fit_m.persons_fitted += 1,
                        Err(e) => {
                            fit_m.persons_failed += 1;
                            fit_m.notes.push(format!("frame {i}: {e}"));
                        }
                    }
                }
                match job.rec.gt_bodies(i) {
                    Ok(gt) => score_fits(stage, &fits, &gt, &mut fit_acc, &mut fit_m),
                    Err(e) => fit_m.notes.push(format!("frame {i}: no ground-truth bodies ({e})")),
                }
                Some(refined_labels(stage, &fused, &fits))
            }
            _ => None,
        };
        let mut pts = Vec::new();
        let mut tl = Vec::new();
        for (pi, ((f, w), t)) in fused.points.iter().zip(&raw.points).zip(&truth).enumerate() {
            if let Some(t) = t {
                with.add(t.0, f.part);
                without.add(t.0, w.part);
                if let Some(rp) = &refined_parts {
                    refined.add(t.0, rp[pi]);
                }
                let e = &mut m.segmentation.mvr_effect;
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
        }
        // Persons.
        let tc = true_centroids(&pts, &tl, 20);
        let n_true = match job.rec.gt_bodies(i) {
            Ok(g) => g.persons.len(),
            Err(_) => tc.len(),
        };
        m.persons.true_ += n_true;
        m.persons.visible += tc.len();
        m.persons.found += r.fusion.persons.len();
        if r.fusion.persons.len() == n_true {
            m.persons.frames_exact += 1;
        }
        let found: Vec<PersonCentroids> = r
            .fusion
            .persons
            .iter()
            .map(|p| PersonCentroids {
                body: p.centroid,
                parts: p.centroids.iter().map(|c| (c.part, c.p_world)).collect(),
            })
            .collect();
        let matches = match_persons(&found.iter().map(|f| f.body).collect::<Vec<_>>(), &tc, 0.5);
        m.persons.matched += matches.len();
        // Person assignment: (true body points, of them given to their matched person, points
        // given to a matched person).
        let person_of_true: std::collections::HashMap<u16, u16> = matches.iter().map(|&(fi, k)| (k, fi as u16)).collect();
        let matched_found: std::collections::HashSet<u16> = matches.iter().map(|&(fi, _)| fi as u16).collect();
        let c = &mut m.persons.assign_counts;
        for (f, t) in fused.points.iter().zip(&truth) {
            let Some((part, person)) = t else { continue };
            if *part != 0 && *person != crate::cloud::NO_PERSON {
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
            cerr.add(&found[fi], &tc[&k]);
        }
    }
    let n = job.frames.len().max(1) as f64;
    m.timing.fuse_ms_mean = fuse_sum / n;
    m.timing.frame_ms_mean = frame_sum / n;
    let fx = &m.segmentation.mvr_effect;
    println!(
        "MVR on parser-body points: true body kept {} / removed {}; true background kept {} / removed {}; body missed by the parser {}",
        fx.true_body_kept, fx.true_body_removed, fx.true_background_kept, fx.true_background_removed, fx.true_body_missed_by_parser
    );
    m.segmentation.with_mvr = seg_metrics(&with);
    m.segmentation.without_mvr = seg_metrics(&without);
    if job.fit.is_some() {
        m.segmentation.refined = Some(seg_metrics(&refined));
        let med = |v: &[f64]| crate::eval::body::median(v);
        fit_m.v2v_mm_median = med(&fit_acc.v2v);
        fit_m.v2v_mm_mean = mean_of(&fit_acc.v2v);
        fit_m.j2j_mm_median = med(&fit_acc.j2j);
        fit_m.j2j_mm_mean = mean_of(&fit_acc.j2j);
        fit_m.pa_mpjpe_mm_median = med(&fit_acc.pa);
        fit_m.segfit_v2v_rms_per_coordinate_mm_median = med(&fit_acc.segfit);
        fit_m.completed_p2v_mm_median = med(&fit_acc.p2v);
        fit_m.completed_v2p_mm_median = med(&fit_acc.v2p);
        fit_m.completed_chamfer_m2_median = med(&fit_acc.chamfer);
        fit_m.fit_ms_median = med(&fit_acc.ms);
        fit_m.fit_cpu_ms_median = med(&fit_acc.cpu_ms);
        m.fit = Some(fit_m);
    }
    let c = m.persons.assign_counts;
    m.persons.assignment_recall = c[1] as f64 / c[0].max(1) as f64;
    m.persons.assignment_precision = c[1] as f64 / c[2].max(1) as f64;
    let (per_part, body) = cerr.summary();
    m.persons.centroid_error_m = CentroidSummary { body, per_part };
    let mp = job.out.join("metrics.json");
    std::fs::write(&mp, serde_json::to_string_pretty(&m)?).with_context(|| format!("writing {}", mp.display()))?;
    let t = table(&m);
    let tp = job.out.join("metrics.md");
    std::fs::write(&tp, &t).with_context(|| format!("writing {}", tp.display()))?;
    println!("\n{t}");
    println!("wrote {} and {}", mp.display(), tp.display());
    Ok(())
}
