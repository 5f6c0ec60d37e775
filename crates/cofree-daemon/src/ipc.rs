//! iceoryx2 IPC between the VLA policy process and `cofreed`.
//!
//! Four services (names from [`IpcConfig`]):
//!
//! | service | pattern | payload | direction |
//! |---|---|---|---|
//! | `chunk_service` (`cofree/chunks`) | publish-subscribe | [`ChunkPayload`] (`CofreeActionChunk`) | VLA -> daemon |
//! | `chunk_event` (`cofree/chunks/notify`) | event | - | VLA notifies after each chunk |
//! | `status_service` (`cofree/status`) | publish-subscribe | [`StatusPayload`] (`CofreeStatus`) | daemon -> VLA, every cycle |
//! | `status_event` (`cofree/status/notify`) | event | - | daemon notifies after each status |
//!
//! The payloads, their layout, validation and sequence rules, and the code tables are
//! `cofree-wire`'s, re-exported here; this module adds the ports, the subscriber's stream
//! bookkeeping and the `[ipc]` configuration.
//!
//! # Use in the control loop
//!
//! ```no_run
//! use std::time::Duration;
//! use cofree_daemon::ipc::{ChunkPolicy, ChunkSubscriber, IpcConfig, StatusPayload, StatusPublisher};
//! # fn main() -> Result<(), cofree_daemon::ipc::IpcError> {
//! let cfg = IpcConfig::default();
//! let mut chunks = ChunkSubscriber::new(&cfg, ChunkPolicy { z_dim: Some(512), stale_after: 0.5, ..ChunkPolicy::default() })?;
//! let status = StatusPublisher::new(&cfg)?;
//! loop {
//!     // blocks until a chunk arrives or the timeout passes (use `poll()` to never block)
//!     let got = chunks.wait(Duration::from_millis(5))?;
//!     for o in got.rejected() { eprintln!("rejected chunk {}: {:?}", o.seq, o.status); }
//!     if let Some(chunk) = got.chunk { /* StepInput { chunk: Some(chunk), .. } */ let _ = chunk; }
//!     status.publish(&StatusPayload::default())?;
//! #   break;
//! }
//! # Ok(())
//! # }
//! ```
//!
//! The ports use `ipc_threadsafe` services (what the Python binding uses too), so they are
//! `Send`: build them anywhere and move them into the control-loop thread. Nodes are
//! created with signal handling disabled: the daemon handles SIGINT/SIGTERM itself.

use std::fmt;
use std::time::{Duration, Instant};

use cofree_core::pipeline::Chunk;
pub use cofree_wire::*;
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::FileDescriptorBased;
use iceoryx2::prelude::{
    NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ZeroCopySend, ipc_threadsafe,
};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};
use serde::{Deserialize, Serialize};

/// The iceoryx2 service flavour used by every port (thread-safe inter-process; the Python
/// binding's `ServiceType.Ipc` is the same).
pub type Svc = ipc_threadsafe::Service;

/// Names and quality of service of the IPC services (`[ipc]` of the daemon config).
///
/// Whoever creates a service first fixes its settings; the other side opens it and iceoryx2
/// checks the settings it asks for against the existing ones (a larger buffer or more ports
/// than the service has fails to open). The Python side (`cofree.vla`) uses the same
/// defaults; change both or neither.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// iceoryx2 node name of the daemon's ports.
    pub node_name: String,
    /// Publish-subscribe service of the chunks (VLA -> daemon).
    pub chunk_service: String,
    /// Event service the VLA notifies after each chunk (the daemon waits on it).
    pub chunk_event: String,
    /// Publish-subscribe service of the status (daemon -> VLA).
    pub status_service: String,
    /// Event service the daemon notifies after each status.
    pub status_event: String,
    /// Chunks a subscriber buffers between two drains (the daemon drains at every wake; the
    /// newest valid one wins, older ones are counted as skipped; overflowing ones are
    /// dropped oldest first and counted as `chunks_dropped`).
    pub subscriber_buffer: usize,
    /// Chunks a newly connected subscriber gets from before it connected (0: none; a late
    /// chunk would be stale anyway).
    pub chunk_history: usize,
    /// Statuses a newly connected status subscriber gets (1: the newest).
    pub status_history: usize,
    /// Statuses a status subscriber buffers.
    pub status_buffer: usize,
    /// Chunk publishers allowed at once (the VLA, a replay or test tool).
    pub max_publishers: usize,
    /// Subscribers allowed per service (the daemon, recorders, the VLA's status reader).
    pub max_subscribers: usize,
    /// Notifiers and listeners allowed per event service.
    pub max_event_ports: usize,
    /// Nodes allowed per service.
    pub max_nodes: usize,
    /// Chunks stamped up to this far in the future are accepted (s, at most 0.5,
    /// `MAX_FUTURE_TOLERANCE_S`); such a stamp is taken as the time of arrival, so the
    /// chunk goes stale `stale_after` after it arrived.
    pub future_tolerance_s: f64,
    /// Largest forward step of `seq` within a stream (a larger one is rejected as
    /// `seq_jump` and not adopted; 0: unbounded).
    pub max_seq_jump: u64,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            node_name: "cofreed".into(),
            chunk_service: "cofree/chunks".into(),
            chunk_event: "cofree/chunks/notify".into(),
            status_service: "cofree/status".into(),
            status_event: "cofree/status/notify".into(),
            subscriber_buffer: 32,
            chunk_history: 0,
            status_history: 1,
            status_buffer: 4,
            max_publishers: 4,
            max_subscribers: 8,
            max_event_ports: 16,
            max_nodes: 32,
            future_tolerance_s: DEFAULT_FUTURE_TOLERANCE_S,
            max_seq_jump: DEFAULT_MAX_SEQ_JUMP,
        }
    }
}

impl IpcConfig {
    /// The default names under `prefix` (`{prefix}/chunks`, `{prefix}/chunks/notify`,
    /// `{prefix}/status`, `{prefix}/status/notify`): separate instances, tests.
    pub fn with_prefix(prefix: &str) -> IpcConfig {
        IpcConfig {
            chunk_service: format!("{prefix}/chunks"),
            chunk_event: format!("{prefix}/chunks/notify"),
            status_service: format!("{prefix}/status"),
            status_event: format!("{prefix}/status/notify"),
            ..IpcConfig::default()
        }
    }

    /// Checks the values (names non-empty, sizes at least 1, history within the buffer).
    pub fn validate(&self) -> Result<(), IpcError> {
        let bad = |what: &'static str, message: String| Err(IpcError::Config { what, message });
        for (what, name) in [
            ("node_name", &self.node_name),
            ("chunk_service", &self.chunk_service),
            ("chunk_event", &self.chunk_event),
            ("status_service", &self.status_service),
            ("status_event", &self.status_event),
        ] {
            if name.is_empty() {
                return bad(what, "empty".into());
            }
        }
        for (what, v) in [
            ("subscriber_buffer", self.subscriber_buffer),
            ("status_buffer", self.status_buffer),
            ("max_publishers", self.max_publishers),
            ("max_subscribers", self.max_subscribers),
            ("max_event_ports", self.max_event_ports),
            ("max_nodes", self.max_nodes),
        ] {
            if v == 0 {
                return bad(what, "must be at least 1".into());
            }
        }
        if self.chunk_history > self.subscriber_buffer {
            return bad(
                "chunk_history",
                format!(
                    "{} exceeds subscriber_buffer {}",
                    self.chunk_history, self.subscriber_buffer
                ),
            );
        }
        if self.status_history > self.status_buffer {
            return bad(
                "status_history",
                format!(
                    "{} exceeds status_buffer {}",
                    self.status_history, self.status_buffer
                ),
            );
        }
        if !(self.future_tolerance_s.is_finite()
            && (0.0..=MAX_FUTURE_TOLERANCE_S).contains(&self.future_tolerance_s))
        {
            return bad(
                "future_tolerance_s",
                format!(
                    "{} must be in [0, {MAX_FUTURE_TOLERANCE_S}] s",
                    self.future_tolerance_s
                ),
            );
        }
        Ok(())
    }
}

/// An IPC failure.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A configuration value is invalid.
    #[error("ipc config `{what}`: {message}")]
    Config {
        /// The field.
        what: &'static str,
        /// What is wrong.
        message: String,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {action} `{name}`: {message}")]
    Iceoryx {
        /// What was attempted (`create node`, `open service`, `receive`, ...).
        action: &'static str,
        /// The node or service name.
        name: String,
        /// iceoryx2's error.
        message: String,
    },
}

fn iox<'a, E: fmt::Debug>(action: &'static str, name: &'a str) -> impl FnOnce(E) -> IpcError + 'a {
    move |e| IpcError::Iceoryx {
        action,
        name: name.to_owned(),
        message: format!("{e:?}"),
    }
}

/// `CLOCK_MONOTONIC` in seconds: the clock of the chunk stamps (Python `time.monotonic()`).
pub fn monotonic_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn node(cfg: &IpcConfig) -> Result<Node<Svc>, IpcError> {
    let name = NodeName::new(&cfg.node_name).map_err(iox("node name", &cfg.node_name))?;
    NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(iox("create node", &cfg.node_name))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(iox("service name", name))
}

fn pubsub<T: fmt::Debug + ZeroCopySend>(
    node: &Node<Svc>,
    cfg: &IpcConfig,
    name: &str,
    history: usize,
    buffer: usize,
) -> Result<ps_factory::PortFactory<Svc, T, ()>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .max_publishers(cfg.max_publishers)
        .max_subscribers(cfg.max_subscribers)
        .max_nodes(cfg.max_nodes)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(iox("open or create publish-subscribe service", name))
}

fn event(
    node: &Node<Svc>,
    cfg: &IpcConfig,
    name: &str,
) -> Result<event_factory::PortFactory<Svc>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(cfg.max_event_ports)
        .max_listeners(cfg.max_event_ports)
        .max_nodes(cfg.max_nodes)
        .open_or_create()
        .map_err(iox("open or create event service", name))
}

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
    _chunks: ps_factory::PortFactory<Svc, ChunkPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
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
        cfg.validate()?;
        let mut policy = policy;
        if policy.future_tolerance.is_nan() {
            policy.future_tolerance = cfg.future_tolerance_s;
        }
        let node = node(cfg)?;
        let chunks = pubsub::<ChunkPayload>(
            &node,
            cfg,
            &cfg.chunk_service,
            cfg.chunk_history,
            cfg.subscriber_buffer,
        )?;
        let subscriber = chunks
            .subscriber_builder()
            .buffer_size(cfg.subscriber_buffer)
            .create()
            .map_err(iox("create subscriber", &cfg.chunk_service))?;
        let events = event(&node, cfg, &cfg.chunk_event)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(iox("create listener", &cfg.chunk_event))?;
        Ok(ChunkSubscriber {
            subscriber,
            listener,
            _chunks: chunks,
            _events: events,
            _node: node,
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

/// A chunk publisher (tests, replay and demo tools; the VLA uses `cofree.vla` in Python).
pub struct ChunkPublisher {
    publisher: Publisher<Svc, ChunkPayload, ()>,
    notifier: Notifier<Svc>,
    _chunks: ps_factory::PortFactory<Svc, ChunkPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl ChunkPublisher {
    /// Opens (or creates) the chunk and event services. `cfg.node_name` names the node.
    pub fn new(cfg: &IpcConfig) -> Result<ChunkPublisher, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let chunks = pubsub::<ChunkPayload>(
            &node,
            cfg,
            &cfg.chunk_service,
            cfg.chunk_history,
            cfg.subscriber_buffer,
        )?;
        let publisher = chunks
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &cfg.chunk_service))?;
        let events = event(&node, cfg, &cfg.chunk_event)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(iox("create notifier", &cfg.chunk_event))?;
        Ok(ChunkPublisher {
            publisher,
            notifier,
            _chunks: chunks,
            _events: events,
            _node: node,
            name: cfg.chunk_service.clone(),
        })
    }

    /// Sends a copy of `payload` and notifies the event; returns the subscribers reached.
    pub fn publish(&self, payload: &ChunkPayload) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox("loan", &self.name))?;
        let n = sample
            .write_payload(*payload)
            .send()
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// The daemon's status output: a publisher on `status_service` and a notifier on
/// `status_event`.
pub struct StatusPublisher {
    publisher: Publisher<Svc, StatusPayload, ()>,
    notifier: Notifier<Svc>,
    _status: ps_factory::PortFactory<Svc, StatusPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl StatusPublisher {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusPublisher, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let status = pubsub::<StatusPayload>(
            &node,
            cfg,
            &cfg.status_service,
            cfg.status_history,
            cfg.status_buffer,
        )?;
        let publisher = status
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &cfg.status_service))?;
        let events = event(&node, cfg, &cfg.status_event)?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(iox("create notifier", &cfg.status_event))?;
        Ok(StatusPublisher {
            publisher,
            notifier,
            _status: status,
            _events: events,
            _node: node,
            name: cfg.status_service.clone(),
        })
    }

    /// Publishes one status and notifies; returns the subscribers reached.
    pub fn publish(&self, status: &StatusPayload) -> Result<usize, IpcError> {
        let n = self
            .publisher
            .send_copy(*status)
            .map_err(iox("send", &self.name))?;
        self.notifier.notify().map_err(iox("notify", &self.name))?;
        Ok(n)
    }
}

/// A status subscriber (tests and tools; the VLA uses `cofree.vla.StatusSubscriber`).
pub struct StatusSubscriber {
    subscriber: Subscriber<Svc, StatusPayload, ()>,
    listener: Listener<Svc>,
    _status: ps_factory::PortFactory<Svc, StatusPayload, ()>,
    _events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    name: String,
}

impl StatusSubscriber {
    /// Opens (or creates) the status and event services.
    pub fn new(cfg: &IpcConfig) -> Result<StatusSubscriber, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let status = pubsub::<StatusPayload>(
            &node,
            cfg,
            &cfg.status_service,
            cfg.status_history,
            cfg.status_buffer,
        )?;
        let subscriber = status
            .subscriber_builder()
            .buffer_size(cfg.status_buffer)
            .create()
            .map_err(iox("create subscriber", &cfg.status_service))?;
        let events = event(&node, cfg, &cfg.status_event)?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(iox("create listener", &cfg.status_event))?;
        Ok(StatusSubscriber {
            subscriber,
            listener,
            _status: status,
            _events: events,
            _node: node,
            name: cfg.status_service.clone(),
        })
    }

    /// The newest buffered status, without blocking.
    pub fn receive(&self) -> Result<Option<StatusPayload>, IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(iox("listener try_wait", &self.name))?;
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(iox("receive", &self.name))?
        {
            newest = Some(*sample);
        }
        Ok(newest)
    }

    /// Blocks until a status arrives or `timeout` passes; returns the newest.
    pub fn wait(&self, timeout: Duration) -> Result<Option<StatusPayload>, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.receive()? {
                return Ok(Some(s));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.listener
                .timed_wait(|_| {}, left)
                .map_err(iox("listener timed_wait", &self.name))?;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

    use cofree_core::pipeline::Decision;
    use cofree_wire::testing::{fault_decision, pattern_chunk as chunk};

    use super::*;

    #[test]
    fn config_defaults_and_checks() {
        let cfg: IpcConfig = serde_json::from_str("{}").unwrap();
        assert_eq!(cfg, IpcConfig::default());
        assert_eq!(cfg.chunk_service, "cofree/chunks");
        cfg.validate().unwrap();
        let bad = IpcConfig {
            subscriber_buffer: 0,
            ..IpcConfig::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("subscriber_buffer")
        );
        let bad = IpcConfig {
            chunk_history: 99,
            ..IpcConfig::default()
        };
        assert!(bad.validate().is_err());
        // the future tolerance is bounded: a far-future stamp cannot drive the arms
        for tol in [0.51, 100.0, f64::INFINITY, -0.1] {
            let bad = IpcConfig {
                future_tolerance_s: tol,
                ..IpcConfig::default()
            };
            assert!(
                bad.validate()
                    .unwrap_err()
                    .to_string()
                    .contains("future_tolerance_s"),
                "{tol}"
            );
        }
        let ok = IpcConfig {
            future_tolerance_s: MAX_FUTURE_TOLERANCE_S,
            ..IpcConfig::default()
        };
        ok.validate().unwrap();
        assert!(serde_json::from_str::<IpcConfig>(r#"{"nope": 1}"#).is_err());
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_s();
        let b = monotonic_s();
        assert!(a.is_finite() && a > 0.0 && b >= a);
    }

    #[test]
    fn ports_are_send() {
        fn send<T: Send>() {}
        send::<ChunkSubscriber>();
        send::<ChunkPublisher>();
        send::<StatusPublisher>();
        send::<StatusSubscriber>();
    }

    /// Unique service names per test (tests run in parallel, also across processes).
    fn unique_cfg(tag: &str) -> IpcConfig {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        IpcConfig {
            node_name: format!("cofree-test-{tag}"),
            ..IpcConfig::with_prefix(&format!("cofree-test/{}/{tag}/{n}", std::process::id()))
        }
    }

    #[test]
    fn rust_round_trip_through_iceoryx2() {
        let cfg = unique_cfg("rt");
        let mut sub = ChunkSubscriber::new(
            &cfg,
            ChunkPolicy {
                z_dim: Some(8),
                stale_after: 1.0,
                ..ChunkPolicy::default()
            },
        )
        .unwrap();
        let publ = ChunkPublisher::new(&cfg).unwrap();
        // nothing yet: times out empty
        let t0 = Instant::now();
        let got = sub.wait(Duration::from_millis(30)).unwrap();
        assert!(got.outcomes.is_empty() && got.chunk.is_none());
        assert!(t0.elapsed() >= Duration::from_millis(25));

        let now = monotonic_s();
        let c = chunk(100, now, 4, 32, 8);
        let p = ChunkPayload::from_chunk(&c).unwrap();
        assert_eq!(publ.publish(&p).unwrap(), 1);
        let got = sub.wait(Duration::from_secs(2)).unwrap();
        assert!(got.notifications >= 1);
        let back = got.chunk.unwrap();
        assert_eq!(back.seq, 100);
        assert_eq!(back.actions, c.actions);
        assert_eq!(back.z, c.z);

        // a replay, a malformed one, two valid ones: the newest wins, one skipped
        publ.publish(&p).unwrap();
        let mut bad = p.clone();
        bad.seq = 101;
        bad.width = 12;
        publ.publish(&bad).unwrap();
        let mut a = p.clone();
        a.seq = 102;
        publ.publish(&a).unwrap();
        let mut b = p.clone();
        b.seq = 103;
        b.task_id = 9;
        // the buffer holds 4: all four arrive in one drain
        publ.publish(&b).unwrap();
        let got = sub.poll().unwrap();
        let codes: Vec<String> = got
            .outcomes
            .iter()
            .map(|o| match &o.status {
                ChunkStatus::Rejected(r) => format!("{}:{}", o.seq, r.code()),
                s => format!("{}:{s:?}", o.seq),
            })
            .collect();
        assert_eq!(
            codes,
            [
                "100:replayed_seq",
                "101:bad_width",
                "102:Superseded",
                "103:Accepted"
            ]
        );
        assert_eq!(
            got.chunk.as_ref().map(|c| (c.seq, c.task_id)),
            Some((103, 9))
        );
        assert_eq!(got.last_rejection().map(Rejection::code), Some("bad_width"));
        let st = sub.stats();
        assert_eq!(
            (
                st.received,
                st.accepted,
                st.skipped,
                st.rejected,
                st.last_seq
            ),
            (5, 2, 1, 2, Some(103))
        );
        assert_eq!(st.counters().last_rejection, 4);

        // overflow: more than the buffer between drains drops the oldest, and the gap in
        // the stream's sequence counts them
        let n = cfg.subscriber_buffer as u64 + 3;
        for s in 0..n {
            let mut x = p.clone();
            x.seq = 104 + s;
            publ.publish(&x).unwrap();
        }
        let got = sub.poll().unwrap();
        assert_eq!(got.outcomes.len(), cfg.subscriber_buffer);
        assert_eq!(got.chunk.map(|c| c.seq), Some(104 + n - 1));
        let st = sub.stats();
        assert_eq!(st.lost, 3);
        assert_eq!(
            st.dropped(),
            3,
            "notified {} received {}",
            st.notified,
            st.received
        );
        assert_eq!(st.counters().chunks_dropped, 3);
        assert_eq!(st.received, st.accepted + st.skipped + st.rejected);
        assert_eq!(st.rejected_by_reason[..4], [0, 0, 0, 1]);
        assert_eq!(st.rejected_by_reason[9], 1);
    }

    /// A settable clock per test (the subscriber takes a `fn`).
    macro_rules! test_clock {
        ($name:ident) => {
            static $name: AtomicU64 = AtomicU64::new(0);
        };
    }

    /// The sequence rules through the real subscriber: a huge and a bit-flipped seq are
    /// rejected without being adopted; a restart from 0, a second publisher and a stream
    /// locked by a bad seq all resume within stale_after; a future stamp goes stale on time.
    #[test]
    fn sequence_rules() {
        test_clock!(NOW);
        fn now() -> f64 {
            f64::from_bits(NOW.load(Ordering::Relaxed))
        }
        let set = |t: f64| NOW.store(t.to_bits(), Ordering::Relaxed);
        let stale_after = 0.5;
        let cfg = unique_cfg("seq");
        let mut sub = ChunkSubscriber::new(
            &cfg,
            ChunkPolicy {
                z_dim: Some(8),
                stale_after,
                ..ChunkPolicy::default()
            },
        )
        .unwrap()
        .with_clock(now);
        let publ = ChunkPublisher::new(&cfg).unwrap();
        let base = ChunkPayload::from_chunk(&chunk(0, 0.0, 1, 8, 8)).unwrap();
        // send one chunk at time t (stamped t + ahead) and report its fate
        let send =
            |sub: &mut ChunkSubscriber, t: f64, session: u32, seq: u64, ahead: f64| -> String {
                set(t);
                let mut p = base.clone();
                (p.session, p.seq, p.stamp) = (session, seq, t + ahead);
                publ.publish(&p).unwrap();
                let got = sub.poll().unwrap();
                match &got.outcomes[..] {
                    [o] => match &o.status {
                        ChunkStatus::Rejected(r) => r.code().to_string(),
                        _ => "ok".to_string(),
                    },
                    other => format!("{} outcomes", other.len()),
                }
            };
        let a = 0xA1;
        let mut t = 100.0;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "ok");
        // a huge seq and a bit-flipped one: rejected, not adopted; the next good one is fine
        t += 0.1;
        assert_eq!(send(&mut sub, t, a, u64::MAX, 0.0), "seq_jump");
        assert_eq!(send(&mut sub, t, a, 2 ^ (1 << 41), 0.0), "seq_jump");
        assert_eq!(send(&mut sub, t, a, 2, 0.0), "ok");
        // a second publisher while the first is active: refused ...
        let b = 0xB2;
        t += 0.1;
        assert_eq!(send(&mut sub, t, b, 1, 0.0), "foreign_session");
        assert_eq!(send(&mut sub, t, a, 3, 0.0), "ok");
        // ... and takes over once the first has been quiet for stale_after
        let quiet = t;
        let mut took = None;
        while took.is_none() {
            t += 0.05;
            if send(&mut sub, t, b, (t * 100.0) as u64, 0.0) == "ok" {
                took = Some(t - quiet);
            }
        }
        let took = took.unwrap();
        assert!(took <= stale_after + 0.051, "takeover after {took} s");
        // a restart of that publisher from seq 0 (same session): within stale_after
        let last_ok = t;
        let mut resumed = None;
        while resumed.is_none() {
            t += 0.05;
            if send(&mut sub, t, b, 0, 0.0) == "ok" {
                resumed = Some(t - last_ok);
            }
        }
        assert!(resumed.unwrap() <= stale_after + 0.051);
        // the stream after a re-baseline follows the new numbers
        t += 0.05;
        assert_eq!(send(&mut sub, t, b, 1, 0.0), "ok");
        assert_eq!(sub.stats().last_seq, Some(1));
        assert_eq!(sub.stats().session, b);
        // a chunk stamped ahead (within the tolerance) is taken as of now: a replayed or
        // foreign chunk is refused until stale_after after it arrived, not after its stamp
        t += 0.05;
        assert_eq!(send(&mut sub, t, b, 2, 0.04), "ok");
        let arrived = t;
        t += stale_after - 0.01;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "foreign_session");
        t = arrived + stale_after + 0.01;
        assert_eq!(send(&mut sub, t, a, 1, 0.0), "ok");
        let st = sub.stats();
        assert_eq!(st.received, st.accepted + st.skipped + st.rejected);
        assert!(st.rejected_by_reason[12] >= 2 && st.rejected_by_reason[13] == 2);
        // the counters reach the status
        let s = StatusPayload::from_decision(
            &Decision {
                chunk_seq: None,
                ..fault_decision()
            },
            t,
            &st.counters(),
            0,
        );
        assert_eq!(
            (s.last_seq(), s.session, s.chunks_received),
            (Some(1), a, st.received)
        );
        assert_eq!(s.rejected_by_reason[13], 2);
    }

    #[test]
    fn status_round_trip_through_iceoryx2() {
        let cfg = unique_cfg("status");
        let publ = StatusPublisher::new(&cfg).unwrap();
        let sub = StatusSubscriber::new(&cfg).unwrap();
        assert_eq!(sub.receive().unwrap(), None);
        let handle = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            for cycle in 1..=3 {
                let s = StatusPayload {
                    cycle,
                    last_seq: 40 + cycle,
                    chunks_rejected: 2,
                    ..StatusPayload::default()
                };
                publ.publish(&s).unwrap();
            }
            publ
        });
        let first = sub.wait(Duration::from_secs(2)).unwrap().unwrap();
        let publ = handle.join().unwrap();
        let newest = sub.receive().unwrap().map_or(first, |s| s);
        assert!(newest.cycle >= 1);
        let mut s = StatusPayload {
            cycle: 9,
            last_seq: NO_SEQ,
            stamp: 3.0,
            ..StatusPayload::default()
        };
        let q: Vec<f64> = (0..STATUS_DOF).map(|i| 0.01 * i as f64 - 0.05).collect();
        s.set_feedback(&q, [0.001, 0.002], [false, false]);
        publ.publish(&s).unwrap();
        let got = sub.wait(Duration::from_secs(2)).unwrap().unwrap();
        assert_eq!(got.cycle, 9);
        assert_eq!(got.q.to_vec(), q);
        assert_eq!(got.feedback_age_s, [0.001, 0.002]);
        assert_eq!(got.version, STATUS_VERSION);
        assert_eq!(got.last_seq(), None);
        assert_eq!(got.magic, STATUS_MAGIC);
        assert!(sub.wait(Duration::from_millis(10)).unwrap().is_none());
    }
}
