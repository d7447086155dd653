//! `ugrasp view`: the running graph live in Foxglove.

use clap::Args;
use ugrasp_bus::{open_session, BusArgs, Role, Shutdown};
use ugrasp_view::{serve, ViewOptions};

/// Serve the running graph to Foxglove (or Lichtblick) over its WebSocket protocol.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Host to listen on: `127.0.0.1` for this machine, `0.0.0.0` for the lab's network.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Port to listen on (Foxglove's default; 0 picks a free one).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Samples held for the viewer; beyond it they are dropped (the graph never waits).
    #[arg(long, default_value_t = 256)]
    pub queue: usize,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl ViewArgs {
    /// Serves until Ctrl-C, then says what it passed on and dropped.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        let shutdown = Shutdown::on_signals()?;
        let options = ViewOptions { host: self.host.clone(), port: self.port, queue: self.queue };
        let host = self.host.clone();
        let mut ready = |port: u16| {
            println!(
                "[view] serving namespace '{ns}' on ws://{host}:{port}: in Foxglove, Open connection → Foxglove WebSocket \
                 → ws://{host}:{port}; the layout is config/foxglove/ugrasp.json (Ctrl-C to stop)"
            );
        };
        let stats = ugrasp_bus::NodeStats::default();
        let report = serve(&session, &ns, &options, &shutdown, &stats, &mut ready).await;
        let _ = session.close().await;
        let report = report?;
        println!(
            "[view] done: {} messages passed on, {} dropped (the viewer fell behind), {} channels",
            report.forwarded, report.dropped, report.channels
        );
        Ok(())
    }
}
