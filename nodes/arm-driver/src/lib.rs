//! Arm driver node: owns the arm, publishes its joint states, executes trajectories.
//!
//! Today it holds the simulated Jaco at its start pose and refuses trajectories with a reason
//! (execution comes with the simulated backend); its joint states are real messages at the
//! configured rate, which the rest of the graph and the tools already use.

use std::time::Duration;

use serde::Deserialize;
use tracing::warn;
use ugrasp_bus::{Buffering, NodeContext, NodeParams, EXECUTION_STATUS, JOINT_STATES, TRAJECTORY};
use ugrasp_msgs::{ExecutionStatus, Header, JointState, Time};

/// The node kind, as `ugrasp node arm-driver` names it.
pub const KIND: &str = "arm-driver";

pub use ugrasp_robot::{HOME, JOINT_NAMES};

/// Parameters of the arm driver.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Joint-state publication rate (Hz).
    pub rate_hz: f64,
    /// Joint positions at start (rad).
    pub start: Vec<f64>,
}

impl Default for Params {
    fn default() -> Self {
        Self { rate_hz: 100.0, start: HOME.to_vec() }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz > 0.0 && self.rate_hz.is_finite(),
            "rate_hz must be a positive number of Hz, got {}",
            self.rate_hz
        );
        anyhow::ensure!(
            self.start.len() == JOINT_NAMES.len(),
            "start needs {} joint positions, got {}",
            JOINT_NAMES.len(),
            self.start.len()
        );
        Ok(())
    }
}

/// The joint state of the arm at rest at `position`.
pub fn joint_state_at(stamp: Time, position: &[f64]) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        position: position.to_vec(),
        velocity: vec![0.0; position.len()],
        effort: vec![0.0; position.len()],
    }
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let joints = ctx.bus.publisher(JOINT_STATES).await?;
    let status = ctx.bus.publisher(EXECUTION_STATUS).await?;
    let trajectories = ctx.bus.subscriber(TRAJECTORY, Buffering::Queue(8)).await?;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / params.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            _ = tick.tick() => {
                if let Err(e) = joints.put(&joint_state_at(Time::now(), &params.start)).await {
                    warn!("{e}");
                }
            }
            Some(traj) = trajectories.recv() => {
                let reason = "this arm driver has no execution backend yet: trajectory refused";
                ctx.bus.stats().count_rejected(format!("'{}': {reason}", traj.key));
                let reply = ExecutionStatus {
                    header: Header::new(Time::now(), ""),
                    goal_id: traj.msg.header.stamp.as_nanos(),
                    state: ExecutionStatus::REJECTED,
                    error_code: ExecutionStatus::INVALID_GOAL,
                    message: reason.into(),
                };
                if let Err(e) = status.put(&reply).await {
                    warn!("{e}");
                }
            }
        }
    }
    Ok(ctx)
}
