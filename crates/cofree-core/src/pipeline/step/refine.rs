//! Test-time refinement of the chosen candidate: one projected-gradient step on the
//! paper's objective, with a zeroth-order gradient from the jitter candidates.

use std::sync::Arc;

use super::candidates::TWIST;
use super::{CandidateSource, Chunk, Pipeline};
use crate::error::Result;
use crate::kinematics::ChunkMode;
use crate::robot::Arm;

impl Pipeline {
    /// One projected-gradient step on `alpha |A' - A|^2 + beta E(s, A')`: the gradient of E
    /// w.r.t. the candidates' offset parameters is estimated by least squares over the jitter
    /// candidates already evaluated (a zeroth-order estimate at no extra cost), then the
    /// refined chunk is evaluated once and kept if it lowers the objective and passes the
    /// full check.
    pub(super) fn refine(
        &mut self,
        base: &[f64],
        c: usize,
        chunk: &Chunk,
    ) -> Result<Option<usize>> {
        let rc = self.cfg.refinement;
        let b = &self.batch;
        let dims = b.params[c].len();
        let samples: Vec<usize> = (0..b.sources.len())
            .filter(|&i| b.geometry[i].feasible && b.params[i].len() == dims)
            .collect();
        if dims == 0 || samples.len() < dims + 2 {
            return Ok(None);
        }
        let objective = |i: usize| -> f64 {
            let e = &b.estimates[i];
            let aux = if self.cfg.switches.aux_heads {
                -0.2 * (e.d_min_mm.min(50.0) / 50.0)
            } else {
                0.0
            };
            e.risk + aux
        };
        // least squares E ~ e0 + g . p
        let m = samples.len();
        let mut a = nalgebra::DMatrix::<f64>::zeros(m, dims + 1);
        let mut y = nalgebra::DVector::<f64>::zeros(m);
        for (r, &i) in samples.iter().enumerate() {
            a[(r, 0)] = 1.0;
            for k in 0..dims {
                a[(r, k + 1)] = b.params[i][k];
            }
            y[r] = objective(i);
        }
        let Some(sol) = (a.transpose() * &a
            + nalgebra::DMatrix::identity(dims + 1, dims + 1) * 1e-12)
            .cholesky()
            .map(|ch| ch.solve(&(a.transpose() * y)))
        else {
            return Ok(None);
        };
        let h = self.cfg.horizon;
        let grad: Vec<f64> = (0..dims).map(|k| sol[k + 1]).collect();
        let p0 = b.params[c].clone();
        let delta: Vec<f64> = (0..dims)
            .map(|k| {
                let g = 2.0 * rc.alpha * p0[k] * h as f64 + rc.beta * grad[k];
                (-rc.step * g).clamp(-rc.max_offset, rc.max_offset)
            })
            .collect();
        if delta.iter().all(|d| d.abs() < 1e-9) {
            return Ok(None);
        }
        let robot = Arc::clone(&self.robot);
        let width = robot.chunk_width(chunk.mode);
        let mut refined = b.actions[c * h * width..(c + 1) * h * width].to_vec();
        match chunk.mode {
            ChunkMode::Cartesian => {
                let mut col = 0;
                for (ai, arm) in Arm::BOTH.iter().enumerate() {
                    for s in 0..h {
                        for i in 0..TWIST {
                            refined[s * width + col + i] += delta[ai * TWIST + i];
                        }
                    }
                    col += TWIST + robot.arm(*arm).gripper_dofs.len();
                }
            }
            ChunkMode::Joint => {
                for (k, &d) in self.arm_dofs.iter().enumerate() {
                    for s in 0..h {
                        refined[s * width + d] += delta[k] * (s + 1) as f64 / h as f64;
                    }
                }
            }
        }
        let before =
            rc.alpha * p0.iter().map(|v| v * v).sum::<f64>() * h as f64 + rc.beta * objective(c);
        // evaluate the refined candidate on its own (probe buffers), then append it
        let mut pb = std::mem::take(&mut self.probes);
        pb.actions.clear();
        pb.actions.extend_from_slice(&refined);
        pb.sources.clear();
        pb.sources.push(CandidateSource::Refined);
        pb.params.clear();
        pb.params.push(delta.clone());
        let lin = (chunk.mode == ChunkMode::Cartesian).then(|| self.batch.trajs[c].q.clone());
        let r = self.evaluate(
            &mut pb,
            base,
            1,
            h,
            chunk.mode,
            chunk.dt,
            &chunk.z,
            lin.as_deref(),
        );
        self.probes = pb;
        r?;
        let pr = self.probes.estimates[0];
        let newp: Vec<f64> = p0.iter().zip(&delta).map(|(a, d)| a + d).collect();
        let after = rc.alpha * newp.iter().map(|v| v * v).sum::<f64>() * h as f64
            + rc.beta
                * (pr.risk
                    + if self.cfg.switches.aux_heads {
                        -0.2 * (pr.d_min_mm.min(50.0) / 50.0)
                    } else {
                        0.0
                    });
        if !(self.probes.geometry[0].feasible && after < before) {
            return Ok(None);
        }
        // append to the batch so that the decision record shows it
        let b = &mut self.batch;
        b.actions.extend_from_slice(&refined);
        b.sources.push(CandidateSource::Refined);
        b.params.push(newp);
        b.trajs.push(self.probes.trajs[0].clone());
        b.geometry.push(self.probes.geometry[0]);
        b.estimates.push(pr);
        let idx = b.sources.len() - 1;
        if self.full_check(base, idx, chunk.dt)? {
            Ok(Some(idx))
        } else {
            Ok(None)
        }
    }
}
