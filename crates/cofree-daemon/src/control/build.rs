//! The pure parts of a cycle: the hold reason, the status flags and the records, each a
//! function of what the cycle saw (unit-tested below).

use cofree_core::gate::{GateState, Reason};
use cofree_core::pipeline::Decision;

use crate::arm::ArmSample;
use crate::ipc::{
    ChunkStatus, FLAG_HOLD, FLAG_LOG_DEGRADED, FLAG_SHADOW, Rejection, SubscriberStats, serde_name,
};
use crate::records::{ChunkCounts, FeedbackRecord, StatusRecord};

/// Arm names by index.
pub(super) const ARM_NAMES: [&str; 2] = ["left", "right"];

/// Why the cycle holds before the step decides: lost feedback of either arm, then a
/// firmware fault (`firmware`, the most severe class), shadow mode, a rejected chunk not yet
/// followed by a valid one; `None` to let the step decide.
pub(super) fn hold_reason(
    feedback_lost: bool,
    firmware: Option<Reason>,
    shadow: bool,
    rejected_latch: bool,
    objects_rejected: bool,
) -> Option<Reason> {
    if feedback_lost {
        Some(Reason::FeedbackLost)
    } else if let Some(r) = firmware {
        Some(r)
    } else if shadow {
        Some(Reason::ShadowMode)
    } else if rejected_latch {
        Some(Reason::ChunkRejected)
    } else if objects_rejected {
        Some(Reason::InvalidInput)
    } else {
        None
    }
}

/// Whether the arms hold this cycle: an external hold reason or a holding gate state.
pub(super) fn holding(hold: Option<Reason>, decision: &Decision) -> bool {
    hold.is_some() || matches!(decision.state, GateState::Hold | GateState::Fault)
}

/// The status flags the loop sets ([`crate::ipc::StatusPayload::from_decision`] adds the
/// gate's own).
pub(super) fn status_flags(holding: bool, shadow: bool, log_degraded: bool) -> u32 {
    let mut flags = 0;
    if holding {
        flags |= FLAG_HOLD;
    }
    if shadow {
        flags |= FLAG_SHADOW;
    }
    if log_degraded {
        flags |= FLAG_LOG_DEGRADED;
    }
    flags
}

/// A chunk's `(accepted, reason)` for its `ChunkRecord`: a superseded chunk was valid.
pub(super) fn chunk_disposition(status: &ChunkStatus) -> (bool, Option<String>) {
    match status {
        ChunkStatus::Accepted => (true, None),
        ChunkStatus::Superseded => (true, Some("superseded by a newer chunk".to_string())),
        ChunkStatus::Rejected(why) => (false, Some(format!("{}: {why}", why.code()))),
    }
}

/// The feedback record of arm `i`.
pub(super) fn feedback_record(cycle: u64, i: usize, s: &ArmSample) -> FeedbackRecord {
    FeedbackRecord {
        cycle,
        arm: ARM_NAMES[i].into(),
        q: s.q.to_vec(),
        gripper_m: s.gripper_m,
        effort_nm: s.effort_nm.to_vec(),
        age_s: s.age_s,
        status: s
            .status
            .as_ref()
            .and_then(|st| serde_json::to_value(st).ok()),
        collision: s.collision,
    }
}

/// The running chunk counters of the status record.
pub(super) fn chunk_counts(st: &SubscriberStats, records_suppressed: u64) -> ChunkCounts {
    ChunkCounts {
        received: st.received,
        accepted: st.accepted,
        superseded: st.skipped,
        rejected: st.rejected,
        lost: st.lost,
        dropped: st.dropped(),
        rejected_by_reason: Rejection::CODES
            .iter()
            .zip(&st.rejected_by_reason)
            .filter(|(_, n)| **n > 0)
            .map(|(c, n)| ((*c).to_string(), *n))
            .collect(),
        records_suppressed,
        session: st.session,
    }
}

/// The status record of a cycle.
pub(super) fn status_record(
    cycle: u64,
    d: &Decision,
    st: &SubscriberStats,
    overruns: u64,
    records_suppressed: u64,
) -> StatusRecord {
    StatusRecord {
        cycle,
        state: serde_name(&d.state),
        reason: serde_name(&d.reason),
        risk: d.risk,
        clearance_m: d.clearance_m,
        alpha: d.alpha,
        last_seq: st.last_seq,
        rejected_total: st.rejected,
        overruns,
        chunks: chunk_counts(st, records_suppressed),
    }
}

#[cfg(test)]
mod tests {
    use cofree_wire::testing::fault_decision;

    use super::*;

    #[test]
    fn hold_reasons_in_order_of_precedence() {
        let fw = Some(Reason::ArmCollision);
        assert_eq!(
            hold_reason(true, fw, true, true, true),
            Some(Reason::FeedbackLost)
        );
        assert_eq!(hold_reason(false, fw, true, true, true), fw);
        assert_eq!(
            hold_reason(false, None, true, true, true),
            Some(Reason::ShadowMode)
        );
        assert_eq!(
            hold_reason(false, None, false, true, true),
            Some(Reason::ChunkRejected)
        );
        assert_eq!(
            hold_reason(false, None, false, false, true),
            Some(Reason::InvalidInput)
        );
        assert_eq!(hold_reason(false, None, false, false, false), None);
    }

    #[test]
    fn flags_and_holding() {
        let mut d = fault_decision();
        assert!(holding(None, &d));
        d.state = GateState::Normal;
        assert!(!holding(None, &d));
        assert!(holding(Some(Reason::ShadowMode), &d));
        assert_eq!(status_flags(false, false, false), 0);
        assert_eq!(
            status_flags(true, true, true),
            FLAG_HOLD | FLAG_SHADOW | FLAG_LOG_DEGRADED
        );
        assert_eq!(status_flags(false, true, false), FLAG_SHADOW);
    }

    #[test]
    fn chunk_dispositions() {
        assert_eq!(chunk_disposition(&ChunkStatus::Accepted), (true, None));
        assert!(chunk_disposition(&ChunkStatus::Superseded).0);
        let (ok, why) = chunk_disposition(&ChunkStatus::Rejected(Rejection::BadMagic { found: 7 }));
        assert!(!ok);
        assert!(why.is_some_and(|w| w.starts_with("bad_magic: ")));
    }

    #[test]
    fn records_carry_the_cycle() {
        let s = ArmSample {
            q: [0.1; 6],
            gripper_m: 0.04,
            effort_nm: [0.5; 6],
            age_s: 0.003,
            lost: false,
            collision: true,
            status: None,
            faults: Vec::new(),
        };
        let f = feedback_record(7, 1, &s);
        assert_eq!(
            (f.cycle, f.arm.as_str(), f.q.len(), f.collision),
            (7, "right", 6, true)
        );
        let st = SubscriberStats {
            received: 5,
            accepted: 3,
            skipped: 1,
            rejected: 1,
            rejected_by_reason: {
                let mut r = [0; crate::ipc::REJECTION_SLOTS];
                r[0] = 1;
                r
            },
            last_seq: Some(9),
            ..SubscriberStats::default()
        };
        let r = status_record(7, &fault_decision(), &st, 2, 4);
        assert_eq!(
            (r.state.as_str(), r.reason.as_str()),
            ("fault", "feedback_lost")
        );
        assert_eq!((r.last_seq, r.rejected_total, r.overruns), (Some(9), 1, 2));
        assert_eq!(r.chunks.rejected_by_reason.get("bad_magic"), Some(&1));
        assert_eq!((r.chunks.superseded, r.chunks.records_suppressed), (1, 4));
    }
}
