//! `cofree.Robot`: kinematics, clearance and horizon labels.

use std::borrow::Cow;
use std::path::{Path, PathBuf};

use cofree_core::CoreError;
use cofree_core::clearance::{
    AllowedContact, CollisionChecker, HorizonLabel, LabelConfig, Workspace,
};
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use cofree_core::robot::{Arm, ArmSpec, Robot as CoreRobot, Shape};
use nalgebra::Isometry3;
use numpy::PyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::*;

/// The dual-arm robot: kinematics, clearance and horizon labels (distances in m, angles in
/// rad, times in s).
#[pyclass(module = "cofree._native", name = "Robot")]
#[derive(Clone)]
pub struct PyRobot {
    pub(crate) checker: CollisionChecker,
    pub(crate) urdf: Option<PathBuf>,
}

impl PyRobot {
    fn dof(&self) -> usize {
        self.checker.robot().dof()
    }

    /// `f` of every configuration (row) of `q` (dof,) or (N, dof), in parallel without the
    /// GIL, with one `init()` scratch per worker.
    fn per_row<S, T: Send>(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        threads: Option<usize>,
        init: impl Fn() -> S + Sync + Send,
        f: impl Fn(&mut S, &[f64]) -> T + Sync + Send,
    ) -> PyResult<Vec<T>> {
        let dof = self.dof();
        let (n, q) = rows(array(q, "q")?, dof, "q")?;
        Ok(py.detach(|| par_map(n, threads, init, |s, i| f(s, &q[i * dof..(i + 1) * dof]))))
    }

    /// A checker query of every configuration of `q` ([`Self::per_row`], one collision
    /// workspace per worker); the first error fails the call.
    fn per_configuration<T: Send>(
        &self,
        py: Python<'_>,
        q: &Bound<'_, PyAny>,
        threads: Option<usize>,
        f: impl Fn(&CollisionChecker, &[f64], &mut Workspace) -> Result<T, CoreError> + Sync + Send,
    ) -> PyResult<Vec<T>> {
        let c = &self.checker;
        let out = self.per_row(py, q, threads, || c.workspace(), |ws, q| f(c, q, ws))?;
        out.into_iter()
            .collect::<Result<Vec<T>, _>>()
            .map_err(core_err)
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
        let robot = self.checker.robot();
        let out = self.per_row(
            py,
            q,
            None,
            || (),
            |_, q| {
                let e = robot.ee_poses(q);
                let mut v = mat4(&e[0]).to_vec();
                v.extend(mat4(&e[1]));
                v
            },
        )?;
        nd(py, &[out.len(), 2, 4, 4], out.concat())
    }

    /// World poses of every link: `q` (dof,) or (N, dof) -> (N, links, 4, 4).
    fn link_poses<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let robot = self.checker.robot();
        let links = robot.num_links();
        let out = self.per_row(
            py,
            q,
            None,
            || (),
            |_, q| {
                robot
                    .fk_links(q)
                    .iter()
                    .flat_map(mat4)
                    .collect::<Vec<f64>>()
            },
        )?;
        nd(py, &[out.len(), links, 4, 4], out.concat())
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
        let out = self.per_configuration(py, q, threads, CollisionChecker::min_distance)?;
        nd(py, &[out.len()], out)
    }

    /// Closest pair per configuration: dict of `distance` (N,) m, `pair` (list of N
    /// (body, body) names), `witness` (N, 2, 3) m, `normal` (N, 3) from the first body to the
    /// second.
    fn clearance<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let res = self.per_configuration(py, q, None, CollisionChecker::clearance)?;
        let n = res.len();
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
    ///
    /// `contact` is the allowed-contact model (`docs/contact.md`): `"chunk"` (the default)
    /// derives each chunk's intended contacts from its jaw targets (a gripper closing on the
    /// object the other arm holds may touch it with its fingers); `"none"` checks every
    /// enabled pair; a pair of bools `(left, right)` fixes them for every chunk.
    #[pyo3(signature = (q0, chunks, mode="joint", dt=1.0/30.0, threads=None, sweep_resolution=2e-4, enforce_velocity=true, contact=None))]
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
        contact: Option<&Bound<'py, PyAny>>,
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
        let rule = ContactRule::parse(contact)?;
        // the intent of each chunk, and one checker per distinct intent
        let data = &ch.data;
        let robot = self.checker.robot();
        let intents: Vec<AllowedContact> = (0..n)
            .map(|i| {
                let q = if n0 == 1 {
                    &q0[..]
                } else {
                    &q0[i * dof..(i + 1) * dof]
                };
                rule.intent(
                    robot,
                    q,
                    &data[i * steps * width..(i + 1) * steps * width],
                    width,
                    mode,
                )
            })
            .collect();
        // this robot's own checker serves its own intent; a copy only for the others
        let mut checkers: Vec<(AllowedContact, Cow<'_, CollisionChecker>)> = Vec::new();
        for a in &intents {
            if !checkers.iter().any(|(b, _)| b == a) {
                let c = if *a == self.checker.allowed_contact() {
                    Cow::Borrowed(&self.checker)
                } else {
                    let mut c = self.checker.clone();
                    c.set_allowed_contact(*a).map_err(core_err)?;
                    Cow::Owned(c)
                };
                checkers.push((*a, c));
            }
        }
        let which: Vec<usize> = intents
            .iter()
            .map(|a| checkers.iter().position(|(b, _)| b == a).unwrap_or(0))
            .collect();
        let c = &self.checker;
        let tc = TrajectoryConfig {
            enforce_velocity,
            ..TrajectoryConfig::default()
        };
        let lc = LabelConfig {
            sweep_resolution,
            ..LabelConfig::default()
        };
        let labels = py.detach(|| {
            par_map(
                n,
                threads,
                || {
                    checkers
                        .iter()
                        .map(|(_, c)| c.label_scratch())
                        .collect::<Vec<_>>()
                },
                |s, i| {
                    let q = if n0 == 1 {
                        &q0[..]
                    } else {
                        &q0[i * dof..(i + 1) * dof]
                    };
                    let chunk = &data[i * steps * width..(i + 1) * steps * width];
                    let (k, s) = (which[i], &mut s[which[i]]);
                    checkers[k]
                        .1
                        .label_chunk(q, chunk, mode, dt, &tc, &lc, s)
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

/// How `Robot.label` decides the intended contacts of a chunk.
enum ContactRule {
    /// From each chunk's jaw targets.
    Chunk,
    /// The same for every chunk.
    Fixed(AllowedContact),
}

impl ContactRule {
    fn parse(v: Option<&Bound<'_, PyAny>>) -> PyResult<ContactRule> {
        let Some(v) = v else {
            return Ok(ContactRule::Chunk);
        };
        if v.is_none() {
            return Ok(ContactRule::Chunk);
        }
        if let Ok(s) = v.extract::<String>() {
            return match s.as_str() {
                "chunk" => Ok(ContactRule::Chunk),
                "none" => Ok(ContactRule::Fixed(AllowedContact::NONE)),
                _ => Err(PyValueError::new_err(format!(
                    "contact: expected \"chunk\", \"none\" or (left, right) bools, got {s:?}"
                ))),
            };
        }
        let (l, r): (bool, bool) = v.extract().map_err(|_| {
            PyValueError::new_err("contact: expected \"chunk\", \"none\" or (left, right) bools")
        })?;
        Ok(ContactRule::Fixed(AllowedContact {
            fingers_on_object: [l, r],
            objects_joined: false,
        }))
    }

    fn intent(
        &self,
        robot: &CoreRobot,
        q: &[f64],
        chunk: &[f64],
        width: usize,
        mode: ChunkMode,
    ) -> AllowedContact {
        match self {
            ContactRule::Fixed(a) => *a,
            ContactRule::Chunk => {
                AllowedContact::of_chunk(robot, q, chunk.chunks_exact(width), mode)
            }
        }
    }
}
