//! Soft labels (issue 17, item 2): per colour pixel, the parser's P(person) and its most
//! probable canonical body parts given a person ([`SoftLabel`]), instead of the argmax alone.
//!
//! The class logits and the person logit are interpolated to the pixel exactly as the hard
//! decoder ([`super::tensor::decode_parts_window`]) interpolates them; the class softmax is
//! summed into canonical parts (BodyPix's left and right face are both the head) and the
//! [`SOFT_TOP_K`] largest are kept (where P(person) ≥ 30 %). A spec without a person output takes P(person) as one minus
//! the probability of its background classes.

use crate::cloud::{SoftLabel, SOFT_TOP_K};
use crate::image::Image;
use crate::parse::tensor::{axis_taps, Grid, InputGeometry, PartDecode};
use crate::parts::NUM_PARTS;
use rayon::prelude::*;

/// Per-pixel soft labels at colour resolution.
pub type SoftLabelImage = Image<SoftLabel>;

/// Pixels whose P(person) is below this keep only P(person): their part slots stay empty, so
/// a view that sees no person at a point has no say in which body part it is (and the decode
/// costs one sigmoid there).
const MIN_PERSON_FOR_PARTS: f32 = 0.3;

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn quantise(p: f32) -> u8 {
    (p.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The [`SOFT_TOP_K`] largest body parts of `mass` (indexed by canonical part; index 0 unused).
fn top_parts(mass: &[f32; NUM_PARTS], body_mass: f32) -> ([u8; SOFT_TOP_K], [u8; SOFT_TOP_K]) {
    let mut parts = [0u8; SOFT_TOP_K];
    let mut probs = [0u8; SOFT_TOP_K];
    let mut taken = [false; NUM_PARTS];
    let norm = if body_mass > 0.0 { 1.0 / body_mass } else { 0.0 };
    for slot in 0..SOFT_TOP_K {
        let best = (1..NUM_PARTS).filter(|k| !taken[*k]).max_by(|a, b| mass[*a].total_cmp(&mass[*b]));
        let Some(k) = best.filter(|k| mass[*k] > 0.0) else { break };
        taken[k] = true;
        parts[slot] = k as u8;
        probs[slot] = quantise(mass[k] * norm);
    }
    (parts, probs)
}

/// P(part | person) summed into canonical parts (index 0 unused) of one pixel's class logits,
/// and the share of the body classes (P(person) when there is no person output).
fn part_probabilities(l: &[f32], class_parts: &[u8]) -> ([f32; NUM_PARTS], f32) {
    let max = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut mass = [0f32; NUM_PARTS];
    let mut total = 0f32;
    for (v, &part) in l.iter().zip(class_parts) {
        let e = (v - max).exp();
        total += e;
        if let Some(m) = mass.get_mut(part as usize) {
            *m += e;
        }
    }
    mass[0] = 0.0;
    let body: f32 = mass.iter().sum();
    let norm = if body > 0.0 { 1.0 / body } else { 0.0 };
    for m in mass.iter_mut() {
        *m *= norm;
    }
    (mass, if total > 0.0 { body / total } else { 0.0 })
}

/// Soft labels of the whole image (`geometry.image_width` × `image_height` pixels), the class
/// and person logits interpolated as the hard decoder interpolates them (so the soft label's
/// first part is the hard label). Pixels whose P(person) is below 30 % only carry P(person)
/// (with a person output; without one every pixel gets its parts).
pub fn decode_soft(logits: &Grid, person: Option<&Grid>, geometry: &InputGeometry, d: &PartDecode) -> SoftLabelImage {
    let (w, h) = (geometry.image_width, geometry.image_height);
    let mut out = SoftLabelImage::new(w, h, 1);
    let c = logits.channels;
    if w == 0 || h == 0 || c == 0 || logits.width == 0 || logits.height == 0 {
        return out;
    }
    let tx = axis_taps(w, geometry.scale_x, geometry.input_width, logits.width, d.alignment);
    let ty = axis_taps(h, geometry.scale_y, geometry.input_height, logits.height, d.alignment);
    let gw = logits.width;
    out.data.par_chunks_mut(w as usize).enumerate().for_each_init(
        || (vec![0f32; gw * c], vec![0f32; gw], vec![0f32; c]),
        |(row_l, row_p, px), (y, row)| {
            let t = ty[y];
            let (a, b) = (t.i0 as usize, t.i1 as usize);
            let lerp_rows = |src: &[f32], ch: usize, dst: &mut [f32]| {
                let (r0, r1) = (&src[a * gw * ch..(a + 1) * gw * ch], &src[b * gw * ch..(b + 1) * gw * ch]);
                for ((o, v0), v1) in dst.iter_mut().zip(r0).zip(r1) {
                    *o = v0 + (v1 - v0) * t.w1;
                }
            };
            if let Some(p) = person {
                lerp_rows(&p.data, 1, row_p);
            }
            let mut row_l_ready = false;
            for (x, o) in row.iter_mut().enumerate() {
                let tp = tx[x];
                let (i0, i1) = (tp.i0 as usize, tp.i1 as usize);
                let p_person = person.map(|_| sigmoid(row_p[i0] + (row_p[i1] - row_p[i0]) * tp.w1));
                if let Some(p) = p_person.filter(|p| *p < MIN_PERSON_FOR_PARTS) {
                    *o = SoftLabel {
                        person_u8: quantise(p),
                        ..SoftLabel::default()
                    };
                    continue;
                }
                if !row_l_ready {
                    lerp_rows(&logits.data, c, row_l);
                    row_l_ready = true;
                }
                let (l0, l1) = (&row_l[i0 * c..(i0 + 1) * c], &row_l[i1 * c..(i1 + 1) * c]);
                for k in 0..c {
                    px[k] = l0[k] + (l1[k] - l0[k]) * tp.w1;
                }
                let (q, body) = part_probabilities(px, d.class_parts);
                let (parts, probs_u8) = top_parts(&q, 1.0);
                *o = SoftLabel {
                    parts,
                    probs_u8,
                    person_u8: quantise(p_person.unwrap_or(body)),
                };
            }
        },
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parse::spec::GridAlignment;

    fn one_cell(l: &[f32]) -> Grid {
        Grid {
            width: 1,
            height: 1,
            channels: l.len(),
            data: l.to_vec(),
        }
    }

    fn geometry(w: u32, h: u32) -> InputGeometry {
        InputGeometry {
            image_width: w,
            image_height: h,
            input_width: w,
            input_height: h,
            content_width: w,
            content_height: h,
            scale_x: 1.0,
            scale_y: 1.0,
        }
    }

    #[test]
    fn classes_of_one_part_add_up_and_the_top_parts_come_first() {
        // Classes: head (two of them), torso, upper arm left.
        let class_parts = [1u8, 1, 2, 3];
        let l = [1.0f32, 1.0, 1.5, -3.0];
        let d = PartDecode {
            class_parts: &class_parts,
            person_logit_threshold: 0.0,
            min_class_probability: None,
            alignment: GridAlignment::default(),
        };
        let img = decode_soft(&one_cell(&l), Some(&one_cell(&[2.0])), &geometry(2, 2), &d);
        let s = img.get(1, 1);
        assert_eq!(s.parts, [1, 2, 3], "the two head classes together outweigh the torso");
        let e: Vec<f32> = l.iter().map(|v| v.exp()).collect();
        let sum: f32 = e.iter().sum();
        assert_eq!(s.probs_u8[0], quantise((e[0] + e[1]) / sum));
        assert_eq!(s.person_u8, quantise(sigmoid(2.0)));
        // Below 30 % person probability only P(person) is kept.
        let img = decode_soft(&one_cell(&l), Some(&one_cell(&[-4.0])), &geometry(2, 2), &d);
        assert_eq!(img.get(0, 0).parts, [0, 0, 0]);
    }

    #[test]
    fn without_a_person_output_background_classes_give_p_person() {
        let class_parts = [0u8, 2];
        let (q, p) = part_probabilities(&[0.0, 0.0], &class_parts);
        assert_eq!(p, 0.5);
        assert_eq!((q[2], q[1]), (1.0, 0.0), "P(torso | person) = 1");
    }
}
