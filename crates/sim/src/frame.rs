//! Camera frames as messages: what the simulated camera publishes, rendered from a scene and a
//! camera pose through a depth sensor model.

use ugrasp_msgs::{CameraInfo, Header, Image, SceneDescription, SceneObject, Time};
use ugrasp_robot::nalgebra::{Isometry3, Vector3};
use ugrasp_robot::{Camera, CameraMount, IkConfig, Jaco, BASE_LINK, OBSERVATION};

use crate::randomize::Look;
use crate::render::render_lit;
use crate::scene::Scene;

/// One camera frame: color, depth, calibration and object mask with the same stamp.
#[derive(Debug, Clone)]
pub struct Frame {
    /// rgb8 color.
    pub color: Image,
    /// 32FC1 depth (m), 0 where missing.
    pub depth: Image,
    /// Calibration.
    pub info: CameraInfo,
    /// mono8 object mask: 0 for the table, else the object's index + 1.
    pub mask: Image,
}

/// Renders the frame `camera` takes of `scene` from `base_t_camera` under `look`'s lights,
/// through its colour pipeline and depth sensor with noise drawn from `noise_seed`, on
/// `threads` threads.
pub fn camera_frame(
    scene: &Scene,
    camera: &Camera,
    base_t_camera: &Isometry3<f64>,
    look: &Look,
    noise_seed: u64,
    header: Header,
    threads: usize,
) -> Frame {
    let mut view = render_lit(scene, camera, base_t_camera, &look.lighting, threads);
    let depth = look.sensor.measure(&view, noise_seed);
    if let Some(effects) = &look.image {
        effects.apply(&mut view.color, view.width);
    }
    let (w, h) = (camera.width, camera.height);
    Frame {
        color: Image::from_rgb8(header.clone(), w, h, view.color),
        depth: Image::from_depth_m(header.clone(), w, h, &depth),
        mask: Image::from_mono8(header.clone(), w, h, view.mask),
        info: CameraInfo::pinhole(header, w, h, camera.fx, camera.fy, camera.cx, camera.cy),
    }
}

/// The camera's optical frame in the base frame at the observation pose (shipped arm and mount).
pub fn observation_camera_pose() -> anyhow::Result<Isometry3<f64>> {
    Ok(Jaco::new(IkConfig::default())?.forward(&OBSERVATION)? * CameraMount::shipped()?.ee_t_camera())
}

/// A frame of the random scene `seed` taken by `camera` from the observation pose through the
/// SR300 model: the frame tests and benchmarks use.
#[cfg(feature = "fixtures")]
pub fn observation_frame(camera: &Camera, seed: u64, stamp: Time) -> anyhow::Result<Frame> {
    let base_t_camera = observation_camera_pose()?;
    let scene = Scene::random(&crate::scene::SceneConfig::default(), seed);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    Ok(camera_frame(
        &scene,
        camera,
        &base_t_camera,
        &Look::fixed("sr300").map_err(anyhow::Error::msg)?,
        seed,
        Header::new(stamp, &CameraMount::shipped()?.frame),
        threads,
    ))
}

/// The scene as a message: its seed, the attempts made on it and each object's pose and size.
pub fn describe(scene: &Scene, attempts: u32, stamp: Time) -> SceneDescription {
    let objects = scene
        .objects
        .iter()
        .map(|o| {
            let extent = |d: Vector3<f64>| o.support(&d) + o.support(&-d);
            SceneObject {
                name: o.name.clone(),
                kind: o.kind.name().into(),
                pose: ugrasp_robot::pose_msg(&o.pose),
                size: ugrasp_robot::vector_msg(&Vector3::new(
                    extent(Vector3::x()),
                    extent(Vector3::y()),
                    extent(Vector3::z()),
                )),
            }
        })
        .collect();
    SceneDescription { header: Header::new(stamp, BASE_LINK), seed: scene.seed, attempts, objects }
}
