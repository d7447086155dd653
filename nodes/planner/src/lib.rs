//! Planner node: ranked grasp candidates + joint states → the open-loop grasp trajectory of
//! the first reachable candidate, and a status that gives the reason for every rejection.
//!
//! Each candidate is mapped from its pixel to the base frame through the arm's pose at the
//! frame's stamp (the paper's Eq. 3), oriented by the camera's viewpoint or along the surface
//! normal that the normal-estimation node returns, and planned as the paper's Algorithm 1:
//! pre-grasp, straight approach, close, lift, retreat.
//!
//! Use: `ugrasp node planner --param plan.speed_scale=0.5`, or a launch file's `kind =
//! "planner"`; the core (`PlanInputs`, `Planner`) runs without a bus, as offline replay does.

mod gate;
mod planning;

use std::time::Duration;

use serde::{Deserialize, Serialize};
use tracing::{info, warn};
use ugrasp_bus::{Buffering, NodeContext, NodeParams};
use ugrasp_interfaces::NORMAL_SERVICE;
use ugrasp_interfaces::{
    CAMERA_INFO, EXECUTION_STATUS, GRASP_CANDIDATES, GRIPPER_COMMAND, JOINT_STATES, PLAN_STATUS, TRAJECTORY,
};
use ugrasp_msgs::{NormalQuery, Pixel};
use ugrasp_robot::nalgebra::UnitQuaternion;
use ugrasp_robot::{Camera, CameraMount, IkConfig, Jaco, Orientation, PlanConfig, DOF};

pub use gate::{PlanGate, Skip};
pub use planning::{camera_from_info, FrameInputs, JointHistory, PlanInputs, PlanOutcome, PlanRequest, Planner};

/// How long a trajectory the planner did not send keeps it waiting, if its end is never seen.
const FOREIGN_TRAJECTORY_WAIT: Duration = Duration::from_secs(30);

/// Parameters of the planner.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// How grasps are planned (`plan.approach_distance_m`, `plan.grasp_depth`,
    /// `plan.open_margin_m`, …: `ugrasp_robot::PlanConfig`).
    pub plan: PlanConfig,
    /// `viewpoint` (the paper's default) or `surface-normal`.
    pub orientation: Orientation,
    /// Candidates tried at most, in rank order.
    pub max_candidates: usize,
    /// Largest gap between a frame's stamp and the joint state used for it (s).
    pub joint_state_tolerance_s: f64,
    /// The trajectory starts this long after it is published (s).
    pub start_delay_s: f64,
    /// How long to wait for surface normals (s).
    pub normal_timeout_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            plan: PlanConfig::default(),
            orientation: Orientation::Viewpoint,
            max_candidates: 5,
            joint_state_tolerance_s: 0.1,
            start_delay_s: 0.2,
            normal_timeout_s: 0.5,
        }
    }
}

impl Params {
    /// The plan settings these parameters give.
    pub fn plan_config(&self) -> PlanConfig {
        self.plan.clone()
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        self.plan_config().validate()?;
        anyhow::ensure!(self.max_candidates >= 1, "max_candidates must be at least 1");
        anyhow::ensure!(self.joint_state_tolerance_s >= 0.0 && self.start_delay_s >= 0.0, "times must not be negative");
        Ok(())
    }
}

/// The planner of these parameters, on the shipped arm and camera mount.
pub fn planner(params: &Params) -> anyhow::Result<Planner> {
    Ok(Planner {
        arm: Jaco::new(IkConfig::default())?,
        ee_t_camera: CameraMount::shipped()?.ee_t_camera(),
        config: params.plan_config(),
        orientation: params.orientation,
        max_candidates: params.max_candidates,
    })
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let planner = planner(&params)?;
    let shipped = Camera::shipped()?;
    let joints = ctx.bus.subscriber(JOINT_STATES, Buffering::Queue(256)).await?;
    let candidates = ctx.bus.subscriber(GRASP_CANDIDATES, Buffering::Latest).await?;
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let trajectories = ctx.bus.publisher(TRAJECTORY).await?;
    let grippers = ctx.bus.publisher(GRIPPER_COMMAND).await?;
    let statuses = ctx.bus.publisher(PLAN_STATUS).await?;
    let executions = ctx.bus.subscriber(EXECUTION_STATUS, Buffering::Queue(32)).await?;
    // No new plan while one executes, nor on frames taken before the last one ended.
    let mut gate = PlanGate::default();
    let mut inputs = PlanInputs::new((shipped.min_depth_m, shipped.max_depth_m), params.joint_state_tolerance_s);
    let stats = ctx.bus.stats().clone();
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(js) = joints.recv() => {
                gate.joint_state(js.msg.velocity.get(..DOF).unwrap_or(&[]), js.msg.header.stamp);
                match inputs.joint_state(&planner.arm, &js.msg) {
                    Ok(()) => stats.add("joint_states", 1),
                    Err(reason) => stats.count_rejected(format!("'{}': {reason}", js.key)),
                }
            }
            Some(i) = infos.recv() => inputs.camera_info(i.msg),
            Some(e) = executions.recv() => {
                gate.execution(&e.msg, ctx.clock.now(), ctx.clock.after(FOREIGN_TRAJECTORY_WAIT));
            }
            Some(c) = candidates.recv() => {
                stats.add("grasp_candidates", 1);
                if let Err(skip) = gate.admit(c.msg.header.stamp, ctx.clock.now()) {
                    stats.add(skip.counter(), 1);
                    continue;
                }
                let frame = match inputs.for_frame(&c.msg) {
                    Ok(frame) => frame,
                    Err(why) => { stats.count_rejected(format!("'{}': {why}", c.key)); continue }
                };
                let normals = match params.orientation {
                    Orientation::SurfaceNormal => Some(look_up_normals(&ctx, &c.msg, Duration::from_secs_f64(params.normal_timeout_s)).await),
                    Orientation::Viewpoint => None,
                };
                let outcome = planner.plan(&frame.request(&c.msg, normals.as_deref()));
                if let Some(plan) = &outcome.plan {
                    let start = ctx.clock.after(Duration::from_secs_f64(params.start_delay_s));
                    let (trajectory, gripper) = planner.to_messages(plan, start);
                    info!("planned candidate #{} : {} points, {:.1} s", outcome.status.chosen, trajectory.points.len(), plan.duration());
                    let sent = async {
                        for g in &gripper { grippers.put(g).await?; }
                        trajectories.put(&trajectory).await
                    };
                    if let Err(e) = sent.await { warn!("{e}"); }
                    // MoveIt's rule for a trajectory that runs late: expected × 1.1 + 0.5 s.
                    let wait = Duration::from_secs_f64(params.start_delay_s + plan.duration() * 1.1 + 0.5);
                    gate.planned(trajectory.header.stamp.as_nanos(), ctx.clock.after(wait));
                    stats.add("plans", 1);
                } else {
                    stats.add("plans_failed", 1);
                    stats.set_last_error(format!("no candidate planned: {}", outcome.status.rejections.join("; ")));
                }
                if let Err(e) = statuses.put(&outcome.status).await { warn!("{e}"); }
            }
        }
    }
    Ok(ctx)
}

/// Surface normals at every candidate's pixel, from the normal-estimation node.
async fn look_up_normals(
    ctx: &NodeContext,
    candidates: &ugrasp_msgs::GraspCandidates,
    timeout: Duration,
) -> Vec<Result<UnitQuaternion<f64>, String>> {
    let query = NormalQuery {
        stamp: candidates.header.stamp,
        pixels: candidates.candidates.iter().map(|c| Pixel { u: c.u, v: c.v }).collect(),
    };
    match ctx.bus.query(NORMAL_SERVICE, &query, timeout).await {
        Ok(response) => response
            .normals
            .iter()
            .map(|n| if n.valid { Ok(ugrasp_robot::rotation_of(&n.approach)) } else { Err(n.error.clone()) })
            .collect(),
        Err(e) => vec![Err(e.to_string()); candidates.candidates.len()],
    }
}
