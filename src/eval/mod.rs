//! Evaluation metrics.

pub mod seg;
pub mod body;
