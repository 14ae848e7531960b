//! Extrinsic calibration of a camera network from chessboard views: camera poses chained over
//! the graph of shared views from a reference camera, then refined jointly (bundle adjustment of
//! camera poses and board poses on reprojection error with a Huber loss, Levenberg–Marquardt).
//!
//! Input: per camera its colour intrinsics, and per (camera, frame set) where the camera saw the
//! board its corners and an initial board pose (`solvePnP`, from the OpenCV adapter). The
//! intrinsics are held fixed. During the adjustment the world frame is the reference camera; a
//! board lying on the floor can be made the world afterwards.

use super::board::{rms_of, Board, BoardCorners};
use super::camera::PinholeCamera;
use crate::geom::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// One camera of the network, as the adjustment sees it.
#[derive(Clone, Debug)]
pub struct NetworkCamera {
    pub id: String,
    pub intrinsics: PinholeCamera,
}

/// One camera's view of the board in one frame set.
#[derive(Clone, Debug)]
pub struct Observation {
    /// Index into the cameras.
    pub camera: usize,
    /// Frame set index.
    pub frame: usize,
    pub corners: BoardCorners,
    /// The board's pose in the camera from this view alone (`solvePnP`).
    pub cam_from_board: Isometry3,
}

/// The world frame of the result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WorldFrame {
    /// The reference camera's optical frame.
    ReferenceCamera,
    /// The board of this frame set, lying on the floor with its printed side up: origin at its
    /// corner 0, x along its rows, z up.
    FloorBoard { frame: usize },
}

/// Settings of the extrinsic calibration.
#[derive(Clone, Debug)]
pub struct ExtrinsicsOptions {
    /// Index of the reference camera (its pose is fixed during the adjustment).
    pub reference: usize,
    pub world: WorldFrame,
    /// Huber threshold of the reprojection residual, pixels.
    pub huber_px: f64,
    pub max_iterations: usize,
    /// A view whose single-view pose reprojects worse than this is not used, pixels.
    pub max_view_rms_px: f64,
    /// A view whose board normal is further than this from the viewing ray is not used (edge-on).
    pub max_obliquity_deg: f64,
    /// A view whose neighbouring corners are closer than this is not used, pixels.
    pub min_corner_spacing_px: f64,
}

impl Default for ExtrinsicsOptions {
    fn default() -> Self {
        ExtrinsicsOptions {
            reference: 0,
            world: WorldFrame::ReferenceCamera,
            huber_px: 1.0,
            max_iterations: 100,
            max_view_rms_px: 3.0,
            max_obliquity_deg: 80.0,
            min_corner_spacing_px: 3.0,
        }
    }
}

/// Why the extrinsics could not be found. Each names the camera and what to capture.
#[derive(Debug, thiserror::Error)]
pub enum ExtrinsicsError {
    #[error("no cameras to calibrate")]
    NoCameras,
    #[error("reference camera index {index} is out of range ({count} cameras)")]
    BadReference { index: usize, count: usize },
    #[error("camera '{camera}' never saw the {board} board in a usable view ({rejected} view(s) rejected{reasons}): capture frames with the whole board in view of '{camera}' at the same time as another camera sees it")]
    BoardNeverSeen {
        camera: String,
        board: String,
        rejected: usize,
        reasons: String,
    },
    #[error("camera(s) {cameras:?} share no board view with the reference group {connected:?}: capture frames where the board is seen at once by one of {cameras:?} and one of {connected:?}")]
    Disconnected { cameras: Vec<String>, connected: Vec<String> },
    #[error("world frame: frame set {frame} has no usable view of the board (it must show the board lying on the floor)")]
    FloorFrameUnseen { frame: usize },
    #[error("the adjustment's normal equations are singular (degenerate board poses): capture the board at several positions and tilts")]
    Singular,
}

/// A view left out, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct RejectedView {
    pub camera: String,
    pub frame: usize,
    pub reason: String,
}

/// Per-camera result.
#[derive(Clone, Debug)]
pub struct CameraReport {
    pub id: String,
    pub views: usize,
    /// RMS reprojection error of this camera's views after the adjustment, pixels.
    pub rms_px: f64,
}

/// How well two cameras' single-view relative poses agree with the adjusted one.
#[derive(Clone, Debug)]
pub struct PairReport {
    pub a: String,
    pub b: String,
    pub shared_views: usize,
    /// Median over shared frame sets of the rotation between the single-view `a_from_b` and the adjusted one, degrees.
    pub rotation_median_deg: f64,
    /// The same for the translation, millimetres.
    pub translation_median_mm: f64,
}

/// The calibrated network.
#[derive(Clone, Debug)]
pub struct Extrinsics {
    pub world_from_cam: Vec<Isometry3>,
    /// Board pose per frame set that was used.
    pub world_from_board: BTreeMap<usize, Isometry3>,
    pub cameras: Vec<CameraReport>,
    pub pairs: Vec<PairReport>,
    pub rejected: Vec<RejectedView>,
    /// The views the adjustment used: (camera id, frame set).
    pub used: Vec<(String, usize)>,
    /// RMS reprojection error over every used view, before (chained poses) and after the adjustment.
    pub initial_rms_px: f64,
    pub rms_px: f64,
    pub iterations: usize,
}

/// `Isometry3::new(t, r)` from a 6-vector (translation, axis-angle).
fn exp6(d: &[f64]) -> Isometry3 {
    Isometry3::new(Vector3::new(d[0], d[1], d[2]), Vector3::new(d[3], d[4], d[5]))
}

/// Rotation angle of an isometry, degrees.
pub fn rotation_deg(iso: &Isometry3) -> f64 {
    iso.rotation.angle().to_degrees()
}

/// RMS reprojection error (pixels) of a board pose against its detected corners.
pub fn view_rms_px(board: &Board, camera: &PinholeCamera, corners: &BoardCorners, cam_from_board: &Isometry3) -> f64 {
    let sq: Vec<f64> = board
        .object_points()
        .iter()
        .zip(&corners.corners_px)
        .map(|(x, u)| match camera.project_unchecked(&(cam_from_board * x)) {
            Ok(p) => (p - u).norm_squared(),
            Err(_) => 1e6,
        })
        .collect();
    rms_of(&sq)
}

/// Square root of the smaller over the larger eigenvalue of the corners' 2D covariance: 0 when
/// the corners lie on a line.
fn corner_spread_ratio(corners: &BoardCorners) -> f64 {
    let n = corners.corners_px.len().max(1) as f64;
    let mean = corners.corners_px.iter().fold(crate::geom::Vector2::zeros(), |a, p| a + p.coords) / n;
    let mut cov = nalgebra::Matrix2::<f64>::zeros();
    for p in &corners.corners_px {
        let d = p.coords - mean;
        cov += d * d.transpose() / n;
    }
    let e = cov.symmetric_eigenvalues();
    let (lo, hi) = (e.min(), e.max());
    if hi <= 0.0 {
        0.0
    } else {
        (lo.max(0.0) / hi).sqrt()
    }
}

/// Why a view should not be used, or None.
fn view_problem(board: &Board, cam: &NetworkCamera, o: &Observation, opts: &ExtrinsicsOptions) -> Option<String> {
    if o.corners.corners_px.len() != board.num_corners() {
        return Some(format!(
            "{} corners, the board has {}",
            o.corners.corners_px.len(),
            board.num_corners()
        ));
    }
    let spacing = o.corners.min_spacing_px(board);
    if spacing < opts.min_corner_spacing_px {
        return Some(format!(
            "board too small in the image (corners {spacing:.1} px apart): bring it closer"
        ));
    }
    let flatness = corner_spread_ratio(&o.corners);
    if flatness < 0.05 {
        return Some(format!(
            "corners almost on a line (spread ratio {flatness:.3}): board seen edge-on or a bad detection"
        ));
    }
    let (normal, centre) = board.plane_in(&o.cam_from_board);
    let obliquity = normal.angle(&centre.coords).to_degrees();
    let obliquity = obliquity.min(180.0 - obliquity);
    if obliquity > opts.max_obliquity_deg {
        return Some(format!("board seen nearly edge-on ({obliquity:.0}° from the viewing direction)"));
    }
    let rms = view_rms_px(board, &cam.intrinsics, &o.corners, &o.cam_from_board);
    if !(rms <= opts.max_view_rms_px) {
        return Some(format!(
            "single-view pose reprojects at {rms:.2} px (bad detection or wrong intrinsics)"
        ));
    }
    None
}

/// Calibrates the network: checks the views, chains poses over the view graph, adjusts them.
pub fn calibrate_extrinsics(
    board: &Board,
    cameras: &[NetworkCamera],
    observations: &[Observation],
    opts: &ExtrinsicsOptions,
) -> Result<Extrinsics, ExtrinsicsError> {
    if cameras.is_empty() {
        return Err(ExtrinsicsError::NoCameras);
    }
    if opts.reference >= cameras.len() {
        return Err(ExtrinsicsError::BadReference {
            index: opts.reference,
            count: cameras.len(),
        });
    }
    let (used, rejected) = usable_views(board, cameras, observations, opts)?;
    let cam_from_world = chain_poses(cameras, &used, opts.reference)?;
    let mut problem = Problem::new(board, cameras, &used, cam_from_world, opts);
    let initial_rms_px = problem.rms_px();
    let iterations = problem.solve(opts.max_iterations)?;
    let rms_px = problem.rms_px();
    let cameras_report = problem.camera_reports(cameras);
    let pairs = pair_reports(cameras, &used, &problem);
    let (world_from_cam, world_from_board) = problem.into_world(opts.world)?;
    let used = used.iter().map(|o| (cameras[o.camera].id.clone(), o.frame)).collect();
    Ok(Extrinsics {
        world_from_cam,
        world_from_board,
        cameras: cameras_report,
        pairs,
        rejected,
        used,
        initial_rms_px,
        rms_px,
        iterations,
    })
}

/// Splits the views into used and rejected; a camera left with none is an error naming it.
fn usable_views(
    board: &Board,
    cameras: &[NetworkCamera],
    observations: &[Observation],
    opts: &ExtrinsicsOptions,
) -> Result<(Vec<Observation>, Vec<RejectedView>), ExtrinsicsError> {
    let mut used = Vec::new();
    let mut rejected = Vec::new();
    for o in observations.iter().filter(|o| o.camera < cameras.len()) {
        match view_problem(board, &cameras[o.camera], o, opts) {
            None => used.push(o.clone()),
            Some(reason) => rejected.push(RejectedView {
                camera: cameras[o.camera].id.clone(),
                frame: o.frame,
                reason,
            }),
        }
    }
    for (c, cam) in cameras.iter().enumerate() {
        if !used.iter().any(|o| o.camera == c) {
            let mine: Vec<&RejectedView> = rejected.iter().filter(|r| r.camera == cam.id).collect();
            let reasons = mine
                .iter()
                .take(3)
                .map(|r| format!("; frame {}: {}", r.frame, r.reason))
                .collect::<String>();
            return Err(ExtrinsicsError::BoardNeverSeen {
                camera: cam.id.clone(),
                board: board.name(),
                rejected: mine.len(),
                reasons,
            });
        }
    }
    Ok((used, rejected))
}

/// Initial `cam_from_world` (world = the reference camera) by a maximum spanning tree over the
/// view graph (edge weight: frame sets both cameras saw), each edge through its best shared view.
fn chain_poses(cameras: &[NetworkCamera], used: &[Observation], reference: usize) -> Result<Vec<Isometry3>, ExtrinsicsError> {
    let n = cameras.len();
    let mut by_frame: BTreeMap<usize, Vec<&Observation>> = BTreeMap::new();
    for o in used {
        by_frame.entry(o.frame).or_default().push(o);
    }
    let mut placed: Vec<Option<Isometry3>> = vec![None; n];
    placed[reference] = Some(Isometry3::identity());
    loop {
        // The edge (placed p -> unplaced c) with most shared frame sets.
        let mut best: Option<(usize, usize, usize)> = None; // (count, p, c)
        for p in (0..n).filter(|&p| placed[p].is_some()) {
            for c in (0..n).filter(|&c| placed[c].is_none()) {
                let count = by_frame
                    .values()
                    .filter(|v| v.iter().any(|o| o.camera == p) && v.iter().any(|o| o.camera == c))
                    .count();
                if count > 0 && best.is_none_or(|b| count > b.0) {
                    best = Some((count, p, c));
                }
            }
        }
        let Some((_, p, c)) = best else { break };
        // The shared frame set whose two views are the most fronto-parallel (closest board).
        let pose = by_frame
            .values()
            .filter_map(|v| {
                let op = v.iter().find(|o| o.camera == p)?;
                let oc = v.iter().find(|o| o.camera == c)?;
                let depth = op.cam_from_board.translation.vector.norm() + oc.cam_from_board.translation.vector.norm();
                Some((depth, oc.cam_from_board * op.cam_from_board.inverse()))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, c_from_p)| c_from_p);
        if let (Some(c_from_p), Some(p_from_world)) = (pose, placed[p]) {
            placed[c] = Some(c_from_p * p_from_world);
        }
    }
    let missing: Vec<String> = (0..n).filter(|&c| placed[c].is_none()).map(|c| cameras[c].id.clone()).collect();
    if !missing.is_empty() {
        let connected = (0..n).filter(|&c| placed[c].is_some()).map(|c| cameras[c].id.clone()).collect();
        return Err(ExtrinsicsError::Disconnected {
            cameras: missing,
            connected,
        });
    }
    Ok(placed.into_iter().map(|p| p.unwrap_or_else(Isometry3::identity)).collect())
}

/// The bundle adjustment: camera poses (`cam_from_world`, the reference's fixed) and board poses
/// (`world_from_board`), on Huber-weighted reprojection residuals.
struct Problem<'a> {
    object: Vec<Point3>,
    intrinsics: Vec<PinholeCamera>,
    views: &'a [Observation],
    reference: usize,
    huber_px: f64,
    cam_from_world: Vec<Isometry3>,
    /// Frame set -> slot in `world_from_board`.
    frames: BTreeMap<usize, usize>,
    world_from_board: Vec<Isometry3>,
}

/// Residuals of one view and their Jacobians with respect to the camera and board pose.
struct ViewLinearisation {
    residuals: Vec<f64>,
    j_cam: DMatrix<f64>,
    j_board: DMatrix<f64>,
}

impl<'a> Problem<'a> {
    fn new(
        board: &'a Board,
        cameras: &[NetworkCamera],
        views: &'a [Observation],
        cam_from_world: Vec<Isometry3>,
        opts: &ExtrinsicsOptions,
    ) -> Self {
        let mut frames = BTreeMap::new();
        let mut world_from_board = Vec::new();
        // Initial board pose: from the view with the closest board.
        let mut best: BTreeMap<usize, (f64, Isometry3)> = BTreeMap::new();
        for o in views {
            let d = o.cam_from_board.translation.vector.norm();
            let pose = cam_from_world[o.camera].inverse() * o.cam_from_board;
            let e = best.entry(o.frame).or_insert((f64::INFINITY, pose));
            if d < e.0 {
                *e = (d, pose);
            }
        }
        for (f, (_, pose)) in best {
            frames.insert(f, world_from_board.len());
            world_from_board.push(pose);
        }
        Problem {
            object: board.object_points(),
            intrinsics: cameras.iter().map(|c| c.intrinsics.clone()).collect(),
            views,
            reference: opts.reference,
            huber_px: opts.huber_px,
            cam_from_world,
            frames,
            world_from_board,
        }
    }

    fn residuals_with(&self, o: &Observation, cam_from_world: &Isometry3, world_from_board: &Isometry3) -> Vec<f64> {
        let cam_from_board = cam_from_world * world_from_board;
        let cam = &self.intrinsics[o.camera];
        let mut r = Vec::with_capacity(2 * self.object.len());
        for (x, u) in self.object.iter().zip(&o.corners.corners_px) {
            match cam.project_unchecked(&(cam_from_board * x)) {
                Ok(p) => {
                    r.push(p.x - u.x);
                    r.push(p.y - u.y);
                }
                Err(_) => {
                    r.push(1e3);
                    r.push(1e3);
                }
            }
        }
        r
    }

    fn board_pose(&self, o: &Observation) -> &Isometry3 {
        &self.world_from_board[self.frames[&o.frame]]
    }

    /// Central-difference Jacobians: the camera perturbed on the left (`exp(δ)·cam_from_world`),
    /// the board on the right (`world_from_board·exp(δ)`, board-frame coordinates, so steps in
    /// translation are metres on the board).
    fn linearise(&self, o: &Observation) -> ViewLinearisation {
        let cw = self.cam_from_world[o.camera];
        let wb = *self.board_pose(o);
        let residuals = self.residuals_with(o, &cw, &wb);
        let m = residuals.len();
        let mut j_cam = DMatrix::zeros(m, 6);
        let mut j_board = DMatrix::zeros(m, 6);
        let h = 1e-6;
        for k in 0..6 {
            let mut d = [0.0; 6];
            d[k] = h;
            let plus = exp6(&d);
            d[k] = -h;
            let minus = exp6(&d);
            if o.camera != self.reference {
                let rp = self.residuals_with(o, &(plus * cw), &wb);
                let rm = self.residuals_with(o, &(minus * cw), &wb);
                for i in 0..m {
                    j_cam[(i, k)] = (rp[i] - rm[i]) / (2.0 * h);
                }
            }
            let rp = self.residuals_with(o, &cw, &(wb * plus));
            let rm = self.residuals_with(o, &cw, &(wb * minus));
            for i in 0..m {
                j_board[(i, k)] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        ViewLinearisation { residuals, j_cam, j_board }
    }

    /// Huber weight of one corner's residual (its 2D norm).
    fn weight(&self, rx: f64, ry: f64) -> f64 {
        let s = rx.hypot(ry);
        if s <= self.huber_px {
            1.0
        } else {
            self.huber_px / s
        }
    }

    fn robust_cost(&self) -> f64 {
        let d = self.huber_px;
        self.views
            .iter()
            .map(|o| {
                let r = self.residuals_with(o, &self.cam_from_world[o.camera], self.board_pose(o));
                r.chunks(2)
                    .map(|c| {
                        let s = c[0].hypot(c[1]);
                        if s <= d {
                            s * s
                        } else {
                            2.0 * d * s - d * d
                        }
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    /// Parameter offset of a camera block (None for the reference) and of a board block.
    fn cam_block(&self, c: usize) -> Option<usize> {
        match c.cmp(&self.reference) {
            std::cmp::Ordering::Less => Some(6 * c),
            std::cmp::Ordering::Equal => None,
            std::cmp::Ordering::Greater => Some(6 * (c - 1)),
        }
    }
    fn board_block(&self, slot: usize) -> usize {
        6 * (self.cam_from_world.len() - 1) + 6 * slot
    }
    fn num_params(&self) -> usize {
        6 * (self.cam_from_world.len() - 1 + self.world_from_board.len())
    }

    /// Gauss-Newton normal equations `H δ = -g` of the reweighted problem.
    fn normal_equations(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.num_params();
        let mut hess = DMatrix::zeros(n, n);
        let mut grad = DVector::zeros(n);
        for o in self.views {
            let lin = self.linearise(o);
            let mut w = DVector::zeros(lin.residuals.len());
            for (i, c) in lin.residuals.chunks(2).enumerate() {
                let wt = self.weight(c[0], c[1]);
                w[2 * i] = wt;
                w[2 * i + 1] = wt;
            }
            let r = DVector::from_vec(lin.residuals.clone());
            let wr = r.component_mul(&w);
            let blocks: Vec<(usize, &DMatrix<f64>)> = [
                self.cam_block(o.camera).map(|b| (b, &lin.j_cam)),
                Some((self.board_block(self.frames[&o.frame]), &lin.j_board)),
            ]
            .into_iter()
            .flatten()
            .collect();
            for &(bi, ji) in &blocks {
                let jw = DMatrix::from_fn(ji.nrows(), 6, |i, k| ji[(i, k)] * w[i]);
                let gi = ji.transpose() * &wr;
                for k in 0..6 {
                    grad[bi + k] += gi[k];
                }
                for &(bj, jj) in &blocks {
                    let hij = jw.transpose() * jj;
                    for a in 0..6 {
                        for b in 0..6 {
                            hess[(bi + a, bj + b)] += hij[(a, b)];
                        }
                    }
                }
            }
        }
        (hess, grad)
    }

    fn apply(&mut self, delta: &DVector<f64>) {
        for c in 0..self.cam_from_world.len() {
            if let Some(b) = self.cam_block(c) {
                self.cam_from_world[c] = exp6(&delta.as_slice()[b..b + 6]) * self.cam_from_world[c];
            }
        }
        for s in 0..self.world_from_board.len() {
            let b = self.board_block(s);
            self.world_from_board[s] *= exp6(&delta.as_slice()[b..b + 6]);
        }
    }

    /// Levenberg–Marquardt (IRLS for the Huber loss); returns the iterations taken.
    fn solve(&mut self, max_iterations: usize) -> Result<usize, ExtrinsicsError> {
        let mut cost = self.robust_cost();
        let mut lambda = 1e-4;
        for it in 0..max_iterations {
            let (hess, grad) = self.normal_equations();
            let mut improved = false;
            for _ in 0..10 {
                let mut damped = hess.clone();
                for i in 0..damped.nrows() {
                    damped[(i, i)] += lambda * hess[(i, i)].max(1e-9);
                }
                let Some(chol) = damped.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let delta = -chol.solve(&grad);
                let saved = (self.cam_from_world.clone(), self.world_from_board.clone());
                self.apply(&delta);
                let new_cost = self.robust_cost();
                if new_cost < cost {
                    let done = (cost - new_cost) <= 1e-12 * cost.max(1e-30) || delta.amax() < 1e-12;
                    cost = new_cost;
                    lambda = (lambda / 3.0).max(1e-12);
                    improved = true;
                    if done {
                        return Ok(it + 1);
                    }
                    break;
                }
                (self.cam_from_world, self.world_from_board) = saved;
                lambda *= 4.0;
            }
            if !improved {
                if !cost.is_finite() {
                    return Err(ExtrinsicsError::Singular);
                }
                return Ok(it + 1);
            }
        }
        Ok(max_iterations)
    }

    fn squared_errors(&self, o: &Observation) -> Vec<f64> {
        let r = self.residuals_with(o, &self.cam_from_world[o.camera], self.board_pose(o));
        r.chunks(2).map(|c| c[0] * c[0] + c[1] * c[1]).collect()
    }

    fn rms_px(&self) -> f64 {
        let sq: Vec<f64> = self.views.iter().flat_map(|o| self.squared_errors(o)).collect();
        rms_of(&sq)
    }

    fn camera_reports(&self, cameras: &[NetworkCamera]) -> Vec<CameraReport> {
        cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                let mine: Vec<&Observation> = self.views.iter().filter(|o| o.camera == c).collect();
                let sq: Vec<f64> = mine.iter().flat_map(|o| self.squared_errors(o)).collect();
                CameraReport {
                    id: cam.id.clone(),
                    views: mine.len(),
                    rms_px: rms_of(&sq),
                }
            })
            .collect()
    }

    /// The poses in the requested world frame.
    fn into_world(self, world: WorldFrame) -> Result<(Vec<Isometry3>, BTreeMap<usize, Isometry3>), ExtrinsicsError> {
        let new_from_old = match world {
            WorldFrame::ReferenceCamera => Isometry3::identity(),
            WorldFrame::FloorBoard { frame } => {
                let slot = *self.frames.get(&frame).ok_or(ExtrinsicsError::FloorFrameUnseen { frame })?;
                // Board z points into the board, i.e. down when it lies printed side up: the
                // world is the board frame turned half about its x axis.
                let floor_from_board = Isometry3::from_parts(
                    nalgebra::Translation3::identity(),
                    UnitQuaternion::from_rotation_matrix(&Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)),
                );
                floor_from_board * self.world_from_board[slot].inverse()
            }
        };
        let world_from_cam = self.cam_from_world.iter().map(|cw| new_from_old * cw.inverse()).collect();
        let boards = self
            .frames
            .iter()
            .map(|(&f, &s)| (f, new_from_old * self.world_from_board[s]))
            .collect();
        Ok((world_from_cam, boards))
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Pairwise consistency: per shared frame set, the single-view relative pose against the adjusted one.
fn pair_reports(cameras: &[NetworkCamera], used: &[Observation], problem: &Problem) -> Vec<PairReport> {
    let mut out = Vec::new();
    for a in 0..cameras.len() {
        for b in a + 1..cameras.len() {
            let adjusted = problem.cam_from_world[a] * problem.cam_from_world[b].inverse();
            let (mut rot, mut tr) = (Vec::new(), Vec::new());
            for oa in used.iter().filter(|o| o.camera == a) {
                if let Some(ob) = used.iter().find(|o| o.camera == b && o.frame == oa.frame) {
                    let single = oa.cam_from_board * ob.cam_from_board.inverse();
                    let diff = adjusted.inverse() * single;
                    rot.push(rotation_deg(&diff));
                    tr.push((single.translation.vector - adjusted.translation.vector).norm() * 1000.0);
                }
            }
            if !rot.is_empty() {
                out.push(PairReport {
                    a: cameras[a].id.clone(),
                    b: cameras[b].id.clone(),
                    shared_views: rot.len(),
                    rotation_median_deg: median(rot),
                    translation_median_mm: median(tr),
                });
            }
        }
    }
    out
}

/// The board plane measured in a depth image against the board pose from colour.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthPlaneOffset {
    /// Median signed distance of the depth points on the board from the colour board plane,
    /// along the plane normal towards the camera, millimetres (positive: depth reads nearer).
    pub median_mm: f64,
    /// Depth pixels on the board that were used.
    pub points: usize,
}

/// Compares the depth pixels that fall on the board's printed area (inset by one square) with
/// the board plane from the colour pose (`color_from_board`). None when fewer than 50 pixels fall
/// on the board.
pub fn depth_plane_offset(
    depth: &crate::image::DepthImage,
    camera: &super::rig::RgbdCamera,
    color_from_board: &Isometry3,
    board: &Board,
) -> Option<DepthPlaneOffset> {
    let board_from_depth = color_from_board.inverse() * camera.color_from_depth;
    let [x0, x1, y0, y1] = board.squares_extent();
    let s = board.square_m;
    let mut d = Vec::new();
    for v in 0..depth.height {
        for u in 0..depth.width {
            let raw = depth.get(u, v);
            if raw == 0 {
                continue;
            }
            let z = raw as f64 / camera.depth_units_per_m;
            let p = board_from_depth * camera.depth.unproject(&crate::geom::Point2::new(u as f64, v as f64), z);
            if p.x > x0 + s && p.x < x1 - s && p.y > y0 + s && p.y < y1 - s && p.z.abs() < 0.1 {
                // Board z points away from the camera, so -z is "nearer".
                d.push(-p.z * 1000.0);
            }
        }
    }
    (d.len() >= 50).then(|| DepthPlaneOffset {
        points: d.len(),
        median_mm: median(d),
    })
}
