#![doc = include_str!("../README.md")]

mod args;
mod clock;
mod error;
mod logging;
mod node;
mod params;
mod pubsub;
mod query;
pub mod recorder;
pub mod recording;
mod shutdown;
mod stats;
mod topic;

pub use args::{open_session, BusArgs, Mode, Role, DEFAULT_ROUTER_ENDPOINT};
pub use clock::{later, seconds_between, Clock, ClockSetter, Interval};
pub use error::{Error, Result};
pub use logging::{init_logging, Throttle};
pub use node::{follow_clock, hostname, run_node, NodeArgs, NodeContext, STATUS_PERIOD};
pub use params::{param_value, parse_params, NodeParams};
pub use pubsub::{encoding_of, type_name_of, Buffering, Bus, Publisher, Received, Subscriber};
pub use query::{Queryable, Request, Service};
pub use recorder::{RecordOptions, Recorder, Sample};
pub use recording::{Info, RecordedMessage, Recording};
pub use shutdown::{Shutdown, ShutdownTrigger};
pub use stats::{NodeStats, StatsSnapshot};
pub use topic::{
    all_topics, status_topic, Delivery, Namespace, Topic, TopicInfo, CAMERA_INFO, CLOCK, COLOR_IMAGE,
    DEFAULT_NAMESPACE, DEPTH_IMAGE, EXECUTION_STATUS, GRASP_CANDIDATES, GRASP_OUTCOME, GRIPPER_COMMAND, JOINT_STATES,
    MASK_IMAGE, NODE_PREFIX, OBJECT_MASK, PLAN_STATUS, QUALITY_IMAGE, SCENE, STATUS_DELIVERY, TF, TRAJECTORY,
};
