//! `bodyfuse pseudolabel`: the fitted bodies of a recording rendered back into its cameras as a
//! training set for the 2D parser ([`crate::pseudo`]).

use super::run::StageArgs;
use crate::pseudo::dataset::{frame_labels, AgreementReport, Dataset};
use crate::pseudo::{Agreement, PseudoConfig};
use crate::service::{Job, JobSpec};
use anyhow::{anyhow, Context};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct PseudoArgs {
    /// The recording (a folder in the bodyfuse layout).
    pub recording: PathBuf,
    /// Output folder of the training set (created; files in it are replaced).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub stage: StageArgs,
    /// Frames: `all` (default), `N`, `A..B` (B excluded), `A..=B`, or a list `a,b,c`.
    #[arg(long, default_value = "all")]
    pub frames: String,
    /// Body model (SMPL-X-layout .npz; default: the shipped Anny model, or $BODYFUSE_MODEL).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fitter config YAML (see examples/fit.yaml).
    #[arg(long)]
    pub fit_config: Option<PathBuf>,
    /// A rendered body pixel is labelled when the measured depth is within this of the body, metres.
    #[arg(long, default_value_t = PseudoConfig::default().depth_tolerance_m)]
    pub depth_tolerance_m: f64,
    /// Pixels this close to a rendered silhouette's edge are ignored.
    #[arg(long, default_value_t = PseudoConfig::default().boundary_px)]
    pub boundary_px: u32,
    /// A detection box covered less than this by rendered bodies (a person the fit missed) is ignored.
    #[arg(long, default_value_t = PseudoConfig::default().min_box_coverage)]
    pub min_box_coverage: f64,
    /// Uncovered pixels this close to a rendered body, at its depth (see --clothing-margin-m), are ignored (clothing, hair).
    #[arg(long, default_value_t = PseudoConfig::default().clothing_band_px)]
    pub clothing_band_px: u32,
    /// How close to the nearby body's depth such a pixel must be, metres (0 with --clothing-band-px 0: off).
    #[arg(long, default_value_t = PseudoConfig::default().clothing_margin_m)]
    pub clothing_margin_m: f64,
    /// Fits whose median point-to-surface residual exceeds this are not trusted (their pixels are ignored), metres.
    #[arg(long, default_value_t = PseudoConfig::default().max_fit_residual_m)]
    pub max_fit_residual_m: f64,
    /// Fits that disagree with the parser's labels on more than this fraction of their points are not trusted.
    #[arg(long, default_value_t = PseudoConfig::default().max_relabelled_fraction)]
    pub max_relabelled_fraction: f64,
    /// Pixels no body covers and without a depth return are ignored instead of background.
    #[arg(long)]
    pub ignore_no_depth: bool,
}

pub fn run(a: PseudoArgs) -> anyhow::Result<()> {
    let cfg = PseudoConfig {
        depth_tolerance_m: a.depth_tolerance_m,
        boundary_px: a.boundary_px,
        min_box_coverage: a.min_box_coverage,
        clothing_band_px: a.clothing_band_px,
        clothing_margin_m: a.clothing_margin_m,
        no_depth_is_background: !a.ignore_no_depth,
        max_fit_residual_m: a.max_fit_residual_m,
        max_relabelled_fraction: a.max_relabelled_fraction,
    };
    cfg.validate().map_err(|e| anyhow!("pseudolabel option {e}"))?;
    let job = Job::open(&JobSpec {
        recording: a.recording.clone(),
        config: a.stage.config.clone(),
        parser: a.stage.parser.clone(),
        detector: a.stage.detector.clone(),
        frames: a.frames.clone(),
        ort_library: a.stage.ort_library.clone(),
        model: a.model.clone(),
        fit_config: a.fit_config.clone(),
        no_fit: false,
        topics: None,
    })?;
    let (model, model_name) = job.model.as_ref().context("pseudo labels need the body fit (no body model)")?;
    let mut pipeline = job.pipeline_with(false)?;
    let mut dataset = Dataset::create(&a.out).with_context(|| format!("creating the training set in {}", a.out.display()))?;
    let mut agreement = job.rec.has_ground_truth().then(Agreement::default);
    let mut notes: Vec<String> = Vec::new();
    // SIGINT / SIGTERM end the loop after the frame set in hand; the manifest and report of what
    // was written are still written.
    let stop = super::run::stop_flag()?;
    for (k, input) in job.source(1).enumerate() {
        if let Some(signal) = stop.signal() {
            notes.push(format!("stopped by signal {signal} before frame set {k}"));
            break;
        }
        let input = match input {
            Ok(i) => i,
            Err(e) => {
                eprintln!("warning: frame set {k}: {e} (skipped)");
                notes.push(format!("frame set {k}: {e}"));
                continue;
            }
        };
        let r = pipeline.step(input)?;
        let frame = r.report.frame;
        let cameras = frame_labels(model, job.rec.rig(), &r, &cfg);
        for c in &cameras {
            dataset.add(frame, c)?;
            if let (Some(agree), Some(parser)) = (agreement.as_mut(), &c.parser) {
                match job.rec.gt_parts(c.camera_index, c.frame_index) {
                    Ok(gt) if gt.width == parser.width && gt.height == parser.height => agree.add(&c.labels, parser, &gt),
                    Ok(gt) => notes.push(format!(
                        "frame {frame}, camera {}: ground-truth parts are {}x{}, the colour image {}x{} (not scored)",
                        c.camera_id, gt.width, gt.height, parser.width, parser.height
                    )),
                    Err(e) => notes.push(format!("frame {frame}, camera {}: {e} (not scored)", c.camera_id)),
                }
            }
        }
        let residuals: Vec<String> = r
            .fits
            .iter()
            .flat_map(|f| f.persons.iter())
            .filter_map(|(_, x)| x.as_ref().ok())
            .map(|x| {
                format!(
                    "{:.1} mm/{:.0} %",
                    1000.0 * x.report.residual_median_m,
                    100.0 * x.report.relabelled_fraction
                )
            })
            .collect();
        let fitted = residuals.len();
        let labelled: usize = cameras.iter().map(|c| c.labels.kept()).sum();
        let pixels: usize = cameras.iter().map(|c| c.labels.parts.data.len()).sum();
        println!(
            "frame {frame}: {fitted} fitted person(s) (median residual / relabelled: {}), {} camera image(s), {:.1} % of pixels labelled",
            residuals.join(", "),
            cameras.len(),
            100.0 * labelled as f64 / pixels.max(1) as f64
        );
    }
    let rec_name = job.rec.root().display().to_string();
    dataset.finish(&rec_name, &job.parser_name, model_name, &cfg)?;
    println!(
        "wrote {} image(s) and {}",
        dataset.entries().len(),
        a.out.join("manifest.json").display()
    );
    if let Some(agree) = &agreement {
        let report = AgreementReport::of(agree);
        let table = report.table();
        let json = serde_json::json!({ "agreement": &report, "notes": &notes });
        crate::io::write_json(&a.out.join("report.json"), &json)?;
        crate::io::write_bytes(&a.out.join("report.md"), table.as_bytes())?;
        println!("\n{table}");
    }
    for n in &notes {
        eprintln!("note: {n}");
    }
    if let Some(signal) = stop.signal() {
        std::process::exit(128 + signal as i32);
    }
    Ok(())
}
