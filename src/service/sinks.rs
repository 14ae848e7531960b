//! Where a frame result goes once it is made, for every way of running the fusion stage (`run`,
//! `serve`, the fusion node): the per-frame files ([`super::outputs`]), the Rerun stream
//! ([`crate::viz`] through [`super::viewer`]), and the JSON-lines report (`report.jsonl`, a line
//! per frame set as it finishes). [`FrameSinks::close`] closes the viewer stream and writes the
//! final report (`report.json`), whatever state the run ended in.

use super::{outputs, viewer};
use crate::body::BodyModel;
use crate::calib::Rig;
use crate::cloud::LabelledCloud;
use crate::pipeline::FrameResult;
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What a run writes and streams (see [`FrameSinks::open`]).
pub struct SinkOptions<'a> {
    pub out: &'a Path,
    pub rig: &'a Rig,
    pub model: Option<&'a BodyModel>,
    /// Voxel size of the scene cloud's background (the pipeline config's).
    pub scene_voxel_size_m: f64,
    /// Fusion's growth of the person boxes (drawn as fusion uses them).
    pub box_margin_m: f64,
    /// Write the per-frame files (`frames/`).
    pub write_frames: bool,
    pub viewer: &'a [crate::viz::VizSink],
}

/// The open outputs of a run.
pub struct FrameSinks<'a> {
    writer: Option<outputs::FrameWriter<'a>>,
    viz: Option<crate::viz::Viz>,
    lines: crate::io::JsonLines,
    rig: &'a Rig,
    model: Option<&'a BodyModel>,
    scene_voxel_size_m: f64,
    box_margin_m: f64,
    report_path: PathBuf,
}

impl<'a> FrameSinks<'a> {
    /// Creates the output folder, `report.jsonl` and the viewer stream (its set-up logged).
    pub fn open(o: &SinkOptions<'a>) -> anyhow::Result<FrameSinks<'a>> {
        std::fs::create_dir_all(o.out).with_context(|| format!("creating {}", o.out.display()))?;
        let writer = if o.write_frames {
            Some(outputs::FrameWriter::new(o.out, o.model, o.scene_voxel_size_m)?)
        } else {
            None
        };
        let viz = if o.viewer.is_empty() {
            None
        } else {
            let v = crate::viz::Viz::new("bodyfuse", o.viewer)?;
            v.log_setup(o.rig, o.rig.world_up)?;
            Some(v)
        };
        Ok(FrameSinks {
            writer,
            viz,
            lines: crate::io::JsonLines::create(&o.out.join("report.jsonl"))?,
            rig: o.rig,
            model: o.model,
            scene_voxel_size_m: o.scene_voxel_size_m,
            box_margin_m: o.box_margin_m,
            report_path: o.out.join("report.json"),
        })
    }

    /// Where viewers can connect, with a `Serve` sink.
    pub fn serve_url(&self) -> Option<String> {
        self.viz.as_ref().and_then(|v| v.serve_url())
    }

    pub fn report_path(&self) -> &Path {
        &self.report_path
    }

    pub fn lines_path(&self) -> &Path {
        self.lines.path()
    }

    /// Writes the frame's files, streams it, and appends `line` (its report) to `report.jsonl`.
    /// `dropped`: frame sets dropped so far (a viewer plot). Returns the scene cloud.
    pub fn frame<L: Serialize>(&mut self, r: &FrameResult, line: &L, dropped: usize) -> anyhow::Result<LabelledCloud> {
        let cloud = match &self.writer {
            Some(w) => w.write(r)?,
            None => r.scene_cloud(self.scene_voxel_size_m),
        };
        if let Some(v) = &self.viz {
            v.log_frame(&viewer::viz_frame(
                r,
                self.rig,
                self.model,
                &cloud.points,
                self.box_margin_m,
                dropped,
            ))?;
        }
        self.lines.append(line)?;
        Ok(cloud)
    }

    /// Closes the viewer stream, appends `{"summary": summary}` to `report.jsonl` and writes
    /// `report` to `report.json`. The report is written even when closing the stream failed;
    /// that error is returned after.
    pub fn close<S: Serialize, R: Serialize>(mut self, summary: &S, report: &R) -> anyhow::Result<()> {
        let closed = self.viz.take().map(|v| v.close());
        self.lines.append(&serde_json::json!({ "summary": summary }))?;
        crate::io::write_json(&self.report_path, report)?;
        if let Some(c) = closed {
            c?;
        }
        Ok(())
    }

    /// Closes the viewer stream only (a run that ended in an error keeps `report.jsonl`).
    pub fn abandon(mut self) {
        if let Some(v) = self.viz.take() {
            let _ = v.close();
        }
    }
}
