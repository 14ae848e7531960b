//! `bodyfuse simulate`: writes a simulated multi-view RGB-D recording with ground truth.

use crate::sim::{self, SceneKind, SimConfig};
use anyhow::Context;
use std::path::PathBuf;

/// Simulate a multi-view RGB-D recording (seed 003's scene types) with full ground truth.
#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Output recording directory (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Simulator config (YAML, see examples/sim.yaml); flags below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Random seed (scene, shapes, poses, noise).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of people (1 to 4).
    #[arg(long)]
    pub persons: Option<usize>,
    /// Number of RGB-D cameras (1 to 10).
    #[arg(long)]
    pub cameras: Option<usize>,
    /// Number of frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Scene type: simple | occlusions | crowd | crowd-occlusions.
    #[arg(long, value_parser = parse_scene)]
    pub scene: Option<SceneKind>,
}

fn parse_scene(s: &str) -> Result<SceneKind, String> {
    SceneKind::parse(s).ok_or_else(|| format!("unknown scene '{s}' (simple | occlusions | crowd | crowd-occlusions)"))
}

/// The config after applying the flags.
pub fn config_from_args(args: &SimulateArgs) -> anyhow::Result<SimConfig> {
    let mut cfg = match &args.config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    };
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(p) = args.persons {
        cfg.persons = Some(p);
    }
    if let Some(c) = args.cameras {
        cfg.cameras.count = c;
    }
    if let Some(f) = args.frames {
        cfg.frames = f;
    }
    if let Some(s) = args.scene {
        cfg.scene = s;
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let cfg = config_from_args(&args)?;
    let t0 = std::time::Instant::now();
    let summary = sim::simulate(&cfg, &args.out).with_context(|| format!("simulating into {}", args.out.display()))?;
    println!(
        "wrote {}: scene {}, seed {}, {} frame(s) x {} camera(s), {} person(s), {} triangles/frame; render {:.2} s/frame, write {:.2} s/frame, total {:.1} s",
        summary.out.display(),
        cfg.scene.name(),
        cfg.seed,
        summary.frames,
        summary.cameras,
        summary.persons,
        summary.triangles_per_frame,
        summary.render_s_per_frame,
        summary.write_s_per_frame,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
