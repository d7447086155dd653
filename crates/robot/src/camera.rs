//! From an image grasp to a pose in the base frame (the paper's Eq. 3):
//! pixel, depth, angle → camera frame (intrinsics) → base frame (base_T_ee · ee_T_camera).

use k::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::arm::pose_from_xyz_rpy;
use crate::error::{Error, Result};

/// The camera mount shipped with the project.
pub const CAMERA_MOUNT_TOML: &str = include_str!("../../../config/robot/camera_mount.toml");

/// The camera intrinsics shipped with the project (SR300 at 640×480).
pub const CAMERA_TOML: &str = include_str!("../../../config/camera/sr300.toml");

/// Where the eye-in-hand camera sits on the hand.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Name of the camera's optical frame.
    pub frame: String,
    /// Translation of the optical frame in the end-effector frame (m).
    pub xyz: [f64; 3],
    /// Rotation of the optical frame in the end-effector frame, roll-pitch-yaw (rad).
    pub rpy: [f64; 3],
}

impl CameraMount {
    /// The shipped mount.
    pub fn shipped() -> Result<Self> {
        Self::from_toml("config/robot/camera_mount.toml", CAMERA_MOUNT_TOML)
    }

    /// A mount from TOML text (`file` names it in errors).
    pub fn from_toml(file: &str, text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::Config { file: file.into(), reason: e.to_string() })
    }

    /// ee_T_camera: the optical frame in the end-effector frame.
    pub fn ee_t_camera(&self) -> Isometry3<f64> {
        pose_from_xyz_rpy(self.xyz, self.rpy)
    }
}

/// A pinhole camera with its image size and depth range.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// Nearest depth it measures (m).
    pub min_depth_m: f64,
    /// Farthest depth it measures (m).
    pub max_depth_m: f64,
}

impl Camera {
    /// The shipped camera.
    pub fn shipped() -> Result<Self> {
        Self::from_toml("config/camera/sr300.toml", CAMERA_TOML)
    }

    /// A camera from TOML text (`file` names it in errors).
    pub fn from_toml(file: &str, text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| Error::Config { file: file.into(), reason: e.to_string() })
    }

    /// The point at pixel (u, v) and depth z (m) in the optical frame (x right, y down, z forward).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// The pixel (u, v) of a point in the optical frame.
    pub fn project(&self, p: &Vector3<f64>) -> (f64, f64) {
        (self.cx + self.fx * p.x / p.z, self.cy + self.fy * p.y / p.z)
    }
}

/// A grasp found in an image: centre, depth, angle, opening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageGrasp {
    /// Column (px).
    pub u: f64,
    /// Row (px).
    pub v: f64,
    /// Depth of the centre along the optical axis (m).
    pub depth_m: f64,
    /// Angle of the closing line in the image, anticlockwise as seen (image y down) (rad).
    pub angle: f64,
    /// Opening (m).
    pub width_m: f64,
}

/// How the grasp's approach is oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Orientation {
    /// The camera's viewpoint, turned about the optical axis by the grasp angle (the paper's default).
    Viewpoint,
    /// The approach along the inward surface normal, by the shortest arc from the optical axis.
    SurfaceNormal,
}

/// The grasp frame in the optical frame, viewpoint orientation: z along the optical axis
/// (the approach), x along the closing line. An angle φ anticlockwise on screen is the image
/// direction (cos φ, −sin φ), since image y points down: a turn of −φ about the optical axis.
pub fn grasp_in_camera(camera: &Camera, grasp: &ImageGrasp) -> Result<Isometry3<f64>> {
    for (what, v) in [("u", grasp.u), ("v", grasp.v), ("depth", grasp.depth_m), ("angle", grasp.angle)] {
        if !v.is_finite() {
            return Err(Error::NotFinite { what: format!("grasp {what}") });
        }
    }
    let p = camera.back_project(grasp.u, grasp.v, grasp.depth_m);
    Ok(Isometry3::from_parts(Translation3::from(p), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -grasp.angle)))
}

/// The grasp re-oriented so that it approaches along the inward surface normal: `approach` is
/// the shortest-arc rotation taking the optical axis onto the inward normal (as the
/// normal-estimation node answers it). The closing line turns with it as little as possible.
pub fn align_with_normal(camera_grasp: &Isometry3<f64>, approach: &UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(camera_grasp.translation, approach * camera_grasp.rotation)
}

/// The grasp in the base frame: base_T_ee (forward kinematics at the frame's stamp) ·
/// ee_T_camera · camera_T_grasp.
pub fn grasp_in_base(
    base_t_ee: &Isometry3<f64>,
    ee_t_camera: &Isometry3<f64>,
    camera_grasp: &Isometry3<f64>,
) -> Isometry3<f64> {
    base_t_ee * ee_t_camera * camera_grasp
}

/// The arm's joints that show the table from the observation pose's viewpoint tilted by
/// `pitch_deg` (0 looks straight down as [`OBSERVATION`](crate::OBSERVATION) does): the camera
/// turned about one of its own horizontal axes through the point its optical axis meets the
/// table (the first tilt the arm reaches), so the same
/// spot stays in the centre of the image (the paper's 22.5° and 45° views of the bottle set).
pub fn observation_at_pitch(arm: &crate::Jaco, mount: &CameraMount, pitch_deg: f64) -> Result<[f64; crate::DOF]> {
    use k::nalgebra::Unit;
    let q0 = crate::OBSERVATION;
    if pitch_deg == 0.0 {
        return Ok(q0);
    }
    let ee_t_camera = mount.ee_t_camera();
    let camera = arm.forward(&q0)? * ee_t_camera;
    let axis = camera.rotation * Vector3::z();
    if axis.z.abs() < 1e-6 {
        return Err(Error::Config {
            file: "config/robot/camera_mount.toml".into(),
            reason: "at the observation pose the camera does not look at the table".into(),
        });
    }
    let look_at = camera.translation.vector + axis * (-camera.translation.vector.z / axis.z);
    let mut last = None;
    // About the camera's x or y axis, either sense: the first the arm reaches.
    for (axis, sign) in [(Vector3::x(), 1.0), (Vector3::x(), -1.0), (Vector3::y(), 1.0), (Vector3::y(), -1.0)] {
        let turn_axis = Unit::new_normalize(camera.rotation * axis);
        let turn = UnitQuaternion::from_axis_angle(&turn_axis, sign * pitch_deg.to_radians());
        let about = Translation3::from(look_at) * turn * Translation3::from(-look_at);
        let hand = about * camera * ee_t_camera.inverse();
        match arm.inverse(&hand, &q0) {
            Ok(q) => return Ok(std::array::from_fn(|j| q[j])),
            Err(e) => last = Some(e),
        }
    }
    Err(last.expect("tried both senses"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_load() {
        let cam = Camera::shipped().unwrap();
        assert_eq!((cam.width, cam.height), (640, 480));
        let mount = CameraMount::shipped().unwrap();
        assert_eq!(mount.frame, "camera_color_optical_frame");
        assert!(Camera::from_toml("x.toml", "width = 3").unwrap_err().to_string().starts_with("x.toml: "));
    }

    #[test]
    fn projection_inverts_back_projection() {
        let cam = Camera::shipped().unwrap();
        let p = cam.back_project(100.0, 400.0, 0.7);
        let (u, v) = cam.project(&p);
        assert!((u - 100.0).abs() < 1e-9 && (v - 400.0).abs() < 1e-9);
    }
}
