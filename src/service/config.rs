//! `bodyfuse serve`'s configuration (`service.yaml`, see `examples/service.yaml`): where frame
//! sets come from, what runs on them, where the results go. Every field has a default
//! (`bodyfuse config --print-default` prints them); unknown fields are errors.

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Where the service's frame sets come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum SourceConfig {
    /// A recording folder, replayed once or in a loop.
    Recording {
        path: PathBuf,
        #[serde(default)]
        r#loop: bool,
    },
    /// A folder in the recording layout that a capture program writes frame sets into: frame
    /// set k is taken when every camera's colour and depth image for k exist and have not
    /// changed for `settle_s` seconds.
    Folder {
        path: PathBuf,
        #[serde(default = "default_poll")]
        poll_interval_s: f64,
        #[serde(default = "default_settle")]
        settle_s: f64,
    },
}

fn default_poll() -> f64 {
    0.1
}
fn default_settle() -> f64 {
    0.2
}

/// Where the Rerun stream goes (any combination).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewerConfig {
    /// Start a viewer (the set-up's `rerun`).
    pub spawn: bool,
    /// Stream to a running viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    pub connect: Option<String>,
    /// Host the gRPC endpoint in-process on this address (e.g. `127.0.0.1:9876`).
    pub serve: Option<String>,
    /// Also save the stream to this `.rrd` file.
    pub save: Option<PathBuf>,
}

/// The service.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    pub source: SourceConfig,
    /// Take frame sets at the recording's rate, dropping those the stages cannot keep up with
    /// (recording sources; a folder source is always live).
    pub realtime: bool,
    /// `bodypix`, `masks` or a parser spec YAML.
    pub parser: String,
    /// `yolox`, `gt` or a detector spec YAML (default: as `run`).
    pub detector: Option<String>,
    /// Pipeline config YAML (`examples/run.yaml` format).
    pub pipeline_config: Option<PathBuf>,
    /// Body model npz (default: the shipped Anny model).
    pub model: Option<PathBuf>,
    /// Fitter config YAML.
    pub fit_config: Option<PathBuf>,
    pub no_fit: bool,
    /// Output folder: report, and per-frame files when `write_frames`.
    pub out: PathBuf,
    pub write_frames: bool,
    pub viewer: ViewerConfig,
    /// Path of libonnxruntime (default: ORT_DYLIB_PATH, then the set-up's).
    pub ort_library: Option<PathBuf>,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            source: SourceConfig::Recording {
                path: PathBuf::from("examples/sample"),
                r#loop: false,
            },
            realtime: true,
            parser: "bodypix".into(),
            detector: None,
            pipeline_config: None,
            model: None,
            fit_config: None,
            no_fit: false,
            out: PathBuf::from("out/service"),
            write_frames: false,
            viewer: ViewerConfig::default(),
            ort_library: None,
        }
    }
}

impl ServiceConfig {
    pub fn from_yaml_str(text: &str) -> Result<ServiceConfig, String> {
        let c: ServiceConfig = serde_norway::from_str(text).map_err(|e| e.to_string())?;
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), String> {
        if let SourceConfig::Folder {
            poll_interval_s, settle_s, ..
        } = &self.source
        {
            if !(poll_interval_s.is_finite() && *poll_interval_s > 0.0 && *poll_interval_s <= 60.0) {
                return Err(format!("source.poll_interval_s: must be in (0, 60] s, got {poll_interval_s}"));
            }
            if !(settle_s.is_finite() && *settle_s >= 0.0 && *settle_s <= 60.0) {
                return Err(format!("source.settle_s: must be in [0, 60] s, got {settle_s}"));
            }
        }
        Ok(())
    }

    /// The default configuration as documented YAML.
    pub fn default_yaml() -> String {
        let body = serde_norway::to_string(&ServiceConfig::default()).unwrap_or_default();
        format!(
            "# bodyfuse service config (`bodyfuse serve --config <this file>`); every field is optional.\n\
             # source: {{kind: recording, path, loop}} or {{kind: folder, path, poll_interval_s, settle_s}}\n\
             # viewer: any of spawn / connect / serve / save.\n{body}"
        )
    }
}
