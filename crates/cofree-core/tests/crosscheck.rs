//! Distances of the shipped model against an independent reference implementation
//! (`tests/crosscheck/gen_reference.py`: own URDF parser and FK in numpy, exact closed forms
//! per shape pair, every value confirmed by a convex-hull method; see its README). The
//! reference holds 1200 configurations, separated and penetrating pairs, and two grasped
//! objects. Acceptance: max |error| <= 1 mm per shape pair; FK of both tool frames <= 1 um.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] functions

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

use cofree_core::clearance::CollisionChecker;
use cofree_core::robot::{Arm, PIPER_DUAL_URDF, Robot, Shape};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde_json::Value;

fn reference() -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/crosscheck.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Every pair of bodies on different links enabled (no SRDF pairs disabled), so that the
/// reference's intra-arm pairs are compared too.
fn checker_all_pairs(reference: &Value) -> CollisionChecker {
    let srdf = r#"<robot name="piper_dual">
      <group name="left_arm"><chain base_link="left_base_link" tip_link="left_tcp"/></group>
      <group name="right_arm"><chain base_link="right_base_link" tip_link="right_tcp"/></group>
    </robot>"#;
    let robot = Robot::from_strings(
        PIPER_DUAL_URDF,
        Some(srdf),
        None,
        "urdf/piper_dual.urdf".as_ref(),
    )
    .unwrap();
    let mut c = CollisionChecker::new(robot, 0.0).unwrap();
    for o in reference["objects"].as_array().unwrap() {
        let arm = Arm::parse(o["arm"].as_str().unwrap()).unwrap();
        let shape = Shape::from_kind(o["shape"].as_str().unwrap(), &f64s(&o["size"])).unwrap();
        let xyz = f64s(&o["xyz"]);
        let rpy = f64s(&o["rpy"]);
        let pose = Isometry3::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        );
        c.attach(arm, shape, pose).unwrap();
    }
    c
}

#[test]
fn distances_match_the_independent_reference() {
    let reference = reference();
    let c = checker_all_pairs(&reference);
    let mut ws = c.workspace();
    let names: Vec<String> = reference["bodies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    let shapes: Vec<String> = reference["body_shapes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_owned())
        .collect();
    let pair_index: HashMap<(String, String), usize> = c
        .pairs()
        .enumerate()
        .flat_map(|(k, (a, b))| {
            let (na, nb) = (c.body_name(a).to_owned(), c.body_name(b).to_owned());
            [((na.clone(), nb.clone()), k), ((nb, na), k)]
        })
        .collect();
    // shape pair -> (count, max abs error, worst sample)
    let mut stats: BTreeMap<String, (usize, f64, usize)> = BTreeMap::new();
    let mut fk_err = 0.0f64;
    let mut compared = 0usize;
    for (s, sample) in reference["samples"].as_array().unwrap().iter().enumerate() {
        let q = f64s(&sample["q"]);
        let ours = c.pair_distances(&q, &mut ws).unwrap();
        let tips = c.robot().ee_poses(&q);
        for (arm, m) in sample["tcp"].as_array().unwrap().iter().enumerate() {
            let m = f64s(m);
            let t = tips[arm].translation.vector;
            fk_err = fk_err
                .max(((t.x - m[3]).powi(2) + (t.y - m[7]).powi(2) + (t.z - m[11]).powi(2)).sqrt());
        }
        for p in sample["pairs"].as_array().unwrap() {
            let p = p.as_array().unwrap();
            let (i, j) = (
                p[0].as_u64().unwrap() as usize,
                p[1].as_u64().unwrap() as usize,
            );
            let Some(d_ref) = p[2].as_f64() else { continue };
            // object vs its own gripper is not a checked pair
            let Some(&k) = pair_index.get(&(names[i].clone(), names[j].clone())) else {
                continue;
            };
            let mut kinds = [shapes[i].as_str(), shapes[j].as_str()];
            kinds.sort();
            let e = stats
                .entry(format!("{}-{}", kinds[0], kinds[1]))
                .or_insert((0, 0.0, 0));
            let err = (ours[k] - d_ref).abs();
            e.0 += 1;
            if err > e.1 {
                e.1 = err;
                e.2 = s;
            }
            compared += 1;
        }
    }
    println!("| shape pair | pairs compared | max abs error (mm) |");
    println!("|---|---:|---:|");
    for (k, (n, e, _)) in &stats {
        println!("| {k} | {n} | {:.6} |", e * 1000.0);
    }
    println!(
        "compared {compared} pair distances; FK tool-frame max error {:.3e} m",
        fk_err
    );
    assert!(compared > 100_000, "{compared}");
    assert!(fk_err < 1e-6, "FK differs by {fk_err} m");
    for (k, (n, e, s)) in &stats {
        assert!(
            *e <= 1e-3,
            "{k}: max error {:.3} mm over {n} pairs (sample {s})",
            e * 1000.0
        );
    }
}

/// The horizon label's broad phase (bounds carried along the trajectory, the start state
/// shared by the candidates of a cycle, per-pair link paths in the sweep) against the plain
/// path on the same data: every pair's exact distance at every waypoint, minimum taken
/// over all of them. Trajectories are runs of 16 consecutive reference configurations (far
/// apart, penetrating ones included), each labelled from one shared start, waypoints only,
/// every 4th waypoint, and with the swept motion. The minimum of every labelled waypoint
/// must equal the plain minimum to 1e-9 m.
#[test]
fn horizon_labels_equal_the_plain_minimum_on_the_reference_data() {
    use cofree_core::clearance::LabelConfig;
    let reference = reference();
    let c = checker_all_pairs(&reference);
    let samples: Vec<Vec<f64>> = reference["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| f64s(&s["q"]))
        .collect();
    let dof = c.robot().dof();
    let mut plain_ws = c.workspace();
    let plain_min = |q: &[f64], ws: &mut _| -> f64 {
        c.pair_distances(q, ws)
            .unwrap()
            .into_iter()
            .fold(f64::INFINITY, f64::min)
    };
    let configs = [
        LabelConfig {
            sweep: false,
            ..LabelConfig::default()
        },
        LabelConfig {
            sweep: false,
            stride: 4,
            ..LabelConfig::default()
        },
        LabelConfig::default(),
    ];
    let mut ws = c.workspace();
    let mut query_ws = c.workspace();
    let mut worst = 0.0f64;
    let mut worst_query = 0.0f64;
    let mut compared = 0usize;
    let steps = 16;
    // every start is shared by three trajectories, as a cycle's candidates share theirs
    for (t, start) in (0..samples.len() - 3 * steps - 1)
        .step_by(3 * steps + 1)
        .enumerate()
    {
        let q0 = &samples[start];
        for k in 0..3 {
            let from = start + 1 + k * steps;
            let traj: Vec<f64> = samples[from..from + steps].concat();
            let cfg = &configs[(t + k) % configs.len()];
            let mut step_min = vec![0.0; steps];
            let label = c
                .label_trajectory(q0, &traj, 0.1, true, cfg, &mut ws, &mut step_min)
                .unwrap();
            // the same label from a workspace that has seen nothing before
            let mut fresh = c.workspace();
            let mut fresh_min = vec![0.0; steps];
            let again = c
                .label_trajectory(q0, &traj, 0.1, true, cfg, &mut fresh, &mut fresh_min)
                .unwrap();
            assert_eq!(label, again, "start {start}, trajectory {k}");
            assert_eq!(
                step_min.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
                fresh_min.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
            );
            let mut lowest = f64::INFINITY;
            for s in 0..steps {
                let q = &traj[s * dof..(s + 1) * dof];
                let plain = plain_min(q, &mut plain_ws);
                lowest = lowest.min(plain);
                // the single-configuration query (its broad phase and box bounds) as well
                worst_query =
                    worst_query.max((c.min_distance(q, &mut query_ws).unwrap() - plain).abs());
                if step_min[s].is_nan() {
                    assert!(cfg.stride > 1 && (s + 1) % cfg.stride != 0);
                    continue;
                }
                worst = worst.max((step_min[s] - plain).abs());
                compared += 1;
            }
            if cfg.stride == 1 {
                let expected = if label.contact {
                    lowest.min(0.0)
                } else {
                    lowest
                };
                assert!((label.d_min - expected).abs() <= 1e-9, "{start} {k}");
            }
            // a waypoint in contact is contact on the horizon
            if cfg.stride == 1 && lowest <= 0.0 {
                assert!(label.contact, "{start} {k}");
            }
        }
    }
    println!(
        "compared {compared} labelled waypoints; max |label - plain| = {worst:e} m, \
         max |min_distance - plain| = {worst_query:e} m"
    );
    assert!(
        worst_query <= 1e-9,
        "min_distance differs from the plain minimum by {worst_query} m"
    );
    assert!(compared > 800, "{compared}");
    assert!(
        worst <= 1e-9,
        "label minimum differs from the plain minimum by {worst} m"
    );
}

/// A workspace kept across checkers (another model, or the same one after an attach)
/// does not reuse the start state it computed for the other one.
#[test]
fn a_workspace_does_not_carry_a_start_state_across_models() {
    use cofree_core::clearance::LabelConfig;
    let reference = reference();
    let with_objects = checker_all_pairs(&reference);
    let mut bare = with_objects.clone();
    bare.detach(Arm::Left).unwrap();
    bare.detach(Arm::Right).unwrap();
    let samples = reference["samples"].as_array().unwrap();
    let q0 = f64s(&samples[0]["q"]);
    let traj: Vec<f64> = (1..17).flat_map(|s| f64s(&samples[s]["q"])).collect();
    let cfg = LabelConfig::default();
    let label = |c: &CollisionChecker, ws: &mut _| {
        let mut m = vec![0.0; 16];
        let l = c
            .label_trajectory(&q0, &traj, 0.1, true, &cfg, ws, &mut m)
            .unwrap();
        (l, m)
    };
    let mut shared = with_objects.workspace();
    let _ = label(&with_objects, &mut shared);
    for c in [&bare, &with_objects, &bare] {
        let mut fresh = c.workspace();
        assert_eq!(label(c, &mut shared), label(c, &mut fresh));
    }
    // an offset base moves the links from the same joint values
    let mut moved = with_objects.clone();
    moved.set_base_offset(Arm::Right, Isometry3::translation(0.05, 0.0, 0.0));
    let mut fresh = moved.workspace();
    assert_eq!(label(&moved, &mut shared), label(&moved, &mut fresh));
}
