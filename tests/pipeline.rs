//! End to end: the built binary on the shipped sample recording (`examples/sample`, made by the
//! simulator), through the real BodyPix/YOLOX models, fusion, the body fit and the Rerun SDK; the
//! `.rrd` is checked with the real Rerun CLI (installed by `tools/setup.sh`); `run`'s flags
//! (`--no-rrd`, `--detector`, `--config`, `--model`, the `--frames` forms) by their effect on
//! the outputs.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bodyfuse(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run bodyfuse");
    assert!(
        out.status.success(),
        "bodyfuse {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn rerun_cli() -> PathBuf {
    let p = repo().join(".py/rerun_sdk/rerun_cli/rerun");
    assert!(p.is_file(), "{} is missing: run `bash tools/setup.sh` first", p.display());
    p
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn run_on_the_sample_writes_clouds_fits_and_a_valid_rrd() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let sample = repo().join("examples/sample");
    bodyfuse(&["run", sample.to_str().unwrap(), "--out", out.to_str().unwrap(), "--frames", "0..2"]);
    for i in 0..2 {
        let cloud = bodyfuse::cloud::LabelledCloud::read_ply(&out.join(format!("frames/{i:06}.ply"))).unwrap();
        let persons: std::collections::BTreeSet<u16> = cloud
            .points
            .iter()
            .map(|p| p.person)
            .filter(|&k| k != bodyfuse::cloud::NO_PERSON)
            .collect();
        assert!(!persons.is_empty(), "frame {i}: no person in the fused cloud");
        assert!(cloud.points.iter().any(|p| p.part != 0), "frame {i}: no labelled body point");
        // Every fused person was fitted: parameters, mesh, report.
        for k in &persons {
            let dir = out.join(format!("frames/{i:06}_fits"));
            let params = json(&dir.join(format!("person_{k}.params.json")));
            assert_eq!(params["transl"].as_array().map(|a| a.len()), Some(3));
            assert!(dir.join(format!("person_{k}.mesh.ply")).is_file());
        }
        // The refined segmentation: body points only, each of a person.
        let refined = bodyfuse::cloud::LabelledCloud::read_ply(&out.join(format!("frames/{i:06}_refined.ply"))).unwrap();
        assert!(
            refined.points.len() > 1000,
            "frame {i}: {} refined body points",
            refined.points.len()
        );
        assert!(refined.points.iter().all(|p| p.part != 0 && persons.contains(&p.person)));
    }
    // A fit's parameters go back through the body model.
    let params = out.join("frames/000000_fits/person_0.params.json");
    let posed = tmp.path().join("posed.npz");
    bodyfuse(&[
        "model",
        "forward",
        "--model",
        repo().join("models/anny/anny.npz").to_str().unwrap(),
        "--params",
        params.to_str().unwrap(),
        "--out",
        posed.to_str().unwrap(),
    ]);
    assert!(posed.is_file());
    let report = json(&out.join("report.json"));
    assert_eq!(report["frames"].as_array().map(|a| a.len()), Some(2));
    assert_eq!(report["summary"]["stop"]["kind"], "end_of_source");
    assert_eq!(report["summary"]["stats"]["frames_done"], 2);
    let rrd = out.join("bodyfuse.rrd");
    let v = Command::new(rerun_cli()).args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(v.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&v.stderr));
}

/// `bodyfuse simulate` of a 3-camera recording into `dir/<scene>`.
fn simulate(dir: &Path, scene: &str, seed: u32, persons: u32, frames: u32) -> PathBuf {
    let rec = dir.join(scene);
    let (seed, persons, frames) = (seed.to_string(), persons.to_string(), frames.to_string());
    bodyfuse(&[
        "simulate",
        "--scene",
        scene,
        "--seed",
        &seed,
        "--persons",
        &persons,
        "--cameras",
        "3",
        "--frames",
        &frames,
        "--out",
        rec.to_str().unwrap(),
    ]);
    rec
}

/// `bodyfuse eval` of `rec` with ground-truth masks (and `args`) as it is, and with `off_yaml`
/// given by `flag` (`--config` or `--fit-config`): the two `metrics.json`.
fn eval_on_and_off(dir: &Path, rec: &Path, args: &[&str], flag: &str, off_yaml: &str) -> (serde_json::Value, serde_json::Value) {
    let off_cfg = dir.join("off.yaml");
    std::fs::write(&off_cfg, off_yaml).unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut a = vec!["eval", rec.to_str().unwrap(), "--parser", "masks", "--out", out.to_str().unwrap()];
        a.extend_from_slice(args);
        a.extend_from_slice(extra);
        bodyfuse(&a);
        json(&out.join("metrics.json"))
    };
    (run("on", &[]), run("off", &[flag, off_cfg.to_str().unwrap()]))
}

/// `bodyfuse eval` of the shipped sample with `parser` into `<tmp>/eval`: the folder and its
/// `metrics.json`.
fn eval_sample(parser: &str) -> (tempfile::TempDir, serde_json::Value) {
    eval_sample_with(parser, None)
}

/// `bodyfuse eval` of the sample into `<tmp>/eval`, with `config` (pipeline YAML) when given.
fn eval_sample_with(parser: &str, config: Option<&str>) -> (tempfile::TempDir, serde_json::Value) {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let sample = repo().join("examples/sample");
    let cfg = tmp.path().join("run.yaml");
    let mut args = vec!["eval", sample.to_str().unwrap(), "--parser", parser, "--out", out.to_str().unwrap()];
    if let Some(yaml) = config {
        std::fs::write(&cfg, yaml).unwrap();
        args.extend(["--config", cfg.to_str().unwrap()]);
    }
    bodyfuse(&args);
    let m = json(&out.join("metrics.json"));
    (tmp, m)
}

/// The pipeline config without the tracked body's part half (the fused cloud keeps the
/// parser's parts).
const NO_PRIOR_PARTS: &str = "prior: {parts: false}\n";

#[test]
fn eval_with_ground_truth_masks_meets_the_fusion_target_and_reports_the_fit() {
    let (tmp, m) = eval_sample("masks");
    let out = tmp.path().join("eval");
    for key in ["with_mvr", "without_mvr", "refined"] {
        let s = &m["segmentation"][key];
        for f in ["miou", "global_accuracy", "average_precision", "f1", "body_iou", "background_iou"] {
            assert!(s[f].as_f64().is_some(), "segmentation.{key}.{f} missing");
        }
        assert!(s["per_class_iou"]["head"].as_f64().is_some());
    }
    // Measured 96.6 % (98.1 % refined); the bound leaves 2.6 points.
    let body_iou = m["segmentation"]["with_mvr"]["body_iou"].as_f64().unwrap();
    assert!(body_iou >= 94.0, "Body IoU with ground-truth masks {body_iou} < 94 %");
    assert_eq!(m["persons"]["true"], m["persons"]["found"]);
    // Measured 96.8 % of the body points given to the right person (precision 99.5 %); the
    // bounds leave 3.8 and 2.5 points.
    let (recall, precision) = (
        m["persons"]["assignment_recall"].as_f64().unwrap(),
        m["persons"]["assignment_precision"].as_f64().unwrap(),
    );
    assert!(recall >= 0.93 && precision >= 0.97, "person assignment {recall} / {precision}");
    // Ground-truth labels never swap sides (measured 0.04 % on the sample).
    let swapped = m["segmentation"]["with_mvr"]["side_swapped_percent"].as_f64().unwrap();
    assert!(
        swapped < 0.5,
        "ground-truth masks: {swapped} % of the limb points on the wrong side"
    );
    assert_eq!(m["parser"], "masks");
    let fit = &m["fit"];
    assert!(fit["persons_fitted"].as_u64().unwrap() >= 2);
    let v2v = fit["v2v_mm_median"].as_f64().unwrap();
    let v2v_mean = fit["v2v_mm_mean"].as_f64().unwrap();
    let j2j = fit["j2j_mm_median"].as_f64().unwrap();
    // Ground-truth labels, clothed bodies (6 fits: 2 people x 3 frames). Measured V2V median
    // 17.3 mm, mean 17.2 mm, J2J median 14.5 mm; the bounds leave about 4.5 mm (a quarter to a
    // third). One fit with a limb on the wrong side or a wrong orientation (> 100 mm) moves the
    // mean by > 15 mm; a drift of the clothing or shape handling of ~5 mm on every fit trips
    // the medians.
    assert!(
        v2v < 22.0 && v2v_mean < 22.0 && j2j < 19.0,
        "fit V2V median {v2v:.1} mm (mean {v2v_mean:.1}), J2J median {j2j:.1} mm"
    );
    for k in ["pa_mpjpe_mm_median", "fit_ms_median", "v2v_mm_mean", "completed_p2v_mm_median"] {
        assert!(fit[k].as_f64().is_some(), "fit.{k} missing");
    }
    assert!(out.join("metrics.md").is_file());
}

#[test]
fn the_fit_and_the_tracked_body_put_limbs_bodypix_gave_the_wrong_side_back_on_their_side() {
    // BodyPix decides left and right per image and swaps them for whole limbs in some views;
    // the fit (one body explains both sides) and the labels refined from it undo that, and so
    // does the previous frame set's body for the fused cloud (the prior's part half). Measured
    // on the sample, the fused cloud with the parser's parts: 7.7 % of the limb points on the
    // wrong side, 0.4 % refined (bounds: more than 3 % fused, under 1.5 % refined).
    let (_tmp, parser) = eval_sample_with("bodypix", Some(NO_PRIOR_PARTS));
    let swapped = |m: &serde_json::Value, key: &str| m["segmentation"][key]["side_swapped_percent"].as_f64().unwrap();
    let (fused, refined) = (swapped(&parser, "with_mvr"), swapped(&parser, "refined"));
    assert!(
        fused > 3.0,
        "BodyPix swapped only {fused:.1} % of the limb points: the sample no longer tests this"
    );
    assert!(
        refined < 1.5,
        "after the fit {refined:.1} % of the limb points are on the wrong side (fused: {fused:.1} %)"
    );
    assert_eq!(parser["persons"]["true"], parser["persons"]["found"]);
    // With the part half (the default), frame sets 1 and 2 of 3 take their fused parts from
    // the tracked bodies. Measured: swapped 7.7 → 2.2 %, fused mIoU 47.1 → 68.1 %, Body IoU
    // 88.6 → 92.0 %; the fits are the same, since the fit reads the parser's parts.
    let (_tmp2, tracked) = eval_sample("bodypix");
    let miou = |m: &serde_json::Value| m["segmentation"]["with_mvr"]["miou"].as_f64().unwrap();
    let body = |m: &serde_json::Value| m["segmentation"]["with_mvr"]["body_iou"].as_f64().unwrap();
    let swapped_tracked = swapped(&tracked, "with_mvr");
    assert!(
        swapped_tracked < 4.0,
        "with the tracked body's parts {swapped_tracked:.1} % are on the wrong side"
    );
    assert!(
        miou(&tracked) > miou(&parser) + 10.0,
        "fused mIoU {:.2} with the tracked body's parts, {:.2} with the parser's",
        miou(&tracked),
        miou(&parser)
    );
    assert!(
        body(&tracked) > body(&parser) + 1.0,
        "Body IoU {:.2} vs {:.2}",
        body(&tracked),
        body(&parser)
    );
    assert_eq!(
        tracked["fit"]["v2v_mm_per_fit"], parser["fit"]["v2v_mm_per_fit"],
        "the part half changed the fits: the fit must read the parser's parts"
    );
}

#[test]
fn soft_label_fusion_on_the_sample_relabels_points_and_keeps_the_persons() {
    // `fusion: {labels: soft}`: the camera stage keeps BodyPix's probabilities and fusion takes
    // each point's part from the views' distributions in its cell. Measured on the sample: fused
    // mIoU 47.1 (hard) → 47.7 (soft), about 1 900 points relabelled per frame set, persons 6/6
    // (both without the tracked body's parts, which replace most of them from frame set 1).
    let (tmp, hard) = eval_sample_with("bodypix", Some(NO_PRIOR_PARTS));
    let cfg = tmp.path().join("soft.yaml");
    std::fs::write(&cfg, format!("fusion: {{labels: soft}}\n{NO_PRIOR_PARTS}")).unwrap();
    let out = tmp.path().join("soft");
    let sample = repo().join("examples/sample");
    bodyfuse(&[
        "eval",
        sample.to_str().unwrap(),
        "--parser",
        "bodypix",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let soft = json(&out.join("metrics.json"));
    let miou = |m: &serde_json::Value| m["segmentation"]["with_mvr"]["miou"].as_f64().unwrap();
    let report = std::fs::read_to_string(out.join("report.jsonl")).unwrap();
    let relabelled: u64 = report
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|r| r["fusion"]["soft_relabelled"].as_u64())
        .sum();
    eprintln!(
        "fused mIoU hard {:.2}, soft {:.2}; {relabelled} points relabelled",
        miou(&hard),
        miou(&soft)
    );
    assert!(relabelled > 0, "soft fusion changed no label");
    assert!(miou(&soft) > miou(&hard), "soft {:.2} vs hard {:.2}", miou(&soft), miou(&hard));
    assert_eq!(soft["persons"]["true"], soft["persons"]["found"]);
}

/// The fitter's settings that switch the side and limb tests off (the fitter before them).
const NO_SIDE_OR_LIMB_TESTS: &str = "research:\n  sides: auto\n  limb_test: false\n";

/// `bodyfuse eval` of `rec` with `parser` into `<dir>/<name>`, with `fit_yaml` (written to
/// `<dir>/<name>.yaml`) as `--fit-config` when given: its `metrics.json`.
fn eval_with_fit_config(dir: &Path, rec: &Path, parser: &str, name: &str, fit_yaml: Option<&str>) -> serde_json::Value {
    let (cfg, out) = (dir.join(format!("{name}.yaml")), dir.join(name));
    let mut a = vec!["eval", rec.to_str().unwrap(), "--parser", parser, "--out", out.to_str().unwrap()];
    if let Some(yaml) = fit_yaml {
        std::fs::write(&cfg, yaml).unwrap();
        a.extend_from_slice(&["--fit-config", cfg.to_str().unwrap()]);
    }
    bodyfuse(&a);
    json(&out.join("metrics.json"))
}

#[test]
fn a_second_start_from_median_centroids_mends_bodypix_fits_in_a_simulated_two_person_scene() {
    // Two people (simulator, simple scene, seed 31, 4 frames, BodyPix + YOLOX): BodyPix's
    // stray labels (a neighbour's limb, bleeding onto the floor) pull part means off the parts,
    // and a fit started from those centroids lands in the wrong basin. A cold fit whose part
    // means lie > 5 cm from their medians is also fitted from the medians (`robust_start_m`),
    // and the lower data cost is kept; so is a claimant whose previous fit does not explain the
    // limb it was given. Measured: V2V median 39.9 mm with the second start (default), 56.7
    // without.
    let tmp = tempfile::tempdir().unwrap();
    let rec = simulate(tmp.path(), "simple", 31, 2, 4);
    let eval = |name: &str, yaml: Option<&str>| eval_with_fit_config(tmp.path(), &rec, "bodypix", name, yaml);
    let (on, off) = (eval("on", None), eval("off", Some("research:\n  robust_start_m: 0.0\n")));
    let v2v = |m: &serde_json::Value| m["fit"]["v2v_mm_median"].as_f64().unwrap();
    let (v_on, v_off) = (v2v(&on), v2v(&off));
    eprintln!("V2V median: {v_on:.1} mm with the median start, {v_off:.1} without");
    assert!(v_on < 45.0, "V2V {v_on:.1} mm with the median start");
    assert!(
        v_on < v_off - 8.0,
        "with {v_on:.1} vs without {v_off:.1}: the scene no longer tests the median start"
    );
    assert_eq!(on["fit"]["persons_matched"], off["fit"]["persons_matched"]);
}

#[test]
fn the_side_and_limb_tests_mend_bodypix_fits_in_a_simulated_crowd() {
    // Three people (simulator, crowd scene, seed 11, 4 frames, BodyPix + YOLOX): BodyPix hands
    // parts of limbs to the other side and to neighbours, and the sided fits put those limbs
    // where no camera saw a body. The side test (a side-free fit beside the sided one) and the
    // limb test (each limb re-fitted from the prior's mean), scored with the depth cameras'
    // free space, keep the fits that explain the points without filling seen-through space.
    // Measured: V2V median 17.2 mm with the tests (default), 46.2 without.
    let tmp = tempfile::tempdir().unwrap();
    let rec = simulate(tmp.path(), "crowd", 11, 3, 4);
    let eval = |name: &str, yaml: Option<&str>| eval_with_fit_config(tmp.path(), &rec, "bodypix", name, yaml);
    let (on, off) = (eval("on", None), eval("off", Some(NO_SIDE_OR_LIMB_TESTS)));
    let v2v = |m: &serde_json::Value| m["fit"]["v2v_mm_median"].as_f64().unwrap();
    let (v_on, v_off) = (v2v(&on), v2v(&off));
    eprintln!("V2V median: {v_on:.1} mm with the side and limb tests, {v_off:.1} without");
    assert!(v_on < 30.0, "V2V {v_on:.1} mm with the tests");
    assert!(
        v_on < v_off - 10.0,
        "with {v_on:.1} vs without {v_off:.1}: the scene no longer tests them"
    );
    assert_eq!(on["fit"]["persons_matched"], off["fit"]["persons_matched"]);
}

#[test]
fn depth_pieces_tell_apart_people_whose_boxes_overlap_in_a_simulated_crowd() {
    // Three people close together (simulator crowd scene, seed 31, one frame, ground-truth part
    // masks and boxes): with the depth-continuous pieces, Algorithm 1 hands the part regions
    // that several detections hold to the detection the rest of their piece went to. Measured:
    // 97.2 % of the body points go to the right person (70.6 % without the pieces).
    let tmp = tempfile::tempdir().unwrap();
    let rec = simulate(tmp.path(), "crowd", 31, 3, 1);
    let (on, off) = eval_on_and_off(tmp.path(), &rec, &["--no-fit"], "--config", "fusion:\n  pieces: false\n");
    let recall = |m: &serde_json::Value| -> f64 {
        assert_eq!(m["persons"]["found"], 3, "{}", m["persons"]);
        m["persons"]["assignment_recall"].as_f64().unwrap()
    };
    let (on, off) = (recall(&on), recall(&off));
    eprintln!("person assignment recall: pieces {on:.3}, without {off:.3}");
    assert!(on >= 0.95, "with pieces only {on:.3} of the body points went to the right person");
    assert!(on > off + 0.1, "pieces {on:.3} vs without {off:.3}: the scene no longer tests them");
}

#[test]
fn run_reports_a_missing_recording_clearly() {
    let out = Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(["run", "/nonexistent/recording", "--no-fit"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/recording"), "error does not name the path: {err}");
}

/// `bodyfuse <args>` run in `cwd`; the output whether or not it succeeded.
fn bodyfuse_in(cwd: &Path, args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run bodyfuse")
}

fn ok_stdout(out: &std::process::Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Every file under `dir` (recursively) whose name ends with `suffix`.
fn files_ending(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().path()) {
            if e.is_dir() {
                stack.push(e);
            } else if e.to_string_lossy().ends_with(suffix) {
                found.push(e);
            }
        }
    }
    found.sort();
    found
}

#[test]
fn run_without_rrd_with_a_detector_spec_and_a_frame_list() {
    // The shipped YOLOX spec allowed one detection per image (model path made absolute), on
    // frames 0 and 2 of the sample, without the .rrd: each camera reports at most one detection
    // (the sample shows two people to every camera).
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo().join("models/yolox_nano.yaml")).unwrap();
    let text = text
        .replace(
            "model: yolox/yolox_nano.onnx",
            &format!("model: {}", repo().join("models/yolox/yolox_nano.onnx").display()),
        )
        .replace("max_detections: 100", "max_detections: 1");
    assert!(text.contains("max_detections: 1\n"), "the shipped spec changed:\n{text}");
    let spec = tmp.path().join("yolox_one.yaml");
    std::fs::write(&spec, text).unwrap();
    let out = tmp.path().join("run");
    let sample = repo().join("examples/sample");
    let stdout = ok_stdout(
        &bodyfuse_in(
            tmp.path(),
            &[
                "run".as_ref(),
                sample.as_os_str(),
                "--parser".as_ref(),
                "masks".as_ref(),
                "--detector".as_ref(),
                spec.as_os_str(),
                "--frames".as_ref(),
                "0,2".as_ref(),
                "--no-fit".as_ref(),
                "--no-rrd".as_ref(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
        ),
        "run --detector <spec> --no-rrd",
    );
    assert!(stdout.contains("2 frame(s) selected"), "{stdout}");
    assert!(stdout.contains(&format!("detector {}", spec.display())), "{stdout}");
    assert!(!out.join("bodyfuse.rrd").exists(), "--no-rrd wrote an .rrd");
    assert!(!stdout.contains(".rrd"), "{stdout}");
    let report = json(&out.join("report.json"));
    let frames: Vec<u64> = report["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["frame"].as_u64().unwrap())
        .collect();
    assert_eq!(frames, [0, 2]);
    let mut detections = 0;
    for r in report["frames"].as_array().unwrap() {
        for c in r["cameras"].as_array().unwrap() {
            let d = c["detections"].as_u64().unwrap();
            assert!(
                d <= 1,
                "frame {}, camera {}: {d} detections with max_detections 1",
                r["frame"],
                c["camera_id"]
            );
            detections += d;
        }
    }
    assert!(detections >= 4, "YOLOX found a person in only {detections} of 6 images");
    let clouds: Vec<String> = files_ending(&out, ".ply")
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(
        clouds.contains(&"000000.ply".into()) && clouds.contains(&"000002.ply".into()),
        "{clouds:?}"
    );
    assert!(
        !clouds.iter().any(|c| c.starts_with("000001")),
        "frame 1 was not selected: {clouds:?}"
    );
}

#[test]
fn run_with_a_config_a_body_model_and_one_frame() {
    // A pipeline config with a 2.5 m far depth limit: each camera back-projects exactly its
    // depth pixels within [0.2, 2.5] m (counted here from the PNG); a different body model
    // (the 300-vertex, 55-joint SMPL-X-layout test model) is the one fitted.
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("near.yaml");
    std::fs::write(&cfg, "depth_limits:\n  min_depth_m: 0.2\n  max_depth_m: 2.5\n").unwrap();
    let model_path = repo().join("tests/data/body/random_smplx.npz");
    let out = tmp.path().join("run");
    let sample = repo().join("examples/sample");
    let stdout = ok_stdout(
        &bodyfuse_in(
            tmp.path(),
            &[
                "run".as_ref(),
                sample.as_os_str(),
                "--parser".as_ref(),
                "masks".as_ref(),
                "--config".as_ref(),
                cfg.as_os_str(),
                "--model".as_ref(),
                model_path.as_os_str(),
                "--frames".as_ref(),
                "2".as_ref(),
                "--no-rrd".as_ref(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
        ),
        "run --config --model",
    );
    assert!(stdout.contains("1 frame(s) selected"), "{stdout}");
    let report = json(&out.join("report.json"));
    let frame = &report["frames"].as_array().unwrap()[0];
    assert_eq!(frame["frame"], 2);
    let rig = bodyfuse::calib::Rig::load(&sample.join("rig.yaml")).unwrap();
    for (c, cam) in frame["cameras"].as_array().unwrap().iter().zip(&rig.cameras) {
        let depth = bodyfuse::cv::read_depth(&sample.join(&cam.id).join("depth/000002.png")).unwrap();
        let (lo, hi) = (0.2 * cam.depth_units_per_m, 2.5 * cam.depth_units_per_m);
        let within = depth.data.iter().filter(|&&d| d != 0 && d as f64 >= lo && d as f64 <= hi).count();
        let all = depth.data.iter().filter(|&&d| d != 0).count();
        assert_eq!(c["points"].as_u64().unwrap() as usize, within, "camera {}", cam.id);
        assert!(
            within < all * 9 / 10,
            "camera {}: the limit removed too little ({within} of {all})",
            cam.id
        );
    }
    let model = bodyfuse::body::BodyModel::load_npz(&model_path).unwrap();
    let params = files_ending(&out, ".params.json");
    assert!(!params.is_empty(), "no fit written:\n{stdout}");
    for p in &params {
        let v = json(p);
        let names: Vec<&str> = v["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
        assert_eq!(names, model.joint_names(), "{}", p.display());
        // The SMPL-X layout (issue 15 defect a): body_pose 21×3, the face and hand blocks apart.
        assert_eq!(model.num_joints(), 55);
        for (block, n) in [
            ("body_pose", 21),
            ("jaw_pose", 1),
            ("leye_pose", 1),
            ("reye_pose", 1),
            ("left_hand_pose", 15),
            ("right_hand_pose", 15),
        ] {
            assert_eq!(v[block].as_array().map(|a| a.len()), Some(n), "{block} in {}", p.display());
        }
        assert_eq!(v["expression"].as_array().map(|a| a.len()), Some(model.num_expression()));
    }
}

/// `bodyfuse run <sample> --parser masks --no-fit --no-rrd --frames <frames>` in `dir`.
fn run_with_frames(dir: &Path, sample: &Path, frames: &str) -> std::process::Output {
    bodyfuse_in(
        dir,
        &[
            "run".as_ref(),
            sample.as_os_str(),
            "--parser".as_ref(),
            "masks".as_ref(),
            "--no-fit".as_ref(),
            "--no-rrd".as_ref(),
            "--frames".as_ref(),
            frames.as_ref(),
            "--out".as_ref(),
            dir.join("out").as_os_str(),
        ],
    )
}

#[test]
fn run_frame_selections_name_the_bad_part() {
    let sample = repo().join("examples/sample");
    let tmp = tempfile::tempdir().unwrap();
    for (frames, needle) in [
        ("3", "frame 3 is past the recording's last frame (3 frames)"),
        ("1..=3", "frame 3 is past"),
        ("0..7", "frame 3 is past"),
        ("x", "'x' is not a frame index"),
        ("0,,1", "'' is not a frame index"),
        ("1..b", "'b' is not a frame index"),
    ] {
        let out = run_with_frames(tmp.path(), &sample, frames);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--frames {frames} was accepted");
        assert!(
            stderr.contains("--frames") && stderr.contains(needle),
            "--frames {frames}: {stderr}"
        );
        assert!(!tmp.path().join("out/report.json").exists(), "--frames {frames} wrote a report");
    }
}

#[test]
fn run_refuses_empty_and_repeated_frame_selections() {
    let sample = repo().join("examples/sample");
    let tmp = tempfile::tempdir().unwrap();
    for frames in ["2..1", "1..1", "3..=2", "1,1"] {
        let out = run_with_frames(tmp.path(), &sample, frames);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--frames {frames} was accepted");
        assert!(
            stderr.contains("--frames") && stderr.contains(frames),
            "--frames {frames}: {stderr}"
        );
    }
}

/// `pseudolabel` on the sample (BodyPix + YOLOX, then the fit): a CIHP-style set whose labels
/// agree with the simulator's truth far better than the parser's own on the same pixels.
#[test]
fn pseudolabel_writes_a_training_set_that_beats_the_parser() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pl");
    let sample = repo().join("examples/sample");
    bodyfuse(&[
        "pseudolabel",
        sample.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--frames",
        "0..2",
    ]);
    let m = json(&out.join("manifest.json"));
    assert_eq!(m["format"], "bodyfuse-pseudolabels");
    assert_eq!(m["ignore_index"], 255);
    assert_eq!(m["classes"].as_array().map(|c| c.len()), Some(15));
    let entries = m["entries"].as_array().unwrap();
    assert_eq!(entries.len(), 6, "2 frames x 3 cameras");
    let ids = std::fs::read_to_string(out.join("train_id.txt")).unwrap();
    assert_eq!(ids.lines().count(), 6);
    for e in entries {
        let labels = bodyfuse::cv::read_labels(&out.join(e["category_ids"].as_str().unwrap())).unwrap();
        let ignore = bodyfuse::cv::read_labels(&out.join(e["ignore"].as_str().unwrap())).unwrap();
        let image = bodyfuse::cv::read_rgb(&out.join(e["image"].as_str().unwrap())).unwrap();
        assert_eq!((labels.width, labels.height), (image.width, image.height));
        assert!(
            labels.data.iter().all(|&l| l < 15 || l == 255),
            "{}: a label outside the classes",
            e["id"]
        );
        assert!(labels.data.iter().zip(&ignore.data).all(|(&l, &g)| (l == 255) == (g == 255)));
        assert!(e["body_pixels"].as_u64().unwrap() > 1000, "{}: almost no body labelled", e["id"]);
    }
    let a = &json(&out.join("report.json"))["agreement"];
    let (pseudo, parser) = (
        a["pseudo"]["miou"].as_f64().unwrap(),
        a["parser_on_labelled"]["miou"].as_f64().unwrap(),
    );
    // Measured on frames 0-1: 89 % against the parser's 48 % on the same pixels.
    assert!(
        pseudo > 80.0 && pseudo > parser + 25.0,
        "pseudo-label mIoU {pseudo:.1} vs parser {parser:.1}"
    );
    assert!(a["pseudo"]["body_iou"].as_f64().unwrap() > 90.0);
    assert!(a["labelled_percent"].as_f64().unwrap() > 80.0);
}

#[test]
fn pseudolabel_rejects_bad_options_and_missing_recordings_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pl");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_bodyfuse"))
            .args(args)
            .current_dir(repo())
            .output()
            .unwrap()
    };
    let bad = run(&[
        "pseudolabel",
        "examples/sample",
        "--out",
        out.to_str().unwrap(),
        "--depth-tolerance-m=-1",
    ]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("depth_tolerance_m"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    let missing = run(&["pseudolabel", "no/such/recording", "--out", out.to_str().unwrap()]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no/such/recording"));
    assert!(!out.join("manifest.json").exists());
}
