//! The grasp loop: N cycles over a running graph, each outcome reported with the time spent in
//! each stage.
//!
//! A cycle: move to the observation pose (when the arm is elsewhere), observe (the first frame
//! planned on), perceive (the frame's trip through perception), plan, execute, and the world's
//! outcome. The nodes run the cycle themselves; the loop watches their topics, moves the arm to
//! the observation pose when an attempt left it elsewhere, and resets the world when an attempt
//! could not finish. [`Cycle`] is the pure state machine (events and the time in, actions out);
//! [`run_cycles`] wires it to the bus.

mod cycle;
mod driver;
mod report;

pub use cycle::{Action, Cycle, CycleConfig, Event};
pub use driver::run_cycles;
pub use report::{seconds, summary, CycleReport, STAGES};
