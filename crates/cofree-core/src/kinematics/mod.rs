//! Kinematics on nalgebra: forward kinematics, Jacobians, damped-least-squares IK and the
//! conversion of action chunks into joint trajectories.

mod fk;
mod ik;
pub(crate) mod linearized;
mod trajectory;

pub use ik::{IkConfig, IkOutcome, IkScratch, pose_error};
pub use trajectory::{ChunkMode, Infeasibility, Trajectory, TrajectoryConfig};
