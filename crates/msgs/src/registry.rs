//! Every message type of the system by name, for tools that meet a type only at run time
//! (echo, record, info).

use crate::{decode, Message, MessageDefinition, Result};

/// A message type known at run time: its definition and a decoder to JSON for display.
#[derive(Debug)]
pub struct RegisteredType {
    /// The type's definition.
    pub definition: &'static MessageDefinition,
    /// Decodes a CDR payload of this type into JSON.
    pub to_json: fn(&[u8]) -> Result<serde_json::Value>,
}

fn to_json<M: Message>(bytes: &[u8]) -> Result<serde_json::Value> {
    let msg: M = decode(bytes)?;
    serde_json::to_value(&msg).map_err(|e| crate::Error::Custom(e.to_string()))
}

macro_rules! registry {
    ($($ty:ty),* $(,)?) => {
        /// All message types of the system.
        pub static TYPES: &[RegisteredType] = &[
            $(RegisteredType { definition: <$ty as Message>::DEFINITION, to_json: to_json::<$ty> }),*
        ];
    };
}

registry!(
    crate::Time,
    crate::Duration,
    crate::Header,
    crate::Clock,
    crate::Empty,
    crate::Point,
    crate::Vector3,
    crate::Quaternion,
    crate::Pose,
    crate::PoseStamped,
    crate::Transform,
    crate::TransformStamped,
    crate::TFMessage,
    crate::Image,
    crate::CameraInfo,
    crate::RegionOfInterest,
    crate::JointState,
    crate::JointTrajectory,
    crate::JointTrajectoryPoint,
    crate::GraspCandidate,
    crate::GraspCandidates,
    crate::GripperCommand,
    crate::ExecutionStatus,
    crate::GraspOutcome,
    crate::Counter,
    crate::NodeStatus,
    crate::Pixel,
    crate::NormalQuery,
    crate::SurfaceNormal,
    crate::NormalResponse,
    crate::PlanStatus,
    crate::ResetWorld,
    crate::SceneObject,
    crate::SceneDescription,
);

/// The registered type of a ROS 2 name (`sensor_msgs/msg/Image` or `sensor_msgs/Image`).
pub fn lookup(name: &str) -> Option<&'static RegisteredType> {
    TYPES.iter().find(|t| t.definition.name == name || t.definition.short_name() == name)
}
