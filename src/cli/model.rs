//! `bodyfuse model info|forward|bench`: inspect, pose and time a body model.

use crate::body::{BodyModel, BodyParams, JacobianRequest, SmplxParams};
use crate::parts::Part;
use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct ModelArgs {
    #[command(subcommand)]
    pub command: ModelCommand,
}

#[derive(Subcommand, Debug)]
pub enum ModelCommand {
    /// Print counts, joint names and part-label counts of a model file.
    Info {
        /// Body model `.npz` (SMPL-X key layout).
        model: PathBuf,
    },
    /// Pose a model and write `vertices` (V×3) and `joints` (J×3) as float64 arrays to an npz.
    Forward {
        #[arg(long)]
        model: PathBuf,
        /// JSON or npz with SMPL-X-named arrays (`betas`, `expression`, `global_orient`, `body_pose`, ...,
        /// `transl`, or `full_pose`); missing ones are zero.
        #[arg(long)]
        params: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Storage precision of the pose correctives: f32 (exact, default) or f16 (opt-in: half the
        /// bytes read, not exact; `model bench --synthetic-smplx` prints its measured error).
        #[arg(long, default_value = "f32")]
        posedirs: crate::body::PosePrecision,
    },
    /// Median time of one forward pass, with and without derivatives, measured in-process.
    Bench {
        /// Body model `.npz` to time (default: the shipped Anny model).
        #[arg(long, conflicts_with = "synthetic_smplx")]
        model: Option<PathBuf>,
        /// Time a random SMPL-X-size model instead (10475 vertices, 55 joints, 486 pose features).
        #[arg(long)]
        synthetic_smplx: bool,
        #[arg(long, default_value_t = 200)]
        iters: usize,
        /// Vertex subset size for the jacobian timing (the fitter's use); 0 = all vertices.
        #[arg(long, default_value_t = 2000)]
        subset: usize,
        /// Keep only the first N identity betas (like smplx's `num_betas`; SMPL-X v1.1 files have
        /// 300, a body fit uses ~10). Default: all of the file's.
        #[arg(long)]
        num_betas: Option<usize>,
    },
}

pub fn run(args: &ModelArgs) -> anyhow::Result<()> {
    match &args.command {
        ModelCommand::Info { model } => info(&load(model)?),
        ModelCommand::Forward {
            model,
            params,
            out,
            posedirs,
        } => forward(&load(model)?.with_pose_precision(*posedirs)?, params, out),
        ModelCommand::Bench {
            model,
            synthetic_smplx,
            iters,
            subset,
            num_betas,
        } => {
            let mut m = if *synthetic_smplx {
                BodyModel::synthetic(&crate::body::synthetic::SyntheticSpec::smplx_size(1))
            } else {
                load(&model.clone().unwrap_or_else(crate::body::default_model_path))?
            };
            if let Some(n) = num_betas {
                m = m.with_num_betas(*n);
            }
            bench(&m, *iters, *subset)
        }
    }
}

fn load(path: &Path) -> anyhow::Result<BodyModel> {
    BodyModel::load_npz(path).with_context(|| format!("loading body model {}", path.display()))
}

fn info(m: &BodyModel) -> anyhow::Result<()> {
    let mut text = String::new();
    write_info(m, &mut text)?;
    use std::io::Write;
    // A closed pipe (`| head`) ends the output quietly.
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
    Ok(())
}

fn write_info(m: &BodyModel, out: &mut String) -> std::fmt::Result {
    use std::fmt::Write;
    macro_rules! println {
        ($($t:tt)*) => { writeln!(out, $($t)*)? };
    }
    println!("vertices: {}", m.num_vertices());
    println!("faces: {}", m.faces().len());
    println!("joints: {}", m.num_joints());
    println!("betas: {}", m.num_betas());
    println!("expression: {}", m.num_expression());
    println!("pose features: {}", m.num_pose_features());
    let w = m.skinning_weights();
    println!("skinning weights: {} non-zeros, at most {} per vertex", w.nnz(), w.max_row_nnz());
    println!("joint regressor: {}", if m.joint_regressor().is_some() { "yes" } else { "no" });
    if let Some(h) = m.hand_pca() {
        println!("hand PCA: {} components", h.num_components);
    }
    if let Some(l) = m.landmarks() {
        println!("landmarks: {}", l.face_index.len());
    }
    if let Some(k) = m.keypoint_regressor() {
        println!("keypoints: {} ({})", k.names.len(), k.names.join(", "));
    }
    println!("joint names:");
    for (j, (name, parent)) in m.joint_names().iter().zip(m.parents()).enumerate() {
        let parent = parent.map_or("-".to_string(), |p| p.to_string());
        println!("  {j:3} {name} (parent {parent})");
    }
    println!("vertex parts ({}):", m.vertex_parts_source());
    let mut counts = [0usize; crate::parts::NUM_PARTS];
    for p in m.vertex_parts() {
        counts[*p as usize] += 1;
    }
    for p in Part::ALL {
        if counts[p as usize] > 0 {
            println!(
                "  {:2} {:16} {:6}  (pascal: {})",
                p.id(),
                p.name(),
                counts[p as usize],
                p.pascal().name()
            );
        }
    }
    Ok(())
}

fn forward(m: &BodyModel, params_path: &Path, out: &Path) -> anyhow::Result<()> {
    let smplx: SmplxParams = if params_path.extension().is_some_and(|e| e == "npz") {
        crate::io::read_params_npz(params_path)?
    } else {
        let text = std::fs::read_to_string(params_path).with_context(|| format!("reading {}", params_path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", params_path.display()))?
    };
    let params = smplx.to_body_params(m).with_context(|| format!("{}", params_path.display()))?;
    let body = m.forward(&params);
    let to_array = |pts: &[crate::geom::Point3]| ndarray::Array2::from_shape_fn((pts.len(), 3), |(i, c)| pts[i][c]);
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut npz = ndarray_npy::NpzWriter::new(std::io::BufWriter::new(file));
    npz.add_array("vertices", &to_array(&body.vertices))
        .with_context(|| format!("writing {}", out.display()))?;
    npz.add_array("joints", &to_array(&body.joints))
        .with_context(|| format!("writing {}", out.display()))?;
    npz.finish().with_context(|| format!("writing {}", out.display()))?;
    println!(
        "wrote {} ({} vertices, {} joints)",
        out.display(),
        body.vertices.len(),
        body.joints.len()
    );
    Ok(())
}

/// Time this thread has spent on a CPU (ns), from the scheduler (`/proc/thread-self/schedstat`):
/// unlike wall time it does not grow while other processes hold the cores.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Median wall time (ms) over `iters` calls, and the mean on-CPU time per call (ms) when known.
fn median_ms(iters: usize, mut f: impl FnMut()) -> (f64, Option<f64>) {
    let n = iters.max(1);
    let cpu0 = thread_cpu_ns();
    let mut times: Vec<f64> = (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = match (cpu0, thread_cpu_ns()) {
        (Some(a), Some(b)) => Some((b.saturating_sub(a)) as f64 / 1e6 / n as f64),
        _ => None,
    };
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], cpu)
}

fn fmt_time((wall, cpu): (f64, Option<f64>)) -> String {
    match cpu {
        Some(c) if c > 0.0 => format!("median {wall:.3} ms wall, {c:.3} ms on-CPU (mean)"),
        Some(_) => format!("median {wall:.3} ms wall (on-CPU time below the scheduler's resolution)"),
        None => format!("median {wall:.3} ms wall"),
    }
}

/// `what`'s timing, the direction bytes it reads and the floors those bytes set.
fn report(what: &str, t: (f64, Option<f64>), bytes: Option<crate::body::cost::ForwardBytes>, bw: &Bandwidth) {
    let mut line = format!("{what}: {}", fmt_time(t));
    if let Some(b) = bytes {
        let mb = b.total() as f64 / 1e6;
        line += &format!(
            "\n    reads {mb:.1} MB of directions ({} rotated joints: {:.1} MB pose correctives, {:.2} MB shape); \
             floor {:.3} ms at the DRAM bandwidth, {:.3} ms at the L3 bandwidth",
            b.rotated_joints,
            b.pose_correctives as f64 / 1e6,
            b.shape as f64 / 1e6,
            b.total() as f64 / bw.dram * 1e3,
            b.total() as f64 / bw.l3 * 1e3,
        );
    }
    println!("{line}");
}

struct Bandwidth {
    dram: f64,
    l3: f64,
}

fn max_dist(a: &[crate::geom::Point3], b: &[crate::geom::Point3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max)
}

fn bench(m: &BodyModel, iters: usize, subset: usize) -> anyhow::Result<()> {
    use crate::body::cost::{forward_bytes, read_bandwidth};
    use crate::body::VertexSet;
    let (params, body_params) = crate::body::synthetic::bench_params(m);
    println!(
        "model: {} vertices, {} joints, {} betas, {} pose features ({} of {} (vertex, joint) blocks stored)",
        m.num_vertices(),
        m.num_joints(),
        m.num_betas(),
        m.num_pose_features(),
        m.pose_correctives().stats().stored_blocks,
        m.num_vertices() * m.pose_correctives().num_blocks(),
    );
    let bw = Bandwidth {
        dram: read_bandwidth(256 << 20, 3),
        l3: read_bandwidth(4 << 20, 20),
    };
    println!(
        "one-thread read bandwidth (best of several passes, this kernel's access pattern): {:.1} GB/s from DRAM (256 MB buffer), {:.1} GB/s from L3 (4 MB buffer)",
        bw.dram / 1e9,
        bw.l3 / 1e9
    );
    println!("(one thread; on-CPU time excludes time the scheduler gave to other processes)");
    let n = if subset == 0 {
        m.num_vertices()
    } else {
        subset.min(m.num_vertices())
    };
    let step = m.num_vertices() as f64 / n as f64;
    let vertices: Vec<usize> = (0..n).map(|k| ((k as f64 * step) as usize).min(m.num_vertices() - 1)).collect();
    let has_body_only = body_params != params;
    let mut cases = vec![("every joint rotated", &params)];
    if has_body_only {
        cases.push(("body joints rotated, hands/face at rest", &body_params));
    }
    let time_forward = |m: &BodyModel, p: &BodyParams, set: VertexSet| {
        std::hint::black_box(m.forward_vertices(p, set));
        median_ms(iters, || {
            std::hint::black_box(m.forward_vertices(std::hint::black_box(p), set));
        })
    };
    for (what, p) in &cases {
        for set in [VertexSet::All, VertexSet::Subset(&vertices)] {
            let t = time_forward(m, p, set);
            let label = format!("forward ({} vertices, {what})", set.len(m));
            report(&label, t, Some(forward_bytes(m, p, set)), &bw);
        }
    }
    let t = median_ms(iters, || {
        std::hint::black_box(m.forward_joints(std::hint::black_box(&params)));
    });
    report("forward (joints only)", t, None, &bw);
    let body_joints: Vec<usize> = (0..m.num_joints())
        .filter(|&j| crate::body::labels::is_body_joint(&m.joint_names()[j]))
        .collect();
    let mut jac_cases = vec![("all", (0..m.num_joints()).collect::<Vec<_>>(), &params, "every joint rotated")];
    if has_body_only {
        jac_cases.push(("body", body_joints.clone(), &body_params, "hands/face at rest: the fitter's case"));
    } else {
        jac_cases.push(("body", body_joints.clone(), &params, "every joint rotated"));
    }
    for (what, free_joints, p, pose) in jac_cases {
        let request = JacobianRequest {
            vertices: Some(vertices.clone()),
            free_joints,
            betas: true,
            transl: true,
        };
        let mut jac = crate::body::BodyJacobian::default();
        let t = median_ms(iters, || {
            std::hint::black_box(m.forward_with_jacobian_into(p, &request, &mut jac).ok());
        });
        let label = format!(
            "forward + jacobian ({n} vertices, {} {what} joints free + {} betas + transl = {} params, {pose}, buffers reused)",
            request.free_joints.len(),
            m.num_betas(),
            request.n_params(m),
        );
        report(&label, t, Some(forward_bytes(m, p, VertexSet::Subset(&vertices))), &bw);
    }

    if m.num_pose_features() > 0 {
        let half = m.clone().with_pose_precision(crate::body::PosePrecision::F16)?;
        println!("f16 pose correctives (opt-in `--posedirs f16`; error = max vertex distance to the exact f32 path):");
        for (what, p) in &cases {
            let err = max_dist(&half.forward(p).vertices, &m.forward(p).vertices);
            for set in [VertexSet::All, VertexSet::Subset(&vertices)] {
                let t = time_forward(&half, p, set);
                let label = format!("  f16 forward ({} vertices, {what}; error {err:.2e} m)", set.len(m));
                report(&label, t, Some(forward_bytes(&half, p, set)), &bw);
            }
        }
    }
    Ok(())
}
