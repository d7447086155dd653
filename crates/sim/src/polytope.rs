//! Convex polyhedra: the part every shape without a closed form is made of (random hulls,
//! superquadrics, the sectors of mugs and bowls, a mesh file's convex pieces). The renderer and
//! the judge cast rays at its face planes; the engine gets the same vertices as a convex hull.
//!
//! The hull itself is parry's (glam math): converted here, so the rest of the world stays on
//! `k`'s nalgebra.

use rapier3d_f64::parry::transformation::try_convex_hull;
use rapier3d_f64::prelude::Vector;
use ugrasp_robot::nalgebra::{UnitQuaternion, Vector3};

/// A convex polyhedron in its part's frame: its vertices and its faces' planes.
#[derive(Debug, Clone, PartialEq)]
pub struct Polytope {
    vertices: Vec<Vector3<f64>>,
    /// Outward unit normal `n` and offset `h` of each face: inside is `n·p ≤ h`.
    planes: Vec<(Vector3<f64>, f64)>,
    triangles: Vec<[u32; 3]>,
    radius: f64,
}

/// The volume a closed triangle surface encloses, by the divergence theorem: positive when its
/// triangles are wound outward.
pub fn signed_volume(vertices: &[Vector3<f64>], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Faces whose normals differ by less than this (and offsets by less than a micrometre) are one
/// plane: a hull's coplanar triangles cost one test, not several.
const SAME_PLANE: f64 = 1e-9;

impl Polytope {
    /// The convex hull of `points` (m); an error when they span no volume (fewer than four,
    /// all on a plane, or not finite).
    pub fn hull(points: &[Vector3<f64>]) -> Result<Self, String> {
        if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(format!("point {i} is not finite"));
        }
        if points.len() < 4 {
            return Err(format!("{} points span no volume (at least 4)", points.len()));
        }
        let glam: Vec<Vector> = points.iter().map(|p| Vector::new(p.x, p.y, p.z)).collect();
        let (vertices, triangles) = try_convex_hull(&glam).map_err(|e| format!("no convex hull: {e:?}"))?;
        let vertices: Vec<Vector3<f64>> = vertices.iter().map(|v| Vector3::new(v.x, v.y, v.z)).collect();
        let mut planes: Vec<(Vector3<f64>, f64)> = Vec::with_capacity(triangles.len());
        for t in &triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-18) else { continue };
            let h = n.dot(&a);
            if !planes.iter().any(|(m, g)| (m - n).norm_squared() < SAME_PLANE && (g - h).abs() < 1e-6) {
                planes.push((n, h));
            }
        }
        let centroid = vertices.iter().sum::<Vector3<f64>>() / vertices.len().max(1) as f64;
        // A flat set of points gives a hull of two opposite faces: no volume.
        let thickness = planes.iter().map(|(n, h)| h - n.dot(&centroid)).fold(f64::INFINITY, f64::min);
        if planes.len() < 4 || thickness <= 1e-7 {
            return Err("the points span no volume (all on one plane)".into());
        }
        let radius = vertices.iter().map(|v| v.norm()).fold(0.0, f64::max);
        Ok(Self { vertices, planes, triangles, radius })
    }

    /// The hull's vertices (m).
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// The hull's surface as triangles over [`vertices`](Self::vertices), wound outward.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// How many distinct face planes it has.
    pub fn faces(&self) -> usize {
        self.planes.len()
    }

    /// Radius of the smallest origin-centred sphere holding it.
    pub fn bounding_radius(&self) -> f64 {
        self.radius
    }

    /// How far it reaches along the unit direction `d` (its support function).
    pub fn support(&self, d: &Vector3<f64>) -> f64 {
        self.vertices.iter().map(|v| v.dot(d)).fold(f64::NEG_INFINITY, f64::max)
    }

    /// Whether a point of its frame is inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.planes.iter().all(|(n, h)| n.dot(p) <= *h)
    }

    /// Its volume (m³).
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }

    /// Where a ray from `o` along the unit `d` first enters it: distance and outward normal. A
    /// ray that starts inside does not enter it.
    pub fn enter(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        // Clip the ray against every face's half-space: it enters at the last entering plane.
        let (mut t_near, mut t_far, mut normal) = (f64::NEG_INFINITY, f64::INFINITY, None);
        for (n, h) in &self.planes {
            let towards = n.dot(d);
            let gap = h - n.dot(o);
            if towards.abs() < 1e-15 {
                // Along the face's plane: outside only beyond rounding, so that a ray down the
                // seam between two neighbouring parts (a mug's sectors) meets them.
                if gap < -1e-12 {
                    return None;
                }
                continue;
            }
            let t = gap / towards;
            if towards < 0.0 {
                if t > t_near {
                    t_near = t;
                    normal = Some(*n);
                }
            } else {
                t_far = t_far.min(t);
            }
            if t_near > t_far {
                return None;
            }
        }
        (t_near > 1e-9).then_some(()).and(normal.map(|n| (t_near, n)))
    }

    /// The rotation that sets it down on its most stable face: the face nearest the centroid
    /// of its volume, turned to face straight down.
    pub fn resting_rotation(&self) -> UnitQuaternion<f64> {
        let centroid = self.volume_centroid();
        let (n, _) = self
            .planes
            .iter()
            .map(|(n, h)| (*n, h - n.dot(&centroid)))
            .fold((-Vector3::z(), f64::INFINITY), |best, f| if f.1 < best.1 { f } else { best });
        // Undefined only for a face straight up: half a turn about x sets it down.
        UnitQuaternion::rotation_between(&n, &-Vector3::z())
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
    }

    /// The centroid of its volume (m).
    pub fn volume_centroid(&self) -> Vector3<f64> {
        let (mut sum, mut volume) = (Vector3::zeros(), 0.0);
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i as usize]);
            let v = a.dot(&b.cross(&c)) / 6.0;
            sum += (a + b + c) * (v / 4.0);
            volume += v;
        }
        if volume > 0.0 {
            sum / volume
        } else {
            self.vertices.iter().sum::<Vector3<f64>>() / self.vertices.len() as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(half: f64) -> Polytope {
        let corners: Vec<Vector3<f64>> = (0..8)
            .map(|i| {
                let s = |b: usize| if i & b == 0 { -half } else { half };
                Vector3::new(s(1), s(2), s(4))
            })
            .collect();
        Polytope::hull(&corners).unwrap()
    }

    #[test]
    fn a_cube_hull_has_six_planes_and_the_cube_volume() {
        let c = cube(0.02);
        assert_eq!(c.faces(), 6);
        assert!((c.volume() - 0.04f64.powi(3)).abs() < 1e-12);
        assert!(c.contains(&Vector3::new(0.019, -0.019, 0.0)));
        assert!(!c.contains(&Vector3::new(0.021, 0.0, 0.0)));
        assert!((c.support(&Vector3::x()) - 0.02).abs() < 1e-12);
    }

    #[test]
    fn rays_enter_a_hull_on_the_face_they_meet() {
        let c = cube(0.02);
        let (t, n) = c.enter(&Vector3::new(0.005, 0.0, 1.0), &-Vector3::z()).unwrap();
        assert!((t - 0.98).abs() < 1e-12 && (n - Vector3::z()).norm() < 1e-12);
        let d = Vector3::new(-1.0, 0.0, -1.0).normalize();
        let (t, n) = c.enter(&Vector3::new(0.5, 0.0, 0.5), &d).unwrap();
        let p = Vector3::new(0.5, 0.0, 0.5) + d * t;
        assert!((p.x - 0.02).abs() < 1e-9 || (p.z - 0.02).abs() < 1e-9, "{p:?} {n:?}");
        assert!(c.enter(&Vector3::new(0.05, 0.0, 1.0), &-Vector3::z()).is_none(), "beside it");
        assert!(c.enter(&Vector3::zeros(), &Vector3::x()).is_none(), "from inside");
        assert!(c.enter(&Vector3::new(0.0, 0.0, 1.0), &Vector3::z()).is_none(), "away from it");
    }

    #[test]
    fn flat_or_too_few_or_non_finite_points_are_refused() {
        let flat: Vec<Vector3<f64>> =
            (0..6).map(|i| Vector3::new(f64::from(i).cos(), f64::from(i).sin(), 0.0)).collect();
        assert!(Polytope::hull(&flat).unwrap_err().contains("no volume"));
        assert!(Polytope::hull(&flat[..3]).unwrap_err().contains("3 points"));
        let mut bad = flat.clone();
        bad.push(Vector3::new(f64::NAN, 0.0, 1.0));
        assert!(Polytope::hull(&bad).unwrap_err().contains("point 6 is not finite"));
    }

    #[test]
    fn a_wedge_rests_on_its_broad_face() {
        // A wedge: broad bottom, a ridge on top; tipped over, it is set back on its bottom.
        let wedge = [
            [-0.03, -0.02, 0.0],
            [0.03, -0.02, 0.0],
            [-0.03, 0.02, 0.0],
            [0.03, 0.02, 0.0],
            [-0.03, 0.0, 0.02],
            [0.03, 0.0, 0.02],
        ]
        .map(|p| Vector3::new(p[0], p[1], p[2]));
        let tipped = UnitQuaternion::from_euler_angles(2.5, 0.3, 0.0);
        let w = Polytope::hull(&wedge.map(|p| tipped * p)).unwrap();
        let down = w.resting_rotation() * (tipped * -Vector3::z());
        assert!((down - -Vector3::z()).norm() < 1e-9, "{down:?}");
    }
}
