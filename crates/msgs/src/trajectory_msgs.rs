//! `trajectory_msgs`: joint-space trajectories.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::{Duration, DURATION};
use crate::definition::message;
use crate::std_msgs::{Header, HEADER};

/// One waypoint of a joint trajectory.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    /// Joint positions (rad), in `joint_names` order.
    pub positions: Vec<f64>,
    /// Joint velocities (rad/s).
    pub velocities: Vec<f64>,
    /// Joint accelerations (rad/s²).
    pub accelerations: Vec<f64>,
    /// Joint efforts (N·m).
    pub effort: Vec<f64>,
    /// When this point is to be reached, from the trajectory's start.
    pub time_from_start: Duration,
}

/// A timed sequence of joint-space waypoints.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    /// Start time (zero: start on receipt) and frame.
    pub header: Header,
    /// Names of the joints each point lists.
    pub joint_names: Vec<String>,
    /// Waypoints, in time order.
    pub points: Vec<JointTrajectoryPoint>,
}

message!(
    JointTrajectoryPoint,
    JOINT_TRAJECTORY_POINT,
    "trajectory_msgs/msg/JointTrajectoryPoint",
    [DURATION],
    "float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n"
);
message!(
    JointTrajectory,
    JOINT_TRAJECTORY,
    "trajectory_msgs/msg/JointTrajectory",
    [HEADER, JOINT_TRAJECTORY_POINT],
    "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points\n"
);
