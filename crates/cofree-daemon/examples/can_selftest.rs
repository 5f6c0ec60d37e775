//! End-to-end self-test of the SocketCAN backend and the PiPER driver against a PiPER (the
//! `cofree-simpiper` process on vcan in the QEMU test, see `tests/qemu/README.md`).
//!
//! ```text
//! can_selftest --iface vcan0 [--sim-control /simctl]
//! ```
//!
//! Checks: AF_CAN present, interface opens, driver start (feedback, limit and collision-level
//! readback, enable, mode), feedback rate, a joint motion followed within tolerance, the
//! gripper, and (with `--sim-control`, the simulator's control FIFO) loss of feedback within
//! 100 ms, recovery, and the collision flag. Prints one JSON object; exits 1 if a check fails.
//!
//! **Moves the arm.** Meant for the simulator; on a real arm every joint moves by up to
//! 0.3 rad.

fn main() {
    match selftest::run() {
        Ok(true) => {}
        Ok(false) => std::process::exit(1),
        Err(e) => {
            eprintln!("can_selftest: {e:#}");
            std::process::exit(2);
        }
    }
}

mod selftest {
    use std::fs::OpenOptions;
    use std::io::Write;
    use std::path::PathBuf;
    use std::time::{Duration, Instant};

    use anyhow::{Context, Result};
    use clap::Parser;
    use serde_json::{Value, json};

    use cofree_daemon::piper::{
        DriverConfig, LinkState, PiperDriver, SocketCanTransport, limits::DEFAULT_JOINT_LIMITS,
        probe_af_can,
    };

    /// PiPER CAN self-test (moves the arm).
    #[derive(Debug, Parser)]
    struct Args {
        /// CAN interface.
        #[arg(long, default_value = "vcan0")]
        iface: String,
        /// The simulator's control FIFO (enables the silence and collision checks).
        #[arg(long)]
        sim_control: Option<PathBuf>,
    }

    struct Report {
        checks: Vec<Value>,
        ok: bool,
    }

    impl Report {
        fn check(&mut self, name: &str, ok: bool, detail: Value) {
            eprintln!(
                "can_selftest: {} {name}: {detail}",
                if ok { "PASS" } else { "FAIL" }
            );
            self.ok &= ok;
            self.checks
                .push(json!({"name": name, "ok": ok, "detail": detail}));
        }
    }

    type Driver = PiperDriver<SocketCanTransport>;

    /// Polls every 5 ms until `done` or `timeout`; returns the time it took.
    fn poll_until(
        driver: &mut Driver,
        timeout: Duration,
        mut done: impl FnMut(&Driver, Instant) -> bool,
    ) -> Result<Option<Duration>> {
        let start = Instant::now();
        loop {
            let now = Instant::now();
            driver.poll(now)?;
            if done(driver, now) {
                return Ok(Some(now - start));
            }
            if now - start > timeout {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn max_error(a: &[f64; 6], b: &[f64; 6]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    }

    pub fn run() -> Result<bool> {
        let args = Args::parse();
        let wall = Instant::now();
        let mut r = Report {
            checks: Vec::new(),
            ok: true,
        };

        let probe = probe_af_can();
        r.check("af_can", probe.is_ok(), json!(probe.err()));
        let transport = SocketCanTransport::open(&args.iface)
            .with_context(|| format!("opening {}", args.iface))?;
        r.check("open", true, json!(args.iface));

        let config = DriverConfig {
            startup_feedback_timeout_s: 5.0,
            ..DriverConfig::default()
        };
        let mut driver = PiperDriver::new(transport, config)?;
        let started = driver.start();
        let start_ok = started.is_ok();
        r.check(
            "start",
            start_ok,
            match &started {
                Ok(rep) => serde_json::to_value(rep)?,
                Err(e) => json!(e.to_string()),
            },
        );
        if let Ok(rep) = &started {
            let limits_ok = rep
                .readback
                .joint_limits
                .iter()
                .zip(&DEFAULT_JOINT_LIMITS)
                .all(|(a, b)| {
                    (a.min_rad - b.min_rad).abs() < 2e-3 && (a.max_rad - b.max_rad).abs() < 2e-3
                });
            r.check(
                "limits_readback",
                limits_ok,
                json!(rep.readback.joint_limits.len()),
            );
        }
        if !start_ok {
            return finish(r, wall);
        }

        // Feedback rate over 1 s (3040 frames/s expected, piper.md section 1).
        let frames0 = driver.feedback().frames;
        let q0 = driver.feedback().joint_pos_rad;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(1) {
            driver.send_joint_targets(&q0)?;
            driver.poll(Instant::now())?;
            std::thread::sleep(Duration::from_millis(5));
        }
        let fps = (driver.feedback().frames - frames0) as f64 / t0.elapsed().as_secs_f64();
        r.check(
            "feedback_rate",
            (2500.0..3600.0).contains(&fps),
            json!({"frames_per_s": fps}),
        );

        // A joint motion inside the limits, streamed at 200 Hz.
        let step = [0.3, 0.3, -0.3, 0.2, 0.2, 0.3];
        let goal: [f64; 6] =
            std::array::from_fn(|i| DEFAULT_JOINT_LIMITS[i].clamp(q0[i] + step[i]));
        let t0 = Instant::now();
        let mut settle = None;
        let mut min_err = f64::INFINITY;
        while t0.elapsed() < Duration::from_millis(1500) {
            driver.send_joint_targets(&goal)?;
            driver.poll(Instant::now())?;
            let err = max_error(&driver.feedback().joint_pos_rad, &goal);
            min_err = min_err.min(err);
            if settle.is_none() && err < 0.01 {
                settle = Some(t0.elapsed().as_secs_f64());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let final_err = max_error(&driver.feedback().joint_pos_rad, &goal);
        r.check(
            "joint_motion",
            final_err < 0.005 && settle.is_some_and(|s| s < 1.0),
            json!({"goal_rad": goal, "final_max_error_rad": final_err, "settle_s": settle}),
        );

        driver.send_gripper(0.04)?;
        let took = poll_until(&mut driver, Duration::from_secs(2), |d, _| {
            d.feedback()
                .gripper_opening_m()
                .is_some_and(|g| (g - 0.04).abs() < 1e-3)
        })?;
        r.check(
            "gripper",
            took.is_some(),
            json!({"took_s": took.map(|d| d.as_secs_f64())}),
        );

        if let Some(path) = &args.sim_control {
            let mut ctl = OpenOptions::new()
                .write(true)
                .open(path)
                .with_context(|| format!("opening sim control {}", path.display()))?;
            // Drain, then cut the feedback and time the detection.
            driver.poll(Instant::now())?;
            writeln!(ctl, "silent on")?;
            ctl.flush()?;
            let lost = poll_until(&mut driver, Duration::from_secs(1), |d, now| {
                matches!(d.link_state(now), LinkState::FeedbackLost { .. })
            })?;
            r.check(
                "silence_detected",
                lost.is_some_and(|d| d < Duration::from_millis(100)),
                json!({"detected_after_s": lost.map(|d| d.as_secs_f64())}),
            );
            writeln!(ctl, "silent off")?;
            ctl.flush()?;
            let back = poll_until(&mut driver, Duration::from_secs(1), |d, now| {
                matches!(d.link_state(now), LinkState::Ok { .. })
            })?;
            r.check(
                "feedback_recovers",
                back.is_some(),
                json!({"took_s": back.map(|d| d.as_secs_f64())}),
            );

            writeln!(ctl, "collision on")?;
            ctl.flush()?;
            let hit = poll_until(&mut driver, Duration::from_secs(1), |d, _| {
                d.feedback().collision()
            })?;
            r.check(
                "collision_flag",
                hit.is_some(),
                json!({"took_s": hit.map(|d| d.as_secs_f64())}),
            );
            writeln!(ctl, "clear")?;
            ctl.flush()?;
        }
        finish(r, wall)
    }

    fn finish(r: Report, wall: Instant) -> Result<bool> {
        println!(
            "{}",
            json!({"ok": r.ok, "wall_s": wall.elapsed().as_secs_f64(), "checks": r.checks})
        );
        Ok(r.ok)
    }
}
