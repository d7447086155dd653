//! `ugrasp bench synth`: the synthetic data generator.

use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::Machine;

/// Speed of `ugrasp synth`.
#[derive(Debug, Args)]
pub struct SynthBench {
    /// Samples to make.
    #[arg(long, default_value_t = 60)]
    pub n: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Threads (0: every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// The randomized world measured beside the fixed one (default: the ranges of
    /// `config/world/randomized.toml`, built in).
    #[arg(long)]
    pub world: Option<std::path::PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct SynthBenchReport {
    bench: &'static str,
    machine: Machine,
    /// The fixed world (the live world's look).
    fixed: WorldFigures,
    /// The randomized world, in the same run.
    randomized: WorldFigures,
    /// Its samples per second over the fixed world's.
    randomized_over_fixed: f64,
}

/// One world's figures.
#[derive(Debug, Serialize)]
struct WorldFigures {
    samples: usize,
    threads: usize,
    seconds: f64,
    samples_per_s: f64,
    /// Thread-seconds per sample spent rendering (ray casting + SR300 model), labelling, judging;
    /// the rest of a sample's time is writing its files.
    render_ms: f64,
    label_ms: f64,
    judge_ms: f64,
    write_ms: f64,
}

impl SynthBench {
    /// Runs the benchmark: a dataset into a temporary folder, then removed.
    pub fn execute(self) -> anyhow::Result<()> {
        anyhow::ensure!(self.n >= 1, "--n must be at least 1");
        let threads =
            if self.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { self.threads };
        let world = match &self.world {
            Some(file) => ugrasp_sim::WorldRanges::from_file(file)?,
            None => ugrasp_sim::WorldRanges::default(),
        };
        let fixed = ugrasp_sim::synth::SynthConfig::default();
        let randomized = ugrasp_sim::synth::SynthConfig { world: Some(world), ..fixed.clone() };
        let fixed = self.measure(&fixed, threads)?;
        let randomized = self.measure(&randomized, threads)?;
        let report = SynthBenchReport {
            bench: "synth",
            machine: Machine::here(),
            randomized_over_fixed: randomized.samples_per_s / fixed.samples_per_s,
            fixed,
            randomized,
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            for (name, w) in [("fixed world", &report.fixed), ("randomized world", &report.randomized)] {
                println!(
                    "synth, {name}: {} samples in {:.1} s on {threads} threads: {:.1} samples/s ({})",
                    w.samples, w.seconds, w.samples_per_s, report.machine.cpu
                );
                println!(
                    "  per sample (thread-ms): render {:.1}, labels {:.1}, judge {:.1}, files {:.1}",
                    w.render_ms, w.label_ms, w.judge_ms, w.write_ms
                );
            }
            println!("randomized / fixed: {:.2}× the samples per second", report.randomized_over_fixed);
        }
        Ok(())
    }

    /// One generation of `--n` samples into a temporary folder, then removed.
    fn measure(&self, config: &ugrasp_sim::synth::SynthConfig, threads: usize) -> anyhow::Result<WorldFigures> {
        let out = std::env::temp_dir().join(format!("ugrasp-bench-synth-{}", std::process::id()));
        let camera = ugrasp_robot::Camera::shipped()?;
        let started = Instant::now();
        let result = ugrasp_sim::synth::generate(config, &camera, self.n, self.seed, &out, threads, &|_| {});
        let seconds = started.elapsed().as_secs_f64();
        let _ = std::fs::remove_dir_all(&out);
        let (_, stages) = result.map_err(anyhow::Error::msg)?;
        let per = |t: f64| 1e3 * t / self.n as f64;
        let thread_ms = 1e3 * seconds * threads as f64 / self.n as f64;
        Ok(WorldFigures {
            samples: self.n,
            threads,
            seconds,
            samples_per_s: self.n as f64 / seconds,
            render_ms: per(stages[0]),
            label_ms: per(stages[1]),
            judge_ms: per(stages[2]),
            write_ms: thread_ms - per(stages[0] + stages[1] + stages[2]),
        })
    }
}
