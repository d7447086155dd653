//! `ugrasp bench …`: speed figures, printed for people or as JSON (`--json`) for records.

use std::time::{Duration, Instant};

use clap::{Args, Subcommand};
use serde::Serialize;
use ugrasp_bus::{Bus, Namespace};
use ugrasp_interfaces::NORMAL_SERVICE;
use ugrasp_msgs::{Header, NormalQuery, Pixel, Time};
use ugrasp_normal_est::scenes::{render, tilted_plane, Noise, Surface, CAMERA, HEIGHT, WIDTH};
use ugrasp_normal_est::{DepthFrame, NormalParams, NormalService};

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
    /// Training at batch 4: seconds per sample of a full step (forward, backward, Adam) and of
    /// the forward alone, their ratio, and the peak memory.
    Train(TrainBench),
}

impl BenchArgs {
    /// Runs the benchmark.
    pub async fn execute(self) -> anyhow::Result<()> {
        match self.what {
            BenchCommand::Normals(b) => b.execute().await,
            BenchCommand::Ik(b) => b.execute(),
            BenchCommand::Perception(b) => b.execute(),
            BenchCommand::World(b) => b.execute(),
            BenchCommand::Synth(b) => b.execute(),
            BenchCommand::Train(b) => b.execute(),
        }
    }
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
}

/// Surface-normal query latency on a 640×480 frame.
#[derive(Debug, Args)]
pub struct NormalsBench {
    /// Number of queries.
    #[arg(long, default_value_t = 5000)]
    pub n: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct NormalsReport {
    bench: &'static str,
    machine: Machine,
    frame: String,
    params: String,
    valid_fraction: f64,
    fit: Latency,
    zenoh_query: Latency,
}

/// The benchmark's scene: a tilted table with a sphere and a box face on it, 1 mm noise,
/// 5 % of pixels missing.
fn bench_frame() -> DepthFrame {
    let mut noise = Noise::new(42);
    let scene = [
        tilted_plane(0.6, 0.35, 0.4),
        Surface::Sphere { centre: ugrasp_robot::nalgebra::Vector3::new(0.05, 0.02, 0.5), radius: 0.06 },
        tilted_plane(0.45, -0.2, 1.2),
    ];
    let depth = render(&scene[..1])
        .iter()
        .zip(render(&scene[1..2]))
        .zip(render(&scene[2..]))
        .enumerate()
        .map(|(i, ((&table, ball), face))| {
            let u = i % WIDTH;
            let d = if ball.is_finite() {
                ball
            } else if u < 160 && face.is_finite() {
                face
            } else {
                table
            };
            if noise.uniform() < 0.05 {
                f32::NAN
            } else {
                d + (0.001 * noise.gaussian()) as f32
            }
        })
        .collect();
    DepthFrame {
        header: Header::new(Time { sec: 1, nanosec: 0 }, "cam"),
        width: WIDTH,
        height: HEIGHT,
        depth,
        camera: CAMERA,
    }
}

impl NormalsBench {
    /// Runs the benchmark.
    pub async fn execute(self) -> anyhow::Result<()> {
        let frame = bench_frame();
        let params = NormalParams::default();
        let mut noise = Noise::new(9);
        let pixels: Vec<(f64, f64)> = (0..self.n)
            .map(|_| (noise.uniform() * (WIDTH - 1) as f64, noise.uniform() * (HEIGHT - 1) as f64))
            .collect();
        // Warm-up, then the fit alone.
        for &(u, v) in pixels.iter().take(100) {
            std::hint::black_box(frame.surface_normal(u, v, &params));
        }
        let mut valid = 0usize;
        let fit: Vec<Duration> = pixels
            .iter()
            .map(|&(u, v)| {
                let t = Instant::now();
                let n = std::hint::black_box(frame.surface_normal(u, v, &params));
                let dt = t.elapsed();
                valid += usize::from(n.valid);
                dt
            })
            .collect();
        let zenoh_query = zenoh_round_trips(&frame, &pixels[..pixels.len().min(2000)]).await?;
        let report = NormalsReport {
            bench: "normals",
            machine: Machine::here(),
            frame: format!("{WIDTH}×{HEIGHT}, tilted table + sphere + box face, 1 mm noise, 5 % missing"),
            params: format!("{params:?}"),
            valid_fraction: valid as f64 / pixels.len().max(1) as f64,
            fit: Latency::of(&fit),
            zenoh_query,
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!("normals on {} ({} cores: {})", report.frame, report.machine.cores, report.machine.cpu);
            println!("{}", report.fit.line("plane fit, one pixel"));
            println!("{}", report.zenoh_query.line("query over Zenoh, one pixel"));
            println!("valid estimates: {:.1} %", 100.0 * report.valid_fraction);
        }
        Ok(())
    }
}

/// Query round trips between two peer sessions on loopback: the node's serving code on one,
/// the client on the other.
async fn zenoh_round_trips(frame: &DepthFrame, pixels: &[(f64, f64)]) -> anyhow::Result<Latency> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
    let peer = |key: &str| -> anyhow::Result<zenoh::Config> {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").map_err(anyhow::Error::msg)?;
        c.insert_json5("scouting/multicast/enabled", "false").map_err(anyhow::Error::msg)?;
        c.insert_json5(key, &endpoint).map_err(anyhow::Error::msg)?;
        Ok(c)
    };
    let ns = Namespace::new("bench/normals").map_err(anyhow::Error::msg)?;
    let server = Bus::new(zenoh::open(peer("listen/endpoints")?).await.map_err(anyhow::Error::msg)?, ns.clone());
    let client = Bus::new(zenoh::open(peer("connect/endpoints")?).await.map_err(anyhow::Error::msg)?, ns);
    let queryable = server.queryable(NORMAL_SERVICE).await?;
    let mut service = NormalService::new(NormalParams::default(), 1);
    service.push(frame.clone());
    let serving = tokio::spawn(async move {
        while let Some(request) = queryable.recv().await {
            let _ = match service.answer(&request.msg) {
                Ok(r) => request.reply(&r).await,
                Err(e) => request.reply_err(&e).await,
            };
        }
    });
    let query =
        |u: f64, v: f64| NormalQuery { stamp: Time::default(), pixels: vec![Pixel { u: u as f32, v: v as f32 }] };
    let timeout = Duration::from_secs(5);
    // Until the peers have exchanged their declarations a query finds no queryable: retry
    // until one is answered, then warm up; none of this is counted.
    let settle = Instant::now() + Duration::from_secs(10);
    while let Err(e) = client.query(NORMAL_SERVICE, &query(320.0, 240.0), timeout).await {
        anyhow::ensure!(Instant::now() < settle, "the benchmark's queryable never answered: {e}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for &(u, v) in pixels.iter().take(50) {
        client.query(NORMAL_SERVICE, &query(u, v), timeout).await?;
    }
    let mut times = Vec::with_capacity(pixels.len());
    for &(u, v) in pixels {
        let t = Instant::now();
        client.query(NORMAL_SERVICE, &query(u, v), timeout).await?;
        times.push(t.elapsed());
    }
    serving.abort();
    client.session().close().await.map_err(anyhow::Error::msg)?;
    server.session().close().await.map_err(anyhow::Error::msg)?;
    Ok(Latency::of(&times))
}

/// IK success and speed: random joint vectors within limits → forward kinematics → IK from a
/// random seed within limits.
#[derive(Debug, Args)]
pub struct IkBench {
    /// Number of poses.
    #[arg(long, default_value_t = 10_000)]
    pub n: usize,
    /// Seed of the random poses.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct IkReport {
    bench: &'static str,
    machine: Machine,
    n: usize,
    success_rate: f64,
    solve: Latency,
    max_position_error_m: f64,
    max_angle_error_rad: f64,
    failures: std::collections::BTreeMap<String, usize>,
    config: String,
}

impl IkBench {
    /// Runs the benchmark.
    pub fn execute(self) -> anyhow::Result<()> {
        let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default())?;
        let mut rng = ugrasp_robot::SplitMix(self.seed);
        let mut times = Vec::with_capacity(self.n);
        let (mut ok, mut max_dp, mut max_da) = (0usize, 0.0f64, 0.0f64);
        let mut failures = std::collections::BTreeMap::new();
        for _ in 0..self.n {
            let target = arm.forward(&arm.random_configuration(&mut rng))?;
            let seed = arm.random_configuration(&mut rng);
            let t = Instant::now();
            let result = arm.inverse(&target, &seed);
            times.push(t.elapsed());
            match result {
                Ok(q) => {
                    let (dp, da) = ugrasp_robot::pose_error(&arm.forward(&q)?, &target);
                    (max_dp, max_da) = (max_dp.max(dp), max_da.max(da));
                    ok += 1;
                }
                Err(e) => {
                    let kind = format!("{e:?}").split([' ', '{', '(']).next().unwrap_or("?").to_owned();
                    *failures.entry(kind).or_insert(0) += 1;
                }
            }
        }
        let report = IkReport {
            bench: "ik",
            machine: Machine::here(),
            n: self.n,
            success_rate: ok as f64 / self.n.max(1) as f64,
            solve: Latency::of(&times),
            max_position_error_m: max_dp,
            max_angle_error_rad: max_da,
            failures,
            config: format!("{:?}", arm.ik_config()),
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!(
                "ik on {} random reachable poses, random seeds ({} cores: {})",
                report.n, report.machine.cores, report.machine.cpu
            );
            println!("success {:.2} %   failures {:?}", 100.0 * report.success_rate, report.failures);
            println!("{}", report.solve.line("solve"));
            println!("largest error of accepted solutions: {:.2} mm, {:.3} °", 1e3 * max_dp, max_da.to_degrees());
        }
        Ok(())
    }
}

/// Perception latency per variant.
#[derive(Debug, Args)]
pub struct PerceptionBench {
    /// One variant (default: all five).
    #[arg(long, value_parser = parse_variant)]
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
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A network variant by name, for flags.
pub fn parse_variant(s: &str) -> Result<ugrasp_model::Variant, String> {
    ugrasp_model::Variant::from_name(s).ok_or_else(|| {
        format!("unknown variant '{s}'; one of {}", ugrasp_model::Variant::ALL.map(|v| v.name()).join(", "))
    })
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
        let frame =
            ugrasp_sim_world::observation_frame(&ugrasp_robot::Camera::shipped()?, 1, Time { sec: 1, nanosec: 0 })?;
        let variants: Vec<ugrasp_model::Variant> =
            self.variant.map_or(ugrasp_model::Variant::ALL.to_vec(), |v| vec![v]);
        let mut rows = Vec::new();
        for variant in variants {
            let config = ugrasp_model::Config { input_size: self.size, ..ugrasp_model::Config::paper(variant) };
            let gflop = ugrasp_model::UgNet::new(
                &config,
                candle_nn::VarBuilder::zeros(candle_core::DType::F32, &candle_core::Device::Cpu),
            )?
            .flops(self.size, self.size)
                / 1e9;
            let detector = Detector::new(&Weights::Random { config, seed: 1 }, Default::default(), device.clone())?;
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
            "perception at {} on {}, network on {} ({} threads, {}); sgemm peak {:.0} GFLOP/s",
            report.input, report.frame, report.device, report.threads, report.machine.cpu, peak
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

/// Rendering and judging speed of the simulated world.
#[derive(Debug, Args)]
pub struct WorldBench {
    /// Frames per measurement.
    #[arg(long, default_value_t = 30)]
    pub n: usize,
    /// Seed of the scenes (one scene per frame, from this seed on).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct WorldReport {
    bench: &'static str,
    machine: Machine,
    width: u32,
    height: u32,
    /// Ray casting (color, depth, mask) on one thread.
    render_1_thread: Latency,
    /// Ray casting on every core.
    render_all_cores: Latency,
    /// The SR300 model on a rendered view.
    depth_sensor: Latency,
    /// Frames per second the world can publish on every core (render + sensor).
    max_fps: f64,
    /// Judging a straight 15 cm approach and the close.
    judge: Latency,
}

impl WorldBench {
    /// Runs the benchmark.
    pub fn execute(self) -> anyhow::Result<()> {
        use ugrasp_sim_world::{judge, render, DepthSensor, Gripper, Scene, SceneConfig};
        anyhow::ensure!(self.n >= 1, "--n must be at least 1");
        let camera = ugrasp_robot::Camera::shipped()?;
        let pose = ugrasp_sim_world::observation_camera_pose()?;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let scenes: Vec<Scene> =
            (0..self.n as u64).map(|i| Scene::random(&SceneConfig::default(), self.seed + i)).collect();
        let time_renders = |threads: usize| {
            render(&scenes[0], &camera, &pose, threads);
            scenes
                .iter()
                .map(|scene| {
                    let t = Instant::now();
                    std::hint::black_box(render(scene, &camera, &pose, threads));
                    t.elapsed()
                })
                .collect::<Vec<_>>()
        };
        let one = time_renders(1);
        let all = time_renders(cores);
        let sensor = DepthSensor::default();
        let view = render(&scenes[0], &camera, &pose, cores);
        let sensing: Vec<Duration> = (0..self.n as u64)
            .map(|i| {
                let t = Instant::now();
                std::hint::black_box(sensor.measure(&view, i));
                t.elapsed()
            })
            .collect();
        // A grasp straight down through each scene's first object, 15 cm of approach.
        let gripper = Gripper::default();
        let judging: Vec<Duration> = scenes
            .iter()
            .filter_map(|scene| {
                let object = scene.objects.first()?;
                let top = object.support(&ugrasp_robot::nalgebra::Vector3::z());
                let c = object.pose.translation.vector;
                let grasp = ugrasp_sim_world::looking_down(c.x, c.y, top - 0.025);
                let approach: Vec<_> = (0..30)
                    .map(|i| {
                        (
                            ugrasp_robot::nalgebra::Translation3::new(0.0, 0.0, 0.15 * (1.0 - f64::from(i) / 30.0))
                                * grasp,
                            0.1,
                        )
                    })
                    .collect();
                let t = Instant::now();
                std::hint::black_box(judge(scene, &gripper, &approach, &grasp, 0.1));
                Some(t.elapsed())
            })
            .collect();
        let (render_all, depth) = (Latency::of(&all), Latency::of(&sensing));
        let report = WorldReport {
            bench: "world",
            machine: Machine::here(),
            width: camera.width,
            height: camera.height,
            render_1_thread: Latency::of(&one),
            max_fps: 1e6 / (render_all.p50_us + depth.p50_us),
            render_all_cores: render_all,
            depth_sensor: depth,
            judge: Latency::of(&judging),
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!(
                "world: {}×{} frames of {} random scenes from the observation pose ({} cores: {})",
                report.width, report.height, self.n, report.machine.cores, report.machine.cpu
            );
            println!("{}", report.render_1_thread.line("render, 1 thread"));
            println!("{}", report.render_all_cores.line(&format!("render, {cores} threads")));
            println!("{}", report.depth_sensor.line("SR300 depth model"));
            println!("{}", report.judge.line("judge a grasp"));
            println!("the world can publish up to {:.0} frames/s here", report.max_fps);
        }
        Ok(())
    }
}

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
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct SynthBenchReport {
    bench: &'static str,
    machine: Machine,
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
        let threads = if self.threads == 0 { super::data::cores() } else { self.threads };
        let out = std::env::temp_dir().join(format!("ugrasp-bench-synth-{}", std::process::id()));
        let camera = ugrasp_robot::Camera::shipped()?;
        let config = ugrasp_sim_world::synth::SynthConfig::default();
        let started = Instant::now();
        let result = ugrasp_sim_world::synth::generate(&config, &camera, self.n, self.seed, &out, threads, &|_| {});
        let seconds = started.elapsed().as_secs_f64();
        let _ = std::fs::remove_dir_all(&out);
        let (_, stages) = result.map_err(anyhow::Error::msg)?;
        let per = |t: f64| 1e3 * t / self.n as f64;
        let thread_ms = 1e3 * seconds * threads as f64 / self.n as f64;
        let report = SynthBenchReport {
            bench: "synth",
            machine: Machine::here(),
            samples: self.n,
            threads,
            seconds,
            samples_per_s: self.n as f64 / seconds,
            render_ms: per(stages[0]),
            label_ms: per(stages[1]),
            judge_ms: per(stages[2]),
            write_ms: thread_ms - per(stages[0] + stages[1] + stages[2]),
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!(
                "synth: {} samples in {:.1} s on {threads} threads: {:.1} samples/s ({})",
                report.samples, report.seconds, report.samples_per_s, report.machine.cpu
            );
            println!(
                "per sample (thread-ms): render {:.1}, labels {:.1}, judge {:.1}, files {:.1}",
                report.render_ms, report.label_ms, report.judge_ms, report.write_ms
            );
        }
        Ok(())
    }
}

/// Speed and memory of a training step.
#[derive(Debug, Args)]
pub struct TrainBench {
    /// Variants, comma-separated (default: all five).
    #[arg(long, value_delimiter = ',', value_parser = parse_variant)]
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
        let config = ugrasp_sim_world::synth::SynthConfig::default();
        let crop = ugrasp_model::CropResize::centered(camera.width as usize, camera.height as usize, self.size);
        let samples = (0..self.batch)
            .map(|i| {
                let s = ugrasp_sim_world::synth::synthesize(&config, &camera, 1, i).sample;
                ugrasp_data::training::training_sample(&s, &crop, 150.0, 30).map_err(anyhow::Error::msg)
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
                    std::hint::black_box(ugrasp_model::run(&net, &s.input, &device)?);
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
