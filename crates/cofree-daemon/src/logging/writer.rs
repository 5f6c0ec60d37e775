//! [`McapLogger`]: the MCAP writer thread behind a bounded, never-blocking queue.

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TryRecvError, TrySendError};
use serde::Serialize;

use super::time::{file_name, now_ns, now_since_epoch};
use super::{LogConfig, LogError, LogSetup, Result};
use crate::records::{EventRecord, topics};

/// What the control side sends to the writer thread.
enum Cmd {
    /// A serialized message for the topic with this index.
    Msg { topic: usize, log_time: u64, data: Vec<u8> },
    /// Write everything queued before, close the chunk, answer.
    Flush(Sender<Result<()>>),
    /// Write everything queued before, finalize the file, stop.
    Close,
}

/// State shared by the logger handle and its writer thread.
#[derive(Default)]
struct Shared {
    dropped: AtomicU64,
    written: AtomicU64,
    files: Mutex<Vec<PathBuf>>,
    last_error: Mutex<Option<String>>,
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
            if let Err(e) = serde_json::from_str::<serde_json::Value>(&t.schema) {
                return Err(LogError::BadTopic {
                    topic: t.topic.clone(),
                    message: format!("schema is not JSON: {e}"),
                });
            }
        }
        let topics: Vec<String> = setup.topics.iter().map(|t| t.topic.clone()).collect();
        let drop_topic = match &setup.drop_event_topic {
            Some(t) => Some(topics.iter().position(|x| x == t).ok_or_else(|| LogError::UnknownTopic(t.clone()))?),
            None => topics.iter().position(|x| x == topics::EVENT),
        };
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
                    reported_dropped: 0,
                    drop_topic,
                    last_log_time: 0,
                };
                match w.open_file() {
                    Ok(f) => {
                        w.file = Some(f);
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

    fn topic_index(&self, topic: &str) -> Result<usize> {
        self.topics
            .iter()
            .position(|t| t == topic)
            .ok_or_else(|| LogError::UnknownTopic(topic.to_string()))
    }

    fn send(&self, topic: usize, log_time: u64, data: Vec<u8>) -> Result<()> {
        match self.tx.try_send(Cmd::Msg { topic, log_time, data }) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                Err(LogError::QueueFull)
            }
            Err(TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                Err(LogError::Stopped)
            }
        }
    }

    /// Messages dropped so far (queue full, or the writer could not write).
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Messages written so far.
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
    /// file every second).
    pub fn last_error(&self) -> Option<String> {
        lock(&self.shared.last_error).clone()
    }

    /// Waits until everything queued before has been written and the open chunk is on disk.
    /// Blocks (when the queue is full, and on IO): not for the control thread.
    pub fn flush(&self) -> Result<()> {
        let (ack_tx, ack_rx) = crossbeam_channel::bounded(1);
        self.tx.send(Cmd::Flush(ack_tx)).map_err(|_| LogError::Stopped)?;
        ack_rx.recv().map_err(|_| LogError::Stopped)?
    }

    /// Writes everything queued, finalizes the current file (summary section and footer)
    /// and stops the writer thread. Blocks until done; later `log` calls count as dropped.
    /// Calling it again returns the same report.
    pub fn close(&self) -> Result<CloseReport> {
        let handle = lock(&self.thread).take();
        if let Some(handle) = handle {
            // blocking send: waits for room in the queue; fails only if the thread is gone
            let _ = self.tx.send(Cmd::Close);
            if handle.join().is_err() {
                return Err(LogError::WriterPanicked);
            }
        }
        Ok(CloseReport {
            files: self.files(),
            written: self.written(),
            dropped: self.dropped(),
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
}

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos.set(self.pos.get() + n as u64);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for CountingFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        if pos == SeekFrom::Current(0) {
            return Ok(self.pos.get());
        }
        let p = self.file.seek(pos)?;
        self.pos.set(p);
        Ok(p)
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.pos.get())
    }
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
    reported_dropped: u64,
    drop_topic: Option<usize>,
    last_log_time: u64,
}

fn mcap_err(path: &Path) -> impl FnOnce(mcap::McapError) -> LogError + '_ {
    move |source| LogError::Mcap {
        path: path.to_path_buf(),
        source,
    }
}

impl WriterThread {
    fn flush_interval(&self) -> Duration {
        Duration::from_millis(self.cfg.flush_interval_ms)
    }

    fn max_age(&self) -> Duration {
        // capped at a year so that `Instant + max_age` cannot overflow
        Duration::try_from_secs_f64(self.cfg.max_file_s).map_or(YEAR, |d| d.min(YEAR))
    }

    fn run(&mut self) {
        loop {
            let now = Instant::now();
            let deadline = self.next_deadline(now);
            let cmd = self.rx.recv_timeout(deadline.saturating_duration_since(now));
            match cmd {
                Ok(Cmd::Msg { topic, log_time, data }) => {
                    self.write(topic, log_time, &data);
                    let _ = self.pool.try_send(data);
                    self.report_drops();
                }
                Ok(Cmd::Flush(ack)) => {
                    self.report_drops();
                    let r = self.flush();
                    if let Err(e) = &r
                        && self.file.is_some()
                    {
                        self.fail(e);
                    }
                    let _ = ack.send(r);
                }
                Ok(Cmd::Close) | Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {}
            }
            self.tick();
        }
        // everything queued before Close has been handled; late messages are dropped
        loop {
            match self.rx.try_recv() {
                Ok(Cmd::Msg { .. }) => {
                    self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                }
                Ok(Cmd::Flush(ack)) => {
                    let _ = ack.send(Err(LogError::Stopped));
                }
                Ok(Cmd::Close) => {}
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
        self.report_drops();
        self.finish_file();
    }

    fn next_deadline(&self, now: Instant) -> Instant {
        let mut d = now + self.flush_interval().max(Duration::from_millis(100));
        match &self.file {
            Some(f) => {
                if let Some(p) = f.pending_since {
                    d = d.min(p + self.flush_interval());
                }
                d = d.min(f.opened + self.max_age());
            }
            None => {
                if let Some(r) = self.retry_at {
                    d = d.min(r);
                }
            }
        }
        d
    }

    /// Time-driven work: chunk flush, rotation by age, retry after an error.
    fn tick(&mut self) {
        let now = Instant::now();
        let (flush_due, age_due) = match &self.file {
            Some(f) => (
                f.pending_since.is_some_and(|p| now >= p + self.flush_interval()),
                now >= f.opened + self.max_age(),
            ),
            None => (false, false),
        };
        if age_due {
            self.rotate();
        } else if flush_due && let Err(e) = self.flush() {
            self.fail(&e);
        }
        if self.file.is_none() && self.retry_at.is_some_and(|r| now >= r) {
            match self.open_file() {
                Ok(f) => {
                    self.file = Some(f);
                    self.retry_at = None;
                }
                Err(e) => self.fail(&e),
            }
        }
    }

    fn write(&mut self, topic: usize, log_time: u64, data: &[u8]) {
        let Some(f) = self.file.as_mut() else {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let (Some(&channel_id), Some(seq)) = (f.channels.get(topic), f.sequence.get_mut(topic)) else {
            return;
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time,
            publish_time: log_time,
        };
        *seq = seq.wrapping_add(1);
        match f.writer.write_to_known_channel(&header, data) {
            Ok(()) => {
                self.shared.written.fetch_add(1, Ordering::Relaxed);
                self.last_log_time = self.last_log_time.max(log_time);
                if f.pending_since.is_none() {
                    f.pending_since = Some(Instant::now());
                }
                if f.pos.get() >= self.cfg.max_file_mb.saturating_mul(1 << 20) {
                    self.rotate();
                }
            }
            Err(source) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                let e = LogError::Mcap {
                    path: f.path.clone(),
                    source,
                };
                self.fail(&e);
            }
        }
    }

    /// Writes the `log_dropped` event when messages were dropped since the last one.
    fn report_drops(&mut self) {
        let total = self.shared.dropped.load(Ordering::Relaxed);
        if total <= self.reported_dropped || self.file.is_none() {
            return;
        }
        let Some(topic) = self.drop_topic else {
            return;
        };
        let event = EventRecord {
            cycle: 0,
            level: "warn".into(),
            kind: "log_dropped".into(),
            message: format!(
                "{total} log messages dropped since start (+{}): queue full",
                total - self.reported_dropped
            ),
        };
        self.reported_dropped = total;
        if let Ok(data) = serde_json::to_vec(&event) {
            self.write(topic, self.last_log_time, &data);
        }
    }

    fn flush(&mut self) -> Result<()> {
        let fsync = self.cfg.fsync;
        let Some(f) = self.file.as_mut() else {
            return Err(LogError::Stopped);
        };
        f.writer.flush().map_err(mcap_err(&f.path))?;
        f.pending_since = None;
        if fsync {
            f.sync.sync_data().map_err(|source| LogError::Io {
                what: "syncing",
                path: f.path.clone(),
                source,
            })?;
        }
        if f.pos.get() >= self.cfg.max_file_mb.saturating_mul(1 << 20) {
            self.rotate();
        }
        Ok(())
    }

    /// Finalizes the current file and opens the next one.
    fn rotate(&mut self) {
        self.finish_file();
        match self.open_file() {
            Ok(f) => self.file = Some(f),
            Err(e) => self.fail(&e),
        }
    }

    /// Records an error, abandons the current file (unfinalized, readable up to its last
    /// complete chunk) and schedules a new one in a second.
    fn fail(&mut self, e: &LogError) {
        tracing::error!("mcap log: {e}");
        *lock(&self.shared.last_error) = Some(e.to_string());
        if let Some(f) = self.file.take() {
            // no summary: the writer may be in a failed state; hand the stream back as is
            drop(f.writer.into_inner());
        }
        self.retry_at = Some(Instant::now() + Duration::from_secs(1));
    }

    /// Writes the summary section and footer of the current file.
    fn finish_file(&mut self) {
        let Some(mut f) = self.file.take() else {
            return;
        };
        let r = f.writer.finish().map_err(mcap_err(&f.path)).and_then(|_| {
            let mut inner = f.writer.into_inner();
            inner.flush().map_err(|source| LogError::Io {
                what: "flushing",
                path: f.path.clone(),
                source,
            })?;
            if self.cfg.fsync {
                inner.file.sync_all().map_err(|source| LogError::Io {
                    what: "syncing",
                    path: f.path.clone(),
                    source,
                })?;
            }
            Ok(())
        });
        if let Err(e) = r {
            tracing::error!("mcap log: finalizing: {e}");
            *lock(&self.shared.last_error) = Some(e.to_string());
        }
    }

    /// Creates a new file and writes its header, schemas, channels, metadata and attachments.
    fn open_file(&mut self) -> Result<OpenFile> {
        let dir = &self.cfg.dir;
        std::fs::create_dir_all(dir).map_err(|source| LogError::Io {
            what: "creating",
            path: dir.clone(),
            source,
        })?;
        let mut when = now_since_epoch();
        let mut attempts = 0;
        let (file, path) = loop {
            let path = dir.join(file_name(when));
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(f) => break (f, path),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && attempts < 10_000 => {
                    attempts += 1;
                    when += Duration::from_millis(1);
                }
                Err(source) => {
                    return Err(LogError::Io {
                        what: "creating",
                        path,
                        source,
                    });
                }
            }
        };
        let sync = file.try_clone().map_err(|source| LogError::Io {
            what: "duplicating the handle of",
            path: path.clone(),
            source,
        })?;
        let pos = Rc::new(Cell::new(0));
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(self.cfg.zstd_level)
            .compression_threads(0)
            .chunk_size(Some(self.cfg.chunk_kb.saturating_mul(1024)))
            .disable_seeking(true)
            .library(format!("cofree-daemon/{} {}", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER));
        let sink = CountingFile {
            file,
            pos: Rc::clone(&pos),
        };
        let err = mcap_err(&path);
        let mut writer = options.create(sink).map_err(err)?;
        let mut channels = Vec::with_capacity(self.setup.topics.len());
        for t in &self.setup.topics {
            let schema = writer
                .add_schema(&t.schema_name, "jsonschema", t.schema.as_bytes())
                .map_err(mcap_err(&path))?;
            let channel = writer
                .add_channel(schema, &t.topic, "json", &BTreeMap::new())
                .map_err(mcap_err(&path))?;
            channels.push(channel);
        }
        for (name, entries) in &self.setup.metadata {
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: name.clone(),
                    metadata: entries.clone(),
                })
                .map_err(mcap_err(&path))?;
        }
        let t = now_ns();
        for a in &self.setup.attachments {
            writer
                .attach(&mcap::Attachment {
                    log_time: t,
                    create_time: t,
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    data: Cow::Borrowed(&a.data),
                })
                .map_err(mcap_err(&path))?;
        }
        writer.flush().map_err(mcap_err(&path))?;
        lock(&self.shared.files).push(path.clone());
        Ok(OpenFile {
            writer,
            sync,
            sequence: vec![0; channels.len()],
            channels,
            path,
            pos,
            opened: Instant::now(),
            pending_since: None,
        })
    }
}
