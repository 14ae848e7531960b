//! Tracking people across frame sets: every fused person gets a track id that stays the same
//! while they are in view. A person is matched to the live track whose last body centroid is
//! nearest (one-to-one, nearest pairs first) within `max_distance_m`; an unmatched person starts
//! a new track; a track unseen for more than `max_missed_frames` frame sets ends.

use crate::body::BodyParams;
use crate::cloud::NO_PERSON;
use crate::geom::Point3;
use serde::{Deserialize, Serialize};

/// A track id: stable across frame sets while the person is in view. It is also the person id
/// written into clouds (`person` of a point), so it never equals [`NO_PERSON`].
pub type TrackId = u16;

/// Tracker settings (`tracking` in the pipeline config).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackConfig {
    /// A person continues a track whose last body centroid is within this distance (m).
    pub max_distance_m: f64,
    /// A track survives this many frame sets without its person before it ends.
    pub max_missed_frames: usize,
    /// The fit of a person is warm-started from its track's previous fit when the track was
    /// seen in the previous frame set and its centroid moved less than this (m).
    pub warm_start_max_distance_m: f64,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig {
            max_distance_m: 0.5,
            max_missed_frames: 15,
            warm_start_max_distance_m: 0.3,
        }
    }
}

impl TrackConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_distance_m.is_finite() && self.max_distance_m > 0.0) {
            return Err(format!("max_distance_m: must be a positive length, got {}", self.max_distance_m));
        }
        if !(self.warm_start_max_distance_m.is_finite() && self.warm_start_max_distance_m >= 0.0) {
            return Err(format!(
                "warm_start_max_distance_m: must be a non-negative length, got {}",
                self.warm_start_max_distance_m
            ));
        }
        Ok(())
    }
}

/// One live track.
#[derive(Clone, Debug)]
pub struct Track {
    pub id: TrackId,
    /// Body centroid when last seen (world).
    pub centroid: Point3,
    /// Frame sets since it was last seen (0: seen in the latest).
    pub missed: usize,
    /// Its last successful fit, and whether that fit is from the latest frame set it was seen in.
    pub fit: Option<BodyParams>,
    /// Frame sets it has been seen in.
    pub age: usize,
}

/// The tracks of a running pipeline.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    cfg: TrackConfig,
    tracks: Vec<Track>,
    next_id: TrackId,
}

impl Tracker {
    pub fn new(cfg: TrackConfig) -> Tracker {
        Tracker {
            cfg,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Assigns a track id to each person (body centroids in this frame set, in order) and ages
    /// the tracks nobody continued. Returns, per person, the track id and the track's previous
    /// fit when it may warm-start this one.
    pub fn assign(&mut self, centroids: &[Point3]) -> Vec<(TrackId, Option<BodyParams>)> {
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, c) in centroids.iter().enumerate() {
            for (t, tr) in self.tracks.iter().enumerate() {
                let d = (tr.centroid - c).norm();
                if d <= self.cfg.max_distance_m {
                    pairs.push((d, i, t));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut of_person: Vec<Option<usize>> = vec![None; centroids.len()];
        let mut taken = vec![false; self.tracks.len()];
        for (_, i, t) in pairs {
            if of_person[i].is_none() && !taken[t] {
                of_person[i] = Some(t);
                taken[t] = true;
            }
        }
        let mut out = Vec::with_capacity(centroids.len());
        for (i, c) in centroids.iter().enumerate() {
            match of_person[i] {
                Some(t) => {
                    let tr = &mut self.tracks[t];
                    let warm = (tr.missed == 0 && (tr.centroid - c).norm() < self.cfg.warm_start_max_distance_m)
                        .then(|| tr.fit.clone())
                        .flatten();
                    tr.centroid = *c;
                    tr.missed = 0;
                    tr.age += 1;
                    out.push((tr.id, warm));
                }
                None => {
                    let id = self.new_id();
                    self.tracks.push(Track {
                        id,
                        centroid: *c,
                        missed: 0,
                        fit: None,
                        age: 1,
                    });
                    taken.push(true);
                    out.push((id, None));
                }
            }
        }
        for (t, tr) in self.tracks.iter_mut().enumerate() {
            if !taken[t] {
                tr.missed += 1;
                tr.fit = None;
            }
        }
        let max_missed = self.cfg.max_missed_frames;
        self.tracks.retain(|t| t.missed <= max_missed);
        out
    }

    /// Records this frame set's fit of a track (None: the fit failed or did not run).
    pub fn set_fit(&mut self, id: TrackId, fit: Option<BodyParams>) {
        if let Some(t) = self.tracks.iter_mut().find(|t| t.id == id) {
            t.fit = fit;
        }
    }

    /// The next free id (ids wrap after 65 534 tracks, skipping live ones and [`NO_PERSON`]).
    fn new_id(&mut self) -> TrackId {
        loop {
            let id = self.next_id;
            self.next_id = if self.next_id >= NO_PERSON - 1 { 0 } else { self.next_id + 1 };
            if !self.tracks.iter().any(|t| t.id == id) {
                return id;
            }
        }
    }
}
