//! Key expressions: `<namespace>/<topic path>`, with each topic's message type in its Rust type.

use std::fmt;
use std::marker::PhantomData;

use ugrasp_msgs::{Clock, Message, MessageDefinition, ServiceDefinition};

use crate::ros2;

/// How a graph spells its keys: ugrasp's own (`<namespace>/<topic>`, the type in the encoding)
/// or ROS 2's over Zenoh (rmw_zenoh's keys, liveliness tokens and attachments).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum KeyLayout {
    /// `<namespace>/<topic path>`; the ROS 2 type name rides in the sample's encoding.
    #[default]
    Ugrasp,
    /// rmw_zenoh's: `<domain>/<ROS name>/<DDS type>/<type hash>`, with its tokens and attachments.
    Ros2 {
        /// `ROS_DOMAIN_ID`: the first chunk of every key.
        domain_id: u32,
    },
}

impl KeyLayout {
    /// The layout a name (`ugrasp`, `ros2`) and a domain id spell.
    pub fn parse(name: &str, domain_id: u32) -> Result<Self, String> {
        match name {
            "ugrasp" => Ok(Self::Ugrasp),
            "ros2" => Ok(Self::Ros2 { domain_id }),
            other => Err(format!("key layout '{other}' is not one of ugrasp, ros2")),
        }
    }

    /// The ROS 2 domain, in ROS 2's layout.
    pub fn domain_id(self) -> Option<u32> {
        match self {
            Self::Ugrasp => None,
            Self::Ros2 { domain_id } => Some(domain_id),
        }
    }

    /// The layout's name, as [`KeyLayout::parse`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ugrasp => "ugrasp",
            Self::Ros2 { .. } => "ros2",
        }
    }
}

/// Where one robot's graph lives: its namespace (e.g. `ugrasp/jaco`), the key layout, and the
/// topics remapped to other names (ROS 2's `-r from:=to`). Every key the system uses is
/// composed here.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Namespace {
    ns: String,
    layout: KeyLayout,
    /// Topic path → absolute ROS name (`camera/color/image_raw` → `/camera/camera/color/image_raw`).
    remaps: Vec<(String, String)>,
}

/// The namespace used when none is given.
pub const DEFAULT_NAMESPACE: &str = "ugrasp/jaco";

/// Checks a `/`-separated name: no empty chunk, no wildcard or reserved character.
fn check_chunks(what: &str, name: &str) -> Result<(), String> {
    for chunk in name.split('/') {
        if chunk.is_empty() {
            return Err(format!("{what} '{name}' has an empty chunk ('//')"));
        }
        if chunk.contains(['*', '$', '?', '#', '%']) || chunk.starts_with('@') {
            return Err(format!("{what} '{name}': chunk '{chunk}' holds a wildcard or reserved character"));
        }
    }
    Ok(())
}

impl Namespace {
    /// Checks and wraps a namespace in ugrasp's layout: `/`-separated chunks without wildcards,
    /// `@`, `$`, `?`, `#` or `%`.
    pub fn new(ns: &str) -> Result<Self, String> {
        let ns = ns.trim_matches('/');
        if ns.is_empty() {
            return Err("namespace is empty".into());
        }
        check_chunks("namespace", ns)?;
        Ok(Self { ns: ns.to_owned(), layout: KeyLayout::Ugrasp, remaps: Vec::new() })
    }

    /// The same namespace in another key layout.
    pub fn with_layout(self, layout: KeyLayout) -> Self {
        Self { layout, ..self }
    }

    /// The same namespace with `path` published and read under the absolute ROS name `to`.
    pub fn with_remap(mut self, path: &str, to: &str) -> Result<Self, String> {
        let path = path.trim_matches('/');
        let target = to.trim_matches('/');
        if path.is_empty() || target.is_empty() {
            return Err(format!("remap '{path}:={to}': both sides need a name"));
        }
        check_chunks("remap target", target)?;
        self.remaps.retain(|(p, _)| p != path);
        self.remaps.push((path.to_owned(), format!("/{target}")));
        Ok(self)
    }

    /// The same namespace with every `FROM:=TO` remap (ROS 2's syntax) applied.
    pub fn with_remaps<'a>(self, remaps: impl IntoIterator<Item = &'a str>) -> Result<Self, String> {
        remaps.into_iter().try_fold(self, |ns, rule| {
            let (from, to) = rule.split_once(":=").ok_or_else(|| {
                format!("remap '{rule}': expected FROM:=TO (e.g. camera/color/image_raw:=/camera/color/image_raw)")
            })?;
            ns.with_remap(from, to)
        })
    }

    /// The namespace as text (`ugrasp/jaco`).
    pub fn as_str(&self) -> &str {
        &self.ns
    }

    /// The key layout.
    pub fn layout(&self) -> KeyLayout {
        self.layout
    }

    /// The remaps, as (topic path, absolute ROS name).
    pub fn remaps(&self) -> &[(String, String)] {
        &self.remaps
    }

    /// The namespace as a ROS name: `/ugrasp/jaco`.
    pub fn ros_namespace(&self) -> String {
        format!("/{}", self.ns)
    }

    /// The fully qualified ROS name of a topic or service path: `/ugrasp/jaco/joint_states`,
    /// or what the path is remapped to.
    pub fn ros_name(&self, path: &str) -> String {
        let path = path.trim_start_matches('/');
        match self.remaps.iter().find(|(p, _)| p == path) {
            Some((_, to)) => to.clone(),
            None => format!("/{}/{path}", self.ns),
        }
    }

    /// The key a topic's samples of type `definition` go on: `<namespace>/<path>` in ugrasp's
    /// layout, `<domain>/<ROS name>/<DDS type>/<type hash>` in ROS 2's.
    pub fn data_key(&self, path: &str, definition: &MessageDefinition) -> String {
        match self.layout {
            KeyLayout::Ugrasp => self.key(path),
            KeyLayout::Ros2 { domain_id } => ros2::data_key(domain_id, &self.ros_name(path), definition),
        }
    }

    /// The key of a typed topic.
    pub fn topic_key<M: Message>(&self, topic: &Topic<M>) -> String {
        self.data_key(topic.path, M::DEFINITION)
    }

    /// The key a service of type `definition` is served on (rmw_zenoh's keys carry the
    /// service's type and hash, not its request's).
    pub fn service_key(&self, path: &str, definition: &ServiceDefinition) -> String {
        match self.layout {
            KeyLayout::Ugrasp => self.key(path),
            KeyLayout::Ros2 { domain_id } => ros2::service_key(domain_id, &self.ros_name(path), definition),
        }
    }

    /// The key expression of a path whatever its type: the key itself in ugrasp's layout, the
    /// path with any type and hash in ROS 2's. May hold wildcards (`node/*/status`).
    pub fn key(&self, path: &str) -> String {
        let name = self.ros_name(path);
        match self.layout {
            KeyLayout::Ugrasp => name.trim_start_matches('/').to_owned(),
            KeyLayout::Ros2 { domain_id } => format!("{domain_id}{name}/*/*"),
        }
    }

    /// The key expressions that match every key of the graph: the namespace's, and each
    /// remapped topic's.
    pub fn all(&self) -> Vec<String> {
        let under = match self.layout {
            KeyLayout::Ugrasp => format!("{}/**", self.ns),
            KeyLayout::Ros2 { domain_id } => format!("{domain_id}/{}/**", self.ns),
        };
        let mut keys = vec![under];
        keys.extend(self.remaps.iter().map(|(path, _)| self.key(path)));
        keys
    }

    /// The key a node publishes its status on (`*` for every node's).
    pub fn status_key(&self, node: &str) -> String {
        self.data_key(&status_topic(node), &ugrasp_msgs::NODE_STATUS)
    }

    /// The topic path of a key of this graph (remaps undone), if the key is one.
    pub fn strip(&self, key: &str) -> Option<String> {
        let name = self.name_of_key(key)?;
        if let Some((path, _)) = self.remaps.iter().find(|(_, to)| *to == name) {
            return Some(path.clone());
        }
        name.strip_prefix('/')?.strip_prefix(self.ns.as_str())?.strip_prefix('/').map(str::to_owned)
    }

    /// The ROS name a key stands for: `/<key>` in ugrasp's layout; in ROS 2's the key without
    /// its domain, type and hash (`None` when it is not a data key of the domain).
    pub fn name_of_key(&self, key: &str) -> Option<String> {
        match self.layout {
            KeyLayout::Ugrasp => Some(format!("/{key}")),
            KeyLayout::Ros2 { domain_id } => ros2::parse_data_key(domain_id, key).map(|k| k.name),
        }
    }

    /// The ROS 2 type a key names (ROS 2's layout only: ugrasp's puts it in the encoding).
    pub fn type_of_key(&self, key: &str) -> Option<String> {
        match self.layout {
            KeyLayout::Ugrasp => None,
            KeyLayout::Ros2 { domain_id } => ros2::parse_data_key(domain_id, key).map(|k| k.type_name),
        }
    }

    /// The liveliness key of a node in ugrasp's layout (ROS 2's node tokens are made by
    /// [`crate::ros2::Token`]).
    pub fn node_key(&self, node: &str) -> String {
        format!("{}/{NODE_PREFIX}/{node}", self.ns)
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.layout {
            KeyLayout::Ugrasp => f.write_str(&self.ns),
            KeyLayout::Ros2 { domain_id } => write!(f, "/{} (ROS 2, domain {domain_id})", self.ns),
        }
    }
}

impl Default for Namespace {
    fn default() -> Self {
        Self::new(DEFAULT_NAMESPACE).expect("the default namespace is valid")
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
        assert_eq!(ns.strip("robots/jaco1/joint_states").as_deref(), Some("joint_states"));
        assert_eq!(ns.strip("robots/jaco10/joint_states"), None);
        assert_eq!(ns.all(), ["robots/jaco1/**"]);
        for bad in ["", "a//b", "a/*", "a/@x", "a/b$", "a/b%c"] {
            assert!(Namespace::new(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_ros_2_layout_puts_domain_type_and_hash_around_the_ros_name() {
        let ns = Namespace::new("ugrasp/jaco").unwrap().with_layout(KeyLayout::Ros2 { domain_id: 3 });
        let key = ns.topic_key(&CLOCK);
        let hash = ugrasp_msgs::CLOCK.type_hash().unwrap();
        assert_eq!(key, format!("3/ugrasp/jaco/clock/rosgraph_msgs::msg::dds_::Clock_/{hash}"));
        assert_eq!(ns.strip(&key).as_deref(), Some("clock"));
        assert_eq!(ns.type_of_key(&key).as_deref(), Some("rosgraph_msgs/msg/Clock"));
        assert_eq!(ns.key("clock"), "3/ugrasp/jaco/clock/*/*");
        assert_eq!(ns.all(), ["3/ugrasp/jaco/**"]);
        // Another domain's key is not this graph's.
        assert_eq!(ns.strip(&key.replacen('3', "4", 1)), None);
        assert!(ns
            .status_key("*")
            .starts_with("3/ugrasp/jaco/node/*/status/ugrasp_msgs::msg::dds_::NodeStatus_/RIHS01_"));
        assert_eq!(KeyLayout::parse("ros2", 3), Ok(KeyLayout::Ros2 { domain_id: 3 }));
        assert!(KeyLayout::parse("dds", 0).unwrap_err().contains("ugrasp, ros2"));
    }

    #[test]
    fn a_remapped_topic_lives_under_its_absolute_name_in_either_layout() {
        let ns = Namespace::new("ugrasp/jaco")
            .unwrap()
            .with_remaps(["camera/color/image_raw:=/camera/camera/color/image_raw"])
            .unwrap();
        assert_eq!(ns.key("camera/color/image_raw"), "camera/camera/color/image_raw");
        assert_eq!(ns.strip("camera/camera/color/image_raw").as_deref(), Some("camera/color/image_raw"));
        assert_eq!(ns.all(), ["ugrasp/jaco/**", "camera/camera/color/image_raw"]);
        let ros = ns.with_layout(KeyLayout::Ros2 { domain_id: 0 });
        let key = ros.data_key("camera/color/image_raw", &ugrasp_msgs::IMAGE);
        assert!(key.starts_with("0/camera/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_"), "{key}");
        assert_eq!(ros.strip(&key).as_deref(), Some("camera/color/image_raw"));
        let bad = Namespace::default().with_remaps(["camera"]).unwrap_err();
        assert!(bad.contains("FROM:=TO"), "{bad}");
        assert!(Namespace::default().with_remaps(["a:=/b/*"]).is_err());
    }
}
