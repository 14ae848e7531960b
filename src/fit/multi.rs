//! Several persons of one frame: independent fits in parallel (rayon), then a second,
//! warm-started round for every person whose body overlaps another's, with a penetration
//! penalty against the others' first-round bodies (seed 001 §6.1's idea, one Jacobi round).

use super::sample::vertex_normals;
use super::{FitConfig, FitError, FitResult, Fitter, OtherBody};
use crate::body::{BodyModel, BodyParams};
use crate::cloud::LabelledPoint;
use crate::geom::{Point3, Vector3};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::time::Instant;

/// One person's input to [`fit_frame`].
#[derive(Clone, Debug)]
pub struct PersonInput {
    /// The person id (as in [`LabelledPoint::person`]).
    pub person: u16,
    pub points: Vec<LabelledPoint>,
    /// E.g. the previous frame's fit of the same person.
    pub warm_start: Option<BodyParams>,
}

/// The fits of one frame.
#[derive(Debug)]
pub struct FrameFit {
    /// Per person (input order): the id and its fit or why it failed.
    pub persons: Vec<(u16, Result<FitResult, FitError>)>,
    /// Persons re-fitted with the penetration penalty.
    pub refitted_for_contact: usize,
    pub time_ms: f64,
}

/// Groups a cloud's points by person id (points of no person are dropped).
pub fn split_by_person(points: &[LabelledPoint]) -> BTreeMap<u16, Vec<LabelledPoint>> {
    let mut m: BTreeMap<u16, Vec<LabelledPoint>> = BTreeMap::new();
    for p in points {
        if p.person != crate::cloud::NO_PERSON {
            m.entry(p.person).or_default().push(*p);
        }
    }
    m
}

fn aabb(v: &[Point3]) -> (Vector3, Vector3) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in v {
        lo = lo.inf(&p.coords);
        hi = hi.sup(&p.coords);
    }
    (lo, hi)
}

fn overlap(a: &(Vector3, Vector3), b: &(Vector3, Vector3), margin: f64) -> bool {
    (0..3).all(|k| a.0[k] - margin <= b.1[k] && b.0[k] - margin <= a.1[k])
}

/// Fits every person of a frame in parallel, then re-fits those in contact with a penetration
/// penalty. Only a bad configuration fails the whole frame; a person's failure is per person.
pub fn fit_frame(model: &BodyModel, persons: &[PersonInput], config: &FitConfig) -> Result<FrameFit, FitError> {
    let fitter = Fitter::new(model, config.clone())?;
    Ok(fit_frame_with(&fitter, persons))
}

/// [`fit_frame`] with a [`Fitter`] built once (per model and configuration) for many frames.
pub fn fit_frame_with(fitter: &Fitter, persons: &[PersonInput]) -> FrameFit {
    let t0 = Instant::now();
    let model = fitter.model();
    let config = fitter.config();
    let first: Vec<Result<FitResult, FitError>> = persons
        .par_iter()
        .enumerate()
        .map(|(i, p)| fitter.fit(&p.points, p.warm_start.as_ref(), &[], i))
        .collect();
    let boxes: Vec<Option<(Vector3, Vector3)>> = first.iter().map(|r| r.as_ref().ok().map(|f| aabb(&f.output.vertices))).collect();
    let bodies: Vec<Option<OtherBody>> = first
        .iter()
        .map(|r| {
            r.as_ref().ok().map(|f| OtherBody {
                vertices: f.output.vertices.clone(),
                normals: vertex_normals(&f.output.vertices, model.faces()),
            })
        })
        .collect();
    // In contact: the bounding boxes overlap and at least `contact_min_vertices` of one body's
    // anchor vertices lie inside the other (boxes alone overlap for anyone within arm's reach).
    let contacts: Vec<Vec<usize>> = (0..persons.len())
        .into_par_iter()
        .map(|i| match (&boxes[i], first[i].as_ref().ok()) {
            (Some(bi), Some(fi)) => (0..persons.len())
                .filter(|&j| {
                    j != i
                        && boxes[j].as_ref().is_some_and(|bj| overlap(bi, bj, 0.02))
                        && bodies[j].as_ref().is_some_and(|bj| {
                            fitter.penetrating_vertices(&fi.output.vertices, std::slice::from_ref(bj)) >= config.contact_min_vertices
                        })
                })
                .collect(),
            _ => Vec::new(),
        })
        .collect();
    let mut refitted = 0;
    let results: Vec<Result<FitResult, FitError>> = if config.penetration_weight > 0.0 && contacts.iter().any(|c| !c.is_empty()) {
        let second: Vec<Option<Result<FitResult, FitError>>> = (0..persons.len())
            .into_par_iter()
            .map(|i| {
                if contacts[i].is_empty() {
                    return None;
                }
                let first_fit = first[i].as_ref().ok()?;
                let others: Vec<OtherBody> = contacts[i].iter().filter_map(|&j| bodies[j].clone()).collect();
                Some(fitter.fit_rounds(
                    &persons[i].points,
                    Some(&first_fit.params),
                    &others,
                    i,
                    config.contact_outer_iterations,
                    true,
                ))
            })
            .collect();
        first
            .into_iter()
            .zip(second)
            .map(|(a, b)| match b {
                Some(Ok(mut r)) => {
                    refitted += 1;
                    if let Ok(f) = &a {
                        r.report.follows(&f.report);
                    }
                    Ok(r)
                }
                _ => a,
            })
            .collect()
    } else {
        first
    };
    FrameFit {
        persons: persons.iter().map(|p| p.person).zip(results).collect(),
        refitted_for_contact: refitted,
        time_ms: t0.elapsed().as_secs_f64() * 1e3,
    }
}
