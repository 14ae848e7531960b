//! The pseudo-label training set on disk, a CIHP-style layout that segmentation trainers read:
//!
//! ```text
//! <out>/Images/<cam>_<frame:06>.png        colour image (RGB)
//! <out>/Category_ids/<cam>_<frame:06>.png  canonical part id per pixel, 255 = ignore
//! <out>/Instance_ids/<cam>_<frame:06>.png  0 = background, k + 1 = track k, 255 = ignore
//! <out>/Ignore/<cam>_<frame:06>.png        255 = ignored pixel, 0 = labelled
//! <out>/train_id.txt                       one `<cam>_<frame:06>` per line
//! <out>/manifest.json                      classes, ignore index, config, one entry per image
//! <out>/report.json, report.md             agreement with the ground truth (when there is one)
//! ```
//!
//! [`frame_labels`] turns one [`FrameResult`] into the labels of each of its cameras.

use super::{measured_depth_in_color, pseudo_labels, Agreement, PseudoConfig, PseudoLabels, IGNORE};
use crate::body::BodyModel;
use crate::calib::Rig;
use crate::cv::{self, ImageError};
use crate::eval::seg::{seg_metrics, SegMetrics};
use crate::image::{LabelImage, RgbImage};
use crate::io::IoError;
use crate::parts::Part;
use crate::pipeline::FrameResult;
use crate::render::{render_bodies, FittedBody};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}: cannot create folder: {message}")]
    Folder { path: PathBuf, message: String },
}

/// One camera's labels for one frame set, with what they were made from.
pub struct CameraLabels {
    pub camera_index: usize,
    pub camera_id: String,
    pub frame_index: usize,
    pub labels: PseudoLabels,
    /// The colour image and the parser's labels of the view (None when the view had none).
    pub color: Option<RgbImage>,
    pub parser: Option<LabelImage>,
    /// Track ids of the bodies rendered.
    pub persons: Vec<u16>,
}

/// The pseudo labels of every camera of `r` that has a colour image, from its successful fits.
/// A camera without colour (failed or missing) is skipped: it has nothing to train on.
pub fn frame_labels(model: &BodyModel, rig: &Rig, r: &FrameResult, cfg: &PseudoConfig) -> Vec<CameraLabels> {
    let fits: Vec<(u16, &crate::fit::FitResult)> = r
        .fits
        .iter()
        .flat_map(|f| f.persons.iter())
        .filter_map(|(id, fit)| fit.as_ref().ok().map(|fit| (*id, fit)))
        .collect();
    let bodies: Vec<FittedBody> = fits
        .iter()
        .map(|(person, fit)| FittedBody {
            person: *person,
            vertices: &fit.output.vertices,
        })
        .collect();
    let untrusted_ids: Vec<u16> = fits.iter().filter(|(_, fit)| !cfg.trusts(&fit.report)).map(|(id, _)| *id).collect();
    let untrusted: Vec<u8> = untrusted_ids.iter().map(|id| id.saturating_add(1).min(255) as u8).collect();
    let mut out = Vec::new();
    for (view, images) in r.views.iter().zip(&r.images) {
        let Some(camera) = rig.cameras.get(view.camera_index) else {
            continue;
        };
        let Some(color) = images.color.clone() else { continue };
        let render = render_bodies(model, &bodies, &camera.color, &camera.world_from_color);
        let measured = measured_depth_in_color(&view.points, camera);
        let labels = pseudo_labels(&render, &measured, &view.detections, &untrusted, cfg);
        out.push(CameraLabels {
            camera_index: view.camera_index,
            camera_id: view.camera_id.clone(),
            frame_index: view.frame_index,
            labels,
            color: Some(color),
            parser: images.labels.clone(),
            persons: bodies.iter().map(|b| b.person).filter(|p| !untrusted_ids.contains(p)).collect(),
        });
    }
    out
}

/// One image of the set (a `manifest.json` entry).
#[derive(Serialize)]
pub struct Entry {
    pub id: String,
    pub frame: usize,
    pub camera: String,
    pub image: String,
    pub category_ids: String,
    pub instance_ids: String,
    pub ignore: String,
    pub width: u32,
    pub height: u32,
    pub labelled_pixels: usize,
    pub body_pixels: usize,
    pub persons: Vec<u16>,
}

#[derive(Serialize)]
struct Manifest<'a> {
    format: &'static str,
    version: u32,
    recording: &'a str,
    parser: &'a str,
    model: &'a str,
    /// Label value → canonical part name.
    classes: Vec<&'static str>,
    ignore_index: u8,
    config: &'a PseudoConfig,
    entries: &'a [Entry],
}

/// Writes the set as labels arrive; [`Dataset::finish`] writes the manifest and the list.
pub struct Dataset {
    root: PathBuf,
    entries: Vec<Entry>,
}

fn folder(path: &Path) -> Result<(), DatasetError> {
    std::fs::create_dir_all(path).map_err(|e| DatasetError::Folder {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

impl Dataset {
    pub fn create(root: &Path) -> Result<Dataset, DatasetError> {
        for sub in ["Images", "Category_ids", "Instance_ids", "Ignore"] {
            folder(&root.join(sub))?;
        }
        Ok(Dataset {
            root: root.to_owned(),
            entries: Vec::new(),
        })
    }

    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// Writes one camera's image and labels (nothing when it has no colour image).
    pub fn add(&mut self, frame: usize, c: &CameraLabels) -> Result<(), DatasetError> {
        let Some(color) = &c.color else { return Ok(()) };
        let id = format!("{}_{frame:06}", c.camera_id);
        let rel = |sub: &str| format!("{sub}/{id}.png");
        let ignore = LabelImage {
            data: c.labels.parts.data.iter().map(|&l| if l == IGNORE { 255 } else { 0 }).collect(),
            ..c.labels.parts.clone()
        };
        cv::write_rgb(&self.root.join(rel("Images")), color)?;
        cv::write_labels(&self.root.join(rel("Category_ids")), &c.labels.parts)?;
        cv::write_labels(&self.root.join(rel("Instance_ids")), &c.labels.instances)?;
        cv::write_labels(&self.root.join(rel("Ignore")), &ignore)?;
        self.entries.push(Entry {
            image: rel("Images"),
            category_ids: rel("Category_ids"),
            instance_ids: rel("Instance_ids"),
            ignore: rel("Ignore"),
            id,
            frame,
            camera: c.camera_id.clone(),
            width: color.width,
            height: color.height,
            labelled_pixels: c.labels.kept(),
            body_pixels: c.labels.body(),
            persons: c.persons.clone(),
        });
        Ok(())
    }

    /// Writes `manifest.json` and `train_id.txt`.
    pub fn finish(&self, recording: &str, parser: &str, model: &str, cfg: &PseudoConfig) -> Result<(), DatasetError> {
        let manifest = Manifest {
            format: "bodyfuse-pseudolabels",
            version: 1,
            recording,
            parser,
            model,
            classes: Part::ALL.iter().map(|p| p.name()).collect(),
            ignore_index: IGNORE,
            config: cfg,
            entries: &self.entries,
        };
        crate::io::write_json(&self.root.join("manifest.json"), &manifest)?;
        let list = self.root.join("train_id.txt");
        crate::io::write_atomic(&list, |w: &mut dyn Write| {
            for e in &self.entries {
                writeln!(w, "{}", e.id)?;
            }
            Ok(())
        })?;
        Ok(())
    }
}

/// `report.json`: the labels against the ground truth, beside the parser's own labels.
#[derive(Serialize)]
pub struct AgreementReport {
    /// Share of pixels labelled (not ignored), %.
    pub labelled_percent: f64,
    /// Share of the truly-body pixels labelled as body, %.
    pub true_body_labelled_percent: f64,
    /// Pseudo labels vs truth on the labelled pixels.
    pub pseudo: SegMetrics,
    /// The parser vs truth on the same pixels.
    pub parser_on_labelled: SegMetrics,
    /// The parser vs truth on every pixel.
    pub parser_all: SegMetrics,
}

fn percent(a: u64, b: u64) -> f64 {
    if b == 0 {
        0.0
    } else {
        100.0 * a as f64 / b as f64
    }
}

impl AgreementReport {
    pub fn of(a: &Agreement) -> AgreementReport {
        AgreementReport {
            labelled_percent: percent(a.kept_pixels, a.pixels),
            true_body_labelled_percent: percent(a.true_body_labelled, a.true_body_pixels),
            pseudo: seg_metrics(&a.pseudo),
            parser_on_labelled: seg_metrics(&a.parser_on_kept),
            parser_all: seg_metrics(&a.parser_all),
        }
    }

    /// The Markdown table of `report.md`.
    pub fn table(&self) -> String {
        let row = |name: &str, m: &SegMetrics| {
            format!(
                "| {name} | {:.1} | {:.1} | {:.1} | {} |\n",
                m.miou, m.body_iou, m.global_accuracy, m.points
            )
        };
        let mut s = format!(
            "Labelled pixels: {:.1} %; truly-body pixels labelled as body: {:.1} %\n\n",
            self.labelled_percent, self.true_body_labelled_percent
        );
        s += "| labels vs ground truth | part mIoU % | body IoU % | accuracy % | pixels |\n|---|---|---|---|---|\n";
        s += &row("pseudo labels (labelled pixels)", &self.pseudo);
        s += &row("parser (the same pixels)", &self.parser_on_labelled);
        s += &row("parser (every pixel)", &self.parser_all);
        s
    }
}
