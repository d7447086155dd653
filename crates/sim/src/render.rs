//! The eye-in-hand camera's renderer: a CPU ray caster drawing color, ideal depth and the
//! object mask of a scene from a camera pose (the depth sensor models are in `sensor`).

use ugrasp_robot::nalgebra::{Isometry3, Vector3};
use ugrasp_robot::Camera;

use crate::raycast::{CastScene, Ray};
use crate::scene::Scene;

/// What the camera sees, before the depth sensor's imperfections.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// The camera's horizontal focal length (px): what a stereo sensor's disparity scales by.
    pub focal_px: f64,
    /// rgb8, row-major.
    pub color: Vec<u8>,
    /// Depth along the optical axis (m); 0 where a ray hits nothing.
    pub depth: Vec<f32>,
    /// 0 for the table or nothing, else the object's index + 1.
    pub mask: Vec<u8>,
    /// Cosine between the surface normal and the direction back to the camera.
    pub facing: Vec<f32>,
    /// Luminance of the surface's albedo in [0, 1].
    pub albedo: Vec<f32>,
    /// Whether the surface is specular.
    pub shiny: Vec<bool>,
}

/// The optical frame (x right, y down, z forward) above (x, y) of the base frame at `height`,
/// looking straight down, its x along the base's x.
pub fn looking_down(x: f64, y: f64, height: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        ugrasp_robot::nalgebra::Translation3::new(x, y, height),
        ugrasp_robot::nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    )
}

/// The optical frame at `eye` looking at `target`, its x axis as close to `x_hint` as the view
/// allows (y down in the image follows).
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>, x_hint: &Vector3<f64>) -> Isometry3<f64> {
    use ugrasp_robot::nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
    let z = (target - eye).normalize();
    let mut x = x_hint - z * x_hint.dot(&z);
    if x.norm() < 1e-9 {
        x = z.cross(&Vector3::y());
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(Translation3::from(*eye), UnitQuaternion::from_rotation_matrix(&rotation))
}

/// A distant light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Direction towards the light (base frame, unit).
    pub direction: Vector3<f64>,
    /// Its strength on a surface facing it, per RGB channel (a white light has three equal).
    pub color: [f64; 3],
}

/// How the scene is lit: distant lights, an ambient term, and whether objects cast shadows.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// The lights.
    pub lights: Vec<Light>,
    /// Share of the albedo seen without direct light.
    pub ambient: f64,
    /// Whether a light reaches a surface only where no object stands in its way (a shadow ray
    /// per light and pixel).
    pub shadows: bool,
}

impl Lighting {
    /// One white light of strength `diffuse` from `direction`, no shadows.
    pub fn single(direction: Vector3<f64>, ambient: f64, diffuse: f64) -> Self {
        Self { lights: vec![Light { direction, color: [diffuse; 3] }], ambient, shadows: false }
    }
}

impl Default for Lighting {
    /// Above, a little to the side.
    fn default() -> Self {
        Self::single(Vector3::new(0.3, 0.2, 1.0).normalize(), 0.35, 0.65)
    }
}

/// Renders `scene` as seen by `camera` at `base_t_camera` (optical frame: x right, y down, z
/// forward) under the default light, splitting rows over `threads` threads.
pub fn render(scene: &Scene, camera: &Camera, base_t_camera: &Isometry3<f64>, threads: usize) -> View {
    render_lit(scene, camera, base_t_camera, &Lighting::default(), threads)
}

/// Renders `scene` as `render` does, under `lighting`.
pub fn render_lit(
    scene: &Scene,
    camera: &Camera,
    base_t_camera: &Isometry3<f64>,
    lighting: &Lighting,
    threads: usize,
) -> View {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let cast = CastScene::new(scene, |_| true);
    let mut view = View {
        width: w,
        height: h,
        focal_px: camera.fx,
        color: vec![0; w * h * 3],
        depth: vec![0.0; w * h],
        mask: vec![0; w * h],
        facing: vec![0.0; w * h],
        albedo: vec![0.0; w * h],
        shiny: vec![false; w * h],
    };
    let threads = threads.clamp(1, h.max(1));
    let rows_per_band = h.div_ceil(threads);
    let ambient = lighting.ambient;
    // A highlight takes its light's hue at the full strength of a white one (0.7).
    let tints: Vec<[f64; 3]> = lighting
        .lights
        .iter()
        .map(|l| {
            let top = l.color.iter().fold(0.0f64, |m, &x| m.max(x)).max(1e-9);
            l.color.map(|x| x / top)
        })
        .collect();
    let origin = base_t_camera.translation.vector;
    std::thread::scope(|s| {
        let bands = view
            .color
            .chunks_mut(rows_per_band * w * 3)
            .zip(view.depth.chunks_mut(rows_per_band * w))
            .zip(view.mask.chunks_mut(rows_per_band * w))
            .zip(view.facing.chunks_mut(rows_per_band * w))
            .zip(view.albedo.chunks_mut(rows_per_band * w))
            .zip(view.shiny.chunks_mut(rows_per_band * w))
            .enumerate();
        for (band, (((((color, depth), mask), facing), albedo), shiny)) in bands {
            let (cast, tints) = (&cast, &tints);
            s.spawn(move || {
                for (i, d) in depth.iter_mut().enumerate() {
                    let (u, v) = (i % w, band * rows_per_band + i / w);
                    let dir_cam =
                        Vector3::new((u as f64 - camera.cx) / camera.fx, (v as f64 - camera.cy) / camera.fy, 1.0)
                            .normalize();
                    let ray = Ray { origin, dir: base_t_camera.rotation * dir_cam };
                    let Some(hit) = cast.cast(&ray, 10.0) else {
                        color[i * 3..i * 3 + 3].copy_from_slice(&[20, 20, 24]);
                        continue;
                    };
                    let material = hit.object.map_or(&scene.table, |o| &scene.objects[o].material);
                    let base = material.albedo_at(&hit.local);
                    let to_camera = -ray.dir;
                    // Per channel: the direct light and the highlight reaching the surface.
                    let (mut direct, mut highlight) = ([0.0f64; 3], [0.0f64; 3]);
                    for (light, tint) in lighting.lights.iter().zip(tints) {
                        let facing_light = hit.normal.dot(&light.direction);
                        if facing_light <= 0.0 && !material.shiny {
                            continue;
                        }
                        if lighting.shadows {
                            // From just off the surface, so the ray does not meet it.
                            let at = ray.origin + ray.dir * hit.t + hit.normal * 1e-6;
                            if cast.blocked(&Ray { origin: at, dir: light.direction }, 10.0) {
                                continue;
                            }
                        }
                        let specular = if material.shiny {
                            hit.normal.dot(&(light.direction + to_camera).normalize()).max(0.0).powi(40) * 0.7
                        } else {
                            0.0
                        };
                        for c in 0..3 {
                            direct[c] += light.color[c] * facing_light.max(0.0);
                            highlight[c] += specular * tint[c];
                        }
                    }
                    for c in 0..3 {
                        let value = f64::from(base[c]) * (ambient + direct[c]) + highlight[c];
                        color[i * 3 + c] = (value.clamp(0.0, 1.0) * 255.0).round() as u8;
                    }
                    *d = (hit.t * dir_cam.z) as f32;
                    mask[i] = hit.object.map_or(0, |o| (o + 1).min(255) as u8);
                    facing[i] = hit.normal.dot(&to_camera) as f32;
                    albedo[i] = 0.299 * base[0] + 0.587 * base[1] + 0.114 * base[2];
                    shiny[i] = material.shiny;
                }
            });
        }
    });
    view
}
