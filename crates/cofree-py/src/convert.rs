//! Conversions between Python objects and the core's types, shared by the bindings.

use std::path::{Path, PathBuf};

use cofree_core::CoreError;
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use numpy::ndarray::{Array, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use rayon::prelude::*;

pub(crate) fn core_err(e: CoreError) -> PyErr {
    match e {
        CoreError::Io { ref path, .. } if !path.exists() => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A float64 array copied out of any array-like, with its shape.
pub(crate) struct Arr {
    pub(crate) data: Vec<f64>,
    pub(crate) shape: Vec<usize>,
}

pub(crate) fn array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Arr> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let kind = np
        .call_method1("asarray", (obj,))
        .map_err(|e| PyValueError::new_err(format!("{name}: not an array ({e})")))?;
    let dtype_kind: String = kind.getattr("dtype")?.getattr("kind")?.extract()?;
    if !matches!(dtype_kind.as_str(), "f" | "i" | "u") {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a real numeric array, got dtype kind '{dtype_kind}'"
        )));
    }
    let conv = np.call_method1("ascontiguousarray", (kind, "float64"))?;
    let arr = conv
        .cast::<PyArrayDyn<f64>>()
        .map_err(|_| PyValueError::new_err(format!("{name}: cannot convert to float64")))?;
    let ro = arr.readonly();
    let shape = ro.shape().to_vec();
    let data = ro
        .as_slice()
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?
        .to_vec();
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: non-finite value (NaN or inf) at flat index {i}"
        )));
    }
    Ok(Arr { data, shape })
}

/// `(dof,)` or `(N, dof)` -> (N, flat rows).
pub(crate) fn rows(a: Arr, width: usize, name: &str) -> PyResult<(usize, Vec<f64>)> {
    match a.shape.as_slice() {
        [w] if *w == width => Ok((1, a.data)),
        [n, w] if *w == width => Ok((*n, a.data)),
        s => Err(PyValueError::new_err(format!(
            "{name}: expected shape ({width},) or (N, {width}), got {s:?}"
        ))),
    }
}

pub(crate) fn pose_from(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Isometry3<f64>> {
    let a = array(obj, name)?;
    if a.shape != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a 4x4 homogeneous transform, got shape {:?}",
            a.shape
        )));
    }
    let m = Matrix4::from_row_slice(&a.data);
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    if (r.transpose() * r - Matrix3::identity()).norm() > 1e-6 || r.determinant() < 0.0 {
        return Err(PyValueError::new_err(format!(
            "{name}: the 3x3 block is not a rotation matrix"
        )));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        rot,
    ))
}

pub(crate) fn mat4(iso: &Isometry3<f64>) -> [f64; 16] {
    let m = iso.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

pub(crate) fn nd<'py>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = Array::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

pub(crate) fn nd_bool<'py>(
    py: Python<'py>,
    data: Vec<bool>,
) -> PyResult<Bound<'py, PyArrayDyn<bool>>> {
    let n = data.len();
    let a = Array::from_shape_vec(IxDyn(&[n]), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// Runs `f` over `0..n` with one scratch per rayon worker, or sequentially when `threads == 1`.
pub(crate) fn par_map<S, T: Send>(
    n: usize,
    threads: Option<usize>,
    init: impl Fn() -> S + Sync + Send,
    f: impl Fn(&mut S, usize) -> T + Sync + Send,
) -> Vec<T> {
    match threads {
        Some(1) => {
            let mut s = init();
            (0..n).map(|i| f(&mut s, i)).collect()
        }
        Some(t) => match rayon::ThreadPoolBuilder::new().num_threads(t).build() {
            Ok(pool) => pool.install(|| (0..n).into_par_iter().map_init(&init, &f).collect()),
            Err(_) => (0..n).into_par_iter().map_init(init, f).collect(),
        },
        None => (0..n).into_par_iter().map_init(init, f).collect(),
    }
}

pub(crate) fn json_err(what: &str, e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {e}"))
}

/// `runtime`, else `ORT_DYLIB_PATH`, else the library inside the installed `onnxruntime`
/// package.
pub(crate) fn find_runtime(py: Python<'_>, runtime: Option<PathBuf>) -> PyResult<Option<PathBuf>> {
    if runtime.is_some()
        || std::env::var_os(cofree_core::risk::ORT_DYLIB_ENV).is_some_and(|v| !v.is_empty())
    {
        return Ok(runtime);
    }
    let Ok(ort) = py.import("onnxruntime") else {
        return Ok(None);
    };
    let file: String = ort.getattr("__file__")?.extract()?;
    let capi = Path::new(&file).with_file_name("capi");
    let found = std::fs::read_dir(&capi)
        .ok()
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so"))
        });
    Ok(found)
}
