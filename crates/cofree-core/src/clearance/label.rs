//! Horizon labels: contact over a joint trajectory, on the waypoints and on the swept motion
//! between them.
//!
//! # Swept motion
//! Between two waypoints the joints move linearly. Every body has a motion bound: a point of
//! it moves at most `M = sum_d |dq_d| * reach_d` (reach: distance from joint `d`'s axis to the
//! farthest point of the body, bounded along the chain). A pair with distances `d0`, `d1` at
//! the interval's ends and relative motion bound `B = M_a + M_b` cannot touch inside the
//! interval if `d0 + d1 > B`. Otherwise the interval is bisected (the bound halves with it)
//! until the pair is proven apart, a sample touches, or `B` falls below
//! `sweep_resolution`, in which case the pair counts as touching (fail closed). A query that
//! fails also counts as contact. So a reported "no contact" is a proof up to the
//! resolution, with no time-of-impact heuristics.

use serde::{Deserialize, Serialize};

use super::checker::{CollisionChecker, Snapshot, Workspace};
use super::pair::pair_distance;
use crate::error::{CoreError, Result, check_finite};

/// Settings of the horizon check.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct LabelConfig {
    /// Motion bound (m) below which an unresolved interval counts as contact.
    pub sweep_resolution: f64,
    /// Bisection depth limit per interval (fail closed beyond it).
    pub max_depth: u32,
    /// Check the swept motion between waypoints (off: waypoints only, for fast ranking).
    pub sweep: bool,
    /// Without sweeps: evaluate every `stride`-th waypoint (and the last); 1 = all. Skipped
    /// waypoints get NaN in the per-step distances.
    pub stride: usize,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            sweep_resolution: 2e-4,
            max_depth: 24,
            sweep: true,
            stride: 1,
        }
    }
}

/// The paper's three labels for one (state, chunk) pair, plus diagnostics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonLabel {
    /// y_bin: contact at a waypoint or on the swept motion, or the chunk is infeasible
    /// (an infeasible chunk is never labelled safe).
    pub collision: bool,
    /// Geometric contact found (independent of feasibility).
    pub contact: bool,
    /// y_d: minimum signed distance over the waypoints (m), and <= 0 when `contact`.
    pub d_min: f64,
    /// y_ttc: time of the first contact from the start state (s). Without contact it is the
    /// horizon duration `steps * dt` (right-censored).
    pub ttc: f64,
    /// Body indices of the first contacting pair.
    pub first_pair: Option<(u32, u32)>,
    /// The chunk was limit-feasible.
    pub feasible: bool,
    /// Some geometric query failed (it was counted as contact).
    pub query_failed: bool,
}

impl CollisionChecker {
    /// Labels a joint trajectory `traj` (`steps x dof`, row-major) starting at `q0`, `dt` s per
    /// step. `feasible` is the trajectory's feasibility (see `Trajectory::feasible`). The
    /// per-waypoint minimum distances (m) go to `step_min` (length `steps`).
    #[allow(clippy::too_many_arguments)]
    pub fn label_trajectory(
        &self,
        q0: &[f64],
        traj: &[f64],
        dt: f64,
        feasible: bool,
        cfg: &LabelConfig,
        ws: &mut Workspace,
        step_min: &mut [f64],
    ) -> Result<HorizonLabel> {
        let dof = self.robot().dof();
        check_finite("q0", q0, dof)?;
        if traj.is_empty() || !traj.len().is_multiple_of(dof) {
            return Err(CoreError::Shape {
                what: "trajectory",
                expected: dof * (traj.len() / dof).max(1),
                got: traj.len(),
            });
        }
        check_finite("trajectory", traj, traj.len())?;
        let steps = traj.len() / dof;
        if step_min.len() != steps {
            return Err(CoreError::Shape {
                what: "step_min",
                expected: steps,
                got: step_min.len(),
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(CoreError::InvalidArgument {
                what: "dt",
                message: format!("time step must be finite and > 0, got {dt}"),
            });
        }
        self.check_workspace(ws);
        let mut failed = false;
        let mut contact: Option<(f64, usize)> = None;
        let m2 = 2.0 * self.margin();

        // Broad phase: `lb[p]` is a lower bound on pair p's distance (margin included),
        // refreshed by bounding spheres or exact distances where they are computed and
        // lowered by the pair's motion bound each interval. A pair whose bound stays above
        // the best distance (or above zero, for contact) costs one subtraction per step.
        self.place(q0, &mut ws.a);
        if ws.start_valid && ws.start_q.as_slice() == q0 {
            // the same start as the last label (the other candidates of a cycle)
            ws.lb.copy_from_slice(&ws.start_lb);
        } else {
            for (l, &(i, j)) in ws.lb.iter_mut().zip(&self.pairs) {
                let (i, j) = (i as usize, j as usize);
                let dc = ws.a.center_dist2(i, j).sqrt();
                *l = dc - self.bodies[i].radius - self.bodies[j].radius - m2;
            }
            ws.start_q.clear();
            ws.start_q.extend_from_slice(q0);
            ws.start_lb.copy_from_slice(&ws.lb);
            ws.start_valid = true;
        }

        let mut d_min = f64::INFINITY;
        let stride = if cfg.sweep { 1 } else { cfg.stride.max(1) };
        let mut prev_k: Option<usize> = None;
        for k in 0..steps {
            if stride > 1 && (k + 1) % stride != 0 && k + 1 != steps {
                step_min[k] = f64::NAN;
                continue;
            }
            let qa = match prev_k {
                None => q0,
                Some(p) => &traj[p * dof..(p + 1) * dof],
            };
            prev_k = Some(k);
            let qb = &traj[k * dof..(k + 1) * dof];
            self.place(qb, &mut ws.b);
            for ((d, x), y) in ws.dq.iter_mut().zip(qa).zip(qb) {
                *d = (y - x).abs();
            }
            for &(link, a) in &self.axes {
                ws.axes[link] = ws.a.poses[link].rotation * a;
            }
            for (b, (m, body)) in ws.motion.iter_mut().zip(&self.bodies).enumerate() {
                *m = body.tight_motion(&ws.a.center(b), &ws.a.poses, &ws.axes, &ws.dq);
            }

            // Swept motion of interval k (`lb` less each pair's motion bound bounds the whole
            // interval; the minimum-distance pass below applies that update).
            if contact.is_none()
                && cfg.sweep
                && let Some((s, p)) = self.sweep(qa, qb, ws, cfg, &mut failed)
            {
                contact = Some((k as f64 + s, p));
            }

            // Minimum distance at waypoint k, starting from the previous closest pair.
            let mut best = f64::INFINITY;
            if let Some(h) = ws.hint {
                best = self.exact(&mut ws.b, h, &mut failed) - m2;
                ws.lb[h] = best;
            }
            let Workspace {
                b,
                lb,
                motion,
                hint,
                ..
            } = &mut *ws;
            let arg = self.waypoint_min(b, lb, motion, &mut best, *hint, &mut failed);
            ws.hint = arg;
            step_min[k] = best;
            d_min = d_min.min(best);
            if !cfg.sweep && contact.is_none() && best <= 0.0 {
                contact = Some((k as f64 + 1.0, arg.unwrap_or(0)));
            }
            std::mem::swap(&mut ws.a, &mut ws.b);
        }
        let horizon = steps as f64 * dt;
        let (ttc, first_pair) = match contact {
            Some((t, p)) => {
                d_min = d_min.min(0.0);
                (t * dt, Some(self.pairs[p]))
            }
            None => (horizon, None),
        };
        Ok(HorizonLabel {
            collision: contact.is_some() || !feasible,
            contact: contact.is_some(),
            d_min,
            ttc,
            first_pair,
            feasible,
            query_failed: failed,
        })
    }

    /// The minimum distance at a waypoint (`b` placed), starting from `best` and its pair
    /// `arg` (the hint), with every pair's bound `lb` first lowered by this interval's
    /// `motion` and then raised to what its bounding spheres, enclosing capsules or exact
    /// distance show. Pairs run by first body (the order of [`CollisionChecker::pairs`]),
    /// so that body's centre and motion stay in registers. Returns the closest pair.
    fn waypoint_min(
        &self,
        b: &mut Snapshot,
        lb: &mut [f64],
        motion: &[f64],
        best: &mut f64,
        mut arg: Option<usize>,
        failed: &mut bool,
    ) -> Option<usize> {
        let m2 = 2.0 * self.margin();
        for (i, rows) in self.pair_rows.windows(2).enumerate() {
            let (from, to) = (rows[0] as usize, rows[1] as usize);
            let (mi, ci) = (motion[i], b.center(i));
            let lbs = &mut lb[from..to];
            let js = &self.pair_j[from..to];
            let reach = &self.pair_reach[from..to];
            for (k, ((l, &j), &rs)) in lbs.iter_mut().zip(js).zip(reach).enumerate() {
                let j = j as usize;
                // this interval's motion lowers the bound (one pass with the pruning)
                let lm = *l - (mi + motion[j]);
                *l = lm;
                if lm > *best {
                    continue;
                }
                let lbc = (ci - b.center(j)).norm_squared().sqrt() - rs;
                if lbc > *l {
                    *l = lbc;
                }
                if lbc > *best {
                    continue;
                }
                let p = from + k;
                if !self.pair_round[p] {
                    let lbk = self.capsule_bound(b, p) - m2;
                    if lbk > *l {
                        *l = lbk;
                    }
                    if lbk > *best {
                        continue;
                    }
                    if let Some(sat) = self.box_bound(b, p) {
                        let sat = sat - m2;
                        if sat > *l {
                            *l = sat;
                        }
                        if sat > *best {
                            continue;
                        }
                    }
                }
                let d = self.exact(b, p, failed) - m2;
                *l = d;
                // equal distances go to the lower pair index, whichever pair was tried first
                // (the hint): the closest pair does not depend on what the workspace saw before
                if d < *best || (d == *best && arg.is_some_and(|a| p < a)) {
                    *best = d;
                    arg = Some(p);
                }
            }
        }
        arg
    }

    /// Earliest contact on the linear joint motion `qa -> qb` (link poses in `ws.a`, `ws.b`;
    /// `ws.motion` is this interval's, `ws.lb` the bounds at `qa`, which less the motion
    /// bound hold over the interval): (fraction in [0, 1], pair).
    fn sweep(
        &self,
        qa: &[f64],
        qb: &[f64],
        ws: &mut Workspace,
        cfg: &LabelConfig,
        failed: &mut bool,
    ) -> Option<(f64, usize)> {
        let Workspace {
            a,
            b,
            mid,
            q_mid,
            motion,
            lb,
            ..
        } = ws;
        let m2 = 2.0 * self.margin();
        let mut earliest: Option<(f64, usize)> = None;
        #[allow(clippy::needless_range_loop)]
        // `p` indexes the pairs, their bounds and the exact queries
        for p in 0..self.pairs.len() {
            let (i, j) = self.pairs[p];
            let (i, j) = (i as usize, j as usize);
            let bound = motion[i] + motion[j];
            if lb[p] - bound > 0.0 {
                continue;
            }
            let reach = bound + m2 + self.bodies[i].radius + self.bodies[j].radius;
            let r2 = reach * reach;
            if a.center_dist2(i, j) > r2 || b.center_dist2(i, j) > r2 {
                continue;
            }
            if !self.pair_round[p] {
                let c0 = self.capsule_bound(a, p) - m2;
                let c1 = self.capsule_bound(b, p) - m2;
                if c0 + c1 > bound {
                    continue;
                }
                if let (Some(s0), Some(s1)) = (self.box_bound(a, p), self.box_bound(b, p))
                    && s0 + s1 - 2.0 * m2 > bound
                {
                    continue;
                }
            }
            let d0 = self.exact(a, p, failed) - m2;
            let d1 = self.exact(b, p, failed) - m2;
            if d0 + d1 > bound {
                continue;
            }

            let limit = earliest.map_or(1.0, |e| e.0);
            let mut ctx = Bisect {
                checker: self,
                p,
                qa,
                qb,
                mid,
                q_mid,
                cfg,
                failed,
                limit,
            };
            if let Some(s) = ctx.run(0.0, 1.0, d0, d1, bound, 0)
                && earliest.is_none_or(|e| s < e.0)
            {
                earliest = Some((s, p));
            }
        }
        earliest
    }
}

struct Bisect<'a> {
    checker: &'a CollisionChecker,
    p: usize,
    qa: &'a [f64],
    qb: &'a [f64],
    mid: &'a mut Snapshot,
    q_mid: &'a mut Vec<f64>,
    cfg: &'a LabelConfig,
    failed: &'a mut bool,
    /// Contacts at or after this fraction are not needed (an earlier one is known).
    limit: f64,
}

impl Bisect<'_> {
    fn run(&mut self, s0: f64, s1: f64, d0: f64, d1: f64, bound: f64, depth: u32) -> Option<f64> {
        if s0 >= self.limit {
            return None;
        }
        if d0 <= 0.0 {
            return Some(s0);
        }
        if d0 + d1 > bound {
            return None;
        }
        if bound <= self.cfg.sweep_resolution || depth >= self.cfg.max_depth {
            return Some(s0);
        }
        let sm = 0.5 * (s0 + s1);
        let dm = self.distance_at(sm);
        if let Some(s) = self.run(s0, sm, d0, dm, 0.5 * bound, depth + 1) {
            return Some(s);
        }
        self.run(sm, s1, dm, d1, 0.5 * bound, depth + 1)
    }

    fn distance_at(&mut self, s: f64) -> f64 {
        let c = self.checker;
        for ((m, a), b) in self.q_mid.iter_mut().zip(self.qa).zip(self.qb) {
            *m = a + s * (b - a);
        }
        // only the two bodies' links (and their ancestors) are placed
        let (from, to) = c.pair_path[self.p];
        let path = &c.path_links[from as usize..to as usize];
        c.robot()
            .fk_path_into(self.q_mid, path, &mut self.mid.poses);
        self.mid.invalidate();
        let (i, j) = c.pairs[self.p];
        let (bi, bj) = (&c.bodies[i as usize], &c.bodies[j as usize]);
        let pi = self.mid.placed(&c.bodies, i as usize);
        let pj = self.mid.placed(&c.bodies, j as usize);
        match pair_distance(bi, &pi, bj, &pj, f64::MAX / 4.0) {
            Ok(Some(pd)) => pd.dist - 2.0 * c.margin(),
            _ => {
                *self.failed = true;
                f64::NEG_INFINITY
            }
        }
    }
}

/// Buffers for [`CollisionChecker::label_chunk`]: one per thread.
#[derive(Clone, Debug)]
pub struct LabelScratch {
    /// Clearance workspace.
    pub ws: Workspace,
    /// IK buffers.
    pub ik: crate::kinematics::IkScratch,
    /// The last chunk's joint trajectory.
    pub traj: crate::kinematics::Trajectory,
    /// The last chunk's per-waypoint minimum distances (m).
    pub step_min: Vec<f64>,
}

impl CollisionChecker {
    /// Scratch buffers for [`CollisionChecker::label_chunk`].
    pub fn label_scratch(&self) -> LabelScratch {
        LabelScratch {
            ws: self.workspace(),
            ik: crate::kinematics::IkScratch::new(self.robot()),
            traj: crate::kinematics::Trajectory::default(),
            step_min: Vec::new(),
        }
    }

    /// Converts a chunk into a joint trajectory (IK in Cartesian mode) and labels it. The
    /// trajectory and per-step distances stay in `scratch`.
    #[allow(clippy::too_many_arguments)]
    pub fn label_chunk(
        &self,
        q0: &[f64],
        chunk: &[f64],
        mode: crate::kinematics::ChunkMode,
        dt: f64,
        traj_cfg: &crate::kinematics::TrajectoryConfig,
        cfg: &LabelConfig,
        scratch: &mut LabelScratch,
    ) -> Result<HorizonLabel> {
        let LabelScratch {
            ws,
            ik,
            traj,
            step_min,
        } = scratch;
        self.robot()
            .chunk_to_trajectory(q0, chunk, mode, dt, traj_cfg, traj, ik)?;
        step_min.resize(traj.steps, 0.0);
        self.label_trajectory(q0, &traj.q, dt, traj.feasible(), cfg, ws, step_min)
    }
}
