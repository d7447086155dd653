//! `ugrasp launch FILE`: start a graph from a launch file.

use std::path::PathBuf;

use clap::Args;
use ugrasp_bus::Shutdown;

use crate::launch::{run_graph, LaunchFile};

/// Start the nodes of a launch file, each in its own process; Ctrl-C stops them in reverse order.
#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The launch file, e.g. launch/sim.toml.
    pub file: PathBuf,
    /// Start only the nodes with this host label (for graphs spread over machines).
    #[arg(long)]
    pub host: Option<String>,
    /// Check the file and print what would run, without starting anything.
    #[arg(long)]
    pub dry_run: bool,
}

impl LaunchArgs {
    /// Runs the command; an error exit if the file is wrong or a node failed.
    pub async fn execute(self) -> anyhow::Result<()> {
        let file = LaunchFile::load(&self.file)?;
        let nodes = file.nodes_for_host(self.host.as_deref())?;
        let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
        println!(
            "[launch] {}: {} node(s) in namespace '{}'{}: {}",
            self.file.display(),
            nodes.len(),
            file.namespace,
            self.host.as_ref().map(|h| format!(" on host '{h}'")).unwrap_or_default(),
            names.join(", ")
        );
        if self.dry_run {
            for spec in &nodes {
                let cmd = crate::launch::node_command(spec, &file.namespace)?;
                let std = cmd.as_std();
                let args: Vec<String> = std.get_args().map(|a| a.to_string_lossy().into_owned()).collect();
                println!("  {}: ugrasp {}", spec.name, args.join(" "));
            }
            return Ok(());
        }
        let shutdown = Shutdown::on_signals()?;
        let outcomes = run_graph(nodes, file.namespace.clone(), shutdown).await;
        let failed: Vec<_> = outcomes.iter().filter(|o| o.failed).collect();
        println!("[launch] summary:");
        for o in &outcomes {
            println!(
                "  {:<16} {:<6} restarts {:<2} {}",
                o.name,
                if o.failed { "FAILED" } else { "ok" },
                o.restarts,
                o.exit
            );
        }
        if !failed.is_empty() {
            let names: Vec<&str> = failed.iter().map(|o| o.name.as_str()).collect();
            anyhow::bail!("{} node(s) failed: {}", failed.len(), names.join(", "));
        }
        Ok(())
    }
}
