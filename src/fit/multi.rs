//! Several persons of one frame: independent fits in parallel (rayon), then a second,
//! warm-started round for every person whose body overlaps another's, with a penetration
//! penalty against the others' first-round bodies (seed 001 §6.1's idea, one Jacobi round).

use super::sample::vertex_normals;
use super::{FitConfig, FitError, FitResult, Fitter, FreeSpace, OtherBody};
use crate::body::{BodyModel, BodyParams};
use crate::cloud::LabelledPoint;
use crate::geom::{Point3, Vector3};
use crate::parts::Part;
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

/// Limb points moved from the person fusion gave them to (`from`) to another (`to`) before the
/// final fits: points of a limb part that `from`'s fit leaves unexplained and that `to`, who has
/// none of that part, reaches (see [`fit_frame_with`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LimbClaim {
    pub from: u16,
    pub to: u16,
    /// Canonical part id.
    pub part: u8,
    /// The moved points (world frame).
    pub points: Vec<[f32; 3]>,
}

impl std::fmt::Display for LimbClaim {
    /// The claim in words (run reports, `bodyfuse fit`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} points of person {}'s {} given to person {} (unexplained by person {}'s fit; person {} had none of that part)",
            self.points.len(),
            self.from,
            Part::from_u8(self.part).map(|p| p.name()).unwrap_or("?"),
            self.to,
            self.from,
            self.to
        )
    }
}

/// The fits of one frame.
#[derive(Debug)]
pub struct FrameFit {
    /// Per person (input order): the id and its fit or why it failed.
    pub persons: Vec<(u16, Result<FitResult, FitError>)>,
    /// Persons re-fitted with the penetration penalty.
    pub refitted_for_contact: usize,
    /// Limb points moved between persons (the fits are of the clouds after the moves).
    pub claims: Vec<LimbClaim>,
    /// Per person (input order): its points after the claims, where they changed.
    moved: Vec<Option<Vec<LabelledPoint>>>,
    pub time_ms: f64,
}

impl FrameFit {
    /// The points the fit of person `i` (input order) used, in the order of its
    /// `refined_labels`: `inputs[i]`'s, or the set after the limb claims.
    pub fn points_of<'a>(&'a self, i: usize, inputs: &'a [PersonInput]) -> &'a [LabelledPoint] {
        match self.moved.get(i) {
            Some(Some(p)) => p,
            _ => inputs.get(i).map(|p| p.points.as_slice()).unwrap_or(&[]),
        }
    }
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

/// Limb parts in the order a chain is claimed (a lower leg's claim can anchor its foot's).
const LIMB_ORDER: [Part; 12] = [
    Part::UpperArmLeft,
    Part::UpperArmRight,
    Part::UpperLegLeft,
    Part::UpperLegRight,
    Part::LowerArmLeft,
    Part::LowerArmRight,
    Part::LowerLegLeft,
    Part::LowerLegRight,
    Part::HandLeft,
    Part::HandRight,
    Part::FootLeft,
    Part::FootRight,
];

/// Fewer points of a part than this and a person has not been seen to have it.
const UNSEEN_PART_POINTS: usize = 20;

/// A claim moves at least this many points (~100 cm² of surface at the fusion's 1 cm voxels):
/// a wrong claim costs a cold re-fit of a person, a small right one gains little. Smaller claims
/// are mostly a noisy parser's stray labels.
const MIN_CLAIM_POINTS: usize = 100;

/// The limb claims of a frame: (claimant, donor, part, indices into the donor's points). A
/// donor's points of limb part p that lie farther than `limb_unexplained_m` from the donor's
/// fitted part p go to a claimant that has fewer than [`UNSEEN_PART_POINTS`] points of p, when
/// their centroid is within `limb_claim_reach_m` of the claimant's parent part (its points, or
/// its fitted vertices when it has none) and nearer to it than to the donor's fitted parent
/// part; of them, those nearer the claimant's parent part than the donor's, at least
/// [`MIN_CLAIM_POINTS`].
fn claim_limbs(fitter: &Fitter, persons: &[PersonInput], fits: &[Result<FitResult, FitError>]) -> Vec<(usize, usize, u8, Vec<usize>)> {
    let cfg = fitter.config();
    let vparts = fitter.model().vertex_parts();
    let n = persons.len();
    if n < 2 {
        return Vec::new();
    }
    // A parser without sides labels both limbs with the left part: a limb's points are then
    // explained by either side's fitted part.
    let unsided = persons.iter().all(|p| {
        p.points
            .iter()
            .all(|q| Part::from_u8(q.part).is_none_or(|x| x.side() != crate::parts::Side::Right))
    });
    // Points per person and part, counted once.
    let counts: Vec<[usize; crate::parts::NUM_PARTS]> = persons
        .iter()
        .map(|p| {
            let mut c = [0usize; crate::parts::NUM_PARTS];
            for q in &p.points {
                if let Some(e) = c.get_mut(q.part as usize) {
                    *e += 1;
                }
            }
            c
        })
        .collect();
    // A part's fitted vertices.
    let verts_of = |i: usize, p: Part| -> Vec<Point3> { fits[i].as_ref().map_or(Vec::new(), |f| part_vertices(f, vparts, p, unsided)) };
    let mut out: Vec<(usize, usize, u8, Vec<usize>)> = Vec::new();
    // Per claimant: the points it has claimed so far, by part (anchors for the next parts).
    let mut claimed: Vec<Vec<(Part, Point3)>> = vec![Vec::new(); n];
    let mut used: Vec<Vec<bool>> = persons.iter().map(|p| vec![false; p.points.len()]).collect();
    for part in LIMB_ORDER {
        let Some(parent) = part.parent() else { continue };
        let lacking = |i: usize, claimed: &[Vec<(Part, Point3)>]| {
            fits[i].is_ok() && counts[i][part as usize] + claimed[i].iter().filter(|c| c.0 == part).count() < UNSEEN_PART_POINTS
        };
        if !(0..n).any(|i| lacking(i, &claimed)) {
            continue;
        }
        for j in 0..n {
            if fits[j].is_err() {
                continue;
            }
            let idx: Vec<usize> = (0..persons[j].points.len())
                .filter(|&k| persons[j].points[k].part == part as u8 && !used[j][k])
                .collect();
            if idx.len() < UNSEEN_PART_POINTS {
                continue;
            }
            let own = verts_of(j, part);
            if own.is_empty() {
                continue;
            }
            let far: Vec<usize> = idx
                .into_iter()
                .filter(|&k| nearest_distance(&own, &persons[j].points[k].point()) > cfg.multi_person.limb_unexplained_m)
                .collect();
            if far.len() < UNSEEN_PART_POINTS {
                continue;
            }
            let centroid = Point3::from(far.iter().map(|&k| persons[j].points[k].point().coords).sum::<Vector3>() / far.len() as f64);
            let donor_parent = verts_of(j, parent);
            let best = (0..n)
                .filter(|&i| i != j && lacking(i, &claimed))
                .filter_map(|i| {
                    let mut anchor: Vec<Point3> = persons[i]
                        .points
                        .iter()
                        .filter(|q| q.part == parent as u8)
                        .map(|q| q.point())
                        .collect();
                    anchor.extend(claimed[i].iter().filter(|c| c.0 == parent).map(|c| c.1));
                    if anchor.len() < UNSEEN_PART_POINTS {
                        anchor = verts_of(i, parent);
                    }
                    let d = nearest_distance(&anchor, &centroid);
                    (d <= cfg.multi_person.limb_claim_reach_m && d < nearest_distance(&donor_parent, &centroid)).then_some((i, d, anchor))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _, anchor)) = best {
                // Of the unexplained points, those nearer the claimant's parent part than the
                // donor's (a few of the donor's own stray labels stay).
                let take: Vec<usize> = far
                    .into_iter()
                    .filter(|&k| {
                        let q = persons[j].points[k].point();
                        nearest_distance(&anchor, &q) < nearest_distance(&donor_parent, &q)
                    })
                    .collect();
                if take.len() < MIN_CLAIM_POINTS {
                    continue;
                }
                for &k in &take {
                    used[j][k] = true;
                    claimed[i].push((part, persons[j].points[k].point()));
                }
                out.push((i, j, part as u8, take));
            }
        }
    }
    out
}

/// The vertices of `fit` on `part` (of `vertex_parts`, the model's), and on its mirrored part
/// too when `either_side`.
fn part_vertices(fit: &FitResult, vertex_parts: &[Part], part: Part, either_side: bool) -> Vec<Point3> {
    fit.output
        .vertices
        .iter()
        .zip(vertex_parts)
        .filter(|(_, vp)| **vp == part || (either_side && **vp == part.mirrored()))
        .map(|(v, _)| *v)
        .collect()
}

/// The distance from `q` to the nearest point of `set` (infinite for an empty set).
fn nearest_distance(set: &[Point3], q: &Point3) -> f64 {
    set.iter().map(|v| (v - q).norm_squared()).fold(f64::INFINITY, f64::min).sqrt()
}

/// Fits every person of a frame in parallel, then re-fits those in contact with a penetration
/// penalty. Only a bad configuration fails the whole frame; a person's failure is per person.
pub fn fit_frame(model: &BodyModel, persons: &[PersonInput], config: &FitConfig) -> Result<FrameFit, FitError> {
    let fitter = Fitter::new(model, config.clone())?;
    Ok(fit_frame_with(&fitter, persons))
}

/// [`fit_frame`] with a [`Fitter`] built once (per model and configuration) for many frames.
pub fn fit_frame_with(fitter: &Fitter, persons: &[PersonInput]) -> FrameFit {
    fit_frame_seen(fitter, persons, None)
}

/// The claimant `i`'s claimed points (part, world position) of `moves`.
fn claims_of(moves: &[(usize, usize, u8, Vec<usize>)], persons: &[PersonInput], i: usize) -> Vec<(u8, Point3)> {
    moves
        .iter()
        .filter(|m| m.0 == i)
        .flat_map(|(_, from, part, idx)| idx.iter().map(move |&k| (*part, persons[*from].points[k].point())))
        .collect()
}

/// A claimant fitted again on `pts` (its points with the claimed ones). From the previous
/// frame's fit first, where there is one: it holds the limb where the last frame's claim put
/// it, and when that fit explains the claimed points (their median distance to its vertices of
/// their part within `limb_unexplained_m`) it is kept. Otherwise from the part centroids as
/// well (the limb must travel to the points, which a robust kernel of a few centimetres would
/// ignore from a warm start), and the lower final objective is kept.
fn refit_claimant(
    fitter: &Fitter,
    pts: &[LabelledPoint],
    warm: Option<&BodyParams>,
    claimed: &[(u8, Point3)],
    i: usize,
    seen: Option<&FreeSpace>,
) -> Result<FitResult, FitError> {
    let warm = match warm.map(|w| fitter.fit_seen(pts, Some(w), &[], i, seen)) {
        Some(Ok(w)) if claims_explained(fitter, &w, claimed) => return Ok(w),
        other => other,
    };
    let cold = fitter.fit_seen(pts, None, &[], i, seen);
    match warm {
        Some(Ok(w)) if cold.as_ref().map_or(true, |c| w.report.final_cost < c.report.final_cost) => Ok(w),
        _ => cold,
    }
}

/// Whether `fit` explains the claimed points: their median distance to its vertices of their
/// part (either side) is within `limb_unexplained_m`.
fn claims_explained(fitter: &Fitter, fit: &FitResult, claimed: &[(u8, Point3)]) -> bool {
    let vparts = fitter.model().vertex_parts();
    let mut of_part: BTreeMap<u8, Vec<Point3>> = BTreeMap::new();
    let mut d: Vec<f64> = claimed
        .iter()
        .map(|(part, q)| {
            let verts = of_part
                .entry(*part)
                .or_insert_with(|| Part::from_u8(*part).map_or(Vec::new(), |w| part_vertices(fit, vparts, w, true)));
            nearest_distance(verts, q)
        })
        .collect();
    if d.is_empty() {
        return false;
    }
    d.sort_by(f64::total_cmp);
    d[d.len() / 2] <= fitter.config().multi_person.limb_unexplained_m
}

/// [`fit_frame_with`] with the frame set's depth views (see [`Fitter::fit_seen`]).
pub fn fit_frame_seen(fitter: &Fitter, persons: &[PersonInput], seen: Option<&FreeSpace>) -> FrameFit {
    let t0 = Instant::now();
    let model = fitter.model();
    let config = fitter.config();
    let first: Vec<Result<FitResult, FitError>> = persons
        .par_iter()
        .enumerate()
        .map(|(i, p)| fitter.fit_seen(&p.points, p.warm_start.as_ref(), &[], i, seen))
        .collect();
    // Unexplained limb points claimed by a person without that limb: the claimant is fitted
    // again from its part centroids (its limb must travel to the points, which a robust kernel
    // of a few centimetres would ignore from this frame's first fit) and, where there is one,
    // from the previous frame's fit, the lower objective kept; the donor from its first fit.
    let moves = if config.multi_person.limb_claim_reach_m > 0.0 {
        claim_limbs(fitter, persons, &first)
    } else {
        Vec::new()
    };
    let mut claims = Vec::new();
    let mut owned: Vec<Option<Vec<LabelledPoint>>> = vec![None; persons.len()];
    let mut first = first;
    if !moves.is_empty() {
        let mut take: Vec<Vec<usize>> = vec![Vec::new(); persons.len()];
        let mut give: Vec<Vec<LabelledPoint>> = vec![Vec::new(); persons.len()];
        for (to, from, part, idx) in &moves {
            let pts: Vec<LabelledPoint> = idx.iter().map(|&k| persons[*from].points[k]).collect();
            claims.push(LimbClaim {
                from: persons[*from].person,
                to: persons[*to].person,
                part: *part,
                points: pts.iter().map(|p| p.p_world).collect(),
            });
            give[*to].extend(pts.iter().map(|p| LabelledPoint {
                person: persons[*to].person,
                ..*p
            }));
            take[*from].extend(idx.iter().copied());
        }
        for i in 0..persons.len() {
            if take[i].is_empty() && give[i].is_empty() {
                continue;
            }
            take[i].sort_unstable();
            let mut pts: Vec<LabelledPoint> = persons[i]
                .points
                .iter()
                .enumerate()
                .filter(|(k, _)| take[i].binary_search(k).is_err())
                .map(|(_, p)| *p)
                .collect();
            pts.append(&mut give[i]);
            owned[i] = Some(pts);
        }
        let claimant: Vec<bool> = (0..persons.len()).map(|i| moves.iter().any(|m| m.0 == i)).collect();
        let refits: Vec<Option<Result<FitResult, FitError>>> = (0..persons.len())
            .into_par_iter()
            .map(|i| {
                let pts = owned[i].as_ref()?;
                Some(if claimant[i] {
                    refit_claimant(fitter, pts, persons[i].warm_start.as_ref(), &claims_of(&moves, persons, i), i, seen)
                } else {
                    match first[i].as_ref() {
                        Ok(f) => fitter.refit(pts, f, &[], i, config.multi_person.contact_outer_iterations, seen),
                        Err(_) => fitter.fit_rounds(pts, None, &[], i, config.multi_person.contact_outer_iterations, true, false),
                    }
                })
            })
            .collect();
        for (f, r) in first.iter_mut().zip(refits) {
            if let Some(r) = r {
                *f = r;
            }
        }
    }
    let points_of = |i: usize| -> &[LabelledPoint] { owned[i].as_deref().unwrap_or(&persons[i].points) };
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
                            fitter.penetrating_vertices(&fi.output.vertices, std::slice::from_ref(bj))
                                >= config.multi_person.contact_min_vertices
                        })
                })
                .collect(),
            _ => Vec::new(),
        })
        .collect();
    let mut refitted = 0;
    let results: Vec<Result<FitResult, FitError>> =
        if config.multi_person.penetration_weight > 0.0 && contacts.iter().any(|c| !c.is_empty()) {
            let second: Vec<Option<Result<FitResult, FitError>>> = (0..persons.len())
                .into_par_iter()
                .map(|i| {
                    if contacts[i].is_empty() {
                        return None;
                    }
                    let first_fit = first[i].as_ref().ok()?;
                    let others: Vec<OtherBody> = contacts[i].iter().filter_map(|&j| bodies[j].clone()).collect();
                    Some(fitter.refit(
                        points_of(i),
                        first_fit,
                        &others,
                        i,
                        config.multi_person.contact_outer_iterations,
                        seen,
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
        claims,
        moved: owned,
        time_ms: t0.elapsed().as_secs_f64() * 1e3,
    }
}
