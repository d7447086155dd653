//! The arm's hardware interface, and the simulated Jaco behind it.
//!
//! A backend owns the arm, through three capabilities: [`Lifecycle`] (connect), [`ArmMotion`]
//! (joint states, a checked trajectory that replaces the running one, stop, step) and
//! [`Gripper`]. The driver reaches a backend only through the safety layer
//! ([`crate::Guarded`]), so a real Kinova backend slots in where [`SimJaco`] is today (see the
//! docs/nodes.md, "Adding a hardware backend") and gets the same checks.

use ugrasp_robot::DOF;

/// A trajectory ready to run: times from its start, positions and velocities per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Time of each point from the start (s), strictly increasing, the first 0.
    pub times: Vec<f64>,
    /// Positions (rad), DOF per point.
    pub positions: Vec<[f64; DOF]>,
    /// Velocities (rad/s), DOF per point.
    pub velocities: Vec<[f64; DOF]>,
    /// The trajectory's id for status reports.
    pub goal_id: u64,
}

impl Trajectory {
    /// Duration (s).
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Position and velocity at time `t` from the start: cubic Hermite between points (the
    /// positions and velocities both match at every point), held at the ends.
    pub fn sample(&self, t: f64) -> ([f64; DOF], [f64; DOF]) {
        let last = self.times.len() - 1;
        if t <= 0.0 {
            return (self.positions[0], self.velocities[0]);
        }
        if t >= self.times[last] {
            return (self.positions[last], [0.0; DOF]);
        }
        let i = self.times.partition_point(|&ti| ti <= t).saturating_sub(1).min(last - 1);
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        let h = t1 - t0;
        let s = (t - t0) / h;
        let (h00, h10, h01, h11) = (
            2.0 * s.powi(3) - 3.0 * s * s + 1.0,
            s.powi(3) - 2.0 * s * s + s,
            -2.0 * s.powi(3) + 3.0 * s * s,
            s.powi(3) - s * s,
        );
        let (d00, d10, d01, d11) =
            (6.0 * s * s - 6.0 * s, 3.0 * s * s - 4.0 * s + 1.0, -6.0 * s * s + 6.0 * s, 3.0 * s * s - 2.0 * s);
        let (mut q, mut qd) = ([0.0; DOF], [0.0; DOF]);
        for j in 0..DOF {
            let (p0, p1, v0, v1) =
                (self.positions[i][j], self.positions[i + 1][j], self.velocities[i][j], self.velocities[i + 1][j]);
            q[j] = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1;
            qd[j] = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h;
        }
        (q, qd)
    }
}

/// What a backend reports about a running trajectory after a step.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// Nothing is running.
    Idle,
    /// Running, this far in (s).
    Executing {
        /// Its id.
        goal_id: u64,
        /// Time since it started (s).
        elapsed: f64,
    },
    /// It reached its last point.
    Succeeded {
        /// Its id.
        goal_id: u64,
    },
    /// The hardware stopped following it (a joint lagging beyond tolerance, the goal not
    /// reached in time, its state gone silent); the arm was stopped.
    Aborted {
        /// Its id.
        goal_id: u64,
        /// Why.
        reason: String,
    },
}

/// Opening the connection to the hardware (after openrr's arci: each capability its own trait).
pub trait Lifecycle {
    /// Opens the connection to the arm.
    fn connect(&mut self) -> Result<(), String>;
}

/// Following joint trajectories.
pub trait ArmMotion {
    /// Joint positions and velocities now.
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]);
    /// Starts a checked trajectory, replacing any running one; returns the replaced one's id.
    fn execute(&mut self, trajectory: Trajectory) -> Option<u64>;
    /// Stops at once and holds the current position; returns the stopped trajectory's id.
    fn stop(&mut self) -> Option<u64>;
    /// Advances by `dt` seconds (the simulator integrates; hardware polls).
    fn step(&mut self, dt: f64) -> Progress;
}

/// The gripper.
pub trait Gripper {
    /// Gripper opening now (m).
    fn gripper_opening(&self) -> f64;
    /// Moves the gripper toward an opening (m).
    fn set_gripper(&mut self, opening_m: f64);
    /// Stops the fingers where they are.
    fn hold_gripper(&mut self);
}

/// The arm as the driver sees it: every capability. Any type with all three is one.
pub trait ArmBackend: Lifecycle + ArmMotion + Gripper + Send {}

impl<T: Lifecycle + ArmMotion + Gripper + Send + ?Sized> ArmBackend for T {}

impl<T: Lifecycle + ?Sized> Lifecycle for Box<T> {
    fn connect(&mut self) -> Result<(), String> {
        (**self).connect()
    }
}

impl<T: ArmMotion + ?Sized> ArmMotion for Box<T> {
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]) {
        (**self).joint_state()
    }
    fn execute(&mut self, trajectory: Trajectory) -> Option<u64> {
        (**self).execute(trajectory)
    }
    fn stop(&mut self) -> Option<u64> {
        (**self).stop()
    }
    fn step(&mut self, dt: f64) -> Progress {
        (**self).step(dt)
    }
}

impl<T: Gripper + ?Sized> Gripper for Box<T> {
    fn gripper_opening(&self) -> f64 {
        (**self).gripper_opening()
    }
    fn set_gripper(&mut self, opening_m: f64) {
        (**self).set_gripper(opening_m)
    }
    fn hold_gripper(&mut self) {
        (**self).hold_gripper()
    }
}

/// The simulated Jaco: joints follow the trajectory exactly, the gripper moves at a finite speed.
#[derive(Debug, Clone)]
pub struct SimJaco {
    q: [f64; DOF],
    qd: [f64; DOF],
    opening: f64,
    target_opening: f64,
    /// Gripper speed (m/s).
    pub gripper_speed: f64,
    active: Option<(Trajectory, f64)>,
}

impl SimJaco {
    /// An arm at rest at `start`, gripper open to `opening` m.
    pub fn new(start: [f64; DOF], opening: f64) -> Self {
        Self { q: start, qd: [0.0; DOF], opening, target_opening: opening, gripper_speed: 0.1, active: None }
    }
}

impl Lifecycle for SimJaco {
    fn connect(&mut self) -> Result<(), String> {
        Ok(())
    }
}

impl Gripper for SimJaco {
    fn gripper_opening(&self) -> f64 {
        self.opening
    }
    fn set_gripper(&mut self, opening_m: f64) {
        self.target_opening = opening_m;
    }
    fn hold_gripper(&mut self) {
        self.target_opening = self.opening;
    }
}

impl ArmMotion for SimJaco {
    fn joint_state(&self) -> ([f64; DOF], [f64; DOF]) {
        (self.q, self.qd)
    }
    fn execute(&mut self, trajectory: Trajectory) -> Option<u64> {
        self.active.replace((trajectory, 0.0)).map(|(t, _)| t.goal_id)
    }
    fn stop(&mut self) -> Option<u64> {
        self.qd = [0.0; DOF];
        self.active.take().map(|(t, _)| t.goal_id)
    }
    fn step(&mut self, dt: f64) -> Progress {
        // The fingers move on the arm's steps.
        let max_move = self.gripper_speed * dt;
        self.opening += (self.target_opening - self.opening).clamp(-max_move, max_move);
        let Some((trajectory, elapsed)) = &mut self.active else {
            self.qd = [0.0; DOF];
            return Progress::Idle;
        };
        *elapsed += dt;
        let (q, qd) = trajectory.sample(*elapsed);
        self.q = q;
        self.qd = qd;
        let goal_id = trajectory.goal_id;
        if *elapsed >= trajectory.duration() {
            self.active = None;
            self.qd = [0.0; DOF];
            Progress::Succeeded { goal_id }
        } else {
            Progress::Executing { goal_id, elapsed: *elapsed }
        }
    }
}
