//! The README's main command, shortened: `ugrasp launch FILE --attempts N` runs the simulated
//! grasp loop over Zenoh (world, arm driver, perception, normals, planner) and reports each
//! attempt and the success rate.

mod common;

use std::io::Read;
use std::time::Duration;

use common::*;

#[test]
fn a_short_closed_loop_of_grasp_attempts_completes() {
    let (port, ns) = (free_port(), unique_namespace("loop"));
    let dir = tempfile::tempdir().unwrap();
    // The shipped graph with a small network, so a test build keeps up.
    let file = write_launch(
        dir.path(),
        &format!(
            r#"
namespace = "{ns}"
[zenoh]
connect = ["tcp/127.0.0.1:{port}"]

[[node]]
name = "router"
kind = "router"
zenoh = {{ listen = ["tcp/127.0.0.1:{port}"] }}

[[node]]
name = "world"
kind = "sim-world"
params = {{ rate_hz = 5.0, seed = 3 }}

[[node]]
name = "arm"
kind = "arm-driver"
params = {{ start = "observation" }}

[[node]]
name = "perception"
kind = "perception"
params = {{ weights = "random", input_size = 96, threshold = 0.0 }}

[[node]]
name = "normals"
kind = "normal-est"

[[node]]
name = "planner"
kind = "planner"
params = {{ speed_scale = 1.0 }}
"#
        ),
    );
    let mut cmd = ugrasp();
    cmd.arg("launch").arg(&file).args(["--attempts", "2", "--attempt-timeout", "60"]);
    let mut launcher = spawn(cmd, "launch");
    // Read as it comes, so a full pipe never stalls the launcher.
    let mut stdout = launcher.child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        stdout.read_to_string(&mut out).unwrap();
        out
    });
    let exit = launcher.wait_timeout(Duration::from_secs(240)).expect("the loop did not finish");
    let out = reader.join().unwrap();
    let tail: String =
        out.lines().filter(|l| l.starts_with("[attempts]") || l.contains("[world")).collect::<Vec<_>>().join("\n");
    assert!(exit.success(), "exit {exit}\n{tail}");
    for attempt in 1..=2 {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("[attempts] attempt {attempt}/2: ")))
            .unwrap_or_else(|| panic!("no line for attempt {attempt}:\n{tail}"));
        // Every stage of the cycle was timed, or the line says why the attempt stopped short.
        assert!(line.contains("total "), "{line}");
        assert!(line.contains("HELD") || line.contains("FAILED"), "{line}");
    }
    let rate = out.lines().find(|l| l.contains("success rate: ")).unwrap_or_else(|| panic!("no success rate:\n{tail}"));
    assert!(rate.contains("/2 ("), "{rate}");
    // The world judged real attempts and reset its scene after each.
    assert!(out.contains("INFO attempt 1: "), "{tail}");
    assert!(out.contains("scene 4: "), "no reset after the first attempt:\n{tail}");
    assert!(out.contains("[launch] summary:"), "{tail}");
}
