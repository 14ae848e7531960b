//! `bodyfuse fit`: fit the body model to a labelled cloud (the SegFit-on-a-scan use case), or —
//! with `--synthetic N` — to N ground-truth-first synthetic clouds, reporting V2V/J2J/PA-MPJPE,
//! completed-cloud distances, segmentation before/after refinement and fit times.

use crate::body::BodyModel;
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::eval::body as metrics;
use crate::fit::{self, synth, Ablation, FitConfig, FitResult, Optimiser, PersonInput};
use crate::geom::Point3;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum AblationArg {
    Full,
    NoParts,
    NoCentroidInit,
    CentroidOnly,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum OptimiserArg {
    Lm,
    Adam,
}

#[derive(Args, Debug)]
pub struct FitArgs {
    /// Labelled cloud (PLY with a `part` property, optionally `person`).
    pub cloud: Option<PathBuf>,
    /// Body model npz (SMPL-X key layout) [default: the shipped Anny model, found beside the
    /// executable or the current directory, or $BODYFUSE_MODEL].
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Fit configuration (YAML, fields of `FitConfig`; unknown fields are refused).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Ablation (seed 000 Table 2).
    #[arg(long, value_enum)]
    pub ablation: Option<AblationArg>,
    /// Optimiser.
    #[arg(long, value_enum)]
    pub optimiser: Option<OptimiserArg>,
    /// Instead of a cloud: fit N synthetic persons and write `metrics.json`.
    #[arg(long)]
    pub synthetic: Option<usize>,
    /// Seed of the synthetic persons.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Synthetic clouds without left/right labels (as from a Pascal-Person-Part parser).
    #[arg(long)]
    pub drop_sides: bool,
    /// How the synthetic clouds are made: a YAML of `fit::synth::SynthConfig` fields (cameras,
    /// noise_sigma_m, clothing_offset_m, wrong_label_fraction, outlier_fraction, ...).
    #[arg(long)]
    pub synth_config: Option<PathBuf>,
    /// Ground-truth bodies for the cloud (`<frame>_bodies.npz` of a recording: `vertices_<k>`,
    /// `joints_<k>` per person id k): each fit is compared with its person's truth.
    #[arg(long)]
    pub gt_bodies: Option<PathBuf>,
    /// Completed-cloud samples per person.
    #[arg(long, default_value_t = 10000)]
    pub completed_samples: usize,
}

fn load_config(args: &FitArgs) -> Result<FitConfig> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_norway::from_str::<FitConfig>(&text).with_context(|| format!("{}: not a fit configuration", p.display()))?
        }
        None => FitConfig::default(),
    };
    if let Some(a) = args.ablation {
        cfg.research.ablation = match a {
            AblationArg::Full => Ablation::Full,
            AblationArg::NoParts => Ablation::NoParts,
            AblationArg::NoCentroidInit => Ablation::NoCentroidInit,
            AblationArg::CentroidOnly => Ablation::CentroidOnly,
        };
    }
    if let Some(o) = args.optimiser {
        cfg.optimiser.kind = match o {
            OptimiserArg::Lm => Optimiser::LevenbergMarquardt,
            OptimiserArg::Adam => Optimiser::Adam,
        };
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(args: FitArgs) -> Result<()> {
    let cfg = load_config(&args)?;
    // The summary reports where the fit's time goes.
    fit::set_profiling(true);
    let model = match &args.model {
        Some(p) => BodyModel::load_npz(p).with_context(|| format!("loading body model {}", p.display()))?,
        None => BodyModel::load_default().context("loading the default body model (models/anny/anny.npz; pass --model)")?,
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    match (&args.cloud, args.synthetic) {
        (Some(cloud), None) => fit_cloud(&model, cloud, &cfg, &args),
        (None, Some(n)) => fit_synthetic(&model, n, &cfg, &args),
        _ => bail!("give either a cloud file or --synthetic N (not both)"),
    }
}

fn fit_cloud(model: &BodyModel, path: &Path, cfg: &FitConfig, args: &FitArgs) -> Result<()> {
    let cloud = LabelledCloud::read_ply(path)?;
    if cloud.points.iter().all(|p| p.part == 0) {
        bail!("{}: no point has a body-part label (property `part` or `label`)", path.display());
    }
    let mut groups = fit::split_by_person(&cloud.points);
    if groups.is_empty() {
        // No person ids: the whole cloud is one person.
        groups.insert(0, cloud.points.iter().map(|p| LabelledPoint { person: 0, ..*p }).collect());
    }
    let inputs: Vec<PersonInput> = groups
        .into_iter()
        .map(|(person, points)| PersonInput {
            person,
            points,
            warm_start: None,
        })
        .collect();
    let frame = fit::fit_frame_with(&super::fitter(model, cfg)?, &inputs);
    let mut refined = LabelledCloud::default();
    let mut summary = Vec::new();
    for c in &frame.claims {
        println!("{c}");
    }
    for (i, (person, res)) in frame.persons.iter().enumerate() {
        match res {
            Ok(r) => {
                crate::io::write_person_fit(model, &args.out, *person, r, args.completed_samples)?;
                for (p, &l) in frame.points_of(i, &inputs).iter().zip(&r.refined_labels) {
                    refined.points.push(LabelledPoint { part: l, ..*p });
                }
                let gt = match &args.gt_bodies {
                    Some(p) => Some(compare_with_truth(model, p, *person, r)?),
                    None => None,
                };
                if let Some(g) = &gt {
                    println!("person {person}: vs ground truth {g}");
                }
                summary.push(json!({"person": person, "ok": true, "report": r.report, "ground_truth": gt}));
                println!(
                    "person {person}: {} points, residual median {:.1} mm (rms {:.1} mm), {} iterations, {:.1} ms",
                    r.report.points_total,
                    r.report.residual_median_m * 1e3,
                    r.report.residual_rms_m * 1e3,
                    r.report.iterations,
                    r.report.time_ms
                );
            }
            Err(e) => {
                eprintln!("person {person}: not fitted: {e}");
                summary.push(json!({"person": person, "ok": false, "error": e.to_string()}));
            }
        }
    }
    refined.write_ply(&args.out.join("refined_labels.ply"))?;
    let report = json!({"cloud": path.display().to_string(), "config": cfg, "frame_time_ms": frame.time_ms, "persons": summary});
    write_json(&args.out.join("report.json"), &report)?;
    if frame.persons.iter().all(|(_, r)| r.is_err()) {
        bail!("no person could be fitted");
    }
    Ok(())
}

fn compare_with_truth(model: &BodyModel, path: &Path, person: u16, r: &FitResult) -> Result<serde_json::Value> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    // The bounded reader: a ground-truth file is untrusted input (sizes checked before reading).
    let mut z = crate::body::npz::CheckedNpz::new(std::io::BufReader::new(f), &crate::limits::Limits::default())
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let read = |z: &mut crate::body::npz::CheckedNpz<std::io::BufReader<std::fs::File>>, key: &str| -> Result<Vec<Point3>> {
        let a = z
            .read_f64(key)
            .map_err(|e| anyhow::anyhow!("{}: array `{key}`: {e}", path.display()))?;
        if a.ndim() != 2 || a.shape()[1] != 3 {
            bail!("{}: array `{key}` has shape {:?}, expected (N, 3)", path.display(), a.shape());
        }
        Ok(a.rows().into_iter().map(|r| Point3::new(r[0], r[1], r[2])).collect())
    };
    let gv = read(&mut z, &format!("vertices_{person}"))?;
    let gj = read(&mut z, &format!("joints_{person}"))?;
    if gv.len() != r.output.vertices.len() || gj.len() != r.output.joints.len() {
        bail!(
            "{}: person {person}'s truth has {} vertices / {} joints, the model {} / {}",
            path.display(),
            gv.len(),
            gj.len(),
            r.output.vertices.len(),
            r.output.joints.len()
        );
    }
    let joints = fit::body_joint_indices(model);
    let ej: Vec<Point3> = joints.iter().map(|&j| r.output.joints[j]).collect();
    let tj: Vec<Point3> = joints.iter().map(|&j| gj[j]).collect();
    let samples: Vec<Point3> = fit::sample::sample_surface(&r.output.vertices, model.faces(), model.vertex_parts(), 10000, 3)
        .iter()
        .map(|s| s.p)
        .collect();
    Ok(json!({
        "v2v_mm": metrics::v2v_mm(&r.output.vertices, &gv)?,
        "j2j_mm": metrics::mean_distance_mm(&ej, &tj)?,
        "pa_mpjpe_mm": metrics::pa_mpjpe_mm(&ej, &tj)?,
        "v2v_segfit_rms_per_coordinate_mm": metrics::segfit_rms_per_coordinate_mm(&r.output.vertices, &gv)?,
        "completed": metrics::cloud_distances(&samples, &gv)?,
    }))
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    Ok(crate::io::write_json(path, v)?)
}

fn fit_synthetic(model: &BodyModel, n: usize, cfg: &FitConfig, args: &FitArgs) -> Result<()> {
    let base = match &args.synth_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_norway::from_str::<synth::SynthConfig>(&text)
                .with_context(|| format!("{}: not a synthetic-cloud configuration", p.display()))?
        }
        None => synth::SynthConfig::default(),
    };
    let scfg = synth::SynthConfig {
        drop_sides: args.drop_sides || base.drop_sides,
        ..base
    };
    let evals = crate::eval::synth::evaluate_synthetic(model, cfg, &scfg, n, args.seed)?;
    let summary = crate::eval::synth::summarise(&evals);
    let per_person: Vec<serde_json::Value> = evals
        .iter()
        .map(|e| match e {
            Ok(e) => json!(e),
            Err(m) => json!({"error": m}),
        })
        .collect();
    write_json(
        &args.out.join("metrics.json"),
        &json!({"config": cfg, "synth": scfg, "summary": summary, "persons": per_person}),
    )?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    let _ = NO_PERSON;
    Ok(())
}
