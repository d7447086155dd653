//! Normal estimation node: surface normals at pixels of the newest depth frame, on query.
//!
//! Today it keeps the newest depth frame and calibration, counting them; the plane fit and
//! its queryable follow.

use serde::Deserialize;
use ugrasp_bus::{Buffering, NodeContext, NodeParams, CAMERA_INFO, DEPTH_IMAGE};

/// The node kind.
pub const KIND: &str = "normal-est";

/// Parameters of the normal estimator.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {}

impl NodeParams for Params {}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, _params: Params) -> anyhow::Result<NodeContext> {
    let depths = ctx.bus.subscriber(DEPTH_IMAGE, Buffering::Latest).await?;
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let stats = ctx.bus.stats().clone();
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(_) = depths.recv() => stats.add("depth_frames", 1),
            Some(_) = infos.recv() => stats.add("camera_infos", 1),
        }
    }
    Ok(ctx)
}
