//! The `cofreed` configuration file (TOML). Every key has a default, every section rejects
//! unknown keys, and every error names the key and the reason (the README lists all keys).
//!
//! ```toml
//! [robot]            # URDF / SRDF (empty: the shipped dual PiPER)
//! [estimator]        # kind = "onnx" | "geometric", model, runtime, thresholds
//! [control]          # rate_hz, shadow, realtime, chunk_trigger
//! [arms.left]        # backend = "sim" | "socketcan", interface
//! [arms.right]
//! [driver]           # enable sequence, timeouts, firmware readback policy
//! [sim]              # simulated firmware (backend = "sim")
//! [ipc]              # iceoryx2 service names and sizes
//! [log]              # MCAP directory, rotation, queue
//! [pipeline]         # the control step (thresholds, candidates, recovery, limits ...)
//! ```

use std::path::{Path, PathBuf};

use cofree_core::pipeline::PipelineConfig;
use serde::{Deserialize, Serialize};

use crate::ipc::IpcConfig;
use crate::logging::LogConfig;
use crate::piper::driver::DriverConfig;
use crate::piper::sim::{SimConfig, SimFaults};

/// A configuration error: which key, and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, an unknown or missing key, or a value of the wrong type.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the key and the line).
        message: String,
    },
    /// A value out of range or inconsistent with another.
    #[error("{path}: `{key}`: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The dotted key.
        key: String,
        /// Why it is invalid.
        message: String,
    },
}

/// `[robot]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// URDF of the dual-arm model (empty: the shipped `urdf/piper_dual.urdf`).
    pub urdf: Option<PathBuf>,
    /// SRDF with the disabled collision pairs (empty: the shipped one; needs `urdf`).
    pub srdf: Option<PathBuf>,
    /// Directory the URDF's relative visual mesh file names (`meshes/<link>.STL`) are taken
    /// from (empty: the directory of `urdf`; with the shipped URDF, no visual meshes). Every
    /// log file then carries the arms' visual meshes for Foxglove's 3D panel (`/cofree/scene`,
    /// entities `visual/<link>`); a mesh that cannot be read is a config error.
    pub mesh_dir: Option<PathBuf>,
}

/// Which risk estimator the control step uses.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// The learned ONNX model (plus the geometry floor).
    #[default]
    Onnx,
    /// The geometric risk alone.
    Geometric,
}

/// Where the gate thresholds come from.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdSource {
    /// The model's calibrated `tau_up` / `tau_down` (metadata).
    #[default]
    Model,
    /// `[pipeline.gate.default]` of this file.
    Config,
}

/// `[estimator]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// `onnx` (default) or `geometric`.
    pub kind: EstimatorKind,
    /// The ONNX model (metadata JSON beside it, same stem).
    pub model: PathBuf,
    /// The ONNX Runtime shared library (empty: `ORT_DYLIB_PATH`).
    pub runtime: Option<PathBuf>,
    /// `model` (default) or `config`.
    pub thresholds: ThresholdSource,
    /// Intra-op threads of the inference session.
    pub threads: usize,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            kind: EstimatorKind::Onnx,
            model: PathBuf::from("/usr/share/cofree/models/risk_estimator.onnx"),
            runtime: None,
            thresholds: ThresholdSource::Model,
            threads: 1,
        }
    }
}

/// `[control]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Control rate (Hz).
    pub rate_hz: f64,
    /// Shadow mode: decide and log everything, but only hold position.
    pub shadow: bool,
    /// Try SCHED_FIFO + mlockall for the control thread (warns when not permitted).
    pub realtime: bool,
    /// SCHED_FIFO priority (1..=99).
    pub priority: i32,
    /// CPU (core index) for the control thread alone: the daemon's other threads (the MCAP
    /// writer, ONNX Runtime, iceoryx2, tokio) are pinned to the remaining CPUs (absent: no
    /// pinning; a warning says so). Pair it with `isolcpus=` / a cpuset for a quiet core.
    pub cpu: Option<usize>,
    /// Run a cycle as soon as a chunk is accepted (and re-phase the schedule to it) instead of
    /// waiting for the next period: the chunk-to-CAN latency is then the step's compute time.
    /// Rejected chunks never trigger a cycle; triggered cycles keep `min_trigger_gap_s`
    /// between them.
    pub chunk_trigger: bool,
    /// Shortest time (s) from the start of one chunk-triggered cycle to the next: chunks
    /// arriving faster cannot run the loop faster than `1 / min_trigger_gap_s` (absent: a
    /// quarter of the period; at most the period). A chunk right after a timer-driven cycle
    /// does not wait for it.
    pub min_trigger_gap_s: Option<f64>,
    /// The last part (s) of every wait for a deadline that the control thread spends polling
    /// (the clock, and the chunk subscriber) instead of sleeping: a cycle then starts within
    /// microseconds of its deadline whatever the kernel's wake-up latency (up to this much
    /// of it), for this much busy CPU time per period on the control core (0: sleep the
    /// whole wait). At most half the period.
    pub spin_s: f64,
    /// Stop after this many cycles (0: run until SIGTERM / SIGINT). For tests and demos.
    pub max_cycles: u64,
    /// Stop after this long (s; 0: no limit).
    pub max_duration_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            rate_hz: 30.0,
            shadow: false,
            realtime: true,
            priority: 80,
            cpu: None,
            chunk_trigger: true,
            min_trigger_gap_s: None,
            spin_s: 0.0005,
            max_cycles: 0,
            max_duration_s: 0.0,
        }
    }
}

/// Which CAN backend an arm uses.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// Kernel SocketCAN on `interface`.
    Socketcan,
    /// The simulated PiPER firmware, in process.
    #[default]
    Sim,
}

/// `[arms.left]` / `[arms.right]`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// `sim` (default) or `socketcan`.
    pub backend: Backend,
    /// SocketCAN interface (`can_left`, `can0`, `vcan0`, ...).
    pub interface: String,
}

/// `[arms]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ArmsConfig {
    /// The left arm (URDF prefix `left_`).
    pub left: ArmConfig,
    /// The right arm.
    pub right: ArmConfig,
}

impl Default for ArmsConfig {
    fn default() -> Self {
        ArmsConfig {
            left: ArmConfig {
                backend: Backend::Sim,
                interface: "can_left".into(),
            },
            right: ArmConfig {
                backend: Backend::Sim,
                interface: "can_right".into(),
            },
        }
    }
}

/// A fault the simulated firmware injects at a time after start (tests, demos).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScheduledFault {
    /// Seconds after the control loop starts.
    pub at_s: f64,
    /// For how long (s).
    pub duration_s: f64,
    /// `left` or `right`.
    pub arm: String,
    /// The faults (see `SimFaults`): `silent`, `status` (an 0x2A1 status code name, e.g.
    /// `"joint_status_abnormal"`), `control_mode` (e.g. `"teach"`), `collision`,
    /// `emergency_stop`, `gripper_error`, `refuse_enable` (booleans), and the joint lists
    /// (numbers 1-6) `comm_fault`, `limit_exceeded`, `over_temperature`, `over_current`,
    /// `driver_error`, `stall`.
    pub faults: SimFaults,
}

/// `[sim]`: the simulated firmware of each arm (backend `sim`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SimArms {
    /// `[sim.left]`.
    pub left: SimConfig,
    /// `[sim.right]`.
    pub right: SimConfig,
    /// `[[sim.faults]]`: faults to inject.
    pub faults: Vec<ScheduledFault>,
}

impl Default for SimArms {
    /// Both arms start reaching forward over the table, tools ~0.3 m apart, jaws open 40 mm.
    fn default() -> Self {
        let left = SimConfig {
            initial_q_rad: [-0.3, 1.2, -1.0, 0.0, 0.5, 0.0],
            initial_gripper_m: 0.04,
            ..SimConfig::default()
        };
        let right = SimConfig {
            initial_q_rad: [0.3, 1.2, -1.0, 0.0, -0.5, 0.0],
            initial_gripper_m: 0.04,
            ..SimConfig::default()
        };
        SimArms {
            left,
            right,
            faults: Vec::new(),
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// `[robot]`: the dual-arm model (URDF, SRDF) and its visual meshes.
    pub robot: RobotConfig,
    /// `[estimator]`: the risk estimator (the learned ONNX model or the geometry alone) and
    /// where the gate thresholds come from.
    pub estimator: EstimatorConfig,
    /// `[control]`: the control loop (rate, shadow mode, real-time scheduling, CPU).
    pub control: ControlConfig,
    /// `[arms]`: each arm's backend (`socketcan` on its CAN interface, or `sim`).
    pub arms: ArmsConfig,
    /// `[driver]`: the PiPER driver (timeouts, enable sequence, speed, expected firmware
    /// joint limits).
    pub driver: DriverConfig,
    /// `[sim]`: the simulated firmware of each arm (backend `sim`) and scheduled faults.
    pub sim: SimArms,
    /// `[ipc]`: the iceoryx2 services shared with the VLA process.
    pub ipc: IpcConfig,
    /// `[log]`: the MCAP log (directory, rotation, compression, the 3D scene, the live view).
    pub log: LogConfig,
    /// `[pipeline]`: the control step (candidates, horizon, gate, recovery, limits, IK).
    pub pipeline: PipelineConfig,
}

impl DaemonConfig {
    /// Reads, parses and validates `path`. Relative paths inside are taken relative to the
    /// file's directory.
    pub fn load(path: &Path) -> Result<DaemonConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = DaemonConfig::parse(&text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        cfg.resolve_paths(base);
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// Parses TOML text (`path` only names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<DaemonConfig, ConfigError> {
        let parse_err = |e: toml::de::Error| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let cfg: DaemonConfig = toml::from_str(text).map_err(parse_err)?;
        // both arms or neither: naming one arm's backend and leaving the other to its
        // default would silently simulate an arm the user meant to drive
        let raw: toml::Table = toml::from_str(text).map_err(parse_err)?;
        let named = |side: &str| {
            raw.get("arms")
                .and_then(|a| a.get(side))
                .and_then(|t| t.get("backend"))
                .is_some()
        };
        if named("left") != named("right") {
            let (given, missing) = if named("left") {
                ("left", "right")
            } else {
                ("right", "left")
            };
            return Err(ConfigError::Parse {
                path: path.to_path_buf(),
                message: format!(
                    "missing key `arms.{missing}.backend`: `arms.{given}.backend` is set, so \
                     name both arms' backends (\"sim\" or \"socketcan\"), or neither for two \
                     simulated arms"
                ),
            });
        }
        Ok(cfg)
    }

    fn resolve_paths(&mut self, base: &Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() && !p.as_os_str().is_empty() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = self.robot.urdf.as_mut() {
            fix(p);
        }
        if let Some(p) = self.robot.srdf.as_mut() {
            fix(p);
        }
        if let Some(p) = self.robot.mesh_dir.as_mut() {
            fix(p);
        }
        fix(&mut self.estimator.model);
        if let Some(p) = self.estimator.runtime.as_mut() {
            fix(p);
        }
        fix(&mut self.log.dir);
    }

    /// Range and consistency checks.
    pub fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: key.into(),
            message,
        };
        let c = &self.control;
        if !(c.rate_hz.is_finite() && (1.0..=1000.0).contains(&c.rate_hz)) {
            return Err(bad(
                "control.rate_hz",
                format!("must be in [1, 1000] Hz, got {}", c.rate_hz),
            ));
        }
        if !(1..=99).contains(&c.priority) {
            return Err(bad(
                "control.priority",
                format!("SCHED_FIFO priorities are 1..=99, got {}", c.priority),
            ));
        }
        if !(c.max_duration_s.is_finite() && c.max_duration_s >= 0.0) {
            return Err(bad(
                "control.max_duration_s",
                format!("must be >= 0, got {}", c.max_duration_s),
            ));
        }
        if let Some(g) = c.min_trigger_gap_s
            && !(g.is_finite() && g > 0.0 && g <= 1.0 / c.rate_hz)
        {
            return Err(bad(
                "control.min_trigger_gap_s",
                format!(
                    "must be in (0, 1 / rate_hz = {} s], got {g}",
                    1.0 / c.rate_hz
                ),
            ));
        }
        if !(c.spin_s.is_finite() && c.spin_s >= 0.0 && c.spin_s <= 0.5 / c.rate_hz) {
            return Err(bad(
                "control.spin_s",
                format!(
                    "must be in [0, period / 2 = {} s], got {}",
                    0.5 / c.rate_hz,
                    c.spin_s
                ),
            ));
        }
        if (self.pipeline.dt - 1.0 / c.rate_hz).abs() > 1e-9 {
            return Err(bad(
                "pipeline.dt",
                format!(
                    "must equal 1 / control.rate_hz = {} s, got {} s",
                    1.0 / c.rate_hz,
                    self.pipeline.dt
                ),
            ));
        }
        if self.robot.srdf.is_some() && self.robot.urdf.is_none() {
            return Err(bad(
                "robot.srdf",
                "an SRDF needs its URDF (`robot.urdf`)".into(),
            ));
        }
        for (key, p) in [
            ("robot.urdf", &self.robot.urdf),
            ("robot.srdf", &self.robot.srdf),
        ] {
            if let Some(p) = p
                && !p.is_file()
            {
                return Err(bad(key, format!("{} does not exist", p.display())));
            }
        }
        if self.estimator.kind == EstimatorKind::Onnx {
            if !self.estimator.model.is_file() {
                return Err(bad(
                    "estimator.model",
                    format!("{} does not exist", self.estimator.model.display()),
                ));
            }
            if let Some(r) = &self.estimator.runtime
                && !r.is_file()
            {
                return Err(bad(
                    "estimator.runtime",
                    format!("{} does not exist", r.display()),
                ));
            }
        }
        if self.estimator.threads == 0 {
            return Err(bad("estimator.threads", "must be >= 1".into()));
        }
        for (key, a) in [
            ("arms.left.interface", &self.arms.left),
            ("arms.right.interface", &self.arms.right),
        ] {
            if a.backend == Backend::Socketcan && a.interface.trim().is_empty() {
                return Err(bad(key, "a socketcan arm needs an interface name".into()));
            }
        }
        if self.arms.left.backend == Backend::Socketcan
            && self.arms.right.backend == Backend::Socketcan
            && self.arms.left.interface == self.arms.right.interface
        {
            return Err(bad(
                "arms.right.interface",
                "both arms on one bus: the PiPER IDs would collide".into(),
            ));
        }
        self.pipeline
            .gate
            .validate()
            .map_err(|m| bad("pipeline.gate", m))?;
        // every other value of the control step (candidates, horizon, limits, recovery, ...)
        self.pipeline.validate().map_err(|m| bad("pipeline", m))?;
        self.driver
            .validate()
            .map_err(|e| bad("driver", e.to_string()))?;
        self.sim
            .left
            .validate()
            .map_err(|e| bad("sim.left", e.to_string()))?;
        self.sim
            .right
            .validate()
            .map_err(|e| bad("sim.right", e.to_string()))?;
        for (i, f) in self.sim.faults.iter().enumerate() {
            if f.arm != "left" && f.arm != "right" {
                return Err(bad(
                    &format!("sim.faults[{i}].arm"),
                    format!("`left` or `right`, got `{}`", f.arm),
                ));
            }
            if !(f.at_s >= 0.0 && f.duration_s >= 0.0) {
                return Err(bad(
                    &format!("sim.faults[{i}]"),
                    "at_s and duration_s must be >= 0".into(),
                ));
            }
        }
        self.ipc.validate().map_err(|e| bad("ipc", e.to_string()))?;
        self.log.validate().map_err(|e| bad("log", e.to_string()))?;
        Ok(())
    }

    /// Checks that `log.dir` can be created and written: creates it when missing, then
    /// writes, syncs and removes a small probe file in it (`path` only names the config in
    /// errors). Not part of [`validate`](Self::validate): it touches the file system.
    pub fn check_log_dir(&self, path: &Path) -> Result<(), ConfigError> {
        let dir = &self.log.dir;
        let bad = |what: &str, e: std::io::Error| ConfigError::Invalid {
            path: path.to_path_buf(),
            key: "log.dir".into(),
            message: format!("{} is not writable: {what}: {e}", dir.display()),
        };
        std::fs::create_dir_all(dir).map_err(|e| bad("creating it", e))?;
        let probe = dir.join(format!(".cofreed-write-check-{}", std::process::id()));
        let r = (|| {
            use std::io::Write;
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&probe)
                .map_err(|e| bad("creating a file", e))?;
            f.write_all(&[0u8; 4096])
                .map_err(|e| bad("writing a file", e))?;
            f.sync_all().map_err(|e| bad("syncing a file", e))
        })();
        let _ = std::fs::remove_file(&probe);
        r
    }

    /// The period (s).
    pub fn period(&self) -> f64 {
        1.0 / self.control.rate_hz
    }

    /// The shortest gap before a chunk-triggered cycle (s): `control.min_trigger_gap_s`, or
    /// a quarter of the period.
    pub fn trigger_gap(&self) -> f64 {
        self.control
            .min_trigger_gap_s
            .unwrap_or(self.period() / 4.0)
    }
}

/// The defaults as TOML, every table and key preceded by its description as a comment (the
/// doc comments of the config types, through their JSON schema): what `cofreed
/// default-config` prints. Parses back to [`DaemonConfig::default`].
pub fn commented_defaults() -> Result<String, String> {
    let text = toml::to_string(&DaemonConfig::default()).map_err(|e| e.to_string())?;
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    let schema = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<DaemonConfig>()
        .to_value();
    let mut unset = Vec::new();
    annotate(doc.as_table_mut(), Some(&schema), "", &mut unset);
    let mut body = doc.to_string();
    // keys without a default value (optional paths and the like), as comments under their
    // table's header
    for (header, lines) in unset {
        let at = body
            .find(&format!("\n{header}\n"))
            .map(|i| i + header.len() + 2)
            .or_else(|| {
                body.starts_with(&format!("{header}\n"))
                    .then(|| header.len() + 1)
            });
        if let Some(i) = at {
            body.insert_str(i, &lines);
        }
    }
    let mut out = String::from(
        "# cofreed configuration: every key with its default (`cofreed default-config`).\n\
         # Keys left out take these values; unknown keys are errors. Relative paths are taken\n\
         # from the file's directory. README.md, \"cofreed configuration\", has the same in tables.\n",
    );
    out.push_str(body.trim_start());
    Ok(out)
}

/// The object schema inside `schema` (itself, or the non-null branch of an `Option`).
fn object_schema(schema: Option<&serde_json::Value>) -> Option<&serde_json::Value> {
    let s = schema?;
    if s.get("properties").is_some() {
        return Some(s);
    }
    ["anyOf", "oneOf", "allOf"]
        .iter()
        .filter_map(|k| s.get(*k).and_then(serde_json::Value::as_array))
        .flatten()
        .find_map(|b| object_schema(Some(b)))
}

/// `text` as `#` comment lines of at most 92 characters.
fn comment(text: &str) -> String {
    let mut out = String::new();
    for para in text.split("\n\n") {
        let mut line = String::from("#");
        for word in para.split_whitespace() {
            if line.len() + 1 + word.len() > 92 && line.len() > 1 {
                out.push_str(&line);
                out.push('\n');
                line = String::from("#");
            }
            line.push(' ');
            line.push_str(word);
        }
        out.push_str(&line);
        out.push('\n');
    }
    out
}

/// Puts the description of every key of `table` (at `path`) before it, and collects the
/// keys the table leaves out (no default value) as commented lines for its header.
fn annotate(
    table: &mut toml_edit::Table,
    schema: Option<&serde_json::Value>,
    path: &str,
    unset: &mut Vec<(String, String)>,
) {
    let schema = object_schema(schema);
    let props = schema.and_then(|s| s.get("properties"));
    if let (Some(props), false) = (
        props.and_then(serde_json::Value::as_object),
        path.is_empty(),
    ) {
        let mut lines = String::new();
        for (k, sub) in props {
            if table.contains_key(k) || object_schema(Some(sub)).is_some() {
                continue;
            }
            let d = sub
                .get("description")
                .and_then(serde_json::Value::as_str)
                .unwrap_or("");
            lines.push_str(&comment(&format!("{k} (unset by default): {d}")));
        }
        if !lines.is_empty() {
            unset.push((format!("[{path}]"), lines));
        }
    }
    let join = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    for (mut key, item) in table.iter_mut() {
        let sub = props.and_then(|p| p.get(key.get()));
        let desc = sub
            .and_then(|s| s.get("description"))
            .and_then(serde_json::Value::as_str)
            .map(comment);
        match item {
            toml_edit::Item::Table(t) => {
                if let Some(d) = &desc {
                    t.decor_mut().set_prefix(format!("\n{d}"));
                }
                annotate(t, sub, &join(key.get()), unset);
            }
            toml_edit::Item::ArrayOfTables(a) => {
                let items = sub.and_then(|s| s.get("items"));
                for (i, t) in a.iter_mut().enumerate() {
                    if i == 0
                        && let Some(d) = &desc
                    {
                        t.decor_mut().set_prefix(format!("\n{d}"));
                    }
                    annotate(t, items, &join(key.get()), &mut Vec::new());
                }
            }
            _ => {
                if let Some(d) = &desc {
                    key.leaf_decor_mut().set_prefix(d.as_str());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
        let cfg = DaemonConfig::parse(text, Path::new("test.toml"))?;
        cfg.validate(Path::new("test.toml"))?;
        Ok(cfg)
    }

    const GEOMETRIC: &str = "[estimator]\nkind = \"geometric\"\n";

    #[test]
    fn defaults_parse_and_validate() {
        let cfg = parse(GEOMETRIC).unwrap();
        assert_eq!(cfg.control.rate_hz, 30.0);
        assert_eq!(cfg.arms.left.backend, Backend::Sim);
        assert!((cfg.period() - 1.0 / 30.0).abs() < 1e-12);
        assert!((cfg.trigger_gap() - 0.25 / 30.0).abs() < 1e-12);
        assert_eq!(cfg.ipc.max_seq_jump, 65536);
        let cfg = parse(&format!("{GEOMETRIC}[control]\nmin_trigger_gap_s = 0.02\n")).unwrap();
        assert_eq!(cfg.trigger_gap(), 0.02);
    }

    #[test]
    fn a_partial_trajectory_table_keeps_the_pipeline_defaults() {
        // an integer where a float is expected, and a nested table setting one key
        let text = format!(
            "{GEOMETRIC}[pipeline.trajectory]\nlag_position = 0\n\
             [pipeline.trajectory.ik]\nmax_iterations = 40\n"
        );
        let t = parse(&text).unwrap().pipeline.trajectory;
        let d = cofree_core::pipeline::pipeline_trajectory();
        assert_eq!(t.lag_position, 0.0);
        assert_eq!(t.lag_rotation, d.lag_rotation);
        assert_eq!(t.ik.max_iterations, 40);
        assert_eq!(t.ik.damping, d.ik.damping);
        let e = parse(&format!("{GEOMETRIC}[pipeline.trajectory.ik]\ndamp = 1\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("damp"), "{e}");
    }

    #[test]
    fn trigger_gap_and_future_tolerance_are_bounded() {
        for v in ["0", "-1", "0.04", "nan"] {
            let e = parse(&format!("{GEOMETRIC}[control]\nmin_trigger_gap_s = {v}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("control.min_trigger_gap_s"), "{v}: {e}");
        }
        for v in ["-0.001", "0.02", "nan", "inf"] {
            let e = parse(&format!("{GEOMETRIC}[control]\nspin_s = {v}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("control.spin_s"), "{v}: {e}");
        }
        for v in ["0", "0.0005", "0.016"] {
            parse(&format!("{GEOMETRIC}[control]\nspin_s = {v}\n")).unwrap();
        }
        let e = parse(&format!("{GEOMETRIC}[ipc]\nfuture_tolerance_s = 100.0\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("future_tolerance_s"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = parse(&format!("{GEOMETRIC}[control]\nrate = 30\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("rate"), "{e}");
        let e = parse(&format!("{GEOMETRIC}[control]\nrate_hz = 0.1\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("control.rate_hz"), "{e}");
        let e = parse(&format!("{GEOMETRIC}[control]\nrate_hz = 50\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("pipeline.dt"), "{e}");
        let e = parse(&format!(
            "{GEOMETRIC}[pipeline.gate.default]\ntau_up = 0.2\ntau_down = 0.5\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("pipeline.gate") && e.contains("tau_down"), "{e}");
        // the rest of the control step's values are checked too
        for (toml, key) in [
            ("[pipeline]\ncandidates = 0\n", "candidates"),
            ("[pipeline.limits]\nmax_step = -1.0\n", "limits.max_step"),
            ("[pipeline]\nd_hard = -0.001\n", "d_hard"),
        ] {
            let e = parse(&format!("{GEOMETRIC}{toml}"))
                .err()
                .map(|e| e.to_string())
                .unwrap_or_else(|| "accepted".into());
            assert!(e.contains(key), "{toml}: {e}");
        }
        let e = parse("[estimator]\nmodel = \"/nonexistent.onnx\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("estimator.model"), "{e}");
        let e = parse(&format!("{GEOMETRIC}[arms.left]\nbackend = \"sim\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("arms.right.backend"), "{e}");
        let e = parse(&format!(
            "{GEOMETRIC}[arms.right]\nbackend = \"socketcan\"\ninterface = \"can1\"\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("arms.left.backend"), "{e}");
        let e = parse(&format!("{GEOMETRIC}[arms.left]\nbackend = \"can\"\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("backend"), "{e}");
        let e = parse(&format!(
            "{GEOMETRIC}[arms.left]\nbackend = \"socketcan\"\ninterface = \"can0\"\n[arms.right]\nbackend = \"socketcan\"\ninterface = \"can0\"\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(e.contains("arms.right.interface"), "{e}");
    }

    /// The accepted `log.zstd_level` range is the documented one: 0 (zstd's default) and
    /// 1..=19; 20 and above are refused with the key named.
    #[test]
    fn zstd_level_range_is_the_documented_one() {
        for ok in [0, 1, 3, 19] {
            let cfg = parse(&format!("{GEOMETRIC}[log]\nzstd_level = {ok}\n")).unwrap();
            assert_eq!(cfg.log.zstd_level, ok);
        }
        for bad in [20, 22, 23, 1000] {
            let e = parse(&format!("{GEOMETRIC}[log]\nzstd_level = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("log") && e.contains("zstd_level") && e.contains("0..=19"),
                "{bad}: {e}"
            );
        }
        // the doc comment states the same range
        let doc = include_str!("logging/mod.rs");
        assert!(doc.contains("zstd level of the chunks (1..=19; 0: zstd's default, 3"));
        assert_eq!(crate::logging::MAX_ZSTD_LEVEL, 19);
    }

    /// `check_log_dir` creates a missing directory, leaves nothing behind, and names
    /// `log.dir` when the directory cannot be created or written.
    #[test]
    fn log_dir_must_be_writable() {
        let base = std::env::temp_dir().join(format!("cofree-cfg-logdir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let mut cfg = parse(GEOMETRIC).unwrap();
        cfg.log.dir = base.join("new/logs");
        cfg.check_log_dir(Path::new("c.toml")).unwrap();
        assert!(cfg.log.dir.is_dir());
        assert_eq!(
            std::fs::read_dir(&cfg.log.dir).unwrap().count(),
            0,
            "the probe file was left behind"
        );
        // a directory below a regular file can never be created
        let file = base.join("a-file");
        std::fs::write(&file, b"x").unwrap();
        cfg.log.dir = file.join("logs");
        let e = cfg
            .check_log_dir(Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`log.dir`") && e.contains("not writable") && e.contains("c.toml"),
            "{e}"
        );
        // /proc refuses new files even to root
        cfg.log.dir = PathBuf::from("/proc/self");
        let e = cfg
            .check_log_dir(Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`log.dir`") && e.contains("not writable"), "{e}");
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn relative_paths_are_taken_from_the_file() {
        let dir = std::env::temp_dir().join(format!("cofree-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.toml");
        std::fs::write(&p, format!("{GEOMETRIC}[log]\ndir = \"logs\"\n")).unwrap();
        let cfg = DaemonConfig::load(&p).unwrap();
        assert_eq!(cfg.log.dir, dir.join("logs"));
    }

    #[test]
    fn default_config_is_commented_and_reads_back_as_the_defaults() {
        let text = commented_defaults().unwrap();
        let back: DaemonConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, DaemonConfig::default());
        // every key and table header has its description on the line before it
        let lines: Vec<&str> = text.lines().collect();
        let mut keys = 0;
        for (i, l) in lines.iter().enumerate() {
            let is_key = !l.is_empty() && !l.starts_with('#') && !l.starts_with(' ');
            let is_continuation = l.starts_with(']') || l.starts_with('"');
            if is_key && !is_continuation {
                keys += 1;
                let prev = lines[i - 1];
                let repeated = l.starts_with("[[") && lines[..i].contains(l);
                assert!(prev.starts_with('#') || repeated, "no comment before `{l}`");
            }
        }
        assert!(keys > 100, "{keys}");
        assert!(text.contains("# urdf (unset by default): URDF of the dual-arm model"));
    }
}
