//! The safety layer over any backend: a trajectory reaches the arm only once it passed the
//! checks (joints, shape, timing, limits between the points, a start at the current state), a
//! gripper opening only within the gripper's range, and a stop holds the fingers too. The
//! executor talks to its backend through this layer alone.

use ugrasp_msgs::JointTrajectory;
use ugrasp_robot::{Jaco, DOF};

use crate::backend::{ArmBackend, ArmMotion, Gripper, Lifecycle, Progress, Trajectory};
use crate::checks::{check_trajectory, Refusal};

/// Most the gripper opens (m).
pub const MAX_OPENING_M: f64 = 0.13;

/// A backend behind the safety checks.
#[derive(Debug)]
pub struct Guarded<B> {
    inner: B,
    arm: Jaco,
    start_tolerance: f64,
}

impl<B: ArmBackend> Guarded<B> {
    /// `inner` behind the checks of `arm`; a trajectory may start up to `start_tolerance` rad
    /// from the current positions.
    pub fn new(inner: B, arm: Jaco, start_tolerance: f64) -> Self {
        Self { inner, arm, start_tolerance }
    }

    /// The arm the checks use.
    pub fn arm(&self) -> &Jaco {
        &self.arm
    }

    /// Checks a trajectory message against the arm and where it is now: the trajectory to run,
    /// or why it may not.
    pub fn check(&self, msg: &JointTrajectory) -> Result<Trajectory, Refusal> {
        check_trajectory(&self.arm, msg, &self.inner.joint_state().0, self.start_tolerance)
    }
}

impl<B: ArmBackend> Lifecycle for Guarded<B> {
    fn connect(&mut self) -> Result<(), String> {
        self.inner.connect()
    }
}

impl<B: ArmBackend> ArmMotion for Guarded<B> {
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]) {
        self.inner.joint_state()
    }
    /// Runs a trajectory that [`check`](Self::check) made (its checks are not repeated).
    fn execute(&mut self, trajectory: Trajectory) -> Option<u64> {
        self.inner.execute(trajectory)
    }
    /// Stops the arm and holds the fingers where they are.
    fn stop(&mut self) -> Option<u64> {
        self.inner.hold_gripper();
        self.inner.stop()
    }
    fn step(&mut self, dt: f64) -> Progress {
        self.inner.step(dt)
    }
}

impl<B: ArmBackend> Gripper for Guarded<B> {
    fn gripper_opening(&self) -> f64 {
        self.inner.gripper_opening()
    }
    /// Clamped to the gripper's range (0 … [`MAX_OPENING_M`]); NaN closes nothing.
    fn set_gripper(&mut self, opening_m: f64) {
        if opening_m.is_finite() {
            self.inner.set_gripper(opening_m.clamp(0.0, MAX_OPENING_M));
        }
    }
    fn hold_gripper(&mut self) {
        self.inner.hold_gripper()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::SimJaco;
    use ugrasp_robot::{IkConfig, HOME};

    #[test]
    fn the_layer_clamps_the_gripper_and_a_stop_holds_the_fingers() {
        let mut g = Guarded::new(SimJaco::new(HOME, 0.05), Jaco::new(IkConfig::default()).unwrap(), 0.05);
        g.set_gripper(1.0);
        for _ in 0..200 {
            g.step(0.01);
        }
        assert!((g.gripper_opening() - MAX_OPENING_M).abs() < 1e-9, "{}", g.gripper_opening());
        g.set_gripper(f64::NAN);
        g.set_gripper(0.0);
        g.step(0.1);
        let closing = g.gripper_opening();
        assert!(closing < MAX_OPENING_M);
        g.stop();
        g.step(0.1);
        assert_eq!(g.gripper_opening(), closing, "the fingers hold after a stop");
        // A trajectory far from where the arm is does not pass.
        let far = ugrasp_msgs::JointTrajectory {
            joint_names: g.arm().joint_names(),
            points: vec![ugrasp_msgs::JointTrajectoryPoint {
                positions: HOME.iter().map(|q| q + 0.5).collect(),
                velocities: vec![0.0; DOF],
                ..Default::default()
            }],
            ..Default::default()
        };
        assert!(g.check(&far).is_err());
    }
}
