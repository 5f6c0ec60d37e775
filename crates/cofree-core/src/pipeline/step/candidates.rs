//! Candidates: the chunk's beams and jitter variants of its nominal beam (a seeded
//! splitmix64 generator), and their batch evaluation (joint trajectories by IK or to first
//! order, waypoint geometry, the risk estimator).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::{CandidateSource, Chunk, Pipeline};
use crate::clearance::LabelConfig;
use crate::error::Result;
use crate::kinematics::linearized::{jacobian_maps_into, linearized};
use crate::kinematics::{ChunkMode, Trajectory};
use crate::pipeline::JitterConfig;
use crate::risk::{ACTION_WIDTH, CandidateGeometry, RiskBatch, RiskEstimate};
use crate::robot::{Arm, Robot};

/// splitmix64: a tiny deterministic generator for candidate jitter.
struct Mix(u64);
impl Mix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        2.0 * ((z >> 11) as f64 / (1u64 << 53) as f64) - 1.0
    }
}

/// The candidates of a chunk at one step: their actions and where each came from. Built by
/// [`CandidateSet::build`], the one construction the control step and the log readers share
/// (`cofree.candidate_actions` in Python).
#[derive(Clone, Debug, Default)]
pub struct CandidateSet {
    /// `n x horizon x width` actions in the chunk's mode ([`Robot::chunk_width`]).
    pub actions: Vec<f64>,
    /// Where each candidate came from.
    pub sources: Vec<CandidateSource>,
    /// Per candidate: its offset parameters (Cartesian: per arm the tool twist offset added
    /// to every step; joint: per arm joint the final offset, reached linearly over the
    /// horizon); zeros for the nominal beam, empty for the other beams.
    pub params: Vec<Vec<f64>>,
    /// The nominal beam's rows (scratch of [`build`](Self::build)).
    nominal: Vec<f64>,
    /// Offset vectors of an earlier build, reused by the next (no allocation once warm).
    spare: Vec<Vec<f64>>,
}

/// Equal candidates: the same actions, sources and parameters (the scratch buffers aside).
impl PartialEq for CandidateSet {
    fn eq(&self, other: &Self) -> bool {
        self.actions == other.actions
            && self.sources == other.sources
            && self.params == other.params
    }
}

impl CandidateSet {
    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.sources.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.sources.is_empty()
    }

    /// The candidates of `chunk` from its step `k` on, `horizon` steps each: the remaining
    /// steps of each beam (at most `n_total`), padded with holds (joint: the last targets;
    /// Cartesian: zero increments with the last gripper targets), then jitter variants of
    /// the nominal beam up to `n_total`, drawn by a splitmix64 generator seeded from
    /// `jitter.seed`, the chunk's `seq` and the variant's index. Reuses the buffers: once
    /// they have grown to a chunk's size, a build allocates nothing.
    pub fn build(
        &mut self,
        robot: &Robot,
        chunk: &Chunk,
        k: usize,
        horizon: usize,
        n_total: usize,
        jitter: &JitterConfig,
    ) {
        let width = robot.chunk_width(chunk.mode);
        let h = horizon;
        self.actions.clear();
        self.sources.clear();
        self.spare.append(&mut self.params);
        let spare = &mut self.spare;
        let mut fresh = || {
            let mut v = spare.pop().unwrap_or_default();
            v.clear();
            v
        };
        let beam_rows = |beam: usize, out: &mut Vec<f64>| {
            let rows =
                &chunk.actions[beam * chunk.horizon * width..(beam + 1) * chunk.horizon * width];
            let last = &rows[(chunk.horizon - 1) * width..];
            for s in 0..h {
                let src = k + s;
                if src < chunk.horizon {
                    out.extend_from_slice(&rows[src * width..(src + 1) * width]);
                } else {
                    match chunk.mode {
                        ChunkMode::Joint => out.extend_from_slice(last),
                        ChunkMode::Cartesian => {
                            let start = out.len();
                            out.extend_from_slice(last);
                            // hold: zero increments, keep the gripper targets
                            let mut col = 0;
                            for arm in Arm::BOTH {
                                out[start + col..start + col + TWIST]
                                    .iter_mut()
                                    .for_each(|v| *v = 0.0);
                                col += TWIST + robot.arm(arm).gripper_dofs.len();
                            }
                        }
                    }
                }
            }
        };
        for beam in 0..chunk.beams.min(n_total) {
            beam_rows(beam, &mut self.actions);
            self.sources.push(if beam == 0 {
                CandidateSource::Nominal
            } else {
                CandidateSource::Beam(beam as u32)
            });
            self.params.push(fresh());
        }
        let arm_dofs = || {
            Arm::BOTH
                .into_iter()
                .flat_map(|a| robot.arm(a).joint_dofs.iter().copied())
        };
        let mut nominal = std::mem::take(&mut self.nominal);
        nominal.clear();
        beam_rows(0, &mut nominal);
        let mut j = 0u32;
        while self.sources.len() < n_total {
            let mut rng = Mix(jitter.seed
                ^ chunk.seq.wrapping_mul(0x100_0000_01B3)
                ^ u64::from(j).wrapping_mul(0xA24B_AED4_963E_E407));
            let start = self.actions.len();
            self.actions.extend_from_slice(&nominal);
            let mut params = fresh();
            match chunk.mode {
                ChunkMode::Cartesian => {
                    let mut col = 0;
                    for arm in Arm::BOTH {
                        let off: [f64; TWIST] = std::array::from_fn(|i| {
                            rng.next()
                                * if i < 3 {
                                    jitter.position
                                } else {
                                    jitter.rotation
                                }
                        });
                        for s in 0..h {
                            let row = start + s * width + col;
                            for (a, o) in self.actions[row..row + TWIST].iter_mut().zip(&off) {
                                *a += o;
                            }
                        }
                        params.extend_from_slice(&off);
                        col += TWIST + robot.arm(arm).gripper_dofs.len();
                    }
                }
                ChunkMode::Joint => {
                    for d in arm_dofs() {
                        let off = rng.next() * jitter.joint;
                        for s in 0..h {
                            self.actions[start + s * width + d] += off * (s + 1) as f64 / h as f64;
                        }
                        params.push(off);
                    }
                }
            }
            self.sources.push(CandidateSource::Jitter(j));
            self.params.push(params);
            j += 1;
        }
        let zeros = if chunk.mode == ChunkMode::Cartesian {
            OFFSET_PARAMS
        } else {
            arm_dofs().count()
        };
        for (p, s) in self.params.iter_mut().zip(&self.sources) {
            if matches!(s, CandidateSource::Nominal) {
                p.clear();
                p.resize(zeros, 0.0);
            }
        }
        self.nominal = nominal;
    }
}

/// Buffers of one batch evaluation.
#[derive(Default)]
pub(super) struct Batch {
    /// The candidates' actions, sources and offset parameters.
    pub(super) set: CandidateSet,
    /// `n x horizon x ACTION_WIDTH` Cartesian action stream for the estimator.
    pub(super) cartesian: Vec<f64>,
    pub(super) trajs: Vec<Trajectory>,
    pub(super) geometry: Vec<CandidateGeometry>,
    pub(super) estimates: Vec<RiskEstimate>,
    /// Link poses and per-waypoint Jacobian maps of the linearized candidates.
    pub(super) poses: Vec<Isometry3<f64>>,
    maps: Vec<[nalgebra::Matrix6<f64>; 2]>,
    /// The IK seeds of this evaluation: from this row of [`WarmStart`]'s trajectories
    /// (None: every IK starts cold, as the recovery's probes do).
    seed_row: Option<usize>,
}

/// The joint trajectories that the last evaluation solved by IK (the chunk's beams), kept as
/// the next evaluation's IK seeds
/// ([`PipelineConfig::ik_warm_start`](crate::pipeline::PipelineConfig::ik_warm_start)).
#[derive(Default)]
pub(super) struct WarmStart {
    /// The chunk time their first row plans (stamp + step x dt), and the chunk's dt.
    from: Option<(f64, f64)>,
    /// Per beam, `steps x dof`.
    trajs: Vec<Vec<f64>>,
    beams: usize,
}

impl WarmStart {
    /// Beam `i`'s rows from `row` on (empty when there is none).
    fn rows(&self, i: usize, row: usize, dof: usize) -> &[f64] {
        match self.trajs.get(i) {
            Some(q) if i < self.beams => q.get(row * dof..).unwrap_or(&[]),
            _ => &[],
        }
    }
}

/// Values of one arm's tool twist in a Cartesian step: 3 translation + 3 rotation.
pub(super) const TWIST: usize = 6;
/// Tool-offset parameters of a Cartesian candidate: one twist per arm.
pub(super) const OFFSET_PARAMS: usize = 2 * TWIST;
// the estimator's token is both arms' twist and gripper target
const _: () = assert!(ACTION_WIDTH == 2 * (TWIST + 1));

impl Pipeline {
    /// Builds the candidates of `chunk` from its step `k` on (the remaining steps of each
    /// beam, padded with holds; then jitter variants of the nominal beam up to
    /// `candidates`) into the batch, and evaluates them.
    pub(super) fn build_candidates(&mut self, chunk: &Chunk, base: &[f64], k: usize) -> Result<()> {
        let h = self.cfg.horizon;
        let n_total = if self.cfg.switches.gate {
            self.cfg.candidates
        } else {
            1
        };
        let mut b = std::mem::take(&mut self.batch);
        b.set
            .build(&self.robot, chunk, k, h, n_total, &self.cfg.jitter);
        let n = b.set.sources.len();
        let warm = self.cfg.ik_warm_start && chunk.mode == ChunkMode::Cartesian;
        // the time this plan's first row is for (step k of the chunk), and the row of the
        // last plan that was for the same time: its rows from there are this plan's seeds
        // (the same chunk one or more cycles on, or a new chunk that replans the same motion)
        let t0 = chunk.stamp + k as f64 * chunk.dt;
        b.seed_row = match self.warm.from {
            Some((t, dt)) if warm && dt == chunk.dt => {
                let r = ((t0 - t) / dt).round();
                (r >= 0.0 && r < h as f64).then_some(r as usize)
            }
            _ => None,
        };
        let res = self.evaluate(&mut b, base, n, h, chunk.mode, chunk.dt, &chunk.z, None);
        // the beams' trajectories (the ones solved by IK) seed the next cycle's
        self.warm.from = None;
        if warm && res.is_ok() {
            let beams = chunk.beams.min(n);
            let w = &mut self.warm;
            w.trajs.resize_with(beams.max(w.trajs.len()), Vec::new);
            for (dst, tr) in w.trajs.iter_mut().zip(&b.trajs[..beams]) {
                dst.clone_from(&tr.q);
            }
            w.beams = beams;
            w.from = Some((t0, chunk.dt));
        }
        b.seed_row = None;
        self.batch = b;
        res?;
        Ok(())
    }

    /// Trajectories, waypoint geometry and estimates for `n` candidates of `h` steps in
    /// `b.set.actions`. In Cartesian mode a jitter candidate (and any candidate when `linear_ref`
    /// is given) is not solved by IK: its joint trajectory is the reference trajectory
    /// (`linear_ref`, else candidate 0) plus the damped pseudo-inverse of each waypoint's
    /// Jacobian applied to its accumulated tool offset (`b.set.params`: per arm 3 translation +
    /// 3 rotation offsets per step) -- first-order exact for the small, bounded offsets that
    /// jitter, refinement and recovery probes use, and ~50x cheaper than IK.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn evaluate(
        &mut self,
        b: &mut Batch,
        base: &[f64],
        n: usize,
        h: usize,
        mode: ChunkMode,
        dt: f64,
        z: &[f32],
        linear_ref: Option<&[f64]>,
    ) -> Result<()> {
        let robot = self.checker.robot();
        let width = robot.chunk_width(mode);
        let ranking = LabelConfig {
            sweep: false,
            stride: if self.estimator.needs_geometry() {
                4
            } else {
                h.max(1)
            },
            ..self.cfg.label
        };
        b.trajs.resize_with(n, Trajectory::default);
        b.geometry.resize(n, CandidateGeometry::default());
        b.estimates.resize(n, RiskEstimate::default());
        let dof = robot.dof();
        let s = &mut self.scratch;
        let mut have_maps = false;
        for i in 0..n {
            let linear = mode == ChunkMode::Cartesian
                && (linear_ref.is_some()
                    || matches!(b.set.sources.get(i), Some(CandidateSource::Jitter(_))))
                && b.set
                    .params
                    .get(i)
                    .is_some_and(|p| p.len() == OFFSET_PARAMS);
            if linear {
                let mut tr = std::mem::take(&mut b.trajs[i]);
                let reference: &[f64] = match linear_ref {
                    Some(r) => r,
                    None => &b.trajs[0].q,
                };
                if !have_maps {
                    jacobian_maps_into(robot, reference, h, &mut b.poses, &mut b.maps);
                    have_maps = true;
                }
                linearized(
                    robot,
                    base,
                    reference,
                    &b.maps,
                    &b.set.params[i],
                    &b.set.actions[i * h * width..(i + 1) * h * width],
                    dt,
                    self.cfg.trajectory.enforce_velocity,
                    &mut tr,
                );
                b.trajs[i] = tr;
            } else {
                let actions = &b.set.actions[i * h * width..(i + 1) * h * width];
                let seed = b.seed_row.map_or(&[][..], |r| self.warm.rows(i, r, dof));
                robot.chunk_to_trajectory_seeded(
                    base,
                    actions,
                    mode,
                    dt,
                    &self.cfg.trajectory,
                    seed,
                    &mut b.trajs[i],
                    &mut s.ik,
                )?;
            }
            if let Some(j) = &self.join {
                // the candidate as the join lets it move (the linearized ones of this batch
                // start from the projected reference, and are projected again)
                j.project(robot, &mut b.trajs[i], &mut b.poses, &self.cfg.join);
            }
            let tr = &b.trajs[i];
            debug_assert_eq!(tr.q.len(), h * dof);
            s.step_min.resize(h, 0.0);
            let l = self.checker.label_trajectory(
                base,
                &tr.q,
                dt,
                tr.feasible(),
                &ranking,
                &mut s.ws,
                &mut s.step_min,
            )?;
            b.geometry[i] = CandidateGeometry {
                feasible: l.feasible,
                contact: l.contact,
                d_min: l.d_min,
                ttc: l.ttc,
            };
        }
        // the estimator's Cartesian action stream (H tokens of ACTION_WIDTH)
        let horizon = self.cfg.horizon;
        b.cartesian.clear();
        b.cartesian.resize(n * horizon * ACTION_WIDTH, 0.0);
        let ee = robot.ee_poses(base);
        for i in 0..n {
            let out =
                &mut b.cartesian[i * horizon * ACTION_WIDTH..(i + 1) * horizon * ACTION_WIDTH];
            match mode {
                // the chunk's own increments, unless a join projected the trajectories (the
                // estimator then judges the motion that is commanded)
                ChunkMode::Cartesian if width == ACTION_WIDTH && self.join.is_none() => {
                    let src = &b.set.actions[i * h * width..(i + 1) * h * width];
                    out[..h.min(horizon) * ACTION_WIDTH]
                        .copy_from_slice(&src[..h.min(horizon) * ACTION_WIDTH]);
                }
                _ => cartesian_stream(robot, base, &b.trajs[i], out),
            }
            // hold the gripper targets after a short recovery horizon
            for s in h..horizon {
                for a in 0..2 {
                    let g = a * (TWIST + 1) + TWIST;
                    out[s * ACTION_WIDTH + g] = out[(h.max(1) - 1) * ACTION_WIDTH + g];
                }
            }
        }
        let grippers: [f64; 2] = robot.gripper_openings(base).map(|g| g.unwrap_or(0.0));
        let batch = RiskBatch {
            q: base,
            ee: &ee,
            grippers: &grippers,
            z,
            horizon,
            actions: &b.cartesian,
            geometry: &b.geometry,
            dt,
        };
        self.estimator.estimate(&batch, &mut b.estimates)?;
        Ok(())
    }
}

/// The Cartesian action stream of a joint trajectory: per step and arm the tool translation
/// and rotation-vector increments (world frame) and the gripper targets.
fn cartesian_stream(robot: &Robot, q0: &[f64], traj: &Trajectory, out: &mut [f64]) {
    let mut prev: [Isometry3<f64>; 2] = robot.ee_poses(q0);
    let steps = traj.steps.min(out.len() / ACTION_WIDTH);
    for s in 0..steps {
        let q = traj.step(s);
        let cur = robot.ee_poses(q);
        for (a, arm) in Arm::BOTH.iter().enumerate() {
            let dp: Vector3<f64> = cur[a].translation.vector - prev[a].translation.vector;
            let dr: UnitQuaternion<f64> = cur[a].rotation * prev[a].rotation.inverse();
            let w = dr.scaled_axis();
            let at = s * ACTION_WIDTH + a * (TWIST + 1);
            let o = &mut out[at..at + TWIST + 1];
            o[..3].copy_from_slice(dp.as_slice());
            o[3..6].copy_from_slice(w.as_slice());
            o[TWIST] = robot.arm(*arm).gripper_dofs.first().map_or(0.0, |&d| q[d]);
        }
        prev = cur;
    }
}
