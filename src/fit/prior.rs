//! A Gaussian pose prior over the body joints' local axis-angles, learned from pose samples
//! (the simulator's pose sampler by default: no licensed data).
//!
//! A depth cloud leaves joints unconstrained where no camera sees a limb; a regulariser towards
//! the rest pose (a T- or A-pose) then keeps an occluded forearm sticking out. The prior pulls
//! such joints to where people usually hold them, and, through its covariance, lets the seen
//! joints inform the unseen ones. Its cost is `(θ − μ)ᵀ P (θ − μ)` over the covered joints
//! (P = (Σ + σ₀² I)⁻¹; σ₀ keeps joints the samples never move from being pinned).

use crate::body::BodyParams;
use crate::geom::Vector3;
use nalgebra::{DMatrix, DVector};

/// A Gaussian over the stacked local axis-angles of `joints`.
#[derive(Clone, Debug, PartialEq)]
pub struct PosePrior {
    /// Model joint indices covered (never the root: its rotation is the global orientation).
    pub joints: Vec<usize>,
    /// Mean axis-angle per covered joint (rad), in `joints` order.
    pub mean: Vec<Vector3>,
    /// Precision over the 3·|joints| stacked coordinates (rad⁻²).
    pub precision: DMatrix<f64>,
    /// Number of samples it was learned from.
    pub samples: usize,
}

/// Why a prior could not be learned.
#[derive(Debug, thiserror::Error)]
pub enum PriorError {
    #[error("pose prior: {message}")]
    Invalid { message: String },
}

impl PosePrior {
    /// Learns mean and covariance of `joints` (root excluded) from `samples`; `floor_rad` is
    /// added to every standard deviation (in quadrature) before inverting.
    pub fn learn(samples: &[BodyParams], joints: &[usize], floor_rad: f64) -> Result<PosePrior, PriorError> {
        let joints: Vec<usize> = joints.iter().copied().filter(|&j| j != 0).collect();
        if samples.len() < 2 || joints.is_empty() {
            return Err(PriorError::Invalid {
                message: format!(
                    "need at least 2 samples and 1 joint (have {} samples, {} joints)",
                    samples.len(),
                    joints.len()
                ),
            });
        }
        if !(floor_rad.is_finite() && floor_rad > 0.0) {
            return Err(PriorError::Invalid {
                message: format!("floor_rad must be a positive angle (is {floor_rad})"),
            });
        }
        let d = 3 * joints.len();
        let stack = |p: &BodyParams| -> Option<DVector<f64>> {
            let mut v = DVector::zeros(d);
            for (k, &j) in joints.iter().enumerate() {
                let a = p.pose.get(j)?;
                v.fixed_rows_mut::<3>(3 * k).copy_from(a);
            }
            v.iter().all(|x| x.is_finite()).then_some(v)
        };
        let rows: Vec<DVector<f64>> = samples.iter().filter_map(stack).collect();
        if rows.len() < 2 {
            return Err(PriorError::Invalid {
                message: "fewer than 2 samples cover every joint with finite angles".into(),
            });
        }
        let n = rows.len() as f64;
        let mean = rows.iter().fold(DVector::zeros(d), |a, r| a + r) / n;
        let mut cov = DMatrix::zeros(d, d);
        for r in &rows {
            let c = r - &mean;
            cov += &c * c.transpose();
        }
        cov /= n - 1.0;
        for i in 0..d {
            cov[(i, i)] += floor_rad * floor_rad;
        }
        let precision = cov.cholesky().map(|c| c.inverse()).ok_or_else(|| PriorError::Invalid {
            message: "the covariance is not positive definite".into(),
        })?;
        Ok(PosePrior {
            mean: (0..joints.len())
                .map(|k| Vector3::new(mean[3 * k], mean[3 * k + 1], mean[3 * k + 2]))
                .collect(),
            joints,
            precision,
            samples: rows.len(),
        })
    }

    /// The mean pose's axis-angle of model joint `j`, if covered.
    pub fn mean_of(&self, j: usize) -> Option<Vector3> {
        self.joints.iter().position(|&k| k == j).map(|k| self.mean[k])
    }

    /// Squared Mahalanobis distance of `pose` (all model joints) from the mean.
    pub fn mahalanobis2(&self, pose: &[Vector3]) -> f64 {
        let r = self.residual(pose);
        r.dot(&(&self.precision * &r))
    }

    /// θ − μ stacked over the covered joints (joints missing from `pose` count as at the mean).
    pub fn residual(&self, pose: &[Vector3]) -> DVector<f64> {
        let mut r = DVector::zeros(3 * self.joints.len());
        for (k, &j) in self.joints.iter().enumerate() {
            if let Some(a) = pose.get(j) {
                r.fixed_rows_mut::<3>(3 * k).copy_from(&(a - self.mean[k]));
            }
        }
        r
    }
}
