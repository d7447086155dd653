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
    ("char", 13),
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
        let digest = Sha256::digest(self.hashed_description()?.as_bytes());
        let mut hex = String::with_capacity(64);
        for b in digest {
            let _ = write!(hex, "{b:02x}");
        }
        Ok(format!("RIHS01_{hex}"))
    }

    /// The type description exactly as REP-2011 hashes it.
    pub fn hashed_description(&self) -> Result<String, TypeHashError> {
        let (own, mut nested) = individual_description(self)?;
        let mut referenced: BTreeMap<String, Value> = BTreeMap::new();
        while let Some(name) = nested.pop() {
            if referenced.contains_key(&name) {
                continue;
            }
            let def = find(self, &name).ok_or_else(|| TypeHashError {
                type_name: self.name.to_owned(),
                reason: format!("refers to {name}, which is not among its dependencies"),
            })?;
            let (description, more) = individual_description(def)?;
            referenced.insert(name, description);
            nested.extend(more);
        }
        let whole = json!({
            "type_description": own,
            "referenced_type_descriptions": referenced.into_values().collect::<Vec<_>>(),
        });
        Ok(python_json(&whole))
    }
}

/// The definition named `name` among `def`'s dependencies, transitively.
fn find(def: &MessageDefinition, name: &str) -> Option<&'static MessageDefinition> {
    def.dependencies.iter().find_map(|d| if d.name == name { Some(*d) } else { find(d, name) })
}

/// One type's description (its name and fields) and the nested types its fields name.
fn individual_description(def: &MessageDefinition) -> Result<(Value, Vec<String>), TypeHashError> {
    let err = |reason: String| TypeHashError { type_name: def.name.to_owned(), reason };
    let package = def.name.split('/').next().unwrap_or_default();
    let mut fields = Vec::new();
    let mut nested = Vec::new();
    for line in def.text.lines() {
        let line = line.split('#').next().unwrap_or_default().trim();
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name)) = (words.next(), words.next()) else {
            if line.is_empty() {
                continue;
            }
            return Err(err(format!("`{line}` is not `TYPE NAME`")));
        };
        // A constant (`uint8 FOO=1`) is not a field.
        if name.contains('=') {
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
                let full = match element.split_once('/') {
                    Some((pkg, ty)) => format!("{pkg}/msg/{ty}"),
                    None => format!("{package}/msg/{element}"),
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
    Ok((json!({ "type_name": def.name, "fields": fields }), nested))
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
