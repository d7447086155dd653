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

#[test]
fn the_view_benchmark_measures_the_graph_alone_with_a_reading_viewer_and_with_a_stalled_one() {
    let args = ["bench", "view", "--minutes", "0.6", "--rounds", "1", "--sample-s", "4", "--json"];
    let out = ugrasp().args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON report");
    let phases = report["phases"].as_array().unwrap();
    let names: Vec<&str> = phases.iter().map(|p| p["phase"].as_str().unwrap()).collect();
    assert_eq!(names, ["alone", "viewer", "stalled viewer"]);
    let figure = |i: usize, key: &str| phases[i][key].as_f64().unwrap_or_else(|| panic!("{key}: {}", phases[i]));
    // The benchmark's own Foxglove client subscribed to every channel and read images' worth of
    // bytes, then stopped reading; the viewer's process used CPU only while it existed.
    assert!(report["channels"].as_u64().unwrap() >= 10, "{report}");
    assert!(figure(1, "client_msgs_per_s") > 5.0 && figure(1, "client_mb_per_s") > 1.0, "{}", phases[1]);
    assert!(figure(2, "client_msgs_per_s") < 0.2 * figure(1, "client_msgs_per_s"), "{}", phases[2]);
    assert_eq!(figure(0, "view_cores"), 0.0);
    assert!(figure(1, "view_cores") > 0.0, "{}", phases[1]);
    for phase in phases {
        let (hz, cores) = (phase["camera_hz"].as_f64().unwrap(), phase["graph_cores"].as_f64().unwrap());
        assert!(hz > 0.5 && cores > 0.1, "{phase}");
    }
    let share = report["view_share"].as_f64().unwrap();
    assert!(share > 0.0 && share < 1.0, "{report}");
    assert!(report["forwarded"].as_u64().unwrap() > 0, "the viewer's own count at its stop: {report}");
}
