//! The daemon's chunk input: drain, validate against the stream, count.

use super::*;

/// Validation settings of a [`ChunkSubscriber`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChunkPolicy {
    /// The risk model's embedding size (None: any).
    pub z_dim: Option<u32>,
    /// Chunks older than this are rejected (s; the pipeline's `stale_after`).
    pub stale_after: f64,
    /// Chunks stamped further in the future are rejected (s). [`ChunkSubscriber::new`]
    /// replaces a NaN with [`IpcConfig::future_tolerance_s`].
    pub future_tolerance: f64,
}

impl Default for ChunkPolicy {
    fn default() -> Self {
        ChunkPolicy {
            z_dim: None,
            stale_after: 0.5,
            future_tolerance: f64::NAN,
        }
    }
}

/// What happened to one received chunk.
#[derive(Clone, Debug, PartialEq)]
pub enum ChunkStatus {
    /// Valid and the newest of its drain: returned in [`Received::chunk`].
    Accepted,
    /// Valid but superseded by a newer valid chunk in the same drain (counted as skipped).
    Superseded,
    /// Invalid.
    Rejected(Rejection),
}

/// One received chunk (accepted or not), for the chunk log.
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkOutcome {
    /// The chunk's sequence number (as sent, even when rejected).
    pub seq: u64,
    /// The chunk's stamp (as sent).
    pub stamp: f64,
    /// Accepted, superseded or rejected.
    pub status: ChunkStatus,
}

/// The result of one drain of the chunk subscriber.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Received {
    /// The newest valid chunk (None: nothing valid arrived).
    pub chunk: Option<Chunk>,
    /// Every chunk taken, in arrival order.
    pub outcomes: Vec<ChunkOutcome>,
    /// Notifications consumed from the event service.
    pub notifications: u64,
}

impl Received {
    /// The rejected chunks of this drain.
    pub fn rejected(&self) -> impl Iterator<Item = &ChunkOutcome> {
        self.outcomes
            .iter()
            .filter(|o| matches!(o.status, ChunkStatus::Rejected(_)))
    }

    /// The newest rejection of this drain.
    pub fn last_rejection(&self) -> Option<&Rejection> {
        self.outcomes.iter().rev().find_map(|o| match &o.status {
            ChunkStatus::Rejected(r) => Some(r),
            _ => None,
        })
    }
}

/// Running totals of a [`ChunkSubscriber`]: every sample taken is counted once, as
/// accepted, skipped (superseded) or rejected (`received = accepted + skipped + rejected`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubscriberStats {
    /// Samples taken.
    pub received: u64,
    /// Chunks returned.
    pub accepted: u64,
    /// Valid chunks superseded in their drain.
    pub skipped: u64,
    /// Chunks rejected.
    pub rejected: u64,
    /// Rejections per [`Rejection::number`] - 1.
    pub rejected_by_reason: [u64; REJECTION_SLOTS],
    /// Gaps in the stream's sequence numbers (chunks that never reached validation).
    pub lost: u64,
    /// Notifications consumed (publishers notify once per chunk they send).
    pub notified: u64,
    /// Sequence number of the last accepted chunk.
    pub last_seq: Option<u64>,
    /// Session of the last accepted chunk.
    pub session: u32,
    /// The newest rejection.
    pub last_rejection: Option<Rejection>,
}

impl SubscriberStats {
    /// Chunks announced (notified) but never taken: overwritten in the subscriber buffer
    /// before a drain (`notified - received`, at least 0; exact once the publishers stopped,
    /// as each publisher sends its chunk before notifying).
    pub fn dropped(&self) -> u64 {
        self.notified.saturating_sub(self.received)
    }

    /// The status counters of these totals (`overruns` left 0).
    pub fn counters(&self) -> StatusCounters {
        StatusCounters {
            chunks_rejected: self.rejected,
            chunks_skipped: self.skipped,
            overruns: 0,
            last_rejection: self.last_rejection.as_ref().map_or(0, Rejection::number),
            chunks_received: self.received,
            chunks_accepted: self.accepted,
            chunks_lost: self.lost,
            chunks_dropped: self.dropped(),
            rejected_by_reason: self.rejected_by_reason,
            last_seq: self.last_seq,
            session: self.session,
        }
    }
}

/// The stream a [`ChunkSubscriber`] follows (module docs: sequence rules).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Stream {
    session: u32,
    /// The last accepted chunk's seq and stamp (as taken).
    last_seq: u64,
    last_stamp: f64,
    /// The highest seq seen from this session (for the gap count).
    seen_seq: u64,
}

/// The daemon's chunk input: a subscriber on `chunk_service` and a listener on
/// `chunk_event`. Validates every chunk, keeps the sequence state, returns the newest valid
/// chunk of each drain.
pub struct ChunkSubscriber {
    subscriber: Subscriber<Svc, ChunkPayload, ()>,
    listener: Listener<Svc>,
    _services: Services<ChunkPayload>,
    name: String,
    policy: ChunkPolicy,
    max_seq_jump: u64,
    stream: Option<Stream>,
    clock: fn() -> f64,
    stats: SubscriberStats,
}

impl ChunkSubscriber {
    /// Opens (or creates) the chunk and event services and connects.
    pub fn new(cfg: &IpcConfig, policy: ChunkPolicy) -> Result<ChunkSubscriber, IpcError> {
        let mut policy = policy;
        if policy.future_tolerance.is_nan() {
            policy.future_tolerance = cfg.future_tolerance_s;
        }
        let services = super::ports::chunk_services(cfg)?;
        let (subscriber, listener) = services.subscriber(cfg.subscriber_buffer)?;
        Ok(ChunkSubscriber {
            subscriber,
            listener,
            _services: services,
            name: cfg.chunk_service.clone(),
            policy,
            max_seq_jump: cfg.max_seq_jump,
            stream: None,
            clock: monotonic_s,
            stats: SubscriberStats::default(),
        })
    }

    /// Uses `clock` (s) instead of [`monotonic_s`] for the staleness checks (simulation).
    pub fn with_clock(mut self, clock: fn() -> f64) -> ChunkSubscriber {
        self.clock = clock;
        self
    }

    /// The validation settings.
    pub fn policy(&self) -> &ChunkPolicy {
        &self.policy
    }

    /// Changes the validation settings (e.g. after a model swap).
    pub fn set_policy(&mut self, policy: ChunkPolicy) {
        let tol = self.policy.future_tolerance;
        self.policy = policy;
        if self.policy.future_tolerance.is_nan() {
            self.policy.future_tolerance = tol;
        }
    }

    /// Running totals.
    pub fn stats(&self) -> &SubscriberStats {
        &self.stats
    }

    /// Forgets the last accepted sequence number (an operator restarting the policy with a
    /// sequence that starts over).
    pub fn reset_sequence(&mut self) {
        self.stream = None;
    }

    /// Takes every buffered chunk without blocking.
    pub fn poll(&mut self) -> Result<Received, IpcError> {
        let mut got = Received::default();
        self.take_events(&mut got)?;
        self.drain(&mut got)?;
        Ok(got)
    }

    /// Blocks on the event listener until at least one chunk arrived or `timeout` passed,
    /// then takes every buffered chunk. Returns an empty [`Received`] on timeout.
    pub fn wait(&mut self, timeout: Duration) -> Result<Received, IpcError> {
        let deadline = Instant::now() + timeout;
        let mut got = self.poll()?;
        while got.outcomes.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let mut n = 0;
            self.listener
                .timed_wait(|e| n += e.count, left)
                .map_err(iox("listener timed_wait", &self.name))?;
            got.notifications += n;
            self.stats.notified += n;
            self.drain(&mut got)?;
        }
        Ok(got)
    }

    /// Like [`Self::wait`], but until an absolute CLOCK_MONOTONIC `deadline` (s), with the
    /// precision of `ppoll` on the listener's file descriptor: iceoryx2's own timed wait
    /// overshoots by milliseconds, too much for a control loop's deadline.
    pub fn wait_until(&mut self, deadline: f64) -> Result<Received, IpcError> {
        let mut got = Received::default();
        self.wait_until_into(deadline, &mut got)?;
        Ok(got)
    }

    /// Like [`Self::wait_until`], adding to `got` (a chunk accepted earlier in `got` is
    /// superseded by a newer one, as within one drain): returns once at least one more
    /// chunk was taken, or at `deadline`.
    pub fn wait_until_into(&mut self, deadline: f64, got: &mut Received) -> Result<(), IpcError> {
        let before = got.outcomes.len();
        self.take_events(got)?;
        self.drain(got)?;
        while got.outcomes.len() == before {
            let left = deadline - monotonic_s();
            if left <= 0.0 {
                break;
            }
            // SAFETY: the descriptor is only polled for readability while the listener (its
            // owner) is alive; it is never closed or read from here.
            #[allow(unsafe_code)]
            let fd = unsafe { self.listener.file_descriptor().native_handle() };
            crate::rt::wait_readable(fd, left);
            self.take_events(got)?;
            self.drain(got)?;
        }
        Ok(())
    }

    /// Consumes the pending notifications (each counts how often it was raised: every
    /// publisher notifies once per chunk).
    fn take_events(&mut self, got: &mut Received) -> Result<(), IpcError> {
        let mut n = 0;
        self.listener
            .try_wait(|e| n += e.count)
            .map_err(iox("listener try_wait", &self.name))?;
        got.notifications += n;
        self.stats.notified += n;
        Ok(())
    }

    /// Counts a gap in the stream's sequence before validation (chunks lost on the way).
    fn count_gap(&mut self, payload: &ChunkPayload) {
        if let Some(st) = self.stream.as_mut()
            && payload.magic == CHUNK_MAGIC
            && payload.session == st.session
            && payload.seq > st.seen_seq
            && (self.max_seq_jump == 0 || payload.seq - st.seen_seq <= self.max_seq_jump)
        {
            self.stats.lost += payload.seq - st.seen_seq - 1;
            st.seen_seq = payload.seq;
        }
    }

    fn drain(&mut self, got: &mut Received) -> Result<(), IpcError> {
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            self.stats.received += 1;
            let payload: &ChunkPayload = &sample;
            self.count_gap(payload);
            let ctx = ValidationContext {
                now: (self.clock)(),
                last_seq: self.stream.map(|s| s.last_seq),
                session: self.stream.map_or(0, |s| s.session),
                last_stamp: self.stream.map_or(f64::NAN, |s| s.last_stamp),
                max_seq_jump: self.max_seq_jump,
                z_dim: self.policy.z_dim,
                stale_after: self.policy.stale_after,
                future_tolerance: self.policy.future_tolerance,
            };
            let (seq, stamp) = (payload.seq, payload.stamp);
            let status = match payload.validate(&ctx) {
                Ok(chunk) => {
                    let rebaseline = self
                        .stream
                        .is_none_or(|s| s.session != payload.session || chunk.seq <= s.last_seq);
                    let seen_seq = match self.stream {
                        Some(s) if !rebaseline => s.seen_seq.max(chunk.seq),
                        _ => chunk.seq,
                    };
                    self.stream = Some(Stream {
                        session: payload.session,
                        last_seq: chunk.seq,
                        last_stamp: chunk.stamp,
                        seen_seq,
                    });
                    self.stats.last_seq = Some(chunk.seq);
                    self.stats.session = payload.session;
                    if got.chunk.replace(chunk).is_some()
                        && let Some(prev) = got
                            .outcomes
                            .iter_mut()
                            .rev()
                            .find(|o| o.status == ChunkStatus::Accepted)
                    {
                        prev.status = ChunkStatus::Superseded;
                        self.stats.skipped += 1;
                        self.stats.accepted -= 1;
                    }
                    self.stats.accepted += 1;
                    ChunkStatus::Accepted
                }
                Err(r) => {
                    self.stats.rejected += 1;
                    if let Some(n) = self
                        .stats
                        .rejected_by_reason
                        .get_mut(r.number() as usize - 1)
                    {
                        *n += 1;
                    }
                    self.stats.last_rejection = Some(r.clone());
                    ChunkStatus::Rejected(r)
                }
            };
            got.outcomes.push(ChunkOutcome { seq, stamp, status });
        }
        Ok(())
    }
}
