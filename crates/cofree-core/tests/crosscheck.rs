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
