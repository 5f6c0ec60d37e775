//! The simulated arm on the real clock: an in-process CAN link ([`SimTransport`]), a
//! 1 kHz thread ([`SimBus`]) and [`run_realtime`] over any transport.

use super::*;

/// One end of an in-process CAN link: frames sent here arrive at the other end.
#[derive(Debug)]
pub struct SimTransport {
    tx: Sender<CanFrame>,
    rx: Receiver<CanFrame>,
    name: String,
}

impl SimTransport {
    /// Two connected ends, each buffering up to `capacity` frames for its receiver (a full
    /// buffer makes `send` return [`TransportError::TxQueueFull`]).
    pub fn pair(name: &str, capacity: usize) -> (Self, Self) {
        let (a_tx, b_rx) = bounded(capacity);
        let (b_tx, a_rx) = bounded(capacity);
        (
            Self {
                tx: a_tx,
                rx: a_rx,
                name: name.to_owned(),
            },
            Self {
                tx: b_tx,
                rx: b_rx,
                name: format!("{name} (arm side)"),
            },
        )
    }
}

impl CanTransport for SimTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.tx.try_send(*frame).map_err(|e| match e {
            TrySendError::Full(_) => TransportError::TxQueueFull {
                iface: self.name.clone(),
            },
            TrySendError::Disconnected(_) => TransportError::Closed {
                what: self.name.clone(),
            },
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let got = if timeout.is_zero() {
            self.rx.try_recv().map_err(|e| e.is_disconnected())
        } else {
            self.rx
                .recv_timeout(timeout)
                .map_err(|e| matches!(e, RecvTimeoutError::Disconnected))
        };
        match got {
            Ok(frame) => Ok(Some(frame)),
            Err(false) => Ok(None),
            Err(true) => Err(TransportError::Closed {
                what: self.name.clone(),
            }),
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

fn lock(sim: &Mutex<SimPiper>) -> MutexGuard<'_, SimPiper> {
    // A panic while holding the lock leaves a consistent SimPiper (no invariants span calls).
    sim.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Counters of a [`run_realtime`] loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SimRunStats {
    /// Host frames received.
    pub frames_in: u64,
    /// Feedback frames sent.
    pub frames_out: u64,
    /// Feedback frames dropped because the transport's queue was full.
    pub frames_dropped: u64,
}

/// Runs `sim` on `transport` on the real clock until `stop` is set or the transport closes:
/// every `period` (1 ms for 1 kHz) it feeds the received frames in, advances to the elapsed
/// time and sends what fell due. Simulated time 0 is the call's start.
pub fn run_realtime<T: CanTransport + ?Sized>(
    transport: &mut T,
    sim: &Mutex<SimPiper>,
    stop: &AtomicBool,
    period: Duration,
) -> Result<SimRunStats, TransportError> {
    let start = Instant::now();
    let t0 = lock(sim).time_s();
    let mut stats = SimRunStats::default();
    let mut tick: u32 = 0;
    let mut out = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let mut incoming = Vec::new();
        while let Some(frame) = transport.try_recv()? {
            incoming.push(frame);
        }
        stats.frames_in += incoming.len() as u64;
        {
            let mut s = lock(sim);
            for frame in &incoming {
                s.receive(frame);
            }
            s.advance_to(t0 + start.elapsed().as_secs_f64());
            out.extend(s.drain_frames());
        }
        for frame in out.drain(..) {
            match transport.send(&frame) {
                Ok(()) => stats.frames_out += 1,
                Err(TransportError::TxQueueFull { .. }) => stats.frames_dropped += 1,
                Err(TransportError::Closed { .. }) => return Ok(stats),
                Err(e) => return Err(e),
            }
        }
        tick = tick.wrapping_add(1);
        let next = start + period.saturating_mul(tick);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > period.saturating_mul(100) {
            // Far behind (suspended): restart the tick count from now.
            tick = u32::try_from(now.duration_since(start).as_nanos() / period.as_nanos().max(1))
                .unwrap_or(0);
        }
    }
    Ok(stats)
}

/// A handle on a running [`SimBus`]'s arm: inject faults, read the true state. Cloneable,
/// usable from any thread.
#[derive(Debug, Clone)]
pub struct SimHandle {
    sim: Arc<Mutex<SimPiper>>,
}

impl SimHandle {
    /// Replaces the injected faults.
    pub fn set_faults(&self, faults: SimFaults) {
        lock(&self.sim).set_faults(faults);
    }

    /// Changes the injected faults in place, e.g. `h.update_faults(|f| f.silent = true)`.
    pub fn update_faults(&self, change: impl FnOnce(&mut SimFaults)) {
        let mut s = lock(&self.sim);
        let mut faults = s.faults();
        change(&mut faults);
        s.set_faults(faults);
    }

    /// The true state now.
    pub fn state(&self) -> SimState {
        lock(&self.sim).state()
    }
}

/// A simulated arm on its own thread at 1 kHz on the real clock, behind a [`SimTransport`].
/// Dropping it stops and joins the thread.
#[derive(Debug)]
pub struct SimBus {
    handle: SimHandle,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Frames buffered per direction in a [`SimBus`] (about 1.3 s of feedback at 3040 frames/s).
const SIM_BUS_CAPACITY: usize = 4096;

impl SimBus {
    /// Starts the simulated arm `name` (used in thread and transport names, e.g. "left") and
    /// returns it with the host's end of the bus.
    pub fn start(name: &str, config: SimConfig) -> Result<(Self, SimTransport), SimError> {
        let sim = Arc::new(Mutex::new(SimPiper::new(config)?));
        let stop = Arc::new(AtomicBool::new(false));
        let (host, mut arm) = SimTransport::pair(&format!("sim-{name}"), SIM_BUS_CAPACITY);
        let thread = {
            let (sim, stop) = (Arc::clone(&sim), Arc::clone(&stop));
            std::thread::Builder::new()
                .name(format!("simpiper-{name}"))
                .spawn(move || {
                    // The channel transport has no OS errors; it ends when the host's end is
                    // dropped (Closed) or on stop.
                    let _ = run_realtime(&mut arm, &sim, &stop, Duration::from_millis(1));
                })
                .map_err(SimError::Spawn)?
        };
        Ok((
            Self {
                handle: SimHandle { sim },
                stop,
                thread: Some(thread),
            },
            host,
        ))
    }

    /// A handle for fault injection and the true state.
    pub fn handle(&self) -> SimHandle {
        self.handle.clone()
    }
}

impl Drop for SimBus {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // A panicked sim thread has nothing left to clean up.
            let _ = thread.join();
        }
    }
}
