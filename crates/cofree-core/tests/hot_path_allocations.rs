//! The labelling hot path allocates nothing once its workspace is warm (counted with a
//! global allocator wrapper). Only a penetrating pair of general shapes (box, cylinder,
//! hull) allocates, inside parry's EPA penetration-depth query.
#![allow(clippy::unwrap_used, clippy::expect_used)]
// test helpers outside #[test] functions

// A counting allocator needs `unsafe impl GlobalAlloc`; this test binary alone allows it.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use cofree_core::clearance::{CollisionChecker, LabelConfig};
use cofree_core::kinematics::{ChunkMode, TrajectoryConfig};
use cofree_core::robot::{Arm, Robot, Shape};
use nalgebra::Isometry3;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only allocations of the test's own thread count (the harness has threads too).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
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
    let probe = ALLOCATIONS.load(Ordering::Relaxed);
    drop(std::hint::black_box(Vec::<u8>::with_capacity(64)));
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > probe);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..20 {
        c.label_chunk(&q0, &joint, ChunkMode::Joint, dt, &tc, &lc, &mut s)
            .unwrap();
        c.label_chunk(&q0, &cart, ChunkMode::Cartesian, dt, &tc, &lc, &mut s)
            .unwrap();
        c.min_distance(&q0, &mut s.ws).unwrap();
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(false));
    assert_eq!(
        after - before,
        0,
        "the hot path allocated {} times",
        after - before
    );
}
