//! The learned risk estimator E_phi: an ONNX model exported by `cofree.train`, run with ONNX
//! Runtime through `ort` (`load-dynamic`: the shared library is loaded at run time, nothing is
//! downloaded or linked at build time).
//!
//! Everything that can be wrong with a model is found by [`OnnxRisk::load`], never by a
//! control step: the metadata JSON beside the model must parse and name the model's SHA-256,
//! the graph's inputs and outputs must match the metadata (names, dtypes, `obs` width,
//! horizon, 14 action columns), and the fixed inputs recorded at export (`self_test`) must
//! reproduce onnxruntime's outputs within the recorded tolerance (1e-5), which also checks
//! the runtime library itself.
//!
//! The graph standardizes its inputs itself (statistics of the training split, stored in the
//! graph and listed in the metadata), so this module passes raw values laid out exactly as the
//! data set was: `obs = [z, left tool xyz (m), left quaternion xyzw, right tool xyz,
//! right quaternion xyzw, left jaw (m), right jaw (m)]`, one row per candidate, and `actions`
//! `(N, H, 14)` Cartesian increments. A batch per step, one intra-op thread by default.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::TensorRef;
use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::runtime::resolve_runtime;
use super::{RiskBatch, RiskEstimate, RiskEstimator};
use crate::error::{CoreError, Result};

/// Action columns per step: per arm dx, dy, dz (m), rx, ry, rz (rad), jaw (m).
pub const ACTION_WIDTH: usize = 14;

/// Where to find the model, its metadata and the runtime.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OnnxRiskOptions {
    /// The `.onnx` file.
    pub model: PathBuf,
    /// The metadata JSON (default: the model path with extension `.json`).
    pub metadata: Option<PathBuf>,
    /// The ONNX Runtime shared library (`libonnxruntime.so.1.x`); `None`: `ORT_DYLIB_PATH`.
    pub runtime: Option<PathBuf>,
    /// Intra-op threads of the session (1: the control loop's core only).
    pub intra_threads: usize,
}

impl OnnxRiskOptions {
    /// Options for `model` with the defaults (metadata beside it, runtime from
    /// `ORT_DYLIB_PATH`, one thread).
    pub fn new(model: impl Into<PathBuf>) -> OnnxRiskOptions {
        OnnxRiskOptions {
            model: model.into(),
            metadata: None,
            runtime: None,
            intra_threads: 1,
        }
    }
}

/// The parts of the metadata JSON this crate relies on (the file has more: training
/// settings, data set, test metrics, standardization statistics).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct EstimatorMetadata {
    /// Format version of the metadata.
    pub metadata_version: u32,
    /// SHA-256 of the `.onnx` file (hex).
    pub model_sha256: String,
    /// Steps per candidate the model was trained on.
    pub horizon: usize,
    /// Visual embedding width.
    pub z_dim: usize,
    /// Control period of the training data (s).
    pub dt_s: f64,
    /// Threshold above which the gate blocks (chosen on the calibration split).
    pub tau_up: f64,
    /// Threshold at or below which the gate resumes.
    pub tau_down: f64,
    /// Input and output widths.
    pub dims: MetadataDims,
    /// Inputs of the graph.
    pub inputs: Vec<MetadataTensor>,
    /// Outputs of the graph.
    pub outputs: Vec<MetadataTensor>,
    /// The calibration folded into the graph.
    pub calibration: MetadataCalibration,
    /// What the risk is the probability of.
    #[serde(default)]
    pub label: Option<MetadataLabel>,
    /// Fixed inputs and onnxruntime's outputs on them.
    pub self_test: SelfTest,
}

/// `dims` of the metadata.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct MetadataDims {
    /// Width of `obs`.
    pub obs: usize,
    /// Width of an action step.
    pub action: usize,
    /// Steps per candidate.
    pub horizon: usize,
}

/// One input or output of the metadata.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct MetadataTensor {
    /// Tensor name in the graph.
    pub name: String,
    /// Element type (`float32`).
    pub dtype: String,
}

/// `calibration` of the metadata.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct MetadataCalibration {
    /// Temperature T of `sigmoid(logit / T + b)`.
    pub temperature: f64,
    /// Bias b.
    #[serde(default)]
    pub bias: f64,
}

/// `label` of the metadata.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct MetadataLabel {
    /// `contact` or `collision` (contact or a joint-limit violation).
    pub target: String,
}

/// `self_test` of the metadata: inputs and the outputs onnxruntime gave at export.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct SelfTest {
    /// Largest accepted absolute difference per output.
    pub tolerance: f64,
    /// `obs` rows.
    pub obs: Vec<Vec<f32>>,
    /// `actions`, `(N, H, 14)`.
    pub actions: Vec<Vec<Vec<f32>>>,
    /// Expected `risk`.
    pub risk: Vec<f32>,
    /// Expected `d_min_mm`.
    pub d_min_mm: Vec<f32>,
    /// Expected `ttc_s`.
    pub ttc_s: Vec<f32>,
}

fn err(path: &Path, message: impl Into<String>) -> CoreError {
    CoreError::Estimator {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The process-wide ONNX Runtime environment, loaded once from one library.
fn environment(lib: &Path) -> Result<ort::environment::Environment> {
    static ENV: OnceLock<Mutex<Option<(PathBuf, ort::environment::Environment)>>> = OnceLock::new();
    let cell = ENV.get_or_init(|| Mutex::new(None));
    let mut guard = cell
        .lock()
        .map_err(|_| err(lib, "ONNX Runtime environment lock poisoned"))?;
    if let Some((loaded, env)) = guard.as_ref() {
        let same = loaded == lib
            || matches!((loaded.canonicalize(), lib.canonicalize()), (Ok(a), Ok(b)) if a == b);
        if !same {
            return Err(err(
                lib,
                format!(
                    "ONNX Runtime is already loaded from {} in this process",
                    loaded.display()
                ),
            ));
        }
        return Ok(env.clone());
    }
    if !lib.is_file() {
        return Err(err(lib, "ONNX Runtime library not found"));
    }
    let env = ort::init_from(lib)
        .map_err(|e| err(lib, format!("cannot load ONNX Runtime: {e}")))?
        .with_name("cofree")
        .build()
        .map_err(|e| {
            err(
                lib,
                format!("cannot create the ONNX Runtime environment: {e}"),
            )
        })?;
    *guard = Some((lib.to_path_buf(), env.clone()));
    Ok(env)
}

fn sha256_hex(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// The learned estimator (see the module docs).
pub struct OnnxRisk {
    session: Session,
    meta: EstimatorMetadata,
    name: String,
    model: PathBuf,
    obs: Vec<f32>,
    actions: Vec<f32>,
}

impl std::fmt::Debug for OnnxRisk {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxRisk")
            .field("model", &self.model)
            .field("meta", &self.meta)
            .finish_non_exhaustive()
    }
}

impl OnnxRisk {
    /// Loads and checks the model (see the module docs for what is checked).
    pub fn load(opts: &OnnxRiskOptions) -> Result<OnnxRisk> {
        let model = &opts.model;
        let meta_path = opts
            .metadata
            .clone()
            .unwrap_or_else(|| model.with_extension("json"));
        let bytes = std::fs::read(model).map_err(|source| CoreError::Io {
            path: model.clone(),
            source,
        })?;
        let meta_text = std::fs::read_to_string(&meta_path).map_err(|source| CoreError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta: EstimatorMetadata = serde_json::from_str(&meta_text)
            .map_err(|e| err(&meta_path, format!("invalid estimator metadata: {e}")))?;
        let sha = sha256_hex(&bytes);
        if sha != meta.model_sha256 {
            return Err(err(
                model,
                format!(
                    "model file does not match its metadata {}: sha256 {sha}, metadata says {}",
                    meta_path.display(),
                    meta.model_sha256
                ),
            ));
        }
        if meta.horizon == 0
            || meta.dims.horizon != meta.horizon
            || meta.dims.action != ACTION_WIDTH
        {
            return Err(err(
                &meta_path,
                format!(
                    "metadata dims {:?} / horizon {}: need horizon > 0 and {ACTION_WIDTH} action columns",
                    meta.dims, meta.horizon
                ),
            ));
        }
        if meta.dims.obs != meta.z_dim + 16 {
            return Err(err(
                &meta_path,
                format!(
                    "obs width {} != z_dim {} + 16 (tool poses and jaws): a model with joint-state \
                     inputs is not supported here",
                    meta.dims.obs, meta.z_dim
                ),
            ));
        }
        if !(0.0..=1.0).contains(&meta.tau_down)
            || !(0.0..=1.0).contains(&meta.tau_up)
            || meta.tau_down > meta.tau_up
        {
            return Err(err(
                &meta_path,
                format!(
                    "thresholds need 0 <= tau_down ({}) <= tau_up ({}) <= 1",
                    meta.tau_down, meta.tau_up
                ),
            ));
        }
        let lib = resolve_runtime(opts.runtime.as_deref())?;
        let env = environment(&lib)?;
        let session = Session::builder(&env)
            .and_then(|b| {
                b.with_optimization_level(GraphOptimizationLevel::Level3)
                    .map_err(Into::into)
            })
            .and_then(|b| {
                b.with_intra_threads(opts.intra_threads.max(1))
                    .map_err(Into::into)
            })
            .and_then(|b| b.with_inter_threads(1).map_err(Into::into))
            .and_then(|mut b| b.commit_from_memory(&bytes))
            .map_err(|e| err(model, format!("ONNX Runtime cannot load the model: {e}")))?;
        check_signature(&session, &meta, model)?;
        let name = format!(
            "onnx:{}",
            model
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        );
        let mut me = OnnxRisk {
            session,
            meta,
            name,
            model: model.clone(),
            obs: Vec::new(),
            actions: Vec::new(),
        };
        me.self_test()?;
        Ok(me)
    }

    /// The metadata read at load.
    pub fn metadata(&self) -> &EstimatorMetadata {
        &self.meta
    }

    /// Runs the graph on raw inputs: `obs` is `n x dims.obs`, `actions` `n x horizon x 14`.
    pub fn run_raw(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        out: &mut [RiskEstimate],
    ) -> Result<()> {
        let n = out.len();
        let (w, h) = (self.meta.dims.obs, self.meta.horizon);
        if obs.len() != n * w {
            return Err(CoreError::Shape {
                what: "obs",
                expected: n * w,
                got: obs.len(),
            });
        }
        if actions.len() != n * h * ACTION_WIDTH {
            return Err(CoreError::Shape {
                what: "actions",
                expected: n * h * ACTION_WIDTH,
                got: actions.len(),
            });
        }
        if n == 0 {
            return Ok(());
        }
        let model = &self.model;
        let o = TensorRef::from_array_view(([n, w], obs)).map_err(|e| err(model, e.to_string()))?;
        let a = TensorRef::from_array_view(([n, h, ACTION_WIDTH], actions))
            .map_err(|e| err(model, e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs!["obs" => o, "actions" => a])
            .map_err(|e| err(model, format!("inference failed: {e}")))?;
        let mut cols: [&[f32]; 3] = [&[], &[], &[]];
        for (k, name) in ["risk", "d_min_mm", "ttc_s"].iter().enumerate() {
            let (_, v) = outputs[*name]
                .try_extract_tensor::<f32>()
                .map_err(|e| err(model, format!("output `{name}`: {e}")))?;
            if v.len() != n {
                return Err(err(
                    model,
                    format!("output `{name}` has {} values for {n} candidates", v.len()),
                ));
            }
            cols[k] = v;
        }
        for (i, e) in out.iter_mut().enumerate() {
            let (r, d, t) = (cols[0][i] as f64, cols[1][i] as f64, cols[2][i] as f64);
            if !(r.is_finite() && d.is_finite() && t.is_finite()) {
                return Err(err(model, format!("non-finite output for candidate {i}")));
            }
            *e = RiskEstimate {
                risk: r.clamp(0.0, 1.0),
                d_min_mm: d.max(0.0),
                ttc_s: t.max(0.0),
            };
        }
        Ok(())
    }

    /// Re-runs the metadata's fixed inputs and compares with the recorded outputs.
    fn self_test(&mut self) -> Result<()> {
        let st = self.meta.self_test.clone();
        let (w, h) = (self.meta.dims.obs, self.meta.horizon);
        let n = st.obs.len();
        let model = self.model.clone();
        if n == 0
            || st.actions.len() != n
            || st.risk.len() != n
            || st.d_min_mm.len() != n
            || st.ttc_s.len() != n
        {
            return Err(err(&model, "metadata self_test is empty or inconsistent"));
        }
        let obs: Vec<f32> = st.obs.iter().flatten().copied().collect();
        let act: Vec<f32> = st.actions.iter().flatten().flatten().copied().collect();
        if obs.len() != n * w || act.len() != n * h * ACTION_WIDTH {
            return Err(err(
                &model,
                "metadata self_test inputs do not have the model's shapes",
            ));
        }
        let mut out = vec![RiskEstimate::default(); n];
        self.run_raw(&obs, &act, &mut out)?;
        let tol = st.tolerance.max(0.0);
        for (i, e) in out.iter().enumerate() {
            for (name, got, want) in [
                ("risk", e.risk, st.risk[i]),
                ("d_min_mm", e.d_min_mm, st.d_min_mm[i]),
                ("ttc_s", e.ttc_s, st.ttc_s[i]),
            ] {
                if (got - want as f64).abs() > tol {
                    return Err(err(
                        &model,
                        format!(
                            "self-test failed: {name}[{i}] = {got} here, {want} at export (tolerance {tol}); \
                             the model or the ONNX Runtime library differs from the one it was exported with"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Fills `self.obs` / `self.actions` from a batch.
    fn fill(&mut self, batch: &RiskBatch<'_>) -> Result<()> {
        let n = batch.len();
        let (w, h, zd) = (self.meta.dims.obs, self.meta.horizon, self.meta.z_dim);
        if batch.z.len() != zd {
            return Err(CoreError::Shape {
                what: "z (the model's z_dim)",
                expected: zd,
                got: batch.z.len(),
            });
        }
        if batch.horizon != h {
            return Err(CoreError::Shape {
                what: "horizon (the model's)",
                expected: h,
                got: batch.horizon,
            });
        }
        if batch.grippers.len() != 2 {
            return Err(CoreError::Shape {
                what: "grippers",
                expected: 2,
                got: batch.grippers.len(),
            });
        }
        if batch.actions.len() != n * h * ACTION_WIDTH {
            return Err(CoreError::Shape {
                what: "actions",
                expected: n * h * ACTION_WIDTH,
                got: batch.actions.len(),
            });
        }
        let mut row = Vec::with_capacity(w);
        row.extend_from_slice(batch.z);
        for p in batch.ee {
            let t = p.translation.vector;
            let q = p.rotation.quaternion();
            row.extend([t.x, t.y, t.z, q.i, q.j, q.k, q.w].map(|v| v as f32));
        }
        row.extend(batch.grippers.iter().map(|&g| g as f32));
        debug_assert_eq!(row.len(), w);
        self.obs.clear();
        for _ in 0..n {
            self.obs.extend_from_slice(&row);
        }
        self.actions.clear();
        self.actions.extend(batch.actions.iter().map(|&a| a as f32));
        Ok(())
    }
}

fn check_signature(session: &Session, meta: &EstimatorMetadata, model: &Path) -> Result<()> {
    let want_in: [(&str, Vec<i64>); 2] = [
        ("obs", vec![-1, meta.dims.obs as i64]),
        (
            "actions",
            vec![-1, meta.horizon as i64, ACTION_WIDTH as i64],
        ),
    ];
    for (name, shape) in &want_in {
        let Some(o) = session.inputs().iter().find(|o| o.name() == *name) else {
            return Err(err(model, format!("the graph has no input `{name}`")));
        };
        let got: Vec<i64> = o
            .dtype()
            .tensor_shape()
            .map(|s| s.iter().copied().collect())
            .unwrap_or_default();
        let ok = got.len() == shape.len() && got.iter().zip(shape).all(|(g, w)| *w < 0 || g == w);
        if !ok || o.dtype().tensor_type() != Some(ort::value::TensorElementType::Float32) {
            return Err(err(
                model,
                format!(
                    "input `{name}`: graph has {:?}, metadata needs float32 {shape:?}",
                    o.dtype()
                ),
            ));
        }
    }
    if session.inputs().len() != 2 {
        return Err(err(
            model,
            format!(
                "the graph has {} inputs, expected obs and actions",
                session.inputs().len()
            ),
        ));
    }
    for name in ["risk", "d_min_mm", "ttc_s"] {
        if !session.outputs().iter().any(|o| o.name() == name) {
            return Err(err(model, format!("the graph has no output `{name}`")));
        }
        if !meta.outputs.iter().any(|o| o.name == name) {
            return Err(err(model, format!("the metadata lists no output `{name}`")));
        }
    }
    for name in ["obs", "actions"] {
        if !meta
            .inputs
            .iter()
            .any(|o| o.name == name && o.dtype == "float32")
        {
            return Err(err(
                model,
                format!("the metadata lists no float32 input `{name}`"),
            ));
        }
    }
    Ok(())
}

impl RiskEstimator for OnnxRisk {
    fn name(&self) -> &str {
        &self.name
    }

    /// One graph run for the whole batch. The geometry floor is applied on top: a candidate
    /// that leaves the joint limits or touches at a checked waypoint has risk 1, whatever the
    /// model says.
    fn estimate(&mut self, batch: &RiskBatch<'_>, out: &mut [RiskEstimate]) -> Result<()> {
        if out.len() != batch.len() {
            return Err(CoreError::Shape {
                what: "estimates",
                expected: batch.len(),
                got: out.len(),
            });
        }
        self.fill(batch)?;
        let (obs, act) = (
            std::mem::take(&mut self.obs),
            std::mem::take(&mut self.actions),
        );
        let r = self.run_raw(&obs, &act, out);
        self.obs = obs;
        self.actions = act;
        r?;
        for (o, g) in out.iter_mut().zip(batch.geometry) {
            if !g.feasible || g.contact {
                o.risk = 1.0;
            }
        }
        Ok(())
    }

    fn needs_geometry(&self) -> bool {
        false
    }
}
