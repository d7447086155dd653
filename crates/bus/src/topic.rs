//! Key expressions: `<namespace>/<topic path>`, with each topic's message type in its Rust type.

use std::fmt;
use std::marker::PhantomData;

use ugrasp_msgs::{
    CameraInfo, Clock, ExecutionStatus, GraspCandidates, GraspOutcome, GripperCommand, Image, JointState,
    JointTrajectory, Message, NodeStatus, PlanStatus, SceneDescription, TFMessage,
};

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

    /// The ROS 2 type name of its messages.
    pub fn type_name(&self) -> &'static str {
        M::DEFINITION.name
    }
}

/// Color frames of the eye-in-hand camera (rgb8).
pub const COLOR_IMAGE: Topic<Image> = Topic::new("camera/color/image_raw", Delivery::Block, 30.0);
/// Depth frames registered to color (32FC1, metres; 0 or NaN where missing).
pub const DEPTH_IMAGE: Topic<Image> = Topic::new("camera/depth/image_raw", Delivery::Block, 30.0);
/// Calibration of the color camera, one per frame.
pub const CAMERA_INFO: Topic<CameraInfo> = Topic::new("camera/color/camera_info", Delivery::Block, 30.0);
/// Joint positions and velocities of the arm and fingers.
pub const JOINT_STATES: Topic<JointState> = Topic::new("joint_states", Delivery::Drop, 100.0);
/// End-effector and camera transforms in the base frame.
pub const TF: Topic<TFMessage> = Topic::new("tf", Delivery::Drop, 100.0);
/// Ranked grasp candidates of the newest frame.
pub const GRASP_CANDIDATES: Topic<GraspCandidates> = Topic::new("perception/grasp_candidates", Delivery::Block, 0.0);
/// Grasp quality heat map for viewing (mono8), on request.
pub const QUALITY_IMAGE: Topic<Image> = Topic::new("perception/quality_image", Delivery::Drop, 0.0);
/// Object mask for viewing (mono8), on request.
pub const MASK_IMAGE: Topic<Image> = Topic::new("perception/mask_image", Delivery::Drop, 0.0);
/// The joint trajectory of the chosen grasp.
pub const TRAJECTORY: Topic<JointTrajectory> = Topic::new("planner/trajectory", Delivery::Block, 0.0);
/// Gripper openings that go with the trajectory.
pub const GRIPPER_COMMAND: Topic<GripperCommand> = Topic::new("planner/gripper_command", Delivery::Block, 0.0);
/// What the planner made of each set of candidates: the chosen rank and every rejection's reason.
pub const PLAN_STATUS: Topic<PlanStatus> = Topic::new("planner/status", Delivery::Block, 0.0);
/// Execution progress of the running trajectory.
pub const EXECUTION_STATUS: Topic<ExecutionStatus> = Topic::new("arm/execution_status", Delivery::Block, 0.0);
/// The world's judgement of each grasp attempt.
pub const GRASP_OUTCOME: Topic<GraspOutcome> = Topic::new("world/grasp_outcome", Delivery::Block, 0.0);

/// Simulated time, published by the simulated world when the launch file says `sim_time`.
pub const CLOCK: Topic<Clock> = Topic::new("clock", Delivery::Block, 100.0);

/// The simulated world's per-pixel object mask (mono8: 0 table, else object index + 1).
pub const OBJECT_MASK: Topic<Image> = Topic::new("world/object_mask", Delivery::Drop, 30.0);
/// The simulated scene, at each reset and once a second.
pub const SCENE: Topic<SceneDescription> = Topic::new("world/scene", Delivery::Block, 1.0);

/// The status topic of every node (the path carries the node name, so this is a pattern).
pub fn status_topic(node: &str) -> String {
    format!("{NODE_PREFIX}/{node}/status")
}

/// Delivery and rate of node statuses.
pub const STATUS_DELIVERY: Delivery = Delivery::Drop;

/// One row of the topic table: path, type, nominal rate.
#[derive(Debug, Clone, Copy)]
pub struct TopicInfo {
    /// Path under the namespace.
    pub path: &'static str,
    /// ROS 2 type name.
    pub type_name: &'static str,
    /// Nominal rate (Hz), 0 when event-driven.
    pub rate_hz: f64,
}

impl<M: Message> From<Topic<M>> for TopicInfo {
    fn from(t: Topic<M>) -> Self {
        Self { path: t.path, type_name: M::DEFINITION.name, rate_hz: t.rate_hz }
    }
}

/// Every fixed topic of the system, for tools and the README's table.
pub fn all_topics() -> Vec<TopicInfo> {
    vec![
        COLOR_IMAGE.into(),
        DEPTH_IMAGE.into(),
        CAMERA_INFO.into(),
        JOINT_STATES.into(),
        TF.into(),
        GRASP_CANDIDATES.into(),
        QUALITY_IMAGE.into(),
        MASK_IMAGE.into(),
        TRAJECTORY.into(),
        GRIPPER_COMMAND.into(),
        PLAN_STATUS.into(),
        EXECUTION_STATUS.into(),
        GRASP_OUTCOME.into(),
        OBJECT_MASK.into(),
        SCENE.into(),
        CLOCK.into(),
        TopicInfo { path: "node/<name>/status", type_name: NodeStatus::DEFINITION.name, rate_hz: 1.0 },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_are_checked_and_keys_composed() {
        let ns = Namespace::new("/robots/jaco1/").unwrap();
        assert_eq!(ns.topic_key(&COLOR_IMAGE), "robots/jaco1/camera/color/image_raw");
        assert_eq!(ns.node_key("planner"), "robots/jaco1/node/planner");
        assert_eq!(ns.strip("robots/jaco1/joint_states"), Some("joint_states"));
        assert_eq!(ns.strip("robots/jaco10/joint_states"), None);
        for bad in ["", "a//b", "a/*", "a/@x", "a/b$"] {
            assert!(Namespace::new(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_readme_topic_table_names_every_topic_with_its_type() {
        let readme = include_str!("../../../README.md");
        for t in all_topics() {
            let row = readme
                .lines()
                .find(|l| l.starts_with(&format!("| `{}` |", t.path)))
                .unwrap_or_else(|| panic!("README has no row for {}", t.path));
            assert!(
                row.contains(&format!("`{}`", t.type_name)),
                "README row of {} lacks {}: {row}",
                t.path,
                t.type_name
            );
        }
    }
}
