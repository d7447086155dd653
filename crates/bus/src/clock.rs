//! Time as every node reads it, as ROS 2 does with `use_sim_time`: the wall clock by default,
//! or simulated time, published on [`CLOCK`](crate::CLOCK) by the simulated world, when the
//! launch file says `sim_time = true`.
//!
//! Under simulated time, time moves only when the simulator says so: a busy machine or a slow
//! node makes simulated time run slower, never makes a deadline pass unseen. Stamps, timeouts
//! and control steps all read the one [`Clock`] of their node.

use std::time::Duration;

use tokio::sync::watch;
use ugrasp_msgs::Time;

/// A node's clock: the wall clock, or simulated time.
#[derive(Debug, Clone)]
pub struct Clock {
    sim: Option<watch::Receiver<Time>>,
}

/// The writing end of a simulated clock: the simulator (or a test) sets the time.
#[derive(Debug)]
pub struct ClockSetter {
    tx: watch::Sender<Time>,
}

impl ClockSetter {
    /// Sets simulated time (a step back is allowed: a restarted simulator starts again).
    pub fn set(&self, t: Time) {
        self.tx.send_replace(t);
    }

    /// Simulated time now.
    pub fn now(&self) -> Time {
        *self.tx.borrow()
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::wall()
    }
}

impl Clock {
    /// The wall clock.
    pub fn wall() -> Self {
        Self { sim: None }
    }

    /// A simulated clock at `start`, and the setter that moves it.
    pub fn simulated(start: Time) -> (Self, ClockSetter) {
        let (tx, rx) = watch::channel(start);
        (Self { sim: Some(rx) }, ClockSetter { tx })
    }

    /// True under simulated time.
    pub fn is_simulated(&self) -> bool {
        self.sim.is_some()
    }

    /// The time now.
    pub fn now(&self) -> Time {
        match &self.sim {
            Some(rx) => *rx.borrow(),
            None => Time::now(),
        }
    }

    /// `now` plus `d`.
    pub fn after(&self, d: Duration) -> Time {
        self.now().plus(d)
    }

    /// Waits until the time is `t` or later. Under simulated time with its simulator gone this
    /// waits for ever (as time does not move): race it against shutdown.
    pub async fn sleep_until(&self, t: Time) {
        match &self.sim {
            None => {
                let ahead = t.as_nanos().saturating_sub(Time::now().as_nanos());
                if ahead > 0 {
                    tokio::time::sleep(Duration::from_nanos(ahead)).await;
                }
            }
            Some(rx) => {
                let mut rx = rx.clone();
                // An error means the setter is gone: time stands still.
                if rx.wait_for(|now| *now >= t).await.is_err() {
                    std::future::pending::<()>().await;
                }
            }
        }
    }

    /// Waits `d` of this clock's time.
    pub async fn sleep(&self, d: Duration) {
        self.sleep_until(self.after(d)).await;
    }

    /// Waits for the next change of simulated time and returns it (at once on the wall clock:
    /// there every call is a change).
    pub async fn changed(&mut self) -> Time {
        match &mut self.sim {
            None => Time::now(),
            Some(rx) => {
                if rx.changed().await.is_err() {
                    std::future::pending::<()>().await;
                }
                *rx.borrow_and_update()
            }
        }
    }

    /// Ticks every `period` of this clock's time; missed ticks are skipped, not bunched.
    pub fn interval(&self, period: Duration) -> Interval {
        let wall = self.sim.is_none().then(|| {
            let mut i = tokio::time::interval(period);
            i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            i
        });
        Interval { clock: self.clone(), period, next: None, wall }
    }
}

/// Periodic ticks on a [`Clock`].
#[derive(Debug)]
pub struct Interval {
    clock: Clock,
    period: Duration,
    next: Option<Time>,
    wall: Option<tokio::time::Interval>,
}

impl Interval {
    /// Waits for the next tick and returns the clock's time then. The first tick is at once.
    pub async fn tick(&mut self) -> Time {
        if let Some(w) = &mut self.wall {
            w.tick().await;
            return Time::now();
        }
        if let Some(next) = self.next {
            self.clock.sleep_until(next).await;
        }
        let now = self.clock.now();
        // The next tick is a whole number of periods after this one, past now.
        let mut next = self.next.unwrap_or(now).plus(self.period);
        while next <= now {
            next = next.plus(self.period);
        }
        self.next = Some(next);
        now
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn simulated_time_moves_only_when_set() {
        let (clock, setter) = Clock::simulated(Time::from_nanos(1_000));
        assert!(clock.is_simulated());
        assert_eq!(clock.now(), Time::from_nanos(1_000));
        let waiter = {
            let clock = clock.clone();
            tokio::spawn(async move {
                clock.sleep(Duration::from_millis(10)).await;
                clock.now()
            })
        };
        // Wall time passing does nothing.
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert!(!waiter.is_finished());
        setter.set(Time::from_nanos(5_000_000));
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!waiter.is_finished(), "woke before its time");
        setter.set(Time::from_nanos(10_001_000));
        let woke = tokio::time::timeout(Duration::from_secs(5), waiter).await.unwrap().unwrap();
        assert_eq!(woke, Time::from_nanos(10_001_000));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_simulated_interval_skips_missed_ticks() {
        let (clock, setter) = Clock::simulated(Time::from_nanos(0));
        let mut tick = clock.interval(Duration::from_millis(10));
        assert_eq!(tick.tick().await, Time::from_nanos(0));
        // Time jumps 35 ms: one tick now, the next at 40 ms, not three bunched.
        setter.set(Time::from_nanos(35_000_000));
        assert_eq!(tick.tick().await, Time::from_nanos(35_000_000));
        let next = {
            let clock = clock.clone();
            tokio::spawn(async move { (tick.tick().await, clock.now()) })
        };
        setter.set(Time::from_nanos(39_000_000));
        tokio::time::sleep(Duration::from_millis(20)).await;
        assert!(!next.is_finished(), "ticked before 40 ms");
        setter.set(Time::from_nanos(40_000_000));
        let (t, _) = tokio::time::timeout(Duration::from_secs(5), next).await.unwrap().unwrap();
        assert_eq!(t, Time::from_nanos(40_000_000));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_wall_clock_is_the_system_time() {
        let clock = Clock::wall();
        let before = Time::now();
        clock.sleep(Duration::from_millis(20)).await;
        assert!(before.seconds_until(clock.now()) >= 0.019);
    }
}
