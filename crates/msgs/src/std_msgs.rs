//! `std_msgs`: Header.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::{Time, TIME};
use crate::definition::message;

/// Stamp and coordinate frame of a message's data.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was acquired.
    pub stamp: Time,
    /// Coordinate frame the data is expressed in.
    pub frame_id: String,
}

impl Header {
    /// A header with the given stamp and frame.
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self { stamp, frame_id: frame_id.into() }
    }
}

message!(Header, HEADER, "std_msgs/msg/Header", [TIME], "builtin_interfaces/Time stamp\nstring frame_id\n");

/// A message with no data, for requests that need no arguments.
///
/// rosidl gives an empty message one `uint8` member, so its CDR is one byte: done the same here.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Empty {
    structure_needs_at_least_one_member: u8,
}

message!(Empty, EMPTY, "std_msgs/msg/Empty", [], "");
