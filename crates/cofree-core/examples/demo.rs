//! Closed-loop demo on the simulated dual PiPER (no hardware): a policy stand-in streams
//! Cartesian chunks at 10 Hz that drive both tool frames into each other; the control step
//! runs at 30 Hz and the simulated arms follow its commands with first-order lag. Prints,
//! per variant, the closest approach, whether the arms touched, and the gate's decisions.
//!
//! `cargo run --release -p cofree-core --example demo`

use std::collections::BTreeMap;
use std::time::Instant;

use cofree_core::pipeline::{Chunk, Pipeline, PipelineConfig, StepInput, Variant, scenario};
use cofree_core::robot::Robot;

const DT: f64 = 1.0 / 30.0;
/// First-order tracking time constant of the simulated joints (s).
const TAU: f64 = 0.05;

/// The policy stand-in: both tools head for the midline at 0.15 m/s, then back off.
fn chunk(seq: u64, t: f64) -> Chunk {
    let speed = if t < 4.0 { 0.15 } else { -0.06 };
    scenario::converging_chunk(seq, t, speed, Vec::new())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let robot = Robot::piper_dual()?;
    println!(
        "{:<26} {:>10} {:>8} {:>8} {:>8} {:>9} {:>9}  reasons",
        "variant", "closest mm", "contact", "blocked", "resumes", "p50 us", "p99 us"
    );
    for v in Variant::ALL {
        let mut p = Pipeline::geometric(robot.clone(), PipelineConfig::variant(v))?;
        let checker = p.checker().clone();
        let mut ws = checker.workspace();
        let mut q = scenario::reach_pose();
        let mut closest = f64::INFINITY;
        let mut blocked = 0;
        let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
        let mut times = Vec::new();
        for k in 0..240u64 {
            let t = k as f64 * DT;
            let input = StepInput {
                t,
                q: q.clone(),
                chunk: (k % 3 == 0).then(|| chunk(k / 3 + 1, t)),
                objects: [None, None],
                hold: None,
                contact: None,
                joined: false,
            };
            let t0 = Instant::now();
            let out = p.step(&input);
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            if out.decision.state == cofree_core::gate::GateState::Recovering {
                blocked += 1;
            }
            *reasons
                .entry(format!("{:?}", out.decision.reason))
                .or_default() += 1;
            if let Some(c) = out.command {
                let a = DT / (TAU + DT);
                for (x, c) in q.iter_mut().zip(&c) {
                    *x += a * (c - *x);
                }
            }
            closest = closest.min(checker.min_distance(&q, &mut ws)?);
        }
        times.sort_by(f64::total_cmp);
        let pct = |p: f64| times[((times.len() - 1) as f64 * p) as usize];
        let top: Vec<String> = reasons.iter().map(|(k, n)| format!("{k}:{n}")).collect();
        println!(
            "{:<26} {:>10.1} {:>8} {:>8} {:>8} {:>9.0} {:>9.0}  {}",
            format!("{v:?}"),
            closest * 1000.0,
            if closest <= 0.0 { "yes" } else { "no" },
            blocked,
            p.gate().resumes,
            pct(0.5),
            pct(0.99),
            top.join(" ")
        );
    }
    Ok(())
}
