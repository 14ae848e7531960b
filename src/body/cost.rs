//! What a forward pass reads, and how fast this machine can read it: the numbers that explain the
//! body benchmarks (a posed SMPL-X-size forward pass is memory-bound: its time is the bytes of pose
//! correctives it streams divided by the memory bandwidth one core gets).

use super::lbs::{self, VertexSet};
use super::{BodyModel, BodyParams};
use std::time::Instant;

/// Bytes of the big direction arrays one forward pass over `set` reads for `params`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForwardBytes {
    /// Pose-corrective directions of the rotated joints (stored blocks only).
    pub pose_correctives: usize,
    /// Shape/expression directions of the non-zero coefficients.
    pub shape: usize,
    /// Number of non-root joints whose pose features are not all zero.
    pub rotated_joints: usize,
}

impl ForwardBytes {
    pub fn total(&self) -> usize {
        self.pose_correctives + self.shape
    }
}

/// The bytes [`BodyModel::forward_vertices`] reads from the direction arrays (see [`ForwardBytes`]).
pub fn forward_bytes(model: &BodyModel, params: &BodyParams, set: VertexSet) -> ForwardBytes {
    let rotations = lbs::joint_rotations(model, params);
    let features = lbs::pose_features(&rotations);
    let active: Vec<bool> = features.chunks_exact(9).map(|f| f.iter().any(|&x| x != 0.0)).collect();
    let n = set.len(model);
    let pose_correctives = if model.num_pose_features == 0 {
        0
    } else {
        model.posedirs.bytes_read((0..n).map(|k| set.index(k)), &active)
    };
    let coeffs = lbs::shape_coefficients(model, params);
    let shape = shape_bytes(model, &coeffs, set);
    ForwardBytes {
        pose_correctives,
        shape,
        rotated_joints: active.iter().filter(|&&a| a).count(),
    }
}

/// Single-thread read bandwidth (bytes per second) over a buffer of `bytes`, the best of `reps`
/// passes after one warm-up pass, read by the pose-blend kernel itself in segments of one SMPL-X
/// vertex (1458 floats) against one L1-resident multiplier vector: a buffer far larger than the
/// last-level cache measures DRAM, one of a few MB the shared L3 (when other processes leave it).
pub fn read_bandwidth(bytes: usize, reps: usize) -> f64 {
    const SEG: usize = 1458;
    let n = (bytes / 4 / SEG).max(1) * SEG;
    let buf: Vec<f32> = (0..n).map(|i| (i % 7) as f32 * 0.5).collect();
    let g = vec![1.0f32; SEG];
    let mut best = f64::INFINITY;
    let mut sink = 0.0f32;
    for r in 0..=reps.max(1) {
        let t = Instant::now();
        for seg in buf.chunks_exact(SEG) {
            sink += super::posedirs::dot3(seg, &g)[0];
        }
        let dt = t.elapsed().as_secs_f64();
        if r > 0 {
            best = best.min(dt);
        }
    }
    std::hint::black_box(sink);
    (4 * n) as f64 / best
}

/// Bytes (whole 64-byte cache lines) the shape blend over `set` touches.
fn shape_bytes(model: &BodyModel, coeffs: &[f64], set: VertexSet) -> usize {
    let active = lbs::shape_columns_read(coeffs);
    let nb = model.num_betas;
    let rows = 3 * model.num_vertices;
    let lines = |spans: &mut dyn Iterator<Item = (usize, usize)>| -> usize {
        let mut touched: Vec<usize> = spans.flat_map(|(a, b)| a / 64..b.div_ceil(64)).collect();
        touched.sort_unstable();
        touched.dedup();
        touched.len() * 64
    };
    match set {
        VertexSet::All => active * rows * 4,
        VertexSet::Subset(s) if coeffs.iter().skip(nb).all(|&c| c == 0.0) => {
            lines(&mut s.iter().map(|&i| (3 * i * nb * 4, 3 * (i + 1) * nb * 4)))
        }
        VertexSet::Subset(s) => active * lines(&mut s.iter().map(|&i| (3 * i * 4, 3 * (i + 1) * 4))),
    }
}
