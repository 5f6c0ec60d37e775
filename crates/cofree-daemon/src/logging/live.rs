//! The live view: the log's channels served over the Foxglove WebSocket protocol (the
//! `foxglove` crate's server), so that a person watches the clearance, the gate and the 3D
//! scene while the arms move (Foxglove: "Open connection", `ws://127.0.0.1:8765`).
//!
//! Off by default (`[log.live] enabled = true`) and bound to localhost unless configured
//! otherwise. The server runs on a tokio runtime of its own, whose threads inherit the mask
//! that keeps them off the control CPU; messages reach it from the log's writer thread,
//! already serialized for the file (nothing is encoded twice, nothing runs on the control
//! thread). Every channel but the events is rate-limited to [`LiveConfig::max_hz`], and a
//! slow client loses the oldest messages of its queue, never the writer's time.

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use foxglove::{
    Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use serde::{Deserialize, Serialize};

use super::{LogError, Result, TopicSpec};
use crate::records::topics;

/// `[log.live]`: the Foxglove WebSocket server.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LiveConfig {
    /// Serve the live view. Default false.
    pub enabled: bool,
    /// Address to bind (`127.0.0.1`: this machine only). Default `127.0.0.1`.
    pub host: String,
    /// TCP port (0: any free one, reported in the `live_view` event). Default 8765
    /// (Foxglove's default).
    pub port: u16,
    /// Most messages per second per channel (the events are never held back; 0.1 to 1000).
    /// Default 10.
    pub max_hz: f64,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            enabled: false,
            host: "127.0.0.1".into(),
            port: 8765,
            max_hz: 10.0,
        }
    }
}

impl LiveConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_hz.is_finite() && (0.1..=1000.0).contains(&self.max_hz)) {
            return Err(LogError::Config(
                "live.max_hz must be in 0.1..=1000".to_string(),
            ));
        }
        if self.host.trim().is_empty() {
            return Err(LogError::Config("live.host must not be empty".to_string()));
        }
        Ok(())
    }
}

/// A running live view: one WebSocket channel per log topic.
pub struct LiveView {
    /// The channels' context (channels live as long as it does).
    _ctx: Arc<Context>,
    server: Option<WebSocketServerHandle>,
    port: u16,
    /// By topic index (as registered in the log).
    channels: Vec<Arc<RawChannel>>,
    /// Log time (ns) of the last message sent per topic.
    last: Vec<AtomicU64>,
    /// Topics never rate-limited (events and their `foxglove.Log` form).
    unlimited: Vec<bool>,
    min_gap_ns: u64,
}

impl fmt::Debug for LiveView {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LiveView")
            .field("port", &self.port())
            .field("channels", &self.channels.len())
            .finish()
    }
}

impl LiveView {
    /// Starts the server on `cfg.host:cfg.port` with a channel for every topic of `topics`
    /// (the log's, in their order). Call it outside any tokio runtime (the server starts
    /// its own).
    pub fn start(cfg: &LiveConfig, topics: &[TopicSpec]) -> Result<LiveView> {
        cfg.validate()?;
        let ctx = Context::new();
        let mut channels = Vec::with_capacity(topics.len());
        for t in topics {
            let schema = Schema::new(
                t.schema_name.clone(),
                t.schema_encoding.clone(),
                t.schema.clone(),
            );
            let ch = ctx
                .channel_builder(t.topic.clone())
                .message_encoding(t.message_encoding.clone())
                .schema(schema)
                .build_raw()
                .map_err(|e| LogError::Live(format!("channel {}: {e}", t.topic)))?;
            channels.push(ch);
        }
        let server = WebSocketServer::new()
            .name(format!("cofreed {}", env!("CARGO_PKG_VERSION")))
            .bind(cfg.host.clone(), cfg.port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| LogError::Live(format!("{}:{}: {e}", cfg.host, cfg.port)))?;
        Ok(LiveView {
            _ctx: ctx,
            port: server.port(),
            server: Some(server),
            last: topics.iter().map(|_| AtomicU64::new(0)).collect(),
            unlimited: topics
                .iter()
                .map(|t| t.topic == topics::EVENT || t.topic == topics::LOG)
                .collect(),
            channels,
            min_gap_ns: (1e9 / cfg.max_hz) as u64,
        })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Sends one message of topic `topic` (its index) to the subscribed clients, unless a
    /// message of the topic went out less than `1 / max_hz` earlier (log time). Never
    /// blocks.
    pub(crate) fn tee(&self, topic: usize, log_time: u64, data: &[u8]) {
        let (Some(ch), Some(last)) = (self.channels.get(topic), self.last.get(topic)) else {
            return;
        };
        if !ch.has_sinks() {
            return;
        }
        if !self.unlimited[topic] {
            let prev = last.load(Ordering::Relaxed);
            if prev != 0 && log_time >= prev && log_time - prev < self.min_gap_ns {
                return;
            }
            last.store(log_time, Ordering::Relaxed);
        }
        ch.log_with_meta(
            data,
            PartialMetadata {
                log_time: Some(log_time),
            },
        );
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        for ch in &self.channels {
            ch.close();
        }
        if let Some(s) = self.server.take() {
            // the clients' tasks end with the handle
            drop(s.stop());
        }
    }
}

/// The live view a log tees into ([`super::LogSetup::live`]); compared by identity.
#[derive(Clone, Debug)]
pub struct LiveTee(pub Arc<LiveView>);

impl PartialEq for LiveTee {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}
