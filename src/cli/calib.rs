//! `bodyfuse calib import|check`: convert other calibration formats into `rig.yaml`, and
//! validate a rig file.

use crate::calib::board::Board;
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
    /// Validate a rig.yaml and print a summary; with --recording, also check the rig against the
    /// recording's depth (drift: pairwise ICP on the static background).
    Check(CheckArgs),
    /// Chessboard intrinsics of one camera from photos: prints `rms_px: <value>`, writes cam.yaml.
    Intrinsics(IntrinsicsArgs),
    /// Extrinsics of a camera network from a board recording: writes rig.yaml.
    Extrinsics(ExtrinsicsArgs),
}

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// The rig file (default with --recording: the recording's rig.yaml).
    pub rig: Option<PathBuf>,
    /// A recording whose depth images are checked against the rig (drift check).
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Frames whose static background is used: a,b,c or A..B (default: up to 5 spread over the recording).
    #[arg(long)]
    pub frames: Option<String>,
    /// A pair misaligned by more than this is reported as drift, millimetres.
    #[arg(long, default_value_t = 10.0)]
    pub tolerance_mm: f64,
    /// A recording of the same room captured when the rig was calibrated (nothing moved since):
    /// each camera's background is aligned with its own reference background instead of with
    /// its neighbours', which measures every camera's move directly.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Frames of --reference whose static background is used (default: up to 5 spread over it).
    #[arg(long)]
    pub reference_frames: Option<String>,
    /// A move whose least-constrained direction shows less than this share of its squared
    /// displacement in the depth is reported as unobservable.
    #[arg(long)]
    pub min_observability: Option<f64>,
    /// Write a corrected rig (the moved cameras re-aligned, where observable) to --out.
    #[arg(long)]
    pub refine: bool,
    /// Where --refine writes (default: <recording>/rig_refined.yaml).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct IntrinsicsArgs {
    /// Images of the board (a glob such as 'calib/left*.jpg', or several paths).
    #[arg(long, num_args = 1.., required = true)]
    pub images: Vec<String>,
    /// Inner corners <cols>x<rows>, e.g. 9x6.
    #[arg(long)]
    pub board: String,
    /// Side of one square, metres.
    #[arg(long)]
    pub square_m: f64,
    /// Fit the rational lens model (k1..k6, p1, p2) instead of plumb-bob (k1 k2 p1 p2 k3).
    #[arg(long)]
    pub rational: bool,
    /// Fewest images with the board found.
    #[arg(long, default_value_t = 6)]
    pub min_images: usize,
    /// Camera id written to the file (default: the output file's stem).
    #[arg(long)]
    pub id: Option<String>,
    /// Output cam.yaml.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct ExtrinsicsArgs {
    /// Board recording: <dir>/<cam>/color/<frame>.png|.jpg (and optionally <cam>/depth/).
    #[arg(long)]
    pub recording: PathBuf,
    /// Inner corners <cols>x<rows>, e.g. 9x6.
    #[arg(long)]
    pub board: String,
    /// Side of one square, metres.
    #[arg(long)]
    pub square_m: f64,
    /// Folder of <cam>.yaml intrinsics (default: <recording>/rig.yaml, else each camera's own views).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Reference camera id (default: the first by name).
    #[arg(long)]
    pub reference: Option<String>,
    /// World frame: `reference` (the reference camera) or `floor:<frame>` (the board lying on the floor in that frame, z up).
    #[arg(long, default_value = "reference")]
    pub world: String,
    /// Output rig.yaml.
    #[arg(long)]
    pub out: PathBuf,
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
        CalibCommand::Check(a) => check(a),
        CalibCommand::Intrinsics(a) => intrinsics(a),
        CalibCommand::Extrinsics(a) => extrinsics(a),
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

fn write_text(path: &std::path::Path, text: &str) -> anyhow::Result<()> {
    crate::io::write_bytes(path, text.as_bytes())?;
    Ok(())
}

fn intrinsics(a: IntrinsicsArgs) -> anyhow::Result<()> {
    use crate::calib::intrinsics::{calibrate_intrinsics, detect_in_images, expand_glob, IntrinsicsFile, IntrinsicsOptions};
    let board = Board::parse(&a.board, a.square_m)?;
    let paths: Vec<PathBuf> = a.images.iter().flat_map(|p| expand_glob(p)).collect();
    if paths.is_empty() {
        bail!("--images {}: no image matches", a.images.join(" "));
    }
    let (dets, w, h) = detect_in_images(&paths, &board)?;
    let opts = IntrinsicsOptions {
        board,
        model: if a.rational {
            crate::cv::calib::LensModel::Rational
        } else {
            crate::cv::calib::LensModel::PlumbBob
        },
        min_images: a.min_images,
    };
    let cal = calibrate_intrinsics(&dets, w, h, &opts)?;
    let id =
        a.id.clone()
            .or_else(|| a.out.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "cam".into());
    let c = &cal.camera;
    println!(
        "camera '{id}': {}x{} fx {:.3} fy {:.3} cx {:.3} cy {:.3} dist {:?}",
        c.width,
        c.height,
        c.fx,
        c.fy,
        c.cx,
        c.cy,
        &c.dist[..if a.rational { 8 } else { 5 }]
    );
    for im in &cal.report.per_image {
        println!("  {}: rms_px {:.4}", im.path, im.rms_px);
    }
    for p in &cal.report.board_not_found {
        println!("  {p}: board not found (not used)");
    }
    for n in &cal.report.notes {
        println!("note: {n}");
    }
    println!("rms_px: {:.4}", cal.report.rms_px);
    let file = IntrinsicsFile::new(&id, &cal.camera, Some(cal.report.clone()));
    write_text(&a.out, &file.to_yaml())?;
    println!("wrote {}", a.out.display());
    Ok(())
}

fn parse_world(s: &str) -> anyhow::Result<crate::calib::extrinsics::WorldFrame> {
    use crate::calib::extrinsics::WorldFrame;
    if s == "reference" {
        return Ok(WorldFrame::ReferenceCamera);
    }
    let frame = s
        .strip_prefix("floor:")
        .and_then(|f| f.parse::<usize>().ok())
        .with_context(|| format!("--world '{s}': expected 'reference' or 'floor:<frame>'"))?;
    Ok(WorldFrame::FloorBoard { frame })
}

fn extrinsics(a: ExtrinsicsArgs) -> anyhow::Result<()> {
    use crate::calib::network::{calibrate_network, NetworkOptions};
    let board = Board::parse(&a.board, a.square_m)?;
    let mut eopts = crate::calib::extrinsics::ExtrinsicsOptions::default();
    eopts.world = parse_world(&a.world)?;
    let opts = NetworkOptions {
        board,
        intrinsics_dir: a.intrinsics.clone(),
        reference: a.reference.clone(),
        extrinsics: eopts,
    };
    let cal = calibrate_network(&a.recording, &opts)?;
    let e = &cal.extrinsics;
    println!("intrinsics from {}", cal.intrinsics_source);
    for (cam, f) in &cal.not_found {
        println!("  {cam} frame {f}: board not found");
    }
    for r in &e.rejected {
        println!("  {} frame {}: view not used: {}", r.camera, r.frame, r.reason);
    }
    for c in &e.cameras {
        println!("camera {}: {} view(s), rms_px {:.4}", c.id, c.views, c.rms_px);
    }
    for p in &e.pairs {
        println!(
            "pair {}-{}: {} shared view(s); single-view relative poses within {:.3}° / {:.1} mm (median) of the adjusted one",
            p.a, p.b, p.shared_views, p.rotation_median_deg, p.translation_median_mm
        );
    }
    for d in &cal.depth_offsets {
        println!(
            "camera {}: depth against the colour board plane: {:+.1} mm (median over {} view(s))",
            d.id, d.median_mm, d.views
        );
    }
    println!(
        "bundle adjustment: {} iteration(s), rms {:.4} -> {:.4} px",
        e.iterations, e.initial_rms_px, e.rms_px
    );
    println!("rms_px: {:.4}", e.rms_px);
    write_text(&a.out, &cal.rig.to_yaml())?;
    let back = Rig::load(&a.out)?;
    print!("wrote {}: {}", a.out.display(), back.summary());
    Ok(())
}

/// `--frames`: `a,b,c`, `A..B` (B excluded) or `N`.
fn parse_frames(s: &str) -> anyhow::Result<Vec<usize>> {
    let bad = || format!("--frames '{s}': expected a,b,c or A..B");
    if let Some((a, b)) = s.split_once("..") {
        let a: usize = a.trim().parse().with_context(bad)?;
        let b: usize = b.trim().parse().with_context(bad)?;
        return Ok((a..b).collect());
    }
    s.split(',').map(|x| x.trim().parse::<usize>().with_context(bad)).collect()
}

/// Up to 5 frames spread over `n`, or the `--frames`-style list given.
fn frames_or_spread(given: Option<&str>, n: usize) -> anyhow::Result<Vec<usize>> {
    match given {
        Some(f) => parse_frames(f),
        None => {
            let k = n.clamp(1, 5);
            Ok((0..k).map(|i| i * n / k).collect())
        }
    }
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    use crate::calib::network::RecordingDriftOptions;
    let Some(rec_dir) = &a.recording else {
        let rig_path = a.rig.clone().context("calib check: give a rig file, or --recording <dir>")?;
        let r = Rig::load(&rig_path)?;
        print!("{}: ok, {}", rig_path.display(), r.summary());
        return Ok(());
    };
    let rec = crate::recording::Recording::open(rec_dir)?;
    let mut rec_rig = rec.rig().clone();
    if let Some(p) = &a.rig {
        rec_rig = Rig::load(p)?;
    }
    print!("rig: ok, {}", rec_rig.summary());
    let mut opts = RecordingDriftOptions::default();
    opts.frames = frames_or_spread(a.frames.as_deref(), rec.num_frames())?;
    opts.drift.tolerance_mm = a.tolerance_mm;
    if let Some(m) = a.min_observability {
        opts.drift.min_observability = m;
    }
    let rec = rec
        .with_rig(rec_rig.clone())
        .context("calib check: the rig's camera ids differ from the recording's")?;
    let moved = match &a.reference {
        Some(ref_dir) => {
            let reference = crate::recording::Recording::open(ref_dir).with_context(|| format!("--reference {}", ref_dir.display()))?;
            opts.reference_frames = frames_or_spread(a.reference_frames.as_deref(), reference.num_frames())?;
            check_reference(&rec, &reference, &opts)?
        }
        None => check_pairs(&rec, &opts)?,
    };
    if a.refine {
        let usable: Vec<_> = moved.iter().filter(|m| m.observable).collect();
        if usable.is_empty() {
            println!("--refine: no camera with an observable move; no rig written");
            return Ok(());
        }
        let mut fixed = rec_rig.clone();
        for m in &usable {
            fixed.cameras[m.index].world_from_color = m.world_from_color;
        }
        let out = a.out.clone().unwrap_or_else(|| rec_dir.join("rig_refined.yaml"));
        write_text(&out, &fixed.to_yaml())?;
        let ids: Vec<&str> = usable.iter().map(|m| m.id.as_str()).collect();
        println!("wrote {} (re-aligned: {})", out.display(), ids.join(", "));
    }
    Ok(())
}

/// Prints one camera's estimated move.
fn print_move(m: &crate::calib::drift::MovedCamera, tolerance_mm: f64) {
    let seen = format!("misaligned by {:.1} mm, residual {:.1} mm", m.misalignment_mm, m.residual_mm);
    let verdict = if m.misalignment_mm > tolerance_mm { "moved" } else { "not moved" };
    if m.observable {
        let by = if m.misalignment_mm > tolerance_mm {
            format!(" by {:.1} mm and {:.2}° from its rig pose", m.offset_mm, m.rotation_deg)
        } else {
            format!(
                " (pose estimate {:.1} mm and {:.2}° from its rig pose)",
                m.offset_mm, m.rotation_deg
            )
        };
        println!(
            "camera {}: {verdict}{by} ({seen}, observability {:.1e})",
            m.id, m.observability.weakest
        );
    } else {
        println!(
            "camera {}: {verdict} ({seen}); offset unobservable: its background does not fix the motion {} (observability {:.1e})",
            m.id,
            m.weakest_motion(),
            m.observability.weakest
        );
    }
}

/// `--reference`: each camera against its own reference background; the cameras that moved.
fn check_reference(
    rec: &crate::recording::Recording,
    reference: &crate::recording::Recording,
    opts: &crate::calib::network::RecordingDriftOptions,
) -> anyhow::Result<Vec<crate::calib::drift::MovedCamera>> {
    let per_camera = crate::calib::network::reference_drift(rec, reference, opts)?;
    let tol = opts.drift.tolerance_mm;
    let (mut moved, mut blind) = (Vec::new(), Vec::new());
    for (cam, m) in rec.rig().cameras.iter().zip(per_camera) {
        let Some(m) = m else {
            println!("camera {}: too little overlap with its reference background to align", cam.id);
            continue;
        };
        print_move(&m, tol);
        if m.misalignment_mm > tol {
            moved.push(m);
        } else if !m.observable {
            blind.push(m.id.clone());
        }
    }
    let named: Vec<String> = moved
        .iter()
        .map(|m| {
            if m.observable {
                format!("{} ({:.1} mm, {:.2}°)", m.id, m.offset_mm, m.rotation_deg)
            } else {
                format!("{} (offset unobservable)", m.id)
            }
        })
        .collect();
    if named.is_empty() {
        println!("drift: none above {tol:.1} mm");
    } else {
        println!("drift: moved: {}", named.join(", "));
    }
    if !blind.is_empty() {
        println!(
            "drift: {}: no move seen, but the background leaves a direction unmeasured: a move along it would not show",
            blind.join(", ")
        );
    }
    Ok(moved)
}

/// One line per compared camera pair.
fn print_pairs(pairs: &[crate::calib::drift::PairDrift]) {
    for p in pairs {
        println!(
            "pair {}-{}: {} overlapping points, misaligned by {:.1} mm / {:.2}° (residual {:.1} mm, observability {:.1e}){}",
            p.a,
            p.b,
            p.overlap_points,
            p.misalignment_mm,
            p.rotation_deg,
            p.residual_mm,
            p.observability.weakest,
            if p.well_posed {
                ""
            } else {
                " [overlap does not fix all 6 DOF: not used]"
            }
        );
    }
}

/// Without a reference: pairwise alignment of neighbouring cameras; the camera most likely moved.
fn check_pairs(
    rec: &crate::recording::Recording,
    opts: &crate::calib::network::RecordingDriftOptions,
) -> anyhow::Result<Vec<crate::calib::drift::MovedCamera>> {
    let (report, _) = crate::calib::network::recording_drift(rec, opts)?;
    let min_obs = opts.drift.min_observability;
    print_pairs(&report.pairs);
    let Some(m) = report.moved else {
        let blind: Vec<String> = report
            .pairs
            .iter()
            .filter(|p| p.observability.weakest < min_obs)
            .map(|p| format!("{}-{}", p.a, p.b))
            .collect();
        println!("drift: none above {:.1} mm", opts.drift.tolerance_mm);
        if !blind.is_empty() {
            println!(
                "drift: pairs {} overlap on a background that leaves a direction unmeasured (e.g. floor only): a move along it would not show; check against a reference recording (--reference)",
                blind.join(", ")
            );
        }
        return Ok(Vec::new());
    };
    if m.observable {
        println!(
            "drift: camera '{}' most likely moved: by {:.1} mm and {:.2}° from its rig pose (observability {:.1e})",
            m.id, m.offset_mm, m.rotation_deg, m.observability.weakest
        );
    } else {
        println!(
            "drift: camera '{}' most likely moved; its offset is unobservable from the background it shares with the others (not fixed: {}); check against a reference recording (--reference)",
            m.id,
            m.weakest_motion()
        );
    }
    Ok(vec![m])
}
