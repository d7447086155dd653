//! One grasp attempt as the world sees it, from the arm's motion and the gripper's commands:
//! the gripper's path on the way down, the close (judged then), the lift (the outcome then),
//! and a held object carried with the hand until the fingers open.

use ugrasp_robot::nalgebra::Isometry3;

use crate::judge::{judge, Failure, Gripper, Judgement};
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

/// The result of an attempt.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Attempt number, from 1.
    pub attempt: u32,
    /// Held after the lift.
    pub success: bool,
    /// The object closed on, or the one that got in the way; empty if none.
    pub object: String,
    /// Why.
    pub reason: String,
}

#[derive(Debug, Clone)]
enum Stage {
    /// Fingers open; following the hand.
    Watching,
    /// Fingers closed at `z_m`; waiting for the lift.
    Closed { judgement: Judgement, z_m: f64, at_s: f64, carried: Option<(usize, Isometry3<f64>)> },
    /// Lifted with the object in hand.
    Holding { object: usize, hand_t_object: Isometry3<f64> },
}

/// Follows attempts; pure, driven by joint states and gripper commands.
#[derive(Debug, Clone)]
pub struct AttemptTracker {
    /// The gripper model the judge uses.
    pub gripper: Gripper,
    /// A rise of the hand this far after the close is the lift (m).
    pub lift_m: f64,
    /// No lift this long after the close ends the attempt as a failure (s).
    pub lift_timeout_s: f64,
    trail: Vec<(Isometry3<f64>, f64)>,
    pending: Vec<FingerCommand>,
    stage: Stage,
    attempts: u32,
}

impl AttemptTracker {
    /// A tracker with this gripper.
    pub fn new(gripper: Gripper) -> Self {
        Self {
            gripper,
            lift_m: 0.03,
            lift_timeout_s: 10.0,
            trail: Vec::new(),
            pending: Vec::new(),
            stage: Stage::Watching,
            attempts: 0,
        }
    }

    /// Attempts judged so far.
    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// A gripper command received.
    pub fn command(&mut self, command: FingerCommand) {
        self.pending.push(command);
    }

    /// True when no attempt is under way: fingers open, no gripper command waiting.
    pub fn idle(&self) -> bool {
        matches!(self.stage, Stage::Watching) && self.pending.is_empty()
    }

    /// Forgets the attempt in progress (the scene was reset).
    pub fn reset(&mut self) {
        self.trail.clear();
        self.pending.clear();
        self.stage = Stage::Watching;
    }

    /// The hand at `hand` (the grasp frame in the base frame) with the fingers open `opening_m`
    /// at time `now_s`: moves a carried object, and returns the outcome when an attempt ends.
    pub fn update(&mut self, scene: &mut Scene, now_s: f64, hand: &Isometry3<f64>, opening_m: f64) -> Option<Outcome> {
        let mut outcome = None;
        let due: Vec<FingerCommand> = {
            let (due, later) = self.pending.iter().partition(|c| c.at_s <= now_s);
            self.pending = later;
            due
        };
        for command in due {
            let closing = command.effort > 0.0 && command.opening_m < opening_m - 0.002;
            match (&self.stage, closing) {
                (Stage::Watching, true) => {
                    let judgement = judge(scene, &self.gripper, &self.trail, hand, opening_m);
                    let carried = judgement.held.map(|i| (i, hand.inverse() * scene.objects[i].pose));
                    self.trail.clear();
                    self.stage = Stage::Closed { judgement, z_m: hand.translation.vector.z, at_s: now_s, carried };
                }
                (Stage::Closed { judgement, .. }, false) if command.opening_m > opening_m + 0.002 => {
                    let object = judgement.held.map(|i| scene.objects[i].name.clone()).unwrap_or_default();
                    outcome = Some(self.finish(false, object, "the gripper opened again before the lift".into()));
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
        match &self.stage {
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
            }
            Stage::Closed { judgement, z_m, at_s, carried } => {
                if let Some((i, hand_t_object)) = carried {
                    scene.objects[*i].pose = hand * hand_t_object;
                }
                let lifted = hand.translation.vector.z - z_m >= self.lift_m;
                if lifted || now_s - at_s > self.lift_timeout_s {
                    let (judgement, carried) = (judgement.clone(), *carried);
                    let object = judgement
                        .held
                        .map(|i| scene.objects[i].name.clone())
                        .or_else(|| judgement.failure.as_ref().and_then(Failure::object).map(str::to_owned))
                        .unwrap_or_default();
                    let (success, reason) = if lifted {
                        (judgement.held.is_some(), judgement.reason)
                    } else {
                        (false, format!("the arm did not lift within {:.0} s of closing", self.lift_timeout_s))
                    };
                    outcome = Some(self.finish(success, object, reason));
                    self.stage = match carried {
                        Some((object, hand_t_object)) if lifted => Stage::Holding { object, hand_t_object },
                        _ => Stage::Watching,
                    };
                }
            }
            Stage::Holding { object, hand_t_object } => {
                scene.objects[*object].pose = hand * hand_t_object;
            }
        }
        outcome
    }

    fn finish(&mut self, success: bool, object: String, reason: String) -> Outcome {
        self.attempts += 1;
        Outcome { attempt: self.attempts, success, object, reason }
    }
}
