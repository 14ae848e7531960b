//! SMPL-X-named parameters (`params.json`, ground-truth frames) and their conversion to
//! [`BodyParams`] for a given model.
//!
//! Pose blocks per model (by joint count): SMPL-X (55 joints) `global_orient`(1) `body_pose`(21)
//! `jaw_pose`(1) `leye_pose`(1) `reye_pose`(1) `left_hand_pose`(15) `right_hand_pose`(15);
//! SMPL+H (52) `global_orient` `body_pose`(21) `left_hand_pose`(15) `right_hand_pose`(15);
//! any other model (SMPL, Anny, ...) `global_orient` + `body_pose` for joints `1..J`.
//! Or `full_pose`: one axis-angle per joint for any model. Hand poses are full axis-angle with a
//! flat mean (smplx `use_pca=False, flat_hand_mean=True`). Arrays may be flat or nested
//! (`[[x, y, z], ...]`, smplx's `(1, N)`); missing arrays are zero.

use super::{BodyError, BodyModel, BodyParams};
use crate::geom::Vector3;
use serde::{Deserialize, Deserializer, Serialize};

#[derive(Deserialize)]
#[serde(untagged)]
enum Nested {
    Num(f64),
    List(Vec<Nested>),
}

fn flatten_into(n: Nested, out: &mut Vec<f64>) {
    match n {
        Nested::Num(x) => out.push(x),
        Nested::List(v) => v.into_iter().for_each(|n| flatten_into(n, out)),
    }
}

fn flat<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let mut out = Vec::new();
    flatten_into(Nested::deserialize(d)?, &mut out);
    Ok(out)
}

/// SMPL-X-named parameter arrays (flat, axis-angle in radians, metres).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmplxParams {
    /// Identity shape coefficients (up to `num_betas()`).
    #[serde(deserialize_with = "flat")]
    pub betas: Vec<f64>,
    /// Expression coefficients (SMPL-X; up to `num_expression()`).
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub expression: Vec<f64>,
    #[serde(deserialize_with = "flat")]
    pub global_orient: Vec<f64>,
    #[serde(deserialize_with = "flat")]
    pub body_pose: Vec<f64>,
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub jaw_pose: Vec<f64>,
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub leye_pose: Vec<f64>,
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub reye_pose: Vec<f64>,
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub left_hand_pose: Vec<f64>,
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub right_hand_pose: Vec<f64>,
    #[serde(deserialize_with = "flat")]
    pub transl: Vec<f64>,
    /// One axis-angle per joint (`3 J`), instead of the named pose blocks.
    #[serde(deserialize_with = "flat", skip_serializing_if = "Vec::is_empty")]
    pub full_pose: Vec<f64>,
    /// Informational: what wrote the file (`bodyfuse fit` writes `bodyfuse-fit`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// The joint names of the model the parameters are for (`bodyfuse fit` writes them); when
    /// given they must be the model's.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub joint_names: Vec<String>,
}

/// The named pose blocks of a model, in joint order: `(field, joints)`.
pub fn pose_blocks(model: &BodyModel) -> Vec<(&'static str, usize)> {
    match model.num_joints() {
        55 => vec![
            ("global_orient", 1),
            ("body_pose", 21),
            ("jaw_pose", 1),
            ("leye_pose", 1),
            ("reye_pose", 1),
            ("left_hand_pose", 15),
            ("right_hand_pose", 15),
        ],
        52 => vec![
            ("global_orient", 1),
            ("body_pose", 21),
            ("left_hand_pose", 15),
            ("right_hand_pose", 15),
        ],
        n => vec![("global_orient", 1), ("body_pose", n.saturating_sub(1))],
    }
}

impl SmplxParams {
    pub fn block(&self, name: &str) -> &[f64] {
        match name {
            "global_orient" => &self.global_orient,
            "body_pose" => &self.body_pose,
            "jaw_pose" => &self.jaw_pose,
            "leye_pose" => &self.leye_pose,
            "reye_pose" => &self.reye_pose,
            "left_hand_pose" => &self.left_hand_pose,
            "right_hand_pose" => &self.right_hand_pose,
            _ => &[],
        }
    }

    pub fn block_mut(&mut self, name: &str) -> Option<&mut Vec<f64>> {
        Some(match name {
            "global_orient" => &mut self.global_orient,
            "body_pose" => &mut self.body_pose,
            "jaw_pose" => &mut self.jaw_pose,
            "leye_pose" => &mut self.leye_pose,
            "reye_pose" => &mut self.reye_pose,
            "left_hand_pose" => &mut self.left_hand_pose,
            "right_hand_pose" => &mut self.right_hand_pose,
            _ => return None,
        })
    }

    /// Converts to per-joint parameters for `model`; a wrong-length array is an error naming it.
    pub fn to_body_params(&self, model: &BodyModel) -> Result<BodyParams, BodyError> {
        let err = |field: &str, message: String| BodyError::Params {
            field: field.into(),
            message,
        };
        if !self.joint_names.is_empty() && self.joint_names.as_slice() != model.joint_names() {
            let first = self.joint_names.iter().zip(model.joint_names()).position(|(a, b)| a != b);
            return Err(err(
                "joint_names",
                match first {
                    Some(j) => format!(
                        "joint {j} is {:?}, the model's is {:?}",
                        self.joint_names[j],
                        model.joint_names()[j]
                    ),
                    None => format!(
                        "has {} names, the model {} joints",
                        self.joint_names.len(),
                        model.joint_names().len()
                    ),
                },
            ));
        }
        let all = [
            ("betas", &self.betas),
            ("expression", &self.expression),
            ("global_orient", &self.global_orient),
            ("body_pose", &self.body_pose),
            ("jaw_pose", &self.jaw_pose),
            ("leye_pose", &self.leye_pose),
            ("reye_pose", &self.reye_pose),
            ("left_hand_pose", &self.left_hand_pose),
            ("right_hand_pose", &self.right_hand_pose),
            ("transl", &self.transl),
            ("full_pose", &self.full_pose),
        ];
        for (name, v) in all {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(err(name, format!("has a non-finite value at index {i}")));
            }
        }
        let nj = model.num_joints();
        let mut pose = vec![Vector3::zeros(); nj];
        let blocks = pose_blocks(model);
        if !self.full_pose.is_empty() {
            if self.full_pose.len() != 3 * nj {
                return Err(err(
                    "full_pose",
                    format!("has {} values, expected 3 × {nj} joints", self.full_pose.len()),
                ));
            }
            if let Some((name, _)) = blocks.iter().find(|(name, _)| !self.block(name).is_empty()) {
                return Err(err(name, "given together with full_pose".into()));
            }
            for (j, c) in self.full_pose.chunks_exact(3).enumerate() {
                pose[j] = Vector3::new(c[0], c[1], c[2]);
            }
        } else {
            let mut joint = 0;
            for (name, count) in &blocks {
                let v = self.block(name);
                if !v.is_empty() {
                    if v.len() != 3 * count {
                        return Err(err(
                            name,
                            format!("has {} values, expected {} (3 × {count} joints)", v.len(), 3 * count),
                        ));
                    }
                    for (k, c) in v.chunks_exact(3).enumerate() {
                        pose[joint + k] = Vector3::new(c[0], c[1], c[2]);
                    }
                }
                joint += count;
            }
        }
        for name in ["jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose"] {
            if !blocks.iter().any(|(b, _)| *b == name) && !self.block(name).is_empty() {
                return Err(err(name, format!("is not a pose block of this {nj}-joint model")));
            }
        }
        if self.betas.len() > model.num_betas() {
            return Err(err(
                "betas",
                format!("has {} values, the model has {} betas", self.betas.len(), model.num_betas()),
            ));
        }
        if self.expression.len() > model.num_expression() {
            return Err(err(
                "expression",
                format!(
                    "has {} values, the model has {} expression coefficients",
                    self.expression.len(),
                    model.num_expression()
                ),
            ));
        }
        let mut betas = self.betas.clone();
        if !self.expression.is_empty() {
            betas.resize(model.num_betas(), 0.0);
            betas.extend_from_slice(&self.expression);
        }
        let transl = match self.transl.len() {
            0 => Vector3::zeros(),
            3 => Vector3::new(self.transl[0], self.transl[1], self.transl[2]),
            n => return Err(err("transl", format!("has {n} values, expected 3"))),
        };
        Ok(BodyParams { betas, pose, transl })
    }

    /// The SMPL-X-named arrays of `params` for `model` (named pose blocks, no `full_pose`).
    pub fn from_body_params(model: &BodyModel, params: &BodyParams) -> SmplxParams {
        let nb = model.num_betas();
        let mut out = SmplxParams {
            betas: (0..nb).map(|b| params.betas.get(b).copied().unwrap_or(0.0)).collect(),
            expression: (0..model.num_expression())
                .map(|e| params.betas.get(nb + e).copied().unwrap_or(0.0))
                .collect(),
            transl: params.transl.iter().copied().collect(),
            ..Default::default()
        };
        let mut joint = 0;
        for (name, count) in pose_blocks(model) {
            let values: Vec<f64> = (joint..joint + count)
                .flat_map(|j| {
                    params
                        .pose
                        .get(j)
                        .copied()
                        .unwrap_or_else(Vector3::zeros)
                        .iter()
                        .copied()
                        .collect::<Vec<_>>()
                })
                .collect();
            if let Some(b) = out.block_mut(name) {
                *b = values;
            }
            joint += count;
        }
        out
    }
}
