//! The checks a trajectory passes before the arm moves: joints, shape, timing, limits, start.

use ugrasp_msgs::{ExecutionStatus, JointTrajectory};
use ugrasp_robot::{Jaco, DOF};

use crate::backend::Trajectory;

/// Why a trajectory was refused: a ros2_control result code and a reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// ros2_control error code.
    pub code: i32,
    /// What is wrong.
    pub reason: String,
}

fn refuse(code: i32, reason: String) -> Refusal {
    Refusal { code, reason }
}

/// Checks a trajectory message against the arm and its current state; the trajectory in the
/// arm's joint order if it may run. `start_tolerance` (rad) is how far its first point may be
/// from the current positions; velocities may exceed the limits by no more than `1 + 1e-6`.
pub fn check_trajectory(
    arm: &Jaco,
    msg: &JointTrajectory,
    current: &[f64; DOF],
    start_tolerance: f64,
) -> Result<Trajectory, Refusal> {
    let invalid = |reason: String| refuse(ExecutionStatus::INVALID_GOAL, reason);
    let names = arm.joint_names();
    // Joint order of the message → the arm's.
    let mut order = [0usize; DOF];
    for (j, name) in names.iter().enumerate() {
        order[j] = msg.joint_names.iter().position(|n| n == name).ok_or_else(|| {
            refuse(
                ExecutionStatus::INVALID_JOINTS,
                format!("joint {name} is missing from joint_names {:?}", msg.joint_names),
            )
        })?;
    }
    if let Some(extra) = msg.joint_names.iter().find(|n| !names.contains(n)) {
        return Err(refuse(ExecutionStatus::INVALID_JOINTS, format!("unknown joint {extra}")));
    }
    if msg.points.is_empty() {
        return Err(invalid("no points".into()));
    }
    let mut times: Vec<f64> = Vec::with_capacity(msg.points.len());
    let mut positions: Vec<[f64; DOF]> = Vec::with_capacity(msg.points.len());
    let mut velocities: Vec<[f64; DOF]> = Vec::with_capacity(msg.points.len());
    for (i, p) in msg.points.iter().enumerate() {
        if p.positions.len() != msg.joint_names.len() {
            return Err(invalid(format!(
                "point {i} has {} positions for {} joints",
                p.positions.len(),
                msg.joint_names.len()
            )));
        }
        if !p.velocities.is_empty() && p.velocities.len() != msg.joint_names.len() {
            return Err(invalid(format!(
                "point {i} has {} velocities for {} joints",
                p.velocities.len(),
                msg.joint_names.len()
            )));
        }
        let t = p.time_from_start.as_secs_f64();
        if i > 0 && t <= times[i - 1] {
            return Err(invalid(format!(
                "point {i} at {t:.3} s is not after point {} at {:.3} s",
                i - 1,
                times[i - 1]
            )));
        }
        let q: [f64; DOF] = std::array::from_fn(|j| p.positions[order[j]]);
        let qd: [f64; DOF] = std::array::from_fn(|j| p.velocities.get(order[j]).copied().unwrap_or(0.0));
        if q.iter().chain(&qd).any(|v| !v.is_finite()) {
            return Err(invalid(format!("point {i} holds a value that is not finite")));
        }
        arm.check_limits(&q).map_err(|e| invalid(format!("point {i}: {e}")))?;
        for (j, l) in arm.limits().iter().enumerate() {
            if qd[j].abs() > l.velocity * (1.0 + 1e-6) {
                return Err(invalid(format!(
                    "point {i}: {} at {:.3} rad/s exceeds its {:.3} rad/s limit",
                    l.name, qd[j], l.velocity
                )));
            }
            // The motion between points, too: the average speed a segment implies.
            if i > 0 {
                let implied = (q[j] - positions[i - 1][j]) / (t - times[i - 1]);
                if implied.abs() > l.velocity * 1.05 {
                    return Err(invalid(format!(
                        "points {}→{i}: {} would move at {:.3} rad/s, limit {:.3}",
                        i - 1,
                        l.name,
                        implied,
                        l.velocity
                    )));
                }
            }
        }
        times.push(t);
        positions.push(q);
        velocities.push(qd);
    }
    let gap = positions[0].iter().zip(current).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    if gap > start_tolerance {
        return Err(invalid(format!(
            "does not start at the current state: first point is {gap:.3} rad away (tolerance {start_tolerance})"
        )));
    }
    // Start exactly where the arm is, so following never jumps.
    let t0 = times[0];
    let times = times.iter().map(|t| t - t0).collect();
    let trajectory = Trajectory { times, positions, velocities, goal_id: msg.header.stamp.as_nanos() };
    check_between_points(arm, &trajectory).map_err(invalid)?;
    Ok(trajectory)
}

/// Samples per segment when checking the motion between points.
const SAMPLES_PER_SEGMENT: usize = 16;

/// The path the arm will follow between points — cubic Hermite, which can overshoot the points'
/// positions and speeds (1.5× the average speed with zero end velocities) — stays inside the
/// position limits and within 5 % of the velocity limits (the safety property test found a
/// trajectory whose points passed and whose path did not).
fn check_between_points(arm: &Jaco, t: &Trajectory) -> Result<(), String> {
    for i in 1..t.times.len() {
        let (a, b) = (t.times[i - 1], t.times[i]);
        for k in 1..SAMPLES_PER_SEGMENT {
            let at = a + (b - a) * k as f64 / SAMPLES_PER_SEGMENT as f64;
            let (q, qd) = t.sample(at);
            arm.check_limits(&q).map_err(|e| format!("between points {} and {i}, at {at:.3} s: {e}", i - 1))?;
            for (j, l) in arm.limits().iter().enumerate() {
                if qd[j].abs() > l.velocity * 1.05 {
                    return Err(format!(
                        "between points {} and {i}, at {at:.3} s: {} would move at {:.3} rad/s, limit {:.3}",
                        i - 1,
                        l.name,
                        qd[j],
                        l.velocity
                    ));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::{ArmMotion, Progress, SimJaco};
    use ugrasp_msgs::{Header, Time};
    use ugrasp_robot::{time_path, to_joint_trajectory, IkConfig, MotionLimits, HOME};

    /// A timed joint move from Home by `delta` on joint 4, as a message.
    fn move_msg(arm: &Jaco, delta: f64) -> JointTrajectory {
        let mut goal = HOME.to_vec();
        goal[3] += delta;
        let limits = MotionLimits::for_arm(arm, 1.0, 1.0, 0.01);
        let points = time_path(&[HOME.to_vec(), goal], &limits, 0.0);
        to_joint_trajectory(Header::new(Time { sec: 5, nanosec: 0 }, "base"), arm.joint_names(), &points)
    }

    #[test]
    fn the_simulated_arm_follows_a_trajectory_within_tolerance() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let msg = move_msg(&arm, 0.3);
        let trajectory = check_trajectory(&arm, &msg, &HOME, 0.05).unwrap();
        let mut sim = SimJaco::new(HOME, 0.1);
        assert_eq!(sim.execute(trajectory.clone()), None);
        let (mut t, dt) = (0.0, 0.01);
        loop {
            let progress = sim.step(dt);
            t += dt;
            let (q, _) = sim.joint_state();
            let (expected, _) = trajectory.sample(t);
            let err = q.iter().zip(expected).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-9, "at {t:.2} s off by {err}");
            // And the sampled path passes through the plan's own points.
            let i = msg.points.iter().position(|p| (p.time_from_start.as_secs_f64() - t).abs() < 1e-9);
            if let Some(i) = i {
                assert!(msg.points[i].positions.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-9));
            }
            if progress == (Progress::Succeeded { goal_id: trajectory.goal_id }) {
                break;
            }
            assert!(t < 10.0, "never finished");
        }
        assert!((sim.joint_state().0[3] - (HOME[3] + 0.3)).abs() < 1e-9);
        assert_eq!(sim.step(dt), Progress::Idle);
    }

    #[test]
    fn bad_trajectories_are_refused_with_their_reason_and_code() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let good = move_msg(&arm, 0.3);
        let refused =
            |msg: &JointTrajectory, current: &[f64; DOF]| check_trajectory(&arm, msg, current, 0.05).unwrap_err();
        let mut away = HOME;
        away[0] += 0.5;
        let r = refused(&good, &away);
        assert_eq!(r.code, ExecutionStatus::INVALID_GOAL);
        assert!(r.reason.contains("does not start at the current state"), "{}", r.reason);
        let mut names = good.clone();
        names.joint_names[2] = "elbow".into();
        assert_eq!(refused(&names, &HOME).code, ExecutionStatus::INVALID_JOINTS);
        let mut fast = good.clone();
        fast.points[5].velocities[3] = 5.0;
        assert!(refused(&fast, &HOME).reason.contains("exceeds its 0.628 rad/s limit"));
        let mut jump = good.clone();
        jump.points[5].positions[3] += 0.5;
        assert!(refused(&jump, &HOME).reason.contains("would move at"));
        let mut back = good.clone();
        back.points[3].time_from_start = back.points[2].time_from_start;
        assert!(refused(&back, &HOME).reason.contains("is not after"));
        let mut limit = good.clone();
        let last = limit.points.len() - 1;
        limit.points[last].positions[1] = 0.1;
        assert!(refused(&limit, &HOME).reason.contains("joint limit"));
        let empty = JointTrajectory { points: vec![], ..good.clone() };
        assert!(refused(&empty, &HOME).reason.contains("no points"));
        // Joint order in the message is free.
        let mut shuffled = good.clone();
        shuffled.joint_names.swap(0, 6);
        for p in &mut shuffled.points {
            p.positions.swap(0, 6);
            p.velocities.swap(0, 6);
        }
        let t = check_trajectory(&arm, &shuffled, &HOME, 0.05).unwrap();
        assert_eq!(t.positions[0], HOME);
    }
}
