//! Ground-truth simulator of multi-view RGB-D recordings: the test bed and the demo.
//!
//! A scene (seed 003's types: simple, occlusions, crowd, crowd + occlusions) of 1–4 posed,
//! clothed body-model people, clutter (boxes, tables, cylinders, shelves, an articulated robot
//! arm) in a room, seen by N Kinect-like RGB-D cameras (separate colour and depth cameras with
//! their own intrinsics, lens distortion and a small offset), rendered by a CPU z-buffer
//! rasteriser ([`raster`]) into
//! - colour images (shaded, textured clothing, skin, hair; anti-aliased, vignetting, read noise),
//! - uint16 depth with a Kinect-like error model ([`depth`]),
//! - ground truth: part/instance images in both cameras, each person's naked-body parameters,
//!   vertices and joints, and the labelled world-frame points the depth cameras saw,
//!
//! written in the project's recording layout ([`writer`]). Everything is deterministic from
//! `SimConfig::seed`.
//!
//! API: [`Simulator::new`] samples the scene, [`Simulator::render_frame`] renders one frame in
//! memory, [`simulate`] writes a whole recording. [`render_view`] renders any [`RenderScene`]
//! through one [`RgbdCamera`] (used by the tests with analytic scenes).

pub mod board;
pub mod config;
pub mod depth;
pub mod mesh;
pub mod people;
pub mod raster;
pub mod scene;
pub mod shade;
pub mod writer;

pub use config::{PoseKind, SceneKind, SimConfig};
pub use raster::{RenderScene, Visibility};

use crate::body::{BodyError, BodyModel};
use crate::calib::{RgbdCamera, Rig};
use crate::cloud::{LabelledCloud, LabelledPoint, NO_PERSON};
use crate::geom::{Point2, Point3};
use crate::image::{DepthImage, LabelImage, RgbImage};
use mesh::{Material, Mesh};
use people::{Dressing, PersonPlan, PersonState, Skeleton};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::RobotArm;
use std::path::{Path, PathBuf};

/// Errors of the simulator: each names the field, file or model part it is about.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{path}: cannot read/write: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a valid simulator config: {message}")]
    ConfigParse { path: PathBuf, message: String },
    #[error("simulator config: field '{field}': {message}")]
    Config { field: String, message: String },
    #[error("body model {path}: {source}")]
    Body { path: PathBuf, source: BodyError },
    #[error("body model: {message}")]
    Model { message: String },
    #[error("{path}: {message}")]
    Write { path: PathBuf, message: String },
}

/// Per-camera ray tables (computed once).
#[derive(Clone, Debug)]
pub struct CameraRays {
    /// Rays of the supersampled colour camera.
    pub color: Vec<[f64; 2]>,
    pub depth: Vec<[f64; 2]>,
    pub color_supersample: u32,
}

impl CameraRays {
    pub fn new(camera: &RgbdCamera, color_supersample: u32) -> Self {
        let s = color_supersample as f64;
        let hi = camera.color.scaled(s, s);
        CameraRays {
            color: raster::ray_table(&hi),
            depth: raster::ray_table(&camera.depth),
            color_supersample,
        }
    }
}

/// One camera's images of one frame.
#[derive(Clone, Debug)]
pub struct SimView {
    pub color: RgbImage,
    pub depth: DepthImage,
    /// Canonical part ids in the colour camera (0 = not a person).
    pub parts: LabelImage,
    /// 0 = none, k + 1 = person k, colour camera.
    pub instances: LabelImage,
    /// What each depth pixel saw (part ids / instances), depth camera.
    pub depth_parts: LabelImage,
    pub depth_instances: LabelImage,
}

/// Options of [`render_view`] beyond the config.
#[derive(Clone, Copy, Debug)]
pub struct ViewSeeds {
    pub color: u64,
    pub depth: u64,
}

/// Renders `scene` through one RGB-D camera: colour, depth and the ground-truth label images.
pub fn render_view(
    scene: &RenderScene,
    camera: &RgbdCamera,
    rays: &CameraRays,
    cfg: &SimConfig,
    lighting: &shade::Lighting,
    seeds: ViewSeeds,
) -> SimView {
    let s = rays.color_supersample;
    let hi = camera.color.scaled(s as f64, s as f64);
    let opts = raster::RasterOptions::default();
    let color_from_world = camera.world_from_color.inverse();
    let vis_c = raster::rasterize(scene, &hi, &color_from_world, &rays.color, &opts);
    let shaded = shade::shade(scene, &vis_c, &rays.color, &camera.world_from_color, lighting);
    let color = shade::finish_color(
        &shaded,
        camera.color.width,
        camera.color.height,
        s,
        cfg.color_noise.sigma,
        cfg.color_noise.vignetting,
        seeds.color,
    );
    let (parts, instances) = shade::label_images(scene, &vis_c, camera.color.width, camera.color.height, s);
    let world_from_depth = camera.world_from_depth();
    let vis_d = raster::rasterize(scene, &camera.depth, &world_from_depth.inverse(), &rays.depth, &opts);
    let sensor = depth::DepthSensor {
        min_depth_m: cfg.cameras.min_depth_m,
        max_depth_m: cfg.cameras.max_depth_m,
        units_per_m: camera.depth_units_per_m,
    };
    let depth = depth::measure(scene, &vis_d, &cfg.depth_noise, &sensor, seeds.depth);
    let (depth_parts, depth_instances) = shade::label_images(scene, &vis_d, camera.depth.width, camera.depth.height, 1);
    SimView {
        color,
        depth,
        parts,
        instances,
        depth_parts,
        depth_instances,
    }
}

/// The labelled world points one depth image measured (label = what the pixel saw; colour from
/// the colour image at the point's projection, without occlusion test).
/// `stride` keeps every k-th pixel in u and v.
pub fn measured_points(camera: &RgbdCamera, camera_index: u8, view: &SimView, rays: &[[f64; 2]], stride: u32) -> Vec<LabelledPoint> {
    let world_from_depth = camera.world_from_depth();
    let color_from_depth = camera.color_from_depth;
    let w = view.depth.width as usize;
    let mut out = Vec::new();
    let stride = stride.max(1) as usize;
    for (i, &d) in view.depth.data.iter().enumerate() {
        if d == 0 || (i % w) % stride != 0 || (i / w) % stride != 0 {
            continue;
        }
        let z = d as f64 / camera.depth_units_per_m;
        let p_depth = Point3::new(rays[i][0] * z, rays[i][1] * z, z);
        let p_world = world_from_depth * p_depth;
        let rgb = camera
            .color
            .project(&(color_from_depth * p_depth))
            .ok()
            .and_then(|uv| {
                let (u, v) = ((uv.x + 0.5).floor() as u32, (uv.y + 0.5).floor() as u32);
                (u < view.color.width && v < view.color.height).then(|| {
                    let px = view.color.pixel(u, v);
                    [px[0], px[1], px[2]]
                })
            })
            .unwrap_or([0, 0, 0]);
        let (u, v) = ((i % w) as u32, (i / w) as u32);
        let inst = view.depth_instances.get(u, v);
        out.push(LabelledPoint {
            p_world: [p_world.x as f32, p_world.y as f32, p_world.z as f32],
            rgb,
            part: if inst == 0 { 0 } else { view.depth_parts.get(u, v) },
            person: if inst == 0 { NO_PERSON } else { inst as u16 - 1 },
            camera: camera_index,
        });
    }
    out
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct SimFrame {
    pub index: usize,
    pub timestamp_s: f64,
    /// The naked bodies (ground truth), world frame.
    pub persons: Vec<PersonState>,
    /// One view per rig camera, in rig order.
    pub views: Vec<SimView>,
    /// What the depth cameras measured, labelled (world frame).
    pub points: LabelledCloud,
}

/// A sampled scene, ready to render frame by frame.
pub struct Simulator {
    pub config: SimConfig,
    pub rig: Rig,
    model: BodyModel,
    model_name: String,
    skel: Skeleton,
    pub people: Vec<PersonPlan>,
    dressings: Vec<Dressing>,
    rest_joints: Vec<Vec<Point3>>,
    statics: Vec<Mesh>,
    pub robot: Option<RobotArm>,
    materials: Vec<Material>,
    rays: Vec<CameraRays>,
    lighting: shade::Lighting,
}

/// Resolves the body model path: as given, else relative to the repository root.
pub fn resolve_model_path(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_owned();
    }
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if repo.exists() {
        repo
    } else {
        path.to_owned()
    }
}

/// Loads the config's body model.
pub fn load_model(cfg: &SimConfig) -> Result<BodyModel, SimError> {
    let path = resolve_model_path(&cfg.people.body_model);
    BodyModel::load_npz(&path).map_err(|source| SimError::Body { path, source })
}

impl Simulator {
    /// Validates the config and samples the whole scene (cameras, people, clutter) from its seed.
    pub fn new(config: &SimConfig, model: BodyModel) -> Result<Simulator, SimError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let rig = scene::sample_rig(&config.cameras, &mut rng);
        let skel = Skeleton::from_model(&model)?;
        let people = people::sample_people(&model, &skel, &config.people, config.num_persons(), &mut rng);
        let times: Vec<f64> = (0..config.frames).map(|i| i as f64 / config.fps).collect();
        let people_xy: Vec<(f64, f64)> = people
            .iter()
            .flat_map(|p| {
                let ts = if p.walk.is_some() { times.clone() } else { vec![0.0] };
                ts.into_iter().map(move |t| {
                    let (x, y, _) = p.placement_at(t);
                    (x, y)
                })
            })
            .collect();
        let room_half_m = config.cameras.distance_m[1] + 0.8;
        let clutter = scene::sample_clutter(config, &rig, &people_xy, room_half_m, &mut rng);
        let mut statics = scene::room(room_half_m, 2.8);
        statics.extend(clutter.meshes);
        let mut materials = scene::static_materials();
        for p in &people {
            materials.extend_from_slice(&p.look.materials);
        }
        let dressings = people.iter().map(|p| people::dress(&model, &skel, p)).collect();
        let rest_joints = people.iter().map(|p| people::rest_joints(&model, &p.betas)).collect();
        let rays = rig
            .cameras
            .iter()
            .map(|c| CameraRays::new(c, config.cameras.color_supersample))
            .collect();
        let model_name = model_name_of(&config.people.body_model);
        Ok(Simulator {
            config: config.clone(),
            rig,
            model,
            model_name,
            skel,
            people,
            dressings,
            rest_joints,
            statics,
            robot: clutter.robot,
            materials,
            rays,
            lighting: shade::Lighting::default(),
        })
    }

    pub fn model(&self) -> &BodyModel {
        &self.model
    }
    pub fn model_name(&self) -> &str {
        &self.model_name
    }
    pub fn num_frames(&self) -> usize {
        self.config.frames
    }
    /// Time of frame `i` (seconds); motion is frozen at t = 0 when `people.motion` is off.
    pub fn timestamp_s(&self, i: usize) -> f64 {
        i as f64 / self.config.fps
    }
    fn motion_time(&self, i: usize) -> f64 {
        if self.config.people.motion {
            self.timestamp_s(i)
        } else {
            0.0
        }
    }

    /// The naked bodies at frame `i`.
    pub fn persons_at(&self, i: usize) -> Vec<PersonState> {
        let t = self.motion_time(i);
        self.people
            .iter()
            .zip(&self.rest_joints)
            .zip(&self.dressings)
            .map(|((p, rj), d)| people::person_at(&self.model, &self.skel, p, d, rj, t))
            .collect()
    }

    /// Everything that is rendered at frame `i` (clothed people, robot arm, room, clutter).
    pub fn scene_at(&self, i: usize, persons: &[PersonState]) -> RenderScene {
        let mut scene = RenderScene::new(self.materials.clone());
        for m in &self.statics {
            scene.add(m);
        }
        if let Some(r) = &self.robot {
            scene.add(&r.mesh_at(self.motion_time(i)));
        }
        for (k, (state, dressing)) in persons.iter().zip(&self.dressings).enumerate() {
            let base = (scene::mat::COUNT + 6 * k) as u16;
            scene.add(&people::clothed_mesh(&self.model, state, dressing, base));
        }
        scene
    }

    /// Renders frame `i` through every camera.
    pub fn render_frame(&self, i: usize) -> SimFrame {
        let persons = self.persons_at(i);
        let scene = self.scene_at(i, &persons);
        let mut views = Vec::with_capacity(self.rig.cameras.len());
        let mut points = LabelledCloud::default();
        let noise_seed = self.config.noise_seed.unwrap_or(self.config.seed);
        for (c, (camera, rays)) in self.rig.cameras.iter().zip(&self.rays).enumerate() {
            let seeds = ViewSeeds {
                color: shade::image_seed(noise_seed, i, c, 1),
                depth: shade::image_seed(noise_seed, i, c, 2),
            };
            let view = render_view(&scene, camera, rays, &self.config, &self.lighting, seeds);
            points.points.extend(measured_points(
                camera,
                c as u8,
                &view,
                &rays.depth,
                self.config.output.points_stride,
            ));
            views.push(view);
        }
        SimFrame {
            index: i,
            timestamp_s: self.timestamp_s(i),
            persons,
            views,
            points,
        }
    }
}

fn model_name_of(path: &Path) -> String {
    let s = path.to_string_lossy().to_lowercase();
    if s.contains("anny") {
        "anny".into()
    } else if s.contains("smplx") || s.contains("smpl-x") {
        "smplx".into()
    } else {
        path.file_stem()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_else(|| "body".into())
    }
}

/// What [`simulate`] wrote.
#[derive(Clone, Debug)]
pub struct SimSummary {
    pub out: PathBuf,
    pub frames: usize,
    pub cameras: usize,
    pub persons: usize,
    pub triangles_per_frame: usize,
    /// Wall time of rendering (not writing), seconds, per frame.
    pub render_s_per_frame: f64,
    /// Wall time of writing the files, seconds, per frame.
    pub write_s_per_frame: f64,
}

/// One camera moved after calibration: the recording is rendered from the moved pose while
/// `rig.yaml` keeps the calibrated one (the drift case of `calib check --recording`).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraDrift {
    pub camera: String,
    /// Sideways shift along the camera's own x axis, metres.
    pub shift_m: f64,
    /// Pan about the camera's own y axis, degrees.
    pub pan_deg: f64,
}

impl CameraDrift {
    /// The moved `world_from_color`.
    pub fn apply(&self, world_from_color: &crate::geom::Isometry3) -> crate::geom::Isometry3 {
        world_from_color
            * crate::geom::Isometry3::new(
                crate::geom::Vector3::new(self.shift_m, 0.0, 0.0),
                crate::geom::Vector3::new(0.0, self.pan_deg.to_radians(), 0.0),
            )
    }
}

/// Samples the scene of `config` (its seed) and writes the whole recording to `out`.
pub fn simulate(config: &SimConfig, out: &Path) -> Result<SimSummary, SimError> {
    simulate_with_drift(config, out, None)
}

/// [`simulate`], with one camera moved after calibration: rendered from the moved pose,
/// `rig.yaml` the calibrated (unmoved) rig, `ground_truth/rig.yaml` the true one and
/// `ground_truth/drift.json` the move.
pub fn simulate_with_drift(config: &SimConfig, out: &Path, drift: Option<&CameraDrift>) -> Result<SimSummary, SimError> {
    config.validate()?;
    let model = load_model(config)?;
    let mut sim = Simulator::new(config, model)?;
    let calibrated = sim.rig.clone();
    if let Some(d) = drift {
        let Some(cam) = sim.rig.cameras.iter_mut().find(|c| c.id == d.camera) else {
            return Err(SimError::Config {
                field: "drift camera".into(),
                message: format!(
                    "no camera '{}' (cameras: cam0..cam{})",
                    d.camera,
                    calibrated.cameras.len().saturating_sub(1)
                ),
            });
        };
        cam.world_from_color = d.apply(&cam.world_from_color);
    }
    writer::write_header(out, &sim)?;
    if let Some(d) = drift {
        writer::write_drift(out, &calibrated, &sim.rig, d)?;
    }
    let (mut render_s, mut write_s) = (0.0, 0.0);
    let mut triangles = 0;
    for i in 0..sim.num_frames() {
        let t0 = std::time::Instant::now();
        let frame = sim.render_frame(i);
        render_s += t0.elapsed().as_secs_f64();
        if i == 0 {
            triangles = sim.scene_at(0, &frame.persons).num_triangles();
        }
        let t1 = std::time::Instant::now();
        writer::write_frame(out, &sim, &frame)?;
        write_s += t1.elapsed().as_secs_f64();
    }
    writer::write_timestamps(out, &sim)?;
    let n = sim.num_frames().max(1) as f64;
    Ok(SimSummary {
        out: out.to_owned(),
        frames: sim.num_frames(),
        cameras: sim.rig.cameras.len(),
        persons: sim.people.len(),
        triangles_per_frame: triangles,
        render_s_per_frame: render_s / n,
        write_s_per_frame: write_s / n,
    })
}

/// Projects a world point into a camera's colour image (for tests and tools).
pub fn project_world_to_color(camera: &RgbdCamera, p_world: &Point3) -> Option<Point2> {
    camera.color.project(&(camera.color_from_world() * p_world)).ok()
}
