//! `ugrasp launch`: launch files and the process supervisor that runs them.

mod cycles;
mod file;
mod runner;
pub mod trials;

pub use cycles::{run_graph_with_cycles, wait_for_nodes, SUPERVISOR_IDENTITY};
pub use file::{LaunchError, LaunchFile, NodeSpec, Restart, ZenohSettings};
pub use runner::{node_command, run_graph, run_graph_logging_to, Log, NodeOutcome, STOP_TIMEOUT};
