//! Plain image buffers used by the core (no OpenCV types): row-major, top-left origin.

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
