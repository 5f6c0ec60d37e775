//! PiPER joint and gripper limits: the values the simulated firmware stores and the driver
//! expects to read back from a real arm (0x472 -> 0x473).

use serde::{Deserialize, Serialize};

/// One joint's angle range and speed limit, as the firmware stores them (0x473/0x474).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct JointLimit {
    /// Lowest angle in rad.
    pub min_rad: f64,
    /// Highest angle in rad.
    pub max_rad: f64,
    /// Highest joint speed in rad/s.
    pub max_speed_rad_s: f64,
}

impl JointLimit {
    /// Whether `q_rad` lies in `[min_rad, max_rad]`.
    pub fn contains(&self, q_rad: f64) -> bool {
        (self.min_rad..=self.max_rad).contains(&q_rad)
    }

    /// `q_rad` clamped into `[min_rad, max_rad]`.
    pub fn clamp(&self, q_rad: f64) -> f64 {
        q_rad.clamp(self.min_rad, self.max_rad)
    }
}

/// Max joint speed (rad/s) assumed for every joint: the top of the firmware's 0x474 setting
/// range "[0, 3] rad/s" (piper.md section 9.1). The URDFs say 5 rad/s (3 for J6); the firmware
/// field cannot hold more than 3, so 3 is used.
pub const DEFAULT_MAX_SPEED_RAD_S: f64 = 3.0;

/// Max joint acceleration (rad/s²) reported by the simulated firmware: the top of the 0x475
/// setting range 0-5 rad/s² (piper.md section 3.9).
pub const DEFAULT_MAX_ACCEL_RAD_S2: f64 = 5.0;

/// Widest total jaw opening in m (piper.md section 9.1: SDK gripper clamp 0 ... 0.07 m).
pub const GRIPPER_MAX_OPENING_M: f64 = 0.07;

/// The SDK's soft joint limits (piper.md section 9.1, `piper_param_manager.py`), rad, with
/// [`DEFAULT_MAX_SPEED_RAD_S`]. The MOVEIT URDF's J1 max 2.168 is a typo for 2.618 and is
/// not used. J2's max is the SDK's literal 3.14 (not pi).
#[allow(clippy::approx_constant)]
pub const DEFAULT_JOINT_LIMITS: [JointLimit; 6] = [
    JointLimit {
        min_rad: -2.6179,
        max_rad: 2.6179,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
    JointLimit {
        min_rad: 0.0,
        max_rad: 3.14,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
    JointLimit {
        min_rad: -2.967,
        max_rad: 0.0,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
    JointLimit {
        min_rad: -1.745,
        max_rad: 1.745,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
    JointLimit {
        min_rad: -1.22,
        max_rad: 1.22,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
    JointLimit {
        min_rad: -2.09439,
        max_rad: 2.09439,
        max_speed_rad_s: DEFAULT_MAX_SPEED_RAD_S,
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_ordered_and_contain_the_rest_pose() {
        for (i, l) in DEFAULT_JOINT_LIMITS.iter().enumerate() {
            assert!(l.min_rad < l.max_rad, "joint {}", i + 1);
            // q = 0 (the folded rest pose, piper.md section 9.2) is inside every range.
            assert!(l.contains(0.0), "joint {}", i + 1);
            assert_eq!(l.clamp(10.0), l.max_rad);
        }
    }
}
