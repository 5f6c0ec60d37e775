//! `[ipc]`: the services' names and quality of service.

use super::*;

/// Names and quality of service of the IPC services (`[ipc]` of the daemon config).
///
/// Whoever creates a service first fixes its settings; the other side opens it and iceoryx2
/// checks the settings it asks for against the existing ones (a larger buffer or more ports
/// than the service has fails to open). The Python side (`cofree.vla`) uses the same
/// defaults; change both or neither.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
    /// Publish-subscribe service of the held-object declarations (VLA -> daemon).
    pub objects_service: String,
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
            objects_service: "cofree/objects".into(),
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
    /// `{prefix}/status`, `{prefix}/status/notify`, `{prefix}/objects`): separate
    /// instances, tests.
    pub fn with_prefix(prefix: &str) -> IpcConfig {
        IpcConfig {
            chunk_service: format!("{prefix}/chunks"),
            chunk_event: format!("{prefix}/chunks/notify"),
            status_service: format!("{prefix}/status"),
            status_event: format!("{prefix}/status/notify"),
            objects_service: format!("{prefix}/objects"),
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
            ("objects_service", &self.objects_service),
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
