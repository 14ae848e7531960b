//! The Zenoh adapter: the only module that uses the `zenoh` crate. A [`Session`] opened from
//! Zenoh's own JSON5 configuration file or from bodyfuse's loopback default, publishers with a
//! message stamp as attachment, and subscribers that hand each sample to a callback.
//!
//! The default session is a peer that listens on loopback only and does not scout by multicast
//! (Zenoh's own default listens on every interface and scouts the LAN): nodes find each other
//! through the endpoints they are told to listen on and connect to.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The port the fusion node listens on by default (loopback). 7447 is left to a Zenoh router
/// (`zenohd`, `rmw_zenohd`) on the same machine.
pub const DEFAULT_FUSION_PORT: u16 = 7448;

/// How a node joins the Zenoh network.
#[derive(Clone, Debug, Default)]
pub struct NetConfig {
    /// A Zenoh configuration file (JSON5, Zenoh's own format); None: the loopback default.
    pub zenoh_config: Option<PathBuf>,
    /// Endpoints to listen on (e.g. `tcp/127.0.0.1:7448`); replace the file's when given.
    pub listen: Vec<String>,
    /// Endpoints to connect to (other nodes, or a router); replace the file's when given.
    pub connect: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh config {path}: {message}")]
    Config { path: PathBuf, message: String },
    #[error("zenoh config `{key}` = {value}: {message}")]
    Setting { key: String, value: String, message: String },
    #[error("cannot open the zenoh session: {message}")]
    Open { message: String },
    #[error("key expression `{key}`: {message}")]
    Declare { key: String, message: String },
    #[error("publishing on `{key}`: {message}")]
    Publish { key: String, message: String },
}

/// An open Zenoh session.
pub struct Session {
    inner: zenoh::Session,
}

fn setting(cfg: &mut zenoh::Config, key: &str, value: String) -> Result<(), NetError> {
    cfg.insert_json5(key, &value).map_err(|e| NetError::Setting {
        key: key.into(),
        value,
        message: e.to_string(),
    })
}

fn endpoints_json(eps: &[String]) -> String {
    serde_json::to_string(eps).unwrap_or_else(|_| "[]".into())
}

impl Session {
    /// Opens a session as `net` says (see [`NetConfig`]).
    pub fn open(net: &NetConfig) -> Result<Session, NetError> {
        let mut cfg = match &net.zenoh_config {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| NetError::Config {
                path: p.clone(),
                message: e.to_string(),
            })?,
            None => {
                let mut c = zenoh::Config::default();
                setting(&mut c, "mode", "\"peer\"".into())?;
                setting(&mut c, "scouting/multicast/enabled", "false".into())?;
                setting(&mut c, "listen/endpoints", endpoints_json(&["tcp/127.0.0.1:0".into()]))?;
                c
            }
        };
        if !net.listen.is_empty() {
            setting(&mut cfg, "listen/endpoints", endpoints_json(&net.listen))?;
        }
        if !net.connect.is_empty() {
            setting(&mut cfg, "connect/endpoints", endpoints_json(&net.connect))?;
        }
        let inner = zenoh::open(cfg).wait().map_err(|e| NetError::Open { message: e.to_string() })?;
        Ok(Session { inner })
    }

    /// A publisher on `key`. Messages are sent reliably and block (rather than drop) when the
    /// network is congested: the camera node then skips frames, and counts them.
    pub fn publisher(&self, key: &str) -> Result<Publisher, NetError> {
        let p = self
            .inner
            .declare_publisher(key.to_owned())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(|e| NetError::Declare {
                key: key.into(),
                message: e.to_string(),
            })?;
        Ok(Publisher { key: key.into(), inner: p })
    }

    /// Calls `on_sample` for every sample on `key` (a key expression, wildcards allowed), on
    /// Zenoh's threads: it must return quickly. Samples of more than `max_payload_bytes` are
    /// passed without their payload (`payload` = None) so they can be counted and refused
    /// without copying.
    pub fn subscribe<F>(&self, key: &str, max_payload_bytes: usize, on_sample: F) -> Result<Subscription, NetError>
    where
        F: Fn(Received<'_>) + Send + Sync + 'static,
    {
        let s = self
            .inner
            .declare_subscriber(key.to_owned())
            .callback(move |sample| {
                let len = sample.payload().len();
                let payload = (len <= max_payload_bytes).then(|| sample.payload().to_bytes());
                let attachment = sample.attachment().map(|a| a.to_bytes());
                on_sample(Received {
                    key: sample.key_expr().as_str(),
                    payload_len: len,
                    payload,
                    attachment,
                });
            })
            .wait()
            .map_err(|e| NetError::Declare {
                key: key.into(),
                message: e.to_string(),
            })?;
        Ok(Subscription { _inner: s })
    }

    /// Publishes one message without declaring a publisher.
    pub fn put(&self, key: &str, payload: Vec<u8>) -> Result<(), NetError> {
        self.inner.put(key.to_owned(), payload).wait().map_err(|e| NetError::Publish {
            key: key.into(),
            message: e.to_string(),
        })
    }
}

/// A declared publisher.
pub struct Publisher {
    key: String,
    inner: zenoh::pubsub::Publisher<'static>,
}

impl Publisher {
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Publishes `payload`, with `attachment` when given.
    pub fn put(&self, payload: Vec<u8>, attachment: Option<Vec<u8>>) -> Result<(), NetError> {
        let b = self.inner.put(payload);
        let b = match attachment {
            Some(a) => b.attachment(a),
            None => b,
        };
        b.wait().map_err(|e| NetError::Publish {
            key: self.key.clone(),
            message: e.to_string(),
        })
    }

    /// Whether a subscriber for this key is known.
    pub fn has_subscriber(&self) -> bool {
        self.inner.matching_status().wait().map(|m| m.matching()).unwrap_or(false)
    }

    /// Waits up to `timeout` for a subscriber; true when one appeared.
    pub fn wait_for_subscriber(&self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        loop {
            if self.has_subscriber() {
                return true;
            }
            if t0.elapsed() >= timeout {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A declared subscriber; dropping it ends the subscription.
pub struct Subscription {
    _inner: zenoh::pubsub::Subscriber<()>,
}

/// One sample as the subscriber callback sees it.
pub struct Received<'a> {
    pub key: &'a str,
    pub payload_len: usize,
    /// None when the payload was over the size limit.
    pub payload: Option<Cow<'a, [u8]>>,
    pub attachment: Option<Cow<'a, [u8]>>,
}

/// Checks that a Zenoh configuration file parses (for `node` commands, before anything runs).
pub fn check_config_file(path: &Path) -> Result<(), NetError> {
    zenoh::Config::from_file(path).map(|_| ()).map_err(|e| NetError::Config {
        path: path.to_owned(),
        message: e.to_string(),
    })
}
