//! The grasp outcome judge: does a parallel-jaw grasp hold the object?
//!
//! The gripper frame is the planner's grasp frame: z the approach, x the closing line, the
//! origin between the fingertips. A grasp holds when, in order: the fingers and palm met
//! neither the table nor an object on the way down; the closing line between the fingers
//! crosses one object; that object's width along it fits the opening; and both contacts lie
//! inside the friction cone (the antipodal condition).

use ugrasp_robot::nalgebra::{Isometry3, Point3, Translation3, Vector3};
use ugrasp_robot::{grasp_in_camera, Camera, ImageGrasp, PlanConfig};

use crate::raycast::{CastScene, Ray};
use crate::scene::{Scene, Shape};

/// The parallel-jaw gripper as the judge sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Gripper {
    /// Widest opening (m).
    pub max_opening_m: f64,
    /// Finger length from palm to tip (m).
    pub finger_length_m: f64,
    /// Finger size across the closing line (m).
    pub finger_width_m: f64,
    /// Finger thickness along the closing line (m).
    pub finger_thickness_m: f64,
    /// The closing line lies this far back from the fingertips (the pads' centre) (m).
    pub pad_depth_m: f64,
    /// Half sides of the palm, the box behind the fingers (m).
    pub palm_half_m: [f64; 3],
    /// Coefficient of friction between pads and objects.
    pub friction: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        // The Jaco's three-finger hand used as a parallel jaw, as the paper does.
        Self {
            max_opening_m: 0.13,
            finger_length_m: 0.055,
            finger_width_m: 0.02,
            finger_thickness_m: 0.012,
            pad_depth_m: 0.01,
            palm_half_m: [0.045, 0.035, 0.02],
            friction: 0.5,
        }
    }
}

impl Gripper {
    /// Half-angle of the friction cone (rad).
    pub fn friction_cone(&self) -> f64 {
        self.friction.atan()
    }

    /// The fingers' and palm's boxes at an opening: the part ("a finger", "the palm", as a
    /// reason names it), its centre in the gripper frame and its half extents.
    pub fn boxes(&self, opening_m: f64) -> [(&'static str, Vector3<f64>, Vector3<f64>); 3] {
        let (t, l) = (self.finger_thickness_m, self.finger_length_m);
        let finger = Vector3::new(t / 2.0, self.finger_width_m / 2.0, l / 2.0);
        let palm = Vector3::from(self.palm_half_m);
        let x = opening_m / 2.0 + t / 2.0;
        [
            ("a finger", Vector3::new(x, 0.0, -l / 2.0), finger),
            ("a finger", Vector3::new(-x, 0.0, -l / 2.0), finger),
            ("the palm", Vector3::new(0.0, 0.0, -l - palm.z), palm),
        ]
    }
}

/// Why a grasp failed.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    /// A finger or the palm went into the table.
    HitTable {
        /// How deep (m).
        depth_m: f64,
    },
    /// A finger or the palm hit an object on the way down.
    HitObject {
        /// The object.
        object: String,
        /// Whether the closing line crosses it between the fingers (the object grasped, met off
        /// the line by a finger or the palm), or not (a neighbour in the way).
        on_closing_line: bool,
    },
    /// The object is wider along the closing line than the opening.
    TooWide {
        /// The object.
        object: String,
        /// Its width along the closing line (m).
        width_m: f64,
        /// The opening (m).
        opening_m: f64,
    },
    /// The closing line between the fingers crosses no object.
    Missed,
    /// The fingers would close on two different objects.
    TwoObjects {
        /// One of them.
        first: String,
        /// The other.
        second: String,
    },
    /// A contact lies outside the friction cone: the object slips out.
    OutsideFrictionCone {
        /// The object.
        object: String,
        /// The larger contact angle from the closing line (rad).
        angle: f64,
    },
}

impl Failure {
    /// The object the failure names, if any.
    pub fn object(&self) -> Option<&str> {
        match self {
            Failure::HitObject { object, .. }
            | Failure::TooWide { object, .. }
            | Failure::OutsideFrictionCone { object, .. } => Some(object),
            Failure::TwoObjects { first, .. } => Some(first),
            Failure::HitTable { .. } | Failure::Missed => None,
        }
    }
}

/// The judge's verdict on a grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    /// The held object's index in the scene, if it holds.
    pub held: Option<usize>,
    /// Why it does not hold.
    pub failure: Option<Failure>,
    /// A sentence for people.
    pub reason: String,
}

/// Judges the grasp closing at `grasp` (base frame) with the fingers open to `opening_m`, after
/// the gripper passed through `approach` (poses with their openings, in order).
pub fn judge(
    scene: &Scene,
    gripper: &Gripper,
    approach: &[(Isometry3<f64>, f64)],
    grasp: &Isometry3<f64>,
    opening_m: f64,
) -> Judgement {
    let fail = |failure: Failure, reason: String| Judgement { held: None, failure: Some(failure), reason };
    let opening_m = opening_m.min(gripper.max_opening_m);
    let line_origin = grasp * Point3::new(0.0, 0.0, -gripper.pad_depth_m);
    let closing = grasp.rotation * Vector3::x();
    let all = CastScene::new(scene, |_| true);
    let solids: Vec<Solid> = scene.objects.iter().map(Solid::of).collect();

    // 1. The way down, ending at the grasp itself.
    for (pose, opening) in approach.iter().copied().chain(std::iter::once((*grasp, opening_m))) {
        match collision(scene, &solids, gripper, &pose, opening) {
            None => {}
            Some(Collision::Table(depth_m)) => {
                return fail(
                    Failure::HitTable { depth_m },
                    format!("the fingers hit the table ({:.1} mm deep) on the way down", depth_m * 1e3),
                )
            }
            Some(Collision::Object(i, part)) => {
                let name = scene.objects[i].name.clone();
                let width = width_along(scene, i, &line_origin.coords, &closing);
                if let Some(width_m) = width.filter(|w| *w > opening_m) {
                    return fail(
                        Failure::TooWide { object: name.clone(), width_m, opening_m },
                        format!(
                            "{name} is {:.1} mm wide along the closing line, more than the {:.1} mm opening",
                            width_m * 1e3,
                            opening_m * 1e3
                        ),
                    );
                }
                // Whether it lies between the fingers says what to change: the opening or the
                // angle for the object grasped, the choice of grasp for a neighbour in the way.
                let between = CastScene::new(scene, |j| j == i)
                    .cast_objects(
                        &Ray { origin: line_origin.coords + closing * (opening_m / 2.0), dir: -closing },
                        opening_m,
                    )
                    .is_some();
                let whose =
                    if between { "it lies between the fingers" } else { "a neighbour, outside the fingers' span" };
                return fail(
                    Failure::HitObject { object: name.clone(), on_closing_line: between },
                    format!("{part} hit {name} on the way down ({whose})"),
                );
            }
        }
    }

    // 2. Contacts: from each finger's inner face inward along the closing line.
    let half = opening_m / 2.0;
    let from_plus = all.cast_objects(&Ray { origin: line_origin.coords + closing * half, dir: -closing }, opening_m);
    let from_minus = all.cast_objects(&Ray { origin: line_origin.coords - closing * half, dir: closing }, opening_m);
    let (Some(plus), Some(minus)) = (from_plus, from_minus) else {
        return fail(Failure::Missed, "the closing line between the fingers crosses no object".into());
    };
    let (a, b) = (plus.object.unwrap_or(usize::MAX), minus.object.unwrap_or(usize::MAX));
    if a != b {
        let (first, second) = (scene.objects[a].name.clone(), scene.objects[b].name.clone());
        return fail(
            Failure::TwoObjects { first: first.clone(), second: second.clone() },
            format!("the fingers close on two objects, {first} and {second}"),
        );
    }
    let name = scene.objects[a].name.clone();
    let width_m = opening_m - plus.t - minus.t;

    // 3. Antipodal: each contact's outward normal within the friction cone of the closing line.
    let angle = |n: &Vector3<f64>, outward: &Vector3<f64>| n.dot(outward).clamp(-1.0, 1.0).acos();
    let (angle_plus, angle_minus) = (angle(&plus.normal, &closing), angle(&minus.normal, &-closing));
    let worst = angle_plus.max(angle_minus);
    let cone = gripper.friction_cone();
    if worst > cone {
        return fail(
            Failure::OutsideFrictionCone { object: name.clone(), angle: worst },
            format!(
                "{name} slips: a contact is {:.0}° off the closing line, outside the {:.0}° friction cone",
                worst.to_degrees(),
                cone.to_degrees()
            ),
        );
    }
    Judgement {
        held: Some(a),
        failure: None,
        reason: format!(
            "antipodal grasp of {name}: contacts {:.1} mm apart, {:.0}° and {:.0}° off the closing line",
            width_m * 1e3,
            angle_plus.to_degrees(),
            angle_minus.to_degrees()
        ),
    }
}

/// The fingertips' pose (base frame) and the opening the planner makes of an image grasp: the
/// viewpoint orientation, the fingertips as deep past the seen point as the planner sends them,
/// and the planner's opening (the width plus its margin, clamped to the gripper).
/// `base_t_camera` is the camera's optical frame.
pub fn image_grasp_pose(
    camera: &Camera,
    base_t_camera: &Isometry3<f64>,
    grasp: &ImageGrasp,
    plan: &PlanConfig,
) -> Result<(Isometry3<f64>, f64), String> {
    let camera_grasp = grasp_in_camera(camera, grasp).map_err(|e| format!("no grasp pose: {e}"))?;
    Ok((plan.fingertips(&(base_t_camera * camera_grasp), grasp.width_m), plan.opening(grasp.width_m)))
}

/// Judges an image grasp the way the loop would execute it: the pose and opening of
/// [`image_grasp_pose`], and the straight approach from the pre-grasp in 5 mm steps.
pub fn judge_image_grasp(
    scene: &Scene,
    gripper: &Gripper,
    camera: &Camera,
    base_t_camera: &Isometry3<f64>,
    grasp: &ImageGrasp,
    plan: &PlanConfig,
) -> Judgement {
    let (at, opening) = match image_grasp_pose(camera, base_t_camera, grasp, plan) {
        Ok(p) => p,
        Err(reason) => return Judgement { held: None, failure: Some(Failure::Missed), reason },
    };
    let steps = ((plan.approach_distance_m / 0.005).ceil() as usize).max(1);
    let approach: Vec<(Isometry3<f64>, f64)> = (0..steps)
        .map(|k| {
            let back = plan.approach_distance_m * (1.0 - k as f64 / steps as f64);
            (at * Translation3::new(0.0, 0.0, -back), opening)
        })
        .collect();
    judge(scene, gripper, &approach, &at, opening)
}

/// An object made ready for many containment tests: its bounding sphere (centre, radius) and
/// its parts placed in the base frame with their own bounding spheres, composed once per
/// judgement.
struct Solid {
    centre: Vector3<f64>,
    radius: f64,
    parts: Vec<SolidPart>,
}

struct SolidPart {
    shape: Shape,
    pose: Isometry3<f64>,
    /// The part's bounding sphere's radius about `pose`'s origin, widened by 1e-9 m against
    /// rounding.
    radius: f64,
}

impl SolidPart {
    /// Whether the part holds a base-frame point: outside its bounding sphere it cannot.
    fn holds(&self, p: &Vector3<f64>) -> bool {
        (p - self.pose.translation.vector).norm_squared() <= self.radius * self.radius
            && self.shape.contains_at(&self.pose, p)
    }
}

/// Distance from `p` to the box of half sides `half` placed at `pose` (0 inside).
fn box_distance(pose: &Isometry3<f64>, half: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let local = pose.inverse_transform_vector(&(p - pose.translation.vector));
    local.abs().zip_map(half, |l, h| (l - h).max(0.0)).norm()
}

impl Solid {
    fn of(object: &crate::scene::Object) -> Self {
        let (centre, radius) = object.bounding_sphere();
        let parts = object
            .part_poses()
            .map(|(shape, pose)| SolidPart { shape: shape.clone(), pose, radius: shape.bounding_radius() + 1e-9 })
            .collect();
        Self { centre, radius, parts }
    }

    /// The parts that can hold a point of the box at `pose` with half sides `half`: those whose
    /// bounding spheres reach it. No other part holds any of its grid points, so testing these
    /// alone gives the same answers.
    fn parts_near(&self, pose: &Isometry3<f64>, half: &Vector3<f64>) -> Vec<&SolidPart> {
        if box_distance(pose, half, &self.centre) > self.radius + 1e-9 {
            return Vec::new();
        }
        self.parts
            .iter()
            .filter(|part| box_distance(pose, half, &part.pose.translation.vector) <= part.radius)
            .collect()
    }
}

enum Collision {
    Table(f64),
    /// The object, and which part met it ("a finger" or "the palm").
    Object(usize, &'static str),
}

/// The first thing the fingers or palm at `pose` penetrate, if any.
fn collision(
    scene: &Scene,
    solids: &[Solid],
    gripper: &Gripper,
    pose: &Isometry3<f64>,
    opening_m: f64,
) -> Option<Collision> {
    // Contact closer than this does not count: the fingers may brush a surface.
    const SLACK_M: f64 = 0.001;
    for (part, centre, half) in gripper.boxes(opening_m) {
        let world = Isometry3::from_parts((pose * Point3::from(centre)).coords.into(), pose.rotation);
        let lowest =
            world.translation.vector.z - Shape::Box { half }.support(&(world.rotation.inverse() * -Vector3::z()));
        let depth = scene.table_height_m - lowest;
        if depth > SLACK_M {
            return Some(Collision::Table(depth));
        }
        // A grid over each box, 5 mm or finer, shrunk by the slack; tested against the parts
        // whose bounding spheres reach the grid's box, object by object in the scene's order.
        let inner = half.map(|h| (h - SLACK_M).max(0.0));
        let near: Vec<(usize, Vec<&SolidPart>)> = solids
            .iter()
            .enumerate()
            .map(|(o, solid)| (o, solid.parts_near(&world, &inner)))
            .filter(|(_, parts)| !parts.is_empty())
            .collect();
        if near.is_empty() {
            continue;
        }
        let steps = inner.map(|h| ((2.0 * h / 0.005).ceil() as usize).max(1));
        for i in 0..=steps.x {
            for j in 0..=steps.y {
                for k in 0..=steps.z {
                    let f = |n: usize, s: usize, h: f64| -h + 2.0 * h * n as f64 / s as f64;
                    let p = world * Point3::new(f(i, steps.x, inner.x), f(j, steps.y, inner.y), f(k, steps.z, inner.z));
                    if let Some((o, _)) = near.iter().find(|(_, parts)| parts.iter().any(|q| q.holds(&p.coords))) {
                        return Some(Collision::Object(*o, part));
                    }
                }
            }
        }
    }
    None
}

/// The width of object `i` along the line through `origin` in direction `dir`, if the line
/// crosses it.
fn width_along(scene: &Scene, i: usize, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<f64> {
    const FAR: f64 = 1.0;
    let only = CastScene::new(scene, |j| j == i);
    let a = only.cast_objects(&Ray { origin: origin + dir * FAR, dir: -dir }, 2.0 * FAR)?;
    let b = only.cast_objects(&Ray { origin: origin - dir * FAR, dir: *dir }, 2.0 * FAR)?;
    Some(2.0 * FAR - a.t - b.t)
}
