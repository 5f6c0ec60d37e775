//! Recovery when blocked: the risk-gradient proposal (the paper's risk-shaped objective)
//! filtered by the barrier QP (`crate::recovery`).

use std::sync::Arc;

use super::candidates::{OFFSET_PARAMS, TWIST};
use super::{Pipeline, RecoveryRecord};
use crate::error::Result;
use crate::kinematics::ChunkMode;
use crate::recovery::solve_barrier_qp;
use crate::risk::{CandidateGeometry, RiskEstimate};
use crate::robot::Arm;

impl Pipeline {
    /// Recovery: optional risk-gradient proposal, filtered by the barrier QP. Writes the
    /// recovery target into `target`.
    pub(super) fn recover(
        &mut self,
        base: &[f64],
        target: &mut [f64],
        elapsed: f64,
    ) -> RecoveryRecord {
        let rc = self.cfg.recovery;
        let dt = self.cfg.dt;
        let robot = Arc::clone(&self.robot);
        let mut nominal = vec![0.0; self.arm_dofs.len()];
        let mut proposal_risk = None;
        if rc.risk_gradient
            && let Ok(Some((qd, r))) = self.risk_gradient_proposal(base)
        {
            nominal = qd;
            proposal_risk = Some(r);
        }
        // urgency from the TTC head: a short predicted time to contact raises the gain
        let mut gamma = rc.gamma;
        if self.cfg.switches.aux_heads
            && let Some(e) = self
                .batch
                .estimates
                .iter()
                .map(|e| e.ttc_s)
                .reduce(f64::min)
        {
            let horizon = self.cfg.horizon as f64 * dt;
            gamma *= (horizon / e.max(dt)).clamp(1.0, 3.0);
        }
        let pairs = match self.checker.closest_pairs(
            base,
            rc.activation,
            rc.max_pairs,
            &mut self.scratch.ws,
        ) {
            Ok(p) => p,
            Err(e) => return failed(proposal_risk, e.to_string()),
        };
        let poses = robot.fk_links(base);
        let prev: Vec<f64> = self
            .arm_dofs
            .iter()
            .map(|&d| self.limiter.last_velocity()[d])
            .collect();
        match solve_barrier_qp(
            &robot, base, &poses, &pairs, &nominal, &prev, dt, gamma, &rc,
        ) {
            Ok(sol) => {
                // the recovery velocity over the time this command covers
                for (k, &d) in self.arm_dofs.iter().enumerate() {
                    target[d] = base[d] + sol.qdot[k] * elapsed;
                }
                RecoveryRecord {
                    proposal_risk,
                    barriers: sol.barriers,
                    iterations: sol.iterations,
                    min_barrier_slack: (sol.barriers > 0).then_some(sol.min_barrier_slack),
                    barrier_violation: (sol.barriers > 0).then_some(sol.barrier_violation),
                    qdot_norm: sol.qdot.iter().map(|v| v * v).sum::<f64>().sqrt(),
                    error: None,
                }
            }
            Err(e) => failed(proposal_risk, e.to_string()),
        }
    }

    /// The paper's risk-shaped recovery objective `min_A E(s, A) + lambda |A|^2` over
    /// constant tool-translation velocities of both arms (6 parameters) for a short horizon:
    /// one central-difference gradient from 12 probes evaluated as one batch, a projected
    /// step, and an evaluation of the result. Returns its first-step joint velocity and risk.
    fn risk_gradient_proposal(&mut self, base: &[f64]) -> Result<Option<(Vec<f64>, f64)>> {
        let rc = self.cfg.recovery;
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(ChunkMode::Cartesian);
        let h = rc.horizon.clamp(1, self.cfg.horizon);
        let dt = self.cfg.dt;
        let chunk = self.chunk.clone();
        let z: &[f32] = chunk.as_ref().map_or(&[], |c| &c.z);
        let gcol: Vec<usize> = {
            let mut v = Vec::new();
            let mut col = 0;
            for arm in Arm::BOTH {
                v.push(col);
                col += TWIST + robot.arm(arm).gripper_dofs.len();
            }
            v
        };
        let make = |theta: &[f64; 6], out: &mut Vec<f64>| {
            for _ in 0..h {
                let start = out.len();
                out.resize(start + width, 0.0);
                for (a, &col) in gcol.iter().enumerate() {
                    for i in 0..3 {
                        out[start + col + i] = theta[a * 3 + i] * dt;
                    }
                    for (g, &d) in robot.arm(Arm::BOTH[a]).gripper_dofs.iter().enumerate() {
                        out[start + col + TWIST + g] = base[d];
                    }
                }
            }
        };
        let mut pb = std::mem::take(&mut self.probes);
        pb.set.actions.clear();
        pb.set.sources.clear();
        let p = rc.probe_speed;
        let mut probes = Vec::new();
        for k in 0..6 {
            for sgn in [1.0, -1.0] {
                let mut th = [0.0; 6];
                th[k] = sgn * p;
                make(&th, &mut pb.set.actions);
                probes.push(th);
            }
        }
        pb.set.params.clear();
        for th in &probes {
            pb.set.params.push(probe_params(th));
        }
        let rest: Vec<f64> = (0..h).flat_map(|_| base.iter().copied()).collect();
        let r = self.evaluate(
            &mut pb,
            base,
            probes.len(),
            h,
            ChunkMode::Cartesian,
            dt,
            z,
            Some(&rest),
        );
        if let Err(e) = r {
            self.probes = pb;
            return Err(e);
        }
        let cost = |e: &RiskEstimate, g: &CandidateGeometry, th: &[f64; 6]| {
            let r = if g.feasible { e.risk } else { 1.0 };
            r + rc.lambda * th.iter().map(|v| (v / rc.max_speed).powi(2)).sum::<f64>()
        };
        let mut grad = [0.0; 6];
        for k in 0..6 {
            let plus = cost(&pb.estimates[2 * k], &pb.geometry[2 * k], &probes[2 * k]);
            let minus = cost(
                &pb.estimates[2 * k + 1],
                &pb.geometry[2 * k + 1],
                &probes[2 * k + 1],
            );
            grad[k] = (plus - minus) / (2.0 * p);
        }
        let norm = grad.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-9 {
            self.probes = pb;
            return Ok(None);
        }
        // projected step of the largest allowed speed against the gradient
        let mut theta = [0.0; 6];
        for k in 0..6 {
            theta[k] = (-grad[k] / norm * rc.max_speed).clamp(-rc.max_speed, rc.max_speed);
        }
        pb.set.actions.clear();
        make(&theta, &mut pb.set.actions);
        pb.set.params.clear();
        pb.set.params.push(probe_params(&theta));
        let r = self.evaluate(
            &mut pb,
            base,
            1,
            h,
            ChunkMode::Cartesian,
            dt,
            z,
            Some(&rest),
        );
        let out = match r {
            Ok(()) if pb.geometry[0].feasible => {
                let first = pb.trajs[0].step(0);
                let qd: Vec<f64> = self
                    .arm_dofs
                    .iter()
                    .map(|&d| (first[d] - base[d]) / dt)
                    .collect();
                Ok(Some((qd, pb.estimates[0].risk)))
            }
            Ok(()) => Ok(None),
            Err(e) => Err(e),
        };
        self.probes = pb;
        out
    }
}

fn failed(proposal_risk: Option<f64>, error: String) -> RecoveryRecord {
    RecoveryRecord {
        proposal_risk,
        barriers: 0,
        iterations: 0,
        min_barrier_slack: None,
        barrier_violation: None,
        qdot_norm: 0.0,
        error: Some(error),
    }
}

/// Tool-offset parameters (per arm 3 translation + 3 rotation per step) of a recovery probe
/// with tool velocity `theta` (m/s, 3 per arm).
fn probe_params(theta: &[f64; 6]) -> Vec<f64> {
    // theta: both arms' tool translation velocity (2 x 3); the offsets: both arms' twists
    let dt = 1.0;
    let mut p = vec![0.0; OFFSET_PARAMS];
    for a in 0..2 {
        for i in 0..3 {
            p[a * TWIST + i] = theta[a * 3 + i] * dt;
        }
    }
    p
}
