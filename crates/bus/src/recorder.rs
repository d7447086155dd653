//! Writing MCAP recordings: each sample with its ROS 2 schema (`ros2msg`, the full definition
//! with its dependencies), message encoding `cdr`, log and publish time, in zstd-compressed
//! chunks with a summary and indexes, so Foxglove and the ROS 2 tools read the files. Files
//! split by size or duration as `rosbag2` does.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::ros2;
use crate::topic::KeyLayout;

/// A sample to record.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Its full Zenoh key.
    pub key: String,
    /// Its ROS 2 type name, if the encoding said.
    pub type_name: Option<String>,
    /// The CDR bytes, as they came.
    pub data: Vec<u8>,
    /// When it arrived (ns since the epoch).
    pub log_time: u64,
    /// When it was sent (ns since the epoch); the arrival time where the sender did not say.
    pub publish_time: u64,
}

/// Where and how to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// The output file; with splitting, `NAME_0.mcap`, `NAME_1.mcap`, … beside it.
    pub path: PathBuf,
    /// Start a new file when this one holds this many bytes of messages.
    pub split_size: Option<u64>,
    /// Start a new file when this one spans this long.
    pub split_duration: Option<Duration>,
    /// Uncompressed chunk size (bytes).
    pub chunk_size: u64,
    /// A chunk is closed (and the file flushed) at least this often: what a crash of the
    /// recorder can lose.
    pub chunk_interval: Duration,
    /// The namespace the keys were recorded from, kept in the file's metadata for remapping.
    pub namespace: String,
    /// The key layout they were recorded in: in ROS 2's a channel's topic is the ROS name (as
    /// rosbag2 and Foxglove name it) and its type comes from the key when the sample's
    /// encoding names none.
    pub layout: KeyLayout,
}

impl RecordOptions {
    /// Options for one unsplit file with chunks of 4 MiB or 1 s, whichever comes first.
    pub fn new(path: impl Into<PathBuf>, namespace: &str) -> Self {
        Self {
            path: path.into(),
            split_size: None,
            split_duration: None,
            chunk_size: 4 << 20,
            chunk_interval: Duration::from_secs(1),
            namespace: namespace.into(),
            layout: KeyLayout::Ugrasp,
        }
    }

    fn split(&self) -> bool {
        self.split_size.is_some() || self.split_duration.is_some()
    }

    /// The name of file `index`.
    pub fn file_name(&self, index: usize) -> PathBuf {
        if !self.split() {
            return self.path.clone();
        }
        let stem = self.path.file_stem().and_then(|s| s.to_str()).unwrap_or("recording");
        self.path.with_file_name(format!("{stem}_{index}.mcap"))
    }
}

/// The MCAP metadata record naming what wrote a file and from which namespace.
pub const METADATA_NAME: &str = "ugrasp";

/// An error while recording, naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct RecordError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

/// An error with its causes, `: `-separated: the writer's "I/O error" says little without the
/// OS's "No space left on device" under it.
fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(&format!(": {c}"));
        cause = c.source();
    }
    text
}

/// Writes samples to MCAP files.
pub struct Recorder {
    options: RecordOptions,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: HashMap<String, u16>,
    index: usize,
    file_start: Option<u64>,
    file_bytes: u64,
    /// Log time of the open chunk's first message.
    chunk_start: Option<u64>,
    files: Vec<PathBuf>,
    /// Messages written, over all files.
    pub messages: u64,
    /// Payload bytes written, over all files.
    pub bytes: u64,
    unknown_types: Vec<String>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("options", &self.options).field("messages", &self.messages).finish()
    }
}

impl Recorder {
    /// Opens the first file.
    pub fn create(options: RecordOptions) -> Result<Self, RecordError> {
        let mut recorder = Self {
            options,
            writer: None,
            channels: HashMap::new(),
            index: 0,
            file_start: None,
            file_bytes: 0,
            chunk_start: None,
            files: Vec::new(),
            messages: 0,
            bytes: 0,
            unknown_types: Vec::new(),
        };
        recorder.open_next()?;
        Ok(recorder)
    }

    fn error(path: &Path, reason: impl std::fmt::Display) -> RecordError {
        RecordError { path: path.display().to_string(), reason: reason.to_string() }
    }

    fn open_next(&mut self) -> Result<(), RecordError> {
        let path = self.options.file_name(self.index);
        let file = File::create(&path).map_err(|e| Self::error(&path, format!("cannot create: {e}")))?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(self.options.chunk_size))
            .profile("ros2")
            .library(concat!("ugrasp ", env!("CARGO_PKG_VERSION")));
        let mut writer =
            mcap::Writer::with_options(BufWriter::new(file), options).map_err(|e| Self::error(&path, chain(&e)))?;
        let metadata = mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: BTreeMap::from([
                ("namespace".to_owned(), self.options.namespace.clone()),
                ("file_index".to_owned(), self.index.to_string()),
            ]),
        };
        writer.write_metadata(&metadata).map_err(|e| Self::error(&path, chain(&e)))?;
        self.writer = Some(writer);
        self.channels.clear();
        self.file_start = None;
        self.file_bytes = 0;
        self.files.push(path);
        Ok(())
    }

    fn close_current(&mut self) -> Result<(), RecordError> {
        if let Some(mut writer) = self.writer.take() {
            let path = self.files.last().cloned().unwrap_or_default();
            writer.finish().map_err(|e| Self::error(&path, chain(&e)))?;
        }
        Ok(())
    }

    /// The file being written.
    pub fn current_file(&self) -> &Path {
        self.files.last().map_or(self.options.path.as_path(), PathBuf::as_path)
    }

    /// Types seen without a registered schema (recorded with an empty schema).
    pub fn unknown_types(&self) -> &[String] {
        &self.unknown_types
    }

    /// Writes one sample, starting the next file first when a split limit is reached.
    pub fn write(&mut self, sample: &Sample) -> Result<(), RecordError> {
        let size_full = self.options.split_size.is_some_and(|limit| self.file_bytes >= limit);
        let time_full = match (self.options.split_duration, self.file_start) {
            (Some(d), Some(start)) => sample.log_time.saturating_sub(start) >= d.as_nanos() as u64,
            _ => false,
        };
        if (size_full || time_full) && self.file_bytes > 0 {
            self.close_current()?;
            self.index += 1;
            self.open_next()?;
        }
        let path = self.current_file().to_path_buf();
        let channel = match self.channels.get(&sample.key) {
            Some(&id) => id,
            None => {
                let id = self.add_channel(sample).map_err(|e| Self::error(&path, chain(&e)))?;
                self.channels.insert(sample.key.clone(), id);
                id
            }
        };
        let writer = self.writer.as_mut().ok_or_else(|| Self::error(&path, "already finished"))?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: (self.messages & 0xFFFF_FFFF) as u32,
            log_time: sample.log_time,
            publish_time: sample.publish_time,
        };
        writer.write_to_known_channel(&header, &sample.data).map_err(|e| Self::error(&path, chain(&e)))?;
        self.file_start.get_or_insert(sample.log_time);
        let chunk_start = *self.chunk_start.get_or_insert(sample.log_time);
        if sample.log_time.saturating_sub(chunk_start) >= self.options.chunk_interval.as_nanos() as u64 {
            self.flush()?;
        }
        self.file_bytes += sample.data.len() as u64;
        self.messages += 1;
        self.bytes += sample.data.len() as u64;
        Ok(())
    }

    /// Closes the open chunk and flushes the file: everything written so far survives a crash.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.chunk_start = None;
        let path = self.current_file().to_path_buf();
        match self.writer.as_mut() {
            Some(w) => w.flush().map_err(|e| Self::error(&path, chain(&e))),
            None => Ok(()),
        }
    }

    fn add_channel(&mut self, sample: &Sample) -> mcap::McapResult<u16> {
        let writer = self.writer.as_mut().expect("a file is open while recording");
        let read = match self.options.layout {
            KeyLayout::Ros2 { domain_id } => ros2::parse_data_key(domain_id, &sample.key),
            KeyLayout::Ugrasp => None,
        };
        let type_name = sample.type_name.clone().or_else(|| read.as_ref().map(|k| k.type_name.clone()));
        let registered = type_name.as_deref().and_then(ugrasp_msgs::lookup);
        let schema = match (registered, &type_name) {
            (Some(t), _) => writer.add_schema(t.definition.name, "ros2msg", t.definition.schema_text().as_bytes())?,
            (None, Some(name)) => {
                if !self.unknown_types.contains(name) {
                    self.unknown_types.push(name.clone());
                }
                writer.add_schema(name, "", &[])?
            }
            (None, None) => 0,
        };
        let metadata = BTreeMap::from([
            ("key".to_owned(), sample.key.clone()),
            ("namespace".to_owned(), self.options.namespace.clone()),
            ("layout".to_owned(), self.options.layout.name().to_owned()),
        ]);
        let topic = read.map_or_else(|| format!("/{}", sample.key), |k| k.name);
        writer.add_channel(schema, &topic, "cdr", &metadata)
    }

    /// Finishes the last file (summary, indexes, footer) and returns every file written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordError> {
        self.close_current()?;
        Ok(std::mem::take(&mut self.files))
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // A recorder dropped without `finish` (an error path) still leaves a readable file.
        let _ = self.close_current();
    }
}
