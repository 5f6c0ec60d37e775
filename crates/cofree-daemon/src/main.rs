//! `cofreed`: the CoFree safety daemon between a VLA policy (iceoryx2) and two PiPER arms
//! (CAN), deciding every control cycle with the deterministic control step and logging
//! every decision to MCAP.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use cofree_daemon::config::{Backend, DaemonConfig};
use cofree_daemon::control::{ControlLoop, LoopConfig, LoopStats, visual_scene};
use cofree_daemon::logging::{LiveTee, LiveView, LogReader, LogSetup, McapLogger, summary};
use cofree_daemon::records::{EventRecord, topics};
use cofree_daemon::{rt, service};

#[derive(Parser)]
#[command(
    name = "cofreed",
    version,
    about = "CoFree safety daemon: gates VLA action chunks for two PiPER arms"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the daemon.
    Run {
        /// The configuration file (TOML; every key is documented in the README).
        #[arg(long, short)]
        config: PathBuf,
        /// Write the run's timing statistics (latency, period error, RSS) as JSON here.
        #[arg(long)]
        stats_json: Option<PathBuf>,
    },
    /// Check a configuration file (and load its model) without starting anything.
    CheckConfig {
        /// The configuration file.
        config: PathBuf,
    },
    /// Re-run the control step on a log's inputs and report every decision that differs.
    Replay {
        /// A log file or a directory of rotated files.
        log: PathBuf,
        /// Rebuild the pipeline from this config instead of the one stored in the log.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print the default configuration (every key with its default value) as TOML.
    DefaultConfig,
    /// Summarize a log: cycles, blocks and their reasons, minimum clearance, latencies.
    Inspect {
        /// A log file or a directory of rotated files.
        log: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    // iceoryx2 warns on stderr that it runs without a config file (its defaults are ours)
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Run { config, stats_json } => run(&config, stats_json.as_deref()),
        Cmd::CheckConfig { config } => check_config(&config),
        Cmd::Replay { log, config, json } => replay(&log, config.as_deref(), json),
        Cmd::Inspect { log, json } => inspect(&log, json),
        Cmd::DefaultConfig => default_config(),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("cofreed: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn default_config() -> Result<std::process::ExitCode> {
    print!(
        "{}",
        cofree_daemon::config::commented_defaults().map_err(anyhow::Error::msg)?
    );
    Ok(std::process::ExitCode::SUCCESS)
}

fn check_config(path: &Path) -> Result<std::process::ExitCode> {
    let cfg = DaemonConfig::load(path)?;
    let (_, info) = service::build_pipeline(&cfg).context("building the control step")?;
    cfg.check_log_dir(path)?;
    let meshes = service::visual_meshes(&cfg).context("reading the robot's visual meshes")?;
    println!(
        "{}: ok (estimator {}, tau_up {}, tau_down {}, arms {:?}/{:?}, log dir {} writable, {} visual meshes)",
        path.display(),
        info.estimator,
        info.tau_up,
        info.tau_down,
        cfg.arms.left.backend,
        cfg.arms.right.backend,
        cfg.log.dir.display(),
        meshes.len()
    );
    Ok(std::process::ExitCode::SUCCESS)
}

fn replay(log: &Path, config: Option<&Path>, json: bool) -> Result<std::process::ExitCode> {
    let rep = service::replay(log, config)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rep)?);
    } else {
        println!(
            "replayed {} cycles: {} differing decisions, {} unmatched records{}",
            rep.cycles,
            rep.differences.len(),
            rep.unmatched,
            if rep.truncated {
                " (last file not finalized)"
            } else {
                ""
            }
        );
        for d in rep.differences.iter().take(20) {
            println!("  cycle {}: {} differs", d.cycle, d.what);
        }
        for (what, l) in [
            ("step time, replayed (isolated)", &rep.step_time),
            ("step time, logged (in the daemon)", &rep.logged_step_time),
        ] {
            if let Some(l) = l {
                println!(
                    "  {what}: p50 {:.3} ms, p99 {:.3} ms, p99.9 {:.3} ms, max {:.3} ms ({} cycles)",
                    l.p50_ms, l.p99_ms, l.p999_ms, l.max_ms, l.n
                );
            }
        }
    }
    Ok(if rep.differences.is_empty() && rep.unmatched == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(1)
    })
}

fn inspect(log: &Path, json: bool) -> Result<std::process::ExitCode> {
    let reader = LogReader::open(log)?;
    let s = summary(&reader)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!("{s}");
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// The loop's latency percentiles as the `cofree.latency` metadata record of the log:
/// `<measure>.<statistic>` (the fields of `LatencySummary`), plus the cycle counts.
fn latency_metadata(st: &LoopStats) -> std::collections::BTreeMap<String, String> {
    let mut m = std::collections::BTreeMap::new();
    m.insert("cycles".to_string(), st.cycles.to_string());
    m.insert("overruns".to_string(), st.overruns.to_string());
    for (name, l) in st.latencies() {
        if let Ok(serde_json::Value::Object(fields)) = serde_json::to_value(l.summary()) {
            for (k, v) in fields {
                m.insert(format!("{name}.{k}"), v.to_string());
            }
        }
    }
    m
}

fn stats_json(st: &LoopStats, rss_peak: u64) -> serde_json::Value {
    let mut js = serde_json::json!({
        "cycles": st.cycles,
        "chunk_triggered_cycles": st.chunk_triggered,
        "overruns": st.overruns,
        "command_errors": st.command_errors,
        "rss_peak_mb": rss_peak as f64 / 1048576.0,
        "objects": serde_json::to_value(st.objects).unwrap_or_default(),
    });
    for (name, l) in st.latencies() {
        // percentiles in ms, null without samples
        js[name] = serde_json::to_value(l.summary()).unwrap_or_default();
    }
    js
}

fn run(path: &Path, stats_path: Option<&Path>) -> Result<std::process::ExitCode> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let cfg = DaemonConfig::load(path)?;
    let uses_can = [cfg.arms.left.backend, cfg.arms.right.backend].contains(&Backend::Socketcan);
    if uses_can && let Err(why) = cofree_daemon::piper::socketcan_backend::probe_af_can() {
        bail!("{why}");
    }
    // before any other thread exists: they all inherit the mask that leaves the control CPU free
    let reserved = cfg.control.cpu.map(rt::reserve_control_cpu);
    let (pipeline, info) = service::build_pipeline(&cfg).context("building the control step")?;
    tracing::info!(estimator = %info.estimator, tau_up = info.tau_up, tau_down = info.tau_down, "control step ready");

    let mut setup = LogSetup::cofree()
        .with_metadata("cofree", service::log_metadata(&text, path, &info))
        .with_attachment(
            "cofreed.toml",
            "application/toml",
            text.clone().into_bytes(),
        );
    // the robot in use (URDF + SRDF), for viewers and for replaying the log elsewhere
    for f in service::robot_description(&cfg).context("attaching the robot model")? {
        setup = setup.with_attachment(&f.name, f.media_type, f.data);
    }
    // the arms' visual meshes, once at the start of every file (robot.mesh_dir)
    let meshes = service::visual_meshes(&cfg).context("reading the robot's visual meshes")?;
    if !meshes.is_empty() && cfg.log.scene_hz > 0.0 {
        let mut buf = Vec::new();
        foxglove::Encode::encode(&visual_scene(&meshes), &mut buf)
            .map_err(|e| anyhow::anyhow!("encoding the visual meshes: {e}"))?;
        setup = setup.with_file_start_message(topics::SCENE, buf);
    }
    // the live view (off by default): a viewer that cannot start is reported, not fatal
    let mut live_note: Option<(&str, String)> = None;
    if cfg.log.live.enabled {
        match LiveView::start(&cfg.log.live, &setup.topics) {
            Ok(v) => {
                live_note = Some((
                    "info",
                    format!(
                        "live view on ws://{}:{} (Foxglove: Open connection)",
                        cfg.log.live.host,
                        v.port()
                    ),
                ));
                setup.live = Some(LiveTee(Arc::new(v)));
            }
            Err(e) => {
                tracing::warn!("{e}: running without it");
                live_note = Some(("warn", format!("{e}: running without it")));
            }
        }
    }
    let log = Arc::new(McapLogger::open(&cfg.log, setup).context("opening the MCAP log")?);
    let event = |level: &str, kind: &str, message: String| {
        let rec = EventRecord {
            cycle: 0,
            level: level.into(),
            kind: kind.into(),
            message,
        };
        let _ = log.log(topics::EVENT, cofree_daemon::control::wall_ns(), &rec);
    };
    event(
        "info",
        "start",
        format!(
            "cofreed {} starting with {}",
            env!("CARGO_PKG_VERSION"),
            path.display()
        ),
    );

    if let Some((level, message)) = live_note {
        event(level, "live_view", message);
    }

    // IPC first: a service that cannot be opened (e.g. squatted with another payload type)
    // refuses the start before any motor is enabled
    let started = match service::start(&cfg, &info, &log) {
        Ok(s) => s,
        Err(e) => {
            let _ = log.close();
            return Err(e).context("starting");
        }
    };
    let service::Started {
        ipc:
            service::IpcPorts {
                chunks,
                status,
                objects,
            },
        arms,
    } = started;

    let stop = Arc::new(AtomicBool::new(false));
    let lc = LoopConfig {
        period: cfg.period(),
        shadow: cfg.control.shadow,
        chunk_trigger: cfg.control.chunk_trigger,
        min_trigger_gap_s: cfg.trigger_gap(),
        spin_s: cfg.control.spin_s,
        max_cycles: cfg.control.max_cycles,
        max_duration_s: cfg.control.max_duration_s,
        scene_period_s: cfg.log.scene_period_s(),
    };
    match &reserved {
        Some(Ok(others)) => event(
            "info",
            "realtime",
            format!(
                "control thread on CPU {}, the other threads on {others:?}",
                cfg.control.cpu.unwrap_or_default()
            ),
        ),
        Some(Err(why)) => {
            tracing::warn!("{why}");
            event("warn", "realtime", why.clone());
        }
        None => {}
    }
    let (realtime, priority, cpu) = (cfg.control.realtime, cfg.control.priority, cfg.control.cpu);
    let loop_ = ControlLoop::new(
        lc,
        pipeline,
        arms,
        chunks,
        status,
        log.clone(),
        stop.clone(),
    )?
    .with_objects(objects);
    let log_rt = log.clone();
    let control = std::thread::Builder::new()
        .name("cofree-control".into())
        .spawn(move || {
            if !realtime
                && let Some(c) = cpu
                && let Err(e) = rt::pin_to(&[c])
            {
                tracing::warn!("pinning the control thread to CPU {c} failed: {e}");
            }
            if realtime {
                let st = rt::make_realtime(priority, true, cpu);
                for w in &st.warnings {
                    tracing::warn!("{w}");
                    let rec = EventRecord {
                        cycle: 0,
                        level: "warn".into(),
                        kind: "realtime".into(),
                        message: w.clone(),
                    };
                    let _ = log_rt.log(topics::EVENT, cofree_daemon::control::wall_ns(), &rec);
                }
            }
            loop_.run()
        })
        .context("starting the control thread")?;
    rt::notify::ready(&format!(
        "controlling at {} Hz, estimator {}",
        cfg.control.rate_hz, info.estimator
    ));
    tracing::info!(
        "ready: chunks on `{}`, status on `{}`, log in {}",
        cfg.ipc.chunk_service,
        cfg.ipc.status_service,
        cfg.log.dir.display()
    );

    // signals and housekeeping on a small tokio runtime
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mut rss_peak = rt::rss_bytes().unwrap_or(0);
    let reason = runtime.block_on(async {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = signal(SignalKind::terminate())?;
        let mut int = signal(SignalKind::interrupt())?;
        let mut tick = tokio::time::interval(std::time::Duration::from_millis(500));
        loop {
            tokio::select! {
                _ = term.recv() => break anyhow::Ok("SIGTERM"),
                _ = int.recv() => break anyhow::Ok("SIGINT"),
                _ = tick.tick() => {
                    rss_peak = rss_peak.max(rt::rss_bytes().unwrap_or(0));
                    if control.is_finished() {
                        break anyhow::Ok("control loop ended");
                    }
                }
            }
        }
    })?;
    tracing::info!("stopping ({reason})");
    rt::notify::stopping();
    stop.store(true, Ordering::Relaxed);
    let stats = match control.join() {
        Ok(s) => s,
        Err(_) => bail!("the control thread panicked"),
    };
    rss_peak = rss_peak.max(rt::rss_bytes().unwrap_or(0));
    let js = stats_json(&stats, rss_peak);
    event("info", "shutdown", format!("stopping ({reason}); {}", js));
    let report = log
        .close_with(vec![(
            cofree_daemon::logging::LATENCY_METADATA.to_string(),
            latency_metadata(&stats),
        )])
        .context("finalizing the MCAP log")?;
    tracing::info!("log finalized: {:?}", report);
    if let Some(p) = stats_path {
        std::fs::write(p, serde_json::to_string_pretty(&js)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(std::process::ExitCode::SUCCESS)
}
