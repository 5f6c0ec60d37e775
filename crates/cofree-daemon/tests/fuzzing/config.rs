//! Fuzz target `config`: the daemon configuration parser and its validation
//! ([`DaemonConfig::parse`] + [`DaemonConfig::validate`], what `DaemonConfig::load` runs on a
//! file's text) on arbitrary text.
//!
//! Input format (`check_bytes`): the TOML text (invalid UTF-8 is replaced, as a lossy read
//! would).
//!
//! Properties: nothing panics; the text is rejected with a parse error naming the problem,
//! or parsed and then rejected with an error naming the key, or accepted; an accepted
//! configuration serializes to TOML that parses and validates to the same configuration
//! (the serialization is a fixed point), so what `cofreed default-config` prints and what
//! the daemon runs agree.

use std::path::{Path, PathBuf};

use cofree_daemon::config::{ConfigError, DaemonConfig};
use toml::{Table, Value};

use super::engine::{Rng, Target, mutate_bytes};

/// The name errors carry.
const PATH: &str = "fuzz.toml";

/// Where a mutated value goes: a path of keys (and array indices) into the document.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// A random value's path in `v` (a walk down from the root that stops at each level with
/// probability 1/3, and at scalars), or `None` for an empty document.
fn random_path(v: &Value, rng: &mut Rng) -> Option<Vec<Step>> {
    let mut path = Vec::new();
    let mut cur = v;
    loop {
        let next = match cur {
            Value::Table(t) if !t.is_empty() => {
                let (k, child) = t.iter().nth(rng.below(t.len()))?;
                path.push(Step::Key(k.clone()));
                child
            }
            Value::Array(a) if !a.is_empty() => {
                let i = rng.below(a.len());
                path.push(Step::Index(i));
                &a[i]
            }
            _ => break,
        };
        cur = next;
        if rng.one_in(3) {
            break;
        }
    }
    (!path.is_empty()).then_some(path)
}

fn get_mut<'a>(v: &'a mut Value, path: &[Step]) -> Option<&'a mut Value> {
    let mut cur = v;
    for s in path {
        cur = match (s, cur) {
            (Step::Key(k), Value::Table(t)) => t.get_mut(k)?,
            (Step::Index(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// Values that probe ranges, types and enums of the configuration.
fn edge_value(rng: &mut Rng) -> Value {
    match rng.below(6) {
        0 => Value::Integer(*rng.pick(&[
            0,
            1,
            -1,
            2,
            7,
            8,
            9,
            99,
            100,
            101,
            1000,
            1001,
            4096,
            65535,
            i64::MAX,
            i64::MIN,
        ])),
        1 => Value::Float(*rng.pick(&[
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            1.0 / 30.0,
            30.0,
            1e-300,
            1e300,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            1.0000000000000002,
        ])),
        2 => Value::String(
            rng.pick(&[
                "",
                "sim",
                "socketcan",
                "left",
                "right",
                "geometric",
                "onnx",
                "model",
                "config",
                "refuse",
                "warn",
                "can0",
                " ",
                "/nonexistent",
                "/dev/null",
                "/",
                "cofree/chunks",
                "a/b/../../c",
                "\u{0}",
                "é",
            ])
            .to_string(),
        ),
        3 => Value::Boolean(rng.one_in(2)),
        4 => Value::Array(match rng.below(4) {
            0 => vec![],
            1 => vec![Value::Float(0.5); 6],
            2 => vec![Value::Integer(1); 6],
            _ => vec![Value::Float(f64::NAN)],
        }),
        _ => Value::Table(Table::new()),
    }
}

/// A numeric value nudged: next float, sign flip, scale.
fn nudge(v: &Value, rng: &mut Rng) -> Option<Value> {
    Some(match v {
        Value::Float(x) => Value::Float(match rng.below(5) {
            0 => f64::from_bits(x.to_bits().wrapping_add(1)),
            1 => f64::from_bits(x.to_bits().wrapping_sub(1)),
            2 => -x,
            3 => x * 1e6,
            _ => x / 1e6,
        }),
        Value::Integer(i) => Value::Integer(match rng.below(4) {
            0 => i.wrapping_add(1),
            1 => i.wrapping_sub(1),
            2 => i.wrapping_neg(),
            _ => i.wrapping_mul(1000),
        }),
        _ => return None,
    })
}

fn mutate_document(doc: &mut Value, rng: &mut Rng) {
    let picked = random_path(doc, rng);
    let section = |rng: &mut Rng| {
        rng.pick(&[
            "robot",
            "estimator",
            "control",
            "arms",
            "arms.left",
            "arms.right",
            "driver",
            "sim",
            "sim.left",
            "sim.right",
            "ipc",
            "log",
            "pipeline",
            "pipeline.gate",
            "pipeline.limits",
            "pipeline.recovery",
        ])
        .to_string()
    };
    match rng.below(9) {
        // drop a key
        0 if picked.is_some() => {
            let path = picked.unwrap_or_default();
            if let Some((last, parent)) = path.split_last()
                && let Some(p) = get_mut(doc, parent)
            {
                match (last, p) {
                    (Step::Key(k), Value::Table(t)) => {
                        t.remove(k);
                    }
                    (Step::Index(i), Value::Array(a)) if *i < a.len() => {
                        a.remove(*i);
                    }
                    _ => {}
                }
            }
        }
        // replace a value, or nudge a number
        1 | 2 if picked.is_some() => {
            let path = picked.unwrap_or_default();
            if let Some(v) = get_mut(doc, &path) {
                *v = nudge(v, rng)
                    .filter(|_| rng.one_in(2))
                    .unwrap_or_else(|| edge_value(rng));
            }
        }
        // rename a key (a typo) or add an unknown one
        3 => {
            let target = section(rng);
            if let Some(Value::Table(t)) = get_mut(
                doc,
                &target
                    .split('.')
                    .map(|s| Step::Key(s.into()))
                    .collect::<Vec<_>>(),
            ) {
                let key = t.keys().nth(rng.below(t.len().max(1))).cloned();
                match key {
                    Some(k) if rng.one_in(2) => {
                        if let Some(v) = t.remove(&k) {
                            t.insert(format!("{k}s"), v);
                        }
                    }
                    _ => {
                        t.insert("unknown_key".into(), edge_value(rng));
                    }
                }
            }
        }
        // a control rate with the matching (or a nearly matching) period
        4 => {
            let rate = *rng.pick(&[1.0, 0.999, 29.97, 30.0, 50.0, 333.0, 1000.0, 1000.001, 3.0]);
            let mut dt = 1.0 / rate;
            if rng.one_in(3) {
                dt += *rng.pick(&[1e-9, -1e-9, 2e-9, 1e-12]);
            }
            if let Value::Table(t) = doc {
                let c = t
                    .entry("control")
                    .or_insert_with(|| Value::Table(Table::new()));
                if let Value::Table(c) = c {
                    c.insert("rate_hz".into(), Value::Float(rate));
                }
                let p = t
                    .entry("pipeline")
                    .or_insert_with(|| Value::Table(Table::new()));
                if let Value::Table(p) = p {
                    p.insert("dt".into(), Value::Float(dt));
                }
            }
        }
        // a scheduled simulator fault
        5 => {
            if let Value::Table(t) = doc
                && let Value::Table(sim) =
                    t.entry("sim").or_insert_with(|| Value::Table(Table::new()))
            {
                let faults = sim
                    .entry("faults")
                    .or_insert_with(|| Value::Array(Vec::new()));
                if let Value::Array(a) = faults {
                    let mut f = Table::new();
                    f.insert(
                        "at_s".into(),
                        Value::Float(*rng.pick(&[0.0, 0.5, -1.0, f64::NAN, 1e300])),
                    );
                    f.insert(
                        "duration_s".into(),
                        Value::Float(*rng.pick(&[0.0, 0.2, -0.0, f64::INFINITY])),
                    );
                    f.insert(
                        "arm".into(),
                        Value::String(rng.pick(&["left", "right", "both", ""]).to_string()),
                    );
                    let mut kinds = Table::new();
                    kinds.insert(
                        rng.pick(&["silent", "collision", "status", "refuse_enable", "bogus"])
                            .to_string(),
                        Value::Boolean(true),
                    );
                    f.insert("faults".into(), Value::Table(kinds));
                    a.push(Value::Table(f));
                }
            }
        }
        // a socketcan arm
        6 => {
            if let Value::Table(t) = doc
                && let Value::Table(arms) = t
                    .entry("arms")
                    .or_insert_with(|| Value::Table(Table::new()))
            {
                let side = rng.pick(&["left", "right"]).to_string();
                let mut a = Table::new();
                a.insert(
                    "backend".into(),
                    Value::String(rng.pick(&["socketcan", "sim", "can"]).to_string()),
                );
                a.insert(
                    "interface".into(),
                    Value::String(rng.pick(&["can0", "can1", "", " "]).to_string()),
                );
                arms.insert(side, Value::Table(a));
            }
        }
        // a value moved into another section
        7 if picked.is_some() => {
            let path = picked.unwrap_or_default();
            if let Some(Step::Key(k)) = path.last()
                && let Some(v) = get_mut(doc, &path).cloned()
            {
                let target = section(rng);
                if let Some(Value::Table(t)) = get_mut(
                    doc,
                    &target
                        .split('.')
                        .map(|s| Step::Key(s.into()))
                        .collect::<Vec<_>>(),
                ) {
                    t.insert(k.clone(), v);
                }
            }
        }
        // a whole section replaced by a scalar or emptied
        _ => {
            if let Value::Table(t) = doc {
                let k = section(rng)
                    .split('.')
                    .next()
                    .unwrap_or("control")
                    .to_string();
                t.insert(
                    k,
                    if rng.one_in(2) {
                        Value::Table(Table::new())
                    } else {
                        edge_value(rng)
                    },
                );
            }
        }
    }
}

/// Why the outcome on `text` is wrong, if it is (the serialization round trip of an accepted
/// configuration only where `round_trip`). `Ok` carries 0 parse error, 1 invalid, 2 accepted.
pub fn check_text(text: &str, round_trip: bool) -> Result<u8, String> {
    let path = Path::new(PATH);
    let cfg = match DaemonConfig::parse(text, path) {
        Ok(cfg) => cfg,
        Err(ConfigError::Parse { message, .. }) if !message.trim().is_empty() => return Ok(0),
        Err(e) => return Err(format!("parse error without a message: {e:?}")),
    };
    match cfg.validate(path) {
        Ok(()) => {}
        Err(ConfigError::Invalid { key, message, .. })
            if !key.is_empty() && !message.trim().is_empty() =>
        {
            return Ok(1);
        }
        Err(e) => return Err(format!("validation error without a key or message: {e:?}")),
    }
    if !round_trip {
        return Ok(2);
    }
    // an accepted configuration is a fixed point of serialize -> parse -> validate
    let out =
        toml::to_string(&cfg).map_err(|e| format!("accepted config does not serialize: {e}"))?;
    let again = DaemonConfig::parse(&out, path)
        .map_err(|e| format!("serialized config does not parse: {e}\n{out}"))?;
    again
        .validate(path)
        .map_err(|e| format!("serialized config does not validate: {e}\n{out}"))?;
    let out2 =
        toml::to_string(&again).map_err(|e| format!("re-parsed config does not serialize: {e}"))?;
    if out2 != out {
        return Err(format!(
            "serialization is not a fixed point:\n{out}\n---\n{out2}"
        ));
    }
    Ok(2)
}

/// The property on one input (format: module docs). The serialization round trip (about ten
/// times the cost of the parse) runs on one accepted input in eight, picked by a hash of the
/// input so that a replay checks the same.
pub fn check_bytes(data: &[u8]) -> Result<u8, String> {
    let h = data.iter().fold(0xCBF2_9CE4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01B3)
    });
    check_text(&String::from_utf8_lossy(data), h % 8 == 0)
}

/// The `config` target of the stable engine.
pub struct ConfigTarget {
    model: PathBuf,
    outcomes: [u64; 3],
    /// The seeds as TOML documents (parsed once).
    docs: Vec<Option<Table>>,
}

impl ConfigTarget {
    /// A target whose seeds use the ONNX model at `model` (an existing file).
    pub fn new(model: PathBuf) -> ConfigTarget {
        ConfigTarget {
            model,
            outcomes: [0; 3],
            docs: Vec::new(),
        }
    }
}

impl Target for ConfigTarget {
    const NAME: &'static str = "config";
    const MAX_LEN: usize = 64 * 1024;

    fn seeds(&self) -> Vec<Vec<u8>> {
        let model = self.model.display();
        let geometric = "[estimator]\nkind = \"geometric\"\n".to_string();
        let mut full = DaemonConfig::default();
        full.estimator.model = self.model.clone();
        let full = toml::to_string(&full).unwrap_or_else(|e| panic!("default config: {e}"));
        let sim = format!(
            "[estimator]\nkind = \"onnx\"\nmodel = \"{model}\"\nthresholds = \"model\"\n\n[control]\nrate_hz = 30.0\nrealtime = true\nchunk_trigger = true\n\n\
             [arms.left]\nbackend = \"sim\"\n\n[arms.right]\nbackend = \"sim\"\n\n[log]\ndir = \"logs\"\nmax_file_mb = 64\nmax_file_s = 300\nfsync = false\n"
        );
        let busy = format!(
            "{geometric}[control]\nrate_hz = 50.0\nshadow = true\nmax_cycles = 100\n[pipeline]\ndt = 0.02\n[pipeline.gate.default]\ntau_up = 0.6\ntau_down = 0.4\n\
             [arms.left]\nbackend = \"socketcan\"\ninterface = \"can_left\"\n[arms.right]\nbackend = \"socketcan\"\ninterface = \"can_right\"\n\
             [[sim.faults]]\nat_s = 1.0\nduration_s = 0.5\narm = \"left\"\nfaults = {{ collision = true }}\n[ipc]\nchunk_service = \"x/chunks\"\n"
        );
        vec![
            geometric.into_bytes(),
            sim.into_bytes(),
            full.into_bytes(),
            busy.into_bytes(),
        ]
    }

    fn generate(&mut self, rng: &mut Rng, seeds: &[Vec<u8>], out: &mut Vec<u8>) {
        if self.docs.len() != seeds.len() {
            self.docs = seeds
                .iter()
                .map(|s| String::from_utf8_lossy(s).parse::<Table>().ok())
                .collect();
        }
        // the long seed (every key, seed 2) one time in eight: it parses ten times slower
        let i = match rng.below(8) {
            0 => 2,
            _ => *rng.pick(&[0, 1, 3]),
        };
        let i = i.min(seeds.len() - 1);
        match &self.docs[i] {
            Some(t) if !rng.one_in(8) => {
                let mut doc = Value::Table(t.clone());
                for _ in 0..1 + rng.below(3) {
                    mutate_document(&mut doc, rng);
                }
                match toml::to_string(&doc) {
                    Ok(s) => out.extend_from_slice(s.as_bytes()),
                    Err(_) => out.extend_from_slice(&seeds[i]),
                }
            }
            _ => out.extend_from_slice(&seeds[i]),
        }
        if rng.one_in(6) {
            mutate_bytes(rng, out, Self::MAX_LEN);
        }
    }

    fn check(&mut self, data: &[u8]) -> Result<(), String> {
        let outcome = check_bytes(data)?;
        self.outcomes[usize::from(outcome)] += 1;
        Ok(())
    }

    fn summary(&self) -> String {
        let [p, i, a] = self.outcomes;
        format!("{p} parse errors, {i} invalid, {a} accepted")
    }
}
