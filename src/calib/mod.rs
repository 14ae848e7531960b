//! Calibrated camera rigs: the camera model, the `rig.yaml` format and importers, and
//! calibration itself: chessboard intrinsics, network extrinsics (pose graph + bundle
//! adjustment) and the drift check from depth (point-to-plane ICP).

pub mod board;
pub mod camera;
pub mod drift;
pub mod extrinsics;
pub mod icp;
pub mod import;
pub mod intrinsics;
pub mod network;
pub mod rig;

pub use camera::{DistortionModel, PinholeCamera, ProjectionReject};
pub use rig::{CalibError, CameraSpec, DepthSpec, DistortionSpec, IntrinsicsSpec, PoseSpec, RgbdCamera, Rig, RigSpec};
