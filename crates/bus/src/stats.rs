//! Counters a node keeps about its traffic, published in its status.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use ugrasp_msgs::Counter;

/// Traffic and error counts of one node, shared by its publishers and subscribers.
#[derive(Debug, Default)]
pub struct NodeStats {
    received: AtomicU64,
    published: AtomicU64,
    decode_errors: AtomicU64,
    rejected: AtomicU64,
    last_error: Mutex<String>,
    counters: Mutex<BTreeMap<String, u64>>,
    /// Decode errors are logged at most once per key and period: a flood of bad payloads must
    /// not flood the log.
    log: Mutex<crate::Throttle>,
}

/// A snapshot of [`NodeStats`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StatsSnapshot {
    /// Messages received and decoded.
    pub received: u64,
    /// Messages published.
    pub published: u64,
    /// Payloads that did not decode.
    pub decode_errors: u64,
    /// Inputs refused after decoding.
    pub rejected: u64,
    /// The most recent error.
    pub last_error: String,
    /// Node-specific counters.
    pub counters: Vec<Counter>,
}

impl NodeStats {
    /// Counts one decoded message.
    pub fn count_received(&self) {
        self.received.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts one published message.
    pub fn count_published(&self) {
        self.published.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a payload on `key` that did not decode, remembering why, and logs it (throttled
    /// per key).
    pub fn count_decode_error(&self, key: &str, reason: String) {
        self.decode_errors.fetch_add(1, Ordering::Relaxed);
        if let Some(line) = self.log.lock().ok().and_then(|mut t| t.pass(key, format!("dropped {reason}"))) {
            tracing::warn!("{line}");
        }
        self.set_last_error(reason);
    }

    /// Counts an input refused after decoding (bad size, limits…), remembering why.
    pub fn count_rejected(&self, reason: String) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
        self.set_last_error(reason);
    }

    /// Records the most recent error.
    pub fn set_last_error(&self, reason: String) {
        if let Ok(mut last) = self.last_error.lock() {
            *last = reason;
        }
    }

    /// Adds `n` to a named counter.
    pub fn add(&self, name: &str, n: u64) {
        if let Ok(mut counters) = self.counters.lock() {
            *counters.entry(name.to_owned()).or_default() += n;
        }
    }

    /// Sets a named counter (a gauge).
    pub fn set(&self, name: &str, value: u64) {
        if let Ok(mut counters) = self.counters.lock() {
            counters.insert(name.to_owned(), value);
        }
    }

    /// The counts now.
    pub fn snapshot(&self) -> StatsSnapshot {
        StatsSnapshot {
            received: self.received.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
            decode_errors: self.decode_errors.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            last_error: self.last_error.lock().map(|s| s.clone()).unwrap_or_default(),
            counters: self
                .counters
                .lock()
                .map(|c| c.iter().map(|(name, value)| Counter { name: name.clone(), value: *value }).collect())
                .unwrap_or_default(),
        }
    }
}
