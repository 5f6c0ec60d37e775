//! `cofree.Pipeline`: the daemon's control step.

use std::path::PathBuf;

use cofree_core::clearance::{AllowedContact, AttachedObject};
use cofree_core::gate::Reason;
use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{
    CandidateSet, CandidateSource, Chunk, JitterConfig, Pipeline, PipelineConfig, StepInput,
    Variant,
};
use cofree_core::risk::{OnnxRisk, OnnxRiskOptions};
use cofree_core::robot::{Arm, Shape};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::*;
use crate::robot::PyRobot;

/// The control step (`cofree_core::pipeline::Pipeline`) with the geometric or the learned
/// estimator: the same deterministic function the daemon runs, for researchers who gate
/// their own simulators.
#[pyclass(module = "cofree._native", name = "Pipeline", unsendable)]
pub struct PyPipeline {
    inner: Pipeline,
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
    /// external hold reason (e.g. "shadow_mode", "feedback_lost"). `contact`: the cycle's
    /// intended contacts as (left, right) bools (a gripper closing on the object the other
    /// arm holds; `docs/contact.md`), None to derive them from the chunk's jaw commands.
    /// `objects`: the objects held this cycle as a (left, right) pair, each None or
    /// `(shape, size, pose)` as `Robot.attach` takes them (a held-object declaration, as
    /// `cofreed` receives it on its objects service); None keeps the model's own objects.
    /// `joined`: the two held objects are the two grasps of one object (a tool in mid
    /// hand-over, a pen and its cap), so their pair is not checked.
    /// Returns a dict with `command` ((dof,) array or None) and `decision` (the decision
    /// record).
    #[pyo3(signature = (t, q, chunk=None, hold=None, contact=None, objects=None, joined=false))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: &Bound<'py, PyAny>,
        chunk: Option<&Bound<'py, PyDict>>,
        hold: Option<&str>,
        contact: Option<(bool, bool)>,
        objects: Option<&Bound<'py, PyAny>>,
        joined: bool,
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
        let objects = match objects {
            Some(o) => declared_objects(o)?,
            None => [
                self.inner.checker().object(Arm::Left).cloned(),
                self.inner.checker().object(Arm::Right).cloned(),
            ],
        };
        let input = StepInput {
            t,
            q: qa.data,
            chunk,
            objects,
            hold,
            contact: contact.map(|(l, r)| AllowedContact {
                fingers_on_object: [l, r],
                objects_joined: joined,
            }),
            joined,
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

/// A (left, right) pair of `None | (shape, size, pose)` as `Robot.attach` takes them.
fn declared_objects(o: &Bound<'_, PyAny>) -> PyResult<[Option<AttachedObject>; 2]> {
    let pair: Vec<Option<Bound<'_, PyAny>>> = o
        .extract()
        .map_err(|_| PyValueError::new_err("objects: expected a (left, right) pair"))?;
    if pair.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "objects: expected a (left, right) pair, got {} entries",
            pair.len()
        )));
    }
    let mut out = [None, None];
    for (slot, entry) in out.iter_mut().zip(pair) {
        let Some(entry) = entry else { continue };
        let (shape, size, pose): (String, Bound<'_, PyAny>, Bound<'_, PyAny>) =
            entry.extract().map_err(|_| {
                PyValueError::new_err("objects: each entry is None or (shape, size, pose)")
            })?;
        let s = array(&size, "objects.size")?;
        *slot = Some(AttachedObject {
            shape: Shape::from_kind(&shape, &s.data).map_err(core_err)?,
            pose: pose_from(&pose, "objects.pose")?,
        });
    }
    Ok(out)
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

/// The candidates the control step builds from a chunk at step `k` (`CandidateSet::build`,
/// the one construction): `actions` is the chunk's (H, width) or (beams, H, width) rows in
/// `mode` ("cartesian" or "joint"), `seq` its sequence number (it seeds the jitter),
/// `horizon` and `candidates` the pipeline's `horizon` and `candidates`, `jitter` a dict of
/// `[pipeline.jitter]` fields (omitted ones keep the defaults). Returns the actions
/// `(n, horizon, width)` and each candidate's source as `(kind, index)` (`index` None for
/// the nominal beam), in the order the step evaluates and logs them.
#[pyfunction]
#[pyo3(signature = (robot, actions, seq, k=0, mode="cartesian", horizon=16, candidates=16, jitter=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn candidate_actions<'py>(
    py: Python<'py>,
    robot: &PyRobot,
    actions: &Bound<'py, PyAny>,
    seq: u64,
    k: usize,
    mode: &str,
    horizon: usize,
    candidates: usize,
    jitter: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, numpy::PyArrayDyn<f64>>, Bound<'py, PyList>)> {
    let mode = ChunkMode::parse(mode).map_err(core_err)?;
    let model = robot.checker.robot();
    let width = model.chunk_width(mode);
    let a = array(actions, "actions")?;
    let (beams, chunk_horizon) = match a.shape.as_slice() {
        [h, w] if *w == width => (1, *h),
        [b, h, w] if *w == width => (*b, *h),
        s => {
            return Err(PyValueError::new_err(format!(
                "actions: expected (H, {width}) or (beams, H, {width}), got {s:?}"
            )));
        }
    };
    if beams == 0 || chunk_horizon == 0 || horizon == 0 || candidates == 0 {
        return Err(PyValueError::new_err(
            "actions, horizon and candidates must not be empty",
        ));
    }
    let jitter = match jitter {
        Some(d) => {
            let text: String = py.import("json")?.call_method1("dumps", (d,))?.extract()?;
            serde_json::from_str::<JitterConfig>(&text).map_err(|e| json_err("jitter", e))?
        }
        None => JitterConfig::default(),
    };
    let chunk = Chunk {
        seq,
        stamp: 0.0,
        task_id: 0,
        mode,
        dt: 0.0,
        horizon: chunk_horizon,
        beams,
        actions: a.data,
        z: Vec::new(),
    };
    let mut set = CandidateSet::default();
    set.build(model, &chunk, k, horizon, candidates, &jitter);
    let sources = PyList::empty(py);
    for s in &set.sources {
        let (kind, index) = match *s {
            CandidateSource::Nominal => ("nominal", None),
            CandidateSource::Beam(i) => ("beam", Some(i)),
            CandidateSource::Jitter(i) => ("jitter", Some(i)),
            CandidateSource::Refined => ("refined", None),
        };
        sources.append((kind, index))?;
    }
    let n = set.len();
    Ok((nd(py, &[n, horizon, width], set.actions)?, sources))
}
