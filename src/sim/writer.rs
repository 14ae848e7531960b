//! Writes a simulated recording in the project's layout (HELPERS.md "recording layout"):
//! `rig.yaml`, `recording.yaml`, per camera `color/ depth/ timestamps.txt`, and `ground_truth/`.

use super::{SimError, SimFrame, Simulator};
use crate::cv;
use ndarray::Array2;
use std::path::{Path, PathBuf};

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_owned(),
        source,
    }
}

fn mkdir(p: &Path) -> Result<(), SimError> {
    std::fs::create_dir_all(p).map_err(io(p))
}

fn img_err(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Write {
        path: path.to_owned(),
        message: e.to_string(),
    }
}

/// `rig.yaml`, `recording.yaml` and the directory tree.
pub fn write_header(out: &Path, sim: &Simulator) -> Result<(), SimError> {
    mkdir(out)?;
    let rig_path = out.join("rig.yaml");
    sim.rig.save(&rig_path).map_err(|e| img_err(&rig_path, e))?;
    let rec = format!(
        "frames: {}\nfps: {}\nnote: {}\n",
        sim.num_frames(),
        sim.config.fps,
        serde_json::to_string(&format!(
            "{} (bodyfuse simulate: scene {}, seed {}, {} person(s), {} camera(s))",
            sim.config.note,
            sim.config.scene.name(),
            sim.config.seed,
            sim.people.len(),
            sim.rig.cameras.len()
        ))
        .unwrap_or_default()
    );
    let rec_path = out.join("recording.yaml");
    std::fs::write(&rec_path, rec).map_err(io(&rec_path))?;
    for c in &sim.rig.cameras {
        for sub in ["color", "depth"] {
            mkdir(&out.join(&c.id).join(sub))?;
        }
        for sub in ["parts", "instances", "depth_parts", "depth_instances"] {
            mkdir(&out.join("ground_truth").join(&c.id).join(sub))?;
        }
    }
    mkdir(&out.join("ground_truth").join("frames"))?;
    Ok(())
}

/// `<cam>/timestamps.txt` for every camera.
pub fn write_timestamps(out: &Path, sim: &Simulator) -> Result<(), SimError> {
    let text: String = (0..sim.num_frames()).map(|i| format!("{i} {:.6}\n", sim.timestamp_s(i))).collect();
    for c in &sim.rig.cameras {
        let p = out.join(&c.id).join("timestamps.txt");
        std::fs::write(&p, &text).map_err(io(&p))?;
    }
    Ok(())
}

/// The SMPL-X-named parameter arrays of one body (`betas`, `global_orient`, `body_pose`, ...,
/// `transl`; the body module's [`crate::body::SmplxParams`] layout).
pub fn params_json(model: &crate::body::BodyModel, params: &crate::body::BodyParams) -> serde_json::Value {
    serde_json::to_value(crate::body::SmplxParams::from_body_params(model, params)).unwrap_or(serde_json::Value::Null)
}

fn frame_name(i: usize, ext: &str) -> String {
    format!("{i:06}.{ext}")
}

/// Every file of one frame.
pub fn write_frame(out: &Path, sim: &Simulator, frame: &SimFrame) -> Result<(), SimError> {
    let i = frame.index;
    for (camera, view) in sim.rig.cameras.iter().zip(&frame.views) {
        let cam_dir = out.join(&camera.id);
        let gt_dir = out.join("ground_truth").join(&camera.id);
        let p = cam_dir
            .join("color")
            .join(frame_name(i, sim.config.output.color_format.extension()));
        cv::write_rgb(&p, &view.color).map_err(|e| img_err(&p, e))?;
        let p = cam_dir.join("depth").join(frame_name(i, "png"));
        cv::write_depth(&p, &view.depth).map_err(|e| img_err(&p, e))?;
        for (sub, img) in [
            ("parts", &view.parts),
            ("instances", &view.instances),
            ("depth_parts", &view.depth_parts),
            ("depth_instances", &view.depth_instances),
        ] {
            let p = gt_dir.join(sub).join(frame_name(i, "png"));
            cv::write_labels(&p, img).map_err(|e| img_err(&p, e))?;
        }
    }
    let frames_dir = out.join("ground_truth").join("frames");
    let persons: Vec<serde_json::Value> = frame
        .persons
        .iter()
        .map(|p| {
            serde_json::json!({
                "id": p.id,
                "model": sim.model_name(),
                "params": params_json(sim.model(), &p.params),
                "joints": p.joints.iter().map(|j| [j.x, j.y, j.z]).collect::<Vec<_>>(),
                // The naked ground-truth body is forward(params) with this girth scaling applied
                // (shape detail outside the model's linear space): per canonical part name.
                "girth_scale": sim.people.get(p.id).map(|plan| {
                    crate::parts::Part::ALL.iter().map(|part| (part.name().to_string(), serde_json::json!(plan.girth[part.id() as usize]))).collect::<serde_json::Map<_, _>>()
                }),
                "pose_kind": sim.people.get(p.id).map(|plan| plan.pose.name()),
            })
        })
        .collect();
    let doc = serde_json::json!({ "frame": i, "timestamp_s": frame.timestamp_s, "persons": persons });
    let p = frames_dir.join(frame_name(i, "json"));
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap_or_default()).map_err(io(&p))?;
    let p = frames_dir.join(format!("{i:06}_bodies.npz"));
    write_bodies_npz(&p, frame)?;
    let p = frames_dir.join(format!("{i:06}_points.ply"));
    frame.points.write_ply(&p).map_err(|e| img_err(&p, e))?;
    Ok(())
}

fn to_array(points: &[crate::geom::Point3]) -> Array2<f64> {
    let mut a = Array2::<f64>::zeros((points.len(), 3));
    for (k, p) in points.iter().enumerate() {
        a[[k, 0]] = p.x;
        a[[k, 1]] = p.y;
        a[[k, 2]] = p.z;
    }
    a
}

/// `vertices_<k>` (V×3) and `joints_<k>` (J×3), f64, world frame, compressed npz.
pub fn write_bodies_npz(path: &PathBuf, frame: &SimFrame) -> Result<(), SimError> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut npz = ndarray_npy::NpzWriter::new_compressed(file);
    for p in &frame.persons {
        npz.add_array(format!("vertices_{}", p.id), &to_array(&p.vertices))
            .map_err(|e| img_err(path, e))?;
        npz.add_array(format!("joints_{}", p.id), &to_array(&p.joints))
            .map_err(|e| img_err(path, e))?;
    }
    npz.finish().map_err(|e| img_err(path, e))?;
    Ok(())
}

/// The drift case: `rig.yaml` becomes the calibrated rig, `ground_truth/rig.yaml` the true
/// (moved) one, `ground_truth/drift.json` the move.
pub fn write_drift(
    out: &Path,
    calibrated: &crate::calib::Rig,
    truth: &crate::calib::Rig,
    drift: &super::CameraDrift,
) -> Result<(), SimError> {
    let p = out.join("rig.yaml");
    calibrated.save(&p).map_err(|e| img_err(&p, e))?;
    let gt = out.join("ground_truth");
    mkdir(&gt)?;
    let p = gt.join("rig.yaml");
    truth.save(&p).map_err(|e| img_err(&p, e))?;
    let doc = serde_json::json!({ "camera": drift.camera, "shift_m": drift.shift_m, "pan_deg": drift.pan_deg });
    let p = gt.join("drift.json");
    std::fs::write(&p, serde_json::to_string_pretty(&doc).unwrap_or_default()).map_err(io(&p))
}
