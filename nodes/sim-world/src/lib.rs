//! Simulated world node: the table, its objects and the eye-in-hand camera, standing in for the
//! hardware so the grasp loop closes on one machine. The world itself (scenes, rendering, the
//! sensor models, the judge) is the `ugrasp-sim` library; this crate steps it and is its bus
//! adapter.
//!
//! It renders what the camera sees from the arm's joint states (forward kinematics and the
//! shipped camera mount) by ray casting, with an SR300-like depth sensor, and publishes color,
//! depth, camera info and the object mask. The objects are rigid bodies in rapier3d, stepped
//! with the arm's joint states; the hand (palm and fingers) follows the arm and pushes what it
//! meets. It follows each grasp attempt from the joint states and gripper commands: the
//! geometric judge's verdict when the fingers close, the engine's after the lift and a shake
//! (the outcome, with `outcome = "physics"`, the default), and resets the scene after each
//! attempt or on `world/reset`.
//!
//! Use: `ugrasp node sim-world --param seed=3`, or a launch file's `kind = "sim-world"` (with
//! `sim_time = true` it makes the graph's clock); its lockstep core, [`Lockstep`], is unit-tested
//! without a bus.

mod lockstep;

use std::collections::HashMap;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tracing::{info, warn};
use ugrasp_bus::{Buffering, Delivery, NodeContext, NodeParams, CLOCK};
use ugrasp_interfaces::{
    CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_CANDIDATES, GRASP_OUTCOME, GRIPPER_COMMAND, JOINT_STATES, OBJECT_MASK,
    PLAN_STATUS, SCENE, WORLD_RESET_SERVICE,
};
use ugrasp_msgs::{GraspOutcome, Header, SceneDescription, Time};
use ugrasp_robot::{Camera, CameraMount, IkConfig, Jaco, SplitMix, BASE_LINK, GRIPPER_JOINT, OBSERVATION};

pub use lockstep::{Lockstep, LockstepConfig, Phase, Wake};
use ugrasp_sim::{
    camera_frame, describe, AttemptTracker, FingerCommand, Gripper, JudgedBy, Look, ObjectKind, Outcome, PhysicsConfig,
    Scene, SceneConfig, WorldRanges,
};

/// Parameters of the simulated world.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Show frames while an attempt is under way or the arm moves; false shows only the scenes
    /// to plan on (the evaluation's mode: the approach is open-loop, so nothing seen mid-motion
    /// is acted on, and each frame costs a render and a network pass).
    pub frames_while_moving: bool,
    /// Seed of the first scene; each reset takes the next.
    pub seed: u64,
    /// Fewest and most objects in a scene.
    pub objects: [usize; 2],
    /// The kinds objects are drawn from (`box`, `cylinder`, `sphere`, `bottle`, `adversarial`;
    /// `hull`, `superquadric`, `capsule`, `extrusion`, `tool`, `mug`, `bowl`; `mesh`, from the
    /// world file's `objects.meshes`); empty: the paper's five.
    pub kinds: Vec<String>,
    /// Reset the scene after each attempt's outcome.
    pub reset_after_attempt: bool,
    /// Wait this long after an outcome before the reset, so the lift can be seen (s).
    pub reset_delay_s: f64,
    /// The depth model of the fixed world: `sr300` (holes and noise), `ideal` (range limits
    /// only), `dexnet` or `stereo` (`ugrasp_sim::DepthSensor::named`).
    pub depth_sensor: String,
    /// A randomized world's ranges (e.g. `config/world/randomized.toml`): each scene's lights,
    /// table, object appearances, colour pipeline and depth model drawn from them (the camera
    /// stays on the arm). Empty: the fixed world.
    pub world: String,
    /// Coefficient of friction between the fingers and objects, as the geometric judge takes it
    /// (its friction cone).
    pub friction: f64,
    /// Who decides whether a grasp held: `physics` (rapier3d: the close, the lift and a shake)
    /// or `judge` (the geometric judge at the close). Both verdicts are reported either way
    /// when physics runs; with `judge` the engine does not run.
    pub outcome: String,
    /// The engine's settings and the ranges it draws objects' materials from (`[physics]`).
    pub physics: PhysicsConfig,
    /// Rendering threads; 0 uses every core.
    pub threads: usize,
    /// Under simulated time: one step of the clock (s); the arm driver steps with it.
    pub step_s: f64,
    /// Under simulated time: simulated seconds per wall second at most; 0 runs as fast as
    /// the nodes allow.
    pub real_time_factor: f64,
    /// Under simulated time: hold time still after a frame shown while the arm rests, until
    /// its plan comes (the evaluation's mode: the same seed gives the same outcomes).
    pub hold_for_plan: bool,
    /// How long (wall s) a hold waits for the plan before time goes on.
    pub hold_timeout_s: f64,
    /// How long (wall s) a hold waits for the plan once perception has answered (a planner
    /// that skips the frame says nothing).
    pub plan_grace_s: f64,
    /// How long (wall s) a step waits for the arm's joint state before going on without it.
    pub arm_timeout_s: f64,
    /// Under simulated time: topics (paths under the namespace) that must have subscribers
    /// before time starts, so that every run begins alike (e.g. `world/grasp_outcome` for the
    /// grasp loop's driver).
    pub wait_for: Vec<String>,
    /// Longest wait (wall s) for them; then time starts anyway.
    pub wait_for_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            frames_while_moving: true,
            seed: 1,
            objects: SceneConfig::default().objects,
            kinds: Vec::new(),
            reset_after_attempt: true,
            reset_delay_s: 0.5,
            depth_sensor: "sr300".into(),
            world: String::new(),
            friction: Gripper::default().friction,
            outcome: "physics".into(),
            physics: PhysicsConfig::default(),
            threads: 0,
            step_s: 0.01,
            real_time_factor: 1.0,
            hold_for_plan: false,
            hold_timeout_s: 30.0,
            plan_grace_s: 1.0,
            arm_timeout_s: 2.0,
            wait_for: vec![COLOR_IMAGE.path.into(), CLOCK.path.into()],
            wait_for_s: 60.0,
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
        anyhow::ensure!(self.step_s > 0.0 && self.step_s <= 0.1, "step_s must be in (0, 0.1] s, got {}", self.step_s);
        anyhow::ensure!(
            self.real_time_factor >= 0.0 && self.real_time_factor.is_finite(),
            "real_time_factor must be 0 (as fast as possible) or a positive number, got {}",
            self.real_time_factor
        );
        anyhow::ensure!(
            self.hold_timeout_s > 0.0 && self.plan_grace_s > 0.0 && self.arm_timeout_s > 0.0,
            "hold_timeout_s, plan_grace_s and arm_timeout_s must be positive"
        );
        anyhow::ensure!(
            matches!(self.outcome.as_str(), "physics" | "judge"),
            "outcome must be `physics` or `judge`, got `{}`",
            self.outcome
        );
        self.physics.validate()?;
        ugrasp_sim::Look::fixed(&self.depth_sensor).map_err(|e| anyhow::anyhow!("depth_sensor: {e}"))?;
        // The file is checked here; its meshes are loaded once, when the world starts.
        let listed = match self.world.as_str() {
            "" => 0,
            file => WorldRanges::read(std::path::Path::new(file))
                .map_err(|e| anyhow::anyhow!("world: {e:#}"))?
                .objects
                .meshes
                .len(),
        };
        self.refuse_mesh_kind_without(listed)
    }
}

impl Params {
    /// Refuses the `mesh` kind when the world has no mesh to draw (`meshes`: those the world
    /// file lists, or those that loaded).
    fn refuse_mesh_kind_without(&self, meshes: usize) -> anyhow::Result<()> {
        if meshes == 0 && self.object_kinds()?.contains(&ObjectKind::Mesh) {
            anyhow::bail!("kinds: `mesh` needs `world = FILE` whose `objects.meshes` loads at least one mesh");
        }
        Ok(())
    }
}

impl Params {
    /// The lockstep these parameters give (simulated time).
    pub fn lockstep(&self) -> LockstepConfig {
        LockstepConfig {
            step: Duration::from_secs_f64(self.step_s),
            frame_period: Duration::from_secs_f64(1.0 / self.rate_hz),
            arm_timeout: Duration::from_secs_f64(self.arm_timeout_s),
            hold_for_plan: self.hold_for_plan,
            hold_timeout: Duration::from_secs_f64(self.hold_timeout_s),
            plan_grace: Duration::from_secs_f64(self.plan_grace_s),
            real_time_factor: self.real_time_factor,
        }
    }

    /// The randomized world's ranges these parameters name, if any (the file read and checked).
    pub fn ranges(&self) -> anyhow::Result<Option<WorldRanges>> {
        if self.world.is_empty() {
            return Ok(None);
        }
        WorldRanges::from_file(std::path::Path::new(&self.world)).map(Some).map_err(|e| anyhow::anyhow!("world: {e:#}"))
    }

    /// Scene `seed` and how it looks: drawn from `ranges` when the world is randomized (from
    /// the scene's seed, so a seed is the same scene every time), else the fixed world's.
    pub fn scene_and_look(&self, ranges: Option<&WorldRanges>, seed: u64) -> anyhow::Result<(Scene, Look)> {
        let mut scene = Scene::random(&self.scene_config(ranges), seed);
        let Some(ranges) = ranges else {
            return Ok((scene, Look::fixed(&self.depth_sensor).map_err(|e| anyhow::anyhow!("depth_sensor: {e}"))?));
        };
        let mut rng = SplitMix(seed ^ 0x0010_C4ED_0000_0000);
        let look = ranges.draw_look(&mut rng);
        ranges.restyle_objects(&mut scene, &mut rng);
        scene.table = look.table;
        Ok((scene, look))
    }

    /// The object kinds these parameters name (the paper's when none).
    pub fn object_kinds(&self) -> anyhow::Result<Vec<ObjectKind>> {
        if self.kinds.is_empty() {
            return Ok(ObjectKind::PAPER.to_vec());
        }
        self.kinds
            .iter()
            .map(|k| {
                ObjectKind::from_name(k).ok_or_else(|| {
                    let names: Vec<&str> = ObjectKind::ALL.iter().map(|k| k.name()).collect();
                    anyhow::anyhow!("kinds: unknown object kind `{k}`; known: {}", names.join(", "))
                })
            })
            .collect()
    }

    /// The attempt tracker these parameters give, on `scene` (with physics its objects are
    /// dropped and settled).
    pub fn tracker(&self, scene: &mut Scene) -> anyhow::Result<AttemptTracker> {
        let gripper = Gripper { friction: self.friction, ..Gripper::default() };
        match self.outcome.as_str() {
            "judge" => Ok(AttemptTracker::new(gripper)),
            _ => AttemptTracker::with_physics(gripper, self.physics.clone(), scene),
        }
    }

    /// The scene settings these parameters give, with the meshes `ranges` loaded.
    pub fn scene_config(&self, ranges: Option<&WorldRanges>) -> SceneConfig {
        let kinds = self.object_kinds().unwrap_or_else(|_| ObjectKind::PAPER.to_vec());
        let meshes = ranges.map(|r| r.objects.loaded.clone()).unwrap_or_default();
        SceneConfig { objects: self.objects, kinds, meshes, ..SceneConfig::default() }
    }
}

/// The world's state: the scene, the attempt in progress, and the arm as last seen.
struct World {
    params: Params,
    scene: Scene,
    tracker: AttemptTracker,
    arm: Jaco,
    /// When to reset the scene after an outcome (the node's clock).
    reset_at: Option<Time>,
    /// The arm as last seen: joint positions, stamp, and whether it was at rest. Until a joint
    /// state arrives the camera sits at the observation pose.
    latest: Option<(Vec<f64>, Time, bool)>,
    /// Frames this scene has shown, per pose they were seen from.
    looks: HashMap<u64, u64>,
    /// The randomized world's ranges (none: the fixed world).
    ranges: Option<WorldRanges>,
    /// How the scene looks: lights, colour pipeline, depth sensor.
    look: Look,
}

impl World {
    fn reset(&mut self, seed: Option<u64>, now: Time) -> SceneDescription {
        let seed = seed.unwrap_or(self.scene.seed.wrapping_add(1));
        match self.params.scene_and_look(self.ranges.as_ref(), seed) {
            Ok((scene, look)) => (self.scene, self.look) = (scene, look),
            Err(e) => warn!("scene {seed}: {e:#}; the last look stays"),
        }
        if let Err(e) = self.tracker.reset(&mut self.scene) {
            warn!("scene {seed}: the engine refused it ({e:#}); the scene stays as drawn");
        }
        self.reset_at = None;
        self.looks.clear();
        let names: Vec<&str> = self.scene.objects.iter().map(|o| o.name.as_str()).collect();
        info!("scene {seed}: {}", names.join(", "));
        describe(&self.scene, self.tracker.attempts(), now)
    }

    /// A joint state: the arm's pose for the camera and the attempt it may end.
    fn joints(&mut self, js: &ugrasp_msgs::JointState) -> Result<Option<Outcome>, String> {
        let q = self.arm.positions_of(js)?;
        let opening = js
            .name
            .iter()
            .position(|n| n == GRIPPER_JOINT)
            .and_then(|i| js.position.get(i).copied())
            .ok_or_else(|| format!("no {GRIPPER_JOINT} position"))?;
        let hand = self.arm.forward(&q).map_err(|e| e.to_string())?;
        let at_rest = js.velocity.iter().take(q.len()).all(|v| v.abs() <= 1e-3);
        self.latest = Some((q, js.header.stamp, at_rest));
        let outcome = self.tracker.update(&mut self.scene, js.header.stamp.as_secs_f64(), &hand, opening);
        for name in self.tracker.take_lost() {
            warn!("{name} left the world (off the table or flung out of reach); the scene goes on without it");
        }
        if outcome.is_some() && self.params.reset_after_attempt {
            self.reset_at = Some(js.header.stamp.plus(Duration::from_secs_f64(self.params.reset_delay_s)));
        }
        Ok(outcome)
    }

    /// The reset an outcome scheduled, once its time has come.
    fn reset_if_due(&mut self, now: Time) -> Option<SceneDescription> {
        self.reset_at.is_some_and(|t| now >= t).then(|| self.reset(None, now))
    }

    /// The seed of the depth noise of a frame seen from joint positions `q`: drawn from the
    /// scene's seed, the pose (to 0.1 mrad) and how many frames this scene has shown from it,
    /// so that the k-th look at a scene from a pose is the same image whatever earlier scenes
    /// and attempts took — two runs, or two models, see each scene's observations alike.
    fn noise_seed(&mut self, q: &[f64]) -> u64 {
        let pose = q.iter().fold(self.scene.seed, |acc, &x| SplitMix(acc ^ (x * 1e4).round() as i64 as u64).next_u64());
        let looked = self.looks.entry(pose).or_insert(0);
        *looked += 1;
        SplitMix(pose ^ looked.wrapping_mul(0x9E37_79B9_7F4A_7C15)).next_u64()
    }

    /// True when a frame now shows the scene to plan on: the arm still, no attempt under way.
    fn observing(&self) -> bool {
        self.tracker.idle() && self.reset_at.is_none() && self.latest.as_ref().is_none_or(|l| l.2)
    }
}

/// Runs the node until shutdown. On the wall clock it renders at `rate_hz`; under simulated
/// time it makes the time: it advances the clock a step at a time, waits for the arm's joint
/// state of each step (lockstep: however slow a node or busy the machine, the arm never misses
/// a step), renders at `rate_hz` of simulated time, optionally holds time while the frame it
/// showed is planned on, and keeps within `real_time_factor` of the wall clock.
pub async fn run(mut ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let camera = Camera::shipped()?;
    let mount = CameraMount::shipped()?;
    let ee_t_camera = mount.ee_t_camera();
    let threads =
        if params.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { params.threads };
    let ranges = params.ranges()?;
    for refused in ranges.iter().flat_map(|r| &r.objects.refused) {
        warn!("{refused}; the world goes on without it");
    }
    params.refuse_mesh_kind_without(ranges.as_ref().map_or(0, |r| r.objects.loaded.len()))?;
    let (mut scene, look) = params.scene_and_look(ranges.as_ref(), params.seed)?;
    let tracker = params.tracker(&mut scene)?;
    let mut world = World {
        scene,
        tracker,
        arm: Jaco::new(IkConfig::default())?,
        reset_at: None,
        latest: None,
        looks: HashMap::new(),
        ranges,
        look,
        params: params.clone(),
    };
    let clock_source = ctx.clock_source();
    let clock = ctx.clock.clone();
    // On simulated time every frame must reach its consumers (the lockstep waits for them);
    // on the wall clock the camera is best effort, as a real one is.
    let frames = if ctx.clock.is_simulated() { Delivery::Block } else { Delivery::Drop };
    let color = ctx.bus.publisher(COLOR_IMAGE.with_delivery(frames)).await?;
    let depth = ctx.bus.publisher(DEPTH_IMAGE.with_delivery(frames)).await?;
    let info_pub = ctx.bus.publisher(CAMERA_INFO.with_delivery(frames)).await?;
    let mask = ctx.bus.publisher(OBJECT_MASK).await?;
    let outcomes = ctx.bus.publisher(GRASP_OUTCOME).await?;
    let scenes = ctx.bus.publisher(SCENE).await?;
    let clock_pub = ctx.bus.publisher(CLOCK).await?;
    let joints = ctx.bus.subscriber(JOINT_STATES, Buffering::Queue(256)).await?;
    let grippers = ctx.bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(32)).await?;
    let plans = ctx.bus.subscriber(PLAN_STATUS, Buffering::Queue(16)).await?;
    let candidates = ctx.bus.subscriber(GRASP_CANDIDATES, Buffering::Queue(16)).await?;
    let resets = ctx.bus.queryable(WORLD_RESET_SERVICE).await?;
    let stats = ctx.bus.stats().clone();

    let frame_period = Duration::from_secs_f64(1.0 / params.rate_hz);
    let mut frame_tick = clock.interval(frame_period);
    let mut second = tokio::time::interval(Duration::from_secs(1));
    if clock_source.is_some() {
        wait_for_graph(&ctx, &params).await;
    }
    let mut lockstep = Lockstep::new(params.lockstep(), clock.now(), Instant::now());
    // The stamp of the last frame published on the wall clock.
    let mut last_stamp: Option<Time> = None;
    let mut render_ms = 0.0f64;
    info!(
        "scene {}: {} objects; rendering {}×{} at up to {} Hz on {threads} threads; {}",
        world.scene.seed,
        world.scene.objects.len(),
        camera.width,
        camera.height,
        params.rate_hz,
        match &clock_source {
            Some(_) => format!(
                "simulated time in steps of {} ms, real-time factor {}",
                params.step_s * 1e3,
                params.real_time_factor
            ),
            None => "wall-clock time".into(),
        }
    );
    // Renders and publishes a frame of the arm as last seen; returns its stamp (none if it
    // could not be made) and the rendering time (ms).
    let render_frame = |world: &mut World, now: Time| {
        let (q, stamp) = world.latest.as_ref().map_or_else(|| (OBSERVATION.to_vec(), now), |(q, t, _)| (q.clone(), *t));
        let base_t_camera = world.arm.forward(&q).map(|hand| hand * ee_t_camera);
        // Counted as rendered, live: a status read between two frames says how many there were.
        stats.add("frames", 1);
        let noise_seed = world.noise_seed(&q);
        let (scene, frame_id, look) = (world.scene.clone(), mount.frame.clone(), world.look.clone());
        let (color, depth, info_pub, mask) = (&color, &depth, &info_pub, &mask);
        let started = Instant::now();
        async move {
            let base_t_camera = match base_t_camera {
                Ok(pose) => pose,
                Err(e) => {
                    warn!("{e}");
                    return (None, 0.0);
                }
            };
            let rendered = tokio::task::spawn_blocking(move || {
                camera_frame(&scene, &camera, &base_t_camera, &look, noise_seed, Header::new(stamp, &frame_id), threads)
            })
            .await;
            let ms = started.elapsed().as_secs_f64() * 1e3;
            let frame = match rendered {
                Ok(frame) => frame,
                Err(e) => {
                    warn!("rendering failed: {e}");
                    return (None, ms);
                }
            };
            // Calibration first: a node that pairs images has it when the pair completes.
            let sent = async {
                info_pub.put(&frame.info).await?;
                color.put(&frame.color).await?;
                depth.put(&frame.depth).await?;
                mask.put(&frame.mask).await
            };
            if let Err(e) = sent.await {
                warn!("{e}");
            }
            (Some(stamp), ms)
        }
    };
    loop {
        // Under simulated time, whether the arm answered the step (or went silent).
        let mut step_done = false;
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(js) = joints.recv() => {
                match world.joints(&js.msg) {
                    Err(reason) => { stats.count_rejected(format!("'{}': {reason}", js.key)); continue }
                    Ok(Some(o)) => {
                        let verdict = if o.success { "HELD" } else { "FAILED" };
                        info!("attempt {}: {verdict} {}: {}", o.attempt, o.object, o.reason);
                        stats.add(if o.success { "grasps_held" } else { "grasps_failed" }, 1);
                        if o.judged_by == JudgedBy::Physics {
                            stats.add(if o.judge_success == o.success { "verdicts_agreed" } else { "verdicts_disagreed" }, 1);
                        }
                        let msg = outcome_message(o, Header::new(clock.now(), BASE_LINK));
                        if let Err(e) = outcomes.put(&msg).await { warn!("{e}"); }
                    }
                    Ok(None) => {}
                }
                step_done = lockstep.joint_state(js.msg.header.stamp);
            }
            Some(g) = grippers.recv() => {
                world.tracker.command(FingerCommand { at_s: g.msg.header.stamp.as_secs_f64(), opening_m: g.msg.position, effort: g.msg.max_effort });
            }
            Some(p) = plans.recv() => lockstep.plan(p.msg.header.stamp, clock.now(), Instant::now()),
            Some(c) = candidates.recv() => lockstep.candidates(c.msg.header.stamp, Instant::now()),
            Some(request) = resets.recv() => {
                let seed = request.msg.use_seed.then_some(request.msg.seed);
                let description = world.reset(seed, clock.now());
                stats.add("resets", 1);
                if let Err(e) = scenes.put(&description).await { warn!("{e}"); }
                if let Err(e) = request.reply(&description).await { warn!("{e}"); }
            }
            _ = second.tick() => {
                if let Err(e) = scenes.put(&describe(&world.scene, world.tracker.attempts(), clock.now())).await {
                    warn!("{e}");
                }
                stats.set("render_ms", render_ms.round() as u64);
            }
            // The wall clock: a frame every period.
            now = frame_tick.tick(), if clock_source.is_none() => {
                reset_if_due(&mut world, now, &scenes, &stats).await;
                // A frame carries the stamp of the arm state it shows: with no newer state since
                // the last frame, another would carry the same stamp and other noise, and nothing
                // downstream could tell the two apart (perception pairs color and depth by stamp).
                if world.latest.as_ref().is_some_and(|(_, t, _)| Some(*t) <= last_stamp) {
                    stats.add("frames_waiting_for_arm", 1);
                } else if params.frames_while_moving || world.observing() {
                    let (stamp, ms) = render_frame(&mut world, now).await;
                    render_ms = ms;
                    last_stamp = stamp.or(last_stamp);
                }
            }
            // Simulated time: the lockstep's deadline.
            _ = tokio::time::sleep_until(lockstep.wake_at().into()), if clock_source.is_some() => {
                match lockstep.wake(clock.now(), Instant::now()) {
                    Wake::Advance(t) => {
                        clock_source.as_ref().expect("simulated time has a source").set(t);
                        if let Err(e) = clock_pub.put(&ugrasp_msgs::Clock { clock: t }).await { warn!("{e}"); }
                    }
                    Wake::ArmSilent { first } => {
                        if first {
                            warn!("no joint state from the arm within {} s of a step: going on without waiting for it", params.arm_timeout_s);
                            stats.add("steps_without_arm", 1);
                        }
                        step_done = true;
                    }
                    Wake::HoldTimedOut { frame, answered } => {
                        let why = if answered { "perception answered but no plan came" } else { "no answer from perception" };
                        stats.add("holds_timed_out", 1);
                        tracing::debug!("frame at {:.3}: {why}; time goes on", frame.as_secs_f64());
                    }
                }
            }
        }
        if !step_done {
            continue;
        }
        let now = clock.now();
        reset_if_due(&mut world, now, &scenes, &stats).await;
        if lockstep.step_done(now, Instant::now()) {
            let observing = world.observing();
            if !(params.frames_while_moving || observing) {
                continue;
            }
            let (stamp, ms) = render_frame(&mut world, now).await;
            render_ms = ms;
            if let Some(stamp) = stamp {
                lockstep.rendered(stamp, observing, Instant::now());
            }
        }
    }
    Ok(ctx)
}

/// The outcome as the world publishes it.
fn outcome_message(o: Outcome, header: Header) -> GraspOutcome {
    GraspOutcome {
        header,
        attempt: o.attempt,
        success: o.success,
        object: o.object,
        reason: o.reason,
        judged_by: o.judged_by.name().into(),
        judge_success: o.judge_success,
        judge_reason: o.judge_reason,
        lifted_m: o.lifted_m,
        slip_m: o.slip_m,
        contacts: o.contacts,
    }
}

/// Resets the scene when an outcome's reset is due, and says so on the scene topic.
async fn reset_if_due(
    world: &mut World,
    now: Time,
    scenes: &ugrasp_bus::Publisher<SceneDescription>,
    stats: &ugrasp_bus::NodeStats,
) {
    if let Some(description) = world.reset_if_due(now) {
        stats.add("resets", 1);
        if let Err(e) = scenes.put(&description).await {
            warn!("{e}");
        }
    }
}

/// Waits (wall time, at most `wait_for_s`) until every topic of `wait_for` has a subscriber.
async fn wait_for_graph(ctx: &NodeContext, params: &Params) {
    let deadline = Instant::now() + Duration::from_secs_f64(params.wait_for_s);
    loop {
        let mut missing = Vec::new();
        for path in &params.wait_for {
            if !ctx.bus.has_subscribers_on(path).await.unwrap_or(false) {
                missing.push(path.as_str());
            }
        }
        if missing.is_empty() {
            info!("simulated time starts: {} subscribed", params.wait_for.join(", "));
            return;
        }
        if Instant::now() >= deadline {
            warn!(
                "simulated time starts without subscribers on {} (waited {} s)",
                missing.join(", "),
                params.wait_for_s
            );
            return;
        }
        tokio::select! {
            _ = ctx.shutdown.wait() => return,
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(seed: u64) -> World {
        let params = Params { seed, ..Params::default() };
        let (scene, look) = params.scene_and_look(None, seed).unwrap();
        World {
            scene,
            ranges: None,
            look,
            tracker: AttemptTracker::new(Gripper::default()),
            arm: Jaco::new(IkConfig::default()).unwrap(),
            reset_at: None,
            latest: None,
            looks: HashMap::new(),
            params,
        }
    }

    #[test]
    fn the_mesh_kind_needs_a_world_with_meshes_and_draws_the_shipped_ones() {
        let params = |pairs: &[&str]| {
            let pairs: Vec<String> = pairs.iter().map(|p| p.to_string()).collect();
            ugrasp_bus::parse_params::<Params>(&pairs).and_then(|p| p.validate().map(|()| p))
        };
        let e = params(&["kinds=[\"mesh\"]"]).unwrap_err().to_string();
        assert!(e.contains("kinds") && e.contains("objects.meshes"), "{e}");
        let world = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/world/meshes.toml");
        let p = params(&["kinds=[\"mesh\", \"box\"]", &format!("world=\"{world}\"")]).unwrap();
        let ranges = p.ranges().unwrap();
        let names: std::collections::BTreeSet<String> = (0..40)
            .flat_map(|seed| p.scene_and_look(ranges.as_ref(), seed).unwrap().0.objects)
            .map(|o| o.name.rsplit_once('_').map_or(o.name.clone(), |(stem, _)| stem.to_owned()))
            .collect();
        assert_eq!(names, ["box", "bracket", "flask", "mallet"].map(String::from).into(), "{names:?}");
    }

    #[test]
    fn physics_settings_that_make_no_sense_are_refused_with_their_key() {
        let params = |pairs: &[&str]| {
            let pairs: Vec<String> = pairs.iter().map(|p| p.to_string()).collect();
            ugrasp_bus::parse_params::<Params>(&pairs).and_then(|p| p.validate().map(|()| p))
        };
        for (pair, key) in [
            ("physics.friction=[nan, 0.5]", "physics.friction"),
            ("physics.density_kg_m3=[1e9, 1e9]", "physics.density_kg_m3"),
            ("physics.restitution=[0.5, 0.1]", "physics.restitution"),
            ("physics.pad_friction=-1", "physics.pad_friction"),
        ] {
            let e = params(&[pair]).unwrap_err().to_string();
            assert!(e.contains(key), "{pair}: {e}");
        }
        let e = params(&["physics.mass=3"]).unwrap_err().to_string();
        assert!(e.contains("mass"), "{e}");
        let e = params(&["outcome=dice"]).unwrap_err().to_string();
        assert!(e.contains("outcome"), "{e}");
        // A dotted key sets one field and keeps the others' defaults.
        let p = params(&["physics.friction=[0.4, 0.6]", "outcome=judge"]).unwrap();
        assert_eq!(p.physics, PhysicsConfig { friction: [0.4, 0.6], ..PhysicsConfig::default() });
        let mut scene = Scene::random(&p.scene_config(None), 1);
        assert!(p.tracker(&mut scene).unwrap().physics().is_none());
        assert!(Params::default().tracker(&mut scene).unwrap().physics().is_some());
    }

    #[test]
    fn a_scenes_kth_look_from_a_pose_has_the_same_noise_whatever_came_before() {
        let elsewhere = [0.3, 3.5, 0.1, 1.2, 0.2, 4.0, 0.5];
        // One world takes frames of scene 7 from two poses, then goes on to scene 8; another
        // starts at scene 8: the same looks from the observation pose get the same noise.
        let mut busy = world(7);
        for _ in 0..5 {
            busy.noise_seed(&elsewhere);
        }
        let first_of_7 = busy.noise_seed(&OBSERVATION);
        busy.reset(None, Time::default());
        let mut fresh = world(8);
        let looks = |w: &mut World| (0..3).map(|_| w.noise_seed(&OBSERVATION)).collect::<Vec<_>>();
        let (a, b) = (looks(&mut busy), looks(&mut fresh));
        assert_eq!(a, b);
        // Each look has noise of its own, and another scene or pose others.
        assert!(a[0] != a[1] && a[1] != a[2] && a[0] != a[2], "{a:?}");
        assert!(!a.contains(&first_of_7));
        let mut moved = world(8);
        let nudged: Vec<f64> = OBSERVATION.iter().map(|q| q + 1e-3).collect();
        assert_ne!(moved.noise_seed(&nudged), b[0]);
    }

    #[test]
    fn a_randomized_world_draws_each_scenes_look_from_its_seed_and_a_bad_file_is_refused() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/world/randomized.toml");
        let p = Params { world: file.into(), ..Params::default() };
        p.validate().unwrap();
        let ranges = p.ranges().unwrap().expect("a world file");
        let looks: Vec<Look> = (0..6).map(|seed| p.scene_and_look(Some(&ranges), seed).unwrap().1).collect();
        // The same seed, the same look; other seeds other lights, tables and depth models.
        assert_eq!(looks[2], p.scene_and_look(Some(&ranges), 2).unwrap().1);
        assert!(looks.windows(2).all(|w| w[0] != w[1]));
        let models: std::collections::BTreeSet<&str> = looks.iter().map(|l| l.depth_model.as_str()).collect();
        assert!(models.len() >= 2, "{models:?}");
        // The same objects where the fixed world puts them, under another look.
        let (randomized, _) = p.scene_and_look(Some(&ranges), 4).unwrap();
        let (fixed, look) = Params::default().scene_and_look(None, 4).unwrap();
        let poses = |s: &Scene| s.objects.iter().map(|o| (o.name.clone(), o.pose)).collect::<Vec<_>>();
        assert_eq!(poses(&randomized), poses(&fixed));
        assert_ne!(randomized.table, fixed.table);
        assert_eq!((look.depth_model.as_str(), look.lighting.lights.len(), look.image.is_none()), ("sr300", 1, true));
        // A file that does not exist, or a range out of bounds, is refused with what and where.
        let missing = Params { world: "config/world/none.toml".into(), ..Params::default() };
        let e = format!("{:#}", missing.validate().unwrap_err());
        assert!(e.contains("world") && e.contains("none.toml"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, "[lights]\ncount = [3, 1]\n").unwrap();
        let e =
            format!("{:#}", Params { world: bad.display().to_string(), ..Params::default() }.validate().unwrap_err());
        assert!(e.contains("bad.toml") && e.contains("lights.count"), "{e}");
        let e = format!("{:#}", Params { depth_sensor: "lidar".into(), ..Params::default() }.validate().unwrap_err());
        assert!(e.contains("depth_sensor") && e.contains("lidar"), "{e}");
    }
}
