//! Calibration recordings: a chessboard in several poses in front of the simulator's camera
//! network, rendered by ray–plane intersection per (supersampled) pixel into colour and depth.
//!
//! Each pose faces a pair of neighbouring cameras (so every pose is seen by at least two and
//! the view graph is connected), with a random tilt and roll; optionally one more frame shows
//! the board lying on the floor at the scene centre. Written as a board recording (see
//! [`crate::calib::network`]): `<cam>/color|depth/<frame>.png`, `intrinsics/<cam>.yaml` (the true
//! intrinsics, in the format `calib intrinsics` writes), `ground_truth/rig.yaml` (the true poses)
//! and `ground_truth/board_poses.json` (`world_from_board` per frame).

use super::config::SimConfig;
use super::{raster, scene, shade, SimError};
use crate::calib::board::Board;
use crate::calib::intrinsics::IntrinsicsFile;
use crate::calib::{PoseSpec, RgbdCamera, Rig};
use crate::geom::{Isometry3, Point3, Rotation3, UnitQuaternion, Vector3};
use crate::image::{DepthImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

/// What the board recording shows.
#[derive(Clone, Debug)]
pub struct BoardSimOptions {
    pub board: Board,
    /// Board poses in the air (each facing two neighbouring cameras).
    pub poses: usize,
    /// Also a last frame with the board lying on the floor at the scene centre, printed side up.
    pub floor_frame: bool,
    /// Random tilt of each pose away from facing its camera pair, degrees (up to).
    pub max_tilt_deg: f64,
}

impl Default for BoardSimOptions {
    fn default() -> Self {
        BoardSimOptions {
            board: Board {
                cols: 9,
                rows: 6,
                square_m: 0.1,
            },
            poses: 12,
            floor_frame: false,
            max_tilt_deg: 20.0,
        }
    }
}

/// The ground truth of a board recording.
#[derive(Clone, Debug)]
pub struct BoardSimulation {
    pub rig: Rig,
    pub world_from_board: Vec<Isometry3>,
}

fn frame_from_axes(x: Vector3, y: Vector3, z: Vector3, origin: Point3) -> Isometry3 {
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        nalgebra::Translation3::from(origin.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// `world_from_board` with the board centre at `centre`, printed side facing `facing` (a unit
/// vector from the board towards the viewers), its rows running down.
fn facing_pose(board: &Board, centre: Point3, facing: Vector3) -> Isometry3 {
    let z = -facing;
    let x = (-Vector3::z()).cross(&z).normalize();
    let y = z.cross(&x);
    let rot = frame_from_axes(x, y, z, Point3::origin());
    let origin = centre - rot.rotation * board.centre().coords;
    Isometry3::from_parts(nalgebra::Translation3::from(origin.coords), rot.rotation)
}

/// Board poses for the rig: pose k faces cameras k and k + 1 (mod N), centred within 0.4 m of the
/// scene centre at 0.9–1.5 m height, tilted and rolled at random.
pub fn board_poses(rig: &Rig, opts: &BoardSimOptions, rng: &mut ChaCha8Rng) -> Vec<Isometry3> {
    let n = rig.cameras.len();
    let mut out = Vec::new();
    for k in 0..opts.poses {
        let centre = Point3::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4), rng.random_range(0.9..1.5));
        let towards = |c: &RgbdCamera| (c.color_centre_world() - centre).normalize();
        let a = towards(&rig.cameras[k % n]);
        let b = if n > 1 { towards(&rig.cameras[(k + 1) % n]) } else { a };
        let facing = (a + b).normalize();
        let base = facing_pose(&opts.board, centre, facing);
        let t = opts.max_tilt_deg.to_radians();
        let tilt = UnitQuaternion::from_euler_angles(rng.random_range(-t..t), rng.random_range(-t..t), rng.random_range(-0.5..0.5));
        // Tilt about the board centre, in the board frame.
        let c = opts.board.centre();
        let about_centre = Isometry3::translation(c.x, c.y, c.z)
            * Isometry3::from_parts(nalgebra::Translation3::identity(), tilt)
            * Isometry3::translation(-c.x, -c.y, -c.z);
        out.push(base * about_centre);
    }
    if opts.floor_frame {
        let c = opts.board.centre();
        // Printed side up: board z (into the board) points down.
        let rot = frame_from_axes(Vector3::x(), -Vector3::y(), -Vector3::z(), Point3::origin());
        let origin = Point3::origin() - rot.rotation * c.coords;
        out.push(Isometry3::from_parts(nalgebra::Translation3::from(origin.coords), rot.rotation));
    }
    out
}

/// Where a ray from the camera centre meets the board plane: (board-frame point, ray parameter
/// along the ray with z = 1 in the camera, whether the printed side faces the camera).
fn hit(board_from_cam: &Isometry3, ray: [f64; 2]) -> Option<(Point3, f64, bool)> {
    let o = board_from_cam * Point3::origin();
    let d = board_from_cam.rotation * Vector3::new(ray[0], ray[1], 1.0);
    if d.z.abs() < 1e-12 {
        return None;
    }
    let t = -o.z / d.z;
    (t > 0.0).then(|| (o + d * t, t, o.z < 0.0))
}

/// Inside the printed board (squares plus a white margin of one square).
fn on_board(board: &Board, p: &Point3) -> bool {
    let [x0, x1, y0, y1] = board.squares_extent();
    let m = board.square_m;
    p.x >= x0 - m && p.x <= x1 + m && p.y >= y0 - m && p.y <= y1 + m
}

/// One camera's per-pixel rays: the supersampled colour camera's and the depth camera's.
pub struct BoardRays {
    pub color: Vec<[f64; 2]>,
    pub depth: Vec<[f64; 2]>,
    pub supersample: u32,
}

impl BoardRays {
    pub fn new(camera: &RgbdCamera, supersample: u32) -> Self {
        let s = supersample.max(1);
        BoardRays {
            color: raster::ray_table(&camera.color.scaled(s as f64, s as f64)),
            depth: raster::ray_table(&camera.depth),
            supersample: s,
        }
    }
}

/// Colour and depth of one camera looking at the board.
pub fn render_board_view(
    camera: &RgbdCamera,
    rays: &BoardRays,
    world_from_board: &Isometry3,
    board: &Board,
    cfg: &SimConfig,
    seed: u64,
) -> (RgbImage, DepthImage) {
    let s = rays.supersample;
    let board_from_color = world_from_board.inverse() * camera.world_from_color;
    let shaded: Vec<[f32; 3]> = rays
        .color
        .iter()
        .map(|&r| {
            let v = match hit(&board_from_color, r) {
                Some((p, _, true)) if on_board(board, &p) => {
                    if board.is_dark(p.x, p.y) {
                        0.08
                    } else {
                        0.9
                    }
                }
                Some((p, _, false)) if on_board(board, &p) => 0.3,
                _ => 0.45,
            };
            [v; 3]
        })
        .collect();
    let color = shade::finish_color(
        &shaded,
        camera.color.width,
        camera.color.height,
        s,
        cfg.color_noise.sigma,
        0.0,
        seed,
    );
    let depth = render_board_depth(camera, &rays.depth, world_from_board, board, cfg, seed ^ 0x5eed);
    (color, depth)
}

fn render_board_depth(
    camera: &RgbdCamera,
    rays: &[[f64; 2]],
    world_from_board: &Isometry3,
    board: &Board,
    cfg: &SimConfig,
    seed: u64,
) -> DepthImage {
    let board_from_depth = world_from_board.inverse() * camera.world_from_depth();
    let normal_in_depth = (board_from_depth.inverse().rotation * Vector3::z()).normalize();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let units = camera.depth_units_per_m;
    let mut img = DepthImage::new(camera.depth.width, camera.depth.height, 1);
    for (i, &r) in rays.iter().enumerate() {
        let Some((p, z, _)) = hit(&board_from_depth, r) else { continue };
        if !on_board(board, &p) || z < cfg.cameras.min_depth_m || z > cfg.cameras.max_depth_m {
            continue;
        }
        let mut z_m = z;
        if cfg.depth_noise.enabled {
            let ray = Vector3::new(r[0], r[1], 1.0).normalize();
            let theta = ray.dot(&normal_in_depth).abs().clamp(0.0, 1.0).acos();
            let sigma = super::depth::axial_sigma_m(&cfg.depth_noise, z, theta);
            if let Ok(nd) = Normal::new(0.0, sigma.max(1e-12)) {
                z_m += nd.sample(&mut rng);
            }
        }
        img.data[i] = (z_m * units).round().clamp(0.0, 65535.0) as u16;
    }
    img
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_owned(),
        source,
    }
}

fn werr(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// Samples the camera network of `cfg` (its seed), renders the board poses and writes the board recording.
pub fn simulate_board(cfg: &SimConfig, opts: &BoardSimOptions, out: &Path) -> Result<BoardSimulation, SimError> {
    cfg.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let rig = scene::sample_rig(&cfg.cameras, &mut rng);
    let poses = board_poses(&rig, opts, &mut rng);
    for c in &rig.cameras {
        for sub in ["color", "depth"] {
            let d = out.join(&c.id).join(sub);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
    }
    let rays: Vec<BoardRays> = rig
        .cameras
        .iter()
        .map(|c| BoardRays::new(c, cfg.cameras.color_supersample))
        .collect();
    for (f, pose) in poses.iter().enumerate() {
        for (ci, c) in rig.cameras.iter().enumerate() {
            let (color, depth) = render_board_view(c, &rays[ci], pose, &opts.board, cfg, shade::image_seed(cfg.seed, f, ci, 7));
            let p = out.join(&c.id).join("color").join(format!("{f:06}.png"));
            crate::cv::write_rgb(&p, &color).map_err(|e| werr(&p, e))?;
            let p = out.join(&c.id).join("depth").join(format!("{f:06}.png"));
            crate::cv::write_depth(&p, &depth).map_err(|e| werr(&p, e))?;
        }
    }
    write_truth(out, &rig, &poses, opts)?;
    Ok(BoardSimulation {
        rig,
        world_from_board: poses,
    })
}

fn write_truth(out: &Path, rig: &Rig, poses: &[Isometry3], opts: &BoardSimOptions) -> Result<(), SimError> {
    let idir = out.join("intrinsics");
    let gdir = out.join("ground_truth");
    for d in [&idir, &gdir] {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    for c in &rig.cameras {
        let mut spec = c.to_spec();
        spec.world_from_camera = PoseSpec::identity();
        let file = IntrinsicsFile {
            camera: spec,
            calibration: None,
        };
        let p = idir.join(format!("{}.yaml", c.id));
        std::fs::write(&p, file.to_yaml()).map_err(io(&p))?;
    }
    let p = gdir.join("rig.yaml");
    rig.save(&p).map_err(|e| werr(&p, e))?;
    let boards: Vec<serde_json::Value> = poses
        .iter()
        .enumerate()
        .map(|(f, w)| serde_json::json!({ "frame": f, "world_from_board": PoseSpec::from_isometry(w) }))
        .collect();
    let doc = serde_json::json!({
        "board": opts.board.name(),
        "square_m": opts.board.square_m,
        "floor_frame": opts.floor_frame.then(|| poses.len() - 1),
        "poses": boards,
    });
    let p = gdir.join("board_poses.json");
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap_or_default()).map_err(io(&p))?;
    let p = out.join("recording.yaml");
    let rec = format!(
        "frames: {}\nfps: 1.0\nnote: \"bodyfuse simulate --board {} (calibration board recording)\"\n",
        poses.len(),
        opts.board.name()
    );
    std::fs::write(&p, rec).map_err(io(&p))
}
