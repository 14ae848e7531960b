//! Model-independent tensor work: building the input tensor from a colour image, mapping
//! colour pixels to output-grid coordinates, bilinear logit upsampling + argmax, and the
//! anchor-free box decode + NMS. Plain functions over plain buffers (no `ort` types).

use crate::cv;
use crate::image::{LabelImage, RgbImage};
use crate::parse::spec::{ColourOrder, GridAlignment, InputSpec, Layout, ResizeMode};
use crate::parse::{ParseError, PersonBox};
use rayon::prelude::*;

/// Where the colour image sits in the model input: `x_in = (x_c + 0.5) * scale_x - 0.5`
/// (pixel centres), content at the top-left, `content_*` pixels wide/high; the rest is padding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputGeometry {
    pub image_width: u32,
    pub image_height: u32,
    pub input_width: u32,
    pub input_height: u32,
    pub content_width: u32,
    pub content_height: u32,
    pub scale_x: f64,
    pub scale_y: f64,
}

impl InputGeometry {
    pub fn new(spec: &InputSpec, image_width: u32, image_height: u32) -> InputGeometry {
        let (iw, ih) = spec.size.for_image(image_width, image_height);
        let (cw, ch) = match spec.resize {
            ResizeMode::Stretch => (iw, ih),
            ResizeMode::Letterbox => {
                let r = (iw as f64 / image_width as f64).min(ih as f64 / image_height as f64);
                (
                    ((image_width as f64 * r).round() as u32).clamp(1, iw),
                    ((image_height as f64 * r).round() as u32).clamp(1, ih),
                )
            }
        };
        InputGeometry {
            image_width,
            image_height,
            input_width: iw,
            input_height: ih,
            content_width: cw,
            content_height: ch,
            scale_x: cw as f64 / image_width as f64,
            scale_y: ch as f64 / image_height as f64,
        }
    }
}

/// An input tensor ready for the runtime: shape (batch 1) and row-major f32 data.
#[derive(Clone, Debug, PartialEq)]
pub struct InputTensor {
    pub shape: [i64; 4],
    pub data: Vec<f32>,
    pub geometry: InputGeometry,
}

/// Lookup tables: normalised value of each 0..255 pixel value per model channel.
fn channel_luts(spec: &InputSpec) -> [[f32; 256]; 3] {
    let n = &spec.normalise;
    let mut lut = [[0f32; 256]; 3];
    for (c, t) in lut.iter_mut().enumerate() {
        for (p, v) in t.iter_mut().enumerate() {
            *v = (p as f32 * n.scale - n.mean[c]) / n.std[c];
        }
    }
    lut
}

/// Builds the model input for `image` (resize, pad, channel order, normalisation, layout).
pub fn prepare_input(spec: &InputSpec, image: &RgbImage) -> Result<InputTensor, ParseError> {
    if image.channels != 3 || image.width == 0 || image.height == 0 || image.data.len() != image.len_pixels() * 3 {
        return Err(ParseError::BadImage {
            message: format!(
                "{}x{}x{}: need a non-empty 3-channel RGB image",
                image.width, image.height, image.channels
            ),
        });
    }
    let g = InputGeometry::new(spec, image.width, image.height);
    let resized;
    let content = if g.content_width == image.width && g.content_height == image.height {
        image
    } else {
        resized = cv::resize_rgb(image, g.content_width, g.content_height).map_err(|e| ParseError::BadImage { message: e.to_string() })?;
        &resized
    };
    let lut = channel_luts(spec);
    // Model channel c reads image channel src[c].
    let src: [usize; 3] = match spec.colour {
        ColourOrder::Rgb => [0, 1, 2],
        ColourOrder::Bgr => [2, 1, 0],
    };
    let (iw, ih) = (g.input_width as usize, g.input_height as usize);
    let (cw, ch) = (g.content_width as usize, g.content_height as usize);
    let pad = spec.pad_value as usize;
    let plane = iw * ih;
    let mut data = vec![0f32; 3 * plane];
    match spec.layout {
        Layout::Nchw => {
            for c in 0..3 {
                let out = &mut data[c * plane..(c + 1) * plane];
                let t = &lut[c];
                out.fill(t[pad]);
                for y in 0..ch {
                    let row = &content.data[y * cw * 3..(y + 1) * cw * 3];
                    for (o, px) in out[y * iw..y * iw + cw].iter_mut().zip(row.chunks_exact(3)) {
                        *o = t[px[src[c]] as usize];
                    }
                }
            }
        }
        Layout::Nhwc => {
            let padv = [lut[0][pad], lut[1][pad], lut[2][pad]];
            for (y, out_row) in data.chunks_exact_mut(iw * 3).enumerate() {
                for (x, o) in out_row.chunks_exact_mut(3).enumerate() {
                    if y < ch && x < cw {
                        let i = (y * cw + x) * 3;
                        let px = &content.data[i..i + 3];
                        o[0] = lut[0][px[src[0]] as usize];
                        o[1] = lut[1][px[src[1]] as usize];
                        o[2] = lut[2][px[src[2]] as usize];
                    } else {
                        o.copy_from_slice(&padv);
                    }
                }
            }
        }
    }
    let shape = match spec.layout {
        Layout::Nchw => [1, 3, ih as i64, iw as i64],
        Layout::Nhwc => [1, ih as i64, iw as i64, 3],
    };
    Ok(InputTensor { shape, data, geometry: g })
}

/// A model output grid, channel-last: `data[(y * width + x) * channels + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<f32>,
}

impl Grid {
    /// From a [1, C, H, W] or [1, H, W, C] tensor.
    pub fn from_tensor(shape: &[i64], data: &[f32], layout: Layout) -> Option<Grid> {
        if shape.len() != 4 || shape[0] != 1 || shape.iter().any(|d| *d <= 0) {
            return None;
        }
        let s: Vec<usize> = shape.iter().map(|d| *d as usize).collect();
        let (c, h, w) = match layout {
            Layout::Nchw => (s[1], s[2], s[3]),
            Layout::Nhwc => (s[3], s[1], s[2]),
        };
        if data.len() != c * h * w {
            return None;
        }
        let data = match layout {
            Layout::Nhwc => data.to_vec(),
            Layout::Nchw => {
                let mut out = vec![0f32; data.len()];
                for ci in 0..c {
                    for (p, v) in data[ci * h * w..(ci + 1) * h * w].iter().enumerate() {
                        out[p * c + ci] = *v;
                    }
                }
                out
            }
        };
        Some(Grid {
            width: w,
            height: h,
            channels: c,
            data,
        })
    }
}

/// One axis of a bilinear sampling table: source cells `i0`, `i1` and the weight of `i1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tap {
    pub i0: u32,
    pub i1: u32,
    pub w1: f32,
}

/// Bilinear taps from `n_image` colour pixels to `cells` grid cells along one axis, through the
/// input mapping (`scale`, `input_len`) and the grid alignment. Clamped at the borders.
pub fn axis_taps(n_image: u32, scale: f64, input_len: u32, cells: usize, align: GridAlignment) -> Vec<Tap> {
    let last = cells.saturating_sub(1) as f64;
    (0..n_image)
        .map(|i| {
            let x_in = (i as f64 + 0.5) * scale - 0.5;
            let g = match align {
                GridAlignment::Corners if input_len > 1 => x_in * last / (input_len as f64 - 1.0),
                GridAlignment::Corners => 0.0,
                GridAlignment::Centers => (x_in + 0.5) * cells as f64 / input_len as f64 - 0.5,
            }
            .clamp(0.0, last);
            let i0 = g.floor() as u32;
            let i1 = (i0 + 1).min(last as u32);
            Tap {
                i0,
                i1,
                w1: (g - i0 as f64) as f32,
            }
        })
        .collect()
}

/// Decoding parameters for [`decode_parts`].
pub struct PartDecode<'a> {
    /// Canonical part id per class channel.
    pub class_parts: &'a [u8],
    /// Person logit threshold (logit of the probability threshold), if a person grid is given.
    pub person_logit_threshold: f32,
    /// Softmax floor for the best class, if any.
    pub min_class_probability: Option<f32>,
    pub alignment: GridAlignment,
}

/// Bilinearly upsamples the logits to the colour image and takes the argmax per pixel.
/// With a person grid (one channel), only pixels whose upsampled person logit exceeds the threshold get a part;
/// the rest are background. Rows run in parallel.
pub fn decode_parts(logits: &Grid, person: Option<&Grid>, geometry: &InputGeometry, d: &PartDecode) -> LabelImage {
    decode_parts_window(logits, person, geometry, d, [0, 0, geometry.image_width, geometry.image_height])
}

/// [`decode_parts`] over the window `[x0, y0, x1, y1)` of the image only (clamped to it): the
/// returned labels are the window's, `(x1 - x0) × (y1 - y0)`, equal to that part of
/// [`decode_parts`]'s image.
pub fn decode_parts_window(logits: &Grid, person: Option<&Grid>, geometry: &InputGeometry, d: &PartDecode, window: [u32; 4]) -> LabelImage {
    let (x1, y1) = (window[2].min(geometry.image_width), window[3].min(geometry.image_height));
    let (x0, y0) = (window[0].min(x1), window[1].min(y1));
    let w = (x1 - x0) as usize;
    let tx_all = axis_taps(
        geometry.image_width,
        geometry.scale_x,
        geometry.input_width,
        logits.width,
        d.alignment,
    );
    let ty_all = axis_taps(
        geometry.image_height,
        geometry.scale_y,
        geometry.input_height,
        logits.height,
        d.alignment,
    );
    let (tx, ty) = (&tx_all[x0 as usize..x1 as usize], &ty_all[y0 as usize..y1 as usize]);
    let c = logits.channels;
    let gw = logits.width;
    // First argmax of each grid cell (u16: up to 65535 classes).
    let cell_best: Vec<u16> = logits
        .data
        .chunks_exact(c.max(1))
        .map(|l| {
            let mut best = 0usize;
            for (k, v) in l.iter().enumerate() {
                if *v > l[best] {
                    best = k;
                }
            }
            best as u16
        })
        .collect();
    let shortcut = d.min_class_probability.is_none();
    let mut out = LabelImage::new(x1 - x0, y1 - y0, 1);
    if w == 0 {
        return out;
    }
    out.data.par_chunks_mut(w).enumerate().for_each_init(
        || (vec![0f32; gw * c], vec![0f32; gw], vec![0f32; c]),
        |(row_l, row_p, px), (y, out_row)| {
            let t = ty[y];
            let (a, b) = (t.i0 as usize, t.i1 as usize);
            let lerp_rows = |src: &[f32], ch: usize, dst: &mut [f32]| {
                let r0 = &src[a * gw * ch..(a + 1) * gw * ch];
                let r1 = &src[b * gw * ch..(b + 1) * gw * ch];
                for ((o, v0), v1) in dst.iter_mut().zip(r0).zip(r1) {
                    *o = v0 + (v1 - v0) * t.w1;
                }
            };
            // Person row first. Bilinear values never exceed the largest cell, so a row whose cells
            // are all below the threshold has no person pixel: skip its part logits.
            if let Some(p) = person {
                lerp_rows(&p.data, 1, row_p);
                if row_p.iter().all(|v| *v <= d.person_logit_threshold) {
                    return;
                }
            }
            let mut row_l_ready = false;
            let (ca, cb) = (&cell_best[a * gw..(a + 1) * gw], &cell_best[b * gw..(b + 1) * gw]);
            for (x, o) in out_row.iter_mut().enumerate() {
                let tp = tx[x];
                let (i0, i1) = (tp.i0 as usize, tp.i1 as usize);
                if person.is_some() {
                    let p = row_p[i0] + (row_p[i1] - row_p[i0]) * tp.w1;
                    if p <= d.person_logit_threshold {
                        *o = 0;
                        continue;
                    }
                }
                // If the four cells around the pixel share their (first) argmax k, every convex
                // combination of them has k as its first argmax too: no need to interpolate.
                let k = ca[i0];
                if shortcut && ca[i1] == k && cb[i0] == k && cb[i1] == k {
                    *o = d.class_parts[k as usize];
                    continue;
                }
                if !row_l_ready {
                    lerp_rows(&logits.data, c, row_l);
                    row_l_ready = true;
                }
                let (l0, l1) = (&row_l[i0 * c..(i0 + 1) * c], &row_l[i1 * c..(i1 + 1) * c]);
                let mut best = 0usize;
                let mut best_v = f32::NEG_INFINITY;
                for k in 0..c {
                    let v = l0[k] + (l1[k] - l0[k]) * tp.w1;
                    px[k] = v;
                    if v > best_v {
                        best_v = v;
                        best = k;
                    }
                }
                if let Some(min_p) = d.min_class_probability {
                    let sum: f32 = px.iter().map(|v| (v - best_v).exp()).sum();
                    if 1.0 / sum < min_p {
                        *o = 0;
                        continue;
                    }
                }
                *o = d.class_parts[best];
            }
        },
    );
    out
}

/// Bilinearly upsamples a one-channel grid (a person logit) to the window `[x0, y0, x1, y1)` of
/// the colour image (clamped to it), row-major over the window.
pub fn upsample_channel(grid: &Grid, geometry: &InputGeometry, alignment: GridAlignment, window: [u32; 4]) -> Vec<f32> {
    let (x1, y1) = (window[2].min(geometry.image_width), window[3].min(geometry.image_height));
    let (x0, y0) = (window[0].min(x1), window[1].min(y1));
    let w = (x1 - x0) as usize;
    let mut out = vec![0f32; w * (y1 - y0) as usize];
    if grid.channels != 1 || grid.width == 0 || grid.height == 0 || w == 0 {
        return out;
    }
    let tx = axis_taps(geometry.image_width, geometry.scale_x, geometry.input_width, grid.width, alignment);
    let ty = axis_taps(
        geometry.image_height,
        geometry.scale_y,
        geometry.input_height,
        grid.height,
        alignment,
    );
    let (tx, ty) = (&tx[x0 as usize..x1 as usize], &ty[y0 as usize..y1 as usize]);
    let gw = grid.width;
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let t = ty[y];
        let (r0, r1) = (&grid.data[t.i0 as usize * gw..], &grid.data[t.i1 as usize * gw..]);
        for (o, tp) in row.iter_mut().zip(tx) {
            let (i0, i1) = (tp.i0 as usize, tp.i1 as usize);
            let a = r0[i0] + (r0[i1] - r0[i0]) * tp.w1;
            let b = r1[i0] + (r1[i1] - r1[i0]) * tp.w1;
            *o = a + (b - a) * t.w1;
        }
    });
    out
}

impl Grid {
    /// Keeps only channel `c` (for a person logit stored in a multi-channel output).
    pub fn select_channel(&self, c: usize) -> Option<Grid> {
        if c >= self.channels {
            return None;
        }
        let data = self.data.chunks_exact(self.channels).map(|px| px[c]).collect();
        Some(Grid {
            width: self.width,
            height: self.height,
            channels: 1,
            data,
        })
    }
}

/// Parameters of the anchor-free (YOLOX-style) decode.
pub struct BoxDecode<'a> {
    pub strides: &'a [u32],
    pub num_classes: usize,
    pub person_class: usize,
    pub objectness: bool,
    pub apply_sigmoid: bool,
    pub score_threshold: f32,
    pub nms_iou: f32,
    pub max_detections: usize,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Decodes `[anchors, 4 + obj + classes]` rows into person boxes in colour-image pixels, then NMS.
/// Returns None when the row count does not match the strides' grids.
pub fn decode_boxes(rows: &[f32], geometry: &InputGeometry, d: &BoxDecode) -> Option<Vec<PersonBox>> {
    let cols = 4 + d.objectness as usize + d.num_classes;
    let (iw, ih) = (geometry.input_width, geometry.input_height);
    let n: usize = d.strides.iter().map(|s| ((iw / s) * (ih / s)) as usize).sum();
    if rows.len() != n * cols {
        return None;
    }
    let score_col = 4 + d.objectness as usize + d.person_class;
    let act = |v: f32| if d.apply_sigmoid { sigmoid(v) } else { v };
    let (wmax, hmax) = (geometry.image_width as f32, geometry.image_height as f32);
    let mut boxes = Vec::new();
    let mut row = 0usize;
    for &s in d.strides {
        let (gw, gh) = (iw / s, ih / s);
        for gy in 0..gh {
            for gx in 0..gw {
                let r = &rows[row * cols..(row + 1) * cols];
                row += 1;
                let obj = if d.objectness { act(r[4]) } else { 1.0 };
                let score = obj * act(r[score_col]);
                if !(score >= d.score_threshold) {
                    continue;
                }
                let sf = s as f32;
                let cx = (r[0] + gx as f32) * sf;
                let cy = (r[1] + gy as f32) * sf;
                let bw = r[2].min(20.0).exp() * sf;
                let bh = r[3].min(20.0).exp() * sf;
                let to_x = |v: f32| (v / geometry.scale_x as f32).clamp(0.0, wmax);
                let to_y = |v: f32| (v / geometry.scale_y as f32).clamp(0.0, hmax);
                let b = [to_x(cx - bw / 2.0), to_y(cy - bh / 2.0), to_x(cx + bw / 2.0), to_y(cy + bh / 2.0)];
                if b[2] > b[0] && b[3] > b[1] {
                    boxes.push(PersonBox { box_px: b, score });
                }
            }
        }
    }
    Some(nms(boxes, d.nms_iou, d.max_detections))
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Greedy non-maximum suppression, best score first.
pub fn nms(mut boxes: Vec<PersonBox>, iou_threshold: f32, max_detections: usize) -> Vec<PersonBox> {
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<PersonBox> = Vec::new();
    for b in boxes {
        if keep.len() >= max_detections {
            break;
        }
        if keep.iter().all(|k| iou(&k.box_px, &b.box_px) <= iou_threshold) {
            keep.push(b);
        }
    }
    keep
}
