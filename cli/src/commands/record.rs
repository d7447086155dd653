//! `ugrasp record`, `ugrasp replay` and `ugrasp info`: MCAP sessions as rosbag2 users expect,
//! and offline replay through a node's processing (`replay --offline --through NODE`).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use ugrasp_bus::{
    open_session, record, replay, BusArgs, RecordOptions, RecordProgress, Recording, ReplayOptions, Role, Shutdown,
};
use ugrasp_eval::offline::{replay_offline, OfflineNode};

use crate::commands::introspect::resolve_key;

/// A size such as `500MB`, `2GiB` or `1048576` (bytes).
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let value: f64 = number.parse().map_err(|_| format!("`{text}` is not a size like 500MB or 2GiB"))?;
    let scale = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "k" | "kb" => 1e3,
        "kib" => 1024.0,
        "m" | "mb" => 1e6,
        "mib" => 1024.0 * 1024.0,
        "g" | "gb" => 1e9,
        "gib" => 1024.0 * 1024.0 * 1024.0,
        other => return Err(format!("unknown size unit `{other}` in `{text}` (B, KB, MB, GB, KiB, MiB, GiB)")),
    };
    Ok((value * scale) as u64)
}

/// Record topics to an MCAP file until Ctrl-C (or `--duration`).
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The output file, e.g. session.mcap.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Keys to record, under the namespace (`camera/**`) or absolute (`/other/ns/**`); default:
    /// everything in the namespace.
    pub keys: Vec<String>,
    /// Start a new file when this one holds this much, e.g. 500MB (files NAME_0.mcap, NAME_1.mcap…).
    #[arg(long, value_parser = parse_size)]
    pub split_size: Option<u64>,
    /// Start a new file after this many seconds.
    #[arg(long)]
    pub split_duration: Option<f64>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Messages held between the network and the disk; beyond it messages are dropped and
    /// counted, so publishers are never slowed down.
    #[arg(long, default_value_t = 2048)]
    pub queue: usize,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl RecordArgs {
    /// Runs the command: records until Ctrl-C, `--duration` or a write error, with a live line.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let keys: Vec<String> =
            if self.keys.is_empty() { ns.all() } else { self.keys.iter().map(|k| resolve_key(&ns, k)).collect() };
        let mut options = RecordOptions::new(&self.output, ns.as_str());
        options.layout = ns.layout();
        options.split_size = self.split_size;
        options.split_duration = self.split_duration.map(Duration::from_secs_f64);
        let shutdown = Shutdown::on_signals()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        eprintln!("[record] recording {} to {} (Ctrl-C to stop)", keys.join(", "), self.output.display());
        let tty = std::io::stderr().is_terminal();
        let mut last = (0u64, 0u64);
        let mut show = |p: &RecordProgress| {
            let line = format!(
                "[record] {} messages, {:.1} MB, {} msg/s, {:.1} MB/s, {} dropped, {:.0} s",
                p.messages,
                p.bytes as f64 / 1e6,
                p.messages - last.0,
                (p.bytes - last.1) as f64 / 1e6,
                p.dropped,
                p.elapsed.as_secs_f64()
            );
            last = (p.messages, p.bytes);
            // A live line on a terminal; a line every ten seconds in a log.
            if tty {
                eprint!("\r{line}   ");
            } else if p.elapsed.as_secs().is_multiple_of(10) {
                eprintln!("{line}");
            }
        };
        let duration = self.duration.map(Duration::from_secs_f64);
        let recorded = record(&session, &keys, options, self.queue, duration, &shutdown, &mut show).await;
        if tty {
            eprintln!();
        }
        let _ = session.close().await;
        let s = recorded?;
        if !s.unknown_types.is_empty() {
            eprintln!("[record] no schema for {}: recorded with an empty schema", s.unknown_types.join(", "));
        }
        let names: Vec<String> = s.files.iter().map(|f| f.display().to_string()).collect();
        eprintln!(
            "[record] done: {} messages ({:.1} MB) of {} received in {:.1} s, {} dropped (queue full), in {}",
            s.messages,
            s.bytes as f64 / 1e6,
            s.received,
            s.elapsed.as_secs_f64(),
            s.dropped,
            names.join(", ")
        );
        if s.dropped > 0 {
            eprintln!(
                "[record] {} messages were dropped: the disk fell behind; raise --queue or record fewer keys",
                s.dropped
            );
        }
        Ok(())
    }
}

/// Publish a recording's messages on their keys with their original timing, or feed them
/// through a node's processing offline (`--offline --through perception|planner`).
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording.
    pub file: PathBuf,
    /// Replay only keys matching these key expressions (paths under the recorded namespace,
    /// e.g. `camera/**`).
    pub keys: Vec<String>,
    /// Speed factor: 2 plays twice as fast.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start over at the end, until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Skip this many seconds from the start.
    #[arg(long, default_value_t = 0.0)]
    pub start: f64,
    /// Play at most this many seconds (of recording time).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Wait this many seconds before playing, instead of waiting for subscribers.
    #[arg(long)]
    pub delay: Option<f64>,
    /// Wait up to this many seconds for a subscriber of the first key before playing.
    #[arg(long, default_value_t = 5.0)]
    pub wait_for_subscribers: f64,
    /// Feed the recorded inputs through a node's processing in this process, with no network
    /// and no waiting, and compare its outputs with the recorded ones.
    #[arg(long)]
    pub offline: bool,
    /// The node for `--offline`: perception or planner.
    #[arg(long, value_enum, requires = "offline")]
    pub through: Option<OfflineNode>,
    /// A parameter of that node, as `ugrasp node` takes it (repeatable).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// Print the offline report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Network flags; `--namespace` remaps the recording into another namespace.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl ReplayArgs {
    /// Runs the command.
    pub async fn execute(self) -> anyhow::Result<()> {
        let recording = Recording::open(&self.file)?;
        if self.offline {
            let node = self.through.ok_or_else(|| anyhow::anyhow!("--offline needs --through perception|planner"))?;
            let report = replay_offline(&recording, node, &self.params)?;
            if self.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                for line in report.lines() {
                    println!("{line}");
                }
            }
            anyhow::ensure!(
                report.differences.is_empty(),
                "{} outputs differ from the recording",
                report.differing_outputs
            );
            return Ok(());
        }
        let options = ReplayOptions {
            rate: self.rate,
            keys: self.keys.clone(),
            repeat: self.repeat,
            start_s: self.start,
            duration_s: self.duration,
            delay_s: self.delay,
            wait_for_subscribers_s: self.wait_for_subscribers,
        };
        let ns = self.bus.namespace()?;
        let shutdown = Shutdown::on_signals()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        let played = replay(&session, &ns, &recording, &options, &shutdown).await;
        let _ = session.close().await;
        let played = played?;
        eprintln!("[replay] published {} messages on {} keys", played.played, played.keys);
        Ok(())
    }
}

/// Print what a recording holds: channels, types, counts, rates, duration.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The recording.
    pub file: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

impl InfoArgs {
    /// Runs the command.
    pub fn execute(self) -> anyhow::Result<()> {
        let info = Recording::open(&self.file)?.info()?;
        if self.json {
            let channels: Vec<serde_json::Value> = info
                .channels
                .iter()
                .map(|c| {
                    serde_json::json!({ "topic": c.topic, "type": c.type_name, "count": c.count, "bytes": c.bytes, "rate_hz": c.rate_hz() })
                })
                .collect();
            let report = serde_json::json!({
                "file": info.path.display().to_string(),
                "size": info.size,
                "messages": info.messages,
                "duration_s": info.duration_s(),
                "start_ns": info.start,
                "end_ns": info.end,
                "chunks": info.chunks,
                "compression": info.compression,
                "summary_messages": info.summary_messages,
                "damage": info.damage,
                "channels": channels,
            });
            println!("{}", serde_json::to_string_pretty(&report)?);
            return Ok(());
        }
        println!("file:        {} ({:.1} MB)", info.path.display(), info.size as f64 / 1e6);
        println!("duration:    {:.3} s", info.duration_s());
        if let (Some(start), Some(end)) = (info.start, info.end) {
            println!("start, end:  {:.3}, {:.3} (s since the epoch)", start as f64 / 1e9, end as f64 / 1e9);
        }
        println!("messages:    {}", info.messages);
        match (info.chunks, &info.compression) {
            (Some(n), Some(c)) => println!("chunks:      {n} ({c})"),
            _ => println!("chunks:      no summary (the file was not finished)"),
        }
        println!("channels:    {}", info.channels.len());
        let width = info.channels.iter().map(|c| c.topic.len()).max().unwrap_or(5);
        for c in &info.channels {
            println!(
                "  {:<width$}  {:<36} {:>7} msgs  {:>8.2} Hz  {:>9.1} MB",
                c.topic,
                c.type_name,
                c.count,
                c.rate_hz(),
                c.bytes as f64 / 1e6
            );
        }
        if let Some(damage) = &info.damage {
            eprintln!("warning: {damage}");
        }
        Ok(())
    }
}
