//! `ipc_echo`: the daemon's IPC ends without the control loop, for cross-language tests.
//!
//! Subscribes to the chunk service, validates every chunk exactly as `cofreed` does, prints
//! one JSON line per chunk on stdout and publishes a status after each (its measured state
//! `q[i] = cycle + i / 100`, feedback ages 1 and 2 ms). Exits after
//! `--count` chunks or `--timeout` seconds.
//!
//! ```text
//! ipc_echo --prefix cofree-test/123 --count 5 --timeout 20 --z-dim 16
//! {"event":"ready","chunk_service":"cofree-test/123/chunks",...}
//! {"event":"chunk","seq":1,"accepted":true,"code":null,...,"action_sum":..,"action_wsum":..,"z_sum":..}
//! {"event":"chunk","seq":2,"accepted":false,"code":"non_finite","message":"actions[3] is NaN (not finite)",...}
//! {"event":"done","received":5,"accepted":3,"rejected":2,"skipped":0,"timed_out":false}
//! ```
//!
//! Checksums: `action_sum` is the sum of the accepted actions (f64, `beams x horizon x 14`
//! order), `action_wsum` the sum of `(i + 1) * a[i]` over that flattened order, `z_sum` and
//! `z_wsum` the same over `z`.

mod echo {
    use std::io::Write;
    use std::time::{Duration, Instant};

    use clap::Parser;
    use cofree_core::gate::{GateState, Reason};
    use cofree_daemon::ipc::{
        ChunkPolicy, ChunkStatus, ChunkSubscriber, FLAG_HOLD, IpcConfig, NO_SEQ, STATUS_DOF,
        StatusPayload, StatusPublisher, gate_state_code, monotonic_s, reason_code,
    };
    use serde_json::json;

    /// Echo chunks received over iceoryx2 as JSON lines and publish a status for each.
    #[derive(Parser, Debug)]
    struct Args {
        /// Service prefix: `{prefix}/chunks`, `{prefix}/chunks/notify`, `{prefix}/status`,
        /// `{prefix}/status/notify`.
        #[arg(long, default_value = "cofree")]
        prefix: String,
        /// Exit after this many chunks (accepted or rejected).
        #[arg(long, default_value_t = 10)]
        count: u64,
        /// Exit after this many seconds.
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
        /// The model's embedding size (omit: any).
        #[arg(long)]
        z_dim: Option<u32>,
        /// Chunks older than this are rejected (s).
        #[arg(long, default_value_t = 0.5)]
        stale_after: f64,
        /// iceoryx2 node name.
        #[arg(long, default_value = "cofree-ipc-echo")]
        node_name: String,
    }

    fn sums(values: impl Iterator<Item = f64>) -> (f64, f64) {
        values
            .enumerate()
            .fold((0.0, 0.0), |(s, w), (i, v)| (s + v, w + (i + 1) as f64 * v))
    }

    fn line(out: &mut impl Write, v: &serde_json::Value) -> anyhow::Result<()> {
        writeln!(out, "{v}")?;
        out.flush()?;
        Ok(())
    }

    pub fn run() -> anyhow::Result<()> {
        let args = Args::parse();
        let cfg = IpcConfig {
            node_name: args.node_name.clone(),
            ..IpcConfig::with_prefix(&args.prefix)
        };
        let policy = ChunkPolicy {
            z_dim: args.z_dim,
            stale_after: args.stale_after,
            ..ChunkPolicy::default()
        };
        let mut chunks = ChunkSubscriber::new(&cfg, policy)?;
        let status = StatusPublisher::new(&cfg)?;
        let mut out = std::io::stdout().lock();
        line(
            &mut out,
            &json!({
                "event": "ready",
                "chunk_service": cfg.chunk_service,
                "chunk_event": cfg.chunk_event,
                "status_service": cfg.status_service,
                "status_event": cfg.status_event,
                "pid": std::process::id(),
            }),
        )?;
        let deadline = Instant::now()
            + Duration::try_from_secs_f64(args.timeout.max(0.0)).unwrap_or(Duration::MAX);
        let mut cycle = 0u64;
        let mut in_use = NO_SEQ;
        let mut timed_out = false;
        while chunks.stats().received < args.count {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                timed_out = true;
                break;
            }
            let got = chunks.wait(left.min(Duration::from_millis(100)))?;
            let mut accepted = got.chunk.as_ref();
            for o in &got.outcomes {
                let mut v = json!({
                    "event": "chunk",
                    "seq": o.seq,
                    "stamp": o.stamp,
                    "accepted": !matches!(o.status, ChunkStatus::Rejected(_)),
                    "superseded": o.status == ChunkStatus::Superseded,
                    "code": null,
                    "message": null,
                });
                match &o.status {
                    ChunkStatus::Rejected(r) => {
                        v["code"] = json!(r.code());
                        v["message"] = json!(r.to_string());
                    }
                    ChunkStatus::Accepted => {
                        if let Some(c) = accepted.take() {
                            let (action_sum, action_wsum) = sums(c.actions.iter().copied());
                            let (z_sum, z_wsum) = sums(c.z.iter().map(|&z| f64::from(z)));
                            v["task_id"] = json!(c.task_id);
                            v["mode"] = json!(c.mode);
                            v["horizon"] = json!(c.horizon);
                            v["beams"] = json!(c.beams);
                            v["dt"] = json!(c.dt);
                            v["z_dim"] = json!(c.z.len());
                            v["action_sum"] = json!(action_sum);
                            v["action_wsum"] = json!(action_wsum);
                            v["z_sum"] = json!(z_sum);
                            v["z_wsum"] = json!(z_wsum);
                            in_use = c.seq;
                        }
                    }
                    ChunkStatus::Superseded => {}
                }
                line(&mut out, &v)?;
                // one status per chunk, as the control loop would after consuming it
                cycle += 1;
                let rejected = matches!(o.status, ChunkStatus::Rejected(_));
                let s = StatusPayload {
                    cycle,
                    stamp: monotonic_s(),
                    state: gate_state_code(if rejected {
                        GateState::Hold
                    } else {
                        GateState::Normal
                    }),
                    reason: reason_code(if rejected {
                        Reason::ChunkRejected
                    } else {
                        Reason::LowRisk
                    }),
                    risk: 0.0,
                    clearance_m: 0.1,
                    alpha: if rejected { 0.0 } else { 1.0 },
                    flags: if rejected { FLAG_HOLD } else { 0 },
                    last_seq: in_use,
                    ..StatusPayload::default()
                };
                let counters = chunks.stats().counters();
                let mut s = StatusPayload {
                    chunks_rejected: counters.chunks_rejected,
                    chunks_skipped: counters.chunks_skipped,
                    last_rejection: counters.last_rejection,
                    chunks_received: counters.chunks_received,
                    chunks_accepted: counters.chunks_accepted,
                    chunks_lost: counters.chunks_lost,
                    chunks_dropped: counters.chunks_dropped,
                    rejected_by_reason: counters.rejected_by_reason,
                    session: counters.session,
                    ..s
                };
                // a recognizable measured state: q[i] = cycle + i / 100, ages 1 and 2 ms
                let q: Vec<f64> = (0..STATUS_DOF)
                    .map(|i| cycle as f64 + i as f64 / 100.0)
                    .collect();
                s.set_feedback(&q, [0.001, 0.002], [false, false]);
                status.publish(&s)?;
            }
        }
        let st = chunks.stats();
        line(
            &mut out,
            &json!({
                "event": "done",
                "received": st.received,
                "accepted": st.accepted,
                "rejected": st.rejected,
                "skipped": st.skipped,
                "last_seq": st.last_seq,
                "timed_out": timed_out,
            }),
        )?;
        // let a late status subscriber see the final status before the service goes away
        std::thread::sleep(Duration::from_millis(200));
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    echo::run()
}
