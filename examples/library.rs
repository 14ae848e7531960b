//! bodyfuse as a library: the pipeline on a recording, frame set by frame set, without the CLI.
//!
//! ```sh
//! cargo run --release --example library -- examples/sample
//! ```
//!
//! Uses the recording's ground-truth part and instance masks (`MaskParser`, `InstanceBoxDetector`)
//! so that it needs no ONNX model; swap in `parse::SpecParser` / `parse::SpecDetector` for BodyPix
//! and YOLOX. Prints each frame set's tracks with their fitted body's residual.

use anyhow::Context;
use bodyfuse::body::BodyModel;
use bodyfuse::fit::FitConfig;
use bodyfuse::parse::{InstanceBoxDetector, MaskParser};
use bodyfuse::pipeline::{FitStage, Pipeline, PipelineConfig, RecordingSource, TruthInputs};
use bodyfuse::recording::Recording;

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).unwrap_or_else(|| "examples/sample".into());
    let rec = Recording::open(path.as_ref()).with_context(|| format!("opening {path}"))?;
    let model = BodyModel::load_default().context("loading the default body model")?;
    let (parser, detector) = (MaskParser::new(), InstanceBoxDetector);
    let fit = FitStage::new(&model, FitConfig::default())?;
    let mut pipeline = Pipeline::new(rec.rig(), &parser, &detector, PipelineConfig::default(), Some(fit))?;
    let source = RecordingSource::new(
        &rec,
        TruthInputs {
            part_masks: true,
            instances: true,
        },
    );
    for i in 0..rec.num_frames() {
        let r = pipeline.step(source.frame(i)?)?;
        for p in &r.fusion.persons {
            let residual = r.fit_of(p.id).map(|f| f.report.residual_median_m * 1e3);
            println!(
                "frame {i}: track {} at ({:.2}, {:.2}, {:.2}) m, {} points, fit residual {}",
                p.id,
                p.centroid.x,
                p.centroid.y,
                p.centroid.z,
                p.cloud.len(),
                residual.map(|r| format!("{r:.1} mm")).unwrap_or_else(|| "-".into())
            );
        }
        for c in &r.report.cameras {
            for n in &c.notes {
                println!("frame {i}: camera {}: {n}", c.camera_id);
            }
        }
    }
    Ok(())
}
