//! A backend for an arm that ros2_control drives: checked trajectories go to a
//! `joint_trajectory_controller`'s command topic, the arm's state comes from the controller's
//! joint states. The driver's safety layer, stops, watchdogs and statuses stay the driver's;
//! the controller only follows. Its two topics ([`CONTROLLER_COMMAND`], [`CONTROLLER_STATE`])
//! are remapped onto the controller's names in the launch file (ROS 2's layout:
//! `/joint_trajectory_controller/joint_trajectory`, `/joint_states`).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tracing::warn;
use ugrasp_bus::{Buffering, Bus};
use ugrasp_interfaces::{CONTROLLER_COMMAND, CONTROLLER_STATE};
use ugrasp_msgs::{Header, JointState, JointTrajectory, JointTrajectoryPoint, Time};
use ugrasp_robot::{DOF, JOINT_NAMES};

use crate::backend::{ArmMotion, Gripper, Lifecycle, Progress, Trajectory};

/// What the controller last reported, in the driver's joint order.
#[derive(Debug, Default)]
struct Measured {
    positions: [f64; DOF],
    velocities: [f64; DOF],
    /// When the last complete state came.
    heard: Option<Instant>,
    /// Why the last state could not be used (a joint missing, a length that does not match).
    fault: Option<String>,
}

/// The ros2_control backend: a bridge task on the bus, and the trajectory it follows.
#[derive(Debug)]
pub struct Ros2Control {
    measured: Arc<Mutex<Measured>>,
    commands: tokio::sync::mpsc::UnboundedSender<JointTrajectory>,
    running: Option<(Trajectory, f64)>,
    /// Most a measured joint may lag the trajectory (rad) before the goal is aborted.
    path_tolerance: f64,
    /// How close to the last point counts as there (rad).
    goal_tolerance: f64,
    /// How long past its end a trajectory may take to settle (s).
    goal_time_s: f64,
    /// Silence of the controller's joint states that stops the arm (s).
    state_timeout: Duration,
    gripper: f64,
}

impl Ros2Control {
    /// Starts the bridge on `bus` (a publisher of the controller's commands, a subscriber of its
    /// joint states) and waits up to `state_timeout` for the first state.
    pub async fn open(bus: &Bus, opening_m: f64, state_timeout: Duration) -> anyhow::Result<Self> {
        let publisher = bus.publisher(CONTROLLER_COMMAND).await?;
        let states = bus.subscriber(CONTROLLER_STATE, Buffering::Latest).await?;
        let measured: Arc<Mutex<Measured>> = Arc::default();
        let (commands, mut queue) = tokio::sync::mpsc::unbounded_channel::<JointTrajectory>();
        let sink = measured.clone();
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    command = queue.recv() => match command {
                        Some(c) => if let Err(e) = publisher.put(&c).await { warn!("ros2_control command: {e}") },
                        None => break,
                    },
                    state = states.recv() => match state {
                        Some(s) => record(&sink, &s.msg, &s.key),
                        None => break,
                    },
                }
            }
        });
        // The first state, so that `connect` can say whether the controller is there.
        let deadline = Instant::now() + state_timeout;
        while Instant::now() < deadline && measured.lock().is_ok_and(|m| m.heard.is_none()) {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        Ok(Self {
            measured,
            commands,
            running: None,
            path_tolerance: 0.25,
            goal_tolerance: 0.02,
            goal_time_s: 2.0,
            state_timeout,
            gripper: opening_m,
        })
    }

    fn send(&self, msg: JointTrajectory) {
        if self.commands.send(msg).is_err() {
            warn!("ros2_control: the bridge to the controller has ended");
        }
    }

    /// The trajectory as the controller takes it: joint names, points with times from start.
    fn message(trajectory: &Trajectory) -> JointTrajectory {
        JointTrajectory {
            header: Header::new(Time::default(), ""),
            joint_names: JOINT_NAMES.iter().map(|n| (*n).to_owned()).collect(),
            points: trajectory
                .times
                .iter()
                .zip(trajectory.positions.iter().zip(&trajectory.velocities))
                .map(|(t, (p, v))| JointTrajectoryPoint {
                    positions: p.to_vec(),
                    velocities: v.to_vec(),
                    time_from_start: ugrasp_msgs::Duration::from_std(Duration::from_secs_f64(*t)),
                    ..Default::default()
                })
                .collect(),
        }
    }
}

/// Takes a joint state from the controller, or notes why it cannot.
fn record(measured: &Mutex<Measured>, js: &JointState, key: &str) {
    let Ok(mut m) = measured.lock() else { return };
    let mut positions = [0.0; DOF];
    let mut velocities = [0.0; DOF];
    for (j, name) in JOINT_NAMES.iter().enumerate() {
        let Some(i) = js.name.iter().position(|n| n == name) else {
            m.fault = Some(format!("'{key}': joint '{name}' is not among {:?}", js.name));
            return;
        };
        let Some(&p) = js.position.get(i).filter(|p| p.is_finite()) else {
            m.fault = Some(format!("'{key}': no finite position for joint '{name}'"));
            return;
        };
        positions[j] = p;
        velocities[j] = js.velocity.get(i).copied().filter(|v| v.is_finite()).unwrap_or(0.0);
    }
    *m = Measured { positions, velocities, heard: Some(Instant::now()), fault: None };
}

impl Lifecycle for Ros2Control {
    /// Connected once the controller's first complete joint state came ([`Ros2Control::open`]
    /// waits for it).
    fn connect(&mut self) -> Result<(), String> {
        let m = self.measured.lock().map_err(|_| "ros2_control state poisoned".to_owned())?;
        if m.heard.is_some() {
            return Ok(());
        }
        let why = m.fault.clone().unwrap_or_else(|| "nothing published".into());
        Err(format!(
            "ros2_control: no joint state from the controller on `{}` within {:.1} s ({why}); is the \
             controller up, and `{}` remapped onto its joint states (`remap = [\"{}:=/joint_states\"]`)?",
            CONTROLLER_STATE.path,
            self.state_timeout.as_secs_f64(),
            CONTROLLER_STATE.path,
            CONTROLLER_STATE.path
        ))
    }
}

impl ArmMotion for Ros2Control {
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]) {
        self.measured.lock().map(|m| (m.positions, m.velocities)).unwrap_or(([0.0; DOF], [0.0; DOF]))
    }

    fn execute(&mut self, trajectory: Trajectory) -> Option<u64> {
        self.send(Self::message(&trajectory));
        self.running.replace((trajectory, 0.0)).map(|(t, _)| t.goal_id)
    }

    /// An empty trajectory: the joint_trajectory_controller stops and holds where it is.
    fn stop(&mut self) -> Option<u64> {
        let stopped = self.running.take().map(|(t, _)| t.goal_id);
        self.send(JointTrajectory {
            joint_names: JOINT_NAMES.iter().map(|n| (*n).to_owned()).collect(),
            ..Default::default()
        });
        stopped
    }

    fn step(&mut self, dt: f64) -> Progress {
        let (positions, heard) = match self.measured.lock() {
            Ok(m) => (m.positions, m.heard),
            Err(_) => return Progress::Idle,
        };
        let Some((trajectory, elapsed)) = self.running.as_mut() else { return Progress::Idle };
        *elapsed += dt;
        let (goal_id, elapsed) = (trajectory.goal_id, *elapsed);
        let silent = heard.is_none_or(|t| t.elapsed() > self.state_timeout);
        let (expected, _) = trajectory.sample(elapsed);
        let lag = positions.iter().zip(&expected).map(|(p, e)| (p - e).abs()).fold(0.0, f64::max);
        let reason = if silent {
            Some(format!(
                "the controller's joint states went silent for over {:.1} s",
                self.state_timeout.as_secs_f64()
            ))
        } else if lag > self.path_tolerance {
            Some(format!("a joint lags the trajectory by {lag:.3} rad (tolerance {:.3})", self.path_tolerance))
        } else if elapsed > trajectory.duration() + self.goal_time_s {
            Some(format!(
                "the goal was not reached within {:.1} s of the trajectory's end (off by {lag:.3} rad)",
                self.goal_time_s
            ))
        } else {
            None
        };
        if let Some(reason) = reason {
            self.stop();
            return Progress::Aborted { goal_id, reason };
        }
        if elapsed >= trajectory.duration() && lag <= self.goal_tolerance {
            self.running = None;
            return Progress::Succeeded { goal_id };
        }
        Progress::Executing { goal_id, elapsed }
    }
}

/// The fingers are not driven through ros2_control here (its gripper controllers are actions):
/// the commanded opening is kept and reported.
impl Gripper for Ros2Control {
    fn gripper_opening(&self) -> f64 {
        self.gripper
    }

    fn set_gripper(&mut self, opening_m: f64) {
        self.gripper = opening_m;
    }

    fn hold_gripper(&mut self) {}
}
