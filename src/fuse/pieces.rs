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
    let (w, h) = (proj.width as usize, proj.height as usize);
    let mut out = vec![NO_PIECE; body.len()];
    if w == 0 || h == 0 || body.is_empty() {
        return out;
    }
    let mut cell_of = vec![u32::MAX; body.len()];
    let mut holder = vec![u32::MAX; w * h];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut part = vec![0u8; w * h];
    for (k, &i) in body.iter().enumerate() {
        let Some(p) = points.get(i as usize) else { continue };
        let Some((u, v, z)) = proj.project(&p.p_world) else { continue };
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 || u >= w as f32 || v >= h as f32 {
            continue;
        }
        let c = v as usize * w + u as usize;
        cell_of[k] = c as u32;
        if z < depth[c] {
            depth[c] = z;
            holder[c] = k as u32;
            part[c] = p.part;
        }
    }
    // Union-find over the filled pixels (parent indices are pixel indices).
    let mut parent: Vec<u32> = (0..(w * h) as u32).collect();
    for y in 0..h {
        for x in 0..w {
            let c = y * w + x;
            if holder[c] == u32::MAX {
                continue;
            }
            let z = depth[c];
            // Right, down-left, down, down-right: each pair once.
            let mut link = |d: usize| {
                if holder[d] != u32::MAX && (depth[d] - z).abs() < max_depth_step_m(z.min(depth[d])) && Part::joins(part[c], part[d]) {
                    let (a, b) = (find(&mut parent, c as u32), find(&mut parent, d as u32));
                    if a != b {
                        parent[a.max(b) as usize] = a.min(b);
                    }
                }
            };
            if x + 1 < w {
                link(c + 1);
            }
            if y + 1 < h {
                if x > 0 {
                    link(c + w - 1);
                }
                link(c + w);
                if x + 1 < w {
                    link(c + w + 1);
                }
            }
        }
    }
    let mut number = vec![NO_PIECE; w * h];
    let mut next = 0u32;
    for (k, &c) in cell_of.iter().enumerate() {
        if c == u32::MAX {
            continue;
        }
        let c = c as usize;
        let z_point = points.get(body[k] as usize).map(|p| proj.depth(&p.p_world)).unwrap_or(f32::NAN);
        if holder[c] as usize != k && !((z_point - depth[c]).abs() < max_depth_step_m(depth[c])) {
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
