//! Ground-truth-first synthetic scenes for fusion tests and benchmarks: people made of one
//! oriented box per body part standing on a floor in a walled room, optional clutter boxes,
//! ray-cast into registered RGB-D cameras. Every pixel's true part and person are known; the
//! "parser" output can be corrupted the ways real parsers fail (labels bleeding past the
//! silhouette onto the background, objects labelled as body parts) to exercise the refinement.
//!
//! World frame: Z up, metres. A person at yaw 0 faces +X, so their left is +Y.

use crate::calib::{PinholeCamera, RgbdCamera};
use crate::cloud::{LabelledPoint, NO_PERSON};
use crate::geom::{Isometry3, Matrix3, Point3, Vector3};
use crate::image::{DepthImage, Image, LabelImage};
use crate::parts::Part;
use rand::{Rng, SeedableRng};

/// An oriented box (yaw about Z only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    pub centre: Point3,
    pub half: Vector3,
    pub yaw: f64,
}

impl Block {
    /// Ray (origin, unit direction) entry distance, if it hits.
    fn hit(&self, o: &Point3, d: &Vector3) -> Option<f64> {
        let (s, c) = (-self.yaw).sin_cos();
        let rot = |v: Vector3| Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z);
        let ol = rot(o - self.centre);
        let dl = rot(*d);
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            if dl[k].abs() < 1e-12 {
                if ol[k].abs() > self.half[k] {
                    return None;
                }
                continue;
            }
            let a = (-self.half[k] - ol[k]) / dl[k];
            let b = (self.half[k] - ol[k]) / dl[k];
            let (a, b) = if a < b { (a, b) } else { (b, a) };
            t0 = t0.max(a);
            t1 = t1.min(b);
            if t0 > t1 {
                return None;
            }
        }
        (t0 > 1e-6).then_some(t0)
    }
}

/// A box person: one block per body part.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxPerson {
    pub parts: Vec<(Part, Block)>,
}

impl BoxPerson {
    /// A standing person of height ~`height_m` at floor position (x, y), facing `yaw`.
    pub fn standing(x: f64, y: f64, yaw: f64, height_m: f64) -> BoxPerson {
        let k = height_m / 1.75;
        let (s, c) = yaw.sin_cos();
        // (part, local centre (forward, left, up), half extents (forward, left, up)), at 1.75 m.
        let spec: [(Part, [f64; 3], [f64; 3]); 14] = [
            (Part::Head, [0.0, 0.0, 1.625], [0.09, 0.08, 0.115]),
            (Part::Torso, [0.0, 0.0, 1.18], [0.11, 0.17, 0.28]),
            (Part::UpperArmLeft, [0.0, 0.23, 1.29], [0.05, 0.05, 0.15]),
            (Part::UpperArmRight, [0.0, -0.23, 1.29], [0.05, 0.05, 0.15]),
            (Part::LowerArmLeft, [0.0, 0.23, 1.01], [0.045, 0.045, 0.13]),
            (Part::LowerArmRight, [0.0, -0.23, 1.01], [0.045, 0.045, 0.13]),
            (Part::HandLeft, [0.0, 0.23, 0.82], [0.03, 0.045, 0.06]),
            (Part::HandRight, [0.0, -0.23, 0.82], [0.03, 0.045, 0.06]),
            (Part::UpperLegLeft, [0.0, 0.09, 0.69], [0.07, 0.07, 0.21]),
            (Part::UpperLegRight, [0.0, -0.09, 0.69], [0.07, 0.07, 0.21]),
            (Part::LowerLegLeft, [0.0, 0.09, 0.28], [0.055, 0.055, 0.2]),
            (Part::LowerLegRight, [0.0, -0.09, 0.28], [0.055, 0.055, 0.2]),
            (Part::FootLeft, [0.06, 0.09, 0.04], [0.12, 0.05, 0.04]),
            (Part::FootRight, [0.06, -0.09, 0.04], [0.12, 0.05, 0.04]),
        ];
        let parts = spec
            .iter()
            .map(|(p, l, h)| {
                let (f, lt, u) = (l[0] * k, l[1] * k, l[2] * k);
                let centre = Point3::new(x + c * f - s * lt, y + s * f + c * lt, u);
                (
                    *p,
                    Block {
                        centre,
                        half: Vector3::new(h[0] * k, h[1] * k, h[2] * k),
                        yaw,
                    },
                )
            })
            .collect();
        BoxPerson { parts }
    }
}

/// A scene: people, clutter boxes (not people), a floor at z = 0 and four walls.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub persons: Vec<BoxPerson>,
    pub clutter: Vec<Block>,
    /// Walls at x = ±room_half_m and y = ±room_half_m.
    pub room_half_m: f64,
}

/// How the simulated parser and detector err.
#[derive(Clone, Debug, PartialEq)]
pub struct ParserFaults {
    /// Body labels spread this many pixels past each person's silhouette (onto what is behind).
    pub bleed_px: u32,
    /// Clutter pixels labelled as this part (e.g. a robot taken for a torso).
    pub clutter_as: Option<Part>,
    /// Depth noise, metres (σ of a Gaussian along the ray), with this RNG seed.
    pub depth_noise_m: f64,
    pub seed: u64,
}

impl Default for ParserFaults {
    fn default() -> Self {
        Self {
            bleed_px: 0,
            clutter_as: None,
            depth_noise_m: 0.0,
            seed: 7,
        }
    }
}

/// One rendered view.
#[derive(Clone, Debug)]
pub struct SyntheticView {
    pub camera: RgbdCamera,
    pub depth: DepthImage,
    /// The simulated parser output (canonical part ids).
    pub labels: LabelImage,
    pub gt_parts: LabelImage,
    /// 0 = nobody, k + 1 = person k.
    pub gt_instances: LabelImage,
    /// Back-projected points (world) labelled by `labels`, camera index set.
    pub points: Vec<LabelledPoint>,
    /// True (part, person) of each point ([`NO_PERSON`] for background).
    pub truth: Vec<(u8, u16)>,
    /// Depth pixel index (v·width + u) of each point.
    pub pixel: Vec<u32>,
    /// Per person: the 2D box of their pixels (x0, y0, x1, y1), padded by 4 px; `None` unseen.
    pub detections: Vec<Option<[f32; 4]>>,
}

/// A registered camera at `eye` looking at `target` (world Z up), `width`×`height`, 60° wide.
pub fn look_at_camera(id: &str, eye: Point3, target: Point3, width: u32, height: u32) -> RgbdCamera {
    let f = (target - eye).normalize();
    let up = Vector3::z();
    let x = f.cross(&up).normalize();
    let y = f.cross(&x);
    let r = Matrix3::from_columns(&[x, y, f]);
    let world_from_color = crate::geom::isometry_from_rt(&r, &eye.coords);
    let fx = width as f64 / (2.0 * (30f64.to_radians()).tan());
    let cam = PinholeCamera::new(width, height, fx, fx, (width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    RgbdCamera {
        id: id.into(),
        color: cam.clone(),
        depth: cam,
        color_from_depth: Isometry3::identity(),
        world_from_color,
        depth_units_per_m: 1000.0,
        registered: true,
    }
}

/// `n` cameras on a circle of `radius_m` around the origin at height 1.6 m, looking at (0, 0, 1).
pub fn ring_cameras(n: usize, radius_m: f64, width: u32, height: u32) -> Vec<RgbdCamera> {
    (0..n)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / n as f64 + 0.3;
            look_at_camera(
                &format!("cam{i}"),
                Point3::new(radius_m * a.cos(), radius_m * a.sin(), 1.6),
                Point3::new(0.0, 0.0, 1.0),
                width,
                height,
            )
        })
        .collect()
}

enum Hit {
    Part(u8, u16),
    Clutter,
    Background,
}

/// Renders the scene into `camera` (index `camera_index` in the rig).
pub fn render(scene: &Scene, camera: &RgbdCamera, camera_index: u8, faults: &ParserFaults) -> SyntheticView {
    let (w, h) = (camera.depth.width, camera.depth.height);
    let mut depth: DepthImage = Image::new(w, h, 1);
    let mut gt_parts: LabelImage = Image::new(w, h, 1);
    let mut gt_instances: LabelImage = Image::new(w, h, 1);
    let mut clutter_mask = vec![false; (w * h) as usize];
    let mut hits: Vec<Option<Point3>> = vec![None; (w * h) as usize];
    let world_from_cam = camera.world_from_depth();
    let o = Point3::from(world_from_cam.translation.vector);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(faults.seed ^ (camera_index as u64 * 0x9e37));
    for v in 0..h {
        for u in 0..w {
            let ray_cam = camera.depth.ray(&crate::geom::Point2::new(u as f64, v as f64));
            let d = (world_from_cam.rotation * ray_cam).normalize();
            let mut best = f64::INFINITY;
            let mut what = Hit::Background;
            for (pi, person) in scene.persons.iter().enumerate() {
                for (part, b) in &person.parts {
                    if let Some(t) = b.hit(&o, &d) {
                        if t < best {
                            best = t;
                            what = Hit::Part(part.id(), pi as u16);
                        }
                    }
                }
            }
            for b in &scene.clutter {
                if let Some(t) = b.hit(&o, &d) {
                    if t < best {
                        best = t;
                        what = Hit::Clutter;
                    }
                }
            }
            // Floor and walls.
            if d.z < -1e-9 {
                let t = -o.z / d.z;
                if t < best {
                    best = t;
                    what = Hit::Background;
                }
            }
            for k in 0..2 {
                for s in [-1.0, 1.0] {
                    if d[k].abs() > 1e-9 {
                        let t = (s * scene.room_half_m - o[k]) / d[k];
                        if t > 0.0 && t < best {
                            best = t;
                            what = Hit::Background;
                        }
                    }
                }
            }
            if !best.is_finite() {
                continue;
            }
            let mut p = o + d * best;
            if faults.depth_noise_m > 0.0 {
                let n: f64 = rng.sample(rand_distr::StandardNormal);
                p += d * (n * faults.depth_noise_m);
            }
            let z = (world_from_cam.inverse() * p).z;
            if z <= 0.0 || z * camera.depth_units_per_m > 65535.0 {
                continue;
            }
            let i = (v * w + u) as usize;
            depth.data[i] = (z * camera.depth_units_per_m).round() as u16;
            hits[i] = Some(p);
            match what {
                Hit::Part(part, person) => {
                    gt_parts.data[i] = part;
                    gt_instances.data[i] = (person + 1).min(255) as u8;
                }
                Hit::Clutter => clutter_mask[i] = true,
                Hit::Background => {}
            }
        }
    }
    // The parser: truth, bled past the silhouettes, clutter taken for a part.
    let mut labels = gt_parts.clone();
    for _ in 0..faults.bleed_px {
        let prev = labels.clone();
        for v in 0..h {
            for u in 0..w {
                if prev.get(u, v) != 0 {
                    continue;
                }
                let mut l = 0;
                for (du, dv) in [(1i32, 0i32), (-1, 0), (0, 1), (0, -1)] {
                    let (uu, vv) = (u as i32 + du, v as i32 + dv);
                    if uu >= 0 && vv >= 0 && (uu as u32) < w && (vv as u32) < h && prev.get(uu as u32, vv as u32) != 0 {
                        l = prev.get(uu as u32, vv as u32);
                        break;
                    }
                }
                labels.set(u, v, l);
            }
        }
    }
    if let Some(p) = faults.clutter_as {
        for (i, c) in clutter_mask.iter().enumerate() {
            if *c {
                labels.data[i] = p.id();
            }
        }
    }
    let mut points = Vec::new();
    let mut truth = Vec::new();
    let mut pixel = Vec::new();
    for (i, hp) in hits.iter().enumerate() {
        if let Some(p) = hp {
            points.push(LabelledPoint {
                p_world: [p.x as f32, p.y as f32, p.z as f32],
                rgb: [128, 128, 128],
                part: labels.data[i],
                person: NO_PERSON,
                camera: camera_index,
            });
            let inst = gt_instances.data[i];
            truth.push((gt_parts.data[i], if inst == 0 { NO_PERSON } else { inst as u16 - 1 }));
            pixel.push(i as u32);
        }
    }
    let mut detections: Vec<Option<[f32; 4]>> = vec![None; scene.persons.len()];
    for v in 0..h {
        for u in 0..w {
            let inst = gt_instances.get(u, v);
            if inst == 0 {
                continue;
            }
            let d = &mut detections[inst as usize - 1];
            let (x, y) = (u as f32, v as f32);
            *d = Some(match d {
                None => [x, y, x, y],
                Some(b) => [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)],
            });
        }
    }
    for b in detections.iter_mut().flatten() {
        *b = [
            (b[0] - 4.0).max(0.0),
            (b[1] - 4.0).max(0.0),
            (b[2] + 4.0).min(w as f32 - 1.0),
            (b[3] + 4.0).min(h as f32 - 1.0),
        ];
    }
    SyntheticView {
        camera: camera.clone(),
        depth,
        labels,
        gt_parts,
        gt_instances,
        points,
        truth,
        pixel,
        detections,
    }
}

/// The fusion inputs of rendered views with their detection boxes (`dets[i]` for `views[i]`,
/// camera index = position).
pub fn view_inputs<'a>(views: &'a [SyntheticView], dets: &'a [Vec<[f32; 4]>]) -> Vec<super::ViewInput<'a>> {
    views
        .iter()
        .zip(dets)
        .enumerate()
        .map(|(i, (v, d))| super::ViewInput {
            camera_index: i as u8,
            camera: &v.camera,
            labels: Some(&v.labels),
            detections: d,
            points: &v.points,
            soft: &[],
        })
        .collect()
}

impl SyntheticView {
    /// The detections that were found (persons in view), as fusion takes them.
    pub fn detection_boxes(&self) -> Vec<[f32; 4]> {
        self.detections.iter().flatten().copied().collect()
    }
}
