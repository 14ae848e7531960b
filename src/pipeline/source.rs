//! Frame sources: where [`super::FrameInput`]s come from. [`RecordingSource`] reads a recording
//! folder; asked for ground truth ([`TruthInputs`]) it also hands each view the recording's
//! ground-truth part masks (for the `masks` parser) and instance masks (for the `gt` detector).

use super::{CameraInput, FrameInput};
use crate::recording::{Recording, RecordingError, SyncMode};

/// Which ground-truth images a [`RecordingSource`] adds to each view.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TruthInputs {
    /// Ground-truth part ids as the view's masks, where the recording has no `masks/` of its own.
    pub part_masks: bool,
    /// Ground-truth person instances.
    pub instances: bool,
}

/// Frame sets of a recording on disk.
pub struct RecordingSource<'r> {
    rec: &'r Recording,
    truth: TruthInputs,
    sync: SyncMode,
}

impl<'r> RecordingSource<'r> {
    pub fn new(rec: &'r Recording, truth: TruthInputs) -> Self {
        RecordingSource {
            rec,
            truth,
            sync: SyncMode::Index,
        }
    }

    pub fn with_sync(mut self, sync: SyncMode) -> Self {
        self.sync = sync;
        self
    }

    pub fn recording(&self) -> &'r Recording {
        self.rec
    }

    /// Frame set `index`. Per-view read problems are inside the views; an out-of-range index is
    /// an error.
    pub fn frame(&self, index: usize) -> Result<FrameInput, RecordingError> {
        let set = self.rec.frame_synced(index, self.sync)?;
        let mut input = FrameInput::from(set);
        for v in &mut input.views {
            self.add_truth(v);
        }
        Ok(input)
    }

    /// One camera's view of frame `index` (for a camera node: no other camera is read).
    pub fn camera_frame(&self, camera_index: usize, index: usize) -> Result<CameraInput, RecordingError> {
        let mut input = CameraInput::from(self.rec.read_camera_frame(camera_index, index)?);
        self.add_truth(&mut input);
        Ok(input)
    }

    fn add_truth(&self, v: &mut CameraInput) {
        if self.truth.part_masks && v.masks.is_none() {
            match self.rec.gt_parts(v.camera_index, v.frame_index) {
                Ok(m) => v.masks = Some(m),
                Err(e) => v.problems.push(format!("no masks/ and no ground-truth parts: {e}")),
            }
        }
        if self.truth.instances {
            match self.rec.gt_instances(v.camera_index, v.frame_index) {
                Ok(m) => v.instances = Some(m),
                Err(e) => v.problems.push(format!("no ground-truth instances: {e}")),
            }
        }
    }
}
