//! bodyfuse on a camera network: the frame-set grouper, the node messages, the ROS 2 decoders
//! (unit tests), then real processes on loopback Zenoh — three camera nodes and a fusion node
//! against the single-process `run`, a camera node killed mid-run, garbage on the view keys —
//! and ROS 2 data written by independent tooling (`tools/ros2_fixture.py`: an MCAP bag and live
//! topics in both key layouts) against the native recording.

#[path = "common/process.rs"]
mod process;

use bodyfuse::net::group::{Arrival, FrameGrouper, GroupConfig, Release};
use bodyfuse::net::message::{RgbdFrame, Stamp};
use bodyfuse::net::ros2;
use bodyfuse::pipeline::ViewResult;
use process::{bin, json, ok, repo, wait_exit, wait_until};
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

fn view(camera_index: usize, t: f64) -> ViewResult {
    ViewResult {
        camera_index,
        camera_id: format!("cam{camera_index}"),
        timestamp_s: Some(t),
        ..Default::default()
    }
}

fn arrival(camera_index: usize, t: f64, at: Instant) -> Arrival {
    Arrival {
        view: view(camera_index, t),
        received: at,
        capture_unix_ns: Some(1000 + camera_index as u64),
    }
}

#[test]
fn grouper_releases_complete_sets_at_once_in_order() {
    let t0 = Instant::now();
    let mut g = FrameGrouper::new(3, GroupConfig::default());
    assert!(g.push(arrival(0, 0.0, t0)).is_empty());
    assert!(g.push(arrival(2, 0.004, t0)).is_empty());
    let out = g.push(arrival(1, 0.1 + 0.2 - 0.3, t0)); // within the 10 ms tolerance
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].release, Release::Complete);
    assert_eq!(out[0].views.iter().map(|v| v.camera_index).collect::<Vec<_>>(), vec![0, 1, 2]);
    assert_eq!(out[0].capture_unix_ns, Some(1000));
    assert!(out[0].missing.is_empty());
    assert_eq!(g.counts().iter().map(|c| c.fused).sum::<usize>(), 3);
}

#[test]
fn grouper_deadline_fuses_what_came_and_counts_the_absent_and_late() {
    let t0 = Instant::now();
    let cfg = GroupConfig {
        deadline_s: 0.2,
        ..GroupConfig::default()
    };
    let mut g = FrameGrouper::new(3, cfg);
    g.push(arrival(0, 1.0, t0));
    g.push(arrival(1, 1.0, t0));
    assert!(g.poll(t0 + Duration::from_millis(100)).is_empty());
    let out = g.poll(t0 + Duration::from_millis(250));
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].release, Release::Deadline);
    assert_eq!(out[0].missing, vec![2]);
    assert_eq!(g.counts()[2].absent, 1);
    // The missing camera's view arrives after the set left: late, not fused into a later set.
    assert!(g.push(arrival(2, 1.0, t0 + Duration::from_millis(300))).is_empty());
    assert_eq!(g.counts()[2].late, 1);
    assert_eq!(g.pending(), 0);
    // An older view still is late too.
    g.push(arrival(0, 0.5, t0));
    assert_eq!(g.counts()[0].late, 1);
}

#[test]
fn grouper_newer_complete_set_supersedes_older_ones_and_drops_duplicates() {
    let t0 = Instant::now();
    let mut g = FrameGrouper::new(2, GroupConfig::default());
    g.push(arrival(0, 1.0, t0)); // camera 1 never sends 1.0
    assert!(g.push(arrival(0, 1.0, t0)).is_empty());
    assert_eq!(g.counts()[0].duplicate, 1);
    g.push(arrival(0, 2.0, t0));
    let out = g.push(arrival(1, 2.0, t0));
    assert_eq!(
        out.iter().map(|s| (s.timestamp_s, s.release)).collect::<Vec<_>>(),
        vec![(1.0, Release::Superseded), (2.0, Release::Complete)]
    );
    assert_eq!(out[0].missing, vec![1]);
    assert_eq!(out.iter().map(|s| s.index).collect::<Vec<_>>(), vec![0, 1]);
}

#[test]
fn grouper_bounds_open_sets() {
    let t0 = Instant::now();
    let cfg = GroupConfig {
        max_pending: 3,
        ..GroupConfig::default()
    };
    let mut g = FrameGrouper::new(2, cfg);
    let mut released = Vec::new();
    for k in 0..10 {
        released.extend(g.push(arrival(0, k as f64, t0)));
    }
    assert_eq!(g.pending(), 3);
    assert_eq!(released.len(), 7);
    assert!(released.iter().all(|s| s.release == Release::Overflow && s.missing == vec![1]));
    assert_eq!(g.flush().len(), 3);
}

#[test]
fn stamp_and_rgbd_frame_round_trip_and_refuse_lies() {
    let s = Stamp {
        seq: 7,
        capture_unix_ns: 123,
        sent_unix_ns: 456,
    };
    assert_eq!(Stamp::decode(&s.encode()).unwrap(), s);
    let mut bad = s.encode();
    bad[4] = 9;
    assert!(Stamp::decode(&bad).unwrap_err().to_string().contains("version 9"));
    assert!(Stamp::decode(&bad[..10]).is_err());
    let f = RgbdFrame {
        frame_index: 3,
        timestamp_s: 0.25,
        color: vec![1, 2, 3],
        depth: vec![4, 5],
    };
    let b = f.encode();
    assert_eq!(RgbdFrame::decode(&b).unwrap(), f);
    // A length that claims more than the message holds.
    let mut lie = b.clone();
    lie[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = RgbdFrame::decode(&lie).unwrap_err().to_string();
    assert!(e.contains("color"), "{e}");
    assert!(RgbdFrame::decode(&b[..b.len() - 1]).is_err());
    let mut trailing = b.clone();
    trailing.push(0);
    assert!(RgbdFrame::decode(&trailing).is_err());
}

#[test]
fn view_keys() {
    use bodyfuse::net::{camera_of_view_key, check_chunk, view_key};
    assert_eq!(view_key("lab", "cam0"), "bodyfuse/lab/cam/cam0/view");
    assert_eq!(camera_of_view_key("lab", "bodyfuse/lab/cam/cam0/view"), Some("cam0"));
    assert_eq!(camera_of_view_key("lab", "bodyfuse/lab/cam/a/b/view"), None);
    assert_eq!(camera_of_view_key("lab", "bodyfuse/other/cam/cam0/view"), None);
    assert!(check_chunk("--site", "a/b").is_err());
    assert!(check_chunk("--camera", "c*").is_err());
    assert!(check_chunk("--camera", "").is_err());
    assert!(check_chunk("--camera", "kinect_01").is_ok());
}

/// A CDR `sensor_msgs/msg/Image` written by hand (little- or big-endian).
fn cdr_image(little: bool, w: u32, h: u32, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
    let mut b = vec![0u8, if little { 1 } else { 0 }, 0, 0];
    let align = |b: &mut Vec<u8>, n: usize| {
        while (b.len() - 4) % n != 0 {
            b.push(0);
        }
    };
    let u32_ = |b: &mut Vec<u8>, v: u32| {
        align(b, 4);
        b.extend_from_slice(&if little { v.to_le_bytes() } else { v.to_be_bytes() });
    };
    let string = |b: &mut Vec<u8>, s: &str| {
        align(b, 4);
        let n = s.len() as u32 + 1;
        b.extend_from_slice(&if little { n.to_le_bytes() } else { n.to_be_bytes() });
        b.extend_from_slice(s.as_bytes());
        b.push(0);
    };
    u32_(&mut b, 12); // sec
    u32_(&mut b, 500_000_000); // nanosec
    string(&mut b, "cam0_color");
    u32_(&mut b, h);
    u32_(&mut b, w);
    string(&mut b, encoding);
    b.push(0); // is_bigendian
    u32_(&mut b, step);
    u32_(&mut b, data.len() as u32);
    b.extend_from_slice(data);
    b
}

#[test]
fn cdr_images_decode_in_both_byte_orders_and_convert() {
    let want = ros2::ImageCheck {
        topic: "/c",
        width: 2,
        height: 2,
    };
    // bgr8 with one byte of row padding.
    let data = [3, 2, 1, 6, 5, 4, 0, 9, 8, 7, 12, 11, 10, 0];
    for little in [true, false] {
        let b = cdr_image(little, 2, 2, "bgr8", 7, &data);
        let m = ros2::decode_image(&b).unwrap();
        assert_eq!(m.stamp.seconds(), 12.5);
        assert_eq!(
            (m.width, m.height, m.encoding.as_str(), m.frame_id.as_str()),
            (2, 2, "bgr8", "cam0_color")
        );
        let rgb = ros2::to_rgb(&m, &want).unwrap();
        assert_eq!(rgb.data, (1..=12).collect::<Vec<u8>>());
        assert_eq!(ros2::decode_stamp(&b).unwrap(), m.stamp);
    }
    // 32FC1 metres → depth units; NaN and negative are no return.
    let px: Vec<u8> = [1.5f32, f32::NAN, -1.0, 0.25].iter().flat_map(|v| v.to_le_bytes()).collect();
    let m_b = cdr_image(true, 2, 2, "32FC1", 8, &px);
    let d = ros2::to_depth(&ros2::decode_image(&m_b).unwrap(), &want, 1000.0).unwrap();
    assert_eq!(d.data, vec![1500, 0, 0, 250]);
    // 16UC1 millimetres into a rig with 5000 units per metre.
    let px: Vec<u8> = [1000u16, 0, 2, 65535].iter().flat_map(|v| v.to_le_bytes()).collect();
    let m_b = cdr_image(true, 2, 2, "16UC1", 4, &px);
    let d = ros2::to_depth(&ros2::decode_image(&m_b).unwrap(), &want, 5000.0).unwrap();
    assert_eq!(d.data, vec![5000, 0, 10, 65535]);
}

#[test]
fn cdr_refuses_what_does_not_fit() {
    let want = ros2::ImageCheck {
        topic: "/c",
        width: 2,
        height: 2,
    };
    let good = cdr_image(true, 2, 2, "rgb8", 6, &[0; 12]);
    // Cut anywhere: an error naming a field, never a panic.
    for n in 0..good.len() {
        assert!(ros2::decode_image(&good[..n]).is_err(), "{n}");
    }
    // A data length that lies.
    let mut lie = good.clone();
    let at = lie.len() - 12 - 4;
    lie[at..at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
    assert!(ros2::decode_image(&lie).unwrap_err().to_string().contains("data"));
    // Wrong size for the rig camera, step too small, unknown encoding, bad header.
    let m = cdr_image(true, 3, 2, "rgb8", 9, &[0; 18]);
    assert!(ros2::to_rgb(&ros2::decode_image(&m).unwrap(), &want)
        .unwrap_err()
        .to_string()
        .contains("3×2"));
    let m = cdr_image(true, 2, 2, "rgb8", 5, &[0; 12]);
    assert!(ros2::to_rgb(&ros2::decode_image(&m).unwrap(), &want)
        .unwrap_err()
        .to_string()
        .contains("step"));
    let m = cdr_image(true, 2, 2, "yuv422", 4, &[0; 8]);
    assert!(ros2::to_rgb(&ros2::decode_image(&m).unwrap(), &want)
        .unwrap_err()
        .to_string()
        .contains("yuv422"));
    let mut m = good;
    m[1] = 7;
    assert!(ros2::decode_image(&m).unwrap_err().to_string().contains("encapsulation"));
}

// ---------------------------------------------------------------------------------------------
// Processes on loopback

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A node process, killed when the test ends (also when it fails).
struct Node(Child);

impl std::ops::Deref for Node {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Node {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Node {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn spawn(args: &[String], log: &Path) -> Node {
    let f = std::fs::File::create(log).unwrap();
    Node(
        bin()
            .args(args)
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .expect("spawn bodyfuse"),
    )
}

fn log_of(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// A fusion node on `port` with its output in `out`.
fn fusion_node(site: &str, port: u16, out: &Path, extra: &[&str]) -> Node {
    let mut args: Vec<String> = [
        "node",
        "fusion",
        "--rig",
        "examples/sample/rig.yaml",
        "--site",
        site,
        "--zenoh-listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--out",
        out.to_str().unwrap(),
        "--write-frames",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if !extra.contains(&"--save") {
        args.push("--no-rrd".into());
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    spawn(&args, &out.with_extension("log"))
}

fn camera_node(site: &str, port: u16, cam: &str, log: &Path, extra: &[&str]) -> Node {
    let mut args: Vec<String> = [
        "node",
        "camera",
        "--camera",
        cam,
        "--site",
        site,
        "--zenoh-connect",
        &format!("tcp/127.0.0.1:{port}"),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    spawn(&args, log)
}

fn fusion_ready(out: &Path) -> bool {
    log_of(&out.with_extension("log")).contains("listening on")
}

/// The persons of a frame's `_persons.json` and their fitted parameters, for comparing runs.
fn frame_persons(out: &Path, frame: usize) -> Vec<(u64, serde_json::Value, Option<serde_json::Value>)> {
    let p = json(&out.join(format!("frames/{frame:06}_persons.json")));
    p["persons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| {
            let id = q["track_id"].as_u64().unwrap();
            let params = out.join(format!("frames/{frame:06}_fits/person_{id}.params.json"));
            let params = params.is_file().then(|| json(&params));
            (id, q.clone(), params)
        })
        .collect()
}

/// Numbers equal within `tol` (relative), everything else exactly.
fn assert_close(a: &serde_json::Value, b: &serde_json::Value, tol: f64, path: &str) {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= tol * x.abs().max(y.abs()).max(1.0), "{path}: {x} vs {y}");
        }
        (V::Array(x), V::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: lengths");
            for (k, (p, q)) in x.iter().zip(y).enumerate() {
                assert_close(p, q, tol, &format!("{path}[{k}]"));
            }
        }
        (V::Object(x), V::Object(y)) => {
            for (k, v) in x {
                if k == "time_ms" || k.ends_with("_ms") {
                    continue;
                }
                let w = y.get(k).unwrap_or_else(|| panic!("{path}.{k} missing"));
                assert_close(v, w, tol, &format!("{path}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

fn assert_same_frames(reference: &Path, other: &Path, frames: usize) {
    for f in 0..frames {
        let a = frame_persons(reference, f);
        let b = frame_persons(other, f);
        assert_eq!(a.len(), b.len(), "frame {f}: persons");
        assert!(!a.is_empty(), "frame {f}: no person in the reference");
        for ((ia, pa, fa), (ib, pb, fb)) in a.iter().zip(&b) {
            assert_eq!(ia, ib, "frame {f}: track ids");
            assert_close(pa, pb, 1e-6, &format!("frame {f} person {ia}"));
            match (fa, fb) {
                (Some(x), Some(y)) => assert_close(x, y, 1e-6, &format!("frame {f} person {ia} params")),
                (None, None) => {}
                _ => panic!("frame {f} person {ia}: a fit in one run only"),
            }
        }
    }
}

/// `bodyfuse run examples/sample` with `args` into `<dir>/<name>` (the reference of a test).
fn sample_run(dir: &Path, name: &str, args: &[&str]) -> std::path::PathBuf {
    let out = dir.join(name);
    let mut all = vec!["run", "examples/sample", "--no-rrd", "--out", out.to_str().unwrap()];
    all.extend_from_slice(args);
    ok(&all);
    out
}

#[test]
fn three_camera_nodes_and_a_fusion_node_equal_run_and_survive_garbage() {
    let dir = tempfile::tempdir().unwrap();
    let reference = sample_run(dir.path(), "run", &["--parser", "masks"]);
    let (site, port) = ("t3", free_port());
    let out = dir.path().join("fusion");
    let rrd = dir.path().join("fusion.rrd");
    let mut fusion = fusion_node(
        site,
        port,
        &out,
        &["--idle-exit-s", "3", "--deadline-ms", "4000", "--save", rrd.to_str().unwrap()],
    );
    wait_until("the fusion node", Duration::from_secs(60), || fusion_ready(&out));
    // A robot-side consumer of the persons messages.
    let consumer = bodyfuse::net::Session::open(&bodyfuse::net::NetConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .unwrap();
    let persons = std::sync::Arc::new(std::sync::Mutex::new(Vec::<serde_json::Value>::new()));
    let sink = std::sync::Arc::clone(&persons);
    let _sub = consumer
        .subscribe(&bodyfuse::net::persons_key(site), 1 << 24, move |r| {
            let v = serde_json::from_slice(r.payload.as_deref().unwrap()).unwrap();
            sink.lock().unwrap().push(v);
        })
        .unwrap();
    // Garbage on the view keys before and while the cameras publish.
    let garbage = bodyfuse::net::Session::open(&bodyfuse::net::NetConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .unwrap();
    let mut bad_version = bodyfuse::wire::encode_view(&view(0, 0.0));
    bad_version[4] = 99;
    let mut unknown = view(0, 0.0);
    unknown.camera_index = 7;
    unknown.camera_id = "cam7".into();
    let puts: Vec<(String, Vec<u8>)> = vec![
        (bodyfuse::net::view_key(site, "cam0"), b"not a view".to_vec()),
        (bodyfuse::net::view_key(site, "cam1"), bad_version),
        (bodyfuse::net::view_key(site, "cam7"), bodyfuse::wire::encode_view(&unknown)),
        (bodyfuse::net::view_key(site, "cam2"), bodyfuse::wire::encode_view(&view(0, 0.0))),
        (bodyfuse::net::view_key(site, "cam0"), {
            // A header that claims 4 G points.
            let mut b = bodyfuse::wire::encode_view(&view(0, 0.0));
            b[40..44].copy_from_slice(&1000u32.to_le_bytes());
            b
        }),
    ];
    let publishers: Vec<_> = puts
        .iter()
        .map(|(k, p)| {
            let publisher = garbage.publisher(k).unwrap();
            assert!(publisher.wait_for_subscriber(Duration::from_secs(10)), "{k}: no subscriber");
            (publisher, p.clone())
        })
        .collect();
    for (publisher, p) in &publishers {
        publisher.put(p.clone(), None).unwrap();
    }
    let cams: Vec<Node> = ["cam0", "cam1", "cam2"]
        .iter()
        .map(|c| {
            let log = dir.path().join(format!("{c}.log"));
            camera_node(
                site,
                port,
                c,
                &log,
                &["--source", "examples/sample", "--parser", "masks", "--fps", "2"],
            )
        })
        .collect();
    for (publisher, p) in &publishers {
        publisher.put(p.clone(), None).unwrap();
    }
    for (i, mut c) in cams.into_iter().enumerate() {
        let log = dir.path().join(format!("cam{i}.log"));
        let s = wait_exit(&mut c, Duration::from_secs(120), Some(&log));
        assert!(s.success(), "camera node {i}:\n{}", log_of(&log));
        let stats: serde_json::Value = log_of(&log).lines().rev().find_map(|l| serde_json::from_str(l).ok()).unwrap();
        assert_eq!(stats["published"], 3, "{stats}");
        assert!(stats["bytes_per_view_mean"].as_f64().unwrap() > 1e5);
    }
    let s = wait_exit(&mut fusion, Duration::from_secs(120), Some(&out.with_extension("log")));
    assert!(s.success(), "{}", log_of(&out.with_extension("log")));
    let report = json(&out.join("report.json"));
    let sum = &report["summary"];
    assert_eq!(sum["sets_fused"], 3, "{sum}");
    for c in sum["cameras"].as_array().unwrap() {
        assert_eq!(c["fused"], 3, "{c}");
        assert_eq!(c["absent"], 0, "{c}");
    }
    let refused = &sum["refused"];
    assert_eq!(refused["unknown_camera"], 2, "{refused}");
    assert_eq!(refused["key_mismatch"], 2, "{refused}");
    assert_eq!(refused["undecodable"]["bad_magic"], 2, "{refused}");
    assert_eq!(refused["undecodable"]["unsupported_version"], 2, "{refused}");
    assert_eq!(refused["undecodable"]["count_exceeds_payload"], 2, "{refused}");
    assert!(sum["latency"]["median_ms"].as_f64().unwrap() > 0.0);
    assert_same_frames(&reference, &out, 3);
    // The persons messages: one per frame set, each person with its box, parts and fit.
    let msgs = persons.lock().unwrap().clone();
    assert_eq!(msgs.len(), 3, "{msgs:?}");
    for (f, m) in msgs.iter().enumerate() {
        let from_file = json(&out.join(format!("frames/{f:06}_persons.json")));
        let ids = |v: &serde_json::Value| {
            v["persons"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["track_id"].as_u64().unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(ids(m), ids(&from_file), "frame {f}");
        assert_eq!(m["cameras"], serde_json::json!(["cam0", "cam1", "cam2"]));
        for p in m["persons"].as_array().unwrap() {
            assert_eq!(p["box"]["p_min"].as_array().unwrap().len(), 3);
            assert!(
                p["parts"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|q| q["part"] == "head" && q["ellipsoid"]["semi_axes_m"].is_array()),
                "{p}"
            );
            assert_eq!(p["fit"]["ok"], true, "{p}");
            assert!(
                p["fit"]["params"]["betas"].is_array() && p["fit"]["params"]["transl"].is_array(),
                "{p}"
            );
        }
        assert!(m["published_unix_ns"].as_u64().unwrap() >= m["capture_unix_ns"].as_u64().unwrap());
    }
    let rerun = repo().join(".py/rerun_sdk/rerun_cli/rerun");
    let v = Command::new(rerun).args(["rrd", "verify"]).arg(&rrd).output().unwrap();
    assert!(v.status.success(), "rerun rrd verify: {}", String::from_utf8_lossy(&v.stderr));
}

#[test]
fn a_camera_node_killed_mid_run_leaves_the_others_fused_and_the_loss_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (site, port) = ("tkill", free_port());
    let out = dir.path().join("fusion");
    let mut fusion = fusion_node(site, port, &out, &["--no-fit", "--idle-exit-s", "3", "--deadline-ms", "300"]);
    wait_until("the fusion node", Duration::from_secs(60), || fusion_ready(&out));
    // The three replays start at one moment, as synchronised cameras capture (a node that
    // started earlier than the others by more than the deadline would fuse alone).
    let start_ms = (bodyfuse::net::message::unix_ns_now() / 1_000_000 + 3000).to_string();
    let cam_args = [
        "--source",
        "examples/sample",
        "--parser",
        "masks",
        "--fps",
        "5",
        "--loop",
        "--start-at-unix-ms",
        &start_ms,
    ];
    let mut cams: Vec<Node> = ["cam0", "cam1", "cam2"]
        .iter()
        .map(|c| camera_node(site, port, c, &dir.path().join(format!("{c}.log")), &cam_args))
        .collect();
    let lines = |out: &Path| log_of(&out.join("report.jsonl")).lines().count();
    wait_until("frame sets fused", Duration::from_secs(60), || lines(&out) >= 4);
    cams[2].kill().unwrap();
    cams[2].wait().unwrap();
    let at_kill = lines(&out);
    wait_until("frame sets fused after the kill", Duration::from_secs(60), || {
        lines(&out) >= at_kill + 6
    });
    for c in &mut cams[..2] {
        let _ = Command::new("kill").args(["-TERM", &c.id().to_string()]).status();
        c.wait().unwrap();
    }
    let s = wait_exit(&mut fusion, Duration::from_secs(60), Some(&out.with_extension("log")));
    assert!(s.success(), "{}", log_of(&out.with_extension("log")));
    let report = json(&out.join("report.json"));
    let cams = report["summary"]["cameras"].as_array().unwrap().clone();
    assert!(cams[2]["absent"].as_u64().unwrap() >= 4, "{cams:?}");
    assert!(cams[0]["fused"].as_u64().unwrap() >= at_kill as u64 + 4, "{cams:?}");
    assert!(cams[1]["fused"].as_u64().unwrap() >= at_kill as u64 + 4, "{cams:?}");
    // The frame sets after the kill were fused from the two others and say cam2 was missing.
    let after: Vec<serde_json::Value> = log_of(&out.join("report.jsonl"))
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["net"]["missing"] == serde_json::json!(["cam2"]))
        .collect();
    assert!(after.len() >= 4, "{} frame sets without cam2 only", after.len());
    for v in &after {
        assert_eq!(v["cameras"].as_array().unwrap().len(), 2, "{v}");
        assert!(v["persons"].as_u64().unwrap() >= 1, "{v}");
    }
}

/// The dev-only Python tools (`bash tools/setup.sh` installs them into .pydev/).
fn python() -> Command {
    let pydev = repo().join(".pydev");
    assert!(pydev.is_dir(), "{} is missing: run `bash tools/setup.sh` first", pydev.display());
    let mut c = Command::new(std::env::var("PYTHON").unwrap_or_else(|_| "python3".into()));
    c.env("PYTHONPATH", &pydev).current_dir(repo());
    c
}

fn py_ok(args: &[&str]) {
    let out = python().args(args).output().expect("python3");
    assert!(
        out.status.success(),
        "python3 {args:?}:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_mcap_bag_from_ros2_tooling_runs_as_the_native_recording_does() {
    let dir = tempfile::tempdir().unwrap();
    let reference = sample_run(dir.path(), "native", &[]);
    for (colour, depth) in [("rgb8", "16UC1"), ("bgr8", "32FC1")] {
        let bag = dir.path().join(format!("sample_{colour}.mcap"));
        py_ok(&[
            "tools/ros2_fixture.py",
            "mcap",
            "examples/sample",
            bag.to_str().unwrap(),
            "--color-encoding",
            colour,
            "--depth-encoding",
            depth,
        ]);
        let out = dir.path().join(format!("bag_{colour}"));
        let topics = format!("{}.topics.yaml", bag.display());
        ok(&[
            "run",
            bag.to_str().unwrap(),
            "--topics",
            &topics,
            "--no-rrd",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_same_frames(&reference, &out, 3);
        // A recorder that stopped mid-write: the frame sets before the damage run, the damage
        // is reported.
        let bytes = std::fs::read(&bag).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();
        let cut_out = dir.path().join("cut");
        let printed = ok(&[
            "run",
            cut.to_str().unwrap(),
            "--topics",
            &topics,
            "--no-rrd",
            "--no-fit",
            "--out",
            cut_out.to_str().unwrap(),
        ]);
        assert!(printed.contains("1 unreadable"), "{printed}");
        let report = json(&cut_out.join("report.json"));
        assert!(report["summary"]["stats"]["frames_done"].as_u64().unwrap() >= 1, "{report}");
        assert!(report["summary"]["stats"]["source_errors"][0]
            .as_str()
            .unwrap()
            .contains("cut.mcap"));
    }
}

#[test]
fn live_ros2_topics_in_both_key_layouts_feed_camera_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let reference = sample_run(dir.path(), "native", &["--no-fit"]);
    for layout in ["rmw_zenoh", "bridge"] {
        let (site, port) = (format!("ros{}", layout.len()), free_port());
        let out = dir.path().join(format!("fusion_{layout}"));
        let mut fusion = fusion_node(&site, port, &out, &["--no-fit", "--idle-exit-s", "4", "--deadline-ms", "3000"]);
        wait_until("the fusion node", Duration::from_secs(60), || fusion_ready(&out));
        let mapping = dir.path().join(format!("topics_{layout}.yaml"));
        let rig = repo().join("examples/sample/rig.yaml");
        std::fs::write(
            &mapping,
            format!(
                "rig: {}\nsync_tolerance_s: 0.002\nlayout: {layout}\ndomain_id: 0\ncameras:\n{}",
                rig.display(),
                ["cam0", "cam1", "cam2"]
                    .iter()
                    .map(|c| format!(
                        "  {c}: {{ color: /{c}/color/image_raw, depth: /{c}/depth/image_raw, camera_info: /{c}/color/camera_info }}\n"
                    ))
                    .collect::<String>()
            ),
        )
        .unwrap();
        let mut cams: Vec<Node> = ["cam0", "cam1", "cam2"]
            .iter()
            .map(|c| {
                camera_node(
                    &site,
                    port,
                    c,
                    &dir.path().join(format!("{layout}_{c}.log")),
                    &[
                        "--source",
                        "ros2",
                        "--topics",
                        mapping.to_str().unwrap(),
                        "--rig",
                        "examples/sample/rig.yaml",
                        "--idle-exit-s",
                        "4",
                    ],
                )
            })
            .collect();
        std::thread::sleep(Duration::from_secs(3));
        py_ok(&[
            "tools/ros2_fixture.py",
            "publish",
            "examples/sample",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--layout",
            layout,
            "--fps",
            "0.7",
        ]);
        for (i, c) in cams.iter_mut().enumerate() {
            let log = dir.path().join(format!("{layout}_cam{i}.log"));
            let s = wait_exit(c, Duration::from_secs(60), Some(&log));
            assert!(s.success(), "{}", log_of(&log));
            assert!(log_of(&log).contains("\"published\":3"), "{}", log_of(&log));
        }
        let s = wait_exit(&mut fusion, Duration::from_secs(60), Some(&out.with_extension("log")));
        assert!(s.success(), "{}", log_of(&out.with_extension("log")));
        assert_same_frames(&reference, &out, 3);
    }
}

#[test]
fn rgbd_frames_from_a_capture_program_over_zenoh_feed_camera_nodes() {
    use bodyfuse::net::message::RgbdFrame;
    let dir = tempfile::tempdir().unwrap();
    let reference = sample_run(dir.path(), "native", &["--no-fit"]);
    let (site, port) = ("rgbd", free_port());
    let out = dir.path().join("fusion");
    let mut fusion = fusion_node(site, port, &out, &["--no-fit", "--idle-exit-s", "4", "--deadline-ms", "3000"]);
    wait_until("the fusion node", Duration::from_secs(60), || fusion_ready(&out));
    let cams = ["cam0", "cam1", "cam2"];
    let mut nodes: Vec<Node> = cams
        .iter()
        .map(|c| {
            let log = dir.path().join(format!("rgbd_{c}.log"));
            camera_node(
                site,
                port,
                c,
                &log,
                &["--source", "zenoh", "--rig", "examples/sample/rig.yaml", "--max-frames", "3"],
            )
        })
        .collect();
    // The capture program: the sample's encoded files as RGB-D frame messages.
    let capture = bodyfuse::net::Session::open(&bodyfuse::net::NetConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    })
    .unwrap();
    let publishers: Vec<_> = cams
        .iter()
        .map(|c| {
            let p = capture.publisher(&bodyfuse::net::rgbd_key(site, c)).unwrap();
            assert!(p.wait_for_subscriber(Duration::from_secs(30)), "{c}: no camera node");
            p
        })
        .collect();
    for frame in 0..3u64 {
        for (c, p) in cams.iter().zip(&publishers) {
            let base = repo().join("examples/sample").join(c);
            let msg = RgbdFrame {
                frame_index: frame,
                timestamp_s: frame as f64 * 0.1,
                color: std::fs::read(base.join(format!("color/{frame:06}.jpg"))).unwrap(),
                depth: std::fs::read(base.join(format!("depth/{frame:06}.png"))).unwrap(),
            };
            p.put(msg.encode(), None).unwrap();
        }
        // One frame set at a time: a busy camera node would take only the newest.
        wait_until("the frame set fused", Duration::from_secs(60), || {
            log_of(&out.join("report.jsonl")).lines().count() > frame as usize
        });
    }
    for (c, n) in cams.iter().zip(&mut nodes) {
        let log = dir.path().join(format!("rgbd_{c}.log"));
        let s = wait_exit(n, Duration::from_secs(60), Some(&log));
        assert!(s.success(), "{}", log_of(&log));
        assert!(log_of(&log).contains("\"published\":3"), "{}", log_of(&log));
    }
    let s = wait_exit(&mut fusion, Duration::from_secs(60), Some(&out.with_extension("log")));
    assert!(s.success(), "{}", log_of(&out.with_extension("log")));
    assert_same_frames(&reference, &out, 3);
}

#[test]
fn camera_info_decodes_and_a_mismatch_with_the_rig_is_named() {
    let rig = bodyfuse::calib::Rig::load(&repo().join("examples/sample/rig.yaml")).unwrap();
    let cam = &rig.cameras[0];
    let c = &cam.color;
    // A CDR CameraInfo (little-endian): header, height, width, distortion model, d[5], k[9].
    let mut b = vec![0u8, 1, 0, 0];
    let pad = |b: &mut Vec<u8>, n: usize| {
        while (b.len() - 4) % n != 0 {
            b.push(0);
        }
    };
    let put_u32 = |b: &mut Vec<u8>, v: u32| {
        pad(b, 4);
        b.extend_from_slice(&v.to_le_bytes());
    };
    let put_str = |b: &mut Vec<u8>, s: &str| {
        pad(b, 4);
        b.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
        b.push(0);
    };
    put_u32(&mut b, 3);
    put_u32(&mut b, 0);
    put_str(&mut b, "cam0_color");
    put_u32(&mut b, c.height);
    put_u32(&mut b, c.width);
    put_str(&mut b, "plumb_bob");
    put_u32(&mut b, 5);
    let k = |fx: f64| [fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0];
    let with_k = |kk: [f64; 9]| {
        let mut m = b.clone();
        pad(&mut m, 8);
        for v in [0.1, -0.2, 0.0, 0.0, 0.05].iter().chain(kk.iter()) {
            m.extend_from_slice(&v.to_le_bytes());
        }
        m
    };
    let info = ros2::decode_camera_info(&with_k(k(c.fx))).unwrap();
    assert_eq!(
        (info.width, info.height, info.distortion_model.as_str()),
        (c.width, c.height, "plumb_bob")
    );
    assert_eq!(info.d, vec![0.1, -0.2, 0.0, 0.0, 0.05]);
    assert_eq!(info.stamp.seconds(), 3.0);
    assert!(ros2::camera_info_mismatch(&info, cam).is_none());
    let off = ros2::decode_camera_info(&with_k(k(c.fx * 1.1))).unwrap();
    let why = ros2::camera_info_mismatch(&off, cam).unwrap();
    assert!(why.contains("differs from the rig"), "{why}");
    // Cut short anywhere: an error, never a panic.
    let full = with_k(k(c.fx));
    for n in 0..full.len() {
        assert!(ros2::decode_camera_info(&full[..n]).is_err(), "{n}");
    }
}
