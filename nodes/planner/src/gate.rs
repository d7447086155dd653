//! When the planner may plan: not while a trajectory runs (its own or anyone's), not while the
//! arm moves (a planner restarted mid-trajectory never saw that trajectory start), and not on a
//! frame taken before the last one ended (the scene it shows has changed). Pure, the time passed
//! in, so it runs on either clock and is tested without a bus.

use ugrasp_msgs::{ExecutionStatus, Time};

/// Why a frame was not planned on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Skip {
    /// A trajectory is running.
    Executing,
    /// The arm's joint states say it moves.
    ArmMoving,
    /// The frame was taken before the last trajectory ended.
    OlderThanLastPlan,
}

impl Skip {
    /// The counter it is reported under.
    pub fn counter(self) -> &'static str {
        match self {
            Skip::Executing => "skipped_while_executing",
            Skip::ArmMoving => "skipped_while_arm_moves",
            Skip::OlderThanLastPlan => "skipped_older_than_last_plan",
        }
    }
}

/// The planner's view of the arm's executions.
#[derive(Debug, Clone, Default)]
pub struct PlanGate {
    /// The trajectory running and when to stop waiting for its end (a lost status or a
    /// missing driver must not stall the planner).
    executing: Option<(u64, Time)>,
    /// When the last trajectory ended.
    ended_at: Option<Time>,
    /// The newest joint state said the arm moves.
    arm_moving: bool,
}

/// Joint speed (rad/s) under which the arm counts as at rest.
pub const AT_REST_RAD_S: f64 = 0.01;

impl PlanGate {
    /// An execution status at `now`: the end of the running trajectory, or someone else's
    /// trajectory starting (a tool moving the arm), which keeps the planner waiting until
    /// `foreign_deadline`.
    pub fn execution(&mut self, s: &ExecutionStatus, now: Time, foreign_deadline: Time) {
        if s.is_final() && self.executing.is_some_and(|(id, _)| id == s.goal_id) {
            self.executing = None;
            // The arm's time of the end, on the graph's one clock.
            self.ended_at = Some(s.header.stamp.max(now));
        } else if s.state == ExecutionStatus::ACCEPTED && self.executing.is_none_or(|(id, _)| id != s.goal_id) {
            self.executing = Some((s.goal_id, foreign_deadline));
        }
    }

    /// A joint state stamped `stamp` with the arm joints' `velocities`: the arm coming to rest
    /// counts as the end of a motion, so frames taken while it moved are not planned on.
    pub fn joint_state(&mut self, velocities: &[f64], stamp: Time) {
        let moving = velocities.iter().any(|v| v.abs() > AT_REST_RAD_S);
        if self.arm_moving && !moving {
            self.ended_at = Some(self.ended_at.map_or(stamp, |t| t.max(stamp)));
        }
        self.arm_moving = moving;
    }

    /// Whether a frame stamped `frame` may be planned on at `now`.
    pub fn admit(&mut self, frame: Time, now: Time) -> Result<(), Skip> {
        if self.executing.is_some_and(|(_, deadline)| now < deadline) {
            return Err(Skip::Executing);
        }
        if self.arm_moving {
            return Err(Skip::ArmMoving);
        }
        if self.executing.take().is_some() {
            // Its end was never reported: stop waiting, as if it had ended now.
            self.ended_at = Some(now);
        }
        if self.ended_at.is_some_and(|t| frame < t) {
            return Err(Skip::OlderThanLastPlan);
        }
        Ok(())
    }

    /// Our trajectory `goal_id` was sent; wait for its end until `deadline`.
    pub fn planned(&mut self, goal_id: u64, deadline: Time) {
        self.executing = Some((goal_id, deadline));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::Header;

    fn t(s: u64) -> Time {
        Time::from_nanos(s * 1_000_000_000)
    }

    fn status(goal_id: u64, state: u8, at: Time) -> ExecutionStatus {
        ExecutionStatus { header: Header::new(at, ""), goal_id, state, error_code: 0, message: String::new() }
    }

    #[test]
    fn no_plan_while_ours_runs_nor_on_frames_from_before_its_end() {
        let mut g = PlanGate::default();
        assert_eq!(g.admit(t(1), t(1)), Ok(()));
        g.planned(7, t(20));
        g.execution(&status(7, ExecutionStatus::ACCEPTED, t(2)), t(2), t(40));
        assert_eq!(g.admit(t(3), t(3)), Err(Skip::Executing));
        g.execution(&status(7, ExecutionStatus::SUCCEEDED, t(10)), t(10), t(40));
        // A late frame, taken while the arm still moved, shows a scene that has changed.
        assert_eq!(g.admit(t(9), t(11)), Err(Skip::OlderThanLastPlan));
        assert_eq!(g.admit(t(10), t(11)), Ok(()));
    }

    #[test]
    fn no_plan_while_the_arm_moves_even_on_a_trajectory_never_seen_starting() {
        // A planner started mid-trajectory: no ACCEPTED seen, only moving joint states.
        let mut g = PlanGate::default();
        g.joint_state(&[0.0, 0.3, 0.0], t(5));
        assert_eq!(g.admit(t(5), t(5)), Err(Skip::ArmMoving));
        g.joint_state(&[0.0; 3], t(8));
        // The frame taken while it moved shows a view from before the end of the motion.
        assert_eq!(g.admit(t(7), t(9)), Err(Skip::OlderThanLastPlan));
        assert_eq!(g.admit(t(9), t(9)), Ok(()));
        g.joint_state(&[0.005; 3], t(10));
        assert_eq!(g.admit(t(10), t(10)), Ok(()), "below the rest threshold");
    }

    #[test]
    fn a_lost_end_status_stops_the_wait_at_its_deadline() {
        let mut g = PlanGate::default();
        g.planned(7, t(20));
        assert_eq!(g.admit(t(19), t(19)), Err(Skip::Executing));
        // The deadline passes with no end reported: as if it ended then.
        assert_eq!(g.admit(t(19), t(21)), Err(Skip::OlderThanLastPlan));
        assert_eq!(g.admit(t(21), t(22)), Ok(()));
    }

    #[test]
    fn someone_elses_trajectory_blocks_planning_until_it_ends() {
        let mut g = PlanGate::default();
        g.execution(&status(99, ExecutionStatus::ACCEPTED, t(1)), t(1), t(31));
        assert_eq!(g.admit(t(2), t(2)), Err(Skip::Executing));
        g.execution(&status(99, ExecutionStatus::ABORTED, t(5)), t(5), t(35));
        assert_eq!(g.admit(t(6), t(6)), Ok(()));
    }
}
