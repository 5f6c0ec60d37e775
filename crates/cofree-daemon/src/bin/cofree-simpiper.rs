//! `cofree-simpiper`: the simulated PiPER firmware as its own process on a real CAN interface
//! (SocketCAN), so the daemon's socketcan backend can be tested end to end.
//!
//! ```text
//! cofree-simpiper --iface vcan0 [--tau 0.05] [--fault silent|collision|refuse-enable|status=N]
//!                 [--create-vcan] [--control PATH] [--duration 0]
//! ```
//!
//! Control lines (stdin, or the file / FIFO given by `--control`), one per line:
//! `silent on|off`, `collision on|off`, `refuse-enable on|off`, `status <0-15>|normal`,
//! `clear` (all faults off), `state` (prints the true state as JSON on stdout), `quit`.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::os::unix::fs::FileTypeExt;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use cofree_daemon::piper::protocol::ArmStatusCode;
use cofree_daemon::piper::sim::{SimConfig, SimFaults, SimPiper, run_realtime};
use cofree_daemon::piper::socketcan_backend::{SocketCanTransport, create_vcan, probe_af_can};

/// Simulated AgileX PiPER firmware on a SocketCAN interface (one arm per process).
#[derive(Debug, Parser)]
#[command(name = "cofree-simpiper", version)]
struct Args {
    /// CAN interface to serve, e.g. vcan0.
    #[arg(long)]
    iface: String,
    /// Joint tracking time constant, s.
    #[arg(long, default_value_t = 0.05)]
    tau: f64,
    /// Time from an enable frame to the motors reporting enabled, s.
    #[arg(long, default_value_t = 0.02)]
    enable_delay: f64,
    /// Fault active from the start: silent, collision, refuse-enable or status=N (0x2A1
    /// status code, 0-15). Repeatable.
    #[arg(long)]
    fault: Vec<String>,
    /// Create the interface as a vcan by netlink (and bring it up) if it does not exist.
    #[arg(long)]
    create_vcan: bool,
    /// Read control lines from this file or FIFO instead of stdin.
    #[arg(long)]
    control: Option<PathBuf>,
    /// Exit after this many seconds (0 = run until `quit` or a signal).
    #[arg(long, default_value_t = 0.0)]
    duration: f64,
    /// Simulation step period, ms (1 = 1 kHz).
    #[arg(long, default_value_t = 1)]
    period_ms: u64,
}

/// Applies one fault spec (`--fault` or a control line without on/off) to `faults`.
fn apply_fault(faults: &mut SimFaults, spec: &str, on: bool) -> Result<()> {
    match spec {
        "silent" => faults.silent = on,
        "collision" => faults.collision = on,
        "refuse-enable" => faults.refuse_enable = on,
        "normal" => faults.status = None,
        _ => {
            let code = spec
                .strip_prefix("status=")
                .ok_or_else(|| anyhow!("unknown fault {spec:?}"))?;
            let code: u8 = code
                .parse()
                .with_context(|| format!("status code {code:?}"))?;
            let status = ArmStatusCode::from_code(code)
                .ok_or_else(|| anyhow!("0x{code:02X} is not an arm status code (0-15)"))?;
            faults.status = Some(status);
        }
    }
    Ok(())
}

/// Executes one control line; returns false on `quit`.
fn control_line(sim: &Mutex<SimPiper>, line: &str) -> Result<bool> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let mut s = sim.lock().unwrap_or_else(PoisonError::into_inner);
    let mut faults = s.faults();
    match words.as_slice() {
        [] => {}
        ["quit"] => return Ok(false),
        ["clear"] => faults = SimFaults::default(),
        ["state"] => println!("{}", serde_json::to_string(&s.state())?),
        ["status", "normal"] => faults.status = None,
        ["status", code] => apply_fault(&mut faults, &format!("status={code}"), true)?,
        [what, "on"] => apply_fault(&mut faults, what, true)?,
        [what, "off"] => apply_fault(&mut faults, what, false)?,
        _ => bail!("unknown control line {line:?}"),
    }
    s.set_faults(faults);
    eprintln!("cofree-simpiper: {line:?} -> faults {faults:?}");
    Ok(true)
}

/// Reads control lines until `quit` or EOF; a FIFO is reopened after each writer leaves.
fn control_loop(sim: &Mutex<SimPiper>, path: Option<PathBuf>, stop: &AtomicBool) {
    loop {
        let (reader, reopen): (Box<dyn Read>, bool) = match &path {
            None => (Box::new(std::io::stdin()), false),
            Some(p) => match File::open(p) {
                Ok(f) => {
                    let fifo = f.metadata().is_ok_and(|m| m.file_type().is_fifo());
                    (Box::new(f), fifo)
                }
                Err(e) => {
                    eprintln!("cofree-simpiper: cannot open control {}: {e}", p.display());
                    return;
                }
            },
        };
        for line in BufReader::new(reader).lines() {
            let Ok(line) = line else { break };
            match control_line(sim, line.trim()) {
                Ok(true) => {}
                Ok(false) => {
                    stop.store(true, Ordering::Relaxed);
                    return;
                }
                Err(e) => eprintln!("cofree-simpiper: {e:#}"),
            }
        }
        if !reopen || stop.load(Ordering::Relaxed) {
            return;
        }
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut faults = SimFaults::default();
    for spec in &args.fault {
        apply_fault(&mut faults, spec, true)?;
    }
    if args.create_vcan {
        create_vcan(&args.iface).map_err(anyhow::Error::msg)?;
    }
    probe_af_can().map_err(anyhow::Error::msg)?;
    let mut transport = SocketCanTransport::open(&args.iface)?;

    let config = SimConfig {
        tau_s: args.tau,
        enable_delay_s: args.enable_delay,
        ..SimConfig::default()
    };
    let mut sim = SimPiper::new(config)?;
    sim.set_faults(faults);
    let sim = Arc::new(Mutex::new(sim));
    let stop = Arc::new(AtomicBool::new(false));

    {
        let (sim, stop, path) = (Arc::clone(&sim), Arc::clone(&stop), args.control.clone());
        std::thread::Builder::new()
            .name("control".into())
            .spawn(move || control_loop(&sim, path, &stop))
            .context("cannot start the control thread")?;
    }
    if args.duration > 0.0 {
        let stop = Arc::clone(&stop);
        let duration = Duration::try_from_secs_f64(args.duration)
            .with_context(|| format!("--duration {}", args.duration))?;
        std::thread::Builder::new()
            .name("timer".into())
            .spawn(move || {
                std::thread::sleep(duration);
                stop.store(true, Ordering::Relaxed);
            })
            .context("cannot start the timer thread")?;
    }

    eprintln!(
        "cofree-simpiper: simulating a PiPER on {} (tau {} s, faults {faults:?})",
        args.iface, args.tau
    );
    let stats = run_realtime(
        &mut transport,
        &sim,
        &stop,
        Duration::from_millis(args.period_ms.max(1)),
    )?;
    eprintln!(
        "cofree-simpiper: stopped: {}",
        serde_json::to_string(&stats)?
    );
    Ok(())
}
