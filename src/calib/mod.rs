//! Calibrated camera rigs: the camera model, the `rig.yaml` format and importers.

pub mod camera;
pub mod import;
pub mod rig;

pub use camera::{DistortionModel, PinholeCamera, ProjectionReject};
pub use rig::{CalibError, CameraSpec, DepthSpec, DistortionSpec, IntrinsicsSpec, PoseSpec, RgbdCamera, Rig, RigSpec};
