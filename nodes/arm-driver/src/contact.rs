//! The contact watchdog: the arm halts a running trajectory when a node it depends on (the
//! planner that commands it, across a network that may split) has gone silent. Every node
//! publishes its status once a second, so silence longer than the timeout means the link or
//! the node is gone. Pure: the wall-clock time is passed in, in seconds from any origin.

use std::collections::BTreeMap;

/// Which nodes the arm needs while it moves, and when each was last heard.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    timeout_s: f64,
    /// Last status per required node; the start time until the first one.
    last_heard: BTreeMap<String, f64>,
}

impl Contact {
    /// Watches `required` from `now_s`, each allowed `timeout_s` of silence.
    pub fn new(required: &[String], timeout_s: f64, now_s: f64) -> Self {
        Self { timeout_s, last_heard: required.iter().map(|n| (n.clone(), now_s)).collect() }
    }

    /// A status of `node` arrived at `now_s`.
    pub fn heard(&mut self, node: &str, now_s: f64) {
        if let Some(t) = self.last_heard.get_mut(node) {
            *t = t.max(now_s);
        }
    }

    /// The reason to halt at `now_s`, naming the first silent node, or `None`.
    pub fn lost(&self, now_s: f64) -> Option<String> {
        self.last_heard.iter().find(|(_, &t)| now_s - t > self.timeout_s).map(|(node, &t)| {
            format!(
                "lost contact with '{node}': no status for {:.1} s (limit {:.1} s); arm halted",
                now_s - t,
                self.timeout_s
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_past_the_timeout_is_lost_contact_and_a_status_restores_it() {
        let mut c = Contact::new(&["planner".into(), "perception".into()], 2.5, 10.0);
        assert_eq!(c.lost(12.0), None);
        c.heard("planner", 12.0);
        c.heard("world", 100.0); // not watched: ignored
        let why = c.lost(12.6).expect("perception silent since 10.0");
        assert!(why.contains("'perception'") && why.contains("2.6 s"), "{why}");
        c.heard("perception", 12.7);
        assert_eq!(c.lost(13.0), None);
        assert!(c.lost(14.6).unwrap().contains("'planner'"));
        // A late-delivered old status does not move the time back.
        c.heard("planner", 11.0);
        assert!(c.lost(14.6).is_some());
        assert_eq!(Contact::new(&[], 2.5, 0.0).lost(1e9), None);
    }
}
