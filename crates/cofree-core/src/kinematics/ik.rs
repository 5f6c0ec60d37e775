//! Warm-started damped-least-squares inverse kinematics with joint bounds.

use nalgebra::{Isometry3, Matrix6, Vector6};
use serde::{Deserialize, Serialize};

use crate::robot::{Arm, MAX_ARM_JOINTS, Robot};

/// A solve whose last iteration moved no joint by more than this (rad) ends at its next
/// evaluation: the bounds hold it short of the target (a step that lags its pose), and more
/// iterations would move the tool by well under a micrometre each.
const STALL_STEP: f64 = 1e-6;

/// IK settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct IkConfig {
    /// Damping factor lambda of the damped least squares (m or rad).
    pub damping: f64,
    /// Maximum number of iterations per solve.
    pub max_iterations: usize,
    /// Largest accepted position error (m) for a step to be feasible.
    pub position_tolerance: f64,
    /// Largest accepted orientation error (rad) for a step to be feasible.
    pub rotation_tolerance: f64,
    /// Largest joint change per iteration (rad), for stability far from the solution.
    pub max_step: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            damping: 0.01,
            max_iterations: 30,
            position_tolerance: 1e-3,
            rotation_tolerance: 0.01,
            max_step: 0.4,
        }
    }
}

/// What an IK solve reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IkOutcome {
    /// Both errors within tolerance.
    pub converged: bool,
    /// Final position error (m).
    pub position_error: f64,
    /// Final orientation error (rad).
    pub rotation_error: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Buffers for IK (no allocation per solve).
#[derive(Clone, Debug)]
pub struct IkScratch {
    pub(crate) poses: Vec<Isometry3<f64>>,
    cols: Vec<[f64; 6]>,
    free: Vec<bool>,
}

impl IkScratch {
    /// Buffers sized for `robot`.
    pub fn new(robot: &Robot) -> Self {
        let n = Arm::BOTH
            .iter()
            .map(|&a| robot.arm(a).joint_dofs.len())
            .max()
            .unwrap_or(0);
        Self {
            poses: vec![Isometry3::identity(); robot.num_links()],
            cols: vec![[0.0; 6]; n],
            free: vec![true; n],
        }
    }
}

/// Pose error `[position (m); rotation vector (rad)]` from `current` to `target`, world frame.
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

impl Robot {
    fn fk_tip_path(&self, arm: Arm, q: &[f64], poses: &mut [Isometry3<f64>]) {
        let mut t = Isometry3::identity();
        for &k in &self.arms[arm.index()].tip_path {
            t *= self.link_local(k, q);
            poses[k] = t;
        }
    }

    /// Solves IK for `arm`'s tip towards `target`, starting from (and writing into) `q`
    /// (the full joint vector; only the arm's joints change). `lo`/`hi` bound each arm joint
    /// (length = the arm's joint count), e.g. position limits intersected with a velocity
    /// window around the previous step.
    #[allow(clippy::too_many_arguments)] // the solver's inputs, each documented above
    pub fn solve_ik(
        &self,
        arm: Arm,
        target: &Isometry3<f64>,
        q: &mut [f64],
        lo: &[f64],
        hi: &[f64],
        cfg: &IkConfig,
        scratch: &mut IkScratch,
    ) -> IkOutcome {
        self.solve_ik_from(arm, target, q, lo, hi, cfg, 0, scratch)
    }

    /// [`solve_ik`](Self::solve_ik) taking at least `min_iterations` steps (at most
    /// `cfg.max_iterations`) even from a start that is already within the tolerances: a
    /// start seeded from an earlier solution is close to this one's, not at it, and one
    /// Gauss-Newton step from there lands far inside the tolerance, as a solve from the
    /// previous step's solution does.
    #[allow(clippy::too_many_arguments)] // the solver's inputs, each documented above
    pub(crate) fn solve_ik_from(
        &self,
        arm: Arm,
        target: &Isometry3<f64>,
        q: &mut [f64],
        lo: &[f64],
        hi: &[f64],
        cfg: &IkConfig,
        min_iterations: usize,
        scratch: &mut IkScratch,
    ) -> IkOutcome {
        let chain = &self.arms[arm.index()];
        let n = chain.joint_dofs.len();
        let tip = chain.tip;
        let lambda2 = cfg.damping * cfg.damping;
        for (j, &d) in chain.joint_dofs.iter().enumerate() {
            q[d] = q[d].clamp(lo[j], hi[j]);
        }
        let mut outcome = IkOutcome {
            converged: false,
            position_error: f64::INFINITY,
            rotation_error: f64::INFINITY,
            iterations: 0,
        };
        let mut stalled = false;
        for it in 0..=cfg.max_iterations {
            self.fk_tip_path(arm, q, &mut scratch.poses);
            let e = pose_error(&scratch.poses[tip], target);
            let pe = e.fixed_rows::<3>(0).norm();
            let re = e.fixed_rows::<3>(3).norm();
            outcome = IkOutcome {
                converged: pe <= cfg.position_tolerance && re <= cfg.rotation_tolerance,
                position_error: pe,
                rotation_error: re,
                iterations: it,
            };
            // Iterate to a tenth of the tolerance so that consecutive steps stay smooth.
            if (it >= min_iterations
                && pe <= 0.1 * cfg.position_tolerance
                && re <= 0.1 * cfg.rotation_tolerance)
                || it == cfg.max_iterations
                || stalled
            {
                break;
            }
            self.tip_jacobian_into(arm, &scratch.poses, &mut scratch.cols[..n]);
            // Joints at a bound that the error would push further out are frozen.
            let mut step = [0.0f64; MAX_ARM_JOINTS];
            for pass in 0..2 {
                let mut a = Matrix6::<f64>::identity() * lambda2;
                for j in 0..n {
                    if pass == 0 {
                        scratch.free[j] = true;
                    }
                    if !scratch.free[j] {
                        continue;
                    }
                    let c = Vector6::from_column_slice(&scratch.cols[j]);
                    a += c * c.transpose();
                }
                let Some(ch) = a.cholesky() else { break };
                let y = ch.solve(&e);
                let mut changed = false;
                for j in 0..n.min(MAX_ARM_JOINTS) {
                    step[j] = if scratch.free[j] {
                        Vector6::from_column_slice(&scratch.cols[j]).dot(&y)
                    } else {
                        0.0
                    };
                    let d = chain.joint_dofs[j];
                    let at_lo = q[d] <= lo[j] + 1e-12 && step[j] < 0.0;
                    let at_hi = q[d] >= hi[j] - 1e-12 && step[j] > 0.0;
                    if scratch.free[j] && (at_lo || at_hi) {
                        scratch.free[j] = false;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let biggest = step[..n.min(MAX_ARM_JOINTS)]
                .iter()
                .fold(0.0f64, |m, s| m.max(s.abs()));
            let scale = if biggest > cfg.max_step {
                cfg.max_step / biggest
            } else {
                1.0
            };
            let mut moved = 0.0f64;
            for (j, &d) in chain.joint_dofs.iter().enumerate().take(MAX_ARM_JOINTS) {
                let next = (q[d] + scale * step[j]).clamp(lo[j], hi[j]);
                moved = moved.max((next - q[d]).abs());
                q[d] = next;
            }
            // the bounds hold the arm short of the target and the steps have shrunk to
            // nothing: what the next evaluation finds is where this solve ends
            stalled = moved < STALL_STEP;
        }
        outcome
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reaches_a_reachable_pose() {
        let r = Robot::piper_dual().unwrap();
        let mut q_true = r.mid_configuration();
        q_true[0] = 0.3;
        q_true[1] = 1.2;
        q_true[2] = -1.0;
        q_true[4] = 0.3;
        let target = r.fk_tip(Arm::Left, &q_true);
        let mut q = r.mid_configuration();
        let lo: Vec<f64> = r.lower()[..6].to_vec();
        let hi: Vec<f64> = r.upper()[..6].to_vec();
        let cfg = IkConfig {
            max_iterations: 200,
            ..IkConfig::default()
        };
        let mut s = IkScratch::new(&r);
        let out = r.solve_ik(Arm::Left, &target, &mut q, &lo, &hi, &cfg, &mut s);
        assert!(out.converged, "{out:?}");
        assert!(out.position_error < 1e-4);
    }

    #[test]
    fn unreachable_pose_does_not_converge() {
        let r = Robot::piper_dual().unwrap();
        let mut q = r.mid_configuration();
        let mut target = r.fk_tip(Arm::Left, &q);
        target.translation.vector.x += 2.0;
        let lo: Vec<f64> = r.lower()[..6].to_vec();
        let hi: Vec<f64> = r.upper()[..6].to_vec();
        let mut s = IkScratch::new(&r);
        let out = r.solve_ik(
            Arm::Left,
            &target,
            &mut q,
            &lo,
            &hi,
            &IkConfig::default(),
            &mut s,
        );
        assert!(!out.converged);
        for (j, v) in q[..6].iter().enumerate() {
            assert!(*v >= lo[j] && *v <= hi[j]);
        }
    }

    #[test]
    fn a_solve_the_bounds_hold_short_ends_where_more_iterations_would_not_help() {
        // a target 5 cm away within a velocity window of 0.05 rad per joint: out of reach
        let r = Robot::piper_dual().unwrap();
        let mut q = r.mid_configuration();
        q[1] = 1.0;
        q[2] = -1.2;
        let mut target = r.fk_tip(Arm::Left, &q);
        target.translation.vector.x += 0.05;
        let lo: Vec<f64> = q[..6].iter().map(|v| v - 0.05).collect();
        let hi: Vec<f64> = q[..6].iter().map(|v| v + 0.05).collect();
        let cfg = IkConfig::default();
        let mut s = IkScratch::new(&r);
        let out = r.solve_ik(Arm::Left, &target, &mut q, &lo, &hi, &cfg, &mut s);
        assert!(!out.converged);
        assert!(out.iterations < cfg.max_iterations, "{out:?}");
        // the same solve from where it ended, with many more iterations allowed
        let mut again = q.clone();
        let more = IkConfig {
            max_iterations: 300,
            ..cfg
        };
        let out2 = r.solve_ik(Arm::Left, &target, &mut again, &lo, &hi, &more, &mut s);
        assert!(
            out.position_error - out2.position_error < 1e-5,
            "{out:?} {out2:?}"
        );
        for (a, b) in q.iter().zip(&again) {
            assert!((a - b).abs() < 1e-3, "{a} {b}");
        }
    }
}
