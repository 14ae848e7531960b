//! Depth-edge filter: drops depth pixels at depth discontinuities before back-projection.
//!
//! Time-of-flight and structured-light sensors return *mixed* ("flying") pixels where a pixel's
//! footprint straddles a foreground and a background surface: a depth somewhere between the two,
//! on no surface at all. Back-projected, they are streaks of points in the air behind a person's
//! silhouette, and the colour camera labels them with the part next to them. The pixels right at a
//! silhouette are also where a parser's labels bleed onto the background.
//!
//! Rule: two 4-neighbouring pixels with valid depth `z_a`, `z_b` whose difference exceeds
//! `relative_jump · min(z_a, z_b)` form an edge; both are marked, and so is every pixel within
//! `radius_px` (Chebyshev distance) of a marked pixel. A pixel without a return (0) makes no edge:
//! isolated dropouts (dark cloth, random) would otherwise eat holes around every missing sample.
//! Marked pixels read 0 (no return) in the filtered image.

use crate::image::{dilate_mask, DepthImage};
use serde::{Deserialize, Serialize};

/// Settings of the depth-edge filter (part of the pipeline's `run.yaml`: `depth_edges`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthEdgeConfig {
    /// Drop depth pixels at depth discontinuities (flying / mixed pixels) before back-projection.
    pub enabled: bool,
    /// Neighbouring depths differing by more than this fraction of the nearer one form an edge
    /// (unitless; 0.1 at 2 m is a jump of 20 cm between adjacent pixels).
    pub relative_jump: f64,
    /// Pixels within this many pixels of an edge pixel are dropped too (0 = only the two pixels
    /// of each jump).
    pub radius_px: u32,
}

impl Default for DepthEdgeConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            relative_jump: 0.1,
            radius_px: 0,
        }
    }
}

impl DepthEdgeConfig {
    /// Checks the fields; the message names what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.relative_jump.is_finite() && self.relative_jump > 0.0) {
            return Err(format!("relative_jump must be a positive number, got {}", self.relative_jump));
        }
        if self.radius_px > 16 {
            return Err(format!("radius_px must be 0..=16, got {}", self.radius_px));
        }
        Ok(())
    }
}

/// Whether two depth readings (same units) form an edge.
#[inline]
fn is_jump(a: u16, b: u16, relative_jump: f64) -> bool {
    if a == 0 || b == 0 {
        return false;
    }
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    (hi - lo) as f64 > relative_jump * lo as f64
}

/// Per pixel (row-major): true when the pixel is on a depth edge or within `radius_px` of one.
pub fn edge_mask(depth: &DepthImage, cfg: &DepthEdgeConfig) -> Vec<bool> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let mut mark = vec![false; w * h];
    if w == 0 || h == 0 || depth.channels != 1 || depth.data.len() != w * h {
        return mark;
    }
    let d = &depth.data;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if u + 1 < w && is_jump(d[i], d[i + 1], cfg.relative_jump) {
                mark[i] = true;
                mark[i + 1] = true;
            }
            if v + 1 < h && is_jump(d[i], d[i + w], cfg.relative_jump) {
                mark[i] = true;
                mark[i + w] = true;
            }
        }
    }
    dilate_mask(&mark, w, h, cfg.radius_px as usize)
}

/// What the filter did to one depth image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeFilterStats {
    /// Pixels with depth before the filter.
    pub valid_px: usize,
    /// Of which set to 0.
    pub dropped_px: usize,
}

/// The depth image with edge pixels set to 0 (see the module docs), and the counts.
pub fn filter_depth_edges(depth: &DepthImage, cfg: &DepthEdgeConfig) -> (DepthImage, EdgeFilterStats) {
    let mask = edge_mask(depth, cfg);
    let mut out = depth.clone();
    let mut stats = EdgeFilterStats::default();
    if mask.len() != out.data.len() {
        return (out, stats);
    }
    for (z, m) in out.data.iter_mut().zip(&mask) {
        if *z != 0 {
            stats.valid_px += 1;
            if *m {
                *z = 0;
                stats.dropped_px += 1;
            }
        }
    }
    (out, stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 16×10 image: background at 3 m, a 6×6 foreground square at 2 m (u, v in 4..10), one
    /// flying pixel at 2.5 m on the square's right side.
    fn scene() -> DepthImage {
        let mut d = DepthImage::filled(16, 10, 1, 3000);
        for v in 2..8 {
            for u in 4..10 {
                d.set(u, v, 2000);
            }
        }
        d.set(10, 4, 2500);
        d
    }

    #[test]
    fn flying_pixel_and_silhouette_are_dropped_interior_kept() {
        let cfg = DepthEdgeConfig {
            radius_px: 0,
            relative_jump: 0.04,
            ..Default::default()
        };
        let (f, s) = filter_depth_edges(&scene(), &cfg);
        assert_eq!(f.get(10, 4), 0, "flying pixel");
        assert_eq!(f.get(4, 2), 0, "silhouette pixel");
        assert_eq!(f.get(3, 2), 0, "background next to the silhouette");
        assert_eq!(f.get(5, 3), 2000, "interior of the square");
        assert_eq!(f.get(11, 4), 0, "background behind the flying pixel");
        assert_eq!(f.get(0, 0), 3000, "far background");
        assert!(s.dropped_px > 0 && s.dropped_px < s.valid_px);
    }

    #[test]
    fn radius_grows_the_band_and_dropouts_make_no_edge() {
        let mut d = DepthImage::filled(12, 8, 1, 3000);
        d.set(6, 4, 0);
        let (f, s) = filter_depth_edges(&d, &DepthEdgeConfig::default());
        assert_eq!(s.dropped_px, 0, "a missing return is not an edge");
        assert_eq!(f.get(5, 4), 3000);
        let cfg = DepthEdgeConfig {
            radius_px: 1,
            relative_jump: 0.04,
            ..Default::default()
        };
        let (f, _) = filter_depth_edges(&scene(), &cfg);
        assert_eq!(f.get(5, 3), 0, "one pixel inside the silhouette, within the radius");
        assert_eq!(f.get(7, 5), 2000, "three pixels inside");
    }

    #[test]
    fn slanted_surface_is_not_an_edge() {
        // 3 % depth change per pixel: a plane seen at a grazing angle, not a discontinuity.
        let mut d = DepthImage::new(20, 4, 1);
        for v in 0..4 {
            for u in 0..20 {
                d.set(u, v, 2000 + 60 * u as u16);
            }
        }
        let (_, s) = filter_depth_edges(&d, &DepthEdgeConfig::default());
        assert_eq!(s.dropped_px, 0);
        // The default's threshold: a 20 % step is an edge, a 6 % one is not.
        let mut d = DepthImage::filled(8, 4, 1, 2000);
        for v in 0..4 {
            d.set(6, v, 2400);
            d.set(7, v, 2400);
            d.set(0, v, 2120);
        }
        let (f, _) = filter_depth_edges(&d, &DepthEdgeConfig::default());
        assert_eq!((f.get(5, 1), f.get(6, 1), f.get(7, 1)), (0, 0, 2400));
        assert_eq!((f.get(0, 1), f.get(1, 1)), (2120, 2000));
    }
}
