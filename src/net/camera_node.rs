//! The camera node: one camera's stage next to the camera. It takes the camera's frames from a
//! [`Feed`] (a recording replayed at its frame rate, RGB-D frames from a capture program over
//! Zenoh, or ROS 2 image topics), runs the [`CameraStage`] on each, and publishes the view result
//! ([`crate::wire`], with a [`Stamp`]) on `bodyfuse/<site>/cam/<id>/view`.
//!
//! A node that cannot keep up with its feed skips frames (the feed hands it the newest one) and
//! counts them; a frame that cannot be read or published is reported and the node goes on.

use super::message::{unix_ns_now, Stamp};
use super::session::Publisher;
use crate::pipeline::{CameraInput, CameraStage};
use crate::service::StopFlag;
use serde::Serialize;
use std::time::{Duration, Instant};

/// One frame of the node's camera.
pub struct CameraFrame {
    /// The frame set index the view is published with.
    pub frame: usize,
    pub input: CameraInput,
    /// When the frame was taken (Unix ns): the node's clock when it read it.
    pub capture_unix_ns: u64,
}

/// Where a camera node's frames come from.
pub trait Feed: Send {
    /// The next frame, or why one could not be read; None when the feed has ended or `stop` is
    /// set. Frames the node was too slow for are skipped (counted in [`Self::skipped`]).
    fn next(&mut self, stop: &StopFlag) -> Option<Result<CameraFrame, String>>;
    /// Frames skipped because the node was busy.
    fn skipped(&self) -> usize;
}

/// What a camera node did.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CameraNodeStats {
    pub camera: String,
    pub key: String,
    pub published: usize,
    /// Frames skipped because the node was busy.
    pub skipped: usize,
    /// Frames the feed could not read (each reported on stderr).
    pub read_errors: usize,
    /// Views that could not be encoded or published (each reported on stderr).
    pub publish_errors: usize,
    pub bytes_total: usize,
    pub bytes_per_view_mean: f64,
    /// Median camera-stage time (parse + detect + back-project + boxes), ms.
    pub camera_stage_ms_median: f64,
    pub elapsed_s: f64,
    /// Whether a subscriber (a fusion node) was seen before the first frame.
    pub subscriber_seen: bool,
}

/// Runs the node until its feed ends or `stop` is set. `wait_for_subscriber`: how long to wait
/// for a fusion node before the first frame (the frames are published either way).
pub fn run_camera_node(
    stage: &CameraStage,
    feed: &mut dyn Feed,
    publisher: &Publisher,
    wait_for_subscriber: Duration,
    stop: &StopFlag,
) -> CameraNodeStats {
    let mut s = CameraNodeStats {
        camera: stage.camera().id.clone(),
        key: publisher.key().to_owned(),
        subscriber_seen: publisher.wait_for_subscriber(wait_for_subscriber),
        ..Default::default()
    };
    let t0 = Instant::now();
    let mut stage_ms = Vec::new();
    let mut seq = 0u64;
    while let Some(f) = feed.next(stop) {
        let f = match f {
            Ok(f) => f,
            Err(e) => {
                s.read_errors += 1;
                eprintln!("camera {}: {e}", s.camera);
                continue;
            }
        };
        let out = stage.process(f.frame, f.input);
        stage_ms.push(out.result.times.total_ms);
        let bytes = match crate::wire::try_encode_view(&out.result) {
            Ok(b) => b,
            Err(e) => {
                s.publish_errors += 1;
                eprintln!("camera {}: frame {}: cannot encode the view: {e}", s.camera, f.frame);
                continue;
            }
        };
        let stamp = Stamp {
            seq,
            capture_unix_ns: f.capture_unix_ns,
            sent_unix_ns: unix_ns_now(),
        };
        let n = bytes.len();
        match publisher.put(bytes, Some(stamp.encode().to_vec())) {
            Ok(()) => {
                seq += 1;
                s.published += 1;
                s.bytes_total += n;
            }
            Err(e) => {
                s.publish_errors += 1;
                eprintln!("camera {}: frame {}: {e}", s.camera, f.frame);
            }
        }
    }
    s.skipped = feed.skipped();
    s.elapsed_s = t0.elapsed().as_secs_f64();
    s.bytes_per_view_mean = if s.published > 0 {
        s.bytes_total as f64 / s.published as f64
    } else {
        0.0
    };
    s.camera_stage_ms_median = crate::service::bench::quantile(&stage_ms, 0.5);
    s
}

/// A recording's frames of one camera, replayed at `fps` (0: as fast as the node goes), the
/// selection `times` times over. Each replay's timestamps follow the previous one's, so a
/// looped recording is a stream of new frame sets to the fusion node.
pub struct RecordingFeed<'r> {
    source: crate::pipeline::RecordingSource<'r>,
    camera_index: usize,
    frames: Vec<usize>,
    times: usize,
    fps: f64,
    start: Option<Instant>,
    /// Position in the played sequence (loop × frames + k).
    next: usize,
    skipped: usize,
    /// Seconds per frame of the recording, for timestamps where it has none.
    period_s: f64,
    /// When the replay starts (Unix time, ns): camera nodes of one rig given the same start
    /// replay in step, as synchronised cameras capture. None: at the first frame asked for.
    start_unix_ns: Option<u64>,
    /// Seconds one replay of the selection spans (the shift of each loop's timestamps).
    replay_s: f64,
}

impl<'r> RecordingFeed<'r> {
    pub fn new(
        source: crate::pipeline::RecordingSource<'r>,
        camera_index: usize,
        frames: Vec<usize>,
        times: usize,
        fps: f64,
        recording_fps: f64,
    ) -> RecordingFeed<'r> {
        let mut feed = RecordingFeed {
            source,
            camera_index,
            frames,
            times,
            fps,
            start: None,
            next: 0,
            skipped: 0,
            period_s: 1.0 / recording_fps.max(1e-3),
            start_unix_ns: None,
            replay_s: 0.0,
        };
        let first = feed.frames.first().map_or(0.0, |&f| feed.own_timestamp(f));
        let last = feed.frames.last().map_or(0.0, |&f| feed.own_timestamp(f));
        feed.replay_s = (last - first + feed.period_s).max(feed.period_s);
        feed
    }

    /// Starts the replay at `unix_ns` (see [`Self::start_unix_ns`]).
    pub fn starting_at(mut self, unix_ns: Option<u64>) -> Self {
        self.start_unix_ns = unix_ns;
        self
    }

    /// The replay's start on the monotonic clock.
    fn start_instant(&self) -> Instant {
        let now = Instant::now();
        match self.start_unix_ns {
            Some(t) => now + Duration::from_nanos(t.saturating_sub(unix_ns_now())),
            None => now,
        }
    }

    /// The timestamp of play position `k`: the recording's own (or frame / fps), shifted by a
    /// whole replay per loop.
    fn timestamp_of(&self, k: usize) -> f64 {
        let n = self.frames.len();
        self.own_timestamp(self.frames[k % n]) + (k / n) as f64 * self.replay_s
    }

    /// The recording's timestamp of `frame` (frame / fps where it has none).
    fn own_timestamp(&self, frame: usize) -> f64 {
        self.source
            .recording()
            .timestamp_of(self.camera_index, frame)
            .unwrap_or(frame as f64 * self.period_s)
    }
}

impl Feed for RecordingFeed<'_> {
    fn next(&mut self, stop: &StopFlag) -> Option<Result<CameraFrame, String>> {
        let total = self.frames.len().saturating_mul(self.times);
        if self.frames.is_empty() {
            return None;
        }
        if self.start.is_none() {
            self.start = Some(self.start_instant());
        }
        let start = self.start.unwrap_or_else(Instant::now);
        if self.fps <= 0.0 {
            while Instant::now() < start {
                if stop.signal().is_some() {
                    return None;
                }
                std::thread::sleep((start - Instant::now()).min(Duration::from_millis(20)));
            }
        }
        if self.fps > 0.0 {
            // Behind schedule: skip to the newest frame that is due.
            let due_now = (Instant::now().saturating_duration_since(start).as_secs_f64() * self.fps).floor() as usize;
            if due_now > self.next {
                let to = due_now.min(total);
                self.skipped += to - self.next;
                self.next = to;
            }
            if self.next >= total {
                return None;
            }
            let due = start + Duration::from_secs_f64(self.next as f64 / self.fps);
            while Instant::now() < due {
                if stop.signal().is_some() {
                    return None;
                }
                std::thread::sleep((due - Instant::now()).min(Duration::from_millis(20)));
            }
        }
        if self.next >= total || stop.signal().is_some() {
            return None;
        }
        let k = self.next;
        self.next += 1;
        let frame = self.frames[k % self.frames.len()];
        let capture_unix_ns = unix_ns_now();
        let timestamp_s = self.timestamp_of(k);
        Some(
            self.source
                .camera_frame(self.camera_index, frame)
                .map(|mut input| {
                    input.timestamp_s = Some(timestamp_s);
                    CameraFrame {
                        frame,
                        input,
                        capture_unix_ns,
                    }
                })
                .map_err(|e| format!("frame {frame}: {e}")),
        )
    }

    fn skipped(&self) -> usize {
        self.skipped
    }
}
