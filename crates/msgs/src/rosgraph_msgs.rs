//! `rosgraph_msgs`: Clock, the simulated time a simulator publishes on `clock`.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::{Time, TIME};
use crate::definition::message;

/// The current simulated time (ROS 2's `/clock`, read by nodes with `use_sim_time`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    /// Simulated time now.
    pub clock: Time,
}

message!(Clock, CLOCK, "rosgraph_msgs/msg/Clock", [TIME], "builtin_interfaces/Time clock\n");
