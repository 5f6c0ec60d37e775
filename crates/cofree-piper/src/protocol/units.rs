//! Physical units on the wire and their scales to SI.
//!
//! The codec's API speaks SI (m, rad, s, N·m, A, V); the wire carries integer counts. A count
//! is `round(value * scale)` on the way out (ties to even, as Python's `round` in the SDK
//! demos) and `count / scale` on the way in.
//!
//! | Quantity | Frames (type) | Wire unit | API unit | Scale (counts per API unit) |
//! |---|---|---|---|---|
//! | joint angle, target and feedback | 0x155-0x157, 0x2A5-0x2A7 (i32) | 0.001 deg | rad | [`MILLIDEG_PER_RAD`] |
//! | flange position | 0x152-0x154, 0x2A2-0x2A4 (i32) | 0.001 mm | m | [`UM_PER_M`] |
//! | flange rotation RX, RY, RZ | 0x152-0x154, 0x2A2-0x2A4 (i32) | 0.001 deg | rad | [`MILLIDEG_PER_RAD`] |
//! | gripper opening (total jaw distance) | 0x159, 0x2A8 (i32) | 0.001 mm | m | [`UM_PER_M`] |
//! | gripper effort limit / feedback | 0x159 (u16), 0x2A8 (i16) | 0.001 N·m | N·m | [`MILLI`] |
//! | motor speed | 0x251-0x256 (i16) | 0.001 rad/s | rad/s | [`MILLI`] |
//! | phase current | 0x251-0x256 (i16) | 0.001 A | A | [`MILLI`] |
//! | driver position | 0x251-0x256 (i32) | not verified (SDK doc: "rad") | raw count | - |
//! | bus voltage | 0x261-0x266 (u16) | 0.1 V | V | [`DECI`] |
//! | driver / motor temperature | 0x261-0x266 (i16 / i8) | 1 °C | °C | 1 |
//! | bus current | 0x261-0x266 (u16) | 0.001 A | A | [`MILLI`] |
//! | joint angle limit | 0x473, 0x474 (i16) | 0.1 deg | rad | [`DECIDEG_PER_RAD`] |
//! | max joint speed | 0x473, 0x474 (u16) | 0.001 rad/s | rad/s | [`MILLI`] |
//! | max joint acceleration | 0x475, 0x47C (u16) | 0.01 rad/s² | rad/s² | [`CENTI`] |
//! | end-effector vel / acc limits | 0x479 (u16) | 0.001 m/s, rad/s, m/s², rad/s² | same, SI | [`MILLI`] |
//! | MIT position / velocity / torque | 0x15A-0x15F (16 / 12 / 8 bit) | linear map of a range | rad, rad/s, N·m | see [`crate::protocol::MitCommand`] |
//! | speed percentage | 0x151 (u8) | % | % | 1 |
//!
//! [`MILLIDEG_PER_RAD`] is the SDK demos' factor 57 295.7795 (`1000 * 180 / 3.1415926`), used
//! both ways; Piper_ros uses 57 324.840764 (`180000 / 3.14`, 0.05 % larger), which this codec
//! does not.

/// Counts of 0.001 deg per rad, as the SDK demos convert (`round(rad * 57295.7795)`).
pub const MILLIDEG_PER_RAD: f64 = 57_295.779_5;
/// Counts of 0.1 deg per rad (`1800 / pi`).
pub const DECIDEG_PER_RAD: f64 = 1_800.0 / std::f64::consts::PI;
/// Counts of 0.001 mm (um) per m.
pub const UM_PER_M: f64 = 1e6;
/// Counts of 0.001 of a unit per unit (N·m, A, rad/s, m/s, ...).
pub const MILLI: f64 = 1e3;
/// Counts of 0.01 of a unit per unit (rad/s²).
pub const CENTI: f64 = 1e2;
/// Counts of 0.1 of a unit per unit (V).
pub const DECI: f64 = 1e1;
