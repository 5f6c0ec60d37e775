//! CoFree core: the pure, deterministic library behind the `cofreed` safety daemon and the
//! `cofree` Python package.
//!
//! Stages, in the order the data flows through a control step:
//! - [`robot`]: the dual-arm model from URDF + SRDF (limits, grippers, collision shapes);
//! - [`kinematics`]: forward kinematics, Jacobians, damped-least-squares IK, chunk -> joint
//!   trajectory;
//! - [`clearance`]: signed minimum distance (parry3d), grasped objects, horizon labels
//!   (contact, minimum distance, time to contact).
//!
//! Nothing here reads a clock, spawns a thread or does IO beyond reading model files.

pub mod clearance;
pub mod error;
pub mod gate;
pub mod json;
pub mod kinematics;
pub mod pipeline;
pub mod recovery;
pub mod risk;
pub mod robot;

pub use error::{CoreError, Result};
