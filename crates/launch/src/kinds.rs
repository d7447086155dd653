//! Every kind of node the `ugrasp` binary can run, so one binary serves every launch file.
//! The names here are the kinds' one spelling: launch files, `ugrasp node` and each node's
//! status use them.

/// A node kind, as launch files and `ugrasp node` name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NodeKind {
    /// A Zenoh router for the graph (and a node that reports its status).
    Router,
    /// Simulated world: camera frames of the scene.
    SimWorld,
    /// Arm driver: joint states, trajectory execution.
    ArmDriver,
    /// Perception: frames to grasp candidates.
    Perception,
    /// Normal estimation: surface normals on query.
    NormalEst,
    /// Planner: candidates to trajectories.
    Planner,
    /// Live view: the graph served to Foxglove.
    View,
}

/// Every kind.
pub const ALL: [NodeKind; 7] = [
    NodeKind::Router,
    NodeKind::SimWorld,
    NodeKind::ArmDriver,
    NodeKind::Perception,
    NodeKind::NormalEst,
    NodeKind::Planner,
    NodeKind::View,
];

impl NodeKind {
    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Router => "router",
            NodeKind::SimWorld => "sim-world",
            NodeKind::ArmDriver => "arm-driver",
            NodeKind::Perception => "perception",
            NodeKind::NormalEst => "normal-est",
            NodeKind::Planner => "planner",
            NodeKind::View => "view",
        }
    }

    /// The kind of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        ALL.into_iter().find(|k| k.name() == name)
    }

    /// Every kind's name.
    pub fn names() -> Vec<&'static str> {
        ALL.iter().map(|k| k.name()).collect()
    }
}
