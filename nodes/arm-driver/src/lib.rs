//! Arm driver node: owns the arm through a backend ([`ArmBackend`]; the simulated Jaco today),
//! publishes joint states and the end-effector and camera transforms at `rate_hz`, checks and
//! executes trajectories (a new one replaces the running one), applies gripper commands at
//! their stamps, stops on request or latched emergency stop, and halts the arm when a control
//! step falls behind or a node it needs goes silent (`halt_without`). It reports execution in the ros2_control manner on `arm/execution_status`.
//!
//! Use: `ugrasp node arm-driver --param start=observation`, or a launch file's `kind =
//! "arm-driver"`; the core, [`Executor`], runs without a bus (its tests pass the time in).

mod backend;
mod checks;
mod contact;
mod executor;
#[cfg(feature = "kinova")]
mod kinova;
mod ros2_control;
mod safety;

use std::time::Duration;

use serde::{Deserialize, Serialize};
use tracing::warn;
use ugrasp_bus::{Buffering, NodeContext, NodeParams};
use ugrasp_interfaces::{
    ARM_EMERGENCY_STOP_SERVICE, ARM_RESET_SERVICE, ARM_STOP_SERVICE, EXECUTION_STATUS, GRIPPER_COMMAND, JOINT_STATES,
    TF, TRAJECTORY,
};
use ugrasp_msgs::{ExecutionStatus, Header, JointState, NodeStatus, TFMessage, Time, TransformStamped};
use ugrasp_robot::{CameraMount, IkConfig, Jaco, BASE_LINK, DOF, END_EFFECTOR_LINK};

pub use backend::{ArmBackend, ArmMotion, Gripper, Lifecycle, Progress, SimJaco, Trajectory};
pub use checks::{check_trajectory, Refusal};
pub use contact::Contact;
pub use executor::{Executor, ExecutorConfig, Step};
#[cfg(feature = "kinova")]
pub use kinova::KinovaJaco;
pub use ros2_control::Ros2Control;
pub use safety::{Guarded, MAX_OPENING_M};
pub use ugrasp_robot::{GRIPPER_JOINT, HOME, JOINT_NAMES, OBSERVATION};

/// Parameters of the arm driver.
#[derive(Debug, Clone, Deserialize, Serialize)]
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
    /// `sim` (the simulated Jaco), `ros2-control` (an arm under a ros2_control
    /// joint_trajectory_controller: remap `ros2_control/joint_trajectory` and
    /// `ros2_control/joint_states` onto its topics) or `kinova` (the real arm; needs
    /// `--features kinova`).
    pub backend: String,
    /// The real arm to open (serial number or address), for the `kinova` backend.
    pub device: String,
    /// Nodes the arm needs while it moves (e.g. `["planner"]` across a network that may split):
    /// when one has published no status for `contact_timeout_s`, a running trajectory halts.
    pub halt_without: Vec<String>,
    /// Silence (wall-clock s) after which a node of `halt_without` counts as lost; nodes
    /// publish their status every second.
    pub contact_timeout_s: f64,
    /// `ros2-control`: silence of the controller's joint states (s) that fails the start or
    /// aborts a running trajectory.
    pub controller_timeout_s: f64,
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
            halt_without: Vec::new(),
            contact_timeout_s: 2.5,
            controller_timeout_s: 5.0,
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
        let status_period = ugrasp_bus::STATUS_PERIOD.as_secs_f64();
        anyhow::ensure!(
            self.contact_timeout_s > status_period && self.contact_timeout_s.is_finite(),
            "contact_timeout_s must be longer than the {status_period} s between two statuses, got {}",
            self.contact_timeout_s
        );
        self.start.positions()?;
        anyhow::ensure!(
            self.controller_timeout_s > 0.0 && self.controller_timeout_s.is_finite(),
            "controller_timeout_s must be a positive number of seconds, got {}",
            self.controller_timeout_s
        );
        match self.backend.as_str() {
            "sim" | "ros2-control" => {}
            "kinova" if cfg!(feature = "kinova") => {}
            "kinova" => anyhow::bail!("backend `kinova` needs ugrasp built with `--features kinova`"),
            other => anyhow::bail!("backend must be `sim`, `ros2-control` or `kinova`, got `{other}`"),
        }
        Ok(())
    }
}

/// A named pose or joint positions.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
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

fn transform(
    parent: &str,
    child: &str,
    stamp: Time,
    pose: &ugrasp_robot::nalgebra::Isometry3<f64>,
) -> TransformStamped {
    TransformStamped {
        header: Header::new(stamp, parent),
        child_frame_id: child.into(),
        transform: ugrasp_robot::transform_msg(pose),
    }
}

/// The backend the parameters name (checked by `validate`).
async fn open_backend(
    bus: &ugrasp_bus::Bus,
    params: &Params,
    start: [f64; DOF],
) -> anyhow::Result<Box<dyn ArmBackend>> {
    #[cfg(feature = "kinova")]
    if params.backend == "kinova" {
        return Ok(Box::new(KinovaJaco { device: params.device.clone() }));
    }
    if params.backend == "ros2-control" {
        let timeout = Duration::from_secs_f64(params.controller_timeout_s);
        return Ok(Box::new(Ros2Control::open(bus, params.start_opening_m, timeout).await?));
    }
    Ok(Box::new(SimJaco::new(start, params.start_opening_m)))
}

/// Runs the node until shutdown: the executor's wiring to the bus. On the wall clock it steps
/// at `rate_hz`; under simulated time it steps at every tick of the clock (the simulator steps
/// the world and the arm together) and answers each with the joint state of that time.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let arm = Jaco::new(IkConfig::default())?;
    let mount = CameraMount::shipped()?;
    let ee_t_camera = mount.ee_t_camera();
    let start = params.start.positions()?;
    let mut backend = open_backend(&ctx.bus, &params, start).await?;
    backend.connect().map_err(anyhow::Error::msg)?;
    let period = Duration::from_secs_f64(1.0 / params.rate_hz);
    let config = ExecutorConfig {
        period_s: period.as_secs_f64(),
        // Simulated time cannot fall behind: the watchdog guards the wall clock only.
        watchdog_periods: if ctx.clock.is_simulated() { f64::INFINITY } else { params.watchdog_periods },
        start_tolerance: params.start_tolerance,
    };
    let mut executor = Executor::new(backend, Jaco::new(IkConfig::default())?, config);
    let joints = ctx.bus.publisher(JOINT_STATES).await?;
    let tf = ctx.bus.publisher(TF).await?;
    let statuses = ctx.bus.publisher(EXECUTION_STATUS).await?;
    let trajectories = ctx.bus.subscriber(TRAJECTORY, Buffering::Queue(8)).await?;
    let grippers = ctx.bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(32)).await?;
    let stops = ctx.bus.queryable(ARM_STOP_SERVICE).await?;
    let estops = ctx.bus.queryable(ARM_EMERGENCY_STOP_SERVICE).await?;
    let resets = ctx.bus.queryable(ARM_RESET_SERVICE).await?;
    let node_statuses =
        ctx.bus.subscriber_at::<NodeStatus>(ctx.bus.namespace().status_key("*"), Buffering::Queue(64)).await?;
    // Contact is a property of the network, so it runs on the wall clock even in simulation.
    let wall = std::time::Instant::now();
    let wall_s = || wall.elapsed().as_secs_f64();
    let mut contact = Contact::new(&params.halt_without, params.contact_timeout_s, wall_s());
    let mut tick = ctx.clock.interval(period);
    let mut sim_clock = ctx.clock.clone();
    let simulated = ctx.clock.is_simulated();
    let stats = ctx.bus.stats().clone();
    let publish = |list: Vec<ExecutionStatus>| {
        let statuses = &statuses;
        let stats = &stats;
        async move {
            for s in list {
                match s.state {
                    ExecutionStatus::SUCCEEDED if s.goal_id != 0 => stats.add("trajectories_succeeded", 1),
                    ExecutionStatus::ACCEPTED => stats.add("trajectories_accepted", 1),
                    ExecutionStatus::ABORTED if s.error_code == ExecutionStatus::PATH_TOLERANCE_VIOLATED => {
                        warn!("{}", s.message);
                        stats.set_last_error(s.message.clone());
                    }
                    _ => {}
                }
                if let Err(e) = statuses.put(&s).await {
                    warn!("{e}");
                }
            }
        }
    };
    loop {
        let now = tokio::select! {
            _ = ctx.shutdown.wait() => break,
            t = tick.tick(), if !simulated => t,
            t = sim_clock.changed(), if simulated => t,
            Some(t) = trajectories.recv() => {
                match executor.trajectory(&t.msg, ctx.clock.now()) {
                    Ok(list) => publish(list).await,
                    Err((s, reason)) => {
                        warn!("refused trajectory on '{}': {reason}", t.key);
                        stats.count_rejected(format!("'{}': {reason}", t.key));
                        publish(vec![s]).await;
                    }
                }
                continue;
            }
            Some(g) = grippers.recv() => {
                if let Err(reason) = executor.gripper(g.msg) {
                    stats.count_rejected(format!("'{}': {reason}", g.key));
                }
                continue;
            }
            Some(request) = stops.recv() => {
                let (s, stopped) = executor.stop(ctx.clock.now());
                if stopped { publish(vec![s.clone()]).await; }
                let _ = request.reply(&s).await;
                continue;
            }
            Some(request) = estops.recv() => {
                let s = executor.emergency_stop(ctx.clock.now());
                warn!("emergency stop");
                stats.set_last_error("emergency stop latched".into());
                publish(vec![s.clone()]).await;
                let _ = request.reply(&s).await;
                continue;
            }
            Some(request) = resets.recv() => {
                let _ = request.reply(&executor.reset(ctx.clock.now())).await;
                continue;
            }
            Some(s) = node_statuses.recv() => {
                contact.heard(&s.msg.node, wall_s());
                continue;
            }
        };
        if let Some(reason) = contact.lost(wall_s()) {
            if let Some(s) = executor.halt(now, &reason) {
                publish(vec![s]).await;
            }
        }
        let step = executor.step(now);
        publish(step.statuses).await;
        let sent = async {
            joints.put(&step.joint_state).await?;
            let base_t_ee = arm
                .forward(&step.positions)
                .map_err(|e| ugrasp_bus::Error::Refused { key: "tf".into(), reason: e.to_string() })?;
            let frames = TFMessage {
                transforms: vec![
                    transform(BASE_LINK, END_EFFECTOR_LINK, now, &base_t_ee),
                    transform(END_EFFECTOR_LINK, &mount.frame, now, &ee_t_camera),
                ],
            };
            tf.put(&frames).await
        };
        if let Err(e) = sent.await {
            warn!("{e}");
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
        assert!(e.to_string().contains("`sim`, `ros2-control` or `kinova`"), "{e}");
        assert!(with(StartPose::Named("home".into()), "ros2-control").validate().is_ok());
        if !cfg!(feature = "kinova") {
            let e = with(StartPose::Named("home".into()), "kinova").validate().unwrap_err();
            assert!(e.to_string().contains("--features kinova"), "{e}");
        }
    }
}
