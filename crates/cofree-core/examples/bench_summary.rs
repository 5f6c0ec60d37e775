//! Prints a JSON summary of the geometry core's speed on one core: median and p99 per call
//! of FK, clearance and horizon labels, and the label throughput in chunks/s.
//!
//! `cargo run --release -p cofree-core --example bench_summary [-- --pipeline JSON]`
//!
//! `--pipeline JSON`: the control step's `PipelineConfig` (keys over the defaults), e.g.
//! `'{"ik_warm_start": false}'`, to compare settings of one build side by side
//! (`benchmarks/step_compare.py --before-config/--after-config`).

#[path = "../benches/common.rs"]
mod common;

use std::time::Instant;

use cofree_core::clearance::LabelConfig;
use cofree_core::gate::GateState;
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use cofree_core::pipeline::{Pipeline, PipelineConfig, StepInput};

fn stats(mut ns: Vec<f64>) -> serde_json::Value {
    if ns.is_empty() {
        return serde_json::Value::Null;
    }
    ns.sort_by(f64::total_cmp);
    let q = |p: f64| ns[((ns.len() as f64 - 1.0) * p).round() as usize];
    let total: f64 = ns.iter().sum();
    serde_json::json!({
        "calls": ns.len(),
        "median_us": q(0.5) / 1e3,
        "p99_us": q(0.99) / 1e3,
        "per_second": ns.len() as f64 / (total / 1e9),
    })
}

fn time<T>(n: usize, mut f: impl FnMut(usize) -> T) -> Vec<f64> {
    for i in 0..n.min(200) {
        std::hint::black_box(f(i));
    }
    (0..n)
        .map(|i| {
            let t = Instant::now();
            std::hint::black_box(f(i));
            t.elapsed().as_nanos() as f64
        })
        .collect()
}

fn main() {
    let Some(checker) = common::checker() else {
        std::process::exit(1);
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cfg = match args.as_slice() {
        [] => PipelineConfig::default(),
        [flag, json] if flag == "--pipeline" => match serde_json::from_str(json) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("bench_summary: --pipeline: {e}");
                std::process::exit(2);
            }
        },
        _ => {
            eprintln!("usage: bench_summary [--pipeline JSON]");
            std::process::exit(2);
        }
    };
    let robot = checker.robot().clone();
    let mut rng = common::Rng(21);
    let qs: Vec<Vec<f64>> = (0..4096)
        .map(|_| common::reach_pose(&robot, &mut rng))
        .collect();
    let mut poses = vec![nalgebra::Isometry3::identity(); robot.num_links()];
    let fk = time(100_000, |i| {
        robot.fk_links_into(&qs[i % qs.len()], &mut poses)
    });
    let mut ws = checker.workspace();
    let md = time(50_000, |i| checker.min_distance(&qs[i % qs.len()], &mut ws));
    let cl = time(50_000, |i| checker.clearance(&qs[i % qs.len()], &mut ws));
    let (tc, lc) = (TrajectoryConfig::default(), LabelConfig::default());
    let mut s = checker.label_scratch();
    let joint = common::joint_chunks(&robot, 20_000, 31);
    let lj = time(joint.len(), |i| {
        let (q0, ch) = &joint[i];
        checker.label_chunk(q0, ch, ChunkMode::Joint, common::DT, &tc, &lc, &mut s)
    });
    let cart = common::cartesian_chunks(&robot, 5_000, 37);
    let lcart = time(cart.len(), |i| {
        let (q0, ch) = &cart[i];
        checker.label_chunk(q0, ch, ChunkMode::Cartesian, common::DT, &tc, &lc, &mut s)
    });
    let (step_plain, step_recover) = step_times_with(&robot, cfg.clone());
    if std::env::var_os("COFREE_BENCH_ABLATE").is_some() {
        let mut c = cfg.clone();
        c.recovery.risk_gradient = false;
        let (_, r) = step_times_with(&robot, c);
        eprintln!("recovery without risk-gradient: {}", stats(r));
    }
    let (onnx_plain, onnx_recover) = match shipped_model() {
        Some(o) => step_times_for(&robot, &cfg, Some(&o)),
        None => {
            eprintln!(
                "no ORT_DYLIB_PATH or no models/risk_estimator.onnx: skipping the learned-estimator step times"
            );
            (Vec::new(), Vec::new())
        }
    };
    let out = serde_json::json!({
        "scene": {
            "bodies": checker.num_bodies(),
            "enabled_pairs": checker.pairs().count(),
            "horizon": common::H,
            "note": "dual PiPER, left gripper holding a cylinder; one thread",
        },
        "fk_all_links": stats(fk),
        "min_distance": stats(md),
        "clearance_with_witness": stats(cl),
        "label_joint_chunk": stats(lj),
        "label_cartesian_chunk_with_ik": stats(lcart),
        "step_n16_h16_no_recovery": stats(step_plain),
        "step_n16_h16_recovery": stats(step_recover),
        "step_n16_h16_learned_no_recovery": stats(onnx_plain),
        "step_n16_h16_learned_recovery": stats(onnx_recover),
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
}

/// Control-step cycles (N = 16, H = 16, geometric estimator) on a scenario where the arms
/// converge, get blocked and recover, split by whether the cycle ran the recovery.
fn step_times_with(robot: &cofree_core::robot::Robot, cfg: PipelineConfig) -> (Vec<f64>, Vec<f64>) {
    step_times_for(robot, &cfg, None)
}

/// The shipped model and a runtime (`ORT_DYLIB_PATH`), when both are there.
fn shipped_model() -> Option<cofree_core::risk::OnnxRiskOptions> {
    let model =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/risk_estimator.onnx");
    let runtime = cofree_core::risk::resolve_runtime(None).ok()?;
    model.is_file().then(|| cofree_core::risk::OnnxRiskOptions {
        runtime: Some(runtime),
        ..cofree_core::risk::OnnxRiskOptions::new(model)
    })
}

fn step_times_for(
    robot: &cofree_core::robot::Robot,
    cfg: &PipelineConfig,
    onnx: Option<&cofree_core::risk::OnnxRiskOptions>,
) -> (Vec<f64>, Vec<f64>) {
    let mut plain = Vec::new();
    let mut recover = Vec::new();
    let mut z_dim = 0;
    for episode in 0..40u64 {
        let made = match onnx {
            None => Pipeline::geometric(robot.clone(), cfg.clone()),
            Some(o) => match cofree_core::risk::OnnxRisk::load(o) {
                Ok(m) => {
                    z_dim = m.metadata().z_dim;
                    let mut c = cfg.clone();
                    c.gate.default.tau_up = m.metadata().tau_up;
                    c.gate.default.tau_down = m.metadata().tau_down;
                    Pipeline::new(robot.clone(), c, Box::new(m))
                }
                Err(e) => {
                    eprintln!("shipped model: {e}");
                    return (plain, recover);
                }
            },
        };
        let mut p = match made {
            Ok(p) => p,
            Err(_) => return (plain, recover),
        };
        let mut rng = common::Rng(episode * 7 + 1);
        let mut q = common::reach_pose(robot, &mut rng);
        let speed = 0.05 + 0.1 * rng.next();
        for k in 0..120u64 {
            let t = k as f64 * common::DT;
            let chunk = (k % 3 == 0).then(|| {
                let mut actions = vec![0.0; 16 * 14];
                for s in 0..16 {
                    actions[s * 14 + 1] = -speed * common::DT;
                    actions[s * 14 + 8] = speed * common::DT;
                    actions[s * 14 + 6] = q[12];
                    actions[s * 14 + 13] = q[13];
                }
                cofree_core::pipeline::Chunk {
                    seq: k + 1,
                    stamp: t,
                    task_id: 0,
                    mode: ChunkMode::Cartesian,
                    dt: common::DT,
                    horizon: 16,
                    beams: 1,
                    actions,
                    z: (0..z_dim)
                        .map(|i| ((i * 7 + k as usize) % 11) as f32 / 11.0 - 0.5)
                        .collect(),
                }
            });
            let input = StepInput {
                t,
                q: q.clone(),
                chunk,
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            };
            let start = Instant::now();
            let out = p.step(&input);
            let ns = start.elapsed().as_nanos() as f64;
            if out.decision.state == GateState::Recovering {
                recover.push(ns);
            } else if !out.decision.candidates.is_empty() {
                plain.push(ns);
            }
            if let Some(c) = out.command {
                q = c;
            }
        }
    }
    (plain, recover)
}
