//! Depth images of simple scenes rendered exactly, for tests and benchmarks.

use ugrasp_robot::nalgebra::Vector3;

use crate::normals::Pinhole;

/// The camera of the scenes: 640×480, f = 615 px, centred.
pub const CAMERA: Pinhole = Pinhole { fx: 615.0, fy: 615.0, cx: 319.5, cy: 239.5 };
/// Image width of the scenes.
pub const WIDTH: usize = 640;
/// Image height of the scenes.
pub const HEIGHT: usize = 480;

/// A surface a pixel's ray can hit.
#[derive(Debug, Clone, Copy)]
pub enum Surface {
    /// The plane through `point` with unit normal `normal`.
    Plane {
        /// A point of the plane.
        point: Vector3<f64>,
        /// Its unit normal.
        normal: Vector3<f64>,
    },
    /// A sphere.
    Sphere {
        /// Centre.
        centre: Vector3<f64>,
        /// Radius (m).
        radius: f64,
    },
}

impl Surface {
    /// Depth (z) where the ray through pixel (u, v) first meets the surface.
    pub fn depth_at(&self, camera: &Pinhole, u: f64, v: f64) -> Option<f64> {
        let ray = camera.back_project(u, v, 1.0);
        let t = match *self {
            Surface::Plane { point, normal } => {
                let denom = ray.dot(&normal);
                (denom.abs() > 1e-12).then(|| point.dot(&normal) / denom)?
            }
            Surface::Sphere { centre, radius } => {
                let (a, b, c) = (ray.dot(&ray), -2.0 * ray.dot(&centre), centre.dot(&centre) - radius * radius);
                let disc = b * b - 4.0 * a * c;
                (disc >= 0.0).then(|| (-b - disc.sqrt()) / (2.0 * a))?
            }
        };
        (t > 0.0).then_some(t)
    }

    /// The true unit normal facing the camera at the surface point `p`.
    pub fn normal_at(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let n = match *self {
            Surface::Plane { normal, .. } => normal,
            Surface::Sphere { centre, .. } => (p - centre).normalize(),
        };
        if n.dot(p) > 0.0 {
            -n
        } else {
            n
        }
    }
}

/// The depth image of the nearest of `surfaces` at each pixel (NaN where none is hit).
pub fn render(surfaces: &[Surface]) -> Vec<f32> {
    let mut depth = vec![f32::NAN; WIDTH * HEIGHT];
    for v in 0..HEIGHT {
        for u in 0..WIDTH {
            let nearest =
                surfaces.iter().filter_map(|s| s.depth_at(&CAMERA, u as f64, v as f64)).fold(f64::INFINITY, f64::min);
            if nearest.is_finite() {
                depth[v * WIDTH + u] = nearest as f32;
            }
        }
    }
    depth
}

/// A plane `distance` m ahead, tilted by `tilt` rad about the axis (cos a, sin a, 0).
pub fn tilted_plane(distance: f64, tilt: f64, axis_angle: f64) -> Surface {
    let axis = ugrasp_robot::nalgebra::Unit::new_normalize(Vector3::new(axis_angle.cos(), axis_angle.sin(), 0.0));
    let normal = ugrasp_robot::nalgebra::UnitQuaternion::from_axis_angle(&axis, tilt) * -Vector3::z();
    Surface::Plane { point: Vector3::new(0.0, 0.0, distance), normal }
}
