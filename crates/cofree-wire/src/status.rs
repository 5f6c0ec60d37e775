//! Building the status payload from a decision and the measured state.

use cofree_core::gate::{GateState, Reason};
use cofree_core::pipeline::Decision;

use crate::{
    FLAG_FAULT, FLAG_FEEDBACK_LOST, FLAG_HOLD, NO_SEQ, REJECTION_SLOTS, STATUS_DOF, STATUS_MAGIC,
    STATUS_VERSION, StatusPayload, gate_state_code, gate_state_from_code, reason_code,
    reason_from_code,
};

/// Counters the status carries besides the decision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StatusCounters {
    /// Chunks rejected so far.
    pub chunks_rejected: u64,
    /// Valid chunks superseded before use so far.
    pub chunks_skipped: u64,
    /// Overrun cycles so far.
    pub overruns: u64,
    /// The newest rejection's number (0: none).
    pub last_rejection: u32,
    /// Chunks taken from the subscriber so far.
    pub chunks_received: u64,
    /// Chunks handed to the step so far.
    pub chunks_accepted: u64,
    /// Gaps in the stream's sequence so far.
    pub chunks_lost: u64,
    /// Chunks notified but never taken so far (notifications minus chunks taken).
    pub chunks_dropped: u64,
    /// Rejections per [`Rejection::number`] - 1.
    pub rejected_by_reason: [u64; REJECTION_SLOTS],
    /// Sequence number of the last accepted chunk (None: the decision's chunk, if any).
    pub last_seq: Option<u64>,
    /// Session of the stream.
    pub session: u32,
}

impl Default for StatusPayload {
    fn default() -> Self {
        StatusPayload {
            magic: STATUS_MAGIC,
            version: STATUS_VERSION,
            cycle: 0,
            stamp: 0.0,
            state: gate_state_code(GateState::Hold),
            reason: reason_code(Reason::NoChunk),
            risk: 1.0,
            clearance_m: f32::NAN,
            alpha: 0.0,
            flags: FLAG_HOLD,
            last_seq: NO_SEQ,
            chunks_rejected: 0,
            overruns: 0,
            chunks_skipped: 0,
            last_rejection: 0,
            session: 0,
            q: [f64::NAN; STATUS_DOF],
            feedback_stamp: [f64::NAN; 2],
            feedback_age_s: [f64::INFINITY; 2],
            chunks_received: 0,
            chunks_accepted: 0,
            chunks_lost: 0,
            rejected_by_reason: [0; REJECTION_SLOTS],
            chunks_dropped: 0,
            step_time_ms: [f32::NAN; 4],
            publish_to_can_ms: [f32::NAN; 4],
            period_error_ms: [f32::NAN; 4],
        }
    }
}

impl StatusPayload {
    /// The status of one cycle's decision. `flags`: [`FLAG_HOLD`] and friends (the caller
    /// knows whether the arms hold, e.g. in shadow mode); [`FLAG_FAULT`] is added when the
    /// gate is in [`GateState::Fault`], [`FLAG_HOLD`] when it is in `Hold` or `Fault`.
    pub fn from_decision(
        decision: &Decision,
        stamp: f64,
        counters: &StatusCounters,
        flags: u32,
    ) -> StatusPayload {
        let mut flags = flags;
        if matches!(decision.state, GateState::Hold | GateState::Fault) {
            flags |= FLAG_HOLD;
        }
        if decision.state == GateState::Fault {
            flags |= FLAG_FAULT;
        }
        StatusPayload {
            magic: STATUS_MAGIC,
            version: STATUS_VERSION,
            cycle: decision.cycle,
            stamp,
            state: gate_state_code(decision.state),
            reason: reason_code(decision.reason),
            risk: decision.risk as f32,
            clearance_m: decision.clearance_m as f32,
            alpha: decision.alpha as f32,
            flags,
            last_seq: counters.last_seq.or(decision.chunk_seq).unwrap_or(NO_SEQ),
            chunks_rejected: counters.chunks_rejected,
            overruns: counters.overruns,
            chunks_skipped: counters.chunks_skipped,
            last_rejection: counters.last_rejection,
            session: counters.session,
            chunks_received: counters.chunks_received,
            chunks_accepted: counters.chunks_accepted,
            chunks_lost: counters.chunks_lost,
            rejected_by_reason: counters.rejected_by_reason,
            chunks_dropped: counters.chunks_dropped,
            ..StatusPayload::default()
        }
    }

    /// Fills the measured state: `q` the joint vector the step consumed (the daemon's
    /// order, [`STATUS_DOF`] values; any other length leaves every entry NaN), and per arm
    /// (left, right) the feedback age at sampling (s; not finite: no feedback yet) and
    /// whether it is lost. An arm without feedback gets NaN in its seven `q` entries (joints
    /// `6k..6k+6` and gripper `12 + k`) and its stamp; a lost arm sets
    /// [`FLAG_FEEDBACK_LOST`]. The stamps are `self.stamp - age`, so set `stamp` first.
    pub fn set_feedback(&mut self, q: &[f64], age_s: [f64; 2], lost: [bool; 2]) {
        self.q = [f64::NAN; STATUS_DOF];
        if q.len() == STATUS_DOF {
            self.q.copy_from_slice(q);
        }
        for (k, (&age, &lost)) in age_s.iter().zip(&lost).enumerate() {
            let known = age.is_finite();
            if !known {
                self.q[6 * k..6 * k + 6].fill(f64::NAN);
                self.q[12 + k] = f64::NAN;
            }
            self.feedback_age_s[k] = if known { age } else { f64::INFINITY };
            self.feedback_stamp[k] = if known { self.stamp - age } else { f64::NAN };
            if lost || !known {
                self.flags |= FLAG_FEEDBACK_LOST;
            }
        }
    }

    /// The gate state (None: unknown code).
    pub fn gate_state(&self) -> Option<GateState> {
        gate_state_from_code(self.state)
    }

    /// The reason (None: unknown code).
    pub fn gate_reason(&self) -> Option<Reason> {
        reason_from_code(self.reason)
    }

    /// The sequence number of the last accepted chunk.
    pub fn last_seq(&self) -> Option<u64> {
        (self.last_seq != NO_SEQ).then_some(self.last_seq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FLAG_SHADOW;
    use crate::testing::fault_decision;

    #[test]
    fn status_from_decision() {
        let d = fault_decision();
        let counters = StatusCounters {
            chunks_rejected: 3,
            chunks_skipped: 1,
            overruns: 2,
            last_rejection: 10,
            ..StatusCounters::default()
        };
        let s = StatusPayload::from_decision(&d, 1.5, &counters, FLAG_SHADOW);
        assert_eq!(s.flags, FLAG_SHADOW | FLAG_HOLD | FLAG_FAULT);
        assert_eq!(
            (s.cycle, s.last_seq(), s.gate_state(), s.gate_reason()),
            (
                5,
                Some(42),
                Some(GateState::Fault),
                Some(Reason::FeedbackLost)
            )
        );
        assert_eq!(
            (
                s.chunks_rejected,
                s.chunks_skipped,
                s.overruns,
                s.last_rejection
            ),
            (3, 1, 2, 10)
        );
        assert_eq!(StatusPayload::default().last_seq(), None);
        assert_eq!(s.version, STATUS_VERSION);
        // no feedback filled in yet: NaN joints, infinite ages
        assert!(s.q.iter().chain(&s.feedback_stamp).all(|v| v.is_nan()));
        assert!(s.feedback_age_s.iter().all(|a| *a == f64::INFINITY));
    }

    #[test]
    fn status_carries_the_measured_state() {
        let q: Vec<f64> = (0..STATUS_DOF).map(|i| i as f64 * 0.1).collect();
        let mut s = StatusPayload {
            stamp: 10.0,
            flags: 0,
            ..StatusPayload::default()
        };
        s.set_feedback(&q, [0.004, 0.002], [false, false]);
        assert_eq!(s.q.to_vec(), q);
        assert_eq!(s.feedback_age_s, [0.004, 0.002]);
        assert_eq!(s.feedback_stamp, [10.0 - 0.004, 10.0 - 0.002]);
        assert_eq!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // lost right arm: last values kept, flagged
        s.set_feedback(&q, [0.004, 0.3], [false, true]);
        assert_eq!(s.q.to_vec(), q);
        assert_eq!(s.feedback_age_s[1], 0.3);
        assert_ne!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // left arm without any feedback: its joints and gripper are NaN
        let mut s = StatusPayload {
            stamp: 10.0,
            flags: 0,
            ..StatusPayload::default()
        };
        s.set_feedback(&q, [f64::INFINITY, 0.001], [true, false]);
        let nan: Vec<usize> = (0..STATUS_DOF).filter(|&i| s.q[i].is_nan()).collect();
        assert_eq!(nan, vec![0, 1, 2, 3, 4, 5, 12]);
        assert!(s.feedback_stamp[0].is_nan() && s.feedback_age_s[0] == f64::INFINITY);
        assert_eq!(s.feedback_stamp[1], 10.0 - 0.001);
        assert_ne!(s.flags & FLAG_FEEDBACK_LOST, 0);
        // a joint vector of another length is not copied
        s.set_feedback(&q[..12], [0.001, 0.001], [false, false]);
        assert!(s.q.iter().all(|v| v.is_nan()));
    }
}
