//! A frame result as the viewer's plain [`VizFrame`] (the `viz` adapter logs it): camera views
//! with boxes coloured by the track they went to, persons by track id with their fitted mesh and
//! skeleton, per-frame scalars as time series, and the frame's notes.

use crate::body::BodyModel;
use crate::calib::Rig;
use crate::cloud::LabelledPoint;
use crate::parts::Part;
use crate::pipeline::FrameResult;
use crate::viz::{VizBox2d, VizEllipsoid, VizFrame, VizMesh, VizNote, VizPerson, VizSkeleton, VizView};

/// Builds the viewer's frame from `r` (`scene_cloud`: the cloud written for the frame).
/// `box_margin_m`: fusion's growth of the person boxes (drawn grown, as fusion uses them).
pub fn viz_frame<'a>(
    r: &'a FrameResult,
    rig: &'a Rig,
    model: Option<&'a BodyModel>,
    scene_cloud: &'a [LabelledPoint],
    box_margin_m: f64,
    dropped: usize,
) -> VizFrame<'a> {
    let views = r
        .views
        .iter()
        .enumerate()
        .filter_map(|(i, v)| {
            let cam = rig.cameras.get(v.camera_index)?;
            let images = r.images.get(i);
            Some(VizView {
                camera_id: &cam.id,
                color: images.and_then(|m| m.color.as_ref()),
                labels: images.and_then(|m| m.labels.as_ref()),
                depth: images.and_then(|m| m.depth.as_ref()),
                depth_units_per_m: cam.depth_units_per_m,
                boxes: v
                    .detections
                    .iter()
                    .enumerate()
                    .map(|(d, b)| VizBox2d {
                        box_px: b.box_px,
                        track_id: track_of_detection(r, v.camera_index, d),
                        score: b.score,
                    })
                    .collect(),
            })
        })
        .collect();
    let persons = r.fusion.persons.iter().map(|p| person(r, p, model, box_margin_m)).collect();
    let t = &r.report.times;
    let mut scalars = vec![
        ("persons", r.report.persons as f64),
        ("time/parse_ms", t.parse_ms),
        ("time/backproject_ms", t.backproject_ms),
        ("time/fuse_ms", t.fuse_ms),
        ("time/fit_ms", t.fit_ms),
        ("time/frame_ms", t.total_ms),
        ("dropped_frames", dropped as f64),
    ];
    let residuals: Vec<f64> = r.report.fits.iter().filter(|f| f.ok).map(|f| f.residual_median_mm).collect();
    if !residuals.is_empty() {
        scalars.push(("fit/residual_median_mm", residuals.iter().sum::<f64>() / residuals.len() as f64));
    }
    VizFrame {
        frame: r.report.frame,
        timestamp_s: r.report.timestamp_s,
        views,
        scene_cloud,
        persons,
        scalars,
        notes: notes(r),
    }
}

/// The track a view's detection went to: the person whose merged box holds a part centre
/// Algorithm 1 gave that detection.
fn track_of_detection(r: &FrameResult, camera_index: usize, detection: usize) -> Option<u32> {
    r.fusion.persons.iter().find_map(|p| {
        p.bbox
            .centres
            .iter()
            .any(|c| c.camera_index as usize == camera_index && c.detection == detection)
            .then_some(p.id as u32)
    })
}

fn person<'a>(r: &'a FrameResult, p: &'a crate::fuse::PersonOutput, model: Option<&'a BodyModel>, margin_m: f64) -> VizPerson<'a> {
    let m = crate::geom::Vector3::repeat(margin_m);
    let fit = r.fit_of(p.id);
    let (mesh, skeleton) = match (fit, model) {
        (Some(f), Some(m)) => (
            Some(VizMesh {
                vertices: &f.output.vertices,
                faces: m.faces(),
                vertex_parts: m.vertex_parts(),
            }),
            Some(VizSkeleton {
                joints: f.output.joints.clone(),
                parents: m.parents().to_vec(),
            }),
        ),
        _ => (None, None),
    };
    VizPerson {
        track_id: p.id as u32,
        cloud: &p.cloud.points,
        centroids: p
            .centroids
            .iter()
            .filter_map(|c| Part::from_u8(c.part).map(|q| (q, c.p_world)))
            .collect(),
        ellipsoids: p
            .ellipsoids
            .iter()
            .filter_map(|e| {
                Part::from_u8(e.part).map(|part| VizEllipsoid {
                    part,
                    centre_world: e.centre,
                    half_sizes_m: e.semi_axes_m,
                    world_from_axes: ellipsoid_pose(e),
                })
            })
            .collect(),
        box_min: p.bbox.p_min - m,
        box_max: p.bbox.p_max + m,
        mesh,
        skeleton,
    }
}

/// A right-handed world_from_axes rotation for an ellipsoid's principal axes.
fn ellipsoid_pose(e: &crate::fuse::PartEllipsoid) -> crate::geom::Isometry3 {
    let mut r = crate::geom::Matrix3::from_columns(&e.axes);
    if r.determinant() < 0.0 {
        r.set_column(2, &(-e.axes[2]));
    }
    crate::geom::isometry_from_rt(&r, &e.centre.coords)
}

fn notes(r: &FrameResult) -> Vec<VizNote> {
    let mut out = vec![VizNote {
        text: format!(
            "frame {}: {} person(s), tracks {:?}",
            r.report.frame, r.report.persons, r.report.tracks
        ),
        warn: false,
    }];
    for c in &r.report.cameras {
        for n in &c.notes {
            out.push(VizNote {
                text: format!("camera {}: {n}", c.camera_id),
                warn: true,
            });
        }
    }
    out.extend(r.report.notes.iter().map(|n| VizNote {
        text: n.clone(),
        warn: false,
    }));
    out
}
