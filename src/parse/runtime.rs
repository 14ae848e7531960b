//! ONNX Runtime: finding the shared library, initialising `ort` once, and the session pool.
//!
//! `ort` is built with `load-dynamic`, which panics at the first session when it cannot dlopen the
//! library. So the library is resolved here first — explicit config path, then `ORT_DYLIB_PATH`,
//! then the repository's install location `.ort/onnxruntime/capi/libonnxruntime.so.*` (from
//! `tools/setup.sh`) looked up from the current directory and from the executable's folder and its
//! ancestors (so `target/release/bodyfuse` finds `../../.ort`) — and a missing library becomes
//! [`ParseError::RuntimeNotFound`] listing where it looked.

use crate::parse::ParseError;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use serde::{Deserialize, Serialize};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Where ONNX Runtime is installed by `tools/setup.sh`, relative to the repository root.
pub const REPO_ORT_DIR: &str = ".ort/onnxruntime/capi";

/// Execution provider for new sessions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExecutionProvider {
    #[default]
    Cpu,
    /// CUDA (needs the `cuda` cargo feature and a CUDA build of ONNX Runtime; falls back to CPU
    /// with a warning from ONNX Runtime when CUDA cannot start).
    Cuda,
}

/// Runtime settings shared by all models.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Path of `libonnxruntime.so.*`; None = `ORT_DYLIB_PATH`, then the repository's `.ort/`.
    pub ort_library: Option<PathBuf>,
    /// Intra-op threads per session (0 = ONNX Runtime's default: one per core).
    pub intra_threads: usize,
    /// Sessions per model; cameras parsed in parallel take free sessions (1 = one shared session).
    pub sessions_per_model: usize,
    pub execution_provider: ExecutionProvider,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            ort_library: None,
            intra_threads: 1,
            sessions_per_model: 1,
            execution_provider: ExecutionProvider::Cpu,
        }
    }
}

impl RuntimeConfig {
    pub fn validate(&self) -> Result<(), ParseError> {
        if self.sessions_per_model == 0 || self.sessions_per_model > 64 {
            return Err(ParseError::Config {
                field: "sessions_per_model".into(),
                message: format!("{} must be in 1..=64", self.sessions_per_model),
            });
        }
        if self.intra_threads > 256 {
            return Err(ParseError::Config {
                field: "intra_threads".into(),
                message: format!("{} is too many", self.intra_threads),
            });
        }
        #[cfg(not(feature = "cuda"))]
        if self.execution_provider == ExecutionProvider::Cuda {
            return Err(ParseError::Config {
                field: "execution_provider".into(),
                message: "cuda needs bodyfuse built with `--features cuda`".into(),
            });
        }
        Ok(())
    }
}

/// The ONNX Runtime library in one folder, if any (highest version first when several).
fn library_in(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            p.is_file()
                && (n.starts_with("libonnxruntime.so")
                    || (n.starts_with("libonnxruntime") && n.ends_with(".dylib"))
                    || n == "onnxruntime.dll")
        })
        .collect();
    found.sort();
    found.pop()
}

/// Folders searched for `.ort/` when no path is configured: the current directory, then the
/// executable's folder and each of its ancestors.
pub fn default_search_roots() -> Vec<PathBuf> {
    let mut roots = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.push(cwd);
    }
    if let Ok(exe) = std::env::current_exe() {
        let exe = exe.canonicalize().unwrap_or(exe);
        roots.extend(exe.ancestors().skip(1).map(Path::to_owned));
    }
    // Each folder once (the working directory is often the executable's or one of its parents).
    let mut seen = std::collections::HashSet::new();
    roots.retain(|r| seen.insert(r.canonicalize().unwrap_or_else(|_| r.clone())));
    roots
}

/// Resolves the library: `explicit` (config), then `env_path` (`ORT_DYLIB_PATH`), then
/// `<root>/.ort/onnxruntime/capi/` for each root. An explicit or env path that does not exist is
/// an error (not silently skipped).
pub fn resolve_library(explicit: Option<&Path>, env_path: Option<OsString>, roots: &[PathBuf]) -> Result<PathBuf, ParseError> {
    if let Some(p) = explicit {
        return if p.is_file() {
            Ok(p.to_owned())
        } else {
            Err(ParseError::RuntimeNotFound {
                searched: vec![p.to_owned()],
            })
        };
    }
    if let Some(p) = env_path.filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(ParseError::RuntimeNotFound { searched: vec![p] })
        };
    }
    let mut searched = Vec::new();
    for r in roots {
        let dir = r.join(REPO_ORT_DIR);
        if let Some(lib) = library_in(&dir) {
            return Ok(lib);
        }
        searched.push(dir.join("libonnxruntime.so.*"));
    }
    Err(ParseError::RuntimeNotFound { searched })
}

static ENVIRONMENT: Mutex<Option<(Environment, PathBuf)>> = Mutex::new(None);

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Initialises ONNX Runtime once per process (later calls return the same environment and
/// ignore `config.ort_library`). Never panics on a missing or broken library.
pub fn environment(config: &RuntimeConfig) -> Result<(Environment, PathBuf), ParseError> {
    let mut env = lock(&ENVIRONMENT);
    if let Some(e) = env.as_ref() {
        return Ok(e.clone());
    }
    let path = resolve_library(
        config.ort_library.as_deref(),
        std::env::var_os("ORT_DYLIB_PATH"),
        &default_search_roots(),
    )?;
    let builder = ort::init_from(&path).map_err(|e| ParseError::RuntimeLoad {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let built = builder.with_name("bodyfuse").build().map_err(|e| ParseError::RuntimeLoad {
        path: path.clone(),
        message: e.to_string(),
    })?;
    *env = Some((built, path));
    env.as_ref().cloned().ok_or_else(|| ParseError::RuntimeLoad {
        path: PathBuf::new(),
        message: "environment vanished".into(),
    })
}

/// A few sessions of one model; [`SessionPool::with`] takes a free one (or waits for one).
pub struct SessionPool {
    sessions: Vec<Mutex<Session>>,
    next: AtomicUsize,
    pub model_path: PathBuf,
}

impl SessionPool {
    /// Loads `model_path` into `config.sessions_per_model` sessions.
    pub fn open(model_path: &Path, config: &RuntimeConfig) -> Result<SessionPool, ParseError> {
        config.validate()?;
        if !model_path.is_file() {
            return Err(ParseError::ModelLoad {
                path: model_path.to_owned(),
                message: "no such file".into(),
            });
        }
        let (env, _) = environment(config)?;
        let err = |e: String| ParseError::ModelLoad {
            path: model_path.to_owned(),
            message: e,
        };
        let mut sessions = Vec::with_capacity(config.sessions_per_model);
        for _ in 0..config.sessions_per_model {
            #[allow(unused_mut)]
            let mut b = Session::builder(&env)
                .map_err(|e| err(e.to_string()))?
                .with_optimization_level(GraphOptimizationLevel::All)
                .map_err(|e| err(e.to_string()))?
                .with_intra_threads(config.intra_threads)
                .map_err(|e| err(e.to_string()))?;
            #[cfg(feature = "cuda")]
            if config.execution_provider == ExecutionProvider::Cuda {
                b = b
                    .with_execution_providers([ort::ep::CUDA::default().build()])
                    .map_err(|e| err(e.to_string()))?;
            }
            let s = b.commit_from_file(model_path).map_err(|e| err(e.to_string()))?;
            sessions.push(Mutex::new(s));
        }
        Ok(SessionPool {
            sessions,
            next: AtomicUsize::new(0),
            model_path: model_path.to_owned(),
        })
    }

    pub fn len(&self) -> usize {
        self.sessions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sessions.is_empty()
    }

    /// Runs `f` with a free session: tries each without blocking, then waits on one (round robin).
    pub fn with<R>(&self, f: impl FnOnce(&mut Session) -> R) -> R {
        let n = self.sessions.len();
        let start = self.next.fetch_add(1, Ordering::Relaxed);
        for k in 0..n {
            if let Ok(mut s) = self.sessions[(start + k) % n].try_lock() {
                return f(&mut s);
            }
        }
        let mut s = lock(&self.sessions[start % n]);
        f(&mut s)
    }
}
