//! Fuzzing with stable Rust: proptest over mutated seed files (bit flips, byte writes,
//! truncations, splices from other seeds, size fields inflated to huge or odd values, inserted
//! bracket runs, duplicated ranges) for every reader of untrusted bytes.
//!
//! Each case must return (accepted or refused), never panic, take under a second, or allocate
//! (on the calling thread) more than its target's bound: a base plus a multiple of the input's
//! length, so that a reader reserving what a size field claims instead of what the bytes hold
//! fails even when the claim is moderate. Runs are reproducible: a fixed seed per
//! target. `BODYFUSE_FUZZ_CASES=<n>` sets the cases per target (default: a short run of
//! a few hundred, seconds in all); `BODYFUSE_FUZZ_SEED=<k>` changes the seed for a new run.
//! A failing case is shrunk by proptest and printed; it then belongs in `tests/reliability.rs`
//! as a regression test.

use crate::alloc_meter::peak_of;
use bodyfuse::body::npz::archive::parse_npy_header;
use bodyfuse::body::npz::CheckedNpz;
use bodyfuse::body::BodyModel;
use bodyfuse::calib::import::{
    import_easymocap, import_openptrack, import_panoptic, parse_opencv_yaml, read_ros_camera_info, EasyMocapOptions,
};
use bodyfuse::calib::Rig;
use bodyfuse::cloud::{LabelledCloud, LabelledPoint};
use bodyfuse::cv;
use bodyfuse::image::Image;
use bodyfuse::limits::Limits;
use bodyfuse::parse::{DetectorSpec, ParserSpec};
use bodyfuse::recording::{Recording, RecordingInfo};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Longest one case may take.
const MAX_CASE_TIME: Duration = Duration::from_secs(1);

#[derive(Clone, Debug)]
enum Op {
    Flip { pos: usize, bit: u8 },
    Byte { pos: usize, value: u8 },
    Truncate { pos: usize },
    Splice { pos: usize, seed: usize, from: usize, len: usize },
    Inflate { pos: usize, kind: usize },
    Nest { pos: usize, count: usize },
    Duplicate { pos: usize, len: usize },
}

fn op() -> impl Strategy<Value = Op> {
    let pos = any::<usize>();
    prop_oneof![
        3 => (pos.clone(), 0u8..8).prop_map(|(pos, bit)| Op::Flip { pos, bit }),
        2 => (pos.clone(), any::<u8>()).prop_map(|(pos, value)| Op::Byte { pos, value }),
        1 => pos.clone().prop_map(|pos| Op::Truncate { pos }),
        1 => (pos.clone(), any::<usize>(), any::<usize>(), 1usize..256).prop_map(|(pos, seed, from, len)| Op::Splice { pos, seed, from, len }),
        3 => (pos.clone(), 0usize..16).prop_map(|(pos, kind)| Op::Inflate { pos, kind }),
        1 => (pos.clone(), 1usize..300).prop_map(|(pos, count)| Op::Nest { pos, count }),
        1 => (pos, 1usize..512).prop_map(|(pos, len)| Op::Duplicate { pos, len }),
    ]
}

const BIG_TEXT: [&str; 12] = [
    "99999999999999999999",
    "18446744073709551615",
    "4294967295",
    "4000000000",
    "1000000000000",
    "1e308",
    "-1e308",
    "-1",
    "0",
    ".nan",
    "2147483648",
    "65536",
];

fn apply(seeds: &[Vec<u8>], seed: usize, ops: &[Op]) -> Vec<u8> {
    let mut b = seeds[seed % seeds.len()].clone();
    for op in ops {
        let n = b.len().max(1);
        match *op {
            Op::Flip { pos, bit } if !b.is_empty() => b[pos % n] ^= 1 << bit,
            Op::Byte { pos, value } if !b.is_empty() => b[pos % n] = value,
            Op::Truncate { pos } => b.truncate(pos % n),
            Op::Splice { pos, seed, from, len } => {
                let s = &seeds[seed % seeds.len()];
                if !s.is_empty() {
                    let from = from % s.len();
                    let piece = s[from..(from + len).min(s.len())].to_vec();
                    let at = pos % (b.len() + 1);
                    b.splice(at..at, piece);
                }
            }
            Op::Inflate { pos, kind } => {
                let at = pos % n;
                // Text: the next digit run becomes a huge or odd number. Binary (no digit
                // run ahead): four bytes become a huge little-endian count.
                match b[at.min(b.len())..].iter().position(|c| c.is_ascii_digit()) {
                    Some(k) => {
                        let start = at + k;
                        let end = start + b[start..].iter().take_while(|c| c.is_ascii_digit() || **c == b'.').count();
                        b.splice(start..end, BIG_TEXT[kind % BIG_TEXT.len()].bytes());
                    }
                    None if b.len() >= 4 => {
                        let v: u32 = [u32::MAX, 0x7fff_ffff, 0, 1_000_000_000, 0x8000_0000, 65_535][kind % 6];
                        let at = at.min(b.len() - 4);
                        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
                    }
                    None => {}
                }
            }
            Op::Nest { pos, count } => {
                let at = pos % (b.len() + 1);
                b.splice(at..at, std::iter::repeat_n(b'[', count));
            }
            Op::Duplicate { pos, len } if !b.is_empty() => {
                let at = pos % n;
                let piece = b[at..(at + len).min(b.len())].to_vec();
                b.splice(at..at, piece);
            }
            _ => {}
        }
    }
    b
}

/// One reader under test: seeds and a run function (Ok = accepted, Err = refused).
struct Target {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    default_cases: u32,
    /// Allocation bound: `base_bytes + per_input_byte × input length`.
    base_bytes: usize,
    per_input_byte: usize,
    run: Box<dyn Fn(&[u8]) -> Result<(), String>>,
}

#[derive(Default, Debug)]
struct Stats {
    cases: u32,
    accepted: u32,
    max_time: Duration,
    max_bytes: usize,
}

fn cases_for(t: &Target) -> u32 {
    std::env::var("BODYFUSE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(t.default_cases)
}

fn fuzz(t: Target, seed_byte: u8) {
    let run_seed: u8 = std::env::var("BODYFUSE_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0);
    let config = Config {
        cases: cases_for(&t),
        failure_persistence: None,
        max_shrink_iters: 2000,
        rng_algorithm: RngAlgorithm::ChaCha,
        ..Config::default()
    };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &[seed_byte ^ run_seed.wrapping_mul(31); 32]);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let stats = std::cell::RefCell::new(Stats::default());
    let n_seeds = t.seeds.len();
    let strategy = (0..n_seeds, prop::collection::vec(op(), 0..6));
    let result = runner.run(&strategy, |(seed, ops)| {
        let input = apply(&t.seeds, seed, &ops);
        let start = Instant::now();
        let (r, bytes) = peak_of(|| (t.run)(&input));
        let dt = start.elapsed();
        {
            let mut s = stats.borrow_mut();
            s.cases += 1;
            s.accepted += r.is_ok() as u32;
            s.max_time = s.max_time.max(dt);
            s.max_bytes = s.max_bytes.max(bytes);
        }
        if dt > MAX_CASE_TIME {
            // Wall time on a shared machine (and with the other targets' threads running) can
            // stall: a slow case counts only when it is slow a second time.
            let again = Instant::now();
            let _ = (t.run)(&input);
            let dt2 = again.elapsed();
            if dt2 > MAX_CASE_TIME {
                return Err(TestCaseError::fail(format!("took {dt:?}, then {dt2:?} (bound {MAX_CASE_TIME:?})")));
            }
        }
        let bound = t.base_bytes + t.per_input_byte * input.len();
        if bytes > bound {
            return Err(TestCaseError::fail(format!(
                "allocated {bytes} bytes for {} input bytes (bound {bound})",
                input.len()
            )));
        }
        Ok(())
    });
    let s = stats.into_inner();
    eprintln!(
        "fuzz {}: {} cases ({} accepted), slowest {:?}, most memory {} KiB",
        t.name,
        s.cases,
        s.accepted,
        s.max_time,
        s.max_bytes >> 10
    );
    if let Err(e) = result {
        panic!("fuzz target {}: {e}", t.name);
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> Vec<u8> {
    std::fs::read(root().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn text(b: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(b).map_err(|e| e.to_string())
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

// ---------------------------------------------------------------------------------------------

#[test]
fn fuzz_rig_yaml() {
    let registered = crate::RIG
        .replace("    depth:\n      intrinsics: { width: 512, height: 424, fx: 365.0, fy: 365.0, cx: 255.5, cy: 211.5 }\n      color_from_depth: { rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation: [0.052, 0, 0] }\n", "")
        .replace("cy: 239.5 }", "cy: 239.5, distortion: { model: plumb_bob, coeffs: [0.1, -0.2, 0.001, 0.002, 0.05] } }");
    fuzz(
        Target {
            name: "rig yaml",
            seeds: vec![crate::RIG.as_bytes().to_vec(), registered.into_bytes()],
            default_cases: 512,
            base_bytes: 4 << 20,
            per_input_byte: 64,
            run: Box::new(|b| {
                let rig = Rig::from_yaml_str(text(b)?, Path::new("rig.yaml")).map_err(err)?;
                let _ = rig.summary();
                Ok(())
            }),
        },
        1,
    );
}

#[test]
fn fuzz_recording_yaml_and_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_owned();
    std::fs::write(d.join("rig.yaml"), crate::RIG).unwrap();
    for (sub, name) in [("color", "000000.png"), ("color", "000001.png")] {
        let p = d.join("cam0").join(sub);
        std::fs::create_dir_all(&p).unwrap();
        cv::write_rgb(&p.join(name), &Image::filled(8, 6, 3, 77u8)).unwrap();
    }
    let seed = b"frames: 2\nfps: 30.0\nnote: \"kitchen, two people\"\n".to_vec();
    fuzz(
        Target {
            name: "recording.yaml",
            seeds: vec![seed, b"fps: 15\n".to_vec()],
            default_cases: 256,
            base_bytes: 4 << 20,
            per_input_byte: 64,
            run: Box::new(move |b| {
                RecordingInfo::from_yaml_str(text(b)?, &Limits::default())?;
                std::fs::write(d.join("recording.yaml"), b).map_err(err)?;
                let rec = Recording::open(&d).map_err(err)?;
                if rec.num_frames() > 0 {
                    let _ = rec.frame(0).map_err(err)?.problems();
                }
                Ok(())
            }),
        },
        2,
    );
}

fn sample_cloud() -> LabelledCloud {
    LabelledCloud {
        points: (0..6)
            .map(|k| LabelledPoint {
                p_world: [k as f32 * 0.1, -0.2, 1.5],
                rgb: [10, 20, k as u8],
                part: k as u8,
                person: if k % 2 == 0 { 0 } else { u16::MAX },
                camera: 1,
            })
            .collect(),
    }
}

#[test]
fn fuzz_ply() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("c.ply");
    sample_cloud().write_ply(&p).unwrap();
    let binary = std::fs::read(&p).unwrap();
    let ascii = b"ply\nformat ascii 1.0\ncomment x\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar label\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 1 2\n0.5 0.25 1 3\n-1 2 3 0\n".to_vec();
    fuzz(
        Target {
            name: "ply",
            seeds: vec![binary, ascii],
            default_cases: 512,
            base_bytes: 1 << 20,
            per_input_byte: 32,
            run: Box::new(|b| {
                LabelledCloud::read_ply_from(Cursor::new(b), b.len() as u64, Path::new("c.ply"), &Limits::default())
                    .map(|_| ())
                    .map_err(err)
            }),
        },
        3,
    );
}

#[test]
fn fuzz_npz_model_and_ground_truth() {
    use crate::zipw::{f8_npy, npy, zip, ZipEntry};
    let names = {
        let mut d = Vec::new();
        for n in ["pelvis", "left_hip"] {
            let mut w = [0u8; 32];
            for (i, c) in n.chars().enumerate() {
                w[4 * i] = c as u8;
            }
            d.extend_from_slice(&w);
        }
        npy("{'descr': '<U8', 'fortran_order': False, 'shape': (2,), }", &d)
    };
    let small = zip(&[
        ZipEntry::stored("vertices_0.npy", &f8_npy("(2, 3)", &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6])),
        ZipEntry::deflated("joints_0.npy", &f8_npy("(1, 3)", &[1.0, 2.0, 3.0])),
        ZipEntry::deflated("joint_names.npy", &names),
        ZipEntry::stored(
            "kintree_table.npy",
            &npy("{'descr': '<i8', 'fortran_order': False, 'shape': (2, 2), }", &[255u8; 32]),
        ),
    ]);
    fuzz(
        Target {
            name: "npz",
            seeds: vec![
                small,
                stored_model_npz(),
                read("tests/data/body/golden_outputs.npz"),
                read("tests/data/body/with_pickled_keys.npz"),
            ],
            default_cases: 160,
            base_bytes: 16 << 20,
            per_input_byte: 2048,
            run: Box::new(|b| {
                let limits = Limits::default();
                let mut z = CheckedNpz::new(Cursor::new(b), &limits)?;
                for name in z.names() {
                    let _ = z.read_f64(&name);
                    let _ = z.read_i64(&name);
                    let _ = z.read_strings(&name);
                }
                BodyModel::from_npz_reader(Cursor::new(b)).map(|_| ()).map_err(err)
            }),
        },
        4,
    );
}

/// A small random model written uncompressed (so mutations reach npy headers and data, not
/// only the deflate stream): dense `J_regressor`, CSR `weights`.
fn stored_model_npz() -> Vec<u8> {
    use bodyfuse::body::synthetic::{random_arrays, SyntheticSpec};
    use ndarray::{Array1, Array2, Array3};
    let spec = SyntheticSpec {
        num_vertices: 40,
        num_joints: 6,
        num_betas: 3,
        num_expression: 1,
        pose_correctives: true,
        max_weights_per_vertex: 3,
        seed: 5,
    };
    let a = random_arrays(&spec);
    let (nv, nj, s, p) = (a.v_template.len() / 3, a.parents.len(), a.num_shape_coeffs, a.num_pose_features);
    let mut buf = Cursor::new(Vec::new());
    let mut w = ndarray_npy::NpzWriter::new(&mut buf);
    w.add_array("v_template", &Array2::from_shape_vec((nv, 3), a.v_template.clone()).unwrap())
        .unwrap();
    let faces: Vec<i64> = a.faces.iter().flatten().map(|&i| i as i64).collect();
    w.add_array("f", &Array2::from_shape_vec((a.faces.len(), 3), faces).unwrap())
        .unwrap();
    w.add_array("shapedirs", &Array3::from_shape_vec((nv, 3, s), a.shapedirs.clone()).unwrap())
        .unwrap();
    w.add_array("posedirs", &Array3::from_shape_vec((nv, 3, p), a.posedirs.clone()).unwrap())
        .unwrap();
    let mut kin = vec![0i64; 2 * nj];
    for (j, par) in a.parents.iter().enumerate() {
        kin[j] = par.map_or(-1, |q| q as i64);
        kin[nj + j] = j as i64;
    }
    w.add_array("kintree_table", &Array2::from_shape_vec((2, nj), kin).unwrap())
        .unwrap();
    let wt = &a.weights;
    w.add_array(
        "weights_csr_indptr",
        &Array1::from_vec(wt.indptr.iter().map(|&i| i as i64).collect()),
    )
    .unwrap();
    w.add_array(
        "weights_csr_indices",
        &Array1::from_vec(wt.cols.iter().map(|&c| c as i32).collect()),
    )
    .unwrap();
    w.add_array("weights_csr_data", &Array1::from_vec(wt.vals.clone())).unwrap();
    w.add_array("weights_csr_shape", &Array1::from_vec(vec![nv as i64, nj as i64]))
        .unwrap();
    if let Some(r) = &a.joint_regressor {
        let mut dense = vec![0.0f64; nj * nv];
        for j in 0..nj {
            for (v, x) in r.row(j) {
                dense[j * nv + v] = x;
            }
        }
        w.add_array("J_regressor", &Array2::from_shape_vec((nj, nv), dense).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    let bytes = buf.into_inner();
    BodyModel::from_npz_reader(Cursor::new(&bytes)).expect("the stored seed model loads");
    bytes
}

#[test]
fn fuzz_npy_header() {
    use crate::zipw::npy;
    fuzz(
        Target {
            name: "npy header",
            seeds: vec![
                npy("{'descr': '<f8', 'fortran_order': False, 'shape': (10475, 3), }", &[]),
                npy("{'descr': '<U12', 'fortran_order': True, 'shape': (55,), }", &[]),
                npy("{'descr': '|u1', 'fortran_order': False, 'shape': (), }", &[]),
            ],
            default_cases: 1024,
            base_bytes: 64 << 10,
            per_input_byte: 16,
            run: Box::new(|b| parse_npy_header(b, &Limits::default()).map(|_| ())),
        },
        5,
    );
}

#[test]
fn fuzz_model_specs() {
    let dir = tempfile::tempdir().unwrap();
    let (pp, dp) = (dir.path().join("parser.yaml"), dir.path().join("detector.yaml"));
    fuzz(
        Target {
            name: "model spec",
            seeds: vec![read("models/bodypix.yaml"), read("models/yolox_nano.yaml"), read("models/lip.yaml")],
            default_cases: 384,
            base_bytes: 4 << 20,
            per_input_byte: 64,
            run: Box::new(move |b| {
                std::fs::write(&pp, b).map_err(err)?;
                std::fs::write(&dp, b).map_err(err)?;
                let p = ParserSpec::load(&pp).map_err(err);
                let d = DetectorSpec::load(&dp).map_err(err);
                if let Ok(s) = &p {
                    // The input size rule must give a bounded input for any accepted spec.
                    let (w, h) = s.input.size.for_image(16_384, 1);
                    if w > 4096 || h > 4096 {
                        return Err(format!("accepted spec gives a {w}x{h} input"));
                    }
                }
                p.map(|_| ()).or(d.map(|_| ()))
            }),
        },
        6,
    );
}

#[test]
fn fuzz_images() {
    let dir = tempfile::tempdir().unwrap();
    let mut seeds = Vec::new();
    let mut rgb = Image::new(24, 16, 3);
    for (i, v) in rgb.data.iter_mut().enumerate() {
        *v = (i * 7 % 251) as u8;
    }
    for name in ["a.png", "a.jpg"] {
        let p = dir.path().join(name);
        cv::write_rgb(&p, &rgb).unwrap();
        seeds.push(std::fs::read(&p).unwrap());
    }
    let p = dir.path().join("d.png");
    cv::write_depth(&p, &Image::filled(20, 10, 1, 1500u16)).unwrap();
    seeds.push(std::fs::read(&p).unwrap());
    fuzz(
        Target {
            name: "png/jpeg",
            seeds,
            // libjpeg/libpng print a line to stderr for each corrupt image they decode.
            default_cases: 160,
            base_bytes: 16 << 20,
            per_input_byte: 4096,
            run: Box::new(|b| {
                let limits = Limits::default();
                let c = cv::decode_rgb_with(b, Path::new("x"), &limits).map_err(err);
                let d = cv::decode_depth_with(b, Path::new("x"), &limits).map_err(err);
                if let Ok(img) = &c {
                    if img.data.len() != img.width as usize * img.height as usize * 3 {
                        return Err("decoded buffer does not match its size".into());
                    }
                }
                c.map(|_| ()).or(d.map(|_| ()))
            }),
        },
        7,
    );
}

#[test]
fn fuzz_calibration_importers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_owned();
    let ex = root().join("calib/examples");
    let intri = read("calib/examples/easymocap/intri.yml");
    let extri = read("calib/examples/easymocap/extri.yml");
    let panoptic = read("calib/examples/panoptic/kcalibration_example.json");
    let poses = read("calib/examples/openptrack/camera_poses.yaml");
    let ros = read("calib/examples/openptrack/intrinsics/kinect2_head.yaml");
    // Which importer reads the mutated bytes is chosen by the seed's own content.
    fuzz(
        Target {
            name: "calib import",
            seeds: vec![intri.clone(), extri.clone(), panoptic, poses, ros],
            default_cases: 512,
            base_bytes: 4 << 20,
            per_input_byte: 64,
            run: Box::new(move |b| {
                let t = text(b)?;
                let opts = EasyMocapOptions {
                    image_size: Some((1920, 1080)),
                    depth_units_per_m: 1000.0,
                };
                if t.contains("sensors") || t.trim_start().starts_with('{') {
                    let p = d.join("kcalibration_x.json");
                    std::fs::write(&p, b).map_err(err)?;
                    return import_panoptic(&p).map(|_| ()).map_err(err);
                }
                if t.contains("poses") {
                    let p = d.join("camera_poses.yaml");
                    std::fs::write(&p, b).map_err(err)?;
                    return import_openptrack(&p, &ex.join("openptrack/intrinsics"), 1000.0)
                        .map(|_| ())
                        .map_err(err);
                }
                if t.contains("camera_matrix") {
                    let p = d.join("ros.yaml");
                    std::fs::write(&p, b).map_err(err)?;
                    return read_ros_camera_info(&p, "cam").map(|_| ()).map_err(err);
                }
                parse_opencv_yaml(t, Path::new("x.yml")).map_err(err)?;
                let (ip, ep) = (d.join("intri.yml"), d.join("extri.yml"));
                if t.contains("K_") {
                    std::fs::write(&ip, b).map_err(err)?;
                    std::fs::write(&ep, &extri).map_err(err)?;
                } else {
                    std::fs::write(&ip, &intri).map_err(err)?;
                    std::fs::write(&ep, b).map_err(err)?;
                }
                import_easymocap(&ip, &ep, &opts).map(|_| ()).map_err(err)
            }),
        },
        8,
    );
}
