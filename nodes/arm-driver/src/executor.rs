//! The arm driver's core: trajectories, gripper commands, stops and the watchdog over a
//! backend, pure and synchronous — events in, statuses out, the time passed in — so it runs
//! the same on the wall clock and on simulated time, and is tested without a bus.

use ugrasp_msgs::{ExecutionStatus, GripperCommand, Header, JointState, JointTrajectory, Time};
use ugrasp_robot::{Jaco, DOF, GRIPPER_JOINT};

use crate::backend::{ArmBackend, ArmMotion, Gripper, Progress, Trajectory};
use crate::joint_state_at;
use crate::safety::{Guarded, MAX_OPENING_M};

/// How the executor checks and times what it runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecutorConfig {
    /// Nominal control period (s).
    pub period_s: f64,
    /// A step later than this many periods halts the arm (the watchdog).
    pub watchdog_periods: f64,
    /// How far a trajectory's first point may be from the current positions (rad).
    pub start_tolerance: f64,
}

/// What one control step produced.
#[derive(Debug, Clone)]
pub struct Step {
    /// Statuses to publish, in order.
    pub statuses: Vec<ExecutionStatus>,
    /// The arm's joints and the gripper, stamped with the step's time.
    pub joint_state: JointState,
    /// The arm's joint positions.
    pub positions: [f64; DOF],
}

/// The driver's state over its backend.
pub struct Executor {
    backend: Guarded<Box<dyn ArmBackend>>,
    config: ExecutorConfig,
    pending_gripper: Vec<GripperCommand>,
    /// A checked trajectory waiting for its start stamp.
    pending: Option<(Time, Trajectory)>,
    emergency: bool,
    last_step: Option<Time>,
}

impl std::fmt::Debug for Executor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Executor")
            .field("config", &self.config)
            .field("pending", &self.pending.as_ref().map(|(t, tr)| (t, tr.goal_id)))
            .field("emergency", &self.emergency)
            .finish_non_exhaustive()
    }
}

fn status(now: Time, goal_id: u64, state: u8, error_code: i32, message: impl Into<String>) -> ExecutionStatus {
    ExecutionStatus { header: Header::new(now, ""), goal_id, state, error_code, message: message.into() }
}

/// The status a step's progress reports: its end, reached or aborted.
fn progress_status(now: Time, progress: Progress) -> Option<ExecutionStatus> {
    match progress {
        Progress::Succeeded { goal_id } => Some(status(
            now,
            goal_id,
            ExecutionStatus::SUCCEEDED,
            ExecutionStatus::SUCCESSFUL,
            "reached the last point",
        )),
        Progress::Aborted { goal_id, reason } => {
            Some(status(now, goal_id, ExecutionStatus::ABORTED, ExecutionStatus::PATH_TOLERANCE_VIOLATED, reason))
        }
        Progress::Idle | Progress::Executing { .. } => None,
    }
}

impl Executor {
    /// An executor over a connected backend, behind the safety layer of `arm`.
    pub fn new(backend: Box<dyn ArmBackend>, arm: Jaco, config: ExecutorConfig) -> Self {
        let backend = Guarded::new(backend, arm, config.start_tolerance);
        Self { backend, config, pending_gripper: Vec::new(), pending: None, emergency: false, last_step: None }
    }

    /// True while an emergency stop is latched.
    pub fn emergency(&self) -> bool {
        self.emergency
    }

    /// A trajectory received at `now`: checked, then run from its stamp (at once when the stamp
    /// is zero or past, as ROS 2's trajectory controllers do), replacing the running one when
    /// it starts. Returns the statuses to publish, or the refusal's status and reason.
    pub fn trajectory(
        &mut self,
        msg: &JointTrajectory,
        now: Time,
    ) -> Result<Vec<ExecutionStatus>, (ExecutionStatus, String)> {
        let goal_id = msg.header.stamp.as_nanos();
        if self.emergency {
            let reason = "emergency stop is latched: call arm/reset first";
            return Err((
                status(now, goal_id, ExecutionStatus::REJECTED, ExecutionStatus::INVALID_GOAL, reason),
                reason.into(),
            ));
        }
        match self.backend.check(msg) {
            Ok(trajectory) => {
                let duration = trajectory.duration();
                let mut out = Vec::new();
                if let Some((_, old)) = self.pending.take() {
                    out.push(status(
                        now,
                        old.goal_id,
                        ExecutionStatus::ABORTED,
                        ExecutionStatus::SUCCESSFUL,
                        "replaced by a new trajectory before it started",
                    ));
                }
                out.push(status(
                    now,
                    goal_id,
                    ExecutionStatus::ACCEPTED,
                    ExecutionStatus::SUCCESSFUL,
                    format!("{} points, {duration:.2} s", msg.points.len()),
                ));
                let start = if msg.header.stamp > now { msg.header.stamp } else { now };
                self.pending = Some((start, trajectory));
                out.extend(self.start_due(now));
                Ok(out)
            }
            Err(refusal) => {
                let s = status(now, goal_id, ExecutionStatus::REJECTED, refusal.code, refusal.reason.clone());
                Err((s, refusal.reason))
            }
        }
    }

    /// Starts the pending trajectory if its time has come, advanced to `now` from its start
    /// (so where the arm is depends only on the time, not on how the steps fell).
    fn start_due(&mut self, now: Time) -> Vec<ExecutionStatus> {
        let mut out = Vec::new();
        if self.pending.as_ref().is_some_and(|(start, _)| *start <= now) {
            let (start, trajectory) = self.pending.take().expect("checked above");
            let goal_id = trajectory.goal_id;
            if let Some(old) = self.backend.execute(trajectory) {
                out.push(status(
                    now,
                    old,
                    ExecutionStatus::ABORTED,
                    ExecutionStatus::SUCCESSFUL,
                    "replaced by a new trajectory",
                ));
            }
            out.push(status(now, goal_id, ExecutionStatus::EXECUTING, ExecutionStatus::SUCCESSFUL, ""));
            out.extend(progress_status(now, self.backend.step(start.seconds_until(now))));
        }
        out
    }

    /// A gripper command: applied at its stamp, its opening clamped to the gripper's range;
    /// refused while an emergency stop is latched.
    pub fn gripper(&mut self, command: GripperCommand) -> Result<(), String> {
        if self.emergency {
            return Err("emergency stop is latched: gripper command dropped; call arm/reset first".into());
        }
        // Clamped here for the log and again by the safety layer when applied.
        let position = command.position.clamp(0.0, MAX_OPENING_M);
        self.pending_gripper.push(GripperCommand { position, ..command });
        Ok(())
    }

    /// Stop on request: halts and holds. The status says what was stopped; `publish` is true
    /// when something was.
    pub fn stop(&mut self, now: Time) -> (ExecutionStatus, bool) {
        let mut stopped = self.backend.stop();
        if let Some((_, t)) = self.pending.take() {
            stopped = stopped.or(Some(t.goal_id));
        }
        let message = if stopped.is_some() { "stopped on request" } else { "nothing was running" };
        (
            status(now, stopped.unwrap_or(0), ExecutionStatus::ABORTED, ExecutionStatus::SUCCESSFUL, message),
            stopped.is_some(),
        )
    }

    /// Halts what runs, for `reason` (the contact watchdog): the status to publish, or `None`
    /// when nothing was running.
    pub fn halt(&mut self, now: Time, reason: &str) -> Option<ExecutionStatus> {
        let (mut s, stopped) = self.stop(now);
        stopped.then(|| {
            s.error_code = ExecutionStatus::PATH_TOLERANCE_VIOLATED;
            s.message = reason.to_owned();
            s
        })
    }

    /// Emergency stop: halts, drops pending gripper commands and trajectories, and refuses
    /// trajectories until [`reset`](Self::reset).
    pub fn emergency_stop(&mut self, now: Time) -> ExecutionStatus {
        self.emergency = true;
        self.pending_gripper.clear();
        let (mut s, _) = self.stop(now);
        s.message = "emergency stop: halted, trajectories refused until arm/reset".into();
        s
    }

    /// Clears an emergency stop.
    pub fn reset(&mut self, now: Time) -> ExecutionStatus {
        self.emergency = false;
        status(now, 0, ExecutionStatus::SUCCEEDED, ExecutionStatus::SUCCESSFUL, "emergency stop cleared")
    }

    /// One control step at `now`: the watchdog (a step later than `watchdog_periods` periods
    /// after the last halts the arm rather than jump ahead), gripper commands due, a pending
    /// start, the backend's advance, and the joint state.
    pub fn step(&mut self, now: Time) -> Step {
        let dt = self.last_step.map_or(0.0, |last| last.seconds_until(now).max(0.0));
        self.last_step = Some(now);
        let limit = self.config.watchdog_periods * self.config.period_s;
        let mut statuses = Vec::new();
        if dt > limit {
            if let Some(id) = self.backend.stop() {
                let msg = format!(
                    "execution fell behind: a control step took {:.0} ms (limit {:.0} ms); arm halted",
                    dt * 1e3,
                    limit * 1e3
                );
                statuses.push(status(now, id, ExecutionStatus::ABORTED, ExecutionStatus::PATH_TOLERANCE_VIOLATED, msg));
            }
        }
        let backend = &mut self.backend;
        self.pending_gripper.retain(|g| {
            let due = g.header.stamp <= now;
            if due {
                backend.set_gripper(g.position);
            }
            !due
        });
        statuses.extend(progress_status(now, self.backend.step(dt.min(limit))));
        statuses.extend(self.start_due(now));
        let (q, qd) = self.backend.joint_state();
        let mut js = joint_state_at(now, &q);
        js.velocity = qd.to_vec();
        js.name.push(GRIPPER_JOINT.into());
        js.position.push(self.backend.gripper_opening());
        js.velocity.push(0.0);
        js.effort.push(0.0);
        Step { statuses, joint_state: js, positions: q }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::SimJaco;
    use ugrasp_robot::{time_path, to_joint_trajectory, IkConfig, MotionLimits, BASE_LINK, HOME};

    fn at(ms: u64) -> Time {
        Time::from_nanos(1_000_000_000 + ms * 1_000_000)
    }

    fn executor() -> Executor {
        let config = ExecutorConfig { period_s: 0.01, watchdog_periods: 5.0, start_tolerance: 0.05 };
        Executor::new(Box::new(SimJaco::new(HOME, 0.1)), Jaco::new(IkConfig::default()).unwrap(), config)
    }

    /// A move of joint 0 by `delta` from HOME, stamped to start at `start`.
    fn joint_move(ex: &Executor, delta: f64, start: Time) -> JointTrajectory {
        let mut goal = HOME.to_vec();
        goal[0] += delta;
        let points = time_path(&[HOME.to_vec(), goal], &MotionLimits::for_arm(ex.backend.arm(), 1.0, 1.0, 0.01), 0.0);
        to_joint_trajectory(Header::new(start, BASE_LINK), ex.backend.arm().joint_names(), &points)
    }

    fn states(s: &[ExecutionStatus]) -> Vec<u8> {
        s.iter().map(|s| s.state).collect()
    }

    #[test]
    fn a_trajectory_starts_at_its_stamp_and_runs_to_its_end() {
        let mut ex = executor();
        ex.step(at(0));
        let t = joint_move(&ex, 0.3, at(200));
        let accepted = ex.trajectory(&t, at(5)).unwrap();
        assert_eq!(states(&accepted), [ExecutionStatus::ACCEPTED]);
        // Nothing moves before the stamp.
        let mut ms = 0;
        while ms < 190 {
            ms += 10;
            let s = ex.step(at(ms));
            assert!(s.statuses.is_empty() && s.positions[0] == HOME[0], "moved at {ms} ms");
        }
        let s = ex.step(at(200));
        assert_eq!(states(&s.statuses), [ExecutionStatus::EXECUTING]);
        let mut end = None;
        while end.is_none() && ms < 10_000 {
            ms += 10;
            let s = ex.step(at(ms));
            end = s.statuses.iter().find(|s| s.state == ExecutionStatus::SUCCEEDED).map(|_| s.positions);
        }
        let q = end.expect("never finished");
        assert!((q[0] - (HOME[0] + 0.3)).abs() < 1e-9, "{}", q[0]);
    }

    #[test]
    fn a_late_step_halts_the_arm_and_says_why() {
        let mut ex = executor();
        ex.step(at(0));
        ex.trajectory(&joint_move(&ex, 0.5, Time::default()), at(0)).unwrap();
        ex.step(at(10));
        let s = ex.step(at(80));
        let abort = s.statuses.iter().find(|s| s.state == ExecutionStatus::ABORTED).expect("no abort");
        assert!(abort.message.contains("took 70 ms (limit 50 ms)"), "{}", abort.message);
        let held = s.positions;
        assert_eq!(ex.step(at(90)).positions, held, "moved after the halt");
    }

    #[test]
    fn a_halt_stops_what_runs_with_its_reason_and_is_silent_when_nothing_does() {
        let mut ex = executor();
        ex.step(at(0));
        assert!(ex.halt(at(5), "lost contact").is_none());
        ex.trajectory(&joint_move(&ex, 0.5, Time::default()), at(0)).unwrap();
        ex.step(at(10));
        let s = ex.halt(at(20), "lost contact with 'planner'").expect("a running trajectory was halted");
        assert_eq!((s.state, s.error_code), (ExecutionStatus::ABORTED, ExecutionStatus::PATH_TOLERANCE_VIOLATED));
        assert_eq!(s.message, "lost contact with 'planner'");
        let held = ex.step(at(30)).positions;
        assert_eq!(ex.step(at(40)).positions, held, "moved after the halt");
        assert!(ex.halt(at(50), "again").is_none());
        assert!(!ex.emergency(), "a halt is not an emergency stop: it does not latch");
    }

    #[test]
    fn an_emergency_stop_latches_until_reset_and_drops_pending_work() {
        let mut ex = executor();
        ex.step(at(0));
        ex.trajectory(&joint_move(&ex, 0.3, at(500)), at(0)).unwrap();
        ex.gripper(GripperCommand { header: Header::new(at(300), ""), position: 0.0, max_effort: 10.0 }).unwrap();
        let s = ex.emergency_stop(at(100));
        assert!(s.message.starts_with("emergency stop"));
        for ms in (110..=700).step_by(10) {
            let s = ex.step(at(ms));
            assert_eq!(s.positions, HOME, "moved after an emergency stop at {ms} ms");
            assert!((s.joint_state.position[DOF] - 0.1).abs() < 1e-12, "the gripper moved");
        }
        let (refused, reason) = ex.trajectory(&joint_move(&ex, 0.1, Time::default()), at(700)).unwrap_err();
        assert_eq!(refused.state, ExecutionStatus::REJECTED);
        assert!(reason.contains("arm/reset"), "{reason}");
        ex.reset(at(710));
        assert!(ex.trajectory(&joint_move(&ex, 0.1, Time::default()), at(720)).is_ok());
    }

    #[test]
    fn a_new_trajectory_replaces_the_running_one() {
        let mut ex = executor();
        ex.step(at(0));
        let first = joint_move(&ex, 0.5, Time::from_nanos(1));
        ex.trajectory(&first, at(0)).unwrap();
        ex.step(at(10));
        let q = ex.step(at(20)).positions;
        let mut second = joint_move(&ex, 0.0, Time::from_nanos(2));
        // The second starts where the arm is now.
        for p in &mut second.points {
            p.positions[..DOF].copy_from_slice(&q);
            p.velocities.iter_mut().for_each(|v| *v = 0.0);
        }
        let out = ex.trajectory(&second, at(25)).unwrap();
        let aborted: Vec<_> = out.iter().filter(|s| s.state == ExecutionStatus::ABORTED).collect();
        assert_eq!(aborted.len(), 1);
        assert_eq!(aborted[0].goal_id, 1);
        assert!(aborted[0].message.contains("replaced"));
    }
}
