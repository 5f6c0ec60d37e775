//! [`McapLogger`]: the MCAP writer thread behind a bounded, never-blocking queue.

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TryRecvError, TrySendError};
use serde::Serialize;

use crate::clock::{since_epoch, wall_ns};
use crate::logging::time::file_name;
use crate::logging::{LogConfig, LogError, LogSetup, Result};
use crate::records::{EventRecord, topics};

mod files;
mod thread;

/// What the control side sends to the writer thread.
enum Cmd {
    /// A serialized message for the topic with this index.
    Msg {
        topic: usize,
        log_time: u64,
        data: Vec<u8>,
    },
    /// Write everything queued before, close the chunk, answer.
    Flush(Sender<Result<()>>),
    /// Write everything queued before, finalize the file (with these metadata records in its
    /// summary), stop.
    Close(Vec<mcap::records::Metadata>),
}

/// First wait before a new file is tried after a write error; it doubles with every
/// failed try up to [`RETRY_MAX`].
pub const RETRY_MIN: Duration = Duration::from_millis(250);
/// Longest wait between two tries to open a new file after write errors.
pub const RETRY_MAX: Duration = Duration::from_secs(8);

/// The least disk space the writer keeps in reserve (a hidden file
/// `.cofree-log-reserve-<pid>` in the log directory) so that, when the disk is still full at
/// close, it can free it and write a last small file with the loss report (`log_lost` event
/// and counters). It keeps more when that file needs more: twice the schemas and metadata
/// (a file has them at its head and in its summary) plus the attachments and 16 KiB
/// ([`LogSetup::reserve_bytes`](super::LogSetup::reserve_bytes)).
pub const RESERVE_BYTES: usize = 64 * 1024;

/// Name of the metadata record with the logger's loss counters, written into every file
/// when it is opened and again just before it is finalized (see [`super`]).
pub const STATS_METADATA: &str = "cofree.log";

/// Name of the metadata record with the control loop's latency percentiles (ms; keys
/// `<measure>.<n|p50_ms|p90_ms|p99_ms|p999_ms|max_ms>` for `period_error`, `step_time`,
/// `chunk_to_can`, `publish_to_can`, plus `cycles` and `overruns`), written by `cofreed run`
/// into the summary section of the last file when it stops
/// ([`McapLogger::close_with`]).
pub const LATENCY_METADATA: &str = "cofree.latency";

/// State shared by the logger handle and its writer thread.
#[derive(Default)]
struct Shared {
    /// Every dropped message (the sum of the two below).
    dropped: AtomicU64,
    /// Dropped at the queue (full, or the writer stopped).
    dropped_queue: AtomicU64,
    /// Dropped by the writer: no file open after an error, or lost with a chunk that could
    /// not be written.
    dropped_write: AtomicU64,
    written: AtomicU64,
    /// Writing has failed and has not yet succeeded again.
    degraded: AtomicBool,
    /// Degraded periods so far and their total length (s), the current one included.
    episodes: Mutex<(u64, f64)>,
    files: Mutex<Vec<PathBuf>>,
    last_error: Mutex<Option<String>>,
    /// Test hook: every write to a log file fails with "no space left on device".
    #[cfg(test)]
    fail_writes: AtomicBool,
    /// Test record: when each file was tried.
    #[cfg(test)]
    open_attempts: Mutex<Vec<Instant>>,
}

impl Shared {
    fn drop_queue(&self, n: u64) {
        self.dropped_queue.fetch_add(n, Ordering::Relaxed);
        self.dropped.fetch_add(n, Ordering::Relaxed);
    }

    fn drop_write(&self, n: u64) {
        self.dropped_write.fetch_add(n, Ordering::Relaxed);
        self.dropped.fetch_add(n, Ordering::Relaxed);
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// What [`McapLogger::close`] reports.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CloseReport {
    /// Every file this logger opened, in order.
    pub files: Vec<PathBuf>,
    /// Messages written (drop events included).
    pub written: u64,
    /// Messages dropped (queue full, writer down).
    pub dropped: u64,
    /// Of those, dropped at the queue (full, or the writer stopped).
    pub dropped_queue: u64,
    /// Of those, lost to write errors (no file open, or a chunk that could not be written).
    pub dropped_write: u64,
    /// Periods during which writing failed (see [`McapLogger::degraded`]).
    pub degraded_episodes: u64,
    /// Their total length (s).
    pub degraded_s: f64,
    /// The last IO or MCAP error of the writer thread, if any.
    pub last_error: Option<String>,
}

/// A non-blocking MCAP logger: [`log`](Self::log) serializes on the caller's thread and
/// queues; a dedicated thread (`cofree-log`) writes chunks, flushes them every
/// [`LogConfig::flush_interval_ms`], rotates files and finalizes them.
///
/// Back-pressure policy: when the queue ([`LogConfig::queue_capacity`]) is full the
/// message is **dropped**, [`dropped`](Self::dropped) counts it, and once the writer has
/// room again it writes a `warn` [`EventRecord`] (`kind = "log_dropped"`, message
/// `"<total> log messages dropped since start (+<new>): queue full"`) on the event topic.
///
/// Write errors (full or failing disk): the file in use is abandoned (readable up to its
/// last complete chunk; deleted if no message of it reached the disk, so no empty files
/// pile up), messages are dropped and counted ([`LogConfig`] has nothing to tune here), and
/// a new file is tried after [`RETRY_MIN`], doubling up to [`RETRY_MAX`] while it keeps
/// failing. Meanwhile [`degraded`](Self::degraded) is true (the daemon shows it as a status
/// flag). Once a file can be written again a `warn` event `kind = "log_recovered"` says for
/// how long writing failed and how many messages were lost, and every file carries the
/// running counters in its [`STATS_METADATA`] metadata record, so that `cofreed inspect`
/// reports them.
///
/// `McapLogger` is `Send + Sync`: share it behind an `Arc` between the control loop and the
/// other daemon threads. Dropping it closes it (like [`close`](Self::close)).
pub struct McapLogger {
    tx: Sender<Cmd>,
    pool: Receiver<Vec<u8>>,
    topics: Vec<String>,
    shared: Arc<Shared>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl McapLogger {
    /// Opens the first file in `cfg.dir` (created if missing) and starts the writer thread.
    /// Fails when the config or the topics are invalid or the first file cannot be created.
    pub fn open(cfg: &LogConfig, setup: LogSetup) -> Result<McapLogger> {
        cfg.validate()?;
        let mut seen = std::collections::BTreeSet::new();
        for t in &setup.topics {
            if !seen.insert(t.topic.as_str()) {
                return Err(LogError::BadTopic {
                    topic: t.topic.clone(),
                    message: "registered twice".into(),
                });
            }
            match (t.message_encoding.as_str(), t.schema_encoding.as_str()) {
                ("json", "jsonschema") => {
                    if let Err(e) = serde_json::from_slice::<serde_json::Value>(&t.schema) {
                        return Err(LogError::BadTopic {
                            topic: t.topic.clone(),
                            message: format!("schema is not JSON: {e}"),
                        });
                    }
                }
                ("protobuf", "protobuf") if !t.schema.is_empty() && !t.schema_name.is_empty() => {}
                (m, e) => {
                    return Err(LogError::BadTopic {
                        topic: t.topic.clone(),
                        message: format!(
                            "unsupported encoding: messages {m:?} with schema {e:?} (json with \
                             jsonschema, or protobuf with a named protobuf schema)"
                        ),
                    });
                }
            }
        }
        let topics: Vec<String> = setup.topics.iter().map(|t| t.topic.clone()).collect();
        let drop_topic = match &setup.drop_event_topic {
            Some(t) => Some(
                topics
                    .iter()
                    .position(|x| x == t)
                    .ok_or_else(|| LogError::UnknownTopic(t.clone()))?,
            ),
            None => topics.iter().position(|x| x == topics::EVENT),
        };
        let event_mirror = topics
            .iter()
            .position(|x| x == topics::EVENT)
            .zip(topics.iter().position(|x| x == topics::LOG));
        let (tx, rx) = crossbeam_channel::bounded(cfg.queue_capacity);
        let (pool_tx, pool_rx) = crossbeam_channel::bounded(cfg.queue_capacity);
        let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
        let shared = Arc::new(Shared::default());
        let thread_shared = Arc::clone(&shared);
        let cfg = cfg.clone();
        let handle = std::thread::Builder::new()
            .name("cofree-log".into())
            .spawn(move || {
                let mut w = WriterThread {
                    cfg,
                    setup,
                    rx,
                    pool: pool_tx,
                    shared: thread_shared,
                    file: None,
                    retry_at: None,
                    backoff: RETRY_MIN,
                    episode: None,
                    episodes: 0,
                    degraded_s: 0.0,
                    run_id: run_id(),
                    reserve: None,
                    closing: false,
                    final_metadata: Vec::new(),
                    reported_dropped: 0,
                    drop_topic,
                    event_mirror,
                    last_log_time: 0,
                };
                match w.open_file() {
                    Ok(f) => {
                        w.file = Some(f);
                        w.make_reserve();
                        let _ = ready_tx.send(Ok(()));
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                }
                w.run();
            })
            .map_err(|source| LogError::Io {
                what: "spawning the log thread for",
                path: PathBuf::new(),
                source,
            })?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = handle.join();
                return Err(e);
            }
            Err(_) => {
                let _ = handle.join();
                return Err(LogError::WriterPanicked);
            }
        }
        Ok(McapLogger {
            tx,
            pool: pool_rx,
            topics,
            shared,
            thread: Mutex::new(Some(handle)),
        })
    }

    /// Queues `msg` (serialized to JSON here, on the caller's thread, into a recycled buffer)
    /// for `topic` at `log_time_ns` (by convention ns since the Unix epoch, the time of the
    /// cycle it belongs to). Never blocks and does no IO.
    ///
    /// Errors: [`LogError::QueueFull`] or [`LogError::Stopped`] when the message was dropped
    /// (counted in [`dropped`](Self::dropped)); [`LogError::UnknownTopic`] and
    /// [`LogError::Json`] when it could not be encoded (not counted). The control loop may
    /// ignore all of them.
    pub fn log<T: Serialize + ?Sized>(&self, topic: &str, log_time_ns: u64, msg: &T) -> Result<()> {
        let index = self.topic_index(topic)?;
        let mut buf = self.pool.try_recv().unwrap_or_default();
        buf.clear();
        if let Err(source) = serde_json::to_writer(&mut buf, msg) {
            return Err(LogError::Json {
                topic: topic.to_string(),
                source,
            });
        }
        self.send(index, log_time_ns, buf)
    }

    /// Queues an already serialized JSON message (owned: no copy). Same policy as
    /// [`log`](Self::log); the bytes are not checked.
    pub fn log_json(&self, topic: &str, log_time_ns: u64, json: Vec<u8>) -> Result<()> {
        let index = self.topic_index(topic)?;
        self.send(index, log_time_ns, json)
    }

    /// Queues a message of a protobuf topic registered with [`TopicSpec::foxglove`](crate::logging::TopicSpec::foxglove)
    /// (encoded here, on the caller's thread, into a recycled buffer). Same policy as
    /// [`log`](Self::log); [`LogError::Encode`] when it could not be encoded (not counted).
    pub fn log_encoded<M: foxglove::Encode>(
        &self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let index = self.topic_index(topic)?;
        let mut buf = self.pool.try_recv().unwrap_or_default();
        buf.clear();
        if let Some(n) = msg.encoded_len() {
            buf.reserve(n);
        }
        if let Err(e) = msg.encode(&mut buf) {
            return Err(LogError::Encode {
                topic: topic.to_string(),
                message: e.to_string(),
            });
        }
        self.send(index, log_time_ns, buf)
    }

    fn topic_index(&self, topic: &str) -> Result<usize> {
        self.topics
            .iter()
            .position(|t| t == topic)
            .ok_or_else(|| LogError::UnknownTopic(topic.to_string()))
    }

    fn send(&self, topic: usize, log_time: u64, data: Vec<u8>) -> Result<()> {
        match self.tx.try_send(Cmd::Msg {
            topic,
            log_time,
            data,
        }) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.shared.drop_queue(1);
                Err(LogError::QueueFull)
            }
            Err(TrySendError::Disconnected(_)) => {
                self.shared.drop_queue(1);
                Err(LogError::Stopped)
            }
        }
    }

    /// Counts `n` messages dropped before they reached this logger (a queue in front of it
    /// was full), with the queue's own drops: they show in [`dropped`](Self::dropped), the
    /// `log_dropped` event and the file's counters.
    pub fn count_dropped(&self, n: u64) {
        if n > 0 {
            self.shared.drop_queue(n);
        }
    }

    /// Messages dropped so far (queue full, or the writer could not write).
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// True while the writer cannot write (from the first write error until a file has
    /// been written again): messages are being lost.
    pub fn degraded(&self) -> bool {
        self.shared.degraded.load(Ordering::Relaxed)
    }

    /// Test hook: make every write to the log files fail (a full disk) or work again.
    #[cfg(test)]
    pub(crate) fn inject_write_errors(&self, on: bool) {
        self.shared.fail_writes.store(on, Ordering::Relaxed);
    }

    /// Test record: when the writer tried to open each file.
    #[cfg(test)]
    pub(crate) fn open_attempts(&self) -> Vec<Instant> {
        lock(&self.shared.open_attempts).clone()
    }

    /// Messages that reached a file so far (in chunks written without error).
    pub fn written(&self) -> u64 {
        self.shared.written.load(Ordering::Relaxed)
    }

    /// Messages waiting in the queue.
    pub fn queued(&self) -> usize {
        self.tx.len()
    }

    /// The files opened so far, in order (the last one is being written).
    pub fn files(&self) -> Vec<PathBuf> {
        lock(&self.shared.files).clone()
    }

    /// The writer thread's last IO or MCAP error (it then drops messages and retries a new
    /// file with a growing delay, see [`RETRY_MIN`]).
    pub fn last_error(&self) -> Option<String> {
        lock(&self.shared.last_error).clone()
    }

    /// Waits until everything queued before has been written and the open chunk is on disk.
    /// Blocks (when the queue is full, and on IO): not for the control thread.
    pub fn flush(&self) -> Result<()> {
        let (ack_tx, ack_rx) = crossbeam_channel::bounded(1);
        self.tx
            .send(Cmd::Flush(ack_tx))
            .map_err(|_| LogError::Stopped)?;
        ack_rx.recv().map_err(|_| LogError::Stopped)?
    }

    /// Writes everything queued, finalizes the current file (summary section and footer)
    /// and stops the writer thread. Blocks until done; later `log` calls count as dropped.
    /// Calling it again returns the same report.
    pub fn close(&self) -> Result<CloseReport> {
        self.close_with(Vec::new())
    }

    /// [`close`](Self::close), writing `metadata` (name, key -> value) into the last file's
    /// summary section, beside the loss counters: what is only known at the end of a run
    /// (the loop's latency percentiles), where a reader finds it without reading the messages.
    pub fn close_with(
        &self,
        metadata: Vec<(String, BTreeMap<String, String>)>,
    ) -> Result<CloseReport> {
        let handle = lock(&self.thread).take();
        if let Some(handle) = handle {
            let records = metadata
                .into_iter()
                .map(|(name, metadata)| mcap::records::Metadata { name, metadata })
                .collect();
            // blocking send: waits for room in the queue; fails only if the thread is gone
            let _ = self.tx.send(Cmd::Close(records));
            if handle.join().is_err() {
                return Err(LogError::WriterPanicked);
            }
        }
        let stats = *lock(&self.shared.episodes);
        Ok(CloseReport {
            files: self.files(),
            written: self.written(),
            dropped: self.dropped(),
            dropped_queue: self.shared.dropped_queue.load(Ordering::Relaxed),
            dropped_write: self.shared.dropped_write.load(Ordering::Relaxed),
            degraded_episodes: stats.0,
            degraded_s: stats.1,
            last_error: self.last_error(),
        })
    }
}

impl Drop for McapLogger {
    fn drop(&mut self) {
        let _ = self.close();
    }
}

/// A file that counts its position, so that the MCAP writer never has to seek.
struct CountingFile {
    file: File,
    pos: Rc<Cell<u64>>,
    #[cfg(test)]
    shared: Arc<Shared>,
}

/// The file being written.
struct OpenFile {
    writer: mcap::Writer<CountingFile>,
    /// A second handle on the file, for `fdatasync`.
    sync: File,
    path: PathBuf,
    pos: Rc<Cell<u64>>,
    opened: Instant,
    /// MCAP channel id per topic index.
    channels: Vec<u16>,
    /// Next sequence number per topic index.
    sequence: Vec<u32>,
    /// When the first message of the open chunk was written.
    pending_since: Option<Instant>,
    /// Messages in the open chunk (lost if it cannot be written).
    pending: u64,
    /// Messages of this file in chunks that were written.
    durable: u64,
}

/// A period during which writing failed.
struct Episode {
    since: Instant,
    /// `Shared::dropped` when it began.
    dropped_before: u64,
    /// The error that began it.
    first_error: String,
}

/// An id of this logger (process id and start time), so that `inspect` tells the
/// counters of several daemon runs in one directory apart.
fn run_id() -> String {
    format!("{}-{}", std::process::id(), wall_ns())
}

const YEAR: Duration = Duration::from_secs(365 * 24 * 3600);

struct WriterThread {
    cfg: LogConfig,
    setup: LogSetup,
    rx: Receiver<Cmd>,
    pool: Sender<Vec<u8>>,
    shared: Arc<Shared>,
    file: Option<OpenFile>,
    /// When to try a new file after an error.
    retry_at: Option<Instant>,
    /// The wait before the next try after a failed one.
    backoff: Duration,
    /// The write failure going on, if any.
    episode: Option<Episode>,
    /// Finished degraded periods and their total length (s).
    episodes: u64,
    degraded_s: f64,
    run_id: String,
    /// The reserve file, while it exists.
    reserve: Option<PathBuf>,
    /// Close has begun: no new reserve.
    closing: bool,
    /// Metadata records for the last file's summary, given with [`Cmd::Close`].
    final_metadata: Vec<mcap::records::Metadata>,
    reported_dropped: u64,
    drop_topic: Option<usize>,
    /// The event topic and the `foxglove.Log` topic every event is mirrored to.
    event_mirror: Option<(usize, usize)>,
    last_log_time: u64,
}

fn mcap_err(path: &Path) -> impl FnOnce(mcap::McapError) -> LogError + '_ {
    move |source| LogError::Mcap {
        path: path.to_path_buf(),
        source,
    }
}
