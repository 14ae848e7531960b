//! The per-person message the fusion node publishes on `bodyfuse/<site>/persons` for robot-side
//! consumers: one JSON document per frame set (UTF-8, `application/json`), so that a consumer
//! needs nothing of bodyfuse to read it. World frame, metres, radians.
//!
//! ```json
//! { "version": 1, "site": "lab", "frame": 12, "timestamp_s": 1.2,
//!   "capture_unix_ns": 1766170000000000000, "published_unix_ns": 1766170000081000000,
//!   "cameras": ["cam0", "cam1"], "cameras_missing": ["cam2"],
//!   "persons": [ { "track_id": 3,
//!       "box": { "p_min": [x, y, z], "p_max": [x, y, z] },
//!       "centroid": [x, y, z],
//!       "parts": [ { "part": "head", "id": 1, "p_world": [x, y, z], "points": 812,
//!                    "ellipsoid": { "axes": [[..], [..], [..]], "semi_axes_m": [a, b, c] } } ],
//!       "fit": { "ok": true, "residual_median_mm": 9.1, "params": { "global_orient": [..],
//!                "body_pose": [[..], ..], "betas": [..], "transl": [..], … } } } ] }
//! ```
//!
//! `params` holds the fitted body model's parameters in the SMPL-X layout (as the run's
//! `params.json`); `fit` is absent when the node does not fit and `null`-free otherwise.

use crate::body::BodyModel;
use crate::calib::Rig;
use crate::parts::Part;
use crate::pipeline::FrameResult;
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct PersonsMessage {
    pub version: u32,
    pub site: String,
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub capture_unix_ns: Option<u64>,
    pub published_unix_ns: u64,
    pub cameras: Vec<String>,
    pub cameras_missing: Vec<String>,
    pub persons: Vec<PersonMessage>,
}

#[derive(Debug, Serialize)]
pub struct PersonMessage {
    pub track_id: u16,
    #[serde(rename = "box")]
    pub bbox: BoxMessage,
    pub centroid: [f64; 3],
    pub parts: Vec<PartMessage>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitMessage>,
}

#[derive(Debug, Serialize)]
pub struct BoxMessage {
    pub p_min: [f64; 3],
    pub p_max: [f64; 3],
}

#[derive(Debug, Serialize)]
pub struct PartMessage {
    pub part: &'static str,
    pub id: u8,
    pub p_world: [f64; 3],
    pub points: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ellipsoid: Option<EllipsoidMessage>,
}

#[derive(Debug, Serialize)]
pub struct EllipsoidMessage {
    pub axes: [[f64; 3]; 3],
    pub semi_axes_m: [f64; 3],
}

#[derive(Debug, Serialize)]
pub struct FitMessage {
    pub ok: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual_median_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub params: Option<serde_json::Value>,
}

fn arr(p: &crate::geom::Point3) -> [f64; 3] {
    [p.x, p.y, p.z]
}

/// What the fusion node publishes for frame result `r`; `missing`: rig indices of the cameras
/// absent from the frame set.
pub fn persons_message(
    site: &str,
    r: &FrameResult,
    rig: &Rig,
    model: Option<&BodyModel>,
    missing: &[usize],
    capture_unix_ns: Option<u64>,
) -> PersonsMessage {
    let id_of = |i: usize| rig.cameras.get(i).map(|c| c.id.clone()).unwrap_or_else(|| format!("#{i}"));
    let persons = r
        .fusion
        .persons
        .iter()
        .map(|p| {
            let parts = p
                .centroids
                .iter()
                .map(|c| PartMessage {
                    part: Part::from_u8(c.part).map_or("unknown", Part::name),
                    id: c.part,
                    p_world: arr(&c.p_world),
                    points: c.num_points,
                    ellipsoid: p.ellipsoids.iter().find(|e| e.part == c.part).map(|e| EllipsoidMessage {
                        axes: e.axes.map(|a| [a.x, a.y, a.z]),
                        semi_axes_m: e.semi_axes_m,
                    }),
                })
                .collect();
            let fit = r.fits.as_ref().and_then(|f| {
                let (_, res) = f.persons.iter().find(|(id, _)| *id == p.id)?;
                Some(match res {
                    Ok(fit) => FitMessage {
                        ok: true,
                        residual_median_mm: r.report.fits.iter().find(|s| s.track_id == p.id).map(|s| s.residual_median_mm),
                        error: None,
                        params: model.map(|m| crate::io::params_json(m, &fit.params)),
                    },
                    Err(e) => FitMessage {
                        ok: false,
                        residual_median_mm: None,
                        error: Some(e.to_string()),
                        params: None,
                    },
                })
            });
            PersonMessage {
                track_id: p.id,
                bbox: BoxMessage {
                    p_min: arr(&p.bbox.p_min),
                    p_max: arr(&p.bbox.p_max),
                },
                centroid: arr(&p.centroid),
                parts,
                fit,
            }
        })
        .collect();
    PersonsMessage {
        version: 1,
        site: site.to_owned(),
        frame: r.report.frame,
        timestamp_s: r.report.timestamp_s,
        capture_unix_ns,
        published_unix_ns: super::message::unix_ns_now(),
        cameras: r.views.iter().map(|v| id_of(v.camera_index)).collect(),
        cameras_missing: missing.iter().map(|&i| id_of(i)).collect(),
        persons,
    }
}
