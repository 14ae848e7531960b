//! Grouping view results that arrive over the network into frame sets (the fusion node's
//! synchroniser). Plain Rust, no networking: the fusion node feeds it arrivals and the clock.
//!
//! A view belongs to the pending frame set whose timestamp is within `tolerance_s` of its own
//! (views without a timestamp are keyed by their frame index). A frame set is released
//! - at once when every rig camera has delivered,
//! - when `deadline_s` has passed since its first view arrived (it is fused with what came;
//!   each missing camera is counted as *absent*),
//! - when a newer frame set is released (frame sets leave in timestamp order; a camera that has
//!   moved on will not deliver the older one),
//! - or when more than `max_pending` frame sets are open (the oldest goes first).
//!
//! A view for a frame set already released (or older than the last one released) is *late*: it
//! is counted for its camera and dropped, never fused into a later set. A second view of the
//! same camera for one frame set is a *duplicate* and dropped.

use crate::pipeline::ViewResult;
use serde::Serialize;
use std::time::{Duration, Instant};

/// How views are grouped into frame sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupConfig {
    /// Views whose timestamps differ by at most this much are one frame set (seconds).
    pub tolerance_s: f64,
    /// A frame set is fused this long after its first view arrived, complete or not (seconds).
    pub deadline_s: f64,
    /// At most this many frame sets wait for their views at once.
    pub max_pending: usize,
}

impl Default for GroupConfig {
    fn default() -> Self {
        GroupConfig {
            tolerance_s: 0.010,
            deadline_s: 0.5,
            max_pending: 8,
        }
    }
}

/// One view as it arrived.
#[derive(Debug)]
pub struct Arrival {
    pub view: ViewResult,
    pub received: Instant,
    /// When the camera node took the frame (Unix time, ns), from the message's stamp.
    pub capture_unix_ns: Option<u64>,
}

/// A frame set released for fusion.
#[derive(Debug)]
pub struct ReadySet {
    /// The grouper's own count of released frame sets (0, 1, …).
    pub index: usize,
    pub timestamp_s: f64,
    /// Views in rig camera order.
    pub views: Vec<ViewResult>,
    /// Rig indices of the cameras that did not deliver.
    pub missing: Vec<usize>,
    /// When its first view arrived.
    pub first_received: Instant,
    /// The earliest capture time among its views (Unix ns), when stamped.
    pub capture_unix_ns: Option<u64>,
    /// Why it was released.
    pub release: Release,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Release {
    Complete,
    Deadline,
    /// A newer frame set was released first.
    Superseded,
    /// Too many frame sets were open.
    Overflow,
    /// The node was stopping.
    Flush,
}

/// Per-camera counts of what the grouper saw.
#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct CameraCounts {
    /// Views taken into a frame set.
    pub fused: usize,
    /// Views that came after their frame set was released.
    pub late: usize,
    /// Frame sets released without a view of this camera.
    pub absent: usize,
    /// Second views of one camera for one frame set.
    pub duplicate: usize,
}

struct Pending {
    timestamp_s: f64,
    views: Vec<Option<ViewResult>>,
    first_received: Instant,
    capture_unix_ns: Option<u64>,
}

/// The synchroniser (see the module doc).
pub struct FrameGrouper {
    cfg: GroupConfig,
    /// Open frame sets, oldest first.
    pending: Vec<Pending>,
    last_released_s: Option<f64>,
    next_index: usize,
    counts: Vec<CameraCounts>,
}

impl FrameGrouper {
    pub fn new(num_cameras: usize, cfg: GroupConfig) -> FrameGrouper {
        FrameGrouper {
            cfg,
            pending: Vec::new(),
            last_released_s: None,
            next_index: 0,
            counts: vec![CameraCounts::default(); num_cameras],
        }
    }

    /// Counts per rig camera so far.
    pub fn counts(&self) -> &[CameraCounts] {
        &self.counts
    }

    /// Frame sets waiting for views.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The time key of a view: its timestamp, else its frame index.
    fn key_of(v: &ViewResult) -> f64 {
        v.timestamp_s.unwrap_or(v.frame as f64)
    }

    /// Takes one view (its camera index must be a rig camera: check it first); returns the frame
    /// sets this releases, oldest first.
    pub fn push(&mut self, a: Arrival) -> Vec<ReadySet> {
        let cam = a.view.camera_index;
        let n = self.counts.len();
        if cam >= n {
            return Vec::new();
        }
        let t = Self::key_of(&a.view);
        let tol = self.cfg.tolerance_s;
        if self.last_released_s.is_some_and(|last| t <= last + tol) {
            self.counts[cam].late += 1;
            return Vec::new();
        }
        let slot = match self.pending.iter().position(|p| (p.timestamp_s - t).abs() <= tol) {
            Some(k) => k,
            None => {
                let k = self.pending.partition_point(|p| p.timestamp_s < t);
                self.pending.insert(
                    k,
                    Pending {
                        timestamp_s: t,
                        views: (0..n).map(|_| None).collect(),
                        first_received: a.received,
                        capture_unix_ns: None,
                    },
                );
                k
            }
        };
        let p = &mut self.pending[slot];
        if p.views[cam].is_some() {
            self.counts[cam].duplicate += 1;
            return Vec::new();
        }
        p.capture_unix_ns = match (p.capture_unix_ns, a.capture_unix_ns) {
            (Some(x), Some(y)) => Some(x.min(y)),
            (x, y) => x.or(y),
        };
        p.views[cam] = Some(a.view);
        let mut out = Vec::new();
        if p.views.iter().all(Option::is_some) {
            self.release_through(slot, Release::Complete, &mut out);
        }
        while self.pending.len() > self.cfg.max_pending.max(1) {
            self.release_through(0, Release::Overflow, &mut out);
        }
        out
    }

    /// The frame sets whose deadline has passed at `now`, oldest first.
    pub fn poll(&mut self, now: Instant) -> Vec<ReadySet> {
        let deadline = Duration::from_secs_f64(self.cfg.deadline_s.max(0.0));
        let mut out = Vec::new();
        if let Some(last_due) = self
            .pending
            .iter()
            .rposition(|p| now.saturating_duration_since(p.first_received) >= deadline)
        {
            self.release_through(last_due, Release::Deadline, &mut out);
        }
        out
    }

    /// When the next deadline falls (None: nothing pending).
    pub fn next_deadline(&self) -> Option<Instant> {
        let deadline = Duration::from_secs_f64(self.cfg.deadline_s.max(0.0));
        self.pending.iter().map(|p| p.first_received + deadline).min()
    }

    /// Everything still open, oldest first (when the node stops).
    pub fn flush(&mut self) -> Vec<ReadySet> {
        let mut out = Vec::new();
        if !self.pending.is_empty() {
            self.release_through(self.pending.len() - 1, Release::Flush, &mut out);
        }
        out
    }

    /// Releases pending sets 0..=k (older ones as superseded, set k for `why`).
    fn release_through(&mut self, k: usize, why: Release, out: &mut Vec<ReadySet>) {
        let taken: Vec<Pending> = self.pending.drain(..=k).collect();
        let last = taken.len() - 1;
        for (j, p) in taken.into_iter().enumerate() {
            let release = if j == last { why } else { Release::Superseded };
            out.push(self.finish(p, release));
        }
    }

    fn finish(&mut self, p: Pending, release: Release) -> ReadySet {
        let mut views = Vec::new();
        let mut missing = Vec::new();
        for (cam, v) in p.views.into_iter().enumerate() {
            match v {
                Some(v) => {
                    self.counts[cam].fused += 1;
                    views.push(v);
                }
                None => {
                    self.counts[cam].absent += 1;
                    missing.push(cam);
                }
            }
        }
        self.last_released_s = Some(self.last_released_s.map_or(p.timestamp_s, |l| l.max(p.timestamp_s)));
        let index = self.next_index;
        self.next_index += 1;
        ReadySet {
            index,
            timestamp_s: p.timestamp_s,
            views,
            missing,
            first_received: p.first_received,
            capture_unix_ns: p.capture_unix_ns,
            release,
        }
    }
}
