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

/// How far (in cells) [`grid_outlier_mask`] looks for neighbours: the lattice offsets within
/// this radius, nearest first. A cell with fewer than `k` occupied cells in reach counts each
/// missing one at `(NEIGHBOUR_RADIUS_CELLS + 1)` cells.
pub const NEIGHBOUR_RADIUS_CELLS: i32 = 3;

/// The same filter on the occupied cells of a grid of `cell_m` cells: the statistic of a cell
/// is its mean lattice distance to its `k` nearest occupied cells (found by walking the
/// lattice offsets within [`NEIGHBOUR_RADIUS_CELLS`] nearest first on a dense occupancy grid
/// over the cloud's bounds — no tree, no hashing, no per-point allocation), missing
/// neighbours counted at `(NEIGHBOUR_RADIUS_CELLS + 1) · cell_m` (isolated points are exactly
/// what the filter is for). The threshold `max(mean + std_ratio · std, min_threshold_m)` is taken
/// over the occupied cells and every point takes its cell's verdict. On a voxel-down-sampled
/// cloud with `cell_m` = the voxel size this is the point filter; with coarser cells it is the
/// filter on a coarser down-sampling. Clouds of at most `k` points are kept whole. A cloud too
/// spread for a dense grid (beyond [`super::voxel::MAX_DENSE_CELLS`]) is kept whole as well.
pub fn grid_outlier_mask(points: &[LabelledPoint], cell_m: f64, k: usize, std_ratio: f64, min_threshold_m: f64) -> Vec<bool> {
    let n = points.len();
    if n <= k || k == 0 || !(cell_m > 0.0) {
        return vec![true; n];
    }
    let inv = (1.0 / cell_m) as f32;
    let Some((lo, hi)) = super::voxel::cell_bounds(points, inv) else {
        return vec![true; n];
    };
    let r = NEIGHBOUR_RADIUS_CELLS;
    // Padded by r cells on every side: neighbour reads need no bounds checks.
    let mut dims = [0usize; 3];
    let mut total = 1usize;
    for a in 0..3 {
        dims[a] = (hi[a] as i64 - lo[a] as i64 + 1 + 2 * r as i64) as usize;
        total = total.saturating_mul(dims[a]);
    }
    if total > super::voxel::MAX_DENSE_CELLS {
        return vec![true; n];
    }
    let (sx, sy) = (1isize, dims[0] as isize);
    let sz = (dims[0] * dims[1]) as isize;
    let lin = |c: [i32; 3]| -> usize {
        ((c[2] - lo[2] + r) as usize * dims[1] + (c[1] - lo[1] + r) as usize) * dims[0] + (c[0] - lo[0] + r) as usize
    };
    // Cell id per occupied grid cell; cell of each point.
    let mut grid = vec![u32::MAX; total];
    let mut cells: Vec<usize> = Vec::new();
    let mut cell_of_point = Vec::with_capacity(n);
    for p in points {
        let g = lin(super::voxel::cell_of(&p.p_world, inv));
        if grid[g] == u32::MAX {
            grid[g] = cells.len() as u32;
            cells.push(g);
        }
        cell_of_point.push(grid[g]);
    }
    let offsets = lattice_offsets(r, sx, sy, sz);
    let kk = k.min(offsets.len());
    let missing = (r + 1) as f32;
    let stat: Vec<f32> = cells
        .iter()
        .map(|&g| {
            let mut found = 0usize;
            let mut sum = 0.0f32;
            for &(d, len) in &offsets {
                if grid[(g as isize + d) as usize] != u32::MAX {
                    sum += len;
                    found += 1;
                    if found == kk {
                        break;
                    }
                }
            }
            (sum + (kk - found) as f32 * missing) * cell_m as f32 / kk as f32
        })
        .collect();
    let m = stat.len() as f64;
    let mean = stat.iter().map(|&s| s as f64).sum::<f64>() / m;
    let var = stat.iter().map(|&s| (s as f64 - mean).powi(2)).sum::<f64>() / (m - 1.0).max(1.0);
    let thr = (mean + std_ratio * var.sqrt()).max(min_threshold_m) as f32;
    cell_of_point.iter().map(|&c| stat[c as usize] <= thr).collect()
}

/// Linear offsets (with their lengths in cells) of the lattice points within `r` cells of the
/// origin, origin excluded, nearest first.
fn lattice_offsets(r: i32, sx: isize, sy: isize, sz: isize) -> Vec<(isize, f32)> {
    let mut v = Vec::new();
    for dz in -r..=r {
        for dy in -r..=r {
            for dx in -r..=r {
                let d2 = dx * dx + dy * dy + dz * dz;
                if d2 > 0 && d2 <= r * r {
                    v.push((d2, dx as isize * sx + dy as isize * sy + dz as isize * sz));
                }
            }
        }
    }
    v.sort_by_key(|e| (e.0, e.1));
    v.into_iter().map(|(d2, o)| (o, (d2 as f32).sqrt())).collect()
}
