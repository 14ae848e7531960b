//! A ROS 2 bag in MCAP format as a recording (the only user of the `mcap` crate): the mapped
//! cameras' `sensor_msgs/msg/Image` colour and depth messages (CDR, [`crate::net::ros2`]) become
//! frame sets, stamped by their header times.
//!
//! The bag is read front to back, never whole into memory. Per camera, a colour and a depth
//! message whose stamps differ by at most `sync_tolerance_s` are one view (the newest such
//! pair); views of different cameras within the tolerance of each other are one frame set, as
//! timestamp synchronisation pairs a native recording's cameras. A frame set is complete when
//! every mapped camera has its view; one that some camera never completes is emitted once every
//! camera has moved past it (a camera without a view there gets a note, the others go on).

use crate::calib::Rig;
use crate::net::ros2::{CameraTopics, TopicMap};
use crate::pipeline::{CameraInput, FrameInput};
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a bag could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: not a readable MCAP file: {message}")]
    Mcap { path: PathBuf, message: String },
    #[error("{path}: topic `{topic}` is not in the bag (its topics: {topics})")]
    MissingTopic { path: PathBuf, topic: String, topics: String },
}

/// What [`BagFrames::count`] found.
#[derive(Clone, Debug, Default)]
pub struct BagCount {
    pub frame_sets: usize,
    pub first_stamp_s: f64,
    pub last_stamp_s: f64,
    /// Why the bag could not be read to its end (a recorder that stopped mid-write): the frame
    /// sets before it are counted.
    pub error: Option<String>,
}

/// Which camera and which stream a bag channel is.
#[derive(Clone, Copy, Debug)]
struct Stream {
    /// Position in the mapping's camera list.
    slot: usize,
    is_color: bool,
}

/// One camera's messages waiting to be paired.
#[derive(Default)]
struct CameraBuf {
    color: Vec<(f64, Vec<u8>)>,
    depth: Vec<(f64, Vec<u8>)>,
    /// The newest stamp seen on either stream.
    latest_s: f64,
}

/// A frame set being assembled: per slot, the view's stamp and its colour and depth messages.
struct PendingSet {
    stamp_s: f64,
    views: Vec<Option<(f64, Vec<u8>, Vec<u8>)>>,
}

/// The frame sets of a bag, read as they are asked for.
pub struct BagFrames {
    path: PathBuf,
    file: std::fs::File,
    reader: LinearReader,
    channels: HashMap<u16, String>,
    streams: HashMap<String, Stream>,
    cams: Vec<(usize, CameraTopics)>,
    rig: Rig,
    tolerance_s: f64,
    bufs: Vec<CameraBuf>,
    pending: Vec<PendingSet>,
    ready: std::collections::VecDeque<PendingSet>,
    next_index: usize,
    /// Decode the images (false: only count frame sets).
    decode: bool,
    done: bool,
    seen_topics: std::collections::BTreeSet<String>,
    /// The error that ended the reading, handed out after the frame sets read before it.
    last_error: Option<BagError>,
}

const MAX_RECORD_BYTES: usize = 512 << 20;

impl BagFrames {
    /// Opens `path` for the cameras of `map` (checked against `rig`).
    pub fn open(path: &Path, map: &TopicMap, rig: &Rig, decode: bool) -> Result<BagFrames, BagError> {
        let io = |e: std::io::Error| BagError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        let cams: Vec<(usize, CameraTopics)> = map
            .check_against(rig)
            .map_err(|message| BagError::Io {
                path: path.to_owned(),
                message,
            })?
            .into_iter()
            .map(|(i, t)| (i, t.clone()))
            .collect();
        let mut streams = HashMap::new();
        for (slot, (_, t)) in cams.iter().enumerate() {
            streams.insert(t.color.clone(), Stream { slot, is_color: true });
            streams.insert(t.depth.clone(), Stream { slot, is_color: false });
        }
        let options = LinearReaderOptions::default().with_record_length_limit(MAX_RECORD_BYTES);
        Ok(BagFrames {
            path: path.to_owned(),
            file: std::fs::File::open(path).map_err(io)?,
            reader: LinearReader::new_with_options(options),
            channels: HashMap::new(),
            streams,
            bufs: cams.iter().map(|_| CameraBuf::default()).collect(),
            cams,
            rig: rig.clone(),
            tolerance_s: map.sync_tolerance_s,
            pending: Vec::new(),
            ready: Default::default(),
            next_index: 0,
            decode,
            done: false,
            seen_topics: Default::default(),
            last_error: None,
        })
    }

    /// Counts the frame sets of a bag (reads it once, decoding no image); a bag that cannot be
    /// read to its end is an error only when not one frame set comes before the damage.
    pub fn count(path: &Path, map: &TopicMap, rig: &Rig) -> Result<BagCount, BagError> {
        let mut b = BagFrames::open(path, map, rig, false)?;
        let mut c = BagCount::default();
        while let Some(r) = b.next_set() {
            let t = match r {
                Ok(f) => f.timestamp_s.unwrap_or(0.0),
                Err(e) if c.frame_sets == 0 => return Err(e),
                Err(e) => {
                    c.error = Some(e.to_string());
                    break;
                }
            };
            if c.frame_sets == 0 {
                c.first_stamp_s = t;
            }
            c.last_stamp_s = t;
            c.frame_sets += 1;
        }
        Ok(c)
    }

    fn mcap_err(&self, e: impl std::fmt::Display) -> BagError {
        BagError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// Reads records until a frame set is ready or the bag ends.
    fn pump(&mut self) -> Result<(), BagError> {
        while self.ready.is_empty() && !self.done {
            let event = match self.reader.next_event() {
                None => {
                    self.finish_bag()?;
                    break;
                }
                Some(Err(e)) => return Err(self.mcap_err(e)),
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.reader.insert(n);
                    let got = self.file.read(buf).map_err(|e| BagError::Io {
                        path: self.path.clone(),
                        message: e.to_string(),
                    })?;
                    self.reader.notify_read(got);
                }
                LinearReadEvent::Record { data, opcode } => {
                    let rec = mcap::parse_record(opcode, data).map_err(|e| BagError::Mcap {
                        path: self.path.clone(),
                        message: e.to_string(),
                    })?;
                    match rec {
                        Record::Channel(c) => {
                            self.seen_topics.insert(c.topic.clone());
                            self.channels.insert(c.id, c.topic);
                        }
                        Record::Message { header, data } => {
                            let topic = self.channels.get(&header.channel_id).cloned();
                            if let Some(s) = topic.and_then(|t| self.streams.get(&t).copied()) {
                                let data = data.into_owned();
                                self.add(s, data);
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }

    /// At the end of the bag: every mapped topic must have been seen; what is open is emitted.
    fn finish_bag(&mut self) -> Result<(), BagError> {
        self.done = true;
        for (_, t) in &self.cams {
            for topic in [&t.color, &t.depth] {
                if !self.seen_topics.contains(topic) {
                    return Err(BagError::MissingTopic {
                        path: self.path.clone(),
                        topic: topic.clone(),
                        topics: self.seen_topics.iter().cloned().collect::<Vec<_>>().join(", "),
                    });
                }
            }
        }
        self.pending.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
        self.ready.extend(self.pending.drain(..));
        Ok(())
    }

    /// One image message of a mapped stream (a message without a readable stamp is dropped:
    /// its decode error appears when its frame set's view is made).
    fn add(&mut self, s: Stream, data: Vec<u8>) {
        let Ok(stamp) = crate::net::ros2::decode_stamp(&data) else {
            return;
        };
        let t = stamp.seconds();
        let tol = self.tolerance_s;
        let b = &mut self.bufs[s.slot];
        b.latest_s = b.latest_s.max(t);
        if s.is_color { &mut b.color } else { &mut b.depth }.push((t, data));
        // The newest colour/depth pair within the tolerance is a view; older unpaired messages go.
        if let Some((c, d)) = crate::net::ros2::take_newest_pair(&mut b.color, &mut b.depth, tol) {
            self.add_view(s.slot, c.0, c.1, d.1);
        }
        self.release_passed();
    }

    fn add_view(&mut self, slot: usize, stamp_s: f64, color: Vec<u8>, depth: Vec<u8>) {
        let tol = self.tolerance_s;
        let n = self.cams.len();
        let k = match self
            .pending
            .iter()
            .position(|p| (p.stamp_s - stamp_s).abs() <= tol && p.views[slot].is_none())
        {
            Some(k) => k,
            None => {
                self.pending.push(PendingSet {
                    stamp_s,
                    views: (0..n).map(|_| None).collect(),
                });
                self.pending.len() - 1
            }
        };
        self.pending[k].views[slot] = Some((stamp_s, color, depth));
        if self.pending[k].views.iter().all(Option::is_some) {
            // Complete: it and every older open set leave, in stamp order.
            let t = self.pending[k].stamp_s;
            self.pending.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
            let upto = self.pending.iter().rposition(|p| p.stamp_s <= t).map_or(0, |i| i + 1);
            self.ready.extend(self.pending.drain(..upto));
        }
    }

    /// Open sets that every camera has moved past can no longer complete.
    fn release_passed(&mut self) {
        let tol = self.tolerance_s;
        let oldest_latest = self.bufs.iter().map(|b| b.latest_s).fold(f64::INFINITY, f64::min);
        self.pending.sort_by(|a, b| a.stamp_s.total_cmp(&b.stamp_s));
        let upto = self
            .pending
            .iter()
            .position(|p| p.stamp_s + tol >= oldest_latest)
            .unwrap_or(self.pending.len());
        self.ready.extend(self.pending.drain(..upto));
    }

    /// The next frame set, or why the bag cannot be read further.
    pub fn next_set(&mut self) -> Option<Result<FrameInput, BagError>> {
        if let Err(e) = self.pump() {
            self.done = true;
            self.last_error = Some(e);
        }
        // The frame sets complete before any damage go out first, then the error (once).
        let Some(set) = self.ready.pop_front() else {
            return self.last_error.take().map(Err);
        };
        let index = self.next_index;
        self.next_index += 1;
        let mut views = Vec::new();
        for (slot, v) in set.views.into_iter().enumerate() {
            let (cam_index, topics) = &self.cams[slot];
            match v {
                Some((stamp_s, color, depth)) if self.decode => {
                    let cam = &self.rig.cameras[*cam_index];
                    let mut input = crate::net::feeds::ros_input(*cam_index, cam, topics, index, &color, &depth);
                    input.timestamp_s = Some(stamp_s);
                    views.push(input);
                }
                Some(_) => views.push(CameraInput {
                    camera_index: *cam_index,
                    frame_index: index,
                    ..Default::default()
                }),
                None => views.push(CameraInput {
                    camera_index: *cam_index,
                    frame_index: index,
                    problems: vec![format!(
                        "no colour/depth pair within {} s of {:.6} s in the bag",
                        self.tolerance_s, set.stamp_s
                    )],
                    ..Default::default()
                }),
            }
        }
        Some(Ok(FrameInput {
            index,
            timestamp_s: Some(set.stamp_s),
            views,
        }))
    }
}

impl Iterator for BagFrames {
    type Item = Result<FrameInput, BagError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_set()
    }
}
