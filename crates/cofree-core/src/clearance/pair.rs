//! Signed distance between two placed bodies.
//!
//! Sphere and capsule pairs use the exact segment-segment closest points (parry's
//! `closest_points_segment_segment_with_locations_nD`) minus the radii: exact, signed, and
//! about 20x cheaper than the generic path. Every other pair goes through parry's
//! `query::contact`, whose `dist` is signed (negative = penetration depth).

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::{Pose, Rot3, Vector as PVec};
use parry3d_f64::query;
use parry3d_f64::shape::SegmentPointLocation;

use super::body::{Body, Prim};

/// The signed distance of a pair with its witness points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PairDistance {
    /// Signed distance (m) before the inflation margin.
    pub dist: f64,
    /// Witness point on the first body (world, m).
    pub p1: Point3<f64>,
    /// Witness point on the second body (world, m).
    pub p2: Point3<f64>,
    /// Unit normal from the first body towards the second (world).
    pub normal: Vector3<f64>,
}

/// A body placed in the world for one configuration.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Placed {
    /// World pose of the primitive frame.
    pub pose: Isometry3<f64>,
    /// Segment end points for spheres (a == b) and capsules (world).
    pub a: Point3<f64>,
    /// Second end point.
    pub b: Point3<f64>,
}

impl Placed {
    #[inline]
    pub(crate) fn new(body: &Body, link_pose: &Isometry3<f64>) -> Placed {
        let pose = link_pose * body.local;
        let (a, b) = match body.prim {
            Prim::Sphere { .. } => {
                let c = Point3::from(pose.translation.vector);
                (c, c)
            }
            Prim::Capsule { half, .. } => {
                let axis = pose.rotation * Vector3::new(0.0, 0.0, half);
                let c = Point3::from(pose.translation.vector);
                (c - axis, c + axis)
            }
            Prim::General => {
                let c = Point3::from(pose.translation.vector);
                (c, c)
            }
        };
        Placed { pose, a, b }
    }
}

#[inline]
fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(PVec::new(t.x, t.y, t.z), Rot3::from_xyzw(q.i, q.j, q.k, q.w))
}

#[inline]
fn pvec(p: &Point3<f64>) -> PVec {
    PVec::new(p.x, p.y, p.z)
}

#[inline]
fn loc_param(l: SegmentPointLocation) -> f64 {
    match l {
        SegmentPointLocation::OnVertex(0) => 0.0,
        SegmentPointLocation::OnVertex(_) => 1.0,
        SegmentPointLocation::OnEdge(w) => w[1],
    }
}

/// Exact signed distance of two segment-swept spheres (radii `r1`, `r2`).
#[inline]
pub(crate) fn segment_pair(
    a1: &Point3<f64>,
    b1: &Point3<f64>,
    r1: f64,
    a2: &Point3<f64>,
    b2: &Point3<f64>,
    r2: f64,
) -> PairDistance {
    let (pa1, pb1, pa2, pb2) = (pvec(a1), pvec(b1), pvec(a2), pvec(b2));
    let (l1, l2) = query::details::closest_points_segment_segment_with_locations_nD(
        (&pa1, &pb1),
        (&pa2, &pb2),
    );
    let s = loc_param(l1);
    let t = loc_param(l2);
    let c1 = a1 + (b1 - a1) * s;
    let c2 = a2 + (b2 - a2) * t;
    let d = c2 - c1;
    let len = d.norm();
    let normal = if len > 1e-12 {
        d / len
    } else {
        // Coincident axes: any direction orthogonal to the first segment separates.
        let axis = b1 - a1;
        let trial = if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let n = trial - axis * (axis.dot(&trial) / axis.norm_squared().max(1e-300));
        n.try_normalize(1e-12).unwrap_or(Vector3::z())
    };
    PairDistance {
        dist: len - r1 - r2,
        p1: c1 + normal * r1,
        p2: c2 - normal * r2,
        normal,
    }
}

/// Signed distance of two placed bodies. Returns `Ok(None)` when the general path proves the
/// distance exceeds `cutoff` (m); sphere/capsule pairs always return a value.
pub(crate) fn pair_distance(
    b1: &Body,
    p1: &Placed,
    b2: &Body,
    p2: &Placed,
    cutoff: f64,
) -> Result<Option<PairDistance>, String> {
    let round = |p: &Prim| match *p {
        Prim::Sphere { r } => Some(r),
        Prim::Capsule { r, .. } => Some(r),
        Prim::General => None,
    };
    if let (Some(r1), Some(r2)) = (round(&b1.prim), round(&b2.prim)) {
        return Ok(Some(segment_pair(&p1.a, &p1.b, r1, &p2.a, &p2.b, r2)));
    }
    let c = query::contact(
        &to_pose(&p1.pose),
        b1.parry.as_ref(),
        &to_pose(&p2.pose),
        b2.parry.as_ref(),
        cutoff.max(0.0),
    )
        .map_err(|e| format!("{e:?}"))?;
    Ok(c.map(|c| {
        let n = Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z);
        PairDistance {
            dist: c.dist,
            p1: Point3::new(c.point1.x, c.point1.y, c.point1.z),
            p2: Point3::new(c.point2.x, c.point2.y, c.point2.z),
            normal: n,
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_capsules() {
        let d = segment_pair(
            &Point3::new(0.0, 0.0, 0.0),
            &Point3::new(1.0, 0.0, 0.0),
            0.1,
            &Point3::new(0.0, 0.5, 0.0),
            &Point3::new(1.0, 0.5, 0.0),
            0.1,
        );
        assert!((d.dist - 0.3).abs() < 1e-12);
        assert!((d.normal - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn overlapping_spheres_are_negative() {
        let c = Point3::new(0.0, 0.0, 0.0);
        let e = Point3::new(0.05, 0.0, 0.0);
        let d = segment_pair(&c, &c, 0.1, &e, &e, 0.1);
        assert!((d.dist + 0.15).abs() < 1e-12);
    }

    #[test]
    fn coincident_centres_have_a_normal() {
        let c = Point3::new(0.0, 0.0, 0.0);
        let d = segment_pair(&c, &c, 0.1, &c, &c, 0.2);
        assert!((d.dist + 0.3).abs() < 1e-12);
        assert!((d.normal.norm() - 1.0).abs() < 1e-12);
    }
}
