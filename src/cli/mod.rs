//! Command-line interface: one file per area, each with its clap arguments and a `run`.

use clap::{Parser, Subcommand};

pub mod calib;
pub mod fit;
pub mod model;
pub mod node;
pub mod parse;
pub mod pseudo;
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
    /// Camera rigs: calibrate from chessboard views, check a running rig for drift, import other
    /// calibration formats, check a rig file.
    Calib(calib::CalibArgs),
    /// Run the per-frame job on a recording: fused labelled clouds (PLY), per-person outputs, a report, an .rrd.
    Run(run::RunArgs),
    /// Evaluate fusion against a recording's ground truth (seed 003 metrics, with and without MVR).
    Eval(run::EvalArgs),
    /// Time the pipeline on a recording: per-stage latency (median, p95) and frame sets/s.
    Bench(run::BenchArgs),
    /// Run as a service until SIGINT/SIGTERM (see `bodyfuse config --print-default`).
    Serve(run::ServeArgs),
    /// Service configuration: print the defaults.
    Config(run::ConfigArgs),
    /// Camera network over Zenoh: a camera node per camera, one fusion node (and `node bench`).
    Node(node::NodeArgs),
    /// Body models: info, forward pass, bench.
    Model(model::ModelArgs),
    /// Parse and detect people in photos: label masks, overlays, boxes.
    Parse(parse::ParseArgs),
    /// Simulate a multi-view RGB-D recording with ground truth (seed 003's scenes).
    Simulate(sim::SimulateArgs),
    /// Fit the body model to a labelled cloud (or to synthetic clouds, with metrics).
    Fit(fit::FitArgs),
    /// Pseudo ground truth for the 2D parser: the fitted bodies rendered into every camera, kept
    /// where the depth agrees (a CIHP-style training set, scored against ground truth if any).
    Pseudolabel(pseudo::PseudoArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Calib(a) => calib::run(a),
        Command::Run(a) => run::run(a),
        Command::Eval(a) => run::eval(a),
        Command::Bench(a) => run::bench(a),
        Command::Serve(a) => run::serve(a),
        Command::Config(a) => run::config(a),
        Command::Node(a) => node::run(a),
        Command::Model(args) => model::run(&args),
        Command::Parse(a) => parse::run(a),
        Command::Simulate(a) => sim::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Pseudolabel(a) => pseudo::run(a),
    }
}

/// The production fitter ([`crate::fit::production_fitter`]), its note on stderr.
pub fn fitter<'m>(model: &'m crate::body::BodyModel, cfg: &crate::fit::FitConfig) -> anyhow::Result<crate::fit::Fitter<'m>> {
    let (fitter, note) = crate::fit::production_fitter(model, cfg)?;
    if let Some(n) = note {
        eprintln!("note: {n}");
    }
    Ok(fitter)
}
