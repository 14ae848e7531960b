//! bodyfuse as users run it live: the built binary interrupted mid-run (every file it wrote is
//! valid, the report says where it stopped), real-time replay that drops and counts, the
//! service on a folder a capture program fills, a camera that fails mid-run, tracking ids in
//! the outputs, and the bench command's figures. Real ONNX Runtime, Rerun SDK and CLI.

#[path = "common/process.rs"]
mod process;

use process::{bin, json, ok, repo, wait_exit, wait_until};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn rerun_cli() -> PathBuf {
    let p = repo().join(".py/rerun_sdk/rerun_cli/rerun");
    assert!(p.is_file(), "{} is missing: run `bash tools/setup.sh` first", p.display());
    p
}

fn signal(child: &Child, sig: &str) {
    let s = Command::new("kill").args([sig, &child.id().to_string()]).status().unwrap();
    assert!(s.success());
}

/// Lines of `report.jsonl` written so far.
fn report_lines(out: &Path) -> usize {
    std::fs::read_to_string(out.join("report.jsonl"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// Every file under `dir` is complete: PLYs read back, JSONs parse, no temporary file is left.
fn assert_all_files_valid(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.ends_with(".partial"), "left behind: {}", p.display());
        if p.is_dir() {
            assert_all_files_valid(&p);
        } else if name.ends_with(".ply") {
            bodyfuse::cloud::LabelledCloud::read_ply(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        } else if name.ends_with(".json") {
            json(&p);
        }
    }
}

#[test]
fn sigint_mid_run_finishes_the_frame_in_hand_and_leaves_valid_files() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let mut child = bin()
        .args(["run", "examples/sample", "--loop", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until("two frame sets", Duration::from_secs(120), || report_lines(&out) >= 2);
    signal(&child, "-INT");
    let status = wait_exit(&mut child, Duration::from_secs(60), None);
    assert_eq!(status.code(), Some(130), "exit status {status:?}");
    let report = json(&out.join("report.json"));
    assert_eq!(report["summary"]["stop"]["kind"], "signal");
    assert_eq!(report["summary"]["stop"]["signal"], 2);
    let done = report["summary"]["stats"]["frames_done"].as_u64().unwrap();
    assert!(done >= 2, "{report}");
    // The line report: one line per frame set done, then the summary.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("report.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, done + 1);
    assert!(lines.last().unwrap().get("summary").is_some());
    assert_all_files_valid(&out);
    let v = Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(out.join("bodyfuse.rrd"))
        .output()
        .unwrap();
    assert!(v.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&v.stderr));
}

#[test]
fn realtime_replay_drops_and_counts_what_it_cannot_keep_up_with() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    // Ground-truth masks, no fit: each frame set still takes longer than the sample's 0.1 s.
    let stdout = ok(&[
        "run",
        "examples/sample",
        "--parser",
        "masks",
        "--realtime",
        "--no-rrd",
        "--out",
        out.to_str().unwrap(),
    ]);
    let report = json(&out.join("report.json"));
    let s = &report["summary"]["stats"];
    let (done, dropped) = (s["frames_done"].as_u64().unwrap(), s["frames_dropped"].as_u64().unwrap());
    assert_eq!(done + dropped, 3, "{report}");
    assert!(done >= 1);
    assert!(stdout.contains(&format!("{dropped} dropped")), "{stdout}");
}

/// Copies frame `k` of the sample (every camera's colour, depth and timestamps) into `dst`.
fn copy_frame(dst: &Path, k: usize) {
    let src = repo().join("examples/sample");
    for cam in ["cam0", "cam1", "cam2"] {
        for (sub, ext) in [("color", "jpg"), ("depth", "png")] {
            let d = dst.join(cam).join(sub);
            std::fs::create_dir_all(&d).unwrap();
            let name = format!("{k:06}.{ext}");
            std::fs::copy(src.join(cam).join(sub).join(&name), d.join(&name)).unwrap();
        }
    }
}

#[test]
fn the_service_takes_frame_sets_as_they_appear_in_a_folder_and_stops_on_sigterm() {
    let tmp = tempfile::tempdir().unwrap();
    let live = tmp.path().join("live");
    std::fs::create_dir_all(&live).unwrap();
    std::fs::copy(repo().join("examples/sample/rig.yaml"), live.join("rig.yaml")).unwrap();
    let out = tmp.path().join("out");
    let cfg = tmp.path().join("service.yaml");
    std::fs::write(
        &cfg,
        format!(
            "source: {{kind: folder, path: {}, poll_interval_s: 0.05, settle_s: 0.1}}\nno_fit: true\nout: {}\nwrite_frames: true\n",
            live.display(),
            out.display()
        ),
    )
    .unwrap();
    let mut child = bin()
        .args(["serve", "--config"])
        .arg(&cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The service starts before the capture program has written anything.
    std::thread::sleep(Duration::from_millis(500));
    assert!(child.try_wait().unwrap().is_none(), "serve gave up on an empty live folder");
    copy_frame(&live, 0);
    wait_until("frame 0", Duration::from_secs(120), || report_lines(&out) >= 1);
    copy_frame(&live, 1);
    wait_until("frame 1", Duration::from_secs(60), || report_lines(&out) >= 2);
    signal(&child, "-TERM");
    let status = wait_exit(&mut child, Duration::from_secs(60), None);
    assert_eq!(status.code(), Some(143), "exit status {status:?}");
    let report = json(&out.join("report.json"));
    assert_eq!(report["summary"]["stats"]["frames_done"], 2, "{report}");
    assert_eq!(report["summary"]["stop"]["signal"], 15);
    // A live source keeps no frame list in report.json (it would grow without bound): the
    // frames are in report.jsonl.
    assert!(report.get("frames").is_none());
    let frames: Vec<serde_json::Value> = std::fs::read_to_string(out.join("report.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(frames[1]["frame"], 1);
    assert!(frames[1]["persons"].as_u64().unwrap() >= 1, "{report}");
    assert!(out.join("frames/000001.ply").is_file());
    assert_all_files_valid(&out);
}

#[test]
fn a_camera_that_loses_its_images_mid_run_is_reported_and_the_others_fused() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    for f in ["rig.yaml", "recording.yaml"] {
        std::fs::copy(repo().join("examples/sample").join(f), rec.join(f)).unwrap();
    }
    for k in 0..3 {
        copy_frame(&rec, k);
    }
    // Camera 1 loses colour and depth from frame 1 on.
    for k in 1..3 {
        std::fs::remove_file(rec.join(format!("cam1/color/{k:06}.jpg"))).unwrap();
        std::fs::remove_file(rec.join(format!("cam1/depth/{k:06}.png"))).unwrap();
    }
    let out = tmp.path().join("out");
    ok(&["run", rec.to_str().unwrap(), "--no-fit", "--no-rrd", "--out", out.to_str().unwrap()]);
    let report = json(&out.join("report.json"));
    let frames = report["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    let cam = |f: usize, c: usize| &frames[f]["cameras"][c];
    assert!(cam(0, 1)["points"].as_u64().unwrap() > 1000);
    assert!(cam(0, 1)["notes"].as_array().unwrap().is_empty(), "{}", cam(0, 1));
    for f in 1..3 {
        assert_eq!(cam(f, 1)["points"], 0);
        let notes: Vec<&str> = cam(f, 1)["notes"].as_array().unwrap().iter().filter_map(|n| n.as_str()).collect();
        assert!(
            notes.iter().any(|n| n.contains("no colour image") && n.contains("cam1")),
            "{notes:?}"
        );
        assert!(notes.iter().any(|n| n.contains("no depth image")), "{notes:?}");
        for c in [0, 2] {
            assert!(cam(f, c)["points"].as_u64().unwrap() > 1000, "{}", cam(f, c));
        }
        assert!(frames[f]["persons"].as_u64().unwrap() >= 1, "frame {f}: {}", frames[f]);
    }
}

#[test]
fn tracks_keep_their_ids_and_name_the_outputs_and_eval_counts_no_identity_switch() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    ok(&[
        "eval",
        "examples/sample",
        "--parser",
        "masks",
        "--no-fit",
        "--out",
        out.to_str().unwrap(),
    ]);
    let m = json(&out.join("metrics.json"));
    let p = &m["persons"];
    assert_eq!(p["identity_switches"], 0, "{p}");
    assert_eq!(p["tracks_matched"], 2, "{p}");
    assert_eq!(p["true_persons_matched"], 2, "{p}");
    let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
    assert!(md.contains("0 identity switch(es); 2 track(s) for 2 true person(s)"), "{md}");
    // The same tracks in every frame's outputs, the persons' files named by track id.
    let run = tmp.path().join("run");
    ok(&[
        "run",
        "examples/sample",
        "--parser",
        "masks",
        "--no-rrd",
        "--out",
        run.to_str().unwrap(),
    ]);
    let mut tracks = Vec::new();
    for k in 0..3 {
        let pj = json(&run.join(format!("frames/{k:06}_persons.json")));
        let mut ids: Vec<u64> = pj["persons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["track_id"].as_u64().unwrap())
            .collect();
        ids.sort();
        for id in &ids {
            assert!(run.join(format!("frames/{k:06}_fits/person_{id}.mesh.ply")).is_file());
        }
        tracks.push(ids);
    }
    assert_eq!(tracks, vec![vec![0, 1]; 3]);
}

#[test]
fn bench_prints_per_stage_latency_and_frame_sets_per_second() {
    let tmp = tempfile::tempdir().unwrap();
    let stdout = ok(&[
        "bench",
        "examples/sample",
        "--parser",
        "masks",
        "--no-fit",
        "--sequential",
        "--out",
        tmp.path().to_str().unwrap(),
    ]);
    for mode in ["pipelined", "sequential"] {
        assert!(stdout.contains(&format!("{mode}: 3 frame sets in ")), "{stdout}");
    }
    let b = json(&tmp.path().join("bench.json"));
    for r in b.as_array().unwrap() {
        assert!(r["frame_sets_per_s"].as_f64().unwrap() > 0.0);
        let stages = r["stages"].as_array().unwrap();
        let fuse = stages.iter().find(|s| s["stage"] == "fuse").unwrap();
        assert!(fuse["median_ms"].as_f64().unwrap() > 0.0 && fuse["p95_ms"].as_f64().unwrap() >= fuse["median_ms"].as_f64().unwrap());
        assert_eq!(fuse["n"], 3);
    }
}

#[test]
fn the_default_service_config_prints_and_reads_back() {
    let text = ok(&["config", "--print-default"]);
    let c = bodyfuse::service::config::ServiceConfig::from_yaml_str(&text).unwrap();
    assert_eq!(c, bodyfuse::service::config::ServiceConfig::default());
    let shipped = std::fs::read_to_string(repo().join("examples/service.yaml")).unwrap();
    let c = bodyfuse::service::config::ServiceConfig::from_yaml_str(&shipped).unwrap();
    assert_eq!(c.viewer.serve.as_deref(), Some("127.0.0.1:9876"));
    let e = bodyfuse::service::config::ServiceConfig::from_yaml_str("realtme: true\n").unwrap_err();
    assert!(e.contains("realtme"), "{e}");
}

#[test]
fn params_of_a_smplx_layout_model_are_written_in_the_smplx_layout_and_read_back() {
    use bodyfuse::body::{BodyModel, BodyParams};
    use bodyfuse::geom::Vector3;
    let model_path = repo().join("tests/data/body/random_smplx.npz");
    let m = BodyModel::load_npz(&model_path).unwrap();
    assert_eq!(m.num_joints(), 55);
    let nb = m.num_betas() + m.num_expression();
    let p = BodyParams {
        betas: (0..nb).map(|i| 0.1 * ((i % 7) as f64 - 3.0)).collect(),
        pose: (0..55)
            .map(|j| Vector3::new(0.01 * j as f64, -0.02, 0.03 * ((j % 5) as f64 - 2.0)))
            .collect(),
        transl: Vector3::new(0.4, -1.2, 0.9),
    };
    let tmp = tempfile::tempdir().unwrap();
    let npz = tmp.path().join("p.params.npz");
    let js = tmp.path().join("p.params.json");
    bodyfuse::io::write_params_npz(&npz, &m, &p).unwrap();
    bodyfuse::io::write_json(&js, &bodyfuse::io::params_json(&m, &p)).unwrap();
    // The shapes the `smplx` package expects (use_pca=False).
    let mut z = ndarray_npy::NpzReader::new(std::fs::File::open(&npz).unwrap()).unwrap();
    for (name, shape) in [
        ("global_orient", vec![1, 3]),
        ("body_pose", vec![21, 3]),
        ("jaw_pose", vec![1, 3]),
        ("leye_pose", vec![1, 3]),
        ("reye_pose", vec![1, 3]),
        ("left_hand_pose", vec![15, 3]),
        ("right_hand_pose", vec![15, 3]),
        ("betas", vec![1, m.num_betas()]),
        ("expression", vec![1, m.num_expression()]),
        ("transl", vec![1, 3]),
    ] {
        let a: ndarray::ArrayD<f64> = z.by_name(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(a.shape(), shape.as_slice(), "{name}");
    }
    let lhand: ndarray::ArrayD<f64> = z.by_name("left_hand_pose").unwrap();
    assert!((lhand[[0, 0]] - 0.01 * 25.0).abs() < 1e-12, "left hand starts at joint 25");
    let expr: ndarray::ArrayD<f64> = z.by_name("expression").unwrap();
    assert!((expr[[0, 0]] - p.betas[m.num_betas()]).abs() < 1e-12);
    // `model forward --params` reads both files back to the same mesh.
    let truth = m.forward(&p);
    for params in [&npz, &js] {
        let out = tmp.path().join("posed.npz");
        ok(&[
            "model",
            "forward",
            "--model",
            model_path.to_str().unwrap(),
            "--params",
            params.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let mut r = ndarray_npy::NpzReader::new(std::fs::File::open(&out).unwrap()).unwrap();
        let v: ndarray::Array2<f64> = r.by_name("vertices").unwrap();
        let max = (0..truth.vertices.len())
            .map(|i| (0..3).map(|c| (v[[i, c]] - truth.vertices[i][c]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        assert!(max < 1e-9, "{}: vertices off by {max} m", params.display());
    }
}

#[path = "common/mesh_ply.rs"]
mod mesh_ply;
use mesh_ply::read_mesh_vertices;

#[test]
fn outputs_and_metrics_hold_what_they_say() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    ok(&[
        "run",
        "examples/sample",
        "--parser",
        "masks",
        "--frames",
        "0",
        "--no-rrd",
        "--out",
        run.to_str().unwrap(),
    ]);
    let frames = run.join("frames");
    let cloud = bodyfuse::cloud::LabelledCloud::read_ply(&frames.join("000000.ply")).unwrap();
    let pj = json(&frames.join("000000_persons.json"));
    let margin = bodyfuse::pipeline::PipelineConfig::default().fusion.box_margin_m;
    for p in pj["persons"].as_array().unwrap() {
        let k = p["track_id"].as_u64().unwrap() as u16;
        let pts: Vec<[f64; 3]> = cloud
            .points
            .iter()
            .filter(|q| q.person == k)
            .map(|q| q.p_world.map(|x| x as f64))
            .collect();
        assert!(pts.len() > 1000, "track {k}: {} points", pts.len());
        // The box (grown by fusion's margin, as fusion uses it) holds every point of its person.
        let (lo, hi) = (&p["bbox"]["p_min"], &p["bbox"]["p_max"]);
        for q in &pts {
            for a in 0..3 {
                let (l, h) = (lo[a].as_f64().unwrap() - margin - 1e-4, hi[a].as_f64().unwrap() + margin + 1e-4);
                assert!(q[a] >= l && q[a] <= h, "track {k}: point {q:?} outside its box on axis {a}");
            }
        }
        // The body centroid is the mean of the person's written points.
        let n = pts.len() as f64;
        for a in 0..3 {
            let mean = pts.iter().map(|q| q[a]).sum::<f64>() / n;
            let c = p["centroid"][a].as_f64().unwrap();
            assert!(
                (mean - c).abs() < 1e-3,
                "track {k} axis {a}: centroid {c}, mean of its points {mean}"
            );
        }
        // The fit: the posed parameters reproduce the written mesh; the completed cloud is the
        // person's, labelled, on the mesh.
        let fit = frames.join(format!("000000_fits/person_{k}"));
        let mesh = read_mesh_vertices(&fit.with_extension("mesh.ply"));
        let posed = tmp.path().join(format!("posed_{k}.npz"));
        ok(&[
            "model",
            "forward",
            "--model",
            "models/anny/anny.npz",
            "--params",
            fit.with_extension("params.npz").to_str().unwrap(),
            "--out",
            posed.to_str().unwrap(),
        ]);
        let mut z = ndarray_npy::NpzReader::new(std::fs::File::open(&posed).unwrap()).unwrap();
        let v: ndarray::Array2<f64> = z.by_name("vertices").unwrap();
        assert_eq!(v.nrows(), mesh.len());
        let worst = (0..mesh.len())
            .map(|i| (0..3).map(|a| (v[[i, a]] - mesh[i][a]).powi(2)).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "track {k}: posed params {worst} m from the mesh");
        let completed = bodyfuse::cloud::LabelledCloud::read_ply(&fit.with_extension("completed.ply")).unwrap();
        assert_eq!(completed.len(), 5000);
        let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
        for m in &mesh {
            for a in 0..3 {
                lo[a] = lo[a].min(m[a]);
                hi[a] = hi[a].max(m[a]);
            }
        }
        for q in &completed.points {
            assert!(q.person == k && q.part != 0, "{q:?}");
            assert!(
                (0..3).all(|a| (q.p_world[a] as f64) >= lo[a] - 1e-4 && (q.p_world[a] as f64) <= hi[a] + 1e-4),
                "{q:?} off the mesh"
            );
        }
    }
    // metrics.json holds every key the README documents, and metrics.md shows the same numbers.
    let ev = tmp.path().join("eval");
    ok(&["eval", "examples/sample", "--parser", "masks", "--out", ev.to_str().unwrap()]);
    let m = json(&ev.join("metrics.json"));
    for s in ["with_mvr", "without_mvr", "refined"] {
        for k in [
            "per_class_iou",
            "miou",
            "global_accuracy",
            "average_precision",
            "f1",
            "body_iou",
            "background_iou",
            "side_swapped_percent",
        ] {
            assert!(m["segmentation"][s].get(k).is_some(), "segmentation.{s}.{k}");
        }
    }
    for k in [
        "true",
        "found",
        "matched",
        "visible",
        "frames_exact",
        "assignment_recall",
        "assignment_precision",
        "centroid_error_m",
        "identity_switches",
        "tracks_matched",
        "true_persons_matched",
    ] {
        assert!(m["persons"].get(k).is_some(), "persons.{k}");
    }
    for k in [
        "v2v_mm_median",
        "v2v_mm_mean",
        "j2j_mm_median",
        "pa_mpjpe_mm_median",
        "fit_ms_median",
        "persons_fitted",
        "segfit_v2v_rms_per_coordinate_mm_median",
        "completed_p2v_mm_median",
        "completed_v2p_mm_median",
    ] {
        assert!(m["fit"].get(k).is_some_and(|v| !v.is_null()), "fit.{k}");
    }
    let md = std::fs::read_to_string(ev.join("metrics.md")).unwrap();
    let f = &m["fit"];
    let row = format!(
        "| {:.1} | {:.1} | {:.1} |",
        f["v2v_mm_median"].as_f64().unwrap(),
        f["v2v_mm_mean"].as_f64().unwrap(),
        f["j2j_mm_median"].as_f64().unwrap()
    );
    assert!(md.contains(&row), "metrics.md lacks {row}:\n{md}");
    let s = &m["segmentation"];
    let miou = format!(
        "canonical mIoU {:.2} (MVR) vs {:.2}",
        s["with_mvr"]["miou"].as_f64().unwrap(),
        s["without_mvr"]["miou"].as_f64().unwrap()
    );
    assert!(md.contains(&miou), "metrics.md lacks {miou}");
    let p = &m["persons"];
    let persons = format!("Persons: {} found / {} true", p["found"], p["true"]);
    assert!(md.contains(&persons), "metrics.md lacks {persons}");
}

#[test]
fn run_serve_keeps_the_stream_up_for_a_viewer_that_joins_after_the_last_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut child = bin()
        .args([
            "run",
            "examples/sample",
            "--parser",
            "masks",
            "--no-fit",
            "--serve",
            &format!("127.0.0.1:{port}"),
            "--out",
        ])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until("the three frame sets", Duration::from_secs(120), || report_lines(&out) >= 3);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "bodyfuse run --serve exited after its last frame"
    );
    // A viewer (the rerun CLI, saving what it receives) joins now.
    let client_rrd = tmp.path().join("client.rrd");
    let cli_port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
        .to_string();
    let mut client = Command::new(rerun_cli())
        .args([
            &format!("rerun+http://127.0.0.1:{port}/proxy"),
            "--save",
            client_rrd.to_str().unwrap(),
            "--port",
            &cli_port,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Until the saved stream stops growing (the server sends its history at once).
    let size = || std::fs::metadata(&client_rrd).map(|m| m.len()).unwrap_or(0);
    let (mut last, mut stable_since) = (0, Instant::now());
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(200));
        let now = size();
        if now != last || now == 0 {
            (last, stable_since) = (now, Instant::now());
        } else if stable_since.elapsed() > Duration::from_millis(1500) {
            break;
        }
    }
    // The viewer is asked to stop (it flushes and exits on an interrupt it handles). On a fresh
    // machine's first run it has been seen to ignore interrupts; what it saved is on disk by
    // now (the file stopped growing), so it is then killed and its file read as it is.
    let t_stop = Instant::now();
    while client.try_wait().unwrap().is_none() && t_stop.elapsed() < Duration::from_secs(20) {
        signal(&client, "-INT");
        let t_ask = Instant::now();
        while client.try_wait().unwrap().is_none() && t_ask.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    if client.try_wait().unwrap().is_none() {
        eprintln!("the rerun viewer ignored SIGINT for 20 s: killed");
        let _ = client.kill();
    }
    wait_exit(&mut client, Duration::from_secs(10), None);
    signal(&child, "-INT");
    let status = wait_exit(&mut child, Duration::from_secs(30), None);
    assert_eq!(status.code(), Some(0), "a complete run stopped while serving exits 0");
    let p = Command::new(rerun_cli())
        .args(["rrd", "print", "-vvv"])
        .arg(&client_rrd)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&p.stdout);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    for k in 0..3 {
        assert!(
            text.contains(&format!("frame {k}: ")),
            "frame {k}'s note missing from what the late viewer got"
        );
    }
    assert_eq!(json(&out.join("report.json"))["summary"]["stop"]["kind"], "end_of_source");
}
