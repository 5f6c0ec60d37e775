//! The output limits and the command history they act on.

use super::OutputLimits;
use crate::robot::Robot;

/// Owns the last command (its value, time and per-joint velocity) and limits each new one
/// against it, per unit of real time.
#[derive(Clone, Debug)]
pub(super) struct OutputLimiter {
    limits: OutputLimits,
    /// Control period (s): the most time one command covers.
    dt: f64,
    last_cmd: Option<Vec<f64>>,
    /// Cycle time of `last_cmd`.
    last_cmd_t: Option<f64>,
    /// Per joint, the velocity of the last command (rad/s or m/s).
    last_vel: Vec<f64>,
    /// The command the limits act on (scratch).
    prev: Vec<f64>,
}

impl OutputLimiter {
    /// A limiter for `dof` joints without a command yet.
    pub(super) fn new(dof: usize, limits: OutputLimits, dt: f64) -> OutputLimiter {
        OutputLimiter {
            limits,
            dt,
            last_cmd: None,
            last_cmd_t: None,
            last_vel: vec![0.0; dof],
            prev: Vec::with_capacity(dof),
        }
    }

    /// The last command sent.
    pub(super) fn last_command(&self) -> Option<&Vec<f64>> {
        self.last_cmd.as_ref()
    }

    /// Per joint, the velocity of the last command.
    pub(super) fn last_velocity(&self) -> &[f64] {
        &self.last_vel
    }

    /// The time the command of a cycle at `t` covers: since the last command, capped at the
    /// period (`dt`); one period for the first command; 0 when the clock did not advance.
    pub(super) fn elapsed(&self, t: f64) -> f64 {
        let dt = self.dt;
        match self.last_cmd_t {
            Some(last) => (t - last).clamp(0.0, dt),
            None => dt,
        }
    }

    /// The reference state of a cycle: the last command while the arm tracks it (within
    /// `tracking_window`), else the measurement, clamped to the joint limits, into `base`.
    pub(super) fn reference_into(&self, robot: &Robot, q: &[f64], base: &mut Vec<f64>) {
        base.clear();
        match &self.last_cmd {
            Some(c)
                if c.iter()
                    .zip(q)
                    .all(|(a, b)| (a - b).abs() <= self.limits.tracking_window) =>
            {
                base.extend_from_slice(c);
            }
            _ => base.extend_from_slice(q),
        }
        robot.clamp(base);
    }

    /// Applies the output limits to `target` relative to the previous command, per unit of
    /// real time: `elapsed` (s, [`OutputLimiter::elapsed`]) is the time since the previous command,
    /// so the velocity limit (`velocity x velocity_scale`, and `max_step` per period), and
    /// the acceleration limit when speeding up or reversing (braking is never limited) hold
    /// whatever the cycle rate. Then the tracking window around the measurement, and the
    /// position limits, last. The command goes into `out` (its buffer reused); returns
    /// whether the limits changed it.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn limit_into(
        &mut self,
        robot: &Robot,
        q: &[f64],
        base: &[f64],
        target: &[f64],
        t: f64,
        elapsed: f64,
        out: &mut Vec<f64>,
    ) -> bool {
        let lim = self.limits;
        let dt = self.dt;
        let h = elapsed.clamp(0.0, dt);
        let mut prev = std::mem::take(&mut self.prev);
        prev.clear();
        prev.extend_from_slice(self.last_cmd.as_deref().unwrap_or(base));
        out.clear();
        out.extend_from_slice(target);
        let mut limited = false;
        for (d, j) in robot.joints().iter().enumerate() {
            let mut delta = out[d] - prev[d];
            let max_step = (j.velocity * lim.velocity_scale * h).min(if j.gripper {
                f64::INFINITY
            } else {
                lim.max_step * h / dt
            });
            if !j.gripper {
                // braking is never limited; speeding up and reversing are
                let lv = self.last_vel[d];
                let cap_v = if delta * lv >= 0.0 {
                    lv.abs() + lim.max_acceleration * h
                } else {
                    lim.max_acceleration * h
                };
                let cap = cap_v * h;
                if delta.abs() > cap {
                    delta = delta.signum() * cap;
                }
            }
            delta = delta.clamp(-max_step, max_step);
            let mut v = prev[d] + delta;
            if !j.gripper {
                v = v.clamp(q[d] - lim.tracking_window, q[d] + lim.tracking_window);
            }
            v = v.clamp(j.lower, j.upper);
            if (v - target[d]).abs() > 1e-12 {
                limited = true;
            }
            if h > 0.0 {
                self.last_vel[d] = (v - prev[d]) / h;
            }
            out[d] = v;
        }
        match &mut self.last_cmd {
            Some(c) => c.clone_from(out),
            None => self.last_cmd = Some(out.clone()),
        }
        self.last_cmd_t = Some(t);
        self.prev = prev;
        limited
    }
}
