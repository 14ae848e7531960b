//! Fits of synthetic persons scored against their ground truth (`bodyfuse fit --synthetic`, the
//! fit benchmarks): V2V, J2J, PA-MPJPE (mean Euclidean, and SegFit's RMS-per-coordinate),
//! label accuracy before and after refinement, completed-cloud distances, timings.

use crate::body::BodyModel;
use crate::eval::body as metrics;
use crate::fit::{self, synth, FitConfig, FitError};
use crate::geom::Point3;
use serde_json::json;

/// Why a synthetic evaluation could not run (a fit that fails is a per-person result instead).
#[derive(Debug, thiserror::Error)]
pub enum SynthEvalError {
    #[error(transparent)]
    Fit(#[from] FitError),
    #[error(transparent)]
    Metric(#[from] metrics::BodyMetricError),
}

/// Metrics of one synthetic person's fit.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SynthEval {
    pub v2v_mm: f64,
    pub j2j_mm: f64,
    pub pa_mpjpe_mm: f64,
    pub v2v_segfit_rms_mm: f64,
    pub j2j_segfit_rms_mm: f64,
    pub fit_ms: f64,
    pub fit_cpu_ms: f64,
    pub iterations: usize,
    pub miou_before: f64,
    pub miou_refined: f64,
    pub accuracy_before: f64,
    pub accuracy_refined: f64,
    pub completed: metrics::CloudDistances,
}

/// Fits `n` synthetic persons one at a time and evaluates each against its ground truth.
pub fn evaluate_synthetic(
    model: &BodyModel,
    cfg: &FitConfig,
    scfg: &synth::SynthConfig,
    n: usize,
    seed: u64,
) -> Result<Vec<Result<SynthEval, String>>, SynthEvalError> {
    let (fitter, _) = fit::production_fitter(model, cfg)?;
    let joints = fit::body_joint_indices(model);
    let persons = synth::persons(model, &joints, scfg, n, seed);
    let mut out = Vec::new();
    for (i, sp) in persons.iter().enumerate() {
        let r = match fitter.fit(&sp.points, None, &[], i) {
            Ok(r) => r,
            Err(e) => {
                out.push(Err(e.to_string()));
                continue;
            }
        };
        let before_pred: Vec<u8> = sp.points.iter().map(|p| p.part).collect();
        let seg_before = metrics::point_segmentation(&before_pred, &sp.gt_labels)?;
        let seg_after = metrics::point_segmentation(&r.refined_labels, &sp.gt_labels)?;
        let gj: Vec<Point3> = joints.iter().map(|&j| sp.gt.joints[j]).collect();
        let ej: Vec<Point3> = joints.iter().map(|&j| r.output.joints[j]).collect();
        let samples: Vec<Point3> = fit::sample::sample_surface(&r.output.vertices, model.faces(), model.vertex_parts(), 10000, 3)
            .iter()
            .map(|s| s.p)
            .collect();
        out.push(Ok(SynthEval {
            v2v_mm: metrics::v2v_mm(&r.output.vertices, &sp.gt.vertices)?,
            j2j_mm: metrics::mean_distance_mm(&ej, &gj)?,
            pa_mpjpe_mm: metrics::pa_mpjpe_mm(&ej, &gj)?,
            v2v_segfit_rms_mm: metrics::segfit_rms_per_coordinate_mm(&r.output.vertices, &sp.gt.vertices)?,
            j2j_segfit_rms_mm: metrics::segfit_rms_per_coordinate_mm(&ej, &gj)?,
            fit_ms: r.report.time_ms,
            fit_cpu_ms: r.report.cpu_ms.unwrap_or(f64::NAN),
            iterations: r.report.iterations,
            miou_before: seg_before.miou,
            miou_refined: seg_after.miou,
            accuracy_before: seg_before.accuracy,
            accuracy_refined: seg_after.accuracy,
            completed: metrics::cloud_distances(&samples, &sp.gt.vertices)?,
        }));
    }
    Ok(out)
}

/// Summary statistics (median, mean, max) of a list of evaluations.
pub fn summarise(evals: &[Result<SynthEval, String>]) -> serde_json::Value {
    let prof = fit::take_profile();
    let ok: Vec<&SynthEval> = evals.iter().filter_map(|e| e.as_ref().ok()).collect();
    let stat = |f: &dyn Fn(&SynthEval) -> f64| {
        let v: Vec<f64> = ok.iter().map(|e| f(e)).collect();
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        json!({"median": metrics::median(&v), "mean": mean, "max": v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)})
    };
    json!({
        "persons": evals.len(),
        "persons_fitted": ok.len(),
        "v2v_mm": stat(&|e| e.v2v_mm),
        "j2j_mm": stat(&|e| e.j2j_mm),
        "pa_mpjpe_mm": stat(&|e| e.pa_mpjpe_mm),
        "v2v_segfit_rms_per_coordinate_mm": stat(&|e| e.v2v_segfit_rms_mm),
        "j2j_segfit_rms_per_coordinate_mm": stat(&|e| e.j2j_segfit_rms_mm),
        "fit_ms": stat(&|e| e.fit_ms),
        "fit_cpu_ms": stat(&|e| e.fit_cpu_ms),
        "profile_ms_total": {"full_forward": prof[0], "correspondences": prof[1], "jacobian": prof[2], "assembly_solve": prof[3]},
        "iterations": stat(&|e| e.iterations as f64),
        "miou_before": stat(&|e| e.miou_before),
        "miou_refined": stat(&|e| e.miou_refined),
        "completed_p2v_mean_mm": stat(&|e| e.completed.p2v_mean_mm),
        "completed_v2p_mean_mm": stat(&|e| e.completed.v2p_mean_mm),
        "completed_chamfer_m2": stat(&|e| e.completed.chamfer_m2),
    })
}
