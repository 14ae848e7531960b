//! Vertex part labels and default joint names.
//!
//! Models that carry labels (`vertex_part_fine` + `part_names_fine`, e.g. the Anny export) use
//! them. Otherwise (SMPL, SMPL+H, SMPL-X: their official segmentation is licensed) every vertex
//! takes the part whose joints hold most of its skinning weight, with the part of a joint read from
//! its name ([`part_from_joint_name`]).

use super::SparseRows;
use crate::parts::{Part, NUM_PARTS};

/// The first 55 joints of smplx's `JOINT_NAMES` (SMPL-X kinematic joints).
pub const SMPLX_JOINT_NAMES: [&str; 55] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "jaw",
    "left_eye_smplhf",
    "right_eye_smplhf",
    "left_index1",
    "left_index2",
    "left_index3",
    "left_middle1",
    "left_middle2",
    "left_middle3",
    "left_pinky1",
    "left_pinky2",
    "left_pinky3",
    "left_ring1",
    "left_ring2",
    "left_ring3",
    "left_thumb1",
    "left_thumb2",
    "left_thumb3",
    "right_index1",
    "right_index2",
    "right_index3",
    "right_middle1",
    "right_middle2",
    "right_middle3",
    "right_pinky1",
    "right_pinky2",
    "right_pinky3",
    "right_ring1",
    "right_ring2",
    "right_ring3",
    "right_thumb1",
    "right_thumb2",
    "right_thumb3",
];

/// Default joint names for a joint count: SMPL (24), SMPL+H (52), SMPL-X (55); else `joint_<i>`.
pub fn default_joint_names(num_joints: usize) -> Vec<String> {
    let s = |v: &[&str]| v.iter().map(|n| n.to_string()).collect::<Vec<_>>();
    match num_joints {
        55 => s(&SMPLX_JOINT_NAMES),
        52 => {
            let mut v = s(&SMPLX_JOINT_NAMES[..22]);
            v.extend(s(&SMPLX_JOINT_NAMES[25..]));
            v
        }
        24 => {
            let mut v = s(&SMPLX_JOINT_NAMES[..22]);
            v.push("left_hand".into());
            v.push("right_hand".into());
            v
        }
        n => (0..n).map(|i| format!("joint_{i}")).collect(),
    }
}

fn side_of(name: &str) -> Option<bool> {
    // Some(true) = left.
    let n = name;
    let left = n.starts_with("left") || n.starts_with("l_") || n.ends_with(".l") || n.ends_with("_l") || n.contains("left");
    let right = n.starts_with("right") || n.starts_with("r_") || n.ends_with(".r") || n.ends_with("_r") || n.contains("right");
    match (left, right) {
        (true, false) => Some(true),
        (false, true) => Some(false),
        _ => None,
    }
}

fn sided(left: bool, l: Part, r: Part) -> Part {
    if left {
        l
    } else {
        r
    }
}

/// The body part a joint's skinning region belongs to, from its name (SMPL-family and MakeHuman
/// names, e.g. `left_knee` or `lowerleg01.L`). `None` for names it does not know, or a limb name
/// without a side.
pub fn part_from_joint_name(name: &str) -> Option<Part> {
    let n = name.to_lowercase();
    let has = |keys: &[&str]| keys.iter().any(|k| n.contains(k));
    if has(&["head", "neck", "jaw", "eye", "skull", "tongue", "teeth"]) {
        return Some(Part::Head);
    }
    if has(&[
        "collar", "clavicle", "spine", "pelvis", "root", "chest", "torso", "belly", "abdomen", "breast",
    ]) {
        return Some(Part::Torso);
    }
    let limb = if has(&["toe", "foot", "ankle", "heel"]) {
        (Part::FootLeft, Part::FootRight)
    } else if has(&["knee", "lowerleg", "calf", "shin"]) {
        (Part::LowerLegLeft, Part::LowerLegRight)
    } else if has(&["hip", "upperleg", "thigh"]) {
        (Part::UpperLegLeft, Part::UpperLegRight)
    } else if has(&[
        "wrist",
        "hand",
        "finger",
        "thumb",
        "index",
        "middle",
        "ring",
        "pinky",
        "metacarpal",
        "palm",
    ]) {
        (Part::HandLeft, Part::HandRight)
    } else if has(&["elbow", "lowerarm", "forearm"]) {
        (Part::LowerArmLeft, Part::LowerArmRight)
    } else if has(&["shoulder", "upperarm"]) {
        (Part::UpperArmLeft, Part::UpperArmRight)
    } else {
        return None;
    };
    side_of(&n).map(|left| sided(left, limb.0, limb.1))
}

/// Canonical part of a part-label name from a model file (`upper_arm_L`, `hand_left`, `neck`, ...).
pub fn part_from_label_name(name: &str) -> Option<Part> {
    let mut n = name.trim().to_lowercase();
    if n == "neck" {
        return Some(Part::Head);
    }
    for (suffix, side) in [("_l", "_left"), ("_r", "_right"), (".l", "_left"), (".r", "_right")] {
        if let Some(stem) = n.strip_suffix(suffix) {
            n = format!("{stem}{side}");
            break;
        }
    }
    Part::from_name(&n)
}

/// Labels every vertex with the part holding most of its skinning weight (joints without a known
/// part count as torso).
pub fn parts_from_weights(weights: &SparseRows, joint_names: &[String]) -> Vec<Part> {
    let joint_part: Vec<Part> = joint_names.iter().map(|n| part_from_joint_name(n).unwrap_or(Part::Torso)).collect();
    (0..weights.num_rows())
        .map(|v| {
            let mut mass = [0.0f64; NUM_PARTS];
            for (j, w) in weights.row(v) {
                mass[joint_part[j] as usize] += w;
            }
            let best = (1..NUM_PARTS)
                .max_by(|&a, &b| mass[a].total_cmp(&mass[b]))
                .unwrap_or(Part::Torso as usize);
            if mass[best] > 0.0 {
                Part::ALL[best]
            } else {
                Part::Torso
            }
        })
        .collect()
}

/// `true` for the joints of the body proper, `false` for fingers, toes, eyes and jaw (the joints a
/// body fit from a point cloud usually leaves at rest). SMPL-X: the first 22 joints; Anny: 36.
pub fn is_body_joint(name: &str) -> bool {
    let n = name.to_lowercase();
    ![
        "finger",
        "toe",
        "metacarpal",
        "eye",
        "thumb",
        "index",
        "middle",
        "ring",
        "pinky",
        "jaw",
        "tongue",
    ]
    .iter()
    .any(|k| n.contains(k))
}
