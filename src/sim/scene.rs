//! The static world and the camera network: room, clutter, an articulated robot arm, and
//! camera placement. World frame: floor plane z = 0, z up, origin at the scene centre, metres.

use super::config::{CameraConfig, SensorConfig, SimConfig};
use super::mesh::{capsule, cuboid, cylinder, grid, sphere, Material, Mesh, Pattern};
use crate::calib::{PinholeCamera, RgbdCamera, Rig};
use crate::geom::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// The text written to `rig.yaml` `world_frame`.
pub const WORLD_FRAME: &str = "bodyfuse sim: floor plane z = 0, z up, origin at the scene centre, metres";

/// A colour camera looking from `eye` at `target` with the world's z up: returns `world_from_cam`
/// for an OpenCV optical frame (x right, y down, z forward).
pub fn look_at(eye: Point3, target: Point3) -> Isometry3 {
    let z = (target - eye).normalize();
    let up = Vector3::z();
    let mut x = z.cross(&up);
    if x.norm() < 1e-6 {
        x = Vector3::x();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(nalgebra::Translation3::from(eye.coords), UnitQuaternion::from_rotation_matrix(&r))
}

fn sensor_camera(s: &SensorConfig, rng: &mut ChaCha8Rng) -> PinholeCamera {
    let fx = (s.width as f64 / 2.0) / (s.hfov_deg.to_radians() / 2.0).tan();
    let f = fx * rng.random_range(0.98..1.02);
    let cx = (s.width as f64 - 1.0) / 2.0 + rng.random_range(-4.0..4.0);
    let cy = (s.height as f64 - 1.0) / 2.0 + rng.random_range(-4.0..4.0);
    let d: Vec<f64> = s.distortion.iter().map(|c| c * rng.random_range(0.9..1.1)).collect();
    PinholeCamera::new(s.width, s.height, f, f * rng.random_range(0.998..1.002), cx, cy).with_distortion(&d)
}

/// Places `cfg.count` RGB-D cameras evenly around the scene centre.
pub fn sample_rig(cfg: &CameraConfig, rng: &mut ChaCha8Rng) -> Rig {
    let phase = rng.random_range(0.0..2.0 * PI);
    let cameras = (0..cfg.count)
        .map(|i| {
            let az = phase + 2.0 * PI * i as f64 / cfg.count as f64 + rng.random_range(-1.0..1.0) * cfg.azimuth_jitter_deg.to_radians();
            let dist = rng.random_range(cfg.distance_m[0]..=cfg.distance_m[1]);
            let height = rng.random_range(cfg.height_m[0]..=cfg.height_m[1]);
            let eye = Point3::new(dist * az.cos(), dist * az.sin(), height);
            let j = cfg.look_at_jitter_m;
            let target = Point3::new(
                rng.random_range(-j..=j),
                rng.random_range(-j..=j),
                cfg.look_at_height_m + rng.random_range(-j..=j),
            );
            let world_from_color = look_at(eye, target);
            let color = sensor_camera(&cfg.color, rng);
            let depth = sensor_camera(&cfg.depth, rng);
            let [rx, ry, rz] = cfg.depth_rotation_deg.map(|d| d.to_radians() * rng.random_range(0.5..1.0));
            let color_from_depth = Isometry3::from_parts(
                nalgebra::Translation3::new(cfg.depth_offset_m[0], cfg.depth_offset_m[1], cfg.depth_offset_m[2]),
                UnitQuaternion::from_euler_angles(rx, ry, rz),
            );
            RgbdCamera {
                id: format!("cam{i}"),
                color,
                depth,
                color_from_depth,
                world_from_color,
                depth_units_per_m: cfg.depth_units_per_m,
                registered: false,
            }
        })
        .collect();
    Rig {
        world_frame: Some(WORLD_FRAME.to_string()),
        world_up: [0.0, 0.0, 1.0],
        cameras,
    }
}

/// Materials of the room and clutter (indices are stable: see the constants).
pub mod mat {
    pub const FLOOR: u16 = 0;
    pub const WALL: u16 = 1;
    pub const CARDBOARD: u16 = 2;
    pub const WOOD: u16 = 3;
    pub const METAL: u16 = 4;
    pub const PLASTIC_BLUE: u16 = 5;
    pub const PLASTIC_GREEN: u16 = 6;
    pub const ROBOT_ORANGE: u16 = 7;
    pub const ROBOT_GREY: u16 = 8;
    pub const DARK: u16 = 9;
    pub const WALL_ACCENT: u16 = 10;
    pub const COUNT: usize = 11;
}

/// The materials behind [`mat`].
pub fn static_materials() -> Vec<Material> {
    vec![
        Material::solid([0.55, 0.47, 0.38]).with_pattern([0.45, 0.38, 0.30], Pattern::Checker { size_m: 0.5 }),
        Material::solid([0.82, 0.80, 0.74]).with_pattern([0.76, 0.74, 0.69], Pattern::Noise { scale_m: 0.4 }),
        Material::solid([0.66, 0.50, 0.33]).with_pattern([0.58, 0.43, 0.28], Pattern::Noise { scale_m: 0.05 }),
        Material::solid([0.50, 0.33, 0.20]).with_pattern(
            [0.42, 0.27, 0.16],
            Pattern::Stripes {
                period_m: 0.03,
                axis: [1.0, 0.2, 0.0],
            },
        ),
        Material::solid([0.62, 0.64, 0.66]).with_specular(0.4),
        Material::solid([0.15, 0.35, 0.70]).with_specular(0.2),
        Material::solid([0.20, 0.55, 0.30]).with_specular(0.2),
        Material::solid([0.95, 0.45, 0.10]).with_specular(0.3),
        Material::solid([0.35, 0.36, 0.38]).with_specular(0.3),
        Material::solid([0.08, 0.08, 0.09]),
        Material::solid([0.55, 0.62, 0.70]),
    ]
}

/// Room (floor + four walls) sized to enclose the cameras.
pub fn room(half_size_m: f64, wall_height_m: f64) -> Vec<Mesh> {
    let s = half_size_m;
    let cells = ((2.0 * s) / 0.25).ceil() as usize;
    let wall_cells_h = (wall_height_m / 0.3).ceil() as usize;
    let floor = grid(
        Point3::new(-s, -s, 0.0),
        Vector3::new(2.0 * s, 0.0, 0.0),
        Vector3::new(0.0, 2.0 * s, 0.0),
        cells,
        cells,
    )
    .with_material(mat::FLOOR);
    let h = Vector3::new(0.0, 0.0, wall_height_m);
    let corners = [
        Point3::new(-s, -s, 0.0),
        Point3::new(s, -s, 0.0),
        Point3::new(s, s, 0.0),
        Point3::new(-s, s, 0.0),
    ];
    let mut out = vec![floor];
    for k in 0..4 {
        let a = corners[k];
        let b = corners[(k + 1) % 4];
        // (Double-sided: the shader faces normals towards the camera.)
        let m = if k == 1 { mat::WALL_ACCENT } else { mat::WALL };
        out.push(grid(a, b - a, h, cells, wall_cells_h).with_material(m));
    }
    out
}

/// Places a mesh built around its own origin at (x, y) on the floor, rotated by `yaw`.
fn place(mesh: Mesh, x: f64, y: f64, yaw: f64) -> Mesh {
    mesh.transformed(&Isometry3::new(Vector3::new(x, y, 0.0), Vector3::new(0.0, 0.0, yaw)))
}

/// A clutter object type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClutterKind {
    Box,
    Table,
    Cylinder,
    Shelf,
}

/// A random clutter object standing on the floor, built around the origin; returns its mesh and
/// its footprint radius.
pub fn clutter_object(kind: ClutterKind, rng: &mut ChaCha8Rng) -> (Mesh, f64) {
    match kind {
        ClutterKind::Box => {
            let h = Vector3::new(
                rng.random_range(0.15..0.35),
                rng.random_range(0.15..0.35),
                rng.random_range(0.2..0.5),
            );
            let m = if rng.random_bool(0.6) { mat::CARDBOARD } else { mat::PLASTIC_BLUE };
            let mut b = cuboid(h, 0.15).with_material(m);
            b.transform(&Isometry3::translation(0.0, 0.0, h.z));
            if rng.random_bool(0.4) {
                // A second box stacked on top.
                let h2 = Vector3::new(h.x * 0.8, h.y * 0.8, rng.random_range(0.1..0.25));
                let mut top = cuboid(h2, 0.15).with_material(mat::CARDBOARD);
                top.transform(&Isometry3::new(
                    Vector3::new(0.0, 0.0, 2.0 * h.z + h2.z),
                    Vector3::new(0.0, 0.0, rng.random_range(-0.4..0.4)),
                ));
                b.append(&top);
            }
            let r = h.x.hypot(h.y);
            (b, r)
        }
        ClutterKind::Table => {
            let (hx, hy, height) = (rng.random_range(0.4..0.7), rng.random_range(0.3..0.45), rng.random_range(0.7..0.78));
            let mut t = cuboid(Vector3::new(hx, hy, 0.02), 0.2).with_material(mat::WOOD);
            t.transform(&Isometry3::translation(0.0, 0.0, height - 0.02));
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut leg = cuboid(Vector3::new(0.025, 0.025, (height - 0.04) / 2.0), 0.2).with_material(mat::METAL);
                leg.transform(&Isometry3::translation(sx * (hx - 0.05), sy * (hy - 0.05), (height - 0.04) / 2.0));
                t.append(&leg);
            }
            if rng.random_bool(0.5) {
                // Something on the table.
                let mut b = cylinder(0.05, 0.12, 12).with_material(mat::PLASTIC_GREEN);
                b.transform(&Isometry3::translation(
                    rng.random_range(-0.5..0.5) * hx,
                    rng.random_range(-0.5..0.5) * hy,
                    height,
                ));
                t.append(&b);
            }
            (t, hx.hypot(hy))
        }
        ClutterKind::Cylinder => {
            let r = rng.random_range(0.12..0.25);
            let m = [mat::PLASTIC_GREEN, mat::METAL, mat::DARK, mat::PLASTIC_BLUE][rng.random_range(0..4)];
            (cylinder(r, rng.random_range(0.5..1.1), 20).with_material(m), r)
        }
        ClutterKind::Shelf => {
            let (hx, hy, height) = (rng.random_range(0.35..0.5), 0.18, rng.random_range(1.3..1.8));
            let mut s = Mesh::default();
            for side in [-1.0, 1.0] {
                let mut p = cuboid(Vector3::new(0.015, hy, height / 2.0), 0.3).with_material(mat::WOOD);
                p.transform(&Isometry3::translation(side * hx, 0.0, height / 2.0));
                s.append(&p);
            }
            let n = 4;
            for k in 0..n {
                let z = 0.05 + (height - 0.1) * k as f64 / (n - 1) as f64;
                let mut b = cuboid(Vector3::new(hx, hy, 0.012), 0.3).with_material(mat::WOOD);
                b.transform(&Isometry3::translation(0.0, 0.0, z));
                s.append(&b);
                if k + 1 < n && rng.random_bool(0.7) {
                    let mut item = cuboid(Vector3::new(hx * 0.3, hy * 0.7, 0.1), 0.3).with_material(mat::CARDBOARD);
                    item.transform(&Isometry3::translation(rng.random_range(-0.4..0.4) * hx, 0.0, z + 0.112));
                    s.append(&item);
                }
            }
            (s, hx.hypot(hy))
        }
    }
}

/// A 4-joint articulated robot arm (base yaw, shoulder, elbow, wrist pitch) on a pedestal.
#[derive(Clone, Debug)]
pub struct RobotArm {
    /// Pose of the pedestal's foot on the floor.
    pub world_from_base: Isometry3,
    /// Joint angles at t = 0 (radians) and their sinusoidal amplitude / frequency (Hz) / phase.
    pub q0: [f64; 4],
    pub amplitude: [f64; 4],
    pub frequency_hz: [f64; 4],
    pub phase: [f64; 4],
}

impl RobotArm {
    pub fn sample(x: f64, y: f64, yaw_towards_people: f64, rng: &mut ChaCha8Rng) -> Self {
        RobotArm {
            world_from_base: Isometry3::new(Vector3::new(x, y, 0.0), Vector3::new(0.0, 0.0, yaw_towards_people)),
            q0: [
                rng.random_range(-0.4..0.4),
                rng.random_range(0.5..0.9),
                rng.random_range(-1.6..-1.0),
                rng.random_range(-0.6..0.2),
            ],
            amplitude: [0.6, 0.25, 0.35, 0.4],
            frequency_hz: [0.15, 0.2, 0.25, 0.3],
            phase: [
                rng.random_range(0.0..6.3),
                rng.random_range(0.0..6.3),
                rng.random_range(0.0..6.3),
                rng.random_range(0.0..6.3),
            ],
        }
    }

    /// Joint angles at time `t_s`.
    pub fn joints_at(&self, t_s: f64) -> [f64; 4] {
        [0, 1, 2, 3].map(|i| self.q0[i] + self.amplitude[i] * (2.0 * PI * self.frequency_hz[i] * t_s + self.phase[i]).sin())
    }

    /// The arm's mesh at time `t_s` (world frame).
    pub fn mesh_at(&self, t_s: f64) -> Mesh {
        let q = self.joints_at(t_s);
        let pedestal_h = 0.6;
        let mut m = cuboid(Vector3::new(0.22, 0.22, pedestal_h / 2.0), 0.15).with_material(mat::ROBOT_GREY);
        m.transform(&Isometry3::translation(0.0, 0.0, pedestal_h / 2.0));
        let base_h = 0.18;
        let mut base = cylinder(0.11, base_h, 20).with_material(mat::ROBOT_GREY);
        base.transform(&Isometry3::translation(0.0, 0.0, pedestal_h));
        m.append(&base);
        // Kinematic chain in the base frame: yaw about z, then pitches about the local y axis.
        let shoulder = Point3::new(0.0, 0.0, pedestal_h + base_h + 0.05);
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[0]);
        let dir = |pitch: f64| yaw * Vector3::new(pitch.cos(), 0.0, pitch.sin());
        let l1 = 0.45;
        let l2 = 0.40;
        let l3 = 0.12;
        let elbow = shoulder + dir(q[1]) * l1;
        let wrist = elbow + dir(q[1] + q[2]) * l2;
        let tool = wrist + dir(q[1] + q[2] + q[3]) * l3;
        let mut j0 = sphere(0.085, 10, 16).with_material(mat::ROBOT_GREY);
        j0.transform(&Isometry3::translation(shoulder.x, shoulder.y, shoulder.z));
        m.append(&j0);
        m.append(&capsule(shoulder, elbow, 0.06).with_material(mat::ROBOT_ORANGE));
        let mut j1 = sphere(0.07, 10, 16).with_material(mat::ROBOT_GREY);
        j1.transform(&Isometry3::translation(elbow.x, elbow.y, elbow.z));
        m.append(&j1);
        m.append(&capsule(elbow, wrist, 0.05).with_material(mat::ROBOT_ORANGE));
        m.append(&capsule(wrist, tool, 0.04).with_material(mat::ROBOT_GREY));
        // Two gripper fingers.
        let side = yaw * Vector3::y();
        let fwd = dir(q[1] + q[2] + q[3]);
        for s in [-1.0, 1.0] {
            let a = tool + side * (0.03 * s);
            m.append(&capsule(a, a + fwd * 0.07, 0.012).with_material(mat::DARK));
        }
        m.transformed(&self.world_from_base)
    }
}

/// Static clutter and the optional robot arm.
#[derive(Clone, Debug, Default)]
pub struct Clutter {
    pub meshes: Vec<Mesh>,
    pub robot: Option<RobotArm>,
}

fn free(p: (f64, f64), r: f64, taken: &[(f64, f64, f64)]) -> bool {
    taken.iter().all(|&(x, y, rr)| (p.0 - x).hypot(p.1 - y) > r + rr)
}

/// Samples clutter: background objects at the room's edge; occluders between people and cameras
/// (scenes with occluders); the robot arm near the people. `people_xy` are the people's
/// positions over the whole sequence (their footprints are kept free).
pub fn sample_clutter(cfg: &SimConfig, rig: &Rig, people_xy: &[(f64, f64)], room_half_m: f64, rng: &mut ChaCha8Rng) -> Clutter {
    let mut taken: Vec<(f64, f64, f64)> = people_xy.iter().map(|&(x, y)| (x, y, 0.35)).collect();
    for c in &rig.cameras {
        let t = c.world_from_color.translation.vector;
        taken.push((t.x, t.y, 0.5));
    }
    let mut out = Clutter::default();
    let kinds = [ClutterKind::Box, ClutterKind::Table, ClutterKind::Cylinder, ClutterKind::Shelf];
    for _ in 0..cfg.clutter.background_objects {
        let kind = kinds[rng.random_range(0..kinds.len())];
        let (mesh, r) = clutter_object(kind, rng);
        for _ in 0..50 {
            let a = rng.random_range(0.0..2.0 * PI);
            let d = rng.random_range(1.6..(room_half_m - 0.4).max(1.7));
            let p = (d * a.cos(), d * a.sin());
            if p.0.abs() + r < room_half_m && p.1.abs() + r < room_half_m && free(p, r, &taken) {
                taken.push((p.0, p.1, r));
                out.meshes.push(place(mesh, p.0, p.1, rng.random_range(0.0..2.0 * PI)));
                break;
            }
        }
    }
    if cfg.scene.has_occluders() && !people_xy.is_empty() {
        let occ_kinds = [ClutterKind::Box, ClutterKind::Table, ClutterKind::Cylinder, ClutterKind::Shelf];
        for i in 0..cfg.clutter.occluders {
            let cam = &rig.cameras[i % rig.cameras.len()];
            let c = cam.world_from_color.translation.vector;
            let person = people_xy[rng.random_range(0..people_xy.len())];
            let kind = occ_kinds[rng.random_range(0..occ_kinds.len())];
            let (mesh, r) = clutter_object(kind, rng);
            for _ in 0..50 {
                let f = rng.random_range(0.3..0.6);
                let lateral = rng.random_range(-0.25..0.25);
                let (dx, dy) = (c.x - person.0, c.y - person.1);
                let len = dx.hypot(dy).max(1e-6);
                let p = (person.0 + dx * f - dy / len * lateral, person.1 + dy * f + dx / len * lateral);
                if free(p, r, &taken) {
                    taken.push((p.0, p.1, r));
                    out.meshes.push(place(mesh, p.0, p.1, dy.atan2(dx) + rng.random_range(-0.3..0.3)));
                    break;
                }
            }
        }
    }
    let robot_on = match cfg.clutter.robot_arm {
        super::config::RobotArmMode::Never => false,
        super::config::RobotArmMode::Always => true,
        super::config::RobotArmMode::WithOccluders => cfg.scene.has_occluders(),
    };
    if robot_on {
        let (cx, cy) = if people_xy.is_empty() {
            (0.0, 0.0)
        } else {
            let n = people_xy.len() as f64;
            (
                people_xy.iter().map(|p| p.0).sum::<f64>() / n,
                people_xy.iter().map(|p| p.1).sum::<f64>() / n,
            )
        };
        for _ in 0..100 {
            let a = rng.random_range(0.0..2.0 * PI);
            let d = rng.random_range(0.9..1.3);
            let p = (cx + d * a.cos(), cy + d * a.sin());
            if free(p, 0.32, &taken) {
                taken.push((p.0, p.1, 0.32));
                let yaw = (cy - p.1).atan2(cx - p.0);
                out.robot = Some(RobotArm::sample(p.0, p.1, yaw, rng));
                break;
            }
        }
    }
    out
}
