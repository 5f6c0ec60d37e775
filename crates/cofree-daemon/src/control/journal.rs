//! The cycle's records, off the control thread. A cycle moves what it saw and did (the arm
//! samples, the chunks taken, the step input and output) into a [`CycleLog`] and hands it
//! to the journal thread (`cofree-journal`) over a bounded queue. That thread builds the
//! MCAP records, serializes them into the logger's queue and sends the emptied `CycleLog`
//! back, so the next cycle reuses its buffers: the control thread formats, serializes and
//! allocates nothing for its records. (Events are the exception: a fault, a rejected chunk,
//! lost feedback are formatted where they happen, once per change.)
//!
//! The journal also keeps the live latency percentiles of the status ([`LiveLatency`]):
//! histograms of its own over the cycles it receives, summarized about once a second
//! ([`LIVE_EVERY`] cycles), off the control thread.
//!
//! When the queue is full (the journal thread has fallen more than [`QUEUE_CYCLES`] cycles
//! behind) the cycle's records are dropped and counted with the logger's own drops, which
//! report themselves in the log (`log_dropped`). Closing the journal (or dropping it)
//! waits until every cycle handed over has reached the logger.

use std::sync::Arc;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};

use cofree_core::pipeline::{StepInput, StepOutput};

use super::MAX_CHUNK_RECORDS;
use super::build::{chunk_disposition, feedback_record, status_record};
use super::latency::{Latency, LiveLatency};
use super::scene::Scene;
use crate::arm::ArmSample;
use crate::ipc::{ChunkOutcome, SubscriberStats};
use crate::logging::McapLogger;
use crate::records::{ChunkRecord, CommandRecord, DecisionRecord, StepInputRecord, topics};

/// Cycles the queue to the journal thread holds (about 4 s at 30 Hz).
pub const QUEUE_CYCLES: usize = 128;

/// Cycles between two refreshes of the live latency percentiles (1 s at 30 Hz).
pub const LIVE_EVERY: u64 = 30;

/// What one cycle hands to the journal: owned values, moved, never copied.
pub(super) struct CycleLog {
    pub(super) cycle: u64,
    /// MCAP log time (ns).
    pub(super) t_ns: u64,
    /// Cycle time and when the commands were written (s, monotonic).
    pub(super) t: f64,
    pub(super) t_out: f64,
    pub(super) step_s: f64,
    /// Start lateness of a timer-driven cycle (s; None when a chunk started it).
    pub(super) lateness_s: Option<f64>,
    /// Publish stamp of the chunk this cycle took to its command on the bus (s).
    pub(super) publish_to_can_s: Option<f64>,
    pub(super) samples: [ArmSample; 2],
    /// Every chunk taken this cycle.
    pub(super) chunks: Vec<ChunkOutcome>,
    /// Chunks rejected before this cycle's (for their records).
    pub(super) rejected_before: u64,
    pub(super) input: StepInput,
    pub(super) out: StepOutput,
    /// The command was written to both arms.
    pub(super) sent: bool,
    /// The arms hold this cycle.
    pub(super) holding: bool,
    /// The subscriber's totals after this cycle's drain.
    pub(super) chunk_stats: SubscriberStats,
    pub(super) overruns: u64,
    pub(super) records_suppressed: u64,
    /// The chosen candidate's joint trajectory (row-major `plan_steps x dof`) for the scene;
    /// empty when none was chosen or no scene is drawn.
    pub(super) plan: Vec<f64>,
    pub(super) plan_steps: usize,
}

impl Default for CycleLog {
    fn default() -> Self {
        CycleLog {
            cycle: 0,
            t_ns: 0,
            t: 0.0,
            t_out: 0.0,
            step_s: 0.0,
            lateness_s: None,
            publish_to_can_s: None,
            samples: Default::default(),
            chunks: Vec::new(),
            rejected_before: 0,
            input: StepInput::default(),
            out: StepOutput::empty(),
            sent: false,
            holding: false,
            chunk_stats: SubscriberStats::default(),
            overruns: 0,
            records_suppressed: 0,
            plan: Vec::new(),
            plan_steps: 0,
        }
    }
}

impl CycleLog {
    /// The messages its records make: per arm a feedback record, the chunk records, the
    /// step input, the decision, the command when sent, the status.
    fn messages(&self) -> u64 {
        let chunks = ChunkLimit::default().kept(&self.chunks);
        (2 + chunks + 3 + usize::from(self.sent)) as u64
    }

    /// Writes its records to `log` (serialized here, on the journal thread).
    fn write(&self, log: &McapLogger) {
        let (cycle, t_ns) = (self.cycle, self.t_ns);
        for (i, s) in self.samples.iter().enumerate() {
            let _ = log.log(topics::FEEDBACK, t_ns, &feedback_record(cycle, i, s));
        }
        let mut limit = ChunkLimit::default();
        for o in &self.chunks {
            if !limit.keep(o) {
                continue;
            }
            let (accepted, reason) = chunk_disposition(&o.status);
            let rec = ChunkRecord {
                cycle,
                seq: o.seq,
                stamp: o.stamp,
                accepted,
                reason,
                rejected_total: self.rejected_before,
            };
            let _ = log.log(topics::CHUNK, t_ns, &rec);
        }
        let _ = log.log(
            topics::STEP_INPUT,
            t_ns,
            &StepInputRecord {
                cycle,
                input: self.input.clone(),
            },
        );
        let rec = DecisionRecord {
            cycle,
            decision: self.out.decision.clone(),
            command: self.out.command.clone(),
            step_us: self.step_s * 1e6,
        };
        let _ = log.log(topics::DECISION, t_ns, &rec);
        if self.sent
            && let Some(q) = &self.out.command
        {
            let rec = CommandRecord {
                cycle,
                q: q.clone(),
                hold: self.holding,
                latency_us: (self.t_out - self.t) * 1e6,
            };
            let _ = log.log(topics::COMMAND, t_ns, &rec);
        }
        let status = status_record(
            cycle,
            &self.out.decision,
            &self.chunk_stats,
            self.overruns,
            self.records_suppressed,
        );
        let _ = log.log(topics::STATUS, t_ns, &status);
    }
}

/// The control thread's end of the journal.
pub(super) struct Journal {
    tx: Option<Sender<CycleLog>>,
    back: Receiver<CycleLog>,
    log: Arc<McapLogger>,
    thread: Option<JoinHandle<()>>,
}

impl Journal {
    /// Starts the journal thread over `log`, keeping `live` up to date and drawing `scene`
    /// (when given). Fails only when the thread cannot be spawned.
    pub(super) fn start(
        log: Arc<McapLogger>,
        live: Arc<LiveLatency>,
        mut scene: Option<Scene>,
    ) -> std::io::Result<Journal> {
        let (tx, rx) = crossbeam_channel::bounded::<CycleLog>(QUEUE_CYCLES);
        // room for every CycleLog in flight, so that returning one never blocks or drops
        let (back_tx, back) = crossbeam_channel::bounded(QUEUE_CYCLES + 2);
        let writer = Arc::clone(&log);
        let thread = std::thread::Builder::new()
            .name("cofree-journal".into())
            .spawn(move || {
                let mut hist: [Latency; 3] = Default::default();
                let mut n = 0u64;
                for c in rx {
                    c.write(&writer);
                    if let Some(s) = scene.as_mut() {
                        s.maybe_write(&c, &writer);
                    }
                    hist[0].record(c.step_s);
                    for (h, v) in hist[1..].iter_mut().zip([c.publish_to_can_s, c.lateness_s]) {
                        if let Some(v) = v {
                            h.record(v);
                        }
                    }
                    let _ = back_tx.try_send(c);
                    n += 1;
                    if n % LIVE_EVERY == 1 {
                        for (k, h) in hist.iter().enumerate() {
                            live.store(k, h.summary());
                        }
                    }
                }
            })?;
        Ok(Journal {
            tx: Some(tx),
            back,
            log,
            thread: Some(thread),
        })
    }

    /// A `CycleLog` to fill: one the journal thread has written and returned (its buffers
    /// already grown), else a new one (the first cycles only).
    pub(super) fn spare(&self) -> CycleLog {
        self.back.try_recv().unwrap_or_default()
    }

    /// Hands a filled `CycleLog` over; never blocks. When the queue is full its records are
    /// dropped and counted with the logger's drops.
    pub(super) fn send(&self, c: CycleLog) {
        let Some(tx) = &self.tx else {
            self.log.count_dropped(c.messages());
            return;
        };
        match tx.try_send(c) {
            Ok(()) => {}
            Err(TrySendError::Full(c) | TrySendError::Disconnected(c)) => {
                self.log.count_dropped(c.messages());
            }
        }
    }

    /// Waits until every `CycleLog` handed over has been written to the logger, and stops
    /// the journal thread.
    pub(super) fn close(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the journal thread panicked: some cycle records are lost");
        }
    }
}

impl Drop for Journal {
    fn drop(&mut self) {
        self.close();
    }
}

/// Which chunks of a cycle get a `ChunkRecord`: at most [`MAX_CHUNK_RECORDS`], the accepted
/// one always (the control thread counts the others, the journal skips them).
#[derive(Default)]
pub(super) struct ChunkLimit {
    logged: usize,
}

impl ChunkLimit {
    /// Whether `o` gets a record (in arrival order).
    pub(super) fn keep(&mut self, o: &ChunkOutcome) -> bool {
        if self.logged >= MAX_CHUNK_RECORDS && o.status != crate::ipc::ChunkStatus::Accepted {
            return false;
        }
        self.logged += 1;
        true
    }

    /// How many of `chunks` get a record.
    pub(super) fn kept(mut self, chunks: &[ChunkOutcome]) -> usize {
        chunks.iter().filter(|o| self.keep(o)).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logging::{LogConfig, LogReader, LogSetup};
    use crate::records::StatusRecord;

    #[test]
    fn cycles_are_written_off_the_thread_and_counted_when_they_cannot_be() {
        let dir = std::env::temp_dir().join(format!(
            "cofree-journal-{}-{}",
            std::process::id(),
            crate::clock::wall_ns()
        ));
        let cfg = LogConfig {
            dir: dir.clone(),
            fsync: false,
            ..LogConfig::default()
        };
        let log = Arc::new(McapLogger::open(&cfg, LogSetup::cofree()).unwrap());
        let live = Arc::new(LiveLatency::default());
        let mut j = Journal::start(Arc::clone(&log), Arc::clone(&live), None).unwrap();
        let mut c = j.spare();
        c.cycle = 7;
        c.step_s = 2e-4;
        c.out.decision.clearance_m = 0.05;
        j.send(c);
        j.close();
        // the first cycle refreshes the live percentiles
        assert!((live.load()[0][0] - 0.2).abs() < 1e-3, "{:?}", live.load());
        // a closed journal counts what it could not take: feedback x 2, step input,
        // decision, command, status
        let mut c = CycleLog {
            sent: true,
            ..CycleLog::default()
        };
        c.out.command = Some(vec![0.0; 14]);
        j.send(c);
        assert_eq!(log.dropped(), 6);
        log.close().unwrap();
        let r = LogReader::open(&dir).unwrap();
        let status: Vec<StatusRecord> = r
            .read_typed::<StatusRecord>(topics::STATUS)
            .map(|m| m.unwrap().1)
            .collect();
        assert_eq!(status.len(), 1);
        assert_eq!(status[0].cycle, 7);
        assert_eq!(r.topic(topics::FEEDBACK).count(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
