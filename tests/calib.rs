//! Calibration tests: intrinsics and stereo extrinsics against OpenCV's own calibrateCamera /
//! stereoCalibrate on OpenCV's sample pairs, the network extrinsics (pose graph + bundle
//! adjustment) on simulated board recordings, the drift check on a simulated recording with one
//! camera moved, ICP and bundle-adjustment maths, and the error cases.

use bodyfuse::calib::board::{Board, BoardCorners};
use bodyfuse::calib::drift::{correct_camera, DriftOptions};
use bodyfuse::calib::extrinsics::{calibrate_extrinsics, rotation_deg, ExtrinsicsError, ExtrinsicsOptions, NetworkCamera, Observation};
use bodyfuse::calib::icp::{align_point_to_plane, IcpOptions, SurfaceCloud, SurfaceIndex};
use bodyfuse::calib::intrinsics::{calibrate_intrinsics, detect_in_images, IntrinsicsError, IntrinsicsFile, IntrinsicsOptions};
use bodyfuse::calib::network::{calibrate_network, recording_drift, reference_drift, NetworkOptions, RecordingDriftOptions};
use bodyfuse::calib::{RgbdCamera, Rig};
use bodyfuse::cv::calib::{stereo_calibrate, LensModel};
use bodyfuse::geom::{Isometry3, Point2, Point3, Vector3};
use bodyfuse::sim::board::{board_poses, simulate_board, BoardSimOptions};
use bodyfuse::sim::SimConfig;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

fn sample_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/calib/opencv-stereo-9x6")
}

const PAIRS: [u32; 13] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14];

fn sample_board() -> Board {
    Board::new(9, 6, 0.025).unwrap()
}

fn sample_paths(side: &str) -> Vec<PathBuf> {
    PAIRS.iter().map(|i| sample_dir().join(format!("{side}{i:02}.jpg"))).collect()
}

/// OpenCV called directly: findChessboardCorners (adaptive threshold + normalise), cornerSubPix
/// (30 iterations, 0.01) with the half-window `half_window(corner spacing)` (OpenCV's samples use
/// 11 everywhere), calibrateCamera. Returns the RMS.
fn opencv_reference_rms(paths: &[PathBuf], board: &Board, half_window: impl Fn(f64) -> i32) -> f64 {
    use opencv::calib3d;
    use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
    use opencv::imgcodecs;
    let size = Size::new(board.cols as i32, board.rows as i32);
    let mut obj = Vector::<Vector<Point3f>>::new();
    let mut img = Vector::<Vector<Point2f>>::new();
    let mut image_size = Size::new(0, 0);
    for p in paths {
        let gray = imgcodecs::imread(p.to_str().unwrap(), imgcodecs::IMREAD_GRAYSCALE).unwrap();
        image_size = Size::new(opencv::core::MatTraitConst::cols(&gray), opencv::core::MatTraitConst::rows(&gray));
        let mut corners = Vector::<Point2f>::new();
        let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH + calib3d::CALIB_CB_NORMALIZE_IMAGE;
        if !calib3d::find_chessboard_corners(&gray, size, &mut corners, flags).unwrap() {
            continue;
        }
        let crit = TermCriteria::new(TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32, 30, 0.01).unwrap();
        let rough = BoardCorners {
            corners_px: corners.iter().map(|p| Point2::new(p.x as f64, p.y as f64)).collect(),
        };
        let h = half_window(rough.min_spacing_px(board));
        opencv::imgproc::corner_sub_pix(&gray, &mut corners, Size::new(h, h), Size::new(-1, -1), crit).unwrap();
        img.push(corners);
        obj.push(
            board
                .object_points()
                .iter()
                .map(|q| Point3f::new(q.x as f32, q.y as f32, 0.0))
                .collect(),
        );
    }
    let (mut k, mut d) = (Mat::default(), Mat::default());
    let (mut r, mut t) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let crit = TermCriteria::new(TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32, 30, f64::EPSILON).unwrap();
    calib3d::calibrate_camera(&obj, &img, image_size, &mut k, &mut d, &mut r, &mut t, 0, crit).unwrap()
}

/// The RMS of a calibration recomputed with the crate's own lens model.
fn own_model_rms(board: &Board, cam: &bodyfuse::calib::PinholeCamera, views: &[BoardCorners], poses: &[Isometry3]) -> f64 {
    let mut sq = Vec::new();
    for (v, pose) in views.iter().zip(poses) {
        for (x, u) in board.object_points().iter().zip(&v.corners_px) {
            let p = cam.project_unchecked(&(pose * x)).unwrap();
            sq.push((p - u).norm_squared());
        }
    }
    (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
}

#[test]
fn opencv_sample_intrinsics_match_calibrate_camera() {
    let board = sample_board();
    for side in ["left", "right"] {
        let paths = sample_paths(side);
        let (dets, w, h) = detect_in_images(&paths, &board).unwrap();
        assert_eq!((w, h), (640, 480));
        let opts = IntrinsicsOptions {
            board,
            model: LensModel::PlumbBob,
            min_images: 6,
        };
        let cal = calibrate_intrinsics(&dets, w, h, &opts).unwrap();
        let reference = opencv_reference_rms(&paths, &board, bodyfuse::cv::calib::subpix_half_window);
        let sample_recipe = opencv_reference_rms(&paths, &board, |_| 11);
        let views: Vec<BoardCorners> = dets.iter().filter_map(|d| d.corners.clone()).collect();
        let own = own_model_rms(&board, &cal.camera, &views, &cal.cam_from_board);
        println!(
            "{side}: rms_px {:.4} (OpenCV direct, same sub-pixel window {:.4}; OpenCV's sample recipe, 11 px half-window {:.4}; recomputed with the crate's lens model {:.4}); {} of {} images; fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
            cal.report.rms_px,
            reference,
            sample_recipe,
            own,
            views.len(),
            paths.len(),
            cal.camera.fx,
            cal.camera.fy,
            cal.camera.cx,
            cal.camera.cy
        );
        assert!(
            (cal.report.rms_px - reference).abs() < 0.05,
            "{side}: {} vs OpenCV {}",
            cal.report.rms_px,
            reference
        );
        assert!(
            (own - cal.report.rms_px).abs() < 1e-3,
            "{side}: own model {own} vs {}",
            cal.report.rms_px
        );
        assert!(cal.report.rms_px < 0.5);
        assert_eq!(cal.report.per_image.len(), views.len());
        // The file round-trips and validates as a rig camera entry.
        let file = IntrinsicsFile::new(side, &cal.camera, Some(cal.report.clone()));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cam.yaml");
        std::fs::write(&p, file.to_yaml()).unwrap();
        let (back, cam) = IntrinsicsFile::load(&p).unwrap();
        assert_eq!(back, file);
        assert!((cam.color.fx - cal.camera.fx).abs() < 1e-9);
    }
}

/// Writes the sample pairs as a board recording (`left/`, `right/` colour folders) and the
/// crate's own intrinsics of both cameras; returns (recording, intrinsics dir, intrinsics).
fn sample_recording(root: &Path) -> (PathBuf, PathBuf, Vec<bodyfuse::calib::PinholeCamera>) {
    let board = sample_board();
    let rec = root.join("rec");
    let idir = root.join("intrinsics");
    std::fs::create_dir_all(&idir).unwrap();
    let mut cams = Vec::new();
    for side in ["left", "right"] {
        let d = rec.join(side).join("color");
        std::fs::create_dir_all(&d).unwrap();
        for (k, p) in sample_paths(side).iter().enumerate() {
            std::fs::copy(p, d.join(format!("{k:06}.jpg"))).unwrap();
        }
        let (dets, w, h) = detect_in_images(&sample_paths(side), &board).unwrap();
        let opts = IntrinsicsOptions {
            board,
            model: LensModel::PlumbBob,
            min_images: 6,
        };
        let cal = calibrate_intrinsics(&dets, w, h, &opts).unwrap();
        std::fs::write(
            idir.join(format!("{side}.yaml")),
            IntrinsicsFile::new(side, &cal.camera, None).to_yaml(),
        )
        .unwrap();
        cams.push(cal.camera);
    }
    (rec, idir, cams)
}

#[test]
fn opencv_sample_extrinsics_match_stereo_calibrate() {
    let board = sample_board();
    let dir = tempfile::tempdir().unwrap();
    let (rec, idir, cams) = sample_recording(dir.path());
    let opts = NetworkOptions {
        board,
        intrinsics_dir: Some(idir),
        reference: Some("left".into()),
        extrinsics: ExtrinsicsOptions::default(),
    };
    let cal = calibrate_network(&rec, &opts).unwrap();
    let right_from_left = cal.rig.cameras[1].world_from_color.inverse() * cal.rig.cameras[0].world_from_color;
    // OpenCV's stereoCalibrate on the views both cameras saw, intrinsics fixed to the same values.
    let (l, _, _) = detect_in_images(&sample_paths("left"), &board).unwrap();
    let (r, _, _) = detect_in_images(&sample_paths("right"), &board).unwrap();
    let (mut vl, mut vr) = (Vec::new(), Vec::new());
    for (a, b) in l.iter().zip(&r) {
        if let (Some(a), Some(b)) = (&a.corners, &b.corners) {
            vl.push(a.clone());
            vr.push(b.clone());
        }
    }
    let st = stereo_calibrate(&board, &vl, &vr, &cams[0], &cams[1]).unwrap();
    let ours_m = right_from_left.translation.vector.norm();
    let theirs_m = st.cam2_from_cam1.translation.vector.norm();
    let rot_diff = rotation_deg(&(st.cam2_from_cam1.inverse() * right_from_left));
    println!(
        "baseline {:.5} m vs stereoCalibrate {:.5} m ({:+.3} %), rotation difference {:.4}°, rms_px {:.4} vs stereoCalibrate {:.4}; shared views {}",
        ours_m,
        theirs_m,
        100.0 * (ours_m / theirs_m - 1.0),
        rot_diff,
        cal.extrinsics.rms_px,
        st.rms_px,
        vl.len()
    );
    assert!((ours_m / theirs_m - 1.0).abs() < 0.01);
    assert!(rot_diff < 0.1, "rotation differs by {rot_diff}°");
    let dir_ours = right_from_left.translation.vector.normalize();
    let dir_theirs = st.cam2_from_cam1.translation.vector.normalize();
    assert!(dir_ours.angle(&dir_theirs).to_degrees() < 0.5);
    assert!(cal.extrinsics.rms_px < 0.5);
}

fn noise_free(mut cfg: SimConfig) -> SimConfig {
    cfg.depth_noise.enabled = false;
    cfg.color_noise.sigma = 0.0;
    cfg.color_noise.vignetting = 0.0;
    cfg
}

fn board_config(cameras: usize, seed: u64) -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.seed = seed;
    cfg.cameras.count = cameras;
    cfg.cameras.distance_m = [2.2, 2.6];
    cfg.cameras.color_supersample = 4;
    cfg
}

/// Largest rotation (degrees) and translation (mm) error of every camera's pose relative to the
/// reference camera (index 0), estimated against true.
fn relative_errors(est: &Rig, truth: &Rig) -> (f64, f64) {
    let (mut rot, mut tr) = (0.0f64, 0.0f64);
    let ref_est = est.cameras[0].world_from_color.inverse();
    let ref_true = truth.cameras[0].world_from_color.inverse();
    for (e, t) in est.cameras.iter().zip(&truth.cameras) {
        let a = ref_est * e.world_from_color;
        let b = ref_true * t.world_from_color;
        rot = rot.max(rotation_deg(&(a.inverse() * b)));
        tr = tr.max((a.translation.vector - b.translation.vector).norm() * 1000.0);
    }
    (rot, tr)
}

fn calibrate_sim(rec: &Path, board: Board, world: bodyfuse::calib::extrinsics::WorldFrame) -> bodyfuse::calib::network::NetworkCalibration {
    let mut e = ExtrinsicsOptions::default();
    e.world = world;
    let opts = NetworkOptions {
        board,
        intrinsics_dir: Some(rec.join("intrinsics")),
        reference: None,
        extrinsics: e,
    };
    calibrate_network(rec, &opts).unwrap()
}

#[test]
fn synthetic_rig_recovered_noise_free() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = noise_free(board_config(4, 11));
    let opts = BoardSimOptions {
        poses: 10,
        ..Default::default()
    };
    let truth = simulate_board(&cfg, &opts, dir.path()).unwrap();
    let cal = calibrate_sim(dir.path(), opts.board, bodyfuse::calib::extrinsics::WorldFrame::ReferenceCamera);
    let (rot, tr) = relative_errors(&cal.rig, &truth.rig);
    println!(
        "noise-free: rotation error {rot:.4}°, translation error {tr:.3} mm, rms_px {:.4}, views used {}, rejected {}, not found {}",
        cal.extrinsics.rms_px,
        cal.extrinsics.cameras.iter().map(|c| c.views).sum::<usize>(),
        cal.extrinsics.rejected.len(),
        cal.not_found.len()
    );
    for d in &cal.depth_offsets {
        println!("  {}: depth vs colour {:+.2} mm over {} views", d.id, d.median_mm, d.views);
        assert!(d.median_mm.abs() < 2.0, "{}: {} mm", d.id, d.median_mm);
    }
    assert!(rot < 0.1, "rotation error {rot}°");
    assert!(tr < 2.0, "translation error {tr} mm");
    assert_eq!(cal.depth_offsets.len(), 4);
    for (d, c) in cal.depth_offsets.iter().zip(&cal.extrinsics.cameras) {
        assert_eq!(d.views, c.views, "{}", d.id);
    }
}

#[test]
fn synthetic_rig_recovered_with_noise_and_floor_world() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = board_config(3, 5);
    let opts = BoardSimOptions {
        poses: 9,
        floor_frame: true,
        ..Default::default()
    };
    let truth = simulate_board(&cfg, &opts, dir.path()).unwrap();
    let floor = truth.world_from_board.len() - 1;
    let cal = calibrate_sim(
        dir.path(),
        opts.board,
        bodyfuse::calib::extrinsics::WorldFrame::FloorBoard { frame: floor },
    );
    let (rot, tr) = relative_errors(&cal.rig, &truth.rig);
    let height_err_mm = cal
        .rig
        .cameras
        .iter()
        .zip(&truth.rig.cameras)
        .map(|(e, t)| (e.world_from_color.translation.vector.z - t.world_from_color.translation.vector.z).abs() * 1000.0)
        .fold(0.0, f64::max);
    println!(
        "with simulator noise (colour σ {} levels, Kinect depth noise): rotation error {rot:.4}°, translation error {tr:.3} mm, camera heights over the floor board within {height_err_mm:.2} mm, rms_px {:.4}",
        cfg.color_noise.sigma, cal.extrinsics.rms_px
    );
    for d in &cal.depth_offsets {
        println!("  {}: depth vs colour {:+.2} mm over {} views", d.id, d.median_mm, d.views);
        assert!(d.median_mm.abs() < 5.0);
    }
    assert!(rot < 0.3, "rotation error {rot}°");
    assert!(tr < 6.0, "translation error {tr} mm");
    assert!(height_err_mm < 10.0);
    assert_eq!(cal.rig.world_up, [0.0, 0.0, 1.0]);
}

/// A synthetic network for the maths tests: the simulator's camera placement and board poses,
/// corners projected exactly (no rendering); a view is kept when the printed side faces the
/// camera and every corner lands in the image.
fn projected_network(cameras: usize, poses: usize, seed: u64, pixel_noise: f64) -> (Board, Rig, Vec<NetworkCamera>, Vec<Observation>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cfg = board_config(cameras, seed);
    let rig = bodyfuse::sim::scene::sample_rig(&cfg.cameras, &mut rng);
    let opts = BoardSimOptions {
        poses,
        ..Default::default()
    };
    let boards = board_poses(&rig, &opts, &mut rng);
    let board = opts.board;
    let normal = rand_distr::Normal::new(0.0, pixel_noise.max(1e-12)).unwrap();
    let mut obs = Vec::new();
    for (f, wb) in boards.iter().enumerate() {
        for (c, cam) in rig.cameras.iter().enumerate() {
            let cb = cam.world_from_color.inverse() * wb;
            let (n, centre) = board.plane_in(&cb);
            if n.dot(&centre.coords) <= 0.0 {
                continue;
            }
            let px: Option<Vec<Point2>> = board.object_points().iter().map(|x| cam.color.project(&(cb * x)).ok()).collect();
            let Some(mut px) = px else { continue };
            for p in &mut px {
                p.x += rng.sample(normal);
                p.y += rng.sample(normal);
            }
            // The initial pose: the true one disturbed (as solvePnP would give, roughly).
            let jitter = Isometry3::new(
                Vector3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.02..0.02),
                ),
                Vector3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                ),
            );
            obs.push(Observation {
                camera: c,
                frame: f,
                corners: BoardCorners { corners_px: px },
                cam_from_board: jitter * cb,
            });
        }
    }
    let net = rig
        .cameras
        .iter()
        .map(|c| NetworkCamera {
            id: c.id.clone(),
            intrinsics: c.color.clone(),
        })
        .collect();
    (board, rig, net, obs)
}

fn lenient() -> ExtrinsicsOptions {
    ExtrinsicsOptions {
        max_view_rms_px: 1e9,
        ..Default::default()
    }
}

fn rig_with(rig: &Rig, poses: &[Isometry3]) -> Rig {
    let mut r = rig.clone();
    for (c, p) in r.cameras.iter_mut().zip(poses) {
        c.world_from_color = *p;
    }
    r
}

#[test]
fn bundle_adjustment_exact_on_exact_corners_and_robust_to_outliers() {
    let (board, rig, net, obs) = projected_network(4, 12, 3, 0.0);
    let e = calibrate_extrinsics(&board, &net, &obs, &lenient()).unwrap();
    let (rot, tr) = relative_errors(&rig_with(&rig, &e.world_from_cam), &rig);
    println!(
        "exact corners: rotation {rot:.2e}°, translation {tr:.2e} mm, rms {:.2e} px (from {:.2} px)",
        e.rms_px, e.initial_rms_px
    );
    assert!(rot < 1e-5 && tr < 1e-4, "{rot} {tr}");
    assert!(e.initial_rms_px > 1.0, "the chained start should be off");
    // 0.3 px noise, then the same plus gross outliers on a few corners: the Huber loss keeps
    // the poses near the noise-only solution, where plain least squares would not.
    let (board, rig, net, obs) = projected_network(4, 12, 3, 0.3);
    let e = calibrate_extrinsics(&board, &net, &obs, &lenient()).unwrap();
    let (rot0, tr0) = relative_errors(&rig_with(&rig, &e.world_from_cam), &rig);
    let mut bad = obs.clone();
    for o in bad.iter_mut().step_by(5) {
        o.corners.corners_px[7].x += 40.0;
        o.corners.corners_px[20].y -= 25.0;
    }
    let e = calibrate_extrinsics(&board, &net, &bad, &lenient()).unwrap();
    let (rot, tr) = relative_errors(&rig_with(&rig, &e.world_from_cam), &rig);
    let l2 = ExtrinsicsOptions {
        huber_px: 1e6,
        ..lenient()
    };
    let e = calibrate_extrinsics(&board, &net, &bad, &l2).unwrap();
    let (rot_l2, tr_l2) = relative_errors(&rig_with(&rig, &e.world_from_cam), &rig);
    println!(
        "0.3 px noise: rotation {rot0:.4}°, translation {tr0:.3} mm; with outliers, Huber: {rot:.4}°, {tr:.3} mm; plain least squares: {rot_l2:.4}°, {tr_l2:.3} mm"
    );
    assert!(rot0 < 0.1 && tr0 < 3.0, "{rot0} {tr0}");
    assert!(rot < 0.15 && tr < 5.0, "{rot} {tr}");
    assert!(tr < tr_l2, "Huber {tr} mm vs least squares {tr_l2} mm");
}

#[test]
fn board_never_seen_names_the_camera() {
    let (board, _, net, obs) = projected_network(3, 9, 4, 0.0);
    let without: Vec<Observation> = obs.into_iter().filter(|o| o.camera != 2).collect();
    let err = calibrate_extrinsics(&board, &net, &without, &lenient()).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    assert!(matches!(err, ExtrinsicsError::BoardNeverSeen { ref camera, .. } if camera == "cam2"));
    assert!(msg.contains("'cam2'") && msg.contains("capture"));
}

#[test]
fn disconnected_view_graph_names_the_cameras_and_what_to_capture() {
    let (board, _, net, obs) = projected_network(4, 12, 5, 0.0);
    // Keep only views shared within {cam0, cam1} and within {cam2, cam3}.
    let group = |c: usize| c / 2;
    let mut by_frame: std::collections::BTreeMap<usize, Vec<Observation>> = Default::default();
    for o in obs {
        by_frame.entry(o.frame).or_default().push(o);
    }
    let mut kept = Vec::new();
    for (_, v) in by_frame {
        let g = group(v[0].camera);
        kept.extend(v.into_iter().filter(|o| group(o.camera) == g));
    }
    let err = calibrate_extrinsics(&board, &net, &kept, &lenient()).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    match err {
        ExtrinsicsError::Disconnected { cameras, connected } => {
            assert_eq!(cameras, vec!["cam2".to_string(), "cam3".to_string()]);
            assert_eq!(connected, vec!["cam0".to_string(), "cam1".to_string()]);
        }
        other => panic!("expected Disconnected, got {other}"),
    }
    assert!(msg.contains("capture frames where the board is seen at once"));
}

#[test]
fn degenerate_views_are_rejected_with_the_reason() {
    let (board, _, net, mut obs) = projected_network(3, 9, 6, 0.0);
    // One view's corners squashed onto a line (an edge-on board).
    let o = &mut obs[0];
    let y0 = o.corners.corners_px[0].y;
    for p in &mut o.corners.corners_px {
        p.y = y0 + (p.y - y0) * 0.001;
    }
    let (cam, frame) = (o.camera, o.frame);
    let e = calibrate_extrinsics(&board, &net, &obs, &lenient()).unwrap();
    let r = e
        .rejected
        .iter()
        .find(|r| r.frame == frame && r.camera == net[cam].id)
        .expect("rejected");
    println!("{}: frame {}: {}", r.camera, r.frame, r.reason);
    assert!(r.reason.contains("on a line"), "{}", r.reason);
}

#[test]
fn too_few_images_says_how_many_more() {
    let board = sample_board();
    let mut paths: Vec<PathBuf> = sample_paths("left").into_iter().take(3).collect();
    // A photo without a board: listed, not fatal.
    let photo = std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/parse"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "jpg"))
        .unwrap();
    paths.push(photo.clone());
    let (dets, _, _) = match detect_in_images(&paths, &board) {
        Ok(x) => x,
        // Photos of another size are refused by name: then check that, and use the board images only.
        Err(IntrinsicsError::SizeMismatch { path, .. }) => {
            assert_eq!(path, photo);
            paths.pop();
            detect_in_images(&paths, &board).unwrap()
        }
        Err(e) => panic!("{e}"),
    };
    let opts = IntrinsicsOptions {
        board,
        model: LensModel::PlumbBob,
        min_images: 6,
    };
    let err = calibrate_intrinsics(&dets, 640, 480, &opts).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    assert!(matches!(err, IntrinsicsError::TooFewImages { found: 3, more: 3, .. }));
    assert!(msg.contains("take 3 more"));
}

/// A room corner: floor, two walls and a box, sampled on a grid with normals.
fn corner_scene() -> SurfaceCloud {
    let mut c = SurfaceCloud::default();
    let mut add = |p: Point3, n: Vector3| {
        c.points.push(p);
        c.normals.push(n);
    };
    for i in 0..40 {
        for j in 0..40 {
            let (a, b) = (i as f64 * 0.05, j as f64 * 0.05);
            add(Point3::new(a, b, 0.0), Vector3::z());
            add(Point3::new(a, 0.0, b), Vector3::y());
            add(Point3::new(0.0, a, b), Vector3::x());
        }
    }
    for i in 0..10 {
        for j in 0..10 {
            let (a, b) = (1.0 + i as f64 * 0.03, 1.0 + j as f64 * 0.03);
            add(Point3::new(a, b, 0.3), Vector3::z());
            add(Point3::new(a, 1.0, b - 0.7), -Vector3::y());
        }
    }
    c
}

#[test]
fn point_to_plane_icp_recovers_a_known_motion_and_flags_a_plane() {
    let target = corner_scene();
    let index = SurfaceIndex::new(&target);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..5 {
        let motion = Isometry3::new(
            Vector3::new(
                rng.random_range(-0.04..0.04),
                rng.random_range(-0.04..0.04),
                rng.random_range(-0.04..0.04),
            ),
            Vector3::new(
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
                rng.random_range(-0.03..0.03),
            ),
        );
        let source = target.transformed(&motion);
        let r = align_point_to_plane(&source, &target, &index, &IcpOptions::default()).unwrap();
        let err = r.target_from_source * motion;
        assert!(err.translation.vector.norm() < 1e-4 && err.rotation.angle() < 1e-4, "{err:?}");
        assert!(r.conditioning > 1e-3);
    }
    // The floor alone does not fix x, y and the yaw.
    let floor_idx: Vec<usize> = (0..target.len()).filter(|&i| target.normals[i].z > 0.9).collect();
    let floor = target.subset(&floor_idx);
    let fi = SurfaceIndex::new(&floor);
    let moved = Isometry3::translation(0.03, -0.02, 0.01);
    let r = align_point_to_plane(&floor.transformed(&moved), &floor, &fi, &IcpOptions::default()).unwrap();
    assert!(r.conditioning < DriftOptions::default().min_conditioning, "{}", r.conditioning);
    // Only the height is corrected; the free directions are left alone, not slid at random.
    let t = r.target_from_source.translation.vector;
    assert!((t.z + 0.01).abs() < 1e-6 && t.x.abs() < 1e-7 && t.y.abs() < 1e-7, "{t:?}");
}

/// Without a reference: the pairwise check under the true rig names nothing; under the
/// calibrated rig it names cam1 (pairs with cam1 misaligned, the others not).
fn pairwise_check_names_cam1(now: &Path) {
    let opts = RecordingDriftOptions::default();
    let truth = Rig::load(&now.join("ground_truth/rig.yaml")).unwrap();
    // Under the true rig nothing has moved.
    let rec_true = bodyfuse::recording::Recording::open(now).unwrap().with_rig(truth.clone()).unwrap();
    let (report, _) = recording_drift(&rec_true, &opts).unwrap();
    for p in &report.pairs {
        println!(
            "true rig: pair {}-{}: {} points, {:.1} mm / {:.2}°, residual {:.1} mm",
            p.a, p.b, p.overlap_points, p.misalignment_mm, p.rotation_deg, p.residual_mm
        );
    }
    assert!(report.moved.is_none(), "{:?}", report.moved);
    let rec = bodyfuse::recording::Recording::open(now).unwrap();
    let (report, _) = recording_drift(&rec, &opts).unwrap();
    for p in &report.pairs {
        println!(
            "pair {}-{}: {} points, {:.1} mm / {:.2}°, residual {:.1} mm, well posed {}",
            p.a, p.b, p.overlap_points, p.misalignment_mm, p.rotation_deg, p.residual_mm, p.well_posed
        );
    }
    let moved = report.moved.as_ref().expect("a moved camera");
    let t: &RgbdCamera = &truth.cameras[1];
    let err = pose_error(&t.world_from_color, &moved.world_from_color);
    println!(
        "moved: {} by {:.1} mm and {:.2}° (true: 30 mm, 1°), observable {} ({:.1e}); corrected pose vs true: {:.1} mm, {:.2}°",
        moved.id, moved.offset_mm, moved.rotation_deg, moved.observable, moved.observability.weakest, err.centre_mm, err.rotation_deg
    );
    assert_eq!(moved.id, "cam1");
    // Both pairs with the moved camera are over the tolerance, the third is within it.
    let tol = DriftOptions::default().tolerance_mm;
    for p in &report.pairs {
        let with_moved = p.a == "cam1" || p.b == "cam1";
        assert_eq!(p.misalignment_mm > tol, with_moved, "{}-{}: {} mm", p.a, p.b, p.misalignment_mm);
    }
    // The background the cameras share is mostly floor: the joint alignment may not fix the
    // move, but an offset it calls observable must be the true one.
    assert!(
        !moved.observable || (err.centre_mm < 5.0 && err.rotation_deg < 0.2),
        "confident but wrong: {err:?}"
    );
}

/// Centre distance and rotation between two poses of a camera.
#[derive(Debug)]
struct PoseError {
    centre_mm: f64,
    rotation_deg: f64,
}

fn pose_error(a: &Isometry3, b: &Isometry3) -> PoseError {
    PoseError {
        centre_mm: (a.translation.vector - b.translation.vector).norm() * 1000.0,
        rotation_deg: rotation_deg(&(a.inverse() * b)),
    }
}

/// The test scene of the drift check with cam1 moved by 3 cm and 1°, written to `now`, and the
/// same scene unmoved with other sensor noise (the calibration-time reference) to `reference`.
fn drift_recordings(now: &Path, reference: &Path, frames: usize) {
    let mut cfg = SimConfig::default();
    cfg.seed = 2;
    cfg.frames = frames;
    cfg.cameras.count = 3;
    cfg.cameras.distance_m = [2.0, 2.4];
    cfg.clutter.background_objects = 12;
    let drift = bodyfuse::sim::CameraDrift {
        camera: "cam1".into(),
        shift_m: 0.03,
        pan_deg: 1.0,
    };
    bodyfuse::sim::simulate_with_drift(&cfg, now, Some(&drift)).unwrap();
    cfg.noise_seed = Some(7);
    bodyfuse::sim::simulate(&cfg, reference).unwrap();
}

fn reference_check(now: &Path, rig: &Rig, reference: &Path) -> Vec<bodyfuse::calib::drift::MovedCamera> {
    let rec = bodyfuse::recording::Recording::open(now).unwrap().with_rig(rig.clone()).unwrap();
    let reference = bodyfuse::recording::Recording::open(reference).unwrap();
    let per_camera = reference_drift(&rec, &reference, &RecordingDriftOptions::default()).unwrap();
    per_camera
        .into_iter()
        .map(|m| m.expect("every camera aligns with its reference"))
        .collect()
}

/// Six frames (the per-pixel median background averages the depth noise down), three cameras
/// 2.0–2.4 m from the centre, twelve pieces of furniture, cam1 moved by 3 cm and 1°: one pair of
/// recordings for the pairwise check and the reference check (each takes tens of seconds).
#[test]
fn drift_check_names_the_moved_camera_and_a_reference_measures_the_move() {
    let (now, reference) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    drift_recordings(now.path(), reference.path(), 6);
    pairwise_check_names_cam1(now.path());
    let tol = DriftOptions::default().tolerance_mm;
    let calibrated = Rig::load(&now.path().join("rig.yaml")).unwrap();
    let truth = Rig::load(&now.path().join("ground_truth/rig.yaml")).unwrap();
    let cams = reference_check(now.path(), &calibrated, reference.path());
    for m in &cams {
        println!(
            "{}: misaligned {:.1} mm, moved {:.1} mm / {:.3}°, observability {:.1e}",
            m.id, m.misalignment_mm, m.offset_mm, m.rotation_deg, m.observability.weakest
        );
        assert!(m.observable, "{}: {:.1e}", m.id, m.observability.weakest);
        assert_eq!(m.misalignment_mm > tol, m.id == "cam1", "{}: {} mm", m.id, m.misalignment_mm);
    }
    // The offset of the camera centre and the rotation (simulated: 30 mm along its x, 1° pan).
    let cam1 = &cams[1];
    assert!((cam1.offset_mm - 30.0).abs() < 5.0, "{} mm", cam1.offset_mm);
    assert!((cam1.rotation_deg - 1.0).abs() < 0.2, "{}°", cam1.rotation_deg);
    let err = pose_error(&truth.cameras[1].world_from_color, &cam1.world_from_color);
    println!("corrected pose vs true: {err:?}");
    assert!(err.centre_mm < 5.0 && err.rotation_deg < 0.2, "{err:?}");
    // The refined rig: nothing moved against the reference, and every pair aligned.
    let mut refined = calibrated.clone();
    refined.cameras[1].world_from_color = cam1.world_from_color;
    for m in reference_check(now.path(), &refined, reference.path()) {
        assert!(m.misalignment_mm < tol, "refined, {}: {} mm", m.id, m.misalignment_mm);
    }
    let rec = bodyfuse::recording::Recording::open(now.path()).unwrap().with_rig(refined).unwrap();
    let (pairs, _) = recording_drift(&rec, &RecordingDriftOptions::default()).unwrap();
    for p in &pairs.pairs {
        println!("refined rig: pair {}-{}: {:.1} mm", p.a, p.b, p.misalignment_mm);
        assert!(p.misalignment_mm < tol, "{}-{}: {} mm", p.a, p.b, p.misalignment_mm);
    }
    assert!(pairs.moved.is_none(), "{:?}", pairs.moved);
    // Under the true rig nothing has moved.
    for m in reference_check(now.path(), &truth, reference.path()) {
        assert!(
            m.misalignment_mm < tol && m.offset_mm < 5.0,
            "true rig, {}: {} mm",
            m.id,
            m.offset_mm
        );
    }
}

#[test]
fn a_move_along_a_floor_alone_is_unobservable() {
    let opts = DriftOptions::default();
    let id = Isometry3::identity();
    // A slide with a pan, as a camera knocked sideways.
    let motion = Isometry3::new(Vector3::new(0.03, -0.02, 0.0), Vector3::new(0.0, 0.0, 1f64.to_radians()));
    let corner = corner_scene();
    let m = correct_camera(1, "b", &id, &[corner.clone(), corner.transformed(&motion)], &opts).unwrap();
    println!(
        "corner: observability {:.2e}, offset {:.2} mm",
        m.observability.weakest, m.offset_mm
    );
    assert!(m.observable, "{:.2e}", m.observability.weakest);
    let err = m.world_from_color * motion;
    assert!(err.translation.vector.norm() < 1e-4 && err.rotation.angle() < 1e-4, "{err:?}");
    let floor_idx: Vec<usize> = (0..corner.len())
        .filter(|&i| corner.normals[i].z > 0.9 && corner.points[i].z == 0.0)
        .collect();
    let floor = corner.subset(&floor_idx);
    let m = correct_camera(1, "b", &id, &[floor.clone(), floor.transformed(&motion)], &opts).unwrap();
    println!("floor: observability {:.2e}: {}", m.observability.weakest, m.weakest_motion());
    assert!(!m.observable, "{:.2e}", m.observability.weakest);
    // The unmeasured motion lies in the floor plane.
    assert!(m.observability.weakest_translation.z.abs() < 1e-3, "{:?}", m.observability);
}

#[test]
fn cli_parses_the_calibration_commands() {
    use clap::Parser;
    for args in [
        vec!["bodyfuse", "calib", "check", "rig.yaml"],
        vec!["bodyfuse", "calib", "check", "--recording", "rec", "--refine"],
        vec![
            "bodyfuse",
            "calib",
            "check",
            "--recording",
            "rec",
            "--reference",
            "ref",
            "--min-observability",
            "0.01",
        ],
        vec![
            "bodyfuse",
            "calib",
            "intrinsics",
            "--images",
            "a*.jpg",
            "--board",
            "9x6",
            "--square-m",
            "0.025",
            "--out",
            "cam.yaml",
        ],
        vec![
            "bodyfuse",
            "calib",
            "extrinsics",
            "--recording",
            "rec",
            "--board",
            "9x6",
            "--square-m",
            "0.1",
            "--world",
            "floor:3",
            "--out",
            "rig.yaml",
        ],
        vec!["bodyfuse", "simulate", "--out", "o", "--board", "9x6", "--board-poses", "4"],
        vec!["bodyfuse", "simulate", "--out", "o", "--drift-camera", "cam1", "--drift-cm", "3"],
    ] {
        bodyfuse::cli::Cli::try_parse_from(&args).unwrap_or_else(|e| panic!("{args:?}: {e}"));
    }
}

#[test]
fn cli_intrinsics_prints_and_writes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("left.yaml");
    let pattern = format!("{}/left0*.jpg", sample_dir().display());
    let cli = <bodyfuse::cli::Cli as clap::Parser>::try_parse_from([
        "bodyfuse",
        "calib",
        "intrinsics",
        "--images",
        &pattern,
        "--board",
        "9x6",
        "--square-m",
        "0.025",
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap();
    bodyfuse::cli::run(cli).unwrap();
    let (file, cam) = IntrinsicsFile::load(&out).unwrap();
    assert_eq!(file.camera.id, "left");
    assert_eq!(file.calibration.as_ref().unwrap().per_image.len(), 9);
    assert!(cam.color.fx > 400.0 && cam.color.fx < 700.0);
}

#[test]
fn rational_model_fits_eight_coefficients() {
    let board = sample_board();
    let (dets, w, h) = detect_in_images(&sample_paths("left"), &board).unwrap();
    let fit = |model| {
        calibrate_intrinsics(
            &dets,
            w,
            h,
            &IntrinsicsOptions {
                board,
                model,
                min_images: 6,
            },
        )
        .unwrap()
    };
    let plumb = fit(LensModel::PlumbBob);
    let rational = fit(LensModel::Rational);
    println!(
        "left: plumb-bob rms_px {:.4}, rational rms_px {:.4}",
        plumb.report.rms_px, rational.report.rms_px
    );
    assert_eq!(rational.report.model, "rational");
    assert!(rational.camera.dist[5..].iter().any(|d| *d != 0.0));
    assert!(rational.report.rms_px <= plumb.report.rms_px + 1e-3);
    let spec = bodyfuse::calib::IntrinsicsSpec::from_camera(&rational.camera);
    assert_eq!(spec.distortion.unwrap().coeffs.len(), 8);
}

#[test]
fn unknown_reference_camera_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, idir, _) = sample_recording(dir.path());
    let opts = NetworkOptions {
        board: sample_board(),
        intrinsics_dir: Some(idir.clone()),
        reference: Some("middle".into()),
        extrinsics: ExtrinsicsOptions::default(),
    };
    let msg = calibrate_network(&rec, &opts).unwrap_err().to_string();
    assert!(msg.contains("'middle'") && msg.contains("left"), "{msg}");
    // A camera folder without an intrinsics file is named with the file to write.
    std::fs::remove_file(idir.join("right.yaml")).unwrap();
    let opts = NetworkOptions { reference: None, ..opts };
    let msg = calibrate_network(&rec, &opts).unwrap_err().to_string();
    println!("{msg}");
    assert!(msg.contains("'right'") && msg.contains("right.yaml"), "{msg}");
}
