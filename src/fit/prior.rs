//! A Gaussian pose prior over the body joints' local axis-angles, learned from pose samples
//! (the simulator's pose sampler by default: no licensed data).
//!
//! A depth cloud leaves joints unconstrained where no camera sees a limb; a regulariser towards
//! the rest pose (a T- or A-pose) then keeps an occluded forearm sticking out. The prior pulls
//! such joints to where people usually hold them, and, through its covariance, lets the seen
//! joints inform the unseen ones. Its cost is `(θ − μ)ᵀ P (θ − μ)` over the covered joints
//! (P = (Σ + σ₀² I)⁻¹; σ₀ keeps joints the samples never move from being pinned).
//!
//! With labelled samples (the sampler's pose kinds) it is a mixture, as SMPLify's prior
//! (Bogo et al. 2016, a Gaussian mixture learned from mocap, the best component per pose): the
//! component with the highest likelihood of the whole current pose is used — a standing
//! person's seen legs and arm say "standing", and the hidden forearm then hangs instead of
//! taking the average of every pose kind.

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
    /// Mixture components (empty: the single Gaussian above is the prior).
    pub components: Vec<PriorComponent>,
}

/// One Gaussian of a mixture prior.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorComponent {
    pub mean: Vec<Vector3>,
    pub precision: DMatrix<f64>,
    /// Its covariance (for the marginals over the seen joints).
    pub covariance: DMatrix<f64>,
    /// Its weight (share of the samples).
    pub weight: f64,
    /// ½ log det Σ − log(weight), less the smallest over the components (≥ 0): the
    /// component's constant in the negative log-likelihood.
    pub neg_log_norm: f64,
    pub samples: usize,
}

/// A learned Gaussian before it becomes a prior or a mixture component.
struct Gaussian {
    prior: PosePrior,
    covariance: DMatrix<f64>,
    log_det: f64,
}

/// log det A from A's Cholesky factor.
fn log_det(chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>) -> f64 {
    2.0 * chol.l_dirty().diagonal().iter().map(|x| x.ln()).sum::<f64>()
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
        Self::gaussian(samples, joints, floor_rad).map(|g| g.prior)
    }

    /// A mixture: one Gaussian per label (labels with fewer than `3·|joints|/4` samples are
    /// left out), weighted by their counts, plus the overall Gaussian (for the mean pose).
    pub fn learn_mixture(samples: &[BodyParams], labels: &[usize], joints: &[usize], floor_rad: f64) -> Result<PosePrior, PriorError> {
        if labels.len() != samples.len() {
            return Err(PriorError::Invalid {
                message: format!("{} labels for {} samples", labels.len(), samples.len()),
            });
        }
        let mut prior = Self::learn(samples, joints, floor_rad)?;
        let mut ids: Vec<usize> = labels.to_vec();
        ids.sort_unstable();
        ids.dedup();
        let min = (3 * prior.joints.len() / 4).max(10);
        for id in ids {
            let group: Vec<BodyParams> = samples
                .iter()
                .zip(labels)
                .filter(|(_, &l)| l == id)
                .map(|(p, _)| p.clone())
                .collect();
            if group.len() < min {
                continue;
            }
            let Gaussian {
                prior: g,
                covariance,
                log_det,
            } = Self::gaussian(&group, joints, floor_rad)?;
            let weight = g.samples as f64 / samples.len() as f64;
            prior.components.push(PriorComponent {
                mean: g.mean,
                precision: g.precision,
                covariance,
                weight,
                neg_log_norm: 0.5 * log_det - weight.ln(),
                samples: g.samples,
            });
        }
        // Constants relative to the most likely component: the cost stays non-negative.
        let lo = prior.components.iter().map(|c| c.neg_log_norm).fold(f64::INFINITY, f64::min);
        for c in &mut prior.components {
            c.neg_log_norm -= lo;
        }
        Ok(prior)
    }

    /// The Gaussian, with its covariance and the covariance's log-determinant.
    fn gaussian(samples: &[BodyParams], joints: &[usize], floor_rad: f64) -> Result<Gaussian, PriorError> {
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
        let chol = cov.clone().cholesky().ok_or_else(|| PriorError::Invalid {
            message: "the covariance is not positive definite".into(),
        })?;
        let log_det = log_det(&chol);
        let precision = chol.inverse();
        Ok(Gaussian {
            prior: PosePrior {
                mean: (0..joints.len())
                    .map(|k| Vector3::new(mean[3 * k], mean[3 * k + 1], mean[3 * k + 2]))
                    .collect(),
                joints,
                precision,
                samples: rows.len(),
                components: Vec::new(),
            },
            covariance: cov,
            log_det,
        })
    }

    /// The mixture component that explains `pose` best (highest likelihood over all covered
    /// joints); `None` for a single Gaussian.
    pub fn select(&self, pose: &[Vector3]) -> Option<usize> {
        self.components
            .iter()
            .map(|c| {
                let r = Self::stacked(&self.joints, &c.mean, pose);
                0.5 * r.dot(&(&c.precision * &r)) + c.neg_log_norm
            })
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
    }

    /// The mixture component that explains the `seen` covered joints (in `joints` order) of
    /// `pose` best, by their marginal likelihood (the unseen ones do not vote: they are where
    /// the prior put them); all joints when none is seen. `None` for a single Gaussian.
    pub fn select_seen(&self, pose: &[Vector3], seen: &[bool]) -> Option<usize> {
        let idx: Vec<usize> = (0..self.joints.len())
            .filter(|&k| seen.get(k).copied().unwrap_or(false))
            .flat_map(|k| 3 * k..3 * k + 3)
            .collect();
        if idx.is_empty() || self.components.is_empty() {
            return self.select(pose);
        }
        self.components
            .iter()
            .map(|c| {
                let r = Self::stacked(&self.joints, &c.mean, pose);
                let rs = DVector::from_iterator(idx.len(), idx.iter().map(|&i| r[i]));
                let sub = DMatrix::from_fn(idx.len(), idx.len(), |a, b| c.covariance[(idx[a], idx[b])]);
                match sub.cholesky() {
                    Some(ch) => 0.5 * rs.dot(&ch.solve(&rs)) + 0.5 * log_det(&ch) - c.weight.ln(),
                    None => f64::INFINITY,
                }
            })
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(k, _)| k)
    }

    /// θ − μ and the precision of component `k` (`None`: the single Gaussian), and the
    /// component's constant (2·`neg_log_norm`, 0 for the single Gaussian) in the same units as
    /// the squared Mahalanobis distance.
    pub fn term(&self, k: Option<usize>, pose: &[Vector3]) -> (DVector<f64>, &DMatrix<f64>, f64) {
        match k.and_then(|k| self.components.get(k)) {
            Some(c) => (Self::stacked(&self.joints, &c.mean, pose), &c.precision, 2.0 * c.neg_log_norm),
            None => (self.residual(pose), &self.precision, 0.0),
        }
    }

    fn stacked(joints: &[usize], mean: &[Vector3], pose: &[Vector3]) -> DVector<f64> {
        let mut r = DVector::zeros(3 * joints.len());
        for (k, &j) in joints.iter().enumerate() {
            if let Some(a) = pose.get(j) {
                r.fixed_rows_mut::<3>(3 * k).copy_from(&(a - mean[k]));
            }
        }
        r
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
        Self::stacked(&self.joints, &self.mean, pose)
    }
}
