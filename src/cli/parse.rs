//! `bodyfuse parse <image>... --out <dir>`: run the parser and detector on photos, to see whether a
//! model suits your cameras. Writes, per image `<stem>`: `<stem>_labels.png` (canonical part ids),
//! `<stem>_overlay.png` (part colours + boxes) and `<stem>_boxes.json` (`[{"box": [x0, y0, x1, y1], "score": s}]`).

use crate::cv;
use crate::parse::{
    self, Detector, ExecutionProvider, MaskParser, ParseMode, Parser, ParserChoice, ParsingConfig, PersonBox, RuntimeConfig,
};
use crate::parts::Part;
use crate::pipeline::PipelineConfig;
use anyhow::{bail, Context};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct ParseArgs {
    /// Colour images (PNG/JPEG).
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Parser: `bodypix` (models/bodypix.yaml), `masks` (with --masks), or a spec YAML path.
    #[arg(long, default_value = "bodypix")]
    pub spec: String,
    /// Detector spec YAML (default: models/yolox_nano.yaml).
    #[arg(long)]
    pub detector_spec: Option<PathBuf>,
    /// Skip person detection.
    #[arg(long)]
    pub no_detector: bool,
    /// Per-person (top-down) parsing: detection first, one crop per box (the crop defaults of
    /// run.yaml's `parsing`); also writes `<stem>_instances.png` (value k + 1 = box k, 0 = none).
    #[arg(long, conflicts_with = "no_detector")]
    pub per_person: bool,
    /// For `--spec masks`: one label PNG per image, in the same order.
    #[arg(long, num_args = 1..)]
    pub masks: Vec<PathBuf>,
    /// Intra-op threads per model (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Use the CUDA execution provider (build with `--features cuda`).
    #[arg(long)]
    pub cuda: bool,
    /// Path of libonnxruntime (default: ORT_DYLIB_PATH, then .ort/ beside the repo/executable).
    #[arg(long)]
    pub ort_library: Option<PathBuf>,
}

pub fn run(args: ParseArgs) -> anyhow::Result<()> {
    let runtime = RuntimeConfig {
        ort_library: args.ort_library.clone(),
        intra_threads: args.threads,
        execution_provider: if args.cuda {
            ExecutionProvider::Cuda
        } else {
            ExecutionProvider::Cpu
        },
        ..RuntimeConfig::default()
    };
    let choice: ParserChoice = args.spec.parse()?;
    if choice == ParserChoice::Masks && args.masks.len() != args.images.len() {
        bail!(
            "--spec masks needs one --masks file per image ({} images, {} masks)",
            args.images.len(),
            args.masks.len()
        );
    }
    let parser: Box<dyn Parser> = match &choice {
        ParserChoice::Masks => Box::new(MaskParser::new()),
        c => parse::open_parser(c, &runtime)?,
    };
    let detector = if args.no_detector {
        None
    } else {
        Some(parse::open_detector(args.detector_spec.as_deref(), &runtime)?)
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let names = output_names(&args.images);
    let mut failed = 0;
    for (i, path) in args.images.iter().enumerate() {
        let result = (|| -> anyhow::Result<()> {
            let image = cv::read_rgb(path)?;
            let masks = match choice {
                ParserChoice::Masks => Some(cv::read_labels(&args.masks[i])?),
                _ => None,
            };
            let stem = &names[i];
            let t0 = Instant::now();
            let (labels, boxes, t1) = if args.per_person {
                let boxes = match &detector {
                    Some(d) => d.detect(&image)?,
                    None => Vec::new(),
                };
                let t1 = Instant::now();
                let cfg = ParsingConfig {
                    mode: ParseMode::PerPerson,
                    ..Default::default()
                };
                let kept: Vec<PersonBox> = boxes
                    .iter()
                    .filter(|b| b.score >= PipelineConfig::default().min_detection_score)
                    .copied()
                    .collect();
                let p = parser.parse_persons(&image, &kept, &cfg, masks.as_ref())?;
                if let Some(inst) = &p.instances {
                    cv::write_labels(&args.out.join(format!("{stem}_instances.png")), inst)?;
                }
                (p.labels, kept, t1)
            } else {
                let labels = parser.parse(&image, masks.as_ref())?;
                let t1 = Instant::now();
                let boxes = match &detector {
                    Some(d) => d.detect(&image)?,
                    None => Vec::new(),
                };
                (labels, boxes, t1)
            };
            let t2 = Instant::now();
            // Parser first, detector second in whole-frame mode; the other way round per person.
            let (parse_ms, detect_ms) = if args.per_person {
                ((t2 - t1).as_secs_f64() * 1e3, (t1 - t0).as_secs_f64() * 1e3)
            } else {
                ((t1 - t0).as_secs_f64() * 1e3, (t2 - t1).as_secs_f64() * 1e3)
            };
            cv::write_labels(&args.out.join(format!("{stem}_labels.png")), &labels)?;
            cv::write_rgb(
                &args.out.join(format!("{stem}_overlay.png")),
                &parse::overlay(&image, &labels, &boxes, 0.55),
            )?;
            let json = args.out.join(format!("{stem}_boxes.json"));
            std::fs::write(&json, serde_json::to_string_pretty(&boxes)?).with_context(|| format!("cannot write {}", json.display()))?;
            let person = labels.data.iter().filter(|l| **l != Part::Background.id()).count() as f64 / labels.data.len().max(1) as f64;
            println!(
                "{}: {}x{}, parser {} {:.1} ms ({:.1}% person pixels), detector {:.1} ms, {} person box(es)",
                path.display(),
                image.width,
                image.height,
                parser.name(),
                parse_ms,
                person * 100.0,
                detect_ms,
                boxes.len()
            );
            Ok(())
        })();
        if let Err(e) = result {
            eprintln!("{}: {e:#}", path.display());
            failed += 1;
        }
    }
    if failed > 0 {
        bail!("{failed} of {} image(s) failed", args.images.len());
    }
    Ok(())
}

/// Output name per image: the file stem, or — when stems repeat (e.g. `<rec>/cam0/color/000000.png`
/// and `<rec>/cam1/color/000000.png`) — the last folders and the stem joined by `_` (`cam0_color_000000`).
fn output_names(images: &[PathBuf]) -> Vec<String> {
    let name = |p: &PathBuf, k: usize| -> String {
        let mut parts: Vec<String> = p
            .with_extension("")
            .components()
            .rev()
            .take(k)
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        parts.reverse();
        parts.join("_")
    };
    for k in 1..=4 {
        let names: Vec<String> = images.iter().map(|p| name(p, k)).collect();
        let unique: std::collections::HashSet<&String> = names.iter().collect();
        if unique.len() == names.len() {
            return names;
        }
    }
    images.iter().enumerate().map(|(i, p)| format!("{i:03}_{}", name(p, 1))).collect()
}
