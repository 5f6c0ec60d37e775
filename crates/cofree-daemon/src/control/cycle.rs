//! One control cycle, in stages: feedback in, chunks in, the step, commands out, status,
//! and the cycle's log handed to the journal.

use std::time::Instant;

use cofree_core::clearance::AttachedObject;
use cofree_core::robot::Arm;

use super::build::{ARM_NAMES, hold_reason, holding, status_flags};
use super::journal::{ChunkLimit, CycleLog};
use super::{ControlLoop, firmware_hold, wall_ns};
use crate::clock;
use crate::ipc::{ChunkStatus, Received, StatusCounters, StatusPayload};

impl ControlLoop {
    /// Runs one cycle at `t` with the chunks `received` since the last one. What it saw and
    /// did goes to the journal (`journal.rs`) as owned values: no record is built or
    /// serialized here.
    pub(super) fn cycle_once(&mut self, t: f64, received: Received, triggered: bool) {
        self.cycle += 1;
        let mut c = self.journal.spare();
        c.cycle = self.cycle;
        c.t = t;
        c.lateness_s = self.lateness.take();
        c.t_ns = wall_ns();
        // 1. feedback; the model's joint vector by joint name (gripper joint = jaw / 2)
        self.sample_arms(&mut c.samples, t);
        self.layout.joint_vector_into(&c.samples, &mut c.input.q);
        // 2. chunks
        let chunk_rx_t = self.take_chunks(&mut c, t, received);
        // 3. hold reasons (logged as part of the step input)
        let lost = c.samples.iter().any(|s| s.lost);
        c.input.t = t;
        self.take_objects();
        c.input.objects.clone_from(&self.declared.0);
        c.input.joined = self.declared.1;
        c.input.contact = None;
        c.input.hold = hold_reason(
            lost,
            firmware_hold(&self.faults),
            self.cfg.shadow,
            self.rejected_latch,
            self.objects_latch,
        );
        // 4. the step
        let t0 = Instant::now();
        self.pipeline.step_into(&c.input, &mut c.out);
        c.step_s = t0.elapsed().as_secs_f64();
        self.stats.step_s.record(c.step_s);
        // the chosen plan for the scene: copied into the recycled buffer (no allocation once
        // it has grown)
        c.plan.clear();
        c.plan_steps = 0;
        if self.cfg.scene_period_s > 0.0
            && let Some(tr) = c
                .out
                .decision
                .chosen
                .and_then(|i| self.pipeline.candidate_trajectory(i))
        {
            c.plan.extend_from_slice(&tr.q);
            c.plan_steps = tr.steps;
        }
        // 5. commands (the step's command is the hold position when it holds)
        c.sent = match &c.out.command {
            Some(cmd) if !lost => self.send(cmd, t),
            _ => false,
        };
        c.t_out = clock::monotonic_s();
        c.publish_to_can_s = None;
        if let Some((rx, stamp)) = chunk_rx_t
            && c.sent
        {
            if triggered {
                self.stats.chunk_to_can_s.record(c.t_out - rx);
            }
            self.stats.publish_to_can_s.record(c.t_out - stamp);
            c.publish_to_can_s = Some(c.t_out - stamp);
        }
        // 6. status, then the records (the status carries the feedback this step consumed)
        self.publish_status(&mut c);
        self.stats.cycles = self.cycle;
        self.journal.send(c);
    }

    /// Both arms' feedback into `samples`: fault and feedback-loss events.
    fn sample_arms(&mut self, samples: &mut [crate::arm::ArmSample; 2], t: f64) {
        for (i, s) in samples.iter_mut().enumerate() {
            *s = self.arms[i].sample(t);
            // the faults of an arm whose feedback is lost are as old as that feedback: keep
            // the last ones (the loop holds with `feedback_lost` anyway)
            if !s.lost && s.faults != self.faults[i] {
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
        }
    }

    /// The chunks taken since the last cycle, into the cycle's log: rate-limited warnings,
    /// the rejection latch, the count of chunks without a record of their own (more than
    /// [`super::MAX_CHUNK_RECORDS`], the accepted one always has one). Moves the accepted
    /// chunk into the step input; returns (arrival, stamp) for the latency statistics.
    fn take_chunks(&mut self, c: &mut CycleLog, t: f64, mut r: Received) -> Option<(f64, f64)> {
        c.rejected_before = self.chunks.stats().rejected;
        let mut limit = ChunkLimit::default();
        for o in &r.outcomes {
            if let ChunkStatus::Rejected(why) = &o.status {
                self.warn_rejected(o.seq, why, t);
            }
            if !limit.keep(o) {
                self.stats.chunk_records_suppressed += 1;
            }
        }
        if r.chunk.is_some() {
            self.rejected_latch = false;
        } else if r.last_rejection().is_some() {
            self.rejected_latch = true;
        }
        // the outcomes move to the log only now: the latch above reads them
        c.chunks.clear();
        std::mem::swap(&mut c.chunks, &mut r.outcomes);
        let rx = r.chunk.as_ref().map(|ch| (t, ch.stamp));
        c.input.chunk = r.chunk;
        rx
    }

    /// The held-object declarations since the last cycle: the newest valid one replaces the
    /// one in force (an event when what is held changes); a refused one is logged as an
    /// error event and holds the arms until a valid one arrives.
    fn take_objects(&mut self) {
        let Some(sub) = self.objects.as_mut() else {
            return;
        };
        let up = match sub.poll() {
            Ok(up) => up,
            Err(e) => {
                tracing::warn!("held-object declarations not read: {e}");
                return;
            }
        };
        self.stats.objects = *sub.stats();
        if let Some((seq, why)) = &up.rejected {
            self.event(
                "error",
                "objects_rejected",
                format!(
                    "held-object declaration seq {seq}: {}: {why}; the last valid one stays, \
                     holding until a valid one arrives",
                    why.code()
                ),
            );
        }
        if up.last_rejected {
            self.objects_latch = true;
        } else if up.accepted.is_some() {
            self.objects_latch = false;
        }
        if let Some(d) = up.accepted {
            let next = (d.objects, d.joined);
            if next != self.declared {
                let held = |o: &Option<AttachedObject>| match o {
                    Some(o) => serde_json::to_string(&o.shape).unwrap_or_default(),
                    None => "nothing".to_string(),
                };
                self.event(
                    "info",
                    "objects_declared",
                    format!(
                        "seq {}: left holds {}, right holds {}{}",
                        d.seq,
                        held(&next.0[0]),
                        held(&next.0[1]),
                        if next.1 { " (one object, joined)" } else { "" }
                    ),
                );
                self.declared = next;
            }
        }
    }

    /// Writes `cmd` to both arms, split per arm by the model's joint indices. Returns
    /// whether both arms took it.
    fn send(&mut self, cmd: &[f64], t: f64) -> bool {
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
        ok
    }

    /// Publishes the status payload of the cycle and completes its log (hold flag and
    /// counters).
    fn publish_status(&mut self, c: &mut CycleLog) {
        let d = &c.out.decision;
        c.holding = holding(c.input.hold, d);
        let flags = status_flags(c.holding, self.cfg.shadow, self.log.degraded());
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
        [
            payload.step_time_ms,
            payload.publish_to_can_ms,
            payload.period_error_ms,
        ] = self.live.load();
        if let Err(e) = self.status.publish(&payload) {
            tracing::warn!("status not published: {e}");
        }
        c.chunk_stats.clone_from(self.chunks.stats());
        c.overruns = self.stats.overruns;
        c.records_suppressed = self.stats.chunk_records_suppressed;
    }
}
