//! Simulated world node: the table, its objects and the eye-in-hand camera, standing in for the
//! hardware so the grasp loop closes on one machine.
//!
//! It renders what the camera sees from the arm's joint states (forward kinematics and the
//! shipped camera mount) by ray casting, with an SR300-like depth sensor, and publishes color,
//! depth, camera info and the object mask. It follows each grasp attempt from the joint states
//! and gripper commands, judges the grasp when the fingers close, publishes the outcome when the
//! arm lifts, carries a held object with the hand, and resets the scene after each attempt or
//! on `world/reset`.

pub mod attempt;
pub mod judge;
pub mod raycast;
pub mod render;
pub mod scene;
pub mod synth;

use std::time::{Duration, Instant};

use serde::Deserialize;
use tracing::{info, warn};
use ugrasp_bus::{
    Buffering, NodeContext, NodeParams, Service, CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_OUTCOME, GRIPPER_COMMAND,
    JOINT_STATES, OBJECT_MASK, SCENE,
};
use ugrasp_msgs::{
    CameraInfo, GraspOutcome, Header, Image, Point, Pose, Quaternion, ResetWorld, SceneDescription, SceneObject, Time,
    Vector3,
};
use ugrasp_robot::nalgebra::{Isometry3, Vector3 as V3};
use ugrasp_robot::{Camera, CameraMount, IkConfig, Jaco, BASE_LINK, GRIPPER_JOINT, OBSERVATION};

pub use attempt::{AttemptTracker, FingerCommand, Outcome};
pub use judge::{judge, judge_image_grasp, Failure, Gripper, Judgement};
pub use render::{look_at, looking_down, render, render_lit, DepthSensor, Lighting, View};
pub use scene::{Material, Object, ObjectKind, Part, Scene, SceneConfig, Shape, Texture};

/// The node kind.
pub const KIND: &str = "sim-world";

/// The optical frame of the eye-in-hand camera, as the shipped mount names it.
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";

/// Reset the scene: a new random one from the given seed or the next.
pub const RESET_SERVICE: Service<ResetWorld, SceneDescription> = Service::new("world/reset");

/// Parameters of the simulated world.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Seed of the first scene; each reset takes the next.
    pub seed: u64,
    /// Fewest and most objects in a scene.
    pub objects: [usize; 2],
    /// Reset the scene after each attempt's outcome.
    pub reset_after_attempt: bool,
    /// Wait this long after an outcome before the reset, so the lift can be seen (s).
    pub reset_delay_s: f64,
    /// `sr300` (holes and noise) or `ideal` (range limits only).
    pub depth_sensor: String,
    /// Coefficient of friction between the fingers and objects.
    pub friction: f64,
    /// Rendering threads; 0 uses every core.
    pub threads: usize,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            seed: 1,
            objects: SceneConfig::default().objects,
            reset_after_attempt: true,
            reset_delay_s: 0.5,
            depth_sensor: "sr300".into(),
            friction: Gripper::default().friction,
            threads: 0,
        }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz > 0.0 && self.rate_hz.is_finite(),
            "rate_hz must be a positive number of Hz, got {}",
            self.rate_hz
        );
        anyhow::ensure!(
            self.objects[0] <= self.objects[1] && self.objects[1] <= 20,
            "objects must be [fewest, most] with fewest ≤ most ≤ 20, got {:?}",
            self.objects
        );
        anyhow::ensure!(
            self.friction >= 0.0 && self.reset_delay_s >= 0.0,
            "friction and reset_delay_s must not be negative"
        );
        self.sensor()?;
        Ok(())
    }
}

impl Params {
    /// The depth sensor these parameters name.
    pub fn sensor(&self) -> anyhow::Result<DepthSensor> {
        match self.depth_sensor.as_str() {
            "sr300" => Ok(DepthSensor::default()),
            "ideal" => Ok(DepthSensor::ideal()),
            other => anyhow::bail!("depth_sensor must be `sr300` or `ideal`, got `{other}`"),
        }
    }

    /// The scene settings these parameters give.
    pub fn scene_config(&self) -> SceneConfig {
        SceneConfig { objects: self.objects, ..SceneConfig::default() }
    }
}

/// One camera frame: color, depth, calibration and object mask with the same stamp.
#[derive(Debug, Clone)]
pub struct Frame {
    /// rgb8 color.
    pub color: Image,
    /// 32FC1 depth (m), 0 where missing.
    pub depth: Image,
    /// Calibration.
    pub info: CameraInfo,
    /// mono8 object mask: 0 for the table, else the object's index + 1.
    pub mask: Image,
}

/// Renders the frame `camera` takes of `scene` from `base_t_camera`, through `sensor` with
/// noise drawn from `noise_seed`, on `threads` threads.
pub fn camera_frame(
    scene: &Scene,
    camera: &Camera,
    base_t_camera: &Isometry3<f64>,
    sensor: &DepthSensor,
    noise_seed: u64,
    header: Header,
    threads: usize,
) -> Frame {
    let view = render(scene, camera, base_t_camera, threads);
    let depth = sensor.measure(&view, noise_seed);
    let (w, h) = (camera.width, camera.height);
    Frame {
        color: Image::from_rgb8(header.clone(), w, h, view.color),
        depth: Image::from_depth_m(header.clone(), w, h, &depth),
        mask: Image::from_mono8(header.clone(), w, h, view.mask),
        info: CameraInfo::pinhole(header, w, h, camera.fx, camera.fy, camera.cx, camera.cy),
    }
}

/// The camera's optical frame in the base frame at the observation pose (shipped arm and mount).
pub fn observation_camera_pose() -> anyhow::Result<Isometry3<f64>> {
    Ok(Jaco::new(IkConfig::default())?.forward(&OBSERVATION)? * CameraMount::shipped()?.ee_t_camera())
}

/// A frame of the random scene `seed` taken by `camera` from the observation pose through the
/// SR300 model: the frame tests and benchmarks use.
pub fn observation_frame(camera: &Camera, seed: u64, stamp: Time) -> anyhow::Result<Frame> {
    let base_t_camera = observation_camera_pose()?;
    let scene = Scene::random(&SceneConfig::default(), seed);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    Ok(camera_frame(
        &scene,
        camera,
        &base_t_camera,
        &DepthSensor::default(),
        seed,
        Header::new(stamp, CAMERA_FRAME),
        threads,
    ))
}

/// The scene as a message.
pub fn describe(scene: &Scene, attempts: u32, stamp: Time) -> SceneDescription {
    let objects = scene
        .objects
        .iter()
        .map(|o| {
            let (t, r) = (o.pose.translation.vector, o.pose.rotation);
            let extent = |d: V3<f64>| o.support(&d) + o.support(&-d);
            SceneObject {
                name: o.name.clone(),
                kind: o.kind.name().into(),
                pose: Pose {
                    position: Point { x: t.x, y: t.y, z: t.z },
                    orientation: Quaternion { x: r.i, y: r.j, z: r.k, w: r.w },
                },
                size: Vector3 { x: extent(V3::x()), y: extent(V3::y()), z: extent(V3::z()) },
            }
        })
        .collect();
    SceneDescription { header: Header::new(stamp, BASE_LINK), seed: scene.seed, attempts, objects }
}

/// The world's state: the scene, the attempt in progress, and the arm as last seen.
struct World {
    params: Params,
    scene: Scene,
    tracker: AttemptTracker,
    arm: Jaco,
    reset_at: Option<Instant>,
}

impl World {
    fn reset(&mut self, seed: Option<u64>) -> SceneDescription {
        let seed = seed.unwrap_or(self.scene.seed.wrapping_add(1));
        self.scene = Scene::random(&self.params.scene_config(), seed);
        self.tracker.reset();
        self.reset_at = None;
        let names: Vec<&str> = self.scene.objects.iter().map(|o| o.name.as_str()).collect();
        info!("scene {seed}: {}", names.join(", "));
        describe(&self.scene, self.tracker.attempts(), Time::now())
    }
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let camera = Camera::shipped()?;
    let mount = CameraMount::shipped()?;
    let ee_t_camera = mount.ee_t_camera();
    let sensor = params.sensor()?;
    let threads =
        if params.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { params.threads };
    let mut world = World {
        scene: Scene::random(&params.scene_config(), params.seed),
        tracker: AttemptTracker::new(Gripper { friction: params.friction, ..Gripper::default() }),
        arm: Jaco::new(IkConfig::default())?,
        reset_at: None,
        params: params.clone(),
    };
    let color = ctx.bus.publisher(COLOR_IMAGE).await?;
    let depth = ctx.bus.publisher(DEPTH_IMAGE).await?;
    let info_pub = ctx.bus.publisher(CAMERA_INFO).await?;
    let mask = ctx.bus.publisher(OBJECT_MASK).await?;
    let outcomes = ctx.bus.publisher(GRASP_OUTCOME).await?;
    let scenes = ctx.bus.publisher(SCENE).await?;
    let joints = ctx.bus.subscriber(JOINT_STATES, Buffering::Queue(256)).await?;
    let grippers = ctx.bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(32)).await?;
    let resets = ctx.bus.queryable(RESET_SERVICE).await?;
    let stats = ctx.bus.stats().clone();

    let mut frame_tick = tokio::time::interval(Duration::from_secs_f64(1.0 / params.rate_hz));
    frame_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut second = tokio::time::interval(Duration::from_secs(1));
    // The arm as last seen: joint positions and stamp. Until a joint state arrives the camera
    // sits at the observation pose.
    let mut latest: Option<(Vec<f64>, Time)> = None;
    let mut frames: u64 = 0;
    let mut render_ms = 0.0f64;
    info!(
        "scene {}: {} objects; rendering {}×{} at up to {} Hz on {threads} threads",
        world.scene.seed,
        world.scene.objects.len(),
        camera.width,
        camera.height,
        params.rate_hz
    );
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(js) = joints.recv() => {
                let q = match world.arm.positions_of(&js.msg) {
                    Ok(q) => q,
                    Err(reason) => { stats.count_rejected(format!("'{}': {reason}", js.key)); continue }
                };
                let Some(opening) = js.msg.name.iter().position(|n| n == GRIPPER_JOINT).and_then(|i| js.msg.position.get(i).copied()) else {
                    stats.count_rejected(format!("'{}': no {GRIPPER_JOINT} position", js.key));
                    continue;
                };
                let hand = match world.arm.forward(&q) {
                    Ok(hand) => hand,
                    Err(e) => { stats.count_rejected(format!("'{}': {e}", js.key)); continue }
                };
                let now_s = js.msg.header.stamp.as_secs_f64();
                latest = Some((q, js.msg.header.stamp));
                if let Some(o) = world.tracker.update(&mut world.scene, now_s, &hand, opening) {
                    let verdict = if o.success { "HELD" } else { "FAILED" };
                    info!("attempt {}: {verdict} {}: {}", o.attempt, o.object, o.reason);
                    stats.add(if o.success { "grasps_held" } else { "grasps_failed" }, 1);
                    let msg = GraspOutcome { header: Header::new(Time::now(), BASE_LINK), attempt: o.attempt, success: o.success, object: o.object, reason: o.reason };
                    if let Err(e) = outcomes.put(&msg).await { warn!("{e}"); }
                    if params.reset_after_attempt {
                        world.reset_at = Some(Instant::now() + Duration::from_secs_f64(params.reset_delay_s));
                    }
                }
            }
            Some(g) = grippers.recv() => {
                world.tracker.command(FingerCommand { at_s: g.msg.header.stamp.as_secs_f64(), opening_m: g.msg.position, effort: g.msg.max_effort });
            }
            Some(request) = resets.recv() => {
                let seed = request.msg.use_seed.then_some(request.msg.seed);
                let description = world.reset(seed);
                stats.add("resets", 1);
                if let Err(e) = scenes.put(&description).await { warn!("{e}"); }
                if let Err(e) = request.reply(&description).await { warn!("{e}"); }
            }
            _ = second.tick() => {
                if let Err(e) = scenes.put(&describe(&world.scene, world.tracker.attempts(), Time::now())).await {
                    warn!("{e}");
                }
                stats.set("render_ms", render_ms.round() as u64);
            }
            _ = frame_tick.tick() => {
                if world.reset_at.is_some_and(|t| Instant::now() >= t) {
                    let description = world.reset(None);
                    stats.add("resets", 1);
                    if let Err(e) = scenes.put(&description).await { warn!("{e}"); }
                }
                let (q, stamp) = latest.clone().unwrap_or_else(|| (OBSERVATION.to_vec(), Time::now()));
                let base_t_camera = match world.arm.forward(&q) {
                    Ok(hand) => hand * ee_t_camera,
                    Err(e) => { warn!("{e}"); continue }
                };
                frames += 1;
                let (scene, frame_id, sensor) = (world.scene.clone(), mount.frame.clone(), sensor.clone());
                let noise_seed = scene.seed.rotate_left(32) ^ frames;
                let started = Instant::now();
                let rendered = tokio::task::spawn_blocking(move || {
                    camera_frame(&scene, &camera, &base_t_camera, &sensor, noise_seed, Header::new(stamp, &frame_id), threads)
                }).await;
                render_ms = started.elapsed().as_secs_f64() * 1e3;
                let frame = match rendered {
                    Ok(frame) => frame,
                    Err(e) => { warn!("rendering failed: {e}"); continue }
                };
                let sent = async {
                    color.put(&frame.color).await?;
                    depth.put(&frame.depth).await?;
                    info_pub.put(&frame.info).await?;
                    mask.put(&frame.mask).await
                };
                if let Err(e) = sent.await {
                    warn!("{e}");
                }
            }
        }
    }
    Ok(ctx)
}
