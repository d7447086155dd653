//! `ugrasp node KIND` and `ugrasp router`: run one node in this process.

use clap::Args;
use serde::Deserialize;
use ugrasp_bus::{run_node, Mode, NodeArgs, NodeContext, NodeParams};
use ugrasp_launch::NodeKind;

/// Run one node of the graph (what a launch file starts for each entry).
#[derive(Debug, Args)]
pub struct NodeCommand {
    /// The node kind.
    #[arg(value_enum)]
    pub kind: NodeKind,
    /// Node flags.
    #[command(flatten)]
    pub args: NodeArgs,
}

impl NodeCommand {
    /// Runs the node until SIGINT or SIGTERM.
    pub async fn execute(self) -> anyhow::Result<()> {
        run_kind(self.kind, self.args).await
    }
}

/// Run a Zenoh router, e.g. `ugrasp router -c config/zenoh/router.json5` or `--listen tcp/0.0.0.0:7447`.
#[derive(Debug, Args)]
pub struct RouterCommand {
    /// Router flags (its mode is router unless `--mode` says otherwise).
    #[command(flatten)]
    pub args: NodeArgs,
}

impl RouterCommand {
    /// Runs the router until SIGINT or SIGTERM.
    pub async fn execute(self) -> anyhow::Result<()> {
        run_kind(NodeKind::Router, self.args).await
    }
}

/// Runs a node of `kind` in this process until it is told to stop.
async fn run_kind(kind: NodeKind, mut args: NodeArgs) -> anyhow::Result<()> {
    let name = kind.name();
    match kind {
        NodeKind::Router => {
            args.bus.mode.get_or_insert(Mode::Router);
            run_node(name, args, run_router).await
        }
        NodeKind::SimWorld => run_node(name, args, ugrasp_sim_world::run).await,
        NodeKind::ArmDriver => run_node(name, args, ugrasp_arm_driver::run).await,
        NodeKind::Perception => run_node(name, args, ugrasp_perception::run).await,
        NodeKind::NormalEst => run_node(name, args, ugrasp_normal_est::run).await,
        NodeKind::Planner => run_node(name, args, ugrasp_planner::run).await,
        NodeKind::View => run_node(name, args, ugrasp_view::run).await,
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
