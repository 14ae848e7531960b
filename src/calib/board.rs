//! The calibration chessboard: its geometry and what a detection of it is.
//!
//! Board frame: the origin at the first inner corner, x along a row of inner corners (the
//! `cols` direction), y along a column (the `rows` direction), z = x × y (into the board when
//! its printed side faces the camera with rows running down the image). Corner k is at
//! `((k % cols) · square_m, (k / cols) · square_m, 0)`, OpenCV's row-by-row order.

use crate::geom::{Isometry3, Point2, Point3, Vector3};

/// A chessboard by its inner corners (OpenCV's `patternSize`: `cols` per row, `rows` per column).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Board {
    pub cols: u32,
    pub rows: u32,
    /// Side of one square, metres.
    pub square_m: f64,
}

/// Errors of a board description.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BoardError {
    #[error("board '{text}': expected <cols>x<rows> inner corners, e.g. 9x6")]
    Syntax { text: String },
    #[error("board {cols}x{rows}: needs at least 3 inner corners per side and at most 100")]
    Size { cols: u32, rows: u32 },
    #[error("square size {square_m} m: must be positive and finite (at most 1 m)")]
    Square { square_m: f64 },
}

impl Board {
    pub fn new(cols: u32, rows: u32, square_m: f64) -> Result<Board, BoardError> {
        if !(3..=100).contains(&cols) || !(3..=100).contains(&rows) {
            return Err(BoardError::Size { cols, rows });
        }
        if !(square_m.is_finite() && square_m > 0.0 && square_m <= 1.0) {
            return Err(BoardError::Square { square_m });
        }
        Ok(Board { cols, rows, square_m })
    }

    /// Parses `<cols>x<rows>` (inner corners).
    pub fn parse(text: &str, square_m: f64) -> Result<Board, BoardError> {
        let syntax = || BoardError::Syntax { text: text.to_owned() };
        let (c, r) = text.trim().split_once(['x', 'X']).ok_or_else(syntax)?;
        let cols: u32 = c.trim().parse().map_err(|_| syntax())?;
        let rows: u32 = r.trim().parse().map_err(|_| syntax())?;
        Board::new(cols, rows, square_m)
    }

    pub fn num_corners(&self) -> usize {
        (self.cols * self.rows) as usize
    }

    /// `<cols>x<rows>`.
    pub fn name(&self) -> String {
        format!("{}x{}", self.cols, self.rows)
    }

    /// The inner corners in the board frame, OpenCV's order (row by row).
    pub fn object_points(&self) -> Vec<Point3> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| Point3::new(c as f64 * self.square_m, r as f64 * self.square_m, 0.0)))
            .collect()
    }

    /// Centre of the inner-corner grid, board frame.
    pub fn centre(&self) -> Point3 {
        Point3::new(
            (self.cols - 1) as f64 * self.square_m / 2.0,
            (self.rows - 1) as f64 * self.square_m / 2.0,
            0.0,
        )
    }

    /// True when the board's squares are not symmetric under a half turn (cols + rows odd): the
    /// colour of the first square then tells which end of a detection is corner 0.
    pub fn orientation_is_unique(&self) -> bool {
        (self.cols + self.rows) % 2 == 1 && self.cols != self.rows
    }

    /// True when the board point (x, y) (board frame, metres) lies on a dark square: the square
    /// between corners 0, 1, cols and cols + 1 is dark, and squares alternate; the printed board
    /// has one square more per side than inner corners, and a white margin beyond.
    pub fn is_dark(&self, x: f64, y: f64) -> bool {
        let s = self.square_m;
        let (i, j) = ((x / s).floor() as i64, (y / s).floor() as i64);
        let inside = i >= -1 && j >= -1 && i < self.cols as i64 && j < self.rows as i64;
        inside && (i + j).rem_euclid(2) == 0
    }

    /// The printed squares' extent in the board frame: [x0, x1] × [y0, y1] metres.
    pub fn squares_extent(&self) -> [f64; 4] {
        let s = self.square_m;
        [-s, self.cols as f64 * s, -s, self.rows as f64 * s]
    }

    /// The board's plane in a camera frame: (unit normal, a point on it), from `cam_from_board`.
    pub fn plane_in(&self, cam_from_board: &Isometry3) -> (Vector3, Point3) {
        (cam_from_board.rotation * Vector3::z(), cam_from_board * self.centre())
    }
}

/// One detection: the inner corners in pixels, in [`Board::object_points`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardCorners {
    pub corners_px: Vec<Point2>,
}

impl BoardCorners {
    /// Smallest distance between neighbouring corners, pixels (the board's scale in the image).
    pub fn min_spacing_px(&self, board: &Board) -> f64 {
        let (c, r) = (board.cols as usize, board.rows as usize);
        let mut best = f64::INFINITY;
        for k in 0..self.corners_px.len().min(c * r) {
            if (k % c) + 1 < c {
                best = best.min((self.corners_px[k + 1] - self.corners_px[k]).norm());
            }
            if k + c < c * r {
                best = best.min((self.corners_px[k + c] - self.corners_px[k]).norm());
            }
        }
        best
    }
}

/// RMS of reprojection residuals (pixels) given per-corner squared errors.
pub fn rms_of(squared: &[f64]) -> f64 {
    if squared.is_empty() {
        return 0.0;
    }
    (squared.iter().sum::<f64>() / squared.len() as f64).sqrt()
}
