//! The open-loop grasp of the paper's Algorithm 1: pre-grasp back along the approach axis,
//! a straight approach, close, lift, retreat; timed within the arm's limits.

use k::nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::arm::Jaco;
use crate::error::{Error, Result};
use crate::trajectory::{cartesian_line, check_points, time_path, MotionLimits, TimedPoint};

/// How deep past the seen surface point the fingertips go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraspDepth {
    /// `grasp_depth_offset_m`, whatever the grasp.
    Fixed,
    /// Deep enough that the closing line lies half the grasp width below the seen point (the
    /// centre of a round object: a ball held above its equator slips), at least
    /// `grasp_depth_offset_m`, at most `finger_length_m − palm_clearance_m` (the palm stays
    /// above the seen point); never so deep that the lower fingertip comes within
    /// `table_clearance_m` of the table.
    HalfWidth,
}

/// How grasps are planned.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanConfig {
    /// Pre-grasp distance back along the approach axis (m).
    pub approach_distance_m: f64,
    /// How far past the seen surface point the fingertips go, along the approach (m): the
    /// camera sees the top of an object, the fingers must close below it.
    pub grasp_depth_offset_m: f64,
    /// Whether the grasp's width sets how deep the fingertips go.
    pub grasp_depth: GraspDepth,
    /// The closing line lies this far back from the fingertips (the pads' centre) (m).
    pub pad_depth_m: f64,
    /// Finger length from the palm to the tips (m): the Jaco's, 5.5 cm.
    pub finger_length_m: f64,
    /// How far the palm stays above the seen point with `GraspDepth::HalfWidth` (m).
    pub palm_clearance_m: f64,
    /// The table top's height in the base frame (m): the arm stands on it by default.
    pub table_height_m: f64,
    /// How far above the table the lower fingertip stays with `GraspDepth::HalfWidth` (m).
    pub table_clearance_m: f64,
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
    /// Opening beyond the grasp width while approaching (m); 4 cm, as a network's widths run
    /// short and fingers sent to a round object's centre meet its widest part.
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
            grasp_depth: GraspDepth::HalfWidth,
            pad_depth_m: 0.01,
            finger_length_m: 0.055,
            palm_clearance_m: 0.01,
            table_height_m: 0.0,
            table_clearance_m: 0.01,
            lift_height_m: 0.10,
            speed_scale: 0.5,
            acceleration: 1.0,
            dt: 0.01,
            line_step_m: 0.01,
            line_tolerance_m: 0.005,
            close_time_s: 1.0,
            open_margin_m: 0.04,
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
            && self.pad_depth_m >= 0.0
            && self.table_clearance_m >= 0.0
            && self.finger_length_m >= 0.0
            && self.palm_clearance_m >= 0.0
            && self.open_margin_m >= 0.0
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

    /// The fingertips' pose for a grasp of width `width_m` at the seen surface point `seen`
    /// (base frame, z the approach): the point pushed on along the approach by `depth`.
    pub fn fingertips(&self, seen: &Isometry3<f64>, width_m: f64) -> Isometry3<f64> {
        seen * Translation3::new(0.0, 0.0, self.depth(seen, width_m))
    }

    /// How far past `seen` the fingertips of a grasp `width_m` wide go (m).
    pub fn depth(&self, seen: &Isometry3<f64>, width_m: f64) -> f64 {
        let fixed = self.grasp_depth_offset_m;
        match self.grasp_depth {
            GraspDepth::Fixed => fixed,
            GraspDepth::HalfWidth => {
                let wanted =
                    (width_m.max(0.0) / 2.0 + self.pad_depth_m).min(self.finger_length_m - self.palm_clearance_m);
                // Going down the approach lowers the fingertips by −z of its direction per metre;
                // the lower one sits half the opening along the closing line below their middle.
                let down = -(seen.rotation * Vector3::z()).z;
                let tilt = (seen.rotation * Vector3::x()).z.abs() * self.opening(width_m) / 2.0;
                let room = if down > 1e-6 {
                    (seen.translation.vector.z - tilt - self.table_height_m - self.table_clearance_m) / down
                } else {
                    f64::INFINITY
                };
                fixed.max(wanted).min(room).max(0.0)
            }
        }
    }

    /// The opening for a grasp `width_m` wide: the width and the margin, clamped to what the
    /// gripper opens to.
    pub fn opening(&self, width_m: f64) -> f64 {
        (width_m + self.open_margin_m).clamp(self.opening_range_m[0], self.opening_range_m[1])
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
/// opening `width_m`, starting at rest at `current`. The fingertips go past the surface point
/// as `PlanConfig::depth` says.
pub fn plan_grasp(
    arm: &Jaco,
    current: &[f64],
    grasp: &Isometry3<f64>,
    width_m: f64,
    config: &PlanConfig,
) -> Result<GraspPlan> {
    config.validate()?;
    arm.check_limits(current)?;
    let grasp = &config.fingertips(grasp, width_m);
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

    let opening = config.opening(width_m);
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
