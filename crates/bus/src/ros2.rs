//! rmw_zenoh's wire names (ROS 2's own Zenoh middleware, Jazzy and later): the data key of a
//! topic, the type name as DDS spells it, and the attachment rmw_zenoh writes on every sample
//! and its subscribers require. The payload is the same CDR ugrasp already sends.

use std::fmt::Write;

use sha2::{Digest, Sha256};
use ugrasp_msgs::{MessageDefinition, ServiceDefinition};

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
pub fn data_key(domain_id: u32, ros_name: &str, definition: &MessageDefinition) -> String {
    let hash = definition.type_hash().expect("every definition of the system hashes (tested in ugrasp-msgs)");
    format!("{domain_id}/{}/{}/{hash}", ros_name.trim_start_matches('/'), dds_type_name(definition.name))
}

/// The key rmw_zenoh serves a service on: as a topic's, with the service's type and hash.
pub fn service_key(domain_id: u32, ros_name: &str, definition: &ServiceDefinition) -> String {
    let hash = definition.type_hash().expect("every service of the system hashes (tested in ugrasp-msgs)");
    format!("{domain_id}/{}/{}/{hash}", ros_name.trim_start_matches('/'), dds_type_name(definition.name))
}

/// What a data key names: the ROS name and the ROS 2 type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataKey {
    /// Fully qualified ROS name (`/ugrasp/jaco/joint_states`).
    pub name: String,
    /// ROS 2 type name (`sensor_msgs/msg/JointState`).
    pub type_name: String,
    /// `RIHS01_…`.
    pub type_hash: String,
}

/// Reads a data or service key of `domain_id`; `None` when the key is not one.
pub fn parse_data_key(domain_id: u32, key: &str) -> Option<DataKey> {
    let rest = key.strip_prefix(&format!("{domain_id}/"))?;
    let (rest, hash) = rest.rsplit_once('/')?;
    let (name, dds) = rest.rsplit_once('/')?;
    if name.is_empty() || !hash.starts_with("RIHS01_") {
        return None;
    }
    Some(DataKey { name: format!("/{name}"), type_name: ros_type_name(dds)?, type_hash: hash.to_owned() })
}

/// A DDS type name back as ROS 2 spells it: `sensor_msgs::msg::dds_::Image_` →
/// `sensor_msgs/msg/Image`.
pub fn ros_type_name(dds: &str) -> Option<String> {
    let (namespace, name) = dds.split_once("::dds_::")?;
    Some(format!("{}/{}", namespace.replace("::", "/"), name.strip_suffix('_')?))
}

/// The first chunk of every rmw_zenoh liveliness token.
pub const LIVELINESS_PREFIX: &str = "@ros2_lv";

/// A ROS name as one key chunk, as rmw_zenoh mangles it: every `/` becomes `%`, and an empty
/// name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// A mangled chunk back as a ROS name.
pub fn unmangle(chunk: &str) -> String {
    chunk.replace('%', "/")
}

/// What a liveliness token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
    /// A service server (`SS`).
    ServiceServer,
    /// A service client (`SC`).
    ServiceClient,
}

impl EntityKind {
    /// The token's two letters.
    pub fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
            Self::ServiceServer => "SS",
            Self::ServiceClient => "SC",
        }
    }

    /// The kind two letters name.
    pub fn from_code(code: &str) -> Option<Self> {
        [Self::Node, Self::Publisher, Self::Subscription, Self::ServiceServer, Self::ServiceClient]
            .into_iter()
            .find(|k| k.code() == code)
    }
}

/// rmw_zenoh's text of a QoS profile (reliable, volatile, keep-last `depth`, no deadline,
/// lifespan or liveliness lease): `::,<depth>:,:,:,,`; a best-effort one starts with `2`.
pub fn qos_text(reliable: bool, depth: usize) -> String {
    format!("{}::,{depth}:,:,:,,", if reliable { "" } else { "2" })
}

/// The endpoint of a publisher, subscription, server or client: its topic or service, type and QoS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// Fully qualified ROS name.
    pub name: String,
    /// ROS 2 type name.
    pub type_name: String,
    /// `RIHS01_…`.
    pub type_hash: String,
    /// [`qos_text`]'s form.
    pub qos: String,
}

/// One rmw_zenoh liveliness token: which session, node and entity, and what it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Token {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The Zenoh session's id.
    pub zid: String,
    /// The node's id in its session.
    pub node_id: u32,
    /// The entity's id in its session (the node's own for a node token).
    pub entity_id: u32,
    /// What it announces.
    pub kind: EntityKind,
    /// The security enclave (`/` by default).
    pub enclave: String,
    /// The node's namespace (`/ugrasp/jaco`).
    pub namespace: String,
    /// The node's name.
    pub node: String,
    /// The topic or service, for every kind but a node.
    pub endpoint: Option<Endpoint>,
}

impl Token {
    /// The token's key expression.
    pub fn key(&self) -> String {
        let mut key = format!(
            "{LIVELINESS_PREFIX}/{}/{}/{}/{}/{}/{}/{}/{}",
            self.domain_id,
            self.zid,
            self.node_id,
            self.entity_id,
            self.kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            self.node
        );
        if let Some(e) = &self.endpoint {
            let _ = write!(key, "/{}/{}/{}/{}", mangle(&e.name), dds_type_name(&e.type_name), e.type_hash, e.qos);
        }
        key
    }

    /// A token from its key expression, or why it is not one.
    pub fn parse(key: &str) -> Result<Self, String> {
        let chunks: Vec<&str> = key.split('/').collect();
        let bad = |why: &str| format!("liveliness token '{key}': {why}");
        if chunks.first() != Some(&LIVELINESS_PREFIX) {
            return Err(bad(&format!("does not start with {LIVELINESS_PREFIX}")));
        }
        let [_, domain, zid, node_id, entity_id, kind, enclave, namespace, node, rest @ ..] = &chunks[..] else {
            return Err(bad("has fewer than 9 chunks"));
        };
        let number = |s: &str, what: &str| s.parse::<u32>().map_err(|_| bad(&format!("{what} '{s}' is not a number")));
        let kind = EntityKind::from_code(kind).ok_or_else(|| bad(&format!("'{kind}' is not NN, MP, MS, SS or SC")))?;
        let endpoint = match (kind, rest) {
            (EntityKind::Node, []) => None,
            (EntityKind::Node, _) => return Err(bad("a node token has 9 chunks")),
            (_, [name, dds, hash, qos]) => Some(Endpoint {
                name: unmangle(name),
                type_name: ros_type_name(dds).ok_or_else(|| bad(&format!("'{dds}' is not a DDS type name")))?,
                type_hash: (*hash).to_owned(),
                qos: (*qos).to_owned(),
            }),
            _ => return Err(bad("an endpoint token has 13 chunks")),
        };
        Ok(Self {
            domain_id: number(domain, "domain id")?,
            zid: (*zid).to_owned(),
            node_id: number(node_id, "node id")?,
            entity_id: number(entity_id, "entity id")?,
            kind,
            enclave: unmangle(enclave),
            namespace: unmangle(namespace),
            node: (*node).to_owned(),
            endpoint,
        })
    }

    /// The entity's 16-byte GID: the first half of the SHA-256 of its token's key (unique per
    /// session and entity, as rmw_zenoh's hash of the same key is).
    pub fn gid(&self) -> [u8; 16] {
        let digest = Sha256::digest(self.key().as_bytes());
        digest[..16].try_into().expect("a SHA-256 digest has 32 bytes")
    }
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
    /// An attachment of `source_gid`'s sample number `sequence_number`, stamped now.
    pub fn now(sequence_number: i64, source_gid: [u8; 16]) -> Self {
        let now = ugrasp_msgs::Time::now().as_nanos();
        Self { sequence_number, source_timestamp: i64::try_from(now).unwrap_or(i64::MAX), source_gid }
    }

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
            data_key(0, "/chatter", &STRING),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        // Inner slashes of a namespaced topic stay.
        let key = data_key(7, "/ugrasp/jaco/camera/color/image_raw", &ugrasp_msgs::IMAGE);
        assert!(
            key.starts_with("7/ugrasp/jaco/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9"),
            "{key}"
        );
        let read = parse_data_key(7, &key).unwrap();
        assert_eq!(read.name, "/ugrasp/jaco/camera/color/image_raw");
        assert_eq!(read.type_name, "sensor_msgs/msg/Image");
        assert_eq!(parse_data_key(8, &key), None);
        assert_eq!(parse_data_key(7, "7/ugrasp/jaco/joint_states"), None);
        // rmw_zenoh's design document's service key, for /add_two_ints.
        static PAIR: MessageDefinition =
            MessageDefinition { name: "example_interfaces/msg/Pair", text: "int64 a\nint64 b\n", dependencies: &[] };
        static SUM: MessageDefinition =
            MessageDefinition { name: "example_interfaces/msg/Sum", text: "int64 sum\n", dependencies: &[] };
        static ADD: ServiceDefinition =
            ServiceDefinition { name: "example_interfaces/srv/AddTwoInts", request: &PAIR, response: &SUM };
        assert_eq!(
            service_key(0, "/add_two_ints", &ADD),
            "0/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
        );
    }

    #[test]
    fn tokens_are_written_and_read_as_rmw_zenoh_writes_them() {
        // rmw_zenoh's design document's service server token for /add_two_ints.
        let key = "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/10/SS/%/%/simple_service_server/%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a/::,10:,:,:,,";
        let token = Token::parse(key).unwrap();
        assert_eq!(token.kind, EntityKind::ServiceServer);
        assert_eq!((token.node_id, token.entity_id), (0, 10));
        assert_eq!((token.enclave.as_str(), token.namespace.as_str()), ("/", "/"));
        let endpoint = token.endpoint.clone().unwrap();
        assert_eq!(endpoint.name, "/add_two_ints");
        assert_eq!(endpoint.type_name, "example_interfaces/srv/AddTwoInts");
        assert_eq!(endpoint.qos, qos_text(true, 10));
        assert_eq!(token.key(), key);
        let node =
            Token { kind: EntityKind::Node, entity_id: 0, namespace: "/ugrasp/jaco".into(), endpoint: None, ..token };
        assert_eq!(
            node.key(),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%ugrasp%jaco/simple_service_server"
        );
        assert_eq!(Token::parse(&node.key()), Ok(node.clone()));
        assert_ne!(node.gid(), Token { entity_id: 1, ..node.clone() }.gid());
        for (bad, why) in [
            ("@ros2_lv/0/z/0/0/XX/%/%/n", "not NN"),
            ("@ros2_lv/0/z/0/0/NN/%/%", "fewer than 9"),
            ("@ros2_lv/x/z/0/0/NN/%/%/n", "domain id 'x'"),
            ("@ros2_lv/0/z/0/1/MP/%/%/n/%t", "13 chunks"),
            ("ugrasp/jaco/node/n", "does not start"),
        ] {
            let err = Token::parse(bad).unwrap_err();
            assert!(err.contains(why), "{bad}: {err}");
        }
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
