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

use super::time::{file_name, now_ns, now_since_epoch};
use super::{LogConfig, LogError, LogSetup, Result};
use crate::records::{EventRecord, topics};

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
    /// Write everything queued before, finalize the file, stop.
    Close,
}

/// First wait before a new file is tried after a write error; it doubles with every
/// failed try up to [`RETRY_MAX`].
pub const RETRY_MIN: Duration = Duration::from_millis(250);
/// Longest wait between two tries to open a new file after write errors.
pub const RETRY_MAX: Duration = Duration::from_secs(8);

/// Disk space the writer keeps in reserve (a hidden file `.cofree-log-reserve-<pid>` in the
/// log directory) so that, when the disk is still full at close, it can free it and write a
/// last small file with the loss report (`log_lost` event and counters).
pub const RESERVE_BYTES: usize = 64 * 1024;

/// Name of the metadata record with the logger's loss counters, written into every file
/// when it is opened and again just before it is finalized (see [`super`]).
pub const STATS_METADATA: &str = "cofree.log";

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
            if let Err(e) = serde_json::from_str::<serde_json::Value>(&t.schema) {
                return Err(LogError::BadTopic {
                    topic: t.topic.clone(),
                    message: format!("schema is not JSON: {e}"),
                });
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
                    reported_dropped: 0,
                    drop_topic,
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
        let handle = lock(&self.thread).take();
        if let Some(handle) = handle {
            // blocking send: waits for room in the queue; fails only if the thread is gone
            let _ = self.tx.send(Cmd::Close);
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

impl Write for CountingFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        #[cfg(test)]
        if self.shared.fail_writes.load(Ordering::Relaxed) {
            return Err(io::Error::from(io::ErrorKind::StorageFull));
        }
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
    format!("{}-{}", std::process::id(), now_ns())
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
            let cmd = self
                .rx
                .recv_timeout(deadline.saturating_duration_since(now));
            match cmd {
                Ok(Cmd::Msg {
                    topic,
                    log_time,
                    data,
                }) => {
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
                Ok(Cmd::Msg { .. }) => self.shared.drop_queue(1),
                Ok(Cmd::Flush(ack)) => {
                    let _ = ack.send(Err(LogError::Stopped));
                }
                Ok(Cmd::Close) => {}
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            }
        }
        self.report_drops();
        self.closing = true;
        if self.file.is_none() && self.episode.is_some() {
            self.report_loss_at_close();
        }
        self.finish_file();
        self.drop_reserve();
        if let Some(ep) = &self.episode {
            *lock(&self.shared.episodes) = (
                self.episodes + 1,
                self.degraded_s + ep.since.elapsed().as_secs_f64(),
            );
        }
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
                f.pending_since
                    .is_some_and(|p| now >= p + self.flush_interval()),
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
                    self.report_recovery();
                }
                Err(e) => self.fail(&e),
            }
        }
    }

    /// After a failure, once a new file is open: the `log_recovered` event (it clears
    /// `degraded` once its chunk is on disk).
    fn report_recovery(&mut self) {
        let (Some(ep), Some(topic)) = (&self.episode, self.drop_topic) else {
            return;
        };
        let lost = self
            .shared
            .dropped
            .load(Ordering::Relaxed)
            .saturating_sub(ep.dropped_before);
        let event = EventRecord {
            cycle: 0,
            level: "warn".into(),
            kind: "log_recovered".into(),
            message: format!(
                "log writing failed for {:.3} s ({}): {lost} log messages lost; {} dropped since start",
                ep.since.elapsed().as_secs_f64(),
                ep.first_error,
                self.shared.dropped.load(Ordering::Relaxed)
            ),
        };
        if let Ok(data) = serde_json::to_vec(&event) {
            self.write(topic, self.last_log_time.max(now_ns()), &data);
        }
        self.reported_dropped = self.shared.dropped.load(Ordering::Relaxed);
        // on disk now, or the failure goes on
        if let Err(e) = self.flush()
            && self.file.is_some()
        {
            self.fail(&e);
        }
    }

    /// Creates the reserve file when it is missing (a warning when the disk has no room).
    fn make_reserve(&mut self) {
        if self.reserve.is_some() || self.closing {
            return;
        }
        let path = self
            .cfg
            .dir
            .join(format!(".cofree-log-reserve-{}", std::process::id()));
        let r = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .and_then(|mut f| {
                f.write_all(&[0u8; RESERVE_BYTES])?;
                f.sync_all()
            });
        match r {
            Ok(()) => self.reserve = Some(path),
            Err(e) => {
                tracing::warn!(
                    "mcap log: no room for the {RESERVE_BYTES}-byte reserve in {}: {e}",
                    self.cfg.dir.display()
                );
                let _ = std::fs::remove_file(&path);
            }
        }
    }

    /// Frees the reserve.
    fn drop_reserve(&mut self) {
        if let Some(p) = self.reserve.take()
            && let Err(e) = std::fs::remove_file(&p)
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!("mcap log: removing {}: {e}", p.display());
        }
    }

    /// At close while writing still fails: frees the reserve and writes one last file with
    /// the `log_lost` event and the counters, so that the loss reaches `inspect`.
    fn report_loss_at_close(&mut self) {
        if self.reserve.is_none() {
            return;
        }
        self.drop_reserve();
        match self.open_file() {
            Ok(f) => self.file = Some(f),
            Err(e) => {
                tracing::error!("mcap log: no room for the loss report either: {e}");
                return;
            }
        }
        let (Some(ep), Some(topic)) = (&self.episode, self.drop_topic) else {
            return;
        };
        let total = self.shared.dropped.load(Ordering::Relaxed);
        let event = EventRecord {
            cycle: 0,
            level: "error".into(),
            kind: "log_lost".into(),
            message: format!(
                "log writing failed for {:.3} s until close ({}): {} log messages lost; {total} dropped since start",
                ep.since.elapsed().as_secs_f64(),
                ep.first_error,
                total.saturating_sub(ep.dropped_before)
            ),
        };
        self.reported_dropped = total;
        if let Ok(data) = serde_json::to_vec(&event) {
            self.write(topic, self.last_log_time.max(now_ns()), &data);
        }
    }

    /// Messages of the open chunk reached the file: they count as written, and a failure
    /// going on is over.
    fn made_durable(&mut self, n: u64) {
        self.shared.written.fetch_add(n, Ordering::Relaxed);
        if let Some(f) = self.file.as_mut() {
            f.durable += n;
        }
        if let Some(ep) = self.episode.take() {
            self.episodes += 1;
            self.degraded_s += ep.since.elapsed().as_secs_f64();
            self.backoff = RETRY_MIN;
            *lock(&self.shared.episodes) = (self.episodes, self.degraded_s);
            self.shared.degraded.store(false, Ordering::Relaxed);
            tracing::warn!(
                "mcap log: writing again after {:.3} s",
                ep.since.elapsed().as_secs_f64()
            );
            self.make_reserve();
        }
    }

    /// The loss counters, as written in the [`STATS_METADATA`] record.
    fn stats_metadata(&self) -> mcap::records::Metadata {
        let mut m = BTreeMap::new();
        let current = self
            .episode
            .as_ref()
            .map_or(0.0, |e| e.since.elapsed().as_secs_f64());
        let episodes = self.episodes + u64::from(self.episode.is_some());
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed).to_string();
        m.insert("run_id".into(), self.run_id.clone());
        m.insert("dropped".into(), load(&self.shared.dropped));
        m.insert("dropped_queue".into(), load(&self.shared.dropped_queue));
        m.insert("dropped_write".into(), load(&self.shared.dropped_write));
        m.insert("written".into(), load(&self.shared.written));
        m.insert("degraded_episodes".into(), episodes.to_string());
        m.insert(
            "degraded_s".into(),
            format!("{:.3}", self.degraded_s + current),
        );
        m.insert("wall_ns".into(), now_ns().to_string());
        mcap::records::Metadata {
            name: STATS_METADATA.into(),
            metadata: m,
        }
    }

    fn write(&mut self, topic: usize, log_time: u64, data: &[u8]) {
        let Some(f) = self.file.as_mut() else {
            self.shared.drop_write(1);
            return;
        };
        let (Some(&channel_id), Some(seq)) = (f.channels.get(topic), f.sequence.get_mut(topic))
        else {
            return;
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time,
            publish_time: log_time,
        };
        *seq = seq.wrapping_add(1);
        let before = f.pos.get();
        match f.writer.write_to_known_channel(&header, data) {
            Ok(()) => {
                self.last_log_time = self.last_log_time.max(log_time);
                // a full chunk is written out before the message goes into a new one
                let out = if f.pos.get() != before {
                    std::mem::take(&mut f.pending)
                } else {
                    0
                };
                f.pending += 1;
                if f.pending_since.is_none() || out > 0 {
                    f.pending_since = Some(Instant::now());
                }
                let rotate = f.pos.get() >= self.cfg.max_file_mb.saturating_mul(1 << 20);
                if out > 0 {
                    self.made_durable(out);
                }
                if rotate {
                    self.rotate();
                }
            }
            Err(source) => {
                self.shared.drop_write(1);
                let e = LogError::Mcap {
                    path: f.path.clone(),
                    source,
                };
                self.fail(&e);
            }
        }
    }

    /// Writes the `log_dropped` event when messages were dropped since the last one (not
    /// while a write failure goes on: `log_recovered` reports those).
    fn report_drops(&mut self) {
        let total = self.shared.dropped.load(Ordering::Relaxed);
        if total <= self.reported_dropped || self.file.is_none() || self.episode.is_some() {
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
                "{total} log messages dropped since start (+{}): queue full {}, write errors {}",
                total - self.reported_dropped,
                self.shared.dropped_queue.load(Ordering::Relaxed),
                self.shared.dropped_write.load(Ordering::Relaxed)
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
        let out = std::mem::take(&mut f.pending);
        let rotate = f.pos.get() >= self.cfg.max_file_mb.saturating_mul(1 << 20);
        if out > 0 || self.episode.is_some() {
            self.made_durable(out);
        }
        if rotate {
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
    /// complete chunk; removed when none of its messages reached the disk), counts the
    /// messages of its open chunk as lost and schedules a new file after the back-off.
    fn fail(&mut self, e: &LogError) {
        *lock(&self.shared.last_error) = Some(e.to_string());
        if let Some(f) = self.file.take() {
            self.shared.drop_write(f.pending);
            // no summary: the writer may be in a failed state; hand the stream back as is
            drop(f.writer.into_inner());
            drop(f.sync);
            if f.durable == 0 {
                self.forget_file(&f.path);
            }
        }
        match &self.episode {
            None => {
                tracing::error!(
                    "mcap log: {e}; dropping log messages, next try in {:?}",
                    RETRY_MIN
                );
                self.episode = Some(Episode {
                    since: Instant::now(),
                    dropped_before: self.shared.dropped.load(Ordering::Relaxed),
                    first_error: e.to_string(),
                });
                self.backoff = RETRY_MIN;
                self.shared.degraded.store(true, Ordering::Relaxed);
            }
            Some(_) => {
                self.backoff = (self.backoff * 2).min(RETRY_MAX);
                tracing::warn!("mcap log: {e}; next try in {:?}", self.backoff);
            }
        }
        *lock(&self.shared.episodes) = (self.episodes + 1, self.degraded_s);
        self.retry_at = Some(Instant::now() + self.backoff);
    }

    /// Deletes a file that holds no message and drops it from the list of files.
    fn forget_file(&self, path: &Path) {
        if let Err(e) = std::fs::remove_file(path)
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!("mcap log: removing the empty {}: {e}", path.display());
        }
        lock(&self.shared.files).retain(|p| p != path);
    }

    /// Writes the summary section and footer of the current file.
    fn finish_file(&mut self) {
        let stats = self.stats_metadata();
        let Some(mut f) = self.file.take() else {
            return;
        };
        let r = f.writer.write_metadata(&stats).map_err(mcap_err(&f.path));
        let r = r.and_then(|_| f.writer.finish().map_err(mcap_err(&f.path)));
        let pending = f.pending;
        let r = r.and_then(|_| {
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
        match r {
            Ok(()) => {
                if pending > 0 || self.episode.is_some() {
                    self.made_durable(pending);
                }
            }
            Err(e) => {
                tracing::error!("mcap log: finalizing: {e}");
                *lock(&self.shared.last_error) = Some(e.to_string());
                self.shared.drop_write(pending);
                if f.durable == 0 {
                    self.forget_file(&f.path);
                }
            }
        }
    }

    /// Creates a new file and writes its header, schemas, channels, metadata and attachments;
    /// a file that cannot be written that far is removed again.
    fn open_file(&mut self) -> Result<OpenFile> {
        #[cfg(test)]
        lock(&self.shared.open_attempts).push(Instant::now());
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
        match self.start_file(file, &path) {
            Ok(f) => {
                lock(&self.shared.files).push(path);
                Ok(f)
            }
            Err(e) => {
                self.forget_file(&path);
                Err(e)
            }
        }
    }

    /// Writes the head of a new file.
    fn start_file(&mut self, file: File, path: &Path) -> Result<OpenFile> {
        let path = path.to_path_buf();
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
            .library(format!(
                "cofree-daemon/{} {}",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let sink = CountingFile {
            file,
            pos: Rc::clone(&pos),
            #[cfg(test)]
            shared: Arc::clone(&self.shared),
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
        writer
            .write_metadata(&self.stats_metadata())
            .map_err(mcap_err(&path))?;
        writer.flush().map_err(mcap_err(&path))?;
        Ok(OpenFile {
            writer,
            sync,
            sequence: vec![0; channels.len()],
            channels,
            path,
            pos,
            opened: Instant::now(),
            pending_since: None,
            pending: 0,
            durable: 0,
        })
    }
}
