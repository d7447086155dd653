//! The real Jaco behind the backend capabilities, built with `--features kinova`.
//!
//! This is where a Kinova driver goes: open the arm with Kinova's SDK (the Kinova-ROS
//! `kinova_driver` API or Kortex for Gen3) in `connect`, read joint angles in `joint_state`,
//! stream the checked trajectory's points at 100 Hz from `step`, and map stop and the gripper
//! onto the SDK's calls. The SDK is not part of this build, so `connect` refuses with a message
//! saying so, and the node exits with it instead of pretending to drive an arm.

use ugrasp_robot::DOF;

use crate::backend::{ArmMotion, Gripper, Lifecycle, Progress, Trajectory};

/// A Kinova Jaco on a USB or Ethernet link.
#[derive(Debug, Clone)]
pub struct KinovaJaco {
    /// Which arm: a serial number or an address.
    pub device: String,
}

impl Lifecycle for KinovaJaco {
    fn connect(&mut self) -> Result<(), String> {
        Err(format!(
            "cannot open Kinova arm '{}': this build has the kinova backend's interface but no Kinova SDK binding; \
             link the SDK and fill in nodes/arm-driver/src/kinova.rs (docs/nodes.md: \"Adding a hardware backend\")",
            self.device
        ))
    }
}

impl ArmMotion for KinovaJaco {
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]) {
        ([0.0; DOF], [0.0; DOF])
    }
    fn execute(&mut self, _trajectory: Trajectory) -> Option<u64> {
        None
    }
    fn stop(&mut self) -> Option<u64> {
        None
    }
    fn step(&mut self, _dt: f64) -> Progress {
        Progress::Idle
    }
}

impl Gripper for KinovaJaco {
    fn gripper_opening(&self) -> f64 {
        0.0
    }
    fn set_gripper(&mut self, _opening_m: f64) {}
    fn hold_gripper(&mut self) {}
}
