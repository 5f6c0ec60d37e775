//! The control step end to end on the shipped robot with perfect tracking: determinism,
//! blocking and recovery, holds on bad or stale input, and the output limits.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] functions

use cofree_core::gate::{GateState, Reason};
use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{
    Chunk, Pipeline, PipelineConfig, StepInput, StepOutput, Variant, scenario,
};
use cofree_core::robot::Robot;
use proptest::prelude::*;

const DT: f64 = 1.0 / 30.0;

/// Both arms reaching forward and slightly inward, ~0.25 m apart.
fn start() -> Vec<f64> {
    scenario::reach_pose()
}

/// A Cartesian chunk moving the tool frames towards each other along y at `speed` m/s.
fn converging(seq: u64, stamp: f64, speed: f64) -> Chunk {
    scenario::converging_chunk(seq, stamp, speed, vec![])
}

/// Runs `cycles` control cycles with a new converging chunk every 3 cycles; the arms follow
/// the commands exactly. Returns the outputs and the clearance after each cycle.
fn run(p: &mut Pipeline, cycles: usize, speed: f64) -> (Vec<StepOutput>, Vec<f64>) {
    run_with(p, cycles, speed, |_, _| {})
}

/// [`run`], calling `each` with the pipeline and the output after every cycle.
fn run_with(
    p: &mut Pipeline,
    cycles: usize,
    speed: f64,
    mut each: impl FnMut(&Pipeline, &StepOutput),
) -> (Vec<StepOutput>, Vec<f64>) {
    let robot = p.checker().robot().clone();
    let checker = p.checker().clone();
    let mut ws = checker.workspace();
    let mut q = start();
    let mut outs = Vec::new();
    let mut clear = Vec::new();
    for k in 0..cycles {
        let t = k as f64 * DT;
        let chunk = (k % 3 == 0).then(|| converging(k as u64 + 1, t, speed));
        let out = p.step(&StepInput {
            t,
            q: q.clone(),
            chunk,
            objects: [None, None],
            hold: None,
            contact: None,
            joined: false,
        });
        each(p, &out);
        if let Some(c) = &out.command {
            for (d, j) in robot.joints().iter().enumerate() {
                assert!(c[d] >= j.lower && c[d] <= j.upper, "command outside limits");
            }
            q = c.clone();
        }
        clear.push(checker.min_distance(&q, &mut ws).unwrap());
        outs.push(out);
    }
    (outs, clear)
}

fn pipeline(v: Variant) -> Pipeline {
    Pipeline::geometric(Robot::piper_dual().unwrap(), PipelineConfig::variant(v)).unwrap()
}

#[test]
fn vanilla_collides_and_full_does_not() {
    let (_, clear) = run(&mut pipeline(Variant::Vanilla), 150, 0.15);
    assert!(
        clear.iter().any(|&d| d <= 0.0),
        "the scenario must collide without gating"
    );
    let (outs, clear) = run(&mut pipeline(Variant::Full), 150, 0.15);
    let worst = clear.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(worst > 0.0, "full system reached contact: {worst}");
    assert!(
        outs.iter()
            .any(|o| o.decision.state == GateState::Recovering)
    );
    // every block carries a reason
    for o in &outs {
        if o.decision.state == GateState::Recovering {
            assert!(
                matches!(
                    o.decision.reason,
                    Reason::RiskAboveBlock
                        | Reason::GeometryFloor
                        | Reason::Infeasible
                        | Reason::Recovering
                        | Reason::RecoveryFailed
                ),
                "{:?}",
                o.decision.reason
            );
        }
    }
}

#[test]
fn gate_never_executes_above_tau_up() {
    let (outs, _) = run(&mut pipeline(Variant::Full), 120, 0.2);
    for o in &outs {
        if matches!(o.decision.state, GateState::Normal | GateState::Scaled)
            && o.decision.reason != Reason::Resumed
        {
            assert!(o.decision.risk <= 0.85 + 1e-12, "{:?}", o.decision);
        }
    }
}

#[test]
fn recovery_moves_the_arms_apart() {
    let (outs, clear) = run(&mut pipeline(Variant::GateRecovery), 200, 0.15);
    let first_block = outs
        .iter()
        .position(|o| o.decision.state == GateState::Recovering)
        .expect("blocks");
    let during: Vec<f64> = outs
        .iter()
        .zip(&clear)
        .skip(first_block)
        .take_while(|(o, _)| o.decision.state == GateState::Recovering)
        .map(|(_, d)| *d)
        .collect();
    assert!(during.len() >= 2);
    assert!(
        during.last().unwrap() > during.first().unwrap(),
        "{during:?}"
    );
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let (a, _) = run(&mut pipeline(Variant::Full), 90, 0.15);
    let (b, _) = run(&mut pipeline(Variant::Full), 90, 0.15);
    let ja = serde_json::to_string(&a).unwrap();
    let jb = serde_json::to_string(&b).unwrap();
    assert_eq!(ja, jb);
}

#[test]
fn the_ik_warm_start_plans_what_a_cold_start_plans_with_less_work() {
    let warm_cfg = PipelineConfig {
        ik_warm_start: true,
        ..PipelineConfig::variant(Variant::Full)
    };
    let mut warm = Pipeline::geometric(Robot::piper_dual().unwrap(), warm_cfg).unwrap();
    let mut cold = pipeline(Variant::Full);
    assert!(!cold.config().ik_warm_start, "off by default");
    // the IK's effort: the nominal plan's iterations and its largest position error (m)
    let effort = |p: &mut Pipeline| {
        let (mut iterations, mut worst) = (0, 0.0f64);
        let (outs, clear) = run_with(p, 150, 0.15, |p, out| {
            if !out.decision.candidates.is_empty() {
                let tr = p.candidate_trajectory(0).unwrap();
                iterations += tr.ik_iterations;
                worst = worst.max(tr.max_position_error);
            }
        });
        (outs, clear, iterations, worst)
    };
    let (w, w_clear, w_it, w_err) = effort(&mut warm);
    let (c, c_clear, c_it, c_err) = effort(&mut cold);
    // the largest lag of a plan (the arms converge faster than the joint speed limits let
    // them follow): no worse for the warm start
    assert!(w_err <= c_err * 1.01, "warm {w_err} against cold {c_err} m");
    // the first cycle solves cold either way
    assert_eq!(
        serde_json::to_string(&w[0]).unwrap(),
        serde_json::to_string(&c[0]).unwrap()
    );
    assert!(w_it < c_it, "warm {w_it} against cold {c_it} IK iterations");
    // the same safety: neither run reaches contact, both block and recover
    for (outs, clear) in [(&w, &w_clear), (&c, &c_clear)] {
        assert!(
            outs.iter()
                .any(|o| o.decision.state == GateState::Recovering)
        );
        assert!(clear.iter().all(|&d| d > 0.0));
    }
}

#[test]
fn bad_and_stale_chunks_hold() {
    let mut p = pipeline(Variant::Full);
    let q = start();
    let hold_at = |o: &StepOutput| o.command.clone().unwrap();
    // no chunk yet
    let o = p.step(&StepInput {
        t: 0.0,
        q: q.clone(),
        ..Default::default()
    });
    assert_eq!(o.decision.reason, Reason::NoChunk);
    assert_eq!(hold_at(&o), q);
    // NaN in a chunk: rejected, counted, holds
    let mut bad = converging(1, 0.0, 0.05);
    bad.actions[5] = f64::NAN;
    let o = p.step(&StepInput {
        t: DT,
        q: q.clone(),
        chunk: Some(bad),
        ..Default::default()
    });
    assert_eq!(o.decision.reason, Reason::ChunkRejected);
    assert!(
        o.decision
            .rejected_chunk
            .as_deref()
            .unwrap()
            .contains("non-finite")
    );
    assert_eq!(hold_at(&o), q);
    // wrong shape
    let mut short = converging(2, 0.0, 0.05);
    short.actions.pop();
    let o = p.step(&StepInput {
        t: DT,
        q: q.clone(),
        chunk: Some(short),
        ..Default::default()
    });
    assert_eq!(o.decision.reason, Reason::ChunkRejected);
    // a good chunk executes
    let o = p.step(&StepInput {
        t: 2.0 * DT,
        q: q.clone(),
        chunk: Some(converging(3, 2.0 * DT, 0.02)),
        ..Default::default()
    });
    assert!(
        matches!(o.decision.state, GateState::Normal | GateState::Scaled),
        "{:?}",
        o.decision
    );
    // a replayed sequence number is rejected
    let o = p.step(&StepInput {
        t: 3.0 * DT,
        q: q.clone(),
        chunk: Some(converging(3, 3.0 * DT, 0.02)),
        ..Default::default()
    });
    assert_eq!(o.decision.reason, Reason::ChunkRejected);
    assert!(
        o.decision
            .rejected_chunk
            .as_deref()
            .unwrap()
            .contains("sequence")
    );
    // stale: no new chunk for longer than stale_after
    let mut p = pipeline(Variant::Full);
    p.step(&StepInput {
        t: 0.0,
        q: q.clone(),
        chunk: Some(converging(1, 0.0, 0.02)),
        ..Default::default()
    });
    let o = p.step(&StepInput {
        t: 0.25,
        q: q.clone(),
        ..Default::default()
    });
    assert_eq!(o.decision.reason, Reason::StaleChunk);
    // lost feedback: fault, no new target
    let o = p.step(&StepInput {
        t: 0.3,
        q: vec![f64::NAN; 14],
        ..Default::default()
    });
    assert_eq!(
        (o.decision.state, o.decision.reason),
        (GateState::Fault, Reason::FeedbackLost)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Whatever the chunk asks, no command leaves the joint limits or exceeds the velocity
    /// limit per cycle.
    #[test]
    fn commands_respect_limits(actions in proptest::collection::vec(-0.05f64..0.05, 16 * 14), joint in any::<bool>()) {
        let robot = Robot::piper_dual().unwrap();
        let mut p = Pipeline::geometric(robot.clone(), PipelineConfig::default()).unwrap();
        let mut q = start();
        for k in 0..12 {
            let t = k as f64 * DT;
            let chunk = (k % 3 == 0).then(|| {
                let mut c = converging(k as u64 + 1, t, 0.0);
                if joint {
                    c.mode = ChunkMode::Joint;
                    let mut rows = Vec::with_capacity(16 * 14);
                    for s in 0..16 {
                        for (d, v) in q.iter().enumerate() {
                            rows.push(v + actions[s * 14 + d] * 20.0);
                        }
                    }
                    c.actions = rows;
                } else {
                    c.actions = actions.clone();
                }
                c
            });
            let out = p.step(&StepInput { t, q: q.clone(), chunk, objects: [None, None], hold: None, contact: None, joined: false });
            let cmd = out.command.unwrap();
            for (d, j) in robot.joints().iter().enumerate() {
                prop_assert!(cmd[d] >= j.lower && cmd[d] <= j.upper);
                prop_assert!((cmd[d] - q[d]).abs() <= j.velocity * DT + 1e-9);
            }
            q = cmd;
        }
    }
}

#[test]
fn a_task_can_have_its_own_geometric_floor() {
    // a floor of 1 m vetoes every candidate; the chunk's task (id 0) lowering its own floor
    // to 0 lifts that veto, and another task's floor changes nothing
    let floor_of = |per_task: Option<(u32, f64)>| {
        let mut cfg = PipelineConfig::variant(Variant::Full);
        cfg.d_hard = 1.0;
        if let Some((task, d)) = per_task {
            cfg.gate.per_task.insert(
                task,
                cofree_core::gate::Thresholds {
                    d_hard: Some(d),
                    ..Default::default()
                },
            );
        }
        let mut p = Pipeline::geometric(Robot::piper_dual().unwrap(), cfg).unwrap();
        let (outs, _) = run(&mut p, 6, 0.02);
        outs.iter()
            .filter(|o| o.decision.reason == Reason::GeometryFloor)
            .count()
    };
    assert!(floor_of(None) > 0);
    assert!(floor_of(Some((3, 0.0))) > 0);
    assert_eq!(floor_of(Some((0, 0.0))), 0);
}

/// Two objects declared joined on one axis (the line between the two tips at the start: a
/// pen in the left gripper, a cap on it in the right), and a chunk that pulls the right tip
/// along that axis while drifting it across. Returns, after `cycles` cycles, how far the
/// right tip moved along the axis and across it (relative to the left tip, m), and the
/// last decision's join record. From cycle `release` on, the chunks open the left jaw.
fn pull_with_drift(
    joined: bool,
    enabled: bool,
    cycles: usize,
    release: usize,
) -> (f64, f64, Option<cofree_core::pipeline::JoinRecord>) {
    use cofree_core::clearance::AttachedObject;
    use cofree_core::robot::Shape;
    use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
    let mut cfg = PipelineConfig::variant(Variant::Full);
    cfg.join.enabled = enabled;
    let mut p = Pipeline::geometric(Robot::piper_dual().unwrap(), cfg).unwrap();
    let robot = p.checker().robot().clone();
    let mut q = start();
    let tips = robot.ee_poses(&q);
    let axis = (tips[1].translation.vector - tips[0].translation.vector).normalize();
    let along = |tip: &Isometry3<f64>, centre: Vector3<f64>, radius: f64, length: f64| {
        let local = tip.inverse();
        let rot =
            UnitQuaternion::rotation_between(&Vector3::z(), &(local.rotation * axis)).unwrap();
        AttachedObject {
            shape: Shape::Cylinder { radius, length },
            pose: Isometry3::from_parts((local * Point3::from(centre)).coords.into(), rot),
        }
    };
    let pen = along(
        &tips[0],
        tips[0].translation.vector + 0.06 * axis,
        0.005,
        0.1,
    );
    let cap = along(
        &tips[1],
        tips[1].translation.vector - 0.02 * axis,
        0.007,
        0.04,
    );
    // across: perpendicular to the axis, upwards
    let up = (Vector3::z() - axis * axis.z).normalize();
    let (pull, drift) = (0.03, 0.03); // m/s
    let rel0 = tips[0].inverse() * tips[1];
    let mut last = None;
    for k in 0..cycles {
        let t = k as f64 * DT;
        let chunk = (k % 3 == 0).then(|| {
            let mut c = scenario::converging_chunk(k as u64 + 1, t, 0.0, vec![]);
            for row in c.actions.chunks_exact_mut(14) {
                for i in 0..3 {
                    row[7 + i] = (pull * axis[i] + drift * up[i]) * DT;
                }
                if k >= release {
                    row[6] = scenario::JAW + 0.01;
                }
            }
            c
        });
        let out = p.step(&StepInput {
            t,
            q: q.clone(),
            chunk,
            objects: [Some(pen.clone()), Some(cap.clone())],
            hold: None,
            contact: None,
            joined,
        });
        q = out.command.clone().unwrap();
        last = out.decision.join;
    }
    let tips = robot.ee_poses(&q);
    let d = (tips[0].inverse() * tips[1]).translation.vector - rel0.translation.vector;
    // the axis in the left tip's frame, where the join keeps it
    let axis_l = (robot.ee_poses(&start())[0].inverse().rotation * axis).normalize();
    let along_m = d.dot(&axis_l);
    let across_m = (d - axis_l * along_m).norm();
    (along_m, across_m, last)
}

#[test]
fn joined_objects_slide_along_their_axis_and_nothing_else() {
    // declared joined: the drift across the axis is taken out of every candidate, the pull
    // along it goes through
    let (along, across, record) = pull_with_drift(true, true, 30, usize::MAX);
    assert!(along > 0.02, "the pull went through: {along}");
    assert!(across < 0.001, "the drift across was taken out: {across}");
    let record = record.expect("the decision records the join");
    assert!(record.lateral_mm < 1.0, "{record:?}");
    // the same chunk with the join switched off, or the two not declared joined, drifts
    // across the axis as the chunk says
    for (joined, enabled) in [(true, false), (false, true)] {
        let (along, across, record) = pull_with_drift(joined, enabled, 30, usize::MAX);
        assert!(
            along > 0.02 && across > 0.02,
            "{joined} {enabled}: {along} {across}"
        );
        assert!(record.is_none());
    }
    // a gripper that lets go ends the join (its jaw opens past the 1 mm of CLOSING_M):
    // the drift of the cycles after it goes through, while the two stay declared joined
    let (_, held, _) = pull_with_drift(true, true, 15, usize::MAX);
    let (_, across, record) = pull_with_drift(true, true, 30, 15);
    assert!(record.is_none());
    assert!(held < 0.001 && across > 0.008, "{held} {across}");
}
