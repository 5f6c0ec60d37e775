//! Real-time plumbing of the control thread: the monotonic clock, absolute-deadline sleeps,
//! SCHED_FIFO and mlockall (when permitted), and the systemd notification protocol.
//!
//! The libc calls are the only `unsafe` in the daemon; each is a plain syscall wrapper with
//! no pointer that outlives the call.
#![allow(unsafe_code)]

use std::time::Duration;

/// CLOCK_MONOTONIC in seconds: the clock of every timestamp the daemon handles (chunks
/// carry the publisher's CLOCK_MONOTONIC, the same clock on the same host).
pub fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the duration of the call.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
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

/// Time left until `deadline_s` (zero when passed).
pub fn until(deadline_s: f64) -> Duration {
    Duration::from_secs_f64((deadline_s - monotonic_s()).max(0.0))
}

/// Waits until `fd` is readable or `timeout_s` passed (`ppoll`, ns resolution). Returns
/// whether it became readable.
pub fn wait_readable(fd: i32, timeout_s: f64) -> bool {
    let t = timeout_s.max(0.0);
    let secs = t.floor();
    let ts = libc::timespec {
        tv_sec: secs as libc::time_t,
        tv_nsec: ((t - secs) * 1e9) as libc::c_long,
    };
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: `pfd` and `ts` are valid for the call; one descriptor; no signal mask.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    rc > 0 && pfd.revents & libc::POLLIN != 0
}

/// What [`make_realtime`] achieved.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RealtimeStatus {
    /// SCHED_FIFO at the requested priority.
    pub fifo: bool,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub locked: bool,
    /// Why a part was not possible (for the warning).
    pub warnings: Vec<String>,
}

/// Puts the calling thread on SCHED_FIFO at `priority` and locks the process's memory.
/// Both need privileges (CAP_SYS_NICE / CAP_IPC_LOCK or rlimits): without them the status
/// says why and the caller warns; the loop still runs.
pub fn make_realtime(priority: i32, lock_memory: bool) -> RealtimeStatus {
    let mut st = RealtimeStatus::default();
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is valid for the call; 0 = the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        st.fifo = true;
    } else {
        st.warnings.push(format!(
            "SCHED_FIFO priority {priority} not permitted ({}): the control loop runs with normal scheduling",
            std::io::Error::last_os_error()
        ));
    }
    if lock_memory {
        // SAFETY: plain syscall without pointers.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            st.locked = true;
        } else {
            st.warnings.push(format!(
                "mlockall not permitted ({}): pages may be swapped out",
                std::io::Error::last_os_error()
            ));
        }
    }
    st
}

/// Resident set size of this process (bytes), from /proc/self/statm.
pub fn rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no pointer arguments.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * page.max(4096) as u64)
}

/// systemd notifications (`Type=notify`); no-ops when not started by systemd.
pub mod notify {
    use sd_notify::NotifyState;

    /// READY=1 with a status line.
    pub fn ready(status: &str) {
        let _ = sd_notify::notify(false, &[NotifyState::Ready, NotifyState::Status(status)]);
    }

    /// WATCHDOG=1 (the control loop calls it every cycle it completes).
    pub fn watchdog() {
        let _ = sd_notify::notify(false, &[NotifyState::Watchdog]);
    }

    /// STOPPING=1.
    pub fn stopping() {
        let _ = sd_notify::notify(false, &[NotifyState::Stopping]);
    }

    /// The watchdog period systemd asked for (`WATCHDOG_USEC`), if any.
    pub fn watchdog_period() -> Option<std::time::Duration> {
        let mut usec = 0u64;
        sd_notify::watchdog_enabled(false, &mut usec)
            .then(|| std::time::Duration::from_micros(usec))
    }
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
    fn rss_is_reported() {
        assert!(rss_bytes().is_some_and(|b| b > 1 << 20));
    }
}
