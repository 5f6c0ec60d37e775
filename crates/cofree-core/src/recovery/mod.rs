//! Recovery towards the safe set `{q : d_min(q) >= d0}` as a QP with control barrier
//! functions, solved by Clarabel.
//!
//! Decision variables: the joint velocities of both arms (rad/s). Objective: stay close to a
//! nominal velocity (zero, or what a risk-gradient step proposes):
//! `min |qdot - qdot_nom|^2 + eps |qdot|^2`. For each close pair (witness points `p_a`,
//! `p_b`, unit normal `n` from a to b) the barrier `grad(d) . qdot >= -gamma (d - d0)` with
//! `grad(d) = n^T (J_b(p_b) - J_a(p_a))`: above `d0` the pair may approach at a rate that
//! vanishes at `d0`, below it the pair must separate (at most `max_separation_speed` is
//! demanded). Moving apart is never constrained. Bounds: the velocity limits, the position
//! limits reached within one period, and the acceleration limit relative to the previous
//! velocity.
//!
//! The barriers are soft: each has a slack `s_i >= 0` priced at `slack_weight * s_i` (an exact
//! penalty), so the QP always has an answer. Where the bounds allow every barrier to hold and
//! the weight exceeds the barriers' multipliers, the slacks are zero and the answer is the
//! hard-constrained one; where two close pairs ask
//! for separations the limits cannot give at once (the arms and a held object wedged
//! together), the answer separates them as fast as the limits allow, in the least-squares
//! sense, instead of failing and leaving the arms where they are. The largest slack is
//! reported (`QpSolution::barrier_violation`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::clearance::PairWitness;
use crate::robot::{Arm, Robot};

/// Recovery settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct RecoveryConfig {
    /// Distance of the safe set (m).
    pub d0: f64,
    /// Barrier gain gamma (1/s).
    pub gamma: f64,
    /// Pairs closer than this (m) get a barrier constraint.
    pub activation: f64,
    /// At most this many barrier constraints (the closest pairs).
    pub max_pairs: usize,
    /// Largest separation speed a barrier demands (m/s).
    pub max_separation_speed: f64,
    /// Joint acceleration limit (rad/s^2).
    pub max_acceleration: f64,
    /// Regularization eps of the objective.
    pub regularization: f64,
    /// Risk-gradient pre-step: weight lambda of |A|^2 in `E(s, A) + lambda |A|^2`.
    pub lambda: f64,
    /// Risk-gradient pre-step: probe size (m/s of tool translation) for finite differences.
    pub probe_speed: f64,
    /// Risk-gradient pre-step: largest tool speed (m/s) it proposes.
    pub max_speed: f64,
    /// Steps of the recovery horizon h evaluated by the risk-gradient pre-step.
    pub horizon: usize,
    /// Use the risk-gradient pre-step (the paper's risk-shaped objective) to propose the
    /// nominal velocity; the QP always filters it.
    pub risk_gradient: bool,
    /// Price of a barrier's violation: `slack_weight * s` for a slack `s` (m/s) in the
    /// objective, against `|qdot - qdot_nom|^2` ((rad/s)^2). An exact penalty: above the
    /// barriers' multipliers (tens at the joint speed limits) a barrier that can hold does.
    pub slack_weight: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            d0: 0.05,
            gamma: 4.0,
            activation: 0.12,
            max_pairs: 8,
            max_separation_speed: 0.15,
            max_acceleration: 5.0,
            regularization: 1e-3,
            lambda: 0.5,
            probe_speed: 0.05,
            max_speed: 0.15,
            horizon: 6,
            risk_gradient: true,
            slack_weight: 1e3,
        }
    }
}

/// What the QP returned.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QpSolution {
    /// Joint velocities of the arm joints (rad/s), left arm then right arm.
    pub qdot: Vec<f64>,
    /// Solver iterations.
    pub iterations: u32,
    /// Barrier constraints used.
    pub barriers: usize,
    /// Smallest barrier slack at the solution (m/s: how much faster than demanded the
    /// closest-to-binding pair separates; negative where a barrier is violated; infinity
    /// without barriers).
    pub min_barrier_slack: f64,
    /// Largest violation of a barrier (m/s; 0 when every barrier holds, up to solver
    /// tolerance).
    pub barrier_violation: f64,
}

/// Why the QP gave no usable answer.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QpError {
    /// Clarabel rejected the problem data.
    #[error("QP setup failed: {0}")]
    Setup(String),
    /// Clarabel did not reach a solution.
    #[error("QP not solved: {0}")]
    NotSolved(String),
}

/// The arm degrees of freedom (left then right) of `robot`.
pub fn arm_dofs(robot: &Robot) -> Vec<usize> {
    Arm::BOTH
        .iter()
        .flat_map(|&a| robot.arm(a).joint_dofs.iter().copied())
        .collect()
}

/// Solves the barrier QP at configuration `q` (link poses `poses`) for the close `pairs`.
/// `nominal` and `previous` are arm-joint velocities (rad/s) in [`arm_dofs`] order; `dt` is
/// the control period (s); `gamma` overrides the config's gain (urgency).
#[allow(clippy::too_many_arguments)]
pub fn solve_barrier_qp(
    robot: &Robot,
    q: &[f64],
    poses: &[Isometry3<f64>],
    pairs: &[PairWitness],
    nominal: &[f64],
    previous: &[f64],
    dt: f64,
    gamma: f64,
    cfg: &RecoveryConfig,
) -> Result<QpSolution, QpError> {
    let dofs = arm_dofs(robot);
    let n = dofs.len();
    let mut ja = vec![Vector3::zeros(); robot.dof()];
    let mut jb = vec![Vector3::zeros(); robot.dof()];
    // barrier rows: -g^T x <= rhs
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    for p in pairs.iter().take(cfg.max_pairs) {
        robot.point_jacobian_into(p.links.0, &p.p1, poses, &mut ja);
        robot.point_jacobian_into(p.links.1, &p.p2, poses, &mut jb);
        let g: Vec<f64> = dofs
            .iter()
            .map(|&d| p.normal.dot(&(jb[d] - ja[d])))
            .collect();
        if g.iter().map(|v| v * v).sum::<f64>() < 1e-12 {
            continue;
        }
        let rhs = (gamma * (p.distance - cfg.d0)).max(-cfg.max_separation_speed);
        rows.push((g.iter().map(|v| -v).collect(), rhs));
    }
    let joints = robot.joints();
    let mut lo = vec![0.0; n];
    let mut hi = vec![0.0; n];
    for (k, &d) in dofs.iter().enumerate() {
        let j = &joints[d];
        let mut l = (-j.velocity)
            .max((j.lower - q[d]) / dt)
            .max(previous[k] - cfg.max_acceleration * dt);
        let mut h = j
            .velocity
            .min((j.upper - q[d]) / dt)
            .min(previous[k] + cfg.max_acceleration * dt);
        if l > h {
            // outside a limit or braking harder than allowed: the position bound wins
            let m = 0.5 * (l + h);
            l = m;
            h = m;
        }
        lo[k] = l;
        hi[k] = h;
    }
    // Variables [x (n), s (one slack per barrier)]. Objective 0.5 v^T P v + c^T v with
    // P = diag(2(1 + eps), ..., 0, ...), c = [-2 x_nom, w]: |x - x_nom|^2 + eps |x|^2 + w sum(s).
    let nb = rows.len();
    let nv = n + nb;
    if !(cfg.slack_weight.is_finite() && cfg.slack_weight > 0.0) {
        return Err(QpError::Setup(format!(
            "slack_weight must be a positive number, got {}",
            cfg.slack_weight
        )));
    }
    let p_mat = CscMatrix::new(
        nv,
        nv,
        (0..=n).chain(std::iter::repeat_n(n, nb)).collect(),
        (0..n).collect(),
        vec![2.0 * (1.0 + cfg.regularization); n],
    );
    let mut c: Vec<f64> = nominal.iter().map(|v| -2.0 * v).collect();
    c.resize(nv, cfg.slack_weight);
    // rows: barriers (-g^T x - s_i <= rhs), slacks (-s_i <= 0), bounds (x_k <= hi, -x_k <= -lo)
    let m = 2 * nb + 2 * n;
    let mut dense = vec![vec![0.0; nv]; m];
    let mut b = vec![0.0; m];
    for (r, (g, rhs)) in rows.iter().enumerate() {
        dense[r][..n].copy_from_slice(g);
        dense[r][n + r] = -1.0;
        b[r] = *rhs;
        dense[nb + r][n + r] = -1.0;
    }
    for k in 0..n {
        dense[2 * nb + 2 * k][k] = 1.0;
        b[2 * nb + 2 * k] = hi[k];
        dense[2 * nb + 2 * k + 1][k] = -1.0;
        b[2 * nb + 2 * k + 1] = -lo[k];
    }
    let a_mat = CscMatrix::from(&dense);
    let cones = [NonnegativeConeT(m)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(50)
        .build()
        .map_err(|e| QpError::Setup(format!("{e:?}")))?;
    let mut solver = DefaultSolver::new(&p_mat, &c, &a_mat, &b, &cones, settings)
        .map_err(|e| QpError::Setup(format!("{e:?}")))?;
    solver.solve();
    let status = solver.solution.status;
    if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return Err(QpError::NotSolved(format!("{status:?}")));
    }
    let x: Vec<f64> = solver.solution.x[..n]
        .iter()
        .zip(lo.iter().zip(&hi))
        .map(|(v, (l, h))| v.clamp(*l, *h))
        .collect();
    if x.iter().any(|v| !v.is_finite()) {
        return Err(QpError::NotSolved("non-finite solution".into()));
    }
    let min_slack = rows
        .iter()
        .map(|(g, rhs)| rhs - g.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>())
        .fold(f64::INFINITY, f64::min);
    Ok(QpSolution {
        qdot: x,
        iterations: solver.solution.iterations,
        barriers: rows.len(),
        min_barrier_slack: min_slack,
        barrier_violation: (-min_slack).max(0.0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clearance::CollisionChecker;

    /// A near-collision state of the shipped robot: both arms yawed towards each other.
    fn near_state(c: &CollisionChecker) -> Vec<f64> {
        let mut ws = c.workspace();
        let mut q = vec![0.0; 14];
        q[1] = 1.4;
        q[2] = -0.8;
        q[7] = 1.4;
        q[8] = -0.8;
        // close the gap until the arms are 1-2 cm apart
        let mut best = q.clone();
        for i in 0..200 {
            let y = i as f64 * 0.005;
            q[0] = -y;
            q[6] = y;
            let d = c.min_distance(&q, &mut ws).unwrap();
            if d < 0.015 {
                break;
            }
            best = q.clone();
        }
        best
    }

    #[test]
    fn recovery_increases_clearance_and_honours_limits() {
        let robot = Robot::piper_dual().unwrap();
        let c = CollisionChecker::new(robot.clone(), 0.0).unwrap();
        let mut ws = c.workspace();
        let mut q = near_state(&c);
        let d_start = c.min_distance(&q, &mut ws).unwrap();
        assert!(d_start < 0.03, "{d_start}");
        let cfg = RecoveryConfig::default();
        let dt = 1.0 / 30.0;
        let dofs = arm_dofs(&robot);
        let mut prev = vec![0.0; dofs.len()];
        for _ in 0..30 {
            let pairs = c
                .closest_pairs(&q, cfg.activation, cfg.max_pairs, &mut ws)
                .unwrap();
            let poses = robot.fk_links(&q);
            let sol = solve_barrier_qp(
                &robot, &q, &poses, &pairs, &[0.0; 12], &prev, dt, cfg.gamma, &cfg,
            )
            .unwrap();
            for (k, &d) in dofs.iter().enumerate() {
                let j = &robot.joints()[d];
                assert!(sol.qdot[k].abs() <= j.velocity + 1e-9);
                assert!((sol.qdot[k] - prev[k]).abs() <= cfg.max_acceleration * dt + 1e-6);
                q[d] += sol.qdot[k] * dt;
                assert!(q[d] >= j.lower - 1e-9 && q[d] <= j.upper + 1e-9);
            }
            prev = sol.qdot;
        }
        let d_end = c.min_distance(&q, &mut ws).unwrap();
        assert!(d_end > d_start + 0.01, "{d_start} -> {d_end}");
    }

    #[test]
    fn wedged_pairs_separate_as_far_as_the_limits_allow() {
        // Two barriers on one close pair, one with the normal flipped: each demands the
        // separation speed the other forbids, which no velocity meets. The hard-constrained
        // QP was infeasible here (the arms held where they were); the soft barriers give an
        // answer that splits the violation and honours the bounds.
        let robot = Robot::piper_dual().unwrap();
        let c = CollisionChecker::new(robot.clone(), 0.0).unwrap();
        let mut ws = c.workspace();
        let q = near_state(&c);
        let cfg = RecoveryConfig::default();
        let pairs = c.closest_pairs(&q, cfg.activation, 1, &mut ws).unwrap();
        assert_eq!(pairs.len(), 1);
        let mut flipped = pairs[0];
        flipped.normal = -flipped.normal;
        let both = [pairs[0], flipped];
        let poses = robot.fk_links(&q);
        let dt = 1.0 / 30.0;
        let zero = [0.0; 12];
        let one = solve_barrier_qp(
            &robot,
            &q,
            &poses,
            &both[..1],
            &zero,
            &zero,
            dt,
            cfg.gamma,
            &cfg,
        )
        .unwrap();
        assert!(one.barrier_violation < 1e-6, "{}", one.barrier_violation);
        assert!(
            one.qdot.iter().any(|v| v.abs() > 1e-3),
            "a close pair must move"
        );
        let sol =
            solve_barrier_qp(&robot, &q, &poses, &both, &zero, &zero, dt, cfg.gamma, &cfg).unwrap();
        assert_eq!(sol.barriers, 2);
        let demand = (cfg.gamma * (cfg.d0 - pairs[0].distance)).min(cfg.max_separation_speed);
        assert!(demand > 0.0);
        // the two demands cancel: the best answer violates each by about the demand
        assert!(
            (sol.barrier_violation - demand).abs() < 0.1 * demand,
            "{} vs {demand}",
            sol.barrier_violation
        );
        assert!((sol.min_barrier_slack + sol.barrier_violation).abs() < 1e-12);
        for (k, &d) in arm_dofs(&robot).iter().enumerate() {
            assert!(sol.qdot[k].abs() <= robot.joints()[d].velocity + 1e-9);
        }
    }

    #[test]
    fn nominal_motion_away_is_not_constrained() {
        let robot = Robot::piper_dual().unwrap();
        let c = CollisionChecker::new(robot.clone(), 0.0).unwrap();
        let mut ws = c.workspace();
        let q = near_state(&c);
        let cfg = RecoveryConfig {
            d0: 0.0,
            ..RecoveryConfig::default()
        };
        let pairs = c
            .closest_pairs(&q, cfg.activation, cfg.max_pairs, &mut ws)
            .unwrap();
        let poses = robot.fk_links(&q);
        // yaw both arms apart: the barrier must not change it
        let mut nominal = vec![0.0; 12];
        nominal[0] = 0.05;
        nominal[6] = -0.05;
        let sol = solve_barrier_qp(
            &robot,
            &q,
            &poses,
            &pairs,
            &nominal,
            &nominal,
            1.0 / 30.0,
            cfg.gamma,
            &cfg,
        )
        .unwrap();
        for (a, b) in sol.qdot.iter().zip(&nominal) {
            assert!((a - b).abs() < 1e-3, "{:?}", sol.qdot);
        }
    }
}
