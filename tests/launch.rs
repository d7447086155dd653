//! `ugrasp launch` as a user runs it: a whole graph up, Ctrl-C, restart policies, bad files.

mod common;

use std::io::Read;
use std::path::Path;
use std::time::Duration;

use common::*;
use nix::sys::signal::Signal;

const T: Duration = Duration::from_secs(30);

fn output_of(proc: &mut Proc) -> (String, String) {
    let (mut out, mut err) = (String::new(), String::new());
    proc.child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    proc.child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (out, err)
}

fn is_alive(pid: u32) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), None).is_ok()
}

#[tokio::test(flavor = "multi_thread")]
async fn ctrl_c_stops_every_node_in_reverse_order() {
    let (port, ns) = (free_port(), unique_namespace("launch"));
    let dir = tempfile::tempdir().unwrap();
    let file = TestGraph::new(&ns, port).params("world", "rate_hz = 5.0").write(dir.path());
    let mut cmd = ugrasp();
    cmd.arg("launch").arg(&file);
    let mut launcher = spawn(cmd, "launch");
    let bus = test_bus(port, &ns).await;
    let names = ["router", "world", "arm", "perception", "normals", "planner"];
    wait_for_nodes(&bus, &names, T).await;
    let mut pids = Vec::new();
    for name in names {
        pids.push(status(&bus, name).await.pid);
    }
    assert!(pids.iter().all(|&p| p != launcher.pid() && is_alive(p)));
    bus.session().close().await.unwrap();

    launcher.signal(Signal::SIGINT);
    let exit = launcher.wait_timeout(T).expect("launcher did not stop after Ctrl-C");
    let (out, err) = output_of(&mut launcher);
    assert!(exit.success(), "launcher exit {exit}\n{out}\n{err}");
    for pid in pids {
        assert!(!is_alive(pid), "node pid {pid} outlived the launcher");
    }
    // Stopped in reverse start order, each cleanly.
    let stopped: Vec<usize> = names
        .iter()
        .map(|n| out.find(&format!("[{n:<10}] exited 0")).unwrap_or_else(|| panic!("{n} did not exit 0:\n{out}")))
        .collect();
    assert!(stopped.windows(2).all(|w| w[0] > w[1]), "not stopped in reverse order:\n{out}");
    assert!(out.contains("[launch] summary:"), "{out}");
}

#[test]
fn a_failing_node_is_restarted_as_its_policy_says_then_the_launch_fails() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_launch(
        dir.path(),
        r#"
[[node]]
name = "arm"
kind = "arm-driver"
params = { rate_hz = -1.0 }
restart = { policy = "on-failure", max = 2, delay_s = 0.1 }
"#,
    );
    let mut cmd = ugrasp();
    cmd.arg("launch").arg(&file);
    let mut launcher = spawn(cmd, "launch");
    let exit = launcher.wait_timeout(T).expect("launch did not end");
    let (out, err) = output_of(&mut launcher);
    assert!(!exit.success(), "a failed node must fail the launch\n{out}");
    for needle in [
        "rate_hz must be a positive number of Hz, got -1",
        "restarting (1/2)",
        "restarting (2/2)",
        "gave up after 2 restarts",
        "FAILED",
    ] {
        assert!(out.contains(needle), "missing '{needle}':\n{out}");
    }
    assert_eq!(out.matches("] started (pid").count(), 3, "{out}");
    assert!(err.contains("1 node(s) failed: arm"), "{err}");
}

#[test]
fn a_wrong_launch_file_names_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_launch(
        dir.path(),
        "[[node]]\nname = \"arm\"\nkind = \"arm-driver\"\nrestart = { policy = \"on-failure\", max = \"three\" }\n",
    );
    let out = ugrasp().arg("launch").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains(&format!("{}:4:", file.display())), "{err}");
    assert!(err.contains("invalid type: string \"three\""), "{err}");
}

#[test]
fn the_shipped_launch_files_parse_and_split_by_host() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let sim = ugrasp_launch::LaunchFile::load(&root.join("launch/sim.toml")).unwrap();
    let kinds: Vec<&str> = sim.nodes.iter().map(|n| n.kind.name()).collect();
    assert_eq!(kinds, ["router", "sim-world", "arm-driver", "perception", "normal-est", "planner"]);
    // The same graph in ROS 2's key layout, node for node.
    let ros2 = ugrasp_launch::LaunchFile::load(&root.join("launch/sim-ros2.toml")).unwrap();
    assert_eq!(ros2.namespace.layout(), ugrasp_bus::KeyLayout::Ros2 { domain_id: 0 });
    assert_eq!(ros2.namespace.as_str(), sim.namespace.as_str());
    assert_eq!(
        ros2.nodes.iter().map(|n| (n.kind.name(), n.params.clone())).collect::<Vec<_>>(),
        sim.nodes.iter().map(|n| (n.kind.name(), n.params.clone())).collect::<Vec<_>>()
    );
    let two = ugrasp_launch::LaunchFile::load(&root.join("launch/two-hosts.toml")).unwrap();
    let compute = two.nodes_for_host(Some("compute")).unwrap();
    assert_eq!(compute.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(), ["perception"]);
    assert_eq!(two.nodes_for_host(Some("robot")).unwrap().len(), 5);
    let out = ugrasp()
        .args(["launch", "--dry-run", "--host", "compute"])
        .arg(root.join("launch/two-hosts.toml"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("ugrasp node perception --name perception") && !text.contains("node planner"), "{text}");
    // Secured: each node presents its own identity from the file's keystore.
    assert!(text.contains("--keystore") && text.contains("--identity perception"), "{text}");
}

#[test]
fn a_secured_launch_without_its_keystore_says_how_to_make_one_and_starts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_launch(dir.path(), "keystore = \"lab-keys\"\n[[node]]\nname = \"planner\"\nkind = \"planner\"\n");
    let out = ugrasp().arg("launch").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("node 'planner'") && err.contains("lab-keys: no such folder"), "{err}");
    assert!(err.contains("ugrasp security create-keystore"), "{err}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!text.contains("started (pid"), "a node was started: {text}");
}
