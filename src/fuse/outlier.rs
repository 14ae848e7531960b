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

/// The same filter with neighbours searched on a hash grid of `cell_m` cells (the 27 cells
/// around each point) instead of a k-d tree: on a voxel-down-sampled cloud (`cell_m` = the voxel
/// size) every surface point has its k nearest neighbours there, and a point with fewer than `k`
/// neighbours in reach counts each missing one at the reach `2·√3·cell_m` — isolated points are
/// exactly what the filter is for. Linear time, no per-point allocation.
pub fn grid_outlier_mask(points: &[LabelledPoint], cell_m: f64, k: usize, std_ratio: f64, min_threshold_m: f64) -> Vec<bool> {
    let n = points.len();
    if n <= k || k == 0 || !(cell_m > 0.0) {
        return vec![true; n];
    }
    let inv = (1.0 / cell_m) as f32;
    let cell = |p: &[f32; 3]| {
        [
            (p[0] * inv).floor() as i32,
            (p[1] * inv).floor() as i32,
            (p[2] * inv).floor() as i32,
        ]
    };
    let key = |c: [i32; 3]| super::voxel::pack_cell(c);
    let mut order: Vec<(u64, u32)> = points.iter().enumerate().map(|(i, p)| (key(cell(&p.p_world)), i as u32)).collect();
    order.sort_unstable_by_key(|e| e.0);
    let mut ranges: std::collections::HashMap<u64, (u32, u32), super::voxel::FxBuild> =
        std::collections::HashMap::with_capacity_and_hasher(n, Default::default());
    let mut s = 0usize;
    while s < n {
        let mut e = s + 1;
        while e < n && order[e].0 == order[s].0 {
            e += 1;
        }
        ranges.insert(order[s].0, (s as u32, e as u32));
        s = e;
    }
    let reach = (2.0 * 3f64.sqrt() * cell_m) as f32;
    let kk = k.min(64);
    let mean_d: Vec<f64> = (0..n)
        .into_par_iter()
        .with_min_len(512)
        .map(|i| {
            let q = &points[i].p_world;
            let c = cell(q);
            let mut best = [f32::INFINITY; 64];
            let mut found = 0usize;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(&(a, b)) = ranges.get(&key([c[0] + dx, c[1] + dy, c[2] + dz])) else {
                            continue;
                        };
                        for &(_, j) in &order[a as usize..b as usize] {
                            if j as usize == i {
                                continue;
                            }
                            let p = &points[j as usize].p_world;
                            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                            if found < kk {
                                best[found] = d;
                                found += 1;
                                let mut m = found - 1;
                                while m > 0 && best[m - 1] > best[m] {
                                    best.swap(m - 1, m);
                                    m -= 1;
                                }
                            } else if d < best[kk - 1] {
                                let mut m = kk - 1;
                                best[m] = d;
                                while m > 0 && best[m - 1] > best[m] {
                                    best.swap(m - 1, m);
                                    m -= 1;
                                }
                            }
                        }
                    }
                }
            }
            let sum: f32 = best[..found].iter().sum::<f32>() + (kk - found) as f32 * reach;
            (sum / kk as f32) as f64
        })
        .collect();
    let mean = mean_d.iter().sum::<f64>() / n as f64;
    let var = mean_d.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
    let thr = (mean + std_ratio * var.sqrt()).max(min_threshold_m);
    mean_d.iter().map(|d| *d <= thr).collect()
}
