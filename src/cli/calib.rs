//! `bodyfuse calib import|check`: convert other calibration formats into `rig.yaml`, and
//! validate a rig file.

use crate::calib::import::{import_easymocap, import_openptrack, import_panoptic, EasyMocapOptions};
use crate::calib::Rig;
use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibArgs {
    #[command(subcommand)]
    pub command: CalibCommand,
}

#[derive(Subcommand, Debug)]
pub enum CalibCommand {
    /// Convert a calibration from another tool into a bodyfuse rig.yaml.
    Import(ImportArgs),
    /// Validate a rig.yaml (orthonormal rotations, positive focal lengths, image sizes) and print a summary.
    Check {
        /// The rig file.
        rig: PathBuf,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ImportFormat {
    /// EasyMocap / OpenCV FileStorage: --intri intri.yml --extri extri.yml [--image-size WxH].
    Easymocap,
    /// CMU Panoptic Kinoptic: --input kcalibration_<seq>.json.
    Panoptic,
    /// OpenPTrack: --input camera_poses.yaml --intrinsics <dir of ROS camera_info <name>.yaml>.
    Openptrack,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// Source format.
    #[arg(long, value_enum)]
    pub format: ImportFormat,
    /// The input file (panoptic, openptrack).
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// EasyMocap intri.yml.
    #[arg(long)]
    pub intri: Option<PathBuf>,
    /// EasyMocap extri.yml.
    #[arg(long)]
    pub extri: Option<PathBuf>,
    /// Image size WxH for EasyMocap cameras whose intri.yml has no W_/H_ entries.
    #[arg(long)]
    pub image_size: Option<String>,
    /// Folder of ROS camera_info files `<camera>.yaml` (openptrack).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// uint16 depth value per metre (easymocap, openptrack; Panoptic is millimetres).
    #[arg(long, default_value_t = 1000.0)]
    pub depth_units_per_m: f64,
    /// Output rig.yaml.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--image-size '{s}': expected WxH, e.g. 1920x1080"))?;
    let w: u32 = w.trim().parse().with_context(|| format!("--image-size '{s}': bad width"))?;
    let h: u32 = h.trim().parse().with_context(|| format!("--image-size '{s}': bad height"))?;
    if w == 0 || h == 0 {
        bail!("--image-size '{s}': must be positive");
    }
    Ok((w, h))
}

pub fn run(args: CalibArgs) -> anyhow::Result<()> {
    match args.command {
        CalibCommand::Check { rig } => {
            let r = Rig::load(&rig)?;
            print!("{}: ok, {}", rig.display(), r.summary());
            Ok(())
        }
        CalibCommand::Import(a) => {
            let need = |p: &Option<PathBuf>, flag: &str| {
                p.clone().with_context(|| {
                    format!(
                        "--format {} needs {flag}",
                        clap::ValueEnum::to_possible_value(&a.format)
                            .map(|v| v.get_name().to_owned())
                            .unwrap_or_default()
                    )
                })
            };
            let rig = match a.format {
                ImportFormat::Easymocap => {
                    let image_size = a.image_size.as_deref().map(parse_size).transpose()?;
                    import_easymocap(
                        &need(&a.intri, "--intri")?,
                        &need(&a.extri, "--extri")?,
                        &EasyMocapOptions {
                            image_size,
                            depth_units_per_m: a.depth_units_per_m,
                        },
                    )?
                }
                ImportFormat::Panoptic => import_panoptic(&need(&a.input, "--input")?)?,
                ImportFormat::Openptrack => import_openptrack(
                    &need(&a.input, "--input")?,
                    &need(&a.intrinsics, "--intrinsics")?,
                    a.depth_units_per_m,
                )?,
            };
            rig.save(&a.out)?;
            // Read back what was written: the file must pass the same checks as any rig.
            let back = Rig::load(&a.out)?;
            print!("wrote {}: {}", a.out.display(), back.summary());
            Ok(())
        }
    }
}
