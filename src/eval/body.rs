//! Body-fit metrics against ground truth: V2V / J2J (mean Euclidean distance, mm), PA-MPJPE
//! (after a similarity Procrustes alignment), SegFit's RMS-per-coordinate variant (labelled as
//! such: it is the RMS distance / √3, not a mean distance), and the completed-cloud metrics of
//! seed 002 (d_p2v, d_v2p, Chamfer).

use crate::geom::{Matrix3, Point3, Vector3};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BodyMetricError {
    #[error("{what}: {a} estimated vs {b} ground-truth elements (must be equal and non-zero)")]
    LengthMismatch { what: &'static str, a: usize, b: usize },
}

fn check(what: &'static str, a: usize, b: usize) -> Result<(), BodyMetricError> {
    if a != b || a == 0 {
        return Err(BodyMetricError::LengthMismatch { what, a, b });
    }
    Ok(())
}

/// Mean Euclidean distance between corresponding points, in millimetres.
pub fn mean_distance_mm(est: &[Point3], gt: &[Point3]) -> Result<f64, BodyMetricError> {
    check("points", est.len(), gt.len())?;
    Ok(1000.0 * est.iter().zip(gt).map(|(a, b)| (a - b).norm()).sum::<f64>() / est.len() as f64)
}

/// V2V: mean Euclidean vertex error (mm).
pub fn v2v_mm(est: &[Point3], gt: &[Point3]) -> Result<f64, BodyMetricError> {
    mean_distance_mm(est, gt)
}

/// J2J: mean Euclidean joint error (mm) over the given joint indices (all when `None`).
pub fn j2j_mm(est: &[Point3], gt: &[Point3], joints: Option<&[usize]>) -> Result<f64, BodyMetricError> {
    check("joints", est.len(), gt.len())?;
    match joints {
        None => mean_distance_mm(est, gt),
        Some(ix) => {
            let a: Vec<Point3> = ix.iter().filter_map(|&i| est.get(i).copied()).collect();
            let b: Vec<Point3> = ix.iter().filter_map(|&i| gt.get(i).copied()).collect();
            mean_distance_mm(&a, &b)
        }
    }
}

/// SegFit's reported metric: the RMS over all coordinates of the error, i.e. RMS distance / √3 (mm).
/// Only for comparison with the paper's tables; it is not a mean distance.
pub fn segfit_rms_per_coordinate_mm(est: &[Point3], gt: &[Point3]) -> Result<f64, BodyMetricError> {
    check("points", est.len(), gt.len())?;
    let ss: f64 = est.iter().zip(gt).map(|(a, b)| (a - b).norm_squared()).sum();
    Ok(1000.0 * (ss / (3.0 * est.len() as f64)).sqrt())
}

/// A similarity transform `y ≈ s R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: Matrix3,
    pub translation: Vector3,
}

impl Similarity {
    pub fn apply(&self, p: &Point3) -> Point3 {
        Point3::from(self.scale * (self.rotation * p.coords) + self.translation)
    }
}

/// Weighted Umeyama: the rotation (proper), translation and (when `with_scale`) scale that map
/// `src` onto `dst` in the least-squares sense. `None` for fewer than 3 points, zero total weight
/// or a degenerate (collinear / coincident) source.
pub fn umeyama(src: &[Point3], dst: &[Point3], weights: Option<&[f64]>, with_scale: bool) -> Option<Similarity> {
    let n = src.len();
    if n < 3 || dst.len() != n || weights.is_some_and(|w| w.len() != n) {
        return None;
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i].max(0.0));
    let wsum: f64 = (0..n).map(w).sum();
    if wsum <= 0.0 || !wsum.is_finite() {
        return None;
    }
    let mut ms = Vector3::zeros();
    let mut md = Vector3::zeros();
    for i in 0..n {
        ms += w(i) * src[i].coords;
        md += w(i) * dst[i].coords;
    }
    ms /= wsum;
    md /= wsum;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for i in 0..n {
        let a = src[i].coords - ms;
        let b = dst[i].coords - md;
        cov += w(i) * b * a.transpose();
        var_s += w(i) * a.norm_squared();
    }
    cov /= wsum;
    var_s /= wsum;
    if var_s < 1e-18 {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rotation = u * d * vt;
    let s = svd.singular_values;
    let trace = s[0] * d[(0, 0)] + s[1] * d[(1, 1)] + s[2] * d[(2, 2)];
    let scale = if with_scale { trace / var_s } else { 1.0 };
    if !scale.is_finite() || scale <= 0.0 || rotation.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let translation = md - scale * (rotation * ms);
    Some(Similarity {
        scale,
        rotation,
        translation,
    })
}

/// PA-MPJPE: mean joint error (mm) after aligning the estimate to the ground truth with a
/// similarity (rotation, translation, scale) Procrustes fit.
pub fn pa_mpjpe_mm(est: &[Point3], gt: &[Point3]) -> Result<f64, BodyMetricError> {
    check("joints", est.len(), gt.len())?;
    match umeyama(est, gt, None, true) {
        Some(sim) => {
            let aligned: Vec<Point3> = est.iter().map(|p| sim.apply(p)).collect();
            mean_distance_mm(&aligned, gt)
        }
        None => mean_distance_mm(est, gt),
    }
}

/// Seed 002's completed-cloud metrics between a reconstructed cloud `est` (e.g. points sampled on
/// the fitted surface) and the ground-truth cloud `gt` (e.g. the true body's vertices).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CloudDistances {
    /// Seed 002 eq. 10: mean over `est` of the squared distance to the nearest `gt` point (m²).
    pub d_p2v_m2: f64,
    /// Seed 002 eq. 11: mean over `gt` of the squared distance to the nearest `est` point (m²).
    pub d_v2p_m2: f64,
    /// d_CD = d_p2v + d_v2p (m²).
    pub chamfer_m2: f64,
    /// The same directions as mean (not squared) distances, mm (seed 002 Table 3 style).
    pub p2v_mean_mm: f64,
    pub v2p_mean_mm: f64,
    pub p2v_max_mm: f64,
    pub v2p_max_mm: f64,
}

fn nn_sq_dists(queries: &[Point3], targets: &[Point3]) -> Vec<f64> {
    let pts: Vec<[f64; 3]> = targets.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree: ImmutableKdTree<f64, u64, 3, 32> = ImmutableKdTree::new_from_slice(&pts);
    queries
        .iter()
        .map(|q| tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]).distance)
        .collect()
}

/// d_p2v, d_v2p and Chamfer between two clouds (both non-empty).
pub fn cloud_distances(est: &[Point3], gt: &[Point3]) -> Result<CloudDistances, BodyMetricError> {
    if est.is_empty() || gt.is_empty() {
        return Err(BodyMetricError::LengthMismatch {
            what: "clouds",
            a: est.len(),
            b: gt.len(),
        });
    }
    let a = nn_sq_dists(est, gt);
    let b = nn_sq_dists(gt, est);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let mean_sqrt = |v: &[f64]| 1000.0 * v.iter().map(|x| x.sqrt()).sum::<f64>() / v.len() as f64;
    let max_sqrt = |v: &[f64]| 1000.0 * v.iter().cloned().fold(0.0f64, f64::max).sqrt();
    let (p2v, v2p) = (mean(&a), mean(&b));
    Ok(CloudDistances {
        d_p2v_m2: p2v,
        d_v2p_m2: v2p,
        chamfer_m2: p2v + v2p,
        p2v_mean_mm: mean_sqrt(&a),
        v2p_mean_mm: mean_sqrt(&b),
        p2v_max_mm: max_sqrt(&a),
        v2p_max_mm: max_sqrt(&b),
    })
}

/// Median of a list (NaN-free; `None` when empty).
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Per-point part segmentation quality against ground truth: mean IoU over the body parts that
/// occur in either labelling (background / unlabelled = 0 is not a class) and the accuracy over
/// points whose true label is a body part.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PointSegmentation {
    pub miou: f64,
    pub accuracy: f64,
    pub points: usize,
}

pub fn point_segmentation(pred: &[u8], gt: &[u8]) -> Result<PointSegmentation, BodyMetricError> {
    check("labels", pred.len(), gt.len())?;
    let n = crate::parts::NUM_PARTS;
    let mut inter = vec![0usize; n];
    let mut union = vec![0usize; n];
    let (mut correct, mut counted) = (0usize, 0usize);
    for (&p, &g) in pred.iter().zip(gt) {
        let (p, g) = (p as usize, g as usize);
        if g != 0 {
            counted += 1;
            if p == g {
                correct += 1;
            }
        }
        if p == g {
            if p != 0 && p < n {
                inter[p] += 1;
                union[p] += 1;
            }
        } else {
            if p != 0 && p < n {
                union[p] += 1;
            }
            if g != 0 && g < n {
                union[g] += 1;
            }
        }
    }
    let classes: Vec<usize> = (1..n).filter(|&k| union[k] > 0).collect();
    let miou = if classes.is_empty() {
        0.0
    } else {
        classes.iter().map(|&k| inter[k] as f64 / union[k] as f64).sum::<f64>() / classes.len() as f64
    };
    Ok(PointSegmentation {
        miou,
        accuracy: if counted == 0 { 0.0 } else { correct as f64 / counted as f64 },
        points: pred.len(),
    })
}
