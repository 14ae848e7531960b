//! Simulator tests: analytic depth of known shapes (rays from OpenCV), label/depth agreement,
//! determinism, config validation, the depth error model, the written recording, and the
//! `simulate` command (a config file with flags over it, the occlusions scene against the
//! simple one).

use approx::assert_relative_eq;
use bodyfuse::body::{BodyModel, SmplxParams};
use bodyfuse::calib::{PinholeCamera, RgbdCamera};
use bodyfuse::geom::{Isometry3, Point2, Point3, Vector3};
use bodyfuse::sim::config::{SceneKind, SensorConfig};
use bodyfuse::sim::mesh::{grid, sphere, Material, Mesh};
use bodyfuse::sim::raster::{ray_table, RenderScene};
use bodyfuse::sim::scene::look_at;
use bodyfuse::sim::shade::Lighting;
use bodyfuse::sim::{self, render_view, CameraRays, SimConfig, Simulator, ViewSeeds};
use std::path::PathBuf;

fn noise_free(mut cfg: SimConfig) -> SimConfig {
    cfg.depth_noise.enabled = false;
    cfg.color_noise.sigma = 0.0;
    cfg.color_noise.vignetting = 0.0;
    cfg.cameras.min_depth_m = 0.1;
    cfg.cameras.max_depth_m = 20.0;
    cfg
}

/// A Kinect-like camera pair: distorted colour, distorted depth 5 cm to the side.
fn test_camera(world_from_color: Isometry3) -> RgbdCamera {
    let color = PinholeCamera::new(160, 120, 130.0, 130.0, 80.3, 59.6).with_distortion(&[0.06, -0.12, 0.0005, -0.0004, 0.03]);
    let depth = PinholeCamera::new(128, 106, 92.0, 92.0, 63.8, 53.1).with_distortion(&[0.09, -0.25, 0.0, 0.0, 0.09]);
    RgbdCamera {
        id: "t".into(),
        color,
        depth,
        color_from_depth: Isometry3::new(Vector3::new(-0.052, 0.003, 0.0), Vector3::new(0.004, -0.006, 0.002)),
        world_from_color,
        depth_units_per_m: 1000.0,
        registered: false,
    }
}

fn materials() -> Vec<Material> {
    vec![
        Material::solid([0.6, 0.6, 0.6]),
        Material::solid([0.8, 0.3, 0.2]),
        Material::solid([0.2, 0.3, 0.8]),
    ]
}

fn render(scene: &RenderScene, cam: &RgbdCamera, cfg: &SimConfig, ss: u32) -> sim::SimView {
    let rays = CameraRays::new(cam, ss);
    render_view(scene, cam, &rays, cfg, &Lighting::default(), ViewSeeds { color: 1, depth: 2 })
}

/// Undistorted rays (x/z, y/z) of every pixel of `cam`, row-major, from OpenCV's
/// `undistortPoints` (300 fixed-point iterations, no early stop): an analytic reference that
/// does not go through the crate's own lens model. Checked against the simulator's
/// [`ray_table`] to 1e-10.
fn opencv_rays(cam: &PinholeCamera) -> Vec<[f64; 2]> {
    use opencv::core::{Mat, Point2d, TermCriteria, TermCriteria_Type, Vector};
    let src: Vector<Point2d> = (0..cam.height)
        .flat_map(|v| (0..cam.width).map(move |u| Point2d::new(u as f64, v as f64)))
        .collect();
    let k = Mat::from_slice_2d(&[[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]]).unwrap();
    let dist: Vector<f64> = Vector::from_slice(&cam.dist);
    let mut dst: Vector<Point2d> = Vector::new();
    let criteria = TermCriteria::new(TermCriteria_Type::COUNT as i32, 300, 0.0).unwrap();
    opencv::calib3d::undistort_points_iter(&src, &mut dst, &k, &dist, &Mat::default(), &Mat::default(), criteria).unwrap();
    let rays: Vec<[f64; 2]> = dst.iter().map(|q| [q.x, q.y]).collect();
    for (i, (a, b)) in rays.iter().zip(ray_table(cam)).enumerate() {
        assert!(
            (a[0] - b[0]).abs() < 1e-10 && (a[1] - b[1]).abs() < 1e-10,
            "pixel {i}: OpenCV {a:?}, simulator {b:?}"
        );
    }
    rays
}

/// Ray-plane depth: plane {p : n·p = d} in the depth camera frame.
fn plane_depth(ray: [f64; 2], n: &Vector3, d: f64) -> f64 {
    d / n.dot(&Vector3::new(ray[0], ray[1], 1.0))
}

#[test]
fn plane_depth_matches_analytic_through_distorted_lens() {
    // A tilted 6 m × 5 m plane ~2 m in front of the camera, tessellated coarsely (0.5 m cells):
    // the depth must still be exact because depth comes from the ray-plane intersection.
    let origin = Point3::new(-3.0, 2.5, -2.5);
    let u = Vector3::new(6.0, 0.0, 0.0);
    let v = Vector3::new(0.0, -1.0, 5.0);
    let mut plane = grid(origin, u, v, 12, 10);
    plane.recompute_normals();
    let mut scene = RenderScene::new(materials());
    scene.add(&plane);
    let cam = test_camera(look_at(Point3::new(0.3, 0.0, 0.2), Point3::new(0.0, 2.0, 0.0)));
    let cfg = noise_free(SimConfig::default());
    let view = render(&scene, &cam, &cfg, 1);
    let depth_from_world = cam.world_from_depth().inverse();
    let n_world = u.cross(&v).normalize();
    let n = depth_from_world.rotation * n_world;
    let d = n.dot(&(depth_from_world * origin).coords);
    let rays = opencv_rays(&cam.depth);
    let mut checked = 0;
    for (i, &z) in view.depth.data.iter().enumerate() {
        let want = plane_depth(rays[i], &n, d);
        assert!(z > 0, "pixel {i}: plane fills the view but depth is missing");
        assert!(
            (z as f64 - want * 1000.0).abs() <= 0.51,
            "pixel {i}: depth {z} mm, analytic {:.2} mm",
            want * 1000.0
        );
        checked += 1;
    }
    assert_eq!(checked, 128 * 106);
}

#[test]
fn sphere_depth_matches_analytic() {
    let centre = Point3::new(0.1, -0.05, 1.6);
    let radius = 0.3;
    let mut scene = RenderScene::new(materials());
    scene.add(&sphere(radius, 96, 192).transformed(&Isometry3::translation(centre.x, centre.y, centre.z)));
    // Camera at the world origin looking down +z (optical frame = world frame for the depth camera).
    let mut cam = test_camera(Isometry3::identity());
    cam.color_from_depth = Isometry3::identity();
    let cfg = noise_free(SimConfig::default());
    let view = render(&scene, &cam, &cfg, 1);
    let rays = opencv_rays(&cam.depth);
    let (mut hits, mut inside) = (0, 0);
    for (i, &z) in view.depth.data.iter().enumerate() {
        let r = Vector3::new(rays[i][0], rays[i][1], 1.0);
        // |t r - c|² = R²  →  t = (r·c - sqrt((r·c)² - |r|²(|c|² - R²))) / |r|²
        let (rc, rr, cc) = (r.dot(&centre.coords), r.dot(&r), centre.coords.dot(&centre.coords));
        let disc = rc * rc - rr * (cc - radius * radius);
        // Only pixels clearly inside the silhouette (the tessellated rim is slightly inside the true one).
        let sin_from_rim = disc / (rc * rc);
        if sin_from_rim > 0.02 {
            inside += 1;
            let t = (rc - disc.sqrt()) / rr;
            assert!(z > 0, "pixel {i} inside the sphere has no depth");
            let err_mm = (z as f64 - t * 1000.0).abs();
            assert!(err_mm <= 1.5, "pixel {i}: depth {z} mm, analytic {:.2} mm", t * 1000.0);
            hits += 1;
        } else if disc < 0.0 {
            assert_eq!(z, 0, "pixel {i} misses the sphere but has depth");
        }
    }
    assert!(inside > 300, "the sphere covers {inside} pixels");
    assert_eq!(hits, inside);
}

/// Two labelled "person" spheres in front of a wall.
fn labelled_scene() -> (RenderScene, [(Point3, f64, u8, u16); 2], (Vector3, Point3)) {
    let mut scene = RenderScene::new(materials());
    let wall_o = Point3::new(-3.0, -3.0, 3.0);
    let mut wall = grid(wall_o, Vector3::new(6.0, 0.0, 0.0), Vector3::new(0.0, 6.0, 0.0), 12, 12);
    wall.recompute_normals();
    scene.add(&wall);
    let spheres = [
        (Point3::new(-0.25, 0.0, 1.8), 0.25, 1u8, 1u16),
        (Point3::new(0.2, 0.1, 1.5), 0.2, 2u8, 2u16),
    ];
    for (k, (c, r, part, inst)) in spheres.iter().enumerate() {
        let mut m: Mesh = sphere(*r, 48, 96)
            .transformed(&Isometry3::translation(c.x, c.y, c.z))
            .with_material(1 + k as u16);
        m.parts = vec![*part; m.positions.len()];
        m.instance = *inst;
        scene.add(&m);
    }
    (scene, spheres, (Vector3::new(0.0, 0.0, 1.0), wall_o))
}

#[test]
fn labels_and_depth_agree_pixel_by_pixel() {
    let (scene, spheres, (wall_n, wall_o)) = labelled_scene();
    let cam = test_camera(Isometry3::translation(0.05, 0.0, 0.0));
    let cfg = noise_free(SimConfig::default());
    let view = render(&scene, &cam, &cfg, 2);
    let rays = ray_table(&cam.depth);
    let world_from_depth = cam.world_from_depth();
    let w = view.depth.width as usize;
    let mut counts = [0usize; 3];
    for (i, &d) in view.depth.data.iter().enumerate() {
        let (u, v) = ((i % w) as u32, (i / w) as u32);
        let (part, inst) = (view.depth_parts.get(u, v), view.depth_instances.get(u, v));
        assert!(d > 0, "noise-free depth has a hole at ({u}, {v})");
        let z = d as f64 / 1000.0;
        let p = world_from_depth * Point3::new(rays[i][0] * z, rays[i][1] * z, z);
        if inst == 0 {
            assert_eq!(part, 0);
            // Background pixels lie on the wall (or on a sphere's silhouette rim: allow 2 cm).
            let on_wall = (p - wall_o).dot(&wall_n).abs() < 0.002;
            let on_rim = spheres.iter().any(|(c, r, _, _)| ((p - c).norm() - r).abs() < 0.02);
            assert!(on_wall || on_rim, "background pixel ({u}, {v}) at {p:?} is on nothing");
            counts[0] += 1;
        } else {
            let (c, r, want_part, _) = spheres[inst as usize - 1];
            assert_eq!(part, want_part, "pixel ({u}, {v}): instance {inst} with part {part}");
            let off = ((p - c).norm() - r).abs();
            assert!(
                off < 0.005,
                "pixel ({u}, {v}) labelled instance {inst} is {off:.4} m off its sphere"
            );
            counts[inst as usize] += 1;
        }
    }
    assert!(counts.iter().all(|c| *c > 200), "pixels per label: {counts:?}");
    // The colour camera's labels agree with the depth camera's where both see the same point.
    let color_from_depth = cam.color_from_depth;
    let (mut same, mut total) = (0usize, 0usize);
    for (i, &d) in view.depth.data.iter().enumerate() {
        let z = d as f64 / 1000.0;
        let p_depth = Point3::new(rays[i][0] * z, rays[i][1] * z, z);
        if let Ok(uv) = cam.color.project(&(color_from_depth * p_depth)) {
            let (cu, cv) = ((uv.x + 0.5).floor() as u32, (uv.y + 0.5).floor() as u32);
            let (u, v) = ((i % w) as u32, (i / w) as u32);
            total += 1;
            if view.instances.get(cu, cv) == view.depth_instances.get(u, v) && view.parts.get(cu, cv) == view.depth_parts.get(u, v) {
                same += 1;
            }
        }
    }
    assert!(total > 5000);
    let agree = same as f64 / total as f64;
    assert!(
        agree > 0.97,
        "colour and depth labels agree on {:.1} % of shared points",
        100.0 * agree
    );
}

#[test]
fn depth_noise_follows_the_model() {
    // A fronto-parallel wall at 2.5 m: the axial error's spread must match σ(z) of the config.
    let z0 = 2.5;
    let mut scene = RenderScene::new(vec![Material::solid([0.8, 0.8, 0.8])]);
    scene.add(&grid(
        Point3::new(-5.0, -5.0, z0),
        Vector3::new(10.0, 0.0, 0.0),
        Vector3::new(0.0, 10.0, 0.0),
        20,
        20,
    ));
    let mut cam = test_camera(Isometry3::identity());
    cam.color_from_depth = Isometry3::identity();
    cam.depth = PinholeCamera::new(128, 106, 92.0, 92.0, 63.5, 52.5);
    let mut cfg = SimConfig::default();
    cfg.depth_noise.random_dropout_prob = 0.0;
    let view = render(&scene, &cam, &cfg, 1);
    let errs: Vec<f64> = view
        .depth
        .data
        .iter()
        .filter(|d| **d > 0)
        .map(|d| *d as f64 / 1000.0 - z0)
        .collect();
    assert!(
        errs.len() > 128 * 100,
        "a bright wall at 2.5 m should return almost everywhere, got {}",
        errs.len()
    );
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let sd = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errs.len() as f64).sqrt();
    let want = sim::depth::axial_sigma_m(&cfg.depth_noise, z0, 0.0);
    assert!(mean.abs() < 0.001, "mean error {mean}");
    // Quantisation to 1 mm adds 1/12 mm² of variance.
    let want_q = (want * want + 1e-6 / 12.0).sqrt();
    assert_relative_eq!(sd, want_q, max_relative = 0.1);
    // A dark wall returns less.
    scene.materials[0] = Material::solid([0.02, 0.02, 0.02]);
    let dark = render(&scene, &cam, &cfg, 1);
    let returned = dark.depth.data.iter().filter(|d| **d > 0).count();
    assert!(returned < errs.len() / 2, "dark wall returned {returned} of {} pixels", errs.len());
}

#[test]
fn depth_edges_get_flying_pixels_and_dropouts() {
    let (scene, _, _) = labelled_scene();
    let cam = test_camera(Isometry3::identity());
    let clean = render(&scene, &cam, &noise_free(SimConfig::default()), 1);
    let mut cfg = SimConfig::default();
    cfg.depth_noise.random_dropout_prob = 0.0;
    let noisy = render(&scene, &cam, &cfg, 1);
    let w = clean.depth.width as usize;
    let h = clean.depth.height as usize;
    let (mut edges, mut dropped, mut flying) = (0, 0, 0);
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let i = v * w + u;
            let z = clean.depth.data[i] as f64;
            let jump = [i - 1, i + 1, i - w, i + w]
                .iter()
                .map(|&j| (clean.depth.data[j] as f64 - z).abs())
                .fold(0.0, f64::max);
            if jump > 0.1 * z {
                edges += 1;
                let n = noisy.depth.data[i] as f64;
                if n == 0.0 {
                    dropped += 1;
                } else if (n - z).abs() > 0.05 * z {
                    flying += 1;
                }
            }
        }
    }
    assert!(edges > 100, "{edges} edge pixels");
    let (fd, ff) = (dropped as f64 / edges as f64, flying as f64 / edges as f64);
    assert!(fd > 0.15 && fd < 0.5, "edge dropout fraction {fd}");
    assert!(ff > 0.1 && ff < 0.5, "flying pixel fraction {ff}");
}

#[test]
fn config_validation_names_the_field() {
    let mut cfg = SimConfig::default();
    cfg.cameras.count = 11;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("cameras.count"), "{e}");
    let mut cfg = SimConfig::default();
    cfg.people.clothing.torso_offset_m = [0.05, 0.01];
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("people.clothing.torso_offset_m"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.yaml");
    std::fs::write(&p, "cameras:\n  count: 3\n  colour: {}\n").unwrap();
    let e = SimConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("colour"), "unknown field must be named: {e}");
    std::fs::write(&p, "scene: crowd\npersons: 9\n").unwrap();
    let e = SimConfig::load(&p).unwrap_err().to_string();
    assert!(e.contains("persons"), "{e}");
    // The documented example config is valid and is the default.
    let example = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/sim.yaml");
    let loaded = SimConfig::load(&example).unwrap();
    assert_eq!(loaded, SimConfig::default());
}

#[test]
fn distortion_moves_pixels_like_the_camera_model() {
    // A small bright sphere far off-axis: its rendered centroid must sit where the distorted
    // projection of its centre says (within a pixel), not where the pinhole one would.
    let c = Point3::new(0.55, 0.4, 1.2);
    let mut scene = RenderScene::new(vec![Material::solid([0.1, 0.1, 0.1]), Material::solid([1.0, 1.0, 1.0])]);
    scene.add(&grid(
        Point3::new(-5.0, -5.0, 3.0),
        Vector3::new(10.0, 0.0, 0.0),
        Vector3::new(0.0, 10.0, 0.0),
        10,
        10,
    ));
    let mut s = sphere(0.02, 16, 32)
        .transformed(&Isometry3::translation(c.x, c.y, c.z))
        .with_material(1);
    s.instance = 1;
    s.parts = vec![1; s.positions.len()];
    scene.add(&s);
    let mut cam = test_camera(Isometry3::identity());
    cam.color = PinholeCamera::new(320, 240, 260.0, 260.0, 160.0, 120.0).with_distortion(&[0.25, -0.1, 0.0, 0.0, 0.0]);
    let cfg = noise_free(SimConfig::default());
    let view = render(&scene, &cam, &cfg, 1);
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0.0);
    for v in 0..view.instances.height {
        for u in 0..view.instances.width {
            if view.instances.get(u, v) == 1 {
                su += u as f64;
                sv += v as f64;
                n += 1.0;
            }
        }
    }
    assert!(n > 5.0);
    let want = cam.color.project(&c).unwrap();
    let pinhole = Point2::new(260.0 * c.x / c.z + 160.0, 260.0 * c.y / c.z + 120.0);
    let got = Point2::new(su / n, sv / n);
    assert!((got - want).norm() < 1.0, "centroid {got:?}, distorted projection {want:?}");
    assert!((pinhole - want).norm() > 5.0, "the test needs visible distortion");
}

fn anny() -> BodyModel {
    BodyModel::load_npz(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/anny/anny.npz")).unwrap()
}

/// A small, fast recording config: 2 people, 2 cameras, tiny images.
fn small_config(seed: u64) -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.seed = seed;
    cfg.scene = SceneKind::CrowdOcclusions;
    cfg.persons = Some(2);
    cfg.frames = 2;
    cfg.cameras.count = 2;
    cfg.cameras.color = SensorConfig {
        width: 160,
        height: 120,
        ..SensorConfig::default()
    };
    cfg.cameras.depth = SensorConfig {
        width: 128,
        height: 106,
        hfov_deg: 70.6,
        distortion: [0.09, -0.25, 0.0, 0.0, 0.09],
    };
    cfg.cameras.color_supersample = 1;
    cfg.clutter.occluders = 1;
    cfg
}

#[test]
fn same_seed_same_recording_other_seed_other_recording() {
    let model = anny();
    let a = Simulator::new(&small_config(5), model.clone()).unwrap().render_frame(1);
    let b = Simulator::new(&small_config(5), model.clone()).unwrap().render_frame(1);
    let c = Simulator::new(&small_config(6), model).unwrap().render_frame(1);
    for (va, vb) in a.views.iter().zip(&b.views) {
        assert_eq!(va.color, vb.color);
        assert_eq!(va.depth, vb.depth);
        assert_eq!(va.parts, vb.parts);
        assert_eq!(va.depth_instances, vb.depth_instances);
    }
    assert_eq!(a.points, b.points);
    assert_eq!(a.persons[0].vertices, b.persons[0].vertices);
    assert_ne!(a.views[0].color, c.views[0].color);
    assert_ne!(a.persons[0].params, c.persons[0].params);
}

#[test]
fn ground_truth_bodies_explain_the_depth_labels() {
    // Naked, exact bodies, no noise: every depth pixel labelled (person k, part p) back-projects
    // onto person k's ground-truth surface, near vertices of part p.
    let mut cfg = noise_free(small_config(11));
    cfg.people.clothing.enabled = false;
    cfg.people.girth_scale = [1.0, 1.0];
    cfg.cameras.depth = SensorConfig {
        width: 256,
        height: 212,
        hfov_deg: 70.6,
        distortion: [0.09, -0.25, 0.0, 0.0, 0.09],
    };
    let model = anny();
    let sim = Simulator::new(&cfg, model.clone()).unwrap();
    let frame = sim.render_frame(0);
    // The frame's parameters reproduce its vertices.
    for p in &frame.persons {
        let again = SmplxParams::from_body_params(&model, &p.params).to_body_params(&model).unwrap();
        let out = model.forward(&again);
        let err = out
            .vertices
            .iter()
            .zip(&p.vertices)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-6, "person {}: params reproduce the vertices to {err} m", p.id);
        let min_z = p.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
        assert!(min_z.abs() < 1e-6, "person {} floats {min_z} m above the floor", p.id);
    }
    let parts = model.vertex_parts();
    let mut labelled = 0;
    let mut near_part = 0;
    for (c, (cam, view)) in sim.rig.cameras.iter().zip(&frame.views).enumerate() {
        let rays = ray_table(&cam.depth);
        let pts = sim::measured_points(cam, c as u8, view, &rays, 1);
        for q in pts.iter().filter(|q| q.person != bodyfuse::cloud::NO_PERSON) {
            labelled += 1;
            let body = &frame.persons[q.person as usize];
            let p = q.point();
            let (mut best_any, mut best_part) = (f64::INFINITY, f64::INFINITY);
            for (v, part) in body.vertices.iter().zip(parts) {
                let d = (v - p).norm();
                best_any = best_any.min(d);
                if part.id() == q.part {
                    best_part = best_part.min(d);
                }
            }
            assert!(best_any < 0.03, "point {p:?} of person {} is {best_any} m from its body", q.person);
            if best_part < 0.03 {
                near_part += 1;
            }
        }
    }
    assert!(labelled > 500, "only {labelled} labelled depth pixels");
    let frac = near_part as f64 / labelled as f64;
    assert!(frac > 0.99, "only {:.2} % of labelled points are near their part", 100.0 * frac);
}

#[test]
fn clothing_is_rendered_outside_the_naked_body() {
    let mut cfg = noise_free(small_config(12));
    cfg.people.girth_scale = [1.0, 1.0];
    cfg.people.clothing.torso_offset_m = [0.03, 0.03];
    let sim = Simulator::new(&cfg, anny()).unwrap();
    let frame = sim.render_frame(0);
    let scene = sim.scene_at(0, &frame.persons);
    // The rendered torso surface sits ~3 cm outside the naked torso on average.
    let model = sim.model();
    let nv = model.num_vertices();
    let mut base = scene.positions.len() - 2 * nv;
    for p in &frame.persons {
        let mut sum = 0.0;
        let mut n = 0.0;
        for (k, part) in model.vertex_parts().iter().enumerate() {
            if *part == bodyfuse::parts::Part::Torso {
                sum += (scene.positions[base + k] - p.vertices[k]).norm();
                n += 1.0;
            }
        }
        let mean = sum / n;
        assert!(mean > 0.015 && mean < 0.045, "person {}: torso clothing offset {mean} m", p.id);
        base += nv;
    }
}

#[test]
fn simulated_recording_round_trips_through_the_reader() {
    let cfg = small_config(21);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let summary = sim::simulate(&cfg, &out).unwrap();
    assert_eq!((summary.frames, summary.cameras, summary.persons), (2, 2, 2));
    let rec = bodyfuse::recording::Recording::open(&out).unwrap();
    assert_eq!(rec.num_frames(), 2);
    let sim = Simulator::new(&cfg, anny()).unwrap();
    assert_eq!(rec.rig().cameras.len(), sim.rig.cameras.len());
    for (a, b) in rec.rig().cameras.iter().zip(&sim.rig.cameras) {
        assert_eq!(a.id, b.id);
        assert_relative_eq!(a.color.fx, b.color.fx, epsilon = 1e-9);
        assert_relative_eq!(a.depth.cx, b.depth.cx, epsilon = 1e-9);
        assert!(!a.registered);
        assert!((a.world_from_depth().translation.vector - b.world_from_depth().translation.vector).norm() < 1e-9);
    }
    assert!(rec.rig().world_frame.as_deref().unwrap_or("").contains("z up"));
    let frame = sim.render_frame(1);
    let set = rec.frame(1).unwrap();
    assert!(set.problems().is_empty(), "{:?}", set.problems());
    for (c, (view, v)) in set.views.iter().zip(&frame.views).enumerate() {
        assert_eq!(view.color.as_ref().unwrap(), &v.color, "camera {c} colour");
        assert_eq!(view.depth.as_ref().unwrap(), &v.depth, "camera {c} depth");
        assert_eq!(rec.gt_parts(c, 1).unwrap(), v.parts);
        assert_eq!(rec.gt_instances(c, 1).unwrap(), v.instances);
        assert_eq!(rec.gt_depth_parts(c, 1).unwrap(), v.depth_parts);
        assert_eq!(rec.gt_depth_instances(c, 1).unwrap(), v.depth_instances);
    }
    assert_eq!(rec.gt_points(1).unwrap(), frame.points);
    let bodies = rec.gt_bodies(1).unwrap();
    assert_eq!(bodies.persons.len(), 2);
    for (g, p) in bodies.persons.iter().zip(&frame.persons) {
        assert_eq!(g.model, "anny");
        assert_eq!(g.vertices.as_ref().unwrap(), &p.vertices);
        assert_eq!(g.joints.len(), p.joints.len());
        let betas = g.param_flat("betas").unwrap();
        assert_eq!(betas.len(), p.params.betas.len());
        for (a, b) in betas.iter().zip(&p.params.betas) {
            assert_relative_eq!(*a, *b, epsilon = 1e-12);
        }
    }
    assert!(rec.timestamps(0).is_some());
}

// ---------------------------------------------------------------- the `simulate` command

/// `bodyfuse simulate --config <cfg> <flags> --out <dir>/<name>`: the recording and stdout.
fn simulate_cli(dir: &std::path::Path, cfg: &std::path::Path, flags: &[&str], name: &str) -> (PathBuf, String) {
    let out = dir.join(name);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .current_dir(dir)
        .arg("simulate")
        .arg("--config")
        .arg(cfg)
        .args(flags)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "simulate {flags:?}: {}", String::from_utf8_lossy(&o.stderr));
    (out, String::from_utf8_lossy(&o.stdout).into_owned())
}

#[test]
fn simulate_follows_its_config_file_and_the_occlusions_scene_hides_the_person_behind_nearer_things() {
    // A config file (small images, two cameras, one frame, exact depth) and the same config
    // with `--scene occlusions --seed 5` given as flags over the file's `simple` / seed 9: the
    // same seed gives the same rig and the same person, and the occluders only hide the
    // person, each hidden pixel behind something nearer.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("sim.yaml");
    std::fs::write(
        &cfg,
        "seed: 9\nscene: simple\nframes: 1\ncameras:\n  count: 2\n  color_supersample: 1\n  color: { width: 160, height: 120, hfov_deg: 62.0 }\n  depth: { width: 128, height: 106, hfov_deg: 70.6 }\ndepth_noise:\n  enabled: false\n",
    )
    .unwrap();
    let (simple, said) = simulate_cli(dir.path(), &cfg, &["--seed", "5"], "simple");
    assert!(
        said.contains("scene simple, seed 5, 1 frame(s) x 2 camera(s), 1 person(s)"),
        "{said}"
    );
    let (occl, said) = simulate_cli(dir.path(), &cfg, &["--seed", "5", "--scene", "occlusions"], "occlusions");
    assert!(
        said.contains("scene occlusions, seed 5, 1 frame(s) x 2 camera(s), 1 person(s)"),
        "{said}"
    );
    let a = bodyfuse::recording::Recording::open(&simple).unwrap();
    let b = bodyfuse::recording::Recording::open(&occl).unwrap();
    assert_eq!((a.num_frames(), b.num_frames()), (1, 1));
    assert_eq!(a.rig().cameras.len(), 2);
    assert_eq!((a.rig().cameras[0].color.width, a.rig().cameras[0].depth.height), (160, 106));
    assert_eq!(a.rig().cameras, b.rig().cameras, "the same seed must place the same cameras");
    let (ga, gb) = (a.gt_bodies(0).unwrap(), b.gt_bodies(0).unwrap());
    assert_eq!(ga.persons.len(), 1);
    assert_eq!(
        ga.persons[0].vertices, gb.persons[0].vertices,
        "the same seed must pose the same person"
    );
    let (fa, fb) = (a.frame(0).unwrap(), b.frame(0).unwrap());
    let (mut seen, mut hidden, mut behind, mut appeared) = (0, 0, 0, 0);
    for c in 0..2 {
        let (ia, ib) = (a.gt_depth_instances(c, 0).unwrap(), b.gt_depth_instances(c, 0).unwrap());
        let (da, db) = (fa.views[c].depth.as_ref().unwrap(), fb.views[c].depth.as_ref().unwrap());
        for i in 0..ia.data.len() {
            match (ia.data[i] == 1, ib.data[i] == 1) {
                (true, true) => seen += 1,
                (true, false) => {
                    hidden += 1;
                    // Something at least 1 cm nearer than the person is in the way.
                    if db.data[i] != 0 && (db.data[i] as f64) < da.data[i] as f64 - 10.0 {
                        behind += 1;
                    }
                }
                (false, true) => appeared += 1,
                _ => {}
            }
        }
    }
    eprintln!("person depth pixels: {seen} seen in both, {hidden} hidden by occluders ({behind} behind nearer depth), {appeared} only with occluders");
    // Measured: 229 of 1017 person pixels hidden (22.5 %).
    assert!(
        hidden * 10 > seen + hidden,
        "occluders hid only {hidden} of {} person pixels",
        seen + hidden
    );
    assert_eq!(appeared, 0, "occluders cannot reveal the person");
    assert_eq!(behind, hidden, "a hidden person pixel with no nearer depth");
}
