//! The graph's names in one place: every topic and every service key under the namespace, each
//! with its message types in its Rust type. Nodes, tools and tests take their keys from here; the
//! bus crate stays a generic library of typed topics and services.
//!
//! The tables of topics and services in `docs/graph.md` are checked against [`all_topics`] and
//! [`all_services`].

use ugrasp_bus::{Delivery, Service, Topic};
use ugrasp_msgs::{
    CameraInfo, Empty, ExecutionStatus, GraspCandidates, GraspOutcome, GripperCommand, Image, JointState,
    JointTrajectory, Message, NodeStatus, NormalQuery, NormalResponse, PlanStatus, ResetWorld, SceneDescription,
    ServiceDefinition, TFMessage, COMMAND_ARM, GET_NODE_STATUS, QUERY_NORMALS, RESET_WORLD_SERVICE,
};

pub use ugrasp_bus::{status_topic, CLOCK};

/// Color frames of the eye-in-hand camera (rgb8). Best effort, as ROS 2's sensor-data QoS: a
/// subscriber that cannot keep up loses frames instead of holding up the camera and everyone
/// else (`ugrasp bench load`); the simulated world on simulated time publishes them blocking,
/// since its lockstep waits for every consumer anyway.
pub const COLOR_IMAGE: Topic<Image> = Topic::new("camera/color/image_raw", Delivery::Drop, 30.0);
/// Depth frames registered to color (32FC1, metres; 0 or NaN where missing); delivered as
/// [`COLOR_IMAGE`].
pub const DEPTH_IMAGE: Topic<Image> = Topic::new("camera/depth/image_raw", Delivery::Drop, 30.0);
/// Calibration of the color camera, one per frame; delivered as [`COLOR_IMAGE`].
pub const CAMERA_INFO: Topic<CameraInfo> = Topic::new("camera/color/camera_info", Delivery::Drop, 30.0);
/// Joint positions and velocities of the arm and fingers.
pub const JOINT_STATES: Topic<JointState> = Topic::new("joint_states", Delivery::Drop, 100.0);
/// End-effector and camera transforms in the base frame.
pub const TF: Topic<TFMessage> = Topic::new("tf", Delivery::Drop, 100.0);
/// Ranked grasp candidates of the newest frame.
pub const GRASP_CANDIDATES: Topic<GraspCandidates> = Topic::new("perception/grasp_candidates", Delivery::Block, 0.0);
/// Grasp quality heat map for viewing (mono8), on request.
pub const QUALITY_IMAGE: Topic<Image> = Topic::new("perception/quality_image", Delivery::Drop, 0.0);
/// Object mask for viewing (mono8), on request.
pub const MASK_IMAGE: Topic<Image> = Topic::new("perception/mask_image", Delivery::Drop, 0.0);
/// The joint trajectory of the chosen grasp.
pub const TRAJECTORY: Topic<JointTrajectory> = Topic::new("planner/trajectory", Delivery::Block, 0.0);
/// Gripper openings that go with the trajectory.
pub const GRIPPER_COMMAND: Topic<GripperCommand> = Topic::new("planner/gripper_command", Delivery::Block, 0.0);
/// What the planner made of each set of candidates: the chosen rank and every rejection's reason.
pub const PLAN_STATUS: Topic<PlanStatus> = Topic::new("planner/status", Delivery::Block, 0.0);
/// Execution progress of the running trajectory.
pub const EXECUTION_STATUS: Topic<ExecutionStatus> = Topic::new("arm/execution_status", Delivery::Block, 0.0);
/// The world's judgement of each grasp attempt.
pub const GRASP_OUTCOME: Topic<GraspOutcome> = Topic::new("world/grasp_outcome", Delivery::Block, 0.0);

/// The simulated world's per-pixel object mask (mono8: 0 table, else object index + 1).
pub const OBJECT_MASK: Topic<Image> = Topic::new("world/object_mask", Delivery::Drop, 30.0);
/// The simulated scene, at each reset and once a second.
pub const SCENE: Topic<SceneDescription> = Topic::new("world/scene", Delivery::Block, 1.0);

/// The normal map for viewing (rgb8: (n + 1) / 2 per axis; black where no estimate), on request.
pub const NORMAL_MAP: Topic<Image> = Topic::new("normal_est/normal_map", Delivery::Drop, 0.0);

/// Trajectories for a ros2_control `joint_trajectory_controller` (arm-driver's `ros2-control`
/// backend); a launch file remaps it onto the controller's `/<controller>/joint_trajectory`.
pub const CONTROLLER_COMMAND: Topic<JointTrajectory> =
    Topic::new("ros2_control/joint_trajectory", Delivery::Block, 0.0);
/// The arm's joint states as ros2_control publishes them (the `ros2-control` backend's input);
/// remapped onto `/joint_states`.
pub const CONTROLLER_STATE: Topic<JointState> = Topic::new("ros2_control/joint_states", Delivery::Drop, 100.0);

/// Surface normals at pixels of a frame (normal-est).
pub const NORMAL_SERVICE: Service<NormalQuery, NormalResponse> = Service::new("normal_est/query", &QUERY_NORMALS);
/// Stop the running trajectory and hold (arm-driver).
pub const ARM_STOP_SERVICE: Service<Empty, ExecutionStatus> = Service::new("arm/stop", &COMMAND_ARM);
/// Stop, and refuse trajectories until `arm/reset` (arm-driver).
pub const ARM_EMERGENCY_STOP_SERVICE: Service<Empty, ExecutionStatus> =
    Service::new("arm/emergency_stop", &COMMAND_ARM);
/// Clear an emergency stop (arm-driver).
pub const ARM_RESET_SERVICE: Service<Empty, ExecutionStatus> = Service::new("arm/reset", &COMMAND_ARM);
/// Reset the scene: a new random one from the given seed or the next (sim-world).
pub const WORLD_RESET_SERVICE: Service<ResetWorld, SceneDescription> =
    Service::new("world/reset", &RESET_WORLD_SERVICE);

/// One row of the topic table: path, type, nominal rate.
#[derive(Debug, Clone, Copy)]
pub struct TopicInfo {
    /// Path under the namespace.
    pub path: &'static str,
    /// ROS 2 type name.
    pub type_name: &'static str,
    /// Nominal rate (Hz), 0 when event-driven.
    pub rate_hz: f64,
}

impl<M: Message> From<Topic<M>> for TopicInfo {
    fn from(t: Topic<M>) -> Self {
        Self { path: t.path, type_name: M::DEFINITION.name, rate_hz: t.rate_hz }
    }
}

/// One row of the service table: path, service type, request and response types.
#[derive(Debug, Clone, Copy)]
pub struct ServiceInfo {
    /// Path under the namespace.
    pub path: &'static str,
    /// The ROS 2 service type.
    pub definition: &'static ServiceDefinition,
    /// ROS 2 type name of the request.
    pub request: &'static str,
    /// ROS 2 type name of the response.
    pub response: &'static str,
}

impl<Req: Message, Resp: Message> From<Service<Req, Resp>> for ServiceInfo {
    fn from(s: Service<Req, Resp>) -> Self {
        Self { path: s.path, definition: s.definition, request: Req::DEFINITION.name, response: Resp::DEFINITION.name }
    }
}

/// Every fixed topic of the system, for tools and the table in `docs/graph.md`.
pub fn all_topics() -> Vec<TopicInfo> {
    vec![
        COLOR_IMAGE.into(),
        DEPTH_IMAGE.into(),
        CAMERA_INFO.into(),
        JOINT_STATES.into(),
        TF.into(),
        GRASP_CANDIDATES.into(),
        QUALITY_IMAGE.into(),
        MASK_IMAGE.into(),
        TRAJECTORY.into(),
        GRIPPER_COMMAND.into(),
        PLAN_STATUS.into(),
        EXECUTION_STATUS.into(),
        GRASP_OUTCOME.into(),
        OBJECT_MASK.into(),
        SCENE.into(),
        NORMAL_MAP.into(),
        CONTROLLER_COMMAND.into(),
        CONTROLLER_STATE.into(),
        CLOCK.into(),
        TopicInfo { path: "node/<name>/status", type_name: NodeStatus::DEFINITION.name, rate_hz: 1.0 },
    ]
}

/// Every fixed service of the system, for tools and the table in `docs/graph.md`.
pub fn all_services() -> Vec<ServiceInfo> {
    vec![
        NORMAL_SERVICE.into(),
        ARM_STOP_SERVICE.into(),
        ARM_EMERGENCY_STOP_SERVICE.into(),
        ARM_RESET_SERVICE.into(),
        WORLD_RESET_SERVICE.into(),
        ServiceInfo {
            path: "node/<name>/status",
            definition: &GET_NODE_STATUS,
            request: Empty::DEFINITION.name,
            response: NodeStatus::DEFINITION.name,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn readme_row(path: &str) -> &'static str {
        include_str!("../../../docs/graph.md")
            .lines()
            .find(|l| l.starts_with(&format!("| `{path}` |")))
            .unwrap_or_else(|| panic!("docs/graph.md has no row for {path}"))
    }

    #[test]
    fn the_readme_topic_table_names_every_topic_with_its_type() {
        for t in all_topics() {
            let row = readme_row(t.path);
            assert!(
                row.contains(&format!("`{}`", t.type_name)),
                "docs/graph.md row of {} lacks {}: {row}",
                t.path,
                t.type_name
            );
        }
    }

    #[test]
    fn the_readme_service_table_names_every_service_with_its_types() {
        let readme = include_str!("../../../docs/graph.md");
        for s in all_services() {
            let row = readme
                .lines()
                .filter(|l| l.starts_with(&format!("| `{}` |", s.path)))
                .find(|l| l.contains(" → "))
                .unwrap_or_else(|| panic!("docs/graph.md has no service row for {}", s.path));
            let types = format!("`{}`: `{}` → `{}`", s.definition.name, s.request, s.response);
            assert!(row.contains(&types), "docs/graph.md row of {} lacks {types}: {row}", s.path);
        }
    }

    #[test]
    fn no_two_names_share_a_key() {
        let mut paths: Vec<&str> =
            all_topics().iter().map(|t| t.path).chain(all_services().iter().map(|s| s.path)).collect();
        let n = paths.len();
        paths.sort();
        paths.dedup();
        // The node status is both a topic and a queryable on purpose.
        assert_eq!(paths.len(), n - 1, "a key is named twice");
    }
}
