//! Action chunks -> joint trajectories.
//!
//! A chunk is `H` rows. In [`ChunkMode::Joint`] a row is an absolute joint target (the joint
//! vector, as ALOHA/ACT/RDT policies emit). In [`ChunkMode::Cartesian`] a row holds, per arm
//! (left first), a translation increment (m, world frame), a rotation-vector increment (rad,
//! world frame) and the arm's gripper joint targets; increments are applied to the previous
//! step's target pose (the first to the current end-effector pose), so IK error does not
//! accumulate: `p_k = p_{k-1} + dp_k`, `R_k = exp(w_k) R_{k-1}`.
//!
//! Limits: arm joints must stay within their position limits and move at most
//! `velocity * dt` per step, else the chunk is infeasible (the first failing step is
//! reported). Gripper targets are clamped to their limits and rate-limited (the gripper
//! firmware moves at its own speed), never a reason for infeasibility.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::ik::{IkConfig, IkScratch};
use crate::error::{CoreError, Result, check_finite};
use crate::robot::{Arm, Robot};

/// How a chunk's rows are to be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ChunkMode {
    /// Per arm: translation increment (3, m), rotation-vector increment (3, rad), gripper targets.
    Cartesian,
    /// Absolute joint targets in joint-vector order.
    Joint,
}

impl ChunkMode {
    /// Parses `"cartesian"` / `"joint"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "cartesian" => Ok(Self::Cartesian),
            "joint" => Ok(Self::Joint),
            other => Err(CoreError::InvalidArgument {
                what: "mode",
                message: format!("unknown chunk mode `{other}` (expected `joint` or `cartesian`)"),
            }),
        }
    }
}

/// Why a chunk is infeasible.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Infeasibility {
    /// A joint target lies outside the position limits.
    PositionLimit {
        /// Step index (0-based).
        step: usize,
        /// Degree of freedom.
        dof: usize,
        /// The target (rad or m).
        value: f64,
    },
    /// A joint would move faster than its velocity limit.
    VelocityLimit {
        /// Step index.
        step: usize,
        /// Degree of freedom.
        dof: usize,
        /// The required speed (rad/s or m/s).
        speed: f64,
    },
    /// IK found no solution within tolerance under the limits.
    NoIkSolution {
        /// Step index.
        step: usize,
        /// The arm.
        arm: Arm,
        /// Remaining position error (m).
        position_error: f64,
        /// Remaining orientation error (rad).
        rotation_error: f64,
    },
    /// The two objects of a sliding join would leave their common axis (see
    /// `PipelineConfig::join`).
    JoinViolated {
        /// Step index.
        step: usize,
        /// Distance across the axis from where the join was made (m).
        lateral: f64,
        /// Tilt of the two axes (rad).
        tilt: f64,
    },
}

impl Infeasibility {
    /// The step at which the chunk became infeasible.
    pub fn step(&self) -> usize {
        match *self {
            Self::PositionLimit { step, .. }
            | Self::VelocityLimit { step, .. }
            | Self::NoIkSolution { step, .. }
            | Self::JoinViolated { step, .. } => step,
        }
    }
}

/// Settings of the chunk -> trajectory conversion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// IK settings (tolerances decide feasibility).
    pub ik: IkConfig,
    /// Enforce the joint velocity limits (`velocity * dt` per step).
    pub enforce_velocity: bool,
    /// Cartesian mode: a step whose IK (within the joint and velocity limits) misses its
    /// target by at most this much (m) is still feasible: the joint trajectory lags the
    /// chunk's poses and catches up later (the targets accumulate the increments, not the IK
    /// results). 0: every step must reach the IK tolerances. Near a wrist singularity the
    /// velocity limits make a few millimetres of lag unavoidable; the geometry is checked on
    /// the joint trajectory that is actually commanded either way.
    pub lag_position: f64,
    /// The same for the orientation (rad).
    pub lag_rotation: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            ik: IkConfig::default(),
            enforce_velocity: true,
            lag_position: 0.0,
            lag_rotation: 0.0,
        }
    }
}

/// A joint trajectory of `steps` waypoints (the start configuration excluded).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Waypoints, row-major `steps x dof`.
    pub q: Vec<f64>,
    /// Number of waypoints.
    pub steps: usize,
    /// The first reason the chunk is infeasible (None: feasible).
    pub infeasible: Option<Infeasibility>,
    /// Largest IK position error over the steps (m; 0 in joint mode).
    pub max_position_error: f64,
    /// Largest IK orientation error over the steps (rad; 0 in joint mode).
    pub max_rotation_error: f64,
    /// IK iterations over all steps and both arms (0 in joint mode): what the solve cost.
    #[serde(default)]
    pub ik_iterations: usize,
}

impl Trajectory {
    /// True when every step is limit-feasible.
    pub fn feasible(&self) -> bool {
        self.infeasible.is_none()
    }

    /// Waypoint `k`.
    pub fn step(&self, k: usize) -> &[f64] {
        let dof = self.q.len() / self.steps.max(1);
        &self.q[k * dof..(k + 1) * dof]
    }
}

impl Robot {
    /// Width of one chunk row in `mode`: the dof in joint mode; per arm 6 + its gripper
    /// joints in Cartesian mode (14 for the dual PiPER in both modes).
    pub fn chunk_width(&self, mode: ChunkMode) -> usize {
        match mode {
            ChunkMode::Joint => self.dof(),
            ChunkMode::Cartesian => Arm::BOTH
                .iter()
                .map(|&a| 6 + self.arm(a).gripper_dofs.len())
                .sum(),
        }
    }

    /// Converts a chunk of `chunk.len() / width` rows into a joint trajectory from `q0`.
    #[allow(clippy::too_many_arguments)] // the conversion's inputs, each documented above
    pub fn chunk_to_trajectory(
        &self,
        q0: &[f64],
        chunk: &[f64],
        mode: ChunkMode,
        dt: f64,
        cfg: &TrajectoryConfig,
        out: &mut Trajectory,
        scratch: &mut IkScratch,
    ) -> Result<()> {
        self.chunk_to_trajectory_seeded(q0, chunk, mode, dt, cfg, &[], out, scratch)
    }

    /// [`chunk_to_trajectory`](Self::chunk_to_trajectory) with IK seeds: in Cartesian mode
    /// the IK of step `k` starts from row `k` of `seed` (row-major, `dof` wide; e.g. the
    /// solution an earlier cycle found for the same chunk rows) instead of from step `k - 1`'s
    /// solution, while `k` is within `seed`, and takes at least one iteration from it. The
    /// bounds are the same either way (the position limits and the velocity window around
    /// step `k - 1`; a seed outside them is clamped into them first), so a seed changes how
    /// many iterations a step takes, and the solution within the IK tolerance, not what is
    /// feasible. Joint mode ignores it.
    #[allow(clippy::too_many_arguments)] // the conversion's inputs, each documented above
    pub fn chunk_to_trajectory_seeded(
        &self,
        q0: &[f64],
        chunk: &[f64],
        mode: ChunkMode,
        dt: f64,
        cfg: &TrajectoryConfig,
        seed: &[f64],
        out: &mut Trajectory,
        scratch: &mut IkScratch,
    ) -> Result<()> {
        let dof = self.dof();
        check_finite("q0", q0, dof)?;
        let width = self.chunk_width(mode);
        if chunk.is_empty() || !chunk.len().is_multiple_of(width) {
            return Err(CoreError::Shape {
                what: "chunk",
                expected: width * (chunk.len() / width).max(1),
                got: chunk.len(),
            });
        }
        check_finite("chunk", chunk, chunk.len())?;
        check_finite("seed", seed, seed.len())?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(CoreError::InvalidArgument {
                what: "dt",
                message: format!("time step must be finite and > 0, got {dt}"),
            });
        }
        let steps = chunk.len() / width;
        out.q.resize(steps * dof, 0.0);
        out.steps = steps;
        out.infeasible = None;
        out.max_position_error = 0.0;
        out.max_rotation_error = 0.0;
        out.ik_iterations = 0;

        let mut targets: [Isometry3<f64>; 2] = [Isometry3::identity(); 2];
        if mode == ChunkMode::Cartesian {
            targets = self.ee_poses(q0);
        }
        let mut lo = [0.0f64; crate::robot::MAX_ARM_JOINTS];
        let mut hi = [0.0f64; crate::robot::MAX_ARM_JOINTS];
        for k in 0..steps {
            let row = &chunk[k * width..(k + 1) * width];
            let (prev_rows, cur_rows) = out.q.split_at_mut(k * dof);
            let prev: &[f64] = if k == 0 {
                q0
            } else {
                &prev_rows[(k - 1) * dof..]
            };
            let cur = &mut cur_rows[..dof];
            cur.copy_from_slice(prev);
            let mut col = 0;
            for arm in Arm::BOTH {
                let chain = self.arm(arm);
                match mode {
                    ChunkMode::Joint => {
                        for &d in &chain.joint_dofs {
                            let j = &self.joints[d];
                            let v = row[d];
                            if out.infeasible.is_none() {
                                if v < j.lower - 1e-9 || v > j.upper + 1e-9 {
                                    out.infeasible = Some(Infeasibility::PositionLimit {
                                        step: k,
                                        dof: d,
                                        value: v,
                                    });
                                } else if cfg.enforce_velocity
                                    && (v - prev[d]).abs() > j.velocity * dt * (1.0 + 1e-9) + 1e-12
                                {
                                    out.infeasible = Some(Infeasibility::VelocityLimit {
                                        step: k,
                                        dof: d,
                                        speed: (v - prev[d]).abs() / dt,
                                    });
                                }
                            }
                            cur[d] = v.clamp(j.lower, j.upper);
                        }
                        for &d in &chain.gripper_dofs {
                            cur[d] = self.gripper_target(d, row[d], prev[d], dt);
                        }
                    }
                    ChunkMode::Cartesian => {
                        let t = &mut targets[arm.index()];
                        let dp = Vector3::new(row[col], row[col + 1], row[col + 2]);
                        let dw = Vector3::new(row[col + 3], row[col + 4], row[col + 5]);
                        *t = Isometry3::from_parts(
                            Translation3::from(t.translation.vector + dp),
                            UnitQuaternion::from_scaled_axis(dw) * t.rotation,
                        );
                        for (j, &d) in chain.joint_dofs.iter().enumerate() {
                            let info = &self.joints[d];
                            let (mut l, mut h) = (info.lower, info.upper);
                            if cfg.enforce_velocity {
                                l = l.max(prev[d] - info.velocity * dt);
                                h = h.min(prev[d] + info.velocity * dt);
                            }
                            // A start outside the limits: allow moving back inside.
                            if l > h {
                                let m = prev[d].clamp(info.lower, info.upper);
                                l = m;
                                h = m;
                            }
                            lo[j] = l;
                            hi[j] = h;
                        }
                        let mut min_iterations = 0;
                        if let Some(row) = seed.get(k * dof..(k + 1) * dof) {
                            for &d in &chain.joint_dofs {
                                cur[d] = row[d];
                            }
                            min_iterations = 1;
                        }
                        let n = chain.joint_dofs.len();
                        let res = self.solve_ik_from(
                            arm,
                            t,
                            cur,
                            &lo[..n],
                            &hi[..n],
                            &cfg.ik,
                            min_iterations,
                            scratch,
                        );
                        out.ik_iterations += res.iterations;
                        out.max_position_error = out.max_position_error.max(res.position_error);
                        out.max_rotation_error = out.max_rotation_error.max(res.rotation_error);
                        let within_lag = res.position_error <= cfg.lag_position
                            && res.rotation_error <= cfg.lag_rotation;
                        if !res.converged && !within_lag && out.infeasible.is_none() {
                            out.infeasible = Some(Infeasibility::NoIkSolution {
                                step: k,
                                arm,
                                position_error: res.position_error,
                                rotation_error: res.rotation_error,
                            });
                        }
                        for (g, &d) in chain.gripper_dofs.iter().enumerate() {
                            cur[d] = self.gripper_target(d, row[col + 6 + g], prev[d], dt);
                        }
                        col += 6 + chain.gripper_dofs.len();
                    }
                }
            }
        }
        Ok(())
    }

    fn gripper_target(&self, d: usize, target: f64, prev: f64, dt: f64) -> f64 {
        let j = &self.joints[d];
        let step = j.velocity * dt;
        target
            .clamp(j.lower, j.upper)
            .clamp(prev - step, prev + step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (Robot, Vec<f64>) {
        let r = Robot::piper_dual().unwrap();
        let mut q0 = r.mid_configuration();
        q0[1] = 1.0;
        q0[2] = -1.2;
        q0[7] = 1.0;
        q0[8] = -1.2;
        (r, q0)
    }

    /// `chunk` from `q0` at 30 Hz with the default limits.
    fn solve(r: &Robot, q0: &[f64], chunk: &[f64], mode: ChunkMode) -> Trajectory {
        let mut out = Trajectory::default();
        let mut s = IkScratch::new(r);
        r.chunk_to_trajectory(
            q0,
            chunk,
            mode,
            1.0 / 30.0,
            &TrajectoryConfig::default(),
            &mut out,
            &mut s,
        )
        .unwrap();
        out
    }

    #[test]
    fn zero_increments_hold_the_pose() {
        let (r, q0) = setup();
        let chunk = vec![0.0; 16 * 14];
        let mut chunk = chunk;
        for k in 0..16 {
            chunk[k * 14 + 6] = q0[12];
            chunk[k * 14 + 13] = q0[13];
        }
        let out = solve(&r, &q0, &chunk, ChunkMode::Cartesian);
        assert!(out.feasible());
        for k in 0..16 {
            for (a, b) in out.step(k).iter().zip(&q0) {
                assert!((a - b).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn cartesian_line_is_tracked() {
        let (r, q0) = setup();
        let mut chunk = vec![0.0; 16 * 14];
        for k in 0..16 {
            chunk[k * 14] = 0.002; // left +x 2 mm per step
            chunk[k * 14 + 9] = -0.001; // right -z... (index 7 + 2)
            chunk[k * 14 + 6] = 0.02;
            chunk[k * 14 + 13] = 0.0;
        }
        let out = solve(&r, &q0, &chunk, ChunkMode::Cartesian);
        assert!(out.feasible(), "{:?}", out.infeasible);
        let start = r.ee_poses(&q0);
        let end = r.ee_poses(out.step(15));
        let d = end[0].translation.vector - start[0].translation.vector;
        assert!((d.x - 0.032).abs() < 1e-3 && d.y.abs() < 1e-3, "{d}");
        let d = end[1].translation.vector - start[1].translation.vector;
        assert!((d.z + 0.016).abs() < 1e-3, "{d}");
        // the gripper is rate limited: 1 m/s * 1/30 s per step
        assert!(out.step(0)[12] <= q0[12].max(0.0) + 1.0 / 30.0 + 1e-12);
    }

    #[test]
    fn a_seed_changes_where_the_ik_starts_not_what_it_reaches() {
        let (r, q0) = setup();
        let mut chunk = vec![0.0; 16 * 14];
        for k in 0..16 {
            chunk[k * 14] = 0.002;
            chunk[k * 14 + 9] = -0.001;
            chunk[k * 14 + 6] = 0.02;
        }
        let cold = solve(&r, &q0, &chunk, ChunkMode::Cartesian);
        assert!(cold.feasible());
        let cfg = TrajectoryConfig::default();
        let mut s = IkScratch::new(&r);
        let seeded = |seed: &[f64], s: &mut IkScratch| {
            let mut out = Trajectory::default();
            r.chunk_to_trajectory_seeded(
                &q0,
                &chunk,
                ChunkMode::Cartesian,
                1.0 / 30.0,
                &cfg,
                seed,
                &mut out,
                s,
            )
            .unwrap();
            out
        };
        // seeded with its own solution: one more iteration from there, the same poses
        let again = seeded(&cold.q, &mut s);
        for k in 0..16 {
            let (a, b) = (r.ee_poses(again.step(k)), r.ee_poses(cold.step(k)));
            for arm in 0..2 {
                let d = (a[arm].translation.vector - b[arm].translation.vector).norm();
                assert!(d < 0.2 * cfg.ik.position_tolerance, "step {k}: {d}");
            }
        }
        // seeded 5 mrad off on every arm joint, and only for the first 10 steps: the same
        // poses within the IK tolerance, feasible as before
        let mut off = cold.q.clone();
        off.truncate(10 * 14);
        for (i, v) in off.iter_mut().enumerate() {
            if !matches!(i % 14, 6 | 13) {
                *v += 0.005;
            }
        }
        let warm = seeded(&off, &mut s);
        assert!(warm.feasible());
        assert_ne!(warm.q, cold.q);
        for k in 0..16 {
            let (a, b) = (r.ee_poses(warm.step(k)), r.ee_poses(cold.step(k)));
            for arm in 0..2 {
                let d = (a[arm].translation.vector - b[arm].translation.vector).norm();
                assert!(d < 2.0 * cfg.ik.position_tolerance, "step {k}: {d}");
            }
        }
        // a non-finite seed is refused
        off[3] = f64::NAN;
        let mut out = Trajectory::default();
        let e = r.chunk_to_trajectory_seeded(
            &q0,
            &chunk,
            ChunkMode::Cartesian,
            1.0 / 30.0,
            &cfg,
            &off,
            &mut out,
            &mut s,
        );
        assert!(e.is_err());
    }

    #[test]
    fn joint_mode_checks_limits() {
        let (r, q0) = setup();
        let mut chunk: Vec<f64> = (0..16).flat_map(|_| q0.clone()).collect();
        chunk[5 * 14 + 1] = 10.0;
        let out = solve(&r, &q0, &chunk, ChunkMode::Joint);
        assert_eq!(out.infeasible.map(|i| i.step()), Some(5));
    }

    #[test]
    fn joint_mode_checks_velocity() {
        let (r, q0) = setup();
        let mut chunk: Vec<f64> = (0..16).flat_map(|_| q0.clone()).collect();
        chunk[2 * 14] += 0.5; // 15 rad/s at 30 Hz
        let out = solve(&r, &q0, &chunk, ChunkMode::Joint);
        assert!(matches!(
            out.infeasible,
            Some(Infeasibility::VelocityLimit {
                step: 2,
                dof: 0,
                ..
            })
        ));
    }

    #[test]
    fn unreachable_target_is_infeasible() {
        let (r, q0) = setup();
        let mut chunk = vec![0.0; 4 * 14];
        chunk[0] = 0.5; // 0.5 m in one step
        let out = solve(&r, &q0, &chunk, ChunkMode::Cartesian);
        assert!(matches!(
            out.infeasible,
            Some(Infeasibility::NoIkSolution {
                step: 0,
                arm: Arm::Left,
                ..
            })
        ));
    }

    #[test]
    fn bad_input_is_rejected() {
        let (r, q0) = setup();
        let mut out = Trajectory::default();
        let mut s = IkScratch::new(&r);
        let cfg = TrajectoryConfig::default();
        assert!(
            r.chunk_to_trajectory(
                &q0,
                &[0.0; 13],
                ChunkMode::Joint,
                0.1,
                &cfg,
                &mut out,
                &mut s
            )
            .is_err()
        );
        let mut bad = vec![0.0; 14];
        bad[3] = f64::NAN;
        assert!(
            r.chunk_to_trajectory(&q0, &bad, ChunkMode::Joint, 0.1, &cfg, &mut out, &mut s)
                .is_err()
        );
        assert!(
            r.chunk_to_trajectory(
                &q0,
                &[0.0; 14],
                ChunkMode::Joint,
                0.0,
                &cfg,
                &mut out,
                &mut s
            )
            .is_err()
        );
    }
}
