//! Evaluation metrics.

pub mod body;
pub mod seg;
