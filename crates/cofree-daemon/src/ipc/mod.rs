//! iceoryx2 IPC between the VLA policy process and `cofreed`.
//!
//! Five services (names from [`IpcConfig`]):
//!
//! | service | pattern | payload | direction |
//! |---|---|---|---|
//! | `chunk_service` (`cofree/chunks`) | publish-subscribe | [`ChunkPayload`] (`CofreeActionChunk`) | VLA -> daemon |
//! | `chunk_event` (`cofree/chunks/notify`) | event | - | VLA notifies after each chunk |
//! | `status_service` (`cofree/status`) | publish-subscribe | [`StatusPayload`] (`CofreeStatus`) | daemon -> VLA, every cycle |
//! | `status_event` (`cofree/status/notify`) | event | - | daemon notifies after each status |
//! | `objects_service` (`cofree/objects`) | publish-subscribe | [`ObjectsPayload`] (`CofreeHeldObjects`) | VLA -> daemon, when what a gripper holds changes |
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

mod config;
mod objects;
mod ports;
mod subscriber;

pub use config::IpcConfig;
pub use objects::{
    OBJECTS_BUFFER, OBJECTS_HISTORY, ObjectsPublisher, ObjectsStats, ObjectsSubscriber,
    ObjectsUpdate,
};
pub use ports::{ChunkPublisher, StatusPublisher, StatusSubscriber};
pub use subscriber::{
    ChunkOutcome, ChunkPolicy, ChunkStatus, ChunkSubscriber, Received, SubscriberStats,
};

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
pub use crate::clock::monotonic_s;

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

/// A publisher and its notifier.
type PublisherPorts<T> = (Publisher<Svc, T, ()>, Notifier<Svc>);
/// A subscriber and its listener.
type SubscriberPorts<T> = (Subscriber<Svc, T, ()>, Listener<Svc>);

/// One payload's publish-subscribe service and its event service, opened (or created) on a
/// node of their own: what every port keeps alive beside its own publisher, subscriber,
/// notifier or listener.
struct Services<T: fmt::Debug + ZeroCopySend + 'static> {
    pubsub: ps_factory::PortFactory<Svc, T, ()>,
    events: event_factory::PortFactory<Svc>,
    _node: Node<Svc>,
    /// The publish-subscribe service's name (errors).
    name: String,
    /// The event service's name (errors).
    event_name: String,
}

impl<T: fmt::Debug + ZeroCopySend + 'static> Services<T> {
    /// Validates `cfg` and opens `service` (with `history` and subscriber `buffer` when it
    /// is created) and `event_service`.
    fn open(
        cfg: &IpcConfig,
        service: &str,
        event_service: &str,
        history: usize,
        buffer: usize,
    ) -> Result<Services<T>, IpcError> {
        cfg.validate()?;
        let node = node(cfg)?;
        let pubsub = pubsub::<T>(&node, cfg, service, history, buffer)?;
        let events = event(&node, cfg, event_service)?;
        Ok(Services {
            pubsub,
            events,
            _node: node,
            name: service.to_owned(),
            event_name: event_service.to_owned(),
        })
    }

    /// A publisher and a notifier.
    fn publisher(&self) -> Result<PublisherPorts<T>, IpcError> {
        let publisher = self
            .pubsub
            .publisher_builder()
            .create()
            .map_err(iox("create publisher", &self.name))?;
        let notifier = self
            .events
            .notifier_builder()
            .create()
            .map_err(iox("create notifier", &self.event_name))?;
        Ok((publisher, notifier))
    }

    /// A subscriber holding `buffer` samples and a listener.
    fn subscriber(&self, buffer: usize) -> Result<SubscriberPorts<T>, IpcError> {
        let subscriber = self
            .pubsub
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(iox("create subscriber", &self.name))?;
        let listener = self
            .events
            .listener_builder()
            .create()
            .map_err(iox("create listener", &self.event_name))?;
        Ok((subscriber, listener))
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
