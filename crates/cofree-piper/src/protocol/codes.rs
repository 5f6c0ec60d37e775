//! Enumerated byte values of the PiPER protocol, in both directions.
//!
//! Each enum holds exactly the values piper-sdk 0.6.2 accepts or documents; `code` gives the
//! byte, `from_code` the variant (or `None` for a value the protocol does not define).

use serde::{Deserialize, Serialize};

/// Declares a `u8`-coded protocol enum with `code` and `from_code`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value, )+
        }

        impl $name {
            /// The byte on the wire.
            pub const fn code(self) -> u8 {
                self as u8
            }

            /// The variant for a wire byte; `None` if the protocol does not define it.
            pub const fn from_code(code: u8) -> Option<Self> {
                match code {
                    $( $value => Some(Self::$variant), )+
                    _ => None,
                }
            }
        }
    };
}

wire_enum! {
    /// 0x150 byte 0: quick stop.
    QuickStop {
        /// No quick-stop action (0x00).
        Inactive = 0x00,
        /// Emergency stop (0x01): the arm stops and sinks slowly.
        Stop = 0x01,
        /// Resume / reset (0x02): clears every error and flag, and **drops motor power at once**
        /// (the arm falls under gravity).
        Resume = 0x02,
    }
}

wire_enum! {
    /// 0x150 byte 1: offline-trajectory command.
    TrajectoryCmd {
        /// No command.
        Off = 0,
        /// Pause the current plan.
        Pause = 1,
        /// Continue the paused plan.
        Continue = 2,
        /// Clear the current trajectory.
        ClearCurrent = 3,
        /// Clear all trajectories.
        ClearAll = 4,
        /// Fetch the current plan.
        FetchCurrent = 5,
        /// Abort.
        Abort = 6,
        /// Trajectory transfer (points follow).
        Transfer = 7,
        /// Trajectory transfer finished.
        TransferFinished = 8,
    }
}

wire_enum! {
    /// Drag-teach command (0x150 byte 2) and teach state (0x2A1 byte 3, same codes).
    DragTeach {
        /// Off / idle.
        Off = 0,
        /// Start recording (enter drag-teach).
        StartRecording = 1,
        /// Stop recording.
        StopRecording = 2,
        /// Replay the recording.
        Replay = 3,
        /// Pause.
        Pause = 4,
        /// Continue.
        Continue = 5,
        /// Abort.
        Abort = 6,
        /// Go to the trajectory start.
        GoToStart = 7,
    }
}

wire_enum! {
    /// Control mode: 0x151 byte 0 (command) and 0x2A1 byte 0 (feedback).
    ControlMode {
        /// Standby.
        Standby = 0x00,
        /// CAN command control (what the daemon uses).
        Can = 0x01,
        /// Teach mode (feedback only).
        Teach = 0x02,
        /// Ethernet control.
        Ethernet = 0x03,
        /// Wi-Fi control.
        Wifi = 0x04,
        /// Remote controller (feedback only).
        Remote = 0x05,
        /// Linkage teach-input, i.e. master arm (feedback only).
        LinkageTeachInput = 0x06,
        /// Offline trajectory.
        OfflineTrajectory = 0x07,
    }
}

impl ControlMode {
    /// Whether 0x151 may command this mode (the SDK accepts 0x00, 0x01, 0x03, 0x04, 0x07).
    pub const fn is_commandable(self) -> bool {
        !matches!(self, Self::Teach | Self::Remote | Self::LinkageTeachInput)
    }
}

wire_enum! {
    /// Move mode: 0x151 byte 1 (command) and 0x2A1 byte 2 (echo).
    MoveMode {
        /// MOVE P: Cartesian point to point.
        P = 0x00,
        /// MOVE J: joint space (what the daemon uses).
        J = 0x01,
        /// MOVE L: Cartesian linear.
        L = 0x02,
        /// MOVE C: Cartesian circular.
        C = 0x03,
        /// MOVE M: per-joint MIT (firmware >= V1.5-2).
        Mit = 0x04,
        /// MOVE CPV (firmware >= V1.8-1).
        Cpv = 0x05,
    }
}

wire_enum! {
    /// 0x151 byte 3: response mode.
    MitMode {
        /// Position-velocity mode (speed percentage applies).
        PositionVelocity = 0x00,
        /// "MIT" / high-follow mode: fast response, speed percentage ignored.
        Mit = 0xAD,
        /// Invalid (the arm ignores the field).
        Invalid = 0xFF,
    }
}

wire_enum! {
    /// 0x151 byte 5: installation pose (firmware >= V1.5-2, cable exit facing rearwards).
    InstallPose {
        /// No change.
        Unchanged = 0x00,
        /// Upright on a horizontal surface.
        Upright = 0x01,
        /// Side mount, left.
        SideLeft = 0x02,
        /// Side mount, right.
        SideRight = 0x03,
    }
}

wire_enum! {
    /// 0x158 byte 0: which MOVE C point the preceding 0x152-0x154 pose is.
    MoveCPoint {
        /// Invalid.
        Invalid = 0x00,
        /// Start point.
        Start = 0x01,
        /// Middle point.
        Middle = 0x02,
        /// End point.
        End = 0x03,
    }
}

wire_enum! {
    /// 0x159 byte 6: gripper enable state.
    GripperCode {
        /// Disable.
        Disable = 0x00,
        /// Enable.
        Enable = 0x01,
        /// Disable and clear the gripper error.
        DisableClearError = 0x02,
        /// Enable and clear the gripper error.
        EnableClearError = 0x03,
    }
}

wire_enum! {
    /// 0x472 byte 1: what to query about one motor.
    MotorLimitQuery {
        /// Angle limits and max speed (reply on 0x473).
        AngleAndMaxSpeed = 0x01,
        /// Max acceleration (reply on 0x47C).
        MaxAcceleration = 0x02,
    }
}

wire_enum! {
    /// 0x477 byte 0: parameter query.
    ParamQuery {
        /// End-effector velocity/acceleration limits (reply on 0x478).
        EndVelAcc = 0x01,
        /// Collision-protection levels (reply on 0x47B).
        CollisionLevels = 0x02,
        /// Current trajectory index.
        TrajectoryIndex = 0x03,
        /// Gripper / teach-pendant parameters (reply on 0x47E, firmware >= V1.5-2).
        GripperTeachParams = 0x04,
    }
}

wire_enum! {
    /// 0x477 byte 1: reset parameters to factory defaults.
    ParamReset {
        /// End-effector velocity/acceleration limits.
        EndVelAcc = 0x01,
        /// All joint angle limits, max speeds and max accelerations.
        JointLimits = 0x02,
    }
}

wire_enum! {
    /// 0x477 byte 2: periodic 0x481-0x486 feedback.
    ///
    /// The SDK contradicts itself: its message class says 0x01 = off, 0x02 = on; its changelog
    /// table says 0x01 = on, 0x02 = off. This codec follows the message class (the code that
    /// ships in 0.6.2, documented the same in both its Chinese and English text).
    Feedback48x {
        /// Leave unchanged.
        NoChange = 0x00,
        /// Stop the periodic feedback.
        Off = 0x01,
        /// Start the periodic feedback.
        On = 0x02,
    }
}

wire_enum! {
    /// 0x477 byte 4: end-effector payload class (applied with byte 3 = 0xAE).
    Payload {
        /// No load.
        Empty = 0x00,
        /// Half load.
        Half = 0x01,
        /// Full load.
        Full = 0x02,
    }
}

wire_enum! {
    /// 0x470 byte 0: linkage (master/follower) role. Switching master -> follower needs a power
    /// cycle; a master arm ignores control frames.
    LinkageRole {
        /// No change.
        Unchanged = 0x00,
        /// Teach-input (master) arm.
        TeachInput = 0xFA,
        /// Motion-output (follower) arm: the normal, commandable role.
        MotionOutput = 0xFC,
    }
}

wire_enum! {
    /// 0x470 bytes 1-3: ID block offset.
    IdOffset {
        /// Factory IDs.
        NoOffset = 0x00,
        /// IDs moved by +0x10.
        Plus10h = 0x10,
        /// IDs moved by +0x20.
        Plus20h = 0x20,
    }
}

wire_enum! {
    /// 0x47D byte 1: gripper / teach-pendant max stroke.
    GripperStroke {
        /// Not set (the gripper feedback stays 0 until it is).
        Unset = 0,
        /// Small gripper, 70 mm.
        Small70Mm = 70,
        /// Large gripper, 100 mm.
        Large100Mm = 100,
    }
}

wire_enum! {
    /// 0x2A1 byte 1: arm status.
    ArmStatusCode {
        /// Normal.
        Normal = 0x00,
        /// Emergency stop.
        EmergencyStop = 0x01,
        /// No inverse-kinematics solution.
        NoIkSolution = 0x02,
        /// Singularity.
        Singularity = 0x03,
        /// Target exceeds a joint limit.
        TargetExceedsLimit = 0x04,
        /// Joint communication fault.
        JointCommFault = 0x05,
        /// Joint brake not released.
        BrakeNotReleased = 0x06,
        /// Collision detected.
        Collision = 0x07,
        /// Over-speed while drag-teaching.
        DragTeachOverSpeed = 0x08,
        /// Joint status abnormal.
        JointStatusAbnormal = 0x09,
        /// Other fault.
        OtherFault = 0x0A,
        /// Teach recording.
        TeachRecording = 0x0B,
        /// Teach replay.
        TeachReplay = 0x0C,
        /// Teach paused.
        TeachPaused = 0x0D,
        /// Main-board NTC over-temperature.
        MainBoardOverTemp = 0x0E,
        /// Brake / discharge-resistor NTC over-temperature.
        DischargeResistorOverTemp = 0x0F,
    }
}

wire_enum! {
    /// 0x2A1 byte 4: motion status.
    MotionStatus {
        /// Target reached.
        Reached = 0x00,
        /// Target not yet reached.
        NotReached = 0x01,
    }
}

/// 0x191 bytes 0-2: master (teach-input) arm go-home request (firmware >= V1.7-4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MasterHome {
    /// Restore master/follower operation (`01 00 00`).
    Restore,
    /// The master arm goes home (`01 01 01`).
    Master,
    /// Master and follower go home (`01 00 01`).
    MasterAndFollower,
}

impl MasterHome {
    /// Bytes 0-2 on the wire.
    pub const fn bytes(self) -> [u8; 3] {
        match self {
            Self::Restore => [0x01, 0x00, 0x00],
            Self::Master => [0x01, 0x01, 0x01],
            Self::MasterAndFollower => [0x01, 0x00, 0x01],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_undefined_values_are_none() {
        for code in 0..=u8::MAX {
            if let Some(mode) = ControlMode::from_code(code) {
                assert_eq!(mode.code(), code);
            }
        }
        assert_eq!(ArmStatusCode::from_code(0x10), None);
        assert_eq!(MitMode::from_code(0xAD), Some(MitMode::Mit));
        assert_eq!(MitMode::from_code(0x01), None);
    }

    #[test]
    fn feedback_only_control_modes_are_not_commandable() {
        let commandable: Vec<u8> = (0..8)
            .filter_map(ControlMode::from_code)
            .filter(|m| m.is_commandable())
            .map(ControlMode::code)
            .collect();
        assert_eq!(commandable, vec![0x00, 0x01, 0x03, 0x04, 0x07]);
    }

    #[test]
    fn serde_names_are_snake_case() {
        assert_eq!(
            serde_json::to_string(&ControlMode::OfflineTrajectory).unwrap(),
            "\"offline_trajectory\""
        );
        assert_eq!(
            serde_json::from_str::<MoveMode>("\"j\"").unwrap(),
            MoveMode::J
        );
    }
}
