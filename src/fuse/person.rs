//! Per-person outputs: the labelled cloud (down-sampled, filtered), part centroids (the
//! skeleton-like representation) and a PCA ellipsoid per part (the collision-avoidance
//! representation of seed 003 §IV-C).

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

/// Everything fusion knows about one person. The body-model fitter (issue 7) takes this as its
/// input (`cloud` with part labels, `centroids` for its centroid stage).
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
    let eig = nalgebra::SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axes = order.map(|i| eig.eigenvectors.column(i).into_owned());
    let semi_axes_m = order.map(|i| sigma * eig.eigenvalues[i].max(0.0).sqrt());
    Some(PartEllipsoid {
        part,
        centre,
        axes,
        semi_axes_m,
    })
}

/// PCA ellipsoid of each part with at least `min_points` points.
pub fn part_ellipsoids(points: &[LabelledPoint], min_points: usize, sigma: f64) -> Vec<PartEllipsoid> {
    let mut by_part: Vec<Vec<Point3>> = vec![Vec::new(); NUM_PARTS];
    for p in points {
        if p.part != 0 && (p.part as usize) < NUM_PARTS {
            by_part[p.part as usize].push(p.point());
        }
    }
    by_part
        .iter()
        .enumerate()
        .filter(|(_, v)| v.len() >= min_points.max(3))
        .filter_map(|(k, v)| pca_ellipsoid(k as u8, v.iter().copied(), sigma))
        .collect()
}

struct Built {
    output: PersonOutput,
    /// Positions (in the person's assignment list) of points removed by the filter.
    removed: Vec<usize>,
}

/// Builds each person's outputs from the point assignments: down-sampling, outlier filter
/// (removed points are relabelled background), centroids and ellipsoids; persons with fewer
/// than `min_person_points` points are dropped and the rest renumbered 0..n.
/// Returns (persons, final assignments, points filtered, points of dropped persons).
pub(crate) fn build_persons(
    views: &[ViewInput],
    boxes: &[PersonBox3],
    mut assignments: Vec<PointAssignment>,
    cfg: &FuseConfig,
) -> (Vec<PersonOutput>, Vec<PointAssignment>, usize, usize) {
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
            let pts: Vec<LabelledPoint> = idx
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
            let ds = voxel_downsample(&pts, cfg.voxel_size_m);
            let o = &cfg.outlier;
            let keep = if !o.enabled {
                vec![true; ds.points.len()]
            } else if o.cell_m > cfg.voxel_size_m {
                let cells = voxel_downsample(&ds.points, o.cell_m);
                let keep_cell = grid_outlier_mask(&cells.points, o.cell_m, o.k, o.std_ratio, o.min_threshold_m);
                cells.voxel_of_input.iter().map(|&c| keep_cell[c as usize]).collect()
            } else if cfg.voxel_size_m > 0.0 {
                grid_outlier_mask(&ds.points, cfg.voxel_size_m, o.k, o.std_ratio, o.min_threshold_m)
            } else {
                statistical_outlier_mask(&ds.points, o.k, o.std_ratio, o.min_threshold_m)
            };
            let removed: Vec<usize> = ds
                .voxel_of_input
                .iter()
                .enumerate()
                .filter(|(_, &v)| !keep[v as usize])
                .map(|(j, _)| idx[j])
                .collect();
            let cloud_pts: Vec<LabelledPoint> = ds.points.iter().zip(&keep).filter(|(_, k)| **k).map(|(p, _)| *p).collect();
            let centroid = super::mean_point(cloud_pts.iter().map(|p| p.point())).unwrap_or(boxes[pid].p_mean);
            let output = PersonOutput {
                id: pid as u16,
                bbox: boxes[pid].clone(),
                num_points_full: idx.len() - removed.len(),
                centroid,
                centroids: part_centroids(&cloud_pts, cfg.min_part_points),
                ellipsoids: part_ellipsoids(&cloud_pts, cfg.min_part_points, cfg.ellipsoid_sigma),
                cloud: LabelledCloud { points: cloud_pts },
            };
            Built { output, removed }
        })
        .collect();
    let mut filtered = 0;
    let mut dropped = 0;
    let mut new_id = vec![NO_PERSON; boxes.len()];
    let mut persons = Vec::new();
    for (pid, b) in built.into_iter().enumerate() {
        filtered += b.removed.len();
        for &i in &b.removed {
            assignments[i].part = 0;
            assignments[i].person = NO_PERSON;
        }
        if b.output.num_points_full < cfg.min_person_points {
            dropped += b.output.num_points_full;
            continue;
        }
        new_id[pid] = persons.len() as u16;
        let mut out = b.output;
        out.id = new_id[pid];
        for p in out.cloud.points.iter_mut() {
            p.person = out.id;
        }
        persons.push(out);
    }
    for a in assignments.iter_mut() {
        if a.person != NO_PERSON {
            a.person = new_id.get(a.person as usize).copied().unwrap_or(NO_PERSON);
            if a.person == NO_PERSON {
                a.part = 0;
            }
        }
    }
    (persons, assignments, filtered, dropped)
}
