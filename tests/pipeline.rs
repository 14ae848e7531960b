//! End to end: the built binary on the shipped sample recording (`examples/sample`, made by the
//! simulator), through the real BodyPix/YOLOX models, fusion, the body fit and the Rerun SDK; the
//! `.rrd` is checked with the real Rerun CLI (installed by `tools/setup.sh`).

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
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("eval");
    let sample = repo().join("examples/sample");
    bodyfuse(&["eval", sample.to_str().unwrap(), "--parser", parser, "--out", out.to_str().unwrap()]);
    let m = json(&out.join("metrics.json"));
    (tmp, m)
}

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
    let body_iou = m["segmentation"]["with_mvr"]["body_iou"].as_f64().unwrap();
    assert!(body_iou >= 90.0, "Body IoU with ground-truth masks {body_iou} < 90 %");
    assert_eq!(m["persons"]["true"], m["persons"]["found"]);
    // Measured 96.8 % of the body points given to the right person (precision 99.5 %).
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
    let j2j = fit["j2j_mm_median"].as_f64().unwrap();
    // Ground-truth labels, clothed bodies: a correct fit is within a few cm of the naked truth
    // (measured 17.3 mm V2V / 14.7 mm J2J on this sample); a wrong side or orientation is > 100 mm.
    assert!(v2v < 60.0 && j2j < 50.0, "fit V2V {v2v} mm, J2J {j2j} mm");
    for k in ["pa_mpjpe_mm_median", "fit_ms_median", "v2v_mm_mean", "completed_p2v_mm_median"] {
        assert!(fit[k].as_f64().is_some(), "fit.{k} missing");
    }
    assert!(out.join("metrics.md").is_file());
}

#[test]
fn the_fit_puts_limbs_bodypix_gave_the_wrong_side_back_on_their_side() {
    // BodyPix decides left and right per image and swaps them for whole limbs in some views;
    // the fit (one body explains both sides) and the labels refined from it undo that. Measured
    // on the sample: 7.7 % of BodyPix's limb points on the wrong side after fusion, 0.3 % refined.
    let (_tmp, m) = eval_sample("bodypix");
    let swapped = |key: &str| m["segmentation"][key]["side_swapped_percent"].as_f64().unwrap();
    let (fused, refined) = (swapped("with_mvr"), swapped("refined"));
    assert!(
        fused > 3.0,
        "BodyPix swapped only {fused:.1} % of the limb points: the sample no longer tests this"
    );
    assert!(
        refined < 1.5,
        "after the fit {refined:.1} % of the limb points are on the wrong side (fused: {fused:.1} %)"
    );
    assert_eq!(m["persons"]["true"], m["persons"]["found"]);
}

#[test]
fn a_second_start_from_median_centroids_mends_cold_fits_in_a_simulated_two_person_scene() {
    // Two people, one reaching a leg across the other's (simulator, simple scene, seed 21,
    // 4 frames, ground-truth masks): fusion gives most of the reaching leg to the other person,
    // and the cold fits' part centroids are pulled off the parts. A cold fit whose part means
    // lie > 5 cm from their medians is also fitted from the medians (`robust_start_m`), and the
    // lower data cost picks the median start in all three cold fits here. Measured: V2V median
    // 24.2 mm with the second start (default), 39.1 without.
    let tmp = tempfile::tempdir().unwrap();
    let rec = simulate(tmp.path(), "simple", 21, 2, 4);
    let (on, off) = eval_on_and_off(tmp.path(), &rec, &[], "--fit-config", "robust_start_m: 0.0\n");
    let v2v = |m: &serde_json::Value| m["fit"]["v2v_mm_median"].as_f64().unwrap();
    let (on, off) = (v2v(&on), v2v(&off));
    eprintln!("V2V median: {on:.1} mm with the median start, {off:.1} without");
    assert!(on < 30.0, "V2V {on:.1} mm with the median start");
    assert!(
        on < off - 5.0,
        "with {on:.1} vs without {off:.1}: the scene no longer tests the median start"
    );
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
