#![doc = include_str!("../README.md")]

mod arm;
mod camera;
mod convert;
mod error;
mod plan;
mod trajectory;

pub use arm::{
    pose_error, pose_from_xyz_rpy, IkConfig, Jaco, JointLimits, SplitMix, BASE_LINK, DOF, END_EFFECTOR_LINK,
    GRIPPER_JOINT, HOME, JACO_URDF, JOINT_NAMES, OBSERVATION, VERTICAL,
};
pub use camera::{
    align_with_normal, grasp_in_base, grasp_in_camera, observation_at_pitch, Camera, CameraMount, ImageGrasp,
    Orientation, CAMERA_MOUNT_TOML, CAMERA_TOML,
};
pub use convert::{point_msg, pose_msg, quaternion_msg, rotation_of, transform_msg, vector_msg};
pub use error::{Error, Result};
/// The nalgebra that `k` is built on: every kinematic type of this crate is one of its types.
pub use k::nalgebra;
pub use plan::{plan_grasp, GraspDepth, GraspPlan, GripperEvent, Phase, PlanConfig};
pub use trajectory::{
    cartesian_line, check_points, distance_to_segment, time_path, to_joint_trajectory, MotionLimits, TimedPoint,
};
