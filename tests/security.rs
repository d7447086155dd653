//! A secured graph on loopback: QUIC (TLS 1.3) with mutual certificates from a keystore that
//! `ugrasp security create-keystore` makes, and the router's access control of
//! `config/zenoh/secure-router.json5`. Only the planner's identity moves the arm, only the
//! operator releases an emergency stop, wildcards do not get round either rule, and a peer
//! without a certificate of the graph's CA cannot connect at all.

mod common;

use std::path::Path;
use std::time::Duration;

use common::*;
use ugrasp_arm_driver::HOME;
use ugrasp_bus::{open_session, Buffering, Bus, BusArgs, KeyLayout, Namespace, Role, Subscriber};
use ugrasp_interfaces::{ARM_EMERGENCY_STOP_SERVICE, ARM_RESET_SERVICE, EXECUTION_STATUS, TRAJECTORY};
use ugrasp_msgs::{Empty, ExecutionStatus, Header, JointTrajectory, Time};
use ugrasp_robot::{time_path, to_joint_trajectory, IkConfig, Jaco, MotionLimits};

const T: Duration = Duration::from_secs(30);
/// How long a refused message is given to arrive anyway.
const QUIET: Duration = Duration::from_millis(1500);

/// A session of the graph at `port` presenting `identity` of the keystore in `keystore`.
async fn member(port: u16, ns: &Namespace, keystore: &Path, identity: &str) -> anyhow::Result<Bus> {
    let args = BusArgs {
        connect: vec![format!("quic/127.0.0.1:{port}")],
        keystore: Some(keystore.to_owned()),
        identity: Some(identity.to_owned()),
        ..BusArgs::in_namespace(ns)
    };
    Ok(Bus::new(open_session(&args, Role::Tool).await?, ns.clone()))
}

/// A short move of joint 4 from `from`.
fn nudge(arm: &Jaco, from: &[f64], id: i32) -> JointTrajectory {
    let mut goal = from.to_vec();
    goal[3] += 0.05;
    let points = time_path(&[from.to_vec(), goal], &MotionLimits::for_arm(arm, 1.0, 1.0, 0.01), 0.0);
    to_joint_trajectory(Header::new(Time { sec: id, nanosec: 0 }, "j2s7s300_link_base"), arm.joint_names(), &points)
}

async fn next_status(statuses: &Subscriber<ExecutionStatus>) -> ExecutionStatus {
    tokio::time::timeout(T, statuses.recv()).await.expect("no execution status").unwrap().msg
}

async fn nothing_arrives(statuses: &Subscriber<ExecutionStatus>, what: &str) {
    if let Ok(Some(s)) = tokio::time::timeout(QUIET, statuses.recv()).await {
        panic!("{what} reached the arm: {:?}", s.msg);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn only_authorized_identities_command_and_reset_the_arm() {
    secured_graph(unique_namespace("security")).await;
}

/// The same rules hold on ROS 2's keys (domain 0, as the shipped config grants them).
#[tokio::test(flavor = "multi_thread")]
async fn only_authorized_identities_command_and_reset_the_arm_in_the_ros_2_layout() {
    secured_graph(unique_namespace("security_ros2").with_layout(KeyLayout::Ros2 { domain_id: 0 })).await;
}

/// The secured graph's rules, in `ns`'s key layout.
async fn secured_graph(ns: Namespace) {
    let dir = tempfile::tempdir().unwrap();
    let (keystore, rogue) = (dir.path().join("keystore"), dir.path().join("rogue"));
    let out = ugrasp().args(["security", "create-keystore"]).arg(&keystore).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Another lab's CA, with an identity of the same name as ours.
    let out = ugrasp().args(["security", "create-keystore", "--identities", "planner"]).arg(&rogue).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    // The shipped router config, for this test's namespace.
    let port = free_port();
    // Wildcards over the planner's and the arm's keys, in the graph's layout.
    let wildcard = |path: &str| match ns.layout() {
        KeyLayout::Ugrasp => format!("{}/{path}/*", ns.as_str()),
        KeyLayout::Ros2 { domain_id } => format!("{domain_id}/{}/{path}/*/*/*", ns.as_str()),
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let shipped = std::fs::read_to_string(root.join("config/zenoh/secure-router.json5")).unwrap();
    let router_config = dir.path().join("router.json5");
    std::fs::write(&router_config, shipped.replace("ugrasp/jaco/", &format!("{}/", ns.as_str()))).unwrap();
    let endpoint = format!("quic/127.0.0.1:{port}");
    let mut router = ugrasp();
    router.args(["router", "--name", "router", "--namespace", ns.as_str(), "--listen", &endpoint]);
    router.arg("-c").arg(&router_config).arg("--keystore").arg(&keystore).args(layout_args(&ns));
    let _router = spawn(router, "router");
    let mut arm_node = ugrasp();
    arm_node.args(["node", "arm-driver", "--name", "arm", "--namespace", ns.as_str(), "--connect", &endpoint]);
    arm_node.args(["--param", "watchdog_periods=500", "--keystore"]).arg(&keystore).args(layout_args(&ns));
    let _arm = spawn(arm_node, "arm");

    let operator = member(port, &ns, &keystore, "operator").await.expect("the operator joins");
    wait_for_nodes(&operator, &["arm"], T).await;
    let statuses = operator.subscriber(EXECUTION_STATUS, Buffering::Queue(32)).await.unwrap();
    let arm = Jaco::new(IkConfig::default()).unwrap();

    // The tools join as the operator.
    let out = ugrasp()
        .args(["nodes", "--json", "--namespace", ns.as_str(), "--connect", &endpoint, "--keystore"])
        .arg(&keystore)
        .args(layout_args(&ns))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("\"arm\""), "{text}\n{}", String::from_utf8_lossy(&out.stderr));

    // Perception is a member but may not command the arm: neither on the key nor by a wildcard.
    let perception = member(port, &ns, &keystore, "perception").await.expect("perception joins");
    perception.publisher(TRAJECTORY).await.unwrap().put(&nudge(&arm, &HOME, 1)).await.unwrap();
    nothing_arrives(&statuses, "perception's trajectory").await;
    let bytes = ugrasp_msgs::encode(&nudge(&arm, &HOME, 2)).unwrap();
    perception.session().put(wildcard("planner"), bytes).await.unwrap();
    nothing_arrives(&statuses, "perception's wildcard put").await;

    // The planner may.
    let planner = member(port, &ns, &keystore, "planner").await.expect("the planner joins");
    let trajectories = planner.publisher(TRAJECTORY).await.unwrap();
    while !trajectories.has_subscribers().await {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let first = nudge(&arm, &HOME, 3);
    let at = first.points.last().unwrap().positions.clone();
    trajectories.put(&first).await.unwrap();
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ACCEPTED);
    let mut s = next_status(&statuses).await;
    while s.state == ExecutionStatus::EXECUTING {
        s = next_status(&statuses).await;
    }
    assert_eq!(s.state, ExecutionStatus::SUCCEEDED, "{s:?}");

    // Any member may stop the arm; only the operator may release the stop.
    perception.query(ARM_EMERGENCY_STOP_SERVICE, &Empty::default(), T).await.expect("perception may e-stop");
    let s = next_status(&statuses).await;
    assert!(s.message.starts_with("emergency stop"), "{s:?}");
    let refused = perception.query(ARM_RESET_SERVICE, &Empty::default(), Duration::from_secs(2)).await;
    assert!(refused.is_err(), "perception released the emergency stop: {refused:?}");
    let wildcard =
        perception.query_at::<Empty, ExecutionStatus>(wildcard("arm"), &Empty::default(), Duration::from_secs(2)).await;
    assert!(wildcard.is_err(), "a wildcard query reached the arm's services: {wildcard:?}");
    let refused = planner.query(ARM_RESET_SERVICE, &Empty::default(), Duration::from_secs(2)).await;
    assert!(refused.is_err(), "the planner released the emergency stop: {refused:?}");
    // Still latched: the planner's next trajectory is refused by the arm itself.
    trajectories.put(&nudge(&arm, &at, 4)).await.unwrap();
    let s = next_status(&statuses).await;
    assert!(s.state == ExecutionStatus::REJECTED && s.message.contains("emergency stop"), "{s:?}");
    operator.query(ARM_RESET_SERVICE, &Empty::default(), T).await.expect("the operator releases the stop");
    trajectories.put(&nudge(&arm, &at, 5)).await.unwrap();
    assert_eq!(next_status(&statuses).await.state, ExecutionStatus::ACCEPTED);

    // Another CA's certificate, or none (trusting our CA but presenting nothing): no connection.
    let err = member(port, &ns, &rogue, "planner").await.expect_err("another CA's certificate was accepted");
    assert!(err.to_string().contains("cannot reach"), "{err}");
    let ca = serde_json::to_string(&keystore.join("ca.pem")).unwrap();
    let anonymous = BusArgs {
        namespace: ns.as_str().to_owned(),
        connect: vec![format!("quic/127.0.0.1:{port}")],
        cfg: vec![format!("transport/link/tls/root_ca_certificate:{ca}")],
        ..BusArgs::default()
    };
    assert!(open_session(&anonymous, Role::Tool).await.is_err(), "a peer without a certificate joined");

    for bus in [operator, perception, planner] {
        bus.session().close().await.unwrap();
    }
}
