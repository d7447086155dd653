#![doc = include_str!("../README.md")]

mod builtin_interfaces;
mod cdr;
mod definition;
pub mod display;
mod error;
mod geometry_msgs;
mod registry;
mod rosgraph_msgs;
mod sensor_msgs;
mod std_msgs;
mod tf2_msgs;
mod trajectory_msgs;
mod type_hash;
mod ugrasp_msgs;

pub use builtin_interfaces::{Duration, Time, DURATION, TIME};
pub use cdr::CDR_LE_HEADER;
pub use definition::{Message, MessageDefinition};
pub use error::{Error, Result};
pub use geometry_msgs::{
    Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3, POINT, POSE, POSE_STAMPED, QUATERNION,
    TRANSFORM, TRANSFORM_STAMPED, VECTOR3,
};
pub use registry::{lookup, RegisteredType, TYPES};
pub use rosgraph_msgs::{Clock, CLOCK};
pub use sensor_msgs::{
    encodings, CameraInfo, Image, JointState, RegionOfInterest, CAMERA_INFO, IMAGE, JOINT_STATE, REGION_OF_INTEREST,
};
pub use std_msgs::{Empty, Header, EMPTY, HEADER};
pub use tf2_msgs::{TFMessage, TF_MESSAGE};
pub use trajectory_msgs::{JointTrajectory, JointTrajectoryPoint, JOINT_TRAJECTORY, JOINT_TRAJECTORY_POINT};
pub use type_hash::{ServiceDefinition, TypeHashError};
pub use ugrasp_msgs::{
    Counter, ExecutionStatus, GraspCandidate, GraspCandidates, GraspOutcome, GripperCommand, NodeStatus, NormalQuery,
    NormalResponse, Pixel, PlanStatus, ResetWorld, SceneDescription, SceneObject, SurfaceNormal, COMMAND_ARM, COUNTER,
    EXECUTION_STATUS, GET_NODE_STATUS, GRASP_CANDIDATE, GRASP_CANDIDATES, GRASP_OUTCOME, GRIPPER_COMMAND, NODE_STATUS,
    NORMAL_QUERY, NORMAL_RESPONSE, PIXEL, PLAN_STATUS, QUERY_NORMALS, RESET_WORLD, RESET_WORLD_SERVICE,
    SCENE_DESCRIPTION, SCENE_OBJECT, SERVICES, SURFACE_NORMAL,
};

/// Version of the wire layout of the project's own types; bump when a field changes.
pub const SCHEMA_VERSION: u32 = 1;

/// Encodes a message as little-endian CDR with its encapsulation header.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>> {
    cdr::to_vec(msg)
}

/// Decodes a message from little-endian CDR with its encapsulation header.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M> {
    cdr::from_slice(bytes)
}
