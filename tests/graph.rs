//! Node processes over real Zenoh on loopback: typed messages, liveliness, bad input.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_bus::Buffering;
use ugrasp_interfaces::JOINT_STATES;

const T: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread")]
async fn two_node_processes_exchange_typed_messages() {
    let (port, ns) = (free_port(), unique_namespace("exchange"));
    let _router = spawn_router(port, &ns);
    let _arm = spawn_node("arm-driver", "arm", port, &ns, &["rate_hz=50"]);
    let _planner = spawn_node("planner", "planner", port, &ns, &[]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["router", "arm", "planner"], T).await;

    // The test decodes what the arm process publishes …
    let joints = bus.subscriber(JOINT_STATES, Buffering::Queue(16)).await.unwrap();
    let js = tokio::time::timeout(T, joints.recv()).await.expect("no joint state").unwrap();
    assert_eq!(js.key, ns.key("joint_states"));
    assert_eq!(js.msg.name.len(), 8, "7 arm joints and the gripper");
    assert_eq!(js.msg.position[..7], ugrasp_arm_driver::HOME);

    // … and the planner process decodes it too.
    let s = wait_status(&bus, "planner", T, |s| counter(s, "joint_states") >= 10).await;
    assert_eq!(s.decode_errors, 0);
    assert_eq!(s.kind, "planner");
    bus.session().close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn liveliness_appears_and_vanishes_when_the_process_is_killed() {
    let (port, ns) = (free_port(), unique_namespace("liveliness"));
    let _router = spawn_router(port, &ns);
    let bus = test_bus(port, &ns).await;
    let tokens = bus.session().liveliness().declare_subscriber(ns.node_key("*")).history(true).await.unwrap();
    let mut normals = spawn_node("normal-est", "normals", port, &ns, &[]);
    let key = ns.node_key("normals");
    let mut seen_put = false;
    let deadline = tokio::time::Instant::now() + T;
    while !seen_put {
        let sample =
            tokio::time::timeout_at(deadline, tokens.recv_async()).await.expect("token never appeared").unwrap();
        seen_put = sample.key_expr().as_str() == key && sample.kind() == zenoh::sample::SampleKind::Put;
    }
    normals.signal(nix::sys::signal::Signal::SIGKILL);
    normals.wait_timeout(T).expect("killed node still running");
    loop {
        let sample =
            tokio::time::timeout_at(deadline, tokens.recv_async()).await.expect("token never vanished").unwrap();
        if sample.key_expr().as_str() == key && sample.kind() == zenoh::sample::SampleKind::Delete {
            break;
        }
    }
    let up = ugrasp_bus::live_nodes(bus.session(), &ns, Duration::from_secs(1)).await.unwrap();
    assert!(!up.contains(&"normals".to_owned()), "{up:?}");
    bus.session().close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn a_garbage_payload_is_counted_and_the_node_keeps_running() {
    let (port, ns) = (free_port(), unique_namespace("garbage"));
    let _router = spawn_router(port, &ns);
    let mut planner = spawn_node("planner", "planner", port, &ns, &[]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["planner"], T).await;
    let key = ns.key("joint_states");
    let garbage = bus.session().declare_publisher(key.clone()).await.unwrap();
    // Wait until the planner's subscription is matched, then send what no JointState is.
    wait_for_subscriber(&bus, JOINT_STATES.path, T).await;
    // The planner keeps only the newest joint state, so send one bad payload at a time.
    for (i, payload) in
        [&b"not cdr at all"[..], &[0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f][..], &[][..]].into_iter().enumerate()
    {
        garbage.put(payload.to_vec()).await.unwrap();
        wait_status(&bus, "planner", T, |s| s.decode_errors > i as u64).await;
    }
    let s = wait_status(&bus, "planner", T, |s| s.decode_errors == 3).await;
    assert!(s.last_error.contains(&key), "{}", s.last_error);
    assert!(s.last_error.contains("sensor_msgs/msg/JointState"), "{}", s.last_error);
    assert_eq!(s.state, ugrasp_msgs::NodeStatus::DEGRADED);
    assert!(planner.child.try_wait().unwrap().is_none(), "planner exited");

    // It still decodes good messages after the bad ones.
    let good = bus.publisher(JOINT_STATES).await.unwrap();
    good.put(&ugrasp_arm_driver::joint_state_at(ugrasp_msgs::Time::now(), &ugrasp_arm_driver::HOME)).await.unwrap();
    wait_status(&bus, "planner", T, |s| counter(s, "joint_states") >= 1).await;

    // And SIGTERM still ends it cleanly.
    planner.signal(nix::sys::signal::Signal::SIGTERM);
    let status = planner.wait_timeout(T).expect("planner ignored SIGTERM");
    assert!(status.success(), "{status}");
    bus.session().close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn an_image_frame_reaches_perception_whole() {
    let (port, ns) = (free_port(), unique_namespace("frames"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=10"]);
    let _perception = spawn_node("perception", "perception", port, &ns, &["weights=random", "input_size=64"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["world", "perception"], T).await;
    let s = wait_status(&bus, "perception", T, |s| counter(s, "frames") >= 3).await;
    assert_eq!(s.rejected, 0, "{}", s.last_error);
    assert_eq!(s.decode_errors, 0, "{}", s.last_error);
    bus.session().close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn with_the_arm_silent_the_camera_waits_rather_than_repeat_a_frames_stamp() {
    use ugrasp_interfaces::COLOR_IMAGE;
    let (port, ns) = (free_port(), unique_namespace("stalled"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=10"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["world"], T).await;
    let frames = bus.subscriber(COLOR_IMAGE, Buffering::Queue(256)).await.unwrap();
    let arm = bus.publisher(JOINT_STATES).await.unwrap();
    wait_for_subscriber(&bus, JOINT_STATES.path, T).await;
    tokio::time::timeout(T, frames.recv()).await.expect("no frame from the world").unwrap();
    // Two arm states a second apart, where the arm driver sends a hundred a second (the arm's
    // joints at the observation pose and the gripper open).
    let state = |stamp| {
        let mut js = ugrasp_arm_driver::joint_state_at(stamp, &ugrasp_robot::OBSERVATION);
        js.name.push(ugrasp_robot::GRIPPER_JOINT.into());
        js.position.push(0.08);
        js.velocity.push(0.0);
        js.effort.push(0.0);
        js
    };
    // Ahead of the frames stamped with the world's clock before it (an earlier stamp would be
    // one the camera had passed, shown never).
    let first = ugrasp_msgs::Time::now().plus(Duration::from_millis(300));
    // Joint states and frames are best effort, as sensor data in ROS 2: under load one may be
    // dropped on the way. So each state is sent again and again, as a stalled driver repeating
    // itself would: a repeated stamp must not make a frame either. The world's own count of
    // frames says what it rendered; the stamps received say what reached a subscriber.
    let waited = |s: &ugrasp_msgs::NodeStatus| counter(s, "frames_waiting_for_arm");
    let s = repeat_until(&bus, &arm, &state(first), |s| waited(s) >= 15).await;
    let shown_first = counter(&s, "frames");
    let s = repeat_until(&bus, &arm, &state(first), |s| waited(s) >= 25).await;
    assert_eq!(counter(&s, "frames"), shown_first, "a frame without a newer arm state: {s:?}");
    let second = ugrasp_msgs::Time::now();
    let s = repeat_until(&bus, &arm, &state(second), |s| counter(s, "frames") > shown_first).await;
    let since = waited(&s);
    let s = repeat_until(&bus, &arm, &state(second), |s| waited(s) >= since + 15).await;
    assert_eq!(counter(&s, "frames"), shown_first + 1, "one frame per new arm state: {s:?}");
    assert_eq!(s.rejected, 0, "{}", s.last_error);
    let mut stamps = Vec::new();
    while let Ok(Some(f)) = tokio::time::timeout(Duration::from_millis(100), frames.recv()).await {
        stamps.push(f.msg.header.stamp);
    }
    // Every frame received has a stamp of its own, later than the one before; once the arm is
    // seen, frames carry its states' stamps and no other.
    assert!(stamps.windows(2).all(|w| w[0] < w[1]), "{stamps:?}");
    assert!(stamps.iter().filter(|&&t| t == first || t == second).count() >= 1, "{stamps:?}");
    let arm_seen = stamps.iter().position(|&t| t == first || t == second).unwrap();
    assert!(stamps[arm_seen..].iter().all(|&t| t == first || t == second), "{stamps:?}");
    bus.session().close().await.unwrap();
}

/// Puts `msg` every 100 ms until the world's status satisfies `pred`; returns that status.
async fn repeat_until(
    bus: &ugrasp_bus::Bus,
    publisher: &ugrasp_bus::Publisher<ugrasp_msgs::JointState>,
    msg: &ugrasp_msgs::JointState,
    pred: impl Fn(&ugrasp_msgs::NodeStatus) -> bool,
) -> ugrasp_msgs::NodeStatus {
    let deadline = tokio::time::Instant::now() + T;
    loop {
        publisher.put(msg).await.unwrap();
        let s = status(bus, "world").await;
        if pred(&s) {
            return s;
        }
        assert!(tokio::time::Instant::now() < deadline, "the world's status never matched within {T:?}: {s:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[test]
fn the_load_benchmark_samples_the_whole_graph_in_two_halves_as_json() {
    let out = ugrasp().args(["bench", "load", "--minutes", "0.4", "--sample-s", "4", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Standard output is the report alone: the graph's lines went to standard error.
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON report");
    let samples = report["samples"].as_array().unwrap();
    assert!(samples.len() >= 5, "{report}");
    assert!(samples.iter().any(|s| s["slow_reader"] == false) && samples.iter().any(|s| s["slow_reader"] == true));
    let nodes: Vec<&str> =
        report["rss_first_last_mb"].as_array().unwrap().iter().map(|n| n[0].as_str().unwrap()).collect();
    assert_eq!(nodes, ["router", "world", "arm", "perception", "normals", "planner"]);
    for node in report["rss_first_last_mb"].as_array().unwrap() {
        assert!(node[1].as_f64().unwrap() > 1.0, "no memory read for {node}");
    }
    // The world published and this benchmark received frames in both halves.
    for half in report["halves"].as_array().unwrap() {
        assert!(half["camera_hz"].as_f64().unwrap() > 0.5, "{half}");
    }
    assert!(report["slow_reader_alive"].as_bool().unwrap(), "{report}");
}
