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
    /// Encodes JSON as this type, its fields over the type's defaults (so `{}` is the default
    /// message and `{"seed": 3}` sets one field).
    pub from_json: fn(&serde_json::Value) -> Result<Vec<u8>>,
}

fn to_json<M: Message>(bytes: &[u8]) -> Result<serde_json::Value> {
    let msg: M = decode(bytes)?;
    serde_json::to_value(&msg).map_err(|e| crate::Error::Custom(e.to_string()))
}

fn from_json<M: Message + Default>(value: &serde_json::Value) -> Result<Vec<u8>> {
    let custom = |e: serde_json::Error| crate::Error::Custom(e.to_string());
    let mut merged = serde_json::to_value(M::default()).map_err(custom)?;
    merge(&mut merged, value, M::DEFINITION.name)?;
    let msg: M = serde_json::from_value(merged).map_err(custom)?;
    crate::encode(&msg)
}

/// Writes `over` onto `base`, object fields one by one, anything else whole; a field the type
/// does not have is an error that names it (`at` is the path so far), not silently dropped.
fn merge(base: &mut serde_json::Value, over: &serde_json::Value, at: &str) -> Result<()> {
    match (base, over) {
        (serde_json::Value::Object(base), serde_json::Value::Object(over)) => {
            for (key, value) in over {
                let Some(slot) = base.get_mut(key) else {
                    let fields: Vec<&str> = base.keys().map(String::as_str).collect();
                    return Err(crate::Error::Custom(format!(
                        "{at} has no field '{key}'; its fields: {}",
                        fields.join(", ")
                    )));
                };
                merge(slot, value, &format!("{at}.{key}"))?;
            }
        }
        (base, over) => *base = over.clone(),
    }
    Ok(())
}

macro_rules! registry {
    ($($ty:ty),* $(,)?) => {
        /// All message types of the system.
        pub static TYPES: &[RegisteredType] = &[
            $(RegisteredType {
                definition: <$ty as Message>::DEFINITION,
                to_json: to_json::<$ty>,
                from_json: from_json::<$ty>,
            }),*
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_fills_fields_over_the_defaults_and_names_unknown_ones() {
        let reset = lookup("ugrasp_msgs/msg/ResetWorld").unwrap();
        let bytes = (reset.from_json)(&serde_json::json!({ "seed": 3 })).unwrap();
        let msg: crate::ResetWorld = crate::decode(&bytes).unwrap();
        assert_eq!((msg.use_seed, msg.seed), (false, 3));
        let err = (reset.from_json)(&serde_json::json!({ "sed": 3 })).unwrap_err().to_string();
        assert!(err.contains("no field 'sed'") && err.contains("use_seed, seed"), "{err}");
        let empty = lookup("std_msgs/msg/Empty").unwrap();
        assert!((empty.from_json)(&serde_json::json!({})).is_ok());
        let wrong = (reset.from_json)(&serde_json::json!({ "seed": "three" }));
        assert!(wrong.is_err());
    }
}
