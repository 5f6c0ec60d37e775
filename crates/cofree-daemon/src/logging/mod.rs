//! MCAP logging of every control decision: a non-blocking writer ([`McapLogger`]), a reader
//! for one file or a directory of rotated files ([`LogReader`]) and the `cofreed inspect`
//! summary ([`summary`]).
//!
//! # File layout
//!
//! * Files are `DIR/cofree-YYYYmmdd-HHMMSS-NNN.mcap`, named after the UTC wall time at which
//!   they were opened (`NNN`: milliseconds), so sorting the names sorts them in time. If the
//!   name is taken the milliseconds are bumped until it is free.
//! * One channel per topic, `message_encoding = "json"` (`serde_json`), each with its own
//!   `jsonschema` schema ([`schemas`] has those of the `records` types; a topic registered
//!   without one gets the permissive `{"type":"object"}`). Non-finite floats are written as
//!   JSON `null` (that is what `serde_json` does with NaN and infinities). The 3D view's
//!   topics ([`crate::records::topics::FOXGLOVE`]) use the published Foxglove schemas,
//!   `protobuf`-encoded ([`TopicSpec::foxglove()`], [`McapLogger::log_encoded`]); every event
//!   is also written as a `foxglove.Log` (not counted as a message of its own).
//! * [`LogSetup::live`]: every message also goes to the live view ([`LiveView`], the
//!   Foxglove WebSocket server), from the writer thread.
//! * Messages go into zstd-compressed chunks. A chunk is closed when it reaches
//!   [`LogConfig::chunk_kb`] (uncompressed) or when [`LogConfig::flush_interval_ms`] has
//!   passed since its first message, whichever comes first: a crash loses at most the open
//!   chunk plus the queue, i.e. about one flush interval of data.
//! * Each file starts with the schemas and channels, then the metadata records (e.g.
//!   `"cofree"`: version, config TOML, model sha) and the attachments (URDF, config) given at
//!   open; every rotated file repeats all of them, so each file stands alone.
//! * Rotation: a new file when the current one exceeds [`LogConfig::max_file_mb`] or has been
//!   open for [`LogConfig::max_file_s`].
//! * A finalized file ends with the summary section and footer (written by
//!   [`McapLogger::close`] or on drop, which the daemon does on SIGTERM). Files are written
//!   under their final name (no `.part` + rename): an unfinalized file (crash, power loss)
//!   is still a valid MCAP prefix whose complete chunks any streaming reader decodes
//!   ([`LogReader`] reports it as `truncated`; `mcap recover` rewrites it with a summary).
//!
//! # Back-pressure policy
//!
//! [`McapLogger::log`] never blocks and never does IO: it serializes the message on the
//! caller's thread into a recycled buffer and hands it to the writer thread through a
//! bounded queue ([`LogConfig::queue_capacity`]). When the queue is full the message is
//! **dropped** and counted ([`McapLogger::dropped`]); as soon as the writer thread frees
//! space again it writes a `warn` event (`kind = "log_dropped"`) on the event topic with the
//! running total, so the loss is visible in the log itself.
//!
//! # Write errors (a full or failing disk)
//!
//! The control loop never waits for the disk. When a write fails the writer abandons the
//! file (readable up to its last complete chunk, and deleted when none of its messages
//! reached the disk: a full disk never fills up with empty files), drops and counts every
//! message until a new file can be written, and tries one after 250 ms, doubling the wait
//! up to 8 s ([`RETRY_MIN`], [`RETRY_MAX`]). Meanwhile [`McapLogger::degraded`] is true
//! (the daemon's status flag `FLAG_LOG_DEGRADED`). Once it writes again it logs a `warn`
//! event `kind = "log_recovered"`: `"log writing failed for <s> s (<first error>): <n> log
//! messages lost; <total> dropped since start"`.
//!
//! The writer keeps [`LogSetup::reserve_bytes`] of disk (at least [`RESERVE_BYTES`], 64 KiB;
//! about 125 KB with the daemon's schemas and robot model) in a hidden file
//! `.cofree-log-reserve-<pid>` in the log directory (removed at close; a crashed daemon leaves
//! it behind). If writing still fails when the logger is closed, it frees that space and
//! writes one last small file with an `error` event `kind = "log_lost"` (`"log writing failed
//! for <s> s until close (<first error>): <n> log messages lost; <total> dropped since
//! start"`) and the counters, so that even a disk that stays full reports its losses.
//!
//! Every file also carries the logger's counters in a metadata record named
//! [`STATS_METADATA`] (`"cofree.log"`), written when the file is opened and again just before
//! it is finalized: `run_id` (one per logger), `dropped`, `dropped_queue`, `dropped_write`,
//! `written`, `degraded_episodes`, `degraded_s`, `wall_ns`. `cofreed inspect` takes the
//! largest counters of each run, so losses before a file could be written show up there.

mod live;
mod reader;
pub mod schemas;
mod summary;
#[cfg(test)]
mod tests;
mod time;
mod writer;

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use live::{LiveConfig, LiveTee, LiveView};
pub use reader::{LogAttachment, LogMessage, LogMetadata, LogReader, Messages, TypedMessages};
pub use summary::{BlockEvent, LogSummary, MinClearance, Percentiles, summary};
pub use writer::{
    CloseReport, LATENCY_METADATA, McapLogger, RESERVE_BYTES, RETRY_MAX, RETRY_MIN, STATS_METADATA,
};

/// Errors of the logger and the reader.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// A file or directory operation failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The IO error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library failed (writing or decoding).
    #[error("mcap {path}: {source}")]
    Mcap {
        /// The file involved.
        path: PathBuf,
        /// The library's error.
        #[source]
        source: mcap::McapError,
    },
    /// A message could not be encoded or decoded as JSON.
    #[error("json ({topic}): {source}")]
    Json {
        /// The topic of the message.
        topic: String,
        /// The serde error.
        #[source]
        source: serde_json::Error,
    },
    /// The live view could not be started.
    #[error("live view: {0}")]
    Live(String),
    /// A message could not be encoded for its (protobuf) channel.
    #[error("encoding ({topic}): {message}")]
    Encode {
        /// The topic of the message.
        topic: String,
        /// The encoder's error.
        message: String,
    },
    /// `log` was called with a topic that was not registered at open.
    #[error("unknown topic {0:?}")]
    UnknownTopic(String),
    /// A topic was registered twice, or its schema is not valid JSON.
    #[error("bad topic registration {topic:?}: {message}")]
    BadTopic {
        /// The topic.
        topic: String,
        /// What is wrong.
        message: String,
    },
    /// The queue was full: the message was dropped (and counted in [`McapLogger::dropped`]).
    #[error("log queue full: message dropped")]
    QueueFull,
    /// The writer thread has stopped (closed or died): the message was dropped and counted.
    #[error("log writer stopped")]
    Stopped,
    /// The writer thread panicked.
    #[error("log writer thread panicked")]
    WriterPanicked,
    /// The configuration is invalid.
    #[error("invalid log config: {0}")]
    Config(String),
    /// A file to be read is not an MCAP file, or is damaged before its end.
    #[error("{path}: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Highest accepted [`LogConfig::zstd_level`] (zstd's levels above it are its slow
/// "ultra" levels, not meant for a live log).
pub const MAX_ZSTD_LEVEL: u32 = 19;

/// Result of the logging module.
pub type Result<T> = std::result::Result<T, LogError>;

/// The `[log]` section of the daemon configuration. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// Directory of the log files (created if missing). Default `/var/log/cofree`.
    pub dir: PathBuf,
    /// Start a new file once the current one is larger than this (MiB). Default 256.
    pub max_file_mb: u64,
    /// Start a new file once the current one has been open this long (s; capped at a year).
    /// Default 900.
    pub max_file_s: f64,
    /// Messages the queue between the control thread and the writer holds; beyond it messages
    /// are dropped and counted. Default 4096 (about 20 s of all topics at 30 Hz).
    pub queue_capacity: usize,
    /// Close a chunk once it holds this much uncompressed data (KiB). Default 512.
    pub chunk_kb: u64,
    /// Close the open chunk (and write it to disk) at least this often (ms, at most one
    /// hour). Default 500.
    pub flush_interval_ms: u64,
    /// zstd level of the chunks (1..=19; 0: zstd's default, 3; others are refused).
    /// Default 3.
    pub zstd_level: u32,
    /// `fdatasync` the file after each chunk flush, so that a power loss also loses at most
    /// one flush interval. Default true.
    pub fsync: bool,
    /// `[log.live]`: the live view over the Foxglove WebSocket protocol (off by default).
    pub live: LiveConfig,
    /// Rate of the 3D scene for Foxglove (`/cofree/scene`, `/cofree/transforms`: the
    /// collision geometry coloured by clearance, the closest pair, the chosen plan), drawn
    /// off the control thread (Hz, at most 1000; 0: none). Default 10.
    pub scene_hz: f64,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            dir: PathBuf::from("/var/log/cofree"),
            max_file_mb: 256,
            max_file_s: 900.0,
            queue_capacity: 4096,
            chunk_kb: 512,
            flush_interval_ms: 500,
            zstd_level: 3,
            fsync: true,
            scene_hz: 10.0,
            live: LiveConfig::default(),
        }
    }
}

impl LogConfig {
    /// The shortest time between two scene updates (s; 0: no scene).
    pub fn scene_period_s(&self) -> f64 {
        if self.scene_hz > 0.0 {
            1.0 / self.scene_hz
        } else {
            0.0
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(LogError::Config(m.to_string()));
        if self.max_file_mb == 0 {
            return bad("max_file_mb must be > 0");
        }
        if !(self.max_file_s.is_finite() && self.max_file_s > 0.0) {
            return bad("max_file_s must be a positive number");
        }
        if self.queue_capacity == 0 {
            return bad("queue_capacity must be > 0");
        }
        if self.chunk_kb == 0 {
            return bad("chunk_kb must be > 0");
        }
        if self.flush_interval_ms == 0 || self.flush_interval_ms > 3_600_000 {
            return bad("flush_interval_ms must be in 1..=3600000");
        }
        if self.zstd_level > MAX_ZSTD_LEVEL {
            return bad("zstd_level must be in 0..=19 (0: zstd's default, 3)");
        }
        if !(self.scene_hz.is_finite() && (0.0..=1000.0).contains(&self.scene_hz)) {
            return bad("scene_hz must be in 0..=1000 (0: no scene)");
        }
        self.live.validate()?;
        Ok(())
    }
}

/// One topic to register at open.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicSpec {
    /// Topic name (e.g. [`crate::records::topics::DECISION`]).
    pub topic: String,
    /// Schema name (e.g. `cofree.DecisionRecord`, `foxglove.SceneUpdate`).
    pub schema_name: String,
    /// The schema: a JSON schema document (`jsonschema`), or a serialized protobuf
    /// `FileDescriptorSet` (`protobuf`).
    pub schema: Vec<u8>,
    /// `jsonschema` or `protobuf`.
    pub schema_encoding: String,
    /// The channel's message encoding: `json` or `protobuf`.
    pub message_encoding: String,
}

impl TopicSpec {
    /// A JSON topic with an explicit JSON schema.
    pub fn new(topic: &str, schema_name: &str, schema: &serde_json::Value) -> TopicSpec {
        TopicSpec {
            topic: topic.to_string(),
            schema_name: schema_name.to_string(),
            schema: schema.to_string().into_bytes(),
            schema_encoding: "jsonschema".into(),
            message_encoding: "json".into(),
        }
    }

    /// A JSON topic with the permissive schema `{"type":"object"}` (named after the topic).
    pub fn permissive(topic: &str) -> TopicSpec {
        TopicSpec {
            topic: topic.to_string(),
            schema_name: topic.trim_start_matches('/').replace('/', "."),
            schema: br#"{"type":"object"}"#.to_vec(),
            schema_encoding: "jsonschema".into(),
            message_encoding: "json".into(),
        }
    }

    /// A topic of a well-known Foxglove message type `M` (e.g.
    /// [`foxglove::schemas::SceneUpdate`]): its published protobuf schema, exactly as the
    /// `foxglove` crate ships it. Messages go in with [`McapLogger::log_encoded`].
    pub fn foxglove<M: foxglove::Encode>(topic: &str) -> TopicSpec {
        let schema = M::get_schema();
        TopicSpec {
            topic: topic.to_string(),
            schema_name: schema.as_ref().map_or_else(String::new, |s| s.name.clone()),
            schema: schema.as_ref().map_or_else(Vec::new, |s| s.data.to_vec()),
            schema_encoding: schema.map_or_else(String::new, |s| s.encoding),
            message_encoding: M::get_message_encoding(),
        }
    }

    /// A JSON topic (whose messages [`McapLogger::log`] serializes).
    pub fn is_json(&self) -> bool {
        self.message_encoding == "json"
    }
}

/// A file attached to every log file (URDF, config).
#[derive(Clone, Debug, PartialEq)]
pub struct AttachmentSpec {
    /// Name (e.g. `piper_dual.urdf`).
    pub name: String,
    /// Media type (e.g. `application/xml`, `application/toml`).
    pub media_type: String,
    /// The bytes.
    pub data: Vec<u8>,
}

/// What every log file starts with: topics, metadata records and attachments.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogSetup {
    /// The topics, in registration order.
    pub topics: Vec<TopicSpec>,
    /// Metadata records by name (e.g. `"cofree"` -> version, config TOML text, model sha).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments.
    pub attachments: Vec<AttachmentSpec>,
    /// Messages written at the start of every file, after the attachments (encoded, by
    /// topic): what a viewer needs once per file, such as the arms' visual meshes.
    pub file_start: Vec<(String, Vec<u8>)>,
    /// Topic of the `log_dropped` warning events (an [`crate::records::EventRecord`]);
    /// `None`: [`crate::records::topics::EVENT`] when registered, else no event.
    pub drop_event_topic: Option<String>,
    /// A live view every message is also sent to, from the writer thread (its channels in
    /// the order of `topics`: [`LiveView::start`] with the same topics).
    pub live: Option<LiveTee>,
}

impl LogSetup {
    /// Every topic of [`crate::records::topics::ALL`] with its real schema, then the
    /// Foxglove topics ([`crate::records::topics::FOXGLOVE`]), no metadata.
    pub fn cofree() -> LogSetup {
        let mut topics = schemas::cofree_topics();
        topics.extend(schemas::foxglove_topics());
        LogSetup {
            topics,
            ..LogSetup::default()
        }
    }

    /// Adds (or replaces) a metadata record.
    pub fn with_metadata(mut self, name: &str, entries: BTreeMap<String, String>) -> LogSetup {
        self.metadata.insert(name.to_string(), entries);
        self
    }

    /// Adds an attachment.
    pub fn with_attachment(mut self, name: &str, media_type: &str, data: Vec<u8>) -> LogSetup {
        self.attachments.push(AttachmentSpec {
            name: name.to_string(),
            media_type: media_type.to_string(),
            data,
        });
        self
    }

    /// The disk space the loss report at close needs (see [`RESERVE_BYTES`]): a file with
    /// every schema, metadata record and attachment (not the file-start messages, which that
    /// file leaves out), one event and the summary, which repeats the schemas and metadata.
    pub fn reserve_bytes(&self) -> usize {
        let schemas: usize = self.topics.iter().map(|t| t.schema.len() + 64).sum();
        let metadata: usize = self
            .metadata
            .iter()
            .map(|(k, m)| k.len() + m.iter().map(|(a, b)| a.len() + b.len() + 8).sum::<usize>())
            .sum();
        let attachments: usize = self
            .attachments
            .iter()
            .map(|a| a.data.len() + a.name.len() + a.media_type.len() + 64)
            .sum();
        RESERVE_BYTES.max(2 * (schemas + metadata) + attachments + 16 * 1024)
    }

    /// Adds a message (encoded for `topic`, a registered topic) that every file starts with.
    pub fn with_file_start_message(mut self, topic: &str, data: Vec<u8>) -> LogSetup {
        self.file_start.push((topic.to_string(), data));
        self
    }

    /// Adds a topic (with [`TopicSpec::permissive`] for a permissive schema).
    pub fn with_topic(mut self, topic: TopicSpec) -> LogSetup {
        self.topics.push(topic);
        self
    }
}
