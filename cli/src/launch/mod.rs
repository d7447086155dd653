//! `ugrasp launch`: launch files and the process supervisor that runs them.

pub mod attempts;
mod file;
mod runner;
pub mod trials;

pub use attempts::{run_cycles, summary, CycleConfig, CycleReport};
pub use file::{LaunchError, LaunchFile, NodeSpec, Restart, ZenohSettings};
pub use runner::{node_command, run_graph, NodeOutcome, STOP_TIMEOUT};
