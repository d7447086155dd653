//! Reading MCAP recordings: messages in file order, streamed (memory grows with the largest
//! chunk, not the file), and what a file holds. A damaged or truncated file is read up to its
//! last complete chunk and the damage is reported; a file that is not MCAP is refused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

/// A message read back from a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// The MCAP topic, `/<key>`.
    pub topic: String,
    /// The Zenoh key it was recorded from.
    pub key: String,
    /// The namespace it was recorded in, if the file says.
    pub namespace: Option<String>,
    /// True when it was recorded in ROS 2's key layout (its topic is then its ROS name).
    pub ros2: bool,
    /// ROS 2 type name (the schema's name).
    pub type_name: String,
    /// Arrival time at the recorder (ns since the epoch).
    pub log_time: u64,
    /// Send time (ns since the epoch).
    pub publish_time: u64,
    /// The CDR bytes.
    pub data: Vec<u8>,
}

impl RecordedMessage {
    /// The topic's path under its recorded namespace (the whole key, or ROS name without its
    /// leading `/`, if there is none).
    pub fn path(&self) -> &str {
        let name = if self.ros2 { self.topic.trim_start_matches('/') } else { self.key.as_str() };
        match &self.namespace {
            Some(ns) => name.strip_prefix(ns.as_str()).and_then(|p| p.strip_prefix('/')).unwrap_or(name),
            None => name,
        }
    }
}

/// A recording that cannot be read at all.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct RecordingError {
    /// The file.
    pub path: String,
    /// What is wrong.
    pub reason: String,
}

/// An MCAP file on disk.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Where it is.
    pub path: PathBuf,
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

impl Recording {
    /// Opens a recording after checking that it is MCAP.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let path = path.as_ref().to_path_buf();
        let error = |reason: String| RecordingError { path: path.display().to_string(), reason };
        let mut file = File::open(&path).map_err(|e| error(format!("cannot open: {e}")))?;
        let mut magic = [0u8; 8];
        let read = file.read(&mut magic).map_err(|e| error(format!("cannot read: {e}")))?;
        if read < magic.len() || &magic != MAGIC {
            return Err(error(format!(
                "not an MCAP file: it starts with {:02x?} instead of the MCAP magic {:02x?}",
                &magic[..read],
                MAGIC
            )));
        }
        Ok(Self { path })
    }

    /// Streams the messages in file order.
    pub fn messages(&self) -> Result<Messages, RecordingError> {
        let file = File::open(&self.path).map_err(|e| RecordingError {
            path: self.path.display().to_string(),
            reason: format!("cannot open: {e}"),
        })?;
        // A chunk is checked whole before any of its messages is given out, so a chunk cut short
        // yields nothing rather than half its messages.
        let options = mcap::sans_io::LinearReaderOptions::default().with_prevalidate_chunk_crcs(true);
        Ok(Messages {
            inner: mcap::io::MessageReader::new_with_options(BufReader::with_capacity(1 << 20, file), options),
            path: self.path.clone(),
            count: 0,
            damage: None,
        })
    }

    /// What the file holds: per channel its type, count and times; chunks and compression from
    /// the summary when there is one.
    pub fn info(&self) -> Result<Info, RecordingError> {
        let size = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        let mut channels: BTreeMap<String, ChannelInfo> = BTreeMap::new();
        let mut messages = self.messages()?;
        for m in messages.by_ref() {
            let c = channels.entry(m.topic.clone()).or_insert_with(|| ChannelInfo {
                topic: m.topic.clone(),
                type_name: m.type_name.clone(),
                count: 0,
                bytes: 0,
                first: m.log_time,
                last: m.log_time,
            });
            c.count += 1;
            c.bytes += m.data.len() as u64;
            c.first = c.first.min(m.log_time);
            c.last = c.last.max(m.log_time);
        }
        let damage = messages.damage().map(str::to_owned);
        // The summary needs the whole file in memory: read it only for files of a sensible size.
        let summary = if damage.is_none() && size <= 1 << 30 {
            std::fs::read(&self.path).ok().and_then(|bytes| mcap::Summary::read(&bytes).ok().flatten())
        } else {
            None
        };
        let channels: Vec<ChannelInfo> = channels.into_values().collect();
        Ok(Info {
            path: self.path.clone(),
            size,
            messages: channels.iter().map(|c| c.count).sum(),
            start: channels.iter().map(|c| c.first).min(),
            end: channels.iter().map(|c| c.last).max(),
            chunks: summary.as_ref().map(|s| s.chunk_indexes.len()),
            compression: summary.as_ref().and_then(|s| {
                s.chunk_indexes.first().map(|c| {
                    if c.compression.is_empty() {
                        "none".into()
                    } else {
                        c.compression.clone()
                    }
                })
            }),
            summary_messages: summary.as_ref().and_then(|s| s.stats.as_ref().map(|st| st.message_count)),
            channels,
            damage,
        })
    }
}

/// Messages of a recording in file order; after the last, [`Messages::damage`] says whether
/// the file ended early.
pub struct Messages {
    inner: mcap::io::MessageReader<BufReader<File>>,
    path: PathBuf,
    count: u64,
    damage: Option<String>,
}

impl Messages {
    /// Why reading stopped before the file's proper end, if it did.
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }
}

impl Iterator for Messages {
    type Item = RecordedMessage;

    fn next(&mut self) -> Option<RecordedMessage> {
        if self.damage.is_some() {
            return None;
        }
        match self.inner.next()? {
            Ok(m) => {
                self.count += 1;
                let key = m
                    .channel
                    .metadata
                    .get("key")
                    .cloned()
                    .unwrap_or_else(|| m.channel.topic.trim_start_matches('/').to_owned());
                Some(RecordedMessage {
                    topic: m.channel.topic.clone(),
                    namespace: m.channel.metadata.get("namespace").cloned(),
                    ros2: m.channel.metadata.get("layout").is_some_and(|l| l == "ros2"),
                    key,
                    type_name: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.into_owned(),
                })
            }
            Err(e) => {
                self.damage = Some(format!(
                    "{}: damaged or truncated after {} complete messages ({e}); what came before is intact",
                    self.path.display(),
                    self.count
                ));
                None
            }
        }
    }
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// The topic, `/<key>`.
    pub topic: String,
    /// ROS 2 type name.
    pub type_name: String,
    /// Messages.
    pub count: u64,
    /// Payload bytes.
    pub bytes: u64,
    /// First log time (ns).
    pub first: u64,
    /// Last log time (ns).
    pub last: u64,
}

impl ChannelInfo {
    /// Mean rate over the channel's own span (Hz).
    pub fn rate_hz(&self) -> f64 {
        let span = (self.last - self.first) as f64 / 1e9;
        if self.count > 1 && span > 0.0 {
            (self.count - 1) as f64 / span
        } else {
            0.0
        }
    }
}

/// What a recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// The file.
    pub path: PathBuf,
    /// Its size (bytes).
    pub size: u64,
    /// Messages read.
    pub messages: u64,
    /// First log time (ns).
    pub start: Option<u64>,
    /// Last log time (ns).
    pub end: Option<u64>,
    /// Chunks, from the summary.
    pub chunks: Option<usize>,
    /// Chunk compression, from the summary.
    pub compression: Option<String>,
    /// The message count the summary's statistics give.
    pub summary_messages: Option<u64>,
    /// Per channel, by topic.
    pub channels: Vec<ChannelInfo>,
    /// Why reading stopped early, if it did.
    pub damage: Option<String>,
}

impl Info {
    /// Duration from the first to the last message (s).
    pub fn duration_s(&self) -> f64 {
        match (self.start, self.end) {
            (Some(a), Some(b)) => (b - a) as f64 / 1e9,
            _ => 0.0,
        }
    }
}
