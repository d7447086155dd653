//! A graph split across two network namespaces, joined by a router: the multi-machine layout
//! of launch/two-hosts.toml, on one machine; then the faults of such a graph: the router
//! killed and restarted, the link between the hosts cut while the arm moves. Needs root (CI
//! runs as root) for `ip netns`.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;

/// Two namespaces joined by a veth pair, removed on drop.
struct Hosts {
    a: String,
    b: String,
    /// Host A's end of the link.
    link_a: String,
}

/// Tells apart the namespaces of the tests that run at once in this process.
static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("run ip");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

impl Hosts {
    fn new() -> Self {
        let id = format!("{}{}", std::process::id() % 100_000, NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
        let (a, b) = (format!("ugr-a-{id}"), format!("ugr-b-{id}"));
        let (va, vb) = (format!("ua{id}"), format!("ub{id}"));
        ip(&["netns", "add", &a]);
        let hosts = Hosts { a: a.clone(), b: b.clone(), link_a: va.clone() };
        ip(&["netns", "add", &b]);
        ip(&["link", "add", &va, "netns", &a, "type", "veth", "peer", "name", &vb, "netns", &b]);
        ip(&["-n", &a, "addr", "add", "10.231.0.1/24", "dev", &va]);
        ip(&["-n", &b, "addr", "add", "10.231.0.2/24", "dev", &vb]);
        for (ns, dev) in [(&a, &va), (&b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        hosts
    }

    fn run_in(&self, ns: &str, args: &[&str]) -> Command {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", ns, env!("CARGO_BIN_EXE_ugrasp")]).args(args);
        cmd
    }

    /// The statuses of the graph's nodes as host `ns` sees them (`ugrasp nodes --json`).
    fn statuses(&self, ns: &str, graph: &str, router: &str) -> Vec<serde_json::Value> {
        let args = ["nodes", "--json", "--timeout-s", "0.5", "--namespace", graph, "--connect", router];
        let out = self.run_in(ns, &args).output().unwrap();
        String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
    }

    /// Polls `pred` on host `ns`'s view of the statuses every 100 ms until it holds; the time it took.
    fn wait_for(
        &self,
        ns: &str,
        graph: &str,
        router: &str,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&[serde_json::Value]) -> bool,
    ) -> Duration {
        let start = Instant::now();
        loop {
            let statuses = self.statuses(ns, graph, router);
            if pred(&statuses) {
                return start.elapsed();
            }
            assert!(start.elapsed() < timeout, "{what}: not within {timeout:?}; statuses: {statuses:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// A counter of a node in `statuses` (0 when absent).
fn counter_of(statuses: &[serde_json::Value], node: &str, name: &str) -> u64 {
    statuses
        .iter()
        .find(|s| s["node"] == node)
        .and_then(|s| s["counters"].as_array()?.iter().find(|c| c["name"] == name)?["value"].as_u64())
        .unwrap_or(0)
}

fn skip_unless_root() -> bool {
    if nix::unistd::geteuid().is_root() {
        return false;
    }
    // CI runs as root: there a skip would hide the test, so it fails instead.
    assert!(std::env::var_os("CI").is_none(), "CI must run this test as root (ip netns)");
    eprintln!("SKIPPED: needs root for ip netns (CI runs as root)");
    true
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and so the pair.
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

#[test]
fn a_graph_across_two_network_namespaces_talks_through_a_router() {
    if skip_unless_root() {
        return;
    }
    let hosts = Hosts::new();
    let ns = unique_namespace("netns");
    let router_ep = "tcp/10.231.0.1:7447";
    // Host A: the router and the arm driver; host B: the planner, which can reach A only over the veth.
    let _router = spawn(
        hosts.run_in(&hosts.a, &["router", "--name", "router", "--namespace", ns.as_str(), "--listen", router_ep]),
        "router",
    );
    let _arm = spawn(
        hosts.run_in(
            &hosts.a,
            &["node", "arm-driver", "--name", "arm", "--namespace", ns.as_str(), "--connect", router_ep],
        ),
        "arm",
    );
    let _planner = spawn(
        hosts.run_in(
            &hosts.b,
            &["node", "planner", "--name", "planner", "--namespace", ns.as_str(), "--connect", router_ep],
        ),
        "planner",
    );

    // From host B, the tools see both hosts' nodes, and the planner decodes the arm's joint states.
    hosts.wait_for(
        &hosts.b,
        ns.as_str(),
        router_ep,
        "the graph forming across namespaces",
        Duration::from_secs(30),
        |s| {
            s.iter().any(|s| s["node"] == "arm" && s["kind"] == "arm-driver")
                && counter_of(s, "planner", "joint_states") >= 10
        },
    );
    let out = hosts
        .run_in(&hosts.b, &["echo", "joint_states", "-n", "1", "--namespace", ns.as_str(), "--connect", router_ep])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("position: [4.71, 2.84, 0.0, 0.75, 4.62, 4.48, 4.88, 0.13]"), "{text}");

    // The namespaces really are apart: host B has no route to host A's loopback.
    let out = hosts
        .run_in(&hosts.b, &["nodes", "--namespace", ns.as_str(), "--connect", "tcp/127.0.0.1:7447"])
        .output()
        .unwrap();
    assert!(!out.status.success(), "host B reached a router on its own loopback");
}

#[test]
fn the_graph_recovers_from_a_router_restart_and_the_arm_halts_in_a_partition() {
    if skip_unless_root() {
        return;
    }
    let hosts = Hosts::new();
    let ns = unique_namespace("netns-faults");
    let graph = ns.as_str();
    let router_ep = "tcp/10.231.0.1:7447";
    let router_args = ["router", "--name", "router", "--namespace", graph, "--listen", router_ep];
    let mut router = spawn(hosts.run_in(&hosts.a, &router_args), "router");
    // The arm needs the planner while it moves; the watchdog is wide for a loaded CI machine.
    let arm_args = ["node", "arm-driver", "--name", "arm", "--namespace", graph, "--connect", router_ep];
    let params = ["--param", "halt_without=[\"planner\"]", "--param", "watchdog_periods=500"];
    let _arm = spawn(hosts.run_in(&hosts.a, &[&arm_args[..], &params[..]].concat()), "arm");
    let planner_args = ["node", "planner", "--name", "planner", "--namespace", graph, "--connect", router_ep];
    let _planner = spawn(hosts.run_in(&hosts.b, &planner_args), "planner");
    let rx = |s: &[serde_json::Value]| counter_of(s, "planner", "joint_states");
    let (a, b) = (hosts.a.as_str(), hosts.b.as_str());
    hosts.wait_for(b, graph, router_ep, "the graph forming", Duration::from_secs(30), |s| rx(s) >= 10);

    // The router killed and started again: the sessions reconnect and joint states flow again.
    // The planner's count just before the kill (100 Hz: a few more at most before it dies).
    let seen = rx(&hosts.statuses(b, graph, router_ep));
    router.signal(nix::sys::signal::Signal::SIGKILL);
    router.wait_timeout(Duration::from_secs(5)).expect("the router did not die");
    std::thread::sleep(Duration::from_millis(500));
    router = spawn(hosts.run_in(&hosts.a, &router_args), "router (restarted)");
    let restarted = Instant::now();
    hosts.wait_for(b, graph, router_ep, "data after the router restart", Duration::from_secs(30), |s| {
        rx(s) >= seen + 20
    });
    eprintln!("FIGURE router restart: joint states flowing again {:.2} s after the new router started", {
        restarted.elapsed().as_secs_f64()
    });

    // A slow move of joint 1 over about 9 s, from the arm's start (home).
    let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default()).unwrap();
    let mut goal = ugrasp_robot::HOME.to_vec();
    goal[0] += 1.5;
    let limits = ugrasp_robot::MotionLimits::for_arm(&arm, 1.0, 0.2, 0.01);
    let points = ugrasp_robot::time_path(&[ugrasp_robot::HOME.to_vec(), goal.clone()], &limits, 0.0);
    let header = ugrasp_msgs::Header::new(ugrasp_msgs::Time::default(), "j2s7s300_link_base");
    let trajectory = ugrasp_robot::to_joint_trajectory(header, arm.joint_names(), &points);
    let duration = points.last().unwrap().t;
    assert!(duration > 6.0, "the move is too short to cut: {duration} s");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("move.json");
    std::fs::write(&file, serde_json::to_string(&trajectory).unwrap()).unwrap();
    let at_file = format!("@{}", file.display());
    let out = hosts
        .run_in(a, &["pub", "planner/trajectory", &at_file, "--namespace", graph, "--connect", router_ep])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let accepted = |s: &[serde_json::Value]| counter_of(s, "arm", "trajectories_accepted") >= 1;
    hosts.wait_for(a, graph, router_ep, "the move accepted", Duration::from_secs(10), accepted);
    std::thread::sleep(Duration::from_millis(500));

    // Cut the link: host A no longer hears the planner, and the arm halts mid-way. The arm's
    // statuses are read on host A as they come; the halt's stamp against the cut's time (one
    // machine, one clock) is the figure.
    let echo_args = ["echo", "arm/execution_status", "--json", "--namespace", graph, "--connect", router_ep];
    let echo = spawn(hosts.run_in(a, &echo_args), "echo");
    std::thread::sleep(Duration::from_millis(500));
    let seen = rx(&hosts.statuses(b, graph, router_ep));
    let link = hosts.link_a.clone();
    let cut_at = ugrasp_msgs::Time::now();
    ip(&["-n", a, "link", "set", &link, "down"]);
    hosts.wait_for(a, graph, router_ep, "the arm halting", Duration::from_secs(10), |s| {
        s.iter().any(|n| n["node"] == "arm" && n["last_error"].as_str().is_some_and(|e| e.contains("lost contact")))
    });
    let position = |host: &str| -> f64 {
        let out = hosts
            .run_in(host, &["echo", "joint_states", "-n", "1", "--json", "--namespace", graph, "--connect", router_ep])
            .output()
            .unwrap();
        let line: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a joint state");
        line["message"]["position"][0].as_f64().unwrap()
    };
    let q1 = position(a);
    std::thread::sleep(Duration::from_millis(500));
    let q2 = position(a);
    assert!((q1 - q2).abs() < 1e-9, "the arm moved after the halt: {q1} → {q2}");
    assert!(q1 < goal[0] - 0.1, "the move ended before the halt ({q1} of {})", goal[0]);
    let mut echo = echo;
    echo.signal(nix::sys::signal::Signal::SIGINT);
    echo.wait_timeout(Duration::from_secs(5));
    let mut text = String::new();
    std::io::Read::read_to_string(echo.child.stdout.as_mut().unwrap(), &mut text).unwrap();
    let halt: serde_json::Value = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|l| l["message"].clone())
        .find(|m| m["message"].as_str().is_some_and(|t| t.starts_with("lost contact with 'planner'")))
        .unwrap_or_else(|| panic!("no halt among the arm's statuses:\n{text}"));
    assert_eq!(halt["state"], u64::from(ugrasp_msgs::ExecutionStatus::ABORTED));
    let stamp =
        halt["header"]["stamp"]["sec"].as_f64().unwrap() + halt["header"]["stamp"]["nanosec"].as_f64().unwrap() * 1e-9;
    let halted_after = stamp - (f64::from(cut_at.sec) + f64::from(cut_at.nanosec) * 1e-9);
    assert!(
        (0.0..4.0).contains(&halted_after),
        "halted {halted_after:.2} s after the cut (timeout 2.5 s + one status period)"
    );
    eprintln!("FIGURE partition: arm halted {halted_after:.2} s after the link went down: {}", halt["message"]);

    // The link back: the planner hears the arm again.
    ip(&["-n", a, "link", "set", &link, "up"]);
    let up = Instant::now();
    hosts.wait_for(b, graph, router_ep, "the graph after the partition", Duration::from_secs(40), |s| {
        rx(s) >= seen + 20
    });
    eprintln!("FIGURE partition: joint states reach the planner again {:.2} s after the link came back", {
        up.elapsed().as_secs_f64()
    });
    drop(router);
}
