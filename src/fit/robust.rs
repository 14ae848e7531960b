//! Robust kernels as IRLS weights: for a residual distance `r`, the kernel ρ(r) and the weight
//! w(r) = ρ'(r) / r, so that minimising Σ w·r² with w held fixed takes a Gauss-Newton step on Σ ρ(r).

use serde::{Deserialize, Serialize};

/// Which penalty the data term uses on each point's distance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustKernel {
    /// Plain least squares (what SegFit's public code gets with δ = 1 m).
    L2,
    /// Huber: quadratic up to the scale δ, linear beyond (seed 000 eq. 4).
    Huber,
    /// Geman-McClure: ρ(r) = r² / (r² + σ²) · σ²; outliers beyond a few σ stop pulling (seed 001).
    GemanMcClure,
}

impl RobustKernel {
    /// ρ(r) for a non-negative distance, scaled so that ρ(r) ≈ r²/2 near zero for every kernel.
    pub fn rho(self, r: f64, scale: f64) -> f64 {
        let r = r.abs();
        match self {
            RobustKernel::L2 => 0.5 * r * r,
            RobustKernel::Huber => {
                if r <= scale {
                    0.5 * r * r
                } else {
                    scale * (r - 0.5 * scale)
                }
            }
            RobustKernel::GemanMcClure => {
                let s2 = scale * scale;
                0.5 * s2 * r * r / (s2 + r * r)
            }
        }
    }

    /// IRLS weight w = ρ'(r)/r in (0, 1].
    pub fn weight(self, r: f64, scale: f64) -> f64 {
        let r = r.abs();
        match self {
            RobustKernel::L2 => 1.0,
            RobustKernel::Huber => {
                if r <= scale {
                    1.0
                } else {
                    scale / r
                }
            }
            RobustKernel::GemanMcClure => {
                let s2 = scale * scale;
                let d = s2 + r * r;
                s2 * s2 / (d * d)
            }
        }
    }
}
