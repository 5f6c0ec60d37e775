//! The writer thread's loop: commands, flushes, deadlines, loss accounting and metadata.

use super::*;

impl WriterThread {
    pub(super) fn flush_interval(&self) -> Duration {
        Duration::from_millis(self.cfg.flush_interval_ms)
    }

    pub(super) fn max_age(&self) -> Duration {
        // capped at a year so that `Instant + max_age` cannot overflow
        Duration::try_from_secs_f64(self.cfg.max_file_s).map_or(YEAR, |d| d.min(YEAR))
    }

    pub(super) fn run(&mut self) {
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
                Ok(Cmd::Close(meta)) => {
                    self.final_metadata = meta;
                    break;
                }
                Err(RecvTimeoutError::Disconnected) => break,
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
                Ok(Cmd::Close(_)) => {}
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

    pub(super) fn next_deadline(&self, now: Instant) -> Instant {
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
    pub(super) fn tick(&mut self) {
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
    pub(super) fn report_recovery(&mut self) {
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
            self.write(topic, self.last_log_time.max(wall_ns()), &data);
        }
        self.reported_dropped = self.shared.dropped.load(Ordering::Relaxed);
        // on disk now, or the failure goes on
        if let Err(e) = self.flush()
            && self.file.is_some()
        {
            self.fail(&e);
        }
    }

    /// At close while writing still fails: frees the reserve and writes one last file with
    /// the `log_lost` event and the counters, so that the loss reaches `inspect`.
    pub(super) fn report_loss_at_close(&mut self) {
        if self.reserve.is_none() {
            return;
        }
        self.drop_reserve();
        match self.open_file_with(false) {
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
            self.write(topic, self.last_log_time.max(wall_ns()), &data);
        }
    }

    /// Messages of the open chunk reached the file: they count as written, and a failure
    /// going on is over.
    pub(super) fn made_durable(&mut self, n: u64) {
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
    pub(super) fn stats_metadata(&self) -> mcap::records::Metadata {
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
        m.insert("wall_ns".into(), wall_ns().to_string());
        mcap::records::Metadata {
            name: STATS_METADATA.into(),
            metadata: m,
        }
    }

    /// Writes one message; a written event is mirrored to the `foxglove.Log` topic when that
    /// is registered (the mirror is a view of the event: it is not counted, written or lost).
    /// Every message also goes to the live view, when there is one (whether or not the
    /// disk takes it).
    pub(super) fn write(&mut self, topic: usize, log_time: u64, data: &[u8]) {
        if let Some(live) = &self.setup.live {
            live.0.tee(topic, log_time, data);
        }
        let written = self.write_one(topic, log_time, data, true);
        if let Some((event, log)) = self.event_mirror
            && event == topic
            && let Some(bytes) = foxglove_log(data, log_time)
        {
            if let Some(live) = &self.setup.live {
                live.0.tee(log, log_time, &bytes);
            }
            if written {
                self.write_one(log, log_time, &bytes, false);
            }
        }
    }

    /// Writes one message into the open file; whether it went in. `counted`: it counts as a
    /// message (pending until its chunk is on disk, dropped when it cannot be written).
    fn write_one(&mut self, topic: usize, log_time: u64, data: &[u8], counted: bool) -> bool {
        let Some(f) = self.file.as_mut() else {
            if counted {
                self.shared.drop_write(1);
            }
            return false;
        };
        let (Some(&channel_id), Some(seq)) = (f.channels.get(topic), f.sequence.get_mut(topic))
        else {
            return false;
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
                f.pending += u64::from(counted);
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
                true
            }
            Err(source) => {
                if counted {
                    self.shared.drop_write(1);
                }
                let e = LogError::Mcap {
                    path: f.path.clone(),
                    source,
                };
                self.fail(&e);
                false
            }
        }
    }

    /// Writes the `log_dropped` event when messages were dropped since the last one (not
    /// while a write failure goes on: `log_recovered` reports those).
    pub(super) fn report_drops(&mut self) {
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

    pub(super) fn flush(&mut self) -> Result<()> {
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
}

/// An [`EventRecord`] (JSON) as a `foxglove.Log` message (protobuf): its level, and
/// `kind: message` as the text, stamped with the log time; None when it does not parse.
fn foxglove_log(event_json: &[u8], log_time: u64) -> Option<Vec<u8>> {
    use foxglove::Encode;
    use foxglove::schemas::{Log, Timestamp, log::Level};
    let e: EventRecord = serde_json::from_slice(event_json).ok()?;
    let level = match e.level.as_str() {
        "debug" => Level::Debug,
        "info" => Level::Info,
        "warn" => Level::Warning,
        "error" => Level::Error,
        "fatal" => Level::Fatal,
        _ => Level::Unknown,
    };
    let msg = Log {
        timestamp: Some(Timestamp::new(
            (log_time / 1_000_000_000) as u32,
            (log_time % 1_000_000_000) as u32,
        )),
        level: level as i32,
        message: format!("{}: {}", e.kind, e.message),
        name: format!("cofreed (cycle {})", e.cycle),
        file: String::new(),
        line: 0,
    };
    let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(64));
    msg.encode(&mut buf).ok()?;
    Some(buf)
}
