//! `ugrasp view` seen by Foxglove's own protocol client (`@foxglove/ws-protocol`, run by Node
//! from `tests/foxglove`): the graph's topics as CDR channels with their ros2msg schemas, the
//! candidates drawn as image annotations and as 3D grasps, the URDF offered, and a clean stop that counts what it
//! passed on.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;
use ugrasp_bus::KeyLayout;

const T: Duration = Duration::from_secs(60);

#[tokio::test(flavor = "multi_thread")]
async fn foxglove_s_client_sees_every_topic_with_its_schema_and_the_drawn_candidates() {
    let (port, ns) = (free_port(), unique_namespace("view").with_layout(KeyLayout::Ros2 { domain_id: 9 }));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=5.0", "seed=2"]);
    let _perception = spawn_random_perception(port, &ns);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["world", "perception"], T).await;

    let client_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/foxglove");
    let npm = Command::new("npm").args(["ci", "--no-audit", "--no-fund"]).current_dir(&client_dir).output();
    let npm = npm.expect("npm runs (Node.js 18 or later installs Foxglove's client for this test)");
    assert!(npm.status.success(), "npm ci: {}", String::from_utf8_lossy(&npm.stderr));

    let mut view = ugrasp();
    view.args(["view", "--port", "0", "--namespace", ns.as_str(), "--connect", &format!("tcp/127.0.0.1:{port}")]);
    view.args(layout_args(&ns));
    let mut view = spawn(view, "view");
    let mut lines = BufReader::new(view.child.stdout.take().unwrap()).lines();
    let ready = lines.next().expect("view printed nothing").unwrap();
    let ws = ready.split_whitespace().find(|w| w.starts_with("ws://")).expect("a ws:// address").trim_end_matches(':');

    let root = format!("/{}", ns.as_str());
    let image = format!("{root}/camera/color/image_raw");
    let annotations = format!("{root}/perception/grasp_candidates/annotations");
    let grasps = format!("{root}/perception/grasp_candidates/entities");
    let urdf = format!("{root}/robot_description");
    let wanted = [image.as_str(), annotations.as_str(), grasps.as_str(), urdf.as_str()].join(",");
    let out =
        Command::new("node").arg("client.mjs").args([ws, &wanted, "45000"]).current_dir(&client_dir).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the client did not get every topic: {text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(seen["server"], "ugrasp");
    let channel = |topic: &str| {
        seen["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {text}"))
            .clone()
    };
    let c = channel(&image);
    assert_eq!((c["encoding"].as_str(), c["schemaEncoding"].as_str()), (Some("cdr"), Some("ros2msg")));
    assert_eq!(c["schemaName"], "sensor_msgs/msg/Image");
    assert!(c["schema"].as_str().unwrap().contains("uint32 height"), "{c}");
    let c = channel(&annotations);
    assert_eq!(
        (c["schemaName"].as_str(), c["schemaEncoding"].as_str()),
        (Some("foxglove.ImageAnnotations"), Some("protobuf"))
    );
    // The candidates in 3D, once the camera's intrinsics came by.
    assert_eq!(channel(&grasps)["schemaName"], "foxglove.SceneUpdate");
    assert!(seen["received"][&grasps]["length"].as_u64().unwrap() > 0);
    assert_eq!(channel(&urdf)["schemaName"], "std_msgs/msg/String");
    // The scene's boxes and the world's own topics are there too.
    channel(&format!("{root}/world/scene/entities"));
    channel(&format!("{root}/world/scene"));
    // Each message as the graph sent it: CDR, little-endian, 640×480 rgb8 and more.
    assert_eq!(seen["received"][&image]["head"], serde_json::json!([0, 1, 0, 0]));
    assert!(seen["received"][&image]["length"].as_u64().unwrap() > 640 * 480 * 3);
    assert!(seen["received"][&urdf]["length"].as_u64().unwrap() > 1000, "the URDF");

    view.signal(nix::sys::signal::Signal::SIGINT);
    assert!(view.wait_timeout(T).expect("view did not stop").success());
    let done = lines.map_while(Result::ok).find(|l| l.starts_with("[view] done:")).expect("no summary line");
    assert!(done.contains("messages passed on") && done.contains("dropped"), "{done}");
    bus.session().close().await.unwrap();
}
