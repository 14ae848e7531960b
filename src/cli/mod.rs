//! Command-line interface: one file per area, each with its clap arguments and a `run`.

use clap::{Parser, Subcommand};

pub mod calib;
pub mod fit;
pub mod model;
pub mod parse;
pub mod run;
pub mod sim;

#[derive(Parser, Debug)]
#[command(name = "bodyfuse", version, about = "Multi-view RGB-D body-part fusion and body-model fitting")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    // Areas are added here as they land.
    /// Camera rigs: import other calibration formats, check a rig file.
    Calib(calib::CalibArgs),
    /// Run the per-frame job on a recording: fused labelled clouds (PLY), per-person outputs, a report, an .rrd.
    Run(run::RunArgs),
    /// Evaluate fusion against a recording's ground truth (seed 003 metrics, with and without MVR).
    Eval(run::EvalArgs),
    /// Body models: info, forward pass, bench.
    Model(model::ModelArgs),
    /// Parse and detect people in photos: label masks, overlays, boxes.
    Parse(parse::ParseArgs),
    /// Simulate a multi-view RGB-D recording with ground truth (seed 003's scenes).
    Simulate(sim::SimulateArgs),
    /// Fit the body model to a labelled cloud (or to synthetic clouds, with metrics).
    Fit(fit::FitArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Calib(a) => calib::run(a),
        Command::Run(a) => run::run(a),
        Command::Eval(a) => run::eval(a),
        Command::Model(args) => model::run(&args),
        Command::Parse(a) => parse::run(a),
        Command::Simulate(a) => sim::run(a),
        Command::Fit(a) => fit::run(a),
    }
}

/// The fitter for `model` with the pose prior learned from the simulator's pose sampler when
/// `pose_prior_weight` > 0 (2000 poses, fixed seed: deterministic; a mixture with one
/// component per pose family). A model the sampler cannot
/// pose (joint names it does not know) is fitted without the prior, with a note on stderr.
pub fn fitter_with_prior<'m>(model: &'m crate::body::BodyModel, cfg: &crate::fit::FitConfig) -> anyhow::Result<crate::fit::Fitter<'m>> {
    let fitter = crate::fit::Fitter::new(model, cfg.clone())?;
    if cfg.pose_prior_weight <= 0.0 {
        return Ok(fitter);
    }
    let samples = match crate::sim::people::sample_poses(model, &crate::sim::config::PeopleConfig::default(), 2000, 17) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("note: fitting without the learned pose prior: {e}");
            return Ok(fitter);
        }
    };
    let (poses, labels): (Vec<_>, Vec<_>) = samples.into_iter().unzip();
    let joints = crate::fit::body_joint_indices(model);
    let prior = crate::fit::PosePrior::learn_mixture(&poses, &labels, &joints, 0.15)?;
    Ok(fitter.with_pose_prior(prior)?)
}
