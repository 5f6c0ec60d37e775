//! The 30 Hz control loop: feedback in, newest chunk in, `Pipeline::step`, commands out, every
//! decision logged, status published (with the measured joint state the step used). It runs
//! on its own thread; the daemon's tokio runtime only handles signals and housekeeping.
//!
//! Timing: cycle k is due at `t0 + k * period` (absolute deadlines, `clock_nanosleep`; the
//! last `spin_s` of each wait polls the clock, and the chunk subscriber, instead of sleeping,
//! so that the kernel's wake-up latency does not delay the cycle). With
//! `chunk_trigger` the loop also wakes when a chunk arrives (iceoryx2 event, no polling) and
//! drains the subscriber at every wake; when the drain holds an *accepted* chunk it runs a
//! cycle at once and re-phases its schedule to that chunk, so a chunk reaches the CAN bus
//! after one step's compute time instead of up to a period later. A chunk-triggered cycle
//! is at least `min_trigger_gap_s` after the previous chunk-triggered one (a flood of chunks
//! cannot run the loop faster than `1 / min_trigger_gap_s`: the schedule is re-phased to
//! each, so no timer-driven cycle comes between), but does not wait after a timer-driven
//! cycle (a chunk that arrives just after one would otherwise wait the gap out). Rejected
//! chunks never trigger a cycle:
//! they are counted and logged with the next cycle. The step's limits hold per unit of real
//! time whatever the cycle rate (`Pipeline::step` uses the time since the last command).
//!
//! Records: the cycle hands what it saw and did to the journal thread (`journal.rs`) as owned
//! values, which builds and serializes the records there; the control thread does the
//! step, the bus and the status.
//!
//! Counting: every chunk taken is counted by the subscriber (accepted, superseded, rejected
//! per reason, sequence gaps); the counters are in the status payload and in every
//! `StatusRecord`. Per cycle at most [`MAX_CHUNK_RECORDS`] chunks get their own
//! `ChunkRecord` (the accepted one always); warnings about rejected chunks are limited to
//! one line per reason per second, with the number of those not shown.
//!
//! Safety: the step itself holds on a stale, missing, rejected or exhausted chunk and on lost
//! feedback (its command is then the hold position); shadow mode passes `ShadowMode` as the
//! hold reason, so decisions are made and logged while the arms hold. A fault either arm's
//! firmware reports ([`crate::arm::firmware_faults`]: emergency stop, collision, joint
//! communication, driver flags, joint limit, arm fault, not under CAN control) holds both
//! arms with that class's reason; the loop keeps commanding the hold position and logs an
//! event when a fault appears, changes or clears. Every such reason is a gate fault, so once
//! cleared the arms resume only after `k_resume` good cycles. The loop never disables the
//! motors.
//!
//! The joint vector and the commands are mapped to the motors by joint name
//! ([`JointLayout`]), whatever order the model lists its joints in.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use cofree_core::clearance::AttachedObject;
use cofree_core::gate::Reason;
use cofree_core::pipeline::Pipeline;

use crate::arm::{ArmIo, FAULT_CLASSES, FirmwareFault};
use crate::ipc::{
    ChunkSubscriber, ObjectsStats, ObjectsSubscriber, Received, Rejection, StatusPublisher,
    reason_name,
};
use crate::layout::{JointLayout, LayoutError};
use crate::logging::McapLogger;
use crate::records::{EventRecord, topics};
use crate::{clock, rt};

mod build;
mod cycle;
mod journal;
use journal::Journal;
pub use journal::QUEUE_CYCLES as JOURNAL_QUEUE_CYCLES;
mod latency;
mod scene;
pub use latency::{LIVE_MEASURES, Latency, LatencySummary, LiveLatency};
use scene::Scene;
pub use scene::visual_scene;
mod warn;

use build::ARM_NAMES;
pub use warn::WarnLimiter;

/// Settings of the loop (from `[control]`).
#[derive(Clone, Debug, PartialEq)]
pub struct LoopConfig {
    /// Period (s).
    pub period: f64,
    /// Shadow mode.
    pub shadow: bool,
    /// Wake on chunk arrival.
    pub chunk_trigger: bool,
    /// Shortest time between the start of a cycle and a chunk-triggered one (s).
    pub min_trigger_gap_s: f64,
    /// The last part of each wait (s) spent polling instead of sleeping (`control.spin_s`).
    pub spin_s: f64,
    /// Stop after this many cycles (0: no limit).
    pub max_cycles: u64,
    /// Stop after this long (s; 0: no limit).
    pub max_duration_s: f64,
    /// Shortest time between two updates of the log's 3D scene (s; 0: no scene), drawn on
    /// the journal thread (`log.scene_hz`).
    pub scene_period_s: f64,
}

/// Timing statistics of a run (histograms: fixed memory however long the run).
#[derive(Clone, Debug, Default)]
pub struct LoopStats {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles started by a chunk arrival.
    pub chunk_triggered: u64,
    /// Cycles whose work ended after the next deadline.
    pub overruns: u64,
    /// Start lateness of timer-driven cycles (s): |actual start - deadline|.
    pub lateness_s: Latency,
    /// Step compute times (s).
    pub step_s: Latency,
    /// Chunk arrival (taken from IPC) to last CAN frame written (s), for chunk-triggered
    /// cycles.
    pub chunk_to_can_s: Latency,
    /// Chunk publish stamp to last CAN frame written (s).
    pub publish_to_can_s: Latency,
    /// Commands that could not be written.
    pub command_errors: u64,
    /// Chunks counted but not given a `ChunkRecord` of their own (more than
    /// [`MAX_CHUNK_RECORDS`] in a cycle).
    pub chunk_records_suppressed: u64,
    /// Held-object declarations taken, accepted and refused.
    pub objects: ObjectsStats,
}

impl LoopStats {
    /// The loop's latency histograms by the name the stats JSON and the log's
    /// `cofree.latency` record give them.
    pub fn latencies(&self) -> [(&'static str, &Latency); 4] {
        [
            ("period_error", &self.lateness_s),
            ("step_time", &self.step_s),
            ("chunk_to_can", &self.chunk_to_can_s),
            ("publish_to_can", &self.publish_to_can_s),
        ]
    }
}

/// Most `ChunkRecord`s logged per cycle (the accepted chunk always is); the rest are only
/// counted (`StatusRecord.chunks`).
pub const MAX_CHUNK_RECORDS: usize = 32;

/// The loop and everything it owns.
pub struct ControlLoop {
    cfg: LoopConfig,
    pipeline: Pipeline,
    arms: [Box<dyn ArmIo>; 2],
    chunks: ChunkSubscriber,
    status: StatusPublisher,
    log: Arc<McapLogger>,
    stop: Arc<AtomicBool>,
    stats: LoopStats,
    cycle: u64,
    /// A chunk was rejected and no valid one has arrived since: hold.
    rejected_latch: bool,
    warn_limit: WarnLimiter,
    feedback_lost: [bool; 2],
    layout: JointLayout,
    /// The firmware faults each arm reported last (what the events were logged for).
    faults: [Vec<FirmwareFault>; 2],
    /// Where each cycle's records go (built and serialized off this thread).
    journal: Journal,
    /// The status's latency percentiles (kept by the journal).
    live: Arc<LiveLatency>,
    /// The start lateness of the cycle about to run (timer-driven cycles).
    lateness: Option<f64>,
    /// The held-object declarations (None: the loop knows of no held objects).
    objects: Option<ObjectsSubscriber>,
    /// The declaration in force: the objects each gripper holds, and whether they are the
    /// two grasps of one object.
    declared: ([Option<AttachedObject>; 2], bool),
    /// The newest declaration was refused and no valid one has arrived since: hold.
    objects_latch: bool,
}

/// Why a [`ControlLoop`] could not be built.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The robot model is not two PiPER arms.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// The journal thread could not be started.
    #[error("starting the journal thread: {0}")]
    Thread(#[from] std::io::Error),
}

/// The hold reason of the firmware faults of both arms: the most severe class either
/// reports, `None` when neither reports one.
pub fn firmware_hold(faults: &[Vec<FirmwareFault>; 2]) -> Option<Reason> {
    FAULT_CLASSES
        .iter()
        .copied()
        .find(|r| faults.iter().flatten().any(|f| f.reason == *r))
}

/// MCAP log time: wall clock (ns since the Unix epoch), what Foxglove shows; the step
/// inputs keep their monotonic `t`.
pub use crate::clock::wall_ns;

impl ControlLoop {
    /// A loop over its parts; `stop` ends it (checked every cycle). Fails if the pipeline's
    /// robot model is not two PiPER arms ([`JointLayout::from_robot`]) or the journal
    /// thread cannot be started.
    pub fn new(
        cfg: LoopConfig,
        pipeline: Pipeline,
        arms: [Box<dyn ArmIo>; 2],
        chunks: ChunkSubscriber,
        status: StatusPublisher,
        log: Arc<McapLogger>,
        stop: Arc<AtomicBool>,
    ) -> Result<ControlLoop, LoopError> {
        let layout = JointLayout::from_robot(pipeline.checker().robot())?;
        let live = Arc::new(LiveLatency::default());
        let scene = (cfg.scene_period_s > 0.0)
            .then(|| Scene::new(pipeline.checker().clone(), cfg.scene_period_s));
        let journal = Journal::start(Arc::clone(&log), Arc::clone(&live), scene)?;
        Ok(ControlLoop {
            journal,
            live,
            lateness: None,
            cfg,
            pipeline,
            arms,
            chunks,
            status,
            log,
            stop,
            stats: LoopStats::default(),
            cycle: 0,
            rejected_latch: false,
            warn_limit: WarnLimiter::new(1.0),
            feedback_lost: [false; 2],
            layout,
            faults: [Vec::new(), Vec::new()],
            objects: None,
            declared: ([None, None], false),
            objects_latch: false,
        })
    }

    /// Takes the held-object declarations of `objects` every cycle (the objects the step's
    /// collision model attaches to the tool frames; until the first valid one, none).
    pub fn with_objects(mut self, objects: ObjectsSubscriber) -> ControlLoop {
        self.objects = Some(objects);
        self
    }

    /// Logs what changed in one arm's firmware faults: an error event per fault class that
    /// appeared or changed (kind = its reason, message = arm, joints, bits), an info event
    /// `fault_cleared` per class that went away.
    fn fault_events(&mut self, arm: usize, now: Vec<FirmwareFault>) {
        if now == self.faults[arm] {
            return;
        }
        let name = ARM_NAMES[arm];
        for f in &now {
            if !self.faults[arm].contains(f) {
                let kind = reason_name(f.reason);
                let joints = if f.joints.is_empty() {
                    "all".to_string()
                } else {
                    format!("{:?}", f.joints)
                };
                self.event(
                    "error",
                    &kind,
                    format!(
                        "{name} arm: {kind} on joints {joints}: {}; holding both arms",
                        f.detail
                    ),
                );
            }
        }
        for f in &self.faults[arm] {
            if !now.iter().any(|g| g.reason == f.reason) {
                let kind = reason_name(f.reason);
                self.event(
                    "info",
                    "fault_cleared",
                    format!("{name} arm: {kind} cleared"),
                );
            }
        }
        self.faults[arm] = now;
    }

    /// One warning line per rejection code and second, with the number not shown.
    fn warn_rejected(&mut self, seq: u64, why: &Rejection, t: f64) {
        if let Some(held) = self.warn_limit.allow(why.code(), t) {
            let more = if held > 0 {
                format!(" ({held} more `{}` since the last such line)", why.code())
            } else {
                String::new()
            };
            self.event(
                "warn",
                "chunk_rejected",
                format!("chunk seq {seq}: {}: {why}{more}", why.code()),
            );
        }
    }

    fn event(&self, level: &str, kind: &str, message: String) {
        match level {
            "error" => tracing::error!(kind, "{message}"),
            "warn" => tracing::warn!(kind, "{message}"),
            _ => tracing::info!(kind, "{message}"),
        }
        let rec = EventRecord {
            cycle: self.cycle,
            level: level.into(),
            kind: kind.into(),
            message,
        };
        let _ = self.log.log(topics::EVENT, wall_ns(), &rec);
    }

    /// Runs one cycle now, with the chunks the subscriber holds (no wait): what [`run`]
    /// does at each deadline, for tools and tests that drive the loop themselves.
    ///
    /// [`run`]: ControlLoop::run
    pub fn run_cycle(&mut self) {
        let mut received = Received::default();
        if let Err(e) = self.chunks.wait_until_into(0.0, &mut received) {
            self.event("error", "ipc_error", format!("chunk subscriber: {e}"));
        }
        self.cycle_once(clock::monotonic_s(), received, false);
    }

    /// The statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Runs until `stop`, `max_cycles` or `max_duration_s`; returns the statistics.
    pub fn run(mut self) -> LoopStats {
        let period = self.cfg.period;
        let gap = self.cfg.min_trigger_gap_s.max(0.0);
        let spin = self.cfg.spin_s.max(0.0);
        let t_start = clock::monotonic_s();
        let mut next = t_start + period;
        let mut last_triggered = f64::NEG_INFINITY;
        // the systemd watchdog, pinged four times per period it asked for (not every cycle);
        // under a notify socket that named no watchdog for this process (a wrapper as the
        // main process), ten times a second, as the socket's owner may still expect them
        let ping_every = rt::notify::watchdog_period()
            .map(|p| p.as_secs_f64() / 4.0)
            .or_else(|| std::env::var_os("NOTIFY_SOCKET").map(|_| 0.1));
        let mut last_ping = f64::NEG_INFINITY;
        self.event(
            "info",
            "loop_start",
            format!("control loop at {:.1} Hz", 1.0 / period),
        );
        while !self.stop.load(Ordering::Relaxed) {
            if self.cfg.max_cycles > 0 && self.cycle >= self.cfg.max_cycles {
                break;
            }
            if self.cfg.max_duration_s > 0.0
                && clock::monotonic_s() - t_start >= self.cfg.max_duration_s
            {
                break;
            }
            // Wait for the deadline, draining the subscriber at every wake; with chunk_trigger
            // an accepted chunk starts the cycle early, but not before `gap` after the last
            // chunk-triggered one.
            let mut received = Received::default();
            let mut triggered = false;
            if self.cfg.chunk_trigger {
                loop {
                    let now = clock::monotonic_s();
                    let earliest = last_triggered + gap;
                    if received.chunk.is_some() && now >= earliest {
                        triggered = true;
                        break;
                    }
                    if now >= next {
                        break;
                    }
                    let until = if received.chunk.is_some() {
                        earliest.min(next)
                    } else {
                        next
                    };
                    // sleep (woken by a chunk) until `spin` before it, then poll: a
                    // non-blocking drain per turn of the spin
                    let (wait_to, spinning) = if now < until - spin {
                        (until - spin, false)
                    } else {
                        (0.0, true)
                    };
                    if let Err(e) = self.chunks.wait_until_into(wait_to, &mut received) {
                        self.event("error", "ipc_error", format!("chunk subscriber: {e}"));
                        clock::sleep_until_spinning(until, spin);
                    } else if spinning {
                        std::hint::spin_loop();
                    }
                }
            }
            if !triggered {
                clock::sleep_until_spinning(next, spin);
                // what arrived meanwhile (a past deadline: no wait)
                if let Err(e) = self.chunks.wait_until_into(0.0, &mut received) {
                    self.event("error", "ipc_error", format!("chunk subscriber: {e}"));
                }
            }
            let t = clock::monotonic_s();
            if triggered {
                self.stats.chunk_triggered += 1;
                self.lateness = None;
                last_triggered = t;
                next = t + period;
            } else {
                self.stats.lateness_s.record(t - next);
                self.lateness = Some(t - next);
                next += period;
            }
            self.cycle_once(t, received, triggered);
            let end = clock::monotonic_s();
            if end > next {
                self.stats.overruns += 1;
                // skip the missed deadlines instead of running a burst of late cycles
                while next < end {
                    next += period;
                }
            }
            if let Some(every) = ping_every
                && end - last_ping >= every
            {
                rt::notify::watchdog();
                last_ping = end;
            }
        }
        for (code, n) in self.warn_limit.take_held() {
            self.event(
                "warn",
                "chunk_rejected",
                format!("{n} more `{code}` chunk rejections not shown (rate limit)"),
            );
        }
        let st = self.chunks.stats().clone();
        self.event(
            "info",
            "loop_stop",
            format!(
                "control loop stopped after {} cycles; chunks: {} received, {} accepted, {} superseded, {} rejected, {} dropped at the buffer, {} missing from the stream",
                self.cycle,
                st.received,
                st.accepted,
                st.skipped,
                st.rejected,
                st.dropped(),
                st.lost
            ),
        );
        // every cycle's records reach the logger before the caller closes it
        self.journal.close();
        self.stats
    }
}
