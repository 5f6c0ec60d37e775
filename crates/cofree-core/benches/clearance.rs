//! Clearance of one configuration (minimum distance, and with witness points).
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)] // bench harness: a setup failure aborts the bench
mod common;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn clearance(c: &mut Criterion) {
    let Some(checker) = common::checker() else {
        return;
    };
    let robot = checker.robot().clone();
    let mut rng = common::Rng(5);
    let qs: Vec<Vec<f64>> = (0..256)
        .map(|_| common::reach_pose(&robot, &mut rng))
        .collect();
    let mut ws = checker.workspace();
    let mut i = 0;
    c.bench_function("min_distance_one_config", |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            checker.min_distance(black_box(&qs[i]), &mut ws)
        })
    });
    c.bench_function("clearance_with_witness_one_config", |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            checker.clearance(black_box(&qs[i]), &mut ws)
        })
    });
}

criterion_group!(benches, clearance);
criterion_main!(benches);
