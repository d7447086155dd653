//! Key expressions: `<namespace>/<topic path>`, with each topic's message type in its Rust type.

use std::fmt;
use std::marker::PhantomData;

use ugrasp_msgs::{Clock, Message};

/// The namespace every key of one robot's graph lives under, e.g. `ugrasp/jaco`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Namespace(String);

/// The namespace used when none is given.
pub const DEFAULT_NAMESPACE: &str = "ugrasp/jaco";

impl Namespace {
    /// Checks and wraps a namespace: `/`-separated chunks without wildcards, `@`, `$`, `?` or `#`.
    pub fn new(ns: &str) -> Result<Self, String> {
        let ns = ns.trim_matches('/');
        if ns.is_empty() {
            return Err("namespace is empty".into());
        }
        for chunk in ns.split('/') {
            if chunk.is_empty() {
                return Err(format!("namespace '{ns}' has an empty chunk ('//')"));
            }
            if chunk.contains(['*', '$', '?', '#']) || chunk.starts_with('@') {
                return Err(format!("namespace '{ns}': chunk '{chunk}' holds a wildcard or reserved character"));
            }
        }
        Ok(Self(ns.to_owned()))
    }

    /// The namespace as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The full key of a topic path in this namespace.
    pub fn key(&self, path: &str) -> String {
        format!("{}/{}", self.0, path.trim_start_matches('/'))
    }

    /// The key of a typed topic in this namespace.
    pub fn topic_key<M>(&self, topic: &Topic<M>) -> String {
        self.key(topic.path)
    }

    /// The key expression that matches every key of the namespace.
    pub fn all(&self) -> String {
        self.key("**")
    }

    /// The liveliness key of a node.
    pub fn node_key(&self, node: &str) -> String {
        self.key(&format!("{NODE_PREFIX}/{node}"))
    }

    /// The key a node publishes its status on.
    pub fn status_key(&self, node: &str) -> String {
        self.key(&format!("{NODE_PREFIX}/{node}/status"))
    }

    /// The topic path of a full key in this namespace, if the key is in it.
    pub fn strip<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(self.0.as_str())?.strip_prefix('/')
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl Default for Namespace {
    fn default() -> Self {
        Self(DEFAULT_NAMESPACE.to_owned())
    }
}

/// The chunk under which node liveliness tokens and statuses live.
pub const NODE_PREFIX: &str = "node";

/// How a publisher behaves when the network cannot keep up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Wait rather than drop: images, plans and outcomes must arrive.
    Block,
    /// Drop under congestion: high-rate state where the next sample supersedes this one.
    Drop,
}

/// A topic: its path under the namespace, its message type and its delivery.
#[derive(Debug)]
pub struct Topic<M> {
    /// Path under the namespace, e.g. `camera/color/image_raw`.
    pub path: &'static str,
    /// Congestion behaviour of its publishers.
    pub delivery: Delivery,
    /// Nominal rate (Hz) for the topic table; 0 when event-driven.
    pub rate_hz: f64,
    _msg: PhantomData<fn() -> M>,
}

impl<M> Clone for Topic<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for Topic<M> {}

impl<M: Message> Topic<M> {
    /// A topic at `path` with the given delivery and nominal rate.
    pub const fn new(path: &'static str, delivery: Delivery, rate_hz: f64) -> Self {
        Self { path, delivery, rate_hz, _msg: PhantomData }
    }

    /// The same topic published with another delivery (e.g. blocking in a lockstep simulation).
    pub const fn with_delivery(self, delivery: Delivery) -> Self {
        Self { delivery, ..self }
    }

    /// The ROS 2 type name of its messages.
    pub fn type_name(&self) -> &'static str {
        M::DEFINITION.name
    }
}

/// Simulated time, published by the simulated world when the launch file says `sim_time`: the
/// node runtime's own topic (as `/clock` is rclcpp's), listed with the others in `ugrasp-interfaces`.
pub const CLOCK: Topic<Clock> = Topic::new("clock", Delivery::Block, 100.0);

/// The status topic of every node (the path carries the node name, so this is a pattern).
pub fn status_topic(node: &str) -> String {
    format!("{NODE_PREFIX}/{node}/status")
}

/// Delivery and rate of node statuses.
pub const STATUS_DELIVERY: Delivery = Delivery::Drop;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_are_checked_and_keys_composed() {
        let ns = Namespace::new("/robots/jaco1/").unwrap();
        assert_eq!(ns.topic_key(&CLOCK), "robots/jaco1/clock");
        assert_eq!(ns.node_key("planner"), "robots/jaco1/node/planner");
        assert_eq!(ns.strip("robots/jaco1/joint_states"), Some("joint_states"));
        assert_eq!(ns.strip("robots/jaco10/joint_states"), None);
        for bad in ["", "a//b", "a/*", "a/@x", "a/b$"] {
            assert!(Namespace::new(bad).is_err(), "{bad}");
        }
    }
}
