//! Horizon labels of one 16-step chunk: joint space, and Cartesian with IK.
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)] // bench harness: a setup failure aborts the bench
mod common;
use cofree_core::clearance::LabelConfig;
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn label(c: &mut Criterion) {
    let Some(checker) = common::checker() else {
        return;
    };
    let robot = checker.robot().clone();
    let (tc, lc) = (TrajectoryConfig::default(), LabelConfig::default());
    let mut s = checker.label_scratch();
    for (name, mode, data) in [
        (
            "label_joint_chunk_h16",
            ChunkMode::Joint,
            common::joint_chunks(&robot, 512, 11),
        ),
        (
            "label_cartesian_chunk_h16_ik",
            ChunkMode::Cartesian,
            common::cartesian_chunks(&robot, 512, 13),
        ),
    ] {
        let mut i = 0;
        c.bench_function(name, |b| {
            b.iter(|| {
                i = (i + 1) % data.len();
                let (q0, ch) = &data[i];
                checker.label_chunk(
                    black_box(q0),
                    black_box(ch),
                    mode,
                    common::DT,
                    &tc,
                    &lc,
                    &mut s,
                )
            })
        });
    }
}

criterion_group!(benches, label);
criterion_main!(benches);
