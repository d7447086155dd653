//! ROS 2 type hashes (REP-2011, `RIHS01_…`): SHA-256 over a type's description — the type and
//! every type it refers to, their fields' names and types — serialized as rosidl's
//! `rosidl_generator_type_description` serializes it for hashing (JSON, `", "` and `": "`
//! separators, default values and constants left out, referenced types sorted by name).
//! rmw_zenoh puts the hash in every key and liveliness token.

use std::collections::BTreeMap;
use std::fmt::Write;

use serde_json::{json, Value};
use sha2::{Digest, Sha256};

use crate::definition::MessageDefinition;

/// `type_description_interfaces/msg/FieldType`'s ids of the primitive types.
const PRIMITIVES: [(&str, u8); 16] = [
    ("int8", 2),
    ("uint8", 3),
    ("int16", 4),
    ("uint16", 5),
    ("int32", 6),
    ("uint32", 7),
    ("int64", 8),
    ("uint64", 9),
    ("float32", 10),
    ("float64", 11),
    // A `.msg` file's `char` is IDL's `uint8` (rosidl converts before hashing).
    ("char", 3),
    ("wchar", 14),
    ("bool", 15),
    ("byte", 16),
    ("string", 17),
    ("wstring", 18),
];
/// A nested message type.
const NESTED_TYPE: u8 = 1;
/// `string<=N` and `wstring<=N`.
const BOUNDED_STRING: u8 = 21;
const BOUNDED_WSTRING: u8 = 22;
/// Added to an element type's id: a fixed array, a bounded and an unbounded sequence.
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const UNBOUNDED_SEQUENCE: u8 = 144;

/// Why a definition cannot be hashed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{type_name}: {reason}")]
pub struct TypeHashError {
    /// The type whose definition is at fault.
    pub type_name: String,
    /// Why.
    pub reason: String,
}

impl MessageDefinition {
    /// The REP-2011 type hash, `RIHS01_` and 64 hex digits.
    pub fn type_hash(&self) -> Result<String, TypeHashError> {
        Ok(rihs01(&self.hashed_description()?))
    }

    /// The type description exactly as REP-2011 hashes it.
    pub fn hashed_description(&self) -> Result<String, TypeHashError> {
        let lookup = |name: &str| find(self, name).map(|d| (d.name.to_owned(), d.text.to_owned()));
        describe(self.name, self.text, &lookup)
    }
}

/// A ROS 2 service type: its name and the messages its request and response carry.
///
/// rosidl gives a service `<Name>_Request` and `<Name>_Response` with the fields of the `.srv`
/// file's two halves; here each half has the fields of one message, so their CDR is that
/// message's CDR.
#[derive(Debug)]
pub struct ServiceDefinition {
    /// Full ROS 2 type name, e.g. `ugrasp_msgs/srv/QueryNormals`.
    pub name: &'static str,
    /// The message whose fields the request has.
    pub request: &'static MessageDefinition,
    /// The message whose fields the response has.
    pub response: &'static MessageDefinition,
}

/// `service_msgs/msg/ServiceEventInfo`, which every service's event message holds.
const SERVICE_EVENT_INFO: &str =
    "uint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number\n";

impl ServiceDefinition {
    /// The REP-2011 type hash of the service (not of its request or response).
    pub fn type_hash(&self) -> Result<String, TypeHashError> {
        Ok(rihs01(&self.hashed_description()?))
    }

    /// The service's type description as REP-2011 hashes it: fields `request_message`,
    /// `response_message` and `event_message` (`<Name>_Event`: `info`, and `request` and
    /// `response` as sequences of at most one).
    pub fn hashed_description(&self) -> Result<String, TypeHashError> {
        let (request, response, event) =
            (format!("{}_Request", self.name), format!("{}_Response", self.name), format!("{}_Event", self.name));
        let own = format!("{request} request_message\n{response} response_message\n{event} event_message\n");
        let event_text =
            format!("service_msgs/msg/ServiceEventInfo info\n{request}[<=1] request\n{response}[<=1] response\n");
        let lookup = |name: &str| -> Option<(String, String)> {
            let text = if name == request {
                self.request.text.to_owned()
            } else if name == response {
                self.response.text.to_owned()
            } else if name == event {
                event_text.clone()
            } else if name == "service_msgs/msg/ServiceEventInfo" {
                SERVICE_EVENT_INFO.to_owned()
            } else if name == crate::TIME.name {
                crate::TIME.text.to_owned()
            } else {
                return find(self.request, name)
                    .or_else(|| find(self.response, name))
                    .map(|d| (d.name.to_owned(), d.text.to_owned()));
            };
            Some((name.to_owned(), text))
        };
        // As in a `.srv` file, a bare type name in a half means a message of the service's package.
        describe(self.name, &own, &lookup)
    }
}

/// `RIHS01_` and the SHA-256 of a hashed description in hex.
fn rihs01(description: &str) -> String {
    let digest = Sha256::digest(description.as_bytes());
    let mut hex = String::with_capacity(71);
    hex.push_str("RIHS01_");
    for b in digest {
        let _ = write!(hex, "{b:02x}");
    }
    hex
}

/// The hashed description of type `name` with `text`, the types it refers to found by `lookup`
/// (name → its name and text), transitively.
fn describe(
    name: &str,
    text: &str,
    lookup: &dyn Fn(&str) -> Option<(String, String)>,
) -> Result<String, TypeHashError> {
    let (own, mut nested) = individual_description(name, text)?;
    let mut referenced: BTreeMap<String, Value> = BTreeMap::new();
    while let Some(nested_name) = nested.pop() {
        if referenced.contains_key(&nested_name) {
            continue;
        }
        let (found, found_text) = lookup(&nested_name).ok_or_else(|| TypeHashError {
            type_name: name.to_owned(),
            reason: format!("refers to {nested_name}, which is not among its dependencies"),
        })?;
        let (description, more) = individual_description(&found, &found_text)?;
        referenced.insert(nested_name, description);
        nested.extend(more);
    }
    let whole = json!({
        "type_description": own,
        "referenced_type_descriptions": referenced.into_values().collect::<Vec<_>>(),
    });
    Ok(python_json(&whole))
}

/// The definition named `name` among `def`'s dependencies, transitively.
fn find(def: &MessageDefinition, name: &str) -> Option<&'static MessageDefinition> {
    def.dependencies.iter().find_map(|d| if d.name == name { Some(*d) } else { find(d, name) })
}

/// One type's description (its name and fields) and the nested types its fields name.
fn individual_description(type_name: &str, text: &str) -> Result<(Value, Vec<String>), TypeHashError> {
    let err = |reason: String| TypeHashError { type_name: type_name.to_owned(), reason };
    let package = type_name.split('/').next().unwrap_or_default();
    let mut fields = Vec::new();
    let mut nested = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or_default().trim();
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name)) = (words.next(), words.next()) else {
            if line.is_empty() {
                continue;
            }
            return Err(err(format!("`{line}` is not `TYPE NAME`")));
        };
        // A constant (`uint8 FOO=1`, `uint8 FOO = 1`) is not a field.
        if name.contains('=') || words.next().is_some_and(|w| w.starts_with('=')) {
            continue;
        }
        let (element, add, capacity) = match ty.split_once('[') {
            None => (ty, 0, 0),
            Some((element, bound)) => {
                let bound = bound.strip_suffix(']').ok_or_else(|| err(format!("`{ty}`: no closing ]")))?;
                let number = |s: &str| s.parse::<u64>().map_err(|_| err(format!("`{ty}`: `{s}` is not a size")));
                match bound {
                    "" => (element, UNBOUNDED_SEQUENCE, 0),
                    b if b.starts_with("<=") => (element, BOUNDED_SEQUENCE, number(&b[2..])?),
                    b => (element, ARRAY, number(b)?),
                }
            }
        };
        let (element, string_capacity) = match element.split_once("<=") {
            Some((s, n)) => (s, n.parse::<u64>().map_err(|_| err(format!("`{ty}`: `{n}` is not a size")))?),
            None => (element, 0),
        };
        let (id, nested_name) = match PRIMITIVES.iter().find(|(p, _)| *p == element) {
            Some(_) if string_capacity > 0 => match element {
                "string" => (BOUNDED_STRING, String::new()),
                "wstring" => (BOUNDED_WSTRING, String::new()),
                _ => return Err(err(format!("`{ty}`: only strings take a length bound"))),
            },
            Some(&(_, id)) => (id, String::new()),
            None => {
                let full = match element.split('/').collect::<Vec<_>>()[..] {
                    [_, _, _] => element.to_owned(),
                    [pkg, ty] => format!("{pkg}/msg/{ty}"),
                    _ => format!("{package}/msg/{element}"),
                };
                nested.push(full.clone());
                (NESTED_TYPE, full)
            }
        };
        fields.push(json!({
            "name": name,
            "type": {
                "type_id": id + add,
                "capacity": capacity,
                "string_capacity": string_capacity,
                "nested_type_name": nested_name,
            },
        }));
    }
    // rosidl gives a message without fields one placeholder member.
    if fields.is_empty() {
        fields.push(json!({
            "name": "structure_needs_at_least_one_member",
            "type": { "type_id": 3, "capacity": 0, "string_capacity": 0, "nested_type_name": "" },
        }));
    }
    Ok((json!({ "type_name": type_name, "fields": fields }), nested))
}

/// JSON as Python's `json.dumps(…, separators=(", ", ": "))` writes it, keys in insertion order
/// (serde_json's `preserve_order`), non-ASCII escaped.
fn python_json(v: &Value) -> String {
    match v {
        Value::Object(map) => {
            let items: Vec<String> =
                map.iter().map(|(k, v)| format!("{}: {}", python_json(&k.clone().into()), python_json(v))).collect();
            format!("{{{}}}", items.join(", "))
        }
        Value::Array(items) => format!("[{}]", items.iter().map(python_json).collect::<Vec<_>>().join(", ")),
        Value::String(s) => {
            let mut out = String::from("\"");
            for c in s.chars() {
                match c {
                    '"' => out.push_str("\\\""),
                    '\\' => out.push_str("\\\\"),
                    c if c.is_ascii() && !c.is_ascii_control() => out.push(c),
                    c => {
                        let mut units = [0u16; 2];
                        for u in c.encode_utf16(&mut units) {
                            let _ = write!(out, "\\u{u:04x}");
                        }
                    }
                }
            }
            out.push('"');
            out
        }
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use crate::{MessageDefinition, HEADER, IMAGE, TIME, TYPES};

    // `std_msgs/msg/String`, as ROS 2 defines it (the project has no message of its own for it).
    static ROS_STRING: MessageDefinition =
        MessageDefinition { name: "std_msgs/msg/String", text: "string data\n", dependencies: &[] };

    #[test]
    fn hashes_match_the_ones_ros_2_publishes() {
        // rmw_zenoh's design document (String) and rosidl's generated code (the others).
        assert_eq!(
            ROS_STRING.type_hash().unwrap(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            TIME.type_hash().unwrap(),
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        );
        assert_eq!(
            HEADER.type_hash().unwrap(),
            "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
        );
        assert_eq!(
            IMAGE.type_hash().unwrap(),
            "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
        );
    }

    #[test]
    fn every_type_of_the_system_hashes_and_a_changed_field_changes_its_hash() {
        for t in TYPES {
            let hash = t.definition.type_hash().unwrap_or_else(|e| panic!("{e}"));
            assert!(hash.starts_with("RIHS01_") && hash.len() == 71, "{}: {hash}", t.definition.name);
        }
        for s in crate::SERVICES {
            let hash = s.type_hash().unwrap_or_else(|e| panic!("{e}"));
            assert!(hash.starts_with("RIHS01_") && hash.len() == 71, "{}: {hash}", s.name);
        }
        static RENAMED: MessageDefinition = MessageDefinition {
            name: "builtin_interfaces/msg/Time",
            text: "int32 sec\nuint32 nanoseconds\n",
            dependencies: &[],
        };
        assert_ne!(RENAMED.type_hash().unwrap(), TIME.type_hash().unwrap());
        // Comments, constants and default values do not count.
        static ANNOTATED: MessageDefinition = MessageDefinition {
            name: "builtin_interfaces/msg/Time",
            text: "# a comment\nint32 ZERO=0\nint32 sec 0\nuint32 nanosec # ns\n",
            dependencies: &[],
        };
        assert_eq!(ANNOTATED.type_hash().unwrap(), TIME.type_hash().unwrap());
    }

    #[test]
    fn a_service_hashes_as_ros_2_hashes_it() {
        // example_interfaces/srv/AddTwoInts (`int64 a`, `int64 b` --- `int64 sum`): rmw_zenoh's
        // design document gives its key with this hash.
        static REQUEST: MessageDefinition =
            MessageDefinition { name: "example_interfaces/msg/Pair", text: "int64 a\nint64 b\n", dependencies: &[] };
        static RESPONSE: MessageDefinition =
            MessageDefinition { name: "example_interfaces/msg/Sum", text: "int64 sum\n", dependencies: &[] };
        let add = crate::ServiceDefinition {
            name: "example_interfaces/srv/AddTwoInts",
            request: &REQUEST,
            response: &RESPONSE,
        };
        assert_eq!(add.type_hash().unwrap(), "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a");
        static EVENT_INFO: MessageDefinition = MessageDefinition {
            name: "service_msgs/msg/ServiceEventInfo",
            text: super::SERVICE_EVENT_INFO,
            dependencies: &[&crate::TIME],
        };
        assert_eq!(
            EVENT_INFO.type_hash().unwrap(),
            "RIHS01_41bcbbe07a75c9b52bc96bfd5c24d7f0fc0a08c0cb7921b3373c5732345a6f45"
        );
        let other = crate::ServiceDefinition {
            name: "example_interfaces/srv/AddTwoInts",
            request: &RESPONSE,
            response: &REQUEST,
        };
        assert_ne!(other.type_hash().unwrap(), add.type_hash().unwrap());
    }

    #[test]
    fn a_nested_type_missing_from_the_dependencies_is_named() {
        static ORPHAN: MessageDefinition =
            MessageDefinition { name: "ugrasp_msgs/msg/Orphan", text: "std_msgs/Header header\n", dependencies: &[] };
        let e = ORPHAN.type_hash().unwrap_err();
        assert_eq!(e.type_name, "ugrasp_msgs/msg/Orphan");
        assert!(e.reason.contains("std_msgs/msg/Header"), "{e}");
        static BAD: MessageDefinition =
            MessageDefinition { name: "ugrasp_msgs/msg/Bad", text: "uint8[x] data\n", dependencies: &[] };
        assert!(BAD.type_hash().unwrap_err().reason.contains("is not a size"));
    }
}
