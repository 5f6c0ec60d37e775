//! The stable-toolchain fuzzing engine: a seeded generator, a budget, and a runner that
//! feeds each target's byte-level entry point with structure-aware mutations of valid inputs
//! and stops at the first property violation or panic, saving the input for replay.
//!
//! Budget (per target), from the environment:
//! - `COFREE_FUZZ_EXECS`: executions (default 20 000);
//! - `COFREE_FUZZ_SECS`: seconds, whichever of the two comes first (default: no time limit);
//! - `COFREE_FUZZ_SEED`: the generator's seed (default 0x5EED; the run is deterministic);
//! - `COFREE_FUZZ_REPLAY`: a file (or a folder of files) of inputs: run only those;
//! - `COFREE_FUZZ_CORPUS`: a folder: write the seeds and 256 generated inputs of each
//!   target to `<folder>/<target>/` (a starting corpus for the cargo-fuzz targets) and stop.
//!
//! A failing input is written to `target/fuzz-failures/<target>-<seed>-<exec>.bin` (the
//! byte format of the target's `check_bytes`, also the format of the cargo-fuzz targets in
//! `fuzz/`), so `COFREE_FUZZ_REPLAY=<that file>` reproduces it.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// SplitMix64: a fixed, documented generator, so a seed reproduces the same inputs whatever
/// the versions of other crates.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// 64 random bits.
    pub fn u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.u64() % n as u64) as usize
    }

    /// True with probability `1 / n`.
    pub fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }

    /// Uniform in `[lo, hi)`.
    pub fn range_f64(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.u64() >> 11) as f64 / (1u64 << 53) as f64)
    }

    /// One element of a non-empty slice.
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// Random bytes.
    pub fn fill(&mut self, out: &mut [u8]) {
        for b in out {
            *b = self.u64() as u8;
        }
    }
}

/// Values that break parsers and range checks, as f64.
pub const EDGE_F64: [f64; 20] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e-300,
    -1e-300,
    1e300,
    -1e300,
    f64::MAX,
    f64::MIN,
    f64::MIN_POSITIVE,
    f64::EPSILON,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    4294967296.0,
    -2147483648.5,
    1e9,
    f64::from_bits(1),
];

/// Values that break parsers and range checks, as u64.
pub const EDGE_U64: [u64; 14] = [
    0,
    1,
    2,
    7,
    8,
    0x7F,
    0x80,
    0xFF,
    0xFFFF,
    0x7FFF_FFFF,
    0xFFFF_FFFF,
    0x1_0000_0000,
    i64::MAX as u64,
    u64::MAX,
];

/// Generic byte-level mutations (bit flip, byte set, an edge value written, a block copied,
/// truncation or extension), applied `1..=4` times.
pub fn mutate_bytes(rng: &mut Rng, data: &mut Vec<u8>, max_len: usize) {
    for _ in 0..1 + rng.below(4) {
        if data.is_empty() {
            data.push(rng.u64() as u8);
            continue;
        }
        let at = rng.below(data.len());
        match rng.below(7) {
            0 => data[at] ^= 1 << rng.below(8),
            1 => data[at] = rng.u64() as u8,
            2 => {
                let v = rng.pick(&EDGE_U64).to_le_bytes();
                let n = [1, 2, 4, 8][rng.below(4)].min(data.len() - at);
                data[at..at + n].copy_from_slice(&v[..n]);
            }
            3 => {
                let v = rng.pick(&EDGE_F64).to_le_bytes();
                let n = 8.min(data.len() - at);
                data[at..at + n].copy_from_slice(&v[..n]);
            }
            4 => {
                let from = rng.below(data.len());
                let n = (1 + rng.below(16))
                    .min(data.len() - at)
                    .min(data.len() - from);
                data.copy_within(from..from + n, at);
            }
            5 => data.truncate(at),
            _ => {
                if data.len() < max_len {
                    let n = (1 + rng.below(16)).min(max_len - data.len());
                    for _ in 0..n {
                        data.insert(at, rng.u64() as u8);
                    }
                }
            }
        }
    }
}

/// The budget of one target.
#[derive(Clone, Debug)]
pub struct Budget {
    /// Executions.
    pub execs: u64,
    /// Wall-clock limit.
    pub time: Option<Duration>,
    /// The generator's seed.
    pub seed: u64,
}

fn env_num(name: &str) -> Option<f64> {
    let v = std::env::var(name).ok()?;
    match v.trim().replace('_', "").parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Some(x),
        _ => panic!("{name}={v:?} is not a non-negative number"),
    }
}

impl Budget {
    /// From `COFREE_FUZZ_EXECS`, `COFREE_FUZZ_SECS` and `COFREE_FUZZ_SEED`.
    pub fn from_env() -> Budget {
        let secs = env_num("COFREE_FUZZ_SECS");
        let execs = env_num("COFREE_FUZZ_EXECS").map(|x| x as u64);
        Budget {
            // a time budget alone runs until the time is up
            execs: execs.unwrap_or(if secs.is_some() { u64::MAX } else { 20_000 }),
            time: secs.map(Duration::from_secs_f64),
            seed: env_num("COFREE_FUZZ_SEED").map_or(0x5EED, |s| s as u64),
        }
    }
}

/// One fuzz target: how to make an input, and the property its byte form must satisfy.
pub trait Target {
    /// Name (file names, reports).
    const NAME: &'static str;
    /// Longest input `generate` makes.
    const MAX_LEN: usize;
    /// Valid inputs in the byte format of `check`, the seeds of the mutations.
    fn seeds(&self) -> Vec<Vec<u8>>;
    /// One input: a structure-aware mutation of a seed (or of an earlier input).
    fn generate(&mut self, rng: &mut Rng, seeds: &[Vec<u8>], out: &mut Vec<u8>);
    /// The property: `Err` describes a violation. Panics are caught by the runner.
    fn check(&mut self, data: &[u8]) -> Result<(), String>;
    /// A one-line summary of what the run saw (counts by outcome), for the report.
    fn summary(&self) -> String;
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct Report {
    /// Executions.
    pub execs: u64,
}

fn failure_dir() -> PathBuf {
    // tests run in the package folder; the workspace's target/ is two levels up
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.join("../../target/fuzz-failures")
}

fn save_failure(name: &str, seed: u64, exec: u64, data: &[u8]) -> String {
    let dir = failure_dir();
    let path = dir.join(format!("{name}-{seed:x}-{exec}.bin"));
    match std::fs::create_dir_all(&dir).and_then(|()| std::fs::write(&path, data)) {
        Ok(()) => path.display().to_string(),
        Err(e) => format!("(not saved: {e})"),
    }
}

fn run_one<T: Target>(target: &mut T, data: &[u8]) -> Result<(), String> {
    match catch_unwind(AssertUnwindSafe(|| target.check(data))) {
        Ok(r) => r,
        Err(p) => {
            let msg = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(non-string panic)".into());
            Err(format!("panic: {msg}"))
        }
    }
}

fn hex_head(data: &[u8]) -> String {
    let n = data.len().min(96);
    let hex: Vec<String> = data[..n].iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{} bytes: {}{}",
        data.len(),
        hex.join(""),
        if n < data.len() { "..." } else { "" }
    )
}

/// Runs `target` within `budget`; panics (failing the test) at the first violation, naming
/// the saved input.
pub fn run<T: Target>(mut target: T, budget: &Budget) -> Report {
    let start = Instant::now();
    if let Ok(replay) = std::env::var("COFREE_FUZZ_REPLAY") {
        let path = PathBuf::from(replay);
        let files: Vec<PathBuf> = if path.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            v.sort();
            v
        } else {
            vec![path]
        };
        for f in &files {
            let data = std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            if let Err(why) = run_one(&mut target, &data) {
                panic!("{}: {why}", f.display());
            }
        }
        return Report {
            execs: files.len() as u64,
        };
    }
    let seeds = target.seeds();
    assert!(!seeds.is_empty(), "{}: no seeds", T::NAME);
    if let Ok(dir) = std::env::var("COFREE_FUZZ_CORPUS") {
        let dir = Path::new(&dir).join(T::NAME);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let mut rng = Rng::new(budget.seed);
        let mut inputs = seeds.clone();
        for _ in 0..256 {
            let mut input = Vec::new();
            target.generate(&mut rng, &seeds, &mut input);
            inputs.push(input);
        }
        for (i, input) in inputs.iter().enumerate() {
            let path = dir.join(format!("{i:04}"));
            std::fs::write(&path, input).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        }
        return Report { execs: 0 };
    }
    // every seed first, as is
    for (i, s) in seeds.iter().enumerate() {
        if let Err(why) = run_one(&mut target, s) {
            panic!("{}: seed {i} fails: {why}\n{}", T::NAME, hex_head(s));
        }
    }
    let mut rng = Rng::new(budget.seed);
    let mut input = Vec::with_capacity(T::MAX_LEN);
    let mut execs = seeds.len() as u64;
    while execs < budget.execs {
        // the clock is read every 256 executions
        if execs.is_multiple_of(256) && budget.time.is_some_and(|t| start.elapsed() >= t) {
            break;
        }
        input.clear();
        target.generate(&mut rng, &seeds, &mut input);
        if let Err(why) = run_one(&mut target, &input) {
            let saved = save_failure(T::NAME, budget.seed, execs, &input);
            panic!(
                "{}: execution {execs} (seed {:#x}) violates a property: {why}\ninput saved to {saved}\n{}",
                T::NAME,
                budget.seed,
                hex_head(&input)
            );
        }
        execs += 1;
    }
    let elapsed = start.elapsed();
    let report = Report { execs };
    eprintln!(
        "fuzz {}: {} executions in {:.1} s ({:.0}/s), seed {:#x}, no failure; {}",
        T::NAME,
        execs,
        elapsed.as_secs_f64(),
        execs as f64 / elapsed.as_secs_f64().max(1e-9),
        budget.seed,
        target.summary()
    );
    report
}
