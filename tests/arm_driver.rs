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

/// A trajectory publisher, once the driver hears the topic.
async fn trajectory_publisher(bus: &ugrasp_bus::Bus) -> ugrasp_bus::Publisher<JointTrajectory> {
    let publisher = bus.publisher(TRAJECTORY).await.unwrap();
    while !publisher.has_subscribers().await {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    publisher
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
    let publisher = trajectory_publisher(&bus).await;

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

/// A ros2_control joint_trajectory_controller as the arm driver meets it in ROS 2's layout: it
/// takes trajectories on `/joint_trajectory_controller/joint_trajectory` and publishes the
/// arm's state on `/joint_states` (its own keys and attachments, plain Zenoh). It follows each
/// trajectory point by point in time, or stands still when `frozen`.
struct FakeController {
    received: std::sync::Arc<std::sync::Mutex<Vec<JointTrajectory>>>,
    frozen: std::sync::Arc<std::sync::atomic::AtomicBool>,
    task: tokio::task::JoinHandle<()>,
}

impl FakeController {
    async fn start(session: zenoh::Session, domain: u32, start: [f64; 7]) -> Self {
        let commands = session
            .declare_subscriber(format!("{domain}/joint_trajectory_controller/joint_trajectory/*/*"))
            .await
            .unwrap();
        let state_key = format!(
            "{domain}/joint_states/sensor_msgs::msg::dds_::JointState_/{}",
            ugrasp_msgs::JOINT_STATE.type_hash().unwrap()
        );
        let received: std::sync::Arc<std::sync::Mutex<Vec<JointTrajectory>>> = Default::default();
        let frozen: std::sync::Arc<std::sync::atomic::AtomicBool> = Default::default();
        let (log, still) = (received.clone(), frozen.clone());
        let task = tokio::spawn(async move {
            let mut q = start;
            let mut running: Option<(JointTrajectory, std::time::Instant)> = None;
            let mut tick = tokio::time::interval(Duration::from_millis(10));
            for seq in 1i64.. {
                tokio::select! {
                    Ok(sample) = commands.recv_async() => {
                        let t: JointTrajectory = ugrasp_msgs::decode(&sample.payload().to_bytes()).unwrap();
                        log.lock().unwrap().push(t.clone());
                        // An empty trajectory stops the controller where it is.
                        running = (!t.points.is_empty()).then(|| (t, std::time::Instant::now()));
                    }
                    _ = tick.tick() => {
                        if let Some((t, started)) = &running {
                            if !still.load(std::sync::atomic::Ordering::Relaxed) {
                                let now = started.elapsed().as_secs_f64();
                                let point = t.points.iter().rev().find(|p| p.time_from_start.as_secs_f64() <= now).unwrap();
                                q.copy_from_slice(&point.positions);
                            }
                        }
                        let js = JointState {
                            header: Header::new(Time::now(), ""),
                            name: ugrasp_robot::JOINT_NAMES.iter().map(|n| n.to_string()).collect(),
                            position: q.to_vec(),
                            velocity: vec![0.0; 7],
                            effort: vec![0.0; 7],
                        };
                        let mut attachment = seq.to_le_bytes().to_vec();
                        attachment.extend(0i64.to_le_bytes());
                        attachment.push(16);
                        attachment.extend([3u8; 16]);
                        session.put(&state_key, ugrasp_msgs::encode(&js).unwrap()).attachment(attachment).await.unwrap();
                    }
                }
            }
        });
        Self { received, frozen, task }
    }
}

impl Drop for FakeController {
    fn drop(&mut self) {
        self.task.abort();
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_ros2_control_backend_drives_a_joint_trajectory_controller_behind_the_same_checks() {
    let domain = 6;
    let (port, ns) =
        (free_port(), unique_namespace("ros2_control").with_layout(ugrasp_bus::KeyLayout::Ros2 { domain_id: domain }));
    let _router = spawn_router(port, &ns);
    let bus = test_bus(port, &ns).await;
    // The controller holds the arm a little off Home: the driver must report its state, not its own.
    let mut start = HOME;
    start[0] += 0.1;
    let controller = FakeController::start(bus.session().clone(), domain, start).await;
    let _arm = spawn_node_with(
        "arm-driver",
        "arm",
        port,
        &ns,
        &["watchdog_periods=500", "backend=\"ros2-control\""],
        &[
            "--remap",
            "ros2_control/joint_trajectory:=/joint_trajectory_controller/joint_trajectory",
            "--remap",
            "ros2_control/joint_states:=/joint_states",
        ],
    );
    wait_for_nodes(&bus, &["arm"], T).await;
    let arm = Jaco::new(IkConfig::default()).unwrap();
    let statuses = bus.subscriber(EXECUTION_STATUS, Buffering::Queue(32)).await.unwrap();
    let joints = bus.subscriber(JOINT_STATES, Buffering::Latest).await.unwrap();
    let publisher = trajectory_publisher(&bus).await;
    let q = latest_joints(&joints).await;
    assert!((q[0] - start[0]).abs() < 1e-12, "the driver reports the controller's state: {q:?}");

    // The safety layer still refuses a trajectory that does not start where the arm is; the
    // controller never sees it.
    publisher.put(&joint_move(&arm, &HOME, 3, 0.2, 1)).await.unwrap();
    let s = next_status(&statuses).await;
    assert_eq!((s.state, s.error_code), (ExecutionStatus::REJECTED, ExecutionStatus::INVALID_GOAL));
    assert!(controller.received.lock().unwrap().is_empty());

    // A good one goes to the controller whole, and succeeds once the controller got there.
    let good = joint_move(&arm, &start, 3, 0.2, 2);
    publisher.put(&good).await.unwrap();
    let mut got = Vec::new();
    for _ in 0..3 {
        got.push(next_status(&statuses).await.state);
    }
    assert_eq!(got, [ExecutionStatus::ACCEPTED, ExecutionStatus::EXECUTING, ExecutionStatus::SUCCEEDED]);
    let sent = controller.received.lock().unwrap().last().cloned().expect("the controller got the trajectory");
    assert_eq!(sent.joint_names, ugrasp_robot::JOINT_NAMES);
    assert_eq!(sent.points.len(), good.points.len());
    let last = &good.points.last().unwrap().positions;
    assert!(sent.points.last().unwrap().positions.iter().zip(last).all(|(a, b)| (a - b).abs() < 1e-9));

    // A controller that stops following: the driver aborts the goal and stops the controller
    // (an empty trajectory).
    controller.frozen.store(true, std::sync::atomic::Ordering::Relaxed);
    let here = latest_joints(&joints).await;
    publisher.put(&joint_move(&arm, &here, 0, 0.8, 3)).await.unwrap();
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ACCEPTED);
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::EXECUTING);
    let s = next_status(&statuses).await;
    assert_eq!((s.state, s.error_code), (ExecutionStatus::ABORTED, ExecutionStatus::PATH_TOLERANCE_VIOLATED), "{s:?}");
    assert!(s.message.contains("lags the trajectory"), "{}", s.message);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(controller.received.lock().unwrap().last().unwrap().points.is_empty(), "the controller was stopped");
    bus.session().close().await.unwrap();
}
