//! `ugrasp bench world`: rendering and judging in the simulated world.

use std::time::{Duration, Instant};

use clap::Args;
use serde::Serialize;

use crate::{Latency, Machine};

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
        use ugrasp_sim::{judge, render, DepthSensor, Gripper, Scene, SceneConfig};
        anyhow::ensure!(self.n >= 1, "--n must be at least 1");
        let camera = ugrasp_robot::Camera::shipped()?;
        let pose = ugrasp_sim::observation_camera_pose()?;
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
                let grasp = ugrasp_sim::looking_down(c.x, c.y, top - 0.025);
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
