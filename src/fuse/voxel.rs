//! Voxel-grid down-sampling by hashing (one output point per occupied voxel: the mean position
//! and colour, the majority part label).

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
    let c = |v: f32| (((v * inv_size).floor() as i64 + OFF) as u64) & MASK;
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
    sum: [f64; 3],
    rgb: [u32; 3],
    n: u32,
    votes: [u16; NUM_PARTS],
    first: u32,
}

/// Down-samples `points` on a grid of `voxel_size_m` (≤ 0: every point is its own voxel). The
/// output point of a voxel has the mean position and colour, the most frequent part label (ties:
/// the lower id), and the person and camera of the voxel's first point. Output order is the order
/// in which voxels are first hit, so the result is deterministic.
pub fn voxel_downsample(points: &[LabelledPoint], voxel_size_m: f64) -> Downsampled {
    if voxel_size_m <= 0.0 {
        return Downsampled {
            points: points.to_vec(),
            voxel_of_input: (0..points.len() as u32).collect(),
        };
    }
    let inv = (1.0 / voxel_size_m) as f32;
    let mut map: HashMap<u64, u32, FxBuild> = HashMap::with_capacity_and_hasher(points.len() / 2 + 1, FxBuild::default());
    let mut accs: Vec<Acc> = Vec::with_capacity(points.len() / 2 + 1);
    let mut voxel_of_input = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        let next = accs.len() as u32;
        let idx = *map.entry(voxel_key(&p.p_world, inv)).or_insert(next);
        if idx == next {
            accs.push(Acc {
                sum: [0.0; 3],
                rgb: [0; 3],
                n: 0,
                votes: [0; NUM_PARTS],
                first: i as u32,
            });
        }
        let a = &mut accs[idx as usize];
        for k in 0..3 {
            a.sum[k] += p.p_world[k] as f64;
            a.rgb[k] += p.rgb[k] as u32;
        }
        a.n += 1;
        if (p.part as usize) < NUM_PARTS {
            a.votes[p.part as usize] = a.votes[p.part as usize].saturating_add(1);
        }
        voxel_of_input.push(idx);
    }
    let out = accs
        .iter()
        .map(|a| {
            let n = a.n as f64;
            let first = &points[a.first as usize];
            let mut part = 0u8;
            let mut best = 0u16;
            for (k, &v) in a.votes.iter().enumerate() {
                if v > best {
                    best = v;
                    part = k as u8;
                }
            }
            LabelledPoint {
                p_world: [(a.sum[0] / n) as f32, (a.sum[1] / n) as f32, (a.sum[2] / n) as f32],
                rgb: [(a.rgb[0] / a.n) as u8, (a.rgb[1] / a.n) as u8, (a.rgb[2] / a.n) as u8],
                part,
                person: first.person,
                camera: first.camera,
            }
        })
        .collect();
    Downsampled {
        points: out,
        voxel_of_input,
    }
}
