//! Left/right for parsers without sides (Pascal-Person-Part models).
//!
//! The fitter does not split limb classes into sides up front: 2-means per limb class splits
//! parallel legs top/bottom instead of left/right. Instead, a limb point without a side matches
//! the vertices of both sides of its Pascal
//! group, the initialisation tries four facing directions (the better short fit wins), and the
//! sides come out of the fit: label refinement gives every point its sided part.
//! [`two_means`] remains as a building block (tested).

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
    let far = |from: &Point3| {
        *idx.iter()
            .max_by(|&&a, &&b| (pts[a] - from).norm_squared().total_cmp(&(pts[b] - from).norm_squared()))
            .unwrap_or(&idx[0])
    };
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
