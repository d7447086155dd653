//! `ugrasp launch`: launch files and the process supervisor that runs them.

mod cycles;
mod file;
mod runner;
pub mod trials;

pub use cycles::{run_graph_with_cycles, wait_for_nodes};
pub use file::{LaunchError, LaunchFile, NodeSpec, Restart, ZenohSettings};
pub use runner::{node_command, run_graph, NodeOutcome, STOP_TIMEOUT};
