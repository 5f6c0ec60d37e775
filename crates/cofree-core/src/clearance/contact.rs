//! The allowed-contact model: which contacts are intended in a cycle (a gripper closing on
//! the object the other arm holds), and so are not collisions.
//!
//! Like MoveIt's allowed collision matrix updated on attach and detach, it changes with the
//! grasp state: while arm `k`'s jaw closes, `k`'s finger links may touch the object held by
//! the other arm (a hand-over, taking a cap off a pen). Everything else is always checked:
//! the palm, every other link, arm against arm, object against object, and an arm's own
//! object. `docs/contact.md` gives the definition and where it is used.
//!
//! The intent comes from what is known at run time: the jaw commands of the chunk (closing
//! = a jaw target below the measured opening by more than [`CLOSING_M`]) and the objects the
//! daemon knows are held ([`crate::clearance::CollisionChecker::attach`]).

use serde::{Deserialize, Serialize};

use crate::kinematics::ChunkMode;
use crate::robot::{Arm, Robot};

/// Values of one arm's tool twist in a Cartesian chunk step (3 translation + 3 rotation).
const CARTESIAN_TWIST: usize = 6;

/// A jaw closes when its target lies this far (m) below its opening.
pub const CLOSING_M: f64 = 0.001;

/// The intended contacts of one cycle (default: none, every enabled pair is checked).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct AllowedContact {
    /// Per arm (left, right): its fingers may touch the object held by the other arm (its
    /// jaw is closing on it).
    pub fingers_on_object: [bool; 2],
    /// The two held objects are the two grasps of one object (a tool in mid hand-over, a
    /// pen and the cap on it, each gripper holding one end), as the holder declares it
    /// (`StepInput::joined`): the pair of the two objects is not checked. Their links, and
    /// every arm-object pair, still are. Absent from the serialized form when false (logs
    /// from before it read the same).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub objects_joined: bool,
}

impl AllowedContact {
    /// Nothing allowed.
    pub const NONE: AllowedContact = AllowedContact {
        fingers_on_object: [false, false],
        objects_joined: false,
    };

    /// True when nothing is allowed.
    pub fn is_none(&self) -> bool {
        *self == Self::NONE
    }

    /// The intent of chunk steps `rows` (each `robot.chunk_width(mode)` wide) from the
    /// measured joint vector `q`: arm `k`'s fingers may touch the other arm's object when a
    /// jaw target of `rows` lies more than [`CLOSING_M`] below its measured opening. In joint
    /// mode the rows are joint targets; in Cartesian mode each arm's twist is followed by its
    /// gripper targets. An arm without a gripper never closes.
    pub fn of_chunk<'a>(
        robot: &Robot,
        q: &[f64],
        rows: impl IntoIterator<Item = &'a [f64]>,
        mode: ChunkMode,
    ) -> AllowedContact {
        // per arm: (column of its first gripper target in a row, its gripper dof)
        let mut cols = [None, None];
        let mut col = 0;
        for arm in Arm::BOTH {
            let g = &robot.arm(arm).gripper_dofs;
            cols[arm.index()] = g.first().map(|&d| match mode {
                ChunkMode::Joint => (d, d),
                ChunkMode::Cartesian => (col + CARTESIAN_TWIST, d),
            });
            col += CARTESIAN_TWIST + g.len();
        }
        let mut a = AllowedContact::NONE;
        for row in rows {
            for (i, c) in cols.iter().enumerate() {
                if let Some((col, d)) = *c
                    && let (Some(t), Some(open)) = (row.get(col), q.get(d))
                    && *t < open - CLOSING_M
                {
                    a.fingers_on_object[i] = true;
                }
            }
        }
        a
    }

    /// True when the contact of a body on link `link` of arm `arm` with the object held by
    /// `holder` is intended.
    pub fn allows(&self, robot: &Robot, arm: Arm, link: usize, holder: Arm) -> bool {
        holder != arm
            && self.fingers_on_object[arm.index()]
            && robot.arm(arm).finger_links.contains(&link)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Cartesian chunk row (14: per arm 6 twist + jaw) with jaw targets `l`, `r`.
    fn row(l: f64, r: f64) -> Vec<f64> {
        let mut v = vec![0.0; 14];
        v[6] = l;
        v[13] = r;
        v
    }

    #[test]
    fn a_closing_jaw_allows_its_fingers_on_the_other_arms_object() {
        let robot = Robot::piper_dual().unwrap();
        let mut q = vec![0.0; robot.dof()];
        q[robot.arm(Arm::Left).gripper_dofs[0]] = 0.03;
        q[robot.arm(Arm::Right).gripper_dofs[0]] = 0.03;
        let rows = [row(0.03, 0.03), row(0.03, 0.02)];
        let a = AllowedContact::of_chunk(
            &robot,
            &q,
            rows.iter().map(Vec::as_slice),
            ChunkMode::Cartesian,
        );
        assert_eq!(a.fingers_on_object, [false, true]);
        // an opening jaw or one within the tolerance does not
        let rows = [row(0.035, 0.0295)];
        let a = AllowedContact::of_chunk(
            &robot,
            &q,
            rows.iter().map(Vec::as_slice),
            ChunkMode::Cartesian,
        );
        assert!(a.is_none());
    }

    #[test]
    fn only_finger_links_of_the_closing_arm_on_the_other_object() {
        let robot = Robot::piper_dual().unwrap();
        let fingers = &robot.arm(Arm::Right).finger_links;
        assert_eq!(fingers.len(), 2, "the PiPER has two finger links");
        let palm = robot.arm(Arm::Right).hand_links[0];
        assert!(!fingers.contains(&palm));
        let a = AllowedContact {
            fingers_on_object: [false, true],
            objects_joined: false,
        };
        for &f in fingers {
            assert!(a.allows(&robot, Arm::Right, f, Arm::Left));
            // not its own object, and not for the other arm's fingers
            assert!(!a.allows(&robot, Arm::Right, f, Arm::Right));
        }
        assert!(!a.allows(&robot, Arm::Right, palm, Arm::Left));
        for &f in &robot.arm(Arm::Left).finger_links {
            assert!(!a.allows(&robot, Arm::Left, f, Arm::Right));
        }
    }

    #[test]
    fn the_checker_drops_only_the_allowed_finger_pairs() {
        use crate::clearance::CollisionChecker;
        use crate::pipeline::scenario;
        use crate::robot::Shape;
        let robot = Robot::piper_dual().unwrap();
        let q = scenario::reach_pose();
        let poses = robot.fk_links(&q);
        // a small sphere held by the left arm, placed on a right finger link
        let finger = robot.arm(Arm::Right).finger_links[0];
        let left_tip = poses[robot.arm(Arm::Left).tip];
        let at = left_tip.inverse() * poses[finger];
        let mut c = CollisionChecker::new(robot.clone(), 0.0).unwrap();
        c.attach(Arm::Left, Shape::Sphere { radius: 0.004 }, at)
            .unwrap();
        let mut ws = c.workspace();
        let touching = c.clearance(&q, &mut ws).unwrap();
        assert!(touching.distance < 0.0, "{touching:?}");
        let (a, b) = touching.pair.clone().unwrap();
        assert!(a == "left_object" || b == "left_object", "{a} {b}");
        let pairs = c.pairs().count();
        // the right jaw closes on the left arm's object: its finger pairs are intended
        c.set_allowed_contact(AllowedContact {
            fingers_on_object: [false, true],
            objects_joined: false,
        })
        .unwrap();
        let finger_bodies = (0..c.num_bodies())
            .filter(|&i| robot.arm(Arm::Right).finger_links.contains(&c.body_link(i)))
            .count();
        assert!(finger_bodies >= 2);
        assert_eq!(c.pairs().count(), pairs - finger_bodies);
        let mut ws = c.workspace();
        let allowed = c.clearance(&q, &mut ws).unwrap();
        assert!(allowed.distance > 0.0, "{allowed:?}");
        // the left jaw closing does not allow it (the object is its own)
        c.set_allowed_contact(AllowedContact {
            fingers_on_object: [true, false],
            objects_joined: false,
        })
        .unwrap();
        let mut ws = c.workspace();
        assert!(c.clearance(&q, &mut ws).unwrap().distance < 0.0);
    }

    #[test]
    fn joined_objects_drop_only_the_object_pair() {
        use crate::clearance::{CollisionChecker, Owner};
        use crate::robot::Shape;
        use nalgebra::Isometry3;
        let mut c = CollisionChecker::new(Robot::piper_dual().unwrap(), 0.0).unwrap();
        for arm in Arm::BOTH {
            let pose = Isometry3::translation(0.0, 0.0, 0.05);
            let shape = Shape::Sphere { radius: 0.01 };
            c.attach(arm, shape, pose).unwrap();
        }
        let object_pairs = |c: &CollisionChecker| {
            c.pairs()
                .filter(|&(i, j)| {
                    matches!(c.body_owner(i), Owner::Object(_))
                        && matches!(c.body_owner(j), Owner::Object(_))
                })
                .count()
        };
        let (all, objects) = (c.pairs().count(), object_pairs(&c));
        assert_eq!(objects, 1);
        c.set_allowed_contact(AllowedContact {
            objects_joined: true,
            ..AllowedContact::NONE
        })
        .unwrap();
        assert_eq!(object_pairs(&c), 0);
        assert_eq!(
            c.pairs().count(),
            all - 1,
            "every arm-object pair stays checked"
        );
    }

    #[test]
    fn joint_rows_use_each_arms_gripper_joint() {
        let robot = Robot::piper_dual().unwrap();
        let mut q = vec![0.0; robot.dof()];
        let gl = robot.arm(Arm::Left).gripper_dofs[0];
        let gr = robot.arm(Arm::Right).gripper_dofs[0];
        q[gl] = 0.03;
        q[gr] = 0.03;
        let mut row = q.clone();
        row[gl] = 0.01;
        let a = AllowedContact::of_chunk(&robot, &q, [row.as_slice()], ChunkMode::Joint);
        assert_eq!(a.fingers_on_object, [true, false]);
    }
}
