//! Per-person (top-down) parsing: one crop per detection at the parser's input size, labels pasted
//! back with the detection's instance.
//!
//! Whole-frame parsing shrinks a large frame to the model's input, so a person a fraction of the
//! frame tall covers only a few cells of the model's output grid. Per person, the detection box grown by `crop_margin`
//! (each side, as a fraction of the box's size) and then widened or heightened to the crop
//! input's aspect ratio is resampled to `crop_width_px × crop_height_px`: every person gets the
//! model's full resolution. Pixels of the crop outside the image read black.
//!
//! Pasting: a crop writes only inside its detection box grown by `crop_margin` (not into the
//! aspect padding, where neighbours stand). A pixel several crops claim goes to the crop with the
//! highest person logit there. The pasted label's instance is the detection's (value k + 1 =
//! detection k; 0 = none), so a pixel's person comes from its crop.
//!
//! Plain functions over plain buffers; the model call is in [`crate::parse::model`].

use crate::image::{LabelImage, RgbImage};
use crate::parse::PersonBox;
use serde::{Deserialize, Serialize};

/// Whole-frame or per-person parsing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParseMode {
    /// The parser sees the whole colour image (resized to its input); detection runs beside it.
    WholeFrame,
    /// Detection first, then one crop per detection (see the module docs).
    PerPerson,
    /// Per view: `per_person` when the colour image's longer side is at least
    /// `auto_min_long_side_px` (a large frame that whole-frame parsing would shrink several
    /// times, as a 1920×1080 Kinect v2 colour image), `whole_frame` otherwise.
    #[default]
    Auto,
}

impl ParseMode {
    /// The mode for one colour image of `width × height` under `cfg`.
    pub fn for_image(self, width: u32, height: u32, cfg: &ParsingConfig) -> ParseMode {
        match self {
            ParseMode::Auto if width.max(height) >= cfg.auto_min_long_side_px => ParseMode::PerPerson,
            ParseMode::Auto => ParseMode::WholeFrame,
            m => m,
        }
    }
}

/// Parsing settings (part of the pipeline's `run.yaml`: `parsing`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParsingConfig {
    /// `whole_frame`, `per_person` or `auto`.
    pub mode: ParseMode,
    /// `auto`: colour images whose longer side is at least this many pixels are parsed per
    /// person.
    pub auto_min_long_side_px: u32,
    /// Per-person: each side of a detection box grows by this fraction of the box's width
    /// (left/right) or height (top/bottom) for the crop (unitless).
    pub crop_margin: f64,
    /// Per-person: model input width of a crop (pixels; BodyPix wants `16k + 1`, or `8k + 1`
    /// at stride 8). Ignored by models with a fixed input size, which use theirs.
    pub crop_width_px: u32,
    /// Per-person: model input height of a crop (pixels).
    pub crop_height_px: u32,
    /// Per-person: all crops of a view in one model run when the model's batch size is free.
    pub batch: bool,
    /// Per-person: fusion takes each body point's detection from the crop that labelled it
    /// (Algorithm 1's part regions inside several boxes, and points inside several persons'
    /// boxes). Off: the crops only give labels; fusion's overlap rules decide as after
    /// whole-frame parsing.
    pub use_instances: bool,
}

impl Default for ParsingConfig {
    fn default() -> Self {
        Self {
            mode: ParseMode::Auto,
            auto_min_long_side_px: 1280,
            crop_margin: 0.1,
            crop_width_px: 257,
            crop_height_px: 385,
            batch: true,
            use_instances: false,
        }
    }
}

impl ParsingConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.crop_margin.is_finite() && (0.0..=2.0).contains(&self.crop_margin)) {
            return Err(format!("crop_margin must be in 0..=2, got {}", self.crop_margin));
        }
        for (name, v) in [("crop_width_px", self.crop_width_px), ("crop_height_px", self.crop_height_px)] {
            if !(17..=2049).contains(&v) {
                return Err(format!("{name} must be in 17..=2049, got {v}"));
            }
        }
        Ok(())
    }
}

/// Labels of one view with the person instance of each pixel (per-person parsing).
#[derive(Clone, Debug, PartialEq)]
pub struct PersonLabels {
    pub labels: LabelImage,
    /// Value k + 1: the pixel's label came from detection k's crop; 0: from none. None after
    /// whole-frame parsing.
    pub instances: Option<LabelImage>,
}

/// One crop: the image region (colour pixels, may reach past the image) that becomes the model
/// input, and the part of the image its labels may be pasted into.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropRegion {
    /// Left, top of the region: whole colour pixels (edges), so that the region's pixel grid is
    /// the image's.
    pub x0: f64,
    pub y0: f64,
    /// Region size, colour pixels.
    pub width: f64,
    pub height: f64,
    /// Paste window `[x0, y0, x1, y1)` in whole pixels, inside the image.
    pub paste: [u32; 4],
}

/// The crop of `b` for a model input of `input_w × input_h` in an `image_w × image_h` image.
pub fn crop_region(b: &PersonBox, image_w: u32, image_h: u32, margin: f64, input_w: u32, input_h: u32) -> CropRegion {
    let [bx0, by0, bx1, by1] = b.box_px.map(|v| v as f64);
    let (bw, bh) = ((bx1 - bx0).max(1.0), (by1 - by0).max(1.0));
    let (gx0, gy0) = (bx0 - margin * bw, by0 - margin * bh);
    let (gw, gh) = (bw * (1.0 + 2.0 * margin), bh * (1.0 + 2.0 * margin));
    let aspect = input_w as f64 / input_h as f64;
    let (rw, rh) = if gw / gh < aspect { (gh * aspect, gh) } else { (gw, gw / aspect) };
    let (cx, cy) = (gx0 + gw / 2.0, gy0 + gh / 2.0);
    let clamp_x = |v: f64| v.round().clamp(0.0, image_w as f64) as u32;
    let clamp_y = |v: f64| v.round().clamp(0.0, image_h as f64) as u32;
    CropRegion {
        x0: (cx - rw / 2.0).floor(),
        y0: (cy - rh / 2.0).floor(),
        width: rw,
        height: rh,
        paste: [clamp_x(gx0), clamp_y(gy0), clamp_x(gx0 + gw), clamp_y(gy0 + gh)],
    }
}

impl CropRegion {
    /// Image x of the centre of model-input column `x_in` (pixel centres).
    #[inline]
    fn image_x(&self, x_in: f64, input_w: u32) -> f64 {
        self.x0 + (x_in + 0.5) * self.width / input_w as f64 - 0.5
    }
    #[inline]
    fn image_y(&self, y_in: f64, input_h: u32) -> f64 {
        self.y0 + (y_in + 0.5) * self.height / input_h as f64 - 0.5
    }
    /// Model-input x (continuous) of image column `u`.
    #[inline]
    pub fn input_x(&self, u: f64, input_w: u32) -> f64 {
        (u - self.x0 + 0.5) * input_w as f64 / self.width - 0.5
    }
    #[inline]
    pub fn input_y(&self, v: f64, input_h: u32) -> f64 {
        (v - self.y0 + 0.5) * input_h as f64 / self.height - 0.5
    }
}

/// The region resampled (bilinear) to `out_w × out_h` RGB; outside the image reads black.
pub fn resample_crop(image: &RgbImage, r: &CropRegion, out_w: u32, out_h: u32) -> RgbImage {
    let mut out = RgbImage::new(out_w, out_h, 3);
    let (w, h) = (image.width as i64, image.height as i64);
    let px = |x: i64, y: i64| -> [f32; 3] {
        if x < 0 || y < 0 || x >= w || y >= h {
            return [0.0; 3];
        }
        let i = ((y * w + x) * 3) as usize;
        [image.data[i] as f32, image.data[i + 1] as f32, image.data[i + 2] as f32]
    };
    let cols: Vec<(i64, f32)> = (0..out_w)
        .map(|x| {
            let sx = r.image_x(x as f64, out_w);
            (sx.floor() as i64, (sx - sx.floor()) as f32)
        })
        .collect();
    for y in 0..out_h {
        let sy = r.image_y(y as f64, out_h);
        let (y0, fy) = (sy.floor() as i64, (sy - sy.floor()) as f32);
        for (x, &(x0, fx)) in cols.iter().enumerate() {
            let (a, b, c, d) = (px(x0, y0), px(x0 + 1, y0), px(x0, y0 + 1), px(x0 + 1, y0 + 1));
            let o = out.index(x as u32, y);
            for k in 0..3 {
                let top = a[k] + (b[k] - a[k]) * fx;
                let bot = c[k] + (d[k] - c[k]) * fx;
                out.data[o + k] = (top + (bot - top) * fy).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// Where crops are pasted: the view's labels, instances and the winning person logit per pixel.
pub struct PasteBoard {
    pub labels: LabelImage,
    pub instances: LabelImage,
    best_logit: Vec<f32>,
}

impl PasteBoard {
    pub fn new(width: u32, height: u32) -> PasteBoard {
        PasteBoard {
            labels: LabelImage::new(width, height, 1),
            instances: LabelImage::new(width, height, 1),
            best_logit: vec![f32::NEG_INFINITY; width as usize * height as usize],
        }
    }

    /// Pastes crop `instance`'s decoded labels into its paste window. `label_at(u, v)` and
    /// `person_logit_at(u, v)` give the crop's part label (0 = background) and person logit at
    /// image pixel (u, v). A pixel takes the crop's label when the crop sees a body part there
    /// with a higher person logit than every crop pasted before.
    pub fn paste(
        &mut self,
        region: &CropRegion,
        instance: u8,
        mut label_at: impl FnMut(u32, u32) -> u8,
        mut person_logit_at: impl FnMut(u32, u32) -> f32,
    ) {
        let w = self.labels.width as usize;
        let [x0, y0, x1, y1] = region.paste;
        for v in y0..y1 {
            for u in x0..x1 {
                let l = label_at(u, v);
                if l == 0 {
                    continue;
                }
                let p = person_logit_at(u, v);
                let i = v as usize * w + u as usize;
                if p > self.best_logit[i] {
                    self.best_logit[i] = p;
                    self.labels.data[i] = l;
                    self.instances.data[i] = instance;
                }
            }
        }
    }

    pub fn finish(self) -> PersonLabels {
        PersonLabels {
            labels: self.labels,
            instances: Some(self.instances),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pb(b: [f32; 4]) -> PersonBox {
        PersonBox { box_px: b, score: 0.9 }
    }

    #[test]
    fn region_has_the_input_aspect_and_holds_the_grown_box() {
        let r = crop_region(&pb([100.0, 50.0, 160.0, 250.0]), 640, 480, 0.1, 257, 385);
        assert!((r.width / r.height - 257.0 / 385.0).abs() < 1e-9);
        assert!(r.x0 <= 94.0 && r.x0 + r.width >= 166.0);
        assert!((r.y0 - 30.0).abs() < 1e-9 && (r.height - 240.0).abs() < 1e-9);
        assert_eq!(r.paste, [94, 30, 166, 270]);
        // The input mapping inverts the image mapping.
        let x = r.image_x(10.0, 257);
        assert!((r.input_x(x, 257) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn resample_maps_region_pixels_and_pads_black() {
        let mut img = RgbImage::new(8, 8, 3);
        for v in 0..8 {
            for u in 0..8 {
                img.pixel_mut(u, v).copy_from_slice(&[u as u8 * 10, v as u8 * 10, 200]);
            }
        }
        // Region = pixels 2..6 × 2..6 at scale 1: the crop is a copy.
        let r = CropRegion {
            x0: 2.0,
            y0: 2.0,
            width: 4.0,
            height: 4.0,
            paste: [2, 2, 6, 6],
        };
        let c = resample_crop(&img, &r, 4, 4);
        assert_eq!(c.pixel(0, 0), &[20, 20, 200]);
        assert_eq!(c.pixel(3, 1), &[50, 30, 200]);
        // Past the image's right edge: black.
        let r = CropRegion { x0: 6.0, ..r };
        let c = resample_crop(&img, &r, 4, 4);
        assert_eq!(c.pixel(3, 0), &[0, 0, 0]);
    }

    #[test]
    fn auto_mode_parses_large_frames_per_person() {
        let cfg = ParsingConfig::default();
        assert_eq!(ParseMode::Auto.for_image(640, 480, &cfg), ParseMode::WholeFrame);
        assert_eq!(ParseMode::Auto.for_image(1920, 1080, &cfg), ParseMode::PerPerson);
        assert_eq!(ParseMode::WholeFrame.for_image(1920, 1080, &cfg), ParseMode::WholeFrame);
        assert_eq!(ParseMode::PerPerson.for_image(640, 480, &cfg), ParseMode::PerPerson);
    }

    #[test]
    fn overlap_goes_to_the_higher_person_logit_and_keeps_instances() {
        let mut board = PasteBoard::new(10, 4);
        let a = CropRegion {
            x0: 0.0,
            y0: 0.0,
            width: 6.0,
            height: 4.0,
            paste: [0, 0, 6, 4],
        };
        let b = CropRegion {
            x0: 4.0,
            paste: [4, 0, 10, 4],
            ..a
        };
        // Crop 1 (instance 1) says torso everywhere with logit 1; crop 2 says head with logit
        // 2 on x ≥ 5, background elsewhere.
        board.paste(&a, 1, |_, _| 2, |_, _| 1.0);
        board.paste(&b, 2, |u, _| if u >= 5 { 1 } else { 0 }, |_, _| 2.0);
        let out = board.finish();
        let inst = out.instances.unwrap();
        assert_eq!((out.labels.get(4, 0), inst.get(4, 0)), (2, 1), "crop 2 saw background");
        assert_eq!((out.labels.get(5, 0), inst.get(5, 0)), (1, 2), "crop 2's higher logit");
        assert_eq!((out.labels.get(8, 3), inst.get(8, 3)), (1, 2));
        assert_eq!((out.labels.get(0, 0), inst.get(0, 0)), (2, 1));
    }
}
