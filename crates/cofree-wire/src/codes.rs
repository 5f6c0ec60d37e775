//! Gate state and reason codes of the status, and their names (the serde names of the core's
//! enums, which the decision log uses too).

use cofree_core::gate::{GateState, Reason};
use serde::Serialize;

/// Every [`GateState`], indexed by its status code.
pub const GATE_STATES: [GateState; 6] = [
    GateState::Normal,
    GateState::Scaled,
    GateState::Recovering,
    GateState::Hold,
    GateState::Fault,
    GateState::Braking,
];

/// Gate state code of the status (0 normal, 1 scaled, 2 recovering, 3 hold, 4 fault,
/// 5 braking; the index in [`GATE_STATES`]).
pub fn gate_state_code(state: GateState) -> u32 {
    match state {
        GateState::Normal => 0,
        GateState::Scaled => 1,
        GateState::Recovering => 2,
        GateState::Hold => 3,
        GateState::Fault => 4,
        GateState::Braking => 5,
    }
}

/// The gate state of a status code.
pub fn gate_state_from_code(code: u32) -> Option<GateState> {
    GATE_STATES.get(code as usize).copied()
}

/// Every [`Reason`], indexed by its status code.
pub const REASONS: [Reason; 30] = [
    Reason::LowRisk,
    Reason::RiskScaled,
    Reason::RiskAboveBlock,
    Reason::GeometryFloor,
    Reason::Infeasible,
    Reason::Recovering,
    Reason::Resumed,
    Reason::RiskSaturated,
    Reason::RecoveryFailed,
    Reason::NoChunk,
    Reason::StaleChunk,
    Reason::ChunkExhausted,
    Reason::ChunkRejected,
    Reason::FeedbackLost,
    Reason::EstimatorError,
    Reason::ShadowMode,
    Reason::OperatorHold,
    Reason::AwaitingResume,
    Reason::Ungated,
    Reason::InvalidInput,
    Reason::ArmEmergencyStop,
    Reason::ArmCollision,
    Reason::JointCommFault,
    Reason::DriverFault,
    Reason::JointLimitFault,
    Reason::ArmFault,
    Reason::ArmNotCommandable,
    Reason::Braking,
    Reason::Stalled,
    Reason::GeometryError,
];

/// Reason code of the status (the index in [`REASONS`]; the match is exhaustive, so a new
/// reason breaks the build here and must be appended, never inserted).
pub fn reason_code(reason: Reason) -> u32 {
    match reason {
        Reason::LowRisk => 0,
        Reason::RiskScaled => 1,
        Reason::RiskAboveBlock => 2,
        Reason::GeometryFloor => 3,
        Reason::Infeasible => 4,
        Reason::Recovering => 5,
        Reason::Resumed => 6,
        Reason::RiskSaturated => 7,
        Reason::RecoveryFailed => 8,
        Reason::NoChunk => 9,
        Reason::StaleChunk => 10,
        Reason::ChunkExhausted => 11,
        Reason::ChunkRejected => 12,
        Reason::FeedbackLost => 13,
        Reason::EstimatorError => 14,
        Reason::ShadowMode => 15,
        Reason::OperatorHold => 16,
        Reason::AwaitingResume => 17,
        Reason::Ungated => 18,
        Reason::InvalidInput => 19,
        Reason::ArmEmergencyStop => 20,
        Reason::ArmCollision => 21,
        Reason::JointCommFault => 22,
        Reason::DriverFault => 23,
        Reason::JointLimitFault => 24,
        Reason::ArmFault => 25,
        Reason::ArmNotCommandable => 26,
        Reason::Braking => 27,
        Reason::Stalled => 28,
        Reason::GeometryError => 29,
    }
}

/// The reason of a status code.
pub fn reason_from_code(code: u32) -> Option<Reason> {
    REASONS.get(code as usize).copied()
}

/// The name of a unit enum variant as serde writes it (`"low_risk"`, `"hold"`); empty for
/// a value that does not serialize to a string.
pub fn serde_name<T: Serialize>(value: &T) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(s)) => s,
        _ => String::new(),
    }
}

/// The name of a reason as the decision log and the Python package write it.
pub fn reason_name(reason: Reason) -> String {
    serde_name(&reason)
}

/// The name of a gate state as the decision log and the Python package write it.
pub fn gate_state_name(state: GateState) -> String {
    serde_name(&state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for (i, r) in REASONS.iter().enumerate() {
            assert_eq!(reason_code(*r) as usize, i);
            assert_eq!(reason_from_code(i as u32), Some(*r));
        }
        assert_eq!(reason_from_code(REASONS.len() as u32), None);
        for (i, s) in GATE_STATES.iter().enumerate() {
            assert_eq!(gate_state_code(*s) as usize, i);
            assert_eq!(gate_state_from_code(i as u32), Some(*s));
        }
        assert_eq!(gate_state_from_code(6), None);
        let names: Vec<String> = REASONS.iter().map(|r| reason_name(*r)).collect();
        assert_eq!(names[0], "low_risk");
        assert_eq!(names[19], "invalid_input");
        assert_eq!(
            names[20..],
            [
                "arm_emergency_stop",
                "arm_collision",
                "joint_comm_fault",
                "driver_fault",
                "joint_limit_fault",
                "arm_fault",
                "arm_not_commandable",
                "braking",
                "stalled",
                "geometry_error"
            ]
        );
        let states: Vec<String> = GATE_STATES.iter().map(|s| gate_state_name(*s)).collect();
        assert_eq!(
            states,
            ["normal", "scaled", "recovering", "hold", "fault", "braking"]
        );
        // every firmware fault is a fault: the status carries FLAG_FAULT with it
        assert!(
            REASONS[20..27]
                .iter()
                .all(|r| r.is_fault() && r.is_firmware_fault())
        );
    }
}
