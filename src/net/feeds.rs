//! Live camera feeds for the camera node: RGB-D frames from a capture program over Zenoh
//! ([`RgbdFeed`], `--source zenoh`) and a camera's ROS 2 topics over Zenoh ([`Ros2Feed`],
//! `--source ros2`). Both hand the node the newest frame: one that arrives while the node is
//! busy replaces the one waiting, which is counted as skipped.

use super::camera_node::{CameraFrame, Feed};
use super::message::{unix_ns_now, RgbdFrame};
use super::queue::{DropQueue, Pop};
use super::ros2::{self, CameraTopics, ImageCheck, KeyLayout};
use super::session::{NetError, Session, Subscription};
use crate::calib::RgbdCamera;
use crate::limits::Limits;
use crate::pipeline::CameraInput;
use crate::service::StopFlag;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// When a live feed ends.
#[derive(Clone, Copy, Debug, Default)]
pub struct LiveEnd {
    /// After this long without a frame, once one has come (None: only when stopped).
    pub idle_exit_s: Option<f64>,
    /// After this many frames (None: no limit).
    pub max_frames: Option<usize>,
}

/// Waits for the newest item of a one-slot queue until stopped or idle.
fn next_item<T>(q: &DropQueue<T>, stop: &StopFlag, end: &LiveEnd, last: &mut Option<Instant>, taken: &mut usize) -> Option<T> {
    if end.max_frames.is_some_and(|m| *taken >= m) {
        return None;
    }
    loop {
        if stop.signal().is_some() {
            return None;
        }
        if let (Some(idle), Some(l)) = (end.idle_exit_s, *last) {
            if l.elapsed().as_secs_f64() >= idle {
                return None;
            }
        }
        match q.pop_timeout(Duration::from_millis(100)) {
            Pop::Item(v) => {
                *last = Some(Instant::now());
                *taken += 1;
                return Some(v);
            }
            Pop::Timeout => {}
            Pop::Closed => return None,
        }
    }
}

fn live_input(camera_index: usize, frame_index: usize, timestamp_s: f64) -> CameraInput {
    CameraInput {
        camera_index,
        frame_index,
        timestamp_s: Some(timestamp_s),
        ..Default::default()
    }
}

/// RGB-D frames of one camera from `bodyfuse/<site>/cam/<id>/rgbd`.
pub struct RgbdFeed {
    queue: Arc<DropQueue<(Vec<u8>, u64)>>,
    _sub: Subscription,
    camera_index: usize,
    limits: Limits,
    end: LiveEnd,
    last: Option<Instant>,
    taken: usize,
}

impl RgbdFeed {
    pub fn new(session: &Session, key: &str, camera_index: usize, limits: Limits, end: LiveEnd) -> Result<RgbdFeed, NetError> {
        let queue = Arc::new(DropQueue::new(1));
        let q = Arc::clone(&queue);
        let max = (limits.max_image_pixels as usize).saturating_mul(8);
        let sub = session.subscribe(key, max, move |r| {
            if let Some(p) = r.payload {
                q.push((p.into_owned(), unix_ns_now()));
            }
        })?;
        Ok(RgbdFeed {
            queue,
            _sub: sub,
            camera_index,
            limits,
            end,
            last: None,
            taken: 0,
        })
    }
}

impl Feed for RgbdFeed {
    fn next(&mut self, stop: &StopFlag) -> Option<Result<CameraFrame, String>> {
        let (bytes, capture_unix_ns) = next_item(&self.queue, stop, &self.end, &mut self.last, &mut self.taken)?;
        let frame_no = self.taken - 1;
        let f = match RgbdFrame::decode(&bytes) {
            Ok(f) => f,
            Err(e) => return Some(Err(e.to_string())),
        };
        let mut input = live_input(self.camera_index, f.frame_index as usize, f.timestamp_s);
        let name = format!("rgbd frame {}", f.frame_index);
        input.color = Some(crate::cv::decode_rgb_with(&f.color, Path::new(&name), &self.limits).map_err(|e| e.to_string()));
        input.depth = Some(crate::cv::decode_depth_with(&f.depth, Path::new(&name), &self.limits).map_err(|e| e.to_string()));
        Some(Ok(CameraFrame {
            frame: frame_no,
            input,
            capture_unix_ns,
        }))
    }

    fn skipped(&self) -> usize {
        self.queue.dropped()
    }
}

/// Raw messages of one topic, newest last.
#[derive(Default)]
struct Topic {
    /// (stamp, (message, arrival Unix ns)).
    msgs: Vec<(f64, (Vec<u8>, u64))>,
}

/// The colour/depth pairing of one ROS 2 camera.
struct Pairing {
    color: Topic,
    depth: Topic,
    tolerance_s: f64,
}

/// The newest colour/depth message pair with stamps within the tolerance.
struct RosPair {
    stamp_s: f64,
    color: Vec<u8>,
    depth: Vec<u8>,
    capture_unix_ns: u64,
}

impl Pairing {
    const KEEP: usize = 4;

    fn add(&mut self, is_color: bool, stamp_s: f64, msg: Vec<u8>) -> Option<RosPair> {
        let t = if is_color { &mut self.color } else { &mut self.depth };
        t.msgs.push((stamp_s, (msg, unix_ns_now())));
        if t.msgs.len() > Self::KEEP {
            t.msgs.remove(0);
        }
        let ((stamp_s, (color, c_ns)), (_, (depth, d_ns))) =
            ros2::take_newest_pair(&mut self.color.msgs, &mut self.depth.msgs, self.tolerance_s)?;
        Some(RosPair {
            stamp_s,
            color,
            depth,
            capture_unix_ns: c_ns.min(d_ns),
        })
    }
}

/// One rig camera's ROS 2 colour and depth topics (and camera info), over Zenoh.
pub struct Ros2Feed {
    queue: Arc<DropQueue<RosPair>>,
    _subs: Vec<Subscription>,
    camera_index: usize,
    camera: RgbdCamera,
    topics: CameraTopics,
    info_note: Arc<Mutex<Option<String>>>,
    info_reported: bool,
    end: LiveEnd,
    last: Option<Instant>,
    taken: usize,
    /// Messages that were not images with a readable stamp.
    bad: Arc<Mutex<Vec<String>>>,
}

impl Ros2Feed {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        session: &Session,
        layout: KeyLayout,
        domain_id: u32,
        topics: &CameraTopics,
        tolerance_s: f64,
        camera_index: usize,
        camera: &RgbdCamera,
        limits: &Limits,
        end: LiveEnd,
    ) -> Result<Ros2Feed, NetError> {
        let queue = Arc::new(DropQueue::new(1));
        let pairing = Arc::new(Mutex::new(Pairing {
            color: Topic::default(),
            depth: Topic::default(),
            tolerance_s,
        }));
        let bad = Arc::new(Mutex::new(Vec::new()));
        let max = (limits.max_image_pixels as usize).saturating_mul(8);
        let mut subs = Vec::new();
        for is_color in [true, false] {
            let topic = if is_color { &topics.color } else { &topics.depth };
            let (q, p, b) = (Arc::clone(&queue), Arc::clone(&pairing), Arc::clone(&bad));
            let name = topic.clone();
            subs.push(session.subscribe(&ros2::topic_key(layout, domain_id, topic), max, move |r| {
                let Some(payload) = r.payload else {
                    push_bad(&b, format!("{name}: a {}-byte message, over the limit", r.payload_len));
                    return;
                };
                match ros2::decode_stamp(&payload) {
                    Ok(st) => {
                        let pair = p
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .add(is_color, st.seconds(), payload.into_owned());
                        if let Some(pair) = pair {
                            q.push(pair);
                        }
                    }
                    Err(e) => push_bad(&b, format!("{name}: {e}")),
                }
            })?);
        }
        let info_note = Arc::new(Mutex::new(None));
        if let Some(info) = &topics.camera_info {
            let (note, cam, name) = (Arc::clone(&info_note), camera.clone(), info.clone());
            subs.push(session.subscribe(&ros2::topic_key(layout, domain_id, info), 1 << 16, move |r| {
                let mut n = note.lock().unwrap_or_else(|e| e.into_inner());
                if n.is_some() {
                    return;
                }
                *n = Some(match r.payload.as_deref().map(ros2::decode_camera_info) {
                    Some(Ok(ci)) => ros2::camera_info_mismatch(&ci, &cam).map_or_else(String::new, |m| format!("{name}: {m}")),
                    Some(Err(e)) => format!("{name}: {e}"),
                    None => format!("{name}: message over the size limit"),
                });
            })?);
        }
        Ok(Ros2Feed {
            queue,
            _subs: subs,
            camera_index,
            camera: camera.clone(),
            topics: topics.clone(),
            info_note,
            info_reported: false,
            end,
            last: None,
            taken: 0,
            bad,
        })
    }
}

fn push_bad(b: &Mutex<Vec<String>>, why: String) {
    let mut v = b.lock().unwrap_or_else(|e| e.into_inner());
    if v.len() < 100 {
        v.push(why);
    }
}

/// A colour and a depth message of one camera as a camera input (problems as read errors of
/// the view, so the stage reports them).
pub fn ros_input(
    camera_index: usize,
    camera: &RgbdCamera,
    topics: &CameraTopics,
    frame_index: usize,
    color: &[u8],
    depth: &[u8],
) -> CameraInput {
    let color_check = ImageCheck {
        topic: &topics.color,
        width: camera.color.width,
        height: camera.color.height,
    };
    let depth_check = ImageCheck {
        topic: &topics.depth,
        width: camera.depth.width,
        height: camera.depth.height,
    };
    let stamp = ros2::decode_stamp(color).map(|t| t.seconds()).ok();
    let mut input = live_input(camera_index, frame_index, stamp.unwrap_or(0.0));
    input.timestamp_s = stamp;
    input.color = Some(
        ros2::decode_image(color)
            .and_then(|m| ros2::to_rgb(&m, &color_check))
            .map_err(|e| format!("{}: {e}", topics.color)),
    );
    input.depth = Some(
        ros2::decode_image(depth)
            .and_then(|m| ros2::to_depth(&m, &depth_check, camera.depth_units_per_m))
            .map_err(|e| format!("{}: {e}", topics.depth)),
    );
    input
}

impl Feed for Ros2Feed {
    fn next(&mut self, stop: &StopFlag) -> Option<Result<CameraFrame, String>> {
        for why in std::mem::take(&mut *self.bad.lock().unwrap_or_else(|e| e.into_inner())) {
            eprintln!("camera {}: {why}", self.camera.id);
        }
        let pair = next_item(&self.queue, stop, &self.end, &mut self.last, &mut self.taken)?;
        let frame_no = self.taken - 1;
        let mut input = ros_input(self.camera_index, &self.camera, &self.topics, frame_no, &pair.color, &pair.depth);
        input.timestamp_s = Some(pair.stamp_s);
        if !self.info_reported {
            if let Some(n) = self.info_note.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                self.info_reported = true;
                if !n.is_empty() {
                    input.problems.push(n.clone());
                }
            }
        }
        Some(Ok(CameraFrame {
            frame: frame_no,
            input,
            capture_unix_ns: pair.capture_unix_ns,
        }))
    }

    fn skipped(&self) -> usize {
        self.queue.dropped()
    }
}
