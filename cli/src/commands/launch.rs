//! `ugrasp launch FILE`: start a graph from a launch file.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use ugrasp_bus::Shutdown;
use ugrasp_grasp_loop::{summary, CycleConfig, CycleReport};
use ugrasp_launch::{run_graph, run_graph_with_cycles, LaunchFile, NodeKind, SUPERVISOR_IDENTITY};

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
    /// Run this many grasp cycles (observe, plan, execute, outcome), print each outcome and the
    /// success rate, then stop the graph and exit.
    #[arg(long, value_name = "N")]
    pub attempts: Option<u32>,
    /// Longest one grasp cycle may take before it counts as failed (s, on the graph's clock).
    #[arg(long, default_value_t = 120.0, value_name = "S")]
    pub attempt_timeout: f64,
    /// Under simulated time: simulated seconds per wall second at most (0: as fast as the
    /// nodes allow); sets every sim-world node's `real_time_factor`.
    #[arg(long, value_name = "X")]
    pub real_time_factor: Option<f64>,
}

impl LaunchArgs {
    /// Runs the command; an error exit if the file is wrong or a node failed.
    pub async fn execute(self) -> anyhow::Result<()> {
        let file = LaunchFile::load(&self.file)?;
        let mut nodes = file.nodes_for_host(self.host.as_deref())?;
        if let Some(factor) = self.real_time_factor {
            anyhow::ensure!(
                factor >= 0.0 && factor.is_finite(),
                "--real-time-factor must be 0 or positive, got {factor}"
            );
            for n in nodes.iter_mut().filter(|n| n.kind == NodeKind::SimWorld) {
                n.params.insert("real_time_factor".into(), toml::Value::Float(factor));
            }
        }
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
                let cmd = ugrasp_launch::node_command(spec, &file.namespace)?;
                let std = cmd.as_std();
                let args: Vec<String> = std.get_args().map(|a| a.to_string_lossy().into_owned()).collect();
                println!("  {}: ugrasp {}", spec.name, args.join(" "));
            }
            return Ok(());
        }
        // A node without its certificate would only fail and restart: say so before starting any.
        for spec in &nodes {
            if let Some(keystore) = &spec.zenoh.keystore {
                ugrasp_bus::Keystore::new(keystore)
                    .check(&spec.name)
                    .with_context(|| format!("{}: node '{}'", self.file.display(), spec.name))?;
                if self.attempts.is_some() {
                    ugrasp_bus::Keystore::new(keystore)
                        .check(SUPERVISOR_IDENTITY)
                        .with_context(|| format!("{}: the grasp loop", self.file.display()))?;
                }
            }
        }
        let shutdown = Shutdown::on_signals()?;
        let outcomes = match self.attempts {
            None => run_graph(nodes, file.namespace.clone(), shutdown).await,
            Some(attempts) => {
                let config = CycleConfig {
                    attempts,
                    timeout: Duration::from_secs_f64(self.attempt_timeout),
                    max_failed_plans: 20,
                    observation: ugrasp_robot::OBSERVATION,
                };
                let mut print = |r: &CycleReport| println!("[attempts] {}", r.line(attempts));
                let (outcomes, cycles) = run_graph_with_cycles(
                    nodes,
                    &file.namespace,
                    &config,
                    &shutdown,
                    Duration::from_secs(60),
                    &mut print,
                )
                .await?;
                let cycles = cycles.unwrap_or_default();
                println!("[attempts] done:");
                for line in summary(&cycles) {
                    println!("[attempts] {line}");
                }
                if cycles.len() < attempts as usize {
                    println!("[attempts] stopped after {} of {attempts} cycles", cycles.len());
                }
                outcomes
            }
        };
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
