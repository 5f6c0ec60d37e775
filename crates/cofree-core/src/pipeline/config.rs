//! Configuration of the control step, with the paper's defaults and the ablation switches.

use serde::{Deserialize, Serialize};

use crate::clearance::LabelConfig;
use crate::gate::GateConfig;
use crate::kinematics::{IkConfig, TrajectoryConfig};
use crate::recovery::RecoveryConfig;
use crate::risk::GeometricRisk;

/// The paper's ablation variants (Table 2) as presets of [`Switches`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// No gating: the nominal chunk is executed (output limits still apply).
    Vanilla,
    /// Gate only: blocked steps hold position.
    GateOnly,
    /// Gate + recovery.
    GateRecovery,
    /// Gate + recovery + test-time refinement, auxiliary heads off.
    GateRecoveryRefinement,
    /// Everything but hysteresis.
    FullNoHysteresis,
    /// Everything.
    Full,
}

impl Variant {
    /// All variants, in the paper's order.
    pub const ALL: [Variant; 6] = [
        Variant::Vanilla,
        Variant::GateOnly,
        Variant::GateRecovery,
        Variant::GateRecoveryRefinement,
        Variant::FullNoHysteresis,
        Variant::Full,
    ];

    /// The switches of this variant.
    pub fn switches(self) -> Switches {
        let all = Switches {
            gate: true,
            recovery: true,
            refinement: true,
            aux_heads: true,
            hysteresis: true,
        };
        match self {
            Variant::Vanilla => Switches {
                gate: false,
                recovery: false,
                refinement: false,
                aux_heads: false,
                hysteresis: true,
            },
            Variant::GateOnly => Switches {
                recovery: false,
                refinement: false,
                aux_heads: false,
                ..all
            },
            Variant::GateRecovery => Switches {
                refinement: false,
                aux_heads: false,
                ..all
            },
            Variant::GateRecoveryRefinement => Switches {
                aux_heads: false,
                ..all
            },
            Variant::FullNoHysteresis => Switches {
                hysteresis: false,
                ..all
            },
            Variant::Full => all,
        }
    }
}

/// Which stages run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Switches {
    /// Gate risky chunks (off: execute the nominal chunk).
    pub gate: bool,
    /// Recovery motion when blocked (off: hold).
    pub recovery: bool,
    /// Test-time refinement of the chosen chunk.
    pub refinement: bool,
    /// Use the estimator's d_min / TTC heads (recovery urgency and refinement objective).
    pub aux_heads: bool,
    /// Hysteresis between tau_up and tau_down.
    pub hysteresis: bool,
}

impl Default for Switches {
    fn default() -> Self {
        Variant::Full.switches()
    }
}

/// Jitter of candidate chunks: bounded, smooth, seeded by (seed, chunk sequence, index).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct JitterConfig {
    /// Largest tool translation offset added per step (m), Cartesian chunks.
    pub position: f64,
    /// Largest rotation-vector offset per step (rad), Cartesian chunks.
    pub rotation: f64,
    /// Largest joint offset (rad), absolute-joint chunks (grows linearly over the horizon).
    pub joint: f64,
    /// Seed of the jitter generator.
    pub seed: u64,
}

impl Default for JitterConfig {
    fn default() -> Self {
        Self {
            position: 0.002,
            rotation: 0.01,
            joint: 0.05,
            seed: 0x00C0_FFEE,
        }
    }
}

/// Test-time refinement: `min alpha |A' - A|^2 + beta E(s, A')` under the control limits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct RefinementConfig {
    /// Weight of the deviation from the proposal (per m^2 of step offset).
    pub alpha: f64,
    /// Weight of the predicted risk.
    pub beta: f64,
    /// Largest offset per step it may add (m): the longest step of the line search.
    pub max_offset: f64,
}

impl Default for RefinementConfig {
    fn default() -> Self {
        Self {
            alpha: 1.0e3,
            beta: 1.0,
            max_offset: 0.004,
        }
    }
}

/// The sliding join of two held objects declared joined (`StepInput::joined`): a cap on its
/// pen, the two grasps of one tool in mid hand-over. While it holds, the two objects may
/// slide along their common axis and spin about it, nothing else: every candidate (and the
/// recovery's target) is projected onto that motion before it is checked, so that a
/// policy's relative drift across the axis (which jams a cap sideways on its pen while the
/// pair's contact is allowed and therefore unchecked) never reaches the arms. The join holds
/// while both grippers hold: from the waypoint where either jaw opens by more than
/// `CLOSING_M` past its opening when the join was made, a candidate is not bound, and a
/// measured opening ends the join.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct JoinConfig {
    /// Enforce the join (off: joined objects move as the chunk says).
    pub enabled: bool,
    /// Two declared objects make a join only when both lie along an axis (cylinders,
    /// capsules) within this angle of each other (rad) and the second's centre lies within
    /// the sum of their radii of the first's axis.
    pub max_axis_angle: f64,
    /// A projected candidate still more than this far (m) across the axis from where the
    /// join was made is infeasible (the first-order projection could not hold it: a joint
    /// limit, a singular wrist).
    pub lateral: f64,
    /// The same for the tilt of the two axes (rad).
    pub tilt: f64,
    /// A measured configuration further than this across the axis (m) ends the join (the
    /// two are no longer one thing, and binding them would drag the arms after each other).
    pub reach_lateral: f64,
    /// The same for the tilt (rad).
    pub reach_tilt: f64,
}

impl Default for JoinConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_axis_angle: 0.26,
            lateral: 0.002,
            tilt: 0.05,
            reach_lateral: 0.01,
            reach_tilt: 0.2,
        }
    }
}

/// Limits applied to every outgoing command.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct OutputLimits {
    /// Fraction of each joint's velocity limit usable per cycle (0..1].
    pub velocity_scale: f64,
    /// Joint acceleration limit (rad/s^2 or m/s^2).
    pub max_acceleration: f64,
    /// Largest joint change per cycle (rad), on top of the velocity limit.
    pub max_step: f64,
    /// A command never leads the measured position by more than this (rad).
    pub tracking_window: f64,
}

impl Default for OutputLimits {
    fn default() -> Self {
        Self {
            velocity_scale: 1.0,
            max_acceleration: 8.0,
            max_step: 0.1,
            tracking_window: 0.15,
        }
    }
}

/// Everything the control step needs to know, with the paper's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Candidates per cycle N (nominal + beams + jitter).
    pub candidates: usize,
    /// Horizon H of the evaluated chunks (steps).
    pub horizon: usize,
    /// Control period (s); 1/30 at 30 Hz.
    pub dt: f64,
    /// A chunk older than this (s) is stale: hold.
    pub stale_after: f64,
    /// Geometric floor (m): a chosen chunk whose clearance falls below it is blocked
    /// whatever the learned risk says.
    pub d_hard: f64,
    /// Inflation margin of every body (m).
    pub margin: f64,
    /// A beam or jitter variant is chosen over the nominal chunk only if its risk is lower
    /// by more than this fraction of the task's `tau_up`, so that a safe nominal motion is
    /// not traded for a variant that merely moves less. Relative to the threshold, so that it
    /// never exceeds what separates executing from blocking (0.06 is 0.05 at the default
    /// `tau_up` 0.85, and 0.003 at a tight 0.05).
    pub nominal_preference: f64,
    /// Risk weight kappa of the policy-side data weights `exp(-kappa E)`.
    pub kappa: f64,
    /// Seed each beam's IK with the joint trajectory the previous evaluation solved for the
    /// same times (Cartesian chunks), instead of from the step before: the rows a cycle plans
    /// are mostly the ones the last cycle planned (the same chunk one step on, or a new chunk
    /// that replans the same motion), so each step's IK starts next to its solution and one
    /// iteration from there usually suffices. Bounds and feasibility are the same (see
    /// `Robot::chunk_to_trajectory_seeded`); the solutions differ within the IK tolerance.
    /// Off by default: near a wrist singularity the seed carries the last cycle's wound-up
    /// wrist (joints 4 and 6 spun apart) into the next solve, where a solve from the step
    /// before lets the damping unwind it; in the closed-loop benchmark that turned completed
    /// cup nestings into timeouts and cost SR (+0.077 -> +0.061 over vanilla).
    pub ik_warm_start: bool,
    /// Stage switches (the ablation variants).
    pub switches: Switches,
    /// Gate thresholds.
    pub gate: GateConfig,
    /// Recovery QP / CBF.
    pub recovery: RecoveryConfig,
    /// Test-time refinement.
    pub refinement: RefinementConfig,
    /// Candidate jitter.
    pub jitter: JitterConfig,
    /// Output limits.
    pub limits: OutputLimits,
    /// Chunk -> trajectory (IK tolerances, velocity limits). A section that sets some of its
    /// keys keeps the pipeline's defaults for the others (its damping and lag tolerances
    /// differ from the solver's own defaults).
    #[serde(deserialize_with = "trajectory_over_pipeline_defaults")]
    pub trajectory: TrajectoryConfig,
    /// Swept-motion check of the chosen candidate.
    pub label: LabelConfig,
    /// Parameters of the geometric risk map.
    pub geometric_risk: GeometricRisk,
    /// The sliding join of two objects declared joined.
    pub join: JoinConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            candidates: 16,
            horizon: 16,
            dt: 1.0 / 30.0,
            stale_after: 0.2,
            d_hard: 0.005,
            margin: 0.0,
            nominal_preference: 0.06,
            ik_warm_start: false,
            kappa: 2.0,
            switches: Switches::default(),
            gate: GateConfig::default(),
            recovery: RecoveryConfig::default(),
            refinement: RefinementConfig::default(),
            jitter: JitterConfig::default(),
            limits: OutputLimits::default(),
            trajectory: pipeline_trajectory(),
            label: LabelConfig::default(),
            geometric_risk: GeometricRisk::default(),
            join: JoinConfig::default(),
        }
    }
}

/// The pipeline's chunk -> trajectory settings.
///
/// The commanded joint trajectory is what the geometry checks, and every waypoint of it
/// respects the joint position and velocity limits (the IK solves within them), so tracking
/// lag is not a block by itself. Lag tolerance 15 cm / 0.5 rad: the closed-loop tasks lag
/// by up to 8 cm where a chunk asks for more than the joint speed limits give (the tilt of
/// a pour), which the next chunks, replanned from the measured pose, take up; at 5 cm the
/// gate vetoed those chunks as infeasible and stalled pours a vanilla run completes. A
/// chunk whose targets leave the reachable workspace still exceeds it within its horizon.
/// Damping 0.03 (against the solver's 0.01): near the wrist singularity (joint 5 near 0) a
/// lightly damped solve answers a turn the wrist cannot make by spinning joints 4 and 6
/// apart at the velocity limit, cycle after cycle, until joint 4 sits at its stop and the
/// arm cannot follow the policy any more (a stalled task in the closed-loop benchmark, with
/// or without the gate); 0.03 leaves that part of the turn as lag, which the next chunks
/// take up.
pub fn pipeline_trajectory() -> TrajectoryConfig {
    TrajectoryConfig {
        lag_position: 0.15,
        lag_rotation: 0.5,
        ik: IkConfig {
            damping: 0.03,
            ..IkConfig::default()
        },
        ..TrajectoryConfig::default()
    }
}

/// A `trajectory` section: the keys it sets over [`pipeline_trajectory`] (serde's own
/// default would fill the others from [`TrajectoryConfig::default`], the solver's, and a
/// section that only changes one tolerance would silently change the damping too).
fn trajectory_over_pipeline_defaults<'de, D>(d: D) -> Result<TrajectoryConfig, D::Error>
where
    D: serde::Deserializer<'de>,
{
    over_defaults(d, pipeline_trajectory())
}

/// Deserializes a section as the keys it sets over `base`, nested sections key by key: what
/// a section whose defaults differ from its type's own `Default` needs. The section is read
/// into a `serde_json::Value` (any format: TOML, JSON), laid over `base` serialized the same
/// way, and the result deserialized as `T`, so that `T`'s own checks (unknown keys refused,
/// types) apply to it as to any section. f64 values round-trip exactly (`float_roundtrip`).
fn over_defaults<'de, D, T>(d: D, base: T) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Serialize + serde::de::DeserializeOwned,
{
    use serde::de::Error;
    let given = serde_json::Value::deserialize(d)?;
    let mut merged = serde_json::to_value(base).map_err(D::Error::custom)?;
    lay_over(&mut merged, given);
    T::deserialize(merged).map_err(D::Error::custom)
}

/// Lays `given` over `base`: objects key by key, anything else replaced.
fn lay_over(base: &mut serde_json::Value, given: serde_json::Value) {
    match (base, given) {
        (serde_json::Value::Object(b), serde_json::Value::Object(g)) => {
            for (k, v) in g {
                match b.get_mut(&k) {
                    Some(slot) => lay_over(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, g) => *slot = g,
    }
}

impl PipelineConfig {
    /// The defaults with one ablation variant's switches.
    pub fn variant(v: Variant) -> Self {
        Self {
            switches: v.switches(),
            ..Self::default()
        }
    }

    /// Checks every value; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be finite and > 0, got {v}"))
            }
        };
        if self.candidates == 0 || self.candidates > 256 {
            return Err(format!(
                "candidates must be in 1..=256, got {}",
                self.candidates
            ));
        }
        if self.horizon == 0 || self.horizon > 32 {
            return Err(format!("horizon must be in 1..=32, got {}", self.horizon));
        }
        pos("dt", self.dt)?;
        pos("stale_after", self.stale_after)?;
        if !(self.d_hard.is_finite() && self.d_hard >= 0.0) {
            return Err(format!("d_hard must be >= 0, got {}", self.d_hard));
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return Err(format!("margin must be >= 0, got {}", self.margin));
        }
        if !(self.nominal_preference.is_finite() && (0.0..=1.0).contains(&self.nominal_preference))
        {
            return Err(format!(
                "nominal_preference must be in [0, 1], got {}",
                self.nominal_preference
            ));
        }
        self.gate.validate()?;
        pos("recovery.gamma", self.recovery.gamma)?;
        pos("recovery.max_acceleration", self.recovery.max_acceleration)?;
        pos("limits.max_acceleration", self.limits.max_acceleration)?;
        pos("limits.max_step", self.limits.max_step)?;
        pos("limits.tracking_window", self.limits.tracking_window)?;
        if !(self.limits.velocity_scale > 0.0 && self.limits.velocity_scale <= 1.0) {
            return Err(format!(
                "limits.velocity_scale must be in (0, 1], got {}",
                self.limits.velocity_scale
            ));
        }
        for (name, v) in [
            ("trajectory.lag_position", self.trajectory.lag_position),
            ("trajectory.lag_rotation", self.trajectory.lag_rotation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        pos("trajectory.ik.damping", self.trajectory.ik.damping)?;
        pos("label.sweep_resolution", self.label.sweep_resolution)?;
        pos("geometric_risk.d_scale", self.geometric_risk.d_scale)?;
        pos("join.max_axis_angle", self.join.max_axis_angle)?;
        pos("join.lateral", self.join.lateral)?;
        pos("join.tilt", self.join.tilt)?;
        pos("join.reach_lateral", self.join.reach_lateral)?;
        pos("join.reach_tilt", self.join.reach_tilt)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_trajectory_section_keeps_the_pipeline_defaults() {
        let c: PipelineConfig =
            serde_json::from_str(r#"{"trajectory": {"lag_rotation": 0.7}}"#).unwrap();
        let want = TrajectoryConfig {
            lag_rotation: 0.7,
            ..pipeline_trajectory()
        };
        assert_eq!(c.trajectory, want);
        // not the solver's defaults (damping 0.01, no lag)
        assert_ne!(c.trajectory.ik, IkConfig::default());
        let c: PipelineConfig =
            serde_json::from_str(r#"{"trajectory": {"ik": {"damping": 0.05}}}"#).unwrap();
        assert_eq!(c.trajectory.ik.damping, 0.05);
        assert_eq!(
            c.trajectory.ik.max_iterations,
            IkConfig::default().max_iterations
        );
        assert_eq!(
            c.trajectory.lag_position,
            pipeline_trajectory().lag_position
        );
        // no section, an empty one and the default's own serialization all give the default
        let d = PipelineConfig::default();
        for text in [
            "{}".to_string(),
            r#"{"trajectory": {}}"#.to_string(),
            serde_json::to_string(&d).unwrap(),
        ] {
            let c: PipelineConfig = serde_json::from_str(&text).unwrap();
            assert_eq!(c, d, "{text}");
        }
    }

    #[test]
    fn a_trajectory_section_rejects_unknown_keys_and_bad_values() {
        let e = serde_json::from_str::<PipelineConfig>(r#"{"trajectory": {"lag": 0.1}}"#);
        assert!(e.unwrap_err().to_string().contains("unknown field `lag`"));
        let e = serde_json::from_str::<PipelineConfig>(r#"{"trajectory": {"ik": {"damp": 1}}}"#);
        assert!(e.unwrap_err().to_string().contains("unknown field `damp`"));
        let c: PipelineConfig =
            serde_json::from_str(r#"{"trajectory": {"lag_position": -0.1}}"#).unwrap();
        assert!(
            c.validate()
                .unwrap_err()
                .contains("trajectory.lag_position")
        );
    }
}
