//! Forward kinematics of both arms (all link poses) and of one tip.
#![allow(missing_docs, clippy::expect_used, clippy::unwrap_used)] // bench harness: a setup failure aborts the bench
mod common;
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn fk(c: &mut Criterion) {
    let Some(checker) = common::checker() else {
        return;
    };
    let robot = checker.robot().clone();
    let mut rng = common::Rng(3);
    let q = common::reach_pose(&robot, &mut rng);
    let mut poses = vec![nalgebra::Isometry3::identity(); robot.num_links()];
    c.bench_function("fk_all_links_both_arms", |b| {
        b.iter(|| robot.fk_links_into(black_box(&q), &mut poses))
    });
    c.bench_function("fk_both_tips", |b| b.iter(|| robot.ee_poses(black_box(&q))));
}

criterion_group!(benches, fk);
criterion_main!(benches);
