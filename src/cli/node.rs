//! `bodyfuse node camera|fusion`: bodyfuse on a camera network over Zenoh ([`crate::net`]).

use super::run::{exit_code, stop_flag, viewer_sinks, BodyFitArgs, StageArgs, ViewerArgs};
use crate::calib::Rig;
use crate::net::camera_node::{run_camera_node, Feed, RecordingFeed};
use crate::net::feeds::{LiveEnd, RgbdFeed, Ros2Feed};
use crate::net::fusion_node::{persons_payload, run_fusion_node, FusedSet, FusionNodeOptions, FusionNodeSummary};
use crate::net::group::GroupConfig;
use crate::net::ros2::TopicMap;
use crate::net::session::DEFAULT_FUSION_PORT;
use crate::net::{NetConfig, Session};
use crate::pipeline::{CameraStage, FusionStage, PipelineConfig};
use crate::service::sinks::{FrameSinks, SinkOptions};
use crate::service::{Job, JobSpec};
use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Args, Debug)]
pub struct NodeArgs {
    #[command(subcommand)]
    pub command: NodeCommand,
}

#[derive(Subcommand, Debug)]
pub enum NodeCommand {
    /// One camera's stage: frames in, view results published on bodyfuse/<site>/cam/<id>/view.
    Camera(CameraNodeArgs),
    /// The fusion stage: view results in, fused persons and fits out (bodyfuse/<site>/persons,
    /// Rerun, files).
    Fusion(FusionNodeArgs),
    /// A fusion node and one camera node per rig camera as processes on loopback, replaying a
    /// recording: latency, throughput, bytes per view.
    Bench(NodeBenchArgs),
}

/// How a node joins the Zenoh network.
#[derive(Args, Debug, Clone)]
pub struct ZenohArgs {
    /// The deployment's name (the second chunk of every key).
    #[arg(long, default_value = "default")]
    pub site: String,
    /// Zenoh configuration file (JSON5, Zenoh's own format). Default: a peer on loopback only,
    /// without multicast scouting.
    #[arg(long)]
    pub zenoh: Option<PathBuf>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7448 on a LAN.
    #[arg(long)]
    pub zenoh_listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable): the fusion node, or a router.
    #[arg(long)]
    pub zenoh_connect: Vec<String>,
}

impl ZenohArgs {
    /// The session config; without a file or endpoints, `default_listen` / `default_connect`.
    fn net(&self, default_listen: &[String], default_connect: &[String]) -> NetConfig {
        let defaults = self.zenoh.is_none();
        let pick = |given: &[String], default: &[String]| {
            if given.is_empty() && defaults {
                default.to_vec()
            } else {
                given.to_vec()
            }
        };
        NetConfig {
            zenoh_config: self.zenoh.clone(),
            listen: pick(&self.zenoh_listen, default_listen),
            connect: pick(&self.zenoh_connect, default_connect),
        }
    }
}

fn fusion_endpoint() -> String {
    format!("tcp/127.0.0.1:{DEFAULT_FUSION_PORT}")
}

#[derive(Args, Debug)]
pub struct CameraNodeArgs {
    /// The rig (default with a recording source: the recording's rig.yaml).
    #[arg(long)]
    pub rig: Option<PathBuf>,
    /// The rig camera this node runs.
    #[arg(long)]
    pub camera: String,
    /// Where the frames come from: a recording folder (replayed at its frame rate), `zenoh`
    /// (RGB-D frames on bodyfuse/<site>/cam/<id>/rgbd), or `ros2` (the camera's ROS 2 topics
    /// named in --topics).
    #[arg(long)]
    pub source: String,
    /// Topic mapping YAML (for --source ros2).
    #[arg(long)]
    pub topics: Option<PathBuf>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub stage: StageArgs,
    /// Recording source: frames to replay (`all`, `N`, `A..B`, …).
    #[arg(long, default_value = "all")]
    pub frames: String,
    /// Recording source: replay rate in frames per second (default: the recording's; 0: as fast
    /// as the node goes).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Recording source: replay the selection over and over until stopped.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Recording source: start the replay at this Unix time (ms), so that the camera nodes of
    /// one rig replay in step (default: as soon as a fusion node is seen).
    #[arg(long)]
    pub start_at_unix_ms: Option<u64>,
    /// Seconds to wait for a fusion node before the first frame.
    #[arg(long, default_value_t = 10.0)]
    pub wait_subscriber_s: f64,
    /// Live sources: stop after this long without a frame, once one came.
    #[arg(long)]
    pub idle_exit_s: Option<f64>,
    /// Live sources: stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Write the node's figures (published, skipped, bytes per view, stage time) as JSON here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct FusionNodeArgs {
    /// The rig.
    #[arg(long)]
    pub rig: PathBuf,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Output folder (report.json, report.jsonl, frames/ with --write-frames).
    #[arg(long, default_value = "out/fusion")]
    pub out: PathBuf,
    /// Write the per-frame files (clouds, persons, fits) as `run` does.
    #[arg(long)]
    pub write_frames: bool,
    #[command(flatten)]
    pub viewer: ViewerArgs,
    /// Pipeline config YAML (fusion, tracking).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub fit: BodyFitArgs,
    /// Views within this many milliseconds of each other are one frame set.
    #[arg(long, default_value_t = 10.0)]
    pub tolerance_ms: f64,
    /// A frame set is fused this many milliseconds after its first view, complete or not.
    #[arg(long, default_value_t = 500.0)]
    pub deadline_ms: f64,
    /// Stop after this long without a view, once one came.
    #[arg(long)]
    pub idle_exit_s: Option<f64>,
}

pub fn run(a: NodeArgs) -> anyhow::Result<()> {
    match a.command {
        NodeCommand::Camera(c) => camera(c),
        NodeCommand::Fusion(f) => fusion(f),
        NodeCommand::Bench(b) => bench(b),
    }
}

fn load_rig(p: &Path) -> anyhow::Result<Rig> {
    Rig::load(p).with_context(|| format!("rig {}", p.display()))
}

fn camera_index(rig: &Rig, id: &str, rig_name: &str) -> anyhow::Result<usize> {
    rig.cameras.iter().position(|c| c.id == id).with_context(|| {
        format!(
            "--camera {id}: {rig_name} has no such camera (its cameras: {})",
            rig.cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>().join(", ")
        )
    })
}

/// `bodyfuse node camera`.
fn camera(a: CameraNodeArgs) -> anyhow::Result<()> {
    crate::net::check_chunk("--site", &a.zenoh.site)?;
    crate::net::check_chunk("--camera", &a.camera)?;
    let stop = stop_flag()?;
    let live = matches!(a.source.as_str(), "zenoh" | "ros2");
    // A recording source opens as a job (its parser, detector and ground truth); a live one
    // opens the models on their own.
    let job = if live {
        None
    } else {
        Some(Job::open(&JobSpec {
            recording: PathBuf::from(&a.source),
            config: a.stage.config.clone(),
            parser: a.stage.parser.clone(),
            detector: a.stage.detector.clone(),
            frames: a.frames.clone(),
            ort_library: a.stage.ort_library.clone(),
            no_fit: true,
            ..Default::default()
        })?)
    };
    let rig = match (&a.rig, &job) {
        (Some(p), _) => load_rig(p)?,
        (None, Some(j)) => j.rec.rig().clone(),
        (None, None) => bail!("--rig is needed with --source {}", a.source),
    };
    let rig_name = a
        .rig
        .as_ref()
        .map_or_else(|| "the recording's rig".to_owned(), |p| p.display().to_string());
    let cam = camera_index(&rig, &a.camera, &rig_name)?;
    let live_models = if live { Some(LiveModels::open(&a.stage)?) } else { None };
    let (parser, detector, cfg): (&dyn crate::parse::Parser, &dyn crate::parse::Detector, PipelineConfig) = match (&job, &live_models) {
        (Some(j), _) => (j.parser.as_ref(), j.detector.as_ref(), j.cfg.clone()),
        (None, Some(m)) => (m.parser.as_ref(), m.detector.as_ref(), m.cfg.clone()),
        (None, None) => unreachable!("a job or live models are opened above"),
    };
    let stage = CameraStage::new(cam, rig.cameras[cam].clone(), parser, detector, cfg.camera());
    let session = Session::open(&a.zenoh.net(&["tcp/127.0.0.1:0".into()], &[fusion_endpoint()]))?;
    let key = crate::net::view_key(&a.zenoh.site, &a.camera);
    let publisher = session.publisher(&key)?;
    let end = LiveEnd {
        idle_exit_s: a.idle_exit_s,
        max_frames: a.max_frames,
    };
    let limits = crate::limits::Limits::DEFAULT;
    let mut feed: Box<dyn Feed + '_> = match (a.source.as_str(), &job) {
        ("zenoh", _) => {
            let k = crate::net::rgbd_key(&a.zenoh.site, &a.camera);
            println!("camera {}: frames from {k}", a.camera);
            Box::new(RgbdFeed::new(&session, &k, cam, limits, end)?)
        }
        ("ros2", _) => {
            let p = a.topics.as_ref().context("--source ros2 needs --topics <mapping.yaml>")?;
            let map = TopicMap::load(p).map_err(anyhow::Error::msg)?;
            let topics = map
                .cameras
                .get(&a.camera)
                .with_context(|| format!("{}: no entry for camera `{}`", p.display(), a.camera))?;
            println!(
                "camera {}: ROS 2 topics {} and {} ({:?} layout)",
                a.camera, topics.color, topics.depth, map.layout
            );
            Box::new(Ros2Feed::new(
                &session,
                map.layout,
                map.domain_id,
                topics,
                map.sync_tolerance_s,
                cam,
                &rig.cameras[cam],
                &limits,
                end,
            )?)
        }
        (_, Some(j)) => {
            let fps = a.fps.unwrap_or_else(|| j.fps());
            let times = if a.repeat { usize::MAX } else { 1 };
            let src = crate::pipeline::RecordingSource::new(&j.rec, j.truth);
            let start = a.start_at_unix_ms.map(|ms| ms.saturating_mul(1_000_000));
            Box::new(RecordingFeed::new(src, cam, j.frames.clone(), times, fps, j.fps()).starting_at(start))
        }
        (_, None) => unreachable!("a recording source opens a job above"),
    };
    println!("camera {}: publishing on {key}; parser {}", a.camera, a.stage.parser);
    let stats = run_camera_node(
        &stage,
        feed.as_mut(),
        &publisher,
        Duration::from_secs_f64(a.wait_subscriber_s.max(0.0)),
        &stop,
    );
    if !stats.subscriber_seen {
        eprintln!(
            "camera {}: no fusion node was seen within {} s (published anyway)",
            a.camera, a.wait_subscriber_s
        );
    }
    println!("{}", serde_json::to_string(&stats)?);
    if let Some(p) = &a.report {
        crate::io::write_json(p, &stats)?;
    }
    let code = match stop.signal() {
        Some(s) => exit_code(&crate::service::StopReason::Signal { signal: s }),
        None => 0,
    };
    if code != 0 {
        std::process::exit(code);
    }
    Ok(())
}

/// The camera stage's models for a live source.
struct LiveModels {
    parser: Box<dyn crate::parse::Parser>,
    detector: Box<dyn crate::parse::Detector>,
    cfg: PipelineConfig,
}

impl LiveModels {
    fn open(a: &StageArgs) -> anyhow::Result<LiveModels> {
        use crate::parse::{open_detector, open_parser, ParserChoice, RuntimeConfig};
        let runtime = RuntimeConfig {
            ort_library: a.ort_library.clone(),
            ..Default::default()
        };
        let choice: ParserChoice = a.parser.parse().unwrap_or(ParserChoice::BodyPix);
        if choice == ParserChoice::Masks || a.detector.as_deref() == Some("gt") {
            bail!("--parser masks and --detector gt need a recording's ground truth; a live source has none");
        }
        let parser = open_parser(&choice, &runtime).with_context(|| format!("opening parser '{}'", a.parser))?;
        let detector =
            open_detector(a.detector.as_deref().filter(|d| *d != "yolox").map(Path::new), &runtime).context("opening the detector")?;
        let cfg = crate::service::load_pipeline_config(a.config.as_deref())?;
        Ok(LiveModels {
            parser,
            detector: Box::new(detector),
            cfg,
        })
    }
}

/// A line of the fusion node's report.jsonl: the frame report and how its frame set came.
#[derive(Serialize)]
struct FusionLine<'a> {
    #[serde(flatten)]
    report: &'a crate::pipeline::FrameReport,
    net: SetLine,
}

#[derive(Serialize)]
struct SetLine {
    release: crate::net::group::Release,
    missing: Vec<String>,
    capture_unix_ns: Option<u64>,
    published_unix_ns: u64,
    latency_ms: Option<f64>,
}

#[derive(Serialize)]
struct FusionReport<'a> {
    summary: &'a FusionNodeSummary,
    /// Persons messages that could not be published.
    persons_publish_errors: usize,
    site: &'a str,
    rig: String,
}

/// `bodyfuse node fusion`.
fn fusion(a: FusionNodeArgs) -> anyhow::Result<()> {
    crate::net::check_chunk("--site", &a.zenoh.site)?;
    let stop = stop_flag()?;
    let rig = load_rig(&a.rig)?;
    let cfg = crate::service::load_pipeline_config(a.config.as_deref())?;
    let cfg = PipelineConfig {
        refine_labels: cfg.refine_labels && a.write_frames,
        ..cfg
    };
    let fit = crate::service::load_fit(a.fit.model.as_deref(), a.fit.fit_config.as_deref(), a.fit.no_fit)?;
    let model = fit.as_ref().map(|(m, _, _)| m);
    let stage = match &fit {
        Some((m, _, c)) => Some(crate::pipeline::FitStage::new(m, c.clone())?),
        None => None,
    };
    let mut fusion = FusionStage::new(rig.clone(), cfg.clone(), stage);
    let net = a.zenoh.net(&[fusion_endpoint()], &[]);
    let session = Session::open(&net)?;
    let persons_key = crate::net::persons_key(&a.zenoh.site);
    let persons = session.publisher(&persons_key)?;
    let viewer = viewer_sinks(&a.viewer, &a.out);
    let mut sinks = FrameSinks::open(&SinkOptions {
        out: &a.out,
        rig: &rig,
        model,
        scene_voxel_size_m: cfg.scene_voxel_size_m,
        box_margin_m: cfg.fusion.box_margin_m,
        write_frames: a.write_frames,
        viewer: &viewer,
    })?;
    if let Some(u) = sinks.serve_url() {
        println!("viewer stream served at {u} (e.g. `rerun --connect {u}`)");
    }
    let mut opts = FusionNodeOptions::new(&a.zenoh.site, rig.cameras.len());
    opts.group = GroupConfig {
        tolerance_s: a.tolerance_ms.max(0.0) / 1000.0,
        deadline_s: a.deadline_ms.max(0.0) / 1000.0,
        ..GroupConfig::default()
    };
    opts.idle_exit_s = a.idle_exit_s;
    opts.stop = stop.clone();
    println!(
        "fusion node: {} camera(s), views from {}, persons on {persons_key}; listening on {}",
        rig.cameras.len(),
        crate::net::views_key(&a.zenoh.site),
        if net.listen.is_empty() {
            "the Zenoh config's endpoints".to_owned()
        } else {
            net.listen.join(", ")
        }
    );
    let site = a.zenoh.site.clone();
    let mut publish_errors = 0usize;
    let on_set = |s: &FusedSet| -> anyhow::Result<Option<u64>> {
        let (payload, published) = persons_payload(&site, s, &rig, model);
        // A failed publish is reported and the node goes on (the files and the viewer still get
        // the frame set).
        if let Err(e) = persons.put(payload, None) {
            publish_errors += 1;
            eprintln!("frame set {}: {e}", s.result.report.frame);
        }
        let missing: Vec<String> = s.missing.iter().filter_map(|&i| rig.cameras.get(i).map(|c| c.id.clone())).collect();
        let latency_ms = s.capture_unix_ns.map(|c| published.saturating_sub(c) as f64 / 1e6);
        let line = FusionLine {
            report: &s.result.report,
            net: SetLine {
                release: s.release,
                missing: missing.clone(),
                capture_unix_ns: s.capture_unix_ns,
                published_unix_ns: published,
                latency_ms,
            },
        };
        sinks.frame(s.result, &line, s.dropped)?;
        println!(
            "frame set {}: {} view(s){}, {} person(s), latency {}",
            s.result.report.frame,
            s.result.views.len(),
            if missing.is_empty() {
                String::new()
            } else {
                format!(" (missing {})", missing.join(", "))
            },
            s.result.report.persons,
            latency_ms.map_or_else(|| "n/a".into(), |l| format!("{l:.0} ms"))
        );
        Ok(Some(published))
    };
    let summary = run_fusion_node(&session, &mut fusion, &opts, on_set);
    let summary = match summary {
        Ok(s) => s,
        Err(e) => {
            sinks.abandon();
            return Err(e);
        }
    };
    let report = FusionReport {
        summary: &summary,
        persons_publish_errors: publish_errors,
        site: &a.zenoh.site,
        rig: a.rig.display().to_string(),
    };
    let report_path = sinks.report_path().to_owned();
    sinks.close(&summary, &report)?;
    println!(
        "fusion node: {} frame set(s) fused ({:.2}/s), {} dropped, {} view(s) received, {} refused; latency median {:.0} ms, p95 {:.0} ms; report {}",
        summary.sets_fused,
        summary.sets_per_s,
        summary.sets_dropped,
        summary.views_received,
        summary.refused.total(),
        summary.latency.median_ms,
        summary.latency.p95_ms,
        report_path.display()
    );
    for c in &summary.cameras {
        if c.counts.late + c.counts.absent + c.lost > 0 {
            println!(
                "  camera {}: {} fused, {} late, {} absent, {} lost",
                c.camera, c.counts.fused, c.counts.late, c.counts.absent, c.lost
            );
        }
    }
    let code = exit_code(&summary.stop);
    if code != 0 {
        std::process::exit(code);
    }
    Ok(())
}

#[derive(Args, Debug)]
pub struct NodeBenchArgs {
    /// The recording the camera nodes replay (one node per rig camera).
    pub recording: PathBuf,
    /// Output folder (the fusion node's report, each camera node's figures, net_bench.json).
    #[arg(long, default_value = "out/node-bench")]
    pub out: PathBuf,
    /// Replay rate of every camera node (frames per second).
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    /// Part parser of the camera nodes (`bodypix`, `masks`, or a spec YAML).
    #[arg(long, default_value = "masks")]
    pub parser: String,
    /// Frames to replay.
    #[arg(long, default_value = "all")]
    pub frames: String,
    /// The fusion node fuses and tracks only.
    #[arg(long)]
    pub no_fit: bool,
    /// The fusion node's grouping deadline (ms).
    #[arg(long, default_value_t = 500.0)]
    pub deadline_ms: f64,
}

/// The figures of one `node bench` run.
#[derive(Serialize)]
struct NodeBench {
    cameras: usize,
    fps_offered: f64,
    parser: String,
    fit: bool,
    frames_per_camera: usize,
    sets_fused: usize,
    sets_per_s: f64,
    sets_dropped: usize,
    latency_median_ms: f64,
    latency_p95_ms: f64,
    latency_max_ms: f64,
    views_skipped_by_cameras: usize,
    views_absent: usize,
    views_late: usize,
    bytes_per_view_mean: f64,
    camera_stage_ms_median: f64,
}

/// `bodyfuse node bench`: a fusion node and one camera node per rig camera as separate
/// processes on loopback, replaying a recording; prints latency, throughput and bytes per view.
pub fn bench(a: NodeBenchArgs) -> anyhow::Result<()> {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let exe = std::env::current_exe().context("locating the bodyfuse executable")?;
    let rec = crate::recording::Recording::open(&a.recording).with_context(|| format!("opening recording {}", a.recording.display()))?;
    let frames = crate::service::parse_frames(&a.frames, rec.num_frames())?.len();
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let site = format!("bench{}", std::process::id());
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let fusion_out = a.out.join("fusion");
    let mut fusion_cmd = Command::new(&exe);
    fusion_cmd
        .args([
            "node",
            "fusion",
            "--site",
            &site,
            "--zenoh-listen",
            &endpoint,
            "--no-rrd",
            "--idle-exit-s",
            "3",
        ])
        .arg("--rig")
        .arg(a.recording.join("rig.yaml"))
        .arg("--out")
        .arg(&fusion_out)
        .args(["--deadline-ms", &a.deadline_ms.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if a.no_fit {
        fusion_cmd.arg("--no-fit");
    }
    let mut fusion = fusion_cmd.spawn().context("starting the fusion node")?;
    let stdout = fusion.stdout.take().context("the fusion node's output")?;
    let mut lines = std::io::BufReader::new(stdout).lines();
    for l in lines.by_ref() {
        if l?.contains("listening on") {
            break;
        }
    }
    // Keep reading (and dropping) its per-frame lines so that it never blocks on a full pipe.
    let drain = std::thread::spawn(move || lines.for_each(drop));
    // Every camera node starts its replay at the same moment, as synchronised cameras capture.
    let start_ms = crate::net::message::unix_ns_now() / 1_000_000 + 3000 + 300 * rec.rig().cameras.len() as u64;
    let mut cams = Vec::new();
    for c in &rec.rig().cameras {
        let child = Command::new(&exe)
            .args(["node", "camera", "--camera", &c.id, "--site", &site, "--zenoh-connect", &endpoint])
            .arg("--source")
            .arg(&a.recording)
            .args(["--parser", &a.parser, "--fps", &a.fps.to_string(), "--frames", &a.frames])
            .args(["--start-at-unix-ms", &start_ms.to_string()])
            .arg("--report")
            .arg(a.out.join(format!("camera_{}.json", c.id)))
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("starting camera node {}", c.id))?;
        cams.push(child);
    }
    for mut c in cams {
        c.wait()?;
    }
    let status = fusion.wait()?;
    let _ = drain.join();
    if !status.success() {
        bail!("the fusion node failed ({status})");
    }
    let read = |p: PathBuf| -> anyhow::Result<serde_json::Value> {
        let t = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        Ok(serde_json::from_str(&t)?)
    };
    let report = read(fusion_out.join("report.json"))?;
    let s = &report["summary"];
    let cam_stats: Vec<serde_json::Value> = rec
        .rig()
        .cameras
        .iter()
        .map(|c| read(a.out.join(format!("camera_{}.json", c.id))))
        .collect::<anyhow::Result<_>>()?;
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let u = |v: &serde_json::Value| v.as_u64().unwrap_or(0) as usize;
    let mean = |k: &str| cam_stats.iter().map(|c| f(&c[k])).sum::<f64>() / cam_stats.len().max(1) as f64;
    let per_cam = |k: &str| s["cameras"].as_array().map_or(0, |v| v.iter().map(|c| u(&c[k])).sum());
    let b = NodeBench {
        cameras: rec.rig().cameras.len(),
        fps_offered: a.fps,
        parser: a.parser.clone(),
        fit: !a.no_fit,
        frames_per_camera: frames,
        sets_fused: u(&s["sets_fused"]),
        sets_per_s: f(&s["sets_per_s"]),
        sets_dropped: u(&s["sets_dropped"]),
        latency_median_ms: f(&s["latency"]["median_ms"]),
        latency_p95_ms: f(&s["latency"]["p95_ms"]),
        latency_max_ms: f(&s["latency"]["max_ms"]),
        views_skipped_by_cameras: cam_stats.iter().map(|c| u(&c["skipped"])).sum(),
        views_absent: per_cam("absent"),
        views_late: per_cam("late"),
        bytes_per_view_mean: mean("bytes_per_view_mean"),
        camera_stage_ms_median: mean("camera_stage_ms_median"),
    };
    crate::io::write_json(&a.out.join("net_bench.json"), &b)?;
    println!(
        "node bench {}: {} camera node(s) at {} fps, parser {}, fit {}",
        a.recording.display(),
        b.cameras,
        b.fps_offered,
        b.parser,
        if b.fit { "on" } else { "off" }
    );
    println!(
        "  frame sets fused        {} of {} ({:.2}/s), {} dropped by the fusion node",
        b.sets_fused, b.frames_per_camera, b.sets_per_s, b.sets_dropped
    );
    println!(
        "  latency capture → persons published: median {:.1} ms, p95 {:.1} ms, max {:.1} ms",
        b.latency_median_ms, b.latency_p95_ms, b.latency_max_ms
    );
    println!(
        "  views: {} skipped by busy camera nodes, {} absent, {} late",
        b.views_skipped_by_cameras, b.views_absent, b.views_late
    );
    println!(
        "  bytes per view result {:.0} ({:.2} MB); camera stage median {:.1} ms",
        b.bytes_per_view_mean,
        b.bytes_per_view_mean / 1e6,
        b.camera_stage_ms_median
    );
    println!("wrote {}", a.out.join("net_bench.json").display());
    Ok(())
}
