//! Writes a sample `cofreed` log: the shipped dual-arm robot converging under the full
//! pipeline (blocks, recovery, a rejected chunk), every topic, metadata and an attachment,
//! with time rotation so that the directory holds several files.
//!
//! `cargo run -p cofree-daemon --example write_sample_log -- DIR [CYCLES]`, then
//! `python crates/cofree-daemon/tests/read_log.py DIR`.

use std::collections::BTreeMap;
use std::time::Duration;

use cofree_core::kinematics::ChunkMode;
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput, Variant};
use cofree_core::robot::Robot;
use cofree_daemon::ipc::serde_name;
use cofree_daemon::logging::{LogConfig, LogReader, LogSetup, McapLogger, summary};
use cofree_daemon::records::{
    ChunkRecord, CommandRecord, DecisionRecord, EventRecord, FeedbackRecord, StatusRecord,
    StepInputRecord, topics,
};

const DT: f64 = 1.0 / 30.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args
        .next()
        .or_else(|| std::env::var("COFREE_LOG_SAMPLE_DIR").ok())
        .ok_or("usage: write_sample_log DIR [CYCLES]")?;
    let cycles: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(300);
    let cfg = LogConfig {
        dir: dir.into(),
        max_file_s: 0.5,
        flush_interval_ms: 100,
        fsync: false,
        ..LogConfig::default()
    };
    let mut meta = BTreeMap::new();
    meta.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
    meta.insert("config_toml".to_string(), toml::to_string(&cfg)?);
    meta.insert("model_sha256".to_string(), "0".repeat(64));
    let setup = LogSetup::cofree()
        .with_metadata("cofree", meta)
        .with_attachment(
            "piper_dual.urdf",
            "application/xml",
            cofree_core::robot::PIPER_DUAL_URDF.as_bytes().to_vec(),
        );
    let logger = McapLogger::open(&cfg, setup)?;
    let mut p = Pipeline::geometric(Robot::piper_dual()?, PipelineConfig::variant(Variant::Full))?;
    let mut q = vec![0.0; 14];
    for (d, v) in [
        (0, -0.3),
        (1, 1.2),
        (2, -1.0),
        (4, 0.5),
        (6, 0.3),
        (7, 1.2),
        (8, -1.0),
        (10, -0.5),
        (12, 0.02),
        (13, 0.02),
    ] {
        q[d] = v;
    }
    let t0 = 1_800_000_000_000_000_000u64;
    let mut rejected = 0;
    logger.log(
        topics::EVENT,
        t0,
        &EventRecord {
            cycle: 0,
            level: "info".into(),
            kind: "start".into(),
            message: "sample".into(),
        },
    )?;
    for k in 0..cycles {
        let t = k as f64 * DT;
        let ns = t0 + k * 33_333_333;
        let chunk = (k % 3 == 0).then(|| {
            let mut actions = vec![0.0; 16 * 14];
            for s in 0..16 {
                actions[s * 14 + 1] = -0.15 * DT;
                actions[s * 14 + 8] = 0.15 * DT;
                actions[s * 14 + 6] = 0.02;
                actions[s * 14 + 13] = 0.02;
            }
            if k == 30 {
                actions[0] = f64::NAN;
            }
            Chunk {
                seq: k + 1,
                stamp: t,
                task_id: 0,
                mode: ChunkMode::Cartesian,
                dt: DT,
                horizon: 16,
                beams: 1,
                actions,
                z: vec![],
            }
        });
        let input = StepInput {
            t,
            q: q.clone(),
            chunk: chunk.clone(),
            objects: [None, None],
            hold: None,
            contact: None,
            joined: false,
        };
        let started = std::time::Instant::now();
        let out = p.step(&input);
        let step_us = started.elapsed().as_secs_f64() * 1e6;
        logger.log(topics::STEP_INPUT, ns, &StepInputRecord { cycle: k, input })?;
        for (a, arm) in ["left", "right"].iter().enumerate() {
            let f = FeedbackRecord {
                cycle: k,
                arm: (*arm).into(),
                q: q[a * 6..a * 6 + 6].to_vec(),
                gripper_m: q[12 + a],
                effort_nm: vec![0.0; 6],
                age_s: 0.002,
                status: None,
                collision: false,
            };
            logger.log(topics::FEEDBACK, ns, &f)?;
        }
        if let Some(c) = &chunk {
            let ok = out.decision.rejected_chunk.is_none();
            rejected += u64::from(!ok);
            let rec = ChunkRecord {
                cycle: k,
                seq: c.seq,
                stamp: c.stamp,
                accepted: ok,
                reason: out.decision.rejected_chunk.clone(),
                rejected_total: rejected,
            };
            logger.log(topics::CHUNK, ns, &rec)?;
        }
        let status = StatusRecord {
            cycle: k,
            state: serde_name(&out.decision.state),
            reason: serde_name(&out.decision.reason),
            risk: out.decision.risk,
            clearance_m: out.decision.clearance_m,
            alpha: out.decision.alpha,
            last_seq: out.decision.chunk_seq,
            rejected_total: rejected,
            overruns: 0,
            chunks: Default::default(),
        };
        if let Some(c) = &out.command {
            logger.log(
                topics::COMMAND,
                ns,
                &CommandRecord {
                    cycle: k,
                    q: c.clone(),
                    hold: false,
                    latency_us: 250.0,
                },
            )?;
            q.clone_from(c);
        }
        logger.log(
            topics::DECISION,
            ns,
            &DecisionRecord {
                cycle: k,
                decision: out.decision,
                command: out.command,
                step_us,
            },
        )?;
        logger.log(topics::STATUS, ns, &status)?;
        std::thread::sleep(Duration::from_millis(2));
    }
    let report = logger.close()?;
    let reader = LogReader::open(&cfg.dir)?;
    println!("{}", summary(&reader)?);
    eprintln!(
        "wrote {} files, {} messages, {} dropped",
        report.files.len(),
        report.written,
        report.dropped
    );
    Ok(())
}
