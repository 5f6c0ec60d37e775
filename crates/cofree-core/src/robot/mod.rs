//! Robot model: URDF + SRDF, arms, limits, collision shapes.

mod load;
mod model;
mod shape;
mod srdf;

pub(crate) use model::Motion;
pub use model::{
    Arm, ArmChain, ArmSpec, JointInfo, LinkBody, MAX_ARM_JOINTS, PIPER_DUAL_SRDF, PIPER_DUAL_URDF,
    Robot,
};
pub use shape::Shape;
pub use srdf::{ChainGroup, DisabledPair, Srdf};
