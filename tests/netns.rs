//! A graph split across two network namespaces, joined by a router: the multi-machine layout
//! of launch/two-hosts.toml, on one machine. Needs root (CI runs as root) for `ip netns`.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;

/// Two namespaces joined by a veth pair, removed on drop.
struct Hosts {
    a: String,
    b: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("run ip");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

impl Hosts {
    fn new() -> Self {
        let id = std::process::id() % 100_000;
        let (a, b) = (format!("ugr-a-{id}"), format!("ugr-b-{id}"));
        let (va, vb) = (format!("ua{id}"), format!("ub{id}"));
        ip(&["netns", "add", &a]);
        let hosts = Hosts { a: a.clone(), b: b.clone() };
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
    if !nix::unistd::geteuid().is_root() {
        // CI runs as root: there a skip would hide the test, so it fails instead.
        assert!(std::env::var_os("CI").is_none(), "CI must run this test as root (ip netns)");
        eprintln!("SKIPPED: needs root for ip netns (CI runs as root)");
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
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let out = hosts
            .run_in(&hosts.b, &["nodes", "--json", "--namespace", ns.as_str(), "--connect", router_ep])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let statuses: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
        let planner_rx = statuses
            .iter()
            .find(|s| s["node"] == "planner")
            .and_then(|s| s["counters"].as_array()?.iter().find(|c| c["name"] == "joint_states")?["value"].as_u64())
            .unwrap_or(0);
        let arm_up = statuses.iter().any(|s| s["node"] == "arm" && s["kind"] == "arm-driver");
        if arm_up && planner_rx >= 10 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "graph never formed across namespaces:\n{text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(300));
    }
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
