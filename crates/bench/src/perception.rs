//! `ugrasp bench perception`: pre-processing, network and post-processing per frame.

use std::time::{Duration, Instant};

use clap::Args;
use serde::Serialize;
use ugrasp_msgs::Time;

use crate::Machine;

/// Perception latency per variant.
#[derive(Debug, Args)]
pub struct PerceptionBench {
    /// One variant: baseline, confidence, background, full or depth-only (default: all five).
    #[arg(long)]
    pub variant: Option<ugrasp_model::Variant>,
    /// Timed frames per variant (after warm-up).
    #[arg(long, default_value_t = 10)]
    pub n: usize,
    /// Untimed frames first.
    #[arg(long, default_value_t = 2)]
    pub warmup: usize,
    /// Network input side (px).
    #[arg(long, default_value_t = 336)]
    pub size: usize,
    /// Where the network runs: auto, cpu, cuda, cuda:N (a GPU needs `--features cuda`).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// The views of each frame whose maps are averaged: one, flips or dihedral (perception's `post.views`).
    #[arg(long, default_value = "one")]
    pub views: ugrasp_model::Views,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct PerceptionRow {
    variant: &'static str,
    gflop: f64,
    preprocess_ms: [f64; 2],
    network_ms: [f64; 2],
    postprocess_ms: [f64; 2],
    total_ms: [f64; 2],
    fps: f64,
    floor_ms: f64,
    network_gflops: f64,
    times_floor: f64,
}

#[derive(Debug, Serialize)]
struct PerceptionReport {
    bench: &'static str,
    machine: Machine,
    device: String,
    threads: usize,
    input: String,
    views: usize,
    frame: String,
    sgemm_peak_gflops: f64,
    columns: &'static str,
    variants: Vec<PerceptionRow>,
}

/// The best of ten single-precision matrix products (candle; 1536³ on the CPU with all
/// threads, 8192³ on a GPU), in GFLOP/s: the device's peak for the network's main operation.
pub fn sgemm_peak_gflops(dev: &candle_core::Device) -> anyhow::Result<f64> {
    let n = if dev.is_cpu() { 1536 } else { 8192 };
    let a = candle_core::Tensor::randn(0f32, 1.0, (n, n), dev)?;
    let b = candle_core::Tensor::randn(0f32, 1.0, (n, n), dev)?;
    let mut best = f64::INFINITY;
    // Warm-up (thread pool, caches, clocks), then the best of ten.
    for i in 0..15 {
        dev.synchronize()?;
        let t = Instant::now();
        let c = a.matmul(&b)?;
        dev.synchronize()?;
        let dt = t.elapsed().as_secs_f64();
        std::hint::black_box(c);
        if i >= 5 {
            best = best.min(dt);
        }
    }
    Ok(2.0 * (n as f64).powi(3) / best / 1e9)
}

fn median_p90(samples: &mut [f64]) -> [f64; 2] {
    samples.sort_by(f64::total_cmp);
    let pick = |q: f64| samples[((q * (samples.len() - 1) as f64).round()) as usize];
    [pick(0.5), pick(0.9)]
}

impl PerceptionBench {
    /// Runs the benchmark.
    pub fn execute(self) -> anyhow::Result<()> {
        use ugrasp_perception::{Detector, Weights};
        anyhow::ensure!(self.n >= 1, "--n must be at least 1");
        let device = ugrasp_model::open_device(&self.device)?;
        let peak = sgemm_peak_gflops(&device)?;
        let frame = ugrasp_sim::observation_frame(&ugrasp_robot::Camera::shipped()?, 1, Time { sec: 1, nanosec: 0 })?;
        let variants: Vec<ugrasp_model::Variant> =
            self.variant.map_or(ugrasp_model::Variant::ALL.to_vec(), |v| vec![v]);
        let views = self.views;
        let mut rows = Vec::new();
        for variant in variants {
            let config = ugrasp_model::Config { input_size: self.size, ..ugrasp_model::Config::paper(variant) };
            let gflop = ugrasp_model::UgNet::new(
                &config,
                candle_nn::VarBuilder::zeros(candle_core::DType::F32, &candle_core::Device::Cpu),
            )?
            .flops(self.size, self.size)
                / 1e9
                * views.count() as f64;
            let post = ugrasp_model::PostParams { views, ..Default::default() };
            let detector = Detector::new(&Weights::Random { config, seed: 1 }, post, device.clone())?;
            for _ in 0..self.warmup {
                detector.detect(&frame.color, &frame.depth, &frame.info).map_err(anyhow::Error::msg)?;
            }
            let (mut pre, mut net, mut post, mut total) = (vec![], vec![], vec![], vec![]);
            for _ in 0..self.n {
                let d = detector.detect(&frame.color, &frame.depth, &frame.info).map_err(anyhow::Error::msg)?;
                let ms = |d: Duration| d.as_secs_f64() * 1e3;
                pre.push(ms(d.times.preprocess));
                net.push(ms(d.times.network));
                post.push(ms(d.times.postprocess));
                total.push(ms(d.times.preprocess + d.times.network + d.times.postprocess));
            }
            let network_ms = median_p90(&mut net);
            let total_ms = median_p90(&mut total);
            let floor_ms = gflop / peak * 1e3;
            rows.push(PerceptionRow {
                variant: variant.name(),
                gflop,
                preprocess_ms: median_p90(&mut pre),
                network_ms,
                postprocess_ms: median_p90(&mut post),
                total_ms,
                fps: 1e3 / total_ms[0],
                floor_ms,
                network_gflops: gflop / (network_ms[0] / 1e3),
                times_floor: network_ms[0] / floor_ms,
            });
        }
        let report = PerceptionReport {
            bench: "perception",
            machine: Machine::here(),
            device: ugrasp_model::device_name(&device),
            threads: candle_core::utils::get_num_threads(),
            input: format!("{0}×{0}", self.size),
            views: views.count(),
            frame: format!("{}×{} sim-world frame (scene 1, observation pose)", frame.color.width, frame.color.height),
            sgemm_peak_gflops: peak,
            columns: "[median, p90] in ms",
            variants: rows,
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
            return Ok(());
        }
        println!(
            "perception at {} ({} view(s) a frame) on {}, network on {} ({} threads, {}); sgemm peak {:.0} GFLOP/s",
            report.input, report.views, report.frame, report.device, report.threads, report.machine.cpu, peak
        );
        println!(
            "{:<11} {:>6} {:>15} {:>17} {:>15} {:>17} {:>6} {:>9} {:>8} {:>7}",
            "VARIANT",
            "GFLOP",
            "PRE med/p90",
            "NETWORK med/p90",
            "POST med/p90",
            "TOTAL med/p90",
            "FPS",
            "FLOOR",
            "GFLOP/s",
            "×FLOOR"
        );
        for r in &report.variants {
            println!(
                "{:<11} {:>6.1} {:>7.1}/{:<7.1} {:>8.0}/{:<8.0} {:>7.1}/{:<7.1} {:>8.0}/{:<8.0} {:>6.2} {:>7.0}ms {:>8.1} {:>7.1}",
                r.variant, r.gflop, r.preprocess_ms[0], r.preprocess_ms[1], r.network_ms[0], r.network_ms[1], r.postprocess_ms[0], r.postprocess_ms[1], r.total_ms[0], r.total_ms[1], r.fps, r.floor_ms, r.network_gflops, r.times_floor
            );
        }
        Ok(())
    }
}
