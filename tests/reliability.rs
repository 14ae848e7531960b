//! Reliability under hostile input (issue 19, the readers): every case the issue found is a
//! regression test here, and `fuzz_harness` runs mutated seed files through every reader of
//! untrusted bytes (a short fixed-seed run here; `BODYFUSE_FUZZ_CASES=100000` for a long one).
//!
//! A counting allocator measures what each reader allocates on the calling thread, so the tests
//! can assert that a refused input cost little memory, not only that it was refused.

mod fuzz_harness;

use bodyfuse::body::npz::archive::parse_npy_header;
use bodyfuse::body::npz::CheckedNpz;
use bodyfuse::body::BodyModel;
use bodyfuse::calib::{CalibError, Rig};
use bodyfuse::cloud::{LabelledCloud, PlyError};
use bodyfuse::cv::{self, ImageError};
use bodyfuse::limits::{plain_name_problem, yaml_nesting_depth, Limits};
use bodyfuse::recording::{Recording, RecordingError, RecordingInfo};
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[path = "common/alloc_meter.rs"]
pub mod alloc_meter;

#[global_allocator]
static METER: alloc_meter::Meter = alloc_meter::Meter;

const MIB: usize = 1 << 20;

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(rel)
}

/// Runs `f`, asserting it took under `max` wall time; returns its result.
fn timed<T>(max: Duration, what: &str, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    let dt = t.elapsed();
    assert!(dt < max, "{what}: took {dt:?}, bound {max:?}");
    out
}

// ---------------------------------------------------------------------------------------------
// Building hostile archives by hand (exact bytes, no numpy here)
// ---------------------------------------------------------------------------------------------

pub mod zipw {
    //! A minimal zip writer for test archives: stored entries, or deflate entries made of stored
    //! deflate blocks, with any declared sizes.

    pub fn crc32(data: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in data {
            crc ^= b as u32;
            for _ in 0..8 {
                crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
            }
        }
        !crc
    }

    /// Raw deflate of `data` as stored blocks (valid DEFLATE, no compression).
    pub fn deflate_stored(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let chunks: Vec<&[u8]> = if data.is_empty() {
            vec![&[][..]]
        } else {
            data.chunks(65_535).collect()
        };
        for (k, c) in chunks.iter().enumerate() {
            out.push(if k + 1 == chunks.len() { 1 } else { 0 });
            let len = c.len() as u16;
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(&(!len).to_le_bytes());
            out.extend_from_slice(c);
        }
        out
    }

    pub struct ZipEntry {
        pub name: String,
        /// 0 stored, 8 deflate.
        pub method: u16,
        /// The bytes as stored in the archive (compressed for method 8).
        pub raw: Vec<u8>,
        pub declared_uncompressed: u32,
        pub crc: u32,
    }

    impl ZipEntry {
        pub fn stored(name: &str, data: &[u8]) -> ZipEntry {
            ZipEntry {
                name: name.into(),
                method: 0,
                raw: data.to_vec(),
                declared_uncompressed: data.len() as u32,
                crc: crc32(data),
            }
        }
        pub fn deflated(name: &str, data: &[u8]) -> ZipEntry {
            ZipEntry {
                name: name.into(),
                method: 8,
                raw: deflate_stored(data),
                declared_uncompressed: data.len() as u32,
                crc: crc32(data),
            }
        }
    }

    pub fn zip(entries: &[ZipEntry]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut central = Vec::new();
        for e in entries {
            let offset = out.len() as u32;
            let name = e.name.as_bytes();
            let mut h = Vec::new();
            h.extend_from_slice(&[0x50, 0x4b, 0x03, 0x04, 20, 0, 0, 0]);
            h.extend_from_slice(&e.method.to_le_bytes());
            h.extend_from_slice(&[0, 0, 0x21, 0]);
            h.extend_from_slice(&e.crc.to_le_bytes());
            h.extend_from_slice(&(e.raw.len() as u32).to_le_bytes());
            h.extend_from_slice(&e.declared_uncompressed.to_le_bytes());
            h.extend_from_slice(&(name.len() as u16).to_le_bytes());
            h.extend_from_slice(&0u16.to_le_bytes());
            out.extend_from_slice(&h);
            out.extend_from_slice(name);
            out.extend_from_slice(&e.raw);
            let mut c = Vec::new();
            c.extend_from_slice(&[0x50, 0x4b, 0x01, 0x02, 20, 0, 20, 0, 0, 0]);
            c.extend_from_slice(&e.method.to_le_bytes());
            c.extend_from_slice(&[0, 0, 0x21, 0]);
            c.extend_from_slice(&e.crc.to_le_bytes());
            c.extend_from_slice(&(e.raw.len() as u32).to_le_bytes());
            c.extend_from_slice(&e.declared_uncompressed.to_le_bytes());
            c.extend_from_slice(&(name.len() as u16).to_le_bytes());
            c.extend_from_slice(&[0; 12]);
            c.extend_from_slice(&offset.to_le_bytes());
            c.extend_from_slice(name);
            central.extend_from_slice(&c);
        }
        let cd_offset = out.len() as u32;
        out.extend_from_slice(&central);
        out.extend_from_slice(&[0x50, 0x4b, 0x05, 0x06, 0, 0, 0, 0]);
        out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
        out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
        out.extend_from_slice(&(central.len() as u32).to_le_bytes());
        out.extend_from_slice(&cd_offset.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out
    }

    /// An npy v1 file with the given header dict text and data bytes.
    pub fn npy(dict: &str, data: &[u8]) -> Vec<u8> {
        let mut h = dict.to_string();
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(data);
        out
    }

    pub fn f8_npy(shape: &str, values: &[f64]) -> Vec<u8> {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        npy(&format!("{{'descr': '<f8', 'fortran_order': False, 'shape': {shape}, }}"), &bytes)
    }
}

use zipw::{f8_npy, npy, zip, ZipEntry};

// ---------------------------------------------------------------------------------------------
// PLY
// ---------------------------------------------------------------------------------------------

fn ply_header(count: &str, ascii: bool) -> String {
    format!(
        "ply\nformat {} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        if ascii { "ascii" } else { "binary_little_endian" }
    )
}

fn read_ply_bytes(bytes: &[u8]) -> Result<LabelledCloud, PlyError> {
    LabelledCloud::read_ply_from(Cursor::new(bytes), bytes.len() as u64, Path::new("x.ply"), &Limits::default())
}

#[test]
fn ply_vertex_counts_are_bounded_by_the_file() {
    for (count, ascii) in [
        ("10000000000", false),
        ("18446744073709551615", false),
        ("10000000000", true),
        ("4", false),
    ] {
        let mut bytes = ply_header(count, ascii).into_bytes();
        bytes.extend_from_slice(&[0u8; 36]); // three binary vertices
        let (r, peak) = alloc_meter::peak_of(|| read_ply_bytes(&bytes));
        match r {
            Err(PlyError::Format { message, .. }) => assert!(message.contains("vertices"), "{count}: {message}"),
            other => panic!("{count}: {other:?}"),
        }
        assert!(peak < MIB, "{count}: {peak} bytes");
    }
    // u64 overflow in the header is a bad count, not a panic.
    let bytes = ply_header("18446744073709551616", false).into_bytes();
    assert!(matches!(read_ply_bytes(&bytes), Err(PlyError::Format { .. })));
    // The count the file holds is read.
    let mut bytes = ply_header("3", false).into_bytes();
    bytes.extend_from_slice(&[0u8; 36]);
    assert_eq!(read_ply_bytes(&bytes).unwrap().len(), 3);
    // A header line without end (no newline in 1 MB) is refused after 64 KiB.
    let mut bytes = b"ply\nformat ascii 1.0\ncomment ".to_vec();
    bytes.extend(std::iter::repeat_n(b'a', MIB));
    match read_ply_bytes(&bytes) {
        Err(PlyError::Format { message, .. }) => assert!(message.contains("header is longer"), "{message}"),
        other => panic!("{other:?}"),
    }
}

// ---------------------------------------------------------------------------------------------
// npz / npy
// ---------------------------------------------------------------------------------------------

fn model_from(bytes: Vec<u8>) -> Result<BodyModel, String> {
    BodyModel::from_npz_reader(Cursor::new(bytes)).map_err(|e| e.to_string())
}

#[test]
fn npz_shapes_and_string_widths_are_checked_against_the_entry_size() {
    // v_template claims (10^11, 3) (over the limit), or (10^6, 3) (within it), but holds 9 values.
    for (shape, why) in [("(100000000000, 3)", "more elements"), ("(1000000, 3)", "holds 200 bytes")] {
        let v = f8_npy(shape, &[0.0; 9]);
        let (r, peak) = alloc_meter::peak_of(|| model_from(zip(&[ZipEntry::deflated("v_template.npy", &v)])));
        let e = r.unwrap_err();
        assert!(e.contains("v_template") && e.contains(why), "{e}");
        assert!(peak < MIB, "{peak} bytes");
    }

    // A string array 10^10 characters wide.
    let names = npy("{'descr': '<U10000000000', 'fortran_order': False, 'shape': (24,), }", &[0u8; 64]);
    let mut z = CheckedNpz::new(
        Cursor::new(zip(&[ZipEntry::deflated("joint_names.npy", &names)])),
        &Limits::default(),
    )
    .unwrap();
    let (r, peak) = alloc_meter::peak_of(|| z.read_strings("joint_names"));
    let e = r.unwrap_err();
    assert!(e.contains("wider than"), "{e}");
    assert!(peak < MIB, "{peak} bytes");
}

#[test]
fn npz_bombs_are_refused_before_they_are_read() {
    // Declared 4 GB decompressed: refused from the directory, nothing inflated.
    let v = f8_npy("(4, 3)", &[0.0; 12]);
    let mut e = ZipEntry::deflated("v_template.npy", &v);
    e.declared_uncompressed = 4_000_000_000;
    let (r, peak) = alloc_meter::peak_of(|| model_from(zip(&[e])));
    let msg = r.unwrap_err();
    assert!(msg.contains("v_template") && msg.contains("over the limit"), "{msg}");
    assert!(peak < MIB, "{peak} bytes");

    // Declared (and its header) 12 values, but the stream goes on for 32 MB more: the decoder
    // stops one byte past the declared end.
    let mut data = f8_npy("(4, 3)", &[0.5; 12]);
    let declared = data.len() as u32;
    data.extend(std::iter::repeat_n(0u8, 32 * MIB));
    let mut e = ZipEntry::deflated("v_template.npy", &data);
    e.declared_uncompressed = declared;
    let bytes = zip(&[e]);
    let (r, peak) = alloc_meter::peak_of(|| model_from(bytes));
    let msg = r.unwrap_err();
    assert!(msg.contains("v_template") && msg.contains("more than it declares"), "{msg}");
    assert!(peak < 4 * MIB, "{peak} bytes");

    // A stored entry whose sizes disagree.
    let mut e = ZipEntry::stored("v_template.npy", &f8_npy("(4, 3)", &[0.0; 12]));
    e.declared_uncompressed += 1000;
    assert!(model_from(zip(&[e])).unwrap_err().contains("stored entry"));
}

#[test]
fn npy_headers_with_nested_brackets_are_refused_in_linear_time() {
    let limits = Limits::default();
    for depth in [20usize, 2000] {
        let descr = format!("{}('a', '<f8'){}", "[".repeat(depth), "]".repeat(depth));
        let bytes = npy(&format!("{{'descr': {descr}, 'fortran_order': False, 'shape': (1,), }}"), &[0u8; 8]);
        let r = timed(Duration::from_millis(50), "nested descr", || parse_npy_header(&bytes, &limits));
        assert!(r.unwrap_err().contains("structured"), "depth {depth}");
        // Through a whole archive (as a recording's ground truth would be read).
        let z = zip(&[ZipEntry::deflated("vertices_0.npy", &bytes)]);
        let mut npz = timed(Duration::from_millis(200), "nested descr npz", || {
            CheckedNpz::new(Cursor::new(z), &limits).unwrap()
        });
        assert!(npz.read_f64("vertices_0").is_err());
    }
}

#[test]
fn checked_npz_reads_real_archives_like_numpy() {
    // The shipped test models (numpy-written, deflate) load through the checked path.
    let m = BodyModel::load_npz(&data("body/with_pickled_keys.npz")).unwrap();
    assert_eq!(m.num_joints(), 55);
    let mut z = CheckedNpz::new(
        std::io::BufReader::new(std::fs::File::open(data("body/golden_outputs.npz")).unwrap()),
        &Limits::default(),
    )
    .unwrap();
    let v = z.read_f64("vertices_0").unwrap();
    assert_eq!(v.shape()[1], 3);
    // Every dtype the decoders take, stored and deflated, gives the same numbers.
    for (descr, bytes) in [
        ("<f4", [1.5f32, -2.0].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()),
        (">f8", [1.5f64, -2.0].iter().flat_map(|v| v.to_be_bytes()).collect()),
        ("<i2", [1i16, -2].iter().flat_map(|v| v.to_le_bytes()).collect()),
        ("|u1", vec![1u8, 254]),
        ("<u8", [1u64, u64::MAX].iter().flat_map(|v| v.to_le_bytes()).collect()),
    ] {
        let a = npy(&format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': (2,), }}"), &bytes);
        for entry in [ZipEntry::stored("a.npy", &a), ZipEntry::deflated("a.npy", &a)] {
            let mut z = CheckedNpz::new(Cursor::new(zip(&[entry])), &Limits::default()).unwrap();
            let f = z.read_f64("a").unwrap();
            let i = z.read_i64("a");
            match descr {
                "<f4" | ">f8" => assert_eq!(f.as_slice().unwrap(), &[1.5, -2.0], "{descr}"),
                "<i2" => assert_eq!(i.unwrap().as_slice().unwrap(), &[1, -2]),
                "|u1" => assert_eq!(i.unwrap().as_slice().unwrap(), &[1, 254]),
                _ => assert_eq!(i.unwrap().as_slice().unwrap(), &[1, -1]),
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Rig YAML
// ---------------------------------------------------------------------------------------------

pub const RIG: &str = "world_frame: test\ncameras:\n  - id: cam0\n    color: { width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5 }\n    depth:\n      intrinsics: { width: 512, height: 424, fx: 365.0, fy: 365.0, cx: 255.5, cy: 211.5 }\n      color_from_depth: { rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation: [0.052, 0, 0] }\n    depth_units_per_m: 1000.0\n    world_from_camera:\n      rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n      translation: [0.0, 0.0, 0.0]\n";

fn rig_err(text: &str) -> (String, String, String) {
    match Rig::from_yaml_str(text, Path::new("rig.yaml")) {
        Err(CalibError::Invalid {
            camera, field, message, ..
        }) => (camera, field, message),
        other => panic!("expected a field error, got {other:?}"),
    }
}

#[test]
fn rig_sizes_and_absurd_values_are_refused_naming_camera_and_field() {
    Rig::from_yaml_str(RIG, Path::new("rig.yaml")).unwrap();
    let cases = [
        ("height: 424", "height: 4000000000", "depth.intrinsics.height"),
        ("width: 640", "width: 20000", "color.width"),
        ("fx: 525.0", "fx: 1.0e308", "color.fx"),
        (
            "translation: [0.0, 0.0, 0.0]",
            "translation: [1.0e308, 0.0, 0.0]",
            "world_from_camera.translation",
        ),
        (
            "translation: [0.0, 0.0, 0.0]",
            "translation: [0.0, 2000.0, 0.0]",
            "world_from_camera.translation",
        ),
        (
            "translation: [0.052, 0, 0]",
            "translation: [0.052, 0, 1.0e300]",
            "depth.color_from_depth.translation",
        ),
        ("depth_units_per_m: 1000.0", "depth_units_per_m: 1.0e300", "depth_units_per_m"),
        ("depth_units_per_m: 1000.0", "depth_units_per_m: 0.001", "depth_units_per_m"),
        (
            "rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n      translation: [0.0",
            "rotation: [[1, 0, 0], [0, 1, 0], [0, 0, .nan]]\n      translation: [0.0",
            "world_from_camera.rotation",
        ),
    ];
    for (from, to, field) in cases {
        assert!(RIG.contains(from), "{from}");
        let (camera, f, message) = rig_err(&RIG.replacen(from, to, 1));
        assert_eq!((camera.as_str(), f.as_str()), ("cam0", field), "{to}: {message}");
    }
}

#[test]
fn camera_ids_are_plain_names() {
    for bad in ["../x", "a/b", "a\\b", "", ".", "..", ".hidden", "cam 0", "c\u{e9}", "a\tb"] {
        let text = RIG.replace("id: cam0", &format!("id: {}", serde_json::to_string(bad).unwrap()));
        let (_, field, message) = rig_err(&text);
        assert_eq!(field, "id", "{bad:?}: {message}");
    }
    for good in ["cam0", "kinect_01", "a-b.c", "50_01"] {
        let text = RIG.replace("id: cam0", &format!("id: \"{good}\""));
        assert_eq!(Rig::from_yaml_str(&text, Path::new("r")).unwrap().cameras[0].id, good);
    }
    assert!(plain_name_problem(&"a".repeat(129), 128).is_some());
}

#[test]
fn too_many_cameras_are_refused() {
    let cam = RIG.split_once("cameras:\n").unwrap().1;
    let mut text = String::from("cameras:\n");
    for k in 0..300 {
        text += &cam.replace("id: cam0", &format!("id: cam{k}"));
    }
    match Rig::from_yaml_str(&text, Path::new("rig.yaml")) {
        Err(CalibError::Format { message, .. }) => assert!(message.contains("300 cameras"), "{message}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn deeply_nested_yaml_is_refused_before_parsing() {
    // 200 KB of '[' (the issue's case took 58-84 s to refuse).
    let text = format!("cameras: {}", "[".repeat(200_000));
    let r = timed(Duration::from_millis(100), "nested rig", || {
        Rig::from_yaml_str(&text, Path::new("deep.yaml"))
    });
    match r {
        Err(CalibError::Parse { path, message }) => {
            assert_eq!(path, Path::new("deep.yaml"));
            assert!(message.contains("nested"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // The scan: real documents are shallow; brackets in quotes and comments do not count.
    assert!(yaml_nesting_depth(RIG) <= 8, "{}", yaml_nesting_depth(RIG));
    assert_eq!(yaml_nesting_depth("a: \"[[[[\" # [[[[\nb: '{{{'\n"), 1);
    assert_eq!(yaml_nesting_depth("a: x \"[[[["), 5);
    assert_eq!(yaml_nesting_depth("- - - - x\n"), 5);
    let info = RecordingInfo::from_yaml_str(&format!("note: {}", "{".repeat(100)), &Limits::default());
    assert!(info.unwrap_err().contains("nested"));
}

// ---------------------------------------------------------------------------------------------
// recording.yaml and frame counts
// ---------------------------------------------------------------------------------------------

fn write_recording(dir: &Path) {
    std::fs::write(dir.join("rig.yaml"), RIG).unwrap();
    let color = dir.join("cam0/color");
    std::fs::create_dir_all(&color).unwrap();
    let img = bodyfuse::image::Image::filled(4, 3, 3, 128u8);
    cv::write_rgb(&color.join("000000.png"), &img).unwrap();
}

#[test]
fn frame_counts_are_bounded() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path());
    assert_eq!(Recording::open(dir.path()).unwrap().num_frames(), 1);
    // A stray file without recording.yaml: refused naming the file.
    let stray = dir.path().join("cam0/color/999999999.jpg");
    std::fs::write(&stray, b"x").unwrap();
    match Recording::open(dir.path()) {
        Err(RecordingError::NotARecording { path, message }) => {
            assert_eq!(path, stray);
            assert!(message.contains("1000000000 frames"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // A caller that names its frames (e.g. `--frames`) may raise the limit.
    let raised = Limits {
        max_frames_without_info: 2_000_000_000,
        ..Limits::DEFAULT
    };
    assert_eq!(Recording::open_with(dir.path(), &raised).unwrap().num_frames(), 1_000_000_000);
    // recording.yaml lifts that limit up to max_frames...
    std::fs::write(dir.path().join("recording.yaml"), "frames: 2000000\n").unwrap();
    assert_eq!(Recording::open(dir.path()).unwrap().num_frames(), 2_000_000);
    // ...and no further.
    for frames in ["1000000000000", "1e12", "18446744073709551616", "-1"] {
        std::fs::write(dir.path().join("recording.yaml"), format!("frames: {frames}\n")).unwrap();
        match Recording::open(dir.path()) {
            Err(RecordingError::Info { path, .. }) => assert!(path.ends_with("recording.yaml")),
            other => panic!("{frames}: {other:?}"),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Parser spec
// ---------------------------------------------------------------------------------------------

#[test]
fn parser_spec_input_sizes_are_bounded() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let good = std::fs::read_to_string(root.join("models/bodypix.yaml")).unwrap();
    assert!(good.contains("long_side: 481"), "the shipped BodyPix spec changed");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bodypix.yaml");
    std::fs::write(&p, good.replace("long_side: 481", "long_side: 20001")).unwrap();
    match bodyfuse::parse::ParserSpec::load(&p) {
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains("input.size.long_side") && m.contains("20001"), "{m}");
        }
        Ok(_) => panic!("long_side 20001 accepted"),
    }
    std::fs::write(&p, good.replace("long_side: 481", "long_side: 2048")).unwrap();
    bodyfuse::parse::ParserSpec::load(&p).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Images
// ---------------------------------------------------------------------------------------------

/// A PNG whose IHDR says `w`×`h` (one empty IDAT): enough for the header check.
fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let chunk = |kind: &[u8], body: &[u8]| {
        let mut c = (body.len() as u32).to_be_bytes().to_vec();
        let mut kb = kind.to_vec();
        kb.extend_from_slice(body);
        c.extend_from_slice(&kb);
        c.extend_from_slice(&zipw::crc32(&kb).to_be_bytes());
        c
    };
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
    out.extend(chunk(b"IHDR", &ihdr));
    out.extend(chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]));
    out.extend(chunk(b"IEND", &[]));
    out
}

#[test]
fn image_bombs_are_refused_from_the_header() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bomb.png");
    std::fs::write(&p, png_claiming(20_000, 20_000)).unwrap();
    let (r, peak) = alloc_meter::peak_of(|| cv::read_rgb(&p));
    match r {
        Err(ImageError::TooLarge {
            width: 20_000,
            height: 20_000,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    assert!(peak < MIB, "{peak} bytes");
    assert!(matches!(cv::read_depth(&p), Err(ImageError::TooLarge { .. })));
    let h = cv::image_header(&png_claiming(640, 480)).unwrap();
    assert_eq!((h.width, h.height), (640, 480));
}

#[test]
fn truncated_images_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let jpg = std::fs::read(data("parse/pexels-fauxels-3184419.jpg")).unwrap();
    let h = cv::image_header(&jpg).unwrap();
    assert_eq!(h.format, cv::ImageFormat::Jpeg);
    let full = cv::read_rgb(&data("parse/pexels-fauxels-3184419.jpg")).unwrap();
    assert_eq!((full.width, full.height), (h.width, h.height));
    let half = dir.path().join("half.jpg");
    std::fs::write(&half, &jpg[..jpg.len() / 2]).unwrap();
    match cv::read_rgb(&half) {
        Err(ImageError::Truncated { path, format: "JPEG", .. }) => assert_eq!(path, half),
        other => panic!("{other:?}"),
    }
    // PNG: written by OpenCV, then cut.
    let png = dir.path().join("full.png");
    cv::write_depth(&png, &bodyfuse::image::Image::filled(64, 48, 1, 1234u16)).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(cv::read_depth(&png).unwrap().get(3, 3), 1234);
    let cut = dir.path().join("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() - 20]).unwrap();
    assert!(matches!(cv::read_depth(&cut), Err(ImageError::Truncated { format: "PNG", .. })));
    // In a recording, the truncated view is that camera's error for the frame.
    let rec = tempfile::tempdir().unwrap();
    write_recording(rec.path());
    std::fs::write(rec.path().join("cam0/color/000000.png"), &bytes[..bytes.len() - 20]).unwrap();
    let r = Recording::open(rec.path()).unwrap();
    let f = r.frame(0).unwrap();
    let problems = f.problems().join("\n");
    assert!(
        problems.contains("camera 'cam0', frame 0") && problems.contains("truncated"),
        "{problems}"
    );
}

/// Peak-memory probe for the report (run under `/usr/bin/time -v`): reads the image named by
/// `BODYFUSE_IMAGE_PROBE` through the adapter, or with `BODYFUSE_IMAGE_PROBE_RAW=1` straight
/// through OpenCV's `imread` (how images were read before the header check).
#[test]
#[ignore = "a measurement, run by hand"]
fn probe_image_memory() {
    use opencv::core::MatTraitConst;
    let Ok(p) = std::env::var("BODYFUSE_IMAGE_PROBE") else {
        return;
    };
    if std::env::var("BODYFUSE_IMAGE_PROBE_RAW").is_ok() {
        let m = opencv::imgcodecs::imread(&p, opencv::imgcodecs::IMREAD_COLOR).unwrap();
        eprintln!("raw imread: {}x{}", m.cols(), m.rows());
    } else {
        match cv::read_rgb(Path::new(&p)) {
            Ok(img) => eprintln!("read: {}x{}", img.width, img.height),
            Err(e) => eprintln!("refused: {e}"),
        }
    }
}

#[test]
fn yaml_alias_bombs_are_bounded() {
    // Nine levels of nine aliases (9^9 ≈ 387 M scalars once expanded) in every YAML reader.
    let mut bomb = String::from("a0: &a0 [x, x, x, x, x, x, x, x, x]\n");
    for k in 1..9 {
        let refs = vec![format!("*a{}", k - 1); 9].join(", ");
        bomb += &format!("a{k}: &a{k} [{refs}]\n");
    }
    let dir = tempfile::tempdir().unwrap();
    let poses = dir.path().join("camera_poses.yaml");
    std::fs::write(&poses, format!("{bomb}poses: *a8\n")).unwrap();
    let (r, peak) = alloc_meter::peak_of(|| {
        timed(Duration::from_secs(1), "openptrack alias bomb", || {
            bodyfuse::calib::import::import_openptrack(&poses, dir.path(), 1000.0)
        })
    });
    assert!(r.is_err());
    assert!(peak < 64 * MIB, "{peak} bytes");
    let rig = format!("{bomb}cameras: *a8\n");
    let (r, peak) = alloc_meter::peak_of(|| {
        timed(Duration::from_secs(1), "rig alias bomb", || {
            Rig::from_yaml_str(&rig, Path::new("r"))
        })
    });
    assert!(r.is_err());
    assert!(peak < 64 * MIB, "{peak} bytes");
    let (r, _) = alloc_meter::peak_of(|| RecordingInfo::from_yaml_str(&format!("{bomb}note: *a8\n"), &Limits::default()));
    assert!(r.is_err());
}

/// Peak-memory probe for the worst accepted PLY (`BODYFUSE_PLY_PROBE`) and npz
/// (`BODYFUSE_NPZ_PROBE`, every entry read as f64); run under `/usr/bin/time -v`.
#[test]
#[ignore = "a measurement, run by hand"]
fn probe_reader_memory() {
    if let Ok(p) = std::env::var("BODYFUSE_PLY_PROBE") {
        match LabelledCloud::read_ply(Path::new(&p)) {
            Ok(c) => eprintln!("ply: {} points", c.len()),
            Err(e) => eprintln!("ply refused: {e}"),
        }
    }
    if let Ok(p) = std::env::var("BODYFUSE_NPZ_PROBE") {
        let f = std::io::BufReader::new(std::fs::File::open(&p).unwrap());
        let mut z = CheckedNpz::new(f, &Limits::default()).unwrap();
        for name in z.names() {
            match z.read_f64(&name) {
                Ok(a) => eprintln!("npz {name}: {:?}", a.shape()),
                Err(e) => eprintln!("npz {name} refused: {e}"),
            }
        }
    }
}

#[test]
fn shipped_files_pass_the_limits() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for rel in [
        "examples/sample/rig.yaml",
        "examples/sample/recording.yaml",
        "examples/sample/sim.yaml",
        "examples/sim.yaml",
        "examples/run.yaml",
        "examples/fit.yaml",
        "models/bodypix.yaml",
        "models/yolox_nano.yaml",
        "models/lip.yaml",
        "models/atr.yaml",
        "models/schp_pascal.yaml",
        "calib/examples/openptrack/camera_poses.yaml",
        "calib/example_rig.yaml",
    ] {
        let text = std::fs::read_to_string(root.join(rel)).unwrap();
        let depth = yaml_nesting_depth(&text);
        assert!(depth <= 16, "{rel}: depth {depth}");
    }
    for rig in ["examples/sample/rig.yaml", "calib/example_rig.yaml"] {
        Rig::load(&root.join(rig)).unwrap_or_else(|e| panic!("{rig}: {e}"));
    }
    Recording::open(&root.join("examples/sample")).unwrap();
}
