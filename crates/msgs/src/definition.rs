//! Message definitions: ROS 2 type names and `.msg` text, as rosbag2 and Foxglove expect them.

use serde::de::DeserializeOwned;
use serde::Serialize;

/// The ROS 2 name and `.msg` definition of one message type, with the types it uses.
#[derive(Debug)]
pub struct MessageDefinition {
    /// Full ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    pub name: &'static str,
    /// The type's own definition in `.msg` syntax (field order is wire order).
    pub text: &'static str,
    /// Message types that appear as fields, directly.
    pub dependencies: &'static [&'static MessageDefinition],
}

/// The rule line that separates dependent definitions in a `ros2msg` schema.
const SEPARATOR: &str = "================================================================================";

impl MessageDefinition {
    /// The type name without the `msg` namespace: `sensor_msgs/Image`.
    pub fn short_name(&self) -> String {
        self.name.replacen("/msg/", "/", 1)
    }

    /// The full `ros2msg` schema text: this definition, then each dependency (transitively,
    /// each once) after a line of 80 `=` and a line `MSG: pkg/Type`, as rosbag2 writes it.
    pub fn schema_text(&self) -> String {
        let mut seen: Vec<&'static str> = vec![self.name];
        let mut order: Vec<&'static MessageDefinition> = Vec::new();
        collect(self, &mut seen, &mut order);
        let mut text = self.text.trim_end().to_owned();
        text.push('\n');
        for dep in order {
            text.push_str(SEPARATOR);
            text.push('\n');
            text.push_str("MSG: ");
            text.push_str(&dep.short_name());
            text.push('\n');
            text.push_str(dep.text.trim_end());
            text.push('\n');
        }
        text
    }
}

fn collect(def: &MessageDefinition, seen: &mut Vec<&'static str>, order: &mut Vec<&'static MessageDefinition>) {
    for dep in def.dependencies {
        if !seen.contains(&dep.name) {
            seen.push(dep.name);
            order.push(dep);
            collect(dep, seen, order);
        }
    }
}

/// A message of the system: serde-derived, with its ROS 2 definition.
pub trait Message: Serialize + DeserializeOwned + Send + Sync + 'static {
    /// This type's ROS 2 name and definition.
    const DEFINITION: &'static MessageDefinition;
}

/// Declares a message type's definition constant and its [`Message`] impl.
macro_rules! message {
    ($ty:ty, $const:ident, $name:literal, [$($dep:expr),* $(,)?], $text:literal) => {
        /// ROS 2 definition of this message type.
        pub static $const: $crate::MessageDefinition = $crate::MessageDefinition {
            name: $name,
            text: $text,
            dependencies: &[$(&$dep),*],
        };
        impl $crate::Message for $ty {
            const DEFINITION: &'static $crate::MessageDefinition = &$const;
        }
    };
}
pub(crate) use message;
