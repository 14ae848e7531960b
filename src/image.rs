//! Plain image buffers used by the core (no OpenCV types): row-major, top-left origin, and
//! the window filters over them.

use rayon::prelude::*;

/// A row-major image of `T` with `channels` values per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub data: Vec<T>,
}

/// 8-bit RGB colour image (3 channels, R first).
pub type RgbImage = Image<u8>;
/// 16-bit depth image in integer units (`depth_units_per_m`); 0 = no return.
pub type DepthImage = Image<u16>;
/// 8-bit single-channel label image (canonical [`crate::parts::Part`] ids, or instance ids).
pub type LabelImage = Image<u8>;

/// Number of values of a `width × height × channels` image, computed without overflow
/// (saturating: an impossible size then fails to allocate instead of wrapping to a small one).
fn num_values(width: u32, height: u32, channels: u32) -> usize {
    (width as usize).saturating_mul(height as usize).saturating_mul(channels as usize)
}

impl<T: Copy + Default> Image<T> {
    pub fn new(width: u32, height: u32, channels: u32) -> Self {
        Self {
            width,
            height,
            channels,
            data: vec![T::default(); num_values(width, height, channels)],
        }
    }
    pub fn filled(width: u32, height: u32, channels: u32, value: T) -> Self {
        Self {
            width,
            height,
            channels,
            data: vec![value; num_values(width, height, channels)],
        }
    }
    pub fn from_vec(width: u32, height: u32, channels: u32, data: Vec<T>) -> Option<Self> {
        (num_values(width, height, channels) == data.len()).then_some(Self {
            width,
            height,
            channels,
            data,
        })
    }
    #[inline]
    pub fn index(&self, u: u32, v: u32) -> usize {
        (v as usize * self.width as usize + u as usize) * self.channels as usize
    }
    /// First channel at (u, v).
    #[inline]
    pub fn get(&self, u: u32, v: u32) -> T {
        self.data[self.index(u, v)]
    }
    #[inline]
    pub fn set(&mut self, u: u32, v: u32, value: T) {
        let i = self.index(u, v);
        self.data[i] = value;
    }
    #[inline]
    pub fn pixel(&self, u: u32, v: u32) -> &[T] {
        let i = self.index(u, v);
        &self.data[i..i + self.channels as usize]
    }
    #[inline]
    pub fn pixel_mut(&mut self, u: u32, v: u32) -> &mut [T] {
        let i = self.index(u, v);
        let c = self.channels as usize;
        &mut self.data[i..i + c]
    }
    pub fn len_pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
    /// Value at a sub-pixel location rounded to the nearest pixel, or None outside.
    #[inline]
    pub fn get_nearest(&self, u: f64, v: f64) -> Option<T> {
        let (ui, vi) = ((u + 0.5).floor(), (v + 0.5).floor());
        if ui < 0.0 || vi < 0.0 || ui >= self.width as f64 || vi >= self.height as f64 {
            return None;
        }
        Some(self.get(ui as u32, vi as u32))
    }
}

/// Binary dilation of a `w × h` mask by a `(2r + 1)²` square, separably (rows, then columns).
pub fn dilate_mask(mark: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return mark.to_vec();
    }
    let mut rows = vec![false; w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(v, out)| {
        let src = &mark[v * w..(v + 1) * w];
        for (u, o) in out.iter_mut().enumerate() {
            *o = src[u.saturating_sub(r)..(u + r + 1).min(w)].iter().any(|m| *m);
        }
    });
    let mut out = vec![false; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(v, o_row)| {
        let (v0, v1) = (v.saturating_sub(r), (v + r + 1).min(h));
        for (u, o) in o_row.iter_mut().enumerate() {
            *o = (v0..v1).any(|vv| rows[vv * w + u]);
        }
    });
    out
}

/// Minimum over a `(2r + 1)²` window of a `w × h` image, separably (rows, then columns).
pub fn min_filter(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    if r == 0 || w == 0 || h == 0 {
        return src.to_vec();
    }
    let mut tmp = vec![f32::INFINITY; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let s = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            row[x] = s[a..=b].iter().copied().fold(f32::INFINITY, f32::min);
        }
    });
    let mut out = vec![f32::INFINITY; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for (x, o) in row.iter_mut().enumerate() {
            let mut m = f32::INFINITY;
            for yy in a..=b {
                m = m.min(tmp[yy * w + x]);
            }
            *o = m;
        }
    });
    out
}
