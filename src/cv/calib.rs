//! OpenCV's calib3d behind plain types: chessboard detection with sub-pixel refinement,
//! `calibrateCamera`, `solvePnP`, and `stereoCalibrate` (the reference the tests compare the
//! crate's own extrinsics with). Nothing here returns an OpenCV type.

use crate::calib::board::{Board, BoardCorners};
use crate::calib::PinholeCamera;
use crate::geom::{Isometry3, Point2, Vector3};
use crate::image::RgbImage;
use opencv::calib3d;
use opencv::core::{Mat, MatTraitConst, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector, CV_64F};
use opencv::imgproc;

/// Errors of the calibration adapter (an OpenCV call failed on input it was given).
#[derive(Debug, thiserror::Error)]
pub enum CvCalibError {
    #[error("opencv {call}: {message}")]
    OpenCv { call: &'static str, message: String },
    #[error("{call}: {message}")]
    Input { call: &'static str, message: String },
}

fn cv(call: &'static str) -> impl FnOnce(opencv::Error) -> CvCalibError {
    move |e| CvCalibError::OpenCv {
        call,
        message: e.to_string(),
    }
}

/// Lens models `calibrateCamera` fits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LensModel {
    /// k1 k2 p1 p2 k3 (OpenCV's default).
    PlumbBob,
    /// k1 k2 p1 p2 k3 k4 k5 k6 (`CALIB_RATIONAL_MODEL`).
    Rational,
}

fn gray_mat(img: &RgbImage) -> Result<Mat, CvCalibError> {
    let rgb = super::mat_from_bytes(img.width, img.height, opencv::core::CV_8UC3, &img.data).map_err(|e| CvCalibError::Input {
        call: "gray image",
        message: e.to_string(),
    })?;
    let mut gray = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut gray, imgproc::COLOR_RGB2GRAY).map_err(cv("cvtColor"))?;
    Ok(gray)
}

fn criteria(count: i32, eps: f64) -> Result<TermCriteria, CvCalibError> {
    TermCriteria::new(TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32, count, eps).map_err(cv("TermCriteria"))
}

/// Half-size of the `cornerSubPix` window for corners `spacing_px` apart: OpenCV's usual 11
/// where squares are large, smaller on small squares so the window stays inside the four
/// squares around a corner.
pub fn subpix_half_window(spacing_px: f64) -> i32 {
    ((spacing_px * 0.4).floor() as i32).clamp(2, 11)
}

/// Finds the board's inner corners (`findChessboardCorners`, adaptive threshold + normalised
/// image, with the fast check that gives up early on images without a board), refines them (`cornerSubPix`), and orders them so that corner 0 is the one next to
/// a dark square (see [`Board::is_dark`]) when the board's colouring makes that unique.
/// `Ok(None)` when the board is not found.
pub fn detect_chessboard(img: &RgbImage, board: &Board) -> Result<Option<BoardCorners>, CvCalibError> {
    let gray = gray_mat(img)?;
    let size = Size::new(board.cols as i32, board.rows as i32);
    let mut corners = Vector::<Point2f>::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH + calib3d::CALIB_CB_NORMALIZE_IMAGE + calib3d::CALIB_CB_FAST_CHECK;
    let found = calib3d::find_chessboard_corners(&gray, size, &mut corners, flags).map_err(cv("findChessboardCorners"))?;
    if !found || corners.len() != board.num_corners() {
        return Ok(None);
    }
    let rough = BoardCorners {
        corners_px: corners.iter().map(|p| Point2::new(p.x as f64, p.y as f64)).collect(),
    };
    let half = subpix_half_window(rough.min_spacing_px(board));
    imgproc::corner_sub_pix(&gray, &mut corners, Size::new(half, half), Size::new(-1, -1), criteria(30, 0.01)?)
        .map_err(cv("cornerSubPix"))?;
    let mut out = BoardCorners {
        corners_px: corners.iter().map(|p| Point2::new(p.x as f64, p.y as f64)).collect(),
    };
    if board.orientation_is_unique() && first_square_is_light(&gray, &out, board)? {
        out.corners_px.reverse();
    }
    Ok(Some(out))
}

/// Mean grey level of the quadrilateral between four corners, sampled at its centre region.
fn square_level(gray: &Mat, quad: [Point2; 4]) -> Result<f64, CvCalibError> {
    let c = Point2::new(
        quad.iter().map(|p| p.x).sum::<f64>() / 4.0,
        quad.iter().map(|p| p.y).sum::<f64>() / 4.0,
    );
    let (w, h) = (gray.cols(), gray.rows());
    let mut sum = 0.0;
    let mut n = 0.0;
    for q in quad {
        // Points a third of the way from the centre towards each corner.
        let p = c + (q - c) / 3.0;
        let (u, v) = (p.x.round() as i32, p.y.round() as i32);
        if u >= 0 && v >= 0 && u < w && v < h {
            sum += *gray.at_2d::<u8>(v, u).map_err(cv("Mat::at"))? as f64;
            n += 1.0;
        }
    }
    Ok(if n > 0.0 { sum / n } else { 0.0 })
}

/// True when the square between corners 0, 1, cols, cols + 1 is lighter than its neighbour
/// along the row (so the detection runs from the other end of the board).
fn first_square_is_light(gray: &Mat, det: &BoardCorners, board: &Board) -> Result<bool, CvCalibError> {
    let c = board.cols as usize;
    let p = &det.corners_px;
    let first = square_level(gray, [p[0], p[1], p[c + 1], p[c]])?;
    let next = square_level(gray, [p[1], p[2], p[c + 2], p[c + 1]])?;
    Ok(first > next)
}

fn object_points(board: &Board) -> Vector<Point3f> {
    board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32))
        .collect()
}

fn image_points(det: &BoardCorners) -> Vector<Point2f> {
    det.corners_px.iter().map(|p| Point2f::new(p.x as f32, p.y as f32)).collect()
}

fn camera_matrix(cam: &PinholeCamera) -> Result<Mat, CvCalibError> {
    Mat::from_slice_2d(&[[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]]).map_err(cv("Mat::from_slice_2d"))
}

fn dist_mat(cam: &PinholeCamera) -> Result<Mat, CvCalibError> {
    Mat::from_slice_2d(&[cam.dist]).map_err(cv("Mat::from_slice_2d"))
}

fn mat_values(m: &Mat) -> Result<Vec<f64>, CvCalibError> {
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, CV_64F, 1.0, 0.0).map_err(cv("convertTo"))?;
    let n = m64.total() as i32;
    let flat = m64.reshape(1, n).map_err(cv("reshape"))?;
    (0..n).map(|i| flat.at::<f64>(i).copied().map_err(cv("Mat::at"))).collect()
}

fn camera_from_mats(width: u32, height: u32, k: &Mat, dist: &Mat) -> Result<PinholeCamera, CvCalibError> {
    let kv = mat_values(k)?;
    let dv = mat_values(dist)?;
    Ok(PinholeCamera::new(width, height, kv[0], kv[4], kv[2], kv[5]).with_distortion(&dv))
}

fn pose_from_rt(rvec: &Mat, tvec: &Mat) -> Result<Isometry3, CvCalibError> {
    let r = mat_values(rvec)?;
    let t = mat_values(tvec)?;
    if r.len() != 3 || t.len() != 3 {
        return Err(CvCalibError::Input {
            call: "pose",
            message: format!("rvec/tvec of {} and {} values", r.len(), t.len()),
        });
    }
    Ok(Isometry3::new(Vector3::new(t[0], t[1], t[2]), Vector3::new(r[0], r[1], r[2])))
}

/// What `calibrateCamera` found.
#[derive(Clone, Debug)]
pub struct CameraCalibration {
    pub camera: PinholeCamera,
    /// OpenCV's overall RMS reprojection error, pixels.
    pub rms_px: f64,
    /// Per view RMS reprojection error, pixels.
    pub per_view_rms_px: Vec<f64>,
    /// Per view pose of the board in the camera.
    pub cam_from_board: Vec<Isometry3>,
}

/// `calibrateCamera` on the views' detections of `board` (images `width` × `height`).
pub fn calibrate_camera(
    board: &Board,
    views: &[BoardCorners],
    width: u32,
    height: u32,
    model: LensModel,
) -> Result<CameraCalibration, CvCalibError> {
    let obj: Vector<Vector<Point3f>> = views.iter().map(|_| object_points(board)).collect();
    let img: Vector<Vector<Point2f>> = views.iter().map(image_points).collect();
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let (mut sd_in, mut sd_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let flags = match model {
        LensModel::PlumbBob => 0,
        LensModel::Rational => calib3d::CALIB_RATIONAL_MODEL,
    };
    let rms_px = calib3d::calibrate_camera_extended(
        &obj,
        &img,
        Size::new(width as i32, height as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut sd_in,
        &mut sd_ex,
        &mut per_view,
        flags,
        criteria(30, f64::EPSILON)?,
    )
    .map_err(cv("calibrateCamera"))?;
    let camera = camera_from_mats(width, height, &k, &dist)?;
    let cam_from_board = rvecs
        .iter()
        .zip(tvecs.iter())
        .map(|(r, t)| pose_from_rt(&r, &t))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CameraCalibration {
        camera,
        rms_px,
        per_view_rms_px: mat_values(&per_view)?,
        cam_from_board,
    })
}

/// `solvePnP` (iterative, Levenberg–Marquardt on reprojection error): the board's pose in the camera.
pub fn solve_pnp(board: &Board, det: &BoardCorners, camera: &PinholeCamera) -> Result<Isometry3, CvCalibError> {
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = calib3d::solve_pnp(
        &object_points(board),
        &image_points(det),
        &camera_matrix(camera)?,
        &dist_mat(camera)?,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_ITERATIVE,
    )
    .map_err(cv("solvePnP"))?;
    if !ok {
        return Err(CvCalibError::Input {
            call: "solvePnP",
            message: "no solution".into(),
        });
    }
    pose_from_rt(&rvec, &tvec)
}

/// What `stereoCalibrate` found with both cameras' intrinsics held fixed.
#[derive(Clone, Debug)]
pub struct StereoCalibration {
    pub rms_px: f64,
    /// Pose of camera 1 in camera 2 (`p2 = R · p1 + t`, OpenCV's R, T).
    pub cam2_from_cam1: Isometry3,
}

/// `stereoCalibrate` with `CALIB_FIX_INTRINSIC` on views both cameras saw.
pub fn stereo_calibrate(
    board: &Board,
    views1: &[BoardCorners],
    views2: &[BoardCorners],
    cam1: &PinholeCamera,
    cam2: &PinholeCamera,
) -> Result<StereoCalibration, CvCalibError> {
    if views1.len() != views2.len() {
        return Err(CvCalibError::Input {
            call: "stereoCalibrate",
            message: format!("{} views of camera 1 and {} of camera 2", views1.len(), views2.len()),
        });
    }
    let obj: Vector<Vector<Point3f>> = views1.iter().map(|_| object_points(board)).collect();
    let i1: Vector<Vector<Point2f>> = views1.iter().map(image_points).collect();
    let i2: Vector<Vector<Point2f>> = views2.iter().map(image_points).collect();
    let (mut k1, mut d1, mut k2, mut d2) = (camera_matrix(cam1)?, dist_mat(cam1)?, camera_matrix(cam2)?, dist_mat(cam2)?);
    let (mut r, mut t, mut e, mut f) = (Mat::default(), Mat::default(), Mat::default(), Mat::default());
    let rms_px = calib3d::stereo_calibrate(
        &obj,
        &i1,
        &i2,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        Size::new(cam1.width as i32, cam1.height as i32),
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        calib3d::CALIB_FIX_INTRINSIC,
        criteria(100, 1e-6)?,
    )
    .map_err(cv("stereoCalibrate"))?;
    let rv = mat_values(&r)?;
    let tv = mat_values(&t)?;
    let rot = nalgebra::Matrix3::from_row_slice(&rv);
    let cam2_from_cam1 = crate::geom::isometry_from_rt(&rot, &Vector3::new(tv[0], tv[1], tv[2]));
    Ok(StereoCalibration { rms_px, cam2_from_cam1 })
}
