//! Per-person outputs: the labelled cloud (down-sampled, filtered), part centroids (the
//! skeleton-like representation) and a PCA ellipsoid per part (the collision-avoidance
//! representation of seed 003 §IV-C).

use super::boxes::is_core;
use super::outlier::{grid_outlier_mask, statistical_outlier_mask};
use super::voxel::voxel_downsample;
use super::{FuseConfig, PersonBox3, PointAssignment, ViewInput};
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::geom::{Matrix3, Point3, Vector3};
use crate::parts::NUM_PARTS;
use rayon::prelude::*;
use serde::Serialize;

/// Centroid of one part of one person.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PartCentroid {
    pub part: u8,
    pub p_world: Point3,
    pub num_points: usize,
}

/// A PCA ellipsoid: centre, unit principal axes (world frame, largest first) and semi-axis
/// lengths (`ellipsoid_sigma` standard deviations along each axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PartEllipsoid {
    pub part: u8,
    pub centre: Point3,
    pub axes: [Vector3; 3],
    pub semi_axes_m: [f64; 3],
}

/// Everything fusion knows about one person. The body-model fitter ([`crate::fit`]) takes this as
/// its input (`cloud` with part labels, `centroids` for its centroid stage).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PersonOutput {
    /// Person id in this frame (index into [`super::FusionOutput::persons`]).
    pub id: u16,
    /// The merged 3D box.
    pub bbox: PersonBox3,
    /// The person's points after down-sampling and the outlier filter (`person` = `id`).
    #[serde(skip)]
    pub cloud: LabelledCloud,
    /// Full-resolution input points assigned to the person (after the outlier filter).
    pub num_points_full: usize,
    /// Centroid of the whole person's cloud.
    pub centroid: Point3,
    /// Centroid of each part with at least `min_part_points` points, by part id.
    pub centroids: Vec<PartCentroid>,
    /// PCA ellipsoid of each such part.
    pub ellipsoids: Vec<PartEllipsoid>,
}

/// Centroids of each part with at least `min_points` points (ascending part id).
pub fn part_centroids(points: &[LabelledPoint], min_points: usize) -> Vec<PartCentroid> {
    let mut sums = [[0.0f64; 4]; NUM_PARTS];
    for p in points {
        if p.part == 0 || p.part as usize >= NUM_PARTS {
            continue;
        }
        let s = &mut sums[p.part as usize];
        for k in 0..3 {
            s[k] += p.p_world[k] as f64;
        }
        s[3] += 1.0;
    }
    sums.iter()
        .enumerate()
        .filter(|(_, s)| s[3] >= min_points.max(1) as f64)
        .map(|(k, s)| PartCentroid {
            part: k as u8,
            p_world: Point3::new(s[0] / s[3], s[1] / s[3], s[2] / s[3]),
            num_points: s[3] as usize,
        })
        .collect()
}

/// PCA ellipsoid of a point set (None for fewer than 3 points).
pub fn pca_ellipsoid(part: u8, points: impl Iterator<Item = Point3> + Clone, sigma: f64) -> Option<PartEllipsoid> {
    let centre = super::mean_point(points.clone())?;
    let mut cov = Matrix3::zeros();
    let mut n = 0usize;
    for p in points {
        let d = p - centre;
        cov += d * d.transpose();
        n += 1;
    }
    if n < 3 {
        return None;
    }
    cov /= n as f64;
    Some(ellipsoid_from_cov(part, centre, cov, sigma))
}

/// PCA ellipsoid of each part with at least `min_points` points (ascending part id), from
/// one pass of per-part moments (sums of offsets from the part's first point and of their outer
/// products: no per-part copies).
pub fn part_ellipsoids(points: &[LabelledPoint], min_points: usize, sigma: f64) -> Vec<PartEllipsoid> {
    #[derive(Clone, Copy)]
    struct Moments {
        origin: [f64; 3],
        s: [f64; 3],
        ss: [f64; 6],
        n: usize,
    }
    let mut m = [Moments {
        origin: [0.0; 3],
        s: [0.0; 3],
        ss: [0.0; 6],
        n: 0,
    }; NUM_PARTS];
    for p in points {
        if p.part == 0 || p.part as usize >= NUM_PARTS {
            continue;
        }
        let e = &mut m[p.part as usize];
        if e.n == 0 {
            e.origin = p.p_world.map(|v| v as f64);
        }
        let d = [
            p.p_world[0] as f64 - e.origin[0],
            p.p_world[1] as f64 - e.origin[1],
            p.p_world[2] as f64 - e.origin[2],
        ];
        for k in 0..3 {
            e.s[k] += d[k];
        }
        e.ss[0] += d[0] * d[0];
        e.ss[1] += d[0] * d[1];
        e.ss[2] += d[0] * d[2];
        e.ss[3] += d[1] * d[1];
        e.ss[4] += d[1] * d[2];
        e.ss[5] += d[2] * d[2];
        e.n += 1;
    }
    m.iter()
        .enumerate()
        .filter(|(_, e)| e.n >= min_points.max(3))
        .map(|(k, e)| {
            let n = e.n as f64;
            let mu = [e.s[0] / n, e.s[1] / n, e.s[2] / n];
            let c = |i: usize, a: usize, b: usize| e.ss[i] / n - mu[a] * mu[b];
            let cov = Matrix3::new(
                c(0, 0, 0),
                c(1, 0, 1),
                c(2, 0, 2),
                c(1, 0, 1),
                c(3, 1, 1),
                c(4, 1, 2),
                c(2, 0, 2),
                c(4, 1, 2),
                c(5, 2, 2),
            );
            let centre = Point3::new(e.origin[0] + mu[0], e.origin[1] + mu[1], e.origin[2] + mu[2]);
            ellipsoid_from_cov(k as u8, centre, cov, sigma)
        })
        .collect()
}

fn ellipsoid_from_cov(part: u8, centre: Point3, cov: Matrix3, sigma: f64) -> PartEllipsoid {
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axes = order.map(|i| eig.eigenvectors.column(i).into_owned());
    let semi_axes_m = order.map(|i| sigma * eig.eigenvalues[i].max(0.0).sqrt());
    PartEllipsoid {
        part,
        centre,
        axes,
        semi_axes_m,
    }
}

struct Built {
    output: PersonOutput,
    /// Positions (in the person's assignment list) of points removed by the filter.
    removed: Vec<usize>,
    /// Points given a label by label completion (already filtered).
    transferred: Vec<PointAssignment>,
    /// Full-resolution head and torso points.
    core_points: usize,
}

/// What [`build_persons`] did, for the stats.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct BuildCounts {
    pub filtered: usize,
    pub dropped: usize,
    pub dropped_persons: usize,
    pub transferred: usize,
}

/// Majority part and camera set of the body points in each cell of a dense grid over a
/// person's points (label completion's lookup).
struct CellVotes {
    lo: [i32; 3],
    dims: [usize; 3],
    inv: f32,
    index: Vec<u32>,
    cells: Vec<([u16; 16], u64)>,
}

impl CellVotes {
    fn new(points: &[LabelledPoint], cell_m: f64) -> Option<CellVotes> {
        let inv = (1.0 / cell_m) as f32;
        let (lo, hi) = super::voxel::cell_bounds(points, inv)?;
        let mut dims = [0usize; 3];
        let mut n = 1usize;
        for k in 0..3 {
            dims[k] = (hi[k] as i64 - lo[k] as i64 + 1) as usize;
            n = n.checked_mul(dims[k])?;
        }
        if n > super::voxel::MAX_DENSE_CELLS {
            return None;
        }
        let mut g = CellVotes {
            lo,
            dims,
            inv,
            index: vec![u32::MAX; n],
            cells: Vec::new(),
        };
        for p in points {
            if p.part == 0 || p.part as usize >= NUM_PARTS {
                continue;
            }
            let Some(i) = g.lin(&p.p_world) else { continue };
            if g.index[i] == u32::MAX {
                g.index[i] = g.cells.len() as u32;
                g.cells.push(([0; 16], 0));
            }
            let c = &mut g.cells[g.index[i] as usize];
            c.0[p.part as usize] = c.0[p.part as usize].saturating_add(1);
            c.1 |= 1u64 << (p.camera % 64);
        }
        Some(g)
    }
    #[inline]
    fn lin(&self, p: &[f32; 3]) -> Option<usize> {
        let c = super::voxel::cell_of(p, self.inv);
        let mut r = [0usize; 3];
        for k in 0..3 {
            let d = c[k] as i64 - self.lo[k] as i64;
            if d < 0 || d >= self.dims[k] as i64 {
                return None;
            }
            r[k] = d as usize;
        }
        Some((r[2] * self.dims[1] + r[1]) * self.dims[0] + r[0])
    }
    /// The majority part of the cell of `p` when another camera than `camera` put body points
    /// there.
    fn vote(&self, p: &[f32; 3], camera: u8) -> Option<u8> {
        let i = self.lin(p)?;
        let c = self.cells.get(*self.index.get(i)? as usize)?;
        if c.1 & !(1u64 << (camera % 64)) == 0 {
            return None;
        }
        let (k, _) = c.0[..NUM_PARTS]
            .iter()
            .enumerate()
            .skip(1)
            .max_by_key(|(k, v)| (**v, std::cmp::Reverse(*k)))?;
        Some(k as u8)
    }
}

/// Builds each person's outputs from the point assignments: label completion of the points
/// their colour camera did not see (`unseen`: per person, (view, index) of such points inside
/// its box), down-sampling, outlier filter (removed points are relabelled background),
/// centroids and ellipsoids; persons with fewer than `min_person_points` points or fewer than
/// `min_core_points` head/torso points are dropped (relabelled background) and the rest
/// renumbered 0..n. Returns (persons, final assignments, counts).
pub(crate) fn build_persons(
    views: &[ViewInput],
    boxes: &[PersonBox3],
    mut assignments: Vec<PointAssignment>,
    unseen: &[Vec<(u8, u32)>],
    cfg: &FuseConfig,
) -> (Vec<PersonOutput>, Vec<PointAssignment>, BuildCounts) {
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); boxes.len()];
    for (i, a) in assignments.iter().enumerate() {
        if let Some(m) = members.get_mut(a.person as usize) {
            m.push(i);
        }
    }
    let built: Vec<Built> = members
        .par_iter()
        .enumerate()
        .map(|(pid, idx)| {
            let mut pts: Vec<LabelledPoint> = idx
                .iter()
                .map(|&i| {
                    let a = &assignments[i];
                    LabelledPoint {
                        person: pid as u16,
                        part: a.part,
                        ..views[a.view as usize].points[a.index as usize]
                    }
                })
                .collect();
            let n_body = pts.len();
            let mut transferred: Vec<PointAssignment> = Vec::new();
            let cands = unseen.get(pid).map(|c| c.as_slice()).unwrap_or(&[]);
            if cfg.label_transfer_cell_m > 0.0 && !cands.is_empty() {
                if let Some(grid) = CellVotes::new(&pts, cfg.label_transfer_cell_m) {
                    for &(v, i) in cands {
                        let Some(p) = views.get(v as usize).and_then(|w| w.points.get(i as usize)) else {
                            continue;
                        };
                        if let Some(part) = grid.vote(&p.p_world, p.camera) {
                            pts.push(LabelledPoint {
                                part,
                                person: pid as u16,
                                ..*p
                            });
                            transferred.push(PointAssignment {
                                view: v,
                                index: i,
                                part,
                                person: pid as u16,
                            });
                        }
                    }
                }
            }
            let core_points = pts.iter().filter(|p| is_core(p.part)).count();
            let ds = voxel_downsample(&pts, cfg.voxel_size_m);
            let o = &cfg.outlier;
            let keep = if !o.enabled {
                vec![true; ds.points.len()]
            } else if o.cell_m > 0.0 || cfg.voxel_size_m > 0.0 {
                // On the cell lattice (cells of `cell_m`, at least the voxel size).
                let cell = if o.cell_m > 0.0 {
                    o.cell_m.max(cfg.voxel_size_m)
                } else {
                    cfg.voxel_size_m
                };
                grid_outlier_mask(&ds.points, cell, o.k, o.std_ratio, o.min_threshold_m)
            } else {
                statistical_outlier_mask(&ds.points, o.k, o.std_ratio, o.min_threshold_m)
            };
            let mut removed: Vec<usize> = Vec::new();
            let mut n_removed = 0usize;
            for (j, &v) in ds.voxel_of_input.iter().enumerate() {
                if !keep[v as usize] {
                    n_removed += 1;
                    if j < n_body {
                        removed.push(idx[j]);
                    } else {
                        let t = &mut transferred[j - n_body];
                        t.part = 0;
                        t.person = NO_PERSON;
                    }
                }
            }
            transferred.retain(|t| t.person != NO_PERSON);
            let cloud_pts: Vec<LabelledPoint> = ds.points.iter().zip(&keep).filter(|(_, k)| **k).map(|(p, _)| *p).collect();
            let centroid = super::mean_point(cloud_pts.iter().map(|p| p.point())).unwrap_or(boxes[pid].p_mean);
            let output = PersonOutput {
                id: pid as u16,
                bbox: boxes[pid].clone(),
                num_points_full: pts.len() - n_removed,
                centroid,
                centroids: part_centroids(&cloud_pts, cfg.min_part_points),
                ellipsoids: part_ellipsoids(&cloud_pts, cfg.min_part_points, cfg.ellipsoid_sigma),
                cloud: LabelledCloud { points: cloud_pts },
            };
            Built {
                output,
                removed,
                transferred,
                core_points,
            }
        })
        .collect();
    let mut counts = BuildCounts::default();
    let mut new_id = vec![NO_PERSON; boxes.len()];
    let mut persons = Vec::new();
    let mut extra: Vec<PointAssignment> = Vec::new();
    for (pid, b) in built.into_iter().enumerate() {
        counts.filtered += b.removed.len();
        for &i in &b.removed {
            assignments[i].part = 0;
            assignments[i].person = NO_PERSON;
        }
        // The core must also have been seen as such: a head or torso region of a detection
        // (Algorithm 1's part centres), not only head/torso points near an object's "arms".
        let core_seen = b.output.bbox.centres.iter().any(|c| is_core(c.part));
        if b.output.num_points_full < cfg.min_person_points
            || b.core_points < cfg.min_core_points
            || (cfg.min_core_points > 0 && !core_seen)
        {
            counts.dropped += b.output.num_points_full;
            counts.dropped_persons += 1;
            continue;
        }
        counts.transferred += b.transferred.len();
        extra.extend(b.transferred);
        new_id[pid] = persons.len() as u16;
        let mut out = b.output;
        out.id = new_id[pid];
        for p in out.cloud.points.iter_mut() {
            p.person = out.id;
        }
        persons.push(out);
    }
    assignments.extend(extra);
    for a in assignments.iter_mut() {
        if a.person != NO_PERSON {
            a.person = new_id.get(a.person as usize).copied().unwrap_or(NO_PERSON);
            if a.person == NO_PERSON {
                a.part = 0;
            }
        }
    }
    (persons, assignments, counts)
}
