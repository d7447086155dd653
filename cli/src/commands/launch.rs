//! `ugrasp launch FILE`: start a graph from a launch file.

use std::path::PathBuf;

use clap::Args;
use ugrasp_bus::Shutdown;

use std::time::Duration;

use ugrasp_grasp_loop::{run_cycles, summary, CycleConfig, CycleReport};

use crate::launch::{run_graph, LaunchFile, NodeOutcome, NodeSpec};
use crate::node_kinds::NodeKind;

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
                let cmd = crate::launch::node_command(spec, &file.namespace)?;
                let std = cmd.as_std();
                let args: Vec<String> = std.get_args().map(|a| a.to_string_lossy().into_owned()).collect();
                println!("  {}: ugrasp {}", spec.name, args.join(" "));
            }
            return Ok(());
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
                let (outcomes, cycles) = run_with_cycles(nodes, &file.namespace, &config, shutdown).await?;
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

/// Runs the graph and, on a session of its own, the grasp cycles; stops the graph when the
/// cycles are done, on Ctrl-C, or when the graph ends first.
async fn run_with_cycles(
    nodes: Vec<NodeSpec>,
    namespace: &ugrasp_bus::Namespace,
    config: &CycleConfig,
    shutdown: Shutdown,
) -> anyhow::Result<(Vec<NodeOutcome>, Vec<CycleReport>)> {
    // Join the graph the way its nodes do.
    let client = nodes
        .iter()
        .find(|n| n.kind != NodeKind::Router)
        .ok_or_else(|| anyhow::anyhow!("--attempts needs nodes besides the router"))?;
    let names: Vec<String> = nodes.iter().filter(|n| n.kind != NodeKind::Router).map(|n| n.name.clone()).collect();
    let nodes_sim_time = nodes.iter().any(|n| n.sim_time);
    let args = ugrasp_bus::BusArgs {
        namespace: namespace.as_str().to_owned(),
        config: client.zenoh.config.clone(),
        mode: None,
        connect: client.zenoh.connect.clone(),
        listen: Vec::new(),
        no_multicast_scouting: false,
        cfg: Vec::new(),
    };
    let (graph_trigger, graph_stop) = Shutdown::manual();
    let mut graph = tokio::spawn(run_graph(nodes, namespace.clone(), graph_stop));
    let session = ugrasp_bus::open_session(&args, ugrasp_bus::Role::Node).await?;
    let bus = ugrasp_bus::Bus::new(session, namespace.clone());
    // The cycles read the graph's clock: simulated time when its nodes do.
    let clock = if nodes_sim_time {
        let (clock, setter) = ugrasp_bus::Clock::simulated(ugrasp_msgs::Time::default());
        ugrasp_bus::follow_clock(&bus, std::sync::Arc::new(setter)).await?;
        clock
    } else {
        ugrasp_bus::Clock::wall()
    };
    let cycles = async {
        wait_for_nodes(&bus, &names, Duration::from_secs(60)).await?;
        println!("[attempts] all {} nodes up; running {} grasp cycles", names.len(), config.attempts);
        run_cycles(&bus, &clock, config, &shutdown, &mut |r| println!("[attempts] {}", r.line(config.attempts))).await
    };
    let (reports, outcomes) = tokio::select! {
        reports = cycles => {
            graph_trigger.fire();
            (reports, graph.await?)
        }
        outcomes = &mut graph => (Ok(Vec::new()), outcomes?),
    };
    let _ = bus.session().close().await;
    Ok((outcomes, reports?))
}

/// Waits until every named node's liveliness token is up.
pub(crate) async fn wait_for_nodes(bus: &ugrasp_bus::Bus, names: &[String], timeout: Duration) -> anyhow::Result<()> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let up =
            crate::commands::introspect::live_nodes(bus.session(), bus.namespace(), Duration::from_millis(500)).await?;
        let missing: Vec<&str> = names.iter().filter(|n| !up.contains(n)).map(String::as_str).collect();
        if missing.is_empty() {
            return Ok(());
        }
        anyhow::ensure!(
            std::time::Instant::now() < deadline,
            "nodes not up within {timeout:?}: {}",
            missing.join(", ")
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}
