//! Simulator configuration (`sim.yaml`): every field documented, defaulted and validated once.
//!
//! The documented example with every field is `examples/sim.yaml`.

use super::SimError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The four scene types of seed 003.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// One person, no occluders (a little clutter at the room's edge).
    #[default]
    Simple,
    /// One person with occluders (boxes, a table, a robot arm) between them and the cameras.
    Occlusions,
    /// Several people (3 by default), close together, no occluders.
    Crowd,
    /// Several people and occluders.
    CrowdOcclusions,
}

impl SceneKind {
    pub fn parse(s: &str) -> Option<SceneKind> {
        Some(match s {
            "simple" => SceneKind::Simple,
            "occlusions" => SceneKind::Occlusions,
            "crowd" => SceneKind::Crowd,
            "crowd-occlusions" | "crowd+occlusions" | "crowd_occlusions" => SceneKind::CrowdOcclusions,
            _ => return None,
        })
    }
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Simple => "simple",
            SceneKind::Occlusions => "occlusions",
            SceneKind::Crowd => "crowd",
            SceneKind::CrowdOcclusions => "crowd-occlusions",
        }
    }
    /// People when `persons` is not given.
    pub fn default_persons(self) -> usize {
        match self {
            SceneKind::Simple | SceneKind::Occlusions => 1,
            SceneKind::Crowd | SceneKind::CrowdOcclusions => 3,
        }
    }
    pub fn has_occluders(self) -> bool {
        matches!(self, SceneKind::Occlusions | SceneKind::CrowdOcclusions)
    }
}

/// Poses a person can be given (the hard cases of seeds 001/003: limbs in front of the torso,
/// two people close).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseKind {
    Standing,
    Walking,
    Reaching,
    ArmsCrossed,
    Crouching,
}

impl PoseKind {
    pub const ALL: [PoseKind; 5] = [
        PoseKind::Standing,
        PoseKind::Walking,
        PoseKind::Reaching,
        PoseKind::ArmsCrossed,
        PoseKind::Crouching,
    ];
    pub fn name(self) -> &'static str {
        match self {
            PoseKind::Standing => "standing",
            PoseKind::Walking => "walking",
            PoseKind::Reaching => "reaching",
            PoseKind::ArmsCrossed => "arms_crossed",
            PoseKind::Crouching => "crouching",
        }
    }
}

/// Intrinsics of one simulated sensor (colour or depth).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal field of view in degrees (square pixels; the principal point is the centre
    /// plus a small per-camera offset).
    pub hfov_deg: f64,
    /// OpenCV plumb-bob distortion k1, k2, p1, p2, k3 applied to this sensor (jittered ±10 % per camera).
    pub distortion: [f64; 5],
}

impl SensorConfig {
    fn kinect_color() -> Self {
        SensorConfig {
            width: 640,
            height: 480,
            hfov_deg: 62.0,
            distortion: [0.06, -0.12, 0.0005, -0.0004, 0.03],
        }
    }
    fn kinect_depth() -> Self {
        SensorConfig {
            width: 512,
            height: 424,
            hfov_deg: 70.6,
            distortion: [0.09, -0.25, 0.0, 0.0, 0.09],
        }
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self::kinect_color()
    }
}

/// Camera network: placement around the scene centre and the sensors of each RGB-D camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Number of RGB-D cameras (1 to 10), spread evenly in azimuth around the scene.
    pub count: usize,
    /// Horizontal distance of each camera from the scene centre, sampled in [min, max] metres.
    pub distance_m: [f64; 2],
    /// Height of each camera above the floor, sampled in [min, max] metres.
    pub height_m: [f64; 2],
    /// Height of the point every camera looks at (above the scene centre), metres.
    pub look_at_height_m: f64,
    /// Random azimuth jitter of each camera around its even spacing, degrees.
    pub azimuth_jitter_deg: f64,
    /// Random offset of each camera's look-at point, metres (so views are not all centred).
    pub look_at_jitter_m: f64,
    /// The colour sensor.
    pub color: SensorConfig,
    /// The depth sensor (a separate camera: own resolution, intrinsics and distortion).
    pub depth: SensorConfig,
    /// Position of the depth camera in the colour camera's optical frame, metres
    /// (a Kinect's IR camera sits ~5 cm beside its colour camera).
    pub depth_offset_m: [f64; 3],
    /// Small rotation of the depth camera relative to the colour camera, degrees (about x, y, z).
    pub depth_rotation_deg: [f64; 3],
    /// uint16 depth values per metre (1000 = millimetres).
    pub depth_units_per_m: f64,
    /// Closest depth the sensor returns, metres (nearer surfaces read 0).
    pub min_depth_m: f64,
    /// Farthest depth the sensor returns, metres (farther surfaces read 0).
    pub max_depth_m: f64,
    /// Colour anti-aliasing: render at this many samples per pixel side (1 to 4) and average.
    pub color_supersample: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            count: 3,
            distance_m: [2.6, 3.4],
            height_m: [1.7, 2.3],
            look_at_height_m: 0.9,
            azimuth_jitter_deg: 12.0,
            look_at_jitter_m: 0.15,
            color: SensorConfig::kinect_color(),
            depth: SensorConfig::kinect_depth(),
            depth_offset_m: [-0.052, 0.0, 0.0],
            depth_rotation_deg: [0.3, -0.4, 0.2],
            depth_units_per_m: 1000.0,
            min_depth_m: 0.5,
            max_depth_m: 4.5,
            color_supersample: 2,
        }
    }
}

/// Clothing and hair, rendered as an offset surface along the body's vertex normals. The ground
/// truth stays the naked body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClothingConfig {
    /// Render clothing and hair at all (off: the naked model is rendered).
    pub enabled: bool,
    /// Sleeve thickness on the arms, sampled in [min, max] metres.
    pub arm_offset_m: [f64; 2],
    /// Looseness of the shirt on the torso, sampled in [min, max] metres.
    pub torso_offset_m: [f64; 2],
    /// Looseness of the trousers on the legs, sampled in [min, max] metres.
    pub leg_offset_m: [f64; 2],
    /// Hair volume on top/back of the head, sampled in [min, max] metres.
    pub hair_volume_m: [f64; 2],
    /// Shoe thickness on the feet, metres.
    pub shoe_offset_m: f64,
}

impl Default for ClothingConfig {
    fn default() -> Self {
        ClothingConfig {
            enabled: true,
            arm_offset_m: [0.002, 0.008],
            torso_offset_m: [0.01, 0.04],
            leg_offset_m: [0.01, 0.04],
            hair_volume_m: [0.01, 0.04],
            shoe_offset_m: 0.008,
        }
    }
}

/// People: count, shapes, poses, placement and motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PeopleConfig {
    /// Body model file (SMPL-X npz layout; Anny default). Relative paths are resolved against
    /// the current directory, then the repository root.
    pub body_model: PathBuf,
    /// Poses people are drawn from (each person gets one, with smooth variation over frames).
    pub poses: Vec<PoseKind>,
    /// Stature of sampled adult shapes, [min, max] metres (shapes outside are re-drawn).
    pub height_m: [f64; 2],
    /// Standard deviation of the shape coefficients other than the first (size/age) one.
    pub shape_sigma: f64,
    /// Shape detail outside the model's linear shape space: each limb segment and the torso get
    /// a girth scale drawn from [min, max] (radial about the bone; smooth across seams), applied
    /// to the naked ground-truth body. [1, 1] turns it off.
    pub girth_scale: [f64; 2],
    /// People stand within this radius of the scene centre, metres.
    pub placement_radius_m: f64,
    /// Minimum distance between two people's pelvises, metres (two people are placed this
    /// close or a little more: the close-interaction case).
    pub min_separation_m: f64,
    /// Move over frames (walking people translate, everyone's pose varies smoothly).
    pub motion: bool,
    /// Walking speed, metres per second.
    pub walk_speed_mps: f64,
    pub clothing: ClothingConfig,
}

impl Default for PeopleConfig {
    fn default() -> Self {
        PeopleConfig {
            body_model: PathBuf::from("models/anny/anny.npz"),
            poses: PoseKind::ALL.to_vec(),
            height_m: [1.55, 1.95],
            shape_sigma: 0.8,
            girth_scale: [0.94, 1.08],
            placement_radius_m: 0.9,
            min_separation_m: 0.55,
            motion: true,
            walk_speed_mps: 0.5,
            clothing: ClothingConfig::default(),
        }
    }
}

/// Clutter that 2D parsers confuse with people.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClutterConfig {
    /// Objects (boxes, tables, cylinders) at the room's edge in every scene.
    pub background_objects: usize,
    /// Occluders placed between the people and the cameras (scenes `occlusions`, `crowd-occlusions`).
    pub occluders: usize,
    /// An articulated robot arm near the people (scenes with occluders; `always` forces it on).
    pub robot_arm: RobotArmMode,
}

/// When the robot arm appears.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotArmMode {
    Never,
    /// In the scenes with occluders.
    WithOccluders,
    Always,
}

impl Default for ClutterConfig {
    fn default() -> Self {
        ClutterConfig {
            background_objects: 4,
            occluders: 3,
            robot_arm: RobotArmMode::WithOccluders,
        }
    }
}

/// Kinect-like depth error model. With `enabled: false` depth is the exact z rounded to units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthNoiseConfig {
    pub enabled: bool,
    /// Axial noise σ(z) = a + b·(z − 0.4 m)² metres (Nguyen et al. 2012 for a Kinect): `a`.
    pub axial_sigma_base_m: f64,
    /// `b` of the axial noise, metres per m².
    pub axial_sigma_quadratic_per_m: f64,
    /// Extra axial noise at grazing angles θ: + c·θ²/(π/2 − θ)² metres: `c`.
    pub axial_sigma_angle_m: f64,
    /// A pixel whose neighbour differs by more than this fraction of its depth is a depth edge.
    pub edge_relative_jump: f64,
    /// Probability that an edge pixel becomes a flying pixel (a depth between foreground and background).
    pub flying_pixel_prob: f64,
    /// Probability that an edge pixel reads no return.
    pub edge_dropout_prob: f64,
    /// Returned signal ∝ IR reflectivity · cos(incidence) / z²; below this no return...
    pub min_signal: f64,
    /// ...and a return is certain above this (linear in between).
    pub full_signal: f64,
    /// Random isolated dropouts, probability per pixel.
    pub random_dropout_prob: f64,
}

impl Default for DepthNoiseConfig {
    fn default() -> Self {
        DepthNoiseConfig {
            enabled: true,
            axial_sigma_base_m: 0.0012,
            axial_sigma_quadratic_per_m: 0.0019,
            axial_sigma_angle_m: 0.0001,
            edge_relative_jump: 0.04,
            flying_pixel_prob: 0.35,
            edge_dropout_prob: 0.3,
            min_signal: 0.004,
            full_signal: 0.012,
            random_dropout_prob: 0.001,
        }
    }
}

/// Colour-sensor effects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColorNoiseConfig {
    /// Gaussian read noise per channel, in 8-bit levels (0 = off).
    pub sigma: f64,
    /// Vignetting: brightness falls by this fraction at the image corners (0 = off).
    pub vignetting: f64,
}

impl Default for ColorNoiseConfig {
    fn default() -> Self {
        ColorNoiseConfig {
            sigma: 1.5,
            vignetting: 0.15,
        }
    }
}

/// Colour image file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorFormat {
    Png,
    /// JPEG (OpenCV's default quality 95): a tenth of the PNG size with sensor noise.
    Jpg,
}

impl ColorFormat {
    pub fn extension(self) -> &'static str {
        match self {
            ColorFormat::Png => "png",
            ColorFormat::Jpg => "jpg",
        }
    }
}

/// What is written (and how big it gets).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Colour images as png or jpg.
    pub color_format: ColorFormat,
    /// Ground-truth point files keep every k-th depth pixel in u and v (1 = every measured
    /// point; the per-pixel truth is always complete in `depth_parts`/`depth_instances`).
    pub points_stride: u32,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            color_format: ColorFormat::Png,
            points_stride: 1,
        }
    }
}

/// Everything the simulator needs. `SimConfig::default()` is the documented `examples/sim.yaml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of every random choice (same seed + config = byte-identical recording).
    pub seed: u64,
    /// Seed of the per-image sensor noise only (absent: `seed`). The same `seed` with another
    /// `noise_seed` renders the same scene and motion with fresh noise, e.g. the reference
    /// background of the drift check captured at another time.
    pub noise_seed: Option<u64>,
    /// Scene type (seed 003): simple | occlusions | crowd | crowd-occlusions.
    pub scene: SceneKind,
    /// Number of people (1 to 4); absent: 1 for simple/occlusions, 3 for the crowd scenes.
    pub persons: Option<usize>,
    /// Frames to render (1 to 1000).
    pub frames: usize,
    /// Frame rate of the sequence (frames per second; motion and timestamps follow it).
    pub fps: f64,
    /// Free text written to recording.yaml.
    pub note: String,
    pub cameras: CameraConfig,
    pub people: PeopleConfig,
    pub clutter: ClutterConfig,
    pub depth_noise: DepthNoiseConfig,
    pub color_noise: ColorNoiseConfig,
    pub output: OutputConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 0,
            noise_seed: None,
            scene: SceneKind::Simple,
            persons: None,
            frames: 4,
            fps: 30.0,
            note: "bodyfuse simulated recording".into(),
            cameras: CameraConfig::default(),
            people: PeopleConfig::default(),
            clutter: ClutterConfig::default(),
            depth_noise: DepthNoiseConfig::default(),
            color_noise: ColorNoiseConfig::default(),
            output: OutputConfig::default(),
        }
    }
}

fn bad(field: &str, message: impl Into<String>) -> SimError {
    SimError::Config {
        field: field.to_owned(),
        message: message.into(),
    }
}

fn check_range(field: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), SimError> {
    if !(r[0].is_finite() && r[1].is_finite()) || r[0] > r[1] || r[0] < lo || r[1] > hi {
        return Err(bad(
            field,
            format!("must be [min, max] with {lo} <= min <= max <= {hi}, got [{}, {}]", r[0], r[1]),
        ));
    }
    Ok(())
}

fn check_value(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SimError> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(bad(field, format!("must be in [{lo}, {hi}], got {v}")));
    }
    Ok(())
}

impl SensorConfig {
    fn validate(&self, field: &str) -> Result<(), SimError> {
        if !(16..=4096).contains(&self.width) || !(16..=4096).contains(&self.height) {
            return Err(bad(
                &format!("{field}.width/height"),
                format!("must be 16..4096 pixels, got {}x{}", self.width, self.height),
            ));
        }
        check_value(&format!("{field}.hfov_deg"), self.hfov_deg, 20.0, 120.0)?;
        for (i, d) in self.distortion.iter().enumerate() {
            check_value(&format!("{field}.distortion[{i}]"), *d, -0.5, 0.5)?;
        }
        Ok(())
    }
}

impl SimConfig {
    /// Reads a YAML config (unknown fields are an error) and validates it.
    pub fn load(path: &Path) -> Result<SimConfig, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        let cfg: SimConfig = serde_norway::from_str(&text).map_err(|e| SimError::ConfigParse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Number of people this config renders.
    pub fn num_persons(&self) -> usize {
        self.persons.unwrap_or_else(|| self.scene.default_persons())
    }

    /// Checks every field; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        if let Some(p) = self.persons {
            if !(1..=4).contains(&p) {
                return Err(bad("persons", format!("must be 1 to 4, got {p}")));
            }
        }
        if !(1..=1000).contains(&self.frames) {
            return Err(bad("frames", format!("must be 1 to 1000, got {}", self.frames)));
        }
        check_value("fps", self.fps, 0.1, 240.0)?;
        let c = &self.cameras;
        if !(1..=10).contains(&c.count) {
            return Err(bad("cameras.count", format!("must be 1 to 10, got {}", c.count)));
        }
        check_range("cameras.distance_m", c.distance_m, 0.8, 8.0)?;
        check_range("cameras.height_m", c.height_m, 0.3, 4.0)?;
        check_value("cameras.look_at_height_m", c.look_at_height_m, 0.0, 3.0)?;
        check_value("cameras.azimuth_jitter_deg", c.azimuth_jitter_deg, 0.0, 45.0)?;
        check_value("cameras.look_at_jitter_m", c.look_at_jitter_m, 0.0, 1.0)?;
        c.color.validate("cameras.color")?;
        c.depth.validate("cameras.depth")?;
        for (i, v) in c.depth_offset_m.iter().enumerate() {
            check_value(&format!("cameras.depth_offset_m[{i}]"), *v, -0.3, 0.3)?;
        }
        for (i, v) in c.depth_rotation_deg.iter().enumerate() {
            check_value(&format!("cameras.depth_rotation_deg[{i}]"), *v, -10.0, 10.0)?;
        }
        check_value("cameras.depth_units_per_m", c.depth_units_per_m, 1.0, 10000.0)?;
        if c.max_depth_m * c.depth_units_per_m > 65535.0 {
            return Err(bad(
                "cameras.max_depth_m",
                format!("{} m at {} units/m does not fit uint16", c.max_depth_m, c.depth_units_per_m),
            ));
        }
        check_value("cameras.min_depth_m", c.min_depth_m, 0.0, 10.0)?;
        check_value("cameras.max_depth_m", c.max_depth_m, 0.1, 60.0)?;
        if c.min_depth_m >= c.max_depth_m {
            return Err(bad(
                "cameras.min_depth_m",
                format!("must be below max_depth_m ({} >= {})", c.min_depth_m, c.max_depth_m),
            ));
        }
        if !(1..=4).contains(&c.color_supersample) {
            return Err(bad(
                "cameras.color_supersample",
                format!("must be 1 to 4, got {}", c.color_supersample),
            ));
        }
        let p = &self.people;
        if p.poses.is_empty() {
            return Err(bad("people.poses", "needs at least one pose"));
        }
        check_range("people.height_m", p.height_m, 1.0, 2.3)?;
        check_value("people.shape_sigma", p.shape_sigma, 0.0, 3.0)?;
        check_range("people.girth_scale", p.girth_scale, 0.8, 1.25)?;
        check_value("people.placement_radius_m", p.placement_radius_m, 0.0, 3.0)?;
        check_value("people.min_separation_m", p.min_separation_m, 0.3, 3.0)?;
        check_value("people.walk_speed_mps", p.walk_speed_mps, 0.0, 3.0)?;
        let cl = &p.clothing;
        check_range("people.clothing.arm_offset_m", cl.arm_offset_m, 0.0, 0.05)?;
        check_range("people.clothing.torso_offset_m", cl.torso_offset_m, 0.0, 0.1)?;
        check_range("people.clothing.leg_offset_m", cl.leg_offset_m, 0.0, 0.1)?;
        check_range("people.clothing.hair_volume_m", cl.hair_volume_m, 0.0, 0.1)?;
        check_value("people.clothing.shoe_offset_m", cl.shoe_offset_m, 0.0, 0.05)?;
        if self.clutter.background_objects > 20 {
            return Err(bad(
                "clutter.background_objects",
                format!("at most 20, got {}", self.clutter.background_objects),
            ));
        }
        if self.clutter.occluders > 10 {
            return Err(bad("clutter.occluders", format!("at most 10, got {}", self.clutter.occluders)));
        }
        let n = &self.depth_noise;
        check_value("depth_noise.axial_sigma_base_m", n.axial_sigma_base_m, 0.0, 0.1)?;
        check_value("depth_noise.axial_sigma_quadratic_per_m", n.axial_sigma_quadratic_per_m, 0.0, 0.1)?;
        check_value("depth_noise.axial_sigma_angle_m", n.axial_sigma_angle_m, 0.0, 0.01)?;
        check_value("depth_noise.edge_relative_jump", n.edge_relative_jump, 0.001, 1.0)?;
        check_value("depth_noise.flying_pixel_prob", n.flying_pixel_prob, 0.0, 1.0)?;
        check_value("depth_noise.edge_dropout_prob", n.edge_dropout_prob, 0.0, 1.0)?;
        if n.flying_pixel_prob + n.edge_dropout_prob > 1.0 {
            return Err(bad(
                "depth_noise.edge_dropout_prob",
                "flying_pixel_prob + edge_dropout_prob must be at most 1",
            ));
        }
        check_value("depth_noise.min_signal", n.min_signal, 0.0, 1.0)?;
        check_value("depth_noise.full_signal", n.full_signal, 0.0, 1.0)?;
        if n.full_signal < n.min_signal {
            return Err(bad("depth_noise.full_signal", "must be at least min_signal"));
        }
        check_value("depth_noise.random_dropout_prob", n.random_dropout_prob, 0.0, 0.5)?;
        check_value("color_noise.sigma", self.color_noise.sigma, 0.0, 50.0)?;
        check_value("color_noise.vignetting", self.color_noise.vignetting, 0.0, 0.9)?;
        if !(1..=64).contains(&self.output.points_stride) {
            return Err(bad(
                "output.points_stride",
                format!("must be 1 to 64, got {}", self.output.points_stride),
            ));
        }
        Ok(())
    }
}
