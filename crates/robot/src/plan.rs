//! The open-loop grasp of the paper's Algorithm 1: pre-grasp back along the approach axis,
//! a straight approach, close, lift, retreat; timed within the arm's limits.

use k::nalgebra::{Isometry3, Translation3, Vector3};
use serde::Deserialize;

use crate::arm::Jaco;
use crate::error::{Error, Result};
use crate::trajectory::{cartesian_line, check_points, time_path, MotionLimits, TimedPoint};

/// How grasps are planned.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanConfig {
    /// Pre-grasp distance back along the approach axis (m).
    pub approach_distance_m: f64,
    /// How far past the seen surface point the fingertips go, along the approach (m): the
    /// camera sees the top of an object, the fingers must close below it.
    pub grasp_depth_offset_m: f64,
    /// Lift after closing, straight up in the base frame (m).
    pub lift_height_m: f64,
    /// Fraction of the joint velocity limits to use, in (0, 1].
    pub speed_scale: f64,
    /// Joint acceleration limit (rad/s²).
    pub acceleration: f64,
    /// Time between trajectory points (s); the real driver streams at 100 Hz.
    pub dt: f64,
    /// Largest Cartesian step between solved points on a straight line (m).
    pub line_step_m: f64,
    /// Largest distance of the tool from a straight line (m).
    pub line_tolerance_m: f64,
    /// Time given to the fingers to close (s).
    pub close_time_s: f64,
    /// Opening beyond the grasp width while approaching (m).
    pub open_margin_m: f64,
    /// Smallest and largest opening of the gripper (m).
    pub opening_range_m: [f64; 2],
    /// Grip force when closing (N).
    pub grip_effort: f64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            approach_distance_m: 0.10,
            grasp_depth_offset_m: 0.025,
            lift_height_m: 0.10,
            speed_scale: 0.5,
            acceleration: 1.0,
            dt: 0.01,
            line_step_m: 0.01,
            line_tolerance_m: 0.005,
            close_time_s: 1.0,
            open_margin_m: 0.02,
            opening_range_m: [0.0, 0.13],
            grip_effort: 20.0,
        }
    }
}

impl PlanConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: &str| Err(Error::Config { file: "planner parameters".into(), reason: reason.into() });
        if !(self.speed_scale > 0.0 && self.speed_scale <= 1.0) {
            return bad("speed_scale must be in (0, 1]");
        }
        if !(self.acceleration > 0.0 && self.dt > 0.0 && self.line_step_m > 0.0 && self.line_tolerance_m > 0.0) {
            return bad("acceleration, dt, line_step_m and line_tolerance_m must be positive");
        }
        if !(self.approach_distance_m >= 0.0
            && self.grasp_depth_offset_m >= 0.0
            && self.lift_height_m >= 0.0
            && self.close_time_s >= 0.0)
        {
            return bad("distances and times must not be negative");
        }
        if !(self.opening_range_m[0] >= 0.0 && self.opening_range_m[0] < self.opening_range_m[1]) {
            return bad("opening_range_m must be [min, max] with 0 ≤ min < max");
        }
        Ok(())
    }

    /// The fingertips' pose for a grasp at the seen surface point `seen` (z the approach): the
    /// point pushed `grasp_depth_offset_m` on along the approach.
    pub fn fingertips(&self, seen: &Isometry3<f64>) -> Isometry3<f64> {
        seen * Translation3::new(0.0, 0.0, self.grasp_depth_offset_m)
    }

    /// A grasp width clamped to what the gripper opens to.
    pub fn clamp_opening(&self, width_m: f64) -> f64 {
        width_m.clamp(self.opening_range_m[0], self.opening_range_m[1])
    }
}

/// A stage of the grasp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Joint-space move to the pre-grasp.
    PreGrasp,
    /// Straight line to the grasp.
    Approach,
    /// Fingers closing, arm still.
    Close,
    /// Straight up.
    Lift,
    /// Joint-space move back to where it started.
    Retreat,
}

/// A gripper opening to reach at a time of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperEvent {
    /// Time from the trajectory's start (s).
    pub t: f64,
    /// Opening (m).
    pub opening_m: f64,
    /// Force (N); 0 for the default.
    pub effort: f64,
}

/// A planned grasp: the timed joint trajectory, its stages and the gripper's commands.
#[derive(Debug, Clone)]
pub struct GraspPlan {
    /// Every point, with positions, velocities and accelerations.
    pub points: Vec<TimedPoint>,
    /// Each stage and the time it starts (s).
    pub phases: Vec<(Phase, f64)>,
    /// Gripper commands in time order.
    pub gripper: Vec<GripperEvent>,
    /// The fingertips' pose at the grasp in the base frame (the offset applied).
    pub grasp: Isometry3<f64>,
    /// The pre-grasp pose in the base frame.
    pub pre_grasp: Isometry3<f64>,
}

impl GraspPlan {
    /// Total duration (s).
    pub fn duration(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.t)
    }
}

/// Plans the grasp of `grasp` (base frame, z approach, x closing; the seen surface point) with
/// opening `width_m`, starting at rest at `current`. The fingertips go `grasp_depth_offset_m`
/// past the surface point.
pub fn plan_grasp(
    arm: &Jaco,
    current: &[f64],
    grasp: &Isometry3<f64>,
    width_m: f64,
    config: &PlanConfig,
) -> Result<GraspPlan> {
    config.validate()?;
    arm.check_limits(current)?;
    let grasp = &config.fingertips(grasp);
    let limits = MotionLimits::for_arm(arm, config.acceleration, config.speed_scale, config.dt);
    let pre_grasp = grasp * Translation3::new(0.0, 0.0, -config.approach_distance_m);
    let lifted = Translation3::from(Vector3::new(0.0, 0.0, config.lift_height_m)) * grasp;

    // Solve the far end first: a grasp out of reach fails before any path is built.
    let q_grasp_check = arm.inverse(grasp, current)?;
    let q_pre = arm.inverse(&pre_grasp, &q_grasp_check)?;
    let approach = cartesian_line(arm, &pre_grasp, grasp, &q_pre, config.line_step_m, config.line_tolerance_m)?;
    let q_grasp = approach.last().cloned().unwrap_or(q_grasp_check);
    let lift = cartesian_line(arm, grasp, &lifted, &q_grasp, config.line_step_m, config.line_tolerance_m)?;
    let q_lifted = lift.last().cloned().unwrap_or_else(|| q_grasp.clone());

    let mut timeline = Timeline { points: Vec::new(), phases: Vec::new(), limits: &limits };
    timeline.add_path(Phase::PreGrasp, &[current.to_vec(), q_pre]);
    timeline.add_path(Phase::Approach, &approach);
    let close_at = timeline.now();
    timeline.hold(Phase::Close, &q_grasp, config.close_time_s);
    timeline.add_path(Phase::Lift, &lift);
    timeline.add_path(Phase::Retreat, &[q_lifted, current.to_vec()]);
    let Timeline { points, phases, .. } = timeline;
    check_points(arm, &points, &limits)?;

    let opening = config.clamp_opening(width_m + config.open_margin_m);
    let gripper = vec![
        GripperEvent { t: 0.0, opening_m: opening, effort: 0.0 },
        GripperEvent { t: close_at, opening_m: config.opening_range_m[0], effort: config.grip_effort },
    ];
    Ok(GraspPlan { points, phases, gripper, grasp: *grasp, pre_grasp })
}

/// Stages appended one after another, each starting where and when the last one ended.
struct Timeline<'a> {
    points: Vec<TimedPoint>,
    phases: Vec<(Phase, f64)>,
    limits: &'a MotionLimits,
}

impl Timeline<'_> {
    fn now(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.t)
    }

    /// A timed path from rest to rest; its first point is the previous stage's last.
    fn add_path(&mut self, phase: Phase, path: &[Vec<f64>]) {
        let t0 = self.now();
        self.phases.push((phase, t0));
        let timed = time_path(path, self.limits, t0);
        let skip = usize::from(!self.points.is_empty());
        self.points.extend(timed.into_iter().skip(skip));
    }

    /// The arm held still at `q` for `duration` s, one point per step.
    fn hold(&mut self, phase: Phase, q: &[f64], duration: f64) {
        let t0 = self.now();
        self.phases.push((phase, t0));
        let steps = (duration / self.limits.dt).ceil() as usize;
        for i in 1..=steps {
            self.points.push(TimedPoint {
                t: t0 + (i as f64 * self.limits.dt).min(duration),
                positions: q.to_vec(),
                velocities: vec![0.0; q.len()],
                accelerations: vec![0.0; q.len()],
            });
        }
    }
}
