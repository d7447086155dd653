//! The world's core under simulated time: when to advance the clock, when to render, when to
//! hold time for a plan. Pure and synchronous — the graph's events and both times (simulated
//! and wall) in, what to do out — so the lockstep is tested without a bus or a clock.

use std::time::{Duration, Instant};

use ugrasp_msgs::Time;

/// How the lockstep runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockstepConfig {
    /// Simulated time per step.
    pub step: Duration,
    /// Simulated time between frames.
    pub frame_period: Duration,
    /// Wall time to wait for the arm's joint state of a step before going on without it.
    pub arm_timeout: Duration,
    /// Hold time while the frame shown is planned on (when no attempt is under way).
    pub hold_for_plan: bool,
    /// Wall time to hold at most.
    pub hold_timeout: Duration,
    /// Wall time to wait for the plan once perception answered.
    pub plan_grace: Duration,
    /// Simulated seconds per wall second at most; 0 or less: as fast as possible.
    pub real_time_factor: f64,
}

/// Where the lockstep is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Ready to advance time by one step.
    Advance,
    /// Waiting for the arm's joint state of time `t`.
    WaitArm {
        /// The step's time.
        t: Time,
    },
    /// Holding time for the plan of the frame stamped `frame`; `answered` says whether
    /// perception's candidates for it arrived.
    Hold {
        /// The frame's stamp.
        frame: Time,
        /// Perception answered.
        answered: bool,
    },
}

/// What to do when [`Lockstep::wake_at`] comes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wake {
    /// Set the clock to this time and publish it.
    Advance(Time),
    /// The arm did not answer the step in time (said once until it answers again): the step
    /// is over without it.
    ArmSilent {
        /// First time in a row: worth a warning.
        first: bool,
    },
    /// The hold ran out; `answered` says whether perception had answered.
    HoldTimedOut {
        /// The frame held for.
        frame: Time,
        /// Perception answered.
        answered: bool,
    },
}

/// The lockstep of world, clock and arm.
#[derive(Debug, Clone)]
pub struct Lockstep {
    config: LockstepConfig,
    phase: Phase,
    wake: Instant,
    next_frame: Time,
    arm_absent: bool,
    wall_start: Instant,
    sim_start: Time,
}

impl Lockstep {
    /// A lockstep starting at simulated time `sim_now`, wall time `wall_now`.
    pub fn new(config: LockstepConfig, sim_now: Time, wall_now: Instant) -> Self {
        Self {
            config,
            phase: Phase::Advance,
            wake: wall_now,
            next_frame: sim_now,
            arm_absent: false,
            wall_start: wall_now,
            sim_start: sim_now,
        }
    }

    /// Where it is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The wall time of the next [`Wake`].
    pub fn wake_at(&self) -> Instant {
        self.wake
    }

    /// The wall time at which simulated time `sim` is due under the real-time factor.
    fn paced(&self, sim: Time, wall_now: Instant) -> Instant {
        if self.config.real_time_factor <= 0.0 {
            return wall_now;
        }
        let elapsed = self.sim_start.seconds_until(sim).max(0.0);
        self.wall_start + Duration::from_secs_f64(elapsed / self.config.real_time_factor)
    }

    /// The wake time came: what to do.
    pub fn wake(&mut self, sim_now: Time, wall_now: Instant) -> Wake {
        match self.phase {
            Phase::Advance => {
                let t = sim_now.plus(self.config.step);
                self.phase = Phase::WaitArm { t };
                // A silent arm is not waited for step after step.
                self.wake = if self.arm_absent { wall_now } else { wall_now + self.config.arm_timeout };
                Wake::Advance(t)
            }
            Phase::WaitArm { .. } => {
                let first = !self.arm_absent;
                self.arm_absent = true;
                Wake::ArmSilent { first }
            }
            Phase::Hold { frame, answered } => {
                self.phase = Phase::Advance;
                self.wake = self.paced(sim_now, wall_now);
                Wake::HoldTimedOut { frame, answered }
            }
        }
    }

    /// A joint state stamped `stamp`: true when it answers the step (the step is over).
    pub fn joint_state(&mut self, stamp: Time) -> bool {
        match self.phase {
            Phase::WaitArm { t } if stamp >= t => {
                self.arm_absent = false;
                true
            }
            _ => false,
        }
    }

    /// Perception's candidates of the frame stamped `frame`: the plan gets `plan_grace` more.
    pub fn candidates(&mut self, frame: Time, wall_now: Instant) {
        if let Phase::Hold { frame: held, answered: false } = self.phase {
            if held == frame {
                self.phase = Phase::Hold { frame, answered: true };
                self.wake = self.wake.min(wall_now + self.config.plan_grace);
            }
        }
    }

    /// The planner's status of the frame stamped `frame`: a hold for it ends.
    pub fn plan(&mut self, frame: Time, sim_now: Time, wall_now: Instant) {
        if matches!(self.phase, Phase::Hold { frame: held, .. } if held == frame) {
            self.phase = Phase::Advance;
            self.wake = self.paced(sim_now, wall_now);
        }
    }

    /// The step is over (the arm answered, or went silent): advance next, within the real-time
    /// factor. True when a frame is due now.
    pub fn step_done(&mut self, sim_now: Time, wall_now: Instant) -> bool {
        self.phase = Phase::Advance;
        self.wake = self.paced(sim_now, wall_now);
        if sim_now >= self.next_frame {
            self.next_frame = self.next_frame.plus(self.config.frame_period);
            true
        } else {
            false
        }
    }

    /// A frame stamped `frame` was shown; `observing` says whether it shows a scene to plan
    /// on (no attempt under way): with `hold_for_plan` time holds for its plan.
    pub fn rendered(&mut self, frame: Time, observing: bool, wall_now: Instant) {
        if self.config.hold_for_plan && observing {
            self.phase = Phase::Hold { frame, answered: false };
            self.wake = wall_now + self.config.hold_timeout;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(ms: u64) -> Time {
        Time::from_nanos(ms * 1_000_000)
    }
    fn config(hold_for_plan: bool, real_time_factor: f64) -> LockstepConfig {
        LockstepConfig {
            step: Duration::from_millis(10),
            frame_period: Duration::from_millis(100),
            arm_timeout: Duration::from_secs(2),
            hold_for_plan,
            hold_timeout: Duration::from_secs(30),
            plan_grace: Duration::from_secs(1),
            real_time_factor,
        }
    }

    #[test]
    fn time_advances_only_when_the_arm_answers_each_step() {
        let wall = Instant::now();
        let mut l = Lockstep::new(config(false, 0.0), ms(0), wall);
        assert_eq!(l.wake(ms(0), wall), Wake::Advance(ms(10)));
        assert_eq!(l.wake_at(), wall + Duration::from_secs(2), "waits for the arm");
        assert!(!l.joint_state(ms(5)), "a joint state of an earlier time does not answer the step");
        // However long the arm takes (a busy machine), the step waits for it.
        assert!(l.joint_state(ms(10)));
        assert!(l.step_done(ms(10), wall + Duration::from_millis(1500)), "the first frame is due at once");
        assert_eq!(l.wake(ms(10), wall), Wake::Advance(ms(20)));
        assert!(l.joint_state(ms(20)));
        assert!(!l.step_done(ms(20), wall), "the next frame is due at 100 ms");
        // A silent arm: warned once, then not waited for.
        l.wake(ms(20), wall);
        assert_eq!(l.wake(ms(30), wall + Duration::from_secs(2)), Wake::ArmSilent { first: true });
        l.step_done(ms(30), wall);
        l.wake(ms(30), wall);
        assert_eq!(l.wake_at(), wall, "no second wait");
        assert_eq!(l.wake(ms(40), wall), Wake::ArmSilent { first: false });
    }

    #[test]
    fn time_holds_for_the_plan_of_an_observed_frame() {
        let wall = Instant::now();
        let mut l = Lockstep::new(config(true, 0.0), ms(0), wall);
        l.wake(ms(0), wall);
        l.joint_state(ms(10));
        assert!(l.step_done(ms(10), wall));
        // An attempt under way: no hold.
        l.rendered(ms(10), false, wall);
        assert_eq!(l.phase(), Phase::Advance);
        for t in (20..=100).step_by(10) {
            l.wake(ms(t - 10), wall);
            l.joint_state(ms(t));
            let due = l.step_done(ms(t), wall);
            assert_eq!(due, t == 100, "at {t} ms");
        }
        l.rendered(ms(100), true, wall);
        assert_eq!(l.phase(), Phase::Hold { frame: ms(100), answered: false });
        assert_eq!(l.wake_at(), wall + Duration::from_secs(30));
        // Candidates of another frame change nothing; of this one, the plan gets a second.
        l.candidates(ms(90), wall);
        assert_eq!(l.wake_at(), wall + Duration::from_secs(30));
        l.candidates(ms(100), wall + Duration::from_millis(300));
        assert_eq!(l.wake_at(), wall + Duration::from_millis(1300));
        // The plan of another frame does not end the hold; its own does.
        l.plan(ms(90), ms(100), wall);
        assert!(matches!(l.phase(), Phase::Hold { .. }));
        l.plan(ms(100), ms(100), wall + Duration::from_millis(400));
        assert_eq!(l.phase(), Phase::Advance);
        // A hold that runs out says whether perception had answered.
        l.wake(ms(100), wall);
        l.joint_state(ms(110));
        l.step_done(ms(110), wall);
        l.rendered(ms(110), true, wall);
        assert_eq!(l.wake(ms(110), wall), Wake::HoldTimedOut { frame: ms(110), answered: false });
        assert_eq!(l.phase(), Phase::Advance);
    }

    #[test]
    fn the_real_time_factor_paces_the_steps() {
        let wall = Instant::now();
        let mut l = Lockstep::new(config(false, 2.0), ms(0), wall);
        l.wake(ms(0), wall);
        l.joint_state(ms(10));
        l.step_done(ms(10), wall);
        // 10 ms of simulated time at twice real time: 5 ms of wall time after the start.
        assert_eq!(l.wake_at(), wall + Duration::from_millis(5));
        let mut fast = Lockstep::new(config(false, 0.0), ms(0), wall);
        fast.wake(ms(0), wall);
        fast.joint_state(ms(10));
        fast.step_done(ms(10), wall + Duration::from_millis(3));
        assert_eq!(fast.wake_at(), wall + Duration::from_millis(3), "as fast as possible: at once");
    }
}
