//! Foundation tests: camera model and transforms (property tests, and lens distortion against
//! OpenCV run in the test), rig YAML validation, calibration importers, PLY, back-projection on
//! analytically rendered scenes, the recording reader and the Panoptic extract reader. All
//! inputs are written by the tests (or are the example files under `calib/`).

use bodyfuse::calib::{PinholeCamera, RgbdCamera, Rig};
use bodyfuse::geom::{isometry_from_rt, Isometry3, Matrix3, Point2, Point3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};

/// A camera at `eye` looking at `target` (world z up): `world_from_cam` of the optical frame.
fn look_at(eye: Point3, target: Point3) -> Isometry3 {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize(); // optical x = right
    let y = z.cross(&x); // optical y = down
    isometry_from_rt(&Matrix3::from_columns(&[x, y, z]), &eye.coords)
}

fn manifest(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn registered(id: &str, cam: PinholeCamera, world_from_color: Isometry3, units: f64) -> RgbdCamera {
    RgbdCamera {
        id: id.into(),
        depth: cam.clone(),
        color: cam,
        color_from_depth: Isometry3::identity(),
        world_from_color,
        depth_units_per_m: units,
        registered: true,
    }
}

fn separate(
    id: &str,
    color: PinholeCamera,
    depth: PinholeCamera,
    color_from_depth: Isometry3,
    world_from_color: Isometry3,
    units: f64,
) -> RgbdCamera {
    RgbdCamera {
        id: id.into(),
        color,
        depth,
        color_from_depth,
        world_from_color,
        depth_units_per_m: units,
        registered: false,
    }
}

mod geometry {
    use super::*;
    use bodyfuse::geom::{is_rotation, isometry_from_matrix4};
    use proptest::prelude::*;

    fn camera_strategy() -> impl Strategy<Value = PinholeCamera> {
        (
            200.0f64..1200.0,
            0.9f64..1.1,
            -0.3f64..0.2,
            -0.1f64..0.1,
            -0.002f64..0.002,
            -0.002f64..0.002,
            -0.02f64..0.02,
        )
            .prop_map(|(f, aspect, k1, k2, p1, p2, k3)| {
                PinholeCamera::new(640, 480, f, f * aspect, 319.5 + 10.0 * k1, 239.5 - 7.0 * k2).with_distortion(&[k1, k2, p1, p2, k3])
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// unproject(project(p), z) == p for points in the central field of view.
        #[test]
        fn project_unproject_round_trip(cam in camera_strategy(), xn in -0.45f64..0.45, yn in -0.35f64..0.35, z in 0.3f64..8.0) {
            let p = Point3::new(xn * z, yn * z, z);
            let uv = cam.project_unchecked(&p).unwrap();
            let q = cam.unproject(&uv, z);
            prop_assert!((q - p).norm() < 1e-7 * z, "p {p:?} -> uv {uv:?} -> {q:?}");
        }

        /// project(ray(uv)) == uv for pixels in the image.
        #[test]
        fn ray_project_round_trip(cam in camera_strategy(), a in -0.45f64..0.45, b in -0.35f64..0.35) {
            // Pixels within the field of view where the sampled distortion is invertible.
            let uv = Point2::new(cam.cx + cam.fx * a, cam.cy + cam.fy * b);
            let r = cam.ray(&uv);
            let back = cam.project_unchecked(&Point3::from(r * 2.0)).unwrap();
            prop_assert!((back - uv).norm() < 1e-6, "{uv:?} -> {back:?}");
        }

        /// Rig YAML transforms survive to_spec/validate, and 4x4 matrices convert both ways.
        #[test]
        fn transform_round_trips(ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0, t in prop::array::uniform3(-5.0f64..5.0),
                                 p in prop::array::uniform3(-3.0f64..3.0)) {
            let r = UnitQuaternion::from_scaled_axis(Vector3::new(ax, ay, az) * 0.5);
            let iso = Isometry3::from_parts(Vector3::new(t[0], t[1], t[2]).into(), r);
            let spec = bodyfuse::calib::PoseSpec::from_isometry(&iso);
            let back = spec.validate(Path::new("mem"), "c", "pose").unwrap();
            let pt = Point3::new(p[0], p[1], p[2]);
            prop_assert!((back * pt - iso * pt).norm() < 1e-9);
            prop_assert!(is_rotation(&spec.rotation_matrix()));
            let m = iso.to_homogeneous();
            let iso2 = isometry_from_matrix4(&m).unwrap();
            prop_assert!((iso2 * pt - iso * pt).norm() < 1e-9);
            prop_assert!((iso.inverse() * (iso * pt) - pt).norm() < 1e-9);
            // world_from_depth composes world_from_color · color_from_depth.
            let cam = separate("c", PinholeCamera::new(8, 8, 5.0, 5.0, 3.5, 3.5), PinholeCamera::new(8, 8, 5.0, 5.0, 3.5, 3.5), iso2, iso, 1000.0);
            let wd = cam.world_from_depth();
            prop_assert!((wd * pt - cam.world_from_color * (cam.color_from_depth * pt)).norm() < 1e-9);
        }
    }

    #[test]
    fn ray_table_matches_rays() {
        let cam = PinholeCamera::new(64, 48, 60.0, 61.0, 31.2, 24.7).with_distortion(&[-0.2, 0.05, 0.001, -0.001, 0.01]);
        let rgbd = registered("c", cam.clone(), Isometry3::identity(), 1000.0);
        let bp = bodyfuse::project::Backprojector::new(&rgbd);
        let table = cam.ray_table();
        for (i, t) in table.iter().enumerate() {
            let (u, v) = ((i % 64) as f64, (i / 64) as f64);
            let r = cam.ray(&Point2::new(u, v));
            assert!((t[0] as f64 - r.x).abs() < 1e-6 && (t[1] as f64 - r.y).abs() < 1e-6);
            assert_eq!(bp.ray(i).unwrap(), *t);
        }
        // Distortion moves off-centre rays (the table is not the pinhole one).
        let corner = cam.ray(&Point2::new(0.0, 0.0));
        assert!((corner.x - (0.0 - 31.2) / 60.0).abs() > 1e-3);
    }

    #[test]
    fn projection_rejects() {
        let cam = PinholeCamera::new(64, 48, 60.0, 60.0, 31.5, 23.5);
        assert_eq!(
            cam.project(&Point3::new(0.0, 0.0, -1.0)),
            Err(bodyfuse::calib::ProjectionReject::BehindCamera)
        );
        assert_eq!(
            cam.project(&Point3::new(10.0, 0.0, 1.0)),
            Err(bodyfuse::calib::ProjectionReject::OutsideImage)
        );
        assert!(cam.project(&Point3::new(0.0, 0.0, 1.0)).is_ok());
    }
}

/// Lens distortion against an independent implementation: OpenCV's `projectPoints` and
/// `undistortPoints` (the C++ library the crate links for image I/O), run inside the test on
/// the same intrinsics, and the back-projection ray table against cases derived by hand.
mod opencv_reference {
    use super::*;
    use bodyfuse::project::Backprojector;
    use opencv::core::{Mat, Point2d, Point3d, TermCriteria, TermCriteria_Type, Vector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn camera_matrix(cam: &PinholeCamera) -> Mat {
        Mat::from_slice_2d(&[[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]]).unwrap()
    }

    /// OpenCV's projection of points given in the camera's optical frame (rvec = tvec = 0).
    fn cv_project(cam: &PinholeCamera, coeffs: &[f64], points: &[Point3]) -> Vec<Point2> {
        let obj: Vector<Point3d> = points.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
        let zero: Vector<f64> = Vector::from_slice(&[0.0, 0.0, 0.0]);
        let dist: Vector<f64> = Vector::from_slice(coeffs);
        let mut img: Vector<Point2d> = Vector::new();
        opencv::calib3d::project_points_def(&obj, &zero, &zero, &camera_matrix(cam), &dist, &mut img).unwrap();
        img.iter().map(|q| Point2::new(q.x, q.y)).collect()
    }

    /// OpenCV's undistortion of pixels to normalised coordinates (x/z, y/z). OpenCV iterates a
    /// fixed point a set number of times (5 by default); 300 iterations (count only, no early
    /// stop) converge to double precision for the coefficients used here.
    fn cv_undistort(cam: &PinholeCamera, coeffs: &[f64], pixels: &[Point2]) -> Vec<Point2> {
        let src: Vector<Point2d> = pixels.iter().map(|q| Point2d::new(q.x, q.y)).collect();
        let dist: Vector<f64> = Vector::from_slice(coeffs);
        let mut dst: Vector<Point2d> = Vector::new();
        let criteria = TermCriteria::new(TermCriteria_Type::COUNT as i32, 300, 0.0).unwrap();
        opencv::calib3d::undistort_points_iter(
            &src,
            &mut dst,
            &camera_matrix(cam),
            &dist,
            &Mat::default(),
            &Mat::default(),
            criteria,
        )
        .unwrap();
        dst.iter().map(|q| Point2::new(q.x, q.y)).collect()
    }

    /// A random camera of one of three families, with its OpenCV coefficient vector:
    /// plumb bob with 4 or 5 coefficients (webcam/RealSense-like magnitudes), the 8-coefficient
    /// rational model with mild coefficients, and the rational model with Azure Kinect-like
    /// coefficients (large numerator and denominator terms that nearly cancel).
    fn random_camera(rng: &mut ChaCha8Rng, family: usize) -> (PinholeCamera, Vec<f64>) {
        let f = rng.random_range(300.0..1200.0);
        let fy = f * rng.random_range(0.95..1.05);
        let (cx, cy) = (319.5 + rng.random_range(-20.0..20.0), 239.5 + rng.random_range(-20.0..20.0));
        let p1 = rng.random_range(-0.003..0.003);
        let p2 = rng.random_range(-0.003..0.003);
        let coeffs = match family {
            0 => vec![rng.random_range(-0.3..0.2), rng.random_range(-0.1..0.1), p1, p2],
            1 => vec![
                rng.random_range(-0.3..0.2),
                rng.random_range(-0.1..0.1),
                p1,
                p2,
                rng.random_range(-0.05..0.05),
            ],
            2 => vec![
                rng.random_range(-0.3..0.2),
                rng.random_range(-0.1..0.1),
                p1,
                p2,
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.02..0.02),
            ],
            _ => vec![
                rng.random_range(0.4..0.6),
                rng.random_range(-2.8..-2.4),
                p1 * 0.2,
                p2 * 0.2,
                rng.random_range(1.4..1.7),
                rng.random_range(0.3..0.5),
                rng.random_range(-2.6..-2.2),
                rng.random_range(1.3..1.6),
            ],
        };
        (PinholeCamera::new(640, 480, f, fy, cx, cy).with_distortion(&coeffs), coeffs)
    }

    /// Projection and unprojection agree with OpenCV for 4-, 5- and 8-coefficient distortion:
    /// 80 random cameras x 200 random points each within a 53° x 44° field of view.
    /// Tolerances: pixels within 1e-8 px, normalised coordinates within 1e-10 of OpenCV's and of
    /// the truth (both are double precision; measured worst 3.7e-13 px and 1.2e-15). Swapping
    /// p1 and p2 on one side moves pixels by ~0.5 px.
    #[test]
    fn distortion_matches_opencv_project_and_undistort_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(2112);
        let (mut worst_px, mut worst_ray) = (0.0f64, 0.0f64);
        for k in 0..80 {
            let family = k % 4;
            let (cam, coeffs) = random_camera(&mut rng, family);
            let points: Vec<Point3> = (0..200)
                .map(|_| {
                    let z = rng.random_range(0.3..8.0);
                    Point3::new(rng.random_range(-0.5..0.5) * z, rng.random_range(-0.4..0.4) * z, z)
                })
                .collect();
            let cv_px = cv_project(&cam, &coeffs, &points);
            let cv_rays = cv_undistort(&cam, &coeffs, &cv_px);
            for ((p, uv_cv), ray_cv) in points.iter().zip(&cv_px).zip(&cv_rays) {
                let uv = cam.project_unchecked(p).unwrap();
                let d = (uv - uv_cv).norm();
                worst_px = worst_px.max(d);
                assert!(d < 1e-8, "family {family} {coeffs:?}: {p:?} -> {uv:?}, OpenCV {uv_cv:?}");
                let truth = Point2::new(p.x / p.z, p.y / p.z);
                assert!(
                    (ray_cv - truth).norm() < 1e-10,
                    "OpenCV's undistortion did not converge: {ray_cv:?} vs {truth:?} ({coeffs:?})"
                );
                let r = cam.ray(uv_cv);
                let d = (Point2::new(r.x, r.y) - ray_cv).norm();
                worst_ray = worst_ray.max(d);
                assert!(
                    d < 1e-10,
                    "family {family} {coeffs:?}: ray at {uv_cv:?} is {r:?}, OpenCV {ray_cv:?}"
                );
                let q = cam.unproject(uv_cv, p.z);
                assert!((q - p).norm() < 1e-9 * p.z, "{q:?} vs {p:?}");
            }
        }
        eprintln!("worst pixel difference {worst_px:.2e} px, worst ray difference {worst_ray:.2e}");
    }

    /// Every entry of the back-projection's ray table (f32) matches OpenCV's undistortion of
    /// that pixel, for an Azure Kinect-like rational camera and a plumb-bob one.
    #[test]
    fn backprojection_ray_table_matches_opencv() {
        for coeffs in [
            vec![0.52, -2.65, 0.0006, -0.0002, 1.55, 0.41, -2.48, 1.47],
            vec![-0.28, 0.09, 0.0012, -0.0007, -0.02],
        ] {
            let cam = PinholeCamera::new(64, 48, 52.0, 51.5, 31.8, 23.1).with_distortion(&coeffs);
            let rgbd = registered("c", cam.clone(), Isometry3::identity(), 1000.0);
            let bp = Backprojector::new(&rgbd);
            let pixels: Vec<Point2> = (0..48)
                .flat_map(|v| (0..64).map(move |u| Point2::new(u as f64, v as f64)))
                .collect();
            let cv = cv_undistort(&cam, &coeffs, &pixels);
            for (i, (uv, r_cv)) in pixels.iter().zip(&cv).enumerate() {
                let r = bp.ray(i).unwrap();
                // f32 storage: |x/z| < 1 here, so the rounding error is below 6e-8.
                assert!(
                    (r[0] as f64 - r_cv.x).abs() < 1e-7 && (r[1] as f64 - r_cv.y).abs() < 1e-7,
                    "{coeffs:?}: pixel {uv:?}: table {r:?}, OpenCV {r_cv:?}"
                );
            }
        }
    }

    /// Rays worked out by hand from OpenCV's distortion formulas for two cameras whose pixel
    /// grid was chosen so that a known ray lands exactly on a pixel centre.
    #[test]
    fn ray_table_matches_hand_derived_rays() {
        // Radial only, k1 = -0.2: the ray (x, y) = (0.2, 0.1) has r² = 0.05, radial factor
        // 1 + k1 r² = 0.99, so it is distorted to (0.198, 0.099) and lands on
        // u = 500 · 0.198 + 20 = 119, v = 500 · 0.099 + 10.5 = 60.
        // Tangential only, p1 = 0.01: (0.2, 0.1) is distorted to
        // x + 2 p1 x y = 0.2004, y + p1 (r² + 2 y²) = 0.1 + 0.01 · 0.07 = 0.1007, and lands on
        // u = 1000 · 0.2004 + 99.6 = 300, v = 1000 · 0.1007 + 49.3 = 150.
        // Rational, k1 = 0.5, k4 = 0.5: the radial factor is (1 + k1 r²) / (1 + k4 r²) = 1 for
        // every ray, so each pixel's ray is the pinhole one: ((u - cx) / fx, (v - cy) / fy).
        let cases = [
            (
                PinholeCamera::new(160, 120, 500.0, 500.0, 20.0, 10.5).with_distortion(&[-0.2]),
                (119, 60),
            ),
            (
                PinholeCamera::new(400, 200, 1000.0, 1000.0, 99.6, 49.3).with_distortion(&[0.0, 0.0, 0.01]),
                (300, 150),
            ),
        ];
        for (cam, (u, v)) in cases {
            let i = (v * cam.width + u) as usize;
            let table = cam.ray_table();
            let rgbd = registered("c", cam.clone(), Isometry3::identity(), 1000.0);
            let bp = Backprojector::new(&rgbd);
            for r in [table[i], bp.ray(i).unwrap()] {
                assert!(
                    (r[0] as f64 - 0.2).abs() < 1e-7 && (r[1] as f64 - 0.1).abs() < 1e-7,
                    "pixel ({u}, {v}) of {:?}: ray {r:?}, expected (0.2, 0.1)",
                    cam.dist
                );
            }
            // Back-projection at 2.5 m puts the point at 2.5 · (0.2, 0.1, 1).
            let mut depth = bodyfuse::image::Image::new(cam.width, cam.height, 1);
            depth.set(u, v, 2500);
            let b = bp.run(&depth, None, None, &bodyfuse::project::DepthLimits::default(), 0).unwrap();
            assert_eq!(b.points.len(), 1);
            let p = b.points[0].point();
            assert!((p - Point3::new(0.5, 0.25, 2.5)).norm() < 1e-6, "{p:?}");
        }
        let cam = PinholeCamera::new(40, 30, 35.0, 36.0, 19.2, 14.7).with_distortion(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.5]);
        let rgbd = registered("c", cam.clone(), Isometry3::identity(), 1000.0);
        let bp = Backprojector::new(&rgbd);
        for v in 0..30u32 {
            for u in 0..40u32 {
                let r = bp.ray((v * 40 + u) as usize).unwrap();
                let (x, y) = ((u as f64 - 19.2) / 35.0, (v as f64 - 14.7) / 36.0);
                assert!(
                    (r[0] as f64 - x).abs() < 1e-7 && (r[1] as f64 - y).abs() < 1e-7,
                    "({u}, {v}): {r:?}"
                );
            }
        }
    }
}

mod rig_yaml {
    use super::*;
    use bodyfuse::calib::CalibError;

    #[test]
    fn world_up_is_normalised_defaults_to_z_and_must_be_a_direction() {
        let base = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example_rig.yaml")).unwrap();
        let p = Path::new("rig.yaml");
        let body: String = base
            .lines()
            .filter(|l| !l.starts_with("world_up"))
            .map(|l| format!("{l}\n"))
            .collect();
        assert_eq!(Rig::from_yaml_str(&body, p).unwrap().world_up, [0.0, 0.0, 1.0]);
        let up = Rig::from_yaml_str(&format!("world_up: [0, -2, 0]\n{body}"), p).unwrap().world_up;
        assert_eq!(up, [0.0, -1.0, 0.0]);
        let e = Rig::from_yaml_str(&format!("world_up: [0, 0, 0]\n{body}"), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("world_up") && e.contains("rig.yaml"), "{e}");
    }

    const GOOD: &str = r#"
cameras:
  - id: a
    color: { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 }
    depth:
      intrinsics: { width: 512, height: 424, fx: 365.0, fy: 365.0, cx: 255.5, cy: 211.5, distortion: { model: plumb_bob, coeffs: [0.1, -0.2, 0.0, 0.0, 0.05] } }
      color_from_depth: { rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation: [0.052, 0, 0] }
    depth_units_per_m: 1000.0
    world_from_camera: { rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation: [0, 0, 0] }
  - id: b
    color: { width: 320, height: 240, fx: 260.0, fy: 260.0, cx: 159.5, cy: 119.5 }
    world_from_camera: { rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], translation: [1, 2, 3] }
"#;

    fn load(text: &str) -> Result<Rig, CalibError> {
        Rig::from_yaml_str(text, Path::new("test_rig.yaml"))
    }

    fn invalid_field(text: &str) -> (String, String, String) {
        match load(text) {
            Err(CalibError::Invalid {
                path,
                camera,
                field,
                message,
            }) => {
                assert_eq!(path, Path::new("test_rig.yaml"));
                (camera, field, message)
            }
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn good_rig_loads_and_round_trips() {
        let rig = load(GOOD).unwrap();
        assert_eq!(rig.cameras.len(), 2);
        let a = &rig.cameras[0];
        assert!(!a.registered);
        assert_eq!(a.depth.width, 512);
        assert!((a.color_from_depth.translation.vector.x - 0.052).abs() < 1e-12);
        assert!(rig.cameras[1].registered);
        assert_eq!(rig.cameras[1].depth_units_per_m, 1000.0);
        let again = load(&rig.to_yaml()).unwrap();
        assert_eq!(again.cameras.len(), 2);
        for (x, y) in rig.cameras.iter().zip(&again.cameras) {
            assert_eq!(x.id, y.id);
            assert_eq!(x.color, y.color);
            assert_eq!(x.depth, y.depth);
            let p = Point3::new(0.3, -0.2, 2.0);
            assert!((x.world_from_color * p - y.world_from_color * p).norm() < 1e-12);
            assert!((x.color_from_depth * p - y.color_from_depth * p).norm() < 1e-12);
        }
        let s = rig.summary();
        assert!(s.contains("2 camera(s)") && s.contains("52.0 mm from colour"), "{s}");
    }

    #[test]
    fn example_rig_loads() {
        let rig = Rig::load(&manifest("calib/example_rig.yaml")).unwrap();
        assert_eq!(rig.cameras.len(), 3);
        assert_eq!(rig.cameras.iter().filter(|c| !c.registered).count(), 1);
        assert!(rig.cameras.iter().any(|c| c.color.has_distortion()));
        // Every camera looks at the centre of the capture area.
        for c in &rig.cameras {
            let p = c.color_from_world() * Point3::new(0.0, 0.0, 1.2);
            assert!(p.z > 2.0, "{}: {p:?}", c.id);
            let uv = c.color.project(&p).unwrap();
            assert!(
                (uv.x - c.color.cx).abs() < 2.0 && (uv.y - c.color.cy).abs() < 2.0,
                "{}: {uv:?}",
                c.id
            );
        }
    }

    #[test]
    fn missing_field_is_an_error() {
        let text = GOOD.replace(", fx: 260.0", "");
        match load(&text) {
            Err(CalibError::Parse { path, message }) => {
                assert_eq!(path, Path::new("test_rig.yaml"));
                assert!(
                    message.contains("camera 'b'") && message.contains("color") && message.contains("fx"),
                    "{message}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn unknown_field_is_an_error() {
        let text = GOOD.replace("depth_units_per_m: 1000.0", "depth_units_per_m: 1000.0\n    colour_gain: 2");
        match load(&text) {
            Err(CalibError::Parse { message, .. }) => {
                assert!(message.contains("camera 'a'") && message.contains("colour_gain"), "{message}")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bad_rotation_is_an_error() {
        let text = GOOD.replace(
            "rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]",
            "rotation: [[0, 0, 1], [-1, 0, 0], [0, -1.05, 0]]",
        );
        let (camera, field, _) = invalid_field(&text);
        assert_eq!((camera.as_str(), field.as_str()), ("b", "world_from_camera.rotation"));
        // A reflection (det = -1) is not a rotation either.
        let text = GOOD.replace(
            "rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]",
            "rotation: [[0, 0, 1], [-1, 0, 0], [0, 1, 0]]",
        );
        assert_eq!(invalid_field(&text).1, "world_from_camera.rotation");
        let text = GOOD.replace(
            "color_from_depth: { rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]",
            "color_from_depth: { rotation: [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]",
        );
        let (camera, field, _) = invalid_field(&text);
        assert_eq!((camera.as_str(), field.as_str()), ("a", "depth.color_from_depth.rotation"));
    }

    #[test]
    fn negative_focal_is_an_error() {
        let (camera, field, _) = invalid_field(&GOOD.replace("fx: 260.0", "fx: -260.0"));
        assert_eq!((camera.as_str(), field.as_str()), ("b", "color.fx"));
        let (camera, field, _) = invalid_field(&GOOD.replace("fy: 365.0", "fy: 0.0"));
        assert_eq!((camera.as_str(), field.as_str()), ("a", "depth.intrinsics.fy"));
    }

    #[test]
    fn wrong_distortion_count_is_an_error() {
        let (camera, field, message) = invalid_field(&GOOD.replace("coeffs: [0.1, -0.2, 0.0, 0.0, 0.05]", "coeffs: [0.1, -0.2, 0.0]"));
        assert_eq!((camera.as_str(), field.as_str()), ("a", "depth.intrinsics.distortion.coeffs"));
        assert!(message.contains("got 3"), "{message}");
    }

    #[test]
    fn duplicate_id_is_an_error() {
        let (camera, field, _) = invalid_field(&GOOD.replace("id: b", "id: a"));
        assert_eq!((camera.as_str(), field.as_str()), ("a", "id"));
    }

    #[test]
    fn other_bad_values_are_errors() {
        assert_eq!(invalid_field(&GOOD.replace("width: 320", "width: 0")).1, "color.width/height");
        assert_eq!(
            invalid_field(&GOOD.replace("depth_units_per_m: 1000.0", "depth_units_per_m: -1.0")).1,
            "depth_units_per_m"
        );
        assert_eq!(invalid_field(&GOOD.replace("cx: 159.5", "cx: 900.0")).1, "color.cx");
        assert!(matches!(load("cameras: []"), Err(CalibError::Format { .. })));
        assert!(matches!(Rig::load(Path::new("/nonexistent/rig.yaml")), Err(CalibError::Io { .. })));
    }
}

mod import {
    use super::*;
    use bodyfuse::calib::import::{
        import_easymocap, import_openptrack, import_panoptic, parse_opencv_yaml, EasyMocapOptions, FsValue, ImportError,
    };
    use bodyfuse::geom::{rotation_from_axis_angle, Matrix4};

    fn field_of(e: ImportError) -> (PathBuf, String, String) {
        match e {
            ImportError::Field { path, camera, field, .. } => (path, camera, field),
            ImportError::Calib(bodyfuse::calib::CalibError::Invalid { path, camera, field, .. }) => (path, camera, field),
            other => panic!("expected a field error, got {other:?}"),
        }
    }

    fn mat(rows: usize, cols: usize, data: &[f64]) -> String {
        // Written the way OpenCV does: values over several lines.
        let vals: Vec<String> = data.iter().map(|v| format!("{v:.16e}")).collect();
        let mut lines = Vec::new();
        for chunk in vals.chunks(4) {
            lines.push(chunk.join(", "));
        }
        format!(
            "!!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
            lines.join(",\n       ")
        )
    }

    /// Writes intri.yml/extri.yml for two cameras; returns (dir, rotations, translations, Ks).
    fn write_easymocap(dir: &Path, rot2: Option<[f64; 9]>, with_size: bool) -> (Vec<Matrix3>, Vec<Vector3>) {
        write_easymocap_with(dir, rot2, with_size, 1100.0, &[-0.1, 0.02, 0.001, -0.002, 0.003])
    }

    fn write_easymocap_with(
        dir: &Path,
        rot2: Option<[f64; 9]>,
        with_size: bool,
        fx_a: f64,
        dist_a: &[f64],
    ) -> (Vec<Matrix3>, Vec<Vector3>) {
        let ks = [
            [fx_a, 0.0, 959.5, 0.0, 1101.0, 539.5, 0.0, 0.0, 1.0],
            [800.0, 0.0, 640.0, 0.0, 800.0, 360.0, 0.0, 0.0, 1.0],
        ];
        let mut intri = String::from("%YAML:1.0\n---\nnames:\n   - \"cam_a\"\n   - \"cam_b\"\n");
        intri += &format!("K_cam_a: {}", mat(3, 3, &ks[0]));
        intri += &format!("dist_cam_a: {}", mat(1, dist_a.len(), dist_a));
        intri += &format!("K_cam_b: {}", mat(3, 3, &ks[1]));
        intri += &format!("dist_cam_b: {}", mat(5, 1, &[0.0; 5]));
        if with_size {
            intri += "W_cam_a: 1920\nH_cam_a: 1080\nW_cam_b: 1280\nH_cam_b: 720\n";
        }
        std::fs::write(dir.join("intri.yml"), intri).unwrap();
        let rvec = Vector3::new(0.3, -1.2, 0.4);
        let r1 = rotation_from_axis_angle(&rvec);
        let r2 = rotation_from_axis_angle(&Vector3::new(-2.0, 0.1, 0.2));
        let t1 = Vector3::new(0.1, 1.2, 2.5);
        let t2 = Vector3::new(-0.4, 0.9, 3.1);
        let mut extri = String::from("%YAML:1.0\n---\nnames: [ \"cam_a\", \"cam_b\" ]\n");
        extri += &format!("R_cam_a: {}", mat(3, 1, rvec.as_slice()));
        extri += &format!("T_cam_a: {}", mat(3, 1, t1.as_slice()));
        let r2_rows = rot2.unwrap_or([
            r2[(0, 0)],
            r2[(0, 1)],
            r2[(0, 2)],
            r2[(1, 0)],
            r2[(1, 1)],
            r2[(1, 2)],
            r2[(2, 0)],
            r2[(2, 1)],
            r2[(2, 2)],
        ]);
        extri += &format!("Rot_cam_b: {}", mat(3, 3, &r2_rows));
        extri += &format!("T_cam_b: {}", mat(3, 1, t2.as_slice()));
        std::fs::write(dir.join("extri.yml"), extri).unwrap();
        (vec![r1, r2], vec![t1, t2])
    }

    #[test]
    fn opencv_yaml_parser() {
        let text = "%YAML:1.0\n---\n# comment\nnames:\n  - \"1\"\n  - '2'\nH_1: 1080\nK_1: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., 2.5e+00,\n       -3, .Nan ]\nnested:\n   a: 1\n";
        let fs = parse_opencv_yaml(text, Path::new("x.yml")).unwrap();
        assert_eq!(fs.get("names"), Some(&FsValue::List(vec!["1".into(), "2".into()])));
        assert_eq!(fs.get("H_1"), Some(&FsValue::Scalar("1080".into())));
        match fs.get("K_1") {
            Some(FsValue::Matrix { rows: 2, cols: 2, data }) => {
                assert_eq!(&data[..3], &[1.0, 2.5, -3.0]);
                assert!(data[3].is_nan());
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(fs.get("nested"), Some(&FsValue::Map));
        let bad = "K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   data: [ 1, 2 ]\n";
        match parse_opencv_yaml(bad, Path::new("x.yml")) {
            Err(ImportError::Syntax { line, message, .. }) => {
                assert_eq!(line, 1);
                assert!(message.contains("3x3"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            parse_opencv_yaml("K: !!opencv-matrix\n   rows: 1\n   cols: 1\n   data: [ 1\n", Path::new("x")),
            Err(ImportError::Syntax { .. })
        ));
    }

    #[test]
    fn easymocap_import() {
        let dir = tempfile::tempdir().unwrap();
        let (rs, ts) = write_easymocap(dir.path(), None, true);
        let rig = import_easymocap(
            &dir.path().join("intri.yml"),
            &dir.path().join("extri.yml"),
            &EasyMocapOptions::default(),
        )
        .unwrap();
        assert_eq!(rig.cameras.len(), 2);
        let a = &rig.cameras[0];
        assert_eq!((a.id.as_str(), a.color.width, a.color.height), ("cam_a", 1920, 1080));
        assert_eq!((a.color.fx, a.color.fy, a.color.cx, a.color.cy), (1100.0, 1101.0, 959.5, 539.5));
        assert_eq!(&a.color.dist[..5], &[-0.1, 0.02, 0.001, -0.002, 0.003]);
        assert!(a.registered && !rig.cameras[1].color.has_distortion());
        // p_cam = R p_world + T, for both the Rodrigues and the matrix form.
        let p = Point3::new(0.2, -0.3, 1.0);
        for (k, c) in rig.cameras.iter().enumerate() {
            let expect = rs[k] * p.coords + ts[k];
            assert!((c.color_from_world() * p - Point3::from(expect)).norm() < 1e-9, "camera {k}");
        }
        // The rig survives writing and reading.
        let out = dir.path().join("rig.yaml");
        rig.save(&out).unwrap();
        assert_eq!(Rig::load(&out).unwrap().cameras.len(), 2);
        // The shipped example imports too (image size given on the command line).
        let ex = manifest("calib/examples/easymocap");
        let ex_rig = import_easymocap(
            &ex.join("intri.yml"),
            &ex.join("extri.yml"),
            &EasyMocapOptions {
                image_size: Some((1920, 1080)),
                depth_units_per_m: 1000.0,
            },
        )
        .unwrap();
        assert_eq!(ex_rig.cameras.len(), 2);
        let c0 = ex_rig.cameras[0].color_centre_world();
        assert!((c0 - Point3::new(0.0, -2.5, 1.2)).norm() < 1e-9, "{c0:?}");
    }

    #[test]
    fn easymocap_errors() {
        let dir = tempfile::tempdir().unwrap();
        let (intri, extri) = (dir.path().join("intri.yml"), dir.path().join("extri.yml"));
        // Not a rotation.
        write_easymocap(dir.path(), Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.2]), true);
        let (path, camera, field) = field_of(import_easymocap(&intri, &extri, &EasyMocapOptions::default()).unwrap_err());
        assert_eq!((path, camera.as_str(), field.as_str()), (extri.clone(), "cam_b", "Rot_cam_b"));
        // No image size in the file and none given.
        write_easymocap(dir.path(), None, false);
        let (path, camera, field) = field_of(import_easymocap(&intri, &extri, &EasyMocapOptions::default()).unwrap_err());
        assert_eq!((path, camera.as_str(), field.as_str()), (intri.clone(), "cam_a", "W_cam_a/H_cam_a"));
        assert!(import_easymocap(
            &intri,
            &extri,
            &EasyMocapOptions {
                image_size: Some((1920, 1080)),
                depth_units_per_m: 1000.0
            }
        )
        .is_ok());
        // Missing T.
        let text = std::fs::read_to_string(&extri).unwrap().replace("T_cam_b:", "X_cam_b:");
        std::fs::write(&extri, text).unwrap();
        let opts = EasyMocapOptions {
            image_size: Some((1920, 1080)),
            depth_units_per_m: 1000.0,
        };
        let e = import_easymocap(&intri, &extri, &opts).unwrap_err();
        assert!(e.to_string().contains("cam_b"), "{e}");
        // Wrong distortion count, negative focal length.
        write_easymocap_with(dir.path(), None, true, 1100.0, &[0.1, 0.2, 0.3]);
        let (_, camera, field) = field_of(import_easymocap(&intri, &extri, &opts).unwrap_err());
        assert_eq!((camera.as_str(), field.as_str()), ("cam_a", "dist_cam_a"));
        write_easymocap_with(dir.path(), None, true, -1100.0, &[0.1, 0.2, 0.0, 0.0, 0.0]);
        let (_, camera, field) = field_of(import_easymocap(&intri, &extri, &opts).unwrap_err());
        assert_eq!((camera.as_str(), field.as_str()), ("cam_a", "K_cam_a.fx"));
    }

    fn rigid(axis: Vector3, t: Vector3) -> Matrix4 {
        isometry_from_rt(&rotation_from_axis_angle(&axis), &t).to_homogeneous()
    }

    fn rows(m: &Matrix4) -> serde_json::Value {
        serde_json::json!((0..4).map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>()).collect::<Vec<_>>())
    }

    /// A Panoptic kcalibration JSON for `n` sensors; returns (json, [(M_w2s, M_color, M_depth)]).
    pub fn panoptic_json(n: usize, color_wh: (u32, u32), depth_wh: (u32, u32)) -> (serde_json::Value, Vec<(Matrix4, Matrix4, Matrix4)>) {
        let mut sensors = Vec::new();
        let mut ms = Vec::new();
        for k in 0..n {
            let a = k as f64;
            let mw = rigid(
                Vector3::new(-1.7 + 0.1 * a, 0.2 * a, 0.3),
                Vector3::new(0.1 * a, 1.1, 2.5 - 0.2 * a),
            );
            let mc = rigid(Vector3::new(0.0, 0.01, 0.005), Vector3::new(-0.052, 0.001, 0.002));
            let md = rigid(Vector3::new(0.002, 0.0, -0.003), Vector3::new(0.0, 0.0, 0.001));
            let (cw, ch) = (color_wh.0 as f64, color_wh.1 as f64);
            let (dw, dh) = (depth_wh.0 as f64, depth_wh.1 as f64);
            sensors.push(serde_json::json!({
                "K_depth": [[0.72 * dw, 0.0, dw / 2.0 - 0.5], [0.0, 0.72 * dw, dh / 2.0 - 0.5], [0.0, 0.0, 1.0]],
                "distCoeffs_depth": [0.09, -0.27, 0.0004, -0.0002, 0.09, 0.5, 0.7, 0.9],
                "depth_width": depth_wh.0, "depth_height": depth_wh.1,
                "K_color": [[0.55 * cw, 0.0, cw / 2.0 - 0.5], [0.0, 0.55 * cw, ch / 2.0 - 0.5], [0.0, 0.0, 1.0]],
                "distCoeffs_color": [0.045, -0.045, 0.001, -0.0008, 0.006, 1.0, 2.0],
                "color_width": color_wh.0, "color_height": color_wh.1,
                "M_depth": rows(&md), "M_color": rows(&mc), "M_world2sensor": rows(&mw),
                "color_time_offset": 0, "depth_time_offset": 0,
            }));
            ms.push((mw, mc, md));
        }
        (serde_json::json!({ "calibDataSource": "test", "sensors": sensors }), ms)
    }

    #[test]
    fn panoptic_import() {
        let dir = tempfile::tempdir().unwrap();
        let (json, ms) = panoptic_json(3, (1920, 1080), (512, 424));
        let path = dir.path().join("kcalibration_test.json");
        std::fs::write(&path, serde_json::to_string_pretty(&json).unwrap()).unwrap();
        let rig = import_panoptic(&path).unwrap();
        assert_eq!(rig.cameras.len(), 3);
        assert_eq!(rig.world_up, [0.0, -1.0, 0.0], "Panoptic's world is y-down");
        // The up direction survives a save and load.
        let saved = dir.path().join("rig.yaml");
        rig.save(&saved).unwrap();
        assert_eq!(bodyfuse::calib::Rig::load(&saved).unwrap().world_up, [0.0, -1.0, 0.0]);
        let p = Point3::new(0.3, -0.1, 1.4);
        for (c, (mw, mc, md)) in rig.cameras.iter().zip(&ms) {
            assert!(!c.registered);
            assert_eq!(
                (c.depth.width, c.depth.height, c.color.width, c.color.height),
                (512, 424, 1920, 1080)
            );
            assert_eq!(c.depth_units_per_m, 1000.0);
            // Only the first five coefficients are distortion.
            assert_eq!(c.color.dist, [0.045, -0.045, 0.001, -0.0008, 0.006, 0.0, 0.0, 0.0]);
            assert_eq!(c.depth.dist[..5], [0.09, -0.27, 0.0004, -0.0002, 0.09]);
            let ph = p.to_homogeneous();
            let pc = mc.try_inverse().unwrap() * mw * ph;
            let pd = md.try_inverse().unwrap() * mw * ph;
            assert!((c.color_from_world() * p - Point3::from_homogeneous(pc).unwrap()).norm() < 1e-9);
            assert!((c.world_from_depth().inverse() * p - Point3::from_homogeneous(pd).unwrap()).norm() < 1e-9);
        }
        assert_eq!(rig.cameras[2].id, "kinect_02");
        // The shipped example imports.
        assert_eq!(
            import_panoptic(&manifest("calib/examples/panoptic/kcalibration_example.json"))
                .unwrap()
                .cameras
                .len(),
            2
        );
    }

    #[test]
    fn panoptic_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("kcalibration_bad.json");
        let (mut json, _) = panoptic_json(2, (64, 48), (32, 24));
        json["sensors"][1]["M_color"][0][0] = serde_json::json!(1.3);
        std::fs::write(&path, json.to_string()).unwrap();
        let (p, camera, field) = field_of(import_panoptic(&path).unwrap_err());
        assert_eq!((p, camera.as_str(), field.as_str()), (path.clone(), "kinect_01", "M_color"));
        let (mut json, _) = panoptic_json(2, (64, 48), (32, 24));
        json["sensors"][0].as_object_mut().unwrap().remove("K_depth");
        std::fs::write(&path, json.to_string()).unwrap();
        let (_, camera, field) = field_of(import_panoptic(&path).unwrap_err());
        assert_eq!((camera.as_str(), field.as_str()), ("kinect_00", "K_depth"));
        let (mut json, _) = panoptic_json(1, (64, 48), (32, 24));
        json["sensors"][0]["distCoeffs_color"] = serde_json::json!([0.1, 0.2]);
        std::fs::write(&path, json.to_string()).unwrap();
        assert_eq!(field_of(import_panoptic(&path).unwrap_err()).2, "distCoeffs_color");
        std::fs::write(&path, "{ \"sensors\": [ ").unwrap();
        assert!(matches!(import_panoptic(&path), Err(ImportError::Syntax { .. })));
    }

    #[test]
    fn openptrack_import() {
        let ex = manifest("calib/examples/openptrack");
        let rig = import_openptrack(&ex.join("camera_poses.yaml"), &ex.join("intrinsics"), 1000.0).unwrap();
        assert_eq!(rig.cameras.len(), 2);
        let head = rig.camera("kinect2_head").unwrap();
        assert_eq!((head.color.width, head.color.height, head.color.fx), (960, 540, 540.0));
        assert!(head.color.has_distortion());
        // Both look at the centre of the area from 2.5 m.
        for c in &rig.cameras {
            let p = c.color_from_world() * Point3::new(0.0, 0.0, 1.2);
            assert!((p - Point3::new(0.0, 0.0, 2.5)).norm() < 1e-9, "{}: {p:?}", c.id);
        }
        // A quaternion that is not unit is an error naming the camera.
        let dir = tempfile::tempdir().unwrap();
        let text = std::fs::read_to_string(ex.join("camera_poses.yaml"))
            .unwrap()
            .replace("w: 0.7071067811865476", "w: 0.9");
        let bad = dir.path().join("camera_poses.yaml");
        std::fs::write(&bad, text).unwrap();
        let (p, camera, field) = field_of(import_openptrack(&bad, &ex.join("intrinsics"), 1000.0).unwrap_err());
        assert_eq!(
            (p, camera.as_str(), field.as_str()),
            (bad.clone(), "kinect2_head", "poses.kinect2_head.rotation")
        );
        // Missing intrinsics file.
        let e = import_openptrack(&ex.join("camera_poses.yaml"), dir.path(), 1000.0).unwrap_err();
        assert!(matches!(e, ImportError::Io { .. }), "{e}");
    }

    /// `bodyfuse calib import --format openptrack` through the built binary.
    fn openptrack_cli(dir: &Path, extra: &[&std::ffi::OsStr]) -> std::process::Output {
        std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
            .current_dir(dir)
            .args(["calib", "import", "--format", "openptrack"])
            .args(extra)
            .output()
            .unwrap()
    }

    #[test]
    fn cli_openptrack_import_writes_a_rig_and_names_what_is_wrong() {
        let ex = manifest("calib/examples/openptrack");
        let dir = tempfile::tempdir().unwrap();
        let (poses, intrinsics) = (ex.join("camera_poses.yaml"), ex.join("intrinsics"));
        let out = openptrack_cli(
            dir.path(),
            &[
                "--input".as_ref(),
                poses.as_os_str(),
                "--intrinsics".as_ref(),
                intrinsics.as_os_str(),
                "--depth-units-per-m".as_ref(),
                "5000".as_ref(),
                "--out".as_ref(),
                "rig.yaml".as_ref(),
            ],
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.starts_with("wrote rig.yaml: 2 camera(s)"), "{stdout}");
        let rig = Rig::load(&dir.path().join("rig.yaml")).unwrap();
        assert_eq!(
            rig.cameras.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(),
            ["kinect2_head", "realsense_left"]
        );
        let head = rig.camera("kinect2_head").unwrap();
        // camera_info's K and D (plumb bob) as written by ROS.
        assert_eq!((head.color.width, head.color.height), (960, 540));
        assert_eq!(
            [head.color.fx, head.color.fy, head.color.cx, head.color.cy],
            [540.0, 540.0, 479.5, 269.5]
        );
        assert_eq!(head.color.dist, [0.02, -0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let left = rig.camera("realsense_left").unwrap();
        assert!(!left.color.has_distortion());
        for c in &rig.cameras {
            assert_eq!(c.depth_units_per_m, 5000.0, "{}", c.id);
            assert!(c.registered);
            // Both cameras (ROS quaternions x, y, z, w) sit 2.5 m from the area's centre at
            // 1.2 m height and look at it: the centre lands on the principal point.
            let uv = c.color.project(&(c.color_from_world() * Point3::new(0.0, 0.0, 1.2))).unwrap();
            assert!((uv - Point2::new(c.color.cx, c.color.cy)).norm() < 1e-6, "{}: {uv:?}", c.id);
        }
        // Errors: the missing flag, the missing camera_info file, a bad distortion model and
        // coefficient count, each named.
        let err = |extra: &[&std::ffi::OsStr]| {
            let o = openptrack_cli(dir.path(), extra);
            assert!(!o.status.success());
            String::from_utf8_lossy(&o.stderr).into_owned()
        };
        let e = err(&["--input".as_ref(), poses.as_os_str(), "--out".as_ref(), "x.yaml".as_ref()]);
        assert!(e.contains("--intrinsics"), "{e}");
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        let e = err(&[
            "--input".as_ref(),
            poses.as_os_str(),
            "--intrinsics".as_ref(),
            empty.as_os_str(),
            "--out".as_ref(),
            "x.yaml".as_ref(),
        ]);
        assert!(e.contains(empty.join("kinect2_head.yaml").to_str().unwrap()), "{e}");
        for (from, to, needle) in [
            (
                "distortion_model: plumb_bob",
                "distortion_model: equidistant",
                "'equidistant' is not supported",
            ),
            (
                "data: [0.02, -0.03, 0.0, 0.0, 0.0]",
                "data: [0.02, -0.03, 0.0, 0.0, 0.0, 0.1]",
                "got 6",
            ),
        ] {
            let bad = dir.path().join("bad");
            std::fs::create_dir_all(&bad).unwrap();
            for f in ["kinect2_head.yaml", "realsense_left.yaml"] {
                std::fs::copy(intrinsics.join(f), bad.join(f)).unwrap();
            }
            let text = std::fs::read_to_string(bad.join("kinect2_head.yaml")).unwrap();
            assert!(text.contains(from), "the example changed: {text}");
            std::fs::write(bad.join("kinect2_head.yaml"), text.replace(from, to)).unwrap();
            let e = err(&[
                "--input".as_ref(),
                poses.as_os_str(),
                "--intrinsics".as_ref(),
                bad.as_os_str(),
                "--out".as_ref(),
                "x.yaml".as_ref(),
            ]);
            assert!(e.contains(needle) && e.contains("kinect2_head"), "{to}: {e}");
        }
        assert!(!dir.path().join("x.yaml").exists(), "a failed import wrote a rig");
    }

    #[test]
    fn cli_import_and_check() {
        use clap::Parser;
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("rig.yaml");
        let input = manifest("calib/examples/panoptic/kcalibration_example.json");
        let cli = bodyfuse::cli::Cli::try_parse_from([
            "bodyfuse",
            "calib",
            "import",
            "--format",
            "panoptic",
            "--input",
            input.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .unwrap();
        bodyfuse::cli::run(cli).unwrap();
        assert_eq!(Rig::load(&out).unwrap().cameras.len(), 2);
        let ex = manifest("calib/examples/easymocap");
        let (intri, extri) = (ex.join("intri.yml"), ex.join("extri.yml"));
        let out2 = dir.path().join("rig2.yaml");
        let args = [
            "bodyfuse",
            "calib",
            "import",
            "--format",
            "easymocap",
            "--intri",
            intri.to_str().unwrap(),
            "--extri",
            extri.to_str().unwrap(),
            "--image-size",
            "1920x1080",
            "--out",
            out2.to_str().unwrap(),
        ];
        bodyfuse::cli::run(bodyfuse::cli::Cli::try_parse_from(args).unwrap()).unwrap();
        let check = bodyfuse::cli::Cli::try_parse_from(["bodyfuse", "calib", "check", out2.to_str().unwrap()]).unwrap();
        bodyfuse::cli::run(check).unwrap();
        // check fails on a bad file, naming camera and field.
        let text = std::fs::read_to_string(&out2).unwrap().replacen("fx: 1100.0", "fx: -1.0", 1);
        std::fs::write(&out2, text).unwrap();
        let check = bodyfuse::cli::Cli::try_parse_from(["bodyfuse", "calib", "check", out2.to_str().unwrap()]).unwrap();
        let e = bodyfuse::cli::run(check).unwrap_err().to_string();
        assert!(e.contains("'01'") && e.contains("color.fx"), "{e}");
    }
}

mod ply {
    use bodyfuse::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};

    #[test]
    fn binary_round_trip_and_ascii() {
        let points: Vec<LabelledPoint> = (0..500)
            .map(|i| LabelledPoint {
                p_world: [i as f32 * 0.01, -(i as f32) * 0.002, 1.5 + (i % 7) as f32],
                rgb: [(i % 256) as u8, (i * 3 % 256) as u8, 7],
                part: (i % 15) as u8,
                person: if i % 5 == 0 { NO_PERSON } else { (i % 3) as u16 },
                camera: (i % 3) as u8,
            })
            .collect();
        let cloud = LabelledCloud { points };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ply");
        cloud.write_ply(&p).unwrap();
        assert_eq!(LabelledCloud::read_ply(&p).unwrap(), cloud);
        let ascii = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar label\nend_header\n1 2 3 4\n-1 0.5 2 9\n";
        std::fs::write(&p, ascii).unwrap();
        let c = LabelledCloud::read_ply(&p).unwrap();
        assert_eq!(c.points[1].p_world, [-1.0, 0.5, 2.0]);
        assert_eq!((c.points[1].part, c.points[1].person), (9, NO_PERSON));
        std::fs::write(
            &p,
            "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        )
        .unwrap();
        assert!(LabelledCloud::read_ply(&p).is_err());
    }
}

/// Analytic scenes: ray casting of spheres and planes, rendering of depth and label images.
pub mod scene {
    use super::*;
    use bodyfuse::image::{DepthImage, Image, LabelImage, RgbImage};

    #[derive(Clone, Copy, Debug)]
    pub enum Shape {
        Sphere {
            centre: Point3,
            radius: f64,
        },
        /// Points with `normal · p = offset`.
        Plane {
            normal: Vector3,
            offset: f64,
        },
    }

    impl Shape {
        /// Smallest t > 0 with `origin + t · dir` on the shape.
        pub fn hit(&self, origin: &Point3, dir: &Vector3) -> Option<f64> {
            match *self {
                Shape::Sphere { centre, radius } => {
                    let oc = origin - centre;
                    let a = dir.norm_squared();
                    let b = oc.dot(dir);
                    let c = oc.norm_squared() - radius * radius;
                    let disc = b * b - a * c;
                    if disc < 0.0 {
                        return None;
                    }
                    let t = (-b - disc.sqrt()) / a;
                    (t > 1e-9).then_some(t)
                }
                Shape::Plane { normal, offset } => {
                    let den = normal.dot(dir);
                    if den.abs() < 1e-12 {
                        return None;
                    }
                    let t = (offset - normal.dot(&origin.coords)) / den;
                    (t > 1e-9).then_some(t)
                }
            }
        }
        pub fn distance(&self, p: &Point3) -> f64 {
            match *self {
                Shape::Sphere { centre, radius } => ((p - centre).norm() - radius).abs(),
                Shape::Plane { normal, offset } => (normal.dot(&p.coords) - offset).abs() / normal.norm(),
            }
        }
    }

    /// Nearest hit among shapes: (t, shape index).
    pub fn cast(shapes: &[Shape], origin: &Point3, dir: &Vector3) -> Option<(f64, usize)> {
        shapes
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.hit(origin, dir).map(|t| (t, i)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Depth image of the depth camera (ray cast per pixel through the undistorted ray), plus
    /// which shape each pixel saw (255 = none).
    pub fn render_depth(cam: &RgbdCamera, shapes: &[Shape]) -> (DepthImage, LabelImage) {
        let d = &cam.depth;
        let wfd = cam.world_from_depth();
        let mut depth = Image::new(d.width, d.height, 1);
        let mut which = Image::filled(d.width, d.height, 1, 255u8);
        let origin = Point3::from(wfd.translation.vector);
        for v in 0..d.height {
            for u in 0..d.width {
                let ray = d.ray(&Point2::new(u as f64, v as f64)); // z = 1 in the depth frame
                let dir = wfd.rotation * ray;
                if let Some((t, i)) = cast(shapes, &origin, &dir) {
                    let raw = (t * cam.depth_units_per_m).round();
                    if raw >= 1.0 && raw < 65535.0 {
                        depth.set(u, v, raw as u16);
                        which.set(u, v, i as u8);
                    }
                }
            }
        }
        (depth, which)
    }

    /// Colour-camera images: labels from `label_of(world point, shape index)`, colour = label·10.
    pub fn render_color(cam: &RgbdCamera, shapes: &[Shape], label_of: &dyn Fn(&Point3, usize) -> u8) -> (RgbImage, LabelImage) {
        let c = &cam.color;
        let origin = Point3::from(cam.world_from_color.translation.vector);
        let mut rgb = Image::new(c.width, c.height, 3);
        let mut labels = Image::new(c.width, c.height, 1);
        for v in 0..c.height {
            for u in 0..c.width {
                let dir = cam.world_from_color.rotation * c.ray(&Point2::new(u as f64, v as f64));
                if let Some((t, i)) = cast(shapes, &origin, &dir) {
                    let l = label_of(&(origin + dir * t), i);
                    labels.set(u, v, l);
                    rgb.pixel_mut(u, v).copy_from_slice(&[l.wrapping_mul(10), 100, 200]);
                }
            }
        }
        (rgb, labels)
    }
}

mod project {
    use super::scene::*;
    use super::*;
    use bodyfuse::cloud::{LabelledCloud, NO_PERSON};
    use bodyfuse::project::{backproject, backproject_with_pixels, Backprojector, DepthLimits, ProjectError};

    /// Three cameras with different intrinsics around a sphere; two with separate depth
    /// cameras offset from colour (one with distortion on both), one registered.
    fn sphere_rig() -> (Vec<RgbdCamera>, Point3, f64) {
        let centre = Point3::new(0.0, 0.0, 1.2);
        let c0 = separate(
            "kinect",
            PinholeCamera::new(240, 135, 132.0, 132.0, 119.5, 67.5).with_distortion(&[0.045, -0.05, 0.001, -0.0008, 0.006]),
            PinholeCamera::new(128, 106, 91.0, 91.5, 63.2, 52.9).with_distortion(&[0.09, -0.27, 0.0004, -0.0002, 0.09]),
            isometry_from_rt(
                &bodyfuse::geom::rotation_from_axis_angle(&Vector3::new(0.004, -0.01, 0.002)),
                &Vector3::new(0.052, 0.002, -0.001),
            ),
            look_at(Point3::new(2.0, -0.4, 1.6), centre),
            10000.0,
        );
        let c1 = registered(
            "realsense",
            PinholeCamera::new(160, 120, 150.0, 150.0, 79.5, 59.5),
            look_at(Point3::new(-1.5, -1.4, 1.0), centre),
            10000.0,
        );
        let c2 = separate(
            "azure",
            PinholeCamera::new(200, 150, 180.0, 181.0, 100.3, 74.6),
            PinholeCamera::new(100, 100, 110.0, 110.0, 49.5, 49.5).with_distortion(&[-0.1, 0.01, 0.0, 0.0, 0.0]),
            isometry_from_rt(
                &bodyfuse::geom::rotation_from_axis_angle(&Vector3::new(-0.1, 0.0, 0.0)),
                &Vector3::new(-0.032, 0.004, 0.0),
            ),
            look_at(Point3::new(-0.3, 2.2, 2.0), centre),
            10000.0,
        );
        (vec![c0, c1, c2], centre, 0.35)
    }

    fn octant(p: &Point3, c: &Point3) -> u8 {
        1 + (p.x > c.x) as u8 + 2 * (p.y > c.y) as u8 + 4 * (p.z > c.z) as u8
    }

    /// The issue's acceptance test: a sphere seen by three cameras lands on the sphere within
    /// 1 mm after back-projection and fusion; colours/labels come from the right place.
    #[test]
    fn three_cameras_on_a_sphere_within_1mm() {
        let (cams, centre, radius) = sphere_rig();
        let shapes = [Shape::Sphere { centre, radius }];
        let limits = DepthLimits {
            min_depth_m: 0.3,
            max_depth_m: 6.0,
        };
        let mut fused = LabelledCloud::default();
        for (k, cam) in cams.iter().enumerate() {
            let (depth, which) = render_depth(cam, &shapes);
            let (rgb, labels) = render_color(cam, &shapes, &|p, _| octant(p, &centre));
            let hits = which.data.iter().filter(|w| **w != 255).count();
            assert!(hits > 500, "camera {k} sees the sphere in {hits} pixels");
            let b = Backprojector::new(cam)
                .run(&depth, Some(&rgb), Some(&labels), &limits, k as u8)
                .unwrap();
            assert_eq!(b.points.len(), hits, "camera {k}: one point per valid depth pixel");
            let mut visible = 0;
            let mut checked = 0;
            for (i, p) in b.points.iter().enumerate() {
                assert_eq!(p.camera, k as u8);
                assert_eq!(p.person, NO_PERSON);
                assert_eq!(which.data[b.depth_pixels[i] as usize], 0);
                if b.color_visible[i] {
                    visible += 1;
                    let q = p.point();
                    // Away from octant boundaries (a colour pixel spans 1-2 cm here) and where the
                    // surface faces the colour camera, the label is the one at the point.
                    let margin = (q - centre).abs().min();
                    let facing = (q - centre).normalize().dot(&(cam.color_centre_world() - q).normalize());
                    if margin > 0.03 && facing > 0.5 {
                        checked += 1;
                        assert_eq!(p.part, octant(&q, &centre), "camera {k}, point {q:?}");
                        assert_eq!(p.rgb, [p.part * 10, 100, 200]);
                    }
                }
            }
            // Almost all sphere points are visible from the colour camera (it is 3-5 cm from the depth camera).
            assert!(visible as f64 > 0.95 * hits as f64, "camera {k}: {visible} of {hits} visible");
            assert!(checked > hits / 4, "camera {k}: {checked} checked");
            fused.points.extend(b.points);
        }
        assert!(fused.len() > 3000);
        let worst = fused.points.iter().map(|p| shapes[0].distance(&p.point())).fold(0.0f64, f64::max);
        assert!(worst < 1e-3, "worst distance to the sphere {:.3} mm", worst * 1e3);
        // The three views together cover the sphere from all sides around the vertical axis.
        let mut sectors = [false; 8];
        for p in &fused.points {
            let d = p.point() - centre;
            sectors[(((d.y.atan2(d.x) + std::f64::consts::PI) / (std::f64::consts::PI / 4.0)) as usize).min(7)] = true;
        }
        assert!(sectors.iter().filter(|s| **s).count() >= 7, "{sectors:?}");
    }

    /// Points of a wall hidden from the colour camera by a sphere get no colour or label.
    #[test]
    fn occluded_points_get_no_label() {
        let world_from_color = look_at(Point3::new(0.0, -2.0, 1.0), Point3::new(0.0, 0.0, 1.0));
        // Depth camera 40 cm to the colour camera's right: it sees wall behind the sphere that colour cannot.
        let cam = separate(
            "wide",
            PinholeCamera::new(160, 120, 120.0, 120.0, 79.5, 59.5),
            PinholeCamera::new(160, 120, 118.0, 118.0, 80.5, 58.5),
            isometry_from_rt(&Matrix3::identity(), &Vector3::new(0.4, 0.0, 0.0)),
            world_from_color,
            10000.0,
        );
        let sphere = Shape::Sphere {
            centre: Point3::new(0.0, -0.8, 1.0),
            radius: 0.25,
        };
        let wall = Shape::Plane {
            normal: Vector3::y(),
            offset: 1.0,
        };
        let shapes = [sphere, wall];
        let (depth, which) = render_depth(&cam, &shapes);
        let (rgb, labels) = render_color(&cam, &shapes, &|_, i| i as u8 + 1);
        let b = Backprojector::new(&cam)
            .run(&depth, Some(&rgb), Some(&labels), &DepthLimits::default(), 0)
            .unwrap();
        let c_centre = cam.color_centre_world();
        let (s_centre, s_radius) = (Point3::new(0.0, -0.8, 1.0), 0.25);
        let (mut hidden, mut hidden_labelled, mut vis, mut vis_labelled, mut wrong) = (0, 0, 0, 0, 0);
        for (i, p) in b.points.iter().enumerate() {
            let q = p.point();
            let seen_by = which.data[b.depth_pixels[i] as usize];
            if cam.color.project(&(cam.color_from_world() * q)).is_err() {
                assert!(!b.color_visible[i]);
                continue;
            }
            // Ground truth from the colour camera, leaving out a 2-pixel band around silhouettes.
            let to_cam = c_centre - q;
            let clear_visible;
            let clear_hidden;
            if seen_by == 1 {
                // Wall point: hidden when the line of sight passes through the sphere.
                let d = to_cam.normalize();
                let off = (s_centre - q) - d * (s_centre - q).dot(&d);
                clear_hidden = off.norm() < s_radius - 0.02;
                clear_visible = off.norm() > s_radius + 0.02;
            } else {
                // Sphere point: visible when it faces the colour camera. (Self-occlusion just
                // past the limb is within the occlusion tolerance, so only clear cases count.)
                let n = (q - s_centre).normalize();
                let c = n.dot(&to_cam.normalize());
                clear_visible = c > 0.15;
                clear_hidden = c < -0.5;
            }
            if clear_visible {
                vis += 1;
                if b.color_visible[i] {
                    vis_labelled += 1;
                    if p.part != seen_by + 1 {
                        wrong += 1;
                    }
                }
            }
            if clear_hidden {
                hidden += 1;
                if b.color_visible[i] || p.part != 0 || p.rgb != [0, 0, 0] {
                    hidden_labelled += 1;
                }
            }
        }
        assert!(hidden > 200, "the scene must have occluded wall points ({hidden})");
        assert_eq!(hidden_labelled, 0, "{hidden_labelled} of {hidden} hidden points got a label");
        assert!(
            vis_labelled as f64 > 0.95 * vis as f64,
            "{vis_labelled} of {vis} visible points labelled"
        );
        assert_eq!(wrong, 0, "{wrong} wrong labels of {vis_labelled}");
    }

    #[test]
    fn registered_camera_limits_and_pixels() {
        let cam = registered(
            "r",
            PinholeCamera::new(40, 30, 35.0, 35.0, 19.5, 14.5).with_distortion(&[-0.2, 0.04, 0.0, 0.0, 0.0]),
            Isometry3::identity(),
            1000.0,
        );
        let mut depth = bodyfuse::image::Image::new(40, 30, 1);
        let mut labels = bodyfuse::image::Image::new(40, 30, 1);
        for v in 0..30 {
            for u in 0..40 {
                depth.set(u, v, 500 + 100 * u as u16); // 0.5 m .. 4.4 m
                labels.set(u, v, (u % 15) as u8);
            }
        }
        depth.set(3, 3, 0);
        let limits = DepthLimits {
            min_depth_m: 1.0,
            max_depth_m: 3.0,
        };
        let (pts, pix) = backproject_with_pixels(&cam, &depth, None, Some(&labels), &limits, 2).unwrap();
        // u = 5..=25 pass the limits: 21 columns x 30 rows.
        assert_eq!(pts.len(), 21 * 30);
        for (p, &i) in pts.iter().zip(&pix) {
            let (u, v) = (i % 40, i / 40);
            assert!((5..=25).contains(&u));
            assert_eq!(p.part, (u % 15) as u8);
            assert_eq!(p.camera, 2);
            let z = (500 + 100 * u) as f64 / 1000.0;
            let expect = cam.depth.unproject(&Point2::new(u as f64, v as f64), z);
            assert!((p.point() - expect).norm() < 1e-5);
        }
        // The plain contract function gives the same points.
        assert_eq!(backproject(&cam, &depth, None, Some(&labels), &limits, 2).unwrap(), pts);
        // Wrong image sizes are errors naming the camera.
        let small = bodyfuse::image::Image::new(20, 30, 1);
        assert!(
            matches!(backproject(&cam, &small, None, None, &limits, 0), Err(ProjectError::DepthSize { ref camera, .. }) if camera == "r")
        );
        let rgb_small = bodyfuse::image::Image::new(20, 30, 3);
        assert!(matches!(
            backproject(&cam, &depth, Some(&rgb_small), None, &limits, 0),
            Err(ProjectError::ColorSize { .. })
        ));
        let bad = DepthLimits {
            min_depth_m: 3.0,
            max_depth_m: 1.0,
        };
        assert!(matches!(
            backproject(&cam, &depth, None, None, &bad, 0),
            Err(ProjectError::Limits { .. })
        ));
    }
}

mod recording {
    use super::*;
    use bodyfuse::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
    use bodyfuse::cv;
    use bodyfuse::image::Image;
    use bodyfuse::recording::{Recording, RecordingError, SyncMode};

    fn small_rig() -> Rig {
        let c0 = registered(
            "cam0",
            PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5),
            look_at(Point3::new(0.0, -2.0, 1.0), Point3::new(0.0, 0.0, 1.0)),
            1000.0,
        );
        let c1 = separate(
            "cam1",
            PinholeCamera::new(48, 36, 40.0, 40.0, 23.5, 17.5),
            PinholeCamera::new(32, 24, 28.0, 28.0, 15.5, 11.5),
            isometry_from_rt(&Matrix3::identity(), &Vector3::new(0.05, 0.0, 0.0)),
            look_at(Point3::new(2.0, 0.0, 1.0), Point3::new(0.0, 0.0, 1.0)),
            1000.0,
        );
        Rig {
            world_frame: None,
            world_up: [0.0, 0.0, 1.0],
            cameras: vec![c0, c1],
        }
    }

    /// Writes a 3-frame recording; camera 1's colour frame 1 is missing, camera 0's depth frame 2 is 8-bit.
    fn write_recording(root: &Path) -> Rig {
        let rig = small_rig();
        rig.save(&root.join("rig.yaml")).unwrap();
        std::fs::write(root.join("recording.yaml"), "frames: 3\nfps: 30.0\nnote: test\n").unwrap();
        for (k, c) in rig.cameras.iter().enumerate() {
            let d = root.join(&c.id);
            for sub in ["color", "depth", "masks"] {
                std::fs::create_dir_all(d.join(sub)).unwrap();
            }
            let mut ts = String::new();
            for f in 0..3usize {
                let mut rgb = Image::new(c.color.width, c.color.height, 3);
                rgb.pixel_mut(1, 1).copy_from_slice(&[f as u8 * 50, k as u8 * 100, 7]);
                if !(k == 1 && f == 1) {
                    let ext = if k == 1 { "jpg" } else { "png" };
                    cv::write_rgb(&d.join("color").join(format!("{f:06}.{ext}")), &rgb).unwrap();
                }
                let depth = Image::filled(c.depth.width, c.depth.height, 1, 1000u16 + f as u16);
                if k == 0 && f == 2 {
                    cv::write_labels(
                        &d.join("depth").join(format!("{f:06}.png")),
                        &Image::new(c.depth.width, c.depth.height, 1),
                    )
                    .unwrap();
                } else {
                    cv::write_depth(&d.join("depth").join(format!("{f:06}.png")), &depth).unwrap();
                }
                if k == 0 {
                    cv::write_labels(
                        &d.join("masks").join(format!("{f:06}.png")),
                        &Image::filled(c.color.width, c.color.height, 1, 2u8),
                    )
                    .unwrap();
                }
                ts += &format!("{f} {:.3}\n", 10.0 + f as f64 / 30.0 + k as f64 * 0.004);
            }
            std::fs::write(d.join("timestamps.txt"), ts).unwrap();
        }
        // Ground truth for frame 0.
        let gt = root.join("ground_truth");
        for c in &rig.cameras {
            for kind in ["parts", "instances"] {
                std::fs::create_dir_all(gt.join(&c.id).join(kind)).unwrap();
                cv::write_labels(
                    &gt.join(&c.id).join(kind).join("000000.png"),
                    &Image::filled(c.color.width, c.color.height, 1, 1u8),
                )
                .unwrap();
            }
        }
        std::fs::create_dir_all(gt.join("frames")).unwrap();
        let cloud = LabelledCloud {
            points: vec![LabelledPoint {
                p_world: [0.1, 0.2, 1.0],
                rgb: [1, 2, 3],
                part: 2,
                person: 0,
                camera: 1,
            }],
        };
        cloud.write_ply(&gt.join("frames/000000_points.ply")).unwrap();
        std::fs::write(
            gt.join("frames/000000.json"),
            r#"{"frame":0,"timestamp_s":10.0,"persons":[{"id":0,"model":"anny","params":{"betas":[0.1,0.2],"body_pose":[[0,0,0.5],[0,0.1,0]]},"joints":[[0,0,1],[0,0,1.5]],"pose_kind":"walk"}]}"#,
        )
        .unwrap();
        let mut npz = ndarray_npy::NpzWriter::new(std::fs::File::create(gt.join("frames/000000_bodies.npz")).unwrap());
        npz.add_array("vertices_0", &ndarray::arr2(&[[0.0, 0.0, 1.0], [0.0, 0.1, 1.2], [0.1, 0.0, 1.1]]))
            .unwrap();
        npz.add_array("joints_0", &ndarray::arr2(&[[0.0f64, 0.0, 1.0], [0.0, 0.0, 1.5]]))
            .unwrap();
        npz.finish().unwrap();
        rig
    }

    #[test]
    fn frames_missing_images_and_ground_truth() {
        let dir = tempfile::tempdir().unwrap();
        write_recording(dir.path());
        let rec = Recording::open(dir.path()).unwrap();
        assert_eq!((rec.num_frames(), rec.num_cameras()), (3, 2));
        assert_eq!(rec.info().fps, Some(30.0));
        assert!(!rec.is_panoptic());

        let f0 = rec.frame(0).unwrap();
        assert!(f0.views.iter().all(|v| v.is_complete()), "{:?}", f0.problems());
        assert_eq!(f0.views[0].color.as_ref().unwrap().pixel(1, 1), &[0, 0, 7]);
        assert_eq!(f0.views[1].depth.as_ref().unwrap().get(3, 3), 1000);
        assert_eq!(f0.views[0].masks.as_ref().unwrap().get(0, 0), 2);
        assert!(f0.views[1].masks.is_none());
        assert_eq!(f0.timestamp_s, Some(10.0));

        // Frame 1: camera 1's colour is missing; everything else is read.
        let f1 = rec.frame(1).unwrap();
        assert!(f1.views[0].is_complete());
        assert!(f1.views[1].depth.is_ok());
        match &f1.views[1].color {
            Err(RecordingError::Image { camera, frame, source }) => {
                assert_eq!((camera.as_str(), *frame), ("cam1", 1));
                assert!(source.to_string().contains("000001.png"), "{source}");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(f1.problems().len(), 1);
        // Frame 2: camera 0's depth is 8-bit: reported as the wrong type.
        let f2 = rec.frame(2).unwrap();
        assert!(
            matches!(&f2.views[0].depth, Err(RecordingError::Image { camera, frame: 2, source: cv::ImageError::WrongType { .. } }) if camera == "cam0")
        );
        assert!(f2.views[0].color.is_ok() && f2.views[1].is_complete());
        assert!(matches!(
            rec.frame(3),
            Err(RecordingError::FrameOutOfRange { frame: 3, num_frames: 3 })
        ));

        // Timestamp synchronisation: camera 1 runs 4 ms late.
        let s = rec
            .frame_synced(
                2,
                SyncMode::Timestamp {
                    reference_camera: 0,
                    tolerance_s: 0.010,
                },
            )
            .unwrap();
        assert_eq!(s.views[1].frame_index, 2);
        assert!(s.views[1].depth.is_ok());
        let s = rec
            .frame_synced(
                2,
                SyncMode::Timestamp {
                    reference_camera: 0,
                    tolerance_s: 0.001,
                },
            )
            .unwrap();
        assert!(matches!(&s.views[1].depth, Err(RecordingError::NoFrameNearTime { camera, .. }) if camera == "cam1"));
        assert!(s.views[0].color.is_ok());

        // Ground truth.
        assert!(rec.has_ground_truth());
        assert_eq!(rec.gt_parts(1, 0).unwrap().get(0, 0), 1);
        assert_eq!(rec.gt_instances(0, 0).unwrap().width, 32);
        assert!(matches!(rec.gt_parts(0, 1), Err(RecordingError::Image { frame: 1, .. })));
        let pts = rec.gt_points(0).unwrap();
        assert_eq!((pts.len(), pts.points[0].part, pts.points[0].person), (1, 2, 0));
        assert_ne!(pts.points[0].person, NO_PERSON);
        let bodies = rec.gt_bodies(0).unwrap();
        assert_eq!(bodies.persons.len(), 1);
        let p = &bodies.persons[0];
        assert_eq!(p.model, "anny");
        assert_eq!(
            (bodies.timestamp_s, p.extra.get("pose_kind").and_then(|v| v.as_str())),
            (Some(10.0), Some("walk"))
        );
        assert_eq!(p.param_flat("body_pose").unwrap(), vec![0.0, 0.0, 0.5, 0.0, 0.1, 0.0]);
        assert_eq!(p.joints.len(), 2);
        assert_eq!(p.vertices.as_ref().unwrap().len(), 3);
        assert_eq!(p.npz_joints.as_ref().unwrap()[1], Point3::new(0.0, 0.0, 1.5));
        assert!(matches!(rec.gt_bodies(1), Err(RecordingError::NoGroundTruth { .. })));
    }

    #[test]
    fn frame_count_from_files_and_bad_metadata() {
        let dir = tempfile::tempdir().unwrap();
        write_recording(dir.path());
        std::fs::remove_file(dir.path().join("recording.yaml")).unwrap();
        assert_eq!(Recording::open(dir.path()).unwrap().num_frames(), 3);
        std::fs::write(dir.path().join("recording.yaml"), "frames: 3\nspeed: 2\n").unwrap();
        assert!(matches!(Recording::open(dir.path()), Err(RecordingError::Info { .. })));
        std::fs::remove_file(dir.path().join("recording.yaml")).unwrap();
        std::fs::write(dir.path().join("cam0/timestamps.txt"), "0 1.0\n1 x\n").unwrap();
        assert!(matches!(
            Recording::open(dir.path()),
            Err(RecordingError::Timestamps { line: 2, .. })
        ));
        let empty = tempfile::tempdir().unwrap();
        assert!(matches!(Recording::open(empty.path()), Err(RecordingError::NotARecording { .. })));
    }

    /// A tiny synthetic Panoptic Kinoptic extract: calibration + one frame of two sensors.
    #[test]
    fn panoptic_extract() {
        let dir = tempfile::tempdir().unwrap();
        let (json, _) = super::import::panoptic_json(2, (96, 54), (64, 53));
        std::fs::write(dir.path().join("kcalibration_160906_test.json"), json.to_string()).unwrap();
        for k in 0..2usize {
            let mut rgb = Image::new(96, 54, 3);
            rgb.pixel_mut(0, 0).copy_from_slice(&[k as u8 + 1, 0, 0]);
            cv::write_rgb(&dir.path().join(format!("color_{k:05}.png")), &rgb).unwrap();
            if k == 0 {
                cv::write_depth(&dir.path().join(format!("depth_{k:05}.png")), &Image::filled(64, 53, 1, 2000u16)).unwrap();
            }
        }
        let rec = Recording::open(dir.path()).unwrap();
        assert!(rec.is_panoptic());
        assert_eq!((rec.num_frames(), rec.num_cameras()), (1, 2));
        let f = rec.frame(0).unwrap();
        assert!(f.views[0].is_complete());
        assert_eq!(f.views[1].color.as_ref().unwrap().pixel(0, 0), &[2, 0, 0]);
        assert!(matches!(&f.views[1].depth, Err(RecordingError::Image { camera, frame: 0, .. }) if camera == "kinect_01"));
        // The depth of sensor 0 back-projects through the imported calibration: 2 m along each ray.
        let cam = &rec.rig().cameras[0];
        let depth = f.views[0].depth.as_ref().unwrap();
        let pts = bodyfuse::project::backproject(cam, depth, f.views[0].color.as_ref().ok(), None, &Default::default(), 0).unwrap();
        assert_eq!(pts.len(), 64 * 53);
        let p_depth = cam.world_from_depth().inverse() * pts[0].point();
        assert!((p_depth.z - 2.0).abs() < 1e-5, "{p_depth:?}");
        // 1-based sensor files are found too.
        std::fs::rename(dir.path().join("color_00001.png"), dir.path().join("color_00002.png")).unwrap();
        std::fs::rename(dir.path().join("color_00000.png"), dir.path().join("color_00001.png")).unwrap();
        std::fs::rename(dir.path().join("depth_00000.png"), dir.path().join("depth_00001.png")).unwrap();
        let f = Recording::open(dir.path()).unwrap().frame(0).unwrap();
        assert!(f.views[0].is_complete());
        assert_eq!(f.views[1].color.as_ref().unwrap().pixel(0, 0), &[2, 0, 0]);
    }
}
