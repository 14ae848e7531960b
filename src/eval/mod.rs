//! Evaluation metrics, and the evaluator of a run against ground truth ([`run`]).

pub mod body;
pub mod run;
pub mod seg;
pub mod synth;

pub use run::{table, Evaluator, FrameTruth, Metrics};
