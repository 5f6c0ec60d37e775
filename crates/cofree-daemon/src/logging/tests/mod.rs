//! Tests of the logging module: record round trips through MCAP, schemas against real
//! records, rotation, drop counting, crash recovery, f64 bit exactness, the summary.
#![cfg(test)] // test-only module (declared `#[cfg(test)] mod tests;`)

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use cofree_core::gate::{GateState, Reason};
use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput, Variant, scenario};
use cofree_core::robot::Robot;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

use super::*;
use crate::records::*;

const DT: f64 = 1.0 / 30.0;

/// A fresh, unique temporary directory.
fn temp_dir(name: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let d = std::env::temp_dir().join(format!(
        "cofree-log-{name}-{}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed),
        crate::clock::wall_ns()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cfg(dir: &Path) -> LogConfig {
    LogConfig {
        dir: dir.to_path_buf(),
        fsync: false,
        ..LogConfig::default()
    }
}

fn setup() -> LogSetup {
    let mut meta = BTreeMap::new();
    meta.insert("version".to_string(), "0.1.0".to_string());
    meta.insert(
        "config_toml".to_string(),
        "[log]\ndir = \"/tmp\"\n".to_string(),
    );
    meta.insert("model_sha256".to_string(), "ab".repeat(32));
    LogSetup::cofree()
        .with_metadata("cofree", meta)
        .with_attachment(
            "piper_dual.urdf",
            "application/xml",
            b"<robot name=\"x\"/>".to_vec(),
        )
}

/// splitmix64.
struct Mix(u64);
impl Mix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn start() -> Vec<f64> {
    scenario::reach_pose()
}

/// The reference converging chunk, with a z whose values test the JSON round trip.
fn converging(seq: u64, stamp: f64, speed: f64) -> Chunk {
    scenario::converging_chunk(seq, stamp, speed, vec![0.25, -1.5e-3, 3.0e7])
}

/// One realistic run: the arms converge until the gate blocks and recovers; one cycle with
/// a held object, one with a rejected chunk. Returns every record the daemon would log,
/// with the log time of its cycle.
struct Run {
    inputs: Vec<StepInputRecord>,
    decisions: Vec<DecisionRecord>,
    commands: Vec<CommandRecord>,
    feedback: Vec<FeedbackRecord>,
    chunks: Vec<ChunkRecord>,
    statuses: Vec<StatusRecord>,
    events: Vec<EventRecord>,
}

fn run(cycles: usize) -> Run {
    let mut p = Pipeline::geometric(
        Robot::piper_dual().unwrap(),
        PipelineConfig::variant(Variant::Full),
    )
    .unwrap();
    let object: cofree_core::clearance::AttachedObject = serde_json::from_value(json!({
        "shape": {"kind": "box", "size": [0.04, 0.04, 0.1]},
        "pose": {"rotation": [0.0, 0.0, 0.0, 1.0], "translation": [0.0, 0.0, 0.08]}
    }))
    .unwrap();
    let mut q = start();
    let mut r = Run {
        inputs: vec![],
        decisions: vec![],
        commands: vec![],
        feedback: vec![],
        chunks: vec![],
        statuses: vec![],
        events: vec![EventRecord {
            cycle: 0,
            level: "info".into(),
            kind: "start".into(),
            message: "cofreed 0.1.0 starting (\u{e9}t\u{e9} \"quoted\")".into(),
        }],
    };
    let mut rejected = 0;
    let mut mix = Mix(7);
    for k in 0..cycles {
        let t = k as f64 * DT;
        let mut chunk = (k % 3 == 0).then(|| converging(k as u64 + 1, t, 0.15));
        if k == 6
            && let Some(c) = &mut chunk
        {
            c.actions.pop(); // wrong shape: rejected (a NaN would be logged as null, see below)
        }
        let objects = if (10..14).contains(&k) {
            [Some(object.clone()), None]
        } else {
            [None, None]
        };
        let input = StepInput {
            t,
            q: q.clone(),
            chunk: chunk.clone(),
            objects,
            hold: None,
            contact: None,
            joined: false,
        };
        let out = p.step(&input);
        let cycle = k as u64;
        if let Some(c) = &chunk {
            let ok = out.decision.rejected_chunk.is_none();
            rejected += u64::from(!ok);
            r.chunks.push(ChunkRecord {
                cycle,
                seq: c.seq,
                stamp: c.stamp,
                accepted: ok,
                reason: out.decision.rejected_chunk.clone(),
                rejected_total: rejected,
            });
        }
        r.statuses.push(StatusRecord {
            cycle,
            state: serde_json::to_value(out.decision.state)
                .unwrap()
                .as_str()
                .unwrap()
                .to_string(),
            reason: serde_json::to_value(out.decision.reason)
                .unwrap()
                .as_str()
                .unwrap()
                .to_string(),
            risk: out.decision.risk,
            clearance_m: out.decision.clearance_m,
            alpha: out.decision.alpha,
            last_seq: out.decision.chunk_seq,
            rejected_total: rejected,
            overruns: u64::from(k > 50),
            chunks: crate::records::ChunkCounts {
                received: r.chunks.len() as u64,
                accepted: r.chunks.len() as u64 - rejected,
                rejected,
                rejected_by_reason: [("non_finite".to_string(), rejected)]
                    .into_iter()
                    .filter(|e| e.1 > 0)
                    .collect(),
                ..Default::default()
            },
        });
        for (a, arm) in ["left", "right"].iter().enumerate() {
            r.feedback.push(FeedbackRecord {
                cycle,
                arm: (*arm).to_string(),
                q: q[a * 6..a * 6 + 6].to_vec(),
                gripper_m: q[12 + a],
                effort_nm: (0..6).map(|_| mix.unit() * 4.0 - 2.0).collect(),
                age_s: 0.002 + mix.unit() * 1e-3,
                status: (k > 0).then(|| json!({"ctrl_mode": "can", "arm_status": "normal", "enabled": true, "err": [false, false]})),
                collision: false,
            });
        }
        if let Some(c) = &out.command {
            r.commands.push(CommandRecord {
                cycle,
                q: c.clone(),
                hold: out.decision.state != GateState::Normal
                    && out.decision.state != GateState::Scaled,
                latency_us: 150.0 + mix.unit() * 300.0,
            });
            q = c.clone();
        }
        r.decisions.push(DecisionRecord {
            cycle,
            command: out.command.clone(),
            decision: out.decision,
            step_us: 200.0 + mix.unit() * 2000.0,
        });
        r.inputs.push(StepInputRecord { cycle, input });
    }
    r.events.push(EventRecord {
        cycle: cycles as u64,
        level: "error".into(),
        kind: "overrun".into(),
        message: "cycle took 41 ms".into(),
    });
    r
}

fn ns(cycle: u64) -> u64 {
    1_800_000_000_000_000_000 + cycle * 33_333_333
}

fn log_run(logger: &McapLogger, r: &Run) {
    logger.log(topics::EVENT, ns(0), &r.events[0]).unwrap();
    for (k, d) in r.decisions.iter().enumerate() {
        let c = d.cycle;
        logger.log(topics::STEP_INPUT, ns(c), &r.inputs[k]).unwrap();
        for f in r.feedback.iter().filter(|f| f.cycle == c) {
            logger.log(topics::FEEDBACK, ns(c), f).unwrap();
        }
        for ch in r.chunks.iter().filter(|x| x.cycle == c) {
            logger.log(topics::CHUNK, ns(c), ch).unwrap();
        }
        logger.log(topics::DECISION, ns(c), d).unwrap();
        for cmd in r.commands.iter().filter(|x| x.cycle == c) {
            logger.log(topics::COMMAND, ns(c), cmd).unwrap();
        }
        logger.log(topics::STATUS, ns(c), &r.statuses[k]).unwrap();
    }
    for e in &r.events[1..] {
        logger.log(topics::EVENT, ns(e.cycle), e).unwrap();
    }
}

/// Reads `topic` back typed and checks equality and JSON (hence f64 bit) identity.
fn assert_round_trip<T: DeserializeOwned + Serialize + PartialEq + std::fmt::Debug>(
    reader: &LogReader,
    topic: &str,
    want: &[T],
) {
    let got: Vec<(u64, T)> = reader
        .read_typed::<T>(topic)
        .collect::<Result<_>>()
        .unwrap();
    assert_eq!(got.len(), want.len(), "{topic}");
    for ((_, g), w) in got.iter().zip(want) {
        assert_eq!(
            serde_json::to_string(g).unwrap(),
            serde_json::to_string(w).unwrap(),
            "{topic}"
        );
        assert_eq!(g, w, "{topic}");
    }
}

#[test]
fn every_record_type_round_trips() {
    let r = run(120);
    assert!(
        r.decisions
            .iter()
            .any(|d| d.decision.state == GateState::Recovering),
        "the run must block"
    );
    assert!(
        r.decisions
            .iter()
            .any(|d| d.decision.reason == Reason::ChunkRejected)
    );
    assert!(
        r.decisions
            .iter()
            .any(|d| !d.decision.candidates.is_empty())
    );
    let dir = temp_dir("roundtrip");
    let logger = McapLogger::open(&cfg(&dir), setup()).unwrap();
    log_run(&logger, &r);
    let report = logger.close().unwrap();
    assert_eq!(report.dropped, 0);
    assert_eq!(report.files.len(), 1);
    let reader = LogReader::open(&dir).unwrap();
    assert!(!reader.truncated());
    assert_round_trip(&reader, topics::STEP_INPUT, &r.inputs);
    assert_round_trip(&reader, topics::DECISION, &r.decisions);
    assert_round_trip(&reader, topics::COMMAND, &r.commands);
    assert_round_trip(&reader, topics::FEEDBACK, &r.feedback);
    assert_round_trip(&reader, topics::CHUNK, &r.chunks);
    assert_round_trip(&reader, topics::STATUS, &r.statuses);
    assert_round_trip(&reader, topics::EVENT, &r.events);
    // the counts come from the file's Statistics record and equal the messages read back
    assert_eq!(reader.counts().unwrap(), counted(&reader));
    assert_eq!(
        reader.counts().unwrap()[topics::DECISION],
        r.decisions.len() as u64
    );
    // metadata and attachments
    let meta = reader.metadata().unwrap();
    assert_eq!(meta.len(), 2);
    assert_eq!(meta[0].name, "cofree");
    assert_eq!(meta[0].entries["model_sha256"], "ab".repeat(32));
    // the writer's counters, at open and (after the messages) at finalization
    assert_eq!(meta[1].name, STATS_METADATA);
    assert_eq!(meta[1].entries["dropped"], "0");
    let all = reader.all_metadata().unwrap();
    let stats: Vec<&LogMetadata> = all[0]
        .1
        .iter()
        .filter(|m| m.name == STATS_METADATA)
        .collect();
    assert_eq!(stats.len(), 2);
    assert_eq!(
        stats[1].entries["written"],
        stats[1].entries["written"]
            .parse::<u64>()
            .unwrap()
            .to_string()
    );
    assert!(stats[1].entries["written"].parse::<u64>().unwrap() > 0);
    let att = reader.attachments().unwrap();
    assert_eq!(att.len(), 1);
    assert_eq!(att[0].data, b"<robot name=\"x\"/>");
    // log-time order, and the untyped view
    let times: Vec<u64> = reader.messages().map(|m| m.unwrap().log_time_ns).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    let (topic, _, v) = reader.values().next().unwrap().unwrap();
    assert_eq!(&*topic, topics::EVENT);
    assert_eq!(v["kind"], "start");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A small JSON-schema validator (the subset the schemas use).
fn validate(schema: &Value, v: &Value, at: &str) -> std::result::Result<(), String> {
    if let Some(any) = schema.get("anyOf").and_then(Value::as_array)
        && !any.iter().any(|s| validate(s, v, at).is_ok())
    {
        return Err(format!("{at}: no anyOf branch matches {v}"));
    }
    if let Some(one) = schema.get("oneOf").and_then(Value::as_array) {
        let n = one.iter().filter(|s| validate(s, v, at).is_ok()).count();
        if n != 1 {
            return Err(format!("{at}: {n} oneOf branches match {v}"));
        }
    }
    if let Some(c) = schema.get("const")
        && c != v
    {
        return Err(format!("{at}: {v} != const {c}"));
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array)
        && !e.contains(v)
    {
        return Err(format!("{at}: {v} not in enum"));
    }
    if let Some(t) = schema.get("type") {
        let types: Vec<&str> = match t {
            Value::String(s) => vec![s.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        let ok = types.iter().any(|t| match *t {
            "number" => v.is_number(),
            "integer" => v.is_u64() || v.is_i64(),
            "string" => v.is_string(),
            "boolean" => v.is_boolean(),
            "array" => v.is_array(),
            "object" => v.is_object(),
            "null" => v.is_null(),
            _ => false,
        });
        if !ok {
            return Err(format!("{at}: {v} is not {types:?}"));
        }
    }
    if let (Some(min), Some(x)) = (schema.get("minimum").and_then(Value::as_f64), v.as_f64())
        && x < min
    {
        return Err(format!("{at}: {x} < {min}"));
    }
    if let Some(a) = v.as_array() {
        if let Some(n) = schema.get("minItems").and_then(Value::as_u64)
            && (a.len() as u64) < n
        {
            return Err(format!("{at}: fewer than {n} items"));
        }
        if let Some(n) = schema.get("maxItems").and_then(Value::as_u64)
            && (a.len() as u64) > n
        {
            return Err(format!("{at}: more than {n} items"));
        }
        if let Some(items) = schema.get("items") {
            for (i, x) in a.iter().enumerate() {
                validate(items, x, &format!("{at}[{i}]"))?;
            }
        }
    }
    if let Some(o) = v.as_object() {
        let props = schema.get("properties").and_then(Value::as_object);
        if let Some(req) = schema.get("required").and_then(Value::as_array) {
            for k in req.iter().filter_map(Value::as_str) {
                if !o.contains_key(k) {
                    return Err(format!("{at}: missing {k}"));
                }
            }
        }
        for (k, x) in o {
            match props.and_then(|p| p.get(k)) {
                Some(s) => validate(s, x, &format!("{at}.{k}"))?,
                None if schema.get("additionalProperties") == Some(&Value::Bool(false)) => {
                    return Err(format!("{at}: unexpected field {k}"));
                }
                None => {}
            }
        }
    }
    Ok(())
}

fn check_all<T: Serialize>(topic: &str, records: &[T]) {
    let (_, schema) = schemas::for_topic(topic).unwrap();
    for r in records {
        let v = serde_json::to_value(r).unwrap();
        if let Err(e) = validate(&schema, &v, topic) {
            panic!("{e}");
        }
    }
}

#[test]
fn schemas_match_the_records() {
    let mut r = run(120);
    // one cycle with lost feedback: NaN clearance (logged as null), no candidates
    let mut p = Pipeline::geometric(
        Robot::piper_dual().unwrap(),
        PipelineConfig::variant(Variant::Full),
    )
    .unwrap();
    let out = p.step(&StepInput {
        t: 0.0,
        q: vec![f64::NAN; 14],
        ..StepInput::default()
    });
    assert!(out.decision.clearance_m.is_nan());
    r.decisions.push(DecisionRecord {
        cycle: 999,
        decision: out.decision,
        command: out.command,
        step_us: 12.5,
    });
    check_all(topics::STEP_INPUT, &r.inputs);
    check_all(topics::DECISION, &r.decisions);
    check_all(topics::COMMAND, &r.commands);
    check_all(topics::FEEDBACK, &r.feedback);
    check_all(topics::CHUNK, &r.chunks);
    check_all(topics::STATUS, &r.statuses);
    check_all(topics::EVENT, &r.events);
    // a record with every candidate source, a recovery record and a joint chunk
    let v = serde_json::to_value(&r.decisions).unwrap();
    let text = v.to_string();
    assert!(text.contains("\"recovery\":{"), "the run should recover");
    assert!(text.contains("\"kind\":\"jitter\""));
    // the schemas are valid JSON documents and name their record
    for spec in schemas::cofree_topics() {
        let s: Value = serde_json::from_slice(&spec.schema).unwrap();
        assert_eq!(s["$schema"], "https://json-schema.org/draft/2020-12/schema");
        assert!(spec.schema_name.starts_with("cofree."));
    }
    // gate states and reasons as serialized are in the decision schema's lists
    let decision = schemas::decision_record();
    // (a unit enum whose variants have doc comments: one `const` per variant, with its doc)
    let listed = |key: &str| -> Vec<Value> {
        let s = &decision["properties"]["decision"]["properties"][key];
        match s["oneOf"].as_array() {
            Some(one) => one.iter().map(|v| v["const"].clone()).collect(),
            None => s["enum"].as_array().unwrap().clone(),
        }
    };
    for st in cofree_wire::GATE_STATES {
        let s = serde_json::to_value(st).unwrap();
        assert!(listed("state").contains(&s), "{s}");
    }
    for r in cofree_wire::REASONS {
        let s = serde_json::to_value(r).unwrap();
        assert!(listed("reason").contains(&s), "{s}");
    }
    assert_eq!(listed("state").len(), cofree_wire::GATE_STATES.len());
    assert_eq!(listed("reason").len(), cofree_wire::REASONS.len());
    // a float may be null (NaN), an object has no other fields, a field serde may skip is
    // optional, and the docs are the descriptions
    let d = &decision["properties"]["decision"];
    assert_eq!(
        d["properties"]["clearance_m"]["type"],
        json!(["number", "null"])
    );
    assert_eq!(d["additionalProperties"], json!(false));
    let required = d["required"].as_array().unwrap();
    assert!(required.contains(&json!("contact")) && !required.contains(&json!("join")));
    assert_eq!(decision["title"], "DecisionRecord");
    assert!(
        decision["description"]
            .as_str()
            .unwrap()
            .contains("one control cycle")
    );
}

/// Non-finite floats: `serde_json` writes them as `null`. The decision's numbers that may be
/// non-finite read `null` back as NaN (`cofree_core::json::f64_or_nan`); a chunk's actions,
/// which a valid chunk never has non-finite, do not: a rejected NaN chunk's input reads
/// back only untyped (`cofreed replay` compares untyped values).
#[test]
fn non_finite_floats_are_logged_as_null() {
    let mut p = Pipeline::geometric(
        Robot::piper_dual().unwrap(),
        PipelineConfig::variant(Variant::Full),
    )
    .unwrap();
    let out = p.step(&StepInput {
        t: 0.0,
        q: vec![0.0; 3],
        ..StepInput::default()
    });
    let rec = DecisionRecord {
        cycle: 0,
        decision: out.decision,
        command: out.command,
        step_us: 1.0,
    };
    let text = serde_json::to_string(&rec).unwrap();
    assert!(text.contains("\"clearance_m\":null"), "{text}");
    let back = serde_json::from_str::<DecisionRecord>(&text).unwrap();
    assert!(back.decision.clearance_m.is_nan());
    // the input that a NaN chunk is rejected for cannot be read back typed either
    let mut chunk = converging(1, 0.0, 0.1);
    chunk.actions[3] = f64::NAN;
    let input = StepInputRecord {
        cycle: 1,
        input: StepInput {
            t: 0.0,
            q: start(),
            chunk: Some(chunk),
            ..StepInput::default()
        },
    };
    let text = serde_json::to_string(&input).unwrap();
    assert!(serde_json::from_str::<StepInputRecord>(&text).is_err());
    // the untyped view still reads it (as null)
    let v: Value = serde_json::from_str(&text).unwrap();
    assert!(v["input"]["chunk"]["actions"][3].is_null());
}

#[test]
fn f64_round_trips_bit_exactly_through_json() {
    let mut values = vec![
        0.1 + 0.2,
        0.1,
        1.0 / 3.0,
        -0.0,
        0.0,
        f64::MIN_POSITIVE,
        f64::MIN_POSITIVE / 3.0, // subnormal
        f64::from_bits(1),       // 5e-324
        f64::from_bits(0x000F_FFFF_FFFF_FFFF),
        f64::MAX,
        f64::MIN,
        f64::EPSILON,
        1e23,
        8.988465674311579e307,
        2.225_073_858_507_201e-308,
        9007199254740993.0,
        1.7976931348623157e308,
        5e-324,
        123456789012345680.0,
        DT,
    ];
    let mut mix = Mix(42);
    while values.len() < 300_000 {
        let x = f64::from_bits(mix.next());
        if x.is_finite() {
            values.push(x);
        }
        // uniform in magnitude classes used by the daemon
        values.push((mix.unit() - 0.5) * 6.0);
        values.push(f64::from_bits(mix.next() & 0x000F_FFFF_FFFF_FFFF)); // subnormals
    }
    let text = serde_json::to_string(&values).unwrap();
    let back: Vec<f64> = serde_json::from_str(&text).unwrap();
    let bad: Vec<(f64, f64)> = values
        .iter()
        .zip(&back)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .map(|(a, b)| (*a, *b))
        .collect();
    assert!(
        bad.is_empty(),
        "{} of {} f64 do not round trip (enable serde_json's `float_roundtrip` feature); e.g. {:?}",
        bad.len(),
        values.len(),
        &bad[..bad.len().min(5)]
    );
    // also through Value (the untyped reader) and as f32
    let v: Value = serde_json::from_str(&text).unwrap();
    let via_value: Vec<f64> = serde_json::from_value(v).unwrap();
    assert!(
        values
            .iter()
            .zip(&via_value)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    let f32s: Vec<f32> = (0..100_000)
        .map(|_| f32::from_bits(mix.next() as u32))
        .filter(|x| x.is_finite())
        .collect();
    let back32: Vec<f32> = serde_json::from_str(&serde_json::to_string(&f32s).unwrap()).unwrap();
    assert!(
        f32s.iter()
            .zip(&back32)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "f32 does not round trip"
    );
}

#[test]
fn rotation_by_size_gives_several_files_read_in_order() {
    let dir = temp_dir("rot-size");
    let c = LogConfig {
        max_file_mb: 1,
        chunk_kb: 128,
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    let mut mix = Mix(3);
    let n = 3000;
    for i in 0..n {
        let q: Vec<f64> = (0..100).map(|_| mix.unit()).collect();
        let rec = CommandRecord {
            cycle: i,
            q,
            hold: false,
            latency_us: i as f64,
        };
        // the queue may fill up: wait for room so that nothing is dropped here
        while let Err(LogError::QueueFull) = logger.log(topics::COMMAND, ns(i), &rec) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let dropped = logger.dropped();
    let report = logger.close().unwrap();
    assert!(report.files.len() >= 3, "{:?}", report.files);
    for f in &report.files {
        let len = std::fs::metadata(f).unwrap().len();
        assert!(len < (1 << 20) + 256 * 1024, "{len}");
        // every file stands alone: its own metadata, attachments and channels
        let r = LogReader::open(f).unwrap();
        assert!(!r.truncated());
        assert_eq!(r.metadata().unwrap()[0].name, "cofree");
        assert_eq!(r.attachments().unwrap().len(), 1);
        assert!(r.read_typed::<CommandRecord>(topics::COMMAND).count() > 0);
    }
    let reader = LogReader::open(&dir).unwrap();
    assert_eq!(reader.files(), &report.files[..]);
    let cycles: Vec<u64> = reader
        .read_typed::<CommandRecord>(topics::COMMAND)
        .map(|m| m.unwrap().1.cycle)
        .collect();
    assert_eq!(cycles.len() as u64 + dropped, n);
    assert!(cycles.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(reader.files_metadata().unwrap().len(), report.files.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rotation_by_time_gives_several_files_read_in_order() {
    let dir = temp_dir("rot-time");
    let c = LogConfig {
        max_file_s: 0.25,
        flush_interval_ms: 50,
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    for i in 0..100 {
        let e = EventRecord {
            cycle: i,
            level: "info".into(),
            kind: "tick".into(),
            message: format!("{i}"),
        };
        logger.log(topics::EVENT, ns(i), &e).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let report = logger.close().unwrap();
    assert!(report.files.len() >= 3, "{:?}", report.files);
    let reader = LogReader::open(&dir).unwrap();
    assert!(!reader.truncated());
    let cycles: Vec<u64> = reader
        .read_typed::<EventRecord>(topics::EVENT)
        .map(|m| m.unwrap().1.cycle)
        .collect();
    assert_eq!(cycles, (0..100).collect::<Vec<u64>>());
    // names sort in time order and have the documented form
    for f in reader.files() {
        let name = f.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            name.len(),
            "cofree-20261214-134507-089.mcap".len(),
            "{name}"
        );
        assert!(name.starts_with("cofree-") && name.ends_with(".mcap"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_full_queue_drops_and_counts() {
    let dir = temp_dir("drops");
    let c = LogConfig {
        queue_capacity: 2,
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    let mut mix = Mix(9);
    // large, poorly compressible messages: the writer cannot keep up
    let big: Vec<f64> = (0..20_000).map(|_| mix.unit()).collect();
    let mut refused = 0;
    let n = 300;
    for i in 0..n {
        let rec = CommandRecord {
            cycle: i,
            q: big.clone(),
            hold: false,
            latency_us: 1.0,
        };
        match logger.log(topics::COMMAND, ns(i), &rec) {
            Ok(()) => {}
            Err(LogError::QueueFull) => refused += 1,
            Err(e) => panic!("{e}"),
        }
    }
    assert!(refused > 0, "nothing was dropped");
    assert_eq!(logger.dropped(), refused);
    let report = logger.close().unwrap();
    assert_eq!(report.dropped, refused);
    // after close, logging is refused and counted
    assert!(matches!(
        logger.log(topics::COMMAND, 0, &1),
        Err(LogError::Stopped)
    ));
    assert_eq!(logger.dropped(), refused + 1);
    let reader = LogReader::open(&dir).unwrap();
    let written = reader.read_typed::<CommandRecord>(topics::COMMAND).count() as u64;
    assert_eq!(written + refused, n);
    let events: Vec<EventRecord> = reader
        .read_typed::<EventRecord>(topics::EVENT)
        .map(|m| m.unwrap().1)
        .filter(|e| e.kind == "log_dropped")
        .collect();
    assert!(!events.is_empty());
    assert!(events.iter().all(|e| e.level == "warn"));
    let s = summary(&reader).unwrap();
    assert_eq!(s.dropped_log_messages, refused);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn unknown_topics_and_bad_setups_are_refused() {
    let dir = temp_dir("bad");
    let logger = McapLogger::open(
        &cfg(&dir),
        LogSetup::default().with_topic(TopicSpec::permissive("/x")),
    )
    .unwrap();
    assert!(matches!(
        logger.log("/y", 0, &1),
        Err(LogError::UnknownTopic(_))
    ));
    logger.log("/x", 5, &json!({"a": 1})).unwrap();
    logger.log_json("/x", 6, br#"{"b":2}"#.to_vec()).unwrap();
    logger.close().unwrap();
    let reader = LogReader::open(&dir).unwrap();
    let v: Vec<_> = reader.values().map(|m| m.unwrap()).collect();
    assert_eq!(v.len(), 2);
    assert_eq!(v[1].2["b"], 2);
    let twice = LogSetup::default()
        .with_topic(TopicSpec::permissive("/x"))
        .with_topic(TopicSpec::permissive("/x"));
    assert!(matches!(
        McapLogger::open(&cfg(&dir), twice),
        Err(LogError::BadTopic { .. })
    ));
    let bad_cfg = LogConfig {
        queue_capacity: 0,
        ..cfg(&dir)
    };
    assert!(matches!(
        McapLogger::open(&bad_cfg, LogSetup::cofree()),
        Err(LogError::Config(_))
    ));
    let toml_cfg: LogConfig = toml::from_str("dir = \"/tmp/x\"\nmax_file_mb = 64\n").unwrap();
    assert_eq!(toml_cfg.max_file_mb, 64);
    assert_eq!(toml_cfg.flush_interval_ms, 500);
    assert!(toml::from_str::<LogConfig>("nope = 1").is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Per-topic message counts by reading every message.
fn counted(reader: &LogReader) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for m in reader.messages() {
        *out.entry(m.unwrap().topic.to_string()).or_insert(0) += 1;
    }
    out
}

/// A writer that dies without finalizing (`mem::forget`: no summary, no footer): every
/// flushed chunk is read back.
#[test]
fn a_crashed_writer_leaves_a_readable_file() {
    let dir = temp_dir("crash");
    let c = LogConfig {
        flush_interval_ms: 60_000, // only explicit flushes
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    for i in 0..200 {
        let e = EventRecord {
            cycle: i,
            level: "info".into(),
            kind: "tick".into(),
            message: String::new(),
        };
        logger.log(topics::EVENT, ns(i), &e).unwrap();
        if i == 99 || i == 149 {
            logger.flush().unwrap();
        }
    }
    std::mem::forget(logger); // the last 50 never reach the disk
    let reader = LogReader::open(&dir).unwrap();
    assert!(reader.truncated());
    let cycles: Vec<u64> = reader
        .read_typed::<EventRecord>(topics::EVENT)
        .map(|m| m.unwrap().1.cycle)
        .collect();
    assert_eq!(cycles, (0..150).collect::<Vec<u64>>());
    assert_eq!(reader.metadata().unwrap()[0].name, "cofree");
    let s = summary(&reader).unwrap();
    assert!(s.truncated);
    assert!(s.to_string().contains("TRUNCATED"));
    // no summary section, so no Statistics: the messages are counted
    assert_eq!(s.messages[topics::EVENT], 150);
    assert_eq!(reader.counts().unwrap(), counted(&reader));
    let _ = std::fs::remove_dir_all(&dir); // the forgotten writer never writes again
}

/// A status whose clearance was not measured (NaN, logged as `null`) and a decision with
/// non-finite numbers read back typed, the non-finite values as NaN.
#[test]
fn non_finite_numbers_read_back_typed() {
    let dir = temp_dir("nonfinite");
    let logger = McapLogger::open(&cfg(&dir), setup()).unwrap();
    let s = StatusRecord {
        cycle: 1,
        state: "hold".into(),
        reason: "feedback_lost".into(),
        risk: 1.0,
        clearance_m: f64::NAN,
        alpha: 0.0,
        last_seq: None,
        rejected_total: 0,
        overruns: 0,
        chunks: crate::records::ChunkCounts::default(),
    };
    logger.log(topics::STATUS, ns(1), &s).unwrap();
    let mut d = cofree_core::pipeline::Decision::empty();
    d.candidates.push(cofree_core::pipeline::CandidateRecord {
        source: cofree_core::pipeline::CandidateSource::Nominal,
        risk: 0.1,
        d_min_mm: 12.0,
        ttc_s: f64::INFINITY,
        geo_d_min_mm: f64::NAN,
        feasible: true,
        contact: false,
    });
    logger.log(topics::DECISION, ns(1), &d).unwrap();
    let report = logger.close().unwrap();
    let r = LogReader::open(&report.files[0]).unwrap();
    let status: Vec<StatusRecord> = r
        .read_typed::<StatusRecord>(topics::STATUS)
        .map(|m| m.unwrap().1)
        .collect();
    assert_eq!(status.len(), 1);
    assert!(status[0].clearance_m.is_nan());
    assert_eq!(status[0].risk, 1.0);
    let decisions: Vec<cofree_core::pipeline::Decision> = r
        .read_typed::<cofree_core::pipeline::Decision>(topics::DECISION)
        .map(|m| m.unwrap().1)
        .collect();
    assert_eq!(decisions.len(), 1);
    assert!(decisions[0].clearance_m.is_nan());
    let c = decisions[0].candidates[0];
    assert!(c.ttc_s.is_nan() && c.geo_d_min_mm.is_nan(), "{c:?}");
    assert_eq!(c.d_min_mm, 12.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A finalized file cut at every few hundred bytes reads as a prefix of its messages,
/// never as an error, and as the whole file once the cut passes the data end.
#[test]
fn a_file_cut_anywhere_reads_as_a_prefix() {
    let dir = temp_dir("cut");
    let c = LogConfig {
        chunk_kb: 4, // many small chunks
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    for i in 0..400 {
        let s = StatusRecord {
            cycle: i,
            state: "normal".into(),
            reason: "low_risk".into(),
            risk: i as f64 * 1e-3,
            clearance_m: 0.1,
            alpha: 1.0,
            last_seq: Some(i),
            rejected_total: 0,
            overruns: 0,
            chunks: crate::records::ChunkCounts::default(),
        };
        logger.log(topics::STATUS, ns(i), &s).unwrap();
    }
    let report = logger.close().unwrap();
    let bytes = std::fs::read(&report.files[0]).unwrap();
    let full: Vec<u64> = LogReader::open(&report.files[0])
        .unwrap()
        .read_typed::<StatusRecord>(topics::STATUS)
        .map(|m| m.unwrap().1.cycle)
        .collect();
    assert_eq!(full.len(), 400);
    let cut_path = dir.join("cut.mcap");
    let mut mix = Mix(11);
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(97).collect();
    cuts.extend((0..50).map(|_| (mix.next() % bytes.len() as u64) as usize));
    cuts.push(bytes.len() - 1);
    cuts.sort_unstable();
    let mut last = 0;
    for cut in cuts {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let r = LogReader::open(&cut_path).unwrap();
        assert!(r.truncated(), "cut {cut}");
        let got: Vec<u64> = r
            .read_typed::<StatusRecord>(topics::STATUS)
            .map(|m| m.unwrap_or_else(|e| panic!("cut {cut}: {e}")).1.cycle)
            .collect();
        assert_eq!(got[..], full[..got.len()], "cut {cut}");
        assert!(got.len() >= last, "cut {cut}");
        last = got.len();
    }
    assert_eq!(last, 400, "a cut in the summary section loses nothing");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn summary_counts_what_happened() {
    let r = run(150);
    let dir = temp_dir("summary");
    let logger = McapLogger::open(&cfg(&dir), setup()).unwrap();
    log_run(&logger, &r);
    logger.close().unwrap();
    let s = summary(&LogReader::open(&dir).unwrap()).unwrap();
    assert_eq!(s.cycles, 150);
    assert_eq!(s.cycle_range, Some((0, 149)));
    assert!(
        (s.duration_s - 150.0 * 0.033_333_333).abs() < 1e-6,
        "{}",
        s.duration_s
    );
    assert_eq!(s.states.values().sum::<u64>(), 150);
    assert_eq!(s.reasons.values().sum::<u64>(), 150);
    let recovering = r
        .decisions
        .iter()
        .filter(|d| d.decision.state == GateState::Recovering)
        .count() as u64;
    assert_eq!(s.states.get("recovering").copied().unwrap_or(0), recovering);
    assert!(s.blocks >= 1);
    assert_eq!(s.blocks_by_reason.values().sum::<u64>(), s.blocks);
    assert!(s.blocks_by_state.contains_key("recovering"));
    let min = r
        .decisions
        .iter()
        .map(|d| d.decision.clearance_m)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(s.min_clearance.unwrap().clearance_m, min);
    assert_eq!(s.chunks_accepted + s.chunks_rejected, r.chunks.len() as u64);
    assert_eq!(s.chunks_rejected, 1);
    assert_eq!(s.rejected_by_reason.values().sum::<u64>(), 1);
    // the daemon's own counters, from the last status record
    let c = s.chunk_counters.as_ref().unwrap();
    assert_eq!((c.received, c.rejected), (r.chunks.len() as u64, 1));
    assert_eq!(c.rejected_by_reason.get("non_finite"), Some(&1));
    let step = s.step_us.unwrap();
    assert_eq!(step.n, 150);
    assert!(step.p50 <= step.p90 && step.p90 <= step.p99 && step.p99 <= step.max);
    let worst = r.decisions.iter().map(|d| d.step_us).fold(0.0, f64::max);
    assert_eq!(step.max, worst);
    assert_eq!(s.command_latency_us.unwrap().n, r.commands.len());
    assert_eq!(s.overruns, 1);
    assert_eq!(s.dropped_log_messages, 0);
    assert_eq!(s.events.get("overrun"), Some(&1));
    assert_eq!(s.messages[topics::FEEDBACK], 300);
    let text = s.to_string();
    for needle in [
        "cycles",
        "min clearance",
        "p99",
        "decisions by reason",
        "recovering",
        "blocks by reason",
        "chunks (daemon)",
    ] {
        assert!(text.contains(needle), "{needle} missing from\n{text}");
    }
    let j = serde_json::to_value(&s).unwrap();
    assert_eq!(j["cycles"], 150);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn percentiles_are_nearest_rank() {
    let v: Vec<f64> = (1..=1000).map(f64::from).collect();
    let p = Percentiles::of(&v).unwrap();
    assert_eq!(
        (p.n, p.p50, p.p90, p.p99, p.p999, p.max),
        (1000, 500.0, 900.0, 990.0, 999.0, 1000.0)
    );
    let p = Percentiles::of(&[3.0, f64::NAN]).unwrap();
    assert_eq!((p.n, p.p50, p.max), (1, 3.0, 3.0));
    assert!(Percentiles::of(&[]).is_none());
}

/// Writes a realistic log into `$COFREE_LOG_SAMPLE_DIR` (for `tests/read_log.py`).
#[test]
fn write_sample_for_python() {
    let Some(dir) = std::env::var_os("COFREE_LOG_SAMPLE_DIR") else {
        return;
    };
    let dir = PathBuf::from(dir);
    let c = LogConfig {
        max_file_s: 0.3,
        ..cfg(&dir)
    };
    let r = run(90);
    let logger = McapLogger::open(&c, setup()).unwrap();
    log_run(&logger, &r);
    std::thread::sleep(Duration::from_millis(400));
    log_run(&logger, &r);
    let report = logger.close().unwrap();
    let reader = LogReader::open(&dir).unwrap();
    let counts = reader.counts().unwrap();
    println!(
        "{}",
        serde_json::to_string(&json!({"files": report.files, "counts": counts})).unwrap()
    );
}

/// A disk that fails (full) for a while: the writer drops and counts, backs off (growing
/// waits between tries, never a file per try), shows `degraded`, leaves no file without
/// messages, and once it writes again logs `log_recovered` with the loss; `inspect` gets
/// the same drop count as the close report.
#[test]
fn a_failing_disk_backs_off_counts_and_recovers() {
    let dir = temp_dir("full");
    let c = LogConfig {
        flush_interval_ms: 20,
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    let tick = |i: u64| EventRecord {
        cycle: i,
        level: "info".into(),
        kind: "tick".into(),
        message: "x".repeat(64),
    };
    let mut sent = 0u64;
    let mut send_for = |logger: &McapLogger, secs: f64| {
        let t0 = std::time::Instant::now();
        while t0.elapsed().as_secs_f64() < secs {
            let _ = logger.log(topics::EVENT, ns(sent), &tick(sent));
            sent += 1;
            std::thread::sleep(Duration::from_millis(3));
        }
    };
    send_for(&logger, 0.3);
    assert!(!logger.degraded());
    logger.inject_write_errors(true);
    let failing_since = std::time::Instant::now();
    send_for(&logger, 0.2);
    assert!(logger.degraded(), "a write error must set degraded");
    send_for(&logger, 2.8);
    assert!(logger.degraded());
    // the tries so far: growing waits, no new file left behind
    let tries: Vec<f64> = logger
        .open_attempts()
        .iter()
        .filter(|t| **t > failing_since)
        .map(|t| t.duration_since(failing_since).as_secs_f64())
        .collect();
    assert!((2..=5).contains(&tries.len()), "tries at {tries:?}");
    for w in tries.windows(3) {
        assert!(
            w[2] - w[1] >= 1.5 * (w[1] - w[0]),
            "no back-off: tries at {tries:?}"
        );
    }
    let on_disk: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    assert_eq!(on_disk.len(), 1, "files left by failed tries: {on_disk:?}");
    // the reserve for the loss report is kept while writing fails
    let reserve = dir.join(format!(".cofree-log-reserve-{}", std::process::id()));
    assert!(reserve.is_file());
    logger.inject_write_errors(false);
    let t0 = std::time::Instant::now();
    while logger.degraded() {
        assert!(
            t0.elapsed() < RETRY_MAX + Duration::from_secs(2),
            "never recovered"
        );
        send_for(&logger, 0.05);
    }
    send_for(&logger, 0.3);
    let report = logger.close().unwrap();
    assert!(
        report.dropped_write > 0 && report.dropped == report.dropped_write + report.dropped_queue,
        "{report:?}"
    );
    assert_eq!(report.degraded_episodes, 1);
    assert!(report.degraded_s >= 3.0, "{report:?}");
    assert!(!reserve.exists(), "reserve left behind");

    let reader = LogReader::open(&dir).unwrap();
    let events: Vec<EventRecord> = reader
        .read_typed::<EventRecord>(topics::EVENT)
        .map(|m| m.unwrap().1)
        .collect();
    let ticks = events.iter().filter(|e| e.kind == "tick").count() as u64;
    assert_eq!(
        ticks + report.dropped,
        sent,
        "every message is either in the log or counted"
    );
    let recovered: Vec<&EventRecord> = events
        .iter()
        .filter(|e| e.kind == "log_recovered")
        .collect();
    assert_eq!(recovered.len(), 1, "{recovered:?}");
    assert_eq!(recovered[0].level, "warn");
    assert!(
        recovered[0].message.contains("log writing failed for")
            && recovered[0].message.contains("lost"),
        "{:?}",
        recovered[0]
    );
    for f in reader.files() {
        let one = LogReader::open(f).unwrap();
        assert!(
            one.messages().count() > 0,
            "{} holds no message",
            f.display()
        );
    }
    let s = summary(&reader).unwrap();
    assert_eq!(s.dropped_log_messages, report.dropped);
    assert_eq!(s.dropped_log_write, report.dropped_write);
    assert_eq!(s.log_degraded_episodes, 1);
    assert!(s.log_degraded_s >= 3.0, "{s:?}");
    assert!(
        s.to_string()
            .contains(&format!("dropped log msgs    {}", report.dropped))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A disk that is full from the first chunk on: the first file holds no message and is
/// removed, and no file is created per retry.
#[test]
fn no_empty_files_on_a_disk_that_stays_full() {
    let dir = temp_dir("full-always");
    let c = LogConfig {
        flush_interval_ms: 20,
        ..cfg(&dir)
    };
    let logger = McapLogger::open(&c, setup()).unwrap();
    logger.inject_write_errors(true);
    let t0 = std::time::Instant::now();
    let mut i = 0;
    while t0.elapsed() < Duration::from_millis(1500) {
        let _ = logger.log(topics::EVENT, ns(i), &json!({"i": i}));
        i += 1;
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(logger.degraded());
    let report = logger.close().unwrap();
    assert_eq!(report.dropped, i, "{report:?}");
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "empty files left behind"
    );
    assert!(report.files.is_empty(), "{report:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn close_with_writes_the_final_metadata_into_the_summary() {
    let dir = temp_dir("final-meta");
    let logger = McapLogger::open(&cfg(&dir), setup()).unwrap();
    let rec = EventRecord {
        cycle: 1,
        level: "info".into(),
        kind: "start".into(),
        message: "x".into(),
    };
    logger.log(topics::EVENT, 1, &rec).unwrap();
    let latency: BTreeMap<String, String> = [
        ("cycles", "300"),
        ("step_time.n", "300"),
        ("step_time.p50_ms", "0.41"),
        ("step_time.p999_ms", "1.25"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    logger
        .close_with(vec![(LATENCY_METADATA.to_string(), latency)])
        .unwrap();
    let reader = LogReader::open(&dir).unwrap();
    let all = reader.all_metadata().unwrap();
    let names: Vec<&str> = all[0].1.iter().map(|m| m.name.as_str()).collect();
    // once, in the summary, before the last loss counters
    assert_eq!(
        names.iter().filter(|n| **n == LATENCY_METADATA).count(),
        1,
        "{names:?}"
    );
    assert_eq!(names.last(), Some(&STATS_METADATA));
    let s = summary(&reader).unwrap();
    assert_eq!(s.loop_latency_ms["step_time"]["p50_ms"], 0.41);
    assert_eq!(s.loop_latency_ms["step_time"]["n"], 300.0);
    assert!(!s.loop_latency_ms.contains_key("cycles"));
    assert!(s.to_string().contains("loop latency"));
    // a plain close writes none
    let dir2 = temp_dir("final-meta-none");
    let logger = McapLogger::open(&cfg(&dir2), setup()).unwrap();
    logger.log(topics::EVENT, 1, &rec).unwrap();
    logger.close().unwrap();
    let s = summary(&LogReader::open(&dir2).unwrap()).unwrap();
    assert!(s.loop_latency_ms.is_empty());
}
