//! The grasp loop on the bus: the graph's topics read into [`Cycle`], its moves published,
//! the world reset after a cycle that could not finish.

use std::time::Duration;

use ugrasp_bus::{Buffering, Bus, Clock, Shutdown, Subscriber};
use ugrasp_interfaces::{
    EXECUTION_STATUS, GRASP_CANDIDATES, GRASP_OUTCOME, JOINT_STATES, PLAN_STATUS, TRAJECTORY, WORLD_RESET_SERVICE,
};
use ugrasp_msgs::{ExecutionStatus, GraspCandidates, GraspOutcome, JointState, PlanStatus, ResetWorld, Time};
use ugrasp_robot::{IkConfig, Jaco};

use crate::cycle::{Action, Cycle, CycleConfig, Event};
use crate::report::CycleReport;

/// Every subscription the loop needs, read together so no queue ever fills up (a full queue
/// would hold up the whole session).
struct Events {
    joints: Subscriber<JointState>,
    candidates: Subscriber<GraspCandidates>,
    plans: Subscriber<PlanStatus>,
    executions: Subscriber<ExecutionStatus>,
    outcomes: Subscriber<GraspOutcome>,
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

    /// The next event, `Timeout` at `until`, or `None` on shutdown.
    async fn next(&self, clock: &Clock, until: Time, stop: &Shutdown) -> Option<Event> {
        Some(tokio::select! {
            _ = stop.wait() => return None,
            _ = clock.sleep_until(until) => Event::Timeout,
            Some(m) = self.joints.recv() => Event::Joints(m.msg),
            Some(m) = self.candidates.recv() => Event::Candidates(m.msg),
            Some(m) = self.plans.recv() => Event::Plan(m.msg),
            Some(m) = self.executions.recv() => Event::Execution(m.msg),
            Some(m) = self.outcomes.recv() => Event::Outcome(m.msg),
        })
    }
}

/// Runs `config.attempts` cycles over `bus` until they are done or `stop` fires, handing each
/// report to `on_report` as it comes; returns every report. Timeouts and stage times are on
/// `clock` (the graph's: simulated time under `sim_time`).
pub async fn run_cycles(
    bus: &Bus,
    clock: &Clock,
    config: &CycleConfig,
    stop: &Shutdown,
    on_report: &mut dyn FnMut(&CycleReport),
) -> anyhow::Result<Vec<CycleReport>> {
    let arm = Jaco::new(IkConfig::default())?;
    let events = Events::open(bus).await?;
    let moves = bus.publisher(TRAJECTORY).await?;
    let mut reports = Vec::new();
    'attempts: for attempt in 1..=config.attempts {
        let mut cycle = Cycle::new(config, clock.now());
        if attempt == 1 {
            cycle = cycle.with_frames_from(Time::default());
        }
        let result = loop {
            let Some(event) = events.next(clock, cycle.wait_until(), stop).await else { break 'attempts };
            match cycle.on(event, clock.now(), &arm) {
                Action::Wait => {}
                Action::Move(trajectory) => {
                    if let Err(e) = moves.put(&trajectory).await {
                        let why = format!("sending the move to the observation pose: {e}");
                        cycle.stages[5] = Some(cycle.started().seconds_until(clock.now()));
                        break Err(why);
                    }
                }
                Action::Done(result) => break result,
            }
        };
        let report = |success, object, reason, judge| CycleReport {
            attempt,
            success,
            object,
            reason,
            stages: cycle.stages,
            chosen: cycle.chosen,
            judge,
        };
        let report = match result {
            Ok(o) => {
                let judge = (o.judged_by == "physics").then_some((o.judge_success, o.judge_reason));
                report(o.success, o.object, o.reason, judge)
            }
            Err(reason) => {
                reset_world(bus).await;
                report(false, String::new(), reason, None)
            }
        };
        on_report(&report);
        reports.push(report);
    }
    Ok(reports)
}

/// Asks the world for a fresh scene after an attempt that could not finish.
async fn reset_world(bus: &Bus) {
    if let Err(e) = bus.query(WORLD_RESET_SERVICE, &ResetWorld::default(), Duration::from_secs(5)).await {
        tracing::warn!("resetting the world: {e}");
    }
}
