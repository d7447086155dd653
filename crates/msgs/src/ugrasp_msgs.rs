//! `ugrasp_msgs`: the project's own types, where ROS 2 has no standard one.

use serde::{Deserialize, Serialize};

use crate::builtin_interfaces::{Duration, Time, DURATION, TIME};
use crate::definition::message;
use crate::geometry_msgs::{Point, Quaternion, Vector3, POINT, QUATERNION, VECTOR3};
use crate::std_msgs::{Header, EMPTY, HEADER};
use crate::type_hash::ServiceDefinition;

/// One grasp found in an image: centre, angle, opening and quality (the paper's g̃ = (s, φ̃, w̃, q)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspCandidate {
    /// Column of the grasp centre in the original image (px).
    pub u: f32,
    /// Row of the grasp centre in the original image (px).
    pub v: f32,
    /// Rotation of the closing line in the image plane (rad, in (−π/2, π/2]).
    pub angle: f32,
    /// Gripper opening in original-image pixels.
    pub width_px: f32,
    /// Gripper opening (m).
    pub width_m: f32,
    /// Grasp quality in [0, 1].
    pub quality: f32,
    /// Depth of the grasp centre along the optical axis (m).
    pub depth_m: f32,
    /// True if `depth_m` comes from the network's depth estimate because the sensor had none.
    pub depth_estimated: bool,
}

/// Grasp candidates of one frame, best first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspCandidates {
    /// The frame's stamp and optical frame.
    pub header: Header,
    /// Candidates in rank order.
    pub candidates: Vec<GraspCandidate>,
    /// Time from frame arrival to publication.
    pub planning_time: Duration,
    /// Model variant and weights that produced the candidates.
    pub model: String,
}

/// A command to the gripper.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GripperCommand {
    /// Time of the command.
    pub header: Header,
    /// Target opening between the fingers (m); 0 closes.
    pub position: f64,
    /// Largest grip force (N); 0 for the gripper's default.
    pub max_effort: f64,
}

/// Progress of a trajectory execution, in the manner of ros2_control.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExecutionStatus {
    /// Time of the report.
    pub header: Header,
    /// Identifies the trajectory: its header stamp in nanoseconds.
    pub goal_id: u64,
    /// One of the state constants.
    pub state: u8,
    /// ros2_control result code: 0 success, negative on failure.
    pub error_code: i32,
    /// What happened, for people.
    pub message: String,
}

impl ExecutionStatus {
    /// The trajectory was accepted and will start.
    pub const ACCEPTED: u8 = 0;
    /// The trajectory is running.
    pub const EXECUTING: u8 = 1;
    /// The trajectory finished within tolerance.
    pub const SUCCEEDED: u8 = 2;
    /// The trajectory was stopped before its end.
    pub const ABORTED: u8 = 3;
    /// The trajectory was refused and never ran.
    pub const REJECTED: u8 = 4;
    /// ros2_control: success.
    pub const SUCCESSFUL: i32 = 0;
    /// ros2_control: the goal breaks limits or does not start at the current state.
    pub const INVALID_GOAL: i32 = -1;
    /// ros2_control: the goal names joints the arm does not have.
    pub const INVALID_JOINTS: i32 = -2;
    /// ros2_control: the goal's header stamp is in the past.
    pub const OLD_HEADER_TIMESTAMP: i32 = -3;
    /// ros2_control: the arm left the path tolerance.
    pub const PATH_TOLERANCE_VIOLATED: i32 = -4;
    /// ros2_control: the arm missed the goal tolerance.
    pub const GOAL_TOLERANCE_VIOLATED: i32 = -5;

    /// True for the states after which the trajectory does nothing more: succeeded, aborted,
    /// rejected.
    pub fn is_final(&self) -> bool {
        matches!(self.state, Self::SUCCEEDED | Self::ABORTED | Self::REJECTED)
    }

    /// The state's name.
    pub fn state_name(&self) -> &'static str {
        match self.state {
            Self::ACCEPTED => "accepted",
            Self::EXECUTING => "executing",
            Self::SUCCEEDED => "succeeded",
            Self::ABORTED => "aborted",
            Self::REJECTED => "rejected",
            _ => "unknown",
        }
    }
}

/// The result of one grasp attempt, as the simulated world judged it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspOutcome {
    /// Time of the judgement.
    pub header: Header,
    /// Attempt number, from 1.
    pub attempt: u32,
    /// True if the object is held after the lift.
    pub success: bool,
    /// The object the gripper closed on, or empty.
    pub object: String,
    /// Why it held or did not.
    pub reason: String,
    /// Which verdict `success` is: `physics` (the engine's, after the lift and a shake) or
    /// `judge` (the geometric judge's at the close).
    pub judged_by: String,
    /// The geometric judge's verdict at the close (the explanation beside the engine's).
    pub judge_success: bool,
    /// The judge's reason.
    pub judge_reason: String,
    /// How far the object rose from the close to the end (m; physics only).
    pub lifted_m: f64,
    /// How far the object moved between the fingers from the lift to the end (m; physics only).
    pub slip_m: f64,
    /// What the hand touched during the attempt, as `part:object` (physics only).
    pub contacts: Vec<String>,
}

/// A request to reset the simulated world to a new random scene.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ResetWorld {
    /// Use `seed`; otherwise the world takes its next seed.
    pub use_seed: bool,
    /// The scene's seed.
    pub seed: u64,
}

/// One object of a simulated scene.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Unique name, e.g. `box_1`.
    pub name: String,
    /// box, cylinder, sphere, bottle or adversarial.
    pub kind: String,
    /// Pose in the base frame.
    pub pose: crate::Pose,
    /// Size of its axis-aligned bounding box in the base frame (m).
    pub size: crate::Vector3,
}

/// The simulated scene: its seed and objects.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneDescription {
    /// Time of the reset; frame of the poses.
    pub header: Header,
    /// The seed the scene was drawn from.
    pub seed: u64,
    /// Attempts judged so far.
    pub attempts: u32,
    /// The objects.
    pub objects: Vec<SceneObject>,
}

/// A named counter in a node's status.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counter {
    /// What is counted.
    pub name: String,
    /// The count.
    pub value: u64,
}

/// Health of a node, published about once a second.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStatus {
    /// Time of the report.
    pub header: Header,
    /// Node name, unique in the namespace.
    pub node: String,
    /// Node kind (`perception`, `planner`, …).
    pub kind: String,
    /// Host the node runs on.
    pub host: String,
    /// Process id.
    pub pid: u32,
    /// One of the state constants.
    pub state: u8,
    /// Time since the node started.
    pub uptime: Duration,
    /// Messages received and decoded.
    pub received: u64,
    /// Messages published.
    pub published: u64,
    /// Payloads that did not decode.
    pub decode_errors: u64,
    /// Inputs that decoded but were refused (wrong size, limits, …).
    pub rejected: u64,
    /// The most recent error, or empty.
    pub last_error: String,
    /// Node-specific counters.
    pub counters: Vec<Counter>,
}

impl NodeStatus {
    /// Starting up.
    pub const STARTING: u8 = 0;
    /// Working.
    pub const RUNNING: u8 = 1;
    /// Working, but something is wrong (see `last_error`).
    pub const DEGRADED: u8 = 2;
    /// Shutting down.
    pub const STOPPING: u8 = 3;

    /// The state's name.
    pub fn state_name(&self) -> &'static str {
        match self.state {
            Self::STARTING => "starting",
            Self::RUNNING => "running",
            Self::DEGRADED => "degraded",
            Self::STOPPING => "stopping",
            _ => "unknown",
        }
    }
}

message!(
    GraspCandidate,
    GRASP_CANDIDATE,
    "ugrasp_msgs/msg/GraspCandidate",
    [],
    "# Column and row of the grasp centre in the original image (px)\nfloat32 u\nfloat32 v\n# Rotation of the closing line in the image plane (rad)\nfloat32 angle\nfloat32 width_px\nfloat32 width_m\nfloat32 quality\nfloat32 depth_m\nbool depth_estimated\n"
);
message!(
    GraspCandidates,
    GRASP_CANDIDATES,
    "ugrasp_msgs/msg/GraspCandidates",
    [HEADER, GRASP_CANDIDATE, DURATION],
    "std_msgs/Header header\nugrasp_msgs/GraspCandidate[] candidates\nbuiltin_interfaces/Duration planning_time\nstring model\n"
);
message!(
    GripperCommand,
    GRIPPER_COMMAND,
    "ugrasp_msgs/msg/GripperCommand",
    [HEADER],
    "std_msgs/Header header\n# Opening between the fingers (m); 0 closes\nfloat64 position\nfloat64 max_effort\n"
);
message!(
    ExecutionStatus,
    EXECUTION_STATUS,
    "ugrasp_msgs/msg/ExecutionStatus",
    [HEADER],
    "uint8 ACCEPTED=0\nuint8 EXECUTING=1\nuint8 SUCCEEDED=2\nuint8 ABORTED=3\nuint8 REJECTED=4\nint32 SUCCESSFUL=0\nint32 INVALID_GOAL=-1\nint32 INVALID_JOINTS=-2\nint32 OLD_HEADER_TIMESTAMP=-3\nint32 PATH_TOLERANCE_VIOLATED=-4\nint32 GOAL_TOLERANCE_VIOLATED=-5\nstd_msgs/Header header\nuint64 goal_id\nuint8 state\nint32 error_code\nstring message\n"
);
message!(
    GraspOutcome,
    GRASP_OUTCOME,
    "ugrasp_msgs/msg/GraspOutcome",
    [HEADER],
    "std_msgs/Header header\nuint32 attempt\nbool success\nstring object\nstring reason\n# physics or judge\nstring judged_by\nbool judge_success\nstring judge_reason\nfloat64 lifted_m\nfloat64 slip_m\nstring[] contacts\n"
);
message!(ResetWorld, RESET_WORLD, "ugrasp_msgs/msg/ResetWorld", [], "bool use_seed\nuint64 seed\n");
message!(
    SceneObject,
    SCENE_OBJECT,
    "ugrasp_msgs/msg/SceneObject",
    [crate::POSE, crate::VECTOR3],
    "string name\nstring kind\ngeometry_msgs/Pose pose\n# Axis-aligned bounding box in the base frame (m)\ngeometry_msgs/Vector3 size\n"
);
message!(
    SceneDescription,
    SCENE_DESCRIPTION,
    "ugrasp_msgs/msg/SceneDescription",
    [HEADER, SCENE_OBJECT],
    "std_msgs/Header header\nuint64 seed\nuint32 attempts\nugrasp_msgs/SceneObject[] objects\n"
);
message!(Counter, COUNTER, "ugrasp_msgs/msg/Counter", [], "string name\nuint64 value\n");
message!(
    NodeStatus,
    NODE_STATUS,
    "ugrasp_msgs/msg/NodeStatus",
    [HEADER, DURATION, COUNTER],
    "uint8 STARTING=0\nuint8 RUNNING=1\nuint8 DEGRADED=2\nuint8 STOPPING=3\nstd_msgs/Header header\nstring node\nstring kind\nstring host\nuint32 pid\nuint8 state\nbuiltin_interfaces/Duration uptime\nuint64 received\nuint64 published\nuint64 decode_errors\nuint64 rejected\nstring last_error\nugrasp_msgs/Counter[] counters\n"
);

/// A pixel position (column u, row v), in pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pixel {
    /// Column (px).
    pub u: f32,
    /// Row (px).
    pub v: f32,
}

/// A request for surface normals at pixels of a depth frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NormalQuery {
    /// Stamp of the depth frame to use; zero for the newest.
    pub stamp: Time,
    /// The pixels.
    pub pixels: Vec<Pixel>,
}

/// The surface normal at one pixel, or why there is none.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SurfaceNormal {
    /// True if `normal` holds an estimate; otherwise `error` says why not.
    pub valid: bool,
    /// Why there is no estimate, or empty.
    pub error: String,
    /// Unit normal in the optical frame, facing the camera.
    pub normal: Vector3,
    /// The surface point the normal belongs to, in the optical frame (m).
    pub point: Point,
    /// Shortest-arc rotation taking the optical axis (+z) onto the inward normal (−normal):
    /// the orientation of an approach along the normal.
    pub approach: Quaternion,
    /// RMS distance of the fitted points from the plane (m).
    pub residual_m: f32,
    /// Points used by the fit.
    pub points_used: u32,
}

/// Surface normals of one depth frame, in the order of the query's pixels.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NormalResponse {
    /// Stamp and optical frame of the depth frame used.
    pub header: Header,
    /// One entry per queried pixel.
    pub normals: Vec<SurfaceNormal>,
}

message!(Pixel, PIXEL, "ugrasp_msgs/msg/Pixel", [], "float32 u\nfloat32 v\n");
message!(
    NormalQuery,
    NORMAL_QUERY,
    "ugrasp_msgs/msg/NormalQuery",
    [TIME, PIXEL],
    "# Stamp of the depth frame to use; zero for the newest\nbuiltin_interfaces/Time stamp\nugrasp_msgs/Pixel[] pixels\n"
);
message!(
    SurfaceNormal,
    SURFACE_NORMAL,
    "ugrasp_msgs/msg/SurfaceNormal",
    [VECTOR3, POINT, QUATERNION],
    "bool valid\nstring error\n# Unit normal in the optical frame, facing the camera\ngeometry_msgs/Vector3 normal\ngeometry_msgs/Point point\n# Rotation taking the optical axis onto the inward normal\ngeometry_msgs/Quaternion approach\nfloat32 residual_m\nuint32 points_used\n"
);
message!(
    NormalResponse,
    NORMAL_RESPONSE,
    "ugrasp_msgs/msg/NormalResponse",
    [HEADER, SURFACE_NORMAL],
    "std_msgs/Header header\nugrasp_msgs/SurfaceNormal[] normals\n"
);

/// What the planner made of one set of grasp candidates.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanStatus {
    /// The candidates' frame stamp and optical frame.
    pub header: Header,
    /// True if a plan was published.
    pub success: bool,
    /// Rank of the candidate planned (0 = best), −1 when none was.
    pub chosen: i32,
    /// Why each candidate tried before (or instead of) the chosen one was refused, by rank.
    pub rejections: Vec<String>,
    /// Duration of the published trajectory.
    pub plan_duration: Duration,
    /// Time the planner took.
    pub planning_time: Duration,
}

message!(
    PlanStatus,
    PLAN_STATUS,
    "ugrasp_msgs/msg/PlanStatus",
    [HEADER, DURATION],
    "std_msgs/Header header\nbool success\n# Rank of the candidate planned (0 = best), -1 when none was\nint32 chosen\n# Why each candidate tried was refused, by rank\nstring[] rejections\nbuiltin_interfaces/Duration plan_duration\nbuiltin_interfaces/Duration planning_time\n"
);

/// `ugrasp_msgs/srv/QueryNormals`: surface normals at pixels of a frame.
pub static QUERY_NORMALS: ServiceDefinition =
    ServiceDefinition { name: "ugrasp_msgs/srv/QueryNormals", request: &NORMAL_QUERY, response: &NORMAL_RESPONSE };
/// `ugrasp_msgs/srv/CommandArm`: an empty request (stop, emergency stop, reset), the arm's
/// execution status back.
pub static COMMAND_ARM: ServiceDefinition =
    ServiceDefinition { name: "ugrasp_msgs/srv/CommandArm", request: &EMPTY, response: &EXECUTION_STATUS };
/// `ugrasp_msgs/srv/ResetWorld`: a reset request, the new scene back.
pub static RESET_WORLD_SERVICE: ServiceDefinition =
    ServiceDefinition { name: "ugrasp_msgs/srv/ResetWorld", request: &RESET_WORLD, response: &SCENE_DESCRIPTION };
/// `ugrasp_msgs/srv/GetNodeStatus`: an empty request, a node's status back.
pub static GET_NODE_STATUS: ServiceDefinition =
    ServiceDefinition { name: "ugrasp_msgs/srv/GetNodeStatus", request: &EMPTY, response: &NODE_STATUS };

/// Every service type of the system.
pub static SERVICES: [&ServiceDefinition; 4] = [&QUERY_NORMALS, &COMMAND_ARM, &RESET_WORLD_SERVICE, &GET_NODE_STATUS];
