//! One grasp attempt as the world sees it, from the arm's motion and the gripper's commands:
//! the gripper's path on the way down, the close (the geometric judge's verdict then), the
//! lift, and — with physics — a shake, after which the engine's verdict is the outcome.
//!
//! Without physics the judge's verdict is the outcome and a held object is carried with the
//! hand until the fingers open; with physics the engine carries (or drops) it.

use std::collections::BTreeSet;

use ugrasp_robot::nalgebra::{Isometry3, Translation3};

use crate::judge::{judge, Failure, Gripper, Judgement};
use crate::physics::{HandPart, Physics, PhysicsConfig};
use crate::scene::Scene;

/// A gripper command as the world uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerCommand {
    /// When it applies (s, the joint states' clock).
    pub at_s: f64,
    /// Opening (m).
    pub opening_m: f64,
    /// Force (N): above 0 means close to grasp.
    pub effort: f64,
}

/// Which verdict an outcome's `success` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JudgedBy {
    /// The engine's: lifted and still between the fingers after the shake.
    Physics,
    /// The geometric judge's at the close.
    Judge,
}

impl JudgedBy {
    /// `physics` or `judge`.
    pub fn name(self) -> &'static str {
        match self {
            JudgedBy::Physics => "physics",
            JudgedBy::Judge => "judge",
        }
    }
}

/// The result of an attempt.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Attempt number, from 1.
    pub attempt: u32,
    /// Held after the lift (the verdict `judged_by` names).
    pub success: bool,
    /// The object closed on, or the one that got in the way; empty if none.
    pub object: String,
    /// Why.
    pub reason: String,
    /// Which verdict `success` is.
    pub judged_by: JudgedBy,
    /// The geometric judge's verdict at the close.
    pub judge_success: bool,
    /// The judge's reason.
    pub judge_reason: String,
    /// How far the object rose from the close to the end (m; physics only).
    pub lifted_m: f64,
    /// How far the object moved in the hand from the lift to the end (m; physics only).
    pub slip_m: f64,
    /// What the hand touched from the attempt's start to its end, as `part:object` (physics
    /// only), e.g. `palm:box_1`.
    pub contacts: Vec<String>,
}

/// The engine's state for the attempt in progress.
#[derive(Debug, Clone)]
struct Grip {
    /// Each object's height at the close.
    rest_z: Vec<(String, f64)>,
    /// When the lift was seen, and what the fingers held then.
    lifted: Option<Lifted>,
}

/// The moment the lift was seen.
#[derive(Debug, Clone)]
struct Lifted {
    /// When (s).
    at_s: f64,
    /// The object then between both fingers, with its pose in the hand.
    held: Option<(String, Isometry3<f64>)>,
}

#[derive(Debug, Clone)]
enum Stage {
    /// Fingers open; following the hand.
    Watching,
    /// Fingers closed at `z_m`; waiting for the lift (and, with physics, the shake).
    Closed {
        judgement: Judgement,
        z_m: f64,
        at_s: f64,
        /// Without physics: the object the judge says is held, carried with the hand.
        carried: Option<(usize, Isometry3<f64>)>,
        /// With physics (boxed: the other stages are small).
        grip: Option<Box<Grip>>,
    },
    /// Without physics: lifted with the object in hand.
    Holding { object: usize, hand_t_object: Isometry3<f64> },
}

/// Follows attempts; pure, driven by joint states and gripper commands.
#[derive(Debug)]
pub struct AttemptTracker {
    /// The gripper model the judge and the engine use.
    pub gripper: Gripper,
    /// A rise of the hand this far after the close is the lift (m).
    pub lift_m: f64,
    /// No lift this long after the close ends the attempt as a failure (s).
    pub lift_timeout_s: f64,
    physics: Option<Physics>,
    trail: Vec<(Isometry3<f64>, f64)>,
    pending: Vec<FingerCommand>,
    stage: Stage,
    attempts: u32,
    /// The gripper's force now (N): the last command's.
    effort: f64,
    /// What the hand touched since the last outcome (physics): the part and the object.
    touched: BTreeSet<(&'static str, String)>,
    /// Objects that left the world since last asked.
    lost: Vec<String>,
}

impl AttemptTracker {
    /// A tracker whose outcomes are the geometric judge's.
    pub fn new(gripper: Gripper) -> Self {
        Self {
            gripper,
            lift_m: 0.03,
            lift_timeout_s: 10.0,
            physics: None,
            trail: Vec::new(),
            pending: Vec::new(),
            stage: Stage::Watching,
            attempts: 0,
            effort: 0.0,
            touched: BTreeSet::new(),
            lost: Vec::new(),
        }
    }

    /// A tracker whose outcomes are the engine's, on `scene` (its objects dropped and settled
    /// here, their resting poses written back).
    pub fn with_physics(gripper: Gripper, config: PhysicsConfig, scene: &mut Scene) -> anyhow::Result<Self> {
        let physics = Physics::new(scene, &gripper, &config)?;
        Ok(Self { physics: Some(physics), ..Self::new(gripper) })
    }

    /// Attempts judged so far.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// The engine, when outcomes come from physics.
    pub fn physics(&self) -> Option<&Physics> {
        self.physics.as_ref()
    }

    /// Objects that left the world (fell off the table, flung away) since last asked.
    pub fn take_lost(&mut self) -> Vec<String> {
        std::mem::take(&mut self.lost)
    }

    /// A gripper command received.
    pub fn command(&mut self, command: FingerCommand) {
        self.pending.push(command);
    }

    /// True when no attempt is under way: fingers open, no gripper command waiting.
    pub fn idle(&self) -> bool {
        matches!(self.stage, Stage::Watching) && self.pending.is_empty()
    }

    /// Forgets the attempt in progress: the world shows `scene` now (with physics its objects
    /// are dropped and settled, their resting poses written back).
    pub fn reset(&mut self, scene: &mut Scene) -> anyhow::Result<()> {
        self.trail.clear();
        self.pending.clear();
        self.touched.clear();
        self.stage = Stage::Watching;
        self.effort = 0.0;
        if let Some(physics) = &mut self.physics {
            *physics = Physics::new(scene, &self.gripper, &physics.config().clone())?;
        }
        Ok(())
    }

    /// The hand at `hand` (the grasp frame in the base frame) with the fingers open `opening_m`
    /// at time `now_s`: moves the objects (the engine, or a carried object), and returns the
    /// outcome when an attempt ends.
    pub fn update(&mut self, scene: &mut Scene, now_s: f64, hand: &Isometry3<f64>, opening_m: f64) -> Option<Outcome> {
        let mut outcome = None;
        let due: Vec<FingerCommand> = {
            let (due, later) = self.pending.iter().partition(|c| c.at_s <= now_s);
            self.pending = later;
            due
        };
        for command in due {
            self.effort = command.effort;
            let closing = command.effort > 0.0 && command.opening_m < opening_m - 0.002;
            match (&self.stage, closing) {
                (Stage::Watching, true) => {
                    let judgement = judge(scene, &self.gripper, &self.trail, hand, opening_m);
                    let carried = match self.physics {
                        None => judgement.held.map(|i| (i, hand.inverse() * scene.objects[i].pose)),
                        Some(_) => None,
                    };
                    let grip = self.physics.as_ref().map(|_| {
                        Box::new(Grip {
                            rest_z: scene
                                .objects
                                .iter()
                                .map(|o| (o.name.clone(), o.pose.translation.vector.z))
                                .collect(),
                            lifted: None,
                        })
                    });
                    self.trail.clear();
                    let z_m = hand.translation.vector.z;
                    self.stage = Stage::Closed { judgement, z_m, at_s: now_s, carried, grip };
                }
                (Stage::Closed { judgement, .. }, false) if command.opening_m > opening_m + 0.002 => {
                    // With physics an object may have left the scene since the close: looked up, not indexed.
                    let object =
                        judgement.held.and_then(|i| scene.objects.get(i)).map(|o| o.name.clone()).unwrap_or_default();
                    let judgement = judgement.clone();
                    let reason = "the gripper opened again before the lift".to_string();
                    outcome = Some(self.finish(false, object, reason, &judgement, 0.0, 0.0));
                    self.stage = Stage::Watching;
                }
                (Stage::Holding { object, .. }, false) if command.opening_m > opening_m + 0.002 => {
                    // Let go: the object drops back onto the table where it is.
                    let table = scene.table_height_m;
                    scene.objects[*object].rest_on(table);
                    self.stage = Stage::Watching;
                }
                _ => {}
            }
        }

        // The engine follows the arm (shaken after the lift) and moves the objects.
        let shake_since = match &self.stage {
            Stage::Closed { grip: Some(grip), .. } => grip.lifted.as_ref().map(|l| l.at_s),
            _ => None,
        };
        if let Some(physics) = &mut self.physics {
            let pose = match shake_since {
                Some(since) => physics.config().shake_offset(now_s - since) * hand,
                None => *hand,
            };
            physics.advance(now_s, &pose, opening_m, self.effort);
            self.lost.extend(physics.sync(scene));
            for (part, object) in physics.touching() {
                let part = match part {
                    HandPart::FingerPlus | HandPart::FingerMinus => "finger",
                    HandPart::Palm => "palm",
                };
                self.touched.insert((part, object));
            }
        }

        let stage = std::mem::replace(&mut self.stage, Stage::Watching);
        self.stage = match stage {
            Stage::Watching => {
                let moved = self.trail.last().is_none_or(|(p, o)| {
                    (p.translation.vector - hand.translation.vector).norm() > 0.003
                        || p.rotation.angle_to(&hand.rotation) > 0.02
                        || (o - opening_m).abs() > 0.002
                });
                if moved {
                    self.trail.push((*hand, opening_m));
                    if self.trail.len() > 4000 {
                        self.trail.drain(..1000);
                    }
                }
                Stage::Watching
            }
            Stage::Closed { judgement, z_m, at_s, carried, grip } => {
                if let Some((i, hand_t_object)) = carried {
                    scene.objects[i].pose = hand * hand_t_object;
                }
                let lifted = hand.translation.vector.z - z_m >= self.lift_m;
                match grip {
                    Some(mut grip) if lifted || grip.lifted.is_some() => {
                        let since_s = grip
                            .lifted
                            .get_or_insert_with(|| Lifted { at_s: now_s, held: self.held_between_fingers() })
                            .at_s;
                        let shake_s = self.physics.as_ref().map_or(0.0, |p| p.config().shake_s);
                        if now_s - since_s >= shake_s {
                            outcome = Some(self.physics_verdict(&judgement, &grip));
                            Stage::Watching
                        } else {
                            Stage::Closed { judgement, z_m, at_s, carried, grip: Some(grip) }
                        }
                    }
                    _ if lifted || now_s - at_s > self.lift_timeout_s => {
                        let object = judgement
                            .held
                            .and_then(|i| scene.objects.get(i))
                            .map(|o| o.name.clone())
                            .or_else(|| judgement.failure.as_ref().and_then(Failure::object).map(str::to_owned))
                            .unwrap_or_default();
                        let (success, reason) = if lifted {
                            (judgement.held.is_some(), judgement.reason.clone())
                        } else {
                            (false, format!("the arm did not lift within {:.0} s of closing", self.lift_timeout_s))
                        };
                        outcome = Some(self.finish(success, object, reason, &judgement, 0.0, 0.0));
                        match carried {
                            Some((object, hand_t_object)) if lifted => Stage::Holding { object, hand_t_object },
                            _ => Stage::Watching,
                        }
                    }
                    grip => Stage::Closed { judgement, z_m, at_s, carried, grip },
                }
            }
            Stage::Holding { object, hand_t_object } => {
                scene.objects[object].pose = hand * hand_t_object;
                Stage::Holding { object, hand_t_object }
            }
        };
        outcome
    }

    /// The object both fingers touch now, with its pose in the hand.
    fn held_between_fingers(&self) -> Option<(String, Isometry3<f64>)> {
        let physics = self.physics()?;
        let touching = physics.touching();
        let by = |part: HandPart, name: &str| touching.iter().any(|(p, n)| *p == part && n == name);
        let (_, name) = touching.iter().find(|(p, n)| *p == HandPart::FingerPlus && by(HandPart::FingerMinus, n))?;
        let hand = physics.hand_pose()?;
        Some((name.clone(), hand.inverse() * physics.object_pose(name)?))
    }

    /// The engine's verdict at the end of the shake.
    fn physics_verdict(&mut self, judgement: &Judgement, grip: &Grip) -> Outcome {
        let Some(physics) = self.physics() else {
            unreachable!("a grip is only made with physics");
        };
        let rest = |name: &str| grip.rest_z.iter().find(|(n, _)| n == name).map(|(_, z)| *z);
        let rise = |name: &str| match (physics.object_pose(name), rest(name)) {
            (Some(p), Some(z)) => p.translation.vector.z - z,
            _ => 0.0,
        };
        let at_lift = grip.lifted.as_ref().and_then(|l| l.held.clone());
        let now = self.held_between_fingers();
        let held_lift = physics.config().held_lift_m;
        let (success, object, lifted_m, slip_m, reason) = match (&at_lift, &now) {
            (_, Some((name, hand_t_now))) if rise(name) >= held_lift => {
                let slip = at_lift
                    .as_ref()
                    .filter(|(n, _)| n == name)
                    .map_or(0.0, |(_, then)| (then.translation.vector - hand_t_now.translation.vector).norm());
                let lifted = rise(name);
                let reason = format!(
                    "held {name}: lifted {:.1} cm and shaken, {:.1} mm of slip between the fingers",
                    lifted * 1e2,
                    slip * 1e3
                );
                (true, name.clone(), lifted, slip, reason)
            }
            (_, Some((name, _))) => {
                let lifted = rise(name);
                let reason = format!("{name} stayed between the fingers but rose only {:.1} cm", lifted * 1e2);
                (false, name.clone(), lifted, 0.0, reason)
            }
            (Some((name, _)), None) => {
                let lifted = rise(name);
                let reason = if lifted.abs() < 0.005 {
                    format!("{name} slipped out of the fingers as the hand rose (it stays where it was)")
                } else {
                    format!(
                        "{name} slipped out of the fingers during the lift or the shake (it is {:+.1} cm from its height at the close)",
                        lifted * 1e2
                    )
                };
                (false, name.clone(), lifted, 0.0, reason)
            }
            (None, None) => {
                let met: BTreeSet<&str> = self.touched.iter().map(|(_, object)| object.as_str()).collect();
                let reason = if met.is_empty() {
                    "the fingers closed on nothing".to_string()
                } else {
                    format!(
                        "the fingers closed on nothing between them (the hand touched {})",
                        met.into_iter().collect::<Vec<_>>().join(", ")
                    )
                };
                let object = judgement.failure.as_ref().and_then(Failure::object).unwrap_or_default().to_string();
                (false, object, 0.0, 0.0, reason)
            }
        };
        self.finish(success, object, reason, judgement, lifted_m, slip_m)
    }

    fn finish(
        &mut self,
        success: bool,
        object: String,
        reason: String,
        judgement: &Judgement,
        lifted_m: f64,
        slip_m: f64,
    ) -> Outcome {
        self.attempts += 1;
        let judged_by = if self.physics.is_some() { JudgedBy::Physics } else { JudgedBy::Judge };
        Outcome {
            attempt: self.attempts,
            success,
            object,
            reason,
            judged_by,
            judge_success: judgement.held.is_some(),
            judge_reason: judgement.reason.clone(),
            lifted_m,
            slip_m,
            contacts: std::mem::take(&mut self.touched)
                .into_iter()
                .map(|(part, object)| format!("{part}:{object}"))
                .collect(),
        }
    }
}

/// How [`try_grasp`] moves the arm: the planner's motion, as straight lines at constant speed.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialMotion {
    /// Approach from this far back along the grasp's z (m).
    pub approach_m: f64,
    /// Approach and lift speed (m/s).
    pub speed_m_s: f64,
    /// Time the fingers are given to close (s).
    pub close_s: f64,
    /// Lift, straight up (m).
    pub lift_m: f64,
    /// Grip force (N).
    pub effort: f64,
    /// Time between updates, as the lockstep's step (s).
    pub step_s: f64,
}

impl Default for TrialMotion {
    fn default() -> Self {
        let plan = ugrasp_robot::PlanConfig::default();
        Self {
            approach_m: plan.approach_distance_m,
            speed_m_s: 0.1,
            close_s: plan.close_time_s,
            lift_m: plan.lift_height_m,
            effort: plan.grip_effort,
            step_s: 0.01,
        }
    }
}

/// One grasp tried in the engine on a copy of `scene`, through the same tracker the live world
/// uses: the approach to `grasp` (fingertips, base frame) open to `opening_m`, the close, the
/// lift and the shake. Returns the outcome (both verdicts) and the scene as the attempt left it.
pub fn try_grasp(
    scene: &Scene,
    gripper: &Gripper,
    config: &PhysicsConfig,
    grasp: &Isometry3<f64>,
    opening_m: f64,
    motion: &TrialMotion,
) -> anyhow::Result<(Outcome, Scene)> {
    let mut scene = scene.clone();
    let mut tracker = AttemptTracker::with_physics(gripper.clone(), config.clone(), &mut scene)?;
    let dt = motion.step_s;
    let mut t = 0.0;
    let feed = |tracker: &mut AttemptTracker, scene: &mut Scene, t: &mut f64, pose: &Isometry3<f64>, opening: f64| {
        *t += dt;
        tracker.update(scene, *t, pose, opening)
    };
    let travel = (motion.approach_m / motion.speed_m_s / dt).ceil().max(1.0) as usize;
    for k in 0..=travel {
        let back = motion.approach_m * (1.0 - k as f64 / travel as f64);
        feed(&mut tracker, &mut scene, &mut t, &(grasp * Translation3::new(0.0, 0.0, -back)), opening_m);
    }
    tracker.command(FingerCommand { at_s: t, opening_m: 0.0, effort: motion.effort });
    let closing = (motion.close_s / dt).ceil() as usize;
    for k in 1..=closing {
        let opening = opening_m * (1.0 - k as f64 / closing as f64);
        if let Some(o) = feed(&mut tracker, &mut scene, &mut t, grasp, opening) {
            return Ok((o, scene));
        }
    }
    let lift = (motion.lift_m / motion.speed_m_s / dt).ceil().max(1.0) as usize;
    let lifted = |k: usize| Translation3::new(0.0, 0.0, motion.lift_m * (k.min(lift) as f64 / lift as f64)) * grasp;
    // The lift, then the pose held until the shake is over.
    let shake = (config.shake_s / dt).ceil() as usize + lift + 10;
    for k in 1..=lift + shake {
        if let Some(o) = feed(&mut tracker, &mut scene, &mut t, &lifted(k), 0.0) {
            return Ok((o, scene));
        }
    }
    anyhow::bail!("no outcome {:.1} s after the close", (lift + shake) as f64 * dt)
}
