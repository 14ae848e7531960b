//! People: sampled adult shapes, named-joint poses (standing, walking, reaching, arms crossed,
//! crouching) that vary smoothly over time, placement on the floor, and the clothed/haired
//! offset surface that is rendered (the ground truth stays the naked body).
//!
//! Poses are set on named joints: for each limb bone (hip→knee, knee→ankle, shoulder→elbow,
//! elbow→wrist) a target direction in the person's own frame (forward, left, up) is turned into
//! the joint's local axis-angle given its parent's posed rotation (minimal rotation from the rest
//! bone direction); spine joints get a forward lean and twist, the neck a head turn, ankles keep
//! the feet level. Joint names are looked up in the model (Anny bone names, or SMPL-X names).

use super::config::{PeopleConfig, PoseKind};
use super::mesh::{ir_from_rgb, vertex_normals, Material, Mesh, Pattern};
use super::SimError;
use crate::body::{BodyModel, BodyParams};
use crate::geom::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use crate::parts::Part;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::PI;

/// Joint indices the poses need, looked up by name; `[0]` = left, `[1]` = right (the person's own).
#[derive(Clone, Debug)]
pub struct Skeleton {
    pub root: usize,
    pub spine: Vec<usize>,
    pub neck: Option<usize>,
    pub head: usize,
    pub hip: [usize; 2],
    pub knee: [usize; 2],
    pub ankle: [usize; 2],
    pub shoulder: [usize; 2],
    pub elbow: [usize; 2],
    pub wrist: [usize; 2],
    pub eyes: Vec<usize>,
    /// Joints in an order where parents come first.
    pub order: Vec<usize>,
    /// The person's own axes in the model frame.
    pub forward: Vector3,
    pub left: Vector3,
    pub up: Vector3,
}

fn find(model: &BodyModel, names: &[&str]) -> Option<usize> {
    names.iter().find_map(|n| model.joint_index(n))
}

fn snap_axis(v: Vector3) -> Vector3 {
    let i = v.iamax();
    let mut a = Vector3::zeros();
    a[i] = v[i].signum();
    a
}

impl Skeleton {
    /// Looks up the joints by name (Anny bone names, then SMPL-X names).
    pub fn from_model(model: &BodyModel) -> Result<Skeleton, SimError> {
        let need = |what: &str, names: &[&str]| {
            find(model, names).ok_or_else(|| SimError::Model {
                message: format!("the body model has no {what} joint (looked for {names:?})"),
            })
        };
        let hip = [
            need("left hip", &["upperleg01.L", "left_hip"])?,
            need("right hip", &["upperleg01.R", "right_hip"])?,
        ];
        let knee = [
            need("left knee", &["lowerleg01.L", "left_knee"])?,
            need("right knee", &["lowerleg01.R", "right_knee"])?,
        ];
        let ankle = [
            need("left ankle", &["foot.L", "left_ankle"])?,
            need("right ankle", &["foot.R", "right_ankle"])?,
        ];
        let shoulder = [
            need("left shoulder", &["upperarm01.L", "left_shoulder"])?,
            need("right shoulder", &["upperarm01.R", "right_shoulder"])?,
        ];
        let elbow = [
            need("left elbow", &["lowerarm01.L", "left_elbow"])?,
            need("right elbow", &["lowerarm01.R", "right_elbow"])?,
        ];
        let wrist = [
            need("left wrist", &["wrist.L", "left_wrist"])?,
            need("right wrist", &["wrist.R", "right_wrist"])?,
        ];
        let head = need("head", &["head"])?;
        let neck = find(model, &["neck01", "neck"]);
        let spine: Vec<usize> = ["spine04", "spine03", "spine02", "spine01", "spine1", "spine2", "spine3"]
            .iter()
            .filter_map(|n| model.joint_index(n))
            .collect();
        let eyes: Vec<usize> = ["eye.L", "eye.R", "left_eye_smplhf", "right_eye_smplhf"]
            .iter()
            .filter_map(|n| model.joint_index(n))
            .collect();
        let parents = model.parents();
        let root = parents.iter().position(|p| p.is_none()).unwrap_or(0);
        // Parent-first order (breadth first from the root).
        let mut order = vec![root];
        let mut k = 0;
        while k < order.len() {
            let j = order[k];
            for (c, p) in parents.iter().enumerate() {
                if *p == Some(j) {
                    order.push(c);
                }
            }
            k += 1;
        }
        if order.len() != model.num_joints() {
            return Err(SimError::Model {
                message: "the body model's kinematic tree is not connected".into(),
            });
        }
        let rest = model.forward(&BodyParams::zeros(model)).joints;
        let up = snap_axis(rest[head] - rest[root]);
        let left = snap_axis(rest[hip[0]] - rest[hip[1]]);
        if up.dot(&left).abs() > 0.5 {
            return Err(SimError::Model {
                message: "cannot tell the body model's up and left axes apart".into(),
            });
        }
        let forward = left.cross(&up);
        Ok(Skeleton {
            root,
            spine,
            neck,
            head,
            hip,
            knee,
            ankle,
            shoulder,
            elbow,
            wrist,
            eyes,
            order,
            forward,
            left,
            up,
        })
    }

    /// Rotation taking the model frame to the world with the person facing +x (before yaw):
    /// forward → x, left → y, up → z.
    pub fn world_from_model_axes(&self) -> Matrix3 {
        Matrix3::from_rows(&[self.forward.transpose(), self.left.transpose(), self.up.transpose()])
    }
}

/// A walk along a circle (any sequence length stays in the room).
#[derive(Clone, Debug)]
pub struct Walk {
    pub centre: (f64, f64),
    pub radius_m: f64,
    pub angle0: f64,
    /// +1 counter-clockwise, −1 clockwise.
    pub direction: f64,
    pub speed_mps: f64,
}

/// What a person looks like: clothing offsets and materials.
#[derive(Clone, Debug)]
pub struct Look {
    pub arm_offset_m: f64,
    pub torso_offset_m: f64,
    pub leg_offset_m: f64,
    pub hair_volume_m: f64,
    pub shoe_offset_m: f64,
    pub long_sleeves: bool,
    pub shorts: bool,
    /// shirt, trousers, skin, hair, shoes, eyes.
    pub materials: [Material; 6],
}

/// Everything sampled about one person.
#[derive(Clone, Debug)]
pub struct PersonPlan {
    pub id: usize,
    pub pose: PoseKind,
    pub betas: Vec<f64>,
    pub xy: (f64, f64),
    pub yaw: f64,
    pub walk: Option<Walk>,
    pub phase: f64,
    /// Reaching with the right arm (else left).
    pub reach_right: bool,
    pub look: Look,
    /// Stature of the naked rest body, metres.
    pub stature_m: f64,
    /// Girth scale per canonical part (index = part id), outside the model's shape space.
    pub girth: [f64; crate::parts::NUM_PARTS],
}

impl PersonPlan {
    /// Position on the floor and facing (yaw about z) at time `t_s`.
    pub fn placement_at(&self, t_s: f64) -> (f64, f64, f64) {
        match &self.walk {
            Some(w) => {
                let a = w.angle0 + w.direction * w.speed_mps * t_s / w.radius_m;
                (
                    w.centre.0 + w.radius_m * a.cos(),
                    w.centre.1 + w.radius_m * a.sin(),
                    a + w.direction * PI / 2.0,
                )
            }
            None => (self.xy.0, self.xy.1, self.yaw),
        }
    }
}

const SHIRTS: [[f32; 3]; 12] = [
    [0.70, 0.12, 0.12],
    [0.12, 0.16, 0.35],
    [0.88, 0.88, 0.86],
    [0.50, 0.50, 0.52],
    [0.20, 0.45, 0.25],
    [0.85, 0.70, 0.20],
    [0.50, 0.65, 0.85],
    [0.10, 0.10, 0.11],
    [0.40, 0.20, 0.50],
    [0.85, 0.45, 0.15],
    [0.75, 0.55, 0.60],
    [0.30, 0.55, 0.55],
];
const TROUSERS: [[f32; 3]; 6] = [
    [0.18, 0.25, 0.42],
    [0.08, 0.08, 0.09],
    [0.60, 0.53, 0.38],
    [0.35, 0.35, 0.37],
    [0.30, 0.22, 0.15],
    [0.25, 0.33, 0.50],
];
const SKIN: [[f32; 3]; 6] = [
    [0.96, 0.80, 0.69],
    [0.90, 0.72, 0.60],
    [0.80, 0.60, 0.45],
    [0.65, 0.46, 0.33],
    [0.50, 0.34, 0.23],
    [0.36, 0.24, 0.16],
];
const HAIR: [[f32; 3]; 6] = [
    [0.06, 0.05, 0.05],
    [0.20, 0.13, 0.08],
    [0.38, 0.25, 0.14],
    [0.72, 0.60, 0.38],
    [0.58, 0.58, 0.58],
    [0.45, 0.18, 0.08],
];
const SHOES: [[f32; 3]; 4] = [[0.07, 0.07, 0.07], [0.85, 0.85, 0.85], [0.35, 0.22, 0.12], [0.25, 0.25, 0.30]];

fn darker(c: [f32; 3], f: f32) -> [f32; 3] {
    c.map(|x| x * f)
}

fn sample_look(cfg: &PeopleConfig, rng: &mut ChaCha8Rng) -> Look {
    let u = |r: [f64; 2], rng: &mut ChaCha8Rng| if r[1] > r[0] { rng.random_range(r[0]..=r[1]) } else { r[0] };
    let cl = &cfg.clothing;
    let shirt_c = SHIRTS[rng.random_range(0..SHIRTS.len())];
    let shirt = match rng.random_range(0..4) {
        0 => Material::solid(shirt_c).with_pattern(darker(shirt_c, 0.9), Pattern::Noise { scale_m: 0.03 }),
        1 => {
            let alt = SHIRTS[rng.random_range(0..SHIRTS.len())];
            Material::solid(shirt_c).with_pattern(
                alt,
                Pattern::Stripes {
                    period_m: rng.random_range(0.02..0.06),
                    axis: [0.0, 0.0, 1.0],
                },
            )
        }
        2 => Material::solid(shirt_c).with_pattern(
            darker(shirt_c, 0.6),
            Pattern::Checker {
                size_m: rng.random_range(0.02..0.05),
            },
        ),
        _ => Material::solid(shirt_c).with_pattern(darker(shirt_c, 0.75), Pattern::Noise { scale_m: 0.08 }),
    };
    let tr = TROUSERS[rng.random_range(0..TROUSERS.len())];
    let trousers = Material::solid(tr).with_pattern(darker(tr, 0.8), Pattern::Noise { scale_m: 0.02 });
    let sk = SKIN[rng.random_range(0..SKIN.len())];
    let mut skin = Material::solid(sk)
        .with_pattern(darker(sk, 0.92), Pattern::Noise { scale_m: 0.02 })
        .with_specular(0.05);
    let lum = 0.3 * sk[0] + 0.59 * sk[1] + 0.11 * sk[2];
    skin.ir_reflectivity = 0.4 + 0.25 * lum;
    let hc = HAIR[rng.random_range(0..HAIR.len())];
    let hair = Material::solid(hc)
        .with_pattern(darker(hc, 0.7), Pattern::Noise { scale_m: 0.01 })
        .with_specular(0.1);
    let sh = SHOES[rng.random_range(0..SHOES.len())];
    let shoes = Material::solid(sh).with_specular(0.2);
    let mut eyes = Material::solid([0.12, 0.08, 0.07]);
    eyes.ir_reflectivity = ir_from_rgb([0.3, 0.3, 0.3]);
    let (enabled, scale) = (cl.enabled, if cl.enabled { 1.0 } else { 0.0 });
    Look {
        arm_offset_m: scale * u(cl.arm_offset_m, rng),
        torso_offset_m: scale * u(cl.torso_offset_m, rng),
        leg_offset_m: scale * u(cl.leg_offset_m, rng),
        hair_volume_m: scale * u(cl.hair_volume_m, rng),
        shoe_offset_m: scale * cl.shoe_offset_m,
        long_sleeves: enabled && rng.random_bool(0.5),
        shorts: enabled && rng.random_bool(0.15),
        materials: [shirt, trousers, skin, hair, shoes, eyes],
    }
}

fn stature(model: &BodyModel, skel: &Skeleton, betas: &[f64]) -> f64 {
    let mut p = BodyParams::zeros(model);
    p.betas = betas.to_vec();
    let v = model.forward(&p).vertices;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in &v {
        let h = x.coords.dot(&skel.up);
        lo = lo.min(h);
        hi = hi.max(h);
    }
    hi - lo
}

/// Samples adult shape coefficients: the first coefficient (mostly size/age in the Anny export)
/// is re-drawn until the stature lies in `height_m`; the others are N(0, shape_sigma²), clamped to ±2.5.
pub fn sample_betas(model: &BodyModel, skel: &Skeleton, cfg: &PeopleConfig, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64) {
    let n = model.num_betas();
    let normal = Normal::new(0.0, cfg.shape_sigma.max(1e-9)).ok();
    let mut best: Option<(f64, Vec<f64>, f64)> = None;
    let target = 0.5 * (cfg.height_m[0] + cfg.height_m[1]);
    for _ in 0..60 {
        let mut b: Vec<f64> = (0..n)
            .map(|_| normal.as_ref().map(|d| d.sample(&mut *rng)).unwrap_or(0.0).clamp(-2.5, 2.5))
            .collect();
        if let Some(b0) = b.first_mut() {
            *b0 = rng.random_range(-2.0..2.0);
        }
        let h = stature(model, skel, &b);
        if h >= cfg.height_m[0] && h <= cfg.height_m[1] {
            return (b, h);
        }
        let miss = (h - target).abs();
        if best.as_ref().is_none_or(|(m, _, _)| miss < *m) {
            best = Some((miss, b, h));
        }
    }
    let (_, b, h) = best.unwrap_or((0.0, vec![0.0; n], 0.0));
    (b, h)
}

/// Samples `count` people: shapes, poses, looks; two people stand close (the interaction case).
pub fn sample_people(model: &BodyModel, skel: &Skeleton, cfg: &PeopleConfig, count: usize, rng: &mut ChaCha8Rng) -> Vec<PersonPlan> {
    let mut people: Vec<PersonPlan> = Vec::with_capacity(count);
    for id in 0..count {
        let pose = cfg.poses[rng.random_range(0..cfg.poses.len())];
        let (betas, stature_m) = sample_betas(model, skel, cfg, rng);
        // Placement: the first near the centre, the second close to the first, others free.
        let mut xy = (0.0, 0.0);
        let mut yaw = rng.random_range(-PI..PI);
        for attempt in 0..200 {
            xy = if id == 0 {
                let r = cfg.placement_radius_m * 0.4 * rng.random::<f64>().sqrt();
                let a = rng.random_range(0.0..2.0 * PI);
                (r * a.cos(), r * a.sin())
            } else if id == 1 {
                let d = cfg.min_separation_m + rng.random_range(0.0..0.25);
                let a = rng.random_range(0.0..2.0 * PI);
                (people[0].xy.0 + d * a.cos(), people[0].xy.1 + d * a.sin())
            } else {
                let r = cfg.placement_radius_m * (0.5 + 0.5 * rng.random::<f64>().sqrt());
                let a = rng.random_range(0.0..2.0 * PI);
                (r * a.cos(), r * a.sin())
            };
            let sep = cfg.min_separation_m + if id >= 2 { 0.1 } else { 0.0 };
            if people.iter().all(|p| (p.xy.0 - xy.0).hypot(p.xy.1 - xy.1) >= sep) || attempt == 199 {
                break;
            }
        }
        if id == 1 && rng.random_bool(0.6) {
            // Face each other, more or less.
            let (dx, dy) = (people[0].xy.0 - xy.0, people[0].xy.1 - xy.1);
            yaw = dy.atan2(dx) + rng.random_range(-0.5..0.5);
        }
        let walk = (pose == PoseKind::Walking && cfg.motion).then(|| {
            let radius_m = rng.random_range(0.8..1.5);
            let direction = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            // Start at xy facing yaw: the circle's centre is to the side.
            let angle0 = yaw - direction * PI / 2.0;
            Walk {
                centre: (xy.0 - radius_m * angle0.cos(), xy.1 - radius_m * angle0.sin()),
                radius_m,
                angle0,
                direction,
                speed_mps: cfg.walk_speed_mps,
            }
        });
        let look = sample_look(cfg, rng);
        let mut girth = [1.0; crate::parts::NUM_PARTS];
        for part in [
            Part::Torso,
            Part::UpperArmLeft,
            Part::LowerArmLeft,
            Part::UpperLegLeft,
            Part::LowerLegLeft,
        ] {
            let [lo, hi] = cfg.girth_scale;
            let (g, g_other) = if hi > lo {
                let g = rng.random_range(lo..=hi);
                // Left and right differ a little, as real bodies do.
                (g, (g + rng.random_range(-0.01..0.01)).clamp(lo, hi))
            } else {
                (lo, lo)
            };
            girth[part.mirrored().id() as usize] = g_other;
            girth[part.id() as usize] = g;
        }
        people.push(PersonPlan {
            id,
            pose,
            betas,
            xy,
            yaw,
            walk,
            phase: rng.random_range(0.0..2.0 * PI),
            reach_right: rng.random_bool(0.5),
            look,
            stature_m,
            girth,
        });
    }
    people
}

/// Target bone directions (forward, left, up) for the person's left side; the right side mirrors `left`.
#[derive(Clone, Copy, Debug)]
struct LimbTargets {
    thigh: [Vector3; 2],
    shin: [Vector3; 2],
    upper_arm: [Vector3; 2],
    forearm: [Vector3; 2],
    lean: f64,
    twist: f64,
    head_turn: f64,
}

/// Direction rotated forward by `a` from straight down, with a sideways component.
fn down_fwd(a: f64, side: f64) -> Vector3 {
    Vector3::new(a.sin(), side, -a.cos())
}

fn targets(plan: &PersonPlan, t_s: f64) -> LimbTargets {
    let w = 2.0 * PI * 0.3 * t_s + plan.phase;
    let sway = w.sin();
    let stand_arm = |k: f64| down_fwd(0.08 + 0.05 * (w + k).sin(), 0.3);
    let stand_fore = |k: f64| down_fwd(0.35 + 0.1 * (w + k).sin(), 0.15);
    let mut t = LimbTargets {
        thigh: [down_fwd(0.0, 0.07); 2],
        shin: [down_fwd(0.0, 0.03); 2],
        upper_arm: [stand_arm(0.0), stand_arm(1.0)],
        forearm: [stand_fore(0.5), stand_fore(1.5)],
        lean: 0.03 * sway,
        twist: 0.0,
        head_turn: 0.3 * (0.5 * w).sin(),
    };
    match plan.pose {
        PoseKind::Standing => {}
        PoseKind::Walking => {
            let speed = plan.walk.as_ref().map(|w| w.speed_mps).unwrap_or(0.5);
            let phi = 2.0 * PI * (0.5 + 0.8 * speed) * t_s + plan.phase;
            for side in 0..2 {
                let p = phi + side as f64 * PI;
                let a = 0.38 * p.sin();
                let knee = 0.1 + 0.6 * p.cos().max(0.0).powf(1.5);
                t.thigh[side] = down_fwd(a, 0.06);
                t.shin[side] = down_fwd(a - knee, 0.03);
                let arm = -0.3 * p.sin();
                t.upper_arm[side] = down_fwd(arm, 0.22);
                t.forearm[side] = down_fwd(arm + 0.35, 0.12);
            }
            t.lean = 0.06;
            t.head_turn = 0.1 * (0.5 * w).sin();
        }
        PoseKind::Reaching => {
            let e = 0.75 + 0.25 * sway;
            let s = if plan.reach_right { 1 } else { 0 };
            let a = 0.5 + 0.95 * e;
            t.upper_arm[s] = down_fwd(a, 0.02);
            t.forearm[s] = down_fwd(a + 0.15 + 0.5 * (1.0 - e), -0.05);
            t.lean = 0.12 * e;
            t.twist = if plan.reach_right { -0.15 } else { 0.15 } * e;
            t.head_turn = -0.5 * t.twist;
        }
        PoseKind::ArmsCrossed => {
            t.upper_arm = [down_fwd(0.6, 0.12); 2];
            t.forearm = [Vector3::new(0.45, -1.0, 0.12), Vector3::new(0.5, -1.0, 0.26)];
            t.lean = 0.02 * sway;
        }
        PoseKind::Crouching => {
            let c = 0.8 + 0.2 * sway;
            t.thigh = [down_fwd(1.3 * c, 0.32); 2];
            t.shin = [down_fwd(-0.45 * c, 0.1); 2];
            t.lean = 0.5 * c;
            t.upper_arm = [down_fwd(0.6, 0.18), down_fwd(0.7, 0.18)];
            t.forearm = [down_fwd(1.25, 0.0), down_fwd(1.1, 0.05)];
            t.head_turn = 0.2 * (0.5 * w).sin();
        }
    }
    t
}

fn rotation_between(a: &Vector3, b: &Vector3) -> Matrix3 {
    UnitQuaternion::rotation_between(a, b)
        .map(|q| q.to_rotation_matrix().into_inner())
        .unwrap_or_else(|| {
            if a.dot(b) >= 0.0 {
                Matrix3::identity()
            } else {
                Rotation3::from_axis_angle(&Vector3::z_axis(), PI).into_inner()
            }
        })
}

fn axis_angle(r: &Matrix3) -> Vector3 {
    Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

/// The joints of a body with these shape coefficients at zero pose (what [`pose_at`] needs).
pub fn rest_joints(model: &BodyModel, betas: &[f64]) -> Vec<Point3> {
    let mut params = BodyParams::zeros(model);
    params.betas = betas.to_vec();
    model.forward(&params).joints
}

/// The person's body parameters at time `t_s` (translation not yet set: see [`place_on_floor`]).
/// `rest_joints` are the joints of this person's shape at zero pose.
pub fn pose_at(model: &BodyModel, skel: &Skeleton, plan: &PersonPlan, rest_joints: &[Point3], t_s: f64) -> BodyParams {
    let tg = targets(plan, t_s);
    let nj = model.num_joints();
    let parents = model.parents();
    let mut local = vec![Matrix3::identity(); nj];
    let mut global = vec![Matrix3::identity(); nj];
    let to_model = |d: &Vector3, side: usize| {
        let l = if side == 0 { d.y } else { -d.y };
        (skel.forward * d.x + skel.left * l + skel.up * d.z).normalize()
    };
    let n_spine = skel.spine.len().max(1) as f64;
    for &j in &skel.order {
        let gp = parents[j].map(|p| global[p]).unwrap_or_else(Matrix3::identity);
        let mut r = Matrix3::identity();
        if skel.spine.contains(&j) {
            r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(skel.left), tg.lean / n_spine).into_inner()
                * Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(skel.up), tg.twist / n_spine).into_inner();
        } else if Some(j) == skel.neck {
            r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(skel.up), tg.head_turn).into_inner();
        }
        for side in 0..2 {
            let bones = [
                (skel.hip[side], skel.knee[side], tg.thigh[side]),
                (skel.knee[side], skel.ankle[side], tg.shin[side]),
                (skel.shoulder[side], skel.elbow[side], tg.upper_arm[side]),
                (skel.elbow[side], skel.wrist[side], tg.forearm[side]),
            ];
            for (bj, bc, target) in bones {
                if bj == j {
                    let d_rest = rest_joints[bc] - rest_joints[bj];
                    if d_rest.norm() > 1e-6 {
                        let want = gp.transpose() * to_model(&target, side);
                        r = rotation_between(&d_rest.normalize(), &want);
                    }
                }
            }
            if skel.ankle[side] == j {
                // Keep the foot level: undo the leg's rotation.
                r = gp.transpose();
            }
        }
        local[j] = r;
        global[j] = gp * r;
    }
    let (_, _, yaw) = plan.placement_at(t_s);
    let r0 = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).into_inner() * skel.world_from_model_axes();
    local[skel.root] = r0 * local[skel.root];
    let mut params = BodyParams::zeros(model);
    params.betas = plan.betas.clone();
    params.pose = local.iter().map(axis_angle).collect();
    params
}

/// A person at one instant: the naked body (ground truth) in the world.
#[derive(Clone, Debug)]
pub struct PersonState {
    pub id: usize,
    pub params: BodyParams,
    pub vertices: Vec<Point3>,
    pub joints: Vec<Point3>,
}

/// The bone axis (proximal joint, distal joint) a part's girth scales about.
fn part_axis(skel: &Skeleton, part: Part) -> Option<(usize, usize)> {
    let s = |side: crate::parts::Side| if side == crate::parts::Side::Right { 1 } else { 0 };
    Some(match part {
        Part::Torso => (skel.root, skel.neck.unwrap_or(skel.head)),
        Part::UpperArmLeft | Part::UpperArmRight => (skel.shoulder[s(part.side())], skel.elbow[s(part.side())]),
        Part::LowerArmLeft | Part::LowerArmRight => (skel.elbow[s(part.side())], skel.wrist[s(part.side())]),
        Part::UpperLegLeft | Part::UpperLegRight => (skel.hip[s(part.side())], skel.knee[s(part.side())]),
        Part::LowerLegLeft | Part::LowerLegRight => (skel.knee[s(part.side())], skel.ankle[s(part.side())]),
        _ => return None,
    })
}

/// Scales each vertex's distance from its part's bone axis by the (smoothed) girth field.
fn apply_girth(model: &BodyModel, skel: &Skeleton, dressing: &Dressing, vertices: &mut [Point3], joints: &[Point3]) {
    for ((v, part), g) in vertices.iter_mut().zip(model.vertex_parts()).zip(&dressing.girth_field) {
        if (*g - 1.0).abs() < 1e-9 {
            continue;
        }
        let Some((a, b)) = part_axis(skel, *part) else { continue };
        let (pa, pb) = (joints[a], joints[b]);
        let d = pb - pa;
        let len2 = d.norm_squared();
        if len2 < 1e-12 {
            continue;
        }
        let t = ((*v - pa).dot(&d) / len2).clamp(0.0, 1.0);
        let on_axis = pa + d * t;
        *v = on_axis + (*v - on_axis) * *g;
    }
}

/// Poses the person, then sets `transl` so the root is at the planned floor position and the
/// lowest vertex touches the floor (z = 0).
pub fn person_at(
    model: &BodyModel,
    skel: &Skeleton,
    plan: &PersonPlan,
    dressing: &Dressing,
    rest_joints: &[Point3],
    t_s: f64,
) -> PersonState {
    let mut params = pose_at(model, skel, plan, rest_joints, t_s);
    let mut out = model.forward(&params);
    apply_girth(model, skel, dressing, &mut out.vertices, &out.joints);
    let (x, y, _) = plan.placement_at(t_s);
    let min_z = out.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
    let root = out.joints[skel.root];
    let shift = Vector3::new(x - root.x, y - root.y, -min_z);
    params.transl = shift;
    let vertices = out.vertices.iter().map(|v| v + shift).collect();
    let joints = out.joints.iter().map(|v| v + shift).collect();
    PersonState {
        id: plan.id,
        params,
        vertices,
        joints,
    }
}

/// Surface regions of the clothed person (index into [`Look::materials`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
enum Region {
    Shirt = 0,
    Trousers = 1,
    Skin = 2,
    Hair = 3,
    Shoes = 4,
    Eyes = 5,
}

/// Per-vertex regions and clothing offsets, computed once per person from the rest shape.
#[derive(Clone, Debug)]
pub struct Dressing {
    region: Vec<Region>,
    offset_m: Vec<f64>,
    /// Rest-pose positions (texture coordinates that move with the body).
    tex: Vec<[f32; 3]>,
    /// Per-vertex girth scale (the plan's per-part scales, smoothed over the mesh).
    girth_field: Vec<f64>,
}

/// Decides regions (shirt, trousers, skin, hair, shoes, eyes) and the offset of every vertex.
pub fn dress(model: &BodyModel, skel: &Skeleton, plan: &PersonPlan) -> Dressing {
    let mut p = BodyParams::zeros(model);
    p.betas = plan.betas.clone();
    let rest = model.forward(&p);
    let parts = model.vertex_parts();
    let look = &plan.look;
    let head_j = rest.joints[skel.head];
    let head_top = rest
        .vertices
        .iter()
        .zip(parts)
        .filter(|(_, p)| **p == Part::Head)
        .map(|(v, _)| (v - head_j).dot(&skel.up))
        .fold(0.05, f64::max);
    let neck_u = skel.neck.map(|n| (rest.joints[n] - head_j).dot(&skel.up)).unwrap_or(-0.08);
    let mut region = Vec::with_capacity(rest.vertices.len());
    let mut offset_m = Vec::with_capacity(rest.vertices.len());
    for (v, part) in rest.vertices.iter().zip(parts) {
        let rel = v - head_j;
        let (u, f) = (rel.dot(&skel.up) / head_top, rel.dot(&skel.forward) / head_top);
        let (reg, off) = match part {
            Part::Head => {
                let near_eye = skel.eyes.iter().any(|&e| (v - rest.joints[e]).norm() < 0.011);
                if near_eye {
                    (Region::Eyes, 0.0)
                } else if u > 0.42 || (f < -0.1 && u > -0.25) {
                    let ramp = ((u + 0.25) / 1.0).clamp(0.3, 1.0);
                    (Region::Hair, look.hair_volume_m * ramp)
                } else {
                    (Region::Skin, 0.0)
                }
            }
            Part::Torso => {
                if rel.dot(&skel.up) > neck_u - 0.01 {
                    (Region::Skin, 0.0)
                } else {
                    (Region::Shirt, look.torso_offset_m)
                }
            }
            Part::UpperArmLeft | Part::UpperArmRight => (Region::Shirt, look.arm_offset_m),
            Part::LowerArmLeft | Part::LowerArmRight => {
                if look.long_sleeves {
                    (Region::Shirt, look.arm_offset_m * 0.8)
                } else {
                    (Region::Skin, 0.0)
                }
            }
            Part::HandLeft | Part::HandRight => (Region::Skin, 0.0),
            Part::UpperLegLeft | Part::UpperLegRight => (Region::Trousers, look.leg_offset_m),
            Part::LowerLegLeft | Part::LowerLegRight => {
                if look.shorts {
                    (Region::Skin, 0.0)
                } else {
                    (Region::Trousers, look.leg_offset_m * 0.8)
                }
            }
            Part::FootLeft | Part::FootRight => (Region::Shoes, look.shoe_offset_m),
            Part::Background => (Region::Skin, 0.0),
        };
        // Fabric is not uniformly loose: low-frequency wrinkles.
        let wr = if matches!(reg, Region::Shirt | Region::Trousers) {
            0.75 + 0.5 * super::mesh::value_noise([(v.x / 0.12) as f32, (v.y / 0.12) as f32, (v.z / 0.12) as f32]) as f64
        } else {
            1.0
        };
        region.push(reg);
        offset_m.push(off * wr);
    }
    // Smooth the offset and girth fields over the mesh so part seams do not step.
    let faces = model.faces();
    smooth_field(faces, &mut offset_m, 4);
    let mut girth_field: Vec<f64> = parts.iter().map(|p| plan.girth[p.id() as usize]).collect();
    smooth_field(faces, &mut girth_field, 8);
    let tex = rest.vertices.iter().map(|v| [v.x as f32, v.y as f32, v.z as f32]).collect();
    Dressing {
        region,
        offset_m,
        tex,
        girth_field,
    }
}

/// Averages a per-vertex field with its mesh neighbours, `iterations` times.
fn smooth_field(faces: &[[u32; 3]], field: &mut [f64], iterations: usize) {
    for _ in 0..iterations {
        let mut acc = field.to_vec();
        let mut cnt = vec![1.0f64; field.len()];
        for f in faces {
            for k in 0..3 {
                let (a, b) = (f[k] as usize, f[(k + 1) % 3] as usize);
                acc[a] += field[b];
                cnt[a] += 1.0;
                acc[b] += field[a];
                cnt[b] += 1.0;
            }
        }
        for (o, (a, c)) in field.iter_mut().zip(acc.iter().zip(&cnt)) {
            *o = a / c;
        }
    }
}

/// The rendered (clothed) mesh of a posed person; materials start at `material_base`.
pub fn clothed_mesh(model: &BodyModel, state: &PersonState, dressing: &Dressing, material_base: u16) -> Mesh {
    let faces = model.faces();
    let naked_normals = vertex_normals(&state.vertices, faces);
    let positions: Vec<Point3> = state
        .vertices
        .iter()
        .zip(&naked_normals)
        .zip(&dressing.offset_m)
        .map(|((v, n), o)| v + n * *o)
        .collect();
    let normals = vertex_normals(&positions, faces);
    let materials = faces
        .iter()
        .map(|f| {
            let r = [
                dressing.region[f[0] as usize],
                dressing.region[f[1] as usize],
                dressing.region[f[2] as usize],
            ];
            let pick = if r[1] == r[2] { r[1] } else { r[0] };
            material_base + pick as u16
        })
        .collect();
    Mesh {
        positions,
        normals,
        tex: dressing.tex.clone(),
        parts: model.vertex_parts().iter().map(|p| p.id()).collect(),
        triangles: faces.to_vec(),
        materials,
        instance: (state.id + 1) as u16,
    }
}

/// `count` poses from the sampler (every pose kind in turn, random shapes, phases and instants
/// over 10 s), each with its label (pose kind, and for reaching the arm: see
/// [`pose_label`]): the training set of the fitter's learned pose prior
/// ([`crate::fit::PosePrior`]). The root rotation (facing) is included but not meaningful.
pub fn sample_poses(model: &BodyModel, cfg: &PeopleConfig, count: usize, seed: u64) -> Result<Vec<(BodyParams, usize)>, SimError> {
    use rand::SeedableRng;
    let skel = Skeleton::from_model(model)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let kinds = if cfg.poses.is_empty() {
        PoseKind::ALL.to_vec()
    } else {
        cfg.poses.clone()
    };
    let per_person = 25;
    let mut out = Vec::with_capacity(count);
    let mut k = 0;
    while out.len() < count {
        let mut plan = sample_people(model, &skel, cfg, 1, &mut rng).remove(0);
        plan.pose = kinds[k % kinds.len()];
        k += 1;
        let rest_joints = rest_joints(model, &plan.betas);
        for _ in 0..per_person.min(count - out.len()) {
            let t_s = rng.random_range(0.0..10.0);
            out.push((pose_at(model, &skel, &plan, &rest_joints, t_s), pose_label(&plan)));
        }
    }
    Ok(out)
}

/// A plan's pose family: the pose kind's index, reaching split by the reaching arm.
pub fn pose_label(plan: &PersonPlan) -> usize {
    pose_label_of(plan.pose, plan.reach_right)
}

/// The label of a pose kind (`reach_right` only counts for reaching).
pub fn pose_label_of(kind: PoseKind, reach_right: bool) -> usize {
    let k = PoseKind::ALL.iter().position(|x| *x == kind).unwrap_or(0);
    2 * k + usize::from(kind == PoseKind::Reaching && reach_right)
}
