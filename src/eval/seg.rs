//! Segmentation and person-level metrics of seed 003 (Tables II–IV) on labelled point clouds.
//!
//! Definitions (all reported in %):
//! - confusion matrix `C[gt][pred]` over points;
//! - IoU of a class = TP / (TP + FP + FN); mIoU = mean IoU over the classes that occur (in the
//!   truth or the prediction), background included (as seed 003 Table III);
//! - global accuracy (GA) = Σ TP / N;
//! - average precision (AP) = mean over occurring classes of TP / (TP + FP) (0 for a class that
//!   occurs in the truth but is never predicted): the per-class precision averaged, which is what
//!   a segmentation "AP" means in seed 003;
//! - F1 = mean over occurring classes of 2·P·R / (P + R);
//! - side swaps: of the points whose true and predicted labels are the same limb part on either
//!   side (upper arm, lower arm, hand, upper leg, lower leg, foot), the share predicted on the
//!   wrong side (`C[left][right] + C[right][left]` over those) — the error seed 000 names the
//!   main failure of part-based fitting, and that the mIoU mixes with every other;
//! - Body / Background IoU: the binary view of Table II (all body parts one class); the binary
//!   GA / AP / F1 / mIoU are reported too (Table II's columns).
//!
//! Classes: the canonical parts ([`crate::parts::Part`]) and their Pascal-Person-Part grouping
//! (Table III's columns).

use crate::geom::Point3;
use crate::parts::{Part, PascalPart, NUM_PARTS, NUM_PASCAL_PARTS};
use serde::Serialize;
use std::collections::BTreeMap;

/// A confusion matrix `counts[gt * n + pred]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Confusion {
    pub num_classes: usize,
    pub counts: Vec<u64>,
}

impl Confusion {
    pub fn new(num_classes: usize) -> Self {
        Self {
            num_classes,
            counts: vec![0; num_classes * num_classes],
        }
    }
    /// Counts one (truth, prediction) pair; labels ≥ `num_classes` count as class 0.
    #[inline]
    pub fn add(&mut self, gt: u8, pred: u8) {
        let n = self.num_classes;
        let g = if (gt as usize) < n { gt as usize } else { 0 };
        let p = if (pred as usize) < n { pred as usize } else { 0 };
        self.counts[g * n + p] += 1;
    }
    pub fn merge(&mut self, other: &Confusion) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
    /// The same counts with labels mapped by `f` into `m` classes.
    pub fn collapse(&self, m: usize, f: impl Fn(usize) -> usize) -> Confusion {
        let mut c = Confusion::new(m);
        let n = self.num_classes;
        for g in 0..n {
            for p in 0..n {
                c.counts[f(g).min(m - 1) * m + f(p).min(m - 1)] += self.counts[g * n + p];
            }
        }
        c
    }
    /// Canonical parts → Pascal-Person-Part classes.
    pub fn to_pascal(&self) -> Confusion {
        self.collapse(NUM_PASCAL_PARTS, |k| {
            Part::from_u8(k as u8).map(|p| p.pascal() as usize).unwrap_or(0)
        })
    }
    /// Background (0) vs body (1).
    pub fn to_binary(&self) -> Confusion {
        self.collapse(2, |k| usize::from(k != 0))
    }
    fn tp(&self, k: usize) -> u64 {
        self.counts[k * self.num_classes + k]
    }
    fn gt_count(&self, k: usize) -> u64 {
        let n = self.num_classes;
        self.counts[k * n..(k + 1) * n].iter().sum()
    }
    fn pred_count(&self, k: usize) -> u64 {
        let n = self.num_classes;
        (0..n).map(|g| self.counts[g * n + k]).sum()
    }
    /// IoU of class `k` in %, `None` when it occurs nowhere.
    pub fn iou(&self, k: usize) -> Option<f64> {
        let (tp, g, p) = (self.tp(k), self.gt_count(k), self.pred_count(k));
        let union = g + p - tp;
        (union > 0).then(|| 100.0 * tp as f64 / union as f64)
    }
    fn precision_recall(&self, k: usize) -> Option<(f64, f64)> {
        let (tp, g, p) = (self.tp(k) as f64, self.gt_count(k) as f64, self.pred_count(k) as f64);
        if g + p == 0.0 {
            return None;
        }
        Some((if p > 0.0 { tp / p } else { 0.0 }, if g > 0.0 { tp / g } else { 0.0 }))
    }
}

/// Class-averaged scores of one confusion matrix (%).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Scores {
    pub per_class_iou: BTreeMap<String, f64>,
    pub miou: f64,
    pub global_accuracy: f64,
    pub average_precision: f64,
    pub f1: f64,
}

/// Scores of `c` with class names `names[k]`.
pub fn scores(c: &Confusion, names: &[&str]) -> Scores {
    let mut s = Scores::default();
    let (mut n, mut sum_iou, mut sum_p, mut sum_f1) = (0usize, 0.0, 0.0, 0.0);
    for k in 0..c.num_classes {
        let Some(iou) = c.iou(k) else { continue };
        let (p, r) = c.precision_recall(k).unwrap_or((0.0, 0.0));
        s.per_class_iou.insert(names.get(k).copied().unwrap_or("?").to_string(), iou);
        n += 1;
        sum_iou += iou;
        sum_p += 100.0 * p;
        sum_f1 += if p + r > 0.0 { 100.0 * 2.0 * p * r / (p + r) } else { 0.0 };
    }
    if n > 0 {
        s.miou = sum_iou / n as f64;
        s.average_precision = sum_p / n as f64;
        s.f1 = sum_f1 / n as f64;
    }
    let total = c.total();
    if total > 0 {
        s.global_accuracy = 100.0 * (0..c.num_classes).map(|k| c.tp(k)).sum::<u64>() as f64 / total as f64;
    }
    s
}

/// The binary Body/Background view (Table II).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BinaryScores {
    pub global_accuracy: f64,
    pub average_precision: f64,
    pub f1: f64,
    pub miou: f64,
}

/// One `metrics.json` block (`segmentation.with_mvr` / `segmentation.without_mvr`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SegMetrics {
    /// Canonical part name → IoU %.
    pub per_class_iou: BTreeMap<String, f64>,
    pub miou: f64,
    pub global_accuracy: f64,
    pub average_precision: f64,
    pub f1: f64,
    pub body_iou: f64,
    pub background_iou: f64,
    /// Table III's classes (Pascal-Person-Part grouping).
    pub pascal: Scores,
    /// Table II's binary columns.
    pub binary: BinaryScores,
    /// Of the limb points given their own limb part on either side, the share on the wrong side
    /// (%): [`side_swapped_percent`].
    pub side_swapped_percent: f64,
    /// Points evaluated.
    pub points: u64,
}

/// All of seed 003's segmentation metrics from a canonical-part confusion matrix.
pub fn seg_metrics(c: &Confusion) -> SegMetrics {
    let names: Vec<&str> = Part::ALL.iter().map(|p| p.name()).collect();
    let canon = scores(c, &names);
    let pascal_names: Vec<&str> = PascalPart::ALL.iter().map(|p| p.name()).collect();
    let pascal = scores(&c.to_pascal(), &pascal_names);
    let b = c.to_binary();
    let bs = scores(&b, &["background", "body"]);
    SegMetrics {
        per_class_iou: canon.per_class_iou,
        miou: canon.miou,
        global_accuracy: canon.global_accuracy,
        average_precision: canon.average_precision,
        f1: canon.f1,
        body_iou: b.iou(1).unwrap_or(0.0),
        background_iou: b.iou(0).unwrap_or(0.0),
        pascal,
        binary: BinaryScores {
            global_accuracy: bs.global_accuracy,
            average_precision: bs.average_precision,
            f1: bs.f1,
            miou: bs.miou,
        },
        side_swapped_percent: side_swapped_percent(c),
        points: c.total(),
    }
}

/// Of the points whose true and predicted labels are the same limb part on either side, the
/// share predicted on the wrong side (%; 0 without such points).
pub fn side_swapped_percent(c: &Confusion) -> f64 {
    let n = c.num_classes;
    let (mut swapped, mut limb) = (0u64, 0u64);
    for p in Part::ALL {
        let q = p.mirrored();
        let (g, m) = (p as usize, q as usize);
        if p == q || g >= n || m >= n {
            continue;
        }
        limb += c.counts[g * n + g] + c.counts[g * n + m];
        swapped += c.counts[g * n + m];
    }
    if limb == 0 {
        0.0
    } else {
        100.0 * swapped as f64 / limb as f64
    }
}

/// A canonical-part confusion matrix of predicted vs true labels of the same points.
pub fn confusion_of(pred: impl Iterator<Item = u8>, truth: impl Iterator<Item = u8>) -> Confusion {
    let mut c = Confusion::new(NUM_PARTS);
    for (p, t) in pred.zip(truth) {
        c.add(t, p);
    }
    c
}

/// Mean and standard deviation of a sample (metres).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

impl MeanStd {
    pub fn of(v: &[f64]) -> MeanStd {
        if v.is_empty() {
            return MeanStd::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        MeanStd {
            mean,
            std: var.sqrt(),
            n: v.len(),
        }
    }
}

/// A person's centroids: whole body and per canonical part.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PersonCentroids {
    pub body: Point3,
    pub parts: BTreeMap<u8, Point3>,
}

/// True centroids per person from points with true (part, person) labels: person k's body
/// centroid and part centroids (parts with at least `min_points` points).
pub fn true_centroids(points: &[[f32; 3]], truth: &[(u8, u16)], min_points: usize) -> BTreeMap<u16, PersonCentroids> {
    let mut acc: BTreeMap<u16, ([f64; 4], BTreeMap<u8, [f64; 4]>)> = BTreeMap::new();
    for (p, &(part, person)) in points.iter().zip(truth) {
        if person == crate::cloud::NO_PERSON {
            continue;
        }
        let e = acc.entry(person).or_default();
        for (s, ok) in [(&mut e.0, true), (e.1.entry(part).or_default(), part != 0)] {
            if ok {
                for k in 0..3 {
                    s[k] += p[k] as f64;
                }
                s[3] += 1.0;
            }
        }
    }
    let c = |s: &[f64; 4]| Point3::new(s[0] / s[3], s[1] / s[3], s[2] / s[3]);
    acc.into_iter()
        .filter(|(_, (b, _))| b[3] >= min_points.max(1) as f64)
        .map(|(k, (b, parts))| {
            let parts = parts
                .iter()
                .filter(|(p, s)| **p != 0 && s[3] >= min_points.max(1) as f64)
                .map(|(p, s)| (*p, c(s)))
                .collect();
            (k, PersonCentroids { body: c(&b), parts })
        })
        .collect()
}

/// Matches found persons to true persons by body centroid: nearest pairs first, one-to-one,
/// at most `max_distance_m` apart. Returns (found index, true id).
pub fn match_persons(found: &[Point3], truth: &BTreeMap<u16, PersonCentroids>, max_distance_m: f64) -> Vec<(usize, u16)> {
    let mut pairs: Vec<(f64, usize, u16)> = Vec::new();
    for (i, f) in found.iter().enumerate() {
        for (k, t) in truth {
            let d = (f - t.body).norm();
            if d <= max_distance_m {
                pairs.push((d, i, *k));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut used_f = vec![false; found.len()];
    let mut used_t = std::collections::BTreeSet::new();
    let mut out = Vec::new();
    for (_, i, k) in pairs {
        if !used_f[i] && !used_t.contains(&k) {
            used_f[i] = true;
            used_t.insert(k);
            out.push((i, k));
        }
    }
    out
}

/// Accumulates centroid errors (metres) per canonical part name and for the whole body.
#[derive(Clone, Debug, Default)]
pub struct CentroidErrors {
    pub per_part: BTreeMap<String, Vec<f64>>,
    pub body: Vec<f64>,
}

impl CentroidErrors {
    /// Adds one matched pair's errors.
    pub fn add(&mut self, found: &PersonCentroids, truth: &PersonCentroids) {
        self.body.push((found.body - truth.body).norm());
        for (part, t) in &truth.parts {
            if let (Some(f), Some(p)) = (found.parts.get(part), Part::from_u8(*part)) {
                self.per_part.entry(p.name().to_string()).or_default().push((f - t).norm());
            }
        }
    }
    pub fn summary(&self) -> (BTreeMap<String, MeanStd>, MeanStd) {
        (
            self.per_part.iter().map(|(k, v)| (k.clone(), MeanStd::of(v))).collect(),
            MeanStd::of(&self.body),
        )
    }
}
