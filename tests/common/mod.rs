//! Helpers of the cross-node tests: node processes on loopback, each test on its own router
//! port and namespace, and a test session that waits on liveliness rather than on sleeps.

#![allow(dead_code)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ugrasp_bus::{Bus, Namespace};

/// The shipped graph's six nodes (router, world, arm, perception, normals, planner) as a launch
/// file on a test's own router port and namespace: the one way the tests write a graph.
#[derive(Debug, Clone)]
pub struct TestGraph {
    namespace: String,
    layout: ugrasp_bus::KeyLayout,
    port: u16,
    sim_time: bool,
    /// Per node, in start order: its name, kind and extra lines (`params = …`, `restart = …`).
    nodes: Vec<(&'static str, &'static str, Vec<String>)>,
}

impl TestGraph {
    /// The graph under `namespace` (in its key layout), its router listening on `port`, every
    /// node's parameters the defaults.
    pub fn new(namespace: &Namespace, port: u16) -> Self {
        let nodes = [
            ("router", "router"),
            ("world", "sim-world"),
            ("arm", "arm-driver"),
            ("perception", "perception"),
            ("normals", "normal-est"),
            ("planner", "planner"),
        ];
        Self {
            namespace: namespace.as_str().to_owned(),
            layout: namespace.layout(),
            port,
            sim_time: false,
            nodes: nodes.into_iter().map(|(n, k)| (n, k, Vec::new())).collect(),
        }
    }

    /// On simulated time.
    pub fn sim_time(mut self) -> Self {
        self.sim_time = true;
        self
    }

    /// Node `name`'s parameters, as the inside of an inline TOML table (`rate_hz = 5.0`).
    pub fn params(self, name: &str, params: &str) -> Self {
        self.line(name, &format!("params = {{ {params} }}"))
    }

    /// A line of node `name`'s table (`restart = { … }`).
    pub fn line(mut self, name: &str, line: &str) -> Self {
        let node = self.nodes.iter_mut().find(|(n, _, _)| *n == name).unwrap_or_else(|| panic!("no node {name}"));
        node.2.push(line.to_owned());
        self
    }

    /// The launch file's text.
    pub fn text(&self) -> String {
        let (ns, port) = (&self.namespace, self.port);
        let mut text = format!("namespace = \"{ns}\"\n");
        if let Some(domain) = self.layout.domain_id() {
            text.push_str(&format!("key_layout = \"ros2\"\ndomain_id = {domain}\n"));
        }
        if self.sim_time {
            text.push_str("sim_time = true\n");
        }
        text.push_str(&format!("[zenoh]\nconnect = [\"tcp/127.0.0.1:{port}\"]\n"));
        for (name, kind, lines) in &self.nodes {
            text.push_str(&format!("\n[[node]]\nname = \"{name}\"\nkind = \"{kind}\"\n"));
            if *kind == "router" {
                text.push_str(&format!("zenoh = {{ listen = [\"tcp/127.0.0.1:{port}\"] }}\n"));
            }
            for line in lines {
                text.push_str(line);
                text.push('\n');
            }
        }
        text
    }

    /// Writes it as `graph.toml` into `dir` and returns its path.
    pub fn write(&self, dir: &std::path::Path) -> std::path::PathBuf {
        write_launch(dir, &self.text())
    }
}

/// Writes a launch file `graph.toml` into `dir` and returns its path.
pub fn write_launch(dir: &std::path::Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The `ugrasp` binary under test.
pub fn ugrasp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ugrasp"))
}

/// A TCP port free on loopback now.
pub fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    listener.local_addr().expect("local address").port()
}

/// A namespace no other test uses.
pub fn unique_namespace(test: &str) -> Namespace {
    Namespace::new(&format!("test/{test}/{}", std::process::id())).expect("valid namespace")
}

/// A child process that is killed when the test ends, whatever happens.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// For messages.
    pub label: String,
}

impl Proc {
    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal.
    pub fn signal(&self, sig: nix::sys::signal::Signal) {
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid() as i32), sig).expect("signal the process");
    }

    /// Waits for the process to end, up to `timeout`; its exit status.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts a process with piped output that the test can read after it ends.
pub fn spawn(mut cmd: Command, label: &str) -> Proc {
    cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let child = cmd.spawn().unwrap_or_else(|e| panic!("spawning {label}: {e}"));
    Proc { child, label: label.to_owned() }
}

/// The flags of `ns`'s key layout (`--key-layout`, and the domain in ROS 2's).
pub fn layout_args(ns: &Namespace) -> Vec<String> {
    let mut args = vec!["--key-layout".to_owned(), ns.layout().name().to_owned()];
    if let Some(domain) = ns.layout().domain_id() {
        args.extend(["--domain-id".to_owned(), domain.to_string()]);
    }
    args
}

/// Starts a router listening on loopback at `port`.
pub fn spawn_router(port: u16, ns: &Namespace) -> Proc {
    let mut cmd = ugrasp();
    cmd.args(["router", "--name", "router", "--namespace", ns.as_str(), "--listen", &format!("tcp/127.0.0.1:{port}")]);
    cmd.args(layout_args(ns));
    spawn(cmd, "router")
}

/// Starts a node of `kind` named `name`, a client of the router at `port`.
pub fn spawn_node(kind: &str, name: &str, port: u16, ns: &Namespace, params: &[&str]) -> Proc {
    spawn_node_with(kind, name, port, ns, params, &[])
}

/// [`spawn_node`] with more flags (`--remap FROM:=TO`, say).
pub fn spawn_node_with(kind: &str, name: &str, port: u16, ns: &Namespace, params: &[&str], flags: &[&str]) -> Proc {
    let mut cmd = ugrasp();
    cmd.args(["node", kind, "--name", name, "--namespace", ns.as_str(), "--connect", &format!("tcp/127.0.0.1:{port}")]);
    cmd.args(layout_args(ns));
    cmd.args(flags);
    for p in params {
        cmd.args(["--param", p]);
    }
    spawn(cmd, name)
}

/// A client session of the router at `port`: explicit endpoint, multicast off.
pub async fn test_bus(port: u16, ns: &Namespace) -> Bus {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"client\"").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]")).unwrap();
    config.insert_json5("connect/timeout_ms", "10000").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    // The router is a process of its own, started just before: on a busy machine it may not
    // listen within one connect timeout, so the session is tried again until a deadline.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let error = match tokio::time::timeout(Duration::from_secs(20), zenoh::open(config.clone())).await {
            Ok(Ok(session)) => return Bus::new(session, ns.clone()),
            Ok(Err(e)) => e.to_string(),
            Err(_) => "opening the test session timed out".to_owned(),
        };
        assert!(std::time::Instant::now() < deadline, "open the test session on port {port}: {error}");
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

/// Waits until every named node's liveliness token is up.
pub async fn wait_for_nodes(bus: &Bus, names: &[&str], timeout: Duration) {
    let deadline = Instant::now() + timeout;
    loop {
        let up = ugrasp_bus::live_nodes(bus.session(), bus.namespace(), Duration::from_millis(500)).await.unwrap();
        if names.iter().all(|n| up.iter().any(|u| u == n)) {
            return;
        }
        assert!(Instant::now() < deadline, "nodes {names:?} not all up within {timeout:?}; up: {up:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Waits until something subscribes to `path` under the bus's namespace.
pub async fn wait_for_subscriber(bus: &Bus, path: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while !bus.has_subscribers_on(path).await.unwrap() {
        assert!(Instant::now() < deadline, "nothing subscribed to '{path}' within {timeout:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The status of a node, by query.
pub async fn status(bus: &Bus, node: &str) -> ugrasp_msgs::NodeStatus {
    bus.query_at::<ugrasp_msgs::Empty, ugrasp_msgs::NodeStatus>(
        bus.namespace().status_key(node),
        &Default::default(),
        Duration::from_secs(5),
    )
    .await
    .unwrap_or_else(|e| panic!("status of {node}: {e}"))
}

/// Polls a node's status until `pred` holds.
pub async fn wait_status(
    bus: &Bus,
    node: &str,
    timeout: Duration,
    pred: impl Fn(&ugrasp_msgs::NodeStatus) -> bool,
) -> ugrasp_msgs::NodeStatus {
    let deadline = Instant::now() + timeout;
    loop {
        let s = status(bus, node).await;
        if pred(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "status of {node} never matched within {timeout:?}: {s:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A counter of a status, 0 when absent.
pub fn counter(s: &ugrasp_msgs::NodeStatus, name: &str) -> u64 {
    s.counters.iter().find(|c| c.name == name).map_or(0, |c| c.value)
}

/// A perception node with a small random network and no threshold, so every frame yields
/// `top_k = 3` candidates.
pub fn spawn_random_perception(port: u16, ns: &Namespace) -> Proc {
    let params = ["weights=random", "input_size=64", "post.threshold=-1e9", "post.top_k=3", "post.min_distance=4"];
    spawn_node("perception", "perception", port, ns, &params)
}

/// A small camera (160×120, f = 150 px).
pub fn small_camera() -> ugrasp_robot::Camera {
    ugrasp_robot::Camera {
        width: 160,
        height: 120,
        fx: 150.0,
        fy: 150.0,
        cx: 80.0,
        cy: 60.0,
        min_depth_m: 0.2,
        max_depth_m: 1.5,
    }
}

/// An empty table 0.6 m below [`small_camera`], with perfect depth, stamped `stamp`.
pub fn table_frame(stamp: ugrasp_msgs::Time) -> ugrasp_sim::Frame {
    let scene = ugrasp_sim::Scene::empty(0.0, 0);
    let pose = ugrasp_sim::looking_down(0.0, -0.5, 0.6);
    let header = ugrasp_msgs::Header::new(stamp, "cam");
    ugrasp_sim::camera_frame(&scene, &small_camera(), &pose, &ugrasp_sim::Look::fixed("ideal").unwrap(), 0, header, 1)
}
