//! Rerun adapter tests against the real SDK and the rerun CLI (`.py/rerun_sdk/rerun_cli/rerun`,
//! installed by tools/setup.sh; `$RERUN` overrides): a short synthetic sequence written to an
//! `.rrd` and read back with `rerun rrd verify` / `rerun rrd print`, and the in-process gRPC
//! server with a viewer-side client joining mid-run.

use bodyfuse::calib::{PinholeCamera, RgbdCamera, Rig};
use bodyfuse::cloud::{LabelledPoint, NO_PERSON};
use bodyfuse::geom::{isometry_from_rt, Isometry3, Matrix3, Point3, Vector3};
use bodyfuse::image::{DepthImage, Image, LabelImage, RgbImage};
use bodyfuse::parts::Part;
use bodyfuse::viz::{
    camera_entity, depth_camera_entity, nearest_up_axis, person_colour, Viz, VizBox2d, VizError, VizFrame, VizMesh, VizNote, VizPerson,
    VizSink, VizSkeleton, VizView,
};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn rerun_cli() -> PathBuf {
    match std::env::var_os("RERUN") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join(".py/rerun_sdk/rerun_cli/rerun"),
    }
}

/// Runs the rerun CLI and returns (success, stdout + stderr).
fn cli(args: &[&str]) -> (bool, String) {
    let out = Command::new(rerun_cli())
        .args(args)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap_or_else(|e| panic!("running {} (tools/setup.sh installs it): {e}", rerun_cli().display()));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), text)
}

/// A camera at `eye` looking at `target` (world z up): `world_from_cam` of the optical frame.
fn look_at(eye: Point3, target: Point3) -> Isometry3 {
    let z = (target - eye).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    isometry_from_rt(&Matrix3::from_columns(&[x, y, z]), &eye.coords)
}

/// Camera "a" is registered (depth = colour camera); camera "b" has a separate depth camera
/// 5 cm to the side with a smaller image.
fn rig() -> Rig {
    let colour = PinholeCamera::new(64, 48, 60.0, 60.0, 31.5, 23.5);
    let depth = PinholeCamera::new(32, 24, 30.0, 30.0, 15.5, 11.5);
    let target = Point3::new(0.0, 0.0, 1.0);
    Rig {
        world_frame: None,
        world_up: [0.0, 0.0, 1.0],
        cameras: vec![
            RgbdCamera {
                id: "a".into(),
                color: colour.clone(),
                depth: colour.clone(),
                color_from_depth: Isometry3::identity(),
                world_from_color: look_at(Point3::new(3.0, 0.0, 1.5), target),
                depth_units_per_m: 1000.0,
                registered: true,
            },
            RgbdCamera {
                id: "b".into(),
                color: colour,
                depth,
                color_from_depth: Isometry3::translation(0.05, 0.0, 0.0),
                world_from_color: look_at(Point3::new(0.0, 3.0, 1.5), target),
                depth_units_per_m: 1000.0,
                registered: false,
            },
        ],
    }
}

struct Data {
    colour: RgbImage,
    labels: LabelImage,
    depth_a: DepthImage,
    depth_b: DepthImage,
    scene: Vec<LabelledPoint>,
    body: Vec<LabelledPoint>,
    vertices: Vec<Point3>,
    faces: Vec<[u32; 3]>,
    vertex_parts: Vec<Part>,
}

fn data() -> Data {
    let mut colour: RgbImage = Image::new(64, 48, 3);
    for v in 0..48 {
        for u in 0..64 {
            colour.pixel_mut(u, v).copy_from_slice(&[(u * 4) as u8, (v * 5) as u8, 128]);
        }
    }
    let mut labels: LabelImage = Image::new(64, 48, 1);
    for v in 10..40 {
        for u in 24..40 {
            labels.set(u, v, if v < 18 { Part::Head.id() } else { Part::Torso.id() });
        }
    }
    let depth_a: DepthImage = Image::filled(64, 48, 1, 3000);
    let depth_b: DepthImage = Image::filled(32, 24, 1, 2900);
    let point = |x: f32, y: f32, z: f32, part: u8, person: u16| LabelledPoint {
        p_world: [x, y, z],
        rgb: [200, 180, 160],
        part,
        person,
        camera: 0,
    };
    let mut scene: Vec<LabelledPoint> = (0..50).map(|i| point(i as f32 * 0.05 - 1.0, -1.0, 0.0, 0, NO_PERSON)).collect();
    let body: Vec<LabelledPoint> = (0..20)
        .map(|i| point(0.0, 0.0, 0.5 + i as f32 * 0.06, if i > 15 { 1 } else { 2 }, 0))
        .collect();
    scene.extend(body.iter().copied());
    let vertices = vec![
        Point3::new(0.0, 0.0, 0.5),
        Point3::new(0.2, 0.0, 0.5),
        Point3::new(0.0, 0.2, 0.5),
        Point3::new(0.0, 0.0, 1.7),
    ];
    Data {
        colour,
        labels,
        depth_a,
        depth_b,
        scene,
        body,
        vertices,
        faces: vec![[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]],
        vertex_parts: vec![Part::Torso, Part::Torso, Part::Torso, Part::Head],
    }
}

fn person<'a>(d: &'a Data, track_id: u32, mesh: bool) -> VizPerson<'a> {
    VizPerson {
        track_id,
        cloud: &d.body,
        centroids: vec![(Part::Head, Point3::new(0.0, 0.0, 1.6)), (Part::Torso, Point3::new(0.0, 0.0, 1.2))],
        ellipsoids: vec![],
        box_min: Point3::new(-0.3, -0.3, 0.0),
        box_max: Point3::new(0.3, 0.3, 1.8),
        mesh: mesh.then(|| VizMesh {
            vertices: &d.vertices,
            faces: &d.faces,
            vertex_parts: &d.vertex_parts,
        }),
        skeleton: Some(VizSkeleton {
            joints: vec![Point3::new(0.0, 0.0, 1.0), Point3::new(0.0, 0.0, 1.4), Point3::new(0.0, 0.0, 1.7)],
            parents: vec![None, Some(0), Some(1)],
        }),
    }
}

/// Frame `i` of the synthetic sequence: both cameras, track 1 throughout (with a mesh), track 2
/// only in frame 0 (it leaves).
fn frame<'a>(d: &'a Data, i: usize) -> VizFrame<'a> {
    let mut persons = vec![person(d, 1, true)];
    if i == 0 {
        persons.push(person(d, 2, false));
    }
    VizFrame {
        frame: i,
        timestamp_s: Some(i as f64 / 30.0),
        views: vec![
            VizView {
                camera_id: "a",
                color: Some(&d.colour),
                labels: Some(&d.labels),
                depth: Some(&d.depth_a),
                depth_units_per_m: 1000.0,
                boxes: vec![VizBox2d {
                    box_px: [24.0, 10.0, 40.0, 40.0],
                    track_id: Some(1),
                    score: 0.9,
                }],
            },
            VizView {
                camera_id: "b",
                color: Some(&d.colour),
                labels: None,
                depth: Some(&d.depth_b),
                depth_units_per_m: 1000.0,
                boxes: vec![],
            },
        ],
        scene_cloud: &d.scene,
        persons,
        scalars: vec![
            ("persons", if i == 0 { 2.0 } else { 1.0 }),
            ("time/parse_ms", 12.5),
            ("fit/residual_mm", 9.0),
        ],
        notes: vec![VizNote {
            text: format!("frame {i}"),
            warn: i == 2,
        }],
    }
}

/// Per entity path, the rows and data columns (`Archetype:field`) that `rerun rrd print` lists.
fn entities(print: &str) -> BTreeMap<String, (usize, BTreeSet<String>)> {
    let mut out: BTreeMap<String, (usize, BTreeSet<String>)> = BTreeMap::new();
    // Chunk(chunk_…) with 3 rows (2.8 KiB) - /world/cameras/a/image - data columns: [EncodedImage:blob …]
    for line in print.lines().filter(|l| l.starts_with("Chunk(")) {
        let rows = line
            .split(" with ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse::<usize>().ok())
            .unwrap_or(0);
        let Some(rest) = line.split(" - ").nth(1) else { continue };
        let columns = line
            .split("data columns: [")
            .nth(1)
            .map(|c| c.trim_end_matches(']').split(' ').map(str::to_owned).collect::<Vec<_>>())
            .unwrap_or_default();
        let e = out.entry(rest.trim().to_owned()).or_default();
        e.0 += rows;
        e.1.extend(columns);
    }
    out
}

fn has(map: &BTreeMap<String, (usize, BTreeSet<String>)>, entity: &str, column: &str) -> usize {
    match map.get(entity) {
        Some((rows, cols)) if cols.contains(column) => *rows,
        _ => 0,
    }
}

fn print(rrd: &Path, verbose: bool) -> String {
    let p = rrd.to_str().unwrap();
    let args: Vec<&str> = if verbose {
        vec!["rrd", "print", "-vvv", p]
    } else {
        vec!["rrd", "print", p]
    };
    let (ok, text) = cli(&args);
    assert!(ok, "rerun rrd print {p} failed:\n{text}");
    text
}

#[test]
fn rrd_has_sibling_depth_cameras_encoded_images_and_three_frames() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("viz.rrd");
    let d = data();
    let viz = Viz::to_file("bodyfuse_test", &rrd).unwrap();
    assert!(viz.serve_url().is_none());
    viz.log_setup(&rig(), [0.0, 0.0, 1.0]).unwrap();
    for i in 0..3 {
        viz.log_frame(&frame(&d, i)).unwrap();
    }
    viz.close().unwrap();
    // VIZ_TEST_RRD=<path> keeps a copy to look at (tools/rrd_screenshot.sh).
    if let Some(keep) = std::env::var_os("VIZ_TEST_RRD") {
        std::fs::copy(&rrd, keep).unwrap();
    }

    let (ok, text) = cli(&["rrd", "verify", rrd.to_str().unwrap()]);
    assert!(ok, "rerun rrd verify failed:\n{text}");
    let text = print(&rrd, false);
    let m = entities(&text);
    // Set-up: up axis and legend at the root, both cameras with a pose and a pinhole, and the
    // depth cameras as siblings (nothing nested under a colour camera but its images).
    assert!(has(&m, "/world", "ViewCoordinates:xyz") > 0, "{text}");
    assert!(has(&m, "/world", "AnnotationContext:context") > 0, "{text}");
    assert!(has(&m, "/world/cameras", "AnnotationContext:context") > 0, "{text}");
    for cam in [
        "/world/cameras/a",
        "/world/cameras/b",
        "/world/cameras/a_depth",
        "/world/cameras/b_depth",
    ] {
        assert!(has(&m, cam, "Pinhole:image_from_camera") > 0, "no pinhole at {cam}:\n{text}");
        assert!(has(&m, cam, "Transform3D:translation") > 0, "no pose at {cam}:\n{text}");
    }
    let nested: Vec<&String> = m
        .keys()
        .filter(|k| k.starts_with("/world/cameras/a/depth") || k.starts_with("/world/cameras/b/depth"))
        .collect();
    assert!(nested.is_empty(), "depth nested under a colour camera: {nested:?}");
    // Three frames of JPEG colour images, PNG depth, segmentation (camera a only), boxes.
    for cam in ["a", "b"] {
        assert_eq!(has(&m, &format!("/world/cameras/{cam}/image"), "EncodedImage:blob"), 3, "{text}");
        assert_eq!(
            has(&m, &format!("/world/cameras/{cam}_depth/depth"), "EncodedDepthImage:blob"),
            3,
            "{text}"
        );
        assert_eq!(has(&m, &format!("/world/cameras/{cam}/boxes"), "Boxes2D:half_sizes"), 3, "{text}");
    }
    let raw: Vec<&String> = m
        .iter()
        .filter(|(_, (_, c))| c.iter().any(|c| c.starts_with("Image:") || c.starts_with("DepthImage:")))
        .map(|(k, _)| k)
        .collect();
    assert!(raw.is_empty(), "raw (unencoded) images logged at {raw:?}");
    assert_eq!(has(&m, "/world/cameras/a/parts", "SegmentationImage:buffer"), 3, "{text}");
    // Persons: track 1 in every frame with mesh and skeleton; track 2 logged once, then cleared.
    assert_eq!(has(&m, "/world/persons/1/mesh", "Mesh3D:vertex_positions"), 3, "{text}");
    assert_eq!(has(&m, "/world/persons/1/skeleton", "LineStrips3D:strips"), 3, "{text}");
    assert_eq!(has(&m, "/world/persons/1/box", "Boxes3D:labels"), 3, "{text}");
    assert_eq!(has(&m, "/world/persons/2/cloud", "Points3D:positions"), 1, "{text}");
    assert_eq!(has(&m, "/world/persons/2", "Clear:is_recursive"), 1, "{text}");
    assert_eq!(has(&m, "/world/debug/2", "Clear:is_recursive"), 1, "{text}");
    assert_eq!(has(&m, "/world/persons/1", "Clear:is_recursive"), 0, "{text}");
    assert_eq!(has(&m, "/world/debug/1/centroids", "Points3D:labels"), 3, "{text}");
    // Subdued background and time series, notes as a text log.
    assert_eq!(has(&m, "/world/scene/background", "Points3D:positions"), 3, "{text}");
    for s in ["/metrics/persons", "/metrics/time/parse_ms", "/metrics/fit/residual_mm"] {
        assert_eq!(has(&m, s, "Scalars:scalars"), 3, "{s}:\n{text}");
    }
    assert_eq!(has(&m, "/notes", "TextLog:text"), 3, "{text}");
    // The blueprint: active, with views, and the clutter hidden in the 3D view.
    assert!(
        text.contains("BlueprintActivationCommand") && text.contains("make_active: true"),
        "{text}"
    );
    let views = m
        .iter()
        .filter(|(k, (_, c))| k.starts_with("/view/") && c.contains("ViewBlueprint:class_identifier"))
        .count();
    // 3D + 2 colour + 2 depth + 3 plots + text log.
    assert_eq!(views, 9, "{text}");
    assert!(
        m.iter()
            .any(|(k, (_, c))| k.ends_with("/overrides/world/debug/visualizers") && c.contains("EntityBehavior:visible")),
        "{text}"
    );
    let verbose = print(&rrd, true);
    for i in 0..3 {
        assert!(verbose.contains(&format!("[frame {i}]")), "note of frame {i} missing");
    }
}

/// A free loopback port (bound and released; the test binds it again right away).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn served_stream_reaches_a_viewer_that_joins_mid_run() {
    let dir = tempfile::tempdir().unwrap();
    let client_rrd = dir.path().join("client.rrd");
    let d = data();
    let port = free_port();
    let viz = Viz::new(
        "bodyfuse_test",
        &[VizSink::Serve {
            bind: format!("127.0.0.1:{port}"),
        }],
    )
    .unwrap();
    let url = viz.serve_url().unwrap();
    assert_eq!(url, format!("rerun+http://127.0.0.1:{port}/proxy"));
    // A second server on the same port is a sink error, not a silent failure.
    assert!(matches!(
        Viz::new(
            "bodyfuse_test",
            &[VizSink::Serve {
                bind: format!("127.0.0.1:{port}")
            }]
        ),
        Err(VizError::Sink { .. })
    ));
    viz.log_setup(&rig(), [0.0, -1.0, 0.0]).unwrap();
    for i in 0..3 {
        viz.log_frame(&frame(&d, i)).unwrap();
    }
    viz.flush().unwrap();
    // The rerun CLI as the late viewer: it connects to the server and saves what it receives.
    let cli_port = free_port().to_string();
    let mut client = Command::new(rerun_cli())
        .args([url.as_str(), "--save", client_rrd.to_str().unwrap(), "--port", &cli_port])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    for i in 3..6 {
        viz.log_frame(&frame(&d, i)).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    viz.flush().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    // Ctrl-C makes the CLI finish the file and exit.
    Command::new("kill").args(["-INT", &client.id().to_string()]).status().unwrap();
    let t0 = Instant::now();
    while client.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    if client.try_wait().unwrap().is_none() {
        client.kill().ok();
        client.wait().ok();
    }
    viz.close().unwrap();
    let text = print(&client_rrd, false);
    let m = entities(&text);
    assert!(
        has(&m, "/world/cameras/a", "Pinhole:image_from_camera") > 0,
        "static set-up missing:\n{text}"
    );
    assert!(has(&m, "/world", "ViewCoordinates:xyz") > 0, "{text}");
    assert!(text.contains("BlueprintActivationCommand"), "blueprint missing:\n{text}");
    let verbose = print(&client_rrd, true);
    for i in 3..6 {
        assert!(
            verbose.contains(&format!("[frame {i}]")),
            "frame {i} logged after the client joined is missing"
        );
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    assert!(matches!(nearest_up_axis([0.0, 0.0, 0.0]), Err(VizError::BadUpAxis { .. })));
    assert!(matches!(nearest_up_axis([f64::NAN, 0.0, 1.0]), Err(VizError::BadUpAxis { .. })));
    assert_eq!(nearest_up_axis([0.05, -0.99, 0.1]).unwrap(), (1, false));
    assert_eq!(nearest_up_axis([0.0, 0.0, 1.0]).unwrap(), (2, true));
    assert_eq!(nearest_up_axis([-0.8, 0.1, 0.3]).unwrap(), (0, false));
    let d0 = data();
    let dir0 = tempfile::tempdir().unwrap();
    let v = Viz::to_file("bodyfuse_test", &dir0.path().join("up.rrd")).unwrap();
    assert!(matches!(v.log_setup(&rig(), [0.0, 0.0, 0.0]), Err(VizError::BadUpAxis { .. })));
    v.log_frame(&frame(&d0, 0)).unwrap();
    v.close().unwrap();
    assert!(matches!(
        Viz::new(
            "bodyfuse_test",
            &[VizSink::Serve {
                bind: "not an address".into()
            }]
        ),
        Err(VizError::Sink { .. })
    ));
    let d = data();
    let disabled = Viz::new("bodyfuse_test", &[VizSink::Disabled]).unwrap();
    assert!(disabled.serve_url().is_none());
    disabled.log_setup(&rig(), [0.0, -1.0, 0.0]).unwrap();
    disabled.log_frame(&frame(&d, 0)).unwrap();
    disabled.close().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let viz = Viz::to_file("bodyfuse_test", &dir.path().join("bad.rrd")).unwrap();
    let bad_faces = [[0u32, 1, 9]];
    let mut f = frame(&d, 0);
    f.persons[0].mesh = Some(VizMesh {
        vertices: &d.vertices,
        faces: &bad_faces,
        vertex_parts: &[],
    });
    assert!(matches!(viz.log_frame(&f), Err(VizError::BadMesh { index: 9, .. })));
    let mut f = frame(&d, 0);
    f.persons[0].skeleton = Some(VizSkeleton {
        joints: vec![Point3::origin()],
        parents: vec![Some(3)],
    });
    assert!(matches!(viz.log_frame(&f), Err(VizError::BadSkeleton { parent: 3, .. })));
    let mut tiny = d.colour.clone();
    tiny.data.truncate(10);
    let mut f = frame(&d, 0);
    f.views[0].color = Some(&tiny);
    assert!(matches!(viz.log_frame(&f), Err(VizError::Encode { .. })));
    viz.close().unwrap();
    assert_ne!(person_colour(1u32), person_colour(2u32));
    assert_eq!(person_colour(NO_PERSON), [128, 128, 128]);
    assert_eq!(camera_entity("a"), "world/cameras/a");
    assert_eq!(depth_camera_entity("a"), "world/cameras/a_depth");
}

#[test]
fn colour_is_jpeg_and_depth_is_lossless_png() {
    use bodyfuse::viz::encode;
    // A full-HD frame with texture (gradients and a deterministic pattern), 6 MiB raw.
    let (w, h) = (1920u32, 1080u32);
    let mut img: RgbImage = Image::new(w, h, 3);
    for v in 0..h {
        for u in 0..w {
            let n = ((u * 7919 + v * 104729) % 31) as u8;
            img.pixel_mut(u, v)
                .copy_from_slice(&[(u / 8) as u8 ^ n, (v / 5) as u8, ((u + v) / 12) as u8]);
        }
    }
    let t0 = Instant::now();
    let jpeg = encode::jpeg(&img, encode::JPEG_QUALITY).unwrap();
    let jpeg_ms = t0.elapsed().as_secs_f64() * 1e3;
    let raw = img.data.len();
    println!("full-HD JPEG: {} KiB of {} KiB raw, {jpeg_ms:.1} ms", jpeg.len() / 1024, raw / 1024);
    assert!(jpeg.len() * 5 < raw, "JPEG {} bytes for {raw} raw bytes", jpeg.len());
    let back = bodyfuse::cv::decode_rgb(&jpeg).unwrap();
    assert_eq!((back.width, back.height), (w, h));
    let mae = back
        .data
        .iter()
        .zip(&img.data)
        .map(|(a, b)| (*a as i32 - *b as i32).abs() as f64)
        .sum::<f64>()
        / raw as f64;
    assert!(mae < 8.0, "JPEG mean abs error {mae:.2}");

    let mut depth: DepthImage = Image::new(640, 576, 1);
    for (i, d) in depth.data.iter_mut().enumerate() {
        *d = if i % 97 == 0 {
            0
        } else {
            500 + (i % 640) as u16 * 7 + (i / 640) as u16
        };
    }
    let png = encode::png16(&depth).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("d.png");
    std::fs::write(&p, &png).unwrap();
    let back = bodyfuse::cv::read_depth(&p).unwrap();
    assert_eq!(back.data, depth.data, "16-bit PNG depth is lossless");
    assert!(png.len() < depth.data.len() * 2);
}
