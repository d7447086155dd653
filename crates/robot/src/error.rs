//! Errors of the robot crate: why a pose is out of reach, why a plan cannot be made.

/// Why something the arm was asked to do cannot be done.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The target is further from the shoulder than the arm reaches.
    #[error("out of reach: target is {distance_m:.3} m from the shoulder, the arm reaches {reach_m:.3} m")]
    OutOfReach {
        /// Shoulder-to-target distance (m).
        distance_m: f64,
        /// The arm's reach (m).
        reach_m: f64,
    },
    /// The only configurations that reach the target break a joint limit.
    #[error("joint limit: {joint} would be at {value:.3} rad, limits {lower:.3} … {upper:.3}")]
    JointLimit {
        /// Joint name.
        joint: String,
        /// The value it would need.
        value: f64,
        /// Lower limit (rad).
        lower: f64,
        /// Upper limit (rad).
        upper: f64,
    },
    /// No start converged to the target.
    #[error("no convergence after {attempts} starts: best {position_error_m:.4} m, {angle_error_rad:.4} rad from the target")]
    NoConvergence {
        /// Starts tried.
        attempts: usize,
        /// Smallest position error reached (m).
        position_error_m: f64,
        /// Angle error at that start (rad).
        angle_error_rad: f64,
    },
    /// A joint vector of the wrong length.
    #[error("{got} joint values given, the arm has {expected}")]
    WrongDof {
        /// Values given.
        got: usize,
        /// Joints of the arm.
        expected: usize,
    },
    /// A value that is not finite where a number was needed.
    #[error("{what} is not a finite number")]
    NotFinite {
        /// What it was.
        what: String,
    },
    /// A trajectory point breaks a limit (a bug in planning, caught before publishing).
    #[error("trajectory point {index}: {reason}")]
    LimitViolation {
        /// Point index.
        index: usize,
        /// What is broken.
        reason: String,
    },
    /// The robot description or a config file is wrong.
    #[error("{file}: {reason}")]
    Config {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
}

/// Result of the robot crate.
pub type Result<T> = std::result::Result<T, Error>;
