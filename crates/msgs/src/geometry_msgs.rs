//! `geometry_msgs`: points, vectors, quaternions, poses and transforms.

use serde::{Deserialize, Serialize};

use crate::definition::message;
use crate::std_msgs::{Header, HEADER};

/// A position in space (m).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// A direction or displacement in space.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// A rotation as a unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w (scalar) component.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Quaternion {
    /// The identity rotation.
    pub const IDENTITY: Quaternion = Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
}

/// A position and an orientation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// A pose with a header naming its frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose in `header.frame_id`.
    pub pose: Pose,
}

/// A rigid transform: translation then rotation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// The transform of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// The frame this transform places.
    pub child_frame_id: String,
    /// Pose of the child frame in the parent frame.
    pub transform: Transform,
}

message!(Point, POINT, "geometry_msgs/msg/Point", [], "float64 x\nfloat64 y\nfloat64 z\n");
message!(Vector3, VECTOR3, "geometry_msgs/msg/Vector3", [], "float64 x\nfloat64 y\nfloat64 z\n");
message!(
    Quaternion,
    QUATERNION,
    "geometry_msgs/msg/Quaternion",
    [],
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
);
message!(
    Pose,
    POSE,
    "geometry_msgs/msg/Pose",
    [POINT, QUATERNION],
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
);
message!(
    PoseStamped,
    POSE_STAMPED,
    "geometry_msgs/msg/PoseStamped",
    [HEADER, POSE],
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
);
message!(
    Transform,
    TRANSFORM,
    "geometry_msgs/msg/Transform",
    [VECTOR3, QUATERNION],
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
);
message!(
    TransformStamped,
    TRANSFORM_STAMPED,
    "geometry_msgs/msg/TransformStamped",
    [HEADER, TRANSFORM],
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
);
