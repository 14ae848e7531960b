//! Rerun adapter: the only module that uses the `rerun` crate. Takes plain types.
//!
//! Entity layout (world frame = the rig's world frame, metres):
//! - `world/cameras/<id>`: colour camera pose (`Transform3D`, static) with `Pinhole` (static),
//!   and per frame `image` (RGB), `parts` (segmentation), `boxes` (person boxes, 2D);
//!   `world/cameras/<id>/depth`: the depth camera pose with its pinhole and `depth` image.
//! - `world/cloud`: the fused labelled cloud coloured by part (annotation context = parts).
//! - `world/persons/<k>/{cloud,centroids,ellipsoids,box,mesh}`.
//! - `report`: the frame report as a text log.

use crate::calib::{PinholeCamera, RgbdCamera, Rig};
use crate::cloud::LabelledPoint;
use crate::geom::{Isometry3, Point3};
use crate::image::{DepthImage, LabelImage, RgbImage};
use crate::parts::Part;
use rerun::{RecordingStream, RecordingStreamBuilder};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("rerun: cannot open sink {sink}: {message}")]
    Sink { sink: String, message: String },
    #[error("rerun: cannot log '{entity}': {message}")]
    Log { entity: String, message: String },
}

/// Where the viewer data goes.
#[derive(Clone, Debug, PartialEq)]
pub enum VizSink {
    /// Write an `.rrd` file.
    File(PathBuf),
    /// Stream to a running viewer over gRPC (`rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
    /// Spawn a viewer (`rerun` executable on PATH, or the given path).
    Spawn(Option<PathBuf>),
    /// Host a gRPC server in-process that viewers connect to (`bind`: address or port).
    Serve { bind: String },
    /// Log nothing.
    Disabled,
}

/// How a cloud is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudColour {
    /// By canonical part (class ids through the annotation context).
    Part,
    /// By person instance.
    Person,
    /// By the sampled camera colour.
    Rgb,
}

/// A part ellipsoid (seed 003 §IV-C collision representation).
#[derive(Clone, Debug, PartialEq)]
pub struct VizEllipsoid {
    pub part: Part,
    pub centre_world: Point3,
    /// Half axes in metres, along the columns of `world_from_axes`' rotation.
    pub half_sizes_m: [f64; 3],
    pub world_from_axes: Isometry3,
}

/// A thin handle on a Rerun recording stream.
pub struct Viz {
    rec: RecordingStream,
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

/// Display colour of person `k` (grey for "no person").
pub fn person_colour(k: u16) -> [u8; 3] {
    if k == crate::cloud::NO_PERSON {
        [128, 128, 128]
    } else {
        PERSON_COLOURS[k as usize % PERSON_COLOURS.len()]
    }
}

fn pinhole(cam: &PinholeCamera) -> rerun::Pinhole {
    rerun::Pinhole::from_focal_length_and_resolution([cam.fx as f32, cam.fy as f32], [cam.width as f32, cam.height as f32])
        .with_principal_point([cam.cx as f32 + 0.5, cam.cy as f32 + 0.5])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF)
        .with_image_plane_distance(0.3)
}

fn transform(iso: &Isometry3) -> rerun::Transform3D {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    rerun::Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]),
    )
}

/// One frame set for the viewer, in plain types.
pub struct VizFrame<'a> {
    pub frame: usize,
    pub timestamp_s: Option<f64>,
    pub views: Vec<VizView<'a>>,
    pub scene_cloud: &'a [LabelledPoint],
    pub persons: Vec<VizPerson<'a>>,
    pub scalars: Vec<(&'a str, f64)>,
    pub notes: Vec<VizNote>,
}
pub struct VizView<'a> {
    pub camera_id: &'a str,
    pub color: Option<&'a RgbImage>,
    pub labels: Option<&'a LabelImage>,
    pub depth: Option<&'a DepthImage>,
    pub depth_units_per_m: f64,
    pub boxes: Vec<VizBox2d>,
}
pub struct VizBox2d {
    pub box_px: [f32; 4],
    pub track_id: Option<u32>,
    pub score: f32,
}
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
pub struct VizMesh<'a> {
    pub vertices: &'a [Point3],
    pub faces: &'a [[u32; 3]],
    pub vertex_parts: &'a [Part],
}
pub struct VizSkeleton {
    pub joints: Vec<Point3>,
    pub parents: Vec<Option<usize>>,
}
pub struct VizNote {
    pub text: String,
    pub warn: bool,
}

impl Viz {
    /// Opens a recording stream to `sinks` (interim: the first sink only).
    pub fn new(app_id: &'static str, sinks: &[VizSink]) -> Result<Viz, VizError> {
        Self::new_one(app_id, sinks.first().unwrap_or(&VizSink::Disabled))
    }

    pub fn log_setup(&self, rig: &Rig, _world_up: [f64; 3]) -> Result<(), VizError> {
        self.log_rig(rig)
    }

    pub fn serve_url(&self) -> Option<String> {
        None
    }

    pub fn close(self) -> Result<(), VizError> {
        self.flush()
    }

    pub fn log_frame(&self, f: &VizFrame) -> Result<(), VizError> {
        self.set_frame(f.frame, f.timestamp_s);
        for v in &f.views {
            let base = format!("world/cameras/{}", v.camera_id);
            if let Some(img) = v.color {
                let e = format!("{base}/image");
                self.rec
                    .log(e.as_str(), &rerun::Image::from_rgb24(img.data.clone(), [img.width, img.height]))
                    .map_err(|err| log_err(&e, err))?;
            }
        }
        self.log_cloud("world/cloud", f.scene_cloud, CloudColour::Part, 0.008)?;
        self.clear("world/persons")?;
        for p in &f.persons {
            let base = format!("world/persons/{}", p.track_id);
            self.log_cloud(&format!("{base}/cloud"), p.cloud, CloudColour::Person, 0.006)?;
            self.log_centroids(&format!("{base}/centroids"), &p.centroids)?;
            self.log_ellipsoids(&format!("{base}/ellipsoids"), &p.ellipsoids)?;
            self.log_box(
                &format!("{base}/box"),
                &p.box_min,
                &p.box_max,
                &format!("person {}", p.track_id),
                person_colour(p.track_id as u16),
            )?;
            if let Some(m) = &p.mesh {
                self.log_mesh(&format!("{base}/mesh"), m.vertices, m.faces, Some(m.vertex_parts))?;
            }
        }
        let text: Vec<&str> = f.notes.iter().map(|n| n.text.as_str()).collect();
        self.log_text("report", &text.join("\n"), f.notes.iter().any(|n| n.warn))
    }

    /// Opens a recording stream to one sink.
    fn new_one(app_id: &'static str, sink: &VizSink) -> Result<Viz, VizError> {
        let b = RecordingStreamBuilder::new(app_id);
        let err = |s: &str, e: rerun::RecordingStreamError| VizError::Sink {
            sink: s.to_owned(),
            message: e.to_string(),
        };
        let rec = match sink {
            VizSink::File(p) => b.save(p).map_err(|e| err(&p.display().to_string(), e))?,
            VizSink::Connect(url) => b.connect_grpc_opts(url.clone()).map_err(|e| err(url, e))?,
            VizSink::Spawn(exe) => {
                let mut opts = rerun::SpawnOptions::default();
                if let Some(exe) = exe {
                    opts.executable_path = Some(exe.display().to_string());
                }
                b.spawn_opts(&opts).map_err(|e| err("spawned viewer", e))?
            }
            VizSink::Disabled | VizSink::Serve { .. } => b.enabled(false).buffered().map_err(|e| err("disabled", e))?,
        };
        let viz = Viz { rec };
        viz.log_part_annotations()?;
        Ok(viz)
    }

    /// Convenience: an `.rrd` file sink.
    pub fn to_file(app_id: &'static str, path: &Path) -> Result<Viz, VizError> {
        Self::new(app_id, &[VizSink::File(path.to_owned())])
    }

    fn log_part_annotations(&self) -> Result<(), VizError> {
        let classes: Vec<rerun::datatypes::ClassDescription> = Part::ALL
            .iter()
            .map(|p| {
                let [r, g, b] = p.colour();
                (p.id() as u16, p.name(), rerun::datatypes::Rgba32::from_rgb(r, g, b)).into()
            })
            .collect();
        self.rec
            .log_static("world", &rerun::AnnotationContext::new(classes))
            .map_err(|e| log_err("world", e))?;
        self.rec
            .log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| log_err("world", e))
    }

    /// Logs the rig (static): camera poses and pinholes, colour and depth cameras.
    pub fn log_rig(&self, rig: &Rig) -> Result<(), VizError> {
        for cam in &rig.cameras {
            let base = format!("world/cameras/{}", cam.id);
            self.rec
                .log_static(base.as_str(), &transform(&cam.world_from_color))
                .map_err(|e| log_err(&base, e))?;
            self.rec
                .log_static(base.as_str(), &pinhole(&cam.color))
                .map_err(|e| log_err(&base, e))?;
            let d = format!("{base}/depth");
            self.rec
                .log_static(d.as_str(), &transform(&cam.color_from_depth))
                .map_err(|e| log_err(&d, e))?;
            self.rec.log_static(d.as_str(), &pinhole(&cam.depth)).map_err(|e| log_err(&d, e))?;
        }
        Ok(())
    }

    /// Sets the current frame (and the recording time when known).
    pub fn set_frame(&self, frame: usize, timestamp_s: Option<f64>) {
        self.rec.set_time_sequence("frame", frame as i64);
        if let Some(t) = timestamp_s {
            self.rec.set_duration_secs("time", t);
        }
    }

    /// Logs one camera's images for the current frame. Any of them may be missing.
    pub fn log_camera_images(
        &self,
        cam: &RgbdCamera,
        color: Option<&RgbImage>,
        depth: Option<&DepthImage>,
        parts: Option<&LabelImage>,
        boxes_px: &[[f32; 4]],
    ) -> Result<(), VizError> {
        let base = format!("world/cameras/{}", cam.id);
        if let Some(img) = color {
            let e = format!("{base}/image");
            self.rec
                .log(e.as_str(), &rerun::Image::from_rgb24(img.data.clone(), [img.width, img.height]))
                .map_err(|err| log_err(&e, err))?;
        }
        if let Some(lbl) = parts {
            let e = format!("{base}/parts");
            let fmt = rerun::datatypes::ImageFormat::segmentation([lbl.width, lbl.height], rerun::datatypes::ChannelDatatype::U8);
            self.rec
                .log(e.as_str(), &rerun::SegmentationImage::new(lbl.data.clone(), fmt).with_opacity(0.5))
                .map_err(|err| log_err(&e, err))?;
        }
        let e = format!("{base}/boxes");
        let mins: Vec<[f32; 2]> = boxes_px.iter().map(|b| [b[0], b[1]]).collect();
        let sizes: Vec<[f32; 2]> = boxes_px.iter().map(|b| [b[2] - b[0], b[3] - b[1]]).collect();
        self.rec
            .log(e.as_str(), &rerun::Boxes2D::from_mins_and_sizes(mins, sizes))
            .map_err(|err| log_err(&e, err))?;
        if let Some(d) = depth {
            let e = format!("{base}/depth/depth");
            let bytes: Vec<u8> = d.data.iter().flat_map(|v| v.to_le_bytes()).collect();
            self.rec
                .log(
                    e.as_str(),
                    &rerun::DepthImage::from_gray16(bytes, [d.width, d.height]).with_meter(cam.depth_units_per_m as f32),
                )
                .map_err(|err| log_err(&e, err))?;
        }
        Ok(())
    }

    /// Logs a labelled cloud at `entity` (e.g. `world/cloud`).
    pub fn log_cloud(&self, entity: &str, points: &[LabelledPoint], colour: CloudColour, radius_m: f32) -> Result<(), VizError> {
        let positions: Vec<[f32; 3]> = points.iter().map(|p| p.p_world).collect();
        let mut arch = rerun::Points3D::new(positions).with_radii([radius_m]);
        arch = match colour {
            CloudColour::Part => arch.with_class_ids(points.iter().map(|p| p.part as u16)),
            CloudColour::Person => arch.with_colors(points.iter().map(|p| {
                let [r, g, b] = person_colour(p.person);
                rerun::Color::from_rgb(r, g, b)
            })),
            CloudColour::Rgb => arch.with_colors(points.iter().map(|p| rerun::Color::from_rgb(p.rgb[0], p.rgb[1], p.rgb[2]))),
        };
        self.rec.log(entity, &arch).map_err(|e| log_err(entity, e))
    }

    /// Logs a person's part centroids (labelled points) at `entity`.
    pub fn log_centroids(&self, entity: &str, centroids: &[(Part, Point3)]) -> Result<(), VizError> {
        let arch = rerun::Points3D::new(centroids.iter().map(|(_, p)| [p.x as f32, p.y as f32, p.z as f32]))
            .with_class_ids(centroids.iter().map(|(part, _)| part.id() as u16))
            .with_labels(centroids.iter().map(|(part, _)| part.name()))
            .with_radii([0.02f32]);
        self.rec.log(entity, &arch).map_err(|e| log_err(entity, e))
    }

    /// Logs part ellipsoids at `entity`.
    pub fn log_ellipsoids(&self, entity: &str, ellipsoids: &[VizEllipsoid]) -> Result<(), VizError> {
        let centres: Vec<[f32; 3]> = ellipsoids
            .iter()
            .map(|e| [e.centre_world.x as f32, e.centre_world.y as f32, e.centre_world.z as f32])
            .collect();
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
        self.rec.log(entity, &arch).map_err(|e| log_err(entity, e))
    }

    /// Logs an axis-aligned 3D box (min, max corners in the world).
    pub fn log_box(&self, entity: &str, min: &Point3, max: &Point3, label: &str, colour: [u8; 3]) -> Result<(), VizError> {
        let arch = rerun::Boxes3D::from_mins_and_sizes(
            [[min.x as f32, min.y as f32, min.z as f32]],
            [[(max.x - min.x) as f32, (max.y - min.y) as f32, (max.z - min.z) as f32]],
        )
        .with_labels([label])
        .with_colors([rerun::Color::from_rgb(colour[0], colour[1], colour[2])]);
        self.rec.log(entity, &arch).map_err(|e| log_err(entity, e))
    }

    /// Logs a triangle mesh, coloured by part when `vertex_parts` is given.
    pub fn log_mesh(&self, entity: &str, vertices: &[Point3], faces: &[[u32; 3]], vertex_parts: Option<&[Part]>) -> Result<(), VizError> {
        let mut arch =
            rerun::Mesh3D::new(vertices.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32])).with_triangle_indices(faces.iter().copied());
        if let Some(parts) = vertex_parts {
            arch = arch.with_vertex_colors(parts.iter().map(|p| {
                let [r, g, b] = p.colour();
                rerun::Color::from_rgb(r, g, b)
            }));
        }
        self.rec.log(entity, &arch).map_err(|e| log_err(entity, e))
    }

    /// Logs a line of text (a frame report, a camera failure).
    pub fn log_text(&self, entity: &str, text: &str, warn: bool) -> Result<(), VizError> {
        let level = if warn {
            rerun::TextLogLevel::WARN
        } else {
            rerun::TextLogLevel::INFO
        };
        self.rec
            .log(entity, &rerun::TextLog::new(text).with_level(level))
            .map_err(|e| log_err(entity, e))
    }

    /// Clears an entity subtree (e.g. persons that left the scene).
    pub fn clear(&self, entity: &str) -> Result<(), VizError> {
        self.rec.log(entity, &rerun::Clear::recursive()).map_err(|e| log_err(entity, e))
    }

    /// Flushes buffered data to the sink (call before exit).
    pub fn flush(&self) -> Result<(), VizError> {
        self.rec.flush_blocking().map_err(|e| VizError::Sink {
            sink: "flush".into(),
            message: e.to_string(),
        })
    }
}
