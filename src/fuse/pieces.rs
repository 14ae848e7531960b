//! Depth-continuous pieces of one view's body points: the connected components of the view's
//! depth image (8-neighbours) where neighbouring body pixels differ in depth by less than
//! [`max_depth_step_m`] and carry parts that one body's surface joins ([`Part::joins`]: the
//! same part, or a part and the one it hangs from). Two people who overlap in the image are cut
//! apart by the jump in depth along the outline of the one in front (a flying pixel there lies
//! between the two depths, so it links neither side to the other); where they touch, only
//! parts that could be one body's link them (one's foot on the other's shin does not).
//! Algorithm 1 uses them to hand a part region that several detection boxes hold to the
//! detection that the rest of its piece belongs to (see
//! [`super::boxes::single_view_boxes_indexed`]).

use super::proj32::Projector32;
use crate::calib::RgbdCamera;
use crate::cloud::LabelledPoint;
use crate::parts::Part;

/// No piece (a point that does not project into the depth image).
pub const NO_PIECE: u32 = u32::MAX;

/// Largest depth step between neighbouring pixels of one surface at depth `z_m`: 2 cm plus
/// 1.5 % of the depth (a depth pixel spans ~3 mm per metre; a body surface seen at 80° from
/// its normal steps ~6 times that; sensor noise grows with depth). People are rarely nearer
/// each other than 10 cm in depth without touching.
#[inline]
pub fn max_depth_step_m(z_m: f32) -> f32 {
    0.02 + 0.015 * z_m
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[i as usize];
        parent[i as usize] = parent[p as usize];
        i = p;
    }
    i
}

/// The piece of each of `body` (indices into `points`, this view's body points): the points
/// are put back into the view's depth image (by projecting them through the depth camera; the
/// nearest wins a pixel) and the image's depth-continuous components numbered 0.. in order of
/// first appearance. A point that loses its pixel to a nearer point takes that pixel's piece
/// when its depth is within a step of it; it and points outside the depth image otherwise get
/// [`NO_PIECE`].
pub fn depth_pieces(camera: &RgbdCamera, points: &[LabelledPoint], body: &[u32]) -> Vec<u32> {
    let proj = Projector32::new(&camera.depth, &camera.world_from_depth().inverse());
    let (w_img, h_img) = (proj.width as i64, proj.height as i64);
    let mut out = vec![NO_PIECE; body.len()];
    // Each point's pixel and depth, and the pixels' bounding box (the grid covers only that).
    let mut at: Vec<(u32, u32, f32)> = Vec::with_capacity(body.len());
    let (mut x0, mut y0, mut x1, mut y1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
    for &i in body {
        let px = points.get(i as usize).and_then(|p| proj.project(&p.p_world)).and_then(|(u, v, z)| {
            // Nearest pixel (`as` truncates: `+ 0.5` rounds the non-negative coordinates kept).
            let inside = u >= -0.5 && v >= -0.5;
            let (u, v) = ((u + 0.5) as i64, (v + 0.5) as i64);
            (inside && u < w_img && v < h_img).then_some((u, v, z))
        });
        match px {
            Some((u, v, z)) => {
                (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
                at.push((u as u32, v as u32, z));
            }
            None => at.push((u32::MAX, u32::MAX, f32::NAN)),
        }
    }
    if x0 > x1 {
        return out;
    }
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let cell = |u: u32, v: u32| (v as usize - y0 as usize) * w + (u as usize - x0 as usize);
    let mut holder = vec![u32::MAX; w * h];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut part = vec![0u8; w * h];
    for (k, &(u, v, z)) in at.iter().enumerate() {
        if u == u32::MAX {
            continue;
        }
        let c = cell(u, v);
        if z < depth[c] {
            depth[c] = z;
            holder[c] = k as u32;
            part[c] = points[body[k] as usize].part;
        }
    }
    // Which parts one body's surface joins, as a table.
    let mut joins = [[false; 16]; 16];
    for (a, row) in joins.iter_mut().enumerate() {
        for (b, j) in row.iter_mut().enumerate() {
            *j = Part::joins(a as u8, b as u8);
        }
    }
    let joined = |a: u8, b: u8| joins[(a & 15) as usize][(b & 15) as usize];
    // One scan with union-find (parent indices are cell indices): each filled pixel links to its
    // filled neighbours already scanned (left, up-left, up, up-right).
    let mut parent: Vec<u32> = (0..(w * h) as u32).collect();
    for y in 0..h {
        for x in 0..w {
            let c = y * w + x;
            if holder[c] == u32::MAX {
                continue;
            }
            let (z, pc) = (depth[c], part[c]);
            let mut root = c as u32;
            let mut link = |parent: &mut Vec<u32>, d: usize| {
                if holder[d] == u32::MAX || !joined(pc, part[d]) || (depth[d] - z).abs() >= max_depth_step_m(z.min(depth[d])) {
                    return;
                }
                let r = find(parent, d as u32);
                if r != root {
                    let (lo, hi) = (r.min(root), r.max(root));
                    parent[hi as usize] = lo;
                    root = lo;
                }
            };
            if x > 0 {
                link(&mut parent, c - 1);
            }
            if y > 0 {
                if x > 0 {
                    link(&mut parent, c - w - 1);
                }
                link(&mut parent, c - w);
                if x + 1 < w {
                    link(&mut parent, c - w + 1);
                }
            }
        }
    }
    let mut number = vec![NO_PIECE; w * h];
    let mut next = 0u32;
    for (k, &(u, v, z)) in at.iter().enumerate() {
        if u == u32::MAX {
            continue;
        }
        let c = cell(u, v);
        if holder[c] as usize != k && !((z - depth[c]).abs() < max_depth_step_m(depth[c])) {
            continue;
        }
        let root = find(&mut parent, c as u32) as usize;
        if number[root] == NO_PIECE {
            number[root] = next;
            next += 1;
        }
        out[k] = number[root];
    }
    out
}
