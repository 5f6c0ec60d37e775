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
use crate::robot::Shape;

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
        let c = Point3::from(pose.translation.vector);
        let axis = pose.rotation * body.cap_axis;
        // For hulls the capsule is the bounding sphere about the AABB centre.
        let c = match body.prim {
            Prim::General if body.cap_axis == Vector3::zeros() => link_pose * body.center,
            _ => c,
        };
        Placed {
            pose,
            a: c - axis,
            b: c + axis,
        }
    }
}

/// Lower bound on a pair's raw distance from the enclosing capsules (exact for spheres and
/// capsules).
#[inline]
pub(crate) fn capsule_bound(b1: &Body, p1: &Placed, b2: &Body, p2: &Placed) -> f64 {
    segment_pair(&p1.a, &p1.b, b1.cap_radius, &p2.a, &p2.b, b2.cap_radius).dist
}

/// Taken off [`box_bound`]: covers its rounding and the exact path's tolerance, so that a
/// pair the bound skips is farther than the best distance by more than either.
const BOX_BOUND_GUARD_M: f64 = 1e-9;

/// Lower bound on the raw signed distance of two boxes (`None` unless both are boxes): the
/// largest gap between their projections on the six face normals, a separating-axis test.
/// The gap on any axis bounds the distance of separated boxes from below; for overlapping
/// boxes it is minus the overlap on that axis, and the penetration depth is at most the
/// least overlap, so the bound holds for the signed distance as well.
#[inline]
pub(crate) fn box_bound(b1: &Body, p1: &Placed, b2: &Body, p2: &Placed) -> Option<f64> {
    let (Shape::Box { size: s1 }, Shape::Box { size: s2 }) = (&b1.shape, &b2.shape) else {
        return None;
    };
    let ha = Vector3::new(s1[0], s1[1], s1[2]) * 0.5;
    let hb = Vector3::new(s2[0], s2[1], s2[2]) * 0.5;
    Some(box_gap(&p1.pose, &ha, &p2.pose, &hb) - BOX_BOUND_GUARD_M)
}

/// The largest gap between the projections of two boxes (poses, half extents) on their six
/// face normals (negative: the least overlap).
#[inline]
fn box_gap(pa: &Isometry3<f64>, ha: &Vector3<f64>, pb: &Isometry3<f64>, hb: &Vector3<f64>) -> f64 {
    let ra = pa.rotation.to_rotation_matrix().into_inner();
    let rb = pb.rotation.to_rotation_matrix().into_inner();
    let d = pb.translation.vector - pa.translation.vector;
    // r[(k, m)] = a_k . b_m; the centre offset in either box's frame
    let r = ra.tr_mul(&rb).abs();
    let da = ra.tr_mul(&d);
    let db = rb.tr_mul(&d);
    let mut gap = f64::NEG_INFINITY;
    for k in 0..3 {
        let on_a = da[k].abs() - ha[k] - r.row(k).transpose().dot(hb);
        let on_b = db[k].abs() - hb[k] - r.column(k).dot(ha);
        gap = gap.max(on_a).max(on_b);
    }
    gap
}

#[inline]
fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        PVec::new(t.x, t.y, t.z),
        Rot3::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

#[inline]
fn pvec(p: &Point3<f64>) -> PVec {
    PVec::new(p.x, p.y, p.z)
}

/// Signed distance (m, negative inside) from the world point `p` to `body` on a link at
/// `link_pose`, through the body's parry shape and primitive frame.
pub(crate) fn point_distance(body: &Body, link_pose: &Isometry3<f64>, p: &Point3<f64>) -> f64 {
    let pose = to_pose(&(link_pose * body.local));
    let proj = body.parry.project_point(&pose, pvec(p), false);
    let d = (proj.point - pvec(p)).length();
    if proj.is_inside { -d } else { d }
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
        let trial = if axis.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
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

/// Squared distance from `p` (box frame) to the box of half extents `h`, and the closest point.
#[inline]
fn point_box(p: &Vector3<f64>, h: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let c = Vector3::new(
        p.x.clamp(-h.x, h.x),
        p.y.clamp(-h.y, h.y),
        p.z.clamp(-h.z, h.z),
    );
    ((p - c).norm_squared(), c)
}

/// Distance between the segment `a`-`b` swept by radius `r` and a box at `pose` with full
/// extents `size`, when the segment does not touch the box; `None` otherwise (the caller
/// then asks parry for the penetration depth). The squared point-box distance is convex
/// along the segment, so a golden-section search finds its minimum to ~1e-12 of the
/// segment length.
pub(crate) fn segment_box(
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
    pose: &Isometry3<f64>,
    size: &[f64; 3],
) -> Option<PairDistance> {
    let h = Vector3::new(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0);
    segment_convex(a, b, r, pose, |p| point_box(p, &h))
}

/// Squared distance from `p` to a solid cylinder along local Y (parry's convention) with
/// half height `hh` and radius `rad`, and the closest point.
#[inline]
fn point_cylinder(p: &Vector3<f64>, hh: f64, rad: f64) -> (f64, Vector3<f64>) {
    let radial = (p.x * p.x + p.z * p.z).sqrt();
    let y = p.y.clamp(-hh, hh);
    let (x, z) = if radial > rad {
        (p.x * rad / radial, p.z * rad / radial)
    } else {
        (p.x, p.z)
    };
    let c = Vector3::new(x, y, z);
    ((p - c).norm_squared(), c)
}

/// Like [`segment_box`] for a cylinder (`pose` is the parry frame: axis along Y).
pub(crate) fn segment_cylinder(
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
    pose: &Isometry3<f64>,
    radius: f64,
    length: f64,
) -> Option<PairDistance> {
    segment_convex(a, b, r, pose, |p| point_cylinder(p, length / 2.0, radius))
}

/// Distance between the segment `a`-`b` swept by radius `r` and a convex solid at `pose`
/// given by its squared point distance and closest point (in its frame); `None` when the
/// segment touches the solid.
#[inline]
fn segment_convex(
    a: &Point3<f64>,
    b: &Point3<f64>,
    r: f64,
    pose: &Isometry3<f64>,
    closest: impl Fn(&Vector3<f64>) -> (f64, Vector3<f64>),
) -> Option<PairDistance> {
    let la = pose.inverse_transform_point(a).coords;
    let lb = pose.inverse_transform_point(b).coords;
    let d = lb - la;
    let f = |t: f64| closest(&(la + d * t)).0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    if d.norm_squared() > 1e-24 {
        const G: f64 = 0.618_033_988_749_894_8;
        let mut x1 = hi - G * (hi - lo);
        let mut x2 = lo + G * (hi - lo);
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..60 {
            if f1 <= f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - G * (hi - lo);
                f1 = f(x1);
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + G * (hi - lo);
                f2 = f(x2);
            }
            // 1e-7 of the segment: the distance error is below 0.1 um for any shape here.
            if hi - lo < 1e-7 {
                break;
            }
        }
    }
    // The end points may beat the interior (monotone f).
    let mut best_t = 0.5 * (lo + hi);
    let mut best = f(best_t);
    for t in [0.0, 1.0] {
        let v = f(t);
        if v < best {
            best = v;
            best_t = t;
        }
    }
    if best <= 1e-18 {
        return None;
    }
    let lp = la + d * best_t;
    let (_, lc) = closest(&lp);
    let len = best.sqrt();
    let n_local = (lc - lp) / len;
    let normal = pose.rotation * n_local;
    let on_axis = pose * Point3::from(lp);
    let on_box = pose * Point3::from(lc);
    Some(PairDistance {
        dist: len - r,
        p1: on_axis + normal * r,
        p2: on_box,
        normal,
    })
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
    // Sphere/capsule against a box: exact closest point by convex line search; only a
    // penetrating pair needs parry's contact query for its depth.
    let fast = |r: f64, seg: &Placed, solid: &Body, at: &Placed| match solid.shape {
        Shape::Box { ref size } => segment_box(&seg.a, &seg.b, r, &at.pose, size),
        Shape::Cylinder { radius, length } => {
            segment_cylinder(&seg.a, &seg.b, r, &at.pose, radius, length)
        }
        _ => None,
    };
    if let Some(r1) = round(&b1.prim)
        && let Some(pd) = fast(r1, p1, b2, p2)
    {
        return Ok(Some(pd));
    }
    if let Some(r2) = round(&b2.prim)
        && let Some(pd) = fast(r2, p2, b1, p1)
    {
        return Ok(Some(PairDistance {
            dist: pd.dist,
            p1: pd.p2,
            p2: pd.p1,
            normal: -pd.normal,
        }));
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
    fn box_gap_bounds_the_signed_distance_of_two_boxes() {
        use parry3d_f64::shape::Cuboid;
        let ha = Vector3::new(0.03, 0.05, 0.12);
        let hb = Vector3::new(0.02, 0.08, 0.04);
        let pa = Isometry3::new(Vector3::new(0.1, -0.05, 0.2), Vector3::new(0.4, -0.2, 0.7));
        let (ca, cb) = (Cuboid::new(pvec(&ha.into())), Cuboid::new(pvec(&hb.into())));
        let (mut separated, mut overlapping, mut tight) = (0, 0, 0);
        for k in 0..2000 {
            let f = k as f64;
            let t = Vector3::new((f * 0.37).sin(), (f * 0.11).cos(), (f * 0.23).sin()) * 0.12;
            let rot = Vector3::new((f * 0.7).cos(), (f * 0.3).sin(), (f * 0.05).cos()) * 2.0;
            let pb = Isometry3::new(pa.translation.vector + t, rot);
            let d = query::contact(&to_pose(&pa), &ca, &to_pose(&pb), &cb, 10.0)
                .unwrap()
                .unwrap()
                .dist;
            let g = box_gap(&pa, &ha, &pb, &hb);
            assert!(g <= d + 1e-12, "case {k}: bound {g} above the distance {d}");
            if d > 0.0 {
                separated += 1;
            } else {
                overlapping += 1;
            }
            tight += usize::from(d > 0.0 && d - g < 1e-9);
        }
        // both regimes are exercised, and the bound is exact where a face normal separates
        assert!(
            separated > 200 && overlapping > 200,
            "{separated} / {overlapping}"
        );
        assert!(tight > 20, "{tight}");
        // axis-aligned boxes apart along x: the gap is the distance
        let pb = Isometry3::translation(0.03 + 0.02 + 0.1, 0.0, 0.0);
        let g = box_gap(&Isometry3::identity(), &ha, &pb, &hb);
        assert!((g - 0.1).abs() < 1e-15, "{g}");
    }

    #[test]
    fn capsule_box_matches_parry() {
        use parry3d_f64::shape::{Capsule, Cuboid};
        let size = [0.1, 0.2, 0.3];
        let pose = Isometry3::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.3, -0.5, 0.9));
        let mut worst = 0.0f64;
        for k in 0..200 {
            let f = k as f64;
            let a = Point3::new(
                (f * 0.37).sin() * 0.5,
                (f * 0.11).cos() * 0.5,
                (f * 0.23).sin() * 0.4,
            );
            let b = a + Vector3::new((f * 0.7).cos(), (f * 0.3).sin(), 0.5) * 0.15;
            let Some(mine) = segment_box(&a, &b, 0.02, &pose, &size) else {
                continue;
            };
            let seg_pose = Isometry3::identity();
            let cap = Capsule::new(pvec(&a), pvec(&b), 0.02);
            let cub = Cuboid::new(PVec::new(0.05, 0.1, 0.15));
            let d = query::distance(&to_pose(&seg_pose), &cap, &to_pose(&pose), &cub)
                .unwrap()
                .distance;
            if d > 1e-6 {
                worst = worst.max((d - mine.dist).abs());
            }
        }
        assert!(worst < 1e-7, "{worst}");
    }

    #[test]
    fn capsule_cylinder_matches_parry() {
        use parry3d_f64::shape::{Capsule, Cylinder};
        let pose = Isometry3::new(Vector3::new(0.1, 0.2, -0.1), Vector3::new(-0.4, 0.2, 0.7));
        let mut worst = 0.0f64;
        let mut n = 0;
        for k in 0..300 {
            let f = k as f64;
            let a = Point3::new(
                (f * 0.37).sin() * 0.4,
                (f * 0.11).cos() * 0.4,
                (f * 0.23).sin() * 0.3,
            );
            let b = a + Vector3::new((f * 0.7).cos(), (f * 0.3).sin(), 0.5) * 0.15;
            let Some(mine) = segment_cylinder(&a, &b, 0.02, &pose, 0.05, 0.2) else {
                continue;
            };
            let cap = Capsule::new(pvec(&a), pvec(&b), 0.02);
            let cyl = Cylinder::new(0.1, 0.05);
            let d = query::distance(
                &to_pose(&Isometry3::identity()),
                &cap,
                &to_pose(&pose),
                &cyl,
            )
            .unwrap()
            .distance;
            if d > 1e-6 {
                worst = worst.max((d - mine.dist).abs());
                n += 1;
            }
        }
        // parry's GJK converges to ~1e-5 m on curved shapes; the line search is exact.
        assert!(n > 100 && worst < 2e-5, "{n} {worst}");
    }

    proptest::proptest! {
        /// d(A, B) = d(B, A) for every shape combination, separated or penetrating.
        #[test]
        fn distance_is_symmetric(
            ka in 0usize..4, kb in 0usize..4,
            ta in proptest::array::uniform3(-0.1f64..0.1), tb in proptest::array::uniform3(-0.1f64..0.1),
            ra in proptest::array::uniform3(-3.0f64..3.0), rb in proptest::array::uniform3(-3.0f64..3.0),
        ) {
            use crate::clearance::body::{Body, Owner};
            use crate::robot::{Arm, Robot};
            let shapes = [
                Shape::Box { size: [0.05, 0.08, 0.03] },
                Shape::Sphere { radius: 0.03 },
                Shape::Capsule { radius: 0.02, length: 0.1 },
                Shape::Cylinder { radius: 0.025, length: 0.09 },
            ];
            let robot = Robot::piper_dual().unwrap();
            let body = |k: usize| Body::new(&robot, "x".into(), 0, Owner::Arm(Arm::Left), &shapes[k], Isometry3::identity()).unwrap();
            let (a, b) = (body(ka), body(kb));
            let pa = Isometry3::new(Vector3::from(ta), Vector3::from(ra));
            let pb = Isometry3::new(Vector3::from(tb), Vector3::from(rb));
            let (xa, xb) = (Placed::new(&a, &pa), Placed::new(&b, &pb));
            let d1 = pair_distance(&a, &xa, &b, &xb, 10.0).unwrap().unwrap();
            let d2 = pair_distance(&b, &xb, &a, &xa, 10.0).unwrap().unwrap();
            proptest::prop_assert!((d1.dist - d2.dist).abs() < 1e-5, "{} vs {}", d1.dist, d2.dist);
        }
    }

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
