//! Test-time refinement of the chosen candidate: one projected-gradient step on the
//! paper's objective, with a central-difference gradient and a batched line search.

use std::sync::Arc;

use super::candidates::TWIST;
use super::{CandidateSource, Chunk, Pipeline};
use crate::error::Result;
use crate::kinematics::ChunkMode;
use crate::robot::Arm;

impl Pipeline {
    /// One projected-gradient step on `alpha |A' - A|^2 + beta E(s, A')`: the gradient of E
    /// w.r.t. the chosen candidate's offset parameters by central differences (one batch of
    /// probes, linearized about its trajectory), a line search along the descent direction
    /// ([`LINE_SEARCH`] steps, one batch), and the best step is kept if it lowers the
    /// objective and passes the full check.
    pub(super) fn refine(
        &mut self,
        base: &[f64],
        c: usize,
        chunk: &Chunk,
    ) -> Result<Option<usize>> {
        let rc = self.cfg.refinement;
        let dims = self.batch.set.params[c].len();
        if dims == 0 {
            return Ok(None);
        }
        // the refined directions: in Cartesian mode the tool translations (3 per arm, where
        // the clearance gradient lies), in joint mode every arm joint
        let active: Vec<usize> = match chunk.mode {
            ChunkMode::Cartesian if dims == super::candidates::OFFSET_PARAMS => (0..2)
                .flat_map(|a| (0..3).map(move |i| a * TWIST + i))
                .collect(),
            _ => (0..dims).collect(),
        };
        let h = self.cfg.horizon;
        let aux_heads = self.cfg.switches.aux_heads;
        let estimate = move |e: &crate::risk::RiskEstimate, feasible: bool| -> f64 {
            if !feasible {
                return 1.0;
            }
            let aux = if aux_heads {
                -0.2 * (e.d_min_mm.min(50.0) / 50.0)
            } else {
                0.0
            };
            e.risk + aux
        };
        let p0 = self.batch.set.params[c].clone();
        let deviation = |p: &[f64]| -> f64 {
            rc.alpha * active.iter().map(|&d| p[d] * p[d]).sum::<f64>() * h as f64
        };
        let before = deviation(&p0)
            + rc.beta * estimate(&self.batch.estimates[c], self.batch.geometry[c].feasible);
        // 1. the gradient of the estimate by central differences along each direction,
        //    evaluated as one batch
        let eps = GRADIENT_PROBE * rc.max_offset;
        let mut probes = Vec::with_capacity(2 * active.len());
        for &d in &active {
            for sgn in [1.0, -1.0] {
                let mut delta = vec![0.0; dims];
                delta[d] = sgn * eps;
                probes.push(delta);
            }
        }
        self.probe(base, c, chunk, &probes)?;
        let mut g = vec![0.0; dims];
        for (k, &d) in active.iter().enumerate() {
            let plus = estimate(
                &self.probes.estimates[2 * k],
                self.probes.geometry[2 * k].feasible,
            );
            let minus = estimate(
                &self.probes.estimates[2 * k + 1],
                self.probes.geometry[2 * k + 1].feasible,
            );
            g[d] = 2.0 * rc.alpha * p0[d] * h as f64 + rc.beta * (plus - minus) / (2.0 * eps);
        }
        let norm = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-12 {
            return Ok(None);
        }
        // 2. a line search along the descent direction, one batch
        let steps: Vec<Vec<f64>> = LINE_SEARCH
            .iter()
            .map(|f| {
                g.iter()
                    .map(|v| (-v / norm * f * rc.max_offset).clamp(-rc.max_offset, rc.max_offset))
                    .collect()
            })
            .collect();
        self.probe(base, c, chunk, &steps)?;
        let mut best: Option<(usize, f64)> = None;
        for (i, delta) in steps.iter().enumerate() {
            if !self.probes.geometry[i].feasible {
                continue;
            }
            let newp: Vec<f64> = p0.iter().zip(delta).map(|(a, d)| a + d).collect();
            let after = deviation(&newp) + rc.beta * estimate(&self.probes.estimates[i], true);
            if after < before && best.is_none_or(|(_, v)| after < v) {
                best = Some((i, after));
            }
        }
        let Some((i, _)) = best else {
            return Ok(None);
        };
        // append to the batch so that the decision record shows it
        let width = self.robot.chunk_width(chunk.mode);
        let newp: Vec<f64> = p0.iter().zip(&steps[i]).map(|(a, d)| a + d).collect();
        let b = &mut self.batch;
        b.set
            .actions
            .extend_from_slice(&self.probes.set.actions[i * h * width..(i + 1) * h * width]);
        b.set.sources.push(CandidateSource::Refined);
        b.set.params.push(newp);
        b.trajs.push(self.probes.trajs[i].clone());
        b.geometry.push(self.probes.geometry[i]);
        b.estimates.push(self.probes.estimates[i]);
        let idx = b.set.sources.len() - 1;
        if self.full_check(base, idx, chunk.dt)? {
            Ok(Some(idx))
        } else {
            Ok(None)
        }
    }

    /// Evaluates candidate `c` of the batch offset by each of `deltas` (per step, in its
    /// offset parameters) on the probe buffers, linearized about `c`'s trajectory.
    fn probe(&mut self, base: &[f64], c: usize, chunk: &Chunk, deltas: &[Vec<f64>]) -> Result<()> {
        let h = self.cfg.horizon;
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(chunk.mode);
        let mut pb = std::mem::take(&mut self.probes);
        pb.set.actions.clear();
        pb.set.sources.clear();
        pb.set.params.clear();
        for delta in deltas {
            let start = pb.set.actions.len();
            pb.set
                .actions
                .extend_from_slice(&self.batch.set.actions[c * h * width..(c + 1) * h * width]);
            let rows = &mut pb.set.actions[start..];
            match chunk.mode {
                ChunkMode::Cartesian => {
                    let mut col = 0;
                    for (ai, arm) in Arm::BOTH.iter().enumerate() {
                        for s in 0..h {
                            for i in 0..TWIST {
                                rows[s * width + col + i] += delta[ai * TWIST + i];
                            }
                        }
                        col += TWIST + robot.arm(*arm).gripper_dofs.len();
                    }
                }
                ChunkMode::Joint => {
                    for (k, &d) in self.arm_dofs.iter().enumerate() {
                        for s in 0..h {
                            rows[s * width + d] += delta[k] * (s + 1) as f64 / h as f64;
                        }
                    }
                }
            }
            pb.set.sources.push(CandidateSource::Refined);
            pb.set.params.push(delta.clone());
        }
        let lin = (chunk.mode == ChunkMode::Cartesian).then(|| self.batch.trajs[c].q.clone());
        let r = self.evaluate(
            &mut pb,
            base,
            deltas.len(),
            h,
            chunk.mode,
            chunk.dt,
            &chunk.z,
            lin.as_deref(),
        );
        self.probes = pb;
        r
    }
}

/// The gradient probes' step, as a fraction of `max_offset`.
const GRADIENT_PROBE: f64 = 0.25;

/// The line search's steps along the descent direction, as fractions of `max_offset`.
const LINE_SEARCH: [f64; 4] = [0.125, 0.25, 0.5, 1.0];

#[cfg(test)]
mod tests {
    use super::super::{CandidateRecord, StepInput};
    use super::*;
    use crate::pipeline::{PipelineConfig, Variant, scenario};
    use crate::robot::Robot;

    /// The refinement objective of a candidate record (aux heads on).
    fn objective(c: &CandidateRecord) -> f64 {
        c.risk - 0.2 * (c.d_min_mm.min(50.0) / 50.0)
    }

    const SPEED: f64 = 0.1;

    /// One cycle of a fresh full pipeline (geometric estimator) at `q` on the converging
    /// reference chunk, with or without refinement.
    fn decide(q: &[f64], refinement: bool) -> super::super::Decision {
        let mut cfg = PipelineConfig::variant(Variant::Full);
        cfg.switches.refinement = refinement;
        let mut p = Pipeline::geometric(Robot::piper_dual().unwrap(), cfg).unwrap();
        p.step(&StepInput {
            t: 1.0,
            q: q.to_vec(),
            chunk: Some(scenario::converging_chunk(1, 1.0, SPEED, vec![])),
            objects: [None, None],
            hold: None,
            contact: None,
            joined: false,
        })
        .decision
    }

    #[test]
    fn refinement_lowers_the_objective_of_a_near_miss() {
        // a near miss: the tools converge (ungated, perfect tracking) until the best
        // candidate's risk lies between tau_down and tau_up, the band where refinement runs
        let cfg = PipelineConfig::variant(Variant::Full);
        let t = cfg.gate.default;
        let mut vanilla = Pipeline::geometric(
            Robot::piper_dual().unwrap(),
            PipelineConfig::variant(Variant::Vanilla),
        )
        .unwrap();
        let mut q = scenario::reach_pose();
        let mut found = None;
        for k in 0..120 {
            let d = decide(&q, false);
            let best = d.chosen.map(|c| d.candidates[c].risk);
            if best.is_some_and(|r| r > t.tau_down + 0.05 && r < t.tau_up) {
                found = Some(q.clone());
                break;
            }
            let tk = 1.0 + k as f64 / 30.0;
            let out = vanilla.step(&StepInput {
                t: tk,
                q: q.clone(),
                chunk: Some(scenario::converging_chunk(k + 1, tk, SPEED, vec![])),
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            });
            q = out.command.unwrap();
        }
        let q = found.expect("a configuration whose best candidate is in the refinement band");
        let plain = decide(&q, false);
        let refined = decide(&q, true);
        let chosen = refined.chosen.unwrap();
        let rec = &refined.candidates[chosen];
        assert_eq!(rec.source, CandidateSource::Refined, "{refined:?}");
        // it lowers the objective of the best unrefined candidate, and passes the checks
        let unrefined = &plain.candidates[plain.chosen.unwrap()];
        assert!(
            objective(rec) < objective(unrefined) - 1e-6,
            "refined {} vs {}",
            objective(rec),
            objective(unrefined)
        );
        assert!(rec.feasible && !rec.contact);
        assert!(refined.risk <= plain.risk);
    }
}
