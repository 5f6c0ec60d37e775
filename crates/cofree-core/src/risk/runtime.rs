//! Where the ONNX Runtime shared library comes from: the config, `ORT_DYLIB_PATH`, or (for
//! tools and tests run from a checkout) the `onnxruntime` wheel in a virtual environment.

use std::path::{Path, PathBuf};

use crate::error::{CoreError, Result};

/// Environment variable naming the ONNX Runtime shared library when the config does not.
pub const ORT_DYLIB_ENV: &str = "ORT_DYLIB_PATH";

/// The runtime library path: `explicit`, else `ORT_DYLIB_PATH`.
pub fn resolve_runtime(explicit: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = explicit {
        return Ok(p.to_path_buf());
    }
    match std::env::var_os(ORT_DYLIB_ENV) {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        _ => Err(CoreError::Estimator {
            path: PathBuf::from("<onnxruntime>"),
            message: format!(
                "no ONNX Runtime library given: set the config's runtime path or {ORT_DYLIB_ENV} \
                 (the onnxruntime PyPI wheel ships it as onnxruntime/capi/libonnxruntime.so.1.*)"
            ),
        }),
    }
}

/// The library the `onnxruntime` wheel installed into the virtual environment `venv`
/// (`lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.*`), if any.
pub fn venv_runtime(venv: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(venv.join("lib"))
        .ok()?
        .flatten()
        .filter_map(|py| std::fs::read_dir(py.path().join("site-packages/onnxruntime/capi")).ok())
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so."))
        })
        .collect();
    found.sort();
    found.pop()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explicit_runtime_wins() {
        let p = Path::new("/opt/ort/libonnxruntime.so.1.20.0");
        assert_eq!(resolve_runtime(Some(p)).unwrap(), p);
    }

    #[test]
    fn the_newest_wheel_library_is_found() {
        let dir = std::env::temp_dir().join(format!("cofree-venv-{}", std::process::id()));
        let capi = dir.join("lib/python3.11/site-packages/onnxruntime/capi");
        std::fs::create_dir_all(&capi).unwrap();
        for n in [
            "libonnxruntime.so.1.19.0",
            "libonnxruntime.so.1.20.1",
            "other.so",
        ] {
            std::fs::write(capi.join(n), b"").unwrap();
        }
        assert_eq!(
            venv_runtime(&dir),
            Some(capi.join("libonnxruntime.so.1.20.1"))
        );
        assert_eq!(venv_runtime(&dir.join("nope")), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
