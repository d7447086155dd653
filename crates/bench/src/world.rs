//! `ugrasp bench world`: rendering, judging and physics in the simulated world.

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
    /// Building a scene in the engine, dropping and settling its objects.
    physics_settle: Latency,
    /// One engine step (`dt_s`) with the hand moving through the scene.
    physics_step: Latency,
    /// The engine's time step (s).
    physics_dt_s: f64,
    /// Simulated seconds per wall second the engine alone keeps up (dt over the median step).
    physics_real_time_factor: f64,
    /// A whole grasp in the engine: settle, approach, close, lift and shake.
    physics_grasp: Latency,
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
        // The engine: each scene settled, then the hand swept down and back up over its first
        // object in steps of the lockstep's 10 ms, and a whole grasp tried there.
        let config = ugrasp_sim::PhysicsConfig::default();
        let (mut settling, mut stepping, mut grasping) = (Vec::new(), Vec::new(), Vec::new());
        for scene in &scenes {
            let mut scene = scene.clone();
            let t = Instant::now();
            let mut tracker = ugrasp_sim::AttemptTracker::with_physics(gripper.clone(), config.clone(), &mut scene)?;
            settling.push(t.elapsed());
            let Some(object) = scene.objects.first() else { continue };
            let top = object.support(&ugrasp_robot::nalgebra::Vector3::z());
            let c = object.pose.translation.vector;
            let grasp = ugrasp_sim::looking_down(c.x, c.y, top - 0.025);
            for k in 0..=60 {
                let up = 0.15 * (f64::from(k) - 30.0).abs() / 30.0;
                let hand = ugrasp_robot::nalgebra::Translation3::new(0.0, 0.0, up) * grasp;
                let before = tracker.physics().map_or(0, |p| p.steps());
                let t = Instant::now();
                tracker.update(&mut scene, 0.01 * f64::from(k), &hand, 0.1);
                let steps = tracker.physics().map_or(0, |p| p.steps()) - before;
                if steps > 0 {
                    stepping.push(t.elapsed() / steps as u32);
                }
            }
            let motion = ugrasp_sim::TrialMotion::default();
            let t = Instant::now();
            std::hint::black_box(ugrasp_sim::try_grasp(&scene, &gripper, &config, &grasp, 0.1, &motion)?);
            grasping.push(t.elapsed());
        }
        let physics_step = Latency::of(&stepping);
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
            physics_settle: Latency::of(&settling),
            physics_real_time_factor: config.dt_s * 1e6 / physics_step.p50_us,
            physics_step,
            physics_dt_s: config.dt_s,
            physics_grasp: Latency::of(&grasping),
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
            println!("{}", report.physics_settle.line("physics: settle a scene"));
            println!("{}", report.physics_step.line(&format!("physics: a {:.1} ms step", report.physics_dt_s * 1e3)));
            println!("{}", report.physics_grasp.line("physics: a whole grasp"));
            println!("the engine alone runs {:.0}× real time here", report.physics_real_time_factor);
            println!("the world can publish up to {:.0} frames/s here", report.max_fps);
        }
        Ok(())
    }
}
