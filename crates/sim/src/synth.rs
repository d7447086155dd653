//! Synthetic training data from the live world's own code: its scene generator, ray caster and
//! SR300 model, under random lighting, from top-down and side views, with the paper's labels
//! from the true object mask, every label grasp tried by the grasp judge, and ground-truth
//! rectangles sampled over each object that the judge accepts.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use ugrasp_data::folder::{write_index, write_sample, DatasetIndex};
use ugrasp_data::{
    finger_reach_m, label_objects_with_fields, label_objects_within_reach_with_fields, GraspRect, ObjectField,
    ObjectInfo, Sample,
};
use ugrasp_robot::nalgebra::{Isometry3, Vector3};
use ugrasp_robot::{Camera, ImageGrasp, PlanConfig, SplitMix};

use crate::attempt::{try_grasp, Outcome, TrialMotion};
use crate::judge::{image_grasp_pose, judge_image_grasp, Gripper, Judgement};
use crate::physics::PhysicsConfig;
use crate::randomize::{Look, WorldRanges};
use crate::render::{look_at, render_lit, Lighting};
use crate::scene::{ObjectKind, Scene, SceneConfig};

/// An object family: the paper's three test sets, and the families beyond them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// Irregular unions of primitives (Dex-Net's adversarial objects).
    Adversarial,
    /// Everyday primitives: boxes, cylinders, balls.
    Household,
    /// Bottles (the paper's 3D test).
    Bottles,
    /// Random convex hulls, superquadrics, capsules and extruded polygons.
    Shapes,
    /// Two-part T- and L-shaped tools.
    Tools,
    /// Hollow shapes: mugs and bowls.
    Hollow,
    /// Meshes from files (the world file's `objects.meshes`).
    Meshes,
}

impl Family {
    /// Every family.
    pub const ALL: [Family; 7] = [
        Family::Adversarial,
        Family::Household,
        Family::Bottles,
        Family::Shapes,
        Family::Tools,
        Family::Hollow,
        Family::Meshes,
    ];

    /// The paper's test families: the dataset's default.
    pub const PAPER: [Family; 3] = [Family::Adversarial, Family::Household, Family::Bottles];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Family::Adversarial => "adversarial",
            Family::Household => "household",
            Family::Bottles => "bottles",
            Family::Shapes => "shapes",
            Family::Tools => "tools",
            Family::Hollow => "hollow",
            Family::Meshes => "meshes",
        }
    }

    /// The family of this name.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|f| f.name() == name).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|f| f.name()).collect();
            format!("unknown family `{name}` ({})", names.join(", "))
        })
    }

    /// The object kinds it draws from.
    pub fn kinds(self) -> Vec<ObjectKind> {
        match self {
            Family::Adversarial => vec![ObjectKind::Adversarial],
            Family::Household => vec![ObjectKind::Box, ObjectKind::Cylinder, ObjectKind::Sphere],
            Family::Bottles => vec![ObjectKind::Bottle],
            Family::Shapes => {
                vec![ObjectKind::Hull, ObjectKind::Superquadric, ObjectKind::Capsule, ObjectKind::Extrusion]
            }
            Family::Tools => vec![ObjectKind::Tool],
            Family::Hollow => vec![ObjectKind::Mug, ObjectKind::Bowl],
            Family::Meshes => vec![ObjectKind::Mesh],
        }
    }
}

/// A line through the label's centre at most this much longer than the label's is as short
/// as it for the labelling rule: the rule's answer for a disc is every direction, and a
/// pixelated disc's diameters differ by a pixel or two.
pub const EQUALLY_SHORT: f64 = 0.05;

/// How samples are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// Families, drawn uniformly per sample.
    pub families: Vec<Family>,
    /// Fewest and most objects per scene.
    pub objects: [usize; 2],
    /// Camera distance to the point it looks at (m), drawn in this range.
    pub distance_m: [f64; 2],
    /// Share of samples seen from the side instead of top-down.
    pub side_share: f64,
    /// Elevations of the side views above the table plane (deg; top-down is 90).
    pub side_elevations_deg: Vec<f64>,
    /// Height above the table a side view looks at (m).
    pub side_target_height_m: f64,
    /// Grasps sampled per object for the ground-truth rectangles.
    pub candidates_per_object: usize,
    /// Most accepted rectangles kept per object (besides the label).
    pub rects_per_object: usize,
    /// Grasps through each label's centre at this many angles evenly over 180°, kept where the
    /// judge holds them or where they are as short as the label's line ([`EQUALLY_SHORT`]): so a
    /// round object's truth covers every angle.
    pub angles_through_centre: usize,
    /// Objects smaller than this in the image are not labelled (px).
    pub min_area_px: usize,
    /// Metres per step of the 16-bit depth PNGs.
    pub depth_unit_m: f64,
    /// The randomized world's ranges (`config/world/randomized.toml`): each view's camera,
    /// lights, table, object appearances, image effects and depth model drawn from them. None:
    /// the fixed world (one white light, the checkered table, the SR300 model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<WorldRanges>,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            families: Family::PAPER.to_vec(),
            objects: [1, 4],
            distance_m: [0.40, 0.60],
            side_share: 0.25,
            side_elevations_deg: vec![0.0, 22.5, 45.0],
            side_target_height_m: 0.06,
            candidates_per_object: 12,
            rects_per_object: 4,
            angles_through_centre: 12,
            min_area_px: 30,
            depth_unit_m: 0.0001,
            world: None,
        }
    }
}

impl SynthConfig {
    /// Checks the values; the reason names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.families.is_empty() {
            return Err("families: at least one".into());
        }
        if self.families.contains(&Family::Meshes) && self.world.as_ref().is_none_or(|w| w.objects.loaded.is_empty()) {
            return Err("families: `meshes` needs a world file whose `objects.meshes` loads at least one mesh".into());
        }
        if !(self.objects[0] >= 1 && self.objects[0] <= self.objects[1] && self.objects[1] <= 20) {
            return Err(format!("objects: [fewest, most] with 1 ≤ fewest ≤ most ≤ 20, got {:?}", self.objects));
        }
        if !(self.distance_m[0] >= 0.2 && self.distance_m[0] <= self.distance_m[1] && self.distance_m[1] <= 1.5) {
            return Err(format!("distance_m: within the sensor's 0.2–1.5 m, got {:?}", self.distance_m));
        }
        if !(0.0..=1.0).contains(&self.side_share) {
            return Err(format!("side_share: in [0, 1], got {}", self.side_share));
        }
        if self.side_share > 0.0 && self.side_elevations_deg.is_empty() {
            return Err("side_elevations_deg: at least one when side_share > 0".into());
        }
        if self.side_elevations_deg.iter().any(|e| !(0.0..90.0).contains(e)) {
            return Err(format!("side_elevations_deg: each in [0, 90), got {:?}", self.side_elevations_deg));
        }
        if !(self.depth_unit_m > 0.0 && self.depth_unit_m * 65535.0 >= 1.5) {
            return Err(format!("depth_unit_m: positive and reaching 1.5 m in 16 bits, got {}", self.depth_unit_m));
        }
        if let Some(world) = &self.world {
            world.validate().map_err(|e| format!("world.{e}"))?;
        }
        Ok(())
    }
}

/// What the judge said of one object's label grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelCheck {
    /// The object's scene name.
    pub object: String,
    /// Its family.
    pub family: Family,
    /// Whether the label grasp holds.
    pub holds: bool,
    /// The judge's reason.
    pub reason: String,
    /// Whether the label on what the fingers can reach holds ([`ugrasp_data::within_reach`]);
    /// `None` in files made before it was checked, or where the object has no depth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reach_holds: Option<bool>,
    /// The judge's reason for the reach label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reach_reason: Option<String>,
}

/// Where a sample's info file keeps the judge's verdicts on its labels.
const LABEL_CHECKS: &str = "label_checks";

impl LabelCheck {
    /// The verdicts a sample's info file records (`extra`, as `generate` writes it); none where
    /// it records none.
    pub fn recorded(extra: &serde_json::Value) -> Vec<Self> {
        extra.get(LABEL_CHECKS).and_then(|c| serde_json::from_value(c.clone()).ok()).unwrap_or_default()
    }
}

/// One generated sample and what was checked on it.
#[derive(Debug, Clone)]
pub struct Synthesized {
    /// The sample.
    pub sample: Sample,
    /// The family drawn.
    pub family: Family,
    /// Elevation of the view (deg; 90 is top-down).
    pub elevation_deg: f64,
    /// The view as the report counts it: the elevation of a side or straight-down view (deg),
    /// or the pitch bucket of a pitched one (`pitch 15–30°`).
    pub view: String,
    /// What the view was drawn with ([`SynthView::factors`]).
    pub factors: Vec<(&'static str, String)>,
    /// The judge on each label grasp.
    pub checks: Vec<LabelCheck>,
    /// Sampled grasps tried and accepted.
    pub sampled: [usize; 2],
    /// Seconds spent rendering, labelling and judging.
    pub seconds: [f64; 3],
}

/// The name of sample `i`.
pub fn sample_name(i: usize) -> String {
    format!("{i:06}")
}

/// The scene and viewpoint of one sample, as [`synthesize`] draws them from `(seed, i)`: what
/// a grasp on the sample's image is tried on.
#[derive(Debug, Clone)]
pub struct SynthView {
    /// The family drawn.
    pub family: Family,
    /// The objects on the table.
    pub scene: Scene,
    /// The camera: the generator's, or intrinsics drawn from the world's ranges.
    pub camera: Camera,
    /// The camera's pose in the base frame.
    pub base_t_camera: Isometry3<f64>,
    /// Elevation of the view (deg; 90 is top-down).
    pub elevation_deg: f64,
    /// Whether it is one of the side views (else from above, straight down or pitched).
    pub side: bool,
    /// The lights, table, image effects and depth sensor it was made with.
    pub look: Look,
    /// The seed of the depth sensor's noise.
    pub noise_seed: u64,
}

impl SynthView {
    /// Sample `i` of the dataset of `seed` made with `camera`: the scene and view behind its files.
    pub fn of(config: &SynthConfig, camera: &Camera, seed: u64, i: usize) -> Self {
        Self::draw(config, camera, seed, i).0
    }

    /// The view, and the generator as it stands after drawing it (the sample's grasps draw on).
    fn draw(config: &SynthConfig, camera: &Camera, seed: u64, i: usize) -> (Self, SplitMix) {
        let mut rng = SplitMix(seed.rotate_left(17) ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5917_7E57);
        let family = config.families[(rng.next_u64() % config.families.len() as u64) as usize];
        let meshes = config.world.as_ref().map(|w| w.objects.loaded.clone()).unwrap_or_default();
        let scene_config =
            SceneConfig { objects: config.objects, kinds: family.kinds(), meshes, ..SceneConfig::default() };
        let mut scene = Scene::random(&scene_config, rng.next_u64());

        // The view: top-down over the table's centre, or from the side at an elevation.
        let centre = Vector3::new(
            scene_config.centre_xy[0] + rng.range(-0.03, 0.03),
            scene_config.centre_xy[1] + rng.range(-0.03, 0.03),
            scene_config.table_height_m,
        );
        let distance = rng.range(config.distance_m[0], config.distance_m[1]);
        let yaw = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
        let side = rng.uniform() < config.side_share;
        let mut elevation_deg = if side {
            config.side_elevations_deg[(rng.next_u64() % config.side_elevations_deg.len() as u64) as usize]
        } else {
            90.0
        };
        let horizontal = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let (target, eye, x_hint) = if side {
            let target = centre + Vector3::z() * config.side_target_height_m;
            let e = elevation_deg.to_radians();
            let eye = target - horizontal * (distance * e.cos()) + Vector3::z() * (distance * e.sin());
            // Image x to the right of the viewing direction, so the table is at the bottom.
            (target, eye, horizontal.cross(&Vector3::z()))
        } else {
            (centre, centre + Vector3::z() * distance, horizontal)
        };
        let mut base_t_camera = look_at(&eye, &target, &x_hint);
        let lighting = Lighting::single(
            Vector3::new(rng.range(-0.6, 0.6), rng.range(-0.6, 0.6), 1.0).normalize(),
            rng.range(0.25, 0.45),
            rng.range(0.5, 0.8),
        );
        let noise_seed = rng.next_u64();
        let mut look = Look { lighting, ..Look::fixed("sr300").expect("a known model") };
        let mut camera = *camera;
        if let Some(world) = &config.world {
            // A stream of its own: the fixed world's draws above, and the grasps drawn after
            // them, stay what they were.
            let mut looks = SplitMix(seed.rotate_left(29) ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03) ^ 0x10C4);
            camera = world.draw_intrinsics(&camera, &mut looks);
            let c = &world.camera;
            let (pitch, roll) =
                (looks.range(c.pitch_deg[0], c.pitch_deg[1]), looks.range(c.roll_deg[0], c.roll_deg[1]));
            let distance = looks.range(c.distance_m[0], c.distance_m[1]);
            if !side {
                base_t_camera = WorldRanges::pitched_view(&centre, distance, pitch, yaw, roll);
                elevation_deg = 90.0 - pitch;
            }
            look = world.draw_look(&mut looks);
            world.restyle_objects(&mut scene, &mut looks);
            scene.table = look.table;
        }
        (Self { family, scene, camera, base_t_camera, elevation_deg, side, look, noise_seed }, rng)
    }

    /// What the view was drawn with, as (factor, value) pairs: what `ugrasp eval` breaks its
    /// figures down by (family, view, pitch bucket, depth model, lights, shadows, table).
    pub fn factors(&self) -> Vec<(&'static str, String)> {
        let pitch = 90.0 - self.elevation_deg;
        let view = if self.side {
            "side"
        } else if pitch < 10.0 {
            "top-down"
        } else {
            "pitched"
        };
        // Pitched views by 15° bucket; the side views at their own few pitches.
        let bucket = (pitch / 15.0).floor() * 15.0;
        let pitch_label =
            if self.side { format!("{pitch}° (side)") } else { format!("{bucket:.0}–{:.0}°", bucket + 15.0) };
        vec![
            ("family", self.family.name().to_owned()),
            ("view", view.to_owned()),
            ("pitch", pitch_label),
            ("depth model", self.look.depth_model.clone()),
            ("lights", self.look.lighting.lights.len().to_string()),
            ("shadows", if self.look.lighting.shadows { "yes" } else { "no" }.to_owned()),
            ("table", self.look.table_look.clone()),
        ]
    }

    /// The world's grasp judge on `grasp`, executed the way the loop would (the planner's
    /// default pose, grasp depth, approach and opening; the default gripper).
    pub fn judge(&self, grasp: &ImageGrasp) -> Judgement {
        judge_image_grasp(
            &self.scene,
            &Gripper::default(),
            &self.camera,
            &self.base_t_camera,
            grasp,
            &PlanConfig::default(),
        )
    }

    /// `grasp` tried in the engine the way the loop would execute it (the planner's default
    /// pose, depth, approach, opening and lift; the default gripper): both verdicts. The scene
    /// is settled in the engine first, as the live world settles each scene.
    pub fn try_in_engine(&self, grasp: &ImageGrasp, physics: &PhysicsConfig) -> anyhow::Result<Outcome> {
        let plan = PlanConfig::default();
        let (at, opening) =
            image_grasp_pose(&self.camera, &self.base_t_camera, grasp, &plan).map_err(|e| anyhow::anyhow!(e))?;
        Ok(try_grasp(&self.scene, &Gripper::default(), physics, &at, opening, &TrialMotion::default())?.0)
    }
}

/// What regenerates the scenes of a dataset `ugrasp synth` made: its settings, camera and seed,
/// as its `dataset.json` records them.
#[derive(Debug, Clone)]
pub struct SynthSource {
    /// The generator's settings.
    pub config: SynthConfig,
    /// The camera it rendered with.
    pub camera: Camera,
    /// The dataset's seed.
    pub seed: u64,
}

impl SynthSource {
    /// From a dataset's index; the reason names what is missing (a dataset not made by
    /// `ugrasp synth`).
    pub fn from_index(index: &DatasetIndex) -> Result<Self, String> {
        let generator = &index.generator;
        if generator.get("generator").and_then(|g| g.as_str()) != Some("ugrasp synth") {
            return Err("dataset.json: generator: not made by `ugrasp synth`".into());
        }
        let seed = index.seed.ok_or("dataset.json: seed: missing")?;
        let field = |name: &str| generator.get(name).cloned().ok_or(format!("dataset.json: generator.{name}: missing"));
        let mut config: SynthConfig =
            serde_json::from_value(field("config")?).map_err(|e| format!("dataset.json: generator.config: {e}"))?;
        // The index keeps the mesh files' paths as the generator resolved them (from where it
        // ran); a mesh that no longer loads leaves its scenes unmade, as a missing family would.
        if let Some(world) = config.world.as_mut() {
            world.objects.load_meshes(Path::new(""));
        }
        let camera =
            serde_json::from_value(field("camera")?).map_err(|e| format!("dataset.json: generator.camera: {e}"))?;
        Ok(Self { config, camera, seed })
    }

    /// The scene and view behind the sample named `name`, if the generator names one so.
    pub fn view(&self, name: &str) -> Option<SynthView> {
        let i: usize = name.parse().ok()?;
        (sample_name(i) == name).then(|| SynthView::of(&self.config, &self.camera, self.seed, i))
    }
}

/// Generates sample `i` of the dataset of `seed`: the same arguments always give the same sample.
pub fn synthesize(config: &SynthConfig, camera: &Camera, seed: u64, i: usize) -> Synthesized {
    synthesize_with(config, camera, seed, i, |_| Ok(())).expect("nothing to refuse")
}

/// [`synthesize`] with the drawn view changed by `change` before it is rendered and labelled
/// (e.g. its scene settled in the engine); the rest of the sample's draws are unchanged.
pub fn synthesize_with(
    config: &SynthConfig,
    camera: &Camera,
    seed: u64,
    i: usize,
    change: impl FnOnce(&mut SynthView) -> anyhow::Result<()>,
) -> anyhow::Result<Synthesized> {
    let (mut drawn, mut rng) = SynthView::draw(config, camera, seed, i);
    change(&mut drawn)?;
    let SynthView { family, ref scene, ref camera, ref base_t_camera, elevation_deg, ref look, noise_seed, .. } = drawn;
    let factors = drawn.factors();
    let view_key = if drawn.side || elevation_deg == 90.0 {
        format!("{elevation_deg}")
    } else {
        format!("pitch {}", factors.iter().find(|f| f.0 == "pitch").map_or("", |f| f.1.as_str()))
    };

    let t0 = Instant::now();
    let mut view = render_lit(scene, camera, base_t_camera, &look.lighting, 1);
    let depth = look.sensor.measure(&view, noise_seed);
    if let Some(effects) = &look.image {
        effects.apply(&mut view.color, view.width);
    }
    let t1 = Instant::now();
    let (w, h) = (view.width, view.height);
    let labels = label_objects_with_fields(&view.mask, w, h, config.min_area_px);
    let t2 = Instant::now();

    let ideal: Vec<f32> =
        view.depth.iter().map(|&d| if f64::from(d) >= camera.min_depth_m { d } else { 0.0 }).collect();
    let depth_at = |x: f64, y: f64| {
        let (u, v) = (x.round().clamp(0.0, (w - 1) as f64) as usize, y.round().clamp(0.0, (h - 1) as f64) as usize);
        f64::from(ideal[v * w + u])
    };
    let try_grasp = |x: f64, y: f64, angle: f64, width_px: f64| {
        let z = depth_at(x, y);
        if z <= 0.0 {
            return (false, "no depth at the grasp centre".to_owned());
        }
        let g = ImageGrasp { u: x, v: y, depth_m: z, angle, width_m: width_px * z / camera.fx };
        let j = drawn.judge(&g);
        (j.held.is_some(), j.reason)
    };
    // The metric's rectangles, each with whether it held when tried.
    let mut truth: Vec<(GraspRect, bool)> = Vec::new();
    let mut checks = Vec::new();
    let mut sampled = [0usize; 2];
    let reach_labels =
        label_objects_within_reach_with_fields(&view.mask, &ideal, w, h, finger_reach_m(), config.min_area_px);
    for (label, field) in &labels {
        let object = &scene.objects[label.index as usize - 1];
        let (holds, reason) = try_grasp(label.centre[0], label.centre[1], label.angle, label.width_px);
        truth.push((label.rect(), holds));
        // The label on what the fingers can reach, a truth rectangle where it holds (as a
        // sampled grasp is); drawn from no random number.
        let reach_label = reach_labels.iter().find(|(r, _)| r.index == label.index);
        // Where it is not the paper's label too (a flat object's, all of it within reach, is).
        let reach_own = reach_label.filter(|(r, _)| r.rect() != label.rect());
        let reach = reach_label.map(|(r, _)| {
            let (held, why) = try_grasp(r.centre[0], r.centre[1], r.angle, r.width_px);
            if held && reach_own.is_some() {
                truth.push((r.rect(), true));
            }
            (held, why)
        });
        checks.push(LabelCheck {
            object: object.name.clone(),
            family,
            holds,
            reason,
            reach_holds: reach.as_ref().map(|r| r.0),
            reach_reason: reach.map(|r| r.1),
        });
        // Grasps sampled over the object: a random pixel of it, a random angle, the chord there.
        let pixels: Vec<usize> = (0..w * h).filter(|&p| view.mask[p] == label.index).collect();
        // The grasp along the chord of `across` (the object, or its reachable part) through `at`
        // at `angle`, centred on the chord, and whether the judge holds it.
        let chord_grasp = |across: &ObjectField, at: [f64; 2], angle: f64| {
            let ends = across.chord(at, angle)?;
            let length = (ends[0][0] - ends[1][0]).hypot(ends[0][1] - ends[1][1]);
            let mid = [(ends[0][0] + ends[1][0]) / 2.0, (ends[0][1] + ends[1][1]) / 2.0];
            let held = try_grasp(mid[0], mid[1], angle, length).0;
            Some((GraspRect::from_grasp(mid[0], mid[1], angle, length), held))
        };
        let mut kept = 0;
        for _ in 0..config.candidates_per_object {
            if kept >= config.rects_per_object {
                break;
            }
            let p = pixels[(rng.next_u64() % pixels.len() as u64) as usize];
            let (x, y) = ((p % w) as f64, (p / w) as f64);
            let angle = rng.range(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
            let Some((rect, held)) = chord_grasp(field, [x, y], angle) else { continue };
            sampled[0] += 1;
            if held {
                sampled[1] += 1;
                kept += 1;
                truth.push((rect, true));
            }
        }
        // No draw from `rng` here: the same seed keeps making the same scenes.
        let angles = (0..config.angles_through_centre).map(|k| {
            -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / config.angles_through_centre as f64
        });
        for angle in angles.clone() {
            let Some((rect, held)) = chord_grasp(field, label.centre, angle) else { continue };
            sampled[0] += 1;
            sampled[1] += usize::from(held);
            // As short as the label's line: the paper's rule would pick it as well (a disc's
            // shortest line has every direction), so it is a label as much as the one drawn.
            if held || rect.width <= label.width_px * (1.0 + EQUALLY_SHORT) {
                truth.push((rect, held));
            }
        }
        // The same sweep across the reachable part through the reach label's centre (a
        // bottle's neck from above is a disc too, its label's direction as accidental), kept
        // where the judge holds it, as the reach label itself is.
        if let Some((r, reachable)) = reach_own {
            for angle in angles {
                let Some((rect, held)) = chord_grasp(reachable, r.centre, angle) else { continue };
                sampled[0] += 1;
                sampled[1] += usize::from(held);
                if held {
                    truth.push((rect, true));
                }
            }
        }
    }
    let t3 = Instant::now();
    let (rects, rect_held): (Vec<GraspRect>, Vec<bool>) = truth.into_iter().unzip();
    let objects = scene
        .objects
        .iter()
        .enumerate()
        .map(|(k, o)| ObjectInfo {
            index: (k + 1) as u8,
            name: o.name.clone(),
            kind: o.kind.name().into(),
            family: Some(family.name().into()),
        })
        .collect();
    let sample = Sample {
        name: sample_name(i),
        width: w,
        height: h,
        color: view.color,
        depth,
        mask: Some(view.mask),
        camera: Some(*camera),
        rects,
        rect_held: Some(rect_held),
        ideal_depth: Some(ideal),
        objects,
        group: None,
    };
    Ok(Synthesized {
        sample,
        family,
        elevation_deg,
        view: view_key,
        factors,
        checks,
        sampled,
        seconds: [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64()],
    })
}

/// The judge's verdict on the labels of one family.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FamilyReport {
    /// Samples of the family.
    pub samples: usize,
    /// Objects labelled.
    pub labels: usize,
    /// Label grasps the judge says hold.
    pub labels_hold: usize,
    /// labels_hold / labels.
    pub hold_share: f64,
    /// Sampled grasps tried for the rectangles, and accepted.
    pub sampled_tried: usize,
    /// Sampled grasps accepted.
    pub sampled_accepted: usize,
    /// How many label grasps failed for each kind of reason.
    pub failures: BTreeMap<String, usize>,
    /// Per view (elevation in deg, 90 top-down; or a pitch bucket): labels, and labels that hold.
    pub by_view: BTreeMap<String, [usize; 2]>,
    /// Labels on what the fingers can reach that the judge says hold.
    #[serde(default)]
    pub reach_labels_hold: usize,
    /// Per view elevation: reach labels that hold.
    #[serde(default)]
    pub reach_by_view: BTreeMap<String, usize>,
}

/// What a generation made: per family, per view, and the time it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthReport {
    /// Samples written.
    pub samples: usize,
    /// Per family.
    pub families: BTreeMap<String, FamilyReport>,
    /// Samples per view (elevation in deg, 90 top-down; or a pitch bucket).
    pub views: BTreeMap<String, usize>,
    /// Ground-truth rectangles per sample, on average.
    pub rects_per_sample: f64,
    /// Samples per value of each factor the views were drawn with ([`SynthView::factors`]).
    #[serde(default)]
    pub factors: BTreeMap<String, BTreeMap<String, usize>>,
}

/// The reason's kind, for counting: its words with the object names and numbers taken out.
fn failure_kind(reason: &str) -> String {
    const KINDS: [(&str, &str); 8] = [
        ("table", "hit the table"),
        ("palm hit", "the palm hit an object on the way down"),
        ("finger hit", "a finger hit an object on the way down"),
        ("wide", "too wide for the opening"),
        ("slips", "outside the friction cone"),
        ("two objects", "closes on two objects"),
        ("crosses no object", "missed"),
        ("no depth", "no depth at the centre"),
    ];
    KINDS.iter().find(|(k, _)| reason.contains(k)).map_or("other", |(_, v)| v).to_owned()
}

impl SynthReport {
    /// The report of these samples.
    pub fn of(samples: &[Synthesized]) -> Self {
        let mut families: BTreeMap<String, FamilyReport> = BTreeMap::new();
        let mut views: BTreeMap<String, usize> = BTreeMap::new();
        let mut factors: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
        let mut rects = 0;
        for s in samples {
            for (factor, value) in &s.factors {
                *factors.entry((*factor).to_owned()).or_default().entry(value.clone()).or_default() += 1;
            }
            let f = families.entry(s.family.name().into()).or_default();
            f.samples += 1;
            f.sampled_tried += s.sampled[0];
            f.sampled_accepted += s.sampled[1];
            for c in &s.checks {
                f.labels += 1;
                let view = f.by_view.entry(s.view.clone()).or_default();
                view[0] += 1;
                view[1] += usize::from(c.holds);
                let reach_held = usize::from(c.reach_holds == Some(true));
                f.reach_labels_hold += reach_held;
                *f.reach_by_view.entry(s.view.clone()).or_default() += reach_held;
                if c.holds {
                    f.labels_hold += 1;
                } else {
                    *f.failures.entry(failure_kind(&c.reason)).or_default() += 1;
                }
            }
            *views.entry(s.view.clone()).or_default() += 1;
            rects += s.sample.rects.len();
        }
        for f in families.values_mut() {
            f.hold_share = if f.labels > 0 { f.labels_hold as f64 / f.labels as f64 } else { 0.0 };
        }
        let rects_per_sample = rects as f64 / samples.len().max(1) as f64;
        Self { samples: samples.len(), families, views, rects_per_sample, factors }
    }
}

/// Empties a folder that holds an earlier dataset (its samples and index), so that a smaller
/// run leaves no stale samples behind; refuses a folder that holds anything else.
fn clear_previous(out: &Path) -> Result<(), String> {
    let entries: Vec<std::path::PathBuf> = std::fs::read_dir(out)
        .map_err(|e| format!("{}: cannot read: {e}", out.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    if entries.is_empty() {
        return Ok(());
    }
    let name_of = |path: &Path| path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let sample_file =
        |name: &str| name.len() > 7 && name[..6].bytes().all(|b| b.is_ascii_digit()) && name.as_bytes()[6] == b'_';
    // A run stopped before its index was written leaves sample files alone: a dataset too.
    let interrupted = entries.iter().all(|p| sample_file(&name_of(p)));
    if !out.join(ugrasp_data::folder::INDEX_FILE).is_file() && !interrupted {
        return Err(format!("{}: not empty and not a dataset; give an empty or new folder", out.display()));
    }
    for path in entries {
        let name = name_of(&path);
        if sample_file(&name) || name == ugrasp_data::folder::INDEX_FILE {
            std::fs::remove_file(&path).map_err(|e| format!("{}: cannot remove: {e}", path.display()))?;
        }
    }
    Ok(())
}

/// Generates samples `0..n` of `seed` into `out` on `threads` threads, calling `progress` after
/// each, and writes `dataset.json`. The same arguments give byte-identical files. Returns the
/// report and the seconds spent rendering, labelling and judging (summed over threads).
pub fn generate(
    config: &SynthConfig,
    camera: &Camera,
    n: usize,
    seed: u64,
    out: &Path,
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(SynthReport, [f64; 3]), String> {
    config.validate()?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: cannot create: {e}", out.display()))?;
    clear_previous(out)?;
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    // Per sample what the report needs (not the images: they go to disk as soon as made).
    let results: Mutex<Vec<Option<Synthesized>>> = Mutex::new(vec![None; n]);
    let failure: Mutex<Option<String>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n || failure.lock().map(|f| f.is_some()).unwrap_or(true) {
                    return;
                }
                let mut made = synthesize(config, camera, seed, i);
                let extra = serde_json::json!({
                    "family": made.family.name(),
                    "view_elevation_deg": made.elevation_deg,
                    "factors": made.factors.iter().cloned().collect::<BTreeMap<_, _>>(),
                    (LABEL_CHECKS): made.checks,
                    "sampled_grasps": { "tried": made.sampled[0], "accepted": made.sampled[1] },
                });
                if let Err(e) = write_sample(out, &made.sample, config.depth_unit_m, extra) {
                    if let Ok(mut f) = failure.lock() {
                        f.get_or_insert(e);
                    }
                    return;
                }
                // Keep only what the report reads.
                made.sample.color = Vec::new();
                made.sample.depth = Vec::new();
                made.sample.mask = None;
                made.sample.ideal_depth = None;
                if let Ok(mut r) = results.lock() {
                    r[i] = Some(made);
                }
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap_or(None) {
        return Err(e);
    }
    let made: Vec<Synthesized> = results.into_inner().unwrap_or_default().into_iter().flatten().collect();
    let report = SynthReport::of(&made);
    let index = DatasetIndex {
        format: "ugrasp".into(),
        samples: n,
        depth_png_unit_m: config.depth_unit_m,
        seed: Some(seed),
        generator: serde_json::json!({
            "generator": "ugrasp synth",
            "config": config,
            "camera": camera,
            "report": report,
        }),
    };
    write_index(out, &index)?;
    let mut seconds = [0.0; 3];
    for s in &made {
        for (total, t) in seconds.iter_mut().zip(s.seconds) {
            *total += t;
        }
    }
    Ok((report, seconds))
}
