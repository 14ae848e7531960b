//! Voxel-grid down-sampling (one output point per occupied voxel: the mean position and colour,
//! the majority part label) on a dense grid over the cloud's bounds.

use crate::cloud::LabelledPoint;
use crate::parts::NUM_PARTS;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A fast hasher for packed voxel keys (the Fx multiply-rotate hash; keys are not adversarial).
#[derive(Default, Clone, Copy)]
pub struct FxHasher(u64);

impl Hasher for FxHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(*b as u64);
        }
    }
    #[inline]
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

pub type FxBuild = BuildHasherDefault<FxHasher>;

/// Packs the voxel coordinates of `p` (21 bits per axis, ±10 km at 1 cm) into one key.
#[inline]
pub fn voxel_key(p: &[f32; 3], inv_size: f32) -> u64 {
    const OFF: i64 = 1 << 20;
    const MASK: u64 = (1 << 21) - 1;
    let c = |v: f32| ((fast_floor(v * inv_size) as i64 + OFF) as u64) & MASK;
    (c(p[0]) << 42) | (c(p[1]) << 21) | c(p[2])
}

/// Packs integer cell coordinates (21 bits per axis) into one key.
#[inline]
pub fn pack_cell(c: [i32; 3]) -> u64 {
    const OFF: i64 = 1 << 20;
    const MASK: u64 = (1 << 21) - 1;
    let f = |v: i32| ((v as i64 + OFF) as u64) & MASK;
    (f(c[0]) << 42) | (f(c[1]) << 21) | f(c[2])
}

/// A down-sampled cloud and, for every input point, the index of its output point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Downsampled {
    pub points: Vec<LabelledPoint>,
    pub voxel_of_input: Vec<u32>,
}

#[derive(Clone, Copy)]
struct Acc {
    sum: [f32; 3],
    rgb: [u32; 3],
    n: u32,
    /// Part votes (saturating at 255: a voxel holds a few points).
    votes: [u8; 16],
    first: u32,
}

/// Down-samples `points` on a grid of `voxel_size_m` (≤ 0: every point is its own voxel). The
/// output point of a voxel has the mean position and colour, the most frequent part label (ties:
/// the lower id), and the person and camera of the voxel's first point. Output order is the order
/// in which voxels are first hit, so the result is deterministic.
///
/// Voxels are found on a dense two-level grid over the points' bounds (cells of 4 × 4 × 4
/// voxels, each holding the indices of its 64 voxels), not by hashing: two array reads per point.
/// Clouds spread so wide that the grid would exceed [`MAX_DENSE_CELLS`] cells fall back to a hash
/// map (same output).
pub fn voxel_downsample(points: &[LabelledPoint], voxel_size_m: f64) -> Downsampled {
    if voxel_size_m <= 0.0 {
        return Downsampled {
            points: points.to_vec(),
            voxel_of_input: (0..points.len() as u32).collect(),
        };
    }
    let inv = (1.0 / voxel_size_m) as f32;
    let mut accs: Vec<Acc> = Vec::with_capacity(points.len() / 2 + 1);
    let mut voxel_of_input = Vec::with_capacity(points.len());
    match DenseIndex::new(points, inv, 2) {
        Some(grid) => {
            let mut grid = grid;
            for (i, p) in points.iter().enumerate() {
                let idx = grid.slot(&p.p_world, accs.len() as u32);
                if idx as usize == accs.len() {
                    accs.push(Acc::new(i as u32));
                }
                accs[idx as usize].add(p);
                voxel_of_input.push(idx);
            }
        }
        None => {
            let mut map: HashMap<u64, u32, FxBuild> = HashMap::with_capacity_and_hasher(points.len() / 2 + 1, FxBuild::default());
            for (i, p) in points.iter().enumerate() {
                let next = accs.len() as u32;
                let idx = *map.entry(voxel_key(&p.p_world, inv)).or_insert(next);
                if idx == next {
                    accs.push(Acc::new(i as u32));
                }
                accs[idx as usize].add(p);
                voxel_of_input.push(idx);
            }
        }
    }
    let out = accs.iter().map(|a| a.point(points)).collect();
    Downsampled {
        points: out,
        voxel_of_input,
    }
}

/// The most cells a dense voxel or cell grid may have (16 M: 64 MB of `u32`); beyond it the
/// hash-map path is taken.
pub const MAX_DENSE_CELLS: usize = 1 << 24;

/// Integer cell of a coordinate (the same rule as [`voxel_key`]).
#[inline]
pub fn cell_of(p: &[f32; 3], inv_size: f32) -> [i32; 3] {
    [
        fast_floor(p[0] * inv_size),
        fast_floor(p[1] * inv_size),
        fast_floor(p[2] * inv_size),
    ]
}

/// `floor(x) as i32` without a libm call (`f32::floor` is not inlined without SSE4.1); the
/// cast saturates like `as` does.
#[inline(always)]
pub fn fast_floor(x: f32) -> i32 {
    let t = x as i32;
    t - ((x < t as f32) as i32)
}

/// Bounds (inclusive) of the cells of `points` at `1 / inv_size`; `None` for no points or a
/// non-finite coordinate.
pub fn cell_bounds(points: &[LabelledPoint], inv_size: f32) -> Option<([i32; 3], [i32; 3])> {
    let first = points.first()?;
    let mut lo = first.p_world;
    let mut hi = first.p_world;
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p.p_world[k]);
            hi[k] = hi[k].max(p.p_world[k]);
        }
    }
    if !(lo.iter().chain(hi.iter()).all(|v| v.is_finite())) {
        return None;
    }
    Some((cell_of(&lo, inv_size), cell_of(&hi, inv_size)))
}

/// Dense two-level voxel index: coarse cells of `2^shift` voxels per axis, each with its
/// `8^shift` voxel slots allocated on first use.
struct DenseIndex {
    lo: [i32; 3],
    dims: [usize; 3],
    inv: f32,
    shift: u32,
    coarse: Vec<u32>,
    slots: Vec<u32>,
}

impl DenseIndex {
    fn new(points: &[LabelledPoint], inv: f32, shift: u32) -> Option<DenseIndex> {
        let (lo, hi) = cell_bounds(points, inv)?;
        let mut dims = [0usize; 3];
        let mut n = 1usize;
        for k in 0..3 {
            let span = (hi[k] as i64 - lo[k] as i64) + 1;
            dims[k] = ((span + (1 << shift) - 1) >> shift) as usize;
            n = n.checked_mul(dims[k])?;
        }
        (n <= MAX_DENSE_CELLS).then(|| DenseIndex {
            lo,
            dims,
            inv,
            shift,
            coarse: vec![u32::MAX; n],
            slots: Vec::new(),
        })
    }
    /// The voxel index of `p`, assigning `next` when its voxel is new.
    #[inline]
    fn slot(&mut self, p: &[f32; 3], next: u32) -> u32 {
        let c = cell_of(p, self.inv);
        let s = self.shift;
        let m = (1i32 << s) - 1;
        let r = [c[0] - self.lo[0], c[1] - self.lo[1], c[2] - self.lo[2]];
        let ci = ((r[2] >> s) as usize * self.dims[1] + (r[1] >> s) as usize) * self.dims[0] + (r[0] >> s) as usize;
        let per = 1usize << (3 * s);
        let sub = (((r[2] & m) << (2 * s)) | ((r[1] & m) << s) | (r[0] & m)) as usize;
        let mut b = self.coarse[ci];
        if b == u32::MAX {
            b = (self.slots.len() / per) as u32;
            self.slots.resize(self.slots.len() + per, u32::MAX);
            self.coarse[ci] = b;
        }
        let e = &mut self.slots[b as usize * per + sub];
        if *e == u32::MAX {
            *e = next;
        }
        *e
    }
}

impl Acc {
    #[inline]
    fn new(first: u32) -> Acc {
        Acc {
            sum: [0.0; 3],
            rgb: [0; 3],
            n: 0,
            votes: [0; 16],
            first,
        }
    }
    #[inline]
    fn add(&mut self, p: &LabelledPoint) {
        for k in 0..3 {
            self.sum[k] += p.p_world[k];
            self.rgb[k] += p.rgb[k] as u32;
        }
        self.n += 1;
        if (p.part as usize) < NUM_PARTS {
            self.votes[p.part as usize] = self.votes[p.part as usize].saturating_add(1);
        }
    }
    fn point(&self, points: &[LabelledPoint]) -> LabelledPoint {
        let n = self.n as f32;
        let first = &points[self.first as usize];
        let mut part = 0u8;
        let mut best = 0u8;
        for (k, &v) in self.votes[..NUM_PARTS].iter().enumerate() {
            if v > best {
                best = v;
                part = k as u8;
            }
        }
        LabelledPoint {
            p_world: [self.sum[0] / n, self.sum[1] / n, self.sum[2] / n],
            rgb: [
                (self.rgb[0] / self.n) as u8,
                (self.rgb[1] / self.n) as u8,
                (self.rgb[2] / self.n) as u8,
            ],
            part,
            person: first.person,
            camera: first.camera,
        }
    }
}
