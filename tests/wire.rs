//! The view-result wire format (`bodyfuse::wire`, issue 16): round trips of realistic and real
//! views, and hostile payloads — every truncation, inflated size fields (refused without
//! allocating what they claim, measured by a counting allocator), wrong magic and version, bad
//! values, and a fixed-seed fuzz run over bit flips, byte writes, splices and inflations.
//!
//! `cargo test --release --test wire -- --nocapture` prints the encoded size of the sample
//! recording's views; `-- --ignored --nocapture` also times encoding and decoding.

use bodyfuse::cloud::{LabelledPoint, SoftLabel, SoftPoint, NO_PERSON};
use bodyfuse::fuse::{PartCentre, PersonBox3, ViewBoxResult, ViewBoxes, ViewNote};
use bodyfuse::geom::Point3;
use bodyfuse::parse::{InstanceBoxDetector, MaskParser, PersonBox};
use bodyfuse::pipeline::{run_cameras, CameraNote, CameraTimes, Pipeline, PipelineConfig, RecordingSource, TruthInputs, ViewResult};
use bodyfuse::recording::Recording;
use bodyfuse::wire::{
    check_against_rig, decode_view, encode_view, try_encode_view, DecodeLimits, WireError, POINT_BYTES, SOFT_POINT_BYTES, VERSION,
    VERSION_WITHOUT_SOFT,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use std::path::Path;
use std::time::{Duration, Instant};

#[path = "common/alloc_meter.rs"]
pub mod alloc_meter;

#[global_allocator]
static METER: alloc_meter::Meter = alloc_meter::Meter;

use alloc_meter::peak_of;

/// Limits that bound nothing, so that only the payload-length checks can refuse a claim.
const UNLIMITED: DecodeLimits = DecodeLimits {
    max_message_bytes: usize::MAX,
    max_points: usize::MAX,
    max_detections: usize::MAX,
    max_boxes: usize::MAX,
    max_centres_per_box: usize::MAX,
    max_notes: usize::MAX,
    max_string_bytes: usize::MAX,
};

/// A small deterministic generator (an LCG): realistic-looking values without a dependency.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    /// Uniform in [lo, hi).
    fn f(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() as f64 / (1u64 << 31) as f64)
    }
}

/// Every kind of camera note, with non-ASCII text in one of them.
fn all_notes() -> Vec<CameraNote> {
    vec![
        CameraNote::Source {
            message: "masks/000003.png: missing".into(),
        },
        CameraNote::NoColour {
            message: "color/000003.jpg: truncated JPEG".into(),
        },
        CameraNote::NoDepth {
            message: "the source gave none".into(),
        },
        CameraNote::Parser {
            parser: "bodypix".into(),
            message: "labels are 640x480, the colour camera is 1280x720".into(),
        },
        CameraNote::Detector {
            detector: "gt".into(),
            message: "no instance masks".into(),
        },
        CameraNote::BackProjection {
            message: "depth 320x240 ≠ rig 640x480".into(),
        },
        CameraNote::NoValidDepth,
        CameraNote::Boxes {
            message: "3 part regions in no detection box".into(),
        },
        CameraNote::Fusion { message: String::new() },
    ]
}

/// A view like a camera stage makes: `n` points on two persons and the background, their depth
/// pixels (row-major), two detections, Algorithm 1's boxes with part centres, and notes.
fn view(n: usize, camera_index: usize, timestamp_s: Option<f64>, seed: u64) -> ViewResult {
    let mut g = Lcg(seed);
    let cam = camera_index as u8;
    let points: Vec<LabelledPoint> = (0..n)
        .map(|i| {
            let person = match i % 5 {
                0 => 0,
                1 => 1,
                _ => NO_PERSON,
            };
            LabelledPoint {
                p_world: [g.f(-2.0, 2.0) as f32, g.f(-1.0, 1.0) as f32, g.f(0.5, 5.0) as f32],
                rgb: [g.next() as u8, g.next() as u8, g.next() as u8],
                part: if person == NO_PERSON { 0 } else { 1 + (i % 14) as u8 },
                person,
                camera: cam,
            }
        })
        .collect();
    let mut px = 0u32;
    let depth_pixels = (0..n)
        .map(|_| {
            px += 1 + g.next() % 4;
            px
        })
        .collect();
    let detections = vec![
        PersonBox {
            box_px: [102.5, 40.0, 230.25, 470.0],
            score: 0.97,
        },
        PersonBox {
            box_px: [400.0, 52.0, 511.0, 479.0],
            score: 0.41,
        },
    ];
    let make_box = |g: &mut Lcg, detection: usize, centres: usize| {
        let centres: Vec<PartCentre> = (0..centres)
            .map(|k| PartCentre {
                part: 1 + (k % 14) as u8,
                p_world: Point3::new(g.f(-1.0, 1.0), g.f(-1.0, 1.0), g.f(2.0, 4.0)),
                pixel: [g.f(0.0, 640.0), g.f(0.0, 480.0)],
                detection,
                camera_index: cam,
            })
            .collect();
        PersonBox3 {
            p_min: Point3::new(-0.4, -0.9, 2.1),
            p_max: Point3::new(0.35, 0.85, 2.6),
            p_mean: Point3::new(-0.025, -0.025, 2.35),
            centres,
            cameras: vec![cam],
        }
    };
    let boxes = ViewBoxResult {
        boxes: ViewBoxes {
            camera_index: cam,
            boxes: vec![make_box(&mut g, 0, 14), make_box(&mut g, 1, 9)],
            contours: 27,
            without_detection: 3,
            without_depth: 1,
            outliers: 0,
        },
        notes: vec![
            ViewNote {
                camera_index: cam,
                message: "3 part regions in no detection box".into(),
            },
            ViewNote {
                camera_index: cam,
                message: "détection 1: no depth around its head".into(),
            },
        ],
    };
    ViewResult {
        camera_index,
        camera_id: format!("cam{camera_index}"),
        frame: 1234,
        frame_index: 1236,
        timestamp_s,
        points,
        depth_pixels,
        soft: Vec::new(),
        detections,
        boxes: Some(boxes),
        times: CameraTimes {
            parse_ms: 4.25,
            backproject_ms: 1.5,
            boxes_ms: 0.75,
            total_ms: 6.875,
        },
        notes: all_notes(),
    }
}

fn round_trip(v: &ViewResult) -> Vec<u8> {
    let b = encode_view(v);
    let back = decode_view(&b, &DecodeLimits::default()).unwrap_or_else(|e| panic!("decode: {e}"));
    assert_eq!(&back, v);
    // Canonical: re-encoding the decoded view gives the same bytes.
    assert_eq!(encode_view(&back), b);
    b
}

/// `v` with a soft label per point (varied bytes, part ids in range).
fn with_soft(mut v: ViewResult, seed: u64) -> ViewResult {
    let mut g = Lcg(seed);
    v.soft = (0..v.points.len())
        .map(|_| SoftPoint {
            label: SoftLabel {
                parts: [1 + (g.next() % 14) as u8, (g.next() % 15) as u8, 0],
                probs_u8: [g.next() as u8, g.next() as u8, 0],
                person_u8: g.next() as u8,
            },
            cos_view_u8: g.next() as u8,
            edge_distance_px: g.next() as u8,
        })
        .collect();
    v
}

#[test]
fn soft_labels_travel_as_version_2_and_views_without_them_stay_version_1() {
    let plain = view(500, 1, Some(2.5), 5);
    let b1 = round_trip(&plain);
    assert_eq!(u16::from_le_bytes([b1[4], b1[5]]), VERSION_WITHOUT_SOFT);
    let soft = with_soft(plain.clone(), 9);
    let b2 = round_trip(&soft);
    assert_eq!(u16::from_le_bytes([b2[4], b2[5]]), VERSION);
    assert_eq!(b2.len(), b1.len() + SOFT_POINT_BYTES * soft.points.len());
    // The flag and the version go together.
    let flags = |b: &[u8]| u16::from_le_bytes([b[6], b[7]]);
    let mut v1_with_flag = b1.clone();
    v1_with_flag[6..8].copy_from_slice(&(flags(&b1) | 1 << 4).to_le_bytes());
    assert!(matches!(
        decode_view(&v1_with_flag, &DecodeLimits::default()),
        Err(WireError::BadValue { .. })
    ));
    let mut v2_without_flag = b2.clone();
    v2_without_flag[6..8].copy_from_slice(&(flags(&b2) & !(1 << 4)).to_le_bytes());
    assert!(matches!(
        decode_view(&v2_without_flag, &DecodeLimits::default()),
        Err(WireError::BadValue { .. })
    ));
    // A soft part id out of range is refused; so is a soft list of the wrong length.
    let mut bad = soft.clone();
    bad.soft[3].label.parts[1] = 15;
    let e = decode_view(&encode_view(&bad), &DecodeLimits::default()).unwrap_err();
    assert!(matches!(&e, WireError::BadValue { field, .. } if field == "soft.parts[3]"), "{e}");
    let mut short = soft;
    short.soft.pop();
    assert!(matches!(try_encode_view(&short), Err(WireError::SoftLength { .. })));
}

#[test]
fn realistic_views_round_trip() {
    for (ts, boxes) in [
        (Some(1_734_000_123.456_789), true),
        (None, true),
        (Some(0.0), false),
        (Some(-0.0), true),
    ] {
        let mut v = view(50_000, 2, ts, 7);
        if !boxes {
            v.boxes = None;
        }
        let b = round_trip(&v);
        // Per point: 19 bytes less the camera column sent once, and 4 per depth pixel.
        let fixed = b.len() - v.points.len() * (POINT_BYTES - 1 + 4);
        assert!(fixed < 2_500, "{fixed} bytes besides the points");
    }
    // Edge values survive: empty view, no-person points, extremes of every integer.
    round_trip(&ViewResult::default());
    let mut v = view(3, 255, Some(f64::MAX), 1);
    v.frame = usize::MAX;
    v.frame_index = 0;
    v.points[0].person = u16::MAX;
    v.points[1].rgb = [255, 0, 255];
    v.points[2].p_world = [f32::MIN_POSITIVE, -0.0, f32::MAX];
    v.depth_pixels.push(u32::MAX);
    if let Some(b) = v.boxes.as_mut() {
        b.boxes.outliers = usize::MAX;
    }
    v.times.parse_ms = f64::NAN; // timings are passed on as they are, NaN included
    let b = encode_view(&v);
    let back = decode_view(&b, &DecodeLimits::default()).unwrap();
    assert!(back.times.parse_ms.is_nan());
    assert_eq!(encode_view(&back), b);
}

/// A small view (20 points of several persons and one camera, so the camera column is sent
/// once; 2 boxes of 3 centres, 2 view notes, 3 notes) and the offsets of its
/// size fields, from the layout in the module doc.
struct Small {
    view: ViewResult,
    bytes: Vec<u8>,
}

const N_SMALL: usize = 20;

impl Small {
    fn new() -> Small {
        let mut view = view(N_SMALL, 1, Some(5.0), 3);
        let b = view.boxes.as_mut().unwrap();
        b.boxes.boxes[0].centres.truncate(3);
        b.boxes.boxes[1].centres.truncate(3);
        view.notes = vec![
            CameraNote::Source { message: "a".into() },
            CameraNote::NoValidDepth,
            CameraNote::Parser {
                parser: "masks".into(),
                message: "bc".into(),
            },
        ];
        let bytes = encode_view(&view);
        Small { view, bytes }
    }
    /// Start of the boxes section: header, camera id "cam1", points, depth pixels, detections, times.
    fn boxes_at(&self) -> usize {
        60 + 4 + 18 * N_SMALL + 1 + 4 * N_SMALL + 20 * 2 + 32
    }
    fn box_at(&self, k: usize) -> usize {
        self.boxes_at() + 1 + 32 + 4 + k * (80 + 50 * 3 + 1)
    }
    fn view_notes_at(&self) -> usize {
        self.box_at(2)
    }
    fn notes_at(&self) -> usize {
        let first = 4 + 1 + 4 + self.view.boxes.as_ref().unwrap().notes[0].message.len();
        let second = 1 + 4 + self.view.boxes.as_ref().unwrap().notes[1].message.len();
        self.view_notes_at() + first + second
    }
    /// Every u32 size field: (name, offset).
    fn size_fields(&self) -> Vec<(&'static str, usize)> {
        vec![
            ("n_points", 40),
            ("n_depth_pixels", 44),
            ("n_detections", 48),
            ("n_notes", 52),
            ("camera_id length", 56),
            ("n_boxes", self.boxes_at() + 33),
            ("box 0 n_centres", self.box_at(0) + 72),
            ("box 0 n_cameras", self.box_at(0) + 76),
            ("box 1 n_centres", self.box_at(1) + 72),
            ("box 1 n_cameras", self.box_at(1) + 76),
            ("n_view_notes", self.view_notes_at()),
            ("view note 0 length", self.view_notes_at() + 5),
            ("note 0 length", self.notes_at() + 1),
            ("note 2 parser length", self.notes_at() + 1 + 4 + 1 + 1 + 1),
        ]
    }
    fn with_u32(&self, at: usize, value: u32) -> Vec<u8> {
        let mut b = self.bytes.clone();
        b[at..at + 4].copy_from_slice(&value.to_le_bytes());
        b
    }
}

#[test]
fn small_view_layout_matches_the_documented_offsets() {
    let s = Small::new();
    assert_eq!(decode_view(&s.bytes, &DecodeLimits::default()).unwrap(), s.view);
    let u32_at = |at: usize| u32::from_le_bytes(s.bytes[at..at + 4].try_into().unwrap());
    let expect = [N_SMALL as u32, N_SMALL as u32, 2, 3, 4, 2, 3, 1, 3, 1, 2];
    for ((name, at), want) in s.size_fields().into_iter().zip(expect) {
        assert_eq!(u32_at(at), want, "{name} at {at}");
    }
    assert_eq!(&s.bytes[0..4], b"BFVR");
    assert_eq!(u16::from_le_bytes([s.bytes[4], s.bytes[5]]), VERSION_WITHOUT_SOFT);
    assert_eq!(s.bytes[s.notes_at()], 0, "first note is kind 0 (source)");
    let tail = 1 + 4 + 1 + 1 + 1 + 4 + 5 + 4 + 2;
    assert_eq!(s.bytes.len(), s.notes_at() + tail);
}

#[test]
fn every_truncation_is_an_error() {
    let s = Small::new();
    for len in 0..s.bytes.len() {
        match decode_view(&s.bytes[..len], &DecodeLimits::default()) {
            Err(WireError::Truncated { .. } | WireError::CountExceedsPayload { .. }) => {}
            other => panic!("prefix of {len} of {} bytes: {other:?}", s.bytes.len()),
        }
    }
    let mut longer = s.bytes.clone();
    longer.extend_from_slice(&[0, 0, 0]);
    assert_eq!(
        decode_view(&longer, &DecodeLimits::default()),
        Err(WireError::TrailingBytes { count: 3 })
    );
}

#[test]
fn inflated_sizes_are_refused_without_allocating() {
    let s = Small::new();
    let mut checked = 0;
    for (name, at) in s.size_fields() {
        for value in [u32::MAX, 1 << 31, 1_000_000_000, 5_000_001, 65_537, 257, s.bytes.len() as u32] {
            for limits in [DecodeLimits::default(), UNLIMITED] {
                let b = s.with_u32(at, value);
                let t = Instant::now();
                let (r, peak) = peak_of(|| decode_view(&b, &limits));
                let dt = t.elapsed();
                // What a refused message may cost: a few small strings and partial vectors —
                // never what the size field claims (u32::MAX points would be 80 GiB).
                assert!(peak < 16 << 10, "{name} = {value}: allocated {peak} bytes ({r:?})");
                assert!(dt < Duration::from_millis(100), "{name} = {value}: took {dt:?}");
                // A huge claim is refused as such; a moderate one may instead shift what follows
                // out of place and be refused there (any error), but never accepted.
                match r {
                    Err(WireError::OverLimit { .. } | WireError::CountExceedsPayload { .. } | WireError::Truncated { .. }) => {}
                    Err(e) if value < 1_000_000 => eprintln!("{name} = {value}: {e}"),
                    other => panic!("{name} = {value}: {other:?}"),
                }
                checked += 1;
            }
        }
    }
    assert!(checked > 150);

    // The errors say which field, what was claimed and what there was.
    let b = s.with_u32(40, u32::MAX);
    assert_eq!(
        decode_view(&b, &DecodeLimits::default()),
        Err(WireError::OverLimit {
            field: "points".into(),
            claimed: u32::MAX as u64,
            limit: 5_000_000
        })
    );
    match decode_view(&b, &UNLIMITED) {
        Err(WireError::CountExceedsPayload {
            field,
            claimed,
            needed,
            available,
        }) => {
            assert_eq!((field.as_str(), claimed), ("points", u32::MAX as u64));
            assert!(
                needed > 18 * u32::MAX as u64 && available < s.bytes.len() as u64,
                "{needed} {available}"
            );
        }
        other => panic!("{other:?}"),
    }
    let b = s.with_u32(s.box_at(0) + 72, 1_000_000);
    match decode_view(&b, &UNLIMITED) {
        Err(WireError::CountExceedsPayload { field, claimed, .. }) => {
            assert_eq!((field.as_str(), claimed), ("boxes.boxes[].centres", 1_000_000))
        }
        other => panic!("{other:?}"),
    }
    let b = s.with_u32(s.notes_at() + 1, 70_000);
    assert!(matches!(
        decode_view(&b, &DecodeLimits::default()),
        Err(WireError::OverLimit { field, claimed: 70_000, limit: 65_536 }) if field == "notes[].message"
    ));
    // The whole payload is bounded first.
    let small_limit = DecodeLimits {
        max_message_bytes: 100,
        ..DecodeLimits::default()
    };
    assert!(matches!(decode_view(&s.bytes, &small_limit), Err(WireError::OverLimit { field, .. }) if field == "message bytes"));
    // Limits below a real view's counts refuse it by name.
    let few = DecodeLimits {
        max_points: 10,
        ..DecodeLimits::default()
    };
    assert!(matches!(decode_view(&s.bytes, &few), Err(WireError::OverLimit { field, claimed: 20, limit: 10 }) if field == "points"));
}

#[test]
fn a_large_claimed_view_costs_only_what_its_bytes_hold() {
    // A 1 MB message claiming 5 M points (the limit): refused before the 100 MB of points are
    // reserved.
    let mut b = encode_view(&view(50_000, 0, None, 9));
    b[40..44].copy_from_slice(&5_000_000u32.to_le_bytes());
    let (r, peak) = peak_of(|| decode_view(&b, &DecodeLimits::default()));
    assert!(matches!(r, Err(WireError::CountExceedsPayload { .. })), "{r:?}");
    assert!(peak < 4 << 10, "{peak}");
    // A real 50 000-point view decodes in about its own size.
    let b = encode_view(&view(50_000, 0, None, 9));
    let (r, peak) = peak_of(|| decode_view(&b, &DecodeLimits::default()));
    assert!(r.is_ok());
    assert!(peak < b.len() * 6 / 5, "{peak} bytes for a {}-byte message", b.len());
}

#[test]
fn decoded_memory_is_bounded_by_the_payload() {
    // The documented bound: 1.5 × the payload, plus under 200 KiB for the notes.
    let bound = |len: usize| len * 3 / 2 + (200 << 10);
    // The worst case for notes: as many as allowed, each as small on the wire as it gets.
    let mut v = ViewResult::default();
    v.notes = vec![CameraNote::NoValidDepth; 1024];
    v.boxes = Some(ViewBoxResult {
        notes: vec![
            ViewNote {
                camera_index: 0,
                message: String::new()
            };
            1024
        ],
        ..Default::default()
    });
    let mut boxes = view(0, 0, None, 1).boxes.unwrap().boxes;
    boxes.boxes = vec![boxes.boxes[0].clone(); 256];
    for b in &mut boxes.boxes {
        b.centres.clear();
    }
    v.boxes.as_mut().unwrap().boxes = boxes;
    for v in [v, view(50_000, 0, Some(1.0), 4)] {
        let b = encode_view(&v);
        let (r, peak) = peak_of(|| decode_view(&b, &DecodeLimits::default()));
        assert_eq!(r.as_ref(), Ok(&v));
        eprintln!("{} bytes decoded with a peak of {peak} bytes", b.len());
        assert!(peak <= bound(b.len()), "{peak} bytes for {}", b.len());
    }
}

#[test]
fn wrong_magic_and_version() {
    let s = Small::new();
    let mut b = s.bytes.clone();
    b[0..4].copy_from_slice(b"BFVX");
    assert_eq!(
        decode_view(&b, &DecodeLimits::default()),
        Err(WireError::BadMagic { found: *b"BFVX" })
    );
    // A JSON view (what a node of the wrong kind might publish) is not a view message.
    let json = serde_json::to_vec(&s.view).unwrap();
    assert!(matches!(
        decode_view(&json, &DecodeLimits::default()),
        Err(WireError::BadMagic { .. })
    ));
    for version in [0u16, 3, 0x0100, u16::MAX] {
        let mut b = s.bytes.clone();
        b[4..6].copy_from_slice(&version.to_le_bytes());
        let e = decode_view(&b, &DecodeLimits::default()).unwrap_err();
        assert_eq!(
            e,
            WireError::UnsupportedVersion {
                found: version,
                supported: VERSION
            }
        );
        assert!(e.to_string().contains(&format!("version {version}")), "{e}");
    }
    assert!(matches!(
        decode_view(b"BF", &DecodeLimits::default()),
        Err(WireError::Truncated { .. })
    ));
    assert!(matches!(
        decode_view(b"", &DecodeLimits::default()),
        Err(WireError::Truncated { .. })
    ));
}

#[test]
fn values_the_fusion_stage_relies_on_are_checked() {
    let s = Small::new();
    let lim = DecodeLimits::default();
    let bad_value = |b: &[u8], want: &str| match decode_view(b, &lim) {
        Err(WireError::BadValue { field, .. }) => assert!(field.contains(want), "{field} vs {want}"),
        other => panic!("{want}: {other:?}"),
    };
    let not_finite = |b: &[u8], want: &str| match decode_view(b, &lim) {
        Err(WireError::NotFinite { field }) => assert!(field.contains(want), "{field} vs {want}"),
        other => panic!("{want}: {other:?}"),
    };
    let points_at = 64;
    // Unknown flag bits.
    let mut b = s.bytes.clone();
    b[6] |= 0x80;
    bad_value(&b, "flags");
    // An absent timestamp with non-zero bytes (there is one encoding per view).
    let mut v = s.view.clone();
    v.timestamp_s = None;
    let mut b = encode_view(&v);
    b[32] = 1;
    bad_value(&b, "timestamp_s");
    // A non-finite timestamp, position, detection and box corner.
    let mut b = s.bytes.clone();
    b[32..40].copy_from_slice(&f64::NAN.to_le_bytes());
    not_finite(&b, "timestamp_s");
    let mut b = s.bytes.clone();
    b[points_at + 12 * 5 + 4..points_at + 12 * 5 + 8].copy_from_slice(&f32::INFINITY.to_le_bytes());
    not_finite(&b, "points.p_world[5]");
    let det_at = points_at + 18 * N_SMALL + 1 + 4 * N_SMALL;
    let mut b = s.bytes.clone();
    b[det_at + 20 + 16..det_at + 20 + 20].copy_from_slice(&f32::NAN.to_le_bytes());
    not_finite(&b, "detections[1]");
    let mut b = s.bytes.clone();
    b[s.box_at(1) + 24..s.box_at(1) + 32].copy_from_slice(&f64::NEG_INFINITY.to_le_bytes());
    not_finite(&b, "boxes.boxes[1].p_max");
    // A part id past the canonical parts (the fusion stage indexes per-part arrays with it).
    let mut b = s.bytes.clone();
    b[points_at + 15 * N_SMALL + 7] = 15;
    bad_value(&b, "points.part[7]");
    let mut b = s.bytes.clone();
    b[s.box_at(0) + 80 + 50] = 200;
    bad_value(&b, "boxes.boxes[0].centres[1].part");
    // A centre whose detection is not in the message.
    let mut b = s.bytes.clone();
    b[s.box_at(1) + 80 + 41] = 2;
    bad_value(&b, "boxes.boxes[1].centres[0].detection");
    // An unknown note kind, and text that is not UTF-8.
    let mut b = s.bytes.clone();
    b[s.notes_at()] = 9;
    bad_value(&b, "notes[0].kind");
    // Constant columns: sent once exactly when every point shares the value.
    let mut v = s.view.clone();
    for p in &mut v.points {
        p.person = NO_PERSON;
    }
    let once = encode_view(&v);
    assert_eq!(once.len(), s.bytes.len() - 2 * (N_SMALL - 1));
    assert_eq!(decode_view(&once, &lim).unwrap(), v);
    let mut b = s.bytes.clone();
    b[6] &= !(1 << 3); // camera column flagged as sent in full, but only its one value is there
    assert!(decode_view(&b, &lim).is_err());
    let mut b = s.bytes.clone();
    b[6] &= !(1 << 3);
    b.splice(
        points_at + 18 * N_SMALL..points_at + 18 * N_SMALL,
        std::iter::repeat_n(1u8, N_SMALL - 1),
    );
    bad_value(&b, "points.camera"); // the same value per point: non-canonical
    let mut b = encode_view(&ViewResult::default());
    b[6] |= 1 << 2;
    bad_value(&b, "flags"); // a constant column without points
    let mut b = s.bytes.clone();
    b[60] = 0xFF;
    assert_eq!(decode_view(&b, &lim), Err(WireError::BadUtf8 { field: "camera_id".into() }));
}

/// One mutation of an encoded message.
#[derive(Clone, Debug)]
enum Op {
    Flip {
        pos: usize,
        bit: u8,
    },
    Byte {
        pos: usize,
        value: u8,
    },
    Truncate {
        pos: usize,
    },
    /// Bytes of another seed message written over this one.
    Splice {
        pos: usize,
        seed: usize,
        from: usize,
        len: usize,
    },
    /// A u32 at `pos` set to a value a liar would send.
    Inflate {
        pos: usize,
        kind: usize,
    },
    Duplicate {
        pos: usize,
        len: usize,
    },
    Delete {
        pos: usize,
        len: usize,
    },
}

fn op() -> impl Strategy<Value = Op> {
    let pos = any::<usize>();
    prop_oneof![
        4 => (pos.clone(), 0u8..8).prop_map(|(pos, bit)| Op::Flip { pos, bit }),
        2 => (pos.clone(), any::<u8>()).prop_map(|(pos, value)| Op::Byte { pos, value }),
        1 => pos.clone().prop_map(|pos| Op::Truncate { pos }),
        1 => (pos.clone(), any::<usize>(), any::<usize>(), 1usize..256).prop_map(|(pos, seed, from, len)| Op::Splice { pos, seed, from, len }),
        3 => (pos.clone(), 0usize..8).prop_map(|(pos, kind)| Op::Inflate { pos, kind }),
        1 => (pos.clone(), 1usize..64).prop_map(|(pos, len)| Op::Duplicate { pos, len }),
        1 => (pos, 1usize..64).prop_map(|(pos, len)| Op::Delete { pos, len }),
    ]
}

fn apply(seeds: &[Vec<u8>], seed: usize, ops: &[Op]) -> Vec<u8> {
    let mut b = seeds[seed].clone();
    for op in ops {
        if b.is_empty() {
            break;
        }
        let n = b.len();
        match *op {
            Op::Flip { pos, bit } => b[pos % n] ^= 1 << bit,
            Op::Byte { pos, value } => b[pos % n] = value,
            Op::Truncate { pos } => b.truncate(pos % n),
            Op::Splice { pos, seed, from, len } => {
                let src = &seeds[seed % seeds.len()];
                let from = from % src.len();
                let len = len.min(src.len() - from).min(n - pos % n);
                b[pos % n..pos % n + len].copy_from_slice(&src[from..from + len]);
            }
            Op::Inflate { pos, kind } => {
                // Size fields sit at 4-byte-aligned offsets in the header; elsewhere anywhere.
                let at = if kind % 2 == 0 {
                    (40 + 4 * (pos % 5)).min(n.saturating_sub(4))
                } else {
                    pos % n.saturating_sub(3).max(1)
                };
                let value: u32 = [u32::MAX, 1 << 31, 5_000_001, 65_537, 1_000_000, 257, n as u32, 0][kind];
                if at + 4 <= n {
                    b[at..at + 4].copy_from_slice(&value.to_le_bytes());
                }
            }
            Op::Duplicate { pos, len } => {
                let at = pos % n;
                let len = len.min(n - at);
                let copy = b[at..at + len].to_vec();
                b.splice(at..at, copy);
            }
            Op::Delete { pos, len } => {
                let at = pos % n;
                let len = len.min(n - at);
                b.drain(at..at + len);
            }
        }
    }
    b
}

#[test]
fn fuzz_mutated_messages() {
    let s = Small::new();
    let mut no_boxes = view(7, 0, None, 11);
    no_boxes.boxes = None;
    no_boxes.notes.truncate(2);
    let seeds = vec![
        s.bytes.clone(),
        encode_view(&no_boxes),
        encode_view(&ViewResult::default()),
        encode_view(&view(2_000, 2, Some(1.5), 13)),
        encode_view(&with_soft(view(300, 1, None, 17), 3)),
    ];
    let cases: u32 = std::env::var("BODYFUSE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let config = Config {
        cases,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[0x16; 32]));
    let stats = std::cell::Cell::new((0u32, 0u32, Duration::ZERO, 0usize));
    let strategy = (0..seeds.len(), prop::collection::vec(op(), 1..6));
    let result = runner.run(&strategy, |(seed, ops)| {
        let input = apply(&seeds, seed, &ops);
        let t = Instant::now();
        let (r, peak) = peak_of(|| decode_view(&input, &DecodeLimits::default()));
        let dt = t.elapsed();
        let (cases, ok, slowest, most) = stats.get();
        stats.set((cases + 1, ok + r.is_ok() as u32, slowest.max(dt), most.max(peak)));
        if dt > Duration::from_secs(1) {
            return Err(TestCaseError::fail(format!("took {dt:?}")));
        }
        // Notes are the loosest: up to 1024 of them, each a 1-byte kind on the wire.
        let bound = (256 << 10) + 4 * input.len();
        if peak > bound {
            return Err(TestCaseError::fail(format!("allocated {peak} for {} bytes", input.len())));
        }
        // Whatever is accepted re-encodes to the same bytes (one encoding per view).
        if let Ok(v) = r {
            if encode_view(&v) != input {
                return Err(TestCaseError::fail("accepted message does not re-encode to itself"));
            }
        }
        Ok(())
    });
    let (cases, ok, slowest, most) = stats.get();
    eprintln!("fuzz wire: {cases} cases ({ok} accepted), slowest {slowest:?}, most memory {most} bytes");
    if let Err(e) = result {
        panic!("{e}");
    }
}

#[test]
fn views_of_unknown_cameras_are_refused_by_the_rig_check() {
    let rec = Recording::open(&sample()).unwrap();
    let rig = rec.rig();
    let mut v = view(10, 1, None, 5);
    v.camera_id = rig.cameras[1].id.clone();
    assert_eq!(check_against_rig(&v, rig), Ok(()));
    let mut unknown = v.clone();
    unknown.camera_index = rig.cameras.len();
    assert!(matches!(check_against_rig(&unknown, rig), Err(WireError::UnknownCamera { .. })));
    let mut wrong_id = v.clone();
    wrong_id.camera_id = "cam7".into();
    let e = check_against_rig(&wrong_id, rig).unwrap_err();
    assert!(e.to_string().contains("cam7"), "{e}");
    let mut wrong_points = v.clone();
    wrong_points.points[4].camera = 0;
    assert_eq!(
        check_against_rig(&wrong_points, rig),
        Err(WireError::WrongCamera {
            field: "points.camera[4]".into(),
            value: 0,
            camera_index: 1
        })
    );
    let mut wrong_centre = v;
    wrong_centre.boxes.as_mut().unwrap().boxes.boxes[1].centres[2].camera_index = 2;
    assert!(
        matches!(check_against_rig(&wrong_centre, rig), Err(WireError::WrongCamera { field, .. }) if field == "boxes.boxes[1].centres[2].camera_index")
    );
}

fn sample() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/sample")
}

/// The camera stages' view results of the sample recording's frame 0 (ground-truth masks and
/// instances as parser and detector, as the demo runs them).
fn sample_views() -> Vec<ViewResult> {
    let rec = Recording::open(&sample()).unwrap();
    let parser = MaskParser::new();
    let detector = InstanceBoxDetector;
    let source = RecordingSource::new(
        &rec,
        TruthInputs {
            part_masks: true,
            instances: true,
        },
    );
    let pipeline = Pipeline::new(rec.rig(), &parser, &detector, PipelineConfig::default(), None).unwrap();
    let set = run_cameras(pipeline.camera_stages(), source.frame(0).unwrap());
    set.outputs.into_iter().map(|o| o.result).collect()
}

#[test]
fn sample_views_round_trip_and_sizes() {
    let rec = Recording::open(&sample()).unwrap();
    let views = sample_views();
    assert_eq!(views.len(), rec.rig().cameras.len());
    for v in &views {
        assert!(
            v.points.len() > 1000 && v.boxes.is_some(),
            "{}: {} points",
            v.camera_id,
            v.points.len()
        );
        let b = round_trip(v);
        check_against_rig(v, rec.rig()).unwrap_or_else(|e| panic!("{e}"));
        let json = serde_json::to_vec(v).unwrap().len();
        // How much the columns vary (what a later version could pack tighter).
        let constant = |f: &dyn Fn(&LabelledPoint) -> u16| v.points.iter().all(|p| f(p) == f(&v.points[0]));
        let gaps = v.depth_pixels.windows(2).filter(|w| w[1].wrapping_sub(w[0]) > 255).count();
        eprintln!(
            "{}: person column constant: {}, camera column constant: {}, depth-pixel steps > 255: {gaps}",
            v.camera_id,
            constant(&|p| p.person),
            constant(&|p| p.camera as u16)
        );
        let boxes = v.boxes.as_ref().map_or(0, |b| b.boxes.boxes.len());
        let centres: usize = v.boxes.as_ref().map_or(0, |b| b.boxes.boxes.iter().map(|x| x.centres.len()).sum());
        eprintln!(
            "{}: {} points, {} detections, {} boxes ({} centres), {} notes: {} bytes on the wire ({:.2} per point), JSON {} bytes ({:.1}×)",
            v.camera_id,
            v.points.len(),
            v.detections.len(),
            boxes,
            centres,
            v.notes.len(),
            b.len(),
            b.len() as f64 / v.points.len() as f64,
            json,
            json as f64 / b.len() as f64
        );
    }
}

#[test]
#[ignore = "timing; run with --ignored --nocapture"]
fn sample_views_encode_decode_timing() {
    let views = sample_views();
    let reps = 50;
    for v in &views {
        let mut enc = Vec::with_capacity(reps);
        let mut dec = Vec::with_capacity(reps);
        let mut json_enc = Vec::with_capacity(reps);
        let mut json_dec = Vec::with_capacity(reps);
        let mut b = Vec::new();
        let mut j = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            b = encode_view(v);
            enc.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let back = decode_view(&b, &DecodeLimits::default()).unwrap();
            dec.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(back.points.len(), v.points.len());
            let t = Instant::now();
            j = serde_json::to_vec(v).unwrap();
            json_enc.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let back: ViewResult = serde_json::from_slice(&j).unwrap();
            json_dec.push(t.elapsed().as_secs_f64() * 1e3);
            assert_eq!(back.points.len(), v.points.len());
        }
        let median = |x: &mut Vec<f64>| {
            x.sort_by(f64::total_cmp);
            x[x.len() / 2]
        };
        eprintln!(
            "{}: {} points, {} bytes: encode {:.3} ms, decode {:.3} ms (median of {reps}); JSON {} bytes: encode {:.2} ms, decode {:.2} ms",
            v.camera_id,
            v.points.len(),
            b.len(),
            median(&mut enc),
            median(&mut dec),
            j.len(),
            median(&mut json_enc),
            median(&mut json_dec)
        );
    }
}
