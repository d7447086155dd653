//! The fuzzer over a running graph: payloads on every topic and to every service, then the
//! nodes' health and counts.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::Serialize;
use ugrasp_bus::{live_nodes, Bus, Delivery, Error as BusError, Service, Shutdown, Topic};
use ugrasp_interfaces as names;
use ugrasp_msgs::{Empty, Message, NodeStatus};

use crate::payloads::{payloads, Payload};

/// How much to send.
#[derive(Debug, Clone)]
pub struct FuzzOptions {
    /// Mutated payloads per key (the hostile messages come on top).
    pub per_key: usize,
    /// Seed of the payloads.
    pub seed: u64,
    /// Stop sending after this long (the checks still run).
    pub time_limit: Duration,
    /// Pause between payloads, so a node's one-slot buffers see each of them.
    pub pause: Duration,
    /// How long a service may take to answer one payload.
    pub answer_timeout: Duration,
}

impl Default for FuzzOptions {
    fn default() -> Self {
        Self {
            per_key: 100,
            seed: 1,
            time_limit: Duration::from_secs(120),
            pause: Duration::from_millis(2),
            answer_timeout: Duration::from_millis(500),
        }
    }
}

/// What was sent to one key.
#[derive(Debug, Clone, Serialize)]
pub struct KeyReport {
    /// Path under the namespace.
    pub key: String,
    /// The type its subscribers expect.
    pub type_name: String,
    /// Payloads sent.
    pub tried: usize,
    /// Payloads by kind.
    pub kinds: BTreeMap<String, usize>,
    /// Services: payloads answered (with a reply or an error reply).
    pub answered: Option<usize>,
}

/// One node before and after.
#[derive(Debug, Clone, Serialize)]
pub struct NodeReport {
    /// Node name.
    pub name: String,
    /// Its liveliness token was still up at the end.
    pub alive: bool,
    /// It answered its status query at the end.
    pub answers: bool,
    /// Payloads it could not decode, before and after.
    pub decode_errors: [u64; 2],
    /// Inputs it refused after decoding, before and after.
    pub rejected: [u64; 2],
    /// Its last error at the end.
    pub last_error: String,
}

/// What the fuzzer found.
#[derive(Debug, Clone, Serialize)]
pub struct FuzzReport {
    /// Per key.
    pub keys: Vec<KeyReport>,
    /// Per node that was up at the start.
    pub nodes: Vec<NodeReport>,
    /// Nodes lost (liveliness gone or no answer): the figure whose goal is 0.
    pub crashes: usize,
    /// Keys left alone, with why.
    pub skipped: Vec<String>,
    /// Seconds spent sending.
    pub seconds: f64,
    /// True when the time limit cut the sending short.
    pub cut_short: bool,
}

impl FuzzReport {
    /// The report for people.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = Vec::new();
        for k in &self.keys {
            let kinds: Vec<String> = k.kinds.iter().map(|(kind, n)| format!("{kind} {n}")).collect();
            let answered = k.answered.map_or(String::new(), |a| format!(", {a} answered"));
            lines.push(format!("{:<30} {:>5} payloads{answered} ({})", k.key, k.tried, kinds.join(", ")));
        }
        for s in &self.skipped {
            lines.push(format!("skipped {s}"));
        }
        for n in &self.nodes {
            lines.push(format!(
                "node {:<12} {}  decode errors {} → {}, rejected {} → {}",
                n.name,
                if n.alive && n.answers { "up, answering" } else { "LOST" },
                n.decode_errors[0],
                n.decode_errors[1],
                n.rejected[0],
                n.rejected[1]
            ));
        }
        let total: usize = self.keys.iter().map(|k| k.tried).sum();
        lines.push(format!(
            "{total} payloads on {} keys in {:.1} s{}: {} crashes",
            self.keys.len(),
            self.seconds,
            if self.cut_short { " (time limit reached)" } else { "" },
            self.crashes
        ));
        lines
    }
}

/// Sends `payloads` of `M` on a topic.
async fn on_topic<M: Message + Default + 'static>(
    bus: &Bus,
    topic: Topic<M>,
    options: &FuzzOptions,
    deadline: Instant,
    stop: &Shutdown,
) -> anyhow::Result<KeyReport> {
    let publisher = bus.raw_publisher(bus.namespace().topic_key(&topic), M::DEFINITION.name, Delivery::Block).await?;
    let mut report = report_of::<M>(topic.path);
    for p in payloads::<M>(options.per_key, options.seed ^ hash(topic.path)) {
        if Instant::now() >= deadline || stop.is_fired() {
            break;
        }
        publisher.put_bytes(p.bytes.clone()).await?;
        count(&mut report, &p);
        tokio::time::sleep(options.pause).await;
    }
    Ok(report)
}

/// Sends `payloads` of `Req` to a service (with `malformed_only`, those that do not decode);
/// counts the answers.
async fn to_service<Req: Message + Default + 'static, Resp: Message>(
    bus: &Bus,
    service: Service<Req, Resp>,
    malformed_only: bool,
    options: &FuzzOptions,
    deadline: Instant,
    stop: &Shutdown,
) -> anyhow::Result<KeyReport> {
    let client = bus.raw_client(bus.namespace().service_key(service.path, service.definition)).await?;
    let mut report = report_of::<Req>(service.path);
    let mut answered = 0;
    let all = payloads::<Req>(options.per_key, options.seed ^ hash(service.path));
    for p in all.into_iter().filter(|p| !malformed_only || ugrasp_msgs::decode::<Req>(&p.bytes).is_err()) {
        if Instant::now() >= deadline || stop.is_fired() {
            break;
        }
        // An answer is a reply or a refusal; silence is what a crash or a hang looks like.
        match client.call_bytes(p.bytes.clone(), Req::DEFINITION.name, options.answer_timeout).await {
            Ok(_) | Err(BusError::Refused { .. }) => answered += 1,
            Err(BusError::NoReply { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        count(&mut report, &p);
    }
    report.answered = Some(answered);
    Ok(report)
}

fn report_of<M: Message>(path: &str) -> KeyReport {
    KeyReport {
        key: path.to_owned(),
        type_name: M::DEFINITION.name.to_owned(),
        tried: 0,
        kinds: BTreeMap::new(),
        answered: None,
    }
}

fn count(report: &mut KeyReport, p: &Payload) {
    report.tried += 1;
    *report.kinds.entry(p.kind.to_owned()).or_default() += 1;
}

/// A stable hash of a key, so each key gets its own payloads from one seed.
fn hash(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// Each node's status, by name (`None`: no answer).
async fn statuses(bus: &Bus, nodes: &[String]) -> Vec<Option<NodeStatus>> {
    let mut out = Vec::new();
    for n in nodes {
        let key = bus.namespace().status_key(n);
        out.push(bus.query_at::<Empty, NodeStatus>(key, &Empty::default(), Duration::from_secs(2)).await.ok());
    }
    out
}

/// Fuzzes the graph on `bus`'s namespace: every topic of `ugrasp-interfaces` (but the clock,
/// whose one publisher is trusted) and every service, then checks each node that was up.
pub async fn fuzz_graph(bus: &Bus, options: &FuzzOptions, stop: &Shutdown) -> anyhow::Result<FuzzReport> {
    let nodes = live_nodes(bus.session(), bus.namespace(), Duration::from_secs(1)).await?;
    anyhow::ensure!(!nodes.is_empty(), "no node is up in '{}': nothing to fuzz", bus.namespace());
    let before = statuses(bus, &nodes).await;
    let started = Instant::now();
    let deadline = started + options.time_limit;
    let mut keys = Vec::new();
    macro_rules! topics {
        ($($t:expr),* $(,)?) => {$(
            keys.push(on_topic(bus, $t, options, deadline, stop).await?);
        )*};
    }
    topics!(
        names::COLOR_IMAGE,
        names::DEPTH_IMAGE,
        names::CAMERA_INFO,
        names::JOINT_STATES,
        names::TF,
        names::GRASP_CANDIDATES,
        names::TRAJECTORY,
        names::GRIPPER_COMMAND,
        names::PLAN_STATUS,
        names::EXECUTION_STATUS,
        names::GRASP_OUTCOME,
        names::OBJECT_MASK,
        names::SCENE,
        names::QUALITY_IMAGE,
        names::MASK_IMAGE,
        names::NORMAL_MAP,
    );
    keys.push(to_service(bus, names::NORMAL_SERVICE, false, options, deadline, stop).await?);
    keys.push(to_service(bus, names::WORLD_RESET_SERVICE, false, options, deadline, stop).await?);
    // A well-formed request to an arm service (Empty) would stop or latch the arm: only the
    // malformed ones.
    for service in [names::ARM_STOP_SERVICE, names::ARM_EMERGENCY_STOP_SERVICE, names::ARM_RESET_SERVICE] {
        keys.push(to_service(bus, service, true, options, deadline, stop).await?);
    }
    let seconds = started.elapsed().as_secs_f64();
    let cut_short = Instant::now() >= deadline;
    // Give the nodes a moment to work through what is queued, then look at them.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let up = live_nodes(bus.session(), bus.namespace(), Duration::from_secs(1)).await?;
    let after = statuses(bus, &nodes).await;
    let reports: Vec<NodeReport> = nodes
        .iter()
        .zip(before.iter().zip(&after))
        .map(|(name, (b, a))| {
            let field = |s: &Option<NodeStatus>, f: fn(&NodeStatus) -> u64| s.as_ref().map_or(0, f);
            NodeReport {
                name: name.clone(),
                alive: up.contains(name),
                answers: a.is_some(),
                decode_errors: [field(b, |s| s.decode_errors), field(a, |s| s.decode_errors)],
                rejected: [field(b, |s| s.rejected), field(a, |s| s.rejected)],
                last_error: a.as_ref().map(|s| s.last_error.clone()).unwrap_or_default(),
            }
        })
        .collect();
    let crashes = reports.iter().filter(|n| !(n.alive && n.answers)).count();
    Ok(FuzzReport {
        keys,
        nodes: reports,
        crashes,
        skipped: vec![format!(
            "{}: its one publisher (the world) is trusted; see the security set-up",
            names::CLOCK.path
        )],
        seconds,
        cut_short,
    })
}
