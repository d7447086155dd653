//! Benchmarks: the speed of each part of the system (perception, training, the simulated world,
//! the generator, inverse kinematics, normals, the whole graph under load, a live viewer's cost), each printed for
//! people or as JSON (`--json`) with the machine it ran on, for `docs/benchmarks.md`. Each is a
//! clap `Args` struct that `ugrasp bench` parses and runs:
//!
//! ```no_run
//! # async fn f() -> anyhow::Result<()> {
//! use clap::Parser;
//! #[derive(Parser)]
//! struct Cli { #[command(flatten)] bench: ugrasp_bench::BenchArgs }
//! let cli = Cli::parse_from(["bench", "world", "--n", "3", "--json"]);
//! cli.bench.execute(&mut |_, _| {}).await?;
//! # Ok(()) }
//! ```

mod ik;
mod load;
mod normals;
mod perception;
mod synth;
mod train;
mod view;
mod world;

use std::time::Duration;

use clap::{Args, Subcommand};
use serde::Serialize;

pub use ik::IkBench;
pub use load::LoadBench;
pub use normals::NormalsBench;
pub use perception::{sgemm_peak_gflops, PerceptionBench};
pub use synth::SynthBench;
pub use train::TrainBench;
pub use view::ViewBench;
pub use world::WorldBench;

/// Measure the speed of a part of the system.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure.
    #[command(subcommand)]
    pub what: BenchCommand,
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Surface-normal queries on a 640×480 depth frame: the fit alone, and a query over Zenoh.
    Normals(NormalsBench),
    /// Inverse kinematics of the Jaco: random reachable poses, random seeds.
    Ik(IkBench),
    /// Perception per frame at 336×336: pre-processing, network, post-processing; and the
    /// machine's floor (the network's FLOPs over the measured matrix-multiply peak).
    Perception(PerceptionBench),
    /// The simulated world: rendering a 640×480 RGB-D frame (ray casting and the SR300 model)
    /// on 1 and on every core, and judging a grasp.
    World(WorldBench),
    /// The synthetic data generator: samples per second on every core (render, SR300 model,
    /// labels, judged grasps, PNG files), and each stage's share.
    Synth(SynthBench),
    /// The whole graph for minutes at a high camera rate, alone then with a slow subscriber:
    /// camera rate, perception's frame age and latency, every node's memory over time.
    Load(LoadBench),
    /// The graph alone, with `ugrasp view` and a Foxglove client reading every channel, and with
    /// that client stalled, in rounds: the viewer's CPU beside the graph's, camera rate, frame age.
    View(ViewBench),
    /// Training at batch 4: seconds per sample of a full step (forward, backward, Adam) and of
    /// the forward alone, their ratio, and the peak memory.
    Train(TrainBench),
}

impl BenchArgs {
    /// Runs the benchmark; a long one (`load`, `view`) tells `progress` its samples done and in all.
    pub async fn execute(self, progress: &mut dyn FnMut(usize, usize)) -> anyhow::Result<()> {
        match self.what {
            BenchCommand::Normals(b) => b.execute().await,
            BenchCommand::Ik(b) => b.execute(),
            BenchCommand::Perception(b) => b.execute(),
            BenchCommand::World(b) => b.execute(),
            BenchCommand::Synth(b) => b.execute(),
            BenchCommand::Train(b) => b.execute(),
            BenchCommand::Load(b) => b.execute(progress).await,
            BenchCommand::View(b) => b.execute(progress).await,
        }
    }
}

/// Prints a benchmark's report as JSON (`--json`) or, for people, with `text`.
pub(crate) fn print_report<R: Serialize>(report: &R, json: bool, text: fn(&R)) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
    } else {
        text(report);
    }
    Ok(())
}

/// Latency statistics of a set of timings.
#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    /// Samples.
    pub n: usize,
    /// Mean (µs).
    pub mean_us: f64,
    /// Median (µs).
    pub p50_us: f64,
    /// 90th percentile (µs).
    pub p90_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// Largest (µs).
    pub max_us: f64,
}

impl Latency {
    /// Statistics of `samples` (nearest-rank percentiles).
    pub fn of(samples: &[Duration]) -> Self {
        let mut us: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e6).collect();
        us.sort_by(f64::total_cmp);
        let pick = |q: f64| if us.is_empty() { 0.0 } else { us[((q * (us.len() - 1) as f64).round()) as usize] };
        Self {
            n: us.len(),
            mean_us: us.iter().sum::<f64>() / us.len().max(1) as f64,
            p50_us: pick(0.5),
            p90_us: pick(0.9),
            p99_us: pick(0.99),
            max_us: us.last().copied().unwrap_or(0.0),
        }
    }

    fn line(&self, what: &str) -> String {
        format!(
            "{what:<28} median {:>9.1} µs   p90 {:>9.1} µs   p99 {:>9.1} µs   mean {:>9.1} µs   (n = {})",
            self.p50_us, self.p90_us, self.p99_us, self.mean_us, self.n
        )
    }
}

/// What machine a figure was measured on.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPU model.
    pub cpu: String,
    /// Logical cores available.
    pub cores: usize,
}

impl Machine {
    /// This machine.
    pub fn here() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
            })
            .unwrap_or_else(|| "unknown".into());
        Self { cpu, cores: std::thread::available_parallelism().map_or(1, |n| n.get()) }
    }

    /// For people: `N-core CPU MODEL`.
    pub fn describe(&self) -> String {
        format!("{}-core {}", self.cores, self.cpu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_percentiles_by_nearest_rank() {
        let samples: Vec<Duration> = (1..=100).map(Duration::from_micros).collect();
        let l = Latency::of(&samples);
        assert_eq!((l.n, l.p50_us.round(), l.p99_us.round(), l.max_us.round()), (100, 51.0, 99.0, 100.0));
        assert!((l.mean_us - 50.5).abs() < 1e-6);
    }
}
