//! The planner node over Zenoh: a reachable candidate becomes a trajectory, one out of reach
//! becomes a status with its reason.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_bus::Buffering;
use ugrasp_interfaces::{
    CAMERA_INFO, DEPTH_IMAGE, GRASP_CANDIDATES, GRIPPER_COMMAND, JOINT_STATES, PLAN_STATUS, TRAJECTORY,
};
use ugrasp_msgs::{CameraInfo, GraspCandidate, GraspCandidates, Header, Time};
use ugrasp_robot::{Camera, HOME};

const T: Duration = Duration::from_secs(30);

fn candidate(u: f32, v: f32, depth_m: f32) -> GraspCandidate {
    GraspCandidate { u, v, angle: 0.3, width_px: 40.0, width_m: 0.04, quality: 0.9, depth_m, depth_estimated: false }
}

#[tokio::test(flavor = "multi_thread")]
async fn candidates_become_a_trajectory_or_a_reasoned_refusal() {
    let (port, ns) = (free_port(), unique_namespace("planner"));
    let _router = spawn_router(port, &ns);
    let _planner = spawn_node("planner", "planner", port, &ns, &["plan.speed_scale=0.8"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["planner"], T).await;
    let trajectories = bus.subscriber(TRAJECTORY, Buffering::Queue(4)).await.unwrap();
    let statuses = bus.subscriber(PLAN_STATUS, Buffering::Queue(4)).await.unwrap();
    let grippers = bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(8)).await.unwrap();

    // The arm rests at Home; the camera is the shipped SR300.
    let cam = Camera::shipped().unwrap();
    let info = CameraInfo::pinhole(
        Header::new(Time::now(), "camera_color_optical_frame"),
        cam.width,
        cam.height,
        cam.fx,
        cam.fy,
        cam.cx,
        cam.cy,
    );
    let joints = bus.publisher(JOINT_STATES).await.unwrap();
    let infos = bus.publisher(CAMERA_INFO).await.unwrap();
    let feeder = {
        let (joints, infos, info) = (joints, infos, info);
        tokio::spawn(async move {
            loop {
                let stamp = Time::now();
                joints.put(&ugrasp_arm_driver::joint_state_at(stamp, &HOME)).await.unwrap();
                infos.put(&info).await.unwrap();
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    wait_status(&bus, "planner", T, |s| counter(s, "joint_states") > 5).await;

    // Rank 0 is 1.4 m out along the camera's axis, out of reach; rank 1 is 0.3 m ahead.
    let publisher = bus.publisher(GRASP_CANDIDATES).await.unwrap();
    let frame = GraspCandidates {
        header: Header::new(Time::now(), "camera_color_optical_frame"),
        candidates: vec![candidate(310.0, 245.0, 1.4), candidate(330.0, 250.0, 0.3)],
        ..Default::default()
    };
    publisher.put(&frame).await.unwrap();
    let status = tokio::time::timeout(T, statuses.recv()).await.expect("no plan status").unwrap().msg;
    assert!(status.success, "{:?}", status.rejections);
    assert_eq!(status.chosen, 1);
    assert_eq!(status.rejections.len(), 1);
    assert!(status.rejections[0].starts_with("#0 at (310, 245): out of reach"), "{}", status.rejections[0]);
    assert_eq!(status.header.stamp, frame.header.stamp);

    let traj = tokio::time::timeout(T, trajectories.recv()).await.expect("no trajectory").unwrap().msg;
    assert_eq!(traj.joint_names.len(), 7);
    assert!(traj.points.len() > 100);
    assert!(traj.points[0].positions.iter().zip(HOME).all(|(a, b)| (a - b).abs() < 1e-3));
    assert!(traj.points.iter().all(|p| p.velocities.len() == 7 && p.positions.len() == 7));
    let duration = traj.points.last().unwrap().time_from_start.as_secs_f64();
    assert!((duration - status.plan_duration.as_secs_f64()).abs() < 1e-6);
    let open = tokio::time::timeout(T, grippers.recv()).await.unwrap().unwrap().msg;
    let close = tokio::time::timeout(T, grippers.recv()).await.unwrap().unwrap().msg;
    // Open to the 4 cm width plus the 4 cm margin, then closed.
    assert!((open.position - 0.08).abs() < 1e-6 && close.position == 0.0);
    assert!(close.header.stamp > open.header.stamp && open.header.stamp == traj.header.stamp);

    // While the plan executes, new candidates wait; once the arm reports its end, they are planned.
    let busy = GraspCandidates {
        header: Header::new(Time::now(), "cam"),
        candidates: vec![candidate(330.0, 250.0, 0.3)],
        ..Default::default()
    };
    publisher.put(&busy).await.unwrap();
    wait_status(&bus, "planner", T, |s| counter(s, "skipped_while_executing") == 1).await;
    let arm_status = bus.publisher(ugrasp_interfaces::EXECUTION_STATUS).await.unwrap();
    let done = ugrasp_msgs::ExecutionStatus {
        goal_id: traj.header.stamp.as_nanos(),
        state: ugrasp_msgs::ExecutionStatus::ABORTED,
        ..Default::default()
    };
    arm_status.put(&done).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;

    // A frame taken before the plan ended shows the scene before the grasp: not planned on.
    publisher.put(&busy).await.unwrap();
    wait_status(&bus, "planner", T, |s| counter(s, "skipped_older_than_last_plan") == 1).await;

    // Only unreachable candidates: a status that says why, and no trajectory.
    let frame = GraspCandidates {
        header: Header::new(Time::now(), "cam"),
        candidates: vec![candidate(310.0, 245.0, 1.45)],
        ..Default::default()
    };
    publisher.put(&frame).await.unwrap();
    let status = tokio::time::timeout(T, statuses.recv()).await.expect("no plan status").unwrap().msg;
    assert!(!status.success && status.chosen == -1);
    assert!(status.rejections[0].contains("out of reach"), "{:?}", status.rejections);
    assert!(
        tokio::time::timeout(Duration::from_millis(500), trajectories.recv()).await.is_err(),
        "a trajectory was published"
    );
    let s = common::status(&bus, "planner").await;
    assert_eq!((counter(&s, "plans"), counter(&s, "plans_failed")), (1, 1));
    feeder.abort();
    bus.session().close().await.unwrap();
}

#[test]
fn the_ik_benchmark_reports_json() {
    let out = ugrasp().args(["bench", "ik", "--n", "100", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["n"], 100);
    assert!(report["success_rate"].as_f64().unwrap() >= 0.95, "{report}");
    assert!(report["max_position_error_m"].as_f64().unwrap() <= 1.5e-3, "{report}");
}

/// With `orientation=surface-normal`, the planner asks normal-est for the candidate's normal
/// and the gripper approaches along it.
#[tokio::test(flavor = "multi_thread")]
async fn the_surface_normal_option_approaches_along_the_normal() {
    use ugrasp_normal_est::scenes::{render, tilted_plane, CAMERA, HEIGHT, WIDTH};
    use ugrasp_robot::nalgebra::{UnitQuaternion, Vector3};
    use ugrasp_robot::{CameraMount, IkConfig, Jaco};

    let (port, ns) = (free_port(), unique_namespace("planner-normals"));
    let _router = spawn_router(port, &ns);
    let _normals = spawn_node("normal-est", "normals", port, &ns, &[]);
    let _planner = spawn_node("planner", "planner", port, &ns, &["orientation=\"surface-normal\""]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["planner", "normals"], T).await;
    let trajectories = bus.subscriber(TRAJECTORY, Buffering::Queue(4)).await.unwrap();
    let statuses = bus.subscriber(PLAN_STATUS, Buffering::Queue(4)).await.unwrap();
    let grippers = bus.subscriber(GRIPPER_COMMAND, Buffering::Queue(8)).await.unwrap();

    // A plane 0.35 m ahead of the camera, tilted 25° about the optical x axis.
    let tilt = 25f64.to_radians();
    let plane = tilted_plane(0.35, tilt, 0.0);
    let stamp = Time::now();
    let header = Header::new(stamp, "camera_color_optical_frame");
    let info =
        CameraInfo::pinhole(header.clone(), WIDTH as u32, HEIGHT as u32, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy);
    let depth = ugrasp_msgs::Image::from_depth_m(header.clone(), WIDTH as u32, HEIGHT as u32, &render(&[plane]));
    let (joints, infos, depths) = (
        bus.publisher(JOINT_STATES).await.unwrap(),
        bus.publisher(CAMERA_INFO).await.unwrap(),
        bus.publisher(DEPTH_IMAGE).await.unwrap(),
    );
    let feeder = tokio::spawn(async move {
        loop {
            joints.put(&ugrasp_arm_driver::joint_state_at(Time::now(), &HOME)).await.unwrap();
            infos.put(&info).await.unwrap();
            depths.put(&depth).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    wait_status(&bus, "normals", T, |s| counter(s, "depth_frames") > 0).await;
    wait_status(&bus, "planner", T, |s| counter(s, "joint_states") > 5).await;
    let z = plane.depth_at(&CAMERA, 319.5, 239.5).unwrap() as f32;
    let frame = GraspCandidates { header, candidates: vec![candidate(319.5, 239.5, z)], ..Default::default() };
    bus.publisher(GRASP_CANDIDATES).await.unwrap().put(&frame).await.unwrap();
    let status = tokio::time::timeout(T, statuses.recv()).await.expect("no plan status").unwrap().msg;
    assert!(status.success, "{:?}", status.rejections);
    let traj = tokio::time::timeout(T, trajectories.recv()).await.unwrap().unwrap().msg;
    let _open = tokio::time::timeout(T, grippers.recv()).await.unwrap().unwrap().msg;
    let close = tokio::time::timeout(T, grippers.recv()).await.unwrap().unwrap().msg;
    feeder.abort();

    // Where the fingers close, the approach axis is the inward normal, in the base frame.
    let at_close = close.header.stamp.as_secs_f64() - traj.header.stamp.as_secs_f64();
    let point = traj.points.iter().find(|p| p.time_from_start.as_secs_f64() >= at_close - 1e-6).unwrap();
    let arm = Jaco::new(IkConfig::default()).unwrap();
    let approach = arm.forward(&point.positions).unwrap().rotation * Vector3::z();
    let inward_camera = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt) * Vector3::z();
    let base_r_camera = arm.forward(&HOME).unwrap().rotation * CameraMount::shipped().unwrap().ee_t_camera().rotation;
    let expected = base_r_camera * inward_camera;
    let off = approach.dot(&expected).clamp(-1.0, 1.0).acos().to_degrees();
    assert!(off < 2.0, "approach {:.1}° off the normal", off);
    // And not simply the camera's viewpoint: that is 25° away.
    let viewpoint = base_r_camera * Vector3::z();
    assert!((approach.dot(&viewpoint).acos().to_degrees() - 25.0).abs() < 2.0);
    bus.session().close().await.unwrap();
}
