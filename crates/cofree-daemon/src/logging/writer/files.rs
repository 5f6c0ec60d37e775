//! The writer thread's files: opening, rotating, finishing, giving up after write errors,
//! and the disk-space reserve.

use super::*;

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

impl WriterThread {
    /// Creates the reserve file when it is missing (a warning when the disk has no room).
    pub(super) fn make_reserve(&mut self) {
        if self.reserve.is_some() || self.closing {
            return;
        }
        let path = self
            .cfg
            .dir
            .join(format!(".cofree-log-reserve-{}", std::process::id()));
        let bytes = self.setup.reserve_bytes();
        let r = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .and_then(|mut f| {
                f.write_all(&vec![0u8; bytes])?;
                f.sync_all()
            });
        match r {
            Ok(()) => self.reserve = Some(path),
            Err(e) => {
                tracing::warn!(
                    "mcap log: no room for the {bytes}-byte reserve in {}: {e}",
                    self.cfg.dir.display()
                );
                let _ = std::fs::remove_file(&path);
            }
        }
    }

    /// Frees the reserve.
    pub(super) fn drop_reserve(&mut self) {
        if let Some(p) = self.reserve.take()
            && let Err(e) = std::fs::remove_file(&p)
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!("mcap log: removing {}: {e}", p.display());
        }
    }

    /// Finalizes the current file and opens the next one.
    pub(super) fn rotate(&mut self) {
        self.finish_file();
        match self.open_file() {
            Ok(f) => self.file = Some(f),
            Err(e) => self.fail(&e),
        }
    }

    /// Records an error, abandons the current file (unfinalized, readable up to its last
    /// complete chunk; removed when none of its messages reached the disk), counts the
    /// messages of its open chunk as lost and schedules a new file after the back-off.
    pub(super) fn fail(&mut self, e: &LogError) {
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
    pub(super) fn forget_file(&self, path: &Path) {
        if let Err(e) = std::fs::remove_file(path)
            && e.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!("mcap log: removing the empty {}: {e}", path.display());
        }
        lock(&self.shared.files).retain(|p| p != path);
    }

    /// Writes the summary section and footer of the current file.
    pub(super) fn finish_file(&mut self) {
        let stats = self.stats_metadata();
        let Some(mut f) = self.file.take() else {
            return;
        };
        let mut r = Ok(());
        if self.closing {
            for m in &self.final_metadata {
                r = r.and_then(|_| f.writer.write_metadata(m).map_err(mcap_err(&f.path)));
            }
        }
        let r = r.and_then(|_| f.writer.write_metadata(&stats).map_err(mcap_err(&f.path)));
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
    pub(super) fn open_file(&mut self) -> Result<OpenFile> {
        self.open_file_with(true)
    }

    /// [`open_file`](Self::open_file), with or without the setup's file-start messages (the
    /// loss report at close leaves them out: it has only the reserve's room).
    pub(super) fn open_file_with(&mut self, start_messages: bool) -> Result<OpenFile> {
        #[cfg(test)]
        lock(&self.shared.open_attempts).push(Instant::now());
        let dir = &self.cfg.dir;
        std::fs::create_dir_all(dir).map_err(|source| LogError::Io {
            what: "creating",
            path: dir.clone(),
            source,
        })?;
        let mut when = since_epoch();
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
        match self.start_file(file, &path, start_messages) {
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
    pub(super) fn start_file(
        &mut self,
        file: File,
        path: &Path,
        start_messages: bool,
    ) -> Result<OpenFile> {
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
                .add_schema(&t.schema_name, &t.schema_encoding, &t.schema)
                .map_err(mcap_err(&path))?;
            let channel = writer
                .add_channel(schema, &t.topic, &t.message_encoding, &BTreeMap::new())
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
        let t = wall_ns();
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
        // the first message of each such topic in this file, at the time of the last message
        // written (the file before ends there), or now for the first file
        let mut sequence = vec![0; channels.len()];
        let start_time = if self.last_log_time > 0 {
            self.last_log_time
        } else {
            t
        };
        let start: &[(String, Vec<u8>)] = if start_messages {
            &self.setup.file_start
        } else {
            &[]
        };
        for (topic, data) in start {
            let Some(i) = self.setup.topics.iter().position(|s| &s.topic == topic) else {
                return Err(LogError::UnknownTopic(topic.clone()));
            };
            writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channels[i],
                        sequence: sequence[i],
                        log_time: start_time,
                        publish_time: start_time,
                    },
                    data,
                )
                .map_err(mcap_err(&path))?;
            sequence[i] += 1;
        }
        writer
            .write_metadata(&self.stats_metadata())
            .map_err(mcap_err(&path))?;
        writer.flush().map_err(mcap_err(&path))?;
        Ok(OpenFile {
            writer,
            sync,
            sequence,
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
