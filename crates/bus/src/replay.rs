//! Replay: a recording's messages published again on their keys, with their recorded timing
//! scaled by a rate, beside the recorder that wrote them.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use tracing::warn;
use zenoh::key_expr::{keyexpr, OwnedKeyExpr};

use crate::pubsub::{Bus, RawPublisher};
use crate::recording::{RecordedMessage, Recording};
use crate::shutdown::Shutdown;
use crate::topic::{Delivery, Namespace};

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Speed factor: 2 plays twice as fast.
    pub rate: f64,
    /// Only keys matching these key expressions (paths under the recorded namespace); all when
    /// empty.
    pub keys: Vec<String>,
    /// Start over at the end, until shutdown.
    pub repeat: bool,
    /// Skip this many seconds from the start.
    pub start_s: f64,
    /// Play at most this many seconds (of recording time).
    pub duration_s: Option<f64>,
    /// Wait this long before playing, instead of waiting for subscribers.
    pub delay_s: Option<f64>,
    /// Wait up to this long for a subscriber of the first key before playing.
    pub wait_for_subscribers_s: f64,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            rate: 1.0,
            keys: Vec::new(),
            repeat: false,
            start_s: 0.0,
            duration_s: None,
            delay_s: None,
            wait_for_subscribers_s: 5.0,
        }
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default)]
pub struct ReplayReport {
    /// Messages published.
    pub played: u64,
    /// Keys published on.
    pub keys: usize,
}

/// Publishes `recording` on `session` under `ns` (which may differ from the recorded one) until
/// it ends or `shutdown` fires. Damage in the file ends a pass with a warning, not an error.
pub async fn replay(
    session: &zenoh::Session,
    ns: &Namespace,
    recording: &Recording,
    options: &ReplayOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<ReplayReport> {
    anyhow::ensure!(
        options.rate > 0.0 && options.rate.is_finite(),
        "the replay rate must be a positive number, got {}",
        options.rate
    );
    let filters: Vec<OwnedKeyExpr> = options
        .keys
        .iter()
        .map(|k| OwnedKeyExpr::autocanonize(k.clone()).map_err(|e| anyhow::anyhow!("key '{k}': {e}")))
        .collect::<anyhow::Result<_>>()?;
    let selected = |m: &RecordedMessage| {
        filters.is_empty() || keyexpr::new(m.path()).is_ok_and(|path| filters.iter().any(|f| f.intersects(path)))
    };
    let bus = Bus::new(session.clone(), ns.clone());
    let mut publishers: HashMap<String, RawPublisher> = HashMap::new();
    let mut played = 0u64;
    let mut first_pass = true;
    'passes: loop {
        let mut messages = recording.messages()?;
        // The recording's first selected message, and (once playing) the log time and wall
        // time that line up.
        let mut origin: Option<u64> = None;
        let mut clock: Option<(u64, Instant)> = None;
        for m in messages.by_ref() {
            if !selected(&m) {
                continue;
            }
            let offset_s = m.log_time.saturating_sub(*origin.get_or_insert(m.log_time)) as f64 / 1e9;
            if offset_s < options.start_s {
                continue;
            }
            if options.duration_s.is_some_and(|d| offset_s > options.start_s + d) {
                break;
            }
            // The replayed namespace's key for the recorded type (ROS 2's layout names it).
            let key = match ugrasp_msgs::lookup(&m.type_name) {
                Some(t) => ns.data_key(m.path(), t.definition),
                None => ns.key(m.path()),
            };
            if !publishers.contains_key(&key) {
                let publisher = bus.raw_publisher(key.clone(), &m.type_name, Delivery::Block).await?;
                if first_pass && publishers.is_empty() {
                    ready_for_subscribers(&publisher, &key, options, shutdown).await;
                }
                publishers.insert(key.clone(), publisher);
            }
            let (t0, wall0) = *clock.get_or_insert_with(|| (m.log_time, Instant::now()));
            let due = wall0 + Duration::from_secs_f64(m.log_time.saturating_sub(t0) as f64 / 1e9 / options.rate);
            tokio::select! {
                _ = shutdown.wait() => break 'passes,
                _ = tokio::time::sleep_until(due.into()) => {}
            }
            publishers[&key].put_bytes(m.data).await?;
            played += 1;
        }
        if let Some(damage) = messages.damage() {
            warn!("replay: {damage}");
        }
        first_pass = false;
        if !options.repeat || shutdown.is_fired() {
            break;
        }
    }
    let report = ReplayReport { played, keys: publishers.len() };
    drop(publishers);
    Ok(report)
}

/// Waits for the delay, or until a subscriber matches `publisher` (at most the wait).
async fn ready_for_subscribers(publisher: &RawPublisher, key: &str, options: &ReplayOptions, shutdown: &Shutdown) {
    if let Some(d) = options.delay_s {
        tokio::select! { _ = shutdown.wait() => {}, _ = tokio::time::sleep(Duration::from_secs_f64(d)) => {} }
        return;
    }
    let wait_s = options.wait_for_subscribers_s;
    let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
    while Instant::now() < deadline && !shutdown.is_fired() {
        if publisher.has_subscribers().await {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    warn!("replay: no subscriber on '{key}' after {wait_s} s: playing anyway");
}
