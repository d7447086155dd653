//! Planner node: grasp candidates + joint states → an approach trajectory.
//!
//! Today it follows the joint states and the candidates, counting both; kinematics and the
//! open-loop approach of the paper's Algorithm 1 follow.

use serde::Deserialize;
use ugrasp_bus::{Buffering, NodeContext, NodeParams, GRASP_CANDIDATES, JOINT_STATES};

/// The node kind.
pub const KIND: &str = "planner";

/// Parameters of the planner.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {}

impl NodeParams for Params {}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, _params: Params) -> anyhow::Result<NodeContext> {
    let joints = ctx.bus.subscriber(JOINT_STATES, Buffering::Latest).await?;
    let candidates = ctx.bus.subscriber(GRASP_CANDIDATES, Buffering::Latest).await?;
    let stats = ctx.bus.stats().clone();
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(_) = joints.recv() => stats.add("joint_states", 1),
            Some(_) = candidates.recv() => stats.add("grasp_candidates", 1),
        }
    }
    Ok(ctx)
}
