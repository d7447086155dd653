//! A recording session: every sample on some keys, from a live Zenoh session into MCAP files,
//! the network side only handing samples to a writer thread of its own, until a stop, a
//! duration or the first write error (a full disk: the file stays readable up to it).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::pubsub::type_name_of;
use crate::recorder::{RecordOptions, Recorder, Sample};
use crate::shutdown::Shutdown;

/// Where a recording stands, reported once a second.
#[derive(Debug, Clone, Copy)]
pub struct RecordProgress {
    /// Messages written.
    pub messages: u64,
    /// Bytes written.
    pub bytes: u64,
    /// Samples dropped because the writer's queue was full.
    pub dropped: u64,
    /// Time since the recording started.
    pub elapsed: Duration,
}

/// What a finished recording holds.
#[derive(Debug, Clone)]
pub struct RecordSummary {
    /// The files written, in order.
    pub files: Vec<PathBuf>,
    /// Messages written.
    pub messages: u64,
    /// Bytes written.
    pub bytes: u64,
    /// Samples received.
    pub received: u64,
    /// Samples dropped because the writer's queue was full (the disk fell behind).
    pub dropped: u64,
    /// How long it recorded.
    pub elapsed: Duration,
    /// Types recorded without a schema (none known for them).
    pub unknown_types: Vec<String>,
}

/// Records every sample on `keys` through `session` into the files of `options`, a writer
/// queue of `queue` samples between the network and the disk, until `shutdown`, `duration` or
/// the first write error (returned, with what the file keeps). `progress` hears the figures
/// once a second.
pub async fn record(
    session: &zenoh::Session,
    keys: &[String],
    options: RecordOptions,
    queue: usize,
    duration: Option<Duration>,
    shutdown: &Shutdown,
    progress: &mut dyn FnMut(&RecordProgress),
) -> anyhow::Result<RecordSummary> {
    let idle_flush = options.chunk_interval;
    let recorder = Recorder::create(options)?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Sample>(queue.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    let received = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for key in keys {
        let (tx, dropped, received) = (tx.clone(), dropped.clone(), received.clone());
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                received.fetch_add(1, Ordering::Relaxed);
                let log_time = ugrasp_msgs::Time::now().as_nanos();
                let publish_time = sample
                    .timestamp()
                    .and_then(|t| t.get_time().to_system_time().duration_since(std::time::UNIX_EPOCH).ok())
                    .map_or(log_time, |d| d.as_nanos() as u64);
                let sample = Sample {
                    key: sample.key_expr().as_str().to_owned(),
                    type_name: type_name_of(sample.encoding()),
                    data: sample.payload().to_bytes().into_owned(),
                    log_time,
                    publish_time,
                };
                if tx.try_send(sample).is_err() {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to '{key}': {e}"))?;
        subscribers.push(subscriber);
    }
    drop(tx);
    let written = Arc::new((AtomicU64::new(0), AtomicU64::new(0)));
    let writer_written = written.clone();
    // The first write error (a full disk, a removed drive) ends the recording: later writes
    // would only fail too, and the file must stay readable up to it.
    let (failed_tx, mut failed) = tokio::sync::mpsc::unbounded_channel::<String>();
    let writer = std::thread::spawn(move || -> (Recorder, Option<String>) {
        let mut recorder = recorder;
        loop {
            let result = match rx.recv_timeout(idle_flush) {
                Ok(sample) => recorder.write(&sample),
                // Quiet topics: the open chunk still reaches the disk every interval.
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => recorder.flush(),
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            };
            if let Err(e) = result {
                let _ = failed_tx.send(e.to_string());
                return (recorder, Some(e.to_string()));
            }
            writer_written.0.store(recorder.messages, Ordering::Relaxed);
            writer_written.1.store(recorder.bytes, Ordering::Relaxed);
        }
        (recorder, None)
    });
    let started = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let deadline = duration.map(|d| started + d);
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            Some(_) = failed.recv() => break,
            _ = async { match deadline { Some(d) => tokio::time::sleep_until(d.into()).await, None => std::future::pending().await } } => break,
            _ = tick.tick() => progress(&RecordProgress {
                messages: written.0.load(Ordering::Relaxed),
                bytes: written.1.load(Ordering::Relaxed),
                dropped: dropped.load(Ordering::Relaxed),
                elapsed: started.elapsed(),
            }),
        }
    }
    for subscriber in subscribers {
        let _ = subscriber.undeclare().await;
    }
    let (recorder, failure) = writer.join().map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
    let (messages, bytes, unknown_types) = (recorder.messages, recorder.bytes, recorder.unknown_types().to_vec());
    let current = recorder.current_file().display().to_string();
    if let Some(failure) = failure {
        // The summary may not fit either; the chunks written before stay readable.
        let summary = match recorder.finish() {
            Ok(_) => "with its summary".to_owned(),
            Err(e) => format!("without its summary ({e})"),
        };
        anyhow::bail!(
            "recording stopped: {failure}\n  {current} keeps what was written before it (up to {messages} messages), {summary}; \
             `ugrasp info {current}` reads them"
        );
    }
    Ok(RecordSummary {
        files: recorder.finish()?,
        messages,
        bytes,
        received: received.load(Ordering::Relaxed),
        dropped: dropped.load(Ordering::Relaxed),
        elapsed: started.elapsed(),
        unknown_types,
    })
}
