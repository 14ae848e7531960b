//! bodyfuse as a job and a service: opening a recording with its parser, detector, body model
//! and configs ([`Job::open`]), running the pipeline over it with the stages pipelined
//! ([`run::run_stream`]) while writing the per-frame outputs ([`outputs`]), streaming to Rerun
//! ([`viewer`] → [`crate::viz`]) and writing the report as it goes; evaluating against ground
//! truth ([`crate::eval::Evaluator`]); timing the stages ([`bench`]). The CLI commands are
//! argument parsing plus calls into this module.

pub mod bench;
pub mod config;
pub mod outputs;
pub mod run;
pub mod sinks;
pub mod viewer;

pub use run::{run_stream, Pace, RunStats, RunSummary, StopFlag, StopReason};

use crate::body::BodyModel;
use crate::fit::FitConfig;
use crate::parse::{open_detector, open_parser, Detector, InstanceBoxDetector, Parser, ParserChoice, RuntimeConfig};
use crate::pipeline::{FitStage, FrameInput, Pipeline, PipelineConfig, RecordingSource, TruthInputs};
use crate::recording::Recording;
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};

/// What a job runs on and with (the options `run`, `eval`, `bench` and `serve` share).
#[derive(Clone, Debug, Default)]
pub struct JobSpec {
    pub recording: PathBuf,
    /// Pipeline config YAML (None: defaults).
    pub config: Option<PathBuf>,
    /// `bodypix`, `masks` or a parser spec YAML.
    pub parser: String,
    /// `yolox`, `gt` or a detector spec YAML (None: `gt` with `masks` on a recording with
    /// ground truth, else `yolox`).
    pub detector: Option<String>,
    /// Frame selection (`all`, `N`, `A..B`, `A..=B`, `a,b,c`).
    pub frames: String,
    pub ort_library: Option<PathBuf>,
    /// Body model npz (None: the shipped Anny model or $BODYFUSE_MODEL).
    pub model: Option<PathBuf>,
    pub fit_config: Option<PathBuf>,
    pub no_fit: bool,
    /// With a ROS 2 bag as `recording`: the topic mapping file.
    pub topics: Option<PathBuf>,
}

/// A ROS 2 bag a job reads its frame sets from.
#[derive(Clone, Debug)]
pub struct BagInput {
    pub path: PathBuf,
    pub map: crate::net::ros2::TopicMap,
}

impl BagInput {
    /// Opens the bag `path` with the mapping `topics`: the rig it names, and a recording of the
    /// bag's frame sets (counted by reading the bag once).
    fn open(path: &Path, topics: Option<&Path>) -> anyhow::Result<(BagInput, Recording)> {
        let topics = topics.with_context(|| format!("{}: a ROS 2 bag needs --topics <mapping.yaml>", path.display()))?;
        let map = crate::net::ros2::TopicMap::load(topics).map_err(anyhow::Error::msg)?;
        let rig_path = map
            .rig
            .clone()
            .with_context(|| format!("{}: names no rig (`rig: rig.yaml`), which a bag needs", topics.display()))?;
        let rig =
            crate::calib::Rig::load(&rig_path).with_context(|| format!("rig {} (named in {})", rig_path.display(), topics.display()))?;
        let count = crate::bag::BagFrames::count(path, &map, &rig)?;
        if let Some(e) = &count.error {
            eprintln!("warning: {e}; the {} frame set(s) before it are used", count.frame_sets);
        }
        let fps = match count.frame_sets {
            n if n > 1 && count.last_stamp_s > count.first_stamp_s => (n - 1) as f64 / (count.last_stamp_s - count.first_stamp_s),
            _ => 30.0,
        };
        let rec = Recording::stream(path, rig, count.frame_sets, fps);
        Ok((
            BagInput {
                path: path.to_owned(),
                map,
            },
            rec,
        ))
    }
}

/// The pipeline config of a YAML file (None: the defaults), validated.
pub fn load_pipeline_config(path: Option<&Path>) -> anyhow::Result<PipelineConfig> {
    let cfg: PipelineConfig = match path {
        Some(p) => read_yaml(p, "config")?,
        None => PipelineConfig::default(),
    };
    cfg.validate()
        .with_context(|| format!("config {}", path.unwrap_or(Path::new("(defaults)")).display()))?;
    Ok(cfg)
}

/// The body model (with its file name) and fitter config a job fits with; None with `no_fit`.
pub fn load_fit(model: Option<&Path>, fit_config: Option<&Path>, no_fit: bool) -> anyhow::Result<Option<(BodyModel, String, FitConfig)>> {
    if no_fit {
        return Ok(None);
    }
    let (model, name) = match model {
        Some(p) => (
            BodyModel::load_npz(p).with_context(|| format!("loading body model {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (
            BodyModel::load_default().context("loading the default body model (models/anny/anny.npz; pass --model)")?,
            crate::body::default_model_path().display().to_string(),
        ),
    };
    let cfg: FitConfig = match fit_config {
        Some(p) => read_yaml(p, "fit config")?,
        None => FitConfig::default(),
    };
    cfg.validate().context("fit config")?;
    Ok(Some((model, name, cfg)))
}

/// A job opened: the recording, the models and the validated configs.
pub struct Job {
    pub rec: Recording,
    pub cfg: PipelineConfig,
    pub parser: Box<dyn Parser>,
    pub parser_name: String,
    pub detector: Box<dyn Detector>,
    pub detector_name: String,
    /// The ground truth the frame source hands the views (for `masks` and `gt`).
    pub truth: TruthInputs,
    pub frames: Vec<usize>,
    /// The body model and its file name (None: no fit).
    pub model: Option<(BodyModel, String)>,
    pub fit_cfg: FitConfig,
    /// Set when the recording is a ROS 2 bag.
    pub bag: Option<BagInput>,
}

/// Parses a frame selection against `n` frames: `all`, `N`, `A..B` (B excluded, either end may be
/// left out), `A..=B`, or a list `a,b,c`. A frame past the end, an empty selection or a frame
/// named twice is an error naming the selection; nothing is allocated before the bounds are
/// checked.
pub fn parse_frames(spec: &str, n: usize) -> anyhow::Result<Vec<usize>> {
    let s = spec.trim();
    let num = |t: &str| {
        t.trim()
            .parse::<usize>()
            .with_context(|| format!("--frames {spec}: '{}' is not a frame index", t.trim()))
    };
    let past = |f: usize| anyhow::anyhow!("--frames {spec}: frame {f} is past the recording's last frame ({n} frames)");
    let range = |a: usize, end: usize| -> anyhow::Result<Vec<usize>> {
        // `end` excluded.
        if end > n {
            return Err(past(n.max(a)));
        }
        if a >= end {
            bail!("--frames {spec}: selects no frame");
        }
        Ok((a..end).collect())
    };
    let v: Vec<usize> = if s == "all" {
        if n == 0 {
            bail!("--frames {spec}: the recording has no frames");
        }
        (0..n).collect()
    } else if let Some((a, b)) = s.split_once("..=") {
        range(num(a)?, num(b)?.saturating_add(1))?
    } else if let Some((a, b)) = s.split_once("..") {
        let a = if a.trim().is_empty() { 0 } else { num(a)? };
        let b = if b.trim().is_empty() { n } else { num(b)? };
        range(a, b)?
    } else {
        let v = s.split(',').map(num).collect::<Result<Vec<_>, _>>()?;
        if let Some(&bad) = v.iter().find(|&&f| f >= n) {
            return Err(past(bad));
        }
        let mut seen = std::collections::HashSet::new();
        if let Some(&twice) = v.iter().find(|&&f| !seen.insert(f)) {
            bail!("--frames {spec}: frame {twice} is named twice");
        }
        v
    };
    Ok(v)
}

fn read_yaml<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {what} {}", path.display()))?;
    serde_norway::from_str(&text).with_context(|| format!("{what} {}", path.display()))
}

impl Job {
    pub fn open(a: &JobSpec) -> anyhow::Result<Job> {
        let is_bag = a.recording.is_file() && a.recording.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
        let (bag, rec) = if is_bag {
            let (b, r) = BagInput::open(&a.recording, a.topics.as_deref())?;
            (Some(b), r)
        } else {
            let r = Recording::open(&a.recording).with_context(|| format!("opening recording {}", a.recording.display()))?;
            (None, r)
        };
        let cfg = load_pipeline_config(a.config.as_deref())?;
        let runtime = RuntimeConfig {
            ort_library: a.ort_library.clone(),
            ..Default::default()
        };
        let choice: ParserChoice = a.parser.parse().unwrap_or(ParserChoice::BodyPix);
        let parser = open_parser(&choice, &runtime).with_context(|| format!("opening parser '{}'", a.parser))?;
        let has_gt = rec.has_ground_truth();
        let det = a.detector.clone().unwrap_or_else(|| {
            if choice == ParserChoice::Masks && has_gt {
                "gt".into()
            } else {
                "yolox".into()
            }
        });
        let detector: Box<dyn Detector> = match det.as_str() {
            "gt" => {
                if !has_gt {
                    bail!("--detector gt needs a recording with ground_truth/");
                }
                Box::new(InstanceBoxDetector)
            }
            "yolox" => Box::new(open_detector(None, &runtime).context("opening the YOLOX detector")?),
            p => Box::new(open_detector(Some(Path::new(p)), &runtime).with_context(|| format!("opening detector spec {p}"))?),
        };
        let truth = TruthInputs {
            part_masks: choice == ParserChoice::Masks && has_gt,
            instances: det == "gt",
        };
        let frames = parse_frames(&a.frames, rec.num_frames())?;
        let (model, fit_cfg) = match load_fit(a.model.as_deref(), a.fit_config.as_deref(), a.no_fit)? {
            Some((m, name, cfg)) => (Some((m, name)), cfg),
            None => (None, FitConfig::default()),
        };
        Ok(Job {
            rec,
            cfg,
            parser_name: a.parser.clone(),
            parser,
            detector_name: det,
            detector,
            truth,
            frames,
            model,
            fit_cfg,
            bag,
        })
    }

    /// The pipeline of this job (the fitter's pose prior is learned here: ~1 s).
    pub fn pipeline(&self) -> anyhow::Result<Pipeline<'_>> {
        self.pipeline_with(self.cfg.refine_labels)
    }

    /// [`Self::pipeline`], with the refinement of the fused cloud's labels on or off (nothing
    /// needs it when no frame files are written and nothing is evaluated).
    pub fn pipeline_with(&self, refine_labels: bool) -> anyhow::Result<Pipeline<'_>> {
        let cfg = PipelineConfig {
            refine_labels,
            ..self.cfg.clone()
        };
        let fit = match &self.model {
            Some((m, _)) => {
                let stage = FitStage::new(m, self.fit_cfg.clone())?;
                if let Some(n) = &stage.note {
                    eprintln!("note: {n}");
                }
                Some(stage)
            }
            None => None,
        };
        Ok(Pipeline::new(
            self.rec.rig(),
            self.parser.as_ref(),
            self.detector.as_ref(),
            cfg,
            fit,
        )?)
    }

    /// The job's frame sets, read as they are asked for: the selection `times` times over
    /// (`usize::MAX`: until the consumer stops).
    pub fn source(&self, times: usize) -> Box<dyn Iterator<Item = Result<FrameInput, String>> + Send + '_> {
        if let Some(b) = &self.bag {
            return Box::new(self.bag_source(b, times));
        }
        let src = RecordingSource::new(&self.rec, self.truth);
        let frames = &self.frames;
        let n = frames.len().saturating_mul(times);
        Box::new((0..n).map(move |k| {
            let i = frames[k % frames.len()];
            src.frame(i).map_err(|e| format!("frame {i}: {e}"))
        }))
    }

    /// The selected frame sets of a bag, `times` times over (the bag read again each time).
    fn bag_source<'s>(&'s self, b: &'s BagInput, times: usize) -> impl Iterator<Item = Result<FrameInput, String>> + Send + 's {
        let selected: std::collections::HashSet<usize> = self.frames.iter().copied().collect();
        (0..times)
            .flat_map(move |_| -> Box<dyn Iterator<Item = Result<FrameInput, String>> + Send> {
                match crate::bag::BagFrames::open(&b.path, &b.map, self.rec.rig(), true) {
                    Ok(f) => Box::new(f.map(|r| r.map_err(|e| e.to_string()))),
                    Err(e) => Box::new(std::iter::once(Err(e.to_string()))),
                }
            })
            .filter(move |r| r.as_ref().map_or(true, |f| selected.contains(&f.index)))
    }

    /// Frame sets of the recording folder as they appear: frame set k is taken once every
    /// camera's colour and depth image for k exist and have been unchanged for `settle_s`; the
    /// folder is looked at every `poll_interval_s`. Ends when `stop` is set.
    pub fn folder_source(
        &self,
        poll_interval_s: f64,
        settle_s: f64,
        stop: StopFlag,
    ) -> impl Iterator<Item = Result<FrameInput, String>> + Send + '_ {
        let root = self.rec.root().to_owned();
        let truth = self.truth;
        let mut k = self.frames.first().copied().unwrap_or(0);
        let mut rec: Option<Recording> = None;
        std::iter::from_fn(move || loop {
            if stop.signal().is_some() {
                return None;
            }
            if rec.as_ref().is_none_or(|r| k >= r.num_frames()) {
                rec = Recording::open(&root).ok();
            }
            if let Some(r) = rec.as_ref().filter(|r| k < r.num_frames() && frame_settled(r, k, settle_s)) {
                let f = RecordingSource::new(r, truth).frame(k).map_err(|e| format!("frame {k}: {e}"));
                k += 1;
                return Some(f);
            }
            std::thread::sleep(std::time::Duration::from_secs_f64(poll_interval_s));
        })
    }

    pub fn body_model(&self) -> Option<&BodyModel> {
        self.model.as_ref().map(|m| &m.0)
    }

    /// The recording's frame rate (recording.yaml `fps`, else from timestamps, else 30).
    pub fn fps(&self) -> f64 {
        self.rec.info().fps.unwrap_or(30.0)
    }

    /// `out/<recording name>` unless given.
    pub fn default_out(&self, out: Option<&Path>) -> PathBuf {
        out.map(Path::to_owned).unwrap_or_else(|| {
            PathBuf::from("out").join(
                self.rec
                    .root()
                    .file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "recording".into()),
            )
        })
    }
}

/// Where [`run_job`]'s frame sets come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SourceMode {
    /// The job's frame selection, once.
    Once,
    /// The selection over and over, until stopped.
    Loop,
    /// The recording folder as a capture program fills it (see
    /// [`config::SourceConfig::Folder`]), until stopped.
    Folder { poll_interval_s: f64, settle_s: f64 },
}

/// The Rerun viewer that `tools/setup.sh` installs (`.py/rerun_sdk/rerun_cli/rerun` beside the
/// working directory or the executable and its parents), for `--spawn`; None: `rerun` on PATH.
pub fn setup_viewer() -> Option<PathBuf> {
    crate::parse::runtime::default_search_roots()
        .into_iter()
        .map(|r| r.join(".py/rerun_sdk/rerun_cli/rerun"))
        .find(|p| p.is_file())
}

/// How [`run_job`] runs and what it writes.
pub struct RunOptions {
    /// Output folder (report, per-frame files, metrics).
    pub out: PathBuf,
    /// Where the viewer data goes (empty: nowhere).
    pub sinks: Vec<crate::viz::VizSink>,
    pub pace: Pace,
    /// Where the frame sets come from.
    pub source: SourceMode,
    /// Write the per-frame files (`frames/`).
    pub write_frames: bool,
    /// Evaluate against the recording's ground truth (`metrics.json`, `metrics.md`).
    pub evaluate: bool,
    /// With a `Serve` sink: when the source ends, keep serving the stream to viewers until
    /// `stop` is set (the run still counts as complete).
    pub linger: bool,
    pub stop: StopFlag,
}

/// What [`run_job`] did.
pub struct RunOutcome {
    pub summary: RunSummary,
    pub metrics: Option<crate::eval::Metrics>,
    /// Where a viewer can connect, with the `Serve` sink.
    pub serve_url: Option<String>,
    pub report_path: PathBuf,
}

#[derive(serde::Serialize)]
struct ReportFile<'a> {
    summary: &'a RunSummary,
    parser: &'a str,
    detector: &'a str,
    /// Every frame's report (absent for repeated runs: see report.jsonl).
    #[serde(skip_serializing_if = "Option::is_none")]
    frames: Option<&'a [crate::pipeline::FrameReport]>,
}

/// Every camera's colour and depth image of frame `k` exist and were last modified at least
/// `settle_s` ago (a capture program has finished writing them).
fn frame_settled(rec: &Recording, k: usize, settle_s: f64) -> bool {
    let settled = |p: Result<PathBuf, crate::recording::RecordingError>| {
        p.ok()
            .and_then(|p| std::fs::metadata(p).ok())
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age.as_secs_f64() >= settle_s)
    };
    (0..rec.num_cameras()).all(|c| settled(rec.color_path(c, k)) && settled(rec.depth_path(c, k)))
}

/// Runs `job` (see [`RunOptions`]); `progress` is called after each frame set. The report
/// (`report.jsonl`, a line per frame set as it finishes, and `report.json` at the end) says
/// where the run stopped, also when it was interrupted.
pub fn run_job(
    job: &Job,
    opts: &RunOptions,
    progress: &mut dyn FnMut(&crate::pipeline::FrameResult, &RunStats),
) -> anyhow::Result<RunOutcome> {
    let mut pipeline = job.pipeline_with(job.cfg.refine_labels && (opts.write_frames || opts.evaluate))?;
    let model = job.body_model();
    let rig = job.rec.rig();
    let mut sinks = sinks::FrameSinks::open(&sinks::SinkOptions {
        out: &opts.out,
        rig,
        model,
        scene_voxel_size_m: job.cfg.scene_voxel_size_m,
        box_margin_m: job.cfg.fusion.box_margin_m,
        write_frames: opts.write_frames,
        viewer: &opts.sinks,
    })?;
    let serve_url = sinks.serve_url();
    if let Some(u) = &serve_url {
        println!("viewer stream served at {u} (e.g. `rerun --connect {u}`)");
    }
    let mut eval = opts.evaluate.then(|| {
        let name = job.rec.root().display().to_string();
        crate::eval::Evaluator::new(
            &name,
            &job.parser_name,
            &job.detector_name,
            job.model.as_ref().map(|(m, n)| (m, n.clone())),
        )
    });
    let report_path = sinks.report_path().to_owned();
    let mut reports = Vec::new();
    let keep_frames = opts.source == SourceMode::Once;
    let on_frame = |r: &crate::pipeline::FrameResult, stats: &RunStats| -> anyhow::Result<()> {
        sinks.frame(r, &r.report, stats.frames_dropped)?;
        if let Some(e) = &mut eval {
            e.add(r, &crate::eval::FrameTruth::from_recording(&job.rec, r));
        }
        if keep_frames {
            reports.push(r.report.clone());
        }
        progress(r, stats);
        Ok(())
    };
    let result = match opts.source {
        SourceMode::Once => run_stream(&mut pipeline, job.source(1), opts.pace, &opts.stop, on_frame),
        SourceMode::Loop => run_stream(&mut pipeline, job.source(usize::MAX), opts.pace, &opts.stop, on_frame),
        SourceMode::Folder { poll_interval_s, settle_s } => run_stream(
            &mut pipeline,
            job.folder_source(poll_interval_s, settle_s, opts.stop.clone()),
            Pace::AsFastAsPossible,
            &opts.stop,
            on_frame,
        ),
    };
    // A served stream stays up for viewers after a complete run, until SIGINT/SIGTERM.
    if opts.linger
        && serve_url.is_some()
        && matches!(
            result,
            Ok(RunSummary {
                stop: StopReason::EndOfSource,
                ..
            })
        )
    {
        println!(
            "the run is done; still serving the viewer stream at {} until Ctrl-C",
            serve_url.as_deref().unwrap_or("")
        );
        while opts.stop.signal().is_none() {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }
    // Whatever happened, close the viewer stream and write the report of what was done.
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            let lines = sinks.lines_path().to_owned();
            sinks.abandon();
            return Err(e.context(format!("the run stopped; {} holds the frame sets done", lines.display())));
        }
    };
    sinks.close(
        &summary,
        &ReportFile {
            summary: &summary,
            parser: &job.parser_name,
            detector: &job.detector_name,
            frames: keep_frames.then_some(reports.as_slice()),
        },
    )?;
    let metrics = eval.map(|e| e.finish());
    if let Some(m) = &metrics {
        crate::io::write_json(&opts.out.join("metrics.json"), m)?;
        crate::io::write_bytes(&opts.out.join("metrics.md"), crate::eval::table(m).as_bytes())?;
    }
    Ok(RunOutcome {
        summary,
        metrics,
        serve_url,
        report_path,
    })
}

/// Waits until the folder a capture program fills is a recording (its `rig.yaml` valid and a
/// first frame written); false when `stop` was set first. A bad rig is an error at once.
fn wait_for_first_frame(path: &Path, poll_interval_s: f64, stop: &StopFlag) -> anyhow::Result<bool> {
    let mut said = false;
    loop {
        match Recording::open(path) {
            Ok(_) => return Ok(true),
            Err(crate::recording::RecordingError::NotARecording { .. }) if path.join("rig.yaml").is_file() => {
                crate::calib::Rig::load(&path.join("rig.yaml")).with_context(|| format!("the live folder {}", path.display()))?;
            }
            Err(e) => return Err(anyhow::Error::new(e).context(format!("the live folder {}", path.display()))),
        }
        if !said {
            println!("waiting for the first frame set in {}", path.display());
            said = true;
        }
        if stop.signal().is_some() {
            return Ok(false);
        }
        std::thread::sleep(std::time::Duration::from_secs_f64(poll_interval_s));
    }
}

/// `bodyfuse serve`: the service of `cfg` until its source ends or `stop` is set (None: stopped
/// before a live folder received its first frame set).
pub fn serve(
    cfg: &config::ServiceConfig,
    stop: &StopFlag,
    progress: &mut dyn FnMut(&crate::pipeline::FrameResult, &RunStats),
) -> anyhow::Result<Option<RunOutcome>> {
    use config::SourceConfig;
    if let SourceConfig::Folder { path, poll_interval_s, .. } = &cfg.source {
        if !wait_for_first_frame(path, *poll_interval_s, stop)? {
            return Ok(None);
        }
    }
    let path = match &cfg.source {
        SourceConfig::Recording { path, .. } | SourceConfig::Folder { path, .. } => path.clone(),
    };
    let job = Job::open(&JobSpec {
        recording: path,
        config: cfg.pipeline_config.clone(),
        parser: cfg.parser.clone(),
        detector: cfg.detector.clone(),
        frames: "all".into(),
        ort_library: cfg.ort_library.clone(),
        model: cfg.model.clone(),
        fit_config: cfg.fit_config.clone(),
        no_fit: cfg.no_fit,
        topics: None,
    })?;
    let source = match &cfg.source {
        SourceConfig::Recording { r#loop: true, .. } => SourceMode::Loop,
        SourceConfig::Recording { .. } => SourceMode::Once,
        SourceConfig::Folder {
            poll_interval_s, settle_s, ..
        } => SourceMode::Folder {
            poll_interval_s: *poll_interval_s,
            settle_s: *settle_s,
        },
    };
    let v = &cfg.viewer;
    let mut sinks = Vec::new();
    if v.spawn {
        sinks.push(crate::viz::VizSink::Spawn(setup_viewer()));
    }
    if let Some(u) = &v.connect {
        sinks.push(crate::viz::VizSink::Connect(u.clone()));
    }
    if let Some(b) = &v.serve {
        sinks.push(crate::viz::VizSink::Serve { bind: b.clone() });
    }
    if let Some(p) = &v.save {
        sinks.push(crate::viz::VizSink::File(p.clone()));
    }
    let opts = RunOptions {
        out: cfg.out.clone(),
        sinks,
        pace: if cfg.realtime {
            Pace::Realtime { fps: job.fps() }
        } else {
            Pace::AsFastAsPossible
        },
        source,
        write_frames: cfg.write_frames,
        evaluate: false,
        linger: false,
        stop: stop.clone(),
    };
    run_job(&job, &opts, progress).map(Some)
}
