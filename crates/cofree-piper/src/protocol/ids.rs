//! CAN identifiers of the PiPER protocol (factory defaults, no 0x470 offset).

/// 0x150 host -> arm: quick stop / resume, trajectory and drag-teach commands.
pub const MOTION_CTRL_1: u16 = 0x150;
/// 0x151 host -> arm: control mode, move mode, speed %, MIT flag, install pose.
pub const MOTION_CTRL_2: u16 = 0x151;
/// 0x152 host -> arm: Cartesian target X, Y.
pub const END_POSE_XY: u16 = 0x152;
/// 0x153 host -> arm: Cartesian target Z, RX.
pub const END_POSE_Z_RX: u16 = 0x153;
/// 0x154 host -> arm: Cartesian target RY, RZ.
pub const END_POSE_RY_RZ: u16 = 0x154;
/// 0x155 host -> arm: joint targets J1, J2 (0x156: J3, J4; 0x157: J5, J6).
pub const JOINT_TARGET_12: u16 = 0x155;
/// 0x158 host -> arm: MOVE C point index.
pub const MOVE_C_POINT: u16 = 0x158;
/// 0x159 host -> arm: gripper command.
pub const GRIPPER_CTRL: u16 = 0x159;
/// Per-joint MIT command of joint `n` (1..=6) is `JOINT_MIT_BASE + n` (0x15A..=0x15F).
pub const JOINT_MIT_BASE: u16 = 0x159;
/// 0x191 host -> arm: master (teach-input) arm go-home request.
pub const MASTER_HOME: u16 = 0x191;
/// High-speed driver info of joint `n` (1..=6) is `DRIVER_HIGH_SPEED_BASE + n` (0x251..=0x256).
pub const DRIVER_HIGH_SPEED_BASE: u16 = 0x250;
/// Low-speed driver info of joint `n` (1..=6) is `DRIVER_LOW_SPEED_BASE + n` (0x261..=0x266).
pub const DRIVER_LOW_SPEED_BASE: u16 = 0x260;
/// 0x2A1 arm -> host: arm status.
pub const ARM_STATUS: u16 = 0x2A1;
/// 0x2A2 arm -> host: flange pose X, Y.
pub const END_POSE_FB_XY: u16 = 0x2A2;
/// 0x2A3 arm -> host: flange pose Z, RX.
pub const END_POSE_FB_Z_RX: u16 = 0x2A3;
/// 0x2A4 arm -> host: flange pose RY, RZ.
pub const END_POSE_FB_RY_RZ: u16 = 0x2A4;
/// 0x2A5 arm -> host: joint angles J1, J2 (0x2A6: J3, J4; 0x2A7: J5, J6).
pub const JOINT_FB_12: u16 = 0x2A5;
/// 0x2A8 arm -> host: gripper feedback.
pub const GRIPPER_FB: u16 = 0x2A8;
/// 0x470 host -> arm: master/follower (linkage) role and ID offsets.
pub const LINKAGE_CONFIG: u16 = 0x470;
/// 0x471 host -> arm: motor enable / disable.
pub const MOTOR_ENABLE: u16 = 0x471;
/// 0x472 host -> arm: query one motor's angle/speed limits or acceleration limit.
pub const MOTOR_LIMIT_QUERY: u16 = 0x472;
/// 0x473 arm -> host: angle limits and max speed of one motor.
pub const MOTOR_LIMIT_REPLY: u16 = 0x473;
/// 0x474 host -> arm: set angle limits and max speed of one motor.
pub const MOTOR_LIMIT_SET: u16 = 0x474;
/// 0x475 host -> arm: joint config (set zero, max acceleration, clear error).
pub const JOINT_CONFIG: u16 = 0x475;
/// 0x476 arm -> host: acknowledgement of a setting.
pub const SETTING_ACK: u16 = 0x476;
/// 0x477 host -> arm: parameter query / reset / 0x48x feedback / payload.
pub const PARAM_CONFIG: u16 = 0x477;
/// 0x479 host -> arm: end-effector velocity/acceleration limits.
pub const END_LIMITS_SET: u16 = 0x479;
/// 0x47A host -> arm: collision-protection level per joint.
pub const COLLISION_SET: u16 = 0x47A;
/// 0x47B arm -> host: collision-protection levels.
pub const COLLISION_REPLY: u16 = 0x47B;
/// 0x47C arm -> host: max acceleration of one motor.
pub const MOTOR_ACCEL_REPLY: u16 = 0x47C;
/// 0x47D host -> arm: gripper / teach-pendant parameters.
pub const GRIPPER_TEACH_SET: u16 = 0x47D;
/// 0x4AF host -> arm request (and arm -> host reply): firmware version.
pub const FIRMWARE_VERSION: u16 = 0x4AF;
