//! The labelling hot path and the control step (geometric estimator, executing) allocate
//! nothing once their buffers are warm (counted with a global allocator wrapper). Only a penetrating pair of general shapes (box, cylinder,
//! hull) allocates, inside parry's EPA penetration-depth query.
#![allow(clippy::unwrap_used, clippy::expect_used)]
// test helpers outside #[test] functions

// A counting allocator needs `unsafe impl GlobalAlloc`; this test binary alone allows it.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};

use cofree_core::clearance::{CollisionChecker, LabelConfig};
use cofree_core::gate::GateState;
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput};
use cofree_core::robot::{Arm, Robot, Shape};
use nalgebra::Isometry3;

struct Counting;

thread_local! {
    /// Only allocations of the test's own thread count (the harness has threads too, and
    /// runs the tests in parallel).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    static ALLOCATIONS: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// This thread's counted allocations so far.
fn counted() -> usize {
    ALLOCATIONS.with(std::cell::Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn queries_do_not_allocate() {
    // chunks whose arms approach but stay clear, like most of a dataset
    let robot = Robot::piper_dual().unwrap();
    let mut c = CollisionChecker::new(robot.clone(), 0.0).unwrap();
    c.attach(
        Arm::Left,
        Shape::Cylinder {
            radius: 0.03,
            length: 0.1,
        },
        Isometry3::translation(0.0, 0.0, 0.02),
    )
    .unwrap();
    let mut s = c.label_scratch();
    let (tc, lc) = (TrajectoryConfig::default(), LabelConfig::default());
    let mut q0 = robot.mid_configuration();
    q0[0] = -0.4;
    q0[6] = 0.4;
    let dt = 1.0 / 30.0;
    let joint: Vec<f64> = (1..=16)
        .flat_map(|k| {
            let mut q = q0.clone();
            q[0] -= 0.005 * k as f64;
            q[6] += 0.005 * k as f64;
            q
        })
        .collect();
    let mut cart = vec![0.0; 16 * 14];
    for k in 0..16 {
        cart[k * 14 + 1] = -0.003;
        cart[k * 14 + 8] = 0.003;
        cart[k * 14 + 6] = q0[12];
        cart[k * 14 + 13] = q0[13];
    }
    // warm up: buffers grow to their final size
    for _ in 0..3 {
        c.label_chunk(&q0, &joint, ChunkMode::Joint, dt, &tc, &lc, &mut s)
            .unwrap();
        c.label_chunk(&q0, &cart, ChunkMode::Cartesian, dt, &tc, &lc, &mut s)
            .unwrap();
        c.min_distance(&q0, &mut s.ws).unwrap();
    }
    COUNTING.with(|c| c.set(true));
    // the counter sees this thread's allocations
    let probe = counted();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(64)));
    assert!(counted() > probe);
    let before = counted();
    for _ in 0..20 {
        c.label_chunk(&q0, &joint, ChunkMode::Joint, dt, &tc, &lc, &mut s)
            .unwrap();
        c.label_chunk(&q0, &cart, ChunkMode::Cartesian, dt, &tc, &lc, &mut s)
            .unwrap();
        c.min_distance(&q0, &mut s.ws).unwrap();
    }
    let after = counted();
    COUNTING.with(|c| c.set(false));
    assert_eq!(
        after - before,
        0,
        "the hot path allocated {} times",
        after - before
    );
}

/// Allocations of this thread while `f` runs.
fn allocations<T>(f: impl FnOnce() -> T) -> (usize, T) {
    COUNTING.with(|c| c.set(true));
    let before = counted();
    let out = f();
    let after = counted();
    COUNTING.with(|c| c.set(false));
    (after - before, out)
}

#[test]
fn a_step_on_an_unchanged_chunk_does_not_allocate() {
    // the arms move apart, a new Cartesian chunk every third cycle (10 Hz at 30 Hz)
    let robot = Robot::piper_dual().unwrap();
    let mut p = Pipeline::geometric(robot.clone(), PipelineConfig::default()).unwrap();
    let dt = 1.0 / 30.0;
    let chunk = |seq: u64, t: f64| {
        let mut actions = vec![0.0; 16 * 14];
        for s in 0..16 {
            actions[s * 14 + 1] = 0.0005;
            actions[s * 14 + 8] = -0.0005;
            actions[s * 14 + 6] = 0.03;
            actions[s * 14 + 13] = 0.03;
        }
        Chunk {
            seq,
            stamp: t,
            task_id: 0,
            mode: ChunkMode::Cartesian,
            dt,
            horizon: 16,
            beams: 1,
            actions,
            z: vec![],
        }
    };
    let mut input = StepInput {
        q: robot.mid_configuration(),
        ..StepInput::default()
    };
    let mut out = p.step(&input);
    let (mut same, mut fresh) = (0, 0);
    for k in 0..90u64 {
        input.t = k as f64 * dt;
        input.chunk = (k % 3 == 0).then(|| chunk(k + 1, input.t));
        let (n, ()) = allocations(|| p.step_into(&input, &mut out));
        assert_eq!(out.decision.state, GateState::Normal, "cycle {k}");
        assert_eq!(out.decision.candidates.len(), 16);
        if k >= 30 {
            if input.chunk.is_some() {
                fresh += n;
            } else {
                same += n;
            }
        }
        input.q.clone_from(out.command.as_ref().unwrap());
    }
    assert_eq!(
        same, 0,
        "60 cycles on unchanged chunks allocated {same} times"
    );
    // a new chunk: the pipeline's own copy (its shared handle and its actions)
    assert!(fresh <= 2 * 20, "20 new chunks allocated {fresh} times");
}
