//! `ugrasp bench normals`: surface-normal fits alone and queries over Zenoh.

use std::time::{Duration, Instant};

use clap::Args;
use serde::Serialize;
use ugrasp_bus::{Bus, Namespace};
use ugrasp_interfaces::NORMAL_SERVICE;
use ugrasp_msgs::{Header, NormalQuery, Pixel, Time};
use ugrasp_normal_est::scenes::{render, tilted_plane, Surface, CAMERA, HEIGHT, WIDTH};
use ugrasp_normal_est::{DepthFrame, NormalParams, NormalService};
use ugrasp_robot::SplitMix;

use crate::{Latency, Machine};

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
    let mut noise = SplitMix(42);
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
                d + (0.001 * noise.normal()) as f32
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
        let mut noise = SplitMix(9);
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
