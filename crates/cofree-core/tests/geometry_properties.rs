//! Property tests of the geometry core: FK/IK round trip, monotone clearance, disabled
//! pairs, and the horizon labels' swept-motion check.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] functions

use cofree_core::clearance::{CollisionChecker, LabelConfig};
use cofree_core::kinematics::{ChunkMode, IkConfig, IkScratch, TrajectoryConfig};
use cofree_core::robot::{Arm, Robot, Shape};
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;

fn robot() -> Robot {
    Robot::piper_dual().unwrap()
}

/// A configuration strictly inside the limits (fractions in [0.05, 0.95] of each range).
fn config(robot: &Robot, f: &[f64]) -> Vec<f64> {
    robot
        .joints()
        .iter()
        .zip(f)
        .map(|(j, t)| j.lower + (j.upper - j.lower) * (0.05 + 0.9 * t))
        .collect()
}

fn fractions() -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(0.0f64..1.0, 14)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn fk_ik_round_trip(f in fractions(), noise in proptest::collection::vec(-0.05f64..0.05, 6)) {
        let r = robot();
        let q = config(&r, &f);
        // stay away from the wrist singularity (J5 = 0), where IK is ill-conditioned
        prop_assume!(q[4].abs() > 0.15 && q[10].abs() > 0.15);
        let target = r.fk_tip(Arm::Left, &q);
        let mut seed = q.clone();
        for (j, n) in noise.iter().enumerate() {
            seed[j] += n;
        }
        let lo = r.lower()[..6].to_vec();
        let hi = r.upper()[..6].to_vec();
        let cfg = IkConfig { max_iterations: 100, ..IkConfig::default() };
        let out = r.solve_ik(Arm::Left, &target, &mut seed, &lo, &hi, &cfg, &mut IkScratch::new(&r));
        prop_assert!(out.converged, "{out:?}");
        let reached = r.fk_tip(Arm::Left, &seed);
        prop_assert!((reached.translation.vector - target.translation.vector).norm() < 1e-4);
        // the other arm is untouched
        prop_assert_eq!(&seed[6..], &q[6..]);
    }

    #[test]
    fn larger_object_never_has_larger_clearance(f in fractions(), grow in 1.0f64..1.5) {
        let r = robot();
        let q = config(&r, &f);
        let pose = Isometry3::translation(0.0, 0.0, 0.03);
        let mut small = CollisionChecker::new(r.clone(), 0.0).unwrap();
        small.attach(Arm::Right, Shape::Box { size: [0.04, 0.04, 0.12] }, pose).unwrap();
        let mut large = CollisionChecker::new(r, 0.0).unwrap();
        large.attach(Arm::Right, Shape::Box { size: [0.04 * grow, 0.04 * grow, 0.12 * grow] }, pose).unwrap();
        let ds = small.min_distance(&q, &mut small.workspace()).unwrap();
        let dl = large.min_distance(&q, &mut large.workspace()).unwrap();
        prop_assert!(dl <= ds + 1e-9, "{dl} > {ds}");
    }

    #[test]
    fn inflation_margin_lowers_clearance_exactly(f in fractions(), margin in 0.0f64..0.02) {
        let r = robot();
        let q = config(&r, &f);
        let plain = CollisionChecker::new(r.clone(), 0.0).unwrap();
        let inflated = CollisionChecker::new(r, margin).unwrap();
        let d0 = plain.min_distance(&q, &mut plain.workspace()).unwrap();
        let d1 = inflated.min_distance(&q, &mut inflated.workspace()).unwrap();
        prop_assert!((d0 - 2.0 * margin - d1).abs() < 1e-9);
    }

    #[test]
    fn disabled_pairs_are_never_reported(f in fractions()) {
        let r = robot();
        let q = config(&r, &f);
        let c = CollisionChecker::new(r.clone(), 0.0).unwrap();
        let cl = c.clearance(&q, &mut c.workspace()).unwrap();
        let (i, j) = cl.bodies.unwrap();
        prop_assert!(!r.is_disabled(c.body_link(i), c.body_link(j)));
        prop_assert!(c.body_link(i) != c.body_link(j));
    }

    #[test]
    fn min_distance_is_the_minimum_of_all_pairs(f in fractions()) {
        let r = robot();
        let q = config(&r, &f);
        let mut c = CollisionChecker::new(r, 0.0).unwrap();
        c.attach(Arm::Left, Shape::Cylinder { radius: 0.03, length: 0.1 }, Isometry3::translation(0.0, 0.0, 0.02)).unwrap();
        let mut ws = c.workspace();
        let all = c.pair_distances(&q, &mut ws).unwrap();
        let m = all.iter().copied().fold(f64::INFINITY, f64::min);
        let d = c.min_distance(&q, &mut ws).unwrap();
        prop_assert!((m - d).abs() < 1e-12, "{m} vs {d}");
    }

    #[test]
    fn labels_are_deterministic_and_consistent(f in fractions(), v in proptest::collection::vec(-1.0f64..1.0, 12)) {
        let r = robot();
        let q0 = config(&r, &f);
        let dt = 1.0 / 30.0;
        let mut chunk = Vec::new();
        for k in 1..=16 {
            let mut q = q0.clone();
            for (j, vj) in v.iter().enumerate() {
                q[j] += vj * dt * k as f64;
            }
            r.clamp(&mut q);
            chunk.extend(q);
        }
        let c = CollisionChecker::new(r, 0.0).unwrap();
        let (tc, lc) = (TrajectoryConfig::default(), LabelConfig::default());
        let mut s1 = c.label_scratch();
        let mut s2 = c.label_scratch();
        let a = c.label_chunk(&q0, &chunk, ChunkMode::Joint, dt, &tc, &lc, &mut s1).unwrap();
        let _ = c.label_chunk(&q0, &chunk, ChunkMode::Joint, dt, &tc, &lc, &mut s2).unwrap();
        let b = c.label_chunk(&q0, &chunk, ChunkMode::Joint, dt, &tc, &lc, &mut s2).unwrap();
        prop_assert_eq!(a, b);
        // contact on a waypoint implies a contact label no later than that waypoint
        if let Some(k) = s1.step_min.iter().position(|&d| d <= 0.0) {
            prop_assert!(a.contact);
            prop_assert!(a.ttc <= (k + 1) as f64 * dt + 1e-12);
        }
        if a.contact { prop_assert!(a.d_min <= 0.0); } else { prop_assert!(a.d_min > 0.0); }
        // every per-step minimum is the true minimum at that waypoint
        let mut ws = c.workspace();
        for k in 0..16 {
            let d = c.min_distance(&chunk[k * 14..(k + 1) * 14], &mut ws).unwrap();
            prop_assert!((d - s1.step_min[k]).abs() < 1e-12);
        }
    }
}

/// Two waypoints on either side of the other arm, both clear, with the motion between them
/// passing through it: only the swept-motion check can see this contact.
#[test]
fn sweep_catches_tunnelling_between_waypoints() {
    let r = robot();
    let c = CollisionChecker::new(r.clone(), 0.0).unwrap();
    let mut ws = c.workspace();
    // Search a posture: both arms stretched, the right arm yawed inwards, the left arm
    // yawing across it. The contact region of the yaw must be bounded on both sides.
    let mut found = None;
    'search: for j2 in [1.0, 1.4, 1.8, 2.2] {
        for j3 in [-0.3, -0.8, -1.3] {
            for ry in [0.3, 0.6, 0.9] {
                let mut base = vec![0.0; 14];
                base[1] = j2;
                base[2] = j3;
                base[6] = ry;
                base[7] = j2;
                base[8] = j3;
                let at = |yaw: f64| {
                    let mut q = base.clone();
                    q[0] = yaw;
                    q
                };
                let yaws: Vec<f64> = (0..=240).map(|i| -1.2 + 2.4 * i as f64 / 240.0).collect();
                let d: Vec<f64> = yaws
                    .iter()
                    .map(|&y| c.min_distance(&at(y), &mut ws).unwrap())
                    .collect();
                let (Some(first), Some(last)) = (
                    d.iter().position(|&x| x <= 0.0),
                    d.iter().rposition(|&x| x <= 0.0),
                ) else {
                    continue;
                };
                if first > 0 && last + 1 < yaws.len() && d[first - 1] > 0.0 && d[last + 1] > 0.0 {
                    found = Some((at(yaws[first - 1]), at(yaws[last + 1])));
                    break 'search;
                }
            }
        }
    }
    let (qa, qb) = found.expect("a posture whose yaw sweep crosses the other arm");
    let dt = 1.0 / 30.0;
    let mut step = [0.0];
    let lbl = c
        .label_trajectory(
            &qa,
            &qb,
            dt,
            true,
            &LabelConfig::default(),
            &mut ws,
            &mut step,
        )
        .unwrap();
    assert!(step[0] > 0.0, "the waypoint itself is clear");
    assert!(lbl.collision && lbl.contact, "{lbl:?}");
    assert!(lbl.ttc > 0.0 && lbl.ttc < dt);
    assert!(lbl.d_min <= 0.0);
    let (i, j) = lbl.first_pair.unwrap();
    let names = [c.body_name(i as usize), c.body_name(j as usize)];
    assert!(
        names.iter().any(|n| n.starts_with("left")) && names.iter().any(|n| n.starts_with("right")),
        "{names:?}"
    );
}

#[test]
fn infeasible_chunk_is_never_safe() {
    let r = robot();
    let c = CollisionChecker::new(r.clone(), 0.0).unwrap();
    let q0 = config(&r, &[0.5; 14]);
    let mut chunk: Vec<f64> = (0..16).flat_map(|_| q0.clone()).collect();
    chunk[3 * 14 + 2] = 5.0; // J3 far outside its limits
    let mut s = c.label_scratch();
    let l = c
        .label_chunk(
            &q0,
            &chunk,
            ChunkMode::Joint,
            1.0 / 30.0,
            &TrajectoryConfig::default(),
            &LabelConfig::default(),
            &mut s,
        )
        .unwrap();
    assert!(!l.feasible && l.collision);
}

#[test]
fn object_is_checked_against_its_own_arm_but_not_its_gripper() {
    let r = robot();
    let mut c = CollisionChecker::new(r.clone(), 0.0).unwrap();
    c.attach(
        Arm::Left,
        Shape::Sphere { radius: 0.03 },
        Isometry3::identity(),
    )
    .unwrap();
    let obj = (0..c.num_bodies())
        .find(|&i| c.body_name(i) == "left_object")
        .unwrap();
    let partners: Vec<&str> = c
        .pairs()
        .filter_map(|(a, b)| {
            if a == obj {
                Some(b)
            } else if b == obj {
                Some(a)
            } else {
                None
            }
        })
        .map(|k| c.body_name(k))
        .collect();
    assert!(partners.contains(&"left_link2") && partners.contains(&"right_gripper_base"));
    assert!(
        !partners
            .iter()
            .any(|n| ["left_gripper_base", "left_link7", "left_link8"].contains(n))
    );
    c.detach(Arm::Left).unwrap();
    assert!(!(0..c.num_bodies()).any(|i| c.body_name(i) == "left_object"));
    // an object sticking out of the grasp frame towards the other arm lowers the clearance
    let q = config(&r, &[0.5; 14]);
    let before = c.min_distance(&q, &mut c.workspace()).unwrap();
    c.attach(
        Arm::Left,
        Shape::Capsule {
            radius: 0.02,
            length: 0.6,
        },
        Isometry3::new(
            Vector3::zeros(),
            Vector3::new(std::f64::consts::FRAC_PI_2, 0.0, 0.0),
        ),
    )
    .unwrap();
    let after = c.min_distance(&q, &mut c.workspace()).unwrap();
    assert!(after <= before);
}

/// A mesh collision element is loaded as its convex hull: a box-shaped STL behaves exactly
/// like the box primitive.
#[test]
fn stl_mesh_loads_as_convex_hull() {
    let dir = std::env::temp_dir().join(format!("cofree-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (hx, hy, hz) = (0.03f32, 0.02f32, 0.05f32);
    let v = |x: f32, y: f32, z: f32| stl_io::Vector::new([x * hx, y * hy, z * hz]);
    let corners = [
        v(-1., -1., -1.),
        v(1., -1., -1.),
        v(1., 1., -1.),
        v(-1., 1., -1.),
        v(-1., -1., 1.),
        v(1., -1., 1.),
        v(1., 1., 1.),
        v(-1., 1., 1.),
    ];
    let faces = [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let tris: Vec<stl_io::Triangle> = faces
        .iter()
        .map(|f| stl_io::Triangle {
            normal: stl_io::Vector::new([0.0, 0.0, 0.0]),
            vertices: [corners[f[0]], corners[f[1]], corners[f[2]]],
        })
        .collect();
    let path = dir.join("block.stl");
    let mut file = std::fs::File::create(&path).unwrap();
    stl_io::write_stl(&mut file, tris.iter()).unwrap();
    drop(file);
    let urdf = |geom: &str| {
        cofree_core::robot::PIPER_DUAL_URDF.replacen(
            r#"<link name="right_link4">"#,
            &format!(r#"<link name="right_link4"><collision><origin xyz="0 0 0.02"/><geometry>{geom}</geometry></collision>"#),
            1,
        )
    };
    let mesh = urdf(&format!(r#"<mesh filename="{}"/>"#, path.display()));
    let prim = urdf(r#"<box size="0.06 0.04 0.1"/>"#);
    let srdf = cofree_core::robot::PIPER_DUAL_SRDF;
    let a = CollisionChecker::new(
        Robot::from_strings(&mesh, Some(srdf), None, &dir.join("r.urdf")).unwrap(),
        0.0,
    )
    .unwrap();
    let b = CollisionChecker::new(
        Robot::from_strings(&prim, Some(srdf), None, &dir.join("r.urdf")).unwrap(),
        0.0,
    )
    .unwrap();
    let mesh_body = (0..a.num_bodies())
        .find(|&i| a.body_name(i) == "right_link4")
        .unwrap();
    assert_eq!(a.body_shape(mesh_body).kind(), "hull");
    let (mut wa, mut wb) = (a.workspace(), b.workspace());
    let r = robot();
    for k in 0..50 {
        let f: Vec<f64> = (0..14)
            .map(|i| ((k * 7 + i * 3) % 11) as f64 / 10.0)
            .collect();
        let q = config(&r, &f);
        let da = a.pair_distances(&q, &mut wa).unwrap();
        let db = b.pair_distances(&q, &mut wb).unwrap();
        for (x, y) in da.iter().zip(&db) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
