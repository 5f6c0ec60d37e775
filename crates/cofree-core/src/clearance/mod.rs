//! Clearance with parry3d: signed minimum distance over the enabled body pairs (inter-arm,
//! arm-object, intra-arm pairs the SRDF does not disable), witness points, and horizon labels
//! over joint trajectories.

mod body;
mod checker;
mod contact;
mod label;
mod pair;

pub use body::Owner;
pub use checker::{AttachedObject, Clearance, CollisionChecker, PairWitness, Workspace};
pub use contact::{AllowedContact, CLOSING_M};
pub use label::{HorizonLabel, LabelConfig, LabelScratch};
