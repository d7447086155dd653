//! One grasp cycle as a pure state machine: the graph's messages and the time in, the move to
//! send and the result out. No bus, no clock of its own: tested with hand-made messages.

use std::collections::HashMap;
use std::time::Duration;

use ugrasp_msgs::{
    ExecutionStatus, GraspCandidate, GraspCandidates, GraspOutcome, Header, JointState, JointTrajectory, PlanStatus,
    Time,
};
use ugrasp_robot::{time_path, to_joint_trajectory, Jaco, MotionLimits, BASE_LINK, DOF};

/// How the cycles run.
#[derive(Debug, Clone)]
pub struct CycleConfig {
    /// Cycles to run.
    pub attempts: u32,
    /// Longest a cycle may take (s).
    pub timeout: Duration,
    /// Consecutive frames without a plan before the cycle gives up.
    pub max_failed_plans: u32,
    /// Where the arm observes from (joint positions): `OBSERVATION`, or a pitched view.
    pub observation: [f64; DOF],
}

/// What the cycle hears.
#[derive(Debug, Clone)]
pub enum Event {
    /// The arm's joints.
    Joints(JointState),
    /// Perception's candidates of a frame.
    Candidates(GraspCandidates),
    /// The planner's status of a frame.
    Plan(PlanStatus),
    /// The arm driver's execution status.
    Execution(ExecutionStatus),
    /// The world's judgement of an attempt.
    Outcome(GraspOutcome),
    /// [`Cycle::wait_until`] passed.
    Timeout,
}

/// What the cycle asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing yet: wait for the next event (or [`Cycle::wait_until`]).
    Wait,
    /// Send this trajectory: the move to the observation pose.
    Move(JointTrajectory),
    /// The cycle ended: the world's outcome, or why it could not finish.
    Done(Result<GraspOutcome, String>),
}

/// Where a cycle is.
#[derive(Debug)]
enum Stage {
    /// Waiting for the arm to rest at the observation pose (moving it there when it rests
    /// elsewhere), or for a plan the planner made on a resting arm before we saw it rest.
    Move { still_since: Option<Time>, moving_to: Option<u64> },
    /// The first successful plan on a frame of this cycle.
    Plan { failed_plans: u32 },
    /// Our plan's trajectory and the outcome the world sends at the lift.
    Execute {
        frame_ns: u64,
        goal: Option<u64>,
        accepted_at: Option<Time>,
        ended: Option<ExecutionStatus>,
        outcome: Option<Box<GraspOutcome>>,
    },
    /// Over.
    Done,
}

/// One cycle.
#[derive(Debug)]
pub struct Cycle {
    observation: [f64; DOF],
    max_failed_plans: u32,
    started: Time,
    /// Plans on frames from here on are this cycle's.
    frames_from: Time,
    deadline: Time,
    until: Time,
    stage: Stage,
    /// Seconds in each of [`crate::STAGES`] so far; `None` where the cycle did not get there.
    pub stages: [Option<f64>; 6],
    /// The candidate the planner chose, once a plan is made.
    pub chosen: Option<GraspCandidate>,
    /// Perception's frames until the plan, by stamp.
    perceived: HashMap<u64, GraspCandidates>,
    /// Execution statuses heard before the plan: the arm may hear of the plan's trajectory
    /// before we hear of the plan.
    early: Vec<ExecutionStatus>,
}

impl Cycle {
    /// A cycle that starts at `now`.
    pub fn new(config: &CycleConfig, now: Time) -> Self {
        let deadline = now.plus(config.timeout);
        Self {
            observation: config.observation,
            max_failed_plans: config.max_failed_plans,
            started: now,
            frames_from: now,
            deadline,
            until: deadline,
            stage: Stage::Move { still_since: None, moving_to: None },
            stages: [None; 6],
            chosen: None,
            perceived: HashMap::new(),
            early: Vec::new(),
        }
    }

    /// Takes plans on frames from `from` on as this cycle's (by default those from its start).
    /// A run's first cycle takes every frame: the planner acts as soon as the graph is up,
    /// which may be before the loop has joined it, and that grasp is the run's first.
    pub fn with_frames_from(mut self, from: Time) -> Self {
        self.frames_from = from;
        self
    }

    /// When to give up waiting: deliver [`Event::Timeout`] then.
    pub fn wait_until(&self) -> Time {
        self.until
    }

    /// When the cycle began.
    pub fn started(&self) -> Time {
        self.started
    }

    /// Takes one event at `now`.
    pub fn on(&mut self, event: Event, now: Time, arm: &Jaco) -> Action {
        let action = self.step(event, now, arm);
        if let Action::Done(_) = action {
            self.stage = Stage::Done;
            self.stages[5] = Some(self.started.seconds_until(now));
        }
        action
    }

    fn step(&mut self, event: Event, now: Time, arm: &Jaco) -> Action {
        let done_err = |why: &str| Action::Done(Err(why.to_owned()));
        match &mut self.stage {
            Stage::Done => Action::Wait,
            Stage::Move { still_since, moving_to } => match event {
                Event::Timeout => done_err("timed out waiting for the arm to rest at the observation pose"),
                Event::Execution(e) if Some(e.goal_id) == *moving_to && e.is_final() => {
                    if e.state != ExecutionStatus::SUCCEEDED {
                        tracing::warn!("the move to the observation pose ended: {}; trying again", e.message);
                    }
                    *moving_to = None;
                    *still_since = None;
                    Action::Wait
                }
                Event::Joints(js) if moving_to.is_none() => {
                    let Ok(q) = arm.positions_of(&js) else { return Action::Wait };
                    if js.velocity.iter().take(q.len()).any(|v| v.abs() > 1e-3) {
                        *still_since = None;
                        return Action::Wait;
                    }
                    // Timed by the joint states' stamps, so that under simulated time the move
                    // starts at the same time in every run.
                    let since = *still_since.get_or_insert(js.header.stamp);
                    let far = q.iter().zip(self.observation).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    if far <= 0.02 {
                        self.stages[0] = Some(self.started.seconds_until(now));
                        self.stage = Stage::Plan { failed_plans: 0 };
                        return Action::Wait;
                    }
                    // Still for longer than a grasp's close: nothing is running.
                    if since.seconds_until(js.header.stamp) < 1.5 {
                        return Action::Wait;
                    }
                    tracing::info!("the arm rests {far:.2} rad from the observation pose: moving it there");
                    let limits = MotionLimits::for_arm(arm, 1.0, 0.5, 0.01);
                    let points = time_path(&[q, self.observation.to_vec()], &limits, 0.0);
                    let start = js.header.stamp.plus(Duration::from_millis(200));
                    let trajectory = to_joint_trajectory(Header::new(start, BASE_LINK), arm.joint_names(), &points);
                    *moving_to = Some(trajectory.header.stamp.as_nanos());
                    Action::Move(trajectory)
                }
                Event::Candidates(c) => {
                    self.perceived.insert(c.header.stamp.as_nanos(), c);
                    Action::Wait
                }
                Event::Execution(e) if moving_to.is_none() => {
                    self.early.push(e);
                    Action::Wait
                }
                // The planner planned where the arm rested before we saw it rest (it plans only
                // on a resting arm): its trajectory runs whatever we do, so it is this attempt.
                Event::Plan(p) if p.success && p.header.stamp >= self.frames_from => {
                    self.stages[0] = Some(self.started.seconds_until(now));
                    self.stage = Stage::Plan { failed_plans: 0 };
                    self.step(Event::Plan(p), now, arm)
                }
                _ => Action::Wait,
            },
            Stage::Plan { failed_plans } => match event {
                Event::Timeout => done_err("timed out waiting for a plan"),
                Event::Candidates(c) => {
                    self.perceived.insert(c.header.stamp.as_nanos(), c);
                    Action::Wait
                }
                Event::Execution(e) => {
                    self.early.push(e);
                    Action::Wait
                }
                Event::Plan(p) if p.header.stamp >= self.frames_from => {
                    if !p.success {
                        *failed_plans += 1;
                        if *failed_plans >= self.max_failed_plans {
                            return Action::Done(Err(format!(
                                "no candidate could be planned in {failed_plans} frames; last: {}",
                                p.rejections.join("; ")
                            )));
                        }
                        return Action::Wait;
                    }
                    let frame = p.header.stamp;
                    let moved = self.stages[0].unwrap_or(0.0);
                    self.stages[1] = Some((self.started.seconds_until(frame) - moved).max(0.0));
                    let candidates = self.perceived.get(&frame.as_nanos());
                    self.stages[2] = candidates.map(|c| c.planning_time.as_secs_f64());
                    self.chosen = candidates
                        .and_then(|c| usize::try_from(p.chosen).ok().and_then(|i| c.candidates.get(i)).cloned());
                    self.stages[3] = Some(p.planning_time.as_secs_f64());
                    let early = std::mem::take(&mut self.early);
                    self.perceived.clear();
                    self.stage = Stage::Execute {
                        frame_ns: frame.as_nanos(),
                        goal: None,
                        accepted_at: None,
                        ended: None,
                        outcome: None,
                    };
                    for e in early {
                        if let done @ Action::Done(_) = self.step(Event::Execution(e), now, arm) {
                            return done;
                        }
                    }
                    Action::Wait
                }
                _ => Action::Wait,
            },
            Stage::Execute { frame_ns, goal, accepted_at, ended, outcome } => {
                match event {
                    Event::Timeout => {
                        return Action::Done(Err(match ended {
                            Some(s) => {
                                format!("execution ended ({}) without a grasp outcome: {}", s.state_name(), s.message)
                            }
                            None => "timed out waiting for the execution to end".to_owned(),
                        }))
                    }
                    // Our plan's trajectory is the first one the arm hears of that starts after
                    // the frame: every earlier attempt ended before the frame was taken.
                    Event::Execution(e) => {
                        if goal.is_none()
                            && e.goal_id > *frame_ns
                            && matches!(e.state, ExecutionStatus::ACCEPTED | ExecutionStatus::REJECTED)
                        {
                            *goal = Some(e.goal_id);
                        }
                        if *goal == Some(e.goal_id) {
                            if e.state == ExecutionStatus::ACCEPTED {
                                *accepted_at = Some(now);
                            } else if e.is_final() {
                                self.stages[4] = accepted_at.map(|t| t.seconds_until(now));
                                // The outcome comes at the lift, before the end; allow a little
                                // for it.
                                self.until = self.deadline.min(now.plus(Duration::from_secs(2)));
                                *ended = Some(e);
                            }
                        }
                    }
                    // An outcome from before the frame belongs to an earlier attempt.
                    Event::Outcome(o) if o.header.stamp.as_nanos() > *frame_ns => *outcome = Some(Box::new(o)),
                    _ => {}
                }
                match (ended.as_ref(), outcome.as_ref()) {
                    (Some(_), Some(o)) => Action::Done(Ok(o.as_ref().clone())),
                    _ => Action::Wait,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_robot::{IkConfig, JOINT_NAMES, OBSERVATION};

    fn near(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-9)
    }
    fn t(ms: u64) -> Time {
        Time::from_nanos(ms * 1_000_000)
    }
    fn config() -> CycleConfig {
        CycleConfig { attempts: 1, timeout: Duration::from_secs(30), max_failed_plans: 2, observation: OBSERVATION }
    }
    fn joints(at_ms: u64, q: [f64; DOF]) -> Event {
        Event::Joints(JointState {
            header: Header::new(t(at_ms), BASE_LINK),
            name: JOINT_NAMES.iter().map(|n| n.to_string()).collect(),
            position: q.to_vec(),
            velocity: vec![0.0; DOF],
            effort: Vec::new(),
        })
    }
    fn plan(at_ms: u64, success: bool) -> Event {
        Event::Plan(PlanStatus {
            header: Header::new(t(at_ms), "camera"),
            success,
            chosen: if success { 0 } else { -1 },
            rejections: if success { Vec::new() } else { vec!["#0: unreachable".into()] },
            planning_time: ugrasp_msgs::Duration::from_secs_f64(0.05),
            ..PlanStatus::default()
        })
    }
    fn execution(goal_ms: u64, state: u8, at_ms: u64) -> Event {
        Event::Execution(ExecutionStatus {
            header: Header::new(t(at_ms), BASE_LINK),
            goal_id: t(goal_ms).as_nanos(),
            state,
            ..ExecutionStatus::default()
        })
    }
    fn outcome(at_ms: u64, success: bool) -> Event {
        Event::Outcome(GraspOutcome {
            header: Header::new(t(at_ms), BASE_LINK),
            success,
            object: "box-1".into(),
            reason: "held".into(),
            ..GraspOutcome::default()
        })
    }

    #[test]
    fn a_whole_cycle_reports_its_outcome_stage_times_and_chosen_candidate() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let mut c = Cycle::new(&config(), t(1000));
        assert_eq!(c.on(joints(1100, OBSERVATION), t(1100), &arm), Action::Wait);
        assert!(near(c.stages[0], 0.1), "at the observation pose: no move");
        // A plan on a frame from before the cycle belongs to the last one.
        assert_eq!(c.on(plan(900, true), t(1200), &arm), Action::Wait);
        let candidates = GraspCandidates {
            header: Header::new(t(1500), "camera"),
            candidates: vec![GraspCandidate { u: 320.0, v: 240.0, quality: 0.9, ..GraspCandidate::default() }],
            planning_time: ugrasp_msgs::Duration::from_secs_f64(0.3),
            ..GraspCandidates::default()
        };
        c.on(Event::Candidates(candidates), t(1800), &arm);
        // The arm hears of the trajectory before we hear of the plan.
        c.on(execution(2000, ExecutionStatus::ACCEPTED, 1900), t(1900), &arm);
        assert_eq!(c.on(plan(1500, true), t(1950), &arm), Action::Wait);
        assert!(near(c.stages[1], 0.4) && near(c.stages[2], 0.3) && near(c.stages[3], 0.05), "{:?}", c.stages);
        assert_eq!(c.chosen.as_ref().map(|g| g.u), Some(320.0));
        // An outcome from before the frame is an earlier attempt's.
        assert_eq!(c.on(outcome(1400, false), t(2000), &arm), Action::Wait);
        assert_eq!(c.on(outcome(5000, true), t(5000), &arm), Action::Wait, "the execution has not ended");
        match c.on(execution(2000, ExecutionStatus::SUCCEEDED, 6900), t(6900), &arm) {
            Action::Done(Ok(o)) => assert!(o.success && o.object == "box-1"),
            other => panic!("expected the outcome, got {other:?}"),
        }
        // Accepted counts from when the loop took it in (with the plan, at 1.95 s), to the end at 6.9 s.
        assert!(near(c.stages[4], 4.95), "{:?}", c.stages);
        assert!(near(c.stages[5], 5.9));
    }

    #[test]
    fn a_runs_first_cycle_follows_the_grasp_the_graph_began_before_the_loop_joined() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        // Cycles after the first leave a plan on an earlier frame to the cycle before.
        let mut later_cycle = Cycle::new(&config(), t(1000));
        later_cycle.on(joints(1010, OBSERVATION), t(1010), &arm);
        assert_eq!(later_cycle.on(plan(900, true), t(1020), &arm), Action::Wait);
        assert!(matches!(later_cycle.stage, Stage::Plan { .. }), "still waiting for its own plan");
        // The first takes it, heard before the arm's rest at the observation pose was: the
        // trajectory already accepted, then the plan, then the outcome and the end.
        let mut c = Cycle::new(&config(), t(1000)).with_frames_from(Time::default());
        c.on(execution(950, ExecutionStatus::ACCEPTED, 960), t(1000), &arm);
        assert_eq!(c.on(plan(900, true), t(1005), &arm), Action::Wait);
        assert!(matches!(c.stage, Stage::Execute { goal: Some(_), .. }), "{:?}", c.stage);
        assert!(near(c.stages[0], 0.005), "{:?}", c.stages);
        c.on(outcome(3000, true), t(3000), &arm);
        match c.on(execution(950, ExecutionStatus::SUCCEEDED, 3500), t(3500), &arm) {
            Action::Done(Ok(o)) => assert!(o.success),
            other => panic!("expected the outcome, got {other:?}"),
        }
    }

    #[test]
    fn an_arm_at_rest_elsewhere_is_moved_to_the_observation_pose() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let mut c = Cycle::new(&config(), t(0));
        let mut away = OBSERVATION;
        away[0] += 0.3;
        assert_eq!(c.on(joints(100, away), t(100), &arm), Action::Wait);
        assert_eq!(c.on(joints(1000, away), t(1000), &arm), Action::Wait, "not yet still for 1.5 s");
        let Action::Move(move_to) = c.on(joints(1700, away), t(1700), &arm) else { panic!("expected a move") };
        let last = move_to.points.last().unwrap();
        assert!(last.positions.iter().zip(OBSERVATION).all(|(a, b)| (a - b).abs() < 1e-9));
        assert_eq!(move_to.header.stamp, t(1900), "starts 200 ms after the joint state");
        // While it moves, joint states do not send another move; its end re-arms the wait.
        assert_eq!(c.on(joints(1800, away), t(1800), &arm), Action::Wait);
        c.on(execution(1900, ExecutionStatus::SUCCEEDED, 4000), t(4000), &arm);
        assert_eq!(c.on(joints(4010, OBSERVATION), t(4010), &arm), Action::Wait);
        assert!(near(c.stages[0], 4.01));
    }

    #[test]
    fn repeated_failed_plans_and_timeouts_end_the_cycle_with_why() {
        let arm = Jaco::new(IkConfig::default()).unwrap();
        let mut c = Cycle::new(&config(), t(0));
        c.on(joints(10, OBSERVATION), t(10), &arm);
        assert_eq!(c.on(plan(100, false), t(150), &arm), Action::Wait);
        match c.on(plan(200, false), t(250), &arm) {
            Action::Done(Err(why)) => assert!(why.contains("in 2 frames; last: #0: unreachable"), "{why}"),
            other => panic!("expected a failure, got {other:?}"),
        }
        let mut c = Cycle::new(&config(), t(0));
        assert_eq!(c.wait_until(), t(30_000));
        match c.on(Event::Timeout, t(30_000), &arm) {
            Action::Done(Err(why)) => assert!(why.contains("waiting for the arm to rest"), "{why}"),
            other => panic!("expected a failure, got {other:?}"),
        }
        // Ended without an outcome: two more seconds for it, then the reason says so.
        let mut c = Cycle::new(&config(), t(0));
        c.on(joints(10, OBSERVATION), t(10), &arm);
        c.on(plan(100, true), t(150), &arm);
        c.on(execution(200, ExecutionStatus::ACCEPTED, 200), t(200), &arm);
        c.on(execution(200, ExecutionStatus::ABORTED, 3000), t(3000), &arm);
        assert_eq!(c.wait_until(), t(5000));
        match c.on(Event::Timeout, t(5000), &arm) {
            Action::Done(Err(why)) => {
                assert!(why.contains("execution ended (aborted) without a grasp outcome"), "{why}")
            }
            other => panic!("expected a failure, got {other:?}"),
        }
    }
}
