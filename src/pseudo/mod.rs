//! Pseudo ground truth for the 2D parser from the fitted bodies (seed 000 §3.7, in 2D).
//!
//! The fitted bodies give better part labels than the parser did; rendered back into every
//! camera they become per-pixel training labels for the parser. Per colour pixel:
//!
//! 1. **Render** the frame's fitted bodies ([`crate::render`]): part, person, rendered depth,
//!    with occlusion between people.
//! 2. **Measure**: the view's back-projected points, projected into the colour camera, give the
//!    measured depth at each colour pixel ([`measured_depth_in_color`]).
//! 3. **Decide** ([`pseudo_labels`]): a rendered body pixel whose measured depth agrees with the
//!    rendered depth (within `depth_tolerance_m`) takes the body's part and person; a pixel no
//!    body covers is background (without a depth return too, unless `no_depth_is_background`
//!    is off: beyond the sensor's range nothing is a person the fit missed). Everything else
//!    is *ignore* ([`IGNORE`]): a body surface the depth does not confirm (an occluder in
//!    front, a fit off the data, no return), a band of `boundary_px` around every rendered silhouette (the fit's
//!    outline is uncertain by a few pixels), and the box of any detection that no rendered body
//!    covers (a person the fit missed must not become background).
//!
//! [`Agreement`] scores the labels against a recording's ground truth beside the parser's own.

pub mod dataset;

use crate::calib::RgbdCamera;
use crate::cloud::LabelledPoint;
use crate::eval::seg::Confusion;
use crate::geom::Point3;
use crate::image::{dilate_mask, min_filter, LabelImage};
use crate::parse::PersonBox;
use crate::parts::NUM_PARTS;
use crate::render::BodyRender;
use serde::{Deserialize, Serialize};

/// The label of a pixel that is not to be trained on (the LIP / CIHP convention).
pub const IGNORE: u8 = 255;

/// Settings of the pseudo labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PseudoConfig {
    /// A rendered body pixel is labelled when the measured depth is within this of the rendered
    /// depth, metres (clothing and depth noise sit within it; an occluder does not).
    pub depth_tolerance_m: f64,
    /// Pixels within this many pixels of a rendered silhouette's edge are ignored.
    pub boundary_px: u32,
    /// A detection box less than this fraction covered by rendered bodies is a person the fit
    /// missed: its pixels are ignored instead of becoming background.
    pub min_box_coverage: f64,
    /// Pixels no body covers, within this many pixels of a rendered body and ...
    pub clothing_band_px: u32,
    /// ... with a measured depth within this of that body's depth, metres, are ignored: loose
    /// clothing and hair that the naked fitted body does not cover are not background.
    pub clothing_margin_m: f64,
    /// Pixels no body covers and without a depth return are background (else ignored).
    pub no_depth_is_background: bool,
    /// A fit whose median point-to-surface residual exceeds this is not trusted: its pixels are
    /// ignored (it still hides what is behind it), metres.
    pub max_fit_residual_m: f64,
    /// A fit that disagrees with the parser's labels on more than this fraction of its points
    /// (the fitter's `relabelled_fraction`) is not trusted either: a body turned the wrong way
    /// or with swapped limbs fits the depth well and the labels badly.
    pub max_relabelled_fraction: f64,
}

impl Default for PseudoConfig {
    fn default() -> Self {
        PseudoConfig {
            depth_tolerance_m: 0.04,
            boundary_px: 2,
            min_box_coverage: 0.15,
            clothing_band_px: 20,
            clothing_margin_m: 0.15,
            no_depth_is_background: true,
            max_fit_residual_m: 0.03,
            max_relabelled_fraction: 0.4,
        }
    }
}

impl PseudoConfig {
    /// Whether a fit is good enough to label from (see `max_fit_residual_m` and
    /// `max_relabelled_fraction`).
    pub fn trusts(&self, report: &crate::fit::FitReport) -> bool {
        report.residual_median_m <= self.max_fit_residual_m && report.relabelled_fraction <= self.max_relabelled_fraction
    }

    /// Checks every field; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.depth_tolerance_m.is_finite() && self.depth_tolerance_m > 0.0) {
            return Err(format!("depth_tolerance_m: must be > 0, got {}", self.depth_tolerance_m));
        }
        if self.boundary_px > 64 {
            return Err(format!("boundary_px: at most 64, got {}", self.boundary_px));
        }
        if self.clothing_band_px > 256 {
            return Err(format!("clothing_band_px: at most 256, got {}", self.clothing_band_px));
        }
        if !(self.clothing_margin_m.is_finite() && self.clothing_margin_m >= 0.0) {
            return Err(format!("clothing_margin_m: must be >= 0, got {}", self.clothing_margin_m));
        }
        if !(self.max_fit_residual_m.is_finite() && self.max_fit_residual_m > 0.0) {
            return Err(format!("max_fit_residual_m: must be > 0, got {}", self.max_fit_residual_m));
        }
        if !(0.0..=1.0).contains(&self.max_relabelled_fraction) {
            return Err(format!(
                "max_relabelled_fraction: must be in [0, 1], got {}",
                self.max_relabelled_fraction
            ));
        }
        if !(0.0..=1.0).contains(&self.min_box_coverage) {
            return Err(format!("min_box_coverage: must be in [0, 1], got {}", self.min_box_coverage));
        }
        Ok(())
    }
}

/// One camera's pseudo labels.
#[derive(Clone, Debug)]
pub struct PseudoLabels {
    /// Canonical part id per colour pixel, [`IGNORE`] where not to train.
    pub parts: LabelImage,
    /// 0 = background, `person + 1` = a fitted person, [`IGNORE`] where not to train.
    pub instances: LabelImage,
}

impl PseudoLabels {
    /// Pixels with a label (not ignored).
    pub fn kept(&self) -> usize {
        self.parts.data.iter().filter(|&&l| l != IGNORE).count()
    }
    /// Pixels labelled as a body part.
    pub fn body(&self) -> usize {
        self.parts.data.iter().filter(|&&l| l != IGNORE && l != 0).count()
    }
}

/// Half-width of the square a depth pixel covers in the colour image (0 when registered).
fn splat_half_px(camera: &RgbdCamera) -> i64 {
    if camera.registered || camera.depth.fx <= 0.0 {
        return 0;
    }
    let ratio = camera.color.fx / camera.depth.fx;
    ((ratio - 1.0) / 2.0).ceil().clamp(0.0, 3.0) as i64
}

/// The measured depth (colour camera z, metres; 0 = none) at each colour pixel of `camera`, from
/// its view's back-projected world points; where several points land on a pixel the nearest wins.
pub fn measured_depth_in_color(points: &[LabelledPoint], camera: &RgbdCamera) -> Vec<f32> {
    let (w, h) = (camera.color.width as i64, camera.color.height as i64);
    let mut z = vec![0.0f32; (w * h) as usize];
    let color_from_world = camera.world_from_color.inverse();
    let half = splat_half_px(camera);
    for p in points {
        let p_cam: Point3 = color_from_world * p.point();
        let Ok(uv) = camera.color.project(&p_cam) else { continue };
        let (u0, v0) = (uv.x.round() as i64, uv.y.round() as i64);
        for v in (v0 - half).max(0)..=(v0 + half).min(h - 1) {
            for u in (u0 - half).max(0)..=(u0 + half).min(w - 1) {
                let cell = &mut z[(v * w + u) as usize];
                if *cell == 0.0 || (p_cam.z as f32) < *cell {
                    *cell = p_cam.z as f32;
                }
            }
        }
    }
    z
}

/// Per pixel, the nearest rendered depth within `radius` pixels (Chebyshev; 0 = no body near).
fn nearby_body_depth(render: &BodyRender, radius: u32) -> Vec<f32> {
    let (w, h) = (render.width as usize, render.height as usize);
    let z: Vec<f32> = (0..w * h)
        .map(|i| if render.covers(i) { render.z_m[i] } else { f32::INFINITY })
        .collect();
    min_filter(&z, w, h, radius as usize)
        .into_iter()
        .map(|m| if m.is_finite() { m } else { 0.0 })
        .collect()
}

/// Pixels within `radius` (Chebyshev) of a change of rendered instance.
fn silhouette_band(render: &BodyRender, radius: u32) -> Vec<bool> {
    let (w, h) = (render.width as usize, render.height as usize);
    let inst = &render.instances.data;
    let mut edge = vec![false; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let right = u + 1 < w && inst[i + 1] != inst[i];
            let down = v + 1 < h && inst[i + w] != inst[i];
            if right || down {
                edge[i] = true;
                if right {
                    edge[i + 1] = true;
                }
                if down {
                    edge[i + w] = true;
                }
            }
        }
    }
    dilate_mask(&edge, w, h, radius as usize)
}

/// Pixels inside a detection box that the rendered bodies cover less than `min_coverage` of.
fn unexplained_boxes(render: &BodyRender, detections: &[PersonBox], min_coverage: f64) -> Vec<bool> {
    let (w, h) = (render.width as usize, render.height as usize);
    let mut out = vec![false; w * h];
    for d in detections {
        let [x0, y0, x1, y1] = d.box_px;
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            continue;
        }
        let u0 = (x0.floor().max(0.0) as usize).min(w);
        let v0 = (y0.floor().max(0.0) as usize).min(h);
        let u1 = (x1.ceil().max(0.0) as usize).min(w);
        let v1 = (y1.ceil().max(0.0) as usize).min(h);
        let area = (u1.saturating_sub(u0) * v1.saturating_sub(v0)).max(1);
        let covered = (v0..v1)
            .flat_map(|v| (u0..u1).map(move |u| v * w + u))
            .filter(|&i| render.covers(i))
            .count();
        if (covered as f64) < min_coverage * area as f64 {
            for v in v0..v1 {
                out[v * w + u0..v * w + u1].iter_mut().for_each(|x| *x = true);
            }
        }
    }
    out
}

/// Pixels in the box around an untrusted body's silhouette (grown by a fifth of its size on
/// each side): where a wrong fit is, the true person is near but not under it.
fn untrusted_boxes(render: &BodyRender, untrusted: &[u8], out: &mut [bool]) {
    let (w, h) = (render.width as usize, render.height as usize);
    for &k in untrusted {
        let (mut u0, mut v0, mut u1, mut v1) = (usize::MAX, usize::MAX, 0, 0);
        for (i, _) in render.instances.data.iter().enumerate().filter(|(_, &x)| x == k) {
            let (u, v) = (i % w, i / w);
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
        if u0 == usize::MAX {
            continue;
        }
        let (mu, mv) = ((u1 - u0) / 5 + 1, (v1 - v0) / 5 + 1);
        let (u0, v0, u1, v1) = (
            u0.saturating_sub(mu),
            v0.saturating_sub(mv),
            (u1 + mu).min(w - 1),
            (v1 + mv).min(h - 1),
        );
        for v in v0..=v1 {
            out[v * w + u0..=v * w + u1].iter_mut().for_each(|x| *x = true);
        }
    }
}

/// The pseudo labels of one camera from its rendered fits, its measured depth per colour pixel
/// ([`measured_depth_in_color`]) and its person detections (see the module doc for the rules).
/// `untrusted` lists rendered instances (`person + 1`) whose fit is not to be learned from:
/// their pixels and the box around them are ignored.
pub fn pseudo_labels(
    render: &BodyRender,
    measured_z_m: &[f32],
    detections: &[PersonBox],
    untrusted: &[u8],
    cfg: &PseudoConfig,
) -> PseudoLabels {
    let n = (render.width * render.height) as usize;
    let band = silhouette_band(render, cfg.boundary_px);
    let near_z = nearby_body_depth(render, cfg.clothing_band_px);
    let clothing_m = cfg.clothing_margin_m as f32;
    let mut missed = unexplained_boxes(render, detections, cfg.min_box_coverage);
    untrusted_boxes(render, untrusted, &mut missed);
    let mut parts = LabelImage::filled(render.width, render.height, 1, IGNORE);
    let mut instances = LabelImage::filled(render.width, render.height, 1, IGNORE);
    let tol = cfg.depth_tolerance_m as f32;
    for i in 0..n.min(measured_z_m.len()) {
        let zm = measured_z_m[i];
        if band[i] {
            continue;
        }
        let has_depth = zm > 0.0;
        if render.covers(i) {
            let trusted = !untrusted.contains(&render.instances.data[i]);
            if trusted && has_depth && (zm - render.z_m[i]).abs() <= tol {
                parts.data[i] = render.parts.data[i];
                instances.data[i] = render.instances.data[i];
            }
        } else if has_depth && near_z[i] > 0.0 && (zm - near_z[i]).abs() <= clothing_m {
            // Beside a body at the body's depth: clothing or hair the naked fit does not cover.
        } else if !missed[i] && (has_depth || cfg.no_depth_is_background) {
            parts.data[i] = 0;
            instances.data[i] = 0;
        }
    }
    PseudoLabels { parts, instances }
}

/// How the pseudo labels and the parser's labels agree with a recording's ground-truth parts
/// (canonical parts, colour pixels), summed over cameras and frames.
#[derive(Clone, Debug)]
pub struct Agreement {
    /// Pseudo labels against the truth, on the labelled (not ignored) pixels.
    pub pseudo: Confusion,
    /// The parser against the truth on the same pixels.
    pub parser_on_kept: Confusion,
    /// The parser against the truth on every pixel.
    pub parser_all: Confusion,
    /// Pixels the truth calls body, and those of them the pseudo labels label as body.
    pub true_body_pixels: u64,
    pub true_body_labelled: u64,
    pub pixels: u64,
    pub kept_pixels: u64,
}

impl Default for Agreement {
    fn default() -> Self {
        Agreement {
            pseudo: Confusion::new(NUM_PARTS),
            parser_on_kept: Confusion::new(NUM_PARTS),
            parser_all: Confusion::new(NUM_PARTS),
            true_body_pixels: 0,
            true_body_labelled: 0,
            pixels: 0,
            kept_pixels: 0,
        }
    }
}

impl Agreement {
    /// Adds one camera's frame. The images must be the same size (the caller checks).
    pub fn add(&mut self, pseudo: &PseudoLabels, parser: &LabelImage, truth: &LabelImage) {
        for ((&ps, &pa), &gt) in pseudo.parts.data.iter().zip(&parser.data).zip(&truth.data) {
            self.pixels += 1;
            self.parser_all.add(gt, pa);
            if gt != 0 {
                self.true_body_pixels += 1;
            }
            if ps == IGNORE {
                continue;
            }
            self.kept_pixels += 1;
            self.pseudo.add(gt, ps);
            self.parser_on_kept.add(gt, pa);
            if gt != 0 && ps != 0 {
                self.true_body_labelled += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn render_of(inst: &[u8], parts: &[u8], z: &[f32], w: u32) -> BodyRender {
        let h = inst.len() as u32 / w;
        BodyRender {
            width: w,
            height: h,
            parts: LabelImage::from_vec(w, h, 1, parts.to_vec()).unwrap(),
            instances: LabelImage::from_vec(w, h, 1, inst.to_vec()).unwrap(),
            z_m: z.to_vec(),
        }
    }

    #[test]
    fn agreeing_depth_labels_disagreeing_depth_ignores_and_uncovered_is_background() {
        // 8 x 1: a body over pixels 0..4 at 2 m; measured 2.01 m on 0..2, 1.5 m (an occluder)
        // on 2..4, the wall at 4 m on 4..8.
        let inst = [1, 1, 1, 1, 0, 0, 0, 0];
        let parts = [2, 2, 3, 3, 0, 0, 0, 0];
        let z = [2.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let r = render_of(&inst, &parts, &z, 8);
        let measured = [2.01, 2.01, 1.5, 1.5, 4.0, 4.0, 4.0, 0.0];
        let cfg = PseudoConfig {
            boundary_px: 0,
            no_depth_is_background: false,
            ..Default::default()
        };
        let l = pseudo_labels(&r, &measured, &[], &[], &cfg);
        // Pixels 3 and 4 are the silhouette's edge (radius 0 still marks the edge pair).
        assert_eq!(l.parts.data, vec![2, 2, IGNORE, IGNORE, IGNORE, 0, 0, IGNORE]);
        assert_eq!(l.instances.data, vec![1, 1, IGNORE, IGNORE, IGNORE, 0, 0, IGNORE]);
        // Without a return, uncovered pixels are background by default; covered ones never.
        let mut measured = measured;
        measured[0] = 0.0;
        let cfg = PseudoConfig {
            boundary_px: 0,
            ..Default::default()
        };
        let l = pseudo_labels(&r, &measured, &[], &[], &cfg);
        assert_eq!(l.parts.data, vec![IGNORE, 2, IGNORE, IGNORE, IGNORE, 0, 0, 0]);
        // An untrusted body: its pixels and the box around it (a fifth of its size + 1) ignored.
        let l = pseudo_labels(&r, &measured, &[], &[1], &cfg);
        assert_eq!(l.parts.data, vec![IGNORE, IGNORE, IGNORE, IGNORE, IGNORE, 0, 0, 0]);
        let wide = PseudoConfig {
            boundary_px: 0,
            ..Default::default()
        };
        let inst = [0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
        let z = inst.map(|k| if k == 1 { 2.0f32 } else { 0.0 });
        let r = render_of(&inst, &inst, &z, 16);
        let l = pseudo_labels(&r, &[4.0; 16], &[], &[1], &wide);
        // Silhouette 5..=10 (size 5): the box grows by 2 on each side, to 3..=12.
        let want: Vec<u8> = (0..16).map(|u| if (3..=12).contains(&u) { IGNORE } else { 0 }).collect();
        assert_eq!(l.parts.data, want);
    }

    #[test]
    fn a_detection_no_fit_explains_is_ignored_not_background() {
        let w = 10;
        let inst = vec![0u8; 10 * 4];
        let r = render_of(&inst, &inst, &vec![0.0; 40], w);
        let measured = vec![3.0f32; 40];
        let boxes = [PersonBox {
            box_px: [2.0, 0.0, 5.0, 4.0],
            score: 0.9,
        }];
        let l = pseudo_labels(&r, &measured, &boxes, &[], &PseudoConfig::default());
        for v in 0..4 {
            for u in 0..10 {
                let want = if (2..5).contains(&u) { IGNORE } else { 0 };
                assert_eq!(l.parts.get(u, v), want, "pixel ({u}, {v})");
            }
        }
    }

    #[test]
    fn beside_a_body_at_its_depth_is_clothing_not_background() {
        // A body over pixels 0..4 at 2 m; pixels 4..12 uncovered: 2.08 m (a skirt) then the wall.
        let inst: Vec<u8> = (0..12).map(|u| u8::from(u < 4)).collect();
        let z: Vec<f32> = inst.iter().map(|&k| if k == 1 { 2.0 } else { 0.0 }).collect();
        let r = render_of(&inst, &inst, &z, 12);
        let measured: Vec<f32> = (0..12)
            .map(|u| {
                if u < 4 {
                    2.01
                } else if u < 8 {
                    2.08
                } else {
                    4.0
                }
            })
            .collect();
        let cfg = PseudoConfig {
            boundary_px: 0,
            clothing_band_px: 5,
            ..Default::default()
        };
        let l = pseudo_labels(&r, &measured, &[], &[], &cfg);
        // 3 and 4: the edge; 5..=7: at the body's depth within 5 px; 8..: the wall, background.
        let want: Vec<u8> = (0..12)
            .map(|u| {
                if u < 3 {
                    1
                } else if u < 8 {
                    IGNORE
                } else {
                    0
                }
            })
            .collect();
        assert_eq!(l.parts.data, want);
        let off = PseudoConfig {
            clothing_band_px: 0,
            clothing_margin_m: 0.0,
            ..cfg
        };
        let l = pseudo_labels(&r, &measured, &[], &[], &off);
        assert_eq!(l.parts.data[5], 0, "with the rule off the skirt is background");
    }

    #[test]
    fn the_band_widens_with_the_radius() {
        let w = 9;
        let inst: Vec<u8> = (0..9).map(|u| u8::from(u >= 4)).collect();
        let r = render_of(&inst, &inst, &[1.0; 9], w);
        let b1: Vec<bool> = silhouette_band(&r, 1);
        assert_eq!(b1, vec![false, false, true, true, true, true, false, false, false]);
        let b0 = silhouette_band(&r, 0);
        assert_eq!(b0.iter().filter(|&&b| b).count(), 2);
    }
}
