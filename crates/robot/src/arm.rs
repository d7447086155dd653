//! The Jaco2 7-DOF arm on `k`: forward kinematics and inverse kinematics within joint limits.

use std::f64::consts::{PI, TAU};
use std::sync::Mutex;

use k::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use k::{InverseKinematicsSolver, JacobianIkSolver, SerialChain};

use crate::error::{Error, Result};

/// The robot description shipped with the project.
pub const JACO_URDF: &str = include_str!("../../../config/robot/j2s7s300.urdf");

/// Joints of the arm.
pub const DOF: usize = 7;

/// Joint names of the arm, base to wrist, as the URDF names them.
pub const JOINT_NAMES: [&str; DOF] = [
    "j2s7s300_joint_1",
    "j2s7s300_joint_2",
    "j2s7s300_joint_3",
    "j2s7s300_joint_4",
    "j2s7s300_joint_5",
    "j2s7s300_joint_6",
    "j2s7s300_joint_7",
];

/// The joint-state name of the gripper's opening between the fingers (m).
pub const GRIPPER_JOINT: &str = "j2s7s300_gripper_opening";

/// Kinova's Home pose (rad).
pub const HOME: [f64; DOF] = [4.71, 2.84, 0.0, 0.75, 4.62, 4.48, 4.88];

/// The observation pose: the eye-in-hand camera 0.55 m above the table at (0, −0.5) m in the
/// base frame, looking straight down (solved by IK for the shipped camera mount).
pub const OBSERVATION: [f64; DOF] = [4.9007, 3.4551, -0.2454, 1.9, 6.3577, 4.7343, 3.097];

/// All joints at π: straight up, singular.
pub const VERTICAL: [f64; DOF] = [PI; DOF];

/// Name of the base link.
pub const BASE_LINK: &str = "j2s7s300_link_base";

/// Name of the end-effector link (z approach, x finger closing).
pub const END_EFFECTOR_LINK: &str = "j2s7s300_end_effector";

/// One joint's limits.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// Joint name.
    pub name: String,
    /// Position range (rad), `None` for a continuous joint.
    pub position: Option<(f64, f64)>,
    /// Largest speed (rad/s).
    pub velocity: f64,
}

impl JointLimits {
    /// True if `q` is within the position range (always for continuous joints).
    pub fn contains(&self, q: f64) -> bool {
        self.position.is_none_or(|(lo, hi)| q >= lo - 1e-9 && q <= hi + 1e-9)
    }
}

/// How inverse kinematics searches.
#[derive(Debug, Clone, PartialEq)]
pub struct IkConfig {
    /// Accepted position error (m).
    pub position_tolerance_m: f64,
    /// Accepted orientation error (rad).
    pub angle_tolerance_rad: f64,
    /// Jacobian iterations per start.
    pub iterations: usize,
    /// Random starts after the seed.
    pub restarts: usize,
    /// Seed of the random starts (reproducible runs).
    pub rng_seed: u64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self { position_tolerance_m: 1e-3, angle_tolerance_rad: 5e-3, iterations: 100, restarts: 40, rng_seed: 1 }
    }
}

/// The arm: its kinematic chain, its limits and an IK solver.
pub struct Jaco {
    chain: Mutex<SerialChain<f64>>,
    limits: Vec<JointLimits>,
    solver: JacobianIkSolver<f64>,
    config: IkConfig,
    shoulder: Vector3<f64>,
    reach_m: f64,
}

impl std::fmt::Debug for Jaco {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Jaco").field("limits", &self.limits).field("config", &self.config).finish()
    }
}

impl Jaco {
    /// The arm of the shipped description.
    pub fn new(config: IkConfig) -> Result<Self> {
        Self::from_urdf("config/robot/j2s7s300.urdf", JACO_URDF, config)
    }

    /// The arm of a URDF text (`file` names it in errors).
    pub fn from_urdf(file: &str, urdf: &str, config: IkConfig) -> Result<Self> {
        let bad = |reason: String| Error::Config { file: file.to_owned(), reason };
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| bad(e.to_string()))?;
        let chain = k::Chain::<f64>::from(&robot);
        let end = chain.find_link(END_EFFECTOR_LINK).ok_or_else(|| bad(format!("no link {END_EFFECTOR_LINK}")))?;
        let arm = SerialChain::from_end(end);
        if arm.dof() != DOF {
            return Err(bad(format!("the chain to {END_EFFECTOR_LINK} has {} joints, not {DOF}", arm.dof())));
        }
        let limits = arm
            .iter_joints()
            .map(|j| {
                let urdf_joint = robot.joints.iter().find(|u| u.name == j.name);
                let velocity = urdf_joint.map_or(0.0, |u| u.limit.velocity);
                let position = j.limits.as_ref().map(|r| (r.min, r.max));
                JointLimits { name: j.name.clone(), position, velocity }
            })
            .collect::<Vec<_>>();
        if limits.iter().map(|l| l.name.as_str()).ne(JOINT_NAMES) {
            return Err(bad(format!("the arm's joints are not named {JOINT_NAMES:?}")));
        }
        if let Some(l) = limits.iter().find(|l| l.velocity.is_nan() || l.velocity <= 0.0) {
            return Err(bad(format!("joint {} has no velocity limit", l.name)));
        }
        let solver =
            JacobianIkSolver::new(config.position_tolerance_m, config.angle_tolerance_rad, 0.5, config.iterations);
        // The shoulder is joint 2's origin; the reach is its distance to the end effector
        // stretched out (Vertical), the longest the arm gets.
        arm.set_joint_positions_unchecked(&VERTICAL);
        arm.update_transforms();
        let shoulder = arm
            .find("j2s7s300_joint_2")
            .and_then(|n| n.world_transform())
            .ok_or_else(|| bad("no joint j2s7s300_joint_2".into()))?
            .translation
            .vector;
        // Stretched out is nearly the farthest the wrist offsets allow; 1 cm more keeps the
        // check a necessary condition only, never refusing a reachable pose.
        let reach_m = (arm.end_transform().translation.vector - shoulder).norm() + 0.01;
        Ok(Self { chain: Mutex::new(arm), limits, solver, config, shoulder, reach_m })
    }

    /// Joint limits, in chain order.
    pub fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    /// Joint names, in chain order.
    pub fn joint_names(&self) -> Vec<String> {
        self.limits.iter().map(|l| l.name.clone()).collect()
    }

    /// The shoulder (joint 2 origin) in the base frame, and the reach from it (m).
    pub fn reach(&self) -> (Vector3<f64>, f64) {
        (self.shoulder, self.reach_m)
    }

    /// The IK settings.
    pub fn ik_config(&self) -> &IkConfig {
        &self.config
    }

    fn check_dof(&self, q: &[f64]) -> Result<()> {
        if q.len() != DOF {
            return Err(Error::WrongDof { got: q.len(), expected: DOF });
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::NotFinite { what: format!("joint {}", self.limits[i].name) });
        }
        Ok(())
    }

    /// The first joint of `q` outside its limits, as an error.
    pub fn check_limits(&self, q: &[f64]) -> Result<()> {
        self.check_dof(q)?;
        for (l, &v) in self.limits.iter().zip(q) {
            if !l.contains(v) {
                let (lower, upper) = l.position.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
                return Err(Error::JointLimit { joint: l.name.clone(), value: v, lower, upper });
            }
        }
        Ok(())
    }

    /// Pose of the end effector in the base frame.
    pub fn forward(&self, q: &[f64]) -> Result<Isometry3<f64>> {
        Ok(self.frames(q)?.pop().unwrap_or_else(Isometry3::identity))
    }

    /// Poses of the seven joint frames, then the end effector, in the base frame.
    pub fn frames(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>> {
        self.check_dof(q)?;
        let chain = self.chain.lock().unwrap_or_else(|p| p.into_inner());
        chain.set_joint_positions_unchecked(q);
        chain.update_transforms();
        let mut frames: Vec<Isometry3<f64>> =
            self.limits.iter().filter_map(|l| chain.find(&l.name).and_then(|n| n.world_transform())).collect();
        frames.push(chain.end_transform());
        Ok(frames)
    }

    /// The arm's joint positions in a JointState, in the arm's order; an error names a missing
    /// or non-finite joint.
    pub fn positions_of(&self, state: &ugrasp_msgs::JointState) -> std::result::Result<Vec<f64>, String> {
        if state.name.len() != state.position.len() {
            return Err(format!("{} names but {} positions", state.name.len(), state.position.len()));
        }
        self.limits
            .iter()
            .map(|l| {
                let i = state
                    .name
                    .iter()
                    .position(|n| *n == l.name)
                    .ok_or_else(|| format!("no position for {}", l.name))?;
                let q = state.position[i];
                if q.is_finite() {
                    Ok(q)
                } else {
                    Err(format!("{} is not finite", l.name))
                }
            })
            .collect()
    }

    /// Joint positions that put the end effector at `target`, within limits, near `seed`.
    ///
    /// Starts from the seed, then from random configurations inside the limits. A solution's
    /// continuous joints are unwrapped to the seed's turn, and among the solutions found the
    /// one nearest the seed is returned. Errors say why there is none: out of reach, a joint
    /// limit, or no convergence.
    pub fn inverse(&self, target: &Isometry3<f64>, seed: &[f64]) -> Result<Vec<f64>> {
        self.check_dof(seed)?;
        let t = target.translation.vector;
        if !(t.iter().all(|v| v.is_finite()) && target.rotation.coords.iter().all(|v| v.is_finite())) {
            return Err(Error::NotFinite { what: "target pose".into() });
        }
        let distance_m = (t - self.shoulder).norm();
        if distance_m > self.reach_m {
            return Err(Error::OutOfReach { distance_m, reach_m: self.reach_m });
        }
        let chain = self.chain.lock().unwrap_or_else(|p| p.into_inner());
        let mut rng = SplitMix(self.config.rng_seed ^ seed.iter().fold(0u64, |h, v| h.rotate_left(7) ^ v.to_bits()));
        let mut best_miss: Option<(f64, f64)> = None;
        let mut limit_hit: Option<Error> = None;
        let mut found: Vec<Vec<f64>> = Vec::new();
        for attempt in 0..=self.config.restarts {
            let start: Vec<f64> = if attempt == 0 { self.clamp(seed) } else { self.random_configuration(&mut rng) };
            chain.set_joint_positions_unchecked(&start);
            let solved = self.solver.solve(&chain, target);
            let q = chain.joint_positions();
            // k clamps a converged solution into the limits, which can move it off the target:
            // judge what it returns by its own forward kinematics.
            chain.set_joint_positions_unchecked(&q);
            chain.update_transforms();
            let (dp, da) = pose_error(&chain.end_transform(), target);
            let reached = dp <= self.config.position_tolerance_m * 1.5 && da <= self.config.angle_tolerance_rad * 1.5;
            match (solved, reached) {
                (Ok(()), true) => {
                    let q = self.unwrap_to(&q, seed);
                    match self.check_limits(&q) {
                        Ok(()) => found.push(q),
                        Err(e) => limit_hit = Some(e),
                    }
                }
                (Ok(()), false) => {
                    limit_hit.get_or_insert_with(|| self.limit_error_near(&q));
                }
                (Err(_), _) => {
                    if best_miss.is_none_or(|(p, _)| dp < p) {
                        best_miss = Some((dp, da));
                    }
                }
            }
            // The seed's own solution is the nearest there is; after restarts, look for a
            // couple more and keep the nearest.
            if (attempt == 0 && !found.is_empty()) || found.len() >= 3 {
                break;
            }
        }
        if let Some(best) = found.into_iter().min_by(|a, b| distance(a, seed).total_cmp(&distance(b, seed))) {
            return Ok(best);
        }
        Err(limit_hit.unwrap_or_else(|| {
            let (position_error_m, angle_error_rad) = best_miss.unwrap_or((f64::INFINITY, f64::INFINITY));
            Error::NoConvergence { attempts: self.config.restarts + 1, position_error_m, angle_error_rad }
        }))
    }

    fn limit_error_near(&self, q: &[f64]) -> Error {
        // The solver clamped some joint to a bound: name the joint sitting on its bound.
        for (l, &v) in self.limits.iter().zip(q) {
            if let Some((lo, hi)) = l.position {
                if (v - lo).abs() < 1e-6 || (v - hi).abs() < 1e-6 {
                    return Error::JointLimit { joint: l.name.clone(), value: v, lower: lo, upper: hi };
                }
            }
        }
        Error::NoConvergence { attempts: 1, position_error_m: f64::NAN, angle_error_rad: f64::NAN }
    }

    fn clamp(&self, q: &[f64]) -> Vec<f64> {
        self.limits.iter().zip(q).map(|(l, &v)| l.position.map_or(v, |(lo, hi)| v.clamp(lo, hi))).collect()
    }

    /// A configuration drawn uniformly inside the limits (continuous joints over one turn).
    pub fn random_configuration(&self, rng: &mut SplitMix) -> Vec<f64> {
        self.limits
            .iter()
            .map(|l| {
                let x = rng.uniform();
                l.position.map_or(x * TAU, |(lo, hi)| lo + x * (hi - lo))
            })
            .collect()
    }

    /// `q` with each continuous joint moved by whole turns to lie within π of `reference`.
    pub fn unwrap_to(&self, q: &[f64], reference: &[f64]) -> Vec<f64> {
        self.limits
            .iter()
            .zip(q.iter().zip(reference))
            .map(|(l, (&v, &r))| if l.position.is_none() { v + TAU * ((r - v) / TAU).round() } else { v })
            .collect()
    }
}

/// Position (m) and angle (rad) between two poses.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

/// A pose from a translation and roll-pitch-yaw angles (rad).
pub fn pose_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// A small reproducible random generator (SplitMix64) for restarts and benchmarks.
#[derive(Debug, Clone)]
pub struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A standard normal sample (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
