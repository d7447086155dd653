//! Every kind of node the `ugrasp` binary can run, so one binary serves every launch file.

use serde::Deserialize;
use ugrasp_bus::{run_node, Mode, NodeArgs, NodeContext, NodeParams};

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
}

const ALL: [NodeKind; 6] = [
    NodeKind::Router,
    NodeKind::SimWorld,
    NodeKind::ArmDriver,
    NodeKind::Perception,
    NodeKind::NormalEst,
    NodeKind::Planner,
];

impl NodeKind {
    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Router => "router",
            NodeKind::SimWorld => ugrasp_sim_world::KIND,
            NodeKind::ArmDriver => ugrasp_arm_driver::KIND,
            NodeKind::Perception => ugrasp_perception::KIND,
            NodeKind::NormalEst => ugrasp_normal_est::KIND,
            NodeKind::Planner => ugrasp_planner::KIND,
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

    /// Runs a node of this kind in this process until it is told to stop.
    pub async fn run(self, mut args: NodeArgs) -> anyhow::Result<()> {
        let kind = self.name();
        match self {
            NodeKind::Router => {
                args.bus.mode.get_or_insert(Mode::Router);
                run_node(kind, args, run_router).await
            }
            NodeKind::SimWorld => run_node(kind, args, ugrasp_sim_world::run).await,
            NodeKind::ArmDriver => run_node(kind, args, ugrasp_arm_driver::run).await,
            NodeKind::Perception => run_node(kind, args, ugrasp_perception::run).await,
            NodeKind::NormalEst => run_node(kind, args, ugrasp_normal_est::run).await,
            NodeKind::Planner => run_node(kind, args, ugrasp_planner::run).await,
        }
    }
}

/// The router takes no parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RouterParams {}

impl NodeParams for RouterParams {}

async fn run_router(ctx: NodeContext, _params: RouterParams) -> anyhow::Result<NodeContext> {
    ctx.shutdown.wait().await;
    Ok(ctx)
}
