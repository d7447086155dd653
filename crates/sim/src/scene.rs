//! Tabletop scenes: objects built from primitives (boxes, cylinders, spheres, bottles and
//! irregular unions), their materials, and random scenes from a seed.
//!
//! Everything is in the arm's base frame (z up, the table top at z = `table_height_m`).

use std::sync::Arc;

use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ugrasp_robot::SplitMix;

use crate::mesh::MeshModel;
use crate::polytope::Polytope;
use crate::shapes;

/// A primitive solid in its own frame, centred at the origin.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A box with these half extents (m).
    Box {
        /// Half extents along x, y, z (m).
        half: Vector3<f64>,
    },
    /// A cylinder along z.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half height (m).
        half_height: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius (m).
        radius: f64,
    },
    /// A convex polyhedron (random hulls, superquadrics, sectors, a mesh file's pieces).
    Convex {
        /// Its vertices and faces, shared between the scenes that hold it.
        hull: Arc<Polytope>,
    },
}

impl Shape {
    /// Radius of the smallest origin-centred sphere holding the shape.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Box { half } => half.norm(),
            Shape::Cylinder { radius, half_height } => radius.hypot(half_height),
            Shape::Sphere { radius } => radius,
            Shape::Convex { ref hull } => hull.bounding_radius(),
        }
    }

    /// How far the shape reaches along the unit direction `d` (its support function).
    pub fn support(&self, d: &Vector3<f64>) -> f64 {
        match *self {
            Shape::Box { half } => half.x * d.x.abs() + half.y * d.y.abs() + half.z * d.z.abs(),
            Shape::Cylinder { radius, half_height } => half_height * d.z.abs() + radius * d.x.hypot(d.y),
            Shape::Sphere { radius } => radius,
            Shape::Convex { ref hull } => hull.support(d),
        }
    }

    /// Whether a point of the base frame is inside the shape placed at `pose`.
    pub fn contains_at(&self, pose: &Isometry3<f64>, p: &Vector3<f64>) -> bool {
        self.contains(&pose.inverse_transform_vector(&(p - pose.translation.vector)))
    }

    /// Whether a point of the shape's frame is inside it.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        match *self {
            Shape::Box { half } => p.x.abs() <= half.x && p.y.abs() <= half.y && p.z.abs() <= half.z,
            Shape::Cylinder { radius, half_height } => p.x.hypot(p.y) <= radius && p.z.abs() <= half_height,
            Shape::Sphere { radius } => p.norm() <= radius,
            Shape::Convex { ref hull } => hull.contains(p),
        }
    }
}

/// A primitive placed in its object's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// The solid.
    pub shape: Shape,
    /// Its pose in the object's frame.
    pub pose: Isometry3<f64>,
}

impl Part {
    /// A part at `xyz` in the object's frame, unrotated.
    pub fn at(shape: Shape, xyz: [f64; 3]) -> Self {
        Self { shape, pose: Isometry3::translation(xyz[0], xyz[1], xyz[2]) }
    }
}

/// The surface pattern of a material, in the object's own coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Texture {
    /// One color.
    Plain,
    /// Bands across the object's z axis, this far apart (m), alternating with `second`.
    Stripes {
        /// Band period (m).
        period_m: f64,
        /// The other color.
        second: [f32; 3],
    },
    /// A 3-D checkerboard of cells this big (m), alternating with `second`.
    Checker {
        /// Cell size (m).
        cell_m: f64,
        /// The other color.
        second: [f32; 3],
    },
    /// Smooth 3-D value noise of this feature size (m), blending the color into `second`.
    Noise {
        /// Feature size (m).
        scale_m: f64,
        /// The other color.
        second: [f32; 3],
    },
    /// Wood-like rings this far apart (m) around an axis along the frame's x, bent by noise.
    Wood {
        /// Ring spacing (m).
        period_m: f64,
        /// The dark grain's color.
        second: [f32; 3],
    },
    /// Specks: cells this big (m), a share `density` of them in `second`.
    Speckle {
        /// Speck size (m).
        cell_m: f64,
        /// Share of cells that are specks, in [0, 1].
        density: f64,
        /// The specks' color.
        second: [f32; 3],
    },
}

/// A number in [0, 1) fixed by an integer lattice point: the procedural textures' randomness,
/// the same on every machine.
fn lattice_hash(x: i64, y: i64, z: i64) -> f64 {
    let key = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    (SplitMix(key).next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1] at `p` (lattice units): trilinear over the lattice's hashes
/// with a smoothstep fade.
fn value_noise(p: &Vector3<f64>) -> f64 {
    let cell = p.map(f64::floor);
    let f = (p - cell).map(|t| t * t * (3.0 - 2.0 * t));
    let (x, y, z) = (cell.x as i64, cell.y as i64, cell.z as i64);
    let mut sum = 0.0;
    for corner in 0..8 {
        let (dx, dy, dz) = (corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
        let weight = (if dx == 1 { f.x } else { 1.0 - f.x })
            * (if dy == 1 { f.y } else { 1.0 - f.y })
            * (if dz == 1 { f.z } else { 1.0 - f.z });
        sum += weight * lattice_hash(x + dx, y + dy, z + dz);
    }
    sum
}

/// `a` blended into `b` by `t` in [0, 1].
fn blend(a: [f32; 3], b: [f32; 3], t: f64) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0) as f32;
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// How a surface looks to the color and depth cameras.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Albedo, linear RGB in [0, 1].
    pub color: [f32; 3],
    /// Surface pattern.
    pub texture: Texture,
    /// A specular surface: a highlight in color and, seen head-on, a hole in the depth.
    pub shiny: bool,
}

impl Material {
    /// The albedo at a point of the object's frame.
    pub fn albedo_at(&self, local: &Vector3<f64>) -> [f32; 3] {
        let odd = |v: i64| v.rem_euclid(2) == 1;
        match self.texture {
            Texture::Plain => self.color,
            Texture::Stripes { period_m, second } => {
                if odd((local.z / period_m).floor() as i64) {
                    second
                } else {
                    self.color
                }
            }
            Texture::Checker { cell_m, second } => {
                let cell = |v: f64| (v / cell_m).floor() as i64;
                if odd(cell(local.x) + cell(local.y) + cell(local.z)) {
                    second
                } else {
                    self.color
                }
            }
            Texture::Noise { scale_m, second } => {
                // Two octaves: blotches with finer grain in them.
                let p = local / scale_m;
                blend(self.color, second, 0.7 * value_noise(&p) + 0.3 * value_noise(&(p * 2.7)))
            }
            Texture::Wood { period_m, second } => {
                let bend = 0.8 * value_noise(&(local / (period_m * 3.0)));
                let rings = (local.y.hypot(local.z + 7.0 * period_m) / period_m + bend).fract();
                // Dark late-wood in a thin band of each ring.
                blend(self.color, second, ((rings - 0.75) / 0.25).max(0.0) * 0.9)
            }
            Texture::Speckle { cell_m, density, second } => {
                let cell = (local / cell_m).map(f64::floor);
                if lattice_hash(cell.x as i64, cell.y as i64, cell.z as i64) < density {
                    second
                } else {
                    self.color
                }
            }
        }
    }
}

/// What kind of object it is (its name says it too).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// A box.
    Box,
    /// An upright cylinder.
    Cylinder,
    /// A ball.
    Sphere,
    /// A bottle: body, shoulder and neck.
    Bottle,
    /// An irregular union of primitives (Dex-Net's adversarial objects).
    Adversarial,
    /// The convex hull of random points, resting on its most stable face.
    Hull,
    /// A convex superellipsoid (from box-like through ellipsoids to octahedra).
    Superquadric,
    /// A capsule lying on its side.
    Capsule,
    /// A random star-shaped polygon extruded into a flat prism.
    Extrusion,
    /// A two-part tool: a handle and a head across its end (T- or L-shaped).
    Tool,
    /// A mug: a hollow wall, a bottom and a handle.
    Mug,
    /// A bowl: a rounded hollow shell on a foot.
    Bowl,
    /// A mesh from a file (OBJ or STL), named after the file.
    Mesh,
}

impl ObjectKind {
    /// Every kind.
    pub const ALL: [ObjectKind; 13] = [
        ObjectKind::Box,
        ObjectKind::Cylinder,
        ObjectKind::Sphere,
        ObjectKind::Bottle,
        ObjectKind::Adversarial,
        ObjectKind::Hull,
        ObjectKind::Superquadric,
        ObjectKind::Capsule,
        ObjectKind::Extrusion,
        ObjectKind::Tool,
        ObjectKind::Mug,
        ObjectKind::Bowl,
        ObjectKind::Mesh,
    ];

    /// The kinds of the paper's families (household, adversarial, bottles): the simulated
    /// world's and the dataset's default.
    pub const PAPER: [ObjectKind; 5] =
        [ObjectKind::Box, ObjectKind::Cylinder, ObjectKind::Sphere, ObjectKind::Bottle, ObjectKind::Adversarial];

    /// The kind of a name (`box`, `cylinder`, …, `mesh`).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The kind's name.
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Box => "box",
            ObjectKind::Cylinder => "cylinder",
            ObjectKind::Sphere => "sphere",
            ObjectKind::Bottle => "bottle",
            ObjectKind::Adversarial => "adversarial",
            ObjectKind::Hull => "hull",
            ObjectKind::Superquadric => "superquadric",
            ObjectKind::Capsule => "capsule",
            ObjectKind::Extrusion => "extrusion",
            ObjectKind::Tool => "tool",
            ObjectKind::Mug => "mug",
            ObjectKind::Bowl => "bowl",
            ObjectKind::Mesh => "mesh",
        }
    }
}

/// A rigid object on the table: primitives in its own frame, placed by `pose`.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Unique name in the scene, e.g. `box_1`.
    pub name: String,
    /// Its kind.
    pub kind: ObjectKind,
    /// Its solids, in its own frame.
    pub parts: Vec<Part>,
    /// Its surface.
    pub material: Material,
    /// Its pose in the base frame.
    pub pose: Isometry3<f64>,
}

impl Object {
    /// Each part's pose in the base frame.
    pub fn part_poses(&self) -> impl Iterator<Item = (&Shape, Isometry3<f64>)> + '_ {
        self.parts.iter().map(|p| (&p.shape, self.pose * p.pose))
    }

    /// Centre and radius of a sphere holding the object (base frame).
    pub fn bounding_sphere(&self) -> (Vector3<f64>, f64) {
        let centre = self.pose.translation.vector;
        let radius =
            self.parts.iter().map(|p| p.pose.translation.vector.norm() + p.shape.bounding_radius()).fold(0.0, f64::max);
        (centre, radius)
    }

    /// How far the object reaches along the unit direction `d` of the base frame, from the
    /// base origin.
    pub fn support(&self, d: &Vector3<f64>) -> f64 {
        self.part_poses()
            .map(|(shape, pose)| pose.translation.vector.dot(d) + shape.support(&(pose.rotation.inverse() * d)))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Whether a base-frame point is inside the object.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.part_poses().any(|(shape, pose)| shape.contains_at(&pose, p))
    }

    /// Its radius in the table's plane (for placing objects apart).
    pub fn footprint_radius(&self) -> f64 {
        (0..16)
            .map(|i| {
                let a = f64::from(i) * std::f64::consts::TAU / 16.0;
                let d = Vector3::new(a.cos(), a.sin(), 0.0);
                self.support(&d) - self.pose.translation.vector.dot(&d)
            })
            .fold(0.0, f64::max)
    }

    /// Its height above the table.
    pub fn height(&self) -> f64 {
        self.support(&Vector3::z()) + self.support(&-Vector3::z())
    }
}

/// The table and what stands on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Height of the table top in the base frame (m).
    pub table_height_m: f64,
    /// The table's surface.
    pub table: Material,
    /// The objects.
    pub objects: Vec<Object>,
    /// The seed the scene was drawn from.
    pub seed: u64,
}

/// How random scenes are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneConfig {
    /// Centre of the area objects are placed in, base frame (m).
    pub centre_xy: [f64; 2],
    /// Half sides of that area (m).
    pub half_extent_m: [f64; 2],
    /// Fewest and most objects.
    pub objects: [usize; 2],
    /// Gap kept between objects (m).
    pub spacing_m: f64,
    /// Height of the table top (m).
    pub table_height_m: f64,
    /// The kinds objects are drawn from, uniformly.
    pub kinds: Vec<ObjectKind>,
    /// The meshes `ObjectKind::Mesh` draws from, uniformly (loaded by [`crate::mesh`]).
    pub meshes: Vec<Arc<MeshModel>>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        // Centred under the camera at the observation pose, well inside its view.
        Self {
            centre_xy: [0.0, -0.5],
            half_extent_m: [0.12, 0.10],
            objects: [1, 4],
            spacing_m: 0.03,
            table_height_m: 0.0,
            kinds: ObjectKind::PAPER.to_vec(),
            meshes: Vec::new(),
        }
    }
}

const PALETTE: [[f32; 3]; 10] = [
    [0.80, 0.15, 0.12],
    [0.15, 0.45, 0.80],
    [0.20, 0.65, 0.25],
    [0.90, 0.75, 0.10],
    [0.85, 0.45, 0.10],
    [0.55, 0.25, 0.65],
    [0.90, 0.90, 0.88],
    [0.05, 0.05, 0.06],
    [0.45, 0.30, 0.20],
    [0.10, 0.60, 0.60],
];

fn random_material(rng: &mut SplitMix) -> Material {
    let pick = |rng: &mut SplitMix| PALETTE[(rng.next_u64() % PALETTE.len() as u64) as usize];
    let color = pick(rng);
    let texture = match rng.next_u64() % 4 {
        0 => Texture::Stripes { period_m: rng.range(0.01, 0.03), second: pick(rng) },
        1 => Texture::Checker { cell_m: rng.range(0.01, 0.025), second: pick(rng) },
        _ => Texture::Plain,
    };
    Material { color, texture, shiny: rng.uniform() < 0.2 }
}

fn random_parts(kind: ObjectKind, rng: &mut SplitMix) -> Vec<Part> {
    match kind {
        ObjectKind::Box => {
            let half = Vector3::new(rng.range(0.015, 0.045), rng.range(0.015, 0.06), rng.range(0.02, 0.06));
            vec![Part::at(Shape::Box { half }, [0.0; 3])]
        }
        ObjectKind::Cylinder => {
            let (radius, half_height) = (rng.range(0.015, 0.04), rng.range(0.025, 0.07));
            vec![Part::at(Shape::Cylinder { radius, half_height }, [0.0; 3])]
        }
        ObjectKind::Sphere => vec![Part::at(Shape::Sphere { radius: rng.range(0.02, 0.045) }, [0.0; 3])],
        ObjectKind::Bottle => {
            let (r, h) = (rng.range(0.025, 0.04), rng.range(0.05, 0.08));
            let neck = r * 0.4;
            vec![
                Part::at(Shape::Cylinder { radius: r, half_height: h }, [0.0, 0.0, 0.0]),
                Part::at(Shape::Sphere { radius: r }, [0.0, 0.0, h]),
                Part::at(Shape::Cylinder { radius: neck, half_height: 0.025 }, [0.0, 0.0, h + r + 0.01]),
            ]
        }
        ObjectKind::Adversarial => {
            let n = 2 + (rng.next_u64() % 3) as usize;
            (0..n)
                .map(|i| {
                    let shape = match rng.next_u64() % 3 {
                        0 => Shape::Box {
                            half: Vector3::new(rng.range(0.01, 0.035), rng.range(0.01, 0.035), rng.range(0.015, 0.04)),
                        },
                        1 => Shape::Cylinder { radius: rng.range(0.01, 0.03), half_height: rng.range(0.015, 0.04) },
                        _ => Shape::Sphere { radius: rng.range(0.015, 0.035) },
                    };
                    // The first part is the core; the others stick out of it at random.
                    let spread = if i == 0 { 0.0 } else { 0.035 };
                    let offset = Translation3::new(
                        rng.range(-spread, spread),
                        rng.range(-spread, spread),
                        rng.range(-spread, spread) * 0.5,
                    );
                    let tilt = UnitQuaternion::from_euler_angles(
                        rng.range(-0.6, 0.6),
                        rng.range(-0.6, 0.6),
                        rng.range(0.0, 3.2),
                    );
                    Part { shape, pose: Isometry3::from_parts(offset, tilt) }
                })
                .collect()
        }
        ObjectKind::Hull => or_box(shapes::random_hull(rng)),
        ObjectKind::Superquadric => or_box(shapes::random_superquadric(rng)),
        ObjectKind::Capsule => or_box(shapes::random_capsule(rng)),
        ObjectKind::Extrusion => or_box(shapes::random_extrusion(rng)),
        ObjectKind::Tool => shapes::random_tool(rng),
        ObjectKind::Mug => or_box(shapes::random_mug(rng)),
        ObjectKind::Bowl => or_box(shapes::random_bowl(rng)),
        // Drawn from the loaded meshes by `Scene::random`.
        ObjectKind::Mesh => Vec::new(),
    }
}

/// The parts built, or a 4 cm cube where the drawn numbers could not make the shape (the
/// ranges keep every draw valid: this is a guard, not a path).
fn or_box(parts: Result<Vec<Part>, String>) -> Vec<Part> {
    parts.unwrap_or_else(|_| vec![Part::at(Shape::Box { half: Vector3::repeat(0.02) }, [0.0; 3])])
}

impl Scene {
    /// An empty table.
    pub fn empty(table_height_m: f64, seed: u64) -> Self {
        let table = Material {
            color: [0.62, 0.55, 0.45],
            texture: Texture::Checker { cell_m: 0.05, second: [0.55, 0.48, 0.40] },
            shiny: false,
        };
        Self { table_height_m, table, objects: Vec::new(), seed }
    }

    /// A random scene drawn from `seed`: the same seed always gives the same scene.
    pub fn random(config: &SceneConfig, seed: u64) -> Self {
        let mut rng = SplitMix(seed ^ 0x5CE1_E5EE_D000_0000);
        let mut scene = Self::empty(config.table_height_m, seed);
        let span = config.objects[1].saturating_sub(config.objects[0]) as u64 + 1;
        let count = config.objects[0] + (rng.next_u64() % span) as usize;
        let kinds = if config.kinds.is_empty() { &ObjectKind::PAPER[..] } else { &config.kinds[..] };
        let mut tries = 0;
        while scene.objects.len() < count && tries < 200 {
            tries += 1;
            let kind = kinds[(rng.next_u64() % kinds.len() as u64) as usize];
            let (parts, stem) = if kind == ObjectKind::Mesh {
                // No mesh loaded: the draw is spent, as a crowded table spends it.
                if config.meshes.is_empty() {
                    continue;
                }
                let model = &config.meshes[(rng.next_u64() % config.meshes.len() as u64) as usize];
                (model.parts.clone(), model.name.clone())
            } else {
                (random_parts(kind, &mut rng), kind.name().to_owned())
            };
            let material = random_material(&mut rng);
            let xy = [
                config.centre_xy[0] + rng.range(-config.half_extent_m[0], config.half_extent_m[0]),
                config.centre_xy[1] + rng.range(-config.half_extent_m[1], config.half_extent_m[1]),
            ];
            let yaw = UnitQuaternion::from_euler_angles(0.0, 0.0, rng.range(0.0, std::f64::consts::TAU));
            let name = format!("{stem}_{}", scene.objects.len() + 1);
            let mut object = Object {
                name,
                kind,
                parts,
                material,
                pose: Isometry3::from_parts(Translation3::new(xy[0], xy[1], 0.0), yaw),
            };
            object.rest_on(config.table_height_m);
            let free = scene.objects.iter().all(|o| {
                let d = (o.pose.translation.vector.xy() - object.pose.translation.vector.xy()).norm();
                d > o.footprint_radius() + object.footprint_radius() + config.spacing_m
            });
            if free {
                scene.objects.push(object);
            }
        }
        scene
    }

    /// The object with this name.
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }
}

impl Object {
    /// Moves the object up or down so that it stands on a table top at `table_height_m`.
    pub fn rest_on(&mut self, table_height_m: f64) {
        let lowest = -self.support(&-Vector3::z());
        self.pose.translation.vector.z += table_height_m - lowest;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_scenes_are_reproducible_and_objects_stand_on_the_table_apart() {
        let config = SceneConfig::default();
        for seed in 0..30 {
            let a = Scene::random(&config, seed);
            assert_eq!(a, Scene::random(&config, seed));
            assert!((config.objects[0]..=config.objects[1]).contains(&a.objects.len()));
            for (i, o) in a.objects.iter().enumerate() {
                let lowest = -o.support(&-Vector3::z());
                assert!(lowest.abs() < 1e-9, "{} floats at {lowest}", o.name);
                for p in &a.objects[i + 1..] {
                    let d = (o.pose.translation.vector.xy() - p.pose.translation.vector.xy()).norm();
                    assert!(d > o.footprint_radius() + p.footprint_radius(), "{} overlaps {}", o.name, p.name);
                }
            }
        }
        assert_ne!(Scene::random(&config, 1), Scene::random(&config, 2));
    }

    #[test]
    fn support_and_containment_agree_for_each_shape() {
        let shapes = [
            Shape::Box { half: Vector3::new(0.02, 0.03, 0.04) },
            Shape::Cylinder { radius: 0.03, half_height: 0.05 },
            Shape::Sphere { radius: 0.025 },
        ];
        for shape in shapes {
            for d in [Vector3::x(), Vector3::y(), Vector3::z(), -Vector3::z()] {
                let s = shape.support(&d);
                assert!(shape.contains(&(d * (s - 1e-6))), "{shape:?} along {d:?}");
                assert!(!shape.contains(&(d * (s + 1e-4))), "{shape:?} along {d:?}");
            }
        }
    }
}
