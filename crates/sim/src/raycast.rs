//! Ray casting against the scene: the renderer's rays and the grasp judge's closing lines.

use ugrasp_robot::nalgebra::{Isometry3, Point3, Vector3};

use crate::scene::{Scene, Shape};

/// A ray: origin and unit direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Origin.
    pub origin: Vector3<f64>,
    /// Unit direction.
    pub dir: Vector3<f64>,
}

impl Ray {
    /// Whether the ray (forward of its origin) may meet the sphere at `centre` of `radius`.
    pub fn may_meet(&self, centre: &Vector3<f64>, radius: f64) -> bool {
        let oc = centre - self.origin;
        let along = oc.dot(&self.dir);
        oc.norm_squared() - along * along <= radius * radius && along + radius >= 0.0
    }
}

/// Where a ray first enters a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the ray (m).
    pub t: f64,
    /// Outward unit normal there (frame of the ray).
    pub normal: Vector3<f64>,
    /// The object's index in the scene, or `None` for the table.
    pub object: Option<usize>,
    /// The hit point in the object's own frame (for its texture), or the table's frame.
    pub local: Vector3<f64>,
}

/// The first entry of a ray into a shape, in the shape's frame: distance and outward normal.
/// A ray that starts inside the shape does not enter it.
pub fn enter_shape(shape: &Shape, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    const EPS: f64 = 1e-9;
    match *shape {
        Shape::Sphere { radius } => {
            let b = o.dot(d);
            let c = o.norm_squared() - radius * radius;
            let disc = b * b - c;
            if c <= 0.0 || disc < 0.0 {
                return None;
            }
            let t = -b - disc.sqrt();
            (t > EPS).then(|| (t, (o + d * t) / radius))
        }
        Shape::Convex { ref hull } => hull.enter(o, d),
        Shape::Box { half } => {
            let (mut t_near, mut t_far, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
            for i in 0..3 {
                if d[i].abs() < 1e-15 {
                    if o[i].abs() > half[i] {
                        return None;
                    }
                    continue;
                }
                let (a, b) = ((-half[i] - o[i]) / d[i], (half[i] - o[i]) / d[i]);
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                if lo > t_near {
                    t_near = lo;
                    axis = i;
                }
                t_far = t_far.min(hi);
            }
            if t_near > t_far || t_near <= EPS {
                return None;
            }
            let mut n = Vector3::zeros();
            n[axis] = -d[axis].signum();
            Some((t_near, n))
        }
        Shape::Cylinder { radius, half_height } => {
            if o.x.hypot(o.y) <= radius && o.z.abs() <= half_height {
                return None;
            }
            let mut best: Option<(f64, Vector3<f64>)> = None;
            let mut offer = |t: f64, n: Vector3<f64>| {
                if t > EPS && best.is_none_or(|(b, _)| t < b) {
                    best = Some((t, n));
                }
            };
            let a = d.x * d.x + d.y * d.y;
            if a > 1e-15 {
                let b = o.x * d.x + o.y * d.y;
                let c = o.x * o.x + o.y * o.y - radius * radius;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    let p = o + d * t;
                    if p.z.abs() <= half_height {
                        offer(t, Vector3::new(p.x / radius, p.y / radius, 0.0));
                    }
                }
            }
            if d.z.abs() > 1e-15 {
                let cap = -half_height * d.z.signum();
                let t = (cap - o.z) / d.z;
                let p = o + d * t;
                if p.x.hypot(p.y) <= radius {
                    offer(t, Vector3::new(0.0, 0.0, -d.z.signum()));
                }
            }
            best
        }
    }
}

/// A scene made ready for many rays: each part's inverse pose and each object's bounds.
#[derive(Debug, Clone)]
pub struct CastScene {
    parts: Vec<CastPart>,
    objects: Vec<CastObject>,
    table_height_m: f64,
}

#[derive(Debug, Clone)]
struct CastObject {
    centre: Vector3<f64>,
    radius: f64,
    parts: std::ops::Range<usize>,
}

#[derive(Debug, Clone)]
struct CastPart {
    object: usize,
    /// The part's bounding sphere in the base frame.
    centre: Vector3<f64>,
    radius: f64,
    shape: Shape,
    pose: Isometry3<f64>,
    inverse: Isometry3<f64>,
    object_inverse: Isometry3<f64>,
}

impl CastScene {
    /// Prepares `scene`; `include` says which objects take part (all for the renderer).
    pub fn new(scene: &Scene, include: impl Fn(usize) -> bool) -> Self {
        let mut parts = Vec::new();
        let mut objects = Vec::new();
        for (i, object) in scene.objects.iter().enumerate().filter(|(i, _)| include(*i)) {
            let first = parts.len();
            for (shape, pose) in object.part_poses() {
                parts.push(CastPart {
                    object: i,
                    centre: pose.translation.vector,
                    radius: shape.bounding_radius(),
                    shape: shape.clone(),
                    pose,
                    inverse: pose.inverse(),
                    object_inverse: object.pose.inverse(),
                });
            }
            let (centre, radius) = object.bounding_sphere();
            objects.push(CastObject { centre, radius, parts: first..parts.len() });
        }
        Self { parts, objects, table_height_m: scene.table_height_m }
    }

    /// Where the ray enters each part it meets, in the scene's order, skipping the objects and
    /// (of objects with several) the parts whose bounding spheres it misses: most rays miss most
    /// objects, and a ray through a mug's sphere meets few of its wall's parts.
    fn entries<'a>(&'a self, ray: &'a Ray) -> impl Iterator<Item = (&'a CastPart, f64, Vector3<f64>)> + 'a {
        self.objects.iter().filter(move |object| ray.may_meet(&object.centre, object.radius)).flat_map(move |object| {
            let parts = &self.parts[object.parts.clone()];
            parts.iter().filter(move |part| parts.len() == 1 || ray.may_meet(&part.centre, part.radius)).filter_map(
                move |part| {
                    let o = part.inverse * Point3::from(ray.origin);
                    let d = part.inverse.rotation * ray.dir;
                    enter_shape(&part.shape, &o.coords, &d).map(|(t, n)| (part, t, n))
                },
            )
        })
    }

    /// The first object surface the ray enters, within `max_t`.
    pub fn cast_objects(&self, ray: &Ray, max_t: f64) -> Option<Hit> {
        let mut best: Option<(&CastPart, f64, Vector3<f64>)> = None;
        for (part, t, n) in self.entries(ray) {
            if t < best.map_or(max_t, |(_, b, _)| b) {
                best = Some((part, t, n));
            }
        }
        best.map(|(part, t, n)| {
            let world = ray.origin + ray.dir * t;
            Hit {
                t,
                normal: part.pose.rotation * n,
                object: Some(part.object),
                local: (part.object_inverse * Point3::from(world)).coords,
            }
        })
    }

    /// Whether the ray enters any object within `max_t`: a shadow ray's question, answered at
    /// the first part it meets rather than the nearest.
    pub fn blocked(&self, ray: &Ray, max_t: f64) -> bool {
        self.entries(ray).any(|(_, t, _)| t < max_t)
    }

    /// The first surface the ray enters, objects or the table top (an infinite plane).
    pub fn cast(&self, ray: &Ray, max_t: f64) -> Option<Hit> {
        let table = (ray.dir.z < -1e-12)
            .then(|| (self.table_height_m - ray.origin.z) / ray.dir.z)
            .filter(|t| *t > 0.0 && *t < max_t)
            .map(|t| Hit { t, normal: Vector3::z(), object: None, local: ray.origin + ray.dir * t });
        let limit = table.map_or(max_t, |h| h.t);
        self.cast_objects(ray, limit).or(table)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn down(x: f64, y: f64) -> (Vector3<f64>, Vector3<f64>) {
        (Vector3::new(x, y, 1.0), -Vector3::z())
    }

    #[test]
    fn each_shape_is_entered_at_its_surface_with_the_outward_normal() {
        let (o, d) = down(0.0, 0.0);
        let cases = [
            (Shape::Sphere { radius: 0.1 }, 0.9),
            (Shape::Box { half: Vector3::new(0.1, 0.2, 0.3) }, 0.7),
            (Shape::Cylinder { radius: 0.1, half_height: 0.2 }, 0.8),
        ];
        for (shape, t) in cases {
            let (got, n) = enter_shape(&shape, &o, &d).unwrap();
            assert!((got - t).abs() < 1e-12, "{shape:?}: {got}");
            assert!((n - Vector3::z()).norm() < 1e-12, "{shape:?}: {n:?}");
        }
        // From the side: the cylinder's wall, the sphere's equator.
        let (o, d) = (Vector3::new(1.0, 0.0, 0.0), -Vector3::x());
        let (t, n) = enter_shape(&Shape::Cylinder { radius: 0.1, half_height: 0.2 }, &o, &d).unwrap();
        assert!((t - 0.9).abs() < 1e-12 && (n - Vector3::x()).norm() < 1e-12);
        // Missing, and starting inside, do not enter.
        let (o, d) = down(0.5, 0.0);
        assert!(enter_shape(&Shape::Sphere { radius: 0.1 }, &o, &d).is_none());
        assert!(enter_shape(&Shape::Box { half: Vector3::new(1.0, 1.0, 2.0) }, &o, &d).is_none());
    }
}
