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
    /// Write a calibration board recording instead: a chessboard of <cols>x<rows> inner corners
    /// in --board-poses poses in front of the cameras (colour, depth, true intrinsics and poses).
    #[arg(long)]
    pub board: Option<String>,
    /// Board square side, metres (with --board).
    #[arg(long, default_value_t = 0.1)]
    pub square_m: f64,
    /// Board poses (with --board); each faces two neighbouring cameras.
    #[arg(long, default_value_t = 12)]
    pub board_poses: usize,
    /// With --board: one more frame with the board lying on the floor (for --world floor:<frame>).
    #[arg(long)]
    pub board_on_floor: bool,
    /// Drift case: this camera is moved after calibration (rendered moved, rig.yaml unmoved).
    #[arg(long)]
    pub drift_camera: Option<String>,
    /// Drift: sideways shift along the camera's x axis, centimetres.
    #[arg(long, default_value_t = 3.0)]
    pub drift_cm: f64,
    /// Drift: pan about the camera's y axis, degrees.
    #[arg(long, default_value_t = 1.0)]
    pub drift_deg: f64,
    /// Seed of the sensor noise only (default: the scene's seed): with the same --seed, the same
    /// scene with fresh noise (e.g. the reference recording of `calib check --reference`).
    #[arg(long)]
    pub noise_seed: Option<u64>,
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
    if let Some(s) = args.noise_seed {
        cfg.noise_seed = Some(s);
    }
    cfg.validate()?;
    Ok(cfg)
}

fn run_board(args: &SimulateArgs, cfg: &SimConfig, board: &str) -> anyhow::Result<()> {
    let opts = sim::board::BoardSimOptions {
        board: crate::calib::board::Board::parse(board, args.square_m)?,
        poses: args.board_poses,
        floor_frame: args.board_on_floor,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let truth = sim::board::simulate_board(cfg, &opts, &args.out).with_context(|| format!("simulating into {}", args.out.display()))?;
    println!(
        "wrote {}: board {} ({} m squares), {} frame(s) x {} camera(s), seed {}; {:.1} s",
        args.out.display(),
        opts.board.name(),
        opts.board.square_m,
        truth.world_from_board.len(),
        truth.rig.cameras.len(),
        cfg.seed,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let cfg = config_from_args(&args)?;
    if let Some(b) = &args.board {
        return run_board(&args, &cfg, b);
    }
    let drift = args.drift_camera.as_ref().map(|c| sim::CameraDrift {
        camera: c.clone(),
        shift_m: args.drift_cm / 100.0,
        pan_deg: args.drift_deg,
    });
    let t0 = std::time::Instant::now();
    let summary =
        sim::simulate_with_drift(&cfg, &args.out, drift.as_ref()).with_context(|| format!("simulating into {}", args.out.display()))?;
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
