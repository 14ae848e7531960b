//! Running a pipeline over a stream of frame sets, the stages pipelined across frame sets:
//!
//! ```text
//! source thread ──(queue)──→ camera thread ──(queue of 1)──→ fusion (calling thread) ──→ on_frame
//!  reads/decodes             all cameras' stages,             fusion, tracking, fit,        outputs, viewer,
//!  paces (realtime)          cameras in parallel              refinement                    report
//! ```
//!
//! The camera stages of frame set t+1 run while frame set t is fused and fitted. Every queue is
//! bounded. In real-time mode the source delivers frame sets at the recording's rate into a
//! one-slot mailbox: when the camera thread has not taken the previous one yet, the older frame
//! set is dropped and counted (never silently). A [`StopFlag`] (SIGINT / SIGTERM) ends the
//! source; the frame sets already in the stages are finished, and the run returns normally.

use crate::pipeline::{fuse_set, run_cameras, CameraSet, FrameInput, FrameResult, Pipeline, PipelineError};
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// Set by a signal handler (or any caller) to ask a run to stop; holds the signal number.
#[derive(Clone, Debug, Default)]
pub struct StopFlag(Arc<AtomicUsize>);

impl StopFlag {
    pub fn new() -> StopFlag {
        StopFlag::default()
    }

    /// Installs SIGINT / SIGTERM handlers that set this flag; a second signal while the flag is
    /// set ends the process at once (exit 1), for a run that does not stop.
    pub fn install_signal_handlers(&self) -> std::io::Result<()> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        for sig in [SIGINT, SIGTERM] {
            let any = Arc::new(std::sync::atomic::AtomicBool::new(false));
            signal_hook::flag::register_conditional_shutdown(sig, 1, Arc::clone(&any))?;
            signal_hook::flag::register(sig, any)?;
            signal_hook::flag::register_usize(sig, Arc::clone(&self.0), sig as usize)?;
        }
        Ok(())
    }

    pub fn stop(&self, signal: usize) {
        self.0.store(signal.max(1), Ordering::SeqCst);
    }

    /// The signal that asked to stop (1 when [`Self::stop`] was called without one).
    pub fn signal(&self) -> Option<usize> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            s => Some(s),
        }
    }
}

/// How the source delivers frame sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// As fast as the stages take them (nothing is dropped).
    AsFastAsPossible,
    /// At `fps` frame sets per second, dropping those the stages cannot keep up with.
    Realtime { fps: f64 },
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum StopReason {
    /// The source had no more frame sets.
    EndOfSource,
    /// A signal asked to stop (2 = SIGINT, 15 = SIGTERM).
    Signal { signal: usize },
}

/// Counts of a run so far.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunStats {
    /// Frame sets that went through the whole pipeline.
    pub frames_done: usize,
    /// Frame sets the real-time source dropped because the stages were busy.
    pub frames_dropped: usize,
    /// Frame sets the source could not read at all (each also reported).
    pub frames_unreadable: usize,
    /// Frame sets in which every camera failed.
    pub frames_all_views_failed: usize,
    pub elapsed_s: f64,
    /// Persons in the latest frame set.
    pub persons: usize,
    /// The latest frame set done.
    pub last_frame: Option<usize>,
    /// Source problems (frame sets that could not be read), one line each.
    pub source_errors: Vec<String>,
}

impl RunStats {
    /// Frame sets per second so far.
    pub fn fps(&self) -> f64 {
        if self.elapsed_s > 0.0 {
            self.frames_done as f64 / self.elapsed_s
        } else {
            0.0
        }
    }
}

/// The end of a run.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub stop: StopReason,
    pub stats: RunStats,
}

/// One-slot mailbox: `put` replaces what is there (returning true when it dropped a frame set).
struct Mailbox {
    slot: Mutex<(Option<Result<FrameInput, String>>, bool)>,
    ready: Condvar,
}

impl Mailbox {
    fn put(&self, v: Result<FrameInput, String>) -> bool {
        let mut g = self.slot.lock().unwrap_or_else(|e| e.into_inner());
        let dropped = g.0.replace(v).is_some();
        self.ready.notify_one();
        dropped
    }
    fn close(&self) {
        let mut g = self.slot.lock().unwrap_or_else(|e| e.into_inner());
        g.1 = true;
        self.ready.notify_one();
    }
    /// The next frame set, or None when closed and empty.
    fn take(&self) -> Option<Result<FrameInput, String>> {
        let mut g = self.slot.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(v) = g.0.take() {
                return Some(v);
            }
            if g.1 {
                return None;
            }
            g = self.ready.wait(g).unwrap_or_else(|e| e.into_inner());
        }
    }
}

enum Queue {
    Channel(Receiver<Result<FrameInput, String>>),
    Mailbox(Arc<Mailbox>),
}

impl Queue {
    fn next(&self) -> Option<Result<FrameInput, String>> {
        match self {
            Queue::Channel(r) => r.recv().ok(),
            Queue::Mailbox(m) => m.take(),
        }
    }
}

/// Runs `pipeline` over `source` (frame sets, or why one could not be read) until it ends or
/// `stop` is set, calling `on_frame` with each result on the calling thread. Only a bad
/// configuration or an `on_frame` error ends the run early with an error.
pub fn run_stream<S, F>(pipeline: &mut Pipeline, source: S, pace: Pace, stop: &StopFlag, mut on_frame: F) -> anyhow::Result<RunSummary>
where
    S: Iterator<Item = Result<FrameInput, String>> + Send,
    F: FnMut(&FrameResult, &RunStats) -> anyhow::Result<()>,
{
    let t0 = Instant::now();
    let dropped = Arc::new(AtomicUsize::new(0));
    let (cams, fusion) = pipeline.split();
    let mut stats = RunStats::default();
    let (set_tx, set_rx) = sync_channel::<Result<CameraSet, String>>(1);
    // Each stage gets its own worker pool: in one shared pool the fusion stage's short parallel
    // jobs would queue behind the camera stage's long inference jobs; with two pools the OS
    // shares the cores between them (figures in docs/results.md).
    let (camera_pool, fusion_pool) = (stage_pool("camera")?, stage_pool("fusion")?);
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let queue = spawn_source(scope, source, pace, stop.clone(), Arc::clone(&dropped));
        let pool = &camera_pool;
        scope.spawn(move || pool.install(|| camera_thread(cams, queue, set_tx)));
        for set in set_rx.iter() {
            stats.elapsed_s = t0.elapsed().as_secs_f64();
            stats.frames_dropped = dropped.load(Ordering::SeqCst);
            let set = match set {
                Ok(s) => s,
                Err(e) => {
                    stats.frames_unreadable += 1;
                    stats.source_errors.push(e);
                    continue;
                }
            };
            let result: Result<FrameResult, PipelineError> = fusion_pool.install(|| fuse_set(fusion, set));
            let result = match result {
                Ok(r) => r,
                Err(e) => {
                    stop.stop(1);
                    drain(&set_rx);
                    return Err(e.into());
                }
            };
            stats.frames_done += 1;
            stats.persons = result.report.persons;
            stats.last_frame = Some(result.report.frame);
            if result.report.all_views_failed() {
                stats.frames_all_views_failed += 1;
            }
            stats.elapsed_s = t0.elapsed().as_secs_f64();
            if let Err(e) = on_frame(&result, &stats) {
                stop.stop(1);
                drain(&set_rx);
                return Err(e);
            }
        }
        Ok(())
    })?;
    stats.elapsed_s = t0.elapsed().as_secs_f64();
    stats.frames_dropped = dropped.load(Ordering::SeqCst);
    let stop = match stop.signal() {
        Some(s) => StopReason::Signal { signal: s },
        None => StopReason::EndOfSource,
    };
    Ok(RunSummary { stop, stats })
}

/// A worker pool for one stage, as wide as the machine.
fn stage_pool(name: &'static str) -> anyhow::Result<rayon::ThreadPool> {
    let n = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(move |i| format!("{name}-{i}"))
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the {name} stage's threads: {e}"))
}

/// Lets the stages wind down after an error (the camera thread must not block on a full queue).
fn drain(rx: &Receiver<Result<CameraSet, String>>) {
    while rx.recv().is_ok() {}
}

fn camera_thread(cams: &[crate::pipeline::CameraStage], queue: Queue, out: SyncSender<Result<CameraSet, String>>) {
    while let Some(input) = queue.next() {
        let set = input.map(|i| run_cameras(cams, i));
        if out.send(set).is_err() {
            return;
        }
    }
}

/// Starts the source thread; returns the queue the camera thread reads.
fn spawn_source<'s, S>(scope: &'s std::thread::Scope<'s, '_>, source: S, pace: Pace, stop: StopFlag, dropped: Arc<AtomicUsize>) -> Queue
where
    S: Iterator<Item = Result<FrameInput, String>> + Send + 's,
{
    match pace {
        Pace::AsFastAsPossible => {
            let (tx, rx) = sync_channel(1);
            scope.spawn(move || {
                for f in source {
                    if stop.signal().is_some() || tx.send(f).is_err() {
                        return;
                    }
                }
            });
            Queue::Channel(rx)
        }
        Pace::Realtime { fps } => {
            let mb = Arc::new(Mailbox {
                slot: Mutex::new((None, false)),
                ready: Condvar::new(),
            });
            let m = Arc::clone(&mb);
            let period = Duration::from_secs_f64(1.0 / fps.max(1e-3));
            scope.spawn(move || {
                let start = Instant::now();
                for (k, f) in source.enumerate() {
                    let due = start + period * k as u32;
                    while Instant::now() < due {
                        if stop.signal().is_some() {
                            m.close();
                            return;
                        }
                        std::thread::sleep((due - Instant::now()).min(Duration::from_millis(20)));
                    }
                    if stop.signal().is_some() {
                        break;
                    }
                    if m.put(f) {
                        dropped.fetch_add(1, Ordering::SeqCst);
                    }
                }
                m.close();
            });
            Queue::Mailbox(mb)
        }
    }
}
