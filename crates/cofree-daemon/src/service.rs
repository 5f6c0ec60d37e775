//! Assembling the daemon from its configuration, and re-running a log (`cofreed replay`).
//!
//! [`build_pipeline`] is the one place where the control step is built from a config, so the
//! daemon and the replay build the same function.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cofree_core::pipeline::{Pipeline, PipelineConfig, StepOutput};
use cofree_core::risk::{OnnxRisk, OnnxRiskOptions};
use cofree_core::robot::Robot;

use crate::arm::{ArmIo, PiperArm};
use crate::config::{Backend, DaemonConfig, EstimatorKind, ThresholdSource};
use crate::control::{Latency, LatencySummary};
use crate::ipc::{ChunkPolicy, ChunkSubscriber, ObjectsSubscriber, StatusPublisher};
use crate::layout::JointLayout;
use crate::logging::{LogReader, McapLogger};
use crate::piper::{PiperDriver, SimBus, SimFaults, SimHandle, SocketCanTransport, StartReport};
use crate::records::{EventRecord, StepInputRecord, topics};

/// Errors while building the daemon's parts or replaying a log.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The robot model or the estimator could not be loaded.
    #[error(transparent)]
    Core(#[from] cofree_core::CoreError),
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The log cannot be read.
    #[error(transparent)]
    Log(#[from] crate::logging::LogError),
    /// An IPC service cannot be opened (before any arm is enabled).
    #[error("{what}: {source}{hint}; refusing to start, no motor was enabled")]
    Ipc {
        /// Which service (`chunk service `NAME``).
        what: String,
        /// iceoryx2's error.
        #[source]
        source: crate::ipc::IpcError,
        /// What it likely means (empty when nothing more is known).
        hint: &'static str,
    },
    /// Something else, described.
    #[error("{0}")]
    Other(String),
}

/// What the pipeline was built from (logged as metadata of every file).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PipelineInfo {
    /// `geometric` or `onnx:<file>`.
    pub estimator: String,
    /// SHA-256 of the ONNX model (empty for the geometric estimator).
    pub model_sha256: String,
    /// Thresholds in use.
    pub tau_up: f64,
    /// Thresholds in use.
    pub tau_down: f64,
    /// Embedding width the model wants (None: any).
    pub z_dim: Option<u32>,
}

/// The robot of the config (the shipped model by default); refused unless it is two PiPER
/// arms whose joints the daemon can map to the motors by name ([`JointLayout`]).
pub fn build_robot(cfg: &DaemonConfig) -> Result<Robot, ServiceError> {
    let robot = match (&cfg.robot.urdf, &cfg.robot.srdf) {
        (None, _) => Robot::piper_dual()?,
        (Some(urdf), srdf) => Robot::from_files(urdf, srdf.as_deref(), None)?,
    };
    JointLayout::from_robot(&robot).map_err(|e| ServiceError::Other(e.to_string()))?;
    Ok(robot)
}

/// A file of the robot description, as a log attachment.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RobotFile {
    /// File name (`piper_dual.urdf`).
    pub name: String,
    /// Media type (`application/xml`).
    pub media_type: &'static str,
    /// Contents.
    pub data: Vec<u8>,
}

/// The robot description in use: the URDF and the SRDF of the config (the shipped
/// `piper_dual.urdf` / `.srdf` by default). The URDF names its visual meshes relative to
/// itself (`meshes/<link>.STL`, in `urdf/meshes/`).
pub fn robot_description(cfg: &DaemonConfig) -> Result<Vec<RobotFile>, ServiceError> {
    const XML: &str = "application/xml";
    let shipped = |name: &str, text: &str| RobotFile {
        name: name.into(),
        media_type: XML,
        data: text.as_bytes().to_vec(),
    };
    let read = |p: &Path| {
        let name = p
            .file_name()
            .map_or_else(|| "robot.urdf".into(), |n| n.to_string_lossy().into_owned());
        std::fs::read(p)
            .map(|data| RobotFile {
                name,
                media_type: XML,
                data,
            })
            .map_err(|e| ServiceError::Other(format!("reading {}: {e}", p.display())))
    };
    Ok(match (&cfg.robot.urdf, &cfg.robot.srdf) {
        (None, _) => vec![
            shipped("piper_dual.urdf", cofree_core::robot::PIPER_DUAL_URDF),
            shipped("piper_dual.srdf", cofree_core::robot::PIPER_DUAL_SRDF),
        ],
        (Some(urdf), None) => vec![read(urdf)?],
        (Some(urdf), Some(srdf)) => vec![read(urdf)?, read(srdf)?],
    })
}

/// A visual mesh of the robot description, as the 3D view draws it.
#[derive(Clone, Debug, PartialEq)]
pub struct VisualMesh {
    /// The link whose frame it is drawn in (`left_link2`).
    pub link: String,
    /// Its pose in the link frame (the URDF's `<visual><origin>`).
    pub origin: nalgebra::Isometry3<f64>,
    /// The URDF's `scale` (1, 1, 1 when absent).
    pub scale: [f64; 3],
    /// `model/stl`, `model/gltf-binary`, `model/obj` or `model/vnd.collada+xml`.
    pub media_type: &'static str,
    /// The mesh file (shared by the links that use the same file).
    pub data: bytes::Bytes,
}

/// The visual meshes of the robot description in use, for the log's 3D view: every
/// `<visual>` mesh of the URDF, its file taken relative to `robot.mesh_dir` (default: the
/// URDF's directory). None with the shipped URDF and no `mesh_dir`. A mesh file that is
/// missing or of an unknown kind is an error naming it.
pub fn visual_meshes(cfg: &DaemonConfig) -> Result<Vec<VisualMesh>, ServiceError> {
    let (text, base) = match (&cfg.robot.urdf, &cfg.robot.mesh_dir) {
        (None, None) => return Ok(Vec::new()),
        (None, Some(dir)) => (cofree_core::robot::PIPER_DUAL_URDF.to_string(), dir.clone()),
        (Some(urdf), dir) => (
            std::fs::read_to_string(urdf)
                .map_err(|e| ServiceError::Other(format!("reading {}: {e}", urdf.display())))?,
            dir.clone()
                .unwrap_or_else(|| urdf.parent().map(Path::to_path_buf).unwrap_or_default()),
        ),
    };
    let model = urdf_rs::read_from_string(&text)
        .map_err(|e| ServiceError::Other(format!("the URDF's visual meshes: {e}")))?;
    let mut files: BTreeMap<PathBuf, bytes::Bytes> = BTreeMap::new();
    let mut out = Vec::new();
    for link in &model.links {
        for visual in &link.visual {
            let urdf_rs::Geometry::Mesh { filename, scale } = &visual.geometry else {
                continue;
            };
            let rel = filename.strip_prefix("file://").unwrap_or(filename);
            if rel.contains("://") {
                return Err(ServiceError::Other(format!(
                    "visual mesh `{filename}` of link `{}`: only file names (relative to \
                     robot.mesh_dir) and file:// paths are read",
                    link.name
                )));
            }
            let path = base.join(rel);
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            let media_type = match ext.as_str() {
                "stl" => "model/stl",
                "glb" => "model/gltf-binary",
                "obj" => "model/obj",
                "dae" => "model/vnd.collada+xml",
                _ => {
                    return Err(ServiceError::Other(format!(
                        "visual mesh {} of link `{}`: unknown kind (stl, glb, obj, dae)",
                        path.display(),
                        link.name
                    )));
                }
            };
            let data = match files.get(&path) {
                Some(d) => d.clone(),
                None => {
                    let d = bytes::Bytes::from(std::fs::read(&path).map_err(|e| {
                        ServiceError::Other(format!(
                            "visual mesh {} of link `{}` (robot.mesh_dir): {e}",
                            path.display(),
                            link.name
                        ))
                    })?);
                    files.insert(path.clone(), d.clone());
                    d
                }
            };
            let o = &visual.origin;
            out.push(VisualMesh {
                link: link.name.clone(),
                origin: nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
                    nalgebra::UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
                ),
                scale: scale.as_ref().map_or([1.0; 3], |s| [s[0], s[1], s[2]]),
                media_type,
                data,
            });
        }
    }
    Ok(out)
}

/// The control step of the config: robot, estimator (loaded and checked here, never in a
/// cycle) and thresholds.
pub fn build_pipeline(cfg: &DaemonConfig) -> Result<(Pipeline, PipelineInfo), ServiceError> {
    let robot = build_robot(cfg)?;
    let mut pc: PipelineConfig = cfg.pipeline.clone();
    match cfg.estimator.kind {
        EstimatorKind::Geometric => {
            let t = pc.gate.default;
            let info = PipelineInfo {
                estimator: "geometric".into(),
                model_sha256: String::new(),
                tau_up: t.tau_up,
                tau_down: t.tau_down,
                z_dim: None,
            };
            Ok((Pipeline::geometric(robot, pc)?, info))
        }
        EstimatorKind::Onnx => {
            let opts = OnnxRiskOptions {
                runtime: cfg.estimator.runtime.clone(),
                intra_threads: cfg.estimator.threads,
                ..OnnxRiskOptions::new(cfg.estimator.model.clone())
            };
            let est = OnnxRisk::load(&opts)?;
            let meta = est.metadata().clone();
            if cfg.estimator.thresholds == ThresholdSource::Model {
                pc.gate.default.tau_up = meta.tau_up;
                pc.gate.default.tau_down = meta.tau_down;
            }
            if meta.horizon != pc.horizon {
                return Err(ServiceError::Other(format!(
                    "estimator.model: trained for horizon {}, but pipeline.horizon is {}",
                    meta.horizon, pc.horizon
                )));
            }
            let info = PipelineInfo {
                estimator: format!("onnx:{}", cfg.estimator.model.display()),
                model_sha256: meta.model_sha256.clone(),
                tau_up: pc.gate.default.tau_up,
                tau_down: pc.gate.default.tau_down,
                z_dim: u32::try_from(meta.z_dim).ok(),
            };
            Ok((Pipeline::new(robot, pc, Box::new(est))?, info))
        }
    }
}

/// The daemon's IPC ends, opened and checked (payload type name, size and alignment of
/// every service).
pub struct IpcPorts {
    /// The chunk subscriber (with its event listener).
    pub chunks: ChunkSubscriber,
    /// The status publisher (with its event notifier).
    pub status: StatusPublisher,
    /// The held-object declarations.
    pub objects: ObjectsSubscriber,
}

/// The hint for an iceoryx2 error that says the service exists with another payload.
const SQUATTED: &str = " (the service name is taken with another payload type or layout: another program, or \
another cofree version, created it; stop it or choose other `[ipc]` service names)";

fn ipc_error(what: String, source: crate::ipc::IpcError) -> ServiceError {
    let hint = if source.to_string().contains("Incompatible") {
        SQUATTED
    } else {
        ""
    };
    ServiceError::Ipc { what, source, hint }
}

/// Opens the chunk, status and objects services of the config (creating them when missing). A
/// service that exists with another payload type (a different `type_name`, size or
/// alignment) or incompatible settings is an error: call this before [`build_arms`], so that
/// the daemon refuses to start before any motor is enabled.
pub fn open_ipc(cfg: &DaemonConfig, info: &PipelineInfo) -> Result<IpcPorts, ServiceError> {
    let policy = ChunkPolicy {
        z_dim: info.z_dim,
        stale_after: cfg.pipeline.stale_after,
        future_tolerance: f64::NAN,
    };
    let chunks = ChunkSubscriber::new(&cfg.ipc, policy)
        .map_err(|e| ipc_error(format!("chunk service `{}`", cfg.ipc.chunk_service), e))?;
    let status = StatusPublisher::new(&cfg.ipc)
        .map_err(|e| ipc_error(format!("status service `{}`", cfg.ipc.status_service), e))?;
    let objects = ObjectsSubscriber::new(&cfg.ipc)
        .map_err(|e| ipc_error(format!("objects service `{}`", cfg.ipc.objects_service), e))?;
    Ok(IpcPorts {
        chunks,
        status,
        objects,
    })
}

/// What [`start`] brings up, in this order: the IPC ports, then the arms.
pub struct Started {
    /// The IPC ports.
    pub ipc: IpcPorts,
    /// Both arms, enabled.
    pub arms: [Box<dyn ArmIo>; 2],
}

/// Brings the daemon's IO up in the safe order: first the IPC services ([`open_ipc`]), then
/// the arms ([`build_arms`], which enables the motors). A failure is logged as an `error`
/// event (`kind = "ipc"` or `"arms"`) before it is returned; an IPC failure leaves every
/// motor untouched.
pub fn start(
    cfg: &DaemonConfig,
    info: &PipelineInfo,
    log: &std::sync::Arc<McapLogger>,
) -> Result<Started, ServiceError> {
    let event = |kind: &str, e: &ServiceError| {
        let rec = EventRecord {
            cycle: 0,
            level: "error".into(),
            kind: kind.into(),
            message: format!("refusing to start: {e}"),
        };
        let _ = log.log(topics::EVENT, crate::control::wall_ns(), &rec);
    };
    let ipc = open_ipc(cfg, info).inspect_err(|e| event("ipc", e))?;
    let arms = build_arms(cfg, log).inspect_err(|e| event("arms", e))?;
    Ok(Started { ipc, arms })
}

/// Both arms of the config, started (firmware readback, enable sequence, joint mode). A
/// `sim` arm gets its simulated firmware in process; scheduled sim faults start a small
/// thread that applies them.
pub fn build_arms(
    cfg: &DaemonConfig,
    log: &std::sync::Arc<McapLogger>,
) -> Result<[Box<dyn ArmIo>; 2], ServiceError> {
    let mut handles: Vec<Option<SimHandle>> = Vec::new();
    let mut arms: Vec<Box<dyn ArmIo>> = Vec::new();
    for (name, arm, sim) in [
        ("left", &cfg.arms.left, &cfg.sim.left),
        ("right", &cfg.arms.right, &cfg.sim.right),
    ] {
        let started: Box<dyn ArmIo> = match arm.backend {
            Backend::Sim => {
                let (bus, transport) = SimBus::start(name, sim.clone())
                    .map_err(|e| ServiceError::Other(format!("{name} arm sim: {e}")))?;
                let mut d = PiperDriver::new(transport, cfg.driver.clone())
                    .map_err(|e| ServiceError::Other(format!("{name} arm: {e}")))?;
                let rep = d
                    .start()
                    .map_err(|e| ServiceError::Other(format!("{name} arm (sim): {e}")))?;
                log_start(log, name, &rep);
                handles.push(Some(bus.handle()));
                Box::new(PiperArm::new(d, Some(bus)))
            }
            Backend::Socketcan => {
                let t = SocketCanTransport::open(&arm.interface).map_err(|e| {
                    ServiceError::Other(format!("{name} arm on {}: {e}", arm.interface))
                })?;
                let mut d = PiperDriver::new(t, cfg.driver.clone())
                    .map_err(|e| ServiceError::Other(format!("{name} arm: {e}")))?;
                let rep = d.start().map_err(|e| {
                    ServiceError::Other(format!("{name} arm on {}: {e}", arm.interface))
                })?;
                log_start(log, name, &rep);
                handles.push(None);
                Box::new(PiperArm::new(d, None))
            }
        };
        arms.push(started);
    }
    if !cfg.sim.faults.is_empty() {
        let mut plan = cfg.sim.faults.clone();
        plan.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let handles: Vec<Option<SimHandle>> = handles;
        let t0 = crate::clock::monotonic_s();
        std::thread::Builder::new()
            .name("sim-faults".into())
            .spawn(move || {
                for f in plan {
                    let h = if f.arm == "left" { &handles[0] } else { &handles[1] };
                    let Some(h) = h else { continue };
                    crate::clock::sleep_until(t0 + f.at_s);
                    tracing::warn!(arm = %f.arm, "sim: injecting {:?} for {} s", f.faults, f.duration_s);
                    h.set_faults(f.faults);
                    crate::clock::sleep_until(t0 + f.at_s + f.duration_s);
                    h.set_faults(SimFaults::default());
                }
            })
            .map_err(|e| ServiceError::Other(format!("sim fault thread: {e}")))?;
    }
    let right = arms.pop();
    let left = arms.pop();
    match (left, right) {
        (Some(l), Some(r)) => Ok([l, r]),
        _ => Err(ServiceError::Other("two arms expected".into())),
    }
}

fn log_start(log: &McapLogger, arm: &str, rep: &StartReport) {
    let rec = EventRecord {
        cycle: 0,
        level: if rep.mismatches.is_empty() {
            "info".into()
        } else {
            "warn".into()
        },
        kind: "enabled".into(),
        message: format!(
            "{arm} arm enabled after {} attempt(s) in {:.3} s; firmware readback {}; mismatches {:?}",
            rep.enable_attempts,
            rep.enable_s,
            serde_json::to_string(&rep.readback).unwrap_or_default(),
            rep.mismatches
                .iter()
                .map(|m| m.to_string())
                .collect::<Vec<_>>()
        ),
    };
    let _ = log.log(topics::EVENT, crate::control::wall_ns(), &rec);
}

/// The metadata written into every log file: enough to rebuild the pipeline.
pub fn log_metadata(
    config_text: &str,
    config_path: &Path,
    info: &PipelineInfo,
) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("version".into(), env!("CARGO_PKG_VERSION").into());
    m.insert("config_path".into(), config_path.display().to_string());
    m.insert("config_toml".into(), config_text.into());
    m.insert("estimator".into(), info.estimator.clone());
    m.insert("model_sha256".into(), info.model_sha256.clone());
    m.insert("tau_up".into(), info.tau_up.to_string());
    m.insert("tau_down".into(), info.tau_down.to_string());
    m
}

/// One decision that differs on replay.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Difference {
    /// Control cycle.
    pub cycle: u64,
    /// What differs (first differing field path).
    pub what: String,
    /// Logged value.
    pub logged: serde_json::Value,
    /// Replayed value.
    pub replayed: serde_json::Value,
}

/// Result of a replay.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReplayReport {
    /// Cycles re-run.
    pub cycles: u64,
    /// Logged decisions without a matching step input (or the reverse).
    pub unmatched: u64,
    /// Differences (empty: the log replays bit for bit).
    pub differences: Vec<Difference>,
    /// The log's last file was not finalized.
    pub truncated: bool,
    /// Step compute time of the replay: the isolated step on the logged inputs, one
    /// thread, nothing else running in this process (None: no cycle).
    pub step_time: Option<LatencySummary>,
    /// The step time the daemon logged for the same cycles (`step_us` of its decisions),
    /// for the in-daemon / isolated comparison on identical inputs.
    pub logged_step_time: Option<LatencySummary>,
}

/// The first path at which two JSON values differ.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                match y.get(k) {
                    Some(vb) => {
                        if let Some(p) = first_difference(va, vb, &format!("{path}.{k}")) {
                            return Some(p);
                        }
                    }
                    None => return Some(format!("{path}.{k}")),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| format!("{path}.{k}"))
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Some(format!("{path} (length {} vs {})", x.len(), y.len()));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (va, vb))| first_difference(va, vb, &format!("{path}[{i}]")))
        }
        _ => (a != b).then(|| path.to_string()),
    }
}

/// The config a log was recorded with (its `cofree` metadata).
pub fn logged_config(reader: &LogReader) -> Result<(String, PathBuf), ServiceError> {
    for m in reader.metadata()? {
        if m.name == "cofree"
            && let Some(text) = m.entries.get("config_toml")
        {
            let path = m
                .entries
                .get("config_path")
                .map(PathBuf::from)
                .unwrap_or_default();
            return Ok((text.clone(), path));
        }
    }
    Err(ServiceError::Other(
        "the log has no `cofree` metadata with the config".into(),
    ))
}

/// Re-runs the pure step on the log's inputs and compares every decision and command.
/// `config`: rebuild from this file instead of the config stored in the log.
pub fn replay(log: &Path, config: Option<&Path>) -> Result<ReplayReport, ServiceError> {
    let reader = LogReader::open(log)?;
    let cfg = match config {
        Some(p) => DaemonConfig::load(p)?,
        None => {
            let (text, path) = logged_config(&reader)?;
            let mut cfg = DaemonConfig::parse(&text, &path)?;
            // relative paths were resolved against the config file's directory at record time
            let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
            cfg = resolve_against(cfg, &base);
            cfg
        }
    };
    let (mut pipeline, _) = build_pipeline(&cfg)?;
    let mut inputs: BTreeMap<u64, StepInputRecord> = BTreeMap::new();
    // decisions stay JSON values: a non-finite float (e.g. no clearance) is logged as null,
    // which a typed f64 cannot read back, and `to_value` of the replayed one maps it the same way
    let mut decisions: BTreeMap<u64, serde_json::Value> = BTreeMap::new();
    for m in reader.topic(topics::STEP_INPUT) {
        let r: StepInputRecord = m?.decode()?;
        inputs.insert(r.cycle, r);
    }
    for m in reader.topic(topics::DECISION) {
        let v = m?.json()?;
        let cycle = v
            .get("cycle")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(u64::MAX);
        decisions.insert(cycle, v);
    }
    let mut report = ReplayReport {
        truncated: reader.truncated(),
        ..ReplayReport::default()
    };
    let (mut replayed_s, mut logged_s) = (Latency::default(), Latency::default());
    let mut out = StepOutput::empty();
    for (cycle, input) in &inputs {
        let t0 = std::time::Instant::now();
        pipeline.step_into(&input.input, &mut out);
        replayed_s.record(t0.elapsed().as_secs_f64());
        report.cycles += 1;
        let Some(logged) = decisions.get(cycle) else {
            report.unmatched += 1;
            continue;
        };
        if let Some(us) = logged.get("step_us").and_then(serde_json::Value::as_f64) {
            logged_s.record(us * 1e-6);
        }
        let a = logged.get("decision").cloned().unwrap_or_default();
        let b =
            serde_json::to_value(&out.decision).map_err(|e| ServiceError::Other(e.to_string()))?;
        if let Some(what) = first_difference(&a, &b, "decision") {
            report.differences.push(Difference {
                cycle: *cycle,
                what,
                logged: a,
                replayed: b,
            });
            continue;
        }
        let a = logged.get("command").cloned().unwrap_or_default();
        let b =
            serde_json::to_value(&out.command).map_err(|e| ServiceError::Other(e.to_string()))?;
        if let Some(what) = first_difference(&a, &b, "command") {
            report.differences.push(Difference {
                cycle: *cycle,
                what,
                logged: a,
                replayed: b,
            });
        }
    }
    report.unmatched += decisions.keys().filter(|c| !inputs.contains_key(c)).count() as u64;
    report.step_time = replayed_s.summary();
    report.logged_step_time = logged_s.summary();
    Ok(report)
}

fn resolve_against(mut cfg: DaemonConfig, base: &Path) -> DaemonConfig {
    let fix = |p: &mut PathBuf| {
        if p.is_relative() && !p.as_os_str().is_empty() {
            *p = base.join(&*p);
        }
    };
    if let Some(p) = cfg.robot.urdf.as_mut() {
        fix(p);
    }
    if let Some(p) = cfg.robot.srdf.as_mut() {
        fix(p);
    }
    fix(&mut cfg.estimator.model);
    if let Some(p) = cfg.estimator.runtime.as_mut() {
        fix(p);
    }
    cfg
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use iceoryx2::prelude::{NodeBuilder, ServiceName, SignalHandlingMode, ZeroCopySend};

    use super::*;
    use crate::config::EstimatorKind;
    use crate::ipc::{IpcConfig, Svc};
    use crate::logging::LogSetup;

    #[test]
    fn the_robot_description_is_the_model_in_use() {
        let mut cfg = DaemonConfig::default();
        let shipped = robot_description(&cfg).unwrap();
        let names: Vec<&str> = shipped.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["piper_dual.urdf", "piper_dual.srdf"]);
        assert_eq!(
            shipped[0].data,
            cofree_core::robot::PIPER_DUAL_URDF.as_bytes()
        );
        let dir = std::env::temp_dir().join(format!("cofree-robot-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let urdf = dir.join("mine.urdf");
        std::fs::write(&urdf, cofree_core::robot::PIPER_DUAL_URDF).unwrap();
        cfg.robot.urdf = Some(urdf.clone());
        let own = robot_description(&cfg).unwrap();
        assert_eq!(own.len(), 1);
        assert_eq!(own[0].name, "mine.urdf");
        cfg.robot.urdf = Some(dir.join("missing.urdf"));
        let e = robot_description(&cfg).unwrap_err().to_string();
        assert!(e.contains("missing.urdf"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn visual_meshes_are_the_urdf_meshes_read_from_the_mesh_dir() {
        let mut cfg = DaemonConfig::default();
        assert!(
            visual_meshes(&cfg).unwrap().is_empty(),
            "shipped URDF, no mesh_dir"
        );
        let urdf_dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../urdf");
        cfg.robot.mesh_dir = Some(urdf_dir.clone());
        let meshes = visual_meshes(&cfg).unwrap();
        // every link of both arms but `world` has one (base, links 1-6, gripper base, fingers)
        assert_eq!(meshes.len(), 20);
        let left2 = meshes.iter().find(|m| m.link == "left_link2").unwrap();
        let right2 = meshes.iter().find(|m| m.link == "right_link2").unwrap();
        let stl = std::fs::read(urdf_dir.join("meshes/link2.STL")).unwrap();
        assert_eq!(left2.data, stl);
        assert_eq!(left2.media_type, "model/stl");
        // one file read once: both arms share its bytes
        assert_eq!(left2.data.as_ptr(), right2.data.as_ptr());
        assert_eq!(left2.scale, [1.0; 3]);
        let scene = crate::control::visual_scene(&meshes);
        assert_eq!(scene.entities.len(), 20);
        let e = &scene.entities[0];
        assert!(e.frame_locked && e.lifetime.is_none() && e.id == format!("visual/{}", e.frame_id));
        // a mesh that is not there names the file
        cfg.robot.mesh_dir = Some(std::env::temp_dir().join("cofree-no-meshes-here"));
        let err = visual_meshes(&cfg).unwrap_err().to_string();
        assert!(
            err.contains("base_link.STL") && err.contains("robot.mesh_dir"),
            "{err}"
        );
    }

    /// Another program's payload on the daemon's service name.
    #[allow(unsafe_code)]
    mod squatter {
        use super::ZeroCopySend;

        /// Not a chunk.
        #[repr(C)]
        #[derive(Clone, Copy, Debug, ZeroCopySend)]
        #[type_name("SomethingElse")]
        pub struct Squatter {
            pub x: u64,
        }
    }
    use squatter::Squatter;

    fn config(tag: &str) -> (DaemonConfig, PathBuf) {
        let dir = std::env::temp_dir().join(format!(
            "cofree-service-{tag}-{}-{}",
            std::process::id(),
            crate::control::wall_ns()
        ));
        let mut cfg = DaemonConfig::default();
        cfg.estimator.kind = EstimatorKind::Geometric;
        cfg.ipc =
            IpcConfig::with_prefix(&format!("cofree-test/service/{tag}/{}", std::process::id()));
        cfg.log.dir = dir.clone();
        cfg.log.fsync = false;
        (cfg, dir)
    }

    fn events(dir: &Path) -> Vec<EventRecord> {
        let reader = LogReader::open(dir).unwrap();
        reader
            .read_typed::<EventRecord>(topics::EVENT)
            .map(|m| m.unwrap().1)
            .collect()
    }

    /// A service squatted with another payload type refuses the start before any arm is
    /// brought up (no `enabled` event, no simulated firmware started), with an `ipc` error
    /// event in the log and an error that names the service.
    #[test]
    fn a_squatted_service_refuses_before_any_motor_is_enabled() {
        for which in ["chunk", "status"] {
            let (cfg, dir) = config(which);
            let name = if which == "chunk" {
                &cfg.ipc.chunk_service
            } else {
                &cfg.ipc.status_service
            };
            let node = NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Svc>()
                .unwrap();
            let _squat = node
                .service_builder(&ServiceName::new(name).unwrap())
                .publish_subscribe::<Squatter>()
                .create()
                .unwrap();
            let (_, info) = build_pipeline(&cfg).unwrap();
            let log = Arc::new(McapLogger::open(&cfg.log, LogSetup::cofree()).unwrap());
            let err = match start(&cfg, &info, &log) {
                Ok(_) => panic!("{which}: started on a squatted service"),
                Err(e) => e.to_string(),
            };
            assert!(
                err.contains(name.as_str()) && err.contains("no motor was enabled"),
                "{which}: {err}"
            );
            assert!(err.contains("another payload type"), "{which}: {err}");
            log.close().unwrap();
            let ev = events(&dir);
            assert!(
                ev.iter().any(|e| e.kind == "ipc"
                    && e.level == "error"
                    && e.message.contains(name.as_str())),
                "{which}: {ev:?}"
            );
            assert!(
                !ev.iter().any(|e| e.kind == "enabled"),
                "{which}: an arm was enabled: {ev:?}"
            );
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    /// Without a squatter the same start brings up the IPC ports and both simulated arms.
    #[test]
    fn a_free_service_starts_ipc_then_arms() {
        let (cfg, dir) = config("free");
        let (_, info) = build_pipeline(&cfg).unwrap();
        let log = Arc::new(McapLogger::open(&cfg.log, LogSetup::cofree()).unwrap());
        let started = start(&cfg, &info, &log).unwrap();
        drop(started);
        log.close().unwrap();
        let ev = events(&dir);
        assert_eq!(
            ev.iter().filter(|e| e.kind == "enabled").count(),
            2,
            "{ev:?}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
