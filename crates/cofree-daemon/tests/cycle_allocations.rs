//! The control thread's cycle allocates nothing of its own: a running daemon cycle (two
//! simulated PiPERs, the chunk subscriber, the objects subscriber with a declared object, the
//! step, the status publisher, the journal and
//! the MCAP logger) is counted with a global allocator wrapper, once warm, while a
//! publisher streams chunks. The one allocation left is iceoryx2's: each published sample
//! gets a small shared handle on its loan, counted here on a publisher of its own.
#![allow(clippy::unwrap_used, clippy::expect_used)]
// A counting allocator needs `unsafe impl GlobalAlloc`; this test binary alone allows it.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::Chunk;
use cofree_daemon::config::{DaemonConfig, EstimatorKind};
use cofree_daemon::control::{ControlLoop, LoopConfig};
use cofree_daemon::ipc::{
    ChunkPayload, ChunkPublisher, IpcConfig, OBJECT_CYLINDER, OBJECTS_MAGIC, OBJECTS_VERSION,
    ObjectsPayload, ObjectsPublisher, StatusPayload, StatusPublisher, monotonic_s,
};
use cofree_daemon::logging::{LogSetup, McapLogger};
use cofree_daemon::service;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only allocations of the control thread count (the logger, the simulated firmware
    /// and the harness have threads of their own).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A slow Cartesian chunk that moves both tools apart (the gate stays open).
fn chunk(seq: u64, stamp: f64) -> Chunk {
    let mut actions = vec![0.0; 16 * 14];
    for s in 0..16 {
        actions[s * 14 + 1] = 0.0005;
        actions[s * 14 + 8] = -0.0005;
        actions[s * 14 + 6] = 0.03;
        actions[s * 14 + 13] = 0.03;
    }
    Chunk {
        seq,
        stamp,
        task_id: 0,
        mode: ChunkMode::Cartesian,
        dt: 1.0 / 30.0,
        horizon: 16,
        beams: 1,
        actions,
        z: vec![],
    }
}

/// Allocations of the control thread per cycle, over `cycles` cycles after a warm-up, with
/// a new chunk every third cycle.
fn count(cycles: u64) -> (usize, usize) {
    let dir = std::env::temp_dir().join(format!("cofree-alloc-{}", std::process::id()));
    let mut cfg = DaemonConfig::default();
    cfg.estimator.kind = EstimatorKind::Geometric;
    cfg.ipc = IpcConfig::with_prefix(&format!("cofree-test/alloc/{}", std::process::id()));
    cfg.log.dir = dir.clone();
    cfg.log.fsync = false;
    let (pipeline, info) = service::build_pipeline(&cfg).unwrap();
    let log = Arc::new(McapLogger::open(&cfg.log, LogSetup::cofree()).unwrap());
    let started = service::start(&cfg, &info, &log).unwrap();
    let lc = LoopConfig {
        period: cfg.period(),
        shadow: false,
        chunk_trigger: false,
        min_trigger_gap_s: 0.0,
        spin_s: 0.0,
        max_cycles: 0,
        max_duration_s: 0.0,
        scene_period_s: 0.1,
    };
    let mut lp = ControlLoop::new(
        lc,
        pipeline,
        started.arms,
        started.ipc.chunks,
        started.ipc.status,
        log.clone(),
        Arc::new(AtomicBool::new(false)),
    )
    .unwrap()
    .with_objects(started.ipc.objects);
    let publisher = ChunkPublisher::new(&cfg.ipc).unwrap();
    // the right gripper holds a cylinder the whole time (declared before the warm-up)
    let objects = ObjectsPublisher::new(&cfg.ipc).unwrap();
    let mut held = ObjectsPayload::ZEROED;
    held.magic = OBJECTS_MAGIC;
    held.version = OBJECTS_VERSION;
    held.seq = 1;
    held.kind[1] = OBJECT_CYLINDER;
    held.size[1] = [0.02, 0.1, 0.0];
    held.pose[1][2] = 0.05;
    objects.publish(&held).unwrap();
    let period = std::time::Duration::from_secs_f64(cfg.period());
    let mut seq = 0;
    let mut run = |n: u64, counted: bool| {
        let mut in_cycles = 0;
        let mut new_chunk_cycles = 0;
        for k in 0..n {
            let fresh = k % 3 == 0;
            if fresh {
                seq += 1;
                let p = ChunkPayload::from_chunk(&chunk(seq, monotonic_s())).unwrap();
                publisher.publish(&p).unwrap();
            }
            std::thread::sleep(period);
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            COUNTING.with(|c| c.set(counted));
            lp.run_cycle();
            COUNTING.with(|c| c.set(false));
            let n = ALLOCATIONS.load(Ordering::Relaxed) - before;
            if fresh {
                new_chunk_cycles += n;
            } else {
                in_cycles += n;
            }
        }
        (in_cycles, new_chunk_cycles)
    };
    run(60, false);
    let counted = run(cycles, true);
    assert_eq!(lp.stats().command_errors, 0);
    assert_eq!(
        lp.stats().objects.accepted,
        1,
        "the declaration reached the loop"
    );
    drop(lp);
    log.close().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    counted
}

/// Allocations of one iceoryx2 status publish (a publisher of its own, warm).
fn per_publish() -> usize {
    let cfg = IpcConfig::with_prefix(&format!("cofree-test/alloc-probe/{}", std::process::id()));
    let publisher = StatusPublisher::new(&cfg).unwrap();
    let payload = StatusPayload::default();
    publisher.publish(&payload).unwrap();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    for _ in 0..10 {
        publisher.publish(&payload).unwrap();
    }
    COUNTING.with(|c| c.set(false));
    (ALLOCATIONS.load(Ordering::Relaxed) - before) / 10
}

#[test]
fn a_running_daemon_cycle_allocates_nothing_of_its_own() {
    let iceoryx2 = per_publish();
    let (same_chunk, new_chunk) = count(90);
    eprintln!(
        "allocations: {same_chunk} in 60 cycles on unchanged chunks, {new_chunk} in 30 with a \
         new chunk; iceoryx2: {iceoryx2} per published sample"
    );
    assert!(
        iceoryx2 <= 1,
        "iceoryx2 allocates {iceoryx2} times per sample"
    );
    assert_eq!(
        same_chunk,
        60 * iceoryx2,
        "60 cycles on unchanged chunks: {same_chunk} allocations, {} of them iceoryx2's",
        60 * iceoryx2
    );
    // a new chunk: its decoded copy, its outcome, the step's own copy
    assert!(new_chunk <= 30 * (iceoryx2 + 5), "{new_chunk}");
}
