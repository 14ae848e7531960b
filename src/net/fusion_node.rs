//! The fusion node: subscribes to every camera node's view results, groups them into frame sets
//! ([`super::group`]), runs the fusion stage on each (fusion, tracking, fit), and hands the
//! result to the caller (outputs, viewer, the persons message).
//!
//! ```text
//! zenoh callback ──(inbox, drop oldest)──→ grouper thread ──(ready sets, drop oldest)──→ fusion (calling thread)
//!  size check, copy                        decode, check, group,                          fusion stage, on_set
//!                                           deadlines
//! ```
//!
//! Every message is untrusted: one over the size limit, one that fails to decode
//! ([`crate::wire::decode_view`]: bad magic, wrong version, sizes that lie, bad values), one from
//! a camera the rig does not have, one whose camera is not the one its key names, or one with a
//! malformed stamp is counted under its reason and dropped. Nothing waits for a late or missing
//! camera longer than the grouping deadline; a fusion stage slower than the cameras drops the
//! oldest waiting frame sets, and counts them.

use super::group::{Arrival, CameraCounts, FrameGrouper, GroupConfig, ReadySet, Release};
use super::message::Stamp;
use super::queue::{DropQueue, Pop};
use super::session::Session;
use crate::calib::Rig;
use crate::pipeline::{FrameResult, FusionStage, PipelineError, ViewImages};
use crate::service::{StopFlag, StopReason};
use crate::wire::{check_against_rig, decode_view, DecodeLimits, WireError};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How the fusion node runs.
#[derive(Clone, Debug)]
pub struct FusionNodeOptions {
    pub site: String,
    pub group: GroupConfig,
    /// View messages waiting to be decoded, at most (the oldest is dropped beyond).
    pub inbox_capacity: usize,
    /// Frame sets waiting for the fusion stage, at most (the oldest is dropped beyond).
    pub ready_capacity: usize,
    pub limits: DecodeLimits,
    /// End when no view has arrived for this long, once one has (None: run until stopped).
    pub idle_exit_s: Option<f64>,
    pub stop: StopFlag,
}

impl FusionNodeOptions {
    pub fn new(site: &str, num_cameras: usize) -> FusionNodeOptions {
        FusionNodeOptions {
            site: site.to_owned(),
            group: GroupConfig::default(),
            inbox_capacity: 4 * num_cameras.max(1),
            ready_capacity: 2,
            limits: DecodeLimits::default(),
            idle_exit_s: None,
            stop: StopFlag::new(),
        }
    }
}

/// Messages refused, by reason.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Refused {
    /// Over `limits.max_message_bytes` (not even copied).
    pub oversize: usize,
    /// Failed to decode, by the kind of [`WireError`].
    pub undecodable: BTreeMap<String, usize>,
    /// From a camera the rig does not have.
    pub unknown_camera: usize,
    /// The key's camera is not the message's.
    pub key_mismatch: usize,
    /// On a key that is not `bodyfuse/<site>/cam/<id>/view`.
    pub bad_key: usize,
    /// A stamp (attachment) that is not a bodyfuse stamp.
    pub bad_stamp: usize,
    /// The last few reasons, for the report.
    pub recent: Vec<String>,
}

impl Refused {
    /// Messages refused, all reasons together.
    pub fn total(&self) -> usize {
        self.oversize + self.undecodable.values().sum::<usize>() + self.unknown_camera + self.key_mismatch + self.bad_key + self.bad_stamp
    }
    fn note(&mut self, why: String) {
        if self.recent.len() >= 20 {
            self.recent.remove(0);
        }
        self.recent.push(why);
    }
}

/// Per rig camera: what arrived and what did not.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CameraNetStats {
    pub camera: String,
    #[serde(flatten)]
    pub counts: CameraCounts,
    /// Messages lost on the way (gaps in the camera node's sequence numbers).
    pub lost: usize,
}

/// Milliseconds from the earliest capture of a frame set to its persons message.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Latency {
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
    pub n: usize,
}

/// What a fusion node did.
#[derive(Clone, Debug, Serialize)]
pub struct FusionNodeSummary {
    pub stop: StopReason,
    pub sets_fused: usize,
    /// Frame sets dropped because the fusion stage was busy.
    pub sets_dropped: usize,
    /// View messages dropped before decoding because the node was busy.
    pub views_dropped: usize,
    pub views_received: usize,
    pub refused: Refused,
    pub cameras: Vec<CameraNetStats>,
    pub latency: Latency,
    /// Frame sets fused per second, first view to last fusion.
    pub sets_per_s: f64,
    pub elapsed_s: f64,
}

/// What the caller gets for each fused frame set.
pub struct FusedSet<'a> {
    pub result: &'a FrameResult,
    /// Rig indices of the cameras that did not deliver.
    pub missing: &'a [usize],
    pub release: Release,
    pub capture_unix_ns: Option<u64>,
    /// Frame sets dropped so far.
    pub dropped: usize,
}

/// What [`FusedSet`]'s handler reports back: when the persons message went out.
pub type Published = Option<u64>;

struct RawView {
    key: String,
    payload: Vec<u8>,
    attachment: Option<Vec<u8>>,
    received: Instant,
}

#[derive(Default)]
struct Shared {
    refused: Refused,
    views_received: usize,
    lost: BTreeMap<usize, usize>,
    last_seq: BTreeMap<usize, u64>,
    first_arrival: Option<Instant>,
    last_arrival: Option<Instant>,
}

fn lock(s: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    s.lock().unwrap_or_else(|e| e.into_inner())
}

/// The kind of a decode error, as counted.
fn wire_kind(e: &WireError) -> &'static str {
    match e {
        WireError::BadMagic { .. } => "bad_magic",
        WireError::UnsupportedVersion { .. } => "unsupported_version",
        WireError::Truncated { .. } => "truncated",
        WireError::CountExceedsPayload { .. } => "count_exceeds_payload",
        WireError::OverLimit { .. } => "over_limit",
        WireError::TrailingBytes { .. } => "trailing_bytes",
        WireError::BadUtf8 { .. } => "bad_utf8",
        WireError::BadValue { .. } => "bad_value",
        WireError::NotFinite { .. } => "not_finite",
        WireError::TooLargeToEncode { .. } => "too_large",
        WireError::SoftLength { .. } => "soft_length",
        WireError::UnknownCamera { .. } => "unknown_camera",
        WireError::WrongCamera { .. } => "wrong_camera",
    }
}

/// Runs the node until `opts.stop` is set (or it has been idle for `idle_exit_s`). `on_set` is
/// called on the calling thread with each fused frame set and returns when it published the
/// persons message; its error ends the run.
pub fn run_fusion_node<F>(
    session: &Session,
    fusion: &mut FusionStage,
    opts: &FusionNodeOptions,
    mut on_set: F,
) -> anyhow::Result<FusionNodeSummary>
where
    F: FnMut(&FusedSet) -> anyhow::Result<Published>,
{
    let rig = fusion.rig().clone();
    let shared = Arc::new(Mutex::new(Shared::default()));
    let inbox = Arc::new(DropQueue::<RawView>::new(opts.inbox_capacity));
    let ready = DropQueue::<ReadySet>::new(opts.ready_capacity);
    let key = super::views_key(&opts.site);
    let max_bytes = opts.limits.max_message_bytes;
    let _sub = {
        let (inbox, shared) = (Arc::clone(&inbox), Arc::clone(&shared));
        session.subscribe(&key, max_bytes, move |r| {
            let now = Instant::now();
            let mut s = lock(&shared);
            s.views_received += 1;
            s.first_arrival.get_or_insert(now);
            s.last_arrival = Some(now);
            match r.payload {
                None => {
                    s.refused.oversize += 1;
                    s.refused
                        .note(format!("{}: {} bytes, over the {max_bytes}-byte limit", r.key, r.payload_len));
                }
                Some(p) => {
                    drop(s);
                    inbox.push(RawView {
                        key: r.key.to_owned(),
                        payload: p.into_owned(),
                        attachment: r.attachment.map(|a| a.into_owned()),
                        received: now,
                    });
                }
            }
        })?
    };
    let t0 = Instant::now();
    let mut fused = 0usize;
    let mut latencies = Vec::new();
    let mut last_fused = t0;
    let counts = std::thread::scope(|scope| -> anyhow::Result<Vec<CameraCounts>> {
        let grouper = scope.spawn(|| group_thread(&rig, opts, &inbox, &ready, &shared));
        let result = (|| -> anyhow::Result<()> {
            loop {
                let mut set = match ready.pop_timeout(Duration::from_millis(100)) {
                    Pop::Item(s) => s,
                    Pop::Timeout => continue,
                    Pop::Closed => return Ok(()),
                };
                let r = fuse(fusion, &mut set)?;
                let published = on_set(&FusedSet {
                    result: &r,
                    missing: &set.missing,
                    release: set.release,
                    capture_unix_ns: set.capture_unix_ns,
                    dropped: ready.dropped(),
                })?;
                if let (Some(c), Some(p)) = (set.capture_unix_ns, published) {
                    latencies.push(p.saturating_sub(c) as f64 / 1e6);
                }
                fused += 1;
                last_fused = Instant::now();
            }
        })();
        if result.is_err() {
            opts.stop.stop(1);
            inbox.close();
        }
        let counts = grouper
            .join()
            .map_err(|_| anyhow::anyhow!("the fusion node's grouping thread panicked"))?;
        result.map(|_| counts)
    })?;
    let s = lock(&shared);
    let cameras = rig
        .cameras
        .iter()
        .zip(counts)
        .enumerate()
        .map(|(i, (c, counts))| CameraNetStats {
            camera: c.id.clone(),
            counts,
            lost: s.lost.get(&i).copied().unwrap_or(0),
        })
        .collect();
    let span_s = s
        .first_arrival
        .map(|f| last_fused.saturating_duration_since(f).as_secs_f64())
        .unwrap_or(0.0);
    Ok(FusionNodeSummary {
        stop: match opts.stop.signal() {
            Some(sig) if sig > 1 => StopReason::Signal { signal: sig },
            _ => StopReason::EndOfSource,
        },
        sets_fused: fused,
        sets_dropped: ready.dropped(),
        views_dropped: inbox.dropped(),
        views_received: s.views_received,
        refused: s.refused.clone(),
        cameras,
        latency: latency_of(&latencies),
        sets_per_s: if span_s > 0.0 { fused as f64 / span_s } else { 0.0 },
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

fn latency_of(ms: &[f64]) -> Latency {
    use crate::service::bench::quantile;
    Latency {
        median_ms: quantile(ms, 0.5),
        p95_ms: quantile(ms, 0.95),
        max_ms: ms.iter().copied().fold(f64::NAN, f64::max),
        n: ms.len(),
    }
}

/// The fusion stage on one released frame set (its index: the grouper's count of frame sets).
fn fuse(fusion: &mut FusionStage, set: &mut ReadySet) -> Result<FrameResult, PipelineError> {
    let views = std::mem::take(&mut set.views);
    let images = views.iter().map(|_| ViewImages::default()).collect();
    fusion.step(set.index, Some(set.timestamp_s), views, images)
}

/// Decodes and groups until stopped or idle; returns the per-camera counts.
fn group_thread(
    rig: &Rig,
    opts: &FusionNodeOptions,
    inbox: &DropQueue<RawView>,
    ready: &DropQueue<ReadySet>,
    shared: &Mutex<Shared>,
) -> Vec<CameraCounts> {
    let mut grouper = FrameGrouper::new(rig.cameras.len(), opts.group);
    let idle = opts.idle_exit_s.map(Duration::from_secs_f64);
    loop {
        if opts.stop.signal().is_some() {
            break;
        }
        let last_arrival = lock(shared).last_arrival;
        if let (Some(idle), Some(last)) = (idle, last_arrival) {
            if last.elapsed() >= idle && inbox.is_empty() {
                break;
            }
        }
        let wake = Instant::now() + Duration::from_millis(50);
        let wake = grouper.next_deadline().map_or(wake, |d| d.min(wake));
        match inbox.pop_until(wake) {
            Pop::Item(raw) => {
                if let Some(a) = check(rig, opts, raw, shared) {
                    for s in grouper.push(a) {
                        ready.push(s);
                    }
                }
            }
            Pop::Timeout => {}
            Pop::Closed => break,
        }
        for s in grouper.poll(Instant::now()) {
            ready.push(s);
        }
    }
    if opts.stop.signal().is_none() {
        for s in grouper.flush() {
            ready.push(s);
        }
    }
    ready.close();
    grouper.counts().to_vec()
}

/// Decodes and checks one message; a refused one is counted and None.
fn check(rig: &Rig, opts: &FusionNodeOptions, raw: RawView, shared: &Mutex<Shared>) -> Option<Arrival> {
    let refuse = |why: String, count: &dyn Fn(&mut Refused)| {
        let mut s = lock(shared);
        count(&mut s.refused);
        s.refused.note(why);
    };
    let Some(key_camera) = super::camera_of_view_key(&opts.site, &raw.key) else {
        refuse(format!("{}: not a view key", raw.key), &|r| r.bad_key += 1);
        return None;
    };
    let view = match decode_view(&raw.payload, &opts.limits).and_then(|v| check_against_rig(&v, rig).map(|_| v)) {
        Ok(v) => v,
        Err(e @ WireError::UnknownCamera { .. }) => {
            refuse(format!("{}: {e}", raw.key), &|r| r.unknown_camera += 1);
            return None;
        }
        Err(e) => {
            let kind = wire_kind(&e);
            refuse(format!("{}: {e}", raw.key), &|r| {
                *r.undecodable.entry(kind.to_owned()).or_default() += 1
            });
            return None;
        }
    };
    if view.camera_id != key_camera {
        refuse(
            format!("{}: a view of camera `{}` on camera `{key_camera}`'s key", raw.key, view.camera_id),
            &|r| r.key_mismatch += 1,
        );
        return None;
    }
    let stamp = match raw.attachment.as_deref().map(Stamp::decode) {
        None => None,
        Some(Ok(s)) => Some(s),
        Some(Err(e)) => {
            refuse(format!("{}: {e}", raw.key), &|r| r.bad_stamp += 1);
            return None;
        }
    };
    if let Some(st) = &stamp {
        let mut s = lock(shared);
        let cam = view.camera_index;
        if let Some(&last) = s.last_seq.get(&cam) {
            if st.seq > last + 1 {
                *s.lost.entry(cam).or_default() += (st.seq - last - 1) as usize;
            }
        }
        s.last_seq.insert(cam, st.seq);
    }
    Some(Arrival {
        view,
        received: raw.received,
        capture_unix_ns: stamp.map(|s| s.capture_unix_ns),
    })
}

/// The persons message of a fused frame set as JSON bytes, and the time it is stamped with.
pub fn persons_payload(site: &str, set: &FusedSet, rig: &Rig, model: Option<&crate::body::BodyModel>) -> (Vec<u8>, u64) {
    let m = super::persons::persons_message(site, set.result, rig, model, set.missing, set.capture_unix_ns);
    (serde_json::to_vec(&m).unwrap_or_default(), m.published_unix_ns)
}
