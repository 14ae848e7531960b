//! `bodyfuse bench`: per-stage latency (median, p95) over a run and the end-to-end rate in frame
//! sets per second, with the stages pipelined (as `run` and `serve` run them) and, for
//! comparison, one after the other.

use crate::pipeline::{FrameReport, FrameResult};
use serde::Serialize;

/// Median and 95th percentile of one stage's milliseconds.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct StageStat {
    pub stage: String,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub n: usize,
}

/// The figures of one bench run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct BenchReport {
    pub mode: String,
    pub frames: usize,
    pub wall_s: f64,
    pub frame_sets_per_s: f64,
    pub persons_mean: f64,
    pub stages: Vec<StageStat>,
}

/// The `q` quantile of `values` (nearest rank; NaN when empty).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    v.sort_by(f64::total_cmp);
    percentile(&v, q)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

/// Stage statistics of frame reports.
pub fn stage_stats(reports: &[FrameReport]) -> Vec<StageStat> {
    let stages: [(&str, fn(&FrameReport) -> f64); 10] = [
        ("parse+detect (slowest camera)", |r| r.times.parse_ms),
        ("back-project (slowest camera)", |r| r.times.backproject_ms),
        ("algorithm 1 boxes (slowest camera)", |r| r.times.boxes_ms),
        ("camera stage (slowest camera)", |r| r.times.camera_ms),
        ("prior (tracked bodies)", |r| r.times.prior_ms),
        ("fuse", |r| r.times.fuse_ms),
        ("fit (all persons)", |r| r.times.fit_ms),
        ("refine labels", |r| r.times.refine_ms),
        ("fusion stage", |r| r.times.fusion_stage_ms),
        ("latency camera + fusion", |r| r.times.total_ms),
    ];
    stages
        .iter()
        .map(|(name, f)| {
            let mut v: Vec<f64> = reports.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            StageStat {
                stage: name.to_string(),
                median_ms: percentile(&v, 0.5),
                p95_ms: percentile(&v, 0.95),
                n: v.len(),
            }
        })
        .collect()
}

/// Collects frame reports during a run.
#[derive(Default)]
pub struct BenchCollector {
    pub reports: Vec<FrameReport>,
}

impl BenchCollector {
    pub fn add(&mut self, r: &FrameResult) {
        self.reports.push(r.report.clone());
    }

    /// The report of a run of `wall_s` seconds (the warm-up frame set ran before, untimed).
    pub fn finish(&self, mode: &str, wall_s: f64) -> BenchReport {
        BenchReport {
            mode: mode.into(),
            frames: self.reports.len(),
            wall_s,
            frame_sets_per_s: self.reports.len() as f64 / wall_s.max(1e-9),
            persons_mean: self.reports.iter().map(|r| r.persons as f64).sum::<f64>() / self.reports.len().max(1) as f64,
            stages: stage_stats(&self.reports),
        }
    }
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{}: {} frame sets in {:.2} s = {:.2} frame sets/s end to end ({:.1} persons per frame set)",
            self.mode, self.frames, self.wall_s, self.frame_sets_per_s, self.persons_mean
        )?;
        writeln!(f, "  {:<36} {:>10} {:>10}", "stage", "median ms", "p95 ms")?;
        for s in &self.stages {
            writeln!(f, "  {:<36} {:>10.1} {:>10.1}", s.stage, s.median_ms, s.p95_ms)?;
        }
        Ok(())
    }
}

/// Times `job` over `n` frame sets (its selection repeated): pipelined, and also one stage after
/// the other when `sequential`. One frame set runs first, untimed, to warm up.
/// `refine`: include the refinement of the fused cloud's labels (what `run` does to write
/// `<frame>_refined.ply`; the live service without frame files skips it).
pub fn bench_job(job: &super::Job, n: usize, sequential: bool, refine: bool) -> anyhow::Result<Vec<BenchReport>> {
    let mut out = vec![timed(job, n, refine, "pipelined", |pipeline, frames, c| {
        let stop = super::StopFlag::new();
        super::run_stream(pipeline, frames, super::Pace::AsFastAsPossible, &stop, |r, _| {
            c.add(r);
            Ok(())
        })?;
        Ok(())
    })?];
    if sequential {
        out.push(timed(job, n, refine, "sequential", |pipeline, frames, c| {
            for f in frames {
                c.add(&pipeline.step(f.map_err(anyhow::Error::msg)?)?);
            }
            Ok(())
        })?);
    }
    Ok(out)
}

/// A fresh pipeline, one untimed warm-up frame set, then `run` timed over `n` frame sets.
fn timed<'j>(
    job: &'j super::Job,
    n: usize,
    refine: bool,
    mode: &str,
    run: impl FnOnce(
        &mut crate::pipeline::Pipeline<'j>,
        Box<dyn Iterator<Item = Result<crate::pipeline::FrameInput, String>> + Send + 'j>,
        &mut BenchCollector,
    ) -> anyhow::Result<()>,
) -> anyhow::Result<BenchReport> {
    let mut pipeline = job.pipeline_with(refine)?;
    for f in job.source(1).take(1) {
        pipeline.step(f.map_err(anyhow::Error::msg)?)?;
    }
    let mut c = BenchCollector::default();
    let t = std::time::Instant::now();
    let reps = n.div_ceil(job.frames.len().max(1));
    run(&mut pipeline, Box::new(job.source(reps).take(n)), &mut c)?;
    Ok(c.finish(mode, t.elapsed().as_secs_f64()))
}
