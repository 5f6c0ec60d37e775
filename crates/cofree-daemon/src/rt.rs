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
    /// The CPU the control thread is pinned to (None: not pinned).
    pub cpu: Option<usize>,
    /// Why a part was not possible (for the warning).
    pub warnings: Vec<String>,
}

/// Pins the calling thread to `cpu` (when given), puts it on SCHED_FIFO at `priority` and
/// locks the process's memory. The last two need privileges (CAP_SYS_NICE / CAP_IPC_LOCK or
/// rlimits): without them, or without the pin, the status says why and the caller warns; the
/// loop still runs.
pub fn make_realtime(priority: i32, lock_memory: bool, cpu: Option<usize>) -> RealtimeStatus {
    let mut st = RealtimeStatus::default();
    match cpu {
        Some(c) => match pin_to(&[c]) {
            Ok(()) => st.cpu = Some(c),
            Err(e) => st.warnings.push(format!(
                "pinning the control thread to CPU {c} failed ({e}): it shares the CPUs with the other threads"
            )),
        },
        None => st.warnings.push(
            "control.cpu not set: the control thread shares the CPUs with the logger and IPC threads"
                .into(),
        ),
    }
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

/// CPUs this process may run on (its affinity mask at the time of the call), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: `set` is a plain bit set filled by the call; 0 = the calling thread.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: the size passed is the size of `set`.
    let rc =
        unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Vec::new();
    }
    // SAFETY: CPU_ISSET reads the bit set only.
    (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// Pins the calling thread (and the threads it starts afterwards) to `cpus`.
pub fn pin_to(cpus: &[usize]) -> Result<(), String> {
    if cpus.is_empty() {
        return Err("no CPU to pin to".into());
    }
    // SAFETY: `set` is a plain bit set, written by CPU_SET within its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Err(format!("CPU {c} is beyond the affinity mask"));
        }
        // SAFETY: c < CPU_SETSIZE (checked above).
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    // SAFETY: the size passed is the size of `set`; 0 = the calling thread.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Keeps the daemon's other threads (the MCAP writer, ONNX Runtime's pool, iceoryx2,
/// tokio) off the control core: pins the calling thread, and so every thread it starts
/// from now on, to the allowed CPUs other than `control_cpu`. Call it first thing, before
/// those threads exist; the control thread then pins itself with [`make_realtime`].
/// Returns the CPUs the rest runs on, or why it could not pin them.
pub fn reserve_control_cpu(control_cpu: usize) -> Result<Vec<usize>, String> {
    let allowed = allowed_cpus();
    if !allowed.contains(&control_cpu) {
        return Err(format!(
            "control.cpu = {control_cpu} is not among the CPUs this process may use ({allowed:?})"
        ));
    }
    let others: Vec<usize> = allowed.into_iter().filter(|&c| c != control_cpu).collect();
    if others.is_empty() {
        return Err(format!(
            "CPU {control_cpu} is the only CPU this process may use: the other threads share it"
        ));
    }
    pin_to(&others)?;
    Ok(others)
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

    /// WATCHDOG=1 (the control loop sends it four times per `WATCHDOG_USEC`, after a
    /// completed cycle; never without a watchdog).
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

    #[test]
    fn the_control_cpu_is_kept_for_the_control_thread() {
        let allowed = allowed_cpus();
        assert!(!allowed.is_empty());
        let control = allowed[0];
        // in fresh threads, so the test runner's threads keep their mask
        let (others, inherited, pinned) = std::thread::spawn(move || {
            let others = reserve_control_cpu(control);
            let inherited = std::thread::spawn(allowed_cpus).join().unwrap();
            let pinned = std::thread::spawn(move || {
                let st = make_realtime(1, false, Some(control));
                (st.cpu, allowed_cpus())
            })
            .join()
            .unwrap();
            (others, inherited, pinned)
        })
        .join()
        .unwrap();
        assert_eq!(pinned, (Some(control), vec![control]));
        if allowed.len() > 1 {
            let others = others.unwrap();
            assert!(!others.contains(&control));
            assert_eq!(inherited, others, "threads started later inherit the mask");
        } else {
            assert!(others.unwrap_err().contains("only CPU"));
        }
        let bad = std::thread::spawn(|| reserve_control_cpu(libc::CPU_SETSIZE as usize + 1))
            .join()
            .unwrap();
        assert!(bad.unwrap_err().contains("not among the CPUs"));
    }
}
