//! The choice among evaluated candidates: the nominal beam while it executes at full speed
//! (risk at or below tau_down), else the lowest risk among the feasible ones whose
//! swept-motion check passes (the nominal beam preferred by `nominal_preference`), the
//! geometric floor, and the hand-over to test-time refinement.

use super::{Chunk, Pipeline};
use crate::error::Result;
use crate::gate::Reason;

impl Pipeline {
    /// Chooses among the batch's candidates. Returns the chosen candidate, a geometric veto
    /// and the chosen risk.
    pub(super) fn choose(
        &mut self,
        chunk: &Chunk,
        base: &[f64],
    ) -> Result<(Option<usize>, Option<Reason>, f64)> {
        let n = self.batch.set.sources.len();
        if !self.cfg.switches.gate {
            let g = self.batch.geometry[0];
            let veto = if !g.feasible {
                Some(Reason::Infeasible)
            } else {
                None
            };
            return Ok((Some(0), veto, self.batch.estimates[0].risk));
        }
        // keep the plan: the nominal beam whenever it executes at full speed (risk at or
        // below tau_down) and its swept check passes; a beam or variant only replaces it
        // when it must (switching plans cycle by cycle on estimator noise mixes plans that
        // were each consistent, at a grasp within millimetres)
        let t = self.gate_cfg.thresholds(chunk.task_id);
        if self.batch.geometry[0].feasible
            && self.batch.estimates[0].risk <= t.tau_down
            && self.full_check(base, 0, chunk.dt)?
        {
            let g = self.batch.geometry[0];
            let veto = (g.d_min < self.d_hard() || g.contact).then_some(Reason::GeometryFloor);
            return Ok((Some(0), veto, self.batch.estimates[0].risk));
        }
        // else: lowest risk among feasible candidates whose full (swept) check passes
        let mut order: Vec<usize> = (0..n).collect();
        // lowest risk first; a variant must beat the nominal beam by `nominal_preference`
        // (a fraction of tau_up)
        let pref = self.cfg.nominal_preference * self.gate_cfg.thresholds(chunk.task_id).tau_up;
        let key = |i: usize| self.batch.estimates[i].risk + if i == 0 { 0.0 } else { pref };
        order.sort_by(|&a, &c| {
            let ga = &self.batch.geometry[a];
            let gc = &self.batch.geometry[c];
            (!ga.feasible)
                .cmp(&!gc.feasible)
                .then(key(a).total_cmp(&key(c)))
                .then(a.cmp(&c))
        });
        // A candidate above tau_up would be blocked anyway: no need to check it (or the
        // riskier ones) on the swept motion. At most MAX_FULL_CHECKS full checks per cycle.
        const MAX_FULL_CHECKS: usize = 3;
        let tau_up = self.gate_cfg.thresholds(chunk.task_id).tau_up;
        let mut chosen = None;
        for &c in order.iter().take(MAX_FULL_CHECKS) {
            if !self.batch.geometry[c].feasible {
                break;
            }
            if self.batch.estimates[c].risk > tau_up {
                return Ok((Some(c), None, self.batch.estimates[c].risk));
            }
            if self.full_check(base, c, chunk.dt)? {
                chosen = Some(c);
                break;
            }
        }
        let Some(mut c) = chosen else {
            let veto = if order
                .first()
                .is_some_and(|&c| self.batch.geometry[c].feasible)
            {
                Reason::GeometryFloor
            } else {
                Reason::Infeasible
            };
            return Ok((order.first().copied(), Some(veto), 1.0));
        };
        // test-time refinement
        if self.cfg.switches.refinement
            && self.batch.estimates[c].risk > t.tau_down
            && let Some(r) = self.refine(base, c, chunk)?
        {
            c = r;
        }
        let g = self.batch.geometry[c];
        let veto = if g.d_min < self.d_hard() || g.contact {
            Some(Reason::GeometryFloor)
        } else {
            None
        };
        Ok((Some(c), veto, self.batch.estimates[c].risk))
    }

    /// Full swept-motion check of candidate `c`: updates its geometry; true when clear.
    pub(super) fn full_check(&mut self, base: &[f64], c: usize, dt: f64) -> Result<bool> {
        let s = &mut self.scratch;
        let tr = &self.batch.trajs[c];
        s.step_min.resize(tr.steps, 0.0);
        let l = self.checker.label_trajectory(
            base,
            &tr.q,
            dt,
            tr.feasible(),
            &self.cfg.label,
            &mut s.ws,
            &mut s.step_min,
        )?;
        let g = &mut self.batch.geometry[c];
        g.contact = l.contact;
        g.d_min = l.d_min;
        g.ttc = l.ttc;
        if l.contact {
            // a contact found only on the swept motion: never choose it
            self.batch.estimates[c].risk = 1.0;
        }
        Ok(!l.contact && l.d_min >= self.d_hard())
    }

    /// The geometric floor (m) of the current chunk's task: its own `d_hard` in the gate's
    /// per-task thresholds, else the pipeline's.
    fn d_hard(&self) -> f64 {
        let task = self.chunk.as_ref().map_or(0, |c| c.task_id);
        self.gate_cfg
            .thresholds(task)
            .d_hard
            .unwrap_or(self.cfg.d_hard)
    }
}
