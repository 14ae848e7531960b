//! The files a run writes per frame set, named by track id, each written atomically
//! ([`crate::io`]); a frame's fit folder is filled under a temporary name and renamed when
//! complete, so an interrupted run leaves whole frames only.
//!
//! ```text
//! frames/<frame>.ply                   scene cloud: background (voxelised) + persons, labelled
//! frames/<frame>_persons.json          per person (track id): 3D box, part centroids, ellipsoids, fit summary
//! frames/<frame>_refined.ply           persons' points, labels refined from the fitted bodies
//! frames/<frame>_fits/person_<track>.{params.json,params.npz,mesh.ply,mesh.obj,completed.ply,report.json}
//! ```

use crate::body::BodyModel;
use crate::cloud::{LabelledCloud, NO_PERSON};
use crate::fuse::PersonOutput;
use crate::io::{write_cloud_ply, write_json, write_person_fit, IoError};
use crate::pipeline::{FrameResult, PersonFitSummary};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Writes the per-frame files of a run into `<out>/frames/`.
pub struct FrameWriter<'m> {
    frames_dir: PathBuf,
    model: Option<&'m BodyModel>,
    scene_voxel_size_m: f64,
    /// Points sampled on each fitted surface for the completed cloud.
    pub completed_samples: usize,
}

#[derive(Serialize)]
struct PersonEntry<'a> {
    track_id: u16,
    #[serde(flatten)]
    person: &'a PersonOutput,
    #[serde(skip_serializing_if = "Option::is_none")]
    fit: Option<&'a PersonFitSummary>,
}

#[derive(Serialize)]
struct PersonsFile<'a> {
    frame: usize,
    timestamp_s: Option<f64>,
    persons: Vec<PersonEntry<'a>>,
}

impl<'m> FrameWriter<'m> {
    /// Creates `<out>/frames/`. `model`: the fitted body model (None: no fit files).
    pub fn new(out: &Path, model: Option<&'m BodyModel>, scene_voxel_size_m: f64) -> Result<FrameWriter<'m>, IoError> {
        let frames_dir = out.join("frames");
        std::fs::create_dir_all(&frames_dir).map_err(|e| IoError::Write {
            path: frames_dir.clone(),
            message: e.to_string(),
        })?;
        Ok(FrameWriter {
            frames_dir,
            model,
            scene_voxel_size_m,
            completed_samples: 5000,
        })
    }

    pub fn frames_dir(&self) -> &Path {
        &self.frames_dir
    }

    /// Writes every file of one frame set; returns the scene cloud it wrote (for the viewer).
    pub fn write(&self, r: &FrameResult) -> Result<LabelledCloud, IoError> {
        let i = r.report.frame;
        let name = |suffix: &str| self.frames_dir.join(format!("{i:06}{suffix}"));
        if let (Some(model), Some(fits)) = (self.model, &r.fits) {
            let dir = name("_fits");
            let tmp = crate::io::temp_path(&dir);
            let mkdir = |p: &Path| {
                std::fs::create_dir_all(p).map_err(|e| IoError::Write {
                    path: p.to_owned(),
                    message: e.to_string(),
                })
            };
            let _ = std::fs::remove_dir_all(&tmp);
            mkdir(&tmp)?;
            for (k, res) in &fits.persons {
                if let Ok(f) = res {
                    write_person_fit(model, &tmp, *k, f, self.completed_samples)?;
                }
            }
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::rename(&tmp, &dir).map_err(|e| IoError::Write {
                path: dir.clone(),
                message: e.to_string(),
            })?;
        }
        if let Some(refined) = &r.refined {
            let body = LabelledCloud {
                points: refined
                    .points
                    .iter()
                    .filter(|p| p.part != 0 && p.person != NO_PERSON)
                    .copied()
                    .collect(),
            };
            write_cloud_ply(&name("_refined.ply"), &body)?;
        }
        let persons = PersonsFile {
            frame: i,
            timestamp_s: r.report.timestamp_s,
            persons: r
                .fusion
                .persons
                .iter()
                .map(|p| PersonEntry {
                    track_id: p.id,
                    person: p,
                    fit: r.report.fits.iter().find(|f| f.track_id == p.id),
                })
                .collect(),
        };
        write_json(&name("_persons.json"), &persons)?;
        let cloud = r.scene_cloud(self.scene_voxel_size_m);
        write_cloud_ply(&name(".ply"), &cloud)?;
        Ok(cloud)
    }
}
