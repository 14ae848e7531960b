//! bodyfuse: a calibrated network of RGB-D cameras → a 3D body-part-labelled picture of every
//! person in the room, and a fitted body model for each.
//!
//! # Conventions (everywhere in the crate)
//! - Metres, radians, seconds. Names carry units where they could be ambiguous (`max_depth_m`).
//! - Camera frames are OpenCV optical frames: x right, y down, z forward.
//! - Transforms are named `a_from_b` (`p_world = world_from_cam * p_cam`).
//! - Depth images are uint16 in `depth_units_per_m` units per metre; 0 means no return.
//! - Left/right of a body part is the person's own left/right.
//! - Body models use their own native frame (the Anny default is Z up, the SMPL-X layout Y up);
//!   a fit's `global_orient`/`transl` map the model into the world frame.
//!
//! # Modules in pipeline order
//! `calib` (rigs) → `recording` (frames on disk) → `parse` (2D parsing + detection, the only
//! `ort` user) → `project` (back-projection) → `fuse` (multi-view fusion, seed 003) → `body`
//! (body model + LBS) → `fit` (SegFit-style fitting, seed 000) → `eval` (metrics) → `viz` (the
//! only `rerun` user) → `pipeline` (the per-frame job: camera stage | fusion stage) → `service`
//! (jobs, the pipelined run loop, outputs, the long-running service). `io` holds the output
//! writers. `cv` is the OpenCV adapter; `sim` the
//! ground-truth simulator. `net` runs the two stages as nodes of a camera network over Zenoh (its
//! `session` module is the only `zenoh` user) and reads ROS 2 messages; `bag` reads ROS 2 bags
//! (the only `mcap` user).

pub mod bag;
pub mod body;
pub mod calib;
pub mod cli;
pub mod cloud;
pub mod cv;
pub mod depth_edges;
pub mod eval;
pub mod fit;
pub mod fuse;
pub mod geom;
pub mod image;
pub mod io;
pub mod limits;
pub mod net;
pub mod parse;
pub mod parts;
pub mod pipeline;
pub mod project;
pub mod pseudo;
pub mod recording;
pub mod render;
pub mod service;
pub mod sim;
pub mod viz;
pub mod wire;
