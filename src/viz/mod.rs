//! Rerun adapter: the only module that uses the `rerun` crate. Takes plain types.
//!
//! Entity layout (world frame = the rig's world frame, metres):
//! - `world`: `ViewCoordinates` from the rig's up axis and the part legend (`AnnotationContext`),
//!   both static; `world/cameras` has the legend with a transparent background for the 2D
//!   segmentation overlays.
//! - `world/cameras/<id>`: colour camera pose (`Transform3D`) and `Pinhole`, static; per frame
//!   `image` (JPEG `EncodedImage`), `parts` (`SegmentationImage`), `boxes` (person boxes,
//!   coloured and labelled by track).
//! - `world/cameras/<id>_depth`: the depth camera, a sibling of the colour camera with its own
//!   world pose and pinhole (a pinhole nested under another pinhole is not connected to the 3D
//!   view); per frame `depth` (16-bit PNG `EncodedDepthImage`).
//! - `world/scene/background`: background points (small, grey), `world/scene/body`: the scene
//!   cloud's person points (hidden by default: the per-person clouds show them).
//! - `world/persons/<track>/{cloud,box,mesh,skeleton}`; cleared when the track leaves.
//! - `world/debug/<track>/{centroids,ellipsoids}`: fusion internals, hidden by default (a view's
//!   visibility override covers a subtree, and entity-path queries have no mid-path wildcard, so
//!   they live in their own subtree); cleared with the track.
//! - `metrics/<name>`: per-frame scalars (`Scalars`); `notes`: the frame's notes (`TextLog`).
//!
//! Timelines: `frame` (sequence) and, when the frame has a timestamp, `time` (seconds).

mod blueprint;
pub mod encode;

use crate::calib::{PinholeCamera, Rig};
use crate::cloud::{LabelledPoint, NO_PERSON};
use crate::geom::{Isometry3, Point3};
use crate::image::{DepthImage, LabelImage, RgbImage};
use crate::parts::Part;
use blueprint::{Node, View};
use rayon::prelude::*;
use rerun::sink::LogSink;
use rerun::{EntityPathPart, RecordingStream, RecordingStreamBuilder};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("rerun: cannot open sink {sink}: {message}")]
    Sink { sink: String, message: String },
    #[error("rerun: cannot log '{entity}': {message}")]
    Log { entity: String, message: String },
    #[error("rerun: cannot encode the {what} of camera '{camera_id}': {source}")]
    Encode {
        camera_id: String,
        what: &'static str,
        source: encode::EncodeError,
    },
    #[error("world up axis {up:?} is not a non-zero finite vector")]
    BadUpAxis { up: [f64; 3] },
    #[error("person {track_id}: mesh face {face} refers to vertex {index}, but the mesh has {vertices} vertices")]
    BadMesh {
        track_id: u32,
        face: usize,
        index: u32,
        vertices: usize,
    },
    #[error("person {track_id}: skeleton joint {joint} has parent {parent}, but there are {joints} joints")]
    BadSkeleton {
        track_id: u32,
        joint: usize,
        parent: usize,
        joints: usize,
    },
    #[error("rerun: flushing the recording failed: {message}")]
    Flush { message: String },
}

/// Where the viewer data goes; a [`Viz`] can feed several at once (stream and save).
#[derive(Clone, Debug, PartialEq)]
pub enum VizSink {
    /// Write an `.rrd` file.
    File(PathBuf),
    /// Stream to a running viewer or server over gRPC (`rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
    /// Spawn a native viewer (`rerun` executable on PATH, or the given path) and stream to it.
    Spawn(Option<PathBuf>),
    /// Host a gRPC server in-process that viewers connect to (`rerun --connect <url>` or
    /// `rerun <url>`). `bind` is `ip:port` or a bare port (then bound on all interfaces).
    /// The server keeps the blueprint and the static set-up, and the latest frames up to
    /// [`SERVE_MEMORY_FRACTION`] of the machine's RAM (oldest dropped first), so a viewer
    /// joining mid-run gets the set-up, then the newest frames, then the older ones.
    Serve { bind: String },
    /// Log nothing.
    Disabled,
}

/// Share of total RAM the in-process gRPC server may use to buffer frames for late viewers
/// (oldest frames are dropped first; static data is never dropped). Rerun's own default.
pub const SERVE_MEMORY_FRACTION: f32 = 0.25;

/// A part ellipsoid (seed 003 §IV-C collision representation).
#[derive(Clone, Debug, PartialEq)]
pub struct VizEllipsoid {
    pub part: Part,
    pub centre_world: Point3,
    /// Half axes in metres, along the columns of `world_from_axes`' rotation.
    pub half_sizes_m: [f64; 3],
    pub world_from_axes: Isometry3,
}

/// One frame for the viewer.
pub struct VizFrame<'a> {
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub views: Vec<VizView<'a>>,
    /// Background and person points of the scene; background is drawn subdued.
    pub scene_cloud: &'a [LabelledPoint],
    pub persons: Vec<VizPerson<'a>>,
    /// Time series, e.g. `("persons", 2.0)`, `("fit/residual_mm", 14.2)`, `("time/parse_ms", 31.0)`.
    /// Names under `time/` and `fit/` get their own plots; the rest share the "counts" plot.
    pub scalars: Vec<(&'a str, f64)>,
    /// The frame's notes, as a text log.
    pub notes: Vec<VizNote>,
}

/// One camera's 2D data for a frame. A missing image clears that camera's image entity, so a
/// failed camera does not keep showing an old picture.
pub struct VizView<'a> {
    pub camera_id: &'a str,
    pub color: Option<&'a RgbImage>,
    pub labels: Option<&'a LabelImage>,
    pub depth: Option<&'a DepthImage>,
    pub depth_units_per_m: f64,
    pub boxes: Vec<VizBox2d>,
}

/// A person box in a colour image, pixels `[x_min, y_min, x_max, y_max]`.
#[derive(Clone, Debug, PartialEq)]
pub struct VizBox2d {
    pub box_px: [f32; 4],
    pub track_id: Option<u32>,
    pub score: f32,
}

/// A tracked person in 3D.
pub struct VizPerson<'a> {
    pub track_id: u32,
    pub cloud: &'a [LabelledPoint],
    pub centroids: Vec<(Part, Point3)>,
    pub ellipsoids: Vec<VizEllipsoid>,
    pub box_min: Point3,
    pub box_max: Point3,
    pub mesh: Option<VizMesh<'a>>,
    pub skeleton: Option<VizSkeleton>,
}

/// A fitted body mesh; `vertex_parts` (one per vertex, or empty) colours it by part.
pub struct VizMesh<'a> {
    pub vertices: &'a [Point3],
    pub faces: &'a [[u32; 3]],
    pub vertex_parts: &'a [Part],
}

/// A fitted skeleton: a bone joins each joint to its parent.
#[derive(Clone, Debug, PartialEq)]
pub struct VizSkeleton {
    pub joints: Vec<Point3>,
    pub parents: Vec<Option<usize>>,
}

/// A line of the frame's text log.
#[derive(Clone, Debug, PartialEq)]
pub struct VizNote {
    pub text: String,
    pub warn: bool,
}

/// How a cloud is coloured (for [`Viz::log_cloud`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudColour {
    /// By canonical part (class ids through the annotation context).
    Part,
    /// By person instance.
    Person,
    /// By the sampled camera colour.
    Rgb,
}

/// A handle on a Rerun recording stream with the bodyfuse entity layout.
pub struct Viz {
    rec: RecordingStream,
    app_id: &'static str,
    serve_url: Option<String>,
    /// Tracks logged in the previous frame (to clear the ones that left).
    tracks: Mutex<BTreeSet<u32>>,
    closed: bool,
}

fn log_err(entity: &str, e: impl std::fmt::Display) -> VizError {
    VizError::Log {
        entity: entity.to_owned(),
        message: e.to_string(),
    }
}

const PERSON_COLOURS: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [188, 189, 34],
];

/// Display colour of track `track_id`, stable across frames (grey for [`NO_PERSON`]).
pub fn person_colour(track_id: impl Into<u32>) -> [u8; 3] {
    let k: u32 = track_id.into();
    if k == NO_PERSON as u32 {
        [128, 128, 128]
    } else {
        PERSON_COLOURS[k as usize % PERSON_COLOURS.len()]
    }
}

fn colour([r, g, b]: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(r, g, b)
}

/// Colour of a background point: the sampled colour pulled most of the way to light grey, so
/// the room stays readable without drowning the people (the viewer draws points opaque).
fn background_colour([r, g, b]: [u8; 3]) -> rerun::Color {
    let mix = |c: u8| (0.3 * c as f32 + 0.7 * 190.0) as u8;
    rerun::Color::from_rgb(mix(r), mix(g), mix(b))
}

/// A view's images, compressed for the stream.
struct EncodedView {
    jpeg: Option<Vec<u8>>,
    png: Option<Vec<u8>>,
}

fn encode_view(v: &VizView) -> Result<EncodedView, VizError> {
    let enc = |what, source| VizError::Encode {
        camera_id: v.camera_id.to_owned(),
        what,
        source,
    };
    let jpeg = v
        .color
        .map(|img| encode::jpeg(img, encode::JPEG_QUALITY).map_err(|s| enc("colour image", s)))
        .transpose()?;
    let png = v.depth.map(|d| encode::png16(d).map_err(|s| enc("depth image", s))).transpose()?;
    Ok(EncodedView { jpeg, png })
}

/// Entity path of camera `id`'s colour camera (the id is escaped as one path part).
pub fn camera_entity(id: &str) -> String {
    format!("world/cameras/{}", EntityPathPart::new(id).escaped_string())
}

/// Entity path of camera `id`'s depth camera: a sibling of the colour camera.
pub fn depth_camera_entity(id: &str) -> String {
    format!("world/cameras/{}", EntityPathPart::new(format!("{id}_depth")).escaped_string())
}

/// Entity path of a person's 3D data.
pub fn person_entity(track_id: u32) -> String {
    format!("world/persons/{track_id}")
}

fn debug_entity(track_id: u32) -> String {
    format!("world/debug/{track_id}")
}

fn pinhole(cam: &PinholeCamera, plane_distance_m: f32) -> rerun::Pinhole {
    // Rerun's principal point is in continuous pixel coordinates (pixel centres at +0.5).
    rerun::Pinhole::from_focal_length_and_resolution([cam.fx as f32, cam.fy as f32], [cam.width as f32, cam.height as f32])
        .with_principal_point([cam.cx as f32 + 0.5, cam.cy as f32 + 0.5])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
        .with_image_plane_distance(plane_distance_m)
}

fn transform(iso: &Isometry3) -> rerun::Transform3D {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    rerun::Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

fn p32(p: &Point3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The world axis closest to `up`: `(axis index 0/1/2 for x/y/z, true when up is +axis)`.
/// Rerun's view coordinates are axis-aligned, so a tilted rig gets the nearest axis.
pub fn nearest_up_axis(up: [f64; 3]) -> Result<(usize, bool), VizError> {
    let n = (up[0] * up[0] + up[1] * up[1] + up[2] * up[2]).sqrt();
    if !n.is_finite() || n == 0.0 {
        return Err(VizError::BadUpAxis { up });
    }
    let (axis, v) = up
        .iter()
        .enumerate()
        .fold((0, 0.0f64), |best, (i, &v)| if v.abs() > best.1.abs() { (i, v) } else { best });
    Ok((axis, v > 0.0))
}

fn view_coordinates(up: [f64; 3]) -> Result<rerun::ViewCoordinates, VizError> {
    Ok(match nearest_up_axis(up)? {
        (0, true) => rerun::ViewCoordinates::RIGHT_HAND_X_UP(),
        (0, false) => rerun::ViewCoordinates::RIGHT_HAND_X_DOWN(),
        (1, true) => rerun::ViewCoordinates::RIGHT_HAND_Y_UP(),
        (1, false) => rerun::ViewCoordinates::RIGHT_HAND_Y_DOWN(),
        (_, true) => rerun::ViewCoordinates::RIGHT_HAND_Z_UP(),
        (_, false) => rerun::ViewCoordinates::RIGHT_HAND_Z_DOWN(),
    })
}

/// `ip:port` from a `Serve` bind string (a bare port binds all interfaces).
fn parse_bind(bind: &str) -> Result<std::net::SocketAddr, VizError> {
    let bad = |m: String| VizError::Sink {
        sink: format!("serve {bind}"),
        message: m,
    };
    if let Ok(port) = bind.trim().parse::<u16>() {
        return Ok(std::net::SocketAddr::from(([0, 0, 0, 0], port)));
    }
    bind.trim()
        .parse::<std::net::SocketAddr>()
        .map_err(|e| bad(format!("expected ip:port or a port ({e})")))
}

/// How long [`Viz::new`] waits for an in-process gRPC server to accept connections.
const SERVER_START_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// Waits until the server started on its own thread accepts TCP connections, so that the URL
/// handed out is usable at once (and a server that failed to bind is an error here).
fn wait_for_server(host: &str, port: u16) -> Result<(), VizError> {
    let addr = std::net::SocketAddr::new(host.parse().unwrap_or(std::net::Ipv4Addr::LOCALHOST.into()), port);
    let t0 = std::time::Instant::now();
    loop {
        if std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if t0.elapsed() > SERVER_START_TIMEOUT {
            return Err(VizError::Sink {
                sink: format!("serve {addr}"),
                message: format!("the gRPC server did not accept connections within {SERVER_START_TIMEOUT:?}"),
            });
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

impl Viz {
    /// Opens a recording stream to every sink in `sinks` (none, or only `Disabled`: logs
    /// nothing).
    pub fn new(app_id: &'static str, sinks: &[VizSink]) -> Result<Viz, VizError> {
        let err = |s: &str, e: &dyn std::fmt::Display| VizError::Sink {
            sink: s.to_owned(),
            message: e.to_string(),
        };
        let mut out: Vec<Box<dyn LogSink>> = Vec::new();
        let mut serve_url = None;
        for sink in sinks {
            match sink {
                VizSink::File(p) => {
                    let s = rerun::sink::FileSink::new(p).map_err(|e| err(&p.display().to_string(), &e))?;
                    out.push(Box::new(s));
                }
                VizSink::Connect(url) => {
                    let uri: rerun::external::re_uri::ProxyUri = url.parse().map_err(|e| err(url, &e))?;
                    out.push(Box::new(rerun::sink::GrpcSink::new(uri)));
                }
                VizSink::Spawn(exe) => {
                    let mut opts = rerun::SpawnOptions::default();
                    if let Some(exe) = exe {
                        opts.executable_path = Some(exe.display().to_string());
                    }
                    let spawned = rerun::spawn(&opts).map_err(|e| err("spawned viewer", &e))?;
                    let url = format!("rerun+http://127.0.0.1:{}/proxy", spawned.port);
                    let uri: rerun::external::re_uri::ProxyUri = url.parse().map_err(|e| err(&url, &e))?;
                    out.push(Box::new(rerun::sink::GrpcSink::new(uri)));
                }
                VizSink::Serve { bind } => {
                    let addr = parse_bind(bind)?;
                    // The server binds on its own thread and only logs a failure; binding
                    // here first turns a taken port into an error for the caller.
                    drop(std::net::TcpListener::bind(addr).map_err(|e| err(&format!("serve {addr}"), &e))?);
                    let opts = rerun::ServerOptions {
                        memory_limit: rerun::MemoryLimit::from_fraction_of_total(SERVE_MEMORY_FRACTION),
                        // A viewer joining a live run sees the present first; the server
                        // always sends the blueprint and static data before any frame.
                        playback_behavior: rerun::PlaybackBehavior::NewestFirst,
                        ..Default::default()
                    };
                    let s = rerun::grpc_server::GrpcServerSink::new(&addr.ip().to_string(), addr.port(), opts)
                        .map_err(|e| err(&format!("serve {addr}"), &e))?;
                    let host = if addr.ip().is_unspecified() {
                        "127.0.0.1".to_owned()
                    } else {
                        addr.ip().to_string()
                    };
                    wait_for_server(&host, addr.port())?;
                    serve_url = Some(format!("rerun+http://{host}:{}/proxy", addr.port()));
                    out.push(Box::new(s));
                }
                VizSink::Disabled => {}
            }
        }
        let b = RecordingStreamBuilder::new(app_id);
        let rec = if out.is_empty() {
            b.enabled(false).buffered().map_err(|e| err("disabled", &e))?
        } else {
            b.set_sinks(out).map_err(|e| err("sinks", &e))?
        };
        Ok(Viz {
            rec,
            app_id,
            serve_url,
            tracks: Mutex::new(BTreeSet::new()),
            closed: false,
        })
    }

    /// Convenience: an `.rrd` file sink.
    pub fn to_file(app_id: &'static str, path: &Path) -> Result<Viz, VizError> {
        Self::new(app_id, &[VizSink::File(path.to_owned())])
    }

    /// For `Serve`: the URL a viewer connects to (`None` for other sinks).
    pub fn serve_url(&self) -> Option<String> {
        self.serve_url.clone()
    }

    fn log_static(&self, entity: &str, arch: &impl rerun::AsComponents) -> Result<(), VizError> {
        self.rec.log_static(entity, arch).map_err(|e| log_err(entity, e))
    }

    fn log(&self, entity: &str, arch: &impl rerun::AsComponents) -> Result<(), VizError> {
        self.rec.log(entity, arch).map_err(|e| log_err(entity, e))
    }

    /// Static set-up: the world's up axis (a unit vector in the world frame, e.g. `[0,0,1]`
    /// or `[0,-1,0]`), the part legend, the cameras (colour and depth as sibling entities,
    /// each with its own world pose and pinhole) and the viewer layout.
    pub fn log_setup(&self, rig: &Rig, world_up: [f64; 3]) -> Result<(), VizError> {
        self.log_static("world", &view_coordinates(world_up)?)?;
        self.log_part_annotations()?;
        self.log_rig(rig)?;
        let ids: Vec<&str> = rig.cameras.iter().map(|c| c.id.as_str()).collect();
        blueprint::send(&self.rec, self.app_id, &layout(&ids)).map_err(|e| log_err("blueprint", e))
    }

    /// The part legend. Two copies: under `world/cameras` background is transparent, so the
    /// segmentation overlay does not tint the image outside people; for the 3D entities
    /// background-labelled points are grey.
    fn log_part_annotations(&self) -> Result<(), VizError> {
        let legend = |background: rerun::datatypes::Rgba32| {
            let classes: Vec<rerun::datatypes::ClassDescription> = Part::ALL
                .iter()
                .map(|p| {
                    let [r, g, b] = p.colour();
                    let c = if *p == Part::Background {
                        background
                    } else {
                        rerun::datatypes::Rgba32::from_rgb(r, g, b)
                    };
                    (p.id() as u16, p.name(), c).into()
                })
                .collect();
            rerun::AnnotationContext::new(classes)
        };
        self.log_static("world", &legend(rerun::datatypes::Rgba32::from_rgb(150, 150, 150)))?;
        self.log_static(
            "world/cameras",
            &legend(rerun::datatypes::Rgba32::from_unmultiplied_rgba(0, 0, 0, 0)),
        )
    }

    /// Logs the rig (static): colour camera poses and pinholes at [`camera_entity`], depth
    /// cameras at [`depth_camera_entity`].
    pub fn log_rig(&self, rig: &Rig) -> Result<(), VizError> {
        for cam in &rig.cameras {
            let c = camera_entity(&cam.id);
            self.log_static(&c, &transform(&cam.world_from_color))?;
            self.log_static(&c, &pinhole(&cam.color, 0.3))?;
            let d = depth_camera_entity(&cam.id);
            self.log_static(&d, &transform(&cam.world_from_depth()))?;
            self.log_static(&d, &pinhole(&cam.depth, 0.2).with_color(rerun::Color::from_rgb(90, 90, 90)))?;
        }
        Ok(())
    }

    /// Sets the current frame (and the recording time when known).
    pub fn set_frame(&self, frame: usize, timestamp_s: Option<f64>) {
        self.rec.set_time_sequence("frame", frame as i64);
        match timestamp_s {
            Some(t) if t.is_finite() => self.rec.set_duration_secs("time", t),
            _ => self.rec.disable_timeline("time"),
        }
    }

    /// Logs one frame: camera images, clouds, persons (clearing tracks that left), scalars
    /// and notes.
    pub fn log_frame(&self, f: &VizFrame) -> Result<(), VizError> {
        if !self.rec.is_enabled() {
            return Ok(()); // nothing to encode for a disabled stream
        }
        self.set_frame(f.frame, f.timestamp_s);
        // Encoding dominates the logging cost, so the views are encoded in parallel before
        // anything is logged.
        let encoded: Vec<EncodedView> = f.views.par_iter().map(encode_view).collect::<Result<_, _>>()?;
        for (v, e) in f.views.iter().zip(encoded) {
            self.log_view(v, e)?;
        }
        self.log_scene(f.scene_cloud)?;
        let now: BTreeSet<u32> = f.persons.iter().map(|p| p.track_id).collect();
        let gone: Vec<u32> = {
            let mut prev = self.tracks.lock().unwrap_or_else(|e| e.into_inner());
            let gone = prev.difference(&now).copied().collect();
            *prev = now;
            gone
        };
        for t in gone {
            self.clear(&person_entity(t))?;
            self.clear(&debug_entity(t))?;
        }
        for p in &f.persons {
            self.log_person(p)?;
        }
        for (name, value) in &f.scalars {
            if value.is_finite() {
                let e = format!("metrics/{name}");
                self.log(&e, &rerun::Scalars::single(*value))?;
            }
        }
        for n in &f.notes {
            self.log_text("notes", &n.text, n.warn)?;
        }
        Ok(())
    }

    fn log_view(&self, v: &VizView, encoded: EncodedView) -> Result<(), VizError> {
        let base = camera_entity(v.camera_id);
        let e = format!("{base}/image");
        match encoded.jpeg {
            Some(jpeg) => {
                let arch = rerun::EncodedImage::from_file_contents(jpeg)
                    .with_media_type(rerun::MediaType::JPEG)
                    .with_draw_order(0.0);
                self.log(&e, &arch)?;
            }
            None => self.log(&e, &rerun::Clear::flat())?,
        }
        let e = format!("{base}/parts");
        match v.labels {
            Some(lbl) => {
                let fmt = rerun::datatypes::ImageFormat::segmentation([lbl.width, lbl.height], rerun::datatypes::ChannelDatatype::U8);
                let arch = rerun::SegmentationImage::new(lbl.data.clone(), fmt)
                    .with_opacity(0.45)
                    .with_draw_order(1.0);
                self.log(&e, &arch)?;
            }
            None => self.log(&e, &rerun::Clear::flat())?,
        }
        self.log_boxes2d(&format!("{base}/boxes"), &v.boxes)?;
        let e = format!("{}/depth", depth_camera_entity(v.camera_id));
        match encoded.png {
            Some(png) => {
                let arch = rerun::EncodedDepthImage::new(png)
                    .with_media_type(rerun::MediaType::PNG)
                    .with_meter(v.depth_units_per_m as f32);
                self.log(&e, &arch)?;
            }
            None => self.log(&e, &rerun::Clear::flat())?,
        }
        Ok(())
    }

    fn log_boxes2d(&self, entity: &str, boxes: &[VizBox2d]) -> Result<(), VizError> {
        let mins: Vec<[f32; 2]> = boxes.iter().map(|b| [b.box_px[0], b.box_px[1]]).collect();
        let sizes: Vec<[f32; 2]> = boxes
            .iter()
            .map(|b| [b.box_px[2] - b.box_px[0], b.box_px[3] - b.box_px[1]])
            .collect();
        let colours = boxes
            .iter()
            .map(|b| colour(b.track_id.map(person_colour).unwrap_or([200, 200, 200])));
        let labels = boxes.iter().map(|b| match b.track_id {
            Some(t) => format!("person {t} ({:.2})", b.score),
            None => format!("person ? ({:.2})", b.score),
        });
        let arch = rerun::Boxes2D::from_mins_and_sizes(mins, sizes)
            .with_colors(colours)
            .with_labels(labels)
            .with_radii([rerun::Radius::new_ui_points(1.5)])
            .with_draw_order(2.0);
        self.log(entity, &arch)
    }

    fn log_scene(&self, points: &[LabelledPoint]) -> Result<(), VizError> {
        let (bg, body): (Vec<&LabelledPoint>, Vec<&LabelledPoint>) = points.iter().partition(|p| p.person == NO_PERSON);
        let arch = rerun::Points3D::new(bg.iter().map(|p| p.p_world))
            .with_colors(bg.iter().map(|p| background_colour(p.rgb)))
            .with_radii([rerun::Radius::new_ui_points(1.5)]);
        self.log("world/scene/background", &arch)?;
        let arch = rerun::Points3D::new(body.iter().map(|p| p.p_world))
            .with_class_ids(body.iter().map(|p| p.part as u16))
            .with_radii([0.004f32]);
        self.log("world/scene/body", &arch)
    }

    fn log_person(&self, p: &VizPerson) -> Result<(), VizError> {
        let base = person_entity(p.track_id);
        let pc = person_colour(p.track_id);
        let label = format!("person {}", p.track_id);
        self.log_cloud(&format!("{base}/cloud"), p.cloud, CloudColour::Part, 0.005)?;
        let arch = rerun::Boxes3D::from_mins_and_sizes(
            [p32(&p.box_min)],
            [[
                (p.box_max.x - p.box_min.x) as f32,
                (p.box_max.y - p.box_min.y) as f32,
                (p.box_max.z - p.box_min.z) as f32,
            ]],
        )
        .with_labels([label.as_str()])
        .with_colors([colour(pc)])
        .with_radii([rerun::Radius::new_ui_points(1.0)])
        .with_fill_mode(rerun::FillMode::MajorWireframe);
        self.log(&format!("{base}/box"), &arch)?;
        let e = format!("{base}/mesh");
        match &p.mesh {
            Some(m) => {
                for (i, face) in m.faces.iter().enumerate() {
                    if let Some(&bad) = face.iter().find(|&&v| v as usize >= m.vertices.len()) {
                        return Err(VizError::BadMesh {
                            track_id: p.track_id,
                            face: i,
                            index: bad,
                            vertices: m.vertices.len(),
                        });
                    }
                }
                let parts = (m.vertex_parts.len() == m.vertices.len()).then_some(m.vertex_parts);
                self.log_mesh(&e, m.vertices, m.faces, parts)?;
            }
            None => self.log(&e, &rerun::Clear::recursive())?,
        }
        let e = format!("{base}/skeleton");
        match &p.skeleton {
            Some(s) => {
                let mut bones = Vec::new();
                for (j, parent) in s.parents.iter().enumerate().take(s.joints.len()) {
                    if let Some(k) = *parent {
                        if k >= s.joints.len() {
                            return Err(VizError::BadSkeleton {
                                track_id: p.track_id,
                                joint: j,
                                parent: k,
                                joints: s.joints.len(),
                            });
                        }
                        bones.push([p32(&s.joints[k]), p32(&s.joints[j])]);
                    }
                }
                let arch = rerun::LineStrips3D::new(bones).with_colors([colour(pc)]).with_radii([0.008f32]);
                self.log(&e, &arch)?;
                let arch = rerun::Points3D::new(s.joints.iter().map(p32))
                    .with_colors([colour(pc)])
                    .with_radii([0.014f32]);
                self.log(&format!("{e}/joints"), &arch)?;
            }
            None => self.log(&e, &rerun::Clear::recursive())?,
        }
        let dbg = debug_entity(p.track_id);
        self.log_centroids(&format!("{dbg}/centroids"), &p.centroids)?;
        self.log_ellipsoids(&format!("{dbg}/ellipsoids"), &p.ellipsoids)
    }

    /// Logs a labelled cloud at `entity` (e.g. `world/cloud`).
    pub fn log_cloud(&self, entity: &str, points: &[LabelledPoint], colour: CloudColour, radius_m: f32) -> Result<(), VizError> {
        let positions: Vec<[f32; 3]> = points.iter().map(|p| p.p_world).collect();
        let mut arch = rerun::Points3D::new(positions).with_radii([radius_m]);
        arch = match colour {
            CloudColour::Part => arch.with_class_ids(points.iter().map(|p| p.part as u16)),
            CloudColour::Person => arch.with_colors(points.iter().map(|p| self::colour(person_colour(p.person)))),
            CloudColour::Rgb => arch.with_colors(points.iter().map(|p| self::colour(p.rgb))),
        };
        self.log(entity, &arch)
    }

    /// Logs a person's part centroids (labelled points) at `entity`.
    pub fn log_centroids(&self, entity: &str, centroids: &[(Part, Point3)]) -> Result<(), VizError> {
        let arch = rerun::Points3D::new(centroids.iter().map(|(_, p)| p32(p)))
            .with_class_ids(centroids.iter().map(|(part, _)| part.id() as u16))
            .with_labels(centroids.iter().map(|(part, _)| part.name()))
            .with_radii([0.02f32]);
        self.log(entity, &arch)
    }

    /// Logs part ellipsoids at `entity`.
    pub fn log_ellipsoids(&self, entity: &str, ellipsoids: &[VizEllipsoid]) -> Result<(), VizError> {
        let centres: Vec<[f32; 3]> = ellipsoids.iter().map(|e| p32(&e.centre_world)).collect();
        let halves: Vec<[f32; 3]> = ellipsoids
            .iter()
            .map(|e| [e.half_sizes_m[0] as f32, e.half_sizes_m[1] as f32, e.half_sizes_m[2] as f32])
            .collect();
        let quats: Vec<rerun::Quaternion> = ellipsoids
            .iter()
            .map(|e| {
                let q = e.world_from_axes.rotation.quaternion();
                rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32])
            })
            .collect();
        let arch = rerun::Ellipsoids3D::from_centers_and_half_sizes(centres, halves)
            .with_quaternions(quats)
            .with_class_ids(ellipsoids.iter().map(|e| e.part.id() as u16));
        self.log(entity, &arch)
    }

    /// Logs an axis-aligned 3D box (min, max corners in the world).
    pub fn log_box(&self, entity: &str, min: &Point3, max: &Point3, label: &str, rgb: [u8; 3]) -> Result<(), VizError> {
        let arch = rerun::Boxes3D::from_mins_and_sizes(
            [p32(min)],
            [[(max.x - min.x) as f32, (max.y - min.y) as f32, (max.z - min.z) as f32]],
        )
        .with_labels([label])
        .with_colors([colour(rgb)]);
        self.log(entity, &arch)
    }

    /// Logs a triangle mesh, coloured by part when `vertex_parts` is given.
    pub fn log_mesh(&self, entity: &str, vertices: &[Point3], faces: &[[u32; 3]], vertex_parts: Option<&[Part]>) -> Result<(), VizError> {
        let mut arch = rerun::Mesh3D::new(vertices.iter().map(p32)).with_triangle_indices(faces.iter().copied());
        if let Some(parts) = vertex_parts {
            arch = arch.with_vertex_colors(parts.iter().map(|p| colour(p.colour())));
        }
        self.log(entity, &arch)
    }

    /// Logs a line of text (a frame note, a camera failure).
    pub fn log_text(&self, entity: &str, text: &str, warn: bool) -> Result<(), VizError> {
        let level = if warn {
            rerun::TextLogLevel::WARN
        } else {
            rerun::TextLogLevel::INFO
        };
        self.log(entity, &rerun::TextLog::new(text).with_level(level))
    }

    /// Clears an entity subtree (e.g. a person that left the scene).
    pub fn clear(&self, entity: &str) -> Result<(), VizError> {
        self.log(entity, &rerun::Clear::recursive())
    }

    /// Flushes buffered data to every sink.
    pub fn flush(&self) -> Result<(), VizError> {
        self.rec.flush_blocking().map_err(|e| VizError::Flush { message: e.to_string() })
    }

    /// Flushes and closes every sink: `.rrd` files get their footer (they pass
    /// `rerun rrd verify`), a hosted server shuts down. Dropping a `Viz` does the same
    /// without reporting errors.
    pub fn close(mut self) -> Result<(), VizError> {
        self.closed = true;
        let r = self.flush();
        self.rec.finalize_deferred_sinks();
        r
    }
}

impl Drop for Viz {
    fn drop(&mut self) {
        if !self.closed {
            self.rec.flush_blocking().ok();
            self.rec.finalize_deferred_sinks();
        }
    }
}

/// The viewer layout: the 3D scene over the time-series plots on the left; the camera
/// images (colour with segmentation and boxes, and depth, as tabs) over the text log on
/// the right. Clutter (fusion centroids and ellipsoids, the scene cloud's body points,
/// depth images back-projected in 3D) is logged but hidden in the 3D view.
fn layout(camera_ids: &[&str]) -> Node {
    let mut scene = View::new("3D", "scene", "world").hide("world/debug").hide("world/scene/body");
    for id in camera_ids {
        scene = scene.hide(format!("{}/depth", depth_camera_entity(id)));
    }
    let colour_views = camera_ids
        .iter()
        .map(|id| Node::View(View::new("2D", *id, camera_entity(id))))
        .collect();
    let depth_views = camera_ids
        .iter()
        .map(|id| Node::View(View::new("2D", format!("{id} depth"), depth_camera_entity(id))))
        .collect();
    // Up to three rows of cameras in the (tall, narrow) image column.
    let columns = Some((camera_ids.len() as u32).div_ceil(3).max(1));
    let plots = Node::horizontal(
        vec![
            Node::View(View::new("TimeSeries", "counts", "metrics").contents(["+ $origin/**", "- $origin/time/**", "- $origin/fit/**"])),
            Node::View(View::new("TimeSeries", "fit", "metrics/fit")),
            Node::View(View::new("TimeSeries", "timings (ms)", "metrics/time")),
        ],
        &[],
    );
    Node::horizontal(
        vec![
            Node::vertical(vec![Node::View(scene), plots], &[3.0, 1.0]),
            Node::vertical(
                vec![
                    Node::tabs(vec![
                        Node::grid("cameras", colour_views, columns),
                        Node::grid("depth", depth_views, columns),
                    ]),
                    Node::View(View::new("TextLog", "notes", "notes")),
                ],
                &[3.0, 1.0],
            ),
        ],
        &[3.0, 2.0],
    )
}
