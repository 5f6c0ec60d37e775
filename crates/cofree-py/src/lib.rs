//! Python bindings of the CoFree geometry core (`cofree._native`).
//!
//! Every batch call converts its inputs to float64 arrays, validates them (shape, NaN/inf),
//! releases the GIL and runs on rayon's thread pool (all cores), one workspace per thread.

mod piper;
mod wire;

use std::path::{Path, PathBuf};

use cofree_core::CoreError;
use cofree_core::clearance::{CollisionChecker, HorizonLabel, LabelConfig};
use cofree_core::gate::Reason;
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput, Variant};
use cofree_core::risk::{
    CandidateGeometry, OnnxRisk, OnnxRiskOptions, RiskBatch, RiskEstimate, RiskEstimator,
};
use cofree_core::robot::{Arm, ArmSpec, Robot as CoreRobot, Shape};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use numpy::ndarray::{Array, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;

fn core_err(e: CoreError) -> PyErr {
    match e {
        CoreError::Io { ref path, .. } if !path.exists() => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A float64 array copied out of any array-like, with its shape.
struct Arr {
    data: Vec<f64>,
    shape: Vec<usize>,
}

fn array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Arr> {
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
fn rows(a: Arr, width: usize, name: &str) -> PyResult<(usize, Vec<f64>)> {
    match a.shape.as_slice() {
        [w] if *w == width => Ok((1, a.data)),
        [n, w] if *w == width => Ok((*n, a.data)),
        s => Err(PyValueError::new_err(format!(
            "{name}: expected shape ({width},) or (N, {width}), got {s:?}"
        ))),
    }
}

fn pose_from(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Isometry3<f64>> {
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

fn mat4(iso: &Isometry3<f64>) -> [f64; 16] {
    let m = iso.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

fn nd<'py>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = Array::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

fn nd_bool<'py>(py: Python<'py>, data: Vec<bool>) -> PyResult<Bound<'py, PyArrayDyn<bool>>> {
    let n = data.len();
    let a = Array::from_shape_vec(IxDyn(&[n]), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}

/// Runs `f` over `0..n` with one scratch per rayon worker, or sequentially when `threads == 1`.
fn par_map<S, T: Send>(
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

/// The dual-arm robot: kinematics, clearance and horizon labels (distances in m, angles in
/// rad, times in s).
#[pyclass(module = "cofree._native", name = "Robot")]
#[derive(Clone)]
pub struct PyRobot {
    checker: CollisionChecker,
    urdf: Option<PathBuf>,
}

impl PyRobot {
    fn dof(&self) -> usize {
        self.checker.robot().dof()
    }
}

/// One chunk's labels with its joint trajectory and per-step minimum distances, or its error.
type LabelResult = Result<(HorizonLabel, Vec<f64>, Vec<f64>), CoreError>;

fn label_dict<'py>(
    py: Python<'py>,
    labels: Vec<LabelResult>,
    steps: usize,
    dof: usize,
    checker: &CollisionChecker,
) -> PyResult<Bound<'py, PyDict>> {
    let n = labels.len();
    let mut collision = Vec::with_capacity(n);
    let mut contact = Vec::with_capacity(n);
    let mut feasible = Vec::with_capacity(n);
    let mut d_min = Vec::with_capacity(n);
    let mut ttc = Vec::with_capacity(n);
    let mut step_min = Vec::with_capacity(n * steps);
    let mut traj = Vec::with_capacity(n * steps * dof);
    let mut pairs = Vec::with_capacity(n);
    for (k, r) in labels.into_iter().enumerate() {
        let (l, sm, tq) = r.map_err(|e| PyValueError::new_err(format!("chunk {k}: {e}")))?;
        collision.push(l.collision);
        contact.push(l.contact);
        feasible.push(l.feasible);
        d_min.push(l.d_min * 1000.0);
        ttc.push(l.ttc);
        step_min.extend(sm);
        traj.extend(tq);
        pairs.push(l.first_pair.map(|(a, b)| {
            (
                checker.body_name(a as usize).to_owned(),
                checker.body_name(b as usize).to_owned(),
            )
        }));
    }
    let d = PyDict::new(py);
    d.set_item("collision", nd_bool(py, collision)?)?;
    d.set_item("contact", nd_bool(py, contact)?)?;
    d.set_item("feasible", nd_bool(py, feasible)?)?;
    d.set_item("d_min_mm", nd(py, &[n], d_min)?)?;
    d.set_item("ttc_s", nd(py, &[n], ttc)?)?;
    d.set_item("step_min_dist", nd(py, &[n, steps], step_min)?)?;
    d.set_item("joint_traj", nd(py, &[n, steps, dof], traj)?)?;
    d.set_item("first_pair", PyList::new(py, pairs)?)?;
    Ok(d)
}

#[pymethods]
impl PyRobot {
    /// Loads a URDF (+ optional SRDF). `left`/`right` are (base_link, tip_link); when omitted
    /// they come from the SRDF's `left_arm`/`right_arm` chain groups. `margin` (m) inflates
    /// every body.
    #[new]
    #[pyo3(signature = (urdf, srdf=None, left=None, right=None, margin=0.0))]
    fn new(
        urdf: PathBuf,
        srdf: Option<PathBuf>,
        left: Option<(String, String)>,
        right: Option<(String, String)>,
        margin: f64,
    ) -> PyResult<Self> {
        let arms = match (left, right) {
            (Some(l), Some(r)) => Some([ArmSpec::new(l.0, l.1), ArmSpec::new(r.0, r.1)]),
            (None, None) => None,
            _ => {
                return Err(PyValueError::new_err(
                    "left/right: give both arms or neither",
                ));
            }
        };
        let robot = CoreRobot::from_files(&urdf, srdf.as_deref(), arms).map_err(core_err)?;
        let checker = CollisionChecker::new(robot, margin).map_err(core_err)?;
        Ok(Self {
            checker,
            urdf: Some(urdf),
        })
    }

    /// The shipped dual AgileX PiPER (`urdf/piper_dual.urdf` + `.srdf`).
    #[staticmethod]
    #[pyo3(signature = (margin=0.0))]
    fn default(margin: f64) -> PyResult<Self> {
        let robot = CoreRobot::piper_dual().map_err(core_err)?;
        Ok(Self {
            checker: CollisionChecker::new(robot, margin).map_err(core_err)?,
            urdf: None,
        })
    }

    /// Number of degrees of freedom: arm joints (left, right), then gripper joints.
    #[getter]
    fn get_dof(&self) -> usize {
        self.dof()
    }

    /// Degree-of-freedom names in joint-vector order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.checker.robot().joint_names()
    }

    /// Lower position limits (rad or m).
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        nd(py, &[self.dof()], self.checker.robot().lower())
    }

    /// Upper position limits (rad or m).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        nd(py, &[self.dof()], self.checker.robot().upper())
    }

    /// Velocity limits (rad/s or m/s).
    #[getter]
    fn velocity<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        nd(py, &[self.dof()], self.checker.robot().velocity_limits())
    }

    /// Inflation margin (m).
    #[getter]
    fn margin(&self) -> f64 {
        self.checker.margin()
    }

    /// Names of the collision bodies (links with geometry, then held objects).
    #[getter]
    fn body_names(&self) -> Vec<String> {
        (0..self.checker.num_bodies())
            .map(|i| self.checker.body_name(i).to_owned())
            .collect()
    }

    /// The enabled pairs as (body name, body name).
    #[getter]
    fn pairs(&self) -> Vec<(String, String)> {
        self.checker
            .pairs()
            .map(|(a, b)| {
                (
                    self.checker.body_name(a).to_owned(),
                    self.checker.body_name(b).to_owned(),
                )
            })
            .collect()
    }

    /// Width of a chunk row in `mode` ("joint": dof; "cartesian": per arm 6 + grippers).
    fn chunk_width(&self, mode: &str) -> PyResult<usize> {
        Ok(self
            .checker
            .robot()
            .chunk_width(ChunkMode::parse(mode).map_err(core_err)?))
    }

    /// End-effector poses: `q` (dof,) or (N, dof) -> (N, 2, 4, 4), left first (m).
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (n, q) = rows(array(q, "q")?, self.dof(), "q")?;
        let dof = self.dof();
        let robot = self.checker.robot();
        let out: Vec<f64> = py.detach(|| {
            par_map(
                n,
                None,
                || (),
                |_, i| {
                    let e = robot.ee_poses(&q[i * dof..(i + 1) * dof]);
                    let mut v = mat4(&e[0]).to_vec();
                    v.extend(mat4(&e[1]));
                    v
                },
            )
            .concat()
        });
        nd(py, &[n, 2, 4, 4], out)
    }

    /// World poses of every link: `q` (dof,) or (N, dof) -> (N, links, 4, 4).
    fn link_poses<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (n, q) = rows(array(q, "q")?, self.dof(), "q")?;
        let dof = self.dof();
        let robot = self.checker.robot();
        let links = robot.num_links();
        let out: Vec<f64> = py.detach(|| {
            par_map(
                n,
                None,
                || (),
                |_, i| {
                    robot
                        .fk_links(&q[i * dof..(i + 1) * dof])
                        .iter()
                        .flat_map(mat4)
                        .collect::<Vec<f64>>()
                },
            )
            .concat()
        });
        nd(py, &[n, links, 4, 4], out)
    }

    /// Link names in the order of `link_poses`.
    #[getter]
    fn link_names(&self) -> Vec<String> {
        let r = self.checker.robot();
        (0..r.num_links())
            .map(|k| r.link_name(k).to_owned())
            .collect()
    }

    /// Signed minimum distance over the enabled pairs (m; negative = penetration depth):
    /// `q` (dof,) or (N, dof) -> (N,).
    #[pyo3(signature = (q, threads=None))]
    fn min_distance<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (n, q) = rows(array(q, "q")?, self.dof(), "q")?;
        let dof = self.dof();
        let c = &self.checker;
        let out: Result<Vec<f64>, CoreError> = py.detach(|| {
            par_map(
                n,
                threads,
                || c.workspace(),
                |ws, i| c.min_distance(&q[i * dof..(i + 1) * dof], ws),
            )
            .into_iter()
            .collect()
        });
        nd(py, &[n], out.map_err(core_err)?)
    }

    /// Closest pair per configuration: dict of `distance` (N,) m, `pair` (list of N
    /// (body, body) names), `witness` (N, 2, 3) m, `normal` (N, 3) from the first body to the
    /// second.
    fn clearance<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (n, q) = rows(array(q, "q")?, self.dof(), "q")?;
        let dof = self.dof();
        let c = &self.checker;
        let res: Result<Vec<_>, CoreError> = py.detach(|| {
            par_map(
                n,
                None,
                || c.workspace(),
                |ws, i| c.clearance(&q[i * dof..(i + 1) * dof], ws),
            )
            .into_iter()
            .collect()
        });
        let res = res.map_err(core_err)?;
        let d = PyDict::new(py);
        d.set_item(
            "distance",
            nd(py, &[n], res.iter().map(|r| r.distance).collect())?,
        )?;
        d.set_item("pair", PyList::new(py, res.iter().map(|r| r.pair.clone()))?)?;
        d.set_item(
            "witness",
            nd(
                py,
                &[n, 2, 3],
                res.iter()
                    .flat_map(|r| r.witness.iter().flatten().copied().collect::<Vec<_>>())
                    .collect(),
            )?,
        )?;
        d.set_item(
            "normal",
            nd(py, &[n, 3], res.iter().flat_map(|r| r.normal).collect())?,
        )?;
        Ok(d)
    }

    /// Attaches an object to `arm`'s tool frame: `shape` in {box, sphere, cylinder,
    /// capsule, mesh}; `size`: box (x, y, z) full extents, sphere (r), cylinder/capsule
    /// (r, length) in m; mesh: a path (STL/OBJ, loaded as its convex hull). `pose`: 4x4
    /// transform of the object in the tool frame (default identity).
    #[pyo3(signature = (arm, shape, size, pose=None))]
    fn attach(
        &mut self,
        arm: &str,
        shape: &str,
        size: &Bound<'_, PyAny>,
        pose: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let arm = Arm::parse(arm).map_err(core_err)?;
        let shape = if shape == "mesh" {
            let path: PathBuf = size
                .extract()
                .map_err(|_| PyValueError::new_err("size: a mesh takes a file path"))?;
            Shape::from_mesh_file(&path, [1.0; 3]).map_err(core_err)?
        } else {
            let s = array(size, "size")?;
            Shape::from_kind(shape, &s.data).map_err(core_err)?
        };
        let pose = match pose {
            Some(p) => pose_from(p, "pose")?,
            None => Isometry3::identity(),
        };
        self.checker.attach(arm, shape, pose).map_err(core_err)
    }

    /// Removes the object held by `arm` ("left" or "right").
    fn detach(&mut self, arm: &str) -> PyResult<()> {
        let arm = Arm::parse(arm).map_err(core_err)?;
        self.checker.detach(arm).map_err(core_err)
    }

    /// Sets a mounting calibration offset of `arm`: 4x4 transform applied at its base.
    fn set_base_offset(&mut self, arm: &str, pose: &Bound<'_, PyAny>) -> PyResult<()> {
        let arm = Arm::parse(arm).map_err(core_err)?;
        let p = pose_from(pose, "pose")?;
        self.checker.set_base_offset(arm, p);
        Ok(())
    }

    /// Horizon labels of N chunks from `q0` ((dof,) or (N, dof)). `mode="joint"`: chunks
    /// (N, H, dof) of absolute joint targets; `mode="cartesian"`: (N, H, 14) of per-arm
    /// [dx, dy, dz (m), rx, ry, rz (rad, world frame), gripper joint target]. `dt` s per step.
    /// Returns `collision`, `contact`, `feasible` (N,) bool; `d_min_mm` (N,); `ttc_s` (N,)
    /// (the horizon H*dt when there is no contact); `step_min_dist` (N, H) m; `joint_traj`
    /// (N, H, dof); `first_pair` (list of N (body, body) or None).
    #[pyo3(signature = (q0, chunks, mode="joint", dt=1.0/30.0, threads=None, sweep_resolution=2e-4, enforce_velocity=true))]
    #[allow(clippy::too_many_arguments)]
    fn label<'py>(
        &self,
        py: Python<'py>,
        q0: &Bound<'py, PyAny>,
        chunks: &Bound<'py, PyAny>,
        mode: &str,
        dt: f64,
        threads: Option<usize>,
        sweep_resolution: f64,
        enforce_velocity: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let mode = ChunkMode::parse(mode).map_err(core_err)?;
        let dof = self.dof();
        let width = self.checker.robot().chunk_width(mode);
        let ch = array(chunks, "chunks")?;
        let (n, steps) = match ch.shape.as_slice() {
            [n, h, w] if *w == width && *h > 0 => (*n, *h),
            s => {
                return Err(PyValueError::new_err(format!(
                    "chunks: expected shape (N, H, {width}) for mode {mode:?}, got {s:?}"
                )));
            }
        };
        let (n0, q0) = rows(array(q0, "q0")?, dof, "q0")?;
        if n0 != 1 && n0 != n {
            return Err(PyValueError::new_err(format!(
                "q0: expected (dof,) or ({n}, {dof}) to match chunks, got ({n0}, {dof})"
            )));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PyValueError::new_err(format!(
                "dt: must be finite and > 0, got {dt}"
            )));
        }
        if !(sweep_resolution.is_finite() && sweep_resolution > 0.0) {
            return Err(PyValueError::new_err("sweep_resolution: must be > 0"));
        }
        let c = &self.checker;
        let tc = TrajectoryConfig {
            enforce_velocity,
            ..TrajectoryConfig::default()
        };
        let lc = LabelConfig {
            sweep_resolution,
            ..LabelConfig::default()
        };
        let data = &ch.data;
        let labels = py.detach(|| {
            par_map(
                n,
                threads,
                || c.label_scratch(),
                |s, i| {
                    let q = if n0 == 1 {
                        &q0[..]
                    } else {
                        &q0[i * dof..(i + 1) * dof]
                    };
                    let chunk = &data[i * steps * width..(i + 1) * steps * width];
                    c.label_chunk(q, chunk, mode, dt, &tc, &lc, s)
                        .map(|l| (l, s.step_min.clone(), s.traj.q.clone()))
                },
            )
        });
        label_dict(py, labels, steps, dof, c)
    }

    /// A copy of this robot (attached objects and offsets included).
    fn copy(&self) -> Self {
        self.clone()
    }

    fn __repr__(&self) -> String {
        let r = self.checker.robot();
        let src = self
            .urdf
            .as_deref()
            .map(Path::display)
            .map(|d| d.to_string())
            .unwrap_or_else(|| "shipped dual PiPER".into());
        format!(
            "Robot({src}: dof={}, bodies={}, enabled pairs={}, margin={} m)",
            r.dof(),
            self.checker.num_bodies(),
            self.checker.pairs().count(),
            self.checker.margin()
        )
    }
}

/// The control step (`cofree_core::pipeline::Pipeline`) with the geometric or the learned
/// estimator: the same deterministic function the daemon runs, for researchers who gate
/// their own simulators.
#[pyclass(module = "cofree._native", name = "Pipeline", unsendable)]
pub struct PyPipeline {
    inner: Pipeline,
}

fn json_err(what: &str, e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {e}"))
}

#[pymethods]
impl PyPipeline {
    /// A pipeline over `robot` (held objects and base offsets included). `config` is a dict
    /// of `PipelineConfig` fields (nested dicts for nested structs); omitted fields keep the
    /// defaults. `variant` selects an ablation preset ("vanilla", "gate_only",
    /// "gate_recovery", "gate_recovery_refinement", "full_no_hysteresis", "full").
    ///
    /// `model`: path of an ONNX estimator (`models/risk_estimator.onnx`) to use instead of
    /// the geometric risk, loaded as `RiskModel` loads it (`runtime` as there); with
    /// `model_thresholds` (default) the gate uses the model's calibrated `tau_up` /
    /// `tau_down` unless `config` sets `gate.default` itself.
    #[new]
    #[pyo3(signature = (robot, config=None, variant=None, model=None, runtime=None, model_thresholds=true))]
    fn new(
        py: Python<'_>,
        robot: &PyRobot,
        config: Option<&Bound<'_, PyDict>>,
        variant: Option<&str>,
        model: Option<PathBuf>,
        runtime: Option<PathBuf>,
        model_thresholds: bool,
    ) -> PyResult<Self> {
        let explicit_thresholds = match config {
            Some(d) => match d.get_item("gate")? {
                Some(g) => g
                    .cast::<PyDict>()
                    .map(|g| g.contains("default"))
                    .unwrap_or(Ok(false))?,
                None => false,
            },
            None => false,
        };
        let mut cfg = match config {
            Some(d) => {
                let text: String = py.import("json")?.call_method1("dumps", (d,))?.extract()?;
                serde_json::from_str::<PipelineConfig>(&text).map_err(|e| json_err("config", e))?
            }
            None => PipelineConfig::default(),
        };
        if let Some(v) = variant {
            let v: Variant = serde_json::from_value(serde_json::Value::String(v.to_owned()))
                .map_err(|e| json_err("variant", e))?;
            cfg.switches = v.switches();
        }
        // the model carries the robot's base offsets
        let mut inner = match model {
            None => Pipeline::geometric(robot.checker.robot().clone(), cfg).map_err(core_err)?,
            Some(path) => {
                let runtime = find_runtime(py, runtime)?;
                let opts = OnnxRiskOptions {
                    runtime,
                    ..OnnxRiskOptions::new(path)
                };
                let est = py.detach(|| OnnxRisk::load(&opts)).map_err(core_err)?;
                if model_thresholds && !explicit_thresholds {
                    cfg.gate.default.tau_up = est.metadata().tau_up;
                    cfg.gate.default.tau_down = est.metadata().tau_down;
                }
                Pipeline::new(robot.checker.robot().clone(), cfg, Box::new(est))
                    .map_err(core_err)?
            }
        };
        // carry the held objects over through the first step's grasp state
        let objects = [
            robot.checker.object(Arm::Left).cloned(),
            robot.checker.object(Arm::Right).cloned(),
        ];
        inner.set_objects(objects).map_err(core_err)?;
        Ok(Self { inner })
    }

    /// The configuration as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = serde_json::to_string(self.inner.config()).map_err(|e| json_err("config", e))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// One control cycle. `t` (s), `q` (dof,) measured joints; `chunk` (optional, a newly
    /// arrived chunk): dict with `seq`, `stamp` (s), `actions` ((H, W) or (beams, H, W)),
    /// and optionally `mode` ("cartesian" | "joint"), `dt` (s), `task_id`, `z`. `hold`: an
    /// external hold reason (e.g. "shadow_mode", "feedback_lost"). Returns a dict with
    /// `command` ((dof,) array or None) and `decision` (the decision record).
    #[pyo3(signature = (t, q, chunk=None, hold=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: &Bound<'py, PyAny>,
        chunk: Option<&Bound<'py, PyDict>>,
        hold: Option<&str>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let dof = self.inner.checker().robot().dof();
        let qa = array(q, "q")?;
        if qa.shape != [dof] {
            return Err(PyValueError::new_err(format!(
                "q: expected shape ({dof},), got {:?}",
                qa.shape
            )));
        }
        let chunk = match chunk {
            None => None,
            Some(d) => Some(self.chunk_from(d)?),
        };
        let hold: Option<Reason> = match hold {
            None => None,
            Some(h) => Some(
                serde_json::from_value(serde_json::Value::String(h.to_owned()))
                    .map_err(|e| json_err("hold", e))?,
            ),
        };
        let objects = [
            self.inner.checker().object(Arm::Left).cloned(),
            self.inner.checker().object(Arm::Right).cloned(),
        ];
        let input = StepInput {
            t,
            q: qa.data,
            chunk,
            objects,
            hold,
        };
        let out = py.detach(|| self.inner.step(&input));
        let d = PyDict::new(py);
        match out.command {
            Some(c) => d.set_item("command", nd(py, &[dof], c)?)?,
            None => d.set_item("command", py.None())?,
        }
        let text = serde_json::to_string(&out.decision).map_err(|e| json_err("decision", e))?;
        d.set_item(
            "decision",
            py.import("json")?.call_method1("loads", (text,))?,
        )?;
        Ok(d)
    }
}

impl PyPipeline {
    fn chunk_from(&self, d: &Bound<'_, PyDict>) -> PyResult<Chunk> {
        let get = |k: &str| d.get_item(k);
        let req = |k: &str| -> PyResult<Bound<'_, PyAny>> {
            get(k)?.ok_or_else(|| PyValueError::new_err(format!("chunk: missing key `{k}`")))
        };
        let mode = match get("mode")? {
            Some(m) => ChunkMode::parse(&m.extract::<String>()?).map_err(core_err)?,
            None => ChunkMode::Cartesian,
        };
        let width = self.inner.checker().robot().chunk_width(mode);
        let a = array(&req("actions")?, "chunk.actions")?;
        let (beams, horizon) = match a.shape.as_slice() {
            [h, w] if *w == width => (1, *h),
            [b, h, w] if *w == width => (*b, *h),
            s => {
                return Err(PyValueError::new_err(format!(
                    "chunk.actions: expected (H, {width}) or (beams, H, {width}), got {s:?}"
                )));
            }
        };
        let z = match get("z")? {
            Some(z) => array(&z, "chunk.z")?
                .data
                .iter()
                .map(|&v| v as f32)
                .collect(),
            None => Vec::new(),
        };
        Ok(Chunk {
            seq: req("seq")?.extract()?,
            stamp: req("stamp")?.extract()?,
            task_id: get("task_id")?
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or(0),
            mode,
            dt: get("dt")?
                .map(|v| v.extract())
                .transpose()?
                .unwrap_or(self.inner.config().dt),
            horizon,
            beams,
            actions: a.data,
            z,
        })
    }
}

/// The learned risk estimator exactly as the daemon runs it (`cofree_core::risk::OnnxRisk`:
/// Rust, `ort`, the ONNX Runtime library of the `onnxruntime` wheel, one intra-op thread).
#[pyclass(module = "cofree._native", name = "RiskModel", unsendable)]
pub struct PyRiskModel {
    inner: OnnxRisk,
    robot: CoreRobot,
    meta_json: String,
}

/// `runtime`, else `ORT_DYLIB_PATH`, else the library inside the installed `onnxruntime`
/// package.
fn find_runtime(py: Python<'_>, runtime: Option<PathBuf>) -> PyResult<Option<PathBuf>> {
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

/// The shipped URDF and SRDF as text (for tools that load the model themselves).
#[pyfunction]
fn shipped_model_texts() -> (String, String) {
    (
        cofree_core::robot::PIPER_DUAL_URDF.to_owned(),
        cofree_core::robot::PIPER_DUAL_SRDF.to_owned(),
    )
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRobot>()?;
    m.add_class::<PyPipeline>()?;
    m.add_class::<PyRiskModel>()?;
    piper::register(m)?;
    wire::register(m)?;
    m.add_function(wrap_pyfunction!(shipped_model_texts, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
