//! `cofree.RiskModel`: the learned estimator as the daemon runs it.

use std::path::PathBuf;

use cofree_core::risk::{
    CandidateGeometry, OnnxRisk, OnnxRiskOptions, RiskBatch, RiskEstimate, RiskEstimator,
};
use cofree_core::robot::{Arm, Robot as CoreRobot};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::*;
use crate::robot::PyRobot;

/// The learned risk estimator exactly as the daemon runs it (`cofree_core::risk::OnnxRisk`:
/// Rust, `ort`, the ONNX Runtime library of the `onnxruntime` wheel, one intra-op thread).
#[pyclass(module = "cofree._native", name = "RiskModel", unsendable)]
pub struct PyRiskModel {
    inner: OnnxRisk,
    robot: CoreRobot,
    meta_json: String,
}

#[pymethods]
impl PyRiskModel {
    /// Loads `onnx_path` and its metadata (`metadata`, default the same path with `.json`),
    /// with ONNX Runtime from `runtime`, else `ORT_DYLIB_PATH`, else the installed
    /// `onnxruntime` package. Every check (hash, signature, self-test) happens here. `robot`
    /// gives the tool poses of the observation (default: the shipped dual PiPER).
    #[new]
    #[pyo3(signature = (onnx_path, runtime=None, metadata=None, threads=1, robot=None))]
    fn new(
        py: Python<'_>,
        onnx_path: PathBuf,
        runtime: Option<PathBuf>,
        metadata: Option<PathBuf>,
        threads: usize,
        robot: Option<&PyRobot>,
    ) -> PyResult<Self> {
        let runtime = find_runtime(py, runtime)?;
        let opts = OnnxRiskOptions {
            model: onnx_path.clone(),
            metadata: metadata.clone(),
            runtime,
            intra_threads: threads,
        };
        let inner = py.detach(|| OnnxRisk::load(&opts)).map_err(core_err)?;
        let meta_path = metadata.unwrap_or_else(|| onnx_path.with_extension("json"));
        let meta_json = std::fs::read_to_string(&meta_path).map_err(|e| json_err("metadata", e))?;
        let robot = match robot {
            Some(r) => r.checker.robot().clone(),
            None => CoreRobot::piper_dual().map_err(core_err)?,
        };
        Ok(Self {
            inner,
            robot,
            meta_json,
        })
    }

    /// The metadata JSON as a dict.
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.meta_json.as_str(),))
    }

    /// `(tau_up, tau_down)` chosen on the calibration split.
    #[getter]
    fn thresholds(&self) -> (f64, f64) {
        (self.inner.metadata().tau_up, self.inner.metadata().tau_down)
    }

    /// Scores candidate chunks of one state: `q` ((dof,) joint vector, or (12,) arm joints
    /// with the jaws taken from `grippers`), `grippers` ((2,) jaw joints, m), `z` ((z_dim,)),
    /// `chunks` ((N, H, 14) or (H, 14) Cartesian increments as in the data set). Returns a
    /// dict of (N,) float64 arrays `risk`, `d_min_mm`, `ttc_s`: the model's output alone (no
    /// geometric floor: that needs the candidates' trajectories, which the control step has).
    fn predict<'py>(
        &mut self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        grippers: &Bound<'py, PyAny>,
        z: &Bound<'py, PyAny>,
        chunks: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let dof = self.robot.dof();
        let qa = array(q, "q")?;
        let ga = array(grippers, "grippers")?;
        if ga.shape != [2] {
            return Err(PyValueError::new_err(format!(
                "grippers: expected shape (2,), got {:?}",
                ga.shape
            )));
        }
        let mut full = match qa.shape.as_slice() {
            [n] if *n == dof => qa.data.clone(),
            [12] => {
                let mut v = vec![0.0; dof];
                let arm_dofs: Vec<usize> = Arm::BOTH
                    .iter()
                    .flat_map(|&a| self.robot.arm(a).joint_dofs.clone())
                    .collect();
                for (k, &d) in arm_dofs.iter().enumerate() {
                    v[d] = qa.data[k];
                }
                v
            }
            s => {
                return Err(PyValueError::new_err(format!(
                    "q: expected ({dof},) or (12,), got {s:?}"
                )));
            }
        };
        for (k, &a) in Arm::BOTH.iter().enumerate() {
            if let Some(&d) = self.robot.arm(a).gripper_dofs.first() {
                full[d] = ga.data[k];
            }
        }
        let za = array(z, "z")?;
        let ca = array(chunks, "chunks")?;
        let h = self.inner.metadata().horizon;
        let n = match ca.shape.as_slice() {
            [hh, 14] if *hh == h => 1,
            [n, hh, 14] if *hh == h => *n,
            s => {
                return Err(PyValueError::new_err(format!(
                    "chunks: expected (N, {h}, 14) or ({h}, 14), got {s:?}"
                )));
            }
        };
        for (what, v) in [
            ("q", &full),
            ("grippers", &ga.data),
            ("z", &za.data),
            ("chunks", &ca.data),
        ] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(PyValueError::new_err(format!(
                    "{what}: non-finite value at index {i}"
                )));
            }
        }
        let zf: Vec<f32> = za.data.iter().map(|&v| v as f32).collect();
        let ee = self.robot.ee_poses(&full);
        let geometry = vec![
            CandidateGeometry {
                feasible: true,
                contact: false,
                d_min: f64::INFINITY,
                ttc: 0.0
            };
            n
        ];
        let batch = RiskBatch {
            q: &full,
            ee: &ee,
            grippers: &ga.data,
            z: &zf,
            horizon: h,
            actions: &ca.data,
            geometry: &geometry,
            dt: self.inner.metadata().dt_s,
        };
        let mut out = vec![RiskEstimate::default(); n];
        self.inner.estimate(&batch, &mut out).map_err(core_err)?;
        let d = PyDict::new(py);
        d.set_item("risk", nd(py, &[n], out.iter().map(|e| e.risk).collect())?)?;
        d.set_item(
            "d_min_mm",
            nd(py, &[n], out.iter().map(|e| e.d_min_mm).collect())?,
        )?;
        d.set_item(
            "ttc_s",
            nd(py, &[n], out.iter().map(|e| e.ttc_s).collect())?,
        )?;
        Ok(d)
    }
}
