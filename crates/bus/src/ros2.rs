//! rmw_zenoh's wire names (ROS 2's own Zenoh middleware, Jazzy and later): the data key of a
//! topic, the type name as DDS spells it, and the attachment rmw_zenoh writes on every sample
//! and its subscribers require. The payload is the same CDR ugrasp already sends.

use ugrasp_msgs::{MessageDefinition, TypeHashError};

/// A type name as DDS (and so rmw_zenoh's keys) spell it: `sensor_msgs/msg/Image` →
/// `sensor_msgs::msg::dds_::Image_`.
pub fn dds_type_name(ros_type: &str) -> String {
    match ros_type.rsplit_once('/') {
        Some((namespace, name)) => format!("{}::dds_::{name}_", namespace.replace('/', "::")),
        None => format!("{ros_type}_"),
    }
}

/// The key rmw_zenoh publishes a topic's samples on:
/// `<domain>/<fully qualified topic without its leading />/<DDS type>/<type hash>`.
pub fn data_key(domain_id: u32, topic: &str, definition: &MessageDefinition) -> Result<String, TypeHashError> {
    Ok(format!(
        "{domain_id}/{}/{}/{}",
        topic.trim_start_matches('/'),
        dds_type_name(definition.name),
        definition.type_hash()?
    ))
}

/// What rmw_zenoh attaches to every sample: the publisher's sequence number, the source
/// timestamp and the publisher's GID (zenoh-ext's serialization: two little-endian `i64`s, then
/// the GID's length as one byte and its 16 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Counts the publisher's samples from 1.
    pub sequence_number: i64,
    /// When the sample was published (ns since the epoch).
    pub source_timestamp: i64,
    /// The publisher's global id.
    pub source_gid: [u8; 16],
}

impl Attachment {
    /// The attachment's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(33);
        out.extend_from_slice(&self.sequence_number.to_le_bytes());
        out.extend_from_slice(&self.source_timestamp.to_le_bytes());
        out.push(16);
        out.extend_from_slice(&self.source_gid);
        out
    }

    /// An attachment from its bytes, or why they are not one.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() != 33 {
            return Err(format!("an rmw_zenoh attachment is 33 bytes, this one {}", bytes.len()));
        }
        if bytes[16] != 16 {
            return Err(format!("an rmw_zenoh attachment's GID is 16 bytes, this one says {}", bytes[16]));
        }
        let i64_at = |i: usize| i64::from_le_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
        Ok(Self {
            sequence_number: i64_at(0),
            source_timestamp: i64_at(8),
            source_gid: bytes[17..33].try_into().expect("16 bytes"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_type_names_as_rmw_zenoh_writes_them() {
        assert_eq!(dds_type_name("std_msgs/msg/String"), "std_msgs::msg::dds_::String_");
        assert_eq!(dds_type_name("sensor_msgs/msg/Image"), "sensor_msgs::msg::dds_::Image_");
        // rmw_zenoh's design document's example, for `/chatter` of std_msgs/msg/String.
        static STRING: MessageDefinition =
            MessageDefinition { name: "std_msgs/msg/String", text: "string data\n", dependencies: &[] };
        assert_eq!(
            data_key(0, "/chatter", &STRING).unwrap(),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        // Inner slashes of a namespaced topic stay.
        let key = data_key(7, "/ugrasp/jaco/camera/color/image_raw", &ugrasp_msgs::IMAGE).unwrap();
        assert!(
            key.starts_with("7/ugrasp/jaco/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9"),
            "{key}"
        );
    }

    #[test]
    fn an_attachment_round_trips_and_a_wrong_one_is_refused() {
        let a = Attachment { sequence_number: 42, source_timestamp: 1_700_000_000_123_456_789, source_gid: [7; 16] };
        let bytes = a.encode();
        assert_eq!(bytes.len(), 33);
        assert_eq!(&bytes[..8], &42i64.to_le_bytes());
        assert_eq!(bytes[16], 16);
        assert_eq!(Attachment::decode(&bytes), Ok(a));
        assert!(Attachment::decode(&bytes[..32]).unwrap_err().contains("33 bytes"));
        let mut bad = bytes.clone();
        bad[16] = 12;
        assert!(Attachment::decode(&bad).unwrap_err().contains("says 12"));
    }
}
