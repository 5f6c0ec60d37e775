//! One control cycle, in stages: feedback in, chunks in, the step, commands out, records.

use std::time::Instant;

use cofree_core::pipeline::{StepInput, StepOutput};
use cofree_core::robot::Arm;

use super::build::{
    ARM_NAMES, chunk_disposition, feedback_record, hold_reason, holding, status_flags,
    status_record,
};
use super::{ControlLoop, MAX_CHUNK_RECORDS, firmware_hold, wall_ns};
use crate::arm::ArmSample;
use crate::clock;
use crate::ipc::{ChunkStatus, Received, StatusCounters, StatusPayload};
use crate::records::{ChunkRecord, CommandRecord, DecisionRecord, StepInputRecord, topics};

/// What one cycle saw and did, for its records.
struct Cycle {
    cycle: u64,
    t: f64,
    /// MCAP log time (ns).
    t_ns: u64,
    /// When the commands were written (s).
    t_out: f64,
    step_s: f64,
    samples: [ArmSample; 2],
    input: StepInput,
    out: StepOutput,
    /// The command written to both arms (None: not written).
    sent: Option<Vec<f64>>,
}

impl ControlLoop {
    /// Runs one cycle at `t` with the chunks `received` since the last one.
    pub(super) fn cycle_once(&mut self, t: f64, received: Received, triggered: bool) {
        self.cycle += 1;
        let cycle = self.cycle;
        let t_ns = wall_ns();
        // 1. feedback; the model's joint vector by joint name (gripper joint = jaw / 2)
        let samples = self.sample_arms(cycle, t, t_ns);
        let q = self.layout.joint_vector(&samples);
        // 2. chunks
        let (chunk, chunk_rx_t) = self.take_chunks(cycle, t, t_ns, received);
        // 3. hold reasons (logged as part of the step input)
        let lost = samples.iter().any(|s| s.lost);
        let hold = hold_reason(
            lost,
            firmware_hold(&self.faults),
            self.cfg.shadow,
            self.rejected_latch,
        );
        let input = StepInput {
            t,
            q,
            chunk,
            objects: [None, None],
            hold,
            contact: None,
        };
        // 4. the step
        let t0 = Instant::now();
        let out = self.pipeline.step(&input);
        let step_s = t0.elapsed().as_secs_f64();
        self.stats.step_s.record(step_s);
        // 5. commands (the step's command is the hold position when it holds)
        let sent = match &out.command {
            Some(cmd) if !lost => self.send(cmd, t),
            _ => None,
        };
        let t_out = clock::monotonic_s();
        if let Some((rx, stamp)) = chunk_rx_t
            && sent.is_some()
        {
            if triggered {
                self.stats.chunk_to_can_s.record(t_out - rx);
            }
            self.stats.publish_to_can_s.record(t_out - stamp);
        }
        // 6. log and status (the status carries the feedback this step consumed)
        self.record(Cycle {
            cycle,
            t,
            t_ns,
            t_out,
            step_s,
            samples,
            input,
            out,
            sent,
        });
        self.stats.cycles = cycle;
    }

    /// Both arms' feedback: fault and feedback-loss events, one record per arm.
    fn sample_arms(&mut self, cycle: u64, t: f64, t_ns: u64) -> [ArmSample; 2] {
        let samples: [ArmSample; 2] = [self.arms[0].sample(t), self.arms[1].sample(t)];
        for (i, s) in samples.iter().enumerate() {
            // the faults of an arm whose feedback is lost are as old as that feedback: keep
            // the last ones (the loop holds with `feedback_lost` anyway)
            if !s.lost {
                self.fault_events(i, s.faults.clone());
            }
            if s.lost != self.feedback_lost[i] {
                self.feedback_lost[i] = s.lost;
                let arm = ARM_NAMES[i];
                if s.lost {
                    self.event(
                        "error",
                        "feedback_lost",
                        format!("{arm} arm: no joint feedback for {:.0} ms", s.age_s * 1e3),
                    );
                } else {
                    self.event(
                        "info",
                        "feedback_back",
                        format!("{arm} arm: feedback is back"),
                    );
                }
            }
            let _ = self
                .log
                .log(topics::FEEDBACK, t_ns, &feedback_record(cycle, i, s));
        }
        samples
    }

    /// The chunks taken since the last cycle: records (at most [`MAX_CHUNK_RECORDS`] but the
    /// accepted one always), rate-limited warnings, the rejection latch. Returns the accepted
    /// chunk and (arrival, stamp) for the latency statistics.
    fn take_chunks(
        &mut self,
        cycle: u64,
        t: f64,
        t_ns: u64,
        r: Received,
    ) -> (Option<cofree_core::pipeline::Chunk>, Option<(f64, f64)>) {
        let rejected_total = self.chunks.stats().rejected;
        let mut logged = 0;
        for o in &r.outcomes {
            if let ChunkStatus::Rejected(why) = &o.status {
                self.warn_rejected(o.seq, why, t);
            }
            let (accepted, reason) = chunk_disposition(&o.status);
            if logged >= MAX_CHUNK_RECORDS && o.status != ChunkStatus::Accepted {
                self.stats.chunk_records_suppressed += 1;
                continue;
            }
            logged += 1;
            let rec = ChunkRecord {
                cycle,
                seq: o.seq,
                stamp: o.stamp,
                accepted,
                reason,
                rejected_total,
            };
            let _ = self.log.log(topics::CHUNK, t_ns, &rec);
        }
        if r.chunk.is_some() {
            self.rejected_latch = false;
        } else if r.last_rejection().is_some() {
            self.rejected_latch = true;
        }
        match r.chunk {
            Some(c) => {
                let rx = (t, c.stamp);
                (Some(c), Some(rx))
            }
            None => (None, None),
        }
    }

    /// Writes `cmd` to both arms, split per arm by the model's joint indices. Returns the
    /// command when both arms took it.
    fn send(&mut self, cmd: &[f64], t: f64) -> Option<Vec<f64>> {
        let mut ok = true;
        for (i, (arm, side)) in self.arms.iter_mut().zip(Arm::BOTH).enumerate() {
            let Some((j, jaw)) = self.layout.split(cmd, side) else {
                ok = false;
                self.stats.command_errors += 1;
                tracing::error!(
                    "{} arm: command of {} values for {} joints not sent",
                    ARM_NAMES[i],
                    cmd.len(),
                    self.layout.dof()
                );
                continue;
            };
            if let Err(e) = arm.command(&j, jaw, t) {
                ok = false;
                self.stats.command_errors += 1;
                tracing::error!("{} arm: command not sent: {e}", ARM_NAMES[i]);
            }
        }
        ok.then(|| cmd.to_vec())
    }

    /// The cycle's records (step input, decision, command, status) and the status payload.
    fn record(&mut self, c: Cycle) {
        let d = &c.out.decision;
        let holding = holding(c.input.hold, d);
        let flags = status_flags(holding, self.cfg.shadow, self.log.degraded());
        let counters = StatusCounters {
            overruns: self.stats.overruns,
            ..self.chunks.stats().counters()
        };
        let mut payload = StatusPayload::from_decision(d, c.t, &counters, flags);
        payload.set_feedback(
            &self.layout.status_order(&c.input.q),
            [c.samples[0].age_s, c.samples[1].age_s],
            [c.samples[0].lost, c.samples[1].lost],
        );
        let cycle = c.cycle;
        let _ = self.log.log(
            topics::STEP_INPUT,
            c.t_ns,
            &StepInputRecord {
                cycle,
                input: c.input,
            },
        );
        let rec = DecisionRecord {
            cycle,
            decision: c.out.decision.clone(),
            command: c.out.command.clone(),
            step_us: c.step_s * 1e6,
        };
        let _ = self.log.log(topics::DECISION, c.t_ns, &rec);
        if let Some(q) = &c.sent {
            let rec = CommandRecord {
                cycle,
                q: q.clone(),
                hold: holding,
                latency_us: (c.t_out - c.t) * 1e6,
            };
            let _ = self.log.log(topics::COMMAND, c.t_ns, &rec);
        }
        if let Err(e) = self.status.publish(&payload) {
            tracing::warn!("status not published: {e}");
        }
        let status = status_record(
            cycle,
            &c.out.decision,
            self.chunks.stats(),
            self.stats.overruns,
            self.stats.chunk_records_suppressed,
        );
        let _ = self.log.log(topics::STATUS, c.t_ns, &status);
    }
}
