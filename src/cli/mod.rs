//! Command-line interface: one file per area, each with its clap arguments and a `run`.

use clap::{Parser, Subcommand};

pub mod fit;
pub mod model;

#[derive(Parser, Debug)]
#[command(name = "bodyfuse", version, about = "Multi-view RGB-D body-part fusion and body-model fitting")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    // Areas are added here as they land.
    /// Body models: info, forward pass, bench.
    Model(model::ModelArgs),
    /// Fit the body model to a labelled cloud (or to synthetic clouds, with metrics).
    Fit(fit::FitArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Model(args) => model::run(&args),
        Command::Fit(a) => fit::run(a),
    }
}
