#![doc = include_str!("../README.md")]

mod args;
mod clock;
mod error;
pub mod keystore;
mod logging;
mod node;
mod params;
mod pubsub;
mod query;
mod record;
pub mod recorder;
pub mod recording;
mod replay;
pub mod ros2;
mod shutdown;
mod stats;
mod topic;

pub use args::{open_session, BusArgs, Mode, Role, DEFAULT_ROUTER_ENDPOINT, SECURE_LINK};
pub use clock::{Clock, ClockSetter, Interval};
pub use error::{Error, Result};
pub use keystore::Keystore;
pub use logging::Throttle;
pub use node::{follow_clock, hostname, live_nodes, run_node, NodeArgs, NodeContext, STATUS_PERIOD};
pub use params::{param_value, parse_params, NodeParams};
pub use pubsub::{
    cdr_encoding, encoding_of, type_name_of, type_of_sample, Buffering, Bus, Publisher, RawPublisher, Received,
    Subscriber,
};
pub use query::{Client, Queryable, RawClient, Request, Service};
pub use record::{record, RecordProgress, RecordSummary};
pub use recorder::{RecordOptions, Recorder, Sample};
pub use recording::{Info, RecordedMessage, Recording};
pub use replay::{replay, ReplayOptions, ReplayReport};
pub use shutdown::{Shutdown, ShutdownTrigger};
pub use stats::{NodeStats, StatsSnapshot};
pub use topic::{
    status_topic, Delivery, KeyLayout, Namespace, Topic, CLOCK, DEFAULT_NAMESPACE, NODE_PREFIX, STATUS_DELIVERY,
};
