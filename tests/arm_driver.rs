//! The arm driver over Zenoh with the simulated Jaco: a trajectory is followed to its end, a
//! bad one is refused and leaves the arm still, stop and emergency stop halt it.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_arm_driver::HOME;
use ugrasp_bus::{Buffering, Subscriber};
use ugrasp_interfaces::{ARM_EMERGENCY_STOP_SERVICE, ARM_RESET_SERVICE, ARM_STOP_SERVICE};
use ugrasp_interfaces::{EXECUTION_STATUS, JOINT_STATES, TRAJECTORY};
use ugrasp_msgs::{Empty, ExecutionStatus, Header, JointState, JointTrajectory, Time};
use ugrasp_robot::{time_path, to_joint_trajectory, IkConfig, Jaco, MotionLimits};

const T: Duration = Duration::from_secs(30);

/// A timed joint move from `from` by `delta` on joint `joint`, at full speed.
fn joint_move(arm: &Jaco, from: &[f64], joint: usize, delta: f64, id: i32) -> JointTrajectory {
    let mut goal = from.to_vec();
    goal[joint] += delta;
    let points = time_path(&[from.to_vec(), goal], &MotionLimits::for_arm(arm, 1.0, 1.0, 0.01), 0.0);
    to_joint_trajectory(Header::new(Time { sec: id, nanosec: 0 }, "j2s7s300_link_base"), arm.joint_names(), &points)
}

async fn next_status(statuses: &Subscriber<ExecutionStatus>) -> ExecutionStatus {
    tokio::time::timeout(T, statuses.recv()).await.expect("no execution status").unwrap().msg
}

async fn latest_joints(joints: &Subscriber<JointState>) -> Vec<f64> {
    tokio::time::timeout(T, joints.recv()).await.expect("no joint state").unwrap().msg.position[..7].to_vec()
}

#[tokio::test(flavor = "multi_thread")]
async fn trajectories_run_bad_ones_are_refused_and_stops_halt() {
    let (port, ns) = (free_port(), unique_namespace("arm"));
    let _router = spawn_router(port, &ns);
    // A loaded CI machine can stall a control step; this test is about following, not the watchdog.
    let _arm = spawn_node("arm-driver", "arm", port, &ns, &["watchdog_periods=500"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["arm"], T).await;
    let arm = Jaco::new(IkConfig::default()).unwrap();
    let statuses = bus.subscriber(EXECUTION_STATUS, Buffering::Queue(32)).await.unwrap();
    let joints = bus.subscriber(JOINT_STATES, Buffering::Latest).await.unwrap();
    let publisher = bus.publisher(TRAJECTORY).await.unwrap();
    // Wait until the driver hears the trajectory topic.
    while !publisher.has_subscribers().await {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // Refused: it starts half a radian from where the arm is. The arm stays still.
    let mut away = HOME.to_vec();
    away[0] += 0.5;
    publisher.put(&joint_move(&arm, &away, 3, 0.2, 1)).await.unwrap();
    let s = next_status(&statuses).await;
    assert_eq!((s.state, s.error_code), (ExecutionStatus::REJECTED, ExecutionStatus::INVALID_GOAL));
    assert!(s.message.contains("does not start at the current state"), "{}", s.message);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(latest_joints(&joints).await.iter().zip(HOME).all(|(a, b)| (a - b).abs() < 1e-12));

    // Followed: accepted, executing, succeeded, and the arm ends at the last point.
    let good = joint_move(&arm, &HOME, 3, 0.2, 2);
    publisher.put(&good).await.unwrap();
    let states: Vec<u8> = vec![
        next_status(&statuses).await.state,
        next_status(&statuses).await.state,
        next_status(&statuses).await.state,
    ];
    assert_eq!(states, [ExecutionStatus::ACCEPTED, ExecutionStatus::EXECUTING, ExecutionStatus::SUCCEEDED]);
    tokio::time::sleep(Duration::from_millis(50)).await;
    let q = latest_joints(&joints).await;
    let last = &good.points.last().unwrap().positions;
    assert!(q.iter().zip(last).all(|(a, b)| (a - b).abs() < 1e-9), "{q:?} vs {last:?}");

    // Stopped mid-way: aborted, and the arm holds where it was.
    let long = joint_move(&arm, &q, 0, 1.0, 3);
    publisher.put(&long).await.unwrap();
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ACCEPTED);
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::EXECUTING);
    tokio::time::sleep(Duration::from_millis(400)).await;
    let reply = bus.query(ARM_STOP_SERVICE, &Empty::default(), T).await.unwrap();
    assert_eq!(reply.state, ExecutionStatus::ABORTED);
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ABORTED);
    let held = latest_joints(&joints).await;
    assert!(held[0] > q[0] + 0.01 && held[0] < q[0] + 0.99, "stopped at {}", held[0]);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!((latest_joints(&joints).await[0] - held[0]).abs() < 1e-12, "the arm moved after stop");

    // Emergency stop latches until reset.
    bus.query(ARM_EMERGENCY_STOP_SERVICE, &Empty::default(), T).await.unwrap();
    let s = next_status(&statuses).await;
    assert!(s.state == ExecutionStatus::ABORTED && s.message.starts_with("emergency stop"), "{s:?}");
    publisher.put(&joint_move(&arm, &held, 3, 0.1, 4)).await.unwrap();
    let s = next_status(&statuses).await;
    assert!(s.state == ExecutionStatus::REJECTED && s.message.contains("emergency stop"), "{s:?}");
    bus.query(ARM_RESET_SERVICE, &Empty::default(), T).await.unwrap();
    publisher.put(&joint_move(&arm, &held, 3, 0.1, 5)).await.unwrap();
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ACCEPTED);
    bus.session().close().await.unwrap();
}
