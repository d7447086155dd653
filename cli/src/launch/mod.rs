//! `ugrasp launch`: launch files and the process supervisor that runs them.

mod file;
mod runner;
pub mod trials;

pub use file::{LaunchError, LaunchFile, NodeSpec, Restart, ZenohSettings};
pub use runner::{node_command, run_graph, NodeOutcome, STOP_TIMEOUT};
