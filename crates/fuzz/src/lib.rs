//! Bad input on purpose. [`payloads`] makes, for one message type, payloads a node must refuse
//! without harm: random bytes, truncated CDR, a wrong encapsulation, lengths far past the
//! buffer, NaN and infinite fields, flipped bits, and hostile but well-formed messages (images
//! whose size disagrees with width × step, empty trajectories, joints that do not exist).
//! [`fuzz_graph`] sends them on every topic and to every service of a running graph, then
//! checks that every node is still up, answers, and counted what it refused.
//!
//! Use: `ugrasp fuzz --count N --seed S` runs [`fuzz_graph`] against the graph on the router it
//! connects to; `tests/fuzz.rs` runs it against a launched graph.

mod payloads;
mod run;

pub use payloads::{payloads, Payload};
pub use run::{fuzz_graph, FuzzOptions, FuzzReport, KeyReport, NodeReport};
