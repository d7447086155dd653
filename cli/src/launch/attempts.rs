//! `ugrasp launch FILE --attempts N`: runs N grasp cycles on the launched graph and reports
//! each outcome, the time spent in each stage and the success rate.
//!
//! A cycle: move to the observation pose (when the arm is elsewhere), observe (the first frame
//! planned on), perceive (the frame's trip through perception), plan, execute, and the world's
//! outcome. The nodes run the cycle themselves; this watches their topics, moves the arm home
//! when an attempt went astray, and resets the world when an attempt could not finish.

use std::collections::HashMap;
use std::time::Duration;

use ugrasp_bus::{seconds_between, Buffering, Bus, Clock};
use ugrasp_interfaces::WORLD_RESET_SERVICE;
use ugrasp_interfaces::{EXECUTION_STATUS, GRASP_CANDIDATES, GRASP_OUTCOME, JOINT_STATES, PLAN_STATUS, TRAJECTORY};
use ugrasp_msgs::{ExecutionStatus, Header, ResetWorld, Time};
use ugrasp_robot::{time_path, to_joint_trajectory, IkConfig, Jaco, MotionLimits, BASE_LINK};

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
    pub observation: [f64; ugrasp_robot::DOF],
}

/// The stages of a cycle, in order.
pub const STAGES: [&str; 6] = ["move", "observe", "perceive", "plan", "execute", "total"];

/// One cycle's result.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleReport {
    /// Cycle number, from 1.
    pub attempt: u32,
    /// The object was held after the lift.
    pub success: bool,
    /// The object closed on, if any.
    pub object: String,
    /// Why it held or not.
    pub reason: String,
    /// Seconds in each of [`STAGES`]; `None` where the cycle did not get there.
    pub stages: [Option<f64>; 6],
    /// The candidate the planner chose, where a plan was made.
    pub chosen: Option<ugrasp_msgs::GraspCandidate>,
}

impl CycleReport {
    /// One line for people.
    pub fn line(&self, of: u32) -> String {
        let verdict = if self.success { "HELD  " } else { "FAILED" };
        let times: Vec<String> = STAGES
            .iter()
            .zip(&self.stages)
            .filter_map(|(name, t)| t.map(|t| format!("{name} {}", seconds(t))))
            .collect();
        let object = if self.object.is_empty() { String::new() } else { format!(" {}", self.object) };
        format!("attempt {}/{of}: {verdict}{object}: {} [{}]", self.attempt, self.reason, times.join(", "))
    }
}

/// The success rate and each stage's median over the reports, as lines for people.
pub fn summary(reports: &[CycleReport]) -> Vec<String> {
    let held = reports.iter().filter(|r| r.success).count();
    let rate = if reports.is_empty() { 0.0 } else { 100.0 * held as f64 / reports.len() as f64 };
    let mut lines = vec![format!("success rate: {held}/{} ({rate:.0} %)", reports.len())];
    for (i, name) in STAGES.iter().enumerate() {
        let mut times: Vec<f64> = reports.iter().filter_map(|r| r.stages[i]).collect();
        if times.is_empty() {
            continue;
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let max = times[times.len() - 1];
        lines.push(format!(
            "  {name:<8} median {:>8}  mean {:>8}  max {:>8}  (n {})",
            seconds(median),
            seconds(mean),
            seconds(max),
            times.len()
        ));
    }
    lines
}

/// What the cycle driver hears.
enum Event {
    Joints(ugrasp_msgs::JointState),
    Candidates(ugrasp_msgs::GraspCandidates),
    Plan(ugrasp_msgs::PlanStatus),
    Execution(ExecutionStatus),
    Outcome(ugrasp_msgs::GraspOutcome),
    /// The deadline passed.
    Timeout,
    /// Ctrl-C.
    Stop,
}

/// Every subscription the driver needs, read together so no queue ever fills up (a full
/// queue would hold up the whole session).
struct Events {
    joints: ugrasp_bus::Subscriber<ugrasp_msgs::JointState>,
    candidates: ugrasp_bus::Subscriber<ugrasp_msgs::GraspCandidates>,
    plans: ugrasp_bus::Subscriber<ugrasp_msgs::PlanStatus>,
    executions: ugrasp_bus::Subscriber<ExecutionStatus>,
    outcomes: ugrasp_bus::Subscriber<ugrasp_msgs::GraspOutcome>,
}

impl Events {
    async fn open(bus: &Bus) -> anyhow::Result<Self> {
        Ok(Self {
            joints: bus.subscriber(JOINT_STATES, Buffering::Latest).await?,
            candidates: bus.subscriber(GRASP_CANDIDATES, Buffering::Queue(16)).await?,
            plans: bus.subscriber(PLAN_STATUS, Buffering::Queue(16)).await?,
            executions: bus.subscriber(EXECUTION_STATUS, Buffering::Queue(64)).await?,
            outcomes: bus.subscriber(GRASP_OUTCOME, Buffering::Queue(8)).await?,
        })
    }

    async fn next(&self, clock: &Clock, until: Time, stop: &ugrasp_bus::Shutdown) -> Event {
        tokio::select! {
            _ = stop.wait() => Event::Stop,
            _ = clock.sleep_until(until) => Event::Timeout,
            Some(m) = self.joints.recv() => Event::Joints(m.msg),
            Some(m) = self.candidates.recv() => Event::Candidates(m.msg),
            Some(m) = self.plans.recv() => Event::Plan(m.msg),
            Some(m) = self.executions.recv() => Event::Execution(m.msg),
            Some(m) = self.outcomes.recv() => Event::Outcome(m.msg),
        }
    }
}

/// Why a cycle ended early.
enum Cut {
    /// Ctrl-C: stop the cycles.
    Stop,
    /// The cycle failed for this reason; the world needs a fresh scene.
    Failed(String),
}

/// Runs the cycles over `bus` until they are done or `stop` fires; returns every report.
/// Timeouts and stage times are on `clock` (the graph's: simulated time under `sim_time`).
pub async fn run_cycles(
    bus: &Bus,
    clock: &Clock,
    config: &CycleConfig,
    stop: &ugrasp_bus::Shutdown,
) -> anyhow::Result<Vec<CycleReport>> {
    let graph = Graph {
        arm: Jaco::new(IkConfig::default())?,
        events: Events::open(bus).await?,
        moves: bus.publisher(TRAJECTORY).await?,
        clock,
        stop,
    };
    let mut reports = Reports { list: Vec::new(), of: config.attempts };
    for attempt in 1..=config.attempts {
        let started = clock.now();
        let mut stages = [None; 6];
        let mut chosen = None;
        let result = cycle(&graph, config, started, &mut stages, &mut chosen).await;
        stages[5] = Some(seconds_between(started, clock.now()));
        let report = |success, object, reason| CycleReport { attempt, success, object, reason, stages, chosen };
        match result {
            Ok(o) => reports.add(report(o.success, o.object, o.reason)),
            Err(Cut::Stop) => break,
            Err(Cut::Failed(reason)) => {
                reports.add(report(false, String::new(), reason));
                reset_world(bus).await;
            }
        }
    }
    Ok(reports.list)
}

/// What the cycles talk to: the arm's model, the graph's topics and clock, Ctrl-C.
struct Graph<'a> {
    arm: Jaco,
    events: Events,
    moves: ugrasp_bus::Publisher<ugrasp_msgs::JointTrajectory>,
    clock: &'a Clock,
    stop: &'a ugrasp_bus::Shutdown,
}

/// One cycle: move, observe, perceive, plan, execute, outcome; fills in each stage's time and
/// the chosen candidate.
async fn cycle(
    graph: &Graph<'_>,
    config: &CycleConfig,
    started: Time,
    stages: &mut [Option<f64>; 6],
    chosen: &mut Option<ugrasp_msgs::GraspCandidate>,
) -> Result<ugrasp_msgs::GraspOutcome, Cut> {
    let Graph { arm, events, moves, clock, stop } = graph;
    let (clock, stop) = (*clock, *stop);
    let deadline = ugrasp_bus::later(started, config.timeout);
    let cycle_start = started;
    let elapsed = |since: Time| seconds_between(since, clock.now());
    let failed = |why: &str| Cut::Failed(why.to_owned());

    // Move: wait for the arm to come to rest (an attempt under way finishes), then to the
    // observation pose if it is not there.
    let mut still_since: Option<Time> = None;
    let mut moving_to: Option<u64> = None;
    loop {
        match events.next(clock, deadline, stop).await {
            Event::Stop => return Err(Cut::Stop),
            Event::Timeout => return Err(failed("timed out waiting for the arm to rest at the observation pose")),
            Event::Execution(e) if Some(e.goal_id) == moving_to && e.is_final() => {
                if e.state != ExecutionStatus::SUCCEEDED {
                    tracing::warn!("the move to the observation pose ended: {}; trying again", e.message);
                }
                moving_to = None;
                still_since = None;
            }
            Event::Joints(js) if moving_to.is_none() => {
                let Ok(q) = arm.positions_of(&js) else { continue };
                if js.velocity.iter().take(q.len()).any(|v| v.abs() > 1e-3) {
                    still_since = None;
                    continue;
                }
                // Timed by the joint states' stamps, so that under simulated time the move
                // starts at the same time in every run.
                let since = *still_since.get_or_insert(js.header.stamp);
                let far = q.iter().zip(config.observation).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                if far <= 0.02 {
                    break;
                }
                // Still for longer than a grasp's close: nothing is running.
                if seconds_between(since, js.header.stamp) < 1.5 {
                    continue;
                }
                println!("[attempts] the arm rests {far:.2} rad from the observation pose: moving it there");
                let limits = MotionLimits::for_arm(arm, 1.0, 0.5, 0.01);
                let points = time_path(&[q.clone(), config.observation.to_vec()], &limits, 0.0);
                let start = ugrasp_bus::later(js.header.stamp, Duration::from_millis(200));
                let trajectory = to_joint_trajectory(Header::new(start, BASE_LINK), arm.joint_names(), &points);
                moving_to = Some(trajectory.header.stamp.as_nanos());
                if let Err(e) = moves.put(&trajectory).await {
                    return Err(Cut::Failed(format!("sending the move to the observation pose: {e}")));
                }
            }
            _ => {}
        }
    }
    stages[0] = Some(elapsed(started));

    // Observe, perceive, plan: the first successful plan on a frame taken after this point.
    let mut perceived: HashMap<u64, ugrasp_msgs::GraspCandidates> = HashMap::new();
    let mut failed_plans = 0;
    // The arm may hear of the plan's trajectory before we hear of the plan.
    let mut early: Vec<ExecutionStatus> = Vec::new();
    let plan = loop {
        match events.next(clock, deadline, stop).await {
            Event::Stop => return Err(Cut::Stop),
            Event::Timeout => return Err(failed("timed out waiting for a plan")),
            Event::Candidates(c) => {
                perceived.insert(c.header.stamp.as_nanos(), c);
            }
            Event::Execution(e) => early.push(e),
            Event::Plan(p) if p.header.stamp >= cycle_start => {
                if p.success {
                    break p;
                }
                failed_plans += 1;
                if failed_plans >= config.max_failed_plans {
                    return Err(Cut::Failed(format!(
                        "no candidate could be planned in {failed_plans} frames; last: {}",
                        p.rejections.join("; ")
                    )));
                }
            }
            _ => {}
        }
    };
    let frame = plan.header.stamp;
    stages[1] = Some((frame.as_secs_f64() - cycle_start.as_secs_f64() - stages[0].unwrap_or(0.0)).max(0.0));
    let candidates = perceived.get(&frame.as_nanos());
    stages[2] = candidates.map(|c| c.planning_time.as_secs_f64());
    *chosen = candidates.and_then(|c| usize::try_from(plan.chosen).ok().and_then(|i| c.candidates.get(i)).cloned());
    stages[3] = Some(plan.planning_time.as_secs_f64());

    // Execute, and the outcome the world sends at the lift. Our plan's trajectory is the first
    // one the arm hears of that starts after the frame: every earlier attempt ended before the
    // frame was taken.
    let frame_ns = frame.as_nanos();
    let mut goal: Option<u64> = None;
    let mut accepted_at = None;
    let mut ended: Option<ExecutionStatus> = None;
    let mut outcome: Option<ugrasp_msgs::GraspOutcome> = None;
    let mut until = deadline;
    let mut early = early.into_iter();
    loop {
        if let (Some(_), Some(o)) = (&ended, &outcome) {
            return Ok(o.clone());
        }
        let event = match early.next() {
            Some(e) => Event::Execution(e),
            None => events.next(clock, until, stop).await,
        };
        match event {
            Event::Stop => return Err(Cut::Stop),
            Event::Timeout => {
                return Err(Cut::Failed(match &ended {
                    Some(s) => {
                        format!("execution ended ({}) without a grasp outcome: {}", s.state_name(), s.message)
                    }
                    None => "timed out waiting for the execution to end".to_owned(),
                }))
            }
            Event::Execution(e) => {
                if goal.is_none()
                    && e.goal_id > frame_ns
                    && matches!(e.state, ExecutionStatus::ACCEPTED | ExecutionStatus::REJECTED)
                {
                    goal = Some(e.goal_id);
                }
                if goal != Some(e.goal_id) {
                    continue;
                }
                if e.state == ExecutionStatus::ACCEPTED {
                    accepted_at = Some(clock.now());
                } else if e.is_final() {
                    stages[4] = accepted_at.map(elapsed);
                    // The outcome comes at the lift, before the end; allow a little for it.
                    until = deadline.min(clock.after(Duration::from_secs(2)));
                    ended = Some(e);
                }
            }
            // An outcome from before the frame belongs to an earlier attempt.
            Event::Outcome(o) if o.header.stamp.as_nanos() > frame_ns => outcome = Some(o),
            _ => {}
        }
    }
}

/// The reports so far; each printed as it is added.
struct Reports {
    list: Vec<CycleReport>,
    of: u32,
}

impl Reports {
    fn add(&mut self, report: CycleReport) {
        println!("[attempts] {}", report.line(self.of));
        self.list.push(report);
    }
}

/// A duration for people: milliseconds below a second.
fn seconds(t: f64) -> String {
    if t < 1.0 {
        format!("{:.0} ms", t * 1e3)
    } else {
        format!("{t:.2} s")
    }
}

/// Asks the world for a fresh scene after an attempt that could not finish.
async fn reset_world(bus: &Bus) {
    if let Err(e) = bus.query(WORLD_RESET_SERVICE, &ResetWorld::default(), Duration::from_secs(5)).await {
        tracing::warn!("resetting the world: {e}");
    }
}
