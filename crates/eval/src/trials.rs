//! Closed-loop grasp trials in the simulated world through the live graph's own nodes and
//! messages (no second implementation of the loop), on simulated time with the world holding
//! time while each frame is planned on, so a seed's trials repeat; and grasp generations on one
//! static observation (the paper's RGG).

use std::path::Path;
use std::time::Duration;

use serde::Serialize;
use ugrasp_bus::{Namespace, Shutdown};
use ugrasp_grasp_loop::{CycleConfig, CycleReport};
use ugrasp_launch::{free_port, run_graph_with_cycles, NodeKind, NodeSpec};

/// A test set: which objects the world draws, one per scene, at a random pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TestSet {
    /// Its name in reports.
    pub name: &'static str,
    /// The world's object kinds.
    pub kinds: &'static [&'static str],
    /// What it stands for in the paper.
    pub stands_for: &'static str,
    /// The camera's tilt from looking straight down (deg).
    pub pitch_deg: f64,
}

/// The sets shaped like the paper's: adversarial unions, everyday primitives, and the bottle
/// set seen at the paper's three pitches.
/// Then the families beyond the paper's, which no shipped model was trained on: procedural
/// convex shapes, two-part tools and hollow shapes.
pub const TEST_SETS: [TestSet; 8] = [
    TestSet {
        name: "adversarial",
        kinds: &["adversarial"],
        stands_for: "Dex-Net 2.0's 3D-printed adversarial objects",
        pitch_deg: 0.0,
    },
    TestSet {
        name: "household",
        kinds: &["box", "cylinder", "sphere"],
        stands_for: "the household objects",
        pitch_deg: 0.0,
    },
    TestSet { name: "bottles", kinds: &["bottle"], stands_for: "the bottle set, pitch 0°", pitch_deg: 0.0 },
    TestSet { name: "bottles-22.5", kinds: &["bottle"], stands_for: "the bottle set, pitch 22.5°", pitch_deg: 22.5 },
    TestSet { name: "bottles-45", kinds: &["bottle"], stands_for: "the bottle set, pitch 45°", pitch_deg: 45.0 },
    TestSet {
        name: "shapes",
        kinds: &["hull", "superquadric", "capsule", "extrusion"],
        stands_for: "no paper set: random hulls, superquadrics, capsules, extrusions",
        pitch_deg: 0.0,
    },
    TestSet { name: "tools", kinds: &["tool"], stands_for: "no paper set: T- and L-shaped tools", pitch_deg: 0.0 },
    TestSet { name: "hollow", kinds: &["mug", "bowl"], stands_for: "no paper set: mugs and bowls", pitch_deg: 0.0 },
];

/// What one evaluation run tries.
#[derive(Debug, Clone)]
pub struct TrialPlan {
    /// The network (`models/NAME.safetensors`): perception's `weights`.
    pub weights: String,
    /// Perception's post-processing; its other parameters keep their defaults.
    pub post: ugrasp_model::PostParams,
    /// The planner's pose option: `viewpoint` or `surface-normal`.
    pub orientation: String,
    /// The set.
    pub set: TestSet,
    /// Trials.
    pub trials: u32,
    /// Seed of the first scene (each trial takes the next).
    pub seed: u64,
    /// Who decides whether a grasp held: the world's `outcome`, `physics` or `judge`.
    pub outcome: String,
    /// Longest a trial may take (simulated s).
    pub trial_timeout_s: f64,
}

/// One trial's row of the CSV.
#[derive(Debug, Clone, Serialize)]
pub struct TrialRow {
    /// The network.
    pub model: String,
    /// Pose option.
    pub orientation: String,
    /// Test set.
    pub set: &'static str,
    /// Seed of the trial's scene.
    pub seed: u64,
    /// Trial number within its run, from 1.
    pub trial: u32,
    /// The object closed on (or in the way).
    pub object: String,
    /// Held after the lift.
    pub success: bool,
    /// The chosen grasp's pixel, angle (deg), opening (px) and quality, where one was planned.
    pub u: Option<f32>,
    /// Row.
    pub v: Option<f32>,
    /// Angle (deg).
    pub angle_deg: Option<f32>,
    /// Opening (px).
    pub width_px: Option<f32>,
    /// Quality.
    pub quality: Option<f32>,
    /// Raw frame received → grasp output (s, wall).
    pub perception_s: Option<f64>,
    /// The whole cycle, move to outcome (s of simulated time).
    pub total_s: Option<f64>,
    /// The outcome's reason (or why the trial stopped short).
    pub reason: String,
    /// Where physics decided: the geometric judge's verdict on the same attempt.
    pub judge_success: Option<bool>,
    /// And its reason.
    pub judge_reason: Option<String>,
}

impl TrialRow {
    fn new(plan: &TrialPlan, r: &CycleReport) -> Self {
        let c = r.chosen.as_ref();
        Self {
            model: model_name(&plan.weights),
            orientation: plan.orientation.clone(),
            set: plan.set.name,
            seed: plan.seed + u64::from(r.attempt) - 1,
            trial: r.attempt,
            object: r.object.clone(),
            success: r.success,
            u: c.map(|c| c.u),
            v: c.map(|c| c.v),
            angle_deg: c.map(|c| c.angle.to_degrees()),
            width_px: c.map(|c| c.width_px),
            quality: c.map(|c| c.quality),
            perception_s: r.stages[2],
            total_s: r.stages[5],
            reason: r.reason.clone(),
            judge_success: r.judge.as_ref().map(|(held, _)| *held),
            judge_reason: r.judge.as_ref().map(|(_, why)| why.clone()),
        }
    }
}

/// A model's name from its weights path.
pub fn model_name(weights: &str) -> String {
    Path::new(weights).file_stem().map_or_else(|| weights.to_owned(), |s| s.to_string_lossy().into_owned())
}

/// Grasp generations on one static observation, and a picture of the first.
#[derive(Debug, Clone)]
pub struct Generations {
    /// Each draw's top grasp: centre u, v (px) and angle (rad), `None` where none came.
    pub picks: Vec<Option<(f64, f64, f64)>>,
    /// The first draw as the paper's Fig. 5 shows it: the image with the top grasp beside the
    /// Q map (rgb8, width × height).
    pub picture: Option<(Vec<u8>, usize, usize)>,
}

/// `n` grasp generations on one static observation of scene `seed` of `set` from the
/// observation pose, each under a fresh draw of the sensor's noise, through perception's own
/// detector running `weights` with the plan's other perception parameters.
pub fn grasp_generations(plan: &TrialPlan, n: usize) -> anyhow::Result<Generations> {
    use ugrasp_msgs::{CameraInfo, Header, Image, Time};
    use ugrasp_sim::{render, DepthSensor, ObjectKind, Scene, SceneConfig};
    let (set, seed) = (&plan.set, plan.seed);
    let params = perception_params(plan);
    let detector = ugrasp_perception::Detector::new(&params.weights(), params.post(), candle_core::Device::Cpu)?;
    let kinds = set.kinds.iter().filter_map(|k| ObjectKind::from_name(k)).collect();
    let scene = Scene::random(&SceneConfig { objects: [1, 1], kinds, ..SceneConfig::default() }, seed);
    let camera = ugrasp_robot::Camera::shipped()?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    // From the set's own viewpoint (the bottles' pitched views too).
    let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default())?;
    let mount = ugrasp_robot::CameraMount::shipped()?;
    let q = ugrasp_robot::observation_at_pitch(&arm, &mount, set.pitch_deg)?;
    let view = render(&scene, &camera, &(arm.forward(&q)? * mount.ee_t_camera()), threads);
    let header = Header::new(Time::from_nanos(1), &ugrasp_robot::CameraMount::shipped()?.frame);
    let (w, h) = (camera.width, camera.height);
    let color = Image::from_rgb8(header.clone(), w, h, view.color.clone());
    let info = CameraInfo::pinhole(header.clone(), w, h, camera.fx, camera.fy, camera.cx, camera.cy);
    let sensor = DepthSensor::default();
    let mut picture = None;
    let picks = (0..n as u64)
        .map(|k| {
            let depth = Image::from_depth_m(header.clone(), w, h, &sensor.measure(&view, seed.rotate_left(32) ^ k));
            let d = detector.detect(&color, &depth, &info).ok()?;
            let top = d.grasps.first().map(|g| {
                ugrasp_data::GraspRect::from_grasp(
                    f64::from(g.u),
                    f64::from(g.v),
                    f64::from(g.angle),
                    f64::from(g.width_px),
                )
            });
            if picture.is_none() {
                let (w, h) = (w as usize, h as usize);
                let px = ugrasp_data::overlay::draw_q_overlay(
                    &view.color,
                    w,
                    h,
                    &d.prepared.crop,
                    &d.maps.q,
                    &[],
                    top.as_ref().map(|r| (r, true)),
                );
                picture = Some((px, 2 * w, h));
            }
            d.grasps.first().map(|g| (f64::from(g.u), f64::from(g.v), f64::from(g.angle)))
        })
        .collect();
    Ok(Generations { picks, picture })
}

/// Perception's parameters in a plan's runs: its `weights` and the plan's post-processing.
fn perception_params(plan: &TrialPlan) -> ugrasp_perception::Params {
    ugrasp_perception::Params { weights: plan.weights.clone(), post: plan.post, ..Default::default() }
}

/// The planner's pose option of a name, as its parameters spell it (`viewpoint`, `surface-normal`).
pub(crate) fn pose_option(name: &str) -> anyhow::Result<ugrasp_robot::Orientation> {
    toml::Value::String(name.to_owned()).try_into().map_err(|e| anyhow::anyhow!("pose option `{name}`: {e}"))
}

/// A node's typed parameters as the launch table its process reads back (`--param` each key).
fn table<P: Serialize>(params: &P) -> anyhow::Result<toml::Table> {
    toml::Table::try_from(params).map_err(|e| anyhow::anyhow!("the evaluation's node parameters: {e}"))
}

/// The graph of one run: router, world (one object per scene, simulated time held for each
/// plan, as fast as the nodes go), arm, perception, normals, planner.
fn graph(plan: &TrialPlan, observation: &[f64; ugrasp_robot::DOF], port: u16) -> anyhow::Result<Vec<NodeSpec>> {
    let node = |name: &str, kind: NodeKind, params: toml::Table| NodeSpec::on_loopback(name, kind, params, port, true);
    let world = ugrasp_sim_world::Params {
        rate_hz: 10.0,
        frames_while_moving: false,
        seed: plan.seed,
        objects: [1, 1],
        kinds: plan.set.kinds.iter().map(|k| (*k).to_owned()).collect(),
        hold_for_plan: true,
        real_time_factor: 0.0,
        outcome: plan.outcome.clone(),
        ..Default::default()
    };
    let arm = ugrasp_arm_driver::Params {
        start: ugrasp_arm_driver::StartPose::Joints(observation.to_vec()),
        ..Default::default()
    };
    let planner = ugrasp_planner::Params { orientation: pose_option(&plan.orientation)?, ..Default::default() };
    Ok(vec![
        node("router", NodeKind::Router, toml::Table::new()),
        node("world", NodeKind::SimWorld, table(&world)?),
        node("arm", NodeKind::ArmDriver, table(&arm)?),
        node("perception", NodeKind::Perception, table(&perception_params(plan))?),
        node("normals", NodeKind::NormalEst, toml::Table::new()),
        node("planner", NodeKind::Planner, table(&planner)?),
    ])
}

/// Runs one plan's trials on a graph of its own; returns a row per trial.
pub async fn run_trials(plan: &TrialPlan, shutdown: &Shutdown) -> anyhow::Result<Vec<TrialRow>> {
    let port = free_port()?;
    let namespace = Namespace::new(&format!("ugrasp/eval{port}")).map_err(anyhow::Error::msg)?;
    let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default())?;
    let observation =
        ugrasp_robot::observation_at_pitch(&arm, &ugrasp_robot::CameraMount::shipped()?, plan.set.pitch_deg)?;
    let nodes = graph(plan, &observation, port)?;
    let config = CycleConfig {
        attempts: plan.trials,
        timeout: Duration::from_secs_f64(plan.trial_timeout_s),
        max_failed_plans: 20,
        observation,
    };
    let mut print = |r: &CycleReport| println!("[attempts] {}", r.line(config.attempts));
    let (outcomes, reports) =
        run_graph_with_cycles(nodes, &namespace, &config, shutdown, Duration::from_secs(120), &mut print).await?;
    let Some(reports) = reports else {
        let failed: Vec<String> =
            outcomes.iter().filter(|o| o.failed).map(|o| format!("{} ({})", o.name, o.exit)).collect();
        anyhow::bail!("the evaluation's graph ended before its trials: {}", failed.join(", "));
    };
    Ok(reports.iter().map(|r| TrialRow::new(plan, r)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_node_gets_the_plans_parameters_typed() {
        let post = ugrasp_model::PostParams {
            width_over_q: Some(false),
            views: ugrasp_model::Views::Dihedral,
            border: 7,
            ..Default::default()
        };
        let plan = TrialPlan {
            weights: "models/full.safetensors".into(),
            post,
            orientation: "surface-normal".into(),
            set: TEST_SETS[0],
            trials: 1,
            seed: 1000,
            outcome: "judge".into(),
            trial_timeout_s: 1.0,
        };
        let nodes = graph(&plan, &[0.5; ugrasp_robot::DOF], 7447).unwrap();
        // Each node reads its table back as the process does: through `--param KEY=VALUE`.
        fn read<P: serde::de::DeserializeOwned>(nodes: &[NodeSpec], kind: NodeKind) -> P {
            let node = nodes.iter().find(|n| n.kind == kind).expect("the node");
            let args: Vec<String> =
                node.params.iter().map(|(k, v)| format!("{k}={}", ugrasp_bus::param_value(v))).collect();
            ugrasp_bus::parse_params(&args).unwrap()
        }
        let perception: ugrasp_perception::Params = read(&nodes, NodeKind::Perception);
        assert_eq!(perception.weights, "models/full.safetensors");
        assert_eq!(perception.post, post, "the plan's post-processing reaches the node whole");
        let world: ugrasp_sim_world::Params = read(&nodes, NodeKind::SimWorld);
        assert_eq!((world.seed, world.objects, world.kinds.clone()), (1000, [1, 1], vec!["adversarial".to_owned()]));
        assert!(world.hold_for_plan && world.real_time_factor == 0.0 && !world.frames_while_moving);
        assert_eq!(world.outcome, "judge", "the plan's verdict reaches the world");
        let arm: ugrasp_arm_driver::Params = read(&nodes, NodeKind::ArmDriver);
        assert_eq!(arm.start, ugrasp_arm_driver::StartPose::Joints(vec![0.5; ugrasp_robot::DOF]));
        let planner: ugrasp_planner::Params = read(&nodes, NodeKind::Planner);
        assert_eq!(planner.orientation, ugrasp_robot::Orientation::SurfaceNormal);
        let bad = TrialPlan { orientation: "sideways".into(), ..plan };
        assert!(graph(&bad, &[0.0; ugrasp_robot::DOF], 7447).unwrap_err().to_string().contains("sideways"));
    }
}
