//! Launching a graph: launch files (`LaunchFile`, parsed with every error's line and field), the
//! process supervisor that runs one process per node with restarts and ordered shutdown
//! (`run_graph`), and the grasp loop driven on a launched graph (`run_graph_with_cycles`).
//!
//! Each node runs as `ugrasp node KIND` (the current executable), so a library that launches
//! graphs is used from the `ugrasp` binary or from a test that points at it.
//!
//! ```no_run
//! # async fn f() -> anyhow::Result<()> {
//! let file = ugrasp_launch::LaunchFile::load(std::path::Path::new("launch/sim.toml"))?;
//! let shutdown = ugrasp_bus::Shutdown::on_signals()?;
//! let outcomes = ugrasp_launch::run_graph(file.nodes, file.namespace, shutdown).await;
//! # Ok(()) }
//! ```

mod cycles;
mod file;
mod kinds;
mod runner;

pub use cycles::{run_graph_with_cycles, wait_for_nodes, SUPERVISOR_IDENTITY};
pub use file::{LaunchError, LaunchFile, NodeSpec, Restart, ZenohSettings};
pub use kinds::NodeKind;
pub use runner::{free_port, node_command, run_graph, run_graph_logging_to, Log, NodeOutcome, STOP_TIMEOUT};
