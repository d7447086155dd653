//! `ugrasp bench train`: a training step against the forward pass.

use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::Machine;

/// Speed and memory of a training step.
#[derive(Debug, Args)]
pub struct TrainBench {
    /// Variants, comma-separated: baseline, confidence, background, full, depth-only (default: all five).
    #[arg(long, value_delimiter = ',')]
    pub variant: Vec<ugrasp_model::Variant>,
    /// Network input side (px).
    #[arg(long, default_value_t = 336)]
    pub size: usize,
    /// Samples per batch.
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Timed steps per variant (after one untimed).
    #[arg(long, default_value_t = 2)]
    pub n: usize,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Also time the step through candle's layers and autodiff (slow on the CPU: ~10 s and
    /// ~13 GB per sample at 336²), after ours, for the ratio.
    #[arg(long)]
    pub candle: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct TrainRow {
    variant: &'static str,
    /// Seconds per sample of a training step as `ugrasp train` takes it: forward, loss,
    /// backward and Adam (on the CPU: the fast path and its backward pass).
    step_s_per_sample: f64,
    /// Seconds per sample of perception's forward pass alone (the fast path on the CPU).
    forward_s_per_sample: f64,
    /// step / forward.
    step_over_forward: f64,
    /// GFLOP/s of the step, counting its backward as twice the forward's FLOPs.
    step_gflops: f64,
    /// GFLOP/s of the forward pass.
    forward_gflops: f64,
    /// Peak resident memory during this variant's steps (MiB).
    peak_rss_mib: f64,
    /// With `--candle`: seconds per sample of the same step by candle's layers and autodiff.
    candle_step_s_per_sample: Option<f64>,
    /// With `--candle`: candle's step over ours.
    candle_over_step: Option<f64>,
}

/// Starts a fresh peak of the process's resident memory (Linux: `clear_refs` 5 resets VmHWM).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

impl TrainBench {
    /// Runs the benchmark.
    pub fn execute(self) -> anyhow::Result<()> {
        use ugrasp_train::{stage_loss, BatchTensors, Lambdas, Stage, TrainOptions};
        anyhow::ensure!(self.n >= 1 && self.batch >= 1, "--n and --batch must be at least 1");
        let device = ugrasp_model::open_device(&self.device)?;
        let camera = ugrasp_robot::Camera::shipped()?;
        let config = ugrasp_sim::synth::SynthConfig::default();
        let crop = ugrasp_model::CropResize::centered(camera.width as usize, camera.height as usize, self.size);
        let samples = (0..self.batch)
            .map(|i| {
                let s = ugrasp_sim::synth::synthesize(&config, &camera, 1, i).sample;
                ugrasp_data::training::training_sample(&s, &crop, 150.0, 30, ugrasp_data::LabelRule::Paper)
                    .map_err(anyhow::Error::msg)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let variants = if self.variant.is_empty() { ugrasp_model::Variant::ALL.to_vec() } else { self.variant.clone() };
        let mut rows = Vec::new();
        for variant in variants {
            let mut options = TrainOptions::paper(variant, Stage::Main);
            options.model.input_size = self.size;
            let model = options.model.clone();
            let weights = ugrasp_model::random_weights(&model, 1, &device)?;
            let flops = ugrasp_model::build(&model, weights.clone(), "random", &device)?.flops(self.size, self.size);
            let (varmap, mut net) = ugrasp_train::trainable(&model, &weights)?;
            let mut adam = ugrasp_train::optimizer(&varmap, &options)?;
            // One untimed step (buffers, caches), then the timed ones, then the forward alone.
            ugrasp_train::step(&mut net, &varmap, &mut adam, &samples, &options, &device)?;
            reset_peak_rss();
            let t = Instant::now();
            for _ in 0..self.n {
                ugrasp_train::step(&mut net, &varmap, &mut adam, &samples, &options, &device)?;
            }
            device.synchronize()?;
            let step_s = t.elapsed().as_secs_f64() / (self.n * self.batch) as f64;
            let peak = peak_rss_mib();
            let t = Instant::now();
            for _ in 0..self.n {
                for s in &samples {
                    std::hint::black_box(ugrasp_model::run(&net, &s.input, &device, ugrasp_model::Views::One)?);
                }
            }
            let forward_s = t.elapsed().as_secs_f64() / (self.n * self.batch) as f64;
            let candle_step_s = if self.candle {
                let batch = BatchTensors::new(&samples, &device)?;
                let t = Instant::now();
                for _ in 0..self.n {
                    let out = net.forward(&batch.rgb, &batch.depth, &batch.confidence)?;
                    adam.backward_step(&stage_loss(Stage::Main, &out, &batch, &Lambdas::default())?.total)?;
                    device.synchronize()?;
                }
                Some(t.elapsed().as_secs_f64() / (self.n * self.batch) as f64)
            } else {
                None
            };
            rows.push(TrainRow {
                variant: variant.name(),
                step_s_per_sample: step_s,
                forward_s_per_sample: forward_s,
                step_over_forward: step_s / forward_s,
                step_gflops: 3.0 * flops / step_s / 1e9,
                forward_gflops: flops / forward_s / 1e9,
                peak_rss_mib: peak,
                candle_step_s_per_sample: candle_step_s,
                candle_over_step: candle_step_s.map(|c| c / step_s),
            });
            if !self.json {
                let r = rows.last().expect("just pushed");
                println!(
                    "{:<11} step {:>6.3} s/sample ({:>5.1} GFLOP/s)  forward {:>6.3} s/sample ({:>5.1} GFLOP/s)  step/forward {:.2}  peak RSS {:>5.0} MiB{}",
                    r.variant,
                    r.step_s_per_sample,
                    r.step_gflops,
                    r.forward_s_per_sample,
                    r.forward_gflops,
                    r.step_over_forward,
                    r.peak_rss_mib,
                    r.candle_step_s_per_sample.map_or(String::new(), |c| format!("  candle autodiff {c:.2} s/sample ({:.1}× ours)", c / r.step_s_per_sample)),
                );
            }
        }
        if self.json {
            let report = serde_json::json!({
                "bench": "train",
                "machine": Machine::here(),
                "device": ugrasp_model::device_name(&device),
                "size": self.size,
                "batch": self.batch,
                "rows": rows,
            });
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        Ok(())
    }
}
