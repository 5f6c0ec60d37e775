//! The daemon's clocks, in one place.
//!
//! - [`monotonic_s`]: CLOCK_MONOTONIC in seconds, the clock of every time the control
//!   loop handles (the step inputs' `t`, deadlines, chunk stamps: the publisher stamps its
//!   chunks with the same clock on the same host, Python's `time.monotonic()`).
//! - [`wall_ns`]: the wall clock, ns since the Unix epoch: MCAP log and publish times
//!   (what Foxglove shows) and file names. Never used for control.
//! - [`instant_at`]: the [`Instant`] of a monotonic time, for the PiPER driver's link
//!   bookkeeping (std's `Instant` is CLOCK_MONOTONIC on Linux), so an arm judges feedback age
//!   at the cycle's time, not at whenever it happens to be polled.
#![allow(unsafe_code)]

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// CLOCK_MONOTONIC in seconds (NaN if the clock cannot be read, which Linux never does).
pub fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_s` (an absolute deadline: no drift
/// accumulates over cycles). Returns at once when the deadline has passed.
pub fn sleep_until(deadline_s: f64) {
    let secs = deadline_s.floor();
    let ts = libc::timespec {
        tv_sec: secs as libc::time_t,
        tv_nsec: ((deadline_s - secs) * 1e9).clamp(0.0, 999_999_999.0) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until `spin_s` before `deadline_s`, then polls the clock until the deadline: the
/// return comes within microseconds of the deadline, whatever the kernel's wake-up latency
/// (up to `spin_s` of it is absorbed), for `spin_s` of busy CPU time. `spin_s <= 0` is
/// [`sleep_until`]. Returns at once when the deadline has passed.
pub fn sleep_until_spinning(deadline_s: f64, spin_s: f64) {
    if spin_s > 0.0 {
        sleep_until(deadline_s - spin_s);
        while monotonic_s() < deadline_s {
            std::hint::spin_loop();
        }
    } else {
        sleep_until(deadline_s);
    }
}

/// Time left until `deadline_s` (zero when passed).
pub fn until(deadline_s: f64) -> Duration {
    Duration::from_secs_f64((deadline_s - monotonic_s()).max(0.0))
}

/// The [`Instant`] at monotonic time `t_s` (s): now's `Instant` moved by `t_s` minus now's
/// [`monotonic_s`]. A time the clock cannot express (before the boot, or not finite) is now.
pub fn instant_at(t_s: f64) -> Instant {
    let (i, m) = (Instant::now(), monotonic_s());
    let d = t_s - m;
    if !d.is_finite() {
        return i;
    }
    let by = Duration::from_secs_f64(d.abs());
    if d >= 0.0 {
        i.checked_add(by).unwrap_or(i)
    } else {
        i.checked_sub(by).unwrap_or(i)
    }
}

/// Now since the Unix epoch (zero if the clock is before 1970).
pub fn since_epoch() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
}

/// Now in ns since the Unix epoch: MCAP log time.
pub fn wall_ns() -> u64 {
    u64::try_from(since_epoch().as_nanos()).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let t0 = monotonic_s();
        sleep_until(t0 + 0.01);
        let t1 = monotonic_s();
        assert!(t1 >= t0 + 0.01 && t1 < t0 + 0.5, "{t0} {t1}");
        sleep_until(t0); // in the past: returns at once
        assert!(monotonic_s() - t1 < 0.05);
    }

    #[test]
    fn a_spinning_sleep_never_returns_before_its_deadline() {
        for spin in [0.0, 0.002, 0.02] {
            let t0 = monotonic_s();
            sleep_until_spinning(t0 + 0.01, spin);
            let t1 = monotonic_s();
            assert!(t1 >= t0 + 0.01 && t1 < t0 + 0.5, "{spin}: {t0} {t1}");
        }
        let t = monotonic_s();
        sleep_until_spinning(t - 1.0, 0.002); // in the past: returns at once
        assert!(monotonic_s() - t < 0.05);
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_s();
        let b = monotonic_s();
        assert!(a.is_finite() && b >= a);
    }

    #[test]
    fn instants_follow_the_monotonic_clock() {
        let t = monotonic_s();
        let earlier = instant_at(t - 0.25);
        let later = instant_at(t + 0.25);
        let gap = later.duration_since(earlier).as_secs_f64();
        assert!((gap - 0.5).abs() < 1e-3, "{gap}");
        // an Instant taken now lies between them
        let now = Instant::now();
        assert!(earlier < now && now < later);
        // a time the clock cannot express is now
        let nan = instant_at(f64::NAN);
        assert!(nan.duration_since(now).as_secs_f64() < 0.1);
    }

    #[test]
    fn wall_time_is_after_2020() {
        assert!(wall_ns() > 1_577_836_800_000_000_000);
    }
}
