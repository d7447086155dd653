//! Arm driver node: owns the arm through a backend ([`ArmBackend`]; the simulated Jaco today),
//! publishes joint states and the end-effector and camera transforms at `rate_hz`, checks and
//! executes trajectories (a new one replaces the running one), applies gripper commands at
//! their stamps, stops on request or latched emergency stop, and halts the arm when a control
//! step falls behind. It reports execution in the ros2_control manner on `arm/execution_status`.

mod backend;
mod checks;
#[cfg(feature = "kinova")]
mod kinova;

use std::time::Duration;

use serde::Deserialize;
use tracing::warn;
use ugrasp_bus::{
    Buffering, NodeContext, NodeParams, Service, EXECUTION_STATUS, GRIPPER_COMMAND, JOINT_STATES, TF, TRAJECTORY,
};
use ugrasp_msgs::{
    Empty, ExecutionStatus, GripperCommand, Header, JointState, Quaternion, TFMessage, Time, Transform,
    TransformStamped, Vector3,
};
use ugrasp_robot::{CameraMount, IkConfig, Jaco, BASE_LINK, DOF, END_EFFECTOR_LINK};

pub use backend::{ArmBackend, Progress, SimJaco, Trajectory};
pub use checks::{check_trajectory, Refusal};
#[cfg(feature = "kinova")]
pub use kinova::KinovaJaco;
pub use ugrasp_robot::{GRIPPER_JOINT, HOME, JOINT_NAMES, OBSERVATION};

/// The node kind, as `ugrasp node arm-driver` names it.
pub const KIND: &str = "arm-driver";

/// Stop the running trajectory and hold.
pub const STOP_SERVICE: Service<Empty, ExecutionStatus> = Service::new("arm/stop");
/// Stop, and refuse trajectories until `arm/reset`.
pub const EMERGENCY_STOP_SERVICE: Service<Empty, ExecutionStatus> = Service::new("arm/emergency_stop");
/// Clear an emergency stop.
pub const RESET_SERVICE: Service<Empty, ExecutionStatus> = Service::new("arm/reset");

/// Parameters of the arm driver.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Control and joint-state rate (Hz).
    pub rate_hz: f64,
    /// Where the arm starts: `home`, `observation`, or seven joint positions (rad).
    pub start: StartPose,
    /// Gripper opening at start (m).
    pub start_opening_m: f64,
    /// How far a trajectory's first point may be from the current positions (rad).
    pub start_tolerance: f64,
    /// A control step longer than this many nominal periods halts the arm.
    pub watchdog_periods: f64,
    /// `sim` (the simulated Jaco) or `kinova` (the real arm; needs `--features kinova`).
    pub backend: String,
    /// The real arm to open (serial number or address), for the `kinova` backend.
    pub device: String,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            start: StartPose::Named("home".into()),
            start_opening_m: 0.13,
            start_tolerance: 0.05,
            watchdog_periods: 5.0,
            backend: "sim".into(),
            device: String::new(),
        }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz > 0.0 && self.rate_hz.is_finite(),
            "rate_hz must be a positive number of Hz, got {}",
            self.rate_hz
        );
        anyhow::ensure!(self.watchdog_periods >= 1.0, "watchdog_periods must be at least 1");
        self.start.positions()?;
        match self.backend.as_str() {
            "sim" => {}
            "kinova" if cfg!(feature = "kinova") => {}
            "kinova" => anyhow::bail!("backend `kinova` needs ugrasp built with `--features kinova`"),
            other => anyhow::bail!("backend must be `sim` or `kinova`, got `{other}`"),
        }
        Ok(())
    }
}

/// A named pose or joint positions.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum StartPose {
    /// `home` (Kinova's Home) or `observation` (the camera looking down at the table).
    Named(String),
    /// Joint positions (rad), one per joint.
    Joints(Vec<f64>),
}

impl StartPose {
    /// The joint positions it names.
    pub fn positions(&self) -> anyhow::Result<[f64; DOF]> {
        match self {
            StartPose::Named(name) => match name.as_str() {
                "home" => Ok(HOME),
                "observation" => Ok(OBSERVATION),
                other => anyhow::bail!("start must be `home`, `observation` or {DOF} joint positions, got `{other}`"),
            },
            StartPose::Joints(q) => {
                anyhow::ensure!(q.len() == DOF, "start needs {DOF} joint positions, got {}", q.len());
                Ok(std::array::from_fn(|j| q[j]))
            }
        }
    }
}

/// The joint state of the arm at rest at `position` (the arm's joints only).
pub fn joint_state_at(stamp: Time, position: &[f64]) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: JOINT_NAMES.iter().map(|s| (*s).to_owned()).collect(),
        position: position.to_vec(),
        velocity: vec![0.0; position.len()],
        effort: vec![0.0; position.len()],
    }
}

fn status(goal_id: u64, state: u8, error_code: i32, message: impl Into<String>) -> ExecutionStatus {
    ExecutionStatus { header: Header::new(Time::now(), ""), goal_id, state, error_code, message: message.into() }
}

fn transform(
    parent: &str,
    child: &str,
    stamp: Time,
    pose: &ugrasp_robot::nalgebra::Isometry3<f64>,
) -> TransformStamped {
    let (t, r) = (pose.translation.vector, pose.rotation);
    TransformStamped {
        header: Header::new(stamp, parent),
        child_frame_id: child.into(),
        transform: Transform {
            translation: Vector3 { x: t.x, y: t.y, z: t.z },
            rotation: Quaternion { x: r.i, y: r.j, z: r.k, w: r.w },
        },
    }
}

/// The backend the parameters name (checked by `validate`).
fn open_backend(params: &Params, start: [f64; DOF]) -> Box<dyn ArmBackend> {
    #[cfg(feature = "kinova")]
    if params.backend == "kinova" {
        return Box::new(KinovaJaco { device: params.device.clone() });
    }
    Box::new(SimJaco::new(start, params.start_opening_m))
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let arm = Jaco::new(IkConfig::default())?;
    let mount = CameraMount::shipped()?;
    let ee_t_camera = mount.ee_t_camera();
    let start = params.start.positions()?;
    let mut backend = open_backend(&params, start);
    backend.connect().map_err(anyhow::Error::msg)?;
    let joints = ctx.bus.publisher(JOINT_STATES).await?;
    let tf = ctx.bus.publisher(TF).await?;
    let statuses = ctx.bus.publisher(EXECUTION_STATUS).await?;
    let trajectories = ctx.bus.subscriber(TRAJECTORY, Buffering::Queue(8)).await?;
    let grippers = ctx.bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(32)).await?;
    let stops = ctx.bus.queryable(STOP_SERVICE).await?;
    let estops = ctx.bus.queryable(EMERGENCY_STOP_SERVICE).await?;
    let resets = ctx.bus.queryable(RESET_SERVICE).await?;
    let period = Duration::from_secs_f64(1.0 / params.rate_hz);
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_tick = std::time::Instant::now();
    let mut pending_gripper: Vec<GripperCommand> = Vec::new();
    let mut emergency = false;
    let stats = ctx.bus.stats().clone();
    let publish = |s: ExecutionStatus| {
        let statuses = &statuses;
        async move {
            if let Err(e) = statuses.put(&s).await {
                warn!("{e}");
            }
        }
    };
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            _ = tick.tick() => {
                let now = std::time::Instant::now();
                let dt = (now - last_tick).as_secs_f64();
                last_tick = now;
                // Watchdog: a step that came far too late means the arm was not commanded in
                // time; halt rather than jump ahead.
                if dt > params.watchdog_periods * period.as_secs_f64() {
                    if let Some(id) = backend.stop() {
                        let msg = format!("execution fell behind: a control step took {:.0} ms (limit {:.0} ms); arm halted", dt * 1e3, params.watchdog_periods * period.as_secs_f64() * 1e3);
                        warn!("{msg}");
                        stats.set_last_error(msg.clone());
                        publish(status(id, ExecutionStatus::ABORTED, ExecutionStatus::PATH_TOLERANCE_VIOLATED, msg)).await;
                    }
                }
                let wall = Time::now();
                pending_gripper.retain(|g| {
                    if g.header.stamp <= wall {
                        backend.set_gripper(g.position);
                        false
                    } else {
                        true
                    }
                });
                if let Progress::Succeeded { goal_id } = backend.step(dt.min(params.watchdog_periods * period.as_secs_f64())) {
                    stats.add("trajectories_succeeded", 1);
                    publish(status(goal_id, ExecutionStatus::SUCCEEDED, ExecutionStatus::SUCCESSFUL, "reached the last point")).await;
                }
                let (q, qd) = backend.joint_state();
                let mut js = joint_state_at(wall, &q);
                js.velocity = qd.to_vec();
                js.name.push(GRIPPER_JOINT.into());
                js.position.push(backend.gripper_opening());
                js.velocity.push(0.0);
                js.effort.push(0.0);
                let sent = async {
                    joints.put(&js).await?;
                    let base_t_ee = arm.forward(&q).map_err(|e| ugrasp_bus::Error::Refused { key: "tf".into(), reason: e.to_string() })?;
                    let frames = TFMessage {
                        transforms: vec![
                            transform(BASE_LINK, END_EFFECTOR_LINK, wall, &base_t_ee),
                            transform(END_EFFECTOR_LINK, &mount.frame, wall, &ee_t_camera),
                        ],
                    };
                    tf.put(&frames).await
                };
                if let Err(e) = sent.await {
                    warn!("{e}");
                }
            }
            Some(t) = trajectories.recv() => {
                let goal_id = t.msg.header.stamp.as_nanos();
                if emergency {
                    let reason = "emergency stop is latched: call arm/reset first";
                    stats.count_rejected(format!("'{}': {reason}", t.key));
                    publish(status(goal_id, ExecutionStatus::REJECTED, ExecutionStatus::INVALID_GOAL, reason)).await;
                    continue;
                }
                match check_trajectory(&arm, &t.msg, &backend.joint_state().0, params.start_tolerance) {
                    Ok(trajectory) => {
                        let duration = trajectory.duration();
                        if let Some(old) = backend.execute(trajectory) {
                            publish(status(old, ExecutionStatus::ABORTED, ExecutionStatus::SUCCESSFUL, "replaced by a new trajectory")).await;
                        }
                        stats.add("trajectories_accepted", 1);
                        publish(status(goal_id, ExecutionStatus::ACCEPTED, ExecutionStatus::SUCCESSFUL, format!("{} points, {duration:.2} s", t.msg.points.len()))).await;
                        publish(status(goal_id, ExecutionStatus::EXECUTING, ExecutionStatus::SUCCESSFUL, "")).await;
                    }
                    Err(refusal) => {
                        warn!("refused trajectory on '{}': {}", t.key, refusal.reason);
                        stats.count_rejected(format!("'{}': {}", t.key, refusal.reason));
                        publish(status(goal_id, ExecutionStatus::REJECTED, refusal.code, refusal.reason)).await;
                    }
                }
            }
            Some(g) = grippers.recv() => {
                let opening = g.msg.position.clamp(0.0, 0.13);
                pending_gripper.push(GripperCommand { position: opening, ..g.msg });
            }
            Some(request) = stops.recv() => {
                let stopped = backend.stop();
                let s = status(stopped.unwrap_or(0), ExecutionStatus::ABORTED, ExecutionStatus::SUCCESSFUL, if stopped.is_some() { "stopped on request" } else { "nothing was running" });
                if stopped.is_some() { publish(s.clone()).await; }
                let _ = request.reply(&s).await;
            }
            Some(request) = estops.recv() => {
                emergency = true;
                pending_gripper.clear();
                let stopped = backend.stop();
                let s = status(stopped.unwrap_or(0), ExecutionStatus::ABORTED, ExecutionStatus::SUCCESSFUL, "emergency stop: halted, trajectories refused until arm/reset");
                warn!("emergency stop");
                stats.set_last_error("emergency stop latched".into());
                publish(s.clone()).await;
                let _ = request.reply(&s).await;
            }
            Some(request) = resets.recv() => {
                emergency = false;
                let _ = request.reply(&status(0, ExecutionStatus::SUCCEEDED, ExecutionStatus::SUCCESSFUL, "emergency stop cleared")).await;
            }
        }
    }
    Ok(ctx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_pose_and_backend_are_checked() {
        let with = |start: StartPose, backend: &str| Params { start, backend: backend.into(), ..Params::default() };
        assert_eq!(with(StartPose::Named("observation".into()), "sim").start.positions().unwrap(), OBSERVATION);
        assert!(with(StartPose::Joints(vec![0.0; 7]), "sim").validate().is_ok());
        let e = with(StartPose::Joints(vec![0.0; 6]), "sim").validate().unwrap_err();
        assert!(e.to_string().contains("7 joint positions, got 6"), "{e}");
        let e = with(StartPose::Named("park".into()), "sim").validate().unwrap_err();
        assert!(e.to_string().contains("`park`"), "{e}");
        let e = with(StartPose::Named("home".into()), "ros").validate().unwrap_err();
        assert!(e.to_string().contains("`sim` or `kinova`"), "{e}");
        if !cfg!(feature = "kinova") {
            let e = with(StartPose::Named("home".into()), "kinova").validate().unwrap_err();
            assert!(e.to_string().contains("--features kinova"), "{e}");
        }
    }
}
