//! The closed-loop evaluation: grasp trials in the simulated world through the live graph's own
//! nodes and messages (no second implementation of the loop), on simulated time with the world
//! holding time while each frame is planned on, so a seed's trials repeat; and the paper's
//! figures from them: SR, RGR and PT.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;
use ugrasp_bus::{Namespace, Shutdown};

use ugrasp_grasp_loop::{CycleConfig, CycleReport};

use crate::launch::{run_graph_with_cycles, NodeSpec};
use crate::node_kinds::NodeKind;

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
pub const TEST_SETS: [TestSet; 5] = [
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
];

/// What one evaluation run tries.
#[derive(Debug, Clone)]
pub struct TrialPlan {
    /// The network (`models/NAME.safetensors`): perception's `weights`.
    pub weights: String,
    /// Perception's other parameters (its post-processing); the rest keep perception's defaults.
    pub perception: toml::Table,
    /// The planner's pose option: `viewpoint` or `surface-normal`.
    pub orientation: String,
    /// The set.
    pub set: TestSet,
    /// Trials.
    pub trials: u32,
    /// Seed of the first scene (each trial takes the next).
    pub seed: u64,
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
    /// The judge's reason (or why the trial stopped short).
    pub reason: String,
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
            reason: r.reason.clone(),
        }
    }
}

/// A model's name from its weights path.
pub fn model_name(weights: &str) -> String {
    Path::new(weights).file_stem().map_or_else(|| weights.to_owned(), |s| s.to_string_lossy().into_owned())
}

/// The figures of one run (a model, a pose option, a set).
#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    /// Trials run.
    pub trials: usize,
    /// Held.
    pub held: usize,
    /// SR: held / trials.
    pub sr: f64,
    /// RGR: trials whose chosen grasp had Q > 0.5 and held, / trials.
    pub rgr: f64,
    /// PT median (s).
    pub pt_median_s: Option<f64>,
    /// PT 90th percentile (s).
    pub pt_p90_s: Option<f64>,
}

/// The value at quantile `q` (nearest rank) of `values`.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

/// SR, RGR and PT of a run's rows.
pub fn figures(rows: &[TrialRow]) -> Figures {
    let trials = rows.len();
    let held = rows.iter().filter(|r| r.success).count();
    let reliable = rows.iter().filter(|r| r.success && r.quality.is_some_and(|q| q > 0.5)).count();
    let pt: Vec<f64> = rows.iter().filter_map(|r| r.perception_s).collect();
    let share = |n: usize| if trials == 0 { 0.0 } else { n as f64 / trials as f64 };
    Figures {
        trials,
        held,
        sr: share(held),
        rgr: share(reliable),
        pt_median_s: quantile(&pt, 0.5),
        pt_p90_s: quantile(&pt, 0.9),
    }
}

/// RGG: how far the top grasp of one static observation moves over fresh draws of the depth
/// sensor's noise (holes and axial noise; the color image and the arm stay still).
#[derive(Debug, Clone, Serialize)]
pub struct Repeatability {
    /// Draws (grasp generations).
    pub generations: usize,
    /// Of those, the ones that gave a grasp.
    pub found: usize,
    /// Mean squared distance of the grasp centre from its mean (px² of the 640×480 image):
    /// the RGG figure.
    pub position_var_px2: f64,
    /// Circular standard deviation of the grasp angle (deg), on the doubled angle so that
    /// ±90° are one.
    pub angle_std_deg: f64,
}

/// The spread of `picks` (centre u, v in px and angle in rad; `None` where no grasp came).
pub fn repeatability(picks: &[Option<(f64, f64, f64)>]) -> Repeatability {
    let found: Vec<(f64, f64, f64)> = picks.iter().flatten().copied().collect();
    let n = found.len().max(1) as f64;
    let (mu, mv) = (found.iter().map(|p| p.0).sum::<f64>() / n, found.iter().map(|p| p.1).sum::<f64>() / n);
    let position_var_px2 = found.iter().map(|p| (p.0 - mu).powi(2) + (p.1 - mv).powi(2)).sum::<f64>() / n;
    let (c, s) = (
        found.iter().map(|p| (2.0 * p.2).cos()).sum::<f64>() / n,
        found.iter().map(|p| (2.0 * p.2).sin()).sum::<f64>() / n,
    );
    let r = c.hypot(s).clamp(1e-12, 1.0);
    let angle_std_deg = ((-2.0 * r.ln()).sqrt() / 2.0).to_degrees();
    Repeatability { generations: picks.len(), found: found.len(), position_var_px2, angle_std_deg }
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
    use ugrasp_sim_world::{render, DepthSensor, ObjectKind, Scene, SceneConfig};
    let (set, seed) = (&plan.set, plan.seed);
    let params: ugrasp_perception::Params = toml::Value::Table(perception_params(plan))
        .try_into()
        .map_err(|e| anyhow::anyhow!("the evaluation's perception parameters: {e}"))?;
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

/// The kind of an object from its scene name (`box_2` → `box`).
fn kind_of(object: &str) -> &str {
    object.rsplit_once('_').map_or(object, |(k, _)| k)
}

/// The paper's Table I laid out for this run: a row per model and pose option, SR (RGR) per
/// set, RGG per set, PT over all the model's trials. Empty for fewer than two models.
fn ablation_table(rows: &[TrialRow], rgg: &[(String, &'static str, Repeatability)]) -> String {
    let models = first_seen(rows, |r| r.model.clone());
    if models.len() < 2 {
        return String::new();
    }
    let sets = first_seen(rows, |r| r.set);
    let mut out = String::from(
        "\n## Table I: the ablation\n\nSR (RGR) per set, a row per model and pose option, on the same scenes; RGG \
         (px²) of each set's static observation; PT median over all the model's trials. The paper's Table I \
         compares the same variants (baseline, +confidence net, +background module, full) on its adversarial \
         set.\n\n| model | pose |",
    );
    for set in &sets {
        out.push_str(&format!(" {set} |"));
    }
    for set in &sets {
        out.push_str(&format!(" RGG {set} |"));
    }
    out.push_str(" PT median |\n|---|---|");
    out.push_str(&"---|".repeat(2 * sets.len() + 1));
    out.push('\n');
    for (model, orientation) in first_seen(rows, |r| (r.model.clone(), r.orientation.clone())) {
        out.push_str(&format!("| {model} | {orientation} |"));
        for set in &sets {
            let of: Vec<TrialRow> = rows
                .iter()
                .filter(|r| r.model == model && r.orientation == orientation && r.set == *set)
                .cloned()
                .collect();
            let cell = if of.is_empty() {
                "–".to_owned()
            } else {
                let f = figures(&of);
                format!("{} ({})", pct(f.sr), pct(f.rgr))
            };
            out.push_str(&format!(" {cell} |"));
        }
        for set in &sets {
            let cell = rgg
                .iter()
                .find(|(m, s, _)| *m == model && s == set)
                .filter(|(_, _, r)| r.found > 0)
                .map_or("–".to_owned(), |(_, _, r)| format!("{:.2}", r.position_var_px2));
            out.push_str(&format!(" {cell} |"));
        }
        let all: Vec<TrialRow> =
            rows.iter().filter(|r| r.model == model && r.orientation == orientation).cloned().collect();
        out.push_str(&format!(" {} |\n", ms(figures(&all).pt_median_s)));
    }
    out
}

/// The distinct keys of `rows`, in the order they first appear.
fn first_seen<K: PartialEq>(rows: &[TrialRow], key: impl Fn(&TrialRow) -> K) -> Vec<K> {
    let mut keys = Vec::new();
    for r in rows {
        let k = key(r);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys
}

/// A bar chart of the success rate per object kind, a bar per model and pose option (PNG).
pub fn success_chart(rows: &[TrialRow], file: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    ugrasp_train::plot::fonts();
    let mut kinds: Vec<&str> = rows.iter().filter(|r| !r.object.is_empty()).map(|r| kind_of(&r.object)).collect();
    kinds.sort_unstable();
    kinds.dedup();
    let runs = first_seen(rows, |r| (r.model.clone(), r.orientation.clone()));
    let (w, h) = (900u32, 420u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: drawing: {e}", file.display());
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let per = runs.len() + 1;
        let slots = (kinds.len() * per).max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption("grasps held per object kind", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..slots, 0f64..105f64)
            .map_err(|e| err(&e))?;
        let kind_names = kinds.clone();
        let centre = runs.len() / 2;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(kinds.len().max(1) * per + 1)
            .x_label_formatter(&|x| {
                let slot = x.round() as usize;
                if slot % per == centre {
                    kind_names.get(slot / per).map_or(String::new(), |k| (*k).to_owned())
                } else {
                    String::new()
                }
            })
            .y_desc("held (%)")
            .draw()
            .map_err(|e| err(&e))?;
        for (ri, (model, orientation)) in runs.iter().enumerate() {
            let colour = Palette99::pick(ri).to_rgba();
            let bars: Vec<Rectangle<(f64, f64)>> = kinds
                .iter()
                .enumerate()
                .filter_map(|(ki, kind)| {
                    let of: Vec<&TrialRow> = rows
                        .iter()
                        .filter(|r| &r.model == model && &r.orientation == orientation && kind_of(&r.object) == *kind)
                        .collect();
                    if of.is_empty() {
                        return None;
                    }
                    let sr = 100.0 * of.iter().filter(|r| r.success).count() as f64 / of.len() as f64;
                    let x = (ki * per + ri) as f64;
                    Some(Rectangle::new([(x + 0.1, 0.0), (x + 0.9, sr)], colour.filled()))
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(|e| err(&e))?
                .label(format!("{model} ({orientation})"))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    ugrasp_data::codec::write_rgb8(file, w as usize, h as usize, &buf)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
}

/// A free TCP port on the loopback.
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Perception's parameters in a plan's runs: its `weights` and the plan's others.
fn perception_params(plan: &TrialPlan) -> toml::Table {
    let mut params = plan.perception.clone();
    params.insert("weights".into(), plan.weights.clone().into());
    params
}

/// The graph of one run: router, world (one object per scene, simulated time held for each
/// plan, as fast as the nodes go), arm, perception, normals, planner.
fn graph(plan: &TrialPlan, observation: &[f64; ugrasp_robot::DOF], port: u16) -> Vec<NodeSpec> {
    let node = |name: &str, kind: NodeKind, params: toml::Table| NodeSpec::on_loopback(name, kind, params, port, true);
    let table = |text: &str| -> toml::Table { text.parse().expect("the evaluation's own parameters parse") };
    let kinds: Vec<String> = plan.set.kinds.iter().map(|k| format!("\"{k}\"")).collect();
    vec![
        node("router", NodeKind::Router, toml::Table::new()),
        node(
            "world",
            NodeKind::SimWorld,
            table(&format!(
                "rate_hz = 10.0\nseed = {}\nobjects = [1, 1]\nkinds = [{}]\nhold_for_plan = true\nreal_time_factor = 0.0",
                plan.seed,
                kinds.join(", ")
            )),
        ),
        node("arm", NodeKind::ArmDriver, table(&format!("start = {:?}", observation.to_vec()))),
        node("perception", NodeKind::Perception, perception_params(plan)),
        node("normals", NodeKind::NormalEst, toml::Table::new()),
        node("planner", NodeKind::Planner, table(&format!("orientation = {:?}", plan.orientation))),
    ]
}

/// Runs one plan's trials on a graph of its own; returns a row per trial.
pub async fn run_trials(plan: &TrialPlan, shutdown: &Shutdown) -> anyhow::Result<Vec<TrialRow>> {
    let port = free_port()?;
    let namespace = Namespace::new(&format!("ugrasp/eval{port}")).map_err(anyhow::Error::msg)?;
    let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default())?;
    let observation =
        ugrasp_robot::observation_at_pitch(&arm, &ugrasp_robot::CameraMount::shipped()?, plan.set.pitch_deg)?;
    let nodes = graph(plan, &observation, port);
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

/// Writes `rows` to `file` as CSV, a header from their fields.
pub fn write_rows<R: Serialize>(file: &Path, rows: &[R]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(file).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    for r in rows {
        w.serialize(r).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    }
    w.flush().map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(())
}

/// A share as a percentage.
fn pct(x: f64) -> String {
    format!("{:.0} %", 100.0 * x)
}

/// Seconds as milliseconds, or a dash.
fn ms(x: Option<f64>) -> String {
    x.map_or("–".into(), |s| format!("{:.0} ms", s * 1e3))
}

/// The paper's Table II (adversarial set), quoted as published: method, SR, RGR, planning time.
const PUBLISHED: [(&str, &str, &str, &str); 4] = [
    ("GQ-CNN (published)", "80 %", "43 %", "800 ms (GTX 1080)"),
    ("GG-CNN (published)", "84 ± 8 %", "–", "19 ms (GTX 1070)"),
    ("UG-Net V3 baseline (published)", "79 ± 2 %", "80 ± 1 %", "28 ms (GTX 1080 Ti)"),
    ("UG-Net V3 best (published)", "95 ± 1 %", "97 ± 1 %", "32 ms (GTX 1080 Ti)"),
];

/// The markdown report: per run (model × pose option × set) SR, RGR and PT, per model and set
/// the RGG, with the command and the trials' file.
pub fn report(rows: &[TrialRow], rgg: &[(String, &'static str, Repeatability)], command: &str, csv: &Path) -> String {
    let runs = first_seen(rows, |r| (r.model.clone(), r.orientation.clone(), r.set));
    let run_figures = |model: &str, orientation: &str, set: &str| {
        let of: Vec<TrialRow> =
            rows.iter().filter(|r| r.model == model && r.orientation == orientation && r.set == set).cloned().collect();
        figures(&of)
    };
    let mut out = String::new();
    out.push_str("# Closed-loop evaluation\n\n");
    out.push_str(&format!("Command: `{command}`. Every trial: `{}`.\n\n", csv.display()));
    out.push_str(
        "Each trial is a fresh scene of one object of the set at a random pose, tried once, on simulated time \
         with the world holding time while each frame is planned on. SR: held / trials. RGR: trials whose chosen \
         grasp had Q > 0.5 and held / trials. PT: raw frame received → grasp output (wall clock), median and \
         90th percentile.\n\n",
    );
    out.push_str(
        "| model | pose | set | trials | SR | RGR | PT median | PT p90 |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (model, orientation, set) in &runs {
        let f = run_figures(model, orientation, set);
        out.push_str(&format!(
            "| {model} | {orientation} | {set} | {} | {} ({}/{}) | {} | {} | {} |\n",
            f.trials,
            pct(f.sr),
            f.held,
            f.trials,
            pct(f.rgr),
            ms(f.pt_median_s),
            ms(f.pt_p90_s)
        ));
    }
    out.push_str(&ablation_table(rows, rgg));
    out.push_str(&failure_table(rows));
    if !rgg.is_empty() {
        out.push_str(
            "\n## RGG: repeatability of one static observation\n\nThe top grasp of one scene of the set, seen from the \
             observation pose, over fresh draws of the depth sensor's noise: the mean squared distance of its centre \
             from their mean (px² of the 640×480 image; the paper's RGG), and the angle's circular standard deviation.\n\n\
             | model | set | generations | with a grasp | RGG (px²) | angle σ |\n|---|---|---|---|---|---|\n",
        );
        for (model, set, r) in rgg {
            let (rgg, sigma) = if r.found == 0 {
                ("–".to_owned(), "–".to_owned())
            } else {
                (format!("{:.2}", r.position_var_px2), format!("{:.1}°", r.angle_std_deg))
            };
            out.push_str(&format!("| {model} | {set} | {} | {} | {rgg} | {sigma} |\n", r.generations, r.found));
        }
    }
    out.push_str("\n## Against the paper's Table II (adversarial set)\n\n");
    out.push_str(
        "The published figures are the paper's, on real objects and a real arm; ours are this implementation's \
                  in its simulated world, on the CPU this ran on.\n\n",
    );
    out.push_str("| method | SR | RGR | PT |\n|---|---|---|---|\n");
    for (method, sr, rgr, pt) in PUBLISHED {
        out.push_str(&format!("| {method} | {sr} | {rgr} | {pt} |\n"));
    }
    for (model, orientation, set) in runs.iter().filter(|r| r.2 == "adversarial") {
        let f = run_figures(model, orientation, set);
        out.push_str(&format!(
            "| ugrasp {model} ({orientation}, {} trials) | {} | {} | {} median |\n",
            f.trials,
            pct(f.sr),
            pct(f.rgr),
            ms(f.pt_median_s)
        ));
    }
    out
}

/// Why a trial failed, from its reason (the world's judge and the grasp loop word each cause
/// one way): the causes in the order the report lists them.
pub const FAILURE_CAUSES: [(&str, &str); 9] = [
    ("slips: a contact is", "slipped (a contact outside the friction cone)"),
    ("on the way down", "the fingers hit something on the way down"),
    ("wide along the closing line", "wider than the opening"),
    ("crosses no object", "closed on nothing"),
    ("close on two objects", "closed on two objects"),
    ("could be planned", "no candidate could be planned"),
    ("no candidates", "no candidate could be planned"),
    ("without a grasp outcome", "the arm refused or aborted the trajectory"),
    ("timed out", "timed out"),
];

/// The cause of a failed trial's `reason` ([`FAILURE_CAUSES`]), "other" if none fits.
pub fn failure_cause(reason: &str) -> &'static str {
    FAILURE_CAUSES.iter().find(|(pattern, _)| reason.contains(pattern)).map_or("other", |(_, cause)| cause)
}

/// The table of why grasps failed: a row per model and pose option, a column per cause seen.
fn failure_table(rows: &[TrialRow]) -> String {
    let failed: Vec<&TrialRow> = rows.iter().filter(|r| !r.success).collect();
    if failed.is_empty() {
        return String::new();
    }
    let mut causes: Vec<&'static str> = Vec::new();
    for (_, cause) in FAILURE_CAUSES.iter().copied().chain(std::iter::once(("", "other"))) {
        if !causes.contains(&cause) && failed.iter().any(|r| failure_cause(&r.reason) == cause) {
            causes.push(cause);
        }
    }
    let mut out = String::from(
        "\n## Why grasps failed\n\nFailed trials by cause (the judge's or the loop's reason; every reason is in the CSV), \
         over all sets.\n\n| model | pose | failed |",
    );
    for c in &causes {
        out.push_str(&format!(" {c} |"));
    }
    out.push_str(&format!("\n|---|---|---|{}\n", "---|".repeat(causes.len())));
    for (model, orientation) in first_seen(rows, |r| (r.model.clone(), r.orientation.clone())) {
        let of: Vec<&&TrialRow> = failed.iter().filter(|r| r.model == model && r.orientation == orientation).collect();
        out.push_str(&format!("| {model} | {orientation} | {} |", of.len()));
        for c in &causes {
            out.push_str(&format!(" {} |", of.iter().filter(|r| failure_cause(&r.reason) == *c).count()));
        }
        out.push('\n');
    }
    out
}

/// Where the evaluation writes: `DIR/trials.csv`, `DIR/report.md`.
pub fn outputs(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join("trials.csv"), dir.join("report.md"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(success: bool, quality: Option<f32>, pt: Option<f64>) -> TrialRow {
        TrialRow {
            model: "full".into(),
            orientation: "viewpoint".into(),
            set: "household",
            seed: 1,
            trial: 1,
            object: "box_1".into(),
            success,
            u: None,
            v: None,
            angle_deg: None,
            width_px: None,
            quality,
            perception_s: pt,
            reason: String::new(),
        }
    }

    #[test]
    fn the_perception_node_gets_the_plans_post_processing() {
        let mut perception = toml::Table::new();
        perception.insert("width_over_q".into(), false.into());
        perception.insert("views".into(), "dihedral".into());
        let plan = TrialPlan {
            weights: "models/full.safetensors".into(),
            perception,
            orientation: "viewpoint".into(),
            set: TEST_SETS[0],
            trials: 1,
            seed: 1,
            trial_timeout_s: 1.0,
        };
        let nodes = graph(&plan, &[0.0; ugrasp_robot::DOF], 7447);
        let node = nodes.iter().find(|n| n.kind == NodeKind::Perception).expect("a perception node");
        let params: ugrasp_perception::Params = toml::Value::Table(node.params.clone()).try_into().unwrap();
        assert_eq!(params.weights, "models/full.safetensors");
        assert_eq!(params.width_over_q, Some(false), "unset by default: the plan's off must reach the node");
        assert_eq!(params.views, ugrasp_model::Views::Dihedral);
        assert_eq!(params.threshold, ugrasp_perception::Params::default().threshold);
    }

    #[test]
    fn sr_rgr_and_pt_follow_their_definitions() {
        let rows = [
            row(true, Some(0.9), Some(0.1)),
            row(true, Some(0.4), Some(0.2)),
            row(false, Some(0.8), Some(0.3)),
            row(false, None, None),
        ];
        let f = figures(&rows);
        assert_eq!((f.trials, f.held), (4, 2));
        assert!((f.sr - 0.5).abs() < 1e-12);
        // Only the first held with Q > 0.5.
        assert!((f.rgr - 0.25).abs() < 1e-12);
        assert_eq!(f.pt_median_s, Some(0.2));
        assert_eq!(f.pt_p90_s, Some(0.3));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn rgg_is_the_spread_of_the_centre_and_the_angle_wraps_at_90_degrees() {
        let still = repeatability(&[Some((100.0, 50.0, 0.3)); 5]);
        assert!(still.position_var_px2 < 1e-12 && still.angle_std_deg < 1e-3, "{still:?}");
        // Centres 2 px either side of the mean: 4 px²; one draw without a grasp is left out.
        let spread = repeatability(&[Some((98.0, 50.0, 0.0)), Some((102.0, 50.0, 0.0)), None]);
        assert_eq!((spread.generations, spread.found), (3, 2));
        assert!((spread.position_var_px2 - 4.0).abs() < 1e-12);
        // +89° and −89° are 2° apart, not 178°.
        let wrap = repeatability(&[Some((0.0, 0.0, 89f64.to_radians())), Some((0.0, 0.0, (-89f64).to_radians()))]);
        assert!(wrap.angle_std_deg < 1.5, "{wrap:?}");
    }

    #[test]
    fn failures_are_counted_by_cause() {
        // The reasons as the judge and the grasp loop word them.
        let reasons = [
            "bottle_1 slips: a contact is 40° off the closing line, outside the 27° friction cone",
            "a finger hit bottle_1 on the way down",
            "the fingers hit the table (3.0 mm deep) on the way down",
            "no candidate could be planned in 20 frames; last: #0 at (1, 2): unreachable",
            "execution ended (rejected) without a grasp outcome: joint limit",
            "a cosmic ray",
        ];
        let causes: Vec<&str> = reasons.iter().map(|r| failure_cause(r)).collect();
        assert_eq!(
            causes,
            [
                "slipped (a contact outside the friction cone)",
                "the fingers hit something on the way down",
                "the fingers hit something on the way down",
                "no candidate could be planned",
                "the arm refused or aborted the trajectory",
                "other"
            ]
        );
        let mut rows: Vec<TrialRow> =
            reasons.iter().map(|r| TrialRow { reason: (*r).into(), ..row(false, None, None) }).collect();
        rows.push(row(true, Some(0.9), None));
        let text = report(&rows, &[], "ugrasp eval", Path::new("trials.csv"));
        assert!(
            text.contains("| model | pose | failed | slipped (a contact outside the friction cone) | the fingers hit something on the way down | no candidate could be planned | the arm refused or aborted the trajectory | other |"),
            "{text}"
        );
        assert!(text.contains("| full | viewpoint | 6 | 1 | 2 | 1 | 1 | 1 |"), "{text}");
    }

    #[test]
    fn the_report_has_a_row_per_run() {
        let mut rows = vec![row(true, Some(0.9), Some(0.1)), row(false, Some(0.2), Some(0.3))];
        let mut other = row(true, Some(0.7), Some(0.2));
        other.set = "adversarial";
        rows.push(other);
        let text = report(&rows, &[], "ugrasp eval --quick", Path::new("trials.csv"));
        assert!(text.contains("| full | viewpoint | household | 2 | 50 % (1/2) | 50 % | 100 ms | 300 ms |"), "{text}");
        assert!(
            text.contains("| full | viewpoint | adversarial | 1 | 100 % (1/1) | 100 % | 200 ms | 200 ms |"),
            "{text}"
        );
        assert!(!text.contains("## Table I:"), "one model: no ablation table");
        // A second model: Table I, a row per model, SR (RGR) per set, RGG where measured.
        let mut base = row(false, Some(0.1), Some(0.4));
        base.model = "baseline".into();
        rows.push(base);
        let rgg = [("full".to_owned(), "household", repeatability(&[Some((98.0, 5.0, 0.0)), Some((102.0, 5.0, 0.0))]))];
        let text = report(&rows, &rgg, "ugrasp eval", Path::new("trials.csv"));
        assert!(
            text.contains("| model | pose | household | adversarial | RGG household | RGG adversarial | PT median |"),
            "{text}"
        );
        assert!(text.contains("| full | viewpoint | 50 % (50 %) | 100 % (100 %) | 4.00 | – | 200 ms |"), "{text}");
        assert!(text.contains("| baseline | viewpoint | 0 % (0 %) | – | – | – | 400 ms |"), "{text}");
    }
}
