//! Robot model: URDF + SRDF, arms, limits, collision shapes.

mod model;
mod shape;
mod srdf;

pub use model::{MAX_ARM_JOINTS, Arm, ArmChain, ArmSpec, JointInfo, LinkBody, Robot, PIPER_DUAL_SRDF, PIPER_DUAL_URDF};
pub(crate) use model::Motion;
pub use shape::Shape;
pub use srdf::{ChainGroup, DisabledPair, Srdf};
