//! `ugrasp fuzz` against the whole graph as processes: every node survives malformed and
//! hostile payloads on every key and service, counts what it refused, and answers right after.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_interfaces::NORMAL_SERVICE;
use ugrasp_msgs::{NormalQuery, Pixel, Time};

const T: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread")]
async fn every_node_survives_the_fuzzer_counts_the_rejects_and_answers_after() {
    let (port, ns) = (free_port(), unique_namespace("fuzz"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=5", "threads=1"]);
    let _arm = spawn_node("arm-driver", "arm", port, &ns, &["rate_hz=50"]);
    let _perception = spawn_node(
        "perception",
        "perception",
        port,
        &ns,
        &["weights=\"random\"", "input_size=32", "variant=\"depth-only\""],
    );
    let _normals = spawn_node("normal-est", "normals", port, &ns, &[]);
    let _planner = spawn_node("planner", "planner", port, &ns, &[]);
    let bus = test_bus(port, &ns).await;
    let nodes = ["world", "arm", "perception", "normals", "planner"];
    wait_for_nodes(&bus, &nodes, T).await;

    let mut cmd = ugrasp();
    cmd.args(["fuzz", "--count", "24", "--seconds", "120", "--json", "--namespace", ns.as_str()]);
    cmd.args(["--connect", &format!("tcp/127.0.0.1:{port}")]);
    let out = cmd.output().expect("run ugrasp fuzz");
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "fuzz failed: {stderr}\n{stdout}");
    let report: serde_json::Value = serde_json::from_str(&stdout).expect("the report is JSON");
    assert_eq!(report["crashes"], 0, "{stdout}");
    let keys = report["keys"].as_array().unwrap();
    let key = |path: &str| keys.iter().find(|k| k["key"] == path).unwrap_or_else(|| panic!("{path} not fuzzed"));
    for path in ["camera/color/image_raw", "joint_states", "planner/trajectory", "normal_est/query", "arm/reset"] {
        assert!(key(path)["tried"].as_u64().unwrap() >= 10, "{path}: {}", key(path));
    }
    assert!(key("planner/trajectory")["kinds"]["trajectory-unknown-joints"] == 1);
    assert!(key("camera/color/image_raw")["kinds"]["image-shorter-than-height×step"] == 1);
    // Every malformed request got an answer (an error naming the reason), none a silence.
    let normal = key("normal_est/query");
    assert_eq!(normal["answered"], normal["tried"], "{normal}");
    for node in report["nodes"].as_array().unwrap() {
        let name = node["name"].as_str().unwrap();
        assert!(node["alive"] == true && node["answers"] == true, "{node}");
        if name != "router" {
            let errors = |i: usize| node["decode_errors"][i].as_u64().unwrap();
            assert!(errors(1) > errors(0), "{name} counted no decode errors: {node}");
        }
    }
    // Good traffic right after: the arm refuses the fuzzer's hostile trajectories with a count,
    // and the normal service answers a well-formed query.
    let arm = status(&bus, "arm").await;
    assert!(arm.rejected >= 3, "the arm refused only {} trajectories: {}", arm.rejected, arm.last_error);
    let query = NormalQuery { stamp: Time::default(), pixels: vec![Pixel { u: 320.0, v: 240.0 }] };
    let answer = bus.query(NORMAL_SERVICE, &query, T).await;
    assert!(
        answer.as_ref().is_ok_and(|a| a.normals.len() == 1)
            || answer.as_ref().is_err_and(|e| e.to_string().contains("frame")),
        "{answer:?}"
    );
    for n in nodes {
        assert_eq!(status(&bus, n).await.node, n);
    }
    bus.session().close().await.unwrap();
}
