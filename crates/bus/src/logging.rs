//! Logging helpers for nodes: a throttle for repeated warnings. (The processes install the
//! logger itself.)

/// Keeps a repeated warning from flooding the log: the first of each kind is let through,
/// then at most one per period, saying how many of that kind were held back.
#[derive(Debug)]
pub struct Throttle {
    period: std::time::Duration,
    kinds: std::collections::HashMap<String, (std::time::Instant, u64)>,
}

impl Throttle {
    /// A throttle letting one message of each kind through per `period`.
    pub fn new(period: std::time::Duration) -> Self {
        Self { period, kinds: std::collections::HashMap::new() }
    }

    /// The message to log now, if any; `kind` groups messages that differ only in detail.
    pub fn pass(&mut self, kind: &str, message: String) -> Option<String> {
        let now = std::time::Instant::now();
        match self.kinds.get_mut(kind) {
            Some((at, held)) if now.duration_since(*at) < self.period => {
                *held += 1;
                None
            }
            Some((at, held)) => {
                let n = std::mem::take(held);
                *at = now;
                Some(if n > 0 {
                    format!("{message} ({n} more like it in the last {:?})", self.period)
                } else {
                    message
                })
            }
            None => {
                self.kinds.insert(kind.to_owned(), (now, 0));
                Some(message)
            }
        }
    }
}

impl Default for Throttle {
    /// One line per kind every five seconds.
    fn default() -> Self {
        Self::new(std::time::Duration::from_secs(5))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_of_a_kind_are_held_back_until_the_period_ends() {
        let mut t = Throttle::new(std::time::Duration::from_millis(50));
        assert_eq!(t.pass("a", "a1".into()).as_deref(), Some("a1"));
        assert_eq!(t.pass("a", "a2".into()), None);
        assert_eq!(t.pass("b", "b1".into()).as_deref(), Some("b1"));
        assert_eq!(t.pass("a", "a3".into()), None);
        std::thread::sleep(std::time::Duration::from_millis(60));
        assert_eq!(t.pass("a", "a4".into()).as_deref(), Some("a4 (2 more like it in the last 50ms)"));
        assert_eq!(t.pass("b", "b2".into()).as_deref(), Some("b2"));
    }
}
