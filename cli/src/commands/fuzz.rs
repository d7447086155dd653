//! `ugrasp fuzz`: malformed and hostile payloads on every key and service of a running graph,
//! then every node's health and counts.

use std::time::Duration;

use clap::Args;
use ugrasp_bus::{open_session, Bus, BusArgs, Role, Shutdown};
use ugrasp_fuzz::{fuzz_graph, FuzzOptions};

/// Send bad input to a running graph and check that every node survives it.
#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Mutated payloads per key (random, truncated, wrong encapsulation, huge lengths, NaN,
    /// flipped bits); the hostile well-formed messages come on top.
    #[arg(long, default_value_t = 100)]
    pub count: usize,
    /// Stop sending after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Seed of the payloads.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl FuzzArgs {
    /// Runs the command; fails when a node was lost.
    pub async fn execute(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.seconds > 0.0 && self.seconds.is_finite(),
            "--seconds must be positive, got {}",
            self.seconds
        );
        let ns = self.bus.namespace()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        let bus = Bus::new(session, ns);
        let shutdown = Shutdown::on_signals()?;
        let options = FuzzOptions {
            per_key: self.count,
            seed: self.seed,
            time_limit: Duration::from_secs_f64(self.seconds),
            ..FuzzOptions::default()
        };
        let report = fuzz_graph(&bus, &options, &shutdown).await;
        let _ = bus.session().close().await;
        let report = report?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            for line in report.lines() {
                println!("{line}");
            }
        }
        let lost: Vec<&str> =
            report.nodes.iter().filter(|n| !(n.alive && n.answers)).map(|n| n.name.as_str()).collect();
        anyhow::ensure!(lost.is_empty(), "{} node(s) lost under fuzzing: {}", lost.len(), lost.join(", "));
        Ok(())
    }
}
