//! `ugrasp node KIND` and `ugrasp router`: run one node in this process.

use clap::Args;
use ugrasp_bus::NodeArgs;

use crate::node_kinds::NodeKind;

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
        self.kind.run(self.args).await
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
        NodeKind::Router.run(self.args).await
    }
}
