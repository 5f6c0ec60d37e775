//! The sliding join of two held objects declared joined ([`JoinConfig`]): where it was made,
//! how far a configuration has left it, and the first-order projection of a configuration
//! (and so of a candidate's joint trajectory) back onto it.
//!
//! A cap on its pen may slide off along the pen's axis and turn about it; anything else
//! (the cap pushed across the axis, or tilted) jams it. The two grasps of one tool in mid
//! hand-over are bound the same way. The join is kept in the two tool (tip) frames: the
//! pose of the right tip in the left tip's frame when the join was made, and the common
//! axis in the left tip's frame. A configuration deviates from it by the part of the
//! relative translation across the axis and the part of the relative rotation that tilts
//! the axis; the projection takes the translation half from each arm and the tilt from the
//! right arm, through each arm's damped Jacobian pseudo-inverse.

use nalgebra::{Isometry3, Point3, Unit, Vector3, Vector6};

use crate::clearance::{AttachedObject, CLOSING_M};
use crate::kinematics::linearized::tip_pinv;
use crate::kinematics::{Infeasibility, Trajectory};
use crate::pipeline::JoinConfig;
use crate::robot::{Arm, MAX_ARM_JOINTS, Robot, Shape};

/// A sliding join between the objects the two grippers hold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Join {
    /// Pose of the right tip in the left tip's frame when the join was made.
    reference: Isometry3<f64>,
    /// The common axis, in the left tip's frame.
    axis: Unit<Vector3<f64>>,
    /// Each gripper's opening when the join was made (m; None for an arm without one).
    jaws: [Option<f64>; 2],
}

/// Squared damping of the projection's pseudo-inverses (0.03, that of the pipeline's IK): a
/// correction near a wrist singularity stays small instead of spinning the wrist.
const DAMPING_SQ: f64 = 9e-4;

/// The axis of a cylinder or capsule in its holder's tip frame: a point on it, its
/// direction and the shape's radius. None for other shapes.
fn axis_of(o: &AttachedObject) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let radius = match o.shape {
        Shape::Cylinder { radius, .. } | Shape::Capsule { radius, .. } => radius,
        _ => return None,
    };
    Some((
        o.pose.translation.vector,
        o.pose.rotation * Vector3::z(),
        radius,
    ))
}

impl Join {
    /// The join the two declared objects make at configuration `q`: both lie along an axis,
    /// their axes are parallel within `cfg.max_axis_angle` and the right object's centre
    /// lies within the sum of their radii of the left one's axis; the join's axis is the
    /// mean of the two. None otherwise.
    pub(super) fn make(
        robot: &Robot,
        q: &[f64],
        objects: &[Option<AttachedObject>; 2],
        cfg: &JoinConfig,
    ) -> Option<Join> {
        let (pa, da, ra) = axis_of(objects[0].as_ref()?)?;
        let (pb, db, rb) = axis_of(objects[1].as_ref()?)?;
        let [tl, tr] = robot.ee_poses(q);
        let rel = tl.inverse() * tr;
        let db = rel.rotation * db;
        let pb = rel * Point3::from(pb);
        if da.angle(&db).min(da.angle(&-db)) > cfg.max_axis_angle {
            return None;
        }
        let off = pb.coords - pa;
        let across = off - da * off.dot(&da);
        if across.norm().is_nan() || across.norm() > ra + rb {
            return None;
        }
        // both declared axes estimate the one line: their mean halves the variance of a
        // perception error in either (a pull along a mis-estimated axis walks the cap
        // sideways by the error's sine per metre of pull)
        let db = if da.dot(&db) < 0.0 { -db } else { db };
        Some(Join {
            reference: rel,
            axis: Unit::new_normalize(da + db),
            jaws: robot.gripper_openings(q),
        })
    }

    /// Whether either gripper in `q` has opened by more than [`CLOSING_M`] since the join
    /// was made (it lets go: the two are no longer bound).
    pub(super) fn released(&self, robot: &Robot, q: &[f64]) -> bool {
        robot
            .gripper_openings(q)
            .iter()
            .zip(&self.jaws)
            .any(|(now, then)| matches!((now, then), (Some(n), Some(t)) if *n > *t + CLOSING_M))
    }

    /// Whether the join still holds at configuration `q`, `(lateral, tilt)` off it
    /// ([`measure`](Self::measure)): no gripper has let go and the two are within the
    /// projection's reach of it.
    pub(super) fn holds(
        &self,
        robot: &Robot,
        q: &[f64],
        (lateral, tilt): (f64, f64),
        cfg: &JoinConfig,
    ) -> bool {
        !self.released(robot, q) && lateral <= cfg.reach_lateral && tilt <= cfg.reach_tilt
    }

    /// The deviation of the tip poses from the join, in the left tip's frame: the relative
    /// translation across the axis (m) and the rotation vector of the relative tilt (rad).
    fn deviation(&self, tips: &[Isometry3<f64>; 2]) -> (Vector3<f64>, Vector3<f64>) {
        let rel = tips[0].inverse() * tips[1];
        let a = self.axis.into_inner();
        let dt = rel.translation.vector - self.reference.translation.vector;
        let lateral = dt - a * dt.dot(&a);
        let w = (rel.rotation * self.reference.rotation.inverse()).scaled_axis();
        let tilt = w - a * w.dot(&a);
        (lateral, tilt)
    }

    /// How far configuration `q` has left the join: across the axis (m) and tilt (rad).
    pub(super) fn measure(&self, robot: &Robot, q: &[f64]) -> (f64, f64) {
        let (l, t) = self.deviation(&robot.ee_poses(q));
        (l.norm(), t.norm())
    }

    /// Projects configuration `q` (in place) onto the join: Gauss-Newton steps in which each
    /// arm takes half of the translation across the axis back and the right arm the tilt,
    /// until what is left is within a tenth of `cfg`'s tolerances (at most 3 steps), then
    /// clamped to the joint limits. `poses` is scratch. Returns the deviation left before the
    /// clamp (m, rad) and whether the projection left a joint outside its limits.
    pub(super) fn project_config(
        &self,
        robot: &Robot,
        q: &mut [f64],
        poses: &mut Vec<Isometry3<f64>>,
        cfg: &JoinConfig,
    ) -> (f64, f64, bool) {
        let mut tips = robot.ee_poses(q);
        let mut cols = [[0.0; 6]; MAX_ARM_JOINTS];
        for _ in 0..3 {
            let (lateral, tilt) = self.deviation(&tips);
            if lateral.norm() <= 0.1 * cfg.lateral && tilt.norm() <= 0.1 * cfg.tilt {
                break;
            }
            let rot = tips[0].rotation;
            let e_pos = rot * lateral;
            let e_rot = rot * tilt;
            poses.resize(robot.num_links(), Isometry3::identity());
            robot.fk_links_into(q, poses);
            let twists = [
                Vector6::new(0.5 * e_pos.x, 0.5 * e_pos.y, 0.5 * e_pos.z, 0.0, 0.0, 0.0),
                Vector6::new(
                    -0.5 * e_pos.x,
                    -0.5 * e_pos.y,
                    -0.5 * e_pos.z,
                    -e_rot.x,
                    -e_rot.y,
                    -e_rot.z,
                ),
            ];
            for (arm, twist) in Arm::BOTH.into_iter().zip(twists) {
                let dq = tip_pinv(robot, arm, poses, &mut cols, DAMPING_SQ) * twist;
                for (k, &d) in robot.arm(arm).joint_dofs.iter().enumerate().take(6) {
                    q[d] += dq[k];
                }
            }
            tips = robot.ee_poses(q);
        }
        let (lateral, tilt) = self.deviation(&tips);
        let mut outside = false;
        for (v, j) in q.iter_mut().zip(robot.joints()) {
            outside |= *v < j.lower || *v > j.upper;
            *v = v.clamp(j.lower, j.upper);
        }
        (lateral.norm(), tilt.norm(), outside)
    }

    /// Projects the waypoints of `traj` onto the join ([`project_config`](Self::project_config))
    /// up to the first one where a gripper lets go. A waypoint that the projection leaves
    /// more than `cfg.lateral` across the axis or `cfg.tilt` tilted, or outside a joint's
    /// limits, makes the trajectory infeasible (unless it already is).
    pub(super) fn project(
        &self,
        robot: &Robot,
        traj: &mut Trajectory,
        poses: &mut Vec<Isometry3<f64>>,
        cfg: &JoinConfig,
    ) {
        let dof = robot.dof();
        for s in 0..traj.steps {
            let q = &mut traj.q[s * dof..(s + 1) * dof];
            if self.released(robot, q) {
                break;
            }
            let (lateral, tilt, outside) = self.project_config(robot, q, poses, cfg);
            if traj.infeasible.is_none() && (lateral > cfg.lateral || tilt > cfg.tilt || outside) {
                traj.infeasible = Some(Infeasibility::JoinViolated {
                    step: s,
                    lateral,
                    tilt,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::scenario;
    use nalgebra::UnitQuaternion;

    fn cylinder(radius: f64, length: f64, pose: Isometry3<f64>) -> Option<AttachedObject> {
        Some(AttachedObject {
            shape: Shape::Cylinder { radius, length },
            pose,
        })
    }

    /// At configuration `q`: a pen along the left tip's z axis, 5 cm out, and a right object
    /// whose axis is the left tip's z axis turned by `angle` about the left tip's x axis,
    /// centred `out` m along the left tip's z axis (expressed in the right tip's frame).
    fn objects(robot: &Robot, q: &[f64], angle: f64, out: f64) -> [Option<AttachedObject>; 2] {
        let tips = robot.ee_poses(q);
        let rel = tips[0].inverse() * tips[1];
        let dir = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle) * Vector3::z();
        let along = rel.rotation.inverse() * dir;
        let rot = UnitQuaternion::rotation_between(&Vector3::z(), &along)
            .unwrap_or_else(UnitQuaternion::identity);
        let centre = rel.inverse() * Point3::new(0.0, 0.0, out);
        [
            cylinder(0.005, 0.1, Isometry3::translation(0.0, 0.0, 0.05)),
            cylinder(
                0.008,
                0.04,
                Isometry3::from_parts(centre.coords.into(), rot),
            ),
        ]
    }

    #[test]
    fn projection_takes_a_drift_across_the_axis_back_and_leaves_the_slide() {
        let robot = Robot::piper_dual().unwrap();
        let q0 = scenario::reach_pose();
        let join = Join::make(
            &robot,
            &q0,
            &objects(&robot, &q0, 0.0, 0.05),
            &JoinConfig::default(),
        )
        .unwrap();
        assert!(join.measure(&robot, &q0).0 < 1e-12);
        // the right arm's first joints move a little: the right tip leaves the axis
        let right = robot.arm(Arm::Right).joint_dofs.clone();
        let mut q = q0.clone();
        q[right[0]] += 0.03;
        q[right[1]] -= 0.03;
        let (before, _) = join.measure(&robot, &q);
        assert!(before > 0.002, "{before}");
        let mut poses = Vec::new();
        let (lateral, tilt, _) =
            join.project_config(&robot, &mut q, &mut poses, &JoinConfig::default());
        let left = (lateral, tilt);
        assert!(left.0 < 2e-4 && left.1 < 5e-3, "{before} -> {left:?}");
        assert!(join.measure(&robot, &q) == left);
        // sliding along the axis is free: the right tip moved 1 cm along it (IK) stays on
        // the join, and the projection leaves it there
        let tips = robot.ee_poses(&q0);
        let a = tips[0].rotation * Vector3::z();
        let target = Isometry3::from_parts(
            (tips[1].translation.vector + 0.01 * a).into(),
            tips[1].rotation,
        );
        let (lo, hi): (Vec<f64>, Vec<f64>) = right
            .iter()
            .map(|&d| (robot.joints()[d].lower, robot.joints()[d].upper))
            .unzip();
        let mut slid = q0.clone();
        let cfg = crate::kinematics::IkConfig::default();
        let mut ik = crate::kinematics::IkScratch::new(&robot);
        assert!(
            robot
                .solve_ik(Arm::Right, &target, &mut slid, &lo, &hi, &cfg, &mut ik)
                .converged
        );
        let (l, t) = join.measure(&robot, &slid);
        assert!(l < 2e-4 && t < 2e-3, "{l} {t}");
        let moved = slid.clone();
        join.project_config(&robot, &mut slid, &mut poses, &JoinConfig::default());
        let tip = |q: &[f64]| robot.ee_poses(q)[1].translation.vector;
        assert!((tip(&slid) - tip(&moved)).norm() < 3e-4);
    }

    #[test]
    fn objects_across_each_other_or_apart_make_no_join() {
        let robot = Robot::piper_dual().unwrap();
        let q0 = scenario::reach_pose();
        let cfg = JoinConfig::default();
        assert!(Join::make(&robot, &q0, &objects(&robot, &q0, 0.1, 0.05), &cfg).is_some());
        // axes 30 degrees apart
        assert!(Join::make(&robot, &q0, &objects(&robot, &q0, 0.52, 0.05), &cfg).is_none());
        // not a shape with an axis
        let mut o = objects(&robot, &q0, 0.0, 0.05);
        o[0] = Some(AttachedObject {
            shape: Shape::Box {
                size: [0.02, 0.02, 0.02],
            },
            pose: Isometry3::identity(),
        });
        assert!(Join::make(&robot, &q0, &o, &cfg).is_none());
        // parallel, but beside each other (2 cm off the axis)
        let mut o = objects(&robot, &q0, 0.0, 0.05);
        if let Some(b) = o[1].as_mut() {
            let tips = robot.ee_poses(&q0);
            let rel = tips[0].inverse() * tips[1];
            let shift = rel.rotation.inverse() * Vector3::new(0.02, 0.0, 0.0);
            b.pose.translation.vector += shift;
        }
        assert!(Join::make(&robot, &q0, &o, &cfg).is_none());
        // one gripper empty
        let mut o = objects(&robot, &q0, 0.0, 0.05);
        o[1] = None;
        assert!(Join::make(&robot, &q0, &o, &cfg).is_none());
    }
}
