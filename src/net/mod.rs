//! bodyfuse on a camera network (OpenPTrack's design: detection where the camera is, only
//! results on the network, fusion in one place), over Zenoh ([`session`], the only user of the
//! `zenoh` crate).
//!
//! # Key expressions (`<site>`: the deployment's name, `<id>`: the rig's camera id)
//!
//! | Key | Publisher | Payload |
//! |---|---|---|
//! | `bodyfuse/<site>/cam/<id>/view` | camera node | view result ([`crate::wire`], format `BFVR` v1), attachment [`message::Stamp`] |
//! | `bodyfuse/<site>/persons` | fusion node | per-person results, JSON ([`persons`]) |
//! | `bodyfuse/<site>/cam/<id>/rgbd` | a capture program | RGB-D frame ([`message::RgbdFrame`]) for `--source zenoh` |
//!
//! ROS 2 camera topics are read by [`ros2`] (both the `rmw_zenoh` and the
//! `zenoh-bridge-ros2dds` key layouts).

pub mod camera_node;
pub mod feeds;
pub mod fusion_node;
pub mod group;
pub mod message;
pub mod persons;
pub mod queue;
pub mod ros2;
pub mod session;

pub use session::{NetConfig, NetError, Session};

/// Why a site or camera id cannot be part of a key expression.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("{what} `{value}` cannot be part of a Zenoh key: {reason}")]
pub struct KeyError {
    pub what: &'static str,
    pub value: String,
    pub reason: &'static str,
}

/// Checks that `value` is one non-empty key chunk without wildcards or separators.
pub fn check_chunk(what: &'static str, value: &str) -> Result<(), KeyError> {
    let reason = if value.is_empty() {
        Some("it is empty")
    } else if value.contains('/') {
        Some("it contains '/'")
    } else if value.contains(['*', '$', '?', '#']) {
        Some("it contains one of * $ ? #")
    } else if value.chars().any(char::is_whitespace) {
        Some("it contains white space")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(KeyError {
            what,
            value: value.to_owned(),
            reason,
        }),
        None => Ok(()),
    }
}

/// `bodyfuse/<site>/cam/<id>/view`.
pub fn view_key(site: &str, camera_id: &str) -> String {
    format!("bodyfuse/{site}/cam/{camera_id}/view")
}

/// Every camera's view key of `site`.
pub fn views_key(site: &str) -> String {
    format!("bodyfuse/{site}/cam/*/view")
}

/// `bodyfuse/<site>/persons`.
pub fn persons_key(site: &str) -> String {
    format!("bodyfuse/{site}/persons")
}

/// `bodyfuse/<site>/cam/<id>/rgbd`.
pub fn rgbd_key(site: &str, camera_id: &str) -> String {
    format!("bodyfuse/{site}/cam/{camera_id}/rgbd")
}

/// The camera id of a view key of `site`, or None when `key` is not one.
pub fn camera_of_view_key<'k>(site: &str, key: &'k str) -> Option<&'k str> {
    let rest = key.strip_prefix("bodyfuse/")?.strip_prefix(site)?.strip_prefix("/cam/")?;
    let id = rest.strip_suffix("/view")?;
    (!id.is_empty() && !id.contains('/')).then_some(id)
}
