//! One control step, N = 16 candidates, H = 16, geometric estimator, over a scenario in which
//! the arms converge, get blocked and recover (bench_summary splits executing and
//! recovering cycles).
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)] // bench harness: a setup failure aborts the bench
mod common;
use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput};
use criterion::{Criterion, criterion_group, criterion_main};
use std::time::{Duration, Instant};

fn chunk(seq: u64, t: f64, speed: f64) -> Chunk {
    let mut actions = vec![0.0; 16 * 14];
    for s in 0..16 {
        actions[s * 14 + 1] = -speed * common::DT;
        actions[s * 14 + 8] = speed * common::DT;
        actions[s * 14 + 6] = 0.02;
        actions[s * 14 + 13] = 0.02;
    }
    Chunk {
        seq,
        stamp: t,
        task_id: 0,
        mode: ChunkMode::Cartesian,
        dt: common::DT,
        horizon: 16,
        beams: 1,
        actions,
        z: vec![],
    }
}

fn step(c: &mut Criterion) {
    let Some(robot) = common::ok_or_skip(cofree_core::robot::Robot::piper_dual(), "model") else {
        return;
    };
    c.bench_function("step_n16_h16_converging_scenario", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let fresh = || {
                common::ok_or_skip(
                    Pipeline::geometric(robot.clone(), PipelineConfig::default()),
                    "pipeline",
                )
            };
            let Some(mut p) = fresh() else {
                return total;
            };
            let mut rng = common::Rng(5);
            let mut q = common::reach_pose(&robot, &mut rng);
            for k in 0..iters {
                let k = k % 150;
                if k == 0 {
                    let Some(next) = fresh() else {
                        return total;
                    };
                    p = next;
                    q = common::reach_pose(&robot, &mut rng);
                }
                let t = k as f64 * common::DT;
                let input = StepInput {
                    t,
                    q: q.clone(),
                    chunk: (k % 3 == 0).then(|| chunk(k + 1, t, 0.1)),
                    objects: [None, None],
                    hold: None,
                    contact: None,
                    joined: false,
                };
                let start = Instant::now();
                let out = p.step(&input);
                total += start.elapsed();
                q = out.command.unwrap_or(q);
            }
            total
        })
    });
}

criterion_group!(benches, step);
criterion_main!(benches);
