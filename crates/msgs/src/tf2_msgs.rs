//! `tf2_msgs`: TFMessage.

use serde::{Deserialize, Serialize};

use crate::definition::message;
use crate::geometry_msgs::{TransformStamped, TRANSFORM_STAMPED};

/// A batch of transforms, as published on `/tf`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

message!(
    TFMessage,
    TF_MESSAGE,
    "tf2_msgs/msg/TFMessage",
    [TRANSFORM_STAMPED],
    "geometry_msgs/TransformStamped[] transforms\n"
);
