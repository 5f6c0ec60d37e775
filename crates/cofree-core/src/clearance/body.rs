//! Compiled collision bodies: fast primitive, bounding sphere and motion-bound coefficients.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d_f64::shape::Shape as PShape;
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::robot::{Arm, Motion, Robot, Shape};

/// Who a body belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Owner {
    /// The fixed world part of the model (outside both arms).
    World,
    /// A link of an arm (hand included).
    Arm(Arm),
    /// An object grasped by an arm's gripper.
    Object(Arm),
}

/// The primitive a distance kernel works on.
#[derive(Clone)]
pub(crate) enum Prim {
    /// Sphere of radius `r` at the shape origin.
    Sphere { r: f64 },
    /// Capsule: segment from -half to +half along local Z, radius `r`.
    Capsule { half: f64, r: f64 },
    /// Any other convex shape, through parry's queries.
    General,
}

impl std::fmt::Debug for Prim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Prim::Sphere { r } => write!(f, "Sphere({r})"),
            Prim::Capsule { half, r } => write!(f, "Capsule({half}, {r})"),
            Prim::General => write!(f, "General"),
        }
    }
}

/// A collision body compiled for queries.
#[derive(Clone)]
pub(crate) struct Body {
    pub name: String,
    pub link: usize,
    pub owner: Owner,
    pub shape: Shape,
    /// Link frame -> primitive frame (cylinders rotated onto parry's Y axis).
    pub local: Isometry3<f64>,
    pub prim: Prim,
    /// The parry shape in the primitive frame (used by the general path).
    pub parry: Arc<dyn PShape>,
    /// Enclosing capsule in the primitive frame: segment from `-cap_axis` to `+cap_axis`,
    /// radius `cap_radius` (exact for spheres and capsules, a bound otherwise).
    pub cap_axis: Vector3<f64>,
    /// Radius of the enclosing capsule (m).
    pub cap_radius: f64,
    /// Bounding-sphere centre in the link frame.
    pub center: Point3<f64>,
    /// Bounding-sphere radius (m).
    pub radius: f64,
    /// The movable joints above the body, closest first (for the tight motion bound).
    pub chain: Vec<ChainJoint>,
}

impl std::fmt::Debug for Body {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Body")
            .field("name", &self.name)
            .field("link", &self.link)
            .field("owner", &self.owner)
            .field("prim", &self.prim)
            .field("radius", &self.radius)
            .finish_non_exhaustive()
    }
}

impl Body {
    /// A sphere or capsule: its exact distance is the cheap segment formula.
    #[inline]
    pub(crate) fn is_round(&self) -> bool {
        !matches!(self.prim, Prim::General)
    }

    pub(crate) fn new(
        robot: &Robot,
        name: String,
        link: usize,
        owner: Owner,
        shape: &Shape,
        local: Isometry3<f64>,
    ) -> Result<Body> {
        let prim = match *shape {
            Shape::Sphere { radius } => Prim::Sphere { r: radius },
            Shape::Capsule { radius, length } => Prim::Capsule {
                half: length / 2.0,
                r: radius,
            },
            _ => Prim::General,
        };
        let parry = shape.to_parry().ok_or_else(|| CoreError::InvalidArgument {
            what: "shape",
            message: format!("body `{name}`: degenerate convex hull"),
        })?;
        let prim_local = match shape {
            Shape::Cylinder { .. } => {
                local
                    * UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        std::f64::consts::FRAC_PI_2,
                    )
            }
            _ => local,
        };
        let (cap_axis, cap_radius) = match *shape {
            Shape::Sphere { radius } => (Vector3::zeros(), radius),
            Shape::Capsule { radius, length } => (Vector3::new(0.0, 0.0, length / 2.0), radius),
            // parry frame: the cylinder's axis is Y
            Shape::Cylinder { radius, length } => (Vector3::new(0.0, length / 2.0, 0.0), radius),
            Shape::Box { size } => {
                let h = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
                let k = (0..3).fold(0, |m, i| if h[i] > h[m] { i } else { m });
                let mut axis = Vector3::zeros();
                axis[k] = h[k];
                let r2: f64 = (0..3).filter(|&i| i != k).map(|i| h[i] * h[i]).sum();
                (axis, r2.sqrt())
            }
            Shape::ConvexHull { .. } => (Vector3::zeros(), shape.bounding_radius()),
        };
        let c = shape.bounding_center();
        let center = local * Point3::new(c[0], c[1], c[2]);
        let radius = shape.bounding_radius();
        let chain = motion_chain(robot, link, center.coords.norm() + radius);
        Ok(Body {
            name,
            link,
            owner,
            shape: shape.clone(),
            local: prim_local,
            prim,
            parry,
            cap_axis,
            cap_radius,
            center,
            radius,
            chain,
        })
    }
}

/// One movable ancestor joint of a body, closest to the body first.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ChainJoint {
    /// The link the joint moves (its frame holds the joint axis through its origin).
    pub link: usize,
    /// Degree of freedom and |multiplier|.
    pub dof: usize,
    pub gain: f64,
    /// Joint axis in the link frame; None for a prismatic joint.
    pub axis: Option<Vector3<f64>>,
    /// Static bound (m per unit of the joint) on the motion of any body point.
    pub coef: f64,
}

/// For every movable ancestor joint of `link`, an upper bound on how far a point of a body on
/// `link` (within `extent` m of the link origin) moves per unit of that joint's value.
fn motion_chain(robot: &Robot, link: usize, extent: f64) -> Vec<ChainJoint> {
    let mut out = Vec::new();
    // distance from the current ancestor's frame origin to any body point, bounded by the sum
    // of the fixed offsets below it (+ prismatic travel) + extent
    let mut below = extent;
    let mut k = Some(link);
    while let Some(i) = k {
        let node = &robot.links[i];
        if let Some(d) = node.dof {
            let m = d.multiplier.abs();
            let (coef, axis) = match node.motion {
                Motion::Revolute(a) => (m * below, Some(a.into_inner())),
                Motion::Prismatic(_) => (m, None),
                Motion::Fixed => (0.0, None),
            };
            out.push(ChainJoint {
                link: i,
                dof: d.dof,
                gain: m,
                axis,
                coef,
            });
            if let Motion::Prismatic(_) = node.motion {
                let j = &robot.joints[d.dof];
                below += m * j.lower.abs().max(j.upper.abs()) + d.offset.abs();
            }
        }
        below += node.origin.translation.vector.norm();
        k = node.parent;
    }
    out
}

impl Body {
    /// Motion bound (m) of any point of the body over the linear joint motion `|dq|` from
    /// the configuration whose link poses are `poses`: each joint contributes `|dq_j|` times
    /// the body's actual distance from the joint axis at the start, widened by the motion
    /// the joints between it and the body can add during the interval. Tighter than the
    /// static `reach` bound, which uses the chain's full length.
    ///
    /// `c` is the body's bounding-sphere centre at `poses` ([`Snapshot::center`]) and
    /// `axes[l]` the world axis of link `l`'s revolute joint at `poses`
    /// ([`ChainJoint::axis`] rotated by `poses[l]`); both are shared by every body, so the
    /// caller computes them once per configuration.
    ///
    /// [`Snapshot::center`]: super::checker::Snapshot::center
    #[inline]
    pub(crate) fn tight_motion(
        &self,
        c: &Point3<f64>,
        poses: &[Isometry3<f64>],
        axes: &[Vector3<f64>],
        dq: &[f64],
    ) -> f64 {
        let mut downstream = 0.0;
        let mut total = 0.0;
        for cj in &self.chain {
            let dqj = dq[cj.dof] * cj.gain;
            if dqj == 0.0 {
                continue;
            }
            match cj.axis {
                Some(_) => {
                    let aw = &axes[cj.link];
                    let rho = (c - Point3::from(poses[cj.link].translation.vector))
                        .cross(aw)
                        .norm();
                    total += dqj * (rho + self.radius + downstream);
                }
                None => total += dqj,
            }
            downstream += dqj * cj.coef;
        }
        total
    }
}

/// The revolute joints the bodies' motion bounds use: (link, joint axis in the link frame),
/// each link once, in link order.
pub(crate) fn chain_axes(bodies: &[Body]) -> Vec<(usize, Vector3<f64>)> {
    let mut out: Vec<(usize, Vector3<f64>)> = bodies
        .iter()
        .flat_map(|b| b.chain.iter())
        .filter_map(|cj| cj.axis.map(|a| (cj.link, a)))
        .collect();
    out.sort_by_key(|&(l, _)| l);
    out.dedup_by_key(|&mut (l, _)| l);
    out
}
