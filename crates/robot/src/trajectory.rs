//! Joint-space paths and their timing: straight Cartesian lines solved point by point, and a
//! trapezoidal profile along the path that keeps every joint within its velocity and
//! acceleration limits.

use k::nalgebra::{Isometry3, Translation3};

use ugrasp_msgs::{Header, JointTrajectory, JointTrajectoryPoint};

use crate::arm::Jaco;
use crate::error::{Error, Result};

/// One timed point of a joint trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedPoint {
    /// Time from the trajectory's start (s).
    pub t: f64,
    /// Joint positions (rad).
    pub positions: Vec<f64>,
    /// Joint velocities (rad/s).
    pub velocities: Vec<f64>,
    /// Joint accelerations (rad/s²).
    pub accelerations: Vec<f64>,
}

/// Speed limits of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionLimits {
    /// Largest speed of each joint (rad/s).
    pub velocity: Vec<f64>,
    /// Largest acceleration of each joint (rad/s²).
    pub acceleration: Vec<f64>,
    /// Fraction of the velocity limits to use, in (0, 1].
    pub speed_scale: f64,
    /// Time between points (s).
    pub dt: f64,
}

impl MotionLimits {
    /// The arm's velocity limits, one acceleration for every joint, a speed scale and a step.
    pub fn for_arm(arm: &Jaco, acceleration: f64, speed_scale: f64, dt: f64) -> Self {
        Self {
            velocity: arm.limits().iter().map(|l| l.velocity).collect(),
            acceleration: vec![acceleration; arm.limits().len()],
            speed_scale: speed_scale.clamp(1e-3, 1.0),
            dt,
        }
    }
}

/// Times a piecewise-linear joint path that starts and ends at rest.
///
/// The path parameter s is the time each segment takes at full speed (the slowest joint's
/// |Δq| / v_max), so ṡ ≤ `speed_scale` keeps every joint within its velocity limit and
/// s̈ ≤ min(a_max / v_max) keeps it within its acceleration limit; s follows a trapezoidal
/// (or triangular) profile, sampled every `dt`. Points start at `t0`.
pub fn time_path(path: &[Vec<f64>], limits: &MotionLimits, t0: f64) -> Vec<TimedPoint> {
    let dof = limits.velocity.len();
    let rest = |t: f64, q: &[f64]| TimedPoint {
        t,
        positions: q.to_vec(),
        velocities: vec![0.0; dof],
        accelerations: vec![0.0; dof],
    };
    let Some(first) = path.first() else { return Vec::new() };
    // Waypoints without repeats, the s-length of each segment, and each segment's dq/ds.
    let mut waypoints: Vec<&[f64]> = vec![first];
    let mut lengths = Vec::with_capacity(path.len());
    let mut slopes: Vec<Vec<f64>> = Vec::with_capacity(path.len());
    for q in &path[1..] {
        let last = waypoints[waypoints.len() - 1];
        let dq: Vec<f64> = q.iter().zip(last).map(|(b, a)| b - a).collect();
        let len = dq.iter().zip(&limits.velocity).map(|(d, v)| d.abs() / v).fold(0.0, f64::max);
        if len > 1e-12 {
            slopes.push(dq.iter().map(|d| d / len).collect());
            lengths.push(len);
            waypoints.push(q);
        }
    }
    let total: f64 = lengths.iter().sum();
    if total <= 1e-12 {
        return vec![rest(t0, first)];
    }
    let v_max = limits.speed_scale;
    let a_max = limits.acceleration.iter().zip(&limits.velocity).map(|(a, v)| a / v).fold(f64::INFINITY, f64::min);
    // Trapezoid, or triangle when the path is too short to reach full speed.
    let (t_acc, v_peak) = if v_max * v_max / a_max > total {
        ((total / a_max).sqrt(), (total * a_max).sqrt())
    } else {
        (v_max / a_max, v_max)
    };
    let t_cruise = (total - v_peak * t_acc) / v_peak;
    let duration = 2.0 * t_acc + t_cruise.max(0.0);
    let profile = |t: f64| -> (f64, f64, f64) {
        if t < t_acc {
            (0.5 * a_max * t * t, a_max * t, a_max)
        } else if t < t_acc + t_cruise {
            (0.5 * v_peak * t_acc + v_peak * (t - t_acc), v_peak, 0.0)
        } else {
            let r = (duration - t).max(0.0);
            (total - 0.5 * a_max * r * r, a_max * r, -a_max)
        }
    };
    let steps = (duration / limits.dt).ceil().max(1.0) as usize;
    let mut out = Vec::with_capacity(steps + 1);
    let mut positions = first.clone();
    for i in 0..=steps {
        let t = (i as f64 * limits.dt).min(duration);
        let (s, sd, sdd) = if i == steps { (total, 0.0, 0.0) } else { profile(t) };
        // Find the segment of s.
        let (mut k, mut start) = (0, 0.0);
        while k + 1 < lengths.len() && start + lengths[k] < s {
            start += lengths[k];
            k += 1;
        }
        let base = waypoints[k];
        let ds = (s - start).clamp(0.0, lengths[k]);
        for j in 0..dof {
            positions[j] = base[j] + slopes[k][j] * ds;
        }
        let velocities = slopes[k].iter().map(|m| m * sd).collect();
        let accelerations = slopes[k].iter().map(|m| m * sdd).collect();
        out.push(TimedPoint { t: t0 + t, positions: positions.clone(), velocities, accelerations });
    }
    out
}

/// Joint positions along the straight line from `from` to `to` (translation linear, rotation
/// by slerp), each solved from the previous, fine enough that forward kinematics of the
/// joint-space interpolation between them stays within `tolerance_m` of the line.
pub fn cartesian_line(
    arm: &Jaco,
    from: &Isometry3<f64>,
    to: &Isometry3<f64>,
    seed: &[f64],
    max_step_m: f64,
    tolerance_m: f64,
) -> Result<Vec<Vec<f64>>> {
    let length = (to.translation.vector - from.translation.vector).norm();
    let steps = (length / max_step_m).ceil().max(1.0) as usize;
    let pose_at = |f: f64| {
        Isometry3::from_parts(
            Translation3::from(from.translation.vector.lerp(&to.translation.vector, f)),
            from.rotation.slerp(&to.rotation, f),
        )
    };
    let mut fractions = vec![0.0];
    let mut path = vec![arm.inverse(from, seed)?];
    for i in 1..=steps {
        let f = i as f64 / steps as f64;
        let previous = path.last().cloned().unwrap_or_else(|| seed.to_vec());
        subdivide(
            arm,
            &pose_at,
            (fractions[fractions.len() - 1], f),
            &previous,
            from,
            to,
            tolerance_m,
            0,
            &mut fractions,
            &mut path,
        )?;
    }
    Ok(path)
}

/// Adds the solution at fraction `span.1`, first splitting the span while the joint-space
/// midpoint strays from the line.
#[allow(clippy::too_many_arguments)]
fn subdivide(
    arm: &Jaco,
    pose_at: &dyn Fn(f64) -> Isometry3<f64>,
    span: (f64, f64),
    previous: &[f64],
    from: &Isometry3<f64>,
    to: &Isometry3<f64>,
    tolerance_m: f64,
    depth: usize,
    fractions: &mut Vec<f64>,
    path: &mut Vec<Vec<f64>>,
) -> Result<()> {
    let q = arm.inverse(&pose_at(span.1), previous)?;
    let mid: Vec<f64> = previous.iter().zip(&q).map(|(a, b)| 0.5 * (a + b)).collect();
    let deviation =
        distance_to_segment(&arm.forward(&mid)?.translation.vector, &from.translation.vector, &to.translation.vector);
    if deviation > tolerance_m && depth < 8 {
        let half = 0.5 * (span.0 + span.1);
        subdivide(arm, pose_at, (span.0, half), previous, from, to, tolerance_m, depth + 1, fractions, path)?;
        let previous = path.last().cloned().unwrap_or_else(|| previous.to_vec());
        return subdivide(arm, pose_at, (half, span.1), &previous, from, to, tolerance_m, depth + 1, fractions, path);
    }
    if deviation > tolerance_m {
        return Err(Error::LimitViolation {
            index: path.len(),
            reason: format!(
                "the tool leaves the straight line by {:.1} mm (> {:.1} mm)",
                deviation * 1e3,
                tolerance_m * 1e3
            ),
        });
    }
    fractions.push(span.1);
    path.push(q);
    Ok(())
}

/// Distance from point `p` to the segment from `a` to `b`.
pub fn distance_to_segment(
    p: &k::nalgebra::Vector3<f64>,
    a: &k::nalgebra::Vector3<f64>,
    b: &k::nalgebra::Vector3<f64>,
) -> f64 {
    let ab = b - a;
    let t = if ab.norm_squared() > 0.0 { ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t - p).norm()
}

/// Checks every point against the joint limits and the velocity limits.
pub fn check_points(arm: &Jaco, points: &[TimedPoint], limits: &MotionLimits) -> Result<()> {
    for (index, p) in points.iter().enumerate() {
        arm.check_limits(&p.positions).map_err(|e| Error::LimitViolation { index, reason: e.to_string() })?;
        for ((v, max), l) in p.velocities.iter().zip(&limits.velocity).zip(arm.limits()) {
            if v.abs() > max * (1.0 + 1e-9) {
                return Err(Error::LimitViolation {
                    index,
                    reason: format!("{} at {v:.4} rad/s exceeds {max:.4} rad/s", l.name),
                });
            }
        }
        if index > 0 && p.t <= points[index - 1].t {
            return Err(Error::LimitViolation { index, reason: "time does not increase".into() });
        }
    }
    Ok(())
}

/// Timed points as a `trajectory_msgs/JointTrajectory` (positions, velocities, accelerations).
pub fn to_joint_trajectory(header: Header, joint_names: Vec<String>, points: &[TimedPoint]) -> JointTrajectory {
    JointTrajectory {
        header,
        joint_names,
        points: points
            .iter()
            .map(|p| JointTrajectoryPoint {
                positions: p.positions.clone(),
                velocities: p.velocities.clone(),
                accelerations: p.accelerations.clone(),
                effort: vec![],
                time_from_start: ugrasp_msgs::Duration::from_secs_f64(p.t),
            })
            .collect(),
    }
}
