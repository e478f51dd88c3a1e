//! ONNX Runtime, loaded at run time (`ort` with `load-dynamic`): nothing is downloaded at
//! build time. The shared library comes from an explicit path, `ORT_DYLIB_PATH`, or the
//! project's venv (`.venv/lib/python3*/site-packages/onnxruntime/capi/`, made by
//! `scripts/setup.sh`), searched from the working folder and the executable's folders.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where inference runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Device {
    /// ONNX Runtime's CPU provider.
    #[default]
    Cpu,
    /// The CUDA execution provider (needs a GPU build of ONNX Runtime, `onnxruntime-gpu`).
    Cuda,
}

/// Why ONNX Runtime is not available.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RuntimeError {
    /// No library found anywhere it was looked for.
    #[error(
        "ONNX Runtime not found (looked in: {looked}); run scripts/setup.sh (it installs the \
         onnxruntime wheel into .venv), or point ORT_DYLIB_PATH or --ort-lib at \
         libonnxruntime.so (1.24 or newer), or score with --segmenter region"
    )]
    NotFound {
        /// The places searched.
        looked: String,
    },
    /// The library exists but cannot be used (not ONNX Runtime, or too old).
    #[error("cannot use ONNX Runtime {path}: {message}")]
    Unusable {
        /// The library.
        path: PathBuf,
        /// What failed (the loader's message names the version it wants).
        message: String,
    },
    /// A different library was loaded earlier in this process.
    #[error("ONNX Runtime {loaded} is already loaded; {wanted} cannot replace it in this process")]
    AlreadyLoaded {
        /// The one in use.
        loaded: PathBuf,
        /// The one asked for.
        wanted: PathBuf,
    },
}

static LOADED: OnceLock<Result<(PathBuf, ort::environment::Environment), RuntimeError>> =
    OnceLock::new();

fn venv_libraries(root: &Path) -> Vec<PathBuf> {
    let lib = root.join(".venv").join("lib");
    let Ok(pythons) = std::fs::read_dir(&lib) else {
        return Vec::new();
    };
    let mut found = Vec::new();
    let mut pythons: Vec<PathBuf> = pythons.flatten().map(|e| e.path()).collect();
    pythons.sort();
    for py in pythons {
        let capi = py.join("site-packages").join("onnxruntime").join("capi");
        let Ok(entries) = std::fs::read_dir(&capi) else {
            continue;
        };
        let mut libs: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("libonnxruntime.so"))
            })
            .collect();
        libs.sort();
        found.extend(libs);
    }
    found
}

/// The library to load: `explicit`, else `ORT_DYLIB_PATH`, else the first venv found from the
/// working folder or the executable's folder upwards.
pub fn find_library(explicit: Option<&Path>) -> Result<PathBuf, RuntimeError> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let mut roots = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        roots.extend(cwd.ancestors().map(Path::to_path_buf));
    }
    if let Ok(exe) = std::env::current_exe() {
        roots.extend(exe.ancestors().skip(1).map(Path::to_path_buf));
    }
    for root in &roots {
        if let Some(lib) = venv_libraries(root).into_iter().next() {
            return Ok(lib);
        }
    }
    Err(RuntimeError::NotFound {
        looked: "--ort-lib, ORT_DYLIB_PATH, .venv/lib/python*/site-packages/onnxruntime/capi \
                 above the working folder and the executable"
            .into(),
    })
}

/// Loads ONNX Runtime once per process and returns its environment. A second call with
/// another library is refused (a process holds one runtime).
pub fn environment(explicit: Option<&Path>) -> Result<ort::environment::Environment, RuntimeError> {
    let wanted = find_library(explicit)?;
    let loaded = LOADED.get_or_init(|| {
        if !wanted.exists() {
            return Err(RuntimeError::Unusable {
                path: wanted.clone(),
                message: "no such file".into(),
            });
        }
        let builder = ort::init_from(&wanted).map_err(|e| RuntimeError::Unusable {
            path: wanted.clone(),
            message: e.to_string(),
        })?;
        let env = builder
            .with_name("softspin")
            .with_telemetry(false)
            .build()
            .map_err(|e| RuntimeError::Unusable {
                path: wanted.clone(),
                message: e.to_string(),
            })?;
        Ok((wanted.clone(), env))
    });
    match loaded {
        Ok((path, env)) if explicit.is_none() || *path == wanted => Ok(env.clone()),
        Ok((path, _)) => Err(RuntimeError::AlreadyLoaded {
            loaded: path.clone(),
            wanted,
        }),
        Err(e) => Err(e.clone()),
    }
}
