//! Left/right resolution for parsers without sides (Pascal-Person-Part models): each limb class
//! is split into two spatial clusters, the clusters are linked along each limb chain (upper →
//! lower → hand/foot by proximity), the arm strands are matched to the leg strands on the same
//! side, and the two remaining global assignments (which strand is the person's left) are
//! returned as hypotheses for the fitter to test — which one is right depends on whether the
//! person faces one way or the other, and only the full surface fit can tell.

use crate::geom::{Point3, Vector3};
use crate::parts::{Part, Side};

/// True when the labels carry limb classes but never a right-side one: the parser had no sides
/// (its limbs were written as the left canonical part) and the fitter must resolve them.
pub fn needs_side_resolution(parts: &[Part]) -> bool {
    let (mut left, mut right) = (0usize, 0usize);
    for p in parts {
        match p.side() {
            Side::Left => left += 1,
            Side::Right => right += 1,
            Side::Centre => {}
        }
    }
    right == 0 && left >= 10
}

/// Splits `idx` (indices into `pts`) into two clusters with Lloyd's 2-means, seeded by the
/// farthest-pair heuristic. Returns (a, b); b is empty when there are fewer than 2 points.
pub fn two_means(pts: &[Point3], idx: &[usize]) -> (Vec<usize>, Vec<usize>) {
    if idx.len() < 2 {
        return (idx.to_vec(), Vec::new());
    }
    let mean = |ix: &[usize]| -> Point3 {
        let mut s = Vector3::zeros();
        for &i in ix {
            s += pts[i].coords;
        }
        Point3::from(s / ix.len().max(1) as f64)
    };
    let c = mean(idx);
    let far = |from: &Point3| *idx.iter().max_by(|&&a, &&b| (pts[a] - from).norm_squared().total_cmp(&(pts[b] - from).norm_squared())).unwrap_or(&idx[0]);
    let i0 = far(&c);
    let i1 = far(&pts[i0]);
    let (mut ca, mut cb) = (pts[i0], pts[i1]);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..10 {
        a.clear();
        b.clear();
        for &i in idx {
            if (pts[i] - ca).norm_squared() <= (pts[i] - cb).norm_squared() {
                a.push(i)
            } else {
                b.push(i)
            }
        }
        if a.is_empty() || b.is_empty() {
            break;
        }
        let (na, nb) = (mean(&a), mean(&b));
        let moved = (na - ca).norm() + (nb - cb).norm();
        ca = na;
        cb = nb;
        if moved < 1e-5 {
            break;
        }
    }
    (a, b)
}

fn min_set_distance(pts: &[Point3], a: &[usize], b: &[usize]) -> f64 {
    // Sub-sampled minimum distance between two point sets (the joint between linked segments).
    let step_a = (a.len() / 64).max(1);
    let step_b = (b.len() / 64).max(1);
    let mut best = f64::INFINITY;
    for &i in a.iter().step_by(step_a) {
        for &j in b.iter().step_by(step_b) {
            best = best.min((pts[i] - pts[j]).norm_squared());
        }
    }
    best.sqrt()
}

fn centroid(pts: &[Point3], ix: &[usize]) -> Option<Point3> {
    if ix.is_empty() {
        return None;
    }
    let mut s = Vector3::zeros();
    for &i in ix {
        s += pts[i].coords;
    }
    Some(Point3::from(s / ix.len() as f64))
}

/// Two strands (a, b) of a limb chain: per stage, the point indices on each strand.
fn chain_strands(pts: &[Point3], parts: &[Part], chain: &[Part]) -> [Vec<Vec<usize>>; 2] {
    let mut strands: [Vec<Vec<usize>>; 2] = [Vec::new(), Vec::new()];
    for (s, &class) in chain.iter().enumerate() {
        let idx: Vec<usize> = (0..pts.len()).filter(|&i| parts[i] == class || parts[i] == class.mirrored()).collect();
        let (c0, c1) = two_means(pts, &idx);
        let swap = if s == 0 {
            false
        } else {
            // Link to the previous non-empty stage on each strand.
            let prev = |k: usize| strands[k].iter().rev().find(|v| !v.is_empty()).cloned().unwrap_or_default();
            let (p0, p1) = (prev(0), prev(1));
            let d = |x: &[usize], y: &[usize]| if x.is_empty() || y.is_empty() { 0.0 } else { min_set_distance(pts, x, y) };
            d(&p0, &c0) + d(&p1, &c1) > d(&p0, &c1) + d(&p1, &c0)
        };
        if swap {
            strands[0].push(c1);
            strands[1].push(c0);
        } else {
            strands[0].push(c0);
            strands[1].push(c1);
        }
    }
    strands
}

/// The two side hypotheses for a cloud whose limbs have no reliable sides: per point, the part
/// label under hypothesis 0 and under hypothesis 1 (sides swapped). Centre parts and
/// background are kept.
pub fn side_hypotheses(pts: &[Point3], parts: &[Part]) -> [Vec<Part>; 2] {
    use Part::*;
    let arms = chain_strands(pts, parts, &[UpperArmLeft, LowerArmLeft, HandLeft]);
    let legs = chain_strands(pts, parts, &[UpperLegLeft, LowerLegLeft, FootLeft]);
    let strand_centroid = |s: &Vec<Vec<usize>>| -> Option<Point3> { s.iter().find(|v| !v.is_empty()).and_then(|v| centroid(pts, v)) };
    // Left-right axis from the legs (or the arms), arms matched to legs by their projection.
    let axis_from = |s: &[Vec<Vec<usize>>; 2]| -> Option<Vector3> { Some(strand_centroid(&s[0])? - strand_centroid(&s[1])?) };
    let leg_axis = axis_from(&legs);
    let arm_axis = axis_from(&arms);
    // arm strand k goes with leg strand 0 when it lies on leg strand 0's side.
    let arm_swap = match (leg_axis, arm_axis) {
        (Some(l), Some(a)) => a.dot(&l) < 0.0,
        _ => false,
    };
    let mut hyp0 = parts.to_vec();
    let assign = |out: &mut Vec<Part>, strands: &[Vec<Vec<usize>>; 2], left_strand: usize| {
        for (k, strand) in strands.iter().enumerate() {
            for stage in strand {
                for &i in stage {
                    let p = parts[i];
                    let left = if p.side() == Side::Right { p.mirrored() } else { p };
                    out[i] = if k == left_strand { left } else { left.mirrored() };
                }
            }
        }
    };
    assign(&mut hyp0, &legs, 0);
    assign(&mut hyp0, &arms, if arm_swap { 1 } else { 0 });
    let hyp1: Vec<Part> = hyp0.iter().map(|p| p.mirrored()).collect();
    [hyp0, hyp1]
}
