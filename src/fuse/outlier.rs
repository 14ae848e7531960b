//! Statistical outlier filter (as PCL's `StatisticalOutlierRemoval`).

use crate::cloud::LabelledPoint;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZero;

/// For each point, true when it is kept: its mean distance to its `k` nearest neighbours is at
/// most `max(mean + std_ratio · std, min_threshold_m)` of that statistic over the cloud. The
/// floor keeps PCL's rule from trimming the sparser edge of a clean surface (on a uniform surface
/// the statistic is near-Gaussian, so a pure 2σ cut always removes ~2–3 % of good points).
/// Clouds of at most `k` points are kept whole (too few to judge).
pub fn statistical_outlier_mask(points: &[LabelledPoint], k: usize, std_ratio: f64, min_threshold_m: f64) -> Vec<bool> {
    let n = points.len();
    if n <= k || k == 0 {
        return vec![true; n];
    }
    let coords: Vec<[f32; 3]> = points.iter().map(|p| p.p_world).collect();
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&coords);
    let Some(qty) = NonZero::new(k + 1) else { return vec![true; n] };
    let mean_d: Vec<f64> = coords
        .par_iter()
        .with_min_len(256)
        .map(|q| {
            let nn = tree.nearest_n::<SquaredEuclidean>(q, qty);
            // The query point itself is among the results (distance 0): skip one zero.
            let mut s = 0.0f64;
            let mut c = 0usize;
            let mut skipped_self = false;
            for x in nn {
                if !skipped_self && x.distance == 0.0 {
                    skipped_self = true;
                    continue;
                }
                if c < k {
                    s += (x.distance as f64).sqrt();
                    c += 1;
                }
            }
            if c == 0 {
                0.0
            } else {
                s / c as f64
            }
        })
        .collect();
    let mean = mean_d.iter().sum::<f64>() / n as f64;
    let var = mean_d.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
    let thr = (mean + std_ratio * var.sqrt()).max(min_threshold_m);
    mean_d.iter().map(|d| *d <= thr).collect()
}
