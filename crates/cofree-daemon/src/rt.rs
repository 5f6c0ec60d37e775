//! Real-time plumbing of the control thread: readiness waits, SCHED_FIFO and mlockall (when
//! permitted), and the systemd notification protocol. The clocks and deadline sleeps are in
//! [`crate::clock`].
//!
//! The libc calls are the only `unsafe` in the daemon; each is a plain syscall wrapper with
//! no pointer that outlives the call.
#![allow(unsafe_code)]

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
    fn rss_is_reported() {
        assert!(rss_bytes().is_some_and(|b| b > 1 << 20));
    }
}
