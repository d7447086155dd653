//! The world's physics on rapier3d: the table, the objects as rigid bodies with mass, friction
//! and restitution drawn per scene, and the hand (palm and the two fingers of the parallel jaw)
//! following the arm. Whether a grasp holds is what the engine does with it.
//!
//! The hand is the judge's parallel jaw ([`Gripper`]), as the paper uses the Jaco's hand: the
//! palm a kinematic body set to the arm's pose each step, each finger a dynamic body on a
//! prismatic joint whose motor closes it at a finite speed with the gripper command's force
//! limit, so a finger stops on what it meets and squeezes with at most that force.
//!
//! Objects are unions of convex parts (boxes, cylinders, spheres, polytopes), so their exact
//! convex decomposition is the compound of their parts; the renderer casts rays at the same parts, so
//! what the camera sees is where the engine has the objects.
//!
//! Rapier's math is glam; the project's is `k`'s nalgebra: they meet here and in
//! [`crate::polytope`] only.

use rapier3d_f64::prelude::{
    ColliderBuilder, ColliderHandle, FrictionModel, Group, ImpulseJointHandle, InteractionGroups, InteractionTestMode,
    JointAxis, MotorModel, PhysicsWorld, Pose, PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle, Rotation,
    SharedShape, SpringCoefficients, Vector,
};
use serde::{Deserialize, Serialize};
use ugrasp_robot::nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use ugrasp_robot::SplitMix;

use crate::judge::Gripper;
use crate::scene::{Scene, Shape};

/// How the engine runs and what it draws per scene: every range is `[lowest, highest]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// The engine's fixed time step (s).
    pub dt_s: f64,
    /// Objects' density, drawn per object (kg/m³).
    pub density_kg_m3: [f64; 2],
    /// Objects' coefficient of friction, drawn per object (the contact's is the mean of both
    /// surfaces').
    pub friction: [f64; 2],
    /// Objects' restitution, drawn per object.
    pub restitution: [f64; 2],
    /// The finger pads' coefficient of friction.
    pub pad_friction: f64,
    /// The table top's coefficient of friction.
    pub table_friction: f64,
    /// Objects' angular damping (1/s): with `linear_damping`, the rolling resistance rapier's
    /// contacts lack — without it a ball or a lying cylinder rolls on for ever.
    pub angular_damping: f64,
    /// Objects' linear damping (1/s); see `angular_damping`.
    pub linear_damping: f64,
    /// Objects are dropped from this high above their resting height at a reset (m).
    pub drop_m: f64,
    /// Longest settling after a reset (s of simulated time).
    pub settle_s: f64,
    /// Each finger's speed (m/s).
    pub finger_speed_m_s: f64,
    /// The shake after the lift: how long (s).
    pub shake_s: f64,
    /// The shake's amplitude, up and down and sideways (m).
    pub shake_amplitude_m: f64,
    /// The shake's frequency (Hz).
    pub shake_hz: f64,
    /// Held: the object rose at least this far with the hand (m) and both fingers touch it.
    pub held_lift_m: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            dt_s: 1.0 / 240.0,
            density_kg_m3: [200.0, 900.0],
            friction: [0.3, 0.7],
            restitution: [0.0, 0.2],
            pad_friction: 0.8,
            table_friction: 0.6,
            angular_damping: 2.0,
            linear_damping: 1.0,
            drop_m: 0.005,
            settle_s: 3.0,
            finger_speed_m_s: 0.1,
            shake_s: 0.75,
            shake_amplitude_m: 0.01,
            shake_hz: 2.0,
            held_lift_m: 0.02,
        }
    }
}

impl PhysicsConfig {
    /// Checks every value, naming the key (`physics.<key>`) of the first that is wrong.
    pub fn validate(&self) -> anyhow::Result<()> {
        let range = |key: &str, r: [f64; 2], lo: f64, hi: f64| {
            anyhow::ensure!(
                r.iter().all(|v| v.is_finite()) && r[0] <= r[1] && r[0] >= lo && r[1] <= hi,
                "physics.{key}: {r:?} is not a range [lowest, highest] within [{lo}, {hi}]"
            );
            Ok(())
        };
        let value = |key: &str, v: f64, lo: f64, hi: f64| {
            anyhow::ensure!(v.is_finite() && v >= lo && v <= hi, "physics.{key}: {v} is not within [{lo}, {hi}]");
            Ok(())
        };
        value("dt_s", self.dt_s, 1e-4, 0.02)?;
        range("density_kg_m3", self.density_kg_m3, 10.0, 20_000.0)?;
        range("friction", self.friction, 0.0, 2.0)?;
        range("restitution", self.restitution, 0.0, 1.0)?;
        value("pad_friction", self.pad_friction, 0.0, 2.0)?;
        value("table_friction", self.table_friction, 0.0, 2.0)?;
        value("angular_damping", self.angular_damping, 0.0, 100.0)?;
        value("linear_damping", self.linear_damping, 0.0, 100.0)?;
        value("drop_m", self.drop_m, 0.0, 0.2)?;
        value("settle_s", self.settle_s, 0.0, 30.0)?;
        value("finger_speed_m_s", self.finger_speed_m_s, 1e-3, 2.0)?;
        value("shake_s", self.shake_s, 0.0, 10.0)?;
        value("shake_amplitude_m", self.shake_amplitude_m, 0.0, 0.1)?;
        value("shake_hz", self.shake_hz, 0.0, 20.0)?;
        value("held_lift_m", self.held_lift_m, 0.0, 0.5)?;
        Ok(())
    }

    /// The material drawn for object `index` of the scene drawn from `seed`.
    pub fn draw(&self, seed: u64, index: usize) -> Drawn {
        let mut rng = SplitMix(seed ^ 0xF15_1C5 ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let mut pick = |r: [f64; 2]| r[0] + (r[1] - r[0]) * rng.uniform();
        Drawn {
            density_kg_m3: pick(self.density_kg_m3),
            friction: pick(self.friction),
            restitution: pick(self.restitution),
        }
    }

    /// The hand's offset from the arm's pose `t_s` into the shake (base frame): up and down
    /// and sideways at the shake's frequency.
    pub fn shake_offset(&self, t_s: f64) -> Translation3<f64> {
        let phase = std::f64::consts::TAU * self.shake_hz * t_s;
        let a = self.shake_amplitude_m;
        Translation3::new(a * phase.sin(), 0.0, a * (2.0 * phase).sin())
    }
}

/// An object's physical material, drawn per scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drawn {
    /// Density (kg/m³).
    pub density_kg_m3: f64,
    /// Coefficient of friction.
    pub friction: f64,
    /// Restitution.
    pub restitution: f64,
}

/// One object in the engine.
#[derive(Debug, Clone)]
struct Body {
    name: String,
    handle: RigidBodyHandle,
    collider: ColliderHandle,
}

/// The hand in the engine.
#[derive(Debug, Clone)]
struct Hand {
    palm: RigidBodyHandle,
    palm_collider: ColliderHandle,
    fingers: [RigidBodyHandle; 2],
    finger_colliders: [ColliderHandle; 2],
    joints: [ImpulseJointHandle; 2],
    /// The palm's pose as last set; `None` until the arm's first pose.
    pose: Option<Isometry3<f64>>,
    /// The fingers' motor target, as an opening (m).
    target_m: f64,
}

/// Which body of the hand touches something.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandPart {
    /// The finger on the closing line's + side.
    FingerPlus,
    /// The finger on its − side.
    FingerMinus,
    /// The palm.
    Palm,
}

const TABLE: Group = Group::GROUP_1;
const OBJECTS: Group = Group::GROUP_2;
const HAND: Group = Group::GROUP_3;
/// Far from the scene: where the hand waits before the arm's first pose.
const PARKED_Z_M: f64 = 5.0;
/// A jump of the arm's pose larger than this between two updates moves the hand there at once
/// (a reset, a restarted driver) instead of sweeping it through the scene.
const TELEPORT_M: f64 = 0.05;

/// The table, the objects and the hand in rapier3d, stepped at a fixed time step.
pub struct Physics {
    config: PhysicsConfig,
    gripper: Gripper,
    world: PhysicsWorld,
    bodies: Vec<Body>,
    hand: Hand,
    table_height_m: f64,
    time_s: Option<f64>,
    steps: u64,
}

impl std::fmt::Debug for Physics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Physics")
            .field("objects", &self.bodies.iter().map(|b| &b.name).collect::<Vec<_>>())
            .field("time_s", &self.time_s)
            .field("steps", &self.steps)
            .finish()
    }
}

fn to_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion().coords;
    Pose::from_parts(Vector::new(t.x, t.y, t.z), Rotation::from_xyzw(q.x, q.y, q.z, q.w).normalize())
}

fn from_pose(p: &Pose) -> Isometry3<f64> {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

fn vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// A primitive as a parry shape in its part's frame.
fn shape_of(shape: &Shape) -> (SharedShape, Pose) {
    match *shape {
        Shape::Box { half } => (SharedShape::cuboid(half.x, half.y, half.z), Pose::IDENTITY),
        // A 32-sided prism, its faces touching the cylinder (0.5 % of the radius inside it):
        // parry's own cylinder on a flat face gives contacts that keep a lying cylinder rolling
        // at a constant speed whatever its damping; the prism rolls to a stop.
        Shape::Cylinder { radius, half_height } => {
            let points: Vec<Vector> = (0..CYLINDER_SIDES)
                .flat_map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / CYLINDER_SIDES as f64;
                    let (x, y) = (radius * a.cos(), radius * a.sin());
                    [Vector::new(x, y, -half_height), Vector::new(x, y, half_height)]
                })
                .collect();
            match SharedShape::convex_hull(&points) {
                Some(prism) => (prism, Pose::IDENTITY),
                None => (
                    SharedShape::cylinder(half_height, radius),
                    Pose::from_rotation(Rotation::from_rotation_x(std::f64::consts::FRAC_PI_2)),
                ),
            }
        }
        Shape::Sphere { radius } => (SharedShape::ball(radius), Pose::IDENTITY),
        Shape::Convex { ref hull } => {
            let points: Vec<Vector> = hull.vertices().iter().map(vector).collect();
            // A polytope is a hull of these points already: parry's can only fail where ours did.
            let shape = SharedShape::convex_hull(&points).unwrap_or_else(|| SharedShape::ball(hull.bounding_radius()));
            (shape, Pose::IDENTITY)
        }
    }
}

impl Physics {
    /// The engine for `scene`: the objects dropped and settled, their resting poses written
    /// back into `scene`. Objects that fall off the table while settling leave the scene.
    pub fn new(scene: &mut Scene, gripper: &Gripper, config: &PhysicsConfig) -> anyhow::Result<Self> {
        config.validate()?;
        let mut world = PhysicsWorld { gravity: Vector::new(0.0, 0.0, -9.81), ..PhysicsWorld::default() };
        world.integration_parameters.dt = config.dt_s;
        // rapier's tolerances scale with a length unit, 1 m by default (5 mm of penetration
        // left alone, contacts predicted 2 cm ahead): the table's objects are a few centimetres.
        world.integration_parameters.length_unit = LENGTH_UNIT_M;
        // Contacts twice as stiff as rapier's default (60 Hz, its default against fixed bodies):
        // a 20 N grip sinks the fingers about a millimetre into an object, not several.
        world.integration_parameters.contact_softness = SpringCoefficients::new(60.0, 10.0);
        // A Coulomb constraint per contact point: rapier's default solves one per four points
        // plus a twist, which lets a squeezed object slide out of a grip that holds.
        world.integration_parameters.friction_model = FrictionModel::Coulomb;
        let groups = |member: Group, filter: Group| InteractionGroups::new(member, filter, InteractionTestMode::And);

        // The table: a slab 2 m across whose top is the table's height.
        let table = ColliderBuilder::cuboid(1.0, 1.0, 0.05)
            .translation(Vector::new(0.0, 0.0, scene.table_height_m - 0.05))
            .friction(config.table_friction)
            .collision_groups(groups(TABLE, OBJECTS | HAND));
        world.insert(RigidBodyBuilder::fixed(), table);

        let mut bodies = Vec::with_capacity(scene.objects.len());
        for (i, object) in scene.objects.iter().enumerate() {
            let drawn = config.draw(scene.seed, i);
            let parts = object
                .parts
                .iter()
                .map(|p| {
                    let (shape, local) = shape_of(&p.shape);
                    (to_pose(&p.pose) * local, shape)
                })
                .collect();
            let collider = ColliderBuilder::compound(parts)
                .density(drawn.density_kg_m3)
                .friction(drawn.friction)
                .restitution(drawn.restitution)
                .collision_groups(groups(OBJECTS, TABLE | OBJECTS | HAND));
            let dropped = Translation3::new(0.0, 0.0, config.drop_m) * object.pose;
            let body = RigidBodyBuilder::dynamic()
                .pose(to_pose(&dropped))
                .angular_damping(config.angular_damping)
                .linear_damping(config.linear_damping)
                .ccd_enabled(true);
            let (handle, collider) = world.insert(body, collider);
            bodies.push(Body { name: object.name.clone(), handle, collider });
        }

        let hand = Self::build_hand(&mut world, gripper, config, groups(HAND, TABLE | OBJECTS));
        let mut physics = Self {
            config: config.clone(),
            gripper: gripper.clone(),
            world,
            bodies,
            hand,
            table_height_m: scene.table_height_m,
            time_s: None,
            steps: 0,
        };
        physics.settle(config.settle_s);
        physics.sync(scene);
        Ok(physics)
    }

    fn build_hand(world: &mut PhysicsWorld, g: &Gripper, config: &PhysicsConfig, groups: InteractionGroups) -> Hand {
        let parked = Pose::translation(0.0, 0.0, PARKED_Z_M);
        let mut boxes = g.boxes(g.max_opening_m).into_iter();
        let (_, palm_centre, palm_half) = boxes.nth(2).expect("the gripper has a palm");
        let palm_box = ColliderBuilder::cuboid(palm_half.x, palm_half.y, palm_half.z)
            .translation(vector(&palm_centre))
            .friction(config.pad_friction)
            .collision_groups(groups);
        let (palm, palm_collider) = world.insert(RigidBodyBuilder::kinematic_position_based().pose(parked), palm_box);
        let (t, l) = (g.finger_thickness_m, g.finger_length_m);
        let mut finger = |side: f64| {
            let x = side * (g.max_opening_m / 2.0 + t / 2.0);
            let body = RigidBodyBuilder::dynamic()
                .pose(parked * Pose::translation(x, 0.0, -l / 2.0))
                .gravity_scale(0.0)
                .ccd_enabled(true);
            let pad = ColliderBuilder::cuboid(t / 2.0, g.finger_width_m / 2.0, l / 2.0)
                .density(FINGER_DENSITY)
                .friction(config.pad_friction)
                .collision_groups(groups);
            let (handle, collider) = world.insert(body, pad);
            let limits = if side > 0.0 {
                [t / 2.0, g.max_opening_m / 2.0 + t / 2.0]
            } else {
                [-(g.max_opening_m / 2.0 + t / 2.0), -t / 2.0]
            };
            let joint = PrismaticJointBuilder::new(Vector::X)
                .local_anchor1(Vector::new(0.0, 0.0, -l / 2.0))
                .local_anchor2(Vector::ZERO)
                .limits(limits)
                .motor_model(MotorModel::ForceBased)
                .motor_position(x, FINGER_STIFFNESS, FINGER_DAMPING)
                .motor_max_force(OPEN_FORCE_N)
                .contacts_enabled(false);
            let joint = world.insert_impulse_joint(palm, handle, joint);
            (handle, collider, joint)
        };
        let (plus, minus) = (finger(1.0), finger(-1.0));
        Hand {
            palm,
            palm_collider,
            fingers: [plus.0, minus.0],
            finger_colliders: [plus.1, minus.1],
            joints: [plus.2, minus.2],
            pose: None,
            target_m: g.max_opening_m,
        }
    }

    /// Steps the engine with the hand where it is until every object sleeps, or `max_s` of
    /// simulated time; returns the time it took (s). Call [`Physics::sync`] after it.
    pub fn settle(&mut self, max_s: f64) -> f64 {
        let most = (max_s / self.config.dt_s).ceil() as usize;
        let mut taken = 0;
        while taken < most {
            self.world.step();
            taken += 1;
            if taken > 10 && self.bodies.iter().all(|b| self.world.bodies[b.handle].is_sleeping()) {
                break;
            }
        }
        self.steps += taken as u64;
        taken as f64 * self.config.dt_s
    }

    /// The configuration.
    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }

    /// Engine steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Moves the hand to the arm's pose `hand` (the grasp frame in the base frame) at `now_s`,
    /// the fingers toward `opening_m` with at most `force_n` each (0: the open position's
    /// force), stepping the engine at its fixed time step up to `now_s`.
    pub fn advance(&mut self, now_s: f64, hand: &Isometry3<f64>, opening_m: f64, force_n: f64) {
        let opening_m = opening_m.clamp(0.0, self.gripper.max_opening_m);
        let force = if force_n > 0.0 { force_n } else { OPEN_FORCE_N };
        let (Some(time_s), Some(from)) = (self.time_s, self.hand.pose) else {
            self.place_hand(hand, opening_m);
            self.time_s = Some(now_s);
            return;
        };
        if now_s <= time_s || now_s.is_nan() {
            // Time went back (a new clock), stands, or is no time at all: start from here.
            self.time_s = Some(now_s.max(time_s));
            return;
        }
        let jump = (from.translation.vector - hand.translation.vector).norm();
        let from = if jump > TELEPORT_M {
            self.place_hand(hand, self.hand.target_m);
            *hand
        } else {
            from
        };
        let dt = self.config.dt_s;
        // At most two seconds at once: a long silence of the arm is not replayed step by step.
        let steps = (((now_s - time_s) / dt).floor() as usize).min((2.0 / dt) as usize);
        if steps == 0 {
            return;
        }
        for k in 1..=steps {
            let f = k as f64 / steps as f64;
            let pose = Isometry3::from_parts(
                from.translation.vector.lerp(&hand.translation.vector, f).into(),
                from.rotation.slerp(&hand.rotation, f),
            );
            self.world.bodies[self.hand.palm].set_next_kinematic_position(to_pose(&pose));
            let dmax = self.config.finger_speed_m_s * 2.0 * dt;
            self.hand.target_m += (opening_m - self.hand.target_m).clamp(-dmax, dmax);
            self.set_fingers(self.hand.target_m, force);
            self.world.step();
            self.steps += 1;
        }
        self.hand.pose = Some(*hand);
        let advanced = steps as f64 * dt;
        self.time_s = Some(if now_s - time_s - advanced > dt { now_s } else { time_s + advanced });
    }

    fn set_fingers(&mut self, opening_m: f64, force_n: f64) {
        let t = self.gripper.finger_thickness_m;
        for (joint, side) in self.hand.joints.into_iter().zip([1.0, -1.0]) {
            if let Some(j) = self.world.impulse_joints.get_mut(joint, true) {
                let x = side * (opening_m / 2.0 + t / 2.0);
                j.data.set_motor_position(JointAxis::LinX, x, FINGER_STIFFNESS, FINGER_DAMPING);
                j.data.set_motor_max_force(JointAxis::LinX, force_n);
            }
        }
    }

    /// Puts the hand at `pose` at once, fingers at `opening_m`, at rest.
    fn place_hand(&mut self, pose: &Isometry3<f64>, opening_m: f64) {
        let (t, l) = (self.gripper.finger_thickness_m, self.gripper.finger_length_m);
        let palm = to_pose(pose);
        self.world.bodies[self.hand.palm].set_position(palm, true);
        for (finger, side) in self.hand.fingers.into_iter().zip([1.0, -1.0]) {
            let body = &mut self.world.bodies[finger];
            body.set_position(palm * Pose::translation(side * (opening_m / 2.0 + t / 2.0), 0.0, -l / 2.0), true);
            body.set_linvel(Vector::ZERO, true);
            body.set_angvel(Vector::ZERO, true);
        }
        self.hand.target_m = opening_m;
        self.set_fingers(opening_m, OPEN_FORCE_N);
        self.hand.pose = Some(*pose);
    }

    /// Writes the objects' poses into `scene`; objects that left the world (fell off the table,
    /// flung out of reach, or with a pose no longer finite) leave the scene and the engine, and
    /// their names are returned.
    pub fn sync(&mut self, scene: &mut Scene) -> Vec<String> {
        let floor = self.table_height_m - 0.2;
        let mut lost = Vec::new();
        for b in &self.bodies {
            let pose = *self.world.bodies[b.handle].position();
            let t = pose.translation;
            if !pose.is_finite() || t.z < floor || t.x.hypot(t.y) > 3.0 || t.z > 3.0 {
                lost.push((b.name.clone(), b.handle));
            } else if let Some(o) = scene.objects.iter_mut().find(|o| o.name == b.name) {
                o.pose = from_pose(&pose);
            }
        }
        for (name, handle) in &lost {
            self.world.remove_body(*handle);
            self.bodies.retain(|b| &b.name != name);
            scene.objects.retain(|o| &o.name != name);
        }
        lost.into_iter().map(|(name, _)| name).collect()
    }

    /// The hand's parts touching each object now: `(part, object)` pairs, in the order of the
    /// scene's objects.
    pub fn touching(&self) -> Vec<(HandPart, String)> {
        let parts = [
            (HandPart::FingerPlus, self.hand.finger_colliders[0]),
            (HandPart::FingerMinus, self.hand.finger_colliders[1]),
            (HandPart::Palm, self.hand.palm_collider),
        ];
        let mut touching = Vec::new();
        for b in &self.bodies {
            for (part, collider) in parts {
                if self.world.contact_pair(collider, b.collider).is_some_and(|p| p.has_any_active_contact()) {
                    touching.push((part, b.name.clone()));
                }
            }
        }
        touching
    }

    /// Sets an object's linear velocity (m/s, base frame): a push from outside the scene.
    /// Returns false when there is no such object.
    pub fn set_velocity(&mut self, name: &str, velocity: &Vector3<f64>) -> bool {
        let Some(b) = self.bodies.iter().find(|b| b.name == name) else { return false };
        self.world.bodies[b.handle].set_linvel(vector(velocity), true);
        true
    }

    /// An object's pose in the engine (base frame).
    pub fn object_pose(&self, name: &str) -> Option<Isometry3<f64>> {
        let b = self.bodies.iter().find(|b| b.name == name)?;
        Some(from_pose(self.world.bodies[b.handle].position()))
    }

    /// The palm's pose (the grasp frame) as the engine has it, once the arm has been seen.
    pub fn hand_pose(&self) -> Option<Isometry3<f64>> {
        self.hand.pose.map(|_| from_pose(self.world.bodies[self.hand.palm].position()))
    }

    /// The opening between the fingers' inner faces as the engine has them (m).
    pub fn opening(&self) -> f64 {
        let palm = *self.world.bodies[self.hand.palm].position();
        let x = |f: RigidBodyHandle| palm.inverse_transform_point(self.world.bodies[f].translation()).x;
        x(self.hand.fingers[0]) - x(self.hand.fingers[1]) - self.gripper.finger_thickness_m
    }
}

/// Sides of the prism that stands for a cylinder in the engine.
const CYLINDER_SIDES: usize = 32;
/// The scene's typical size for rapier's tolerances (m): 0.5 mm of penetration allowed,
/// contacts predicted 2 mm ahead.
const LENGTH_UNIT_M: f64 = 0.1;
/// Fingers' motor: a spring toward the target opening (N/m) and its damping (N·s/m), force
/// based, so that once a finger is stopped by an object the spring's pull, clipped to the
/// gripper command's force, is what squeezes.
const FINGER_STIFFNESS: f64 = 5000.0;
const FINGER_DAMPING: f64 = 100.0;
/// A finger's density (kg/m³): 0.3 kg for the judge's finger box, standing for the arm behind
/// it, so that contacts (whose stiffness scales with the bodies' masses) stay within a
/// millimetre under the grip.
const FINGER_DENSITY: f64 = 22_700.0;
/// The force that holds the fingers where the gripper has them when it does not grip (N).
const OPEN_FORCE_N: f64 = 100.0;
