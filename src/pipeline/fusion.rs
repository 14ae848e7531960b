//! The fusion stage: the view results of one frame set → multi-view fusion (stages 2–4 of
//! [`crate::fuse`]) → tracking (every person gets its track id) → the body-model fit of every
//! person, warm-started from its track → the fused cloud's labels refined from the fitted
//! bodies. It needs the rig (for the cameras' poses) and the body model; nothing else.

use super::camera::{CameraNote, ViewImages, ViewResult};
use super::prior::{apply_prior, explained_fraction, next_prior, take_parts, PriorBody, PriorCandidate};
use super::prior::{PriorConfig, PriorStats};
use super::track::{TrackId, Tracker};
use super::{CameraReport, FrameReport, FrameResult, PersonFitSummary, PipelineConfig, PipelineError};
use crate::body::BodyModel;
use crate::calib::{RgbdCamera, Rig};
use crate::cloud::NO_PERSON;
use crate::fit::{FitConfig, FitError, Fitter, FrameFit, PersonInput};
use crate::fuse::{fuse_with_view_boxes, FusionOutput, ViewBoxResult, ViewInput};
use std::time::Instant;

/// The body-model fit of the fusion stage: the model, its fitter (built once) and the config.
pub struct FitStage<'m> {
    pub model: &'m BodyModel,
    pub fitter: Fitter<'m>,
    /// Why the fitter runs without its learned pose prior, when it does.
    pub note: Option<String>,
}

impl<'m> FitStage<'m> {
    /// The production fitter for `model` (see [`crate::fit::production_fitter`]).
    pub fn new(model: &'m BodyModel, cfg: FitConfig) -> Result<FitStage<'m>, FitError> {
        cfg.validate()?;
        let (fitter, note) = crate::fit::production_fitter(model, &cfg)?;
        Ok(FitStage { model, fitter, note })
    }

    pub fn config(&self) -> &FitConfig {
        self.fitter.config()
    }
}

/// The fusion stage of a pipeline (one per rig; it keeps the tracks between frame sets).
pub struct FusionStage<'m> {
    rig: Rig,
    cfg: PipelineConfig,
    fit: Option<FitStage<'m>>,
    tracker: Tracker,
    /// The predicted bodies for the next frame set (`prior.enabled`; empty on the first).
    prior: Vec<PriorBody>,
}

impl<'m> FusionStage<'m> {
    /// `cfg` must be validated ([`PipelineConfig::validate`]).
    pub fn new(rig: Rig, cfg: PipelineConfig, fit: Option<FitStage<'m>>) -> FusionStage<'m> {
        let tracker = Tracker::new(cfg.tracking.clone());
        if cfg.prior.enabled && fit.is_some() {
            // The prior renders into every depth camera from the second frame set on.
            use rayon::prelude::*;
            rig.cameras.par_iter().for_each(|c| crate::render::prepare(&c.depth));
        }
        FusionStage {
            rig,
            cfg,
            fit,
            tracker,
            prior: Vec::new(),
        }
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    pub fn fit_stage(&self) -> Option<&FitStage<'m>> {
        self.fit.as_ref()
    }

    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// The predicted bodies the next frame set's prior will use.
    pub fn prior_bodies(&self) -> &[PriorBody] {
        &self.prior
    }

    /// Fuses, tracks, fits and refines one frame set. `views` may miss cameras (a camera that
    /// failed or was late) or be empty; `images` (same order, may be empty) are carried into
    /// the result for the viewer. Only a bad configuration is an error.
    pub fn step(
        &mut self,
        frame: usize,
        timestamp_s: Option<f64>,
        mut views: Vec<ViewResult>,
        images: Vec<ViewImages>,
    ) -> Result<FrameResult, PipelineError> {
        let t0 = Instant::now();
        let mut report = FrameReport {
            frame,
            timestamp_s,
            ..Default::default()
        };
        for v in &views {
            report.cameras.push(CameraReport::of(v));
            report.times.parse_ms = report.times.parse_ms.max(v.times.parse_ms);
            report.times.backproject_ms = report.times.backproject_ms.max(v.times.backproject_ms);
            report.times.boxes_ms = report.times.boxes_ms.max(v.times.boxes_ms);
            report.times.camera_ms = report.times.camera_ms.max(v.times.total_ms);
        }
        // 0. Prior: body points no tracked body explains become background.
        let tp = Instant::now();
        let prior = std::mem::take(&mut self.prior);
        if let (true, Some(stage)) = (self.cfg.prior.enabled, &self.fit) {
            let stats = apply_prior(stage.model, &self.rig, &prior, &mut views, &self.cfg.prior);
            if stats.dropped > 0 {
                report.notes.push(format!(
                    "prior: {} of {} body points no tracked body explains became background",
                    stats.dropped, stats.body_points
                ));
            }
            report.prior = Some(stats);
        }
        report.times.prior_ms = ms(tp);
        // 1. Fusion (the views' Algorithm 1 boxes came with them).
        let tf = Instant::now();
        let mut fusion = self.fuse(&views)?;
        report.times.fuse_ms = ms(tf);
        route_fusion_notes(&fusion, &mut report);
        // 2. Tracking: fused person ids become track ids.
        let centroids: Vec<_> = fusion.persons.iter().map(|p| p.centroid).collect();
        let assigned = self.tracker.assign(&centroids);
        let ids: Vec<TrackId> = assigned.iter().map(|a| a.0).collect();
        relabel_persons(&mut fusion, &ids);
        report.persons = fusion.persons.len();
        report.tracks = ids.clone();
        report.fusion = fusion.stats.clone();
        let reinitialised = self.disagreeing_tracks(&prior, &fusion, report.prior.as_ref());
        if fusion.persons.is_empty() {
            report.notes.push("no person found in this frame".into());
        }
        let mut result = FrameResult {
            report,
            views,
            images,
            fusion,
            ..Default::default()
        };
        result.cloud = {
            let inputs = inputs(&self.rig, &result.views);
            result.fusion.labelled_cloud(&inputs)
        };
        // 2b. Prior, part half: the fused cloud's body points take their predicted body's part;
        // 3. fit, warm-started from the tracks. Side by side: the part half rewrites the fused
        // cloud, which the fit does not read (it fits each person's cloud with the parser's parts).
        let parts_on = self.cfg.prior.enabled && self.cfg.prior.parts;
        let agreeing: Vec<PriorBody> = prior
            .into_iter()
            .filter(|b| parts_on && !reinitialised.contains(&b.person))
            .collect();
        let (taken, fitted) = {
            let (cloud, fusion, views) = (&mut result.cloud, &result.fusion, &result.views);
            let (stage, rig, prior_cfg) = (self.fit.as_ref(), &self.rig, &self.cfg.prior);
            rayon::join(
                || {
                    let tp = Instant::now();
                    let s = stage.filter(|_| parts_on)?;
                    Some((take_parts(cloud, &agreeing, s.model.vertex_parts(), prior_cfg), ms(tp)))
                },
                || {
                    let tfit = Instant::now();
                    stage.map(|s| (fit_persons(s, rig, fusion, views, assigned), ms(tfit)))
                },
            )
        };
        if let (Some((taken, parts_ms)), Some(stats)) = (taken, result.report.prior.as_mut()) {
            stats.relabelled = taken.relabelled;
            stats.claimed = taken.claimed;
            result.report.times.prior_ms += parts_ms;
        }
        // 4. Labels refined from the fits.
        if let (Some(stage), Some((fits, fit_ms))) = (&self.fit, fitted) {
            for (k, r) in &fits.persons {
                self.tracker.set_fit(*k, r.as_ref().ok().map(|f| f.params.clone()));
            }
            if self.cfg.prior.enabled {
                self.prior = next_prior_of(&self.cfg.prior, &fits, &reinitialised);
            }
            result.report.times.fit_ms = fit_ms;
            result.report.notes.extend(fits.claims.iter().map(|c| format!("fit: {c}")));
            result.report.fits = fits.persons.iter().map(|(k, r)| PersonFitSummary::of(*k, r)).collect();
            if self.cfg.refine_labels {
                let tr = Instant::now();
                let cell = self.cfg.fusion.voxel_size_m;
                result.refined = Some(crate::fit::refine_frame_cloud(
                    stage.model,
                    stage.config(),
                    &result.cloud,
                    &fits,
                    cell,
                ));
                result.report.times.refine_ms = ms(tr);
            }
            result.fits = Some(fits);
        }
        result.report.times.fusion_stage_ms = ms(t0);
        result.report.times.total_ms = result.report.times.camera_ms + result.report.times.fusion_stage_ms;
        Ok(result)
    }

    /// Tracks whose prior disagreed with the data: in the views (stage 0), or with their
    /// person's fused body points.
    fn disagreeing_tracks(&self, prior: &[PriorBody], fusion: &FusionOutput, stats: Option<&PriorStats>) -> Vec<TrackId> {
        let cfg = &self.cfg.prior;
        let in_views: Vec<TrackId> = stats.map(|s| s.reinitialised.clone()).unwrap_or_default();
        let in_fusion = prior.iter().filter(|b| !in_views.contains(&b.person)).filter(|b| {
            fusion.persons.iter().find(|p| p.id == b.person).is_some_and(|p| {
                explained_fraction(b, &p.cloud.points, cfg.max_body_distance_m).is_some_and(|f| f < cfg.min_explained_fraction)
            })
        });
        let in_fusion: Vec<TrackId> = in_fusion.map(|b| b.person).collect();
        in_views.into_iter().chain(in_fusion).collect()
    }

    fn fuse(&self, views: &[ViewResult]) -> Result<FusionOutput, PipelineError> {
        let detections: Vec<Vec<[f32; 4]>> = views.iter().map(|v| v.detections.iter().map(|d| d.box_px).collect()).collect();
        let mut inputs = Vec::with_capacity(views.len());
        let mut local = Vec::with_capacity(views.len());
        for (v, d) in views.iter().zip(&detections) {
            let Some(camera) = self.rig.cameras.get(v.camera_index) else {
                continue;
            };
            inputs.push(view_input(v, camera, d));
            local.push(v.boxes.clone().unwrap_or_else(|| ViewBoxResult {
                boxes: crate::fuse::ViewBoxes {
                    camera_index: camera_u8(v.camera_index),
                    ..Default::default()
                },
                notes: Vec::new(),
            }));
        }
        Ok(fuse_with_view_boxes(&inputs, local, &self.cfg.fusion)?)
    }
}

/// The fits of the fused persons, warm-started from their tracks (`assigned`: per person its
/// track and the track's last fit), with the views' free space for the side and limb tests.
fn fit_persons(
    stage: &FitStage,
    rig: &Rig,
    fusion: &FusionOutput,
    views: &[ViewResult],
    assigned: Vec<(TrackId, Option<crate::body::BodyParams>)>,
) -> FrameFit {
    let persons: Vec<PersonInput> = fusion
        .persons
        .iter()
        .zip(assigned)
        .map(|(p, (track, warm))| PersonInput {
            person: track,
            points: p.cloud.points.clone(),
            warm_start: warm,
        })
        .collect();
    let seen = free_space(rig, views, stage.config());
    crate::fit::fit_frame_seen(&stage.fitter, &persons, seen.as_ref())
}

/// Next frame set's predicted bodies: this frame set's trusted fits (constant position),
/// except those of `reinitialised` tracks.
fn next_prior_of(cfg: &PriorConfig, fits: &FrameFit, reinitialised: &[TrackId]) -> Vec<PriorBody> {
    let candidates = fits.persons.iter().filter_map(|(k, r)| {
        r.as_ref().ok().map(|f| PriorCandidate {
            person: *k,
            residual_median_m: f.report.residual_median_m,
            relabelled_fraction: f.report.relabelled_fraction,
            vertices: &f.output.vertices,
        })
    });
    next_prior(cfg, candidates, reinitialised)
}

fn view_input<'a>(v: &'a ViewResult, camera: &'a RgbdCamera, detections: &'a [[f32; 4]]) -> ViewInput<'a> {
    ViewInput {
        camera_index: camera_u8(v.camera_index),
        camera,
        labels: None,
        detections,
        points: &v.points,
        soft: &v.soft,
    }
}

/// The fusion inputs of a frame's views, in view order (views of cameras not in the rig skipped).
pub(super) fn inputs<'a>(rig: &'a Rig, views: &'a [ViewResult]) -> Vec<ViewInput<'a>> {
    views
        .iter()
        .filter_map(|v| rig.cameras.get(v.camera_index).map(|c| view_input(v, c, &[])))
        .collect()
}

/// The views' depth maps for the fitter's side and limb tests (None when neither runs).
fn free_space(rig: &Rig, views: &[ViewResult], cfg: &crate::fit::FitConfig) -> Option<crate::fit::FreeSpace> {
    let r = &cfg.research;
    let tests = (r.limb_test || r.sides == crate::fit::SideMode::Test) && r.free_space_weight > 0.0;
    if !tests && r.free_space_fit_weight <= 0.0 {
        return None;
    }
    let views = views
        .iter()
        .filter_map(|v| {
            let cam = rig.cameras.get(v.camera_index)?;
            let depth_from_world = cam.world_from_depth().inverse();
            let p_world = v.points.iter().map(|p| p.point());
            Some(crate::fit::DepthView::from_points(
                cam.depth.clone(),
                depth_from_world,
                p_world,
                &v.depth_pixels,
            ))
        })
        .collect();
    Some(crate::fit::FreeSpace {
        views,
        tolerance_m: r.free_space_tolerance_m,
        margin_px: r.free_space_margin_px,
    })
}

pub(super) fn camera_u8(i: usize) -> u8 {
    i.min(u8::MAX as usize) as u8
}

/// Fusion's notes go to the camera they are about, or to the frame.
fn route_fusion_notes(fusion: &FusionOutput, report: &mut FrameReport) {
    for n in &fusion.notes {
        let note = CameraNote::Fusion {
            message: n.message.clone(),
        };
        match report.cameras.iter_mut().find(|c| camera_u8(c.camera_index) == n.camera_index) {
            Some(c) => c.notes.push(note.to_string()),
            None => report.notes.push(n.message.clone()),
        }
    }
    for vb in &fusion.view_boxes {
        if let Some(c) = report.cameras.iter_mut().find(|c| camera_u8(c.camera_index) == vb.camera_index) {
            c.boxes = vb.boxes.len();
        }
    }
}

/// Replaces fusion's per-frame person indices by track ids everywhere they appear.
fn relabel_persons(fusion: &mut FusionOutput, ids: &[TrackId]) {
    let map = |k: u16| -> u16 {
        if k == NO_PERSON {
            k
        } else {
            ids.get(k as usize).copied().unwrap_or(NO_PERSON)
        }
    };
    for p in &mut fusion.persons {
        p.id = map(p.id);
        for q in &mut p.cloud.points {
            q.person = map(q.person);
        }
    }
    for a in &mut fusion.assignments {
        a.person = map(a.person);
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
