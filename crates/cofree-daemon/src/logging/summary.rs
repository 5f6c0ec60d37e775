//! [`summary`]: what `cofreed inspect` prints about a log.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;

use comfy_table::{Cell, CellAlignment, ContentArrangement, Table};
use serde::{Deserialize, Serialize};

use super::reader::LogReader;
use super::{LogError, Result};
use crate::records::{ChunkCounts, topics};

/// Lenient views of the records: only the fields the summary needs, floats as `Option`
/// (non-finite values are logged as `null`).
#[derive(Deserialize)]
struct DecisionView {
    cycle: u64,
    decision: DecisionInner,
    step_us: Option<f64>,
}

#[derive(Deserialize)]
struct DecisionInner {
    t: Option<f64>,
    state: String,
    reason: String,
    clearance_m: Option<f64>,
}

#[derive(Deserialize)]
struct CommandView {
    latency_us: Option<f64>,
}

#[derive(Deserialize)]
struct ChunkView {
    accepted: bool,
    reason: Option<String>,
}

#[derive(Deserialize)]
struct StatusView {
    overruns: u64,
    #[serde(default)]
    chunks: Option<ChunkCounts>,
}

#[derive(Deserialize)]
struct EventView {
    level: String,
    kind: String,
    message: String,
}

/// Percentiles (nearest rank) of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Percentiles {
    /// Sample size (finite values).
    pub n: usize,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Maximum.
    pub max: f64,
}

impl Percentiles {
    /// Percentiles of the finite values of `v` (`None` when there are none).
    pub fn of(v: &[f64]) -> Option<Percentiles> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let rank = |p: f64| s[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        Some(Percentiles {
            n,
            p50: rank(0.5),
            p90: rank(0.9),
            p99: rank(0.99),
            p999: rank(0.999),
            max: s[n - 1],
        })
    }
}

/// A transition into `recovering`, `hold` or `fault`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BlockEvent {
    /// Control cycle index.
    pub cycle: u64,
    /// Log time (ns).
    pub log_time_ns: u64,
    /// Cycle time (s).
    pub t: Option<f64>,
    /// State before (the previous logged decision's; `None` for the first).
    pub from: Option<String>,
    /// State entered.
    pub to: String,
    /// Reason.
    pub reason: String,
}

/// The smallest clearance seen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MinClearance {
    /// Clearance (m).
    pub clearance_m: f64,
    /// Control cycle index.
    pub cycle: u64,
    /// Cycle time (s).
    pub t: Option<f64>,
    /// Log time (ns).
    pub log_time_ns: u64,
}

/// The summary of a log (`cofreed inspect`; `Display` is a text report, `Serialize` the
/// `--json` form).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LogSummary {
    /// Files read.
    pub files: Vec<PathBuf>,
    /// Some file lacks its footer (crash): only its complete chunks were read.
    pub truncated: bool,
    /// Those files.
    pub truncated_files: Vec<PathBuf>,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Decision records (one per control cycle).
    pub cycles: u64,
    /// First and last control cycle index.
    pub cycle_range: Option<(u64, u64)>,
    /// First and last log time (ns) over all topics.
    pub time_range_ns: Option<(u64, u64)>,
    /// Last minus first log time (s).
    pub duration_s: f64,
    /// Decisions per gate state.
    pub states: BTreeMap<String, u64>,
    /// Decisions per reason.
    pub reasons: BTreeMap<String, u64>,
    /// Transitions into recovering/hold/fault.
    pub blocks: u64,
    /// Those per state entered.
    pub blocks_by_state: BTreeMap<String, u64>,
    /// Those per reason.
    pub blocks_by_reason: BTreeMap<String, u64>,
    /// The first [`LogSummary::MAX_BLOCK_EVENTS`] transitions.
    pub block_events: Vec<BlockEvent>,
    /// Smallest finite clearance of the measured configuration.
    pub min_clearance: Option<MinClearance>,
    /// Chunks accepted.
    pub chunks_accepted: u64,
    /// Chunks rejected.
    pub chunks_rejected: u64,
    /// Rejections per reason (the reason text up to its first `:`).
    pub rejected_by_reason: BTreeMap<String, u64>,
    /// The daemon's own chunk counters at the end of the log (the last `StatusRecord`): every
    /// chunk that reached it, including those without a `ChunkRecord` of their own. None
    /// for logs without them.
    pub chunk_counters: Option<ChunkCounts>,
    /// `DecisionRecord.step_us` percentiles.
    pub step_us: Option<Percentiles>,
    /// `CommandRecord.latency_us` percentiles.
    pub command_latency_us: Option<Percentiles>,
    /// Cycles that overran their period (the larger of the last status count and the
    /// number of `overrun` events).
    pub overruns: u64,
    /// Log messages dropped by the logger: the larger of its `log_dropped` events and its
    /// `cofree.log` counters (summed over the daemon runs of the log).
    pub dropped_log_messages: u64,
    /// Of those, dropped at the full queue (from the `cofree.log` counters).
    pub dropped_log_queue: u64,
    /// Of those, lost to write errors (no file could be written).
    pub dropped_log_write: u64,
    /// Periods during which the logger could not write (`cofree.log` counters, or the
    /// `log_recovered` events when larger).
    pub log_degraded_episodes: u64,
    /// Their total length (s).
    pub log_degraded_s: f64,
    /// Warn and error events per kind.
    pub events: BTreeMap<String, u64>,
    /// The control loop's own latency percentiles (ms), from the `cofree.latency` record the
    /// daemon writes into the last file's summary when it stops, per measure
    /// (`period_error`, `step_time`, `chunk_to_can`, `publish_to_can`) and statistic (`n`,
    /// `p50_ms`, ..., `max_ms`); of the last run that wrote one. Empty for a log cut short.
    pub loop_latency_ms: BTreeMap<String, BTreeMap<String, f64>>,
}

impl LogSummary {
    /// How many block transitions are listed in [`LogSummary::block_events`].
    pub const MAX_BLOCK_EVENTS: usize = 200;
}

fn json_err(topic: &str) -> impl FnOnce(serde_json::Error) -> LogError + '_ {
    move |source| LogError::Json {
        topic: topic.to_string(),
        source,
    }
}

/// The reason text up to its first `:` (so that numbers in it do not split the counts).
fn reason_key(r: &str) -> String {
    let head = r.split(':').next().unwrap_or(r).trim();
    head.chars().take(80).collect()
}

/// The writer's `cofree.log` counters of each run (the record with the most drops; counters
/// only grow), by run id.
fn log_counters(reader: &LogReader) -> Result<BTreeMap<String, BTreeMap<String, String>>> {
    let mut runs: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let num = |m: &BTreeMap<String, String>, k: &str| {
        m.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0)
    };
    for (_, records) in reader.all_metadata()? {
        for m in records
            .into_iter()
            .filter(|m| m.name == super::STATS_METADATA)
        {
            let run = m.entries.get("run_id").cloned().unwrap_or_default();
            let newer = runs.get(&run).is_none_or(|old| {
                (num(&m.entries, "dropped"), num(&m.entries, "degraded_s"))
                    >= (num(old, "dropped"), num(old, "degraded_s"))
            });
            if newer {
                runs.insert(run, m.entries);
            }
        }
    }
    Ok(runs)
}

/// Reads every message once and summarizes the log.
pub fn summary(reader: &LogReader) -> Result<LogSummary> {
    let mut s = LogSummary {
        files: reader.files().to_vec(),
        truncated: reader.truncated(),
        truncated_files: reader.truncated_files(),
        ..LogSummary::default()
    };
    let mut step_us = Vec::new();
    let mut latency = Vec::new();
    let mut last_state: Option<String> = None;
    let mut status_overruns = 0;
    let mut overrun_events = 0;
    let mut recovered_events = 0;
    for m in reader.messages() {
        let m = m?;
        let t = m.log_time_ns;
        s.time_range_ns = Some(match s.time_range_ns {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
        match &*m.topic {
            topics::DECISION => {
                let d: DecisionView =
                    serde_json::from_slice(&m.data).map_err(json_err(topics::DECISION))?;
                s.cycles += 1;
                s.cycle_range = Some(match s.cycle_range {
                    None => (d.cycle, d.cycle),
                    Some((a, b)) => (a.min(d.cycle), b.max(d.cycle)),
                });
                let dec = d.decision;
                *s.states.entry(dec.state.clone()).or_insert(0) += 1;
                *s.reasons.entry(dec.reason.clone()).or_insert(0) += 1;
                if matches!(dec.state.as_str(), "recovering" | "hold" | "fault")
                    && last_state.as_deref() != Some(dec.state.as_str())
                {
                    s.blocks += 1;
                    *s.blocks_by_state.entry(dec.state.clone()).or_insert(0) += 1;
                    *s.blocks_by_reason.entry(dec.reason.clone()).or_insert(0) += 1;
                    if s.block_events.len() < LogSummary::MAX_BLOCK_EVENTS {
                        s.block_events.push(BlockEvent {
                            cycle: d.cycle,
                            log_time_ns: t,
                            t: dec.t,
                            from: last_state.clone(),
                            to: dec.state.clone(),
                            reason: dec.reason.clone(),
                        });
                    }
                }
                if let Some(c) = dec.clearance_m.filter(|c| c.is_finite())
                    && s.min_clearance.is_none_or(|m| c < m.clearance_m)
                {
                    s.min_clearance = Some(MinClearance {
                        clearance_m: c,
                        cycle: d.cycle,
                        t: dec.t,
                        log_time_ns: t,
                    });
                }
                if let Some(us) = d.step_us {
                    step_us.push(us);
                }
                last_state = Some(dec.state);
            }
            topics::COMMAND => {
                let c: CommandView =
                    serde_json::from_slice(&m.data).map_err(json_err(topics::COMMAND))?;
                if let Some(us) = c.latency_us {
                    latency.push(us);
                }
            }
            topics::CHUNK => {
                let c: ChunkView =
                    serde_json::from_slice(&m.data).map_err(json_err(topics::CHUNK))?;
                if c.accepted {
                    s.chunks_accepted += 1;
                } else {
                    s.chunks_rejected += 1;
                    let key = c
                        .reason
                        .as_deref()
                        .map_or_else(|| "unknown".to_string(), reason_key);
                    *s.rejected_by_reason.entry(key).or_insert(0) += 1;
                }
            }
            topics::STATUS => {
                let st: StatusView =
                    serde_json::from_slice(&m.data).map_err(json_err(topics::STATUS))?;
                status_overruns = status_overruns.max(st.overruns);
                if let Some(c) = st.chunks
                    && s.chunk_counters
                        .as_ref()
                        .is_none_or(|old| c.received >= old.received)
                {
                    s.chunk_counters = Some(c);
                }
            }
            topics::EVENT => {
                let e: EventView =
                    serde_json::from_slice(&m.data).map_err(json_err(topics::EVENT))?;
                if e.kind == "log_dropped" {
                    let total = e
                        .message
                        .split_whitespace()
                        .next()
                        .and_then(|w| w.parse::<u64>().ok());
                    s.dropped_log_messages = s.dropped_log_messages.max(total.unwrap_or(0));
                }
                if e.kind == "overrun" {
                    overrun_events += 1;
                }
                if e.kind == "log_recovered" || e.kind == "log_lost" {
                    recovered_events += 1;
                }
                if matches!(e.level.as_str(), "warn" | "error") {
                    *s.events.entry(e.kind).or_insert(0) += 1;
                }
            }
            _ => {}
        }
    }
    s.overruns = status_overruns.max(overrun_events);
    // from the files' Statistics records (the messages of a file without a footer counted)
    s.messages = reader.counts()?;
    let runs = log_counters(reader)?;
    let total = |key: &str| {
        runs.values()
            .map(|m| m.get(key).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0))
            .sum::<u64>()
    };
    s.dropped_log_messages = s.dropped_log_messages.max(total("dropped"));
    s.dropped_log_queue = total("dropped_queue");
    s.dropped_log_write = total("dropped_write");
    s.log_degraded_episodes = total("degraded_episodes").max(recovered_events);
    s.log_degraded_s = runs
        .values()
        .filter_map(|m| m.get("degraded_s").and_then(|v| v.parse::<f64>().ok()))
        .sum();
    s.duration_s = s.time_range_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9);
    s.step_us = Percentiles::of(&step_us);
    s.command_latency_us = Percentiles::of(&latency);
    s.loop_latency_ms = loop_latency(reader)?;
    Ok(s)
}

/// The last `cofree.latency` record of the log, as measure -> statistic -> value.
fn loop_latency(reader: &LogReader) -> Result<BTreeMap<String, BTreeMap<String, f64>>> {
    let mut out = BTreeMap::new();
    for (_, records) in reader.all_metadata()? {
        for m in records
            .into_iter()
            .filter(|m| m.name == super::LATENCY_METADATA)
        {
            out.clear();
            for (k, v) in &m.entries {
                if let (Some((measure, stat)), Ok(x)) = (k.split_once('.'), v.parse::<f64>()) {
                    out.entry(measure.to_string())
                        .or_insert_with(BTreeMap::new)
                        .insert(stat.to_string(), x);
                }
            }
        }
    }
    Ok(out)
}

/// A table without borders, numeric columns right-aligned (`comfy-table`; its width is not
/// limited, so a wide table is never wrapped in a pipe or a log).
fn table(header: &[&str], numeric_from: usize) -> Table {
    let mut t = Table::new();
    t.load_preset(comfy_table::presets::NOTHING)
        .set_content_arrangement(ContentArrangement::Disabled)
        .set_header(header.iter().map(Cell::new));
    for i in numeric_from..header.len() {
        if let Some(c) = t.column_mut(i) {
            c.set_cell_alignment(CellAlignment::Right);
        }
    }
    t
}

/// `title`, then the table (its cells padded by one space) indented by one more.
fn titled(f: &mut fmt::Formatter<'_>, title: &str, t: &Table) -> fmt::Result {
    writeln!(f, "{title}")?;
    for line in t.lines() {
        writeln!(f, " {}", line.trim_end())?;
    }
    Ok(())
}

fn counts(f: &mut fmt::Formatter<'_>, title: &str, m: &BTreeMap<String, u64>) -> fmt::Result {
    if m.is_empty() {
        return Ok(());
    }
    let mut v: Vec<(&String, &u64)> = m.iter().collect();
    v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    let mut t = table(&["", "n"], 1);
    for (k, n) in v {
        t.add_row(vec![k.clone(), n.to_string()]);
    }
    titled(f, title, &t)
}

/// A row of percentiles (`-` for a measure without samples).
fn pct_row(name: &str, p: &Option<Percentiles>, digits: usize) -> Vec<String> {
    let mut row = vec![name.to_string()];
    match p {
        Some(p) => {
            row.push(p.n.to_string());
            row.extend([p.p50, p.p90, p.p99, p.p999, p.max].map(|x| format!("{x:.digits$}")));
        }
        None => row.extend(std::iter::repeat_n("-".to_string(), 6)),
    }
    row
}

const PCT_HEADER: [&str; 7] = ["", "n", "p50", "p90", "p99", "p99.9", "max"];

impl fmt::Display for LogSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "files               {}{}",
            self.files.len(),
            if self.truncated {
                "  (TRUNCATED: unfinalized file)"
            } else {
                ""
            }
        )?;
        for p in &self.truncated_files {
            writeln!(f, "  truncated: {}", p.display())?;
        }
        write!(f, "cycles              {}", self.cycles)?;
        match self.cycle_range {
            Some((a, b)) => writeln!(f, "  (cycle {a}..={b})")?,
            None => writeln!(f)?,
        }
        writeln!(f, "duration            {:.3} s", self.duration_s)?;
        match &self.min_clearance {
            Some(c) => writeln!(
                f,
                "min clearance       {:.4} m at cycle {}{}",
                c.clearance_m,
                c.cycle,
                c.t.map(|t| format!(" (t = {t:.3} s)")).unwrap_or_default()
            )?,
            None => writeln!(f, "min clearance       -")?,
        }
        writeln!(f, "blocks              {}", self.blocks)?;
        writeln!(
            f,
            "chunks              {} accepted, {} rejected",
            self.chunks_accepted, self.chunks_rejected
        )?;
        if let Some(c) = &self.chunk_counters {
            writeln!(
                f,
                "chunks (daemon)     {} received: {} accepted, {} superseded, {} rejected; {} dropped at the buffer, {} missing from the stream; {} without a record",
                c.received,
                c.accepted,
                c.superseded,
                c.rejected,
                c.dropped,
                c.lost,
                c.records_suppressed
            )?;
        }
        writeln!(f, "overruns            {}", self.overruns)?;
        writeln!(
            f,
            "dropped log msgs    {} (queue full {}, write errors {})",
            self.dropped_log_messages, self.dropped_log_queue, self.dropped_log_write
        )?;
        writeln!(
            f,
            "log degraded        {} time(s), {:.3} s",
            self.log_degraded_episodes, self.log_degraded_s
        )?;
        let mut t = table(&PCT_HEADER, 1);
        t.add_row(pct_row("step", &self.step_us, 1));
        t.add_row(pct_row("command", &self.command_latency_us, 1));
        titled(f, "latency (us)", &t)?;
        if !self.loop_latency_ms.is_empty() {
            let mut t = table(&PCT_HEADER, 1);
            for (measure, st) in &self.loop_latency_ms {
                let g = |k: &str| st.get(k).copied().unwrap_or(f64::NAN);
                let p = Percentiles {
                    // a count: the histogram's own, exact below 2^53
                    n: g("n") as usize,
                    p50: g("p50_ms"),
                    p90: g("p90_ms"),
                    p99: g("p99_ms"),
                    p999: g("p999_ms"),
                    max: g("max_ms"),
                };
                t.add_row(pct_row(measure, &Some(p), 3));
            }
            titled(f, "loop latency (ms, the daemon's histograms)", &t)?;
        }
        counts(f, "decisions by state", &self.states)?;
        counts(f, "decisions by reason", &self.reasons)?;
        counts(f, "blocks by state", &self.blocks_by_state)?;
        counts(f, "blocks by reason", &self.blocks_by_reason)?;
        if !self.block_events.is_empty() {
            let mut t = table(&["cycle", "from", "to", "reason"], 4);
            if let Some(c) = t.column_mut(0) {
                c.set_cell_alignment(CellAlignment::Right);
            }
            for b in &self.block_events {
                t.add_row(vec![
                    b.cycle.to_string(),
                    b.from.clone().unwrap_or_else(|| "-".into()),
                    b.to.clone(),
                    b.reason.clone(),
                ]);
            }
            titled(
                f,
                &format!("block transitions (first {})", self.block_events.len()),
                &t,
            )?;
        }
        counts(f, "rejected chunks by reason", &self.rejected_by_reason)?;
        if let Some(c) = &self.chunk_counters {
            counts(
                f,
                "rejected chunks by reason (daemon counters)",
                &c.rejected_by_reason,
            )?;
        }
        counts(f, "warn/error events by kind", &self.events)?;
        counts(f, "messages by topic", &self.messages)?;
        Ok(())
    }
}
