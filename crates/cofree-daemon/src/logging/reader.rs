//! [`LogReader`]: one MCAP file or a directory of rotated files, tolerant of an
//! unfinalized (crashed or still written) file.

use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, SeekFrom};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{LogError, Result};

/// One message as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct LogMessage {
    /// Topic.
    pub topic: Arc<str>,
    /// Log time (ns).
    pub log_time_ns: u64,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// The JSON bytes.
    pub data: Vec<u8>,
}

impl LogMessage {
    /// The message as a JSON value.
    pub fn json(&self) -> Result<serde_json::Value> {
        self.decode()
    }

    /// The message decoded as `T`.
    pub fn decode<T: DeserializeOwned>(&self) -> Result<T> {
        serde_json::from_slice(&self.data).map_err(|source| LogError::Json {
            topic: self.topic.to_string(),
            source,
        })
    }
}

/// A metadata record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogMetadata {
    /// Record name (e.g. `cofree`).
    pub name: String,
    /// Its entries.
    pub entries: BTreeMap<String, String>,
}

/// An attachment.
#[derive(Clone, Debug, PartialEq)]
pub struct LogAttachment {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Log time (ns).
    pub log_time_ns: u64,
    /// The bytes.
    pub data: Vec<u8>,
}

/// A topic no message has: `load` then reads a whole file for its metadata only.
const NO_MESSAGES: &str = "\0";

/// What one file holds (as far as it is readable).
struct FileContents {
    messages: Vec<LogMessage>,
    metadata: Vec<LogMetadata>,
    attachments: Vec<LogAttachment>,
}

/// A reader over one MCAP file or a directory of `*.mcap` files (sorted by name, which for
/// `cofree-YYYYmmdd-HHMMSS-NNN.mcap` is time order).
///
/// Files are read whole, one at a time. Within a file messages come in log-time order
/// (stable: equal times keep their file order); files follow each other in name order.
/// A file without its footer (crash, power loss, still being written) is read up to its
/// last complete record and counts as truncated ([`truncated`](Self::truncated)); in a
/// finalized file any damage is an error.
#[derive(Clone, Debug)]
pub struct LogReader {
    files: Vec<PathBuf>,
    finalized: Vec<bool>,
}

/// The per-topic message counts of a finalized file's Statistics record (`None` when its
/// summary has none); every topic with a channel appears, with 0 for a channel without
/// messages.
fn statistics_counts(path: &Path) -> Result<Option<BTreeMap<String, u64>>> {
    let buf = std::fs::read(path).map_err(|source| LogError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    })?;
    let mcap_err = |source| LogError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let Some(summary) = mcap::Summary::read(&buf).map_err(mcap_err)? else {
        return Ok(None);
    };
    let Some(stats) = summary.stats else {
        return Ok(None);
    };
    let mut out = BTreeMap::new();
    for (id, channel) in &summary.channels {
        if let Some(&n) = stats.channel_message_counts.get(id).filter(|n| **n > 0) {
            *out.entry(channel.topic.clone()).or_insert(0) += n;
        }
    }
    Ok(Some(out))
}

/// True when the file ends with the MCAP magic (its footer was written).
fn has_end_magic(path: &Path) -> Result<bool> {
    let io = |source| LogError::Io {
        what: "reading",
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let n = mcap::MAGIC.len() as u64;
    if len < 2 * n {
        return Ok(false);
    }
    f.seek(SeekFrom::Start(len - n)).map_err(io)?;
    let mut tail = vec![0; mcap::MAGIC.len()];
    f.read_exact(&mut tail).map_err(io)?;
    Ok(tail == mcap::MAGIC)
}

impl LogReader {
    /// Opens a file, or every `*.mcap` file of a directory (sorted by name). Reads only the
    /// files' last bytes (to tell finalized files from unfinalized ones).
    pub fn open(path: impl AsRef<Path>) -> Result<LogReader> {
        let path = path.as_ref();
        let io = |source| LogError::Io {
            what: "reading",
            path: path.to_path_buf(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(io)?;
        let mut files = Vec::new();
        if meta.is_dir() {
            for entry in std::fs::read_dir(path).map_err(io)? {
                let p = entry.map_err(io)?.path();
                if p.extension().is_some_and(|e| e == "mcap") && p.is_file() {
                    files.push(p);
                }
            }
            files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        } else {
            files.push(path.to_path_buf());
        }
        let finalized = files
            .iter()
            .map(|f| has_end_magic(f))
            .collect::<Result<Vec<_>>>()?;
        Ok(LogReader { files, finalized })
    }

    /// The files, in reading order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// True when a file lacks its footer (only its complete records are read).
    pub fn truncated(&self) -> bool {
        self.finalized.iter().any(|f| !f)
    }

    /// The files that lack their footer.
    pub fn truncated_files(&self) -> Vec<PathBuf> {
        self.files
            .iter()
            .zip(&self.finalized)
            .filter(|(_, f)| !**f)
            .map(|(p, _)| p.clone())
            .collect()
    }

    /// Every message of every file, in order.
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            reader: self,
            topic: None,
            next_file: 0,
            current: Vec::new().into_iter(),
        }
    }

    /// Every message as `(topic, log_time_ns, value)`.
    pub fn values(&self) -> impl Iterator<Item = Result<(Arc<str>, u64, serde_json::Value)>> + '_ {
        self.messages().map(|m| {
            let m = m?;
            let v = m.json()?;
            Ok((m.topic, m.log_time_ns, v))
        })
    }

    /// The messages of one topic.
    pub fn topic(&self, topic: &str) -> Messages<'_> {
        Messages {
            reader: self,
            topic: Some(topic.to_string()),
            next_file: 0,
            current: Vec::new().into_iter(),
        }
    }

    /// The messages of one topic decoded as `T`, as `(log_time_ns, T)`.
    pub fn read_typed<T: DeserializeOwned>(&self, topic: &str) -> TypedMessages<'_, T> {
        TypedMessages {
            inner: self.topic(topic),
            _t: PhantomData,
        }
    }

    /// The metadata records of the first file (every file of one logger repeats them).
    pub fn metadata(&self) -> Result<Vec<LogMetadata>> {
        match self.files.first() {
            Some(_) => Ok(self.load(0, Some(""))?.metadata),
            None => Ok(Vec::new()),
        }
    }

    /// The metadata records of every file, by file.
    pub fn files_metadata(&self) -> Result<Vec<(PathBuf, Vec<LogMetadata>)>> {
        (0..self.files.len())
            .map(|i| Ok((self.files[i].clone(), self.load(i, Some(""))?.metadata)))
            .collect()
    }

    /// Every metadata record of every file, by file, those written after messages (such as
    /// the writer's [`super::STATS_METADATA`] counters at finalization) included. Reads the
    /// whole files.
    pub fn all_metadata(&self) -> Result<Vec<(PathBuf, Vec<LogMetadata>)>> {
        (0..self.files.len())
            .map(|i| {
                Ok((
                    self.files[i].clone(),
                    self.load(i, Some(NO_MESSAGES))?.metadata,
                ))
            })
            .collect()
    }

    /// The attachments of the first file.
    pub fn attachments(&self) -> Result<Vec<LogAttachment>> {
        match self.files.first() {
            Some(_) => Ok(self.load(0, Some(""))?.attachments),
            None => Ok(Vec::new()),
        }
    }

    /// Per-topic message counts over all files: from each finalized file's MCAP Statistics
    /// record (its summary section; no message is decompressed), by reading the messages of
    /// a file that lacks its footer (it has no summary) or whose summary has no statistics.
    pub fn counts(&self) -> Result<BTreeMap<String, u64>> {
        let mut out = BTreeMap::new();
        for (i, path) in self.files.iter().enumerate() {
            if self.finalized[i]
                && let Some(counts) = statistics_counts(path)?
            {
                for (topic, n) in counts {
                    *out.entry(topic).or_insert(0) += n;
                }
                continue;
            }
            for m in self.load(i, None)?.messages {
                *out.entry(m.topic.to_string()).or_insert(0) += 1;
            }
        }
        Ok(out)
    }

    /// Reads file `i`: the messages of `topic` (all when `None`; none for `Some("")`, which
    /// stops at the first message), its metadata and attachments.
    fn load(&self, i: usize, topic: Option<&str>) -> Result<FileContents> {
        let path = &self.files[i];
        let finalized = self.finalized[i];
        let buf = std::fs::read(path).map_err(|source| LogError::Io {
            what: "reading",
            path: path.clone(),
            source,
        })?;
        let mut out = FileContents {
            messages: Vec::new(),
            metadata: Vec::new(),
            attachments: Vec::new(),
        };
        if !buf.starts_with(mcap::MAGIC) {
            if !finalized && mcap::MAGIC.starts_with(&buf) {
                return Ok(out); // crashed before the magic was complete
            }
            return Err(LogError::Corrupt {
                path: path.clone(),
                message: "not an MCAP file (bad magic)".into(),
            });
        }
        let records = if finalized {
            mcap::read::ChunkFlattener::new(&buf)
        } else {
            mcap::read::ChunkFlattener::new_with_options(
                &buf,
                mcap::read::Options::IgnoreEndMagic.into(),
            )
        };
        let records = records.map_err(|source| LogError::Mcap {
            path: path.clone(),
            source,
        })?;
        let mut channels: HashMap<u16, Arc<str>> = HashMap::new();
        let heads_only = topic == Some("");
        let mut data_end = false;
        for record in records {
            let record = match record {
                Ok(r) => r,
                Err(source) if finalized => {
                    return Err(LogError::Mcap {
                        path: path.clone(),
                        source,
                    });
                }
                // unfinalized: everything complete has been read
                Err(_) => break,
            };
            match record {
                mcap::records::Record::Channel(c) => {
                    channels.insert(c.id, Arc::from(c.topic.as_str()));
                }
                mcap::records::Record::Message { header, data } => {
                    if heads_only {
                        break;
                    }
                    let Some(t) = channels.get(&header.channel_id) else {
                        if finalized {
                            return Err(LogError::Corrupt {
                                path: path.clone(),
                                message: format!(
                                    "message on unknown channel {}",
                                    header.channel_id
                                ),
                            });
                        }
                        break;
                    };
                    if topic.is_none_or(|want| &**t == want) {
                        out.messages.push(LogMessage {
                            topic: Arc::clone(t),
                            log_time_ns: header.log_time,
                            sequence: header.sequence,
                            data: data.into_owned(),
                        });
                    }
                }
                mcap::records::Record::Metadata(m) => out.metadata.push(LogMetadata {
                    name: m.name,
                    entries: m.metadata,
                }),
                mcap::records::Record::Attachment { header, data, .. } => {
                    out.attachments.push(LogAttachment {
                        name: header.name,
                        media_type: header.media_type,
                        log_time_ns: header.log_time,
                        data: data.into_owned(),
                    })
                }
                mcap::records::Record::DataEnd(_) => {
                    data_end = true;
                    break;
                }
                _ => {}
            }
        }
        if finalized && !data_end && !heads_only {
            return Err(LogError::Corrupt {
                path: path.clone(),
                message: "finalized file without a data end record".into(),
            });
        }
        out.messages.sort_by_key(|m| m.log_time_ns);
        Ok(out)
    }
}

/// Iterator over messages, file after file (see [`LogReader::messages`]). A file that
/// cannot be read yields one error, then the next file follows.
pub struct Messages<'a> {
    reader: &'a LogReader,
    topic: Option<String>,
    next_file: usize,
    current: std::vec::IntoIter<LogMessage>,
}

impl Iterator for Messages<'_> {
    type Item = Result<LogMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(m) = self.current.next() {
                return Some(Ok(m));
            }
            if self.next_file >= self.reader.files.len() {
                return None;
            }
            let i = self.next_file;
            self.next_file += 1;
            match self.reader.load(i, self.topic.as_deref()) {
                Ok(c) => self.current = c.messages.into_iter(),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// Iterator over decoded messages of one topic (see [`LogReader::read_typed`]).
pub struct TypedMessages<'a, T> {
    inner: Messages<'a>,
    _t: PhantomData<fn() -> T>,
}

impl<T: DeserializeOwned> Iterator for TypedMessages<'_, T> {
    type Item = Result<(u64, T)>;

    fn next(&mut self) -> Option<Self::Item> {
        let m = match self.inner.next()? {
            Ok(m) => m,
            Err(e) => return Some(Err(e)),
        };
        Some(m.decode().map(|v| (m.log_time_ns, v)))
    }
}
