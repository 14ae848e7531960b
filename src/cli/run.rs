//! `bodyfuse run`, `eval`, `bench`, `serve` and `config`: argument parsing, then
//! [`crate::service`].

use crate::service::{config::ServiceConfig, run_job, Job, JobSpec, Pace, RunOptions, RunStats, SourceMode, StopFlag, StopReason};
use crate::viz::VizSink;
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

/// The camera stage's models and config (`run`, `eval`, `bench`, `node camera`).
#[derive(Args, Debug, Clone)]
pub struct StageArgs {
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
    /// Path of libonnxruntime (else ORT_DYLIB_PATH, then the repository's .ort/).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
}

/// The per-person fit (`run`, `eval`, `bench`, `node fusion`).
#[derive(Args, Debug, Clone)]
pub struct BodyFitArgs {
    /// Body model for the per-person fit (SMPL-X-layout .npz; default: the shipped Anny model,
    /// or $BODYFUSE_MODEL).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fitter config YAML (see examples/fit.yaml); defaults otherwise.
    #[arg(long)]
    pub fit_config: Option<PathBuf>,
    /// Skip the body-model fit (fusion and tracking only).
    #[arg(long)]
    pub no_fit: bool,
}

/// Options shared by `run`, `eval` and `bench`.
#[derive(Args, Debug, Clone)]
pub struct JobArgs {
    /// The recording: a folder (bodyfuse layout or a Panoptic Kinoptic extract), or a ROS 2 bag
    /// (`.mcap`, with --topics).
    pub recording: PathBuf,
    /// Output folder (default: out/<recording name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub stage: StageArgs,
    /// Frames: `all` (default), `N`, `A..B` (B excluded), `A..=B`, or a list `a,b,c`.
    #[arg(long, default_value = "all")]
    pub frames: String,
    #[command(flatten)]
    pub fit: BodyFitArgs,
    /// With a ROS 2 bag (`<recording>` = a `.mcap` file): the topic mapping YAML (which topics are
    /// which rig camera, and the rig).
    #[arg(long)]
    pub topics: Option<PathBuf>,
}

impl JobArgs {
    fn spec(&self) -> JobSpec {
        JobSpec {
            recording: self.recording.clone(),
            config: self.stage.config.clone(),
            parser: self.stage.parser.clone(),
            detector: self.stage.detector.clone(),
            frames: self.frames.clone(),
            ort_library: self.stage.ort_library.clone(),
            model: self.fit.model.clone(),
            fit_config: self.fit.fit_config.clone(),
            no_fit: self.fit.no_fit,
            topics: self.topics.clone(),
        }
    }
}

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub viewer: ViewerArgs,
    /// Replay at the recording's frame rate, dropping (and counting) frame sets the stages
    /// cannot keep up with.
    #[arg(long)]
    pub realtime: bool,
    /// Replay the frame selection over and over until interrupted.
    #[arg(long = "loop")]
    pub repeat: bool,
}

/// Where the Rerun stream goes (`run`, `node fusion`).
#[derive(Args, Debug, Clone)]
pub struct ViewerArgs {
    /// Start a Rerun viewer (the set-up's `rerun`) and stream to it.
    #[arg(long)]
    pub spawn: bool,
    /// Stream to a running viewer over gRPC (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long)]
    pub connect: Option<String>,
    /// Host the gRPC endpoint in-process (address or port, default 127.0.0.1:9876) for viewers to
    /// join; after the last frame set the stream stays up until Ctrl-C.
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:9876")]
    pub serve: Option<String>,
    /// Save the stream to this .rrd (default: <out>/bodyfuse.rrd when no other sink is given).
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Do not write the .rrd recording.
    #[arg(long)]
    pub no_rrd: bool,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub job: JobArgs,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub job: JobArgs,
    /// Times over the frame selection.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Also time the stages one after the other (no pipelining), for comparison.
    #[arg(long)]
    pub sequential: bool,
    /// Include the refinement of the fused cloud's labels from the fits (what `run` does for
    /// `<frame>_refined.ply`; the live service without frame files skips it).
    #[arg(long)]
    pub refine: bool,
}

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Service config YAML (`bodyfuse config --print-default` prints the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ConfigArgs {
    /// Print the default service config (YAML).
    #[arg(long)]
    pub print_default: bool,
}

/// The exit code of a run that a signal stopped (128 + signal: 130 for SIGINT, 143 for SIGTERM).
pub fn exit_code(stop: &StopReason) -> i32 {
    match stop {
        StopReason::EndOfSource => 0,
        StopReason::Signal { signal } => 128 + *signal as i32,
    }
}

/// A progress line on a terminal, plain log lines otherwise.
fn progress(total: Option<usize>) -> impl FnMut(&crate::pipeline::FrameResult, &RunStats) {
    use std::io::IsTerminal;
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = match total {
            Some(n) => indicatif::ProgressBar::new(n as u64),
            None => indicatif::ProgressBar::new_spinner(),
        };
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} frame sets {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    move |r, s| {
        let msg = format!("{:.1} frame sets/s, {} dropped, {} person(s)", s.fps(), s.frames_dropped, s.persons);
        match &bar {
            Some(b) => {
                b.set_position(s.frames_done as u64);
                b.set_message(msg);
            }
            None => println!("{}", line(r, s)),
        }
    }
}

/// One log line per frame set.
fn line(r: &crate::pipeline::FrameResult, s: &RunStats) -> String {
    let rep = &r.report;
    let mut out = format!(
        "frame {:>6}: {} person(s) (tracks {:?}), {} body points → {} kept; camera {:.0} ms, fusion {:.0} ms (fuse {:.1}, fit {:.0}); {:.1} frame sets/s, {} dropped",
        rep.frame,
        rep.persons,
        rep.tracks,
        rep.fusion.body_points_in,
        rep.fusion.body_points_out,
        rep.times.camera_ms,
        rep.times.fusion_stage_ms,
        rep.times.fuse_ms,
        rep.times.fit_ms,
        s.fps(),
        s.frames_dropped
    );
    for c in &rep.cameras {
        for n in &c.notes {
            out.push_str(&format!("\n    camera {} ({}): {n}", c.camera_index, c.camera_id));
        }
    }
    for f in &rep.fits {
        match &f.error {
            None => out.push_str(&format!(
                "\n    fit track {}: residual median {:.1} mm, {} iterations, {:.0} ms{}",
                f.track_id,
                f.residual_median_mm,
                f.iterations,
                f.time_ms,
                if f.warm_started { " (warm start)" } else { "" }
            )),
            Some(e) => out.push_str(&format!("\n    fit track {} failed: {e}", f.track_id)),
        }
    }
    for n in &rep.notes {
        out.push_str(&format!("\n    {n}"));
    }
    out
}

/// The viewer sinks the flags name (none given: `<out>/bodyfuse.rrd`, unless `--no-rrd`).
pub fn viewer_sinks(a: &ViewerArgs, out: &std::path::Path) -> Vec<VizSink> {
    let mut s = Vec::new();
    if a.spawn {
        s.push(VizSink::Spawn(crate::service::setup_viewer()));
    }
    if let Some(url) = &a.connect {
        s.push(VizSink::Connect(url.clone()));
    }
    if let Some(bind) = &a.serve {
        s.push(VizSink::Serve { bind: bind.clone() });
    }
    match (&a.save, a.no_rrd) {
        (Some(p), _) => s.push(VizSink::File(p.clone())),
        (None, false) if s.is_empty() => s.push(VizSink::File(out.join("bodyfuse.rrd"))),
        _ => {}
    }
    s
}

/// Finishes a command that ran a job: a summary line, and the exit code.
fn finish(outcome: &crate::service::RunOutcome) -> anyhow::Result<()> {
    let s = &outcome.summary;
    println!(
        "{} frame set(s) in {:.1} s ({:.2} frame sets/s), {} dropped, {} unreadable; report {}",
        s.stats.frames_done,
        s.stats.elapsed_s,
        s.stats.fps(),
        s.stats.frames_dropped,
        s.stats.frames_unreadable,
        outcome.report_path.display()
    );
    for e in &s.stats.source_errors {
        eprintln!("    {e}");
    }
    if s.stats.frames_done > 0 && s.stats.frames_all_views_failed == s.stats.frames_done {
        bail!("every view of every frame set failed (see {})", outcome.report_path.display());
    }
    let code = exit_code(&s.stop);
    if code != 0 {
        println!("stopped by signal {} after frame {:?}", code - 128, s.stats.last_frame);
        std::process::exit(code);
    }
    Ok(())
}

pub fn stop_flag() -> anyhow::Result<StopFlag> {
    let stop = StopFlag::new();
    stop.install_signal_handlers().context("installing the SIGINT/SIGTERM handlers")?;
    Ok(stop)
}

/// `bodyfuse run`.
pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let job = Job::open(&a.job.spec())?;
    let out = job.default_out(a.job.out.as_deref());
    let opts = RunOptions {
        sinks: viewer_sinks(&a.viewer, &out),
        pace: if a.realtime {
            Pace::Realtime { fps: job.fps() }
        } else {
            Pace::AsFastAsPossible
        },
        source: if a.repeat { SourceMode::Loop } else { SourceMode::Once },
        write_frames: true,
        evaluate: false,
        linger: a.viewer.serve.is_some(),
        stop: stop_flag()?,
        out,
    };
    println!(
        "{}: {} camera(s), {} frame(s) selected; parser {}, detector {}; output {}",
        job.rec.root().display(),
        job.rec.rig().cameras.len(),
        job.frames.len(),
        job.parser_name,
        job.detector_name,
        opts.out.display()
    );
    let outcome = run_job(&job, &opts, &mut progress((!a.repeat).then_some(job.frames.len())))?;
    finish(&outcome)
}

/// `bodyfuse eval`.
pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    let job = Job::open(&a.job.spec())?;
    if !job.rec.has_ground_truth() {
        bail!(
            "{}: no ground_truth/ folder: eval needs a recording with ground truth (e.g. from `bodyfuse simulate`)",
            job.rec.root().display()
        );
    }
    let opts = RunOptions {
        out: job.default_out(a.job.out.as_deref()),
        sinks: Vec::new(),
        pace: Pace::AsFastAsPossible,
        source: SourceMode::Once,
        write_frames: false,
        evaluate: true,
        linger: false,
        stop: stop_flag()?,
    };
    let outcome = run_job(&job, &opts, &mut progress(Some(job.frames.len())))?;
    if let Some(m) = &outcome.metrics {
        println!("\n{}", crate::eval::table(m));
        println!(
            "wrote {} and {}",
            opts.out.join("metrics.json").display(),
            opts.out.join("metrics.md").display()
        );
    }
    finish(&outcome)
}

/// `bodyfuse bench`.
pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    let job = Job::open(&a.job.spec())?;
    let n = job.frames.len() * a.repeat.max(1);
    println!(
        "bench {}: {} camera(s), {} frame set(s) × {}; parser {}, detector {}, fit {}, label refinement {}",
        job.rec.root().display(),
        job.rec.rig().cameras.len(),
        job.frames.len(),
        a.repeat.max(1),
        job.parser_name,
        job.detector_name,
        if job.model.is_some() { "on" } else { "off" },
        if a.refine { "on" } else { "off" }
    );
    let report = crate::service::bench::bench_job(&job, n, a.sequential, a.refine)?;
    for r in &report {
        println!("{r}");
    }
    if let Some(out) = &a.job.out {
        std::fs::create_dir_all(out)?;
        crate::io::write_json(&out.join("bench.json"), &report)?;
    }
    Ok(())
}

/// `bodyfuse serve`.
pub fn serve(a: ServeArgs) -> anyhow::Result<()> {
    let cfg = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading service config {}", p.display()))?;
            ServiceConfig::from_yaml_str(&text).map_err(|e| anyhow::anyhow!("service config {}: {e}", p.display()))?
        }
        None => ServiceConfig::default(),
    };
    let stop = stop_flag()?;
    match crate::service::serve(&cfg, &stop, &mut progress(None))? {
        Some(outcome) => finish(&outcome),
        None => {
            let sig = stop.signal().unwrap_or(0);
            println!("stopped by signal {sig} before the first frame set arrived");
            std::process::exit(128 + sig as i32)
        }
    }
}

/// `bodyfuse config`.
pub fn config(a: ConfigArgs) -> anyhow::Result<()> {
    if a.print_default {
        print!("{}", ServiceConfig::default_yaml());
        return Ok(());
    }
    bail!("nothing to do: pass --print-default")
}
