//! Introspection as ROS users know it: `nodes`, `topics`, `echo`, `hz`, `pub`, `call`.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Args;
use ugrasp_bus::{open_session, type_of_sample, Bus, BusArgs, Delivery, Error as BusError, KeyLayout, Namespace, Role};
use ugrasp_msgs::display::{summarize, to_yaml};
use ugrasp_msgs::{Empty, NodeStatus};

/// A key given on the command line: relative to the namespace, or absolute with a leading `/`
/// (in ROS 2's layout an absolute ROS name, of any type).
pub fn resolve_key(ns: &Namespace, key: &str) -> String {
    match (key.strip_prefix('/'), ns.layout()) {
        (Some(absolute), KeyLayout::Ugrasp) => absolute.to_owned(),
        (Some(_), KeyLayout::Ros2 { domain_id }) => format!("{domain_id}{key}/*/*"),
        (None, _) => ns.key(key),
    }
}

/// List the live nodes of the namespace and their status.
#[derive(Debug, Args)]
pub struct NodesArgs {
    /// Print JSON, one object per node.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for answers (s).
    #[arg(long, default_value_t = 2.0)]
    pub timeout_s: f64,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl NodesArgs {
    /// Runs the command.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        let timeout = Duration::from_secs_f64(self.timeout_s);
        let bus = Bus::new(session.clone(), ns.clone());
        let names = ugrasp_bus::live_nodes(&session, &ns, timeout).await?;
        let mut rows = Vec::new();
        for name in &names {
            let status = bus.query_at::<Empty, NodeStatus>(ns.status_key(name), &Empty::default(), timeout).await;
            rows.push((name.clone(), status));
        }
        if self.json {
            for (name, status) in &rows {
                let value = match status {
                    Ok(s) => serde_json::to_value(s)?,
                    Err(e) => serde_json::json!({ "node": name, "error": e.to_string() }),
                };
                println!("{value}");
            }
        } else if rows.is_empty() {
            println!("no nodes are up in namespace '{ns}'");
        } else {
            println!(
                "{:<14} {:<12} {:<10} {:>7} {:<9} {:>8} {:>8} {:>8} {:>7} {:>8}  LAST ERROR",
                "NODE", "KIND", "HOST", "PID", "STATE", "UPTIME", "RX", "TX", "BAD", "REJECTED"
            );
            for (name, status) in &rows {
                match status {
                    Ok(s) => println!(
                        "{:<14} {:<12} {:<10} {:>7} {:<9} {:>7.0}s {:>8} {:>8} {:>7} {:>8}  {}",
                        name,
                        s.kind,
                        s.host,
                        s.pid,
                        s.state_name(),
                        s.uptime.as_secs_f64(),
                        s.received,
                        s.published,
                        s.decode_errors,
                        s.rejected,
                        s.last_error
                    ),
                    Err(e) => println!("{name:<14} (alive, status unavailable: {e})"),
                }
            }
        }
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

/// List the keys that carry data in the namespace, with type, rate and bandwidth.
#[derive(Debug, Args)]
pub struct TopicsArgs {
    /// How long to listen (s).
    #[arg(long, default_value_t = 2.0)]
    pub duration_s: f64,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

#[derive(Debug, Default)]
struct KeyStats {
    type_name: String,
    count: u64,
    bytes: u64,
}

impl TopicsArgs {
    /// Runs the command.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let session = open_session(&self.bus, Role::Tool).await?;
        let seen: Arc<Mutex<BTreeMap<String, KeyStats>>> = Arc::default();
        let mut subscribers = Vec::new();
        for key in ns.all() {
            let (sink, names) = (seen.clone(), ns.clone());
            let subscriber = session
                .declare_subscriber(&key)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    // ROS 2's layout: the ROS name, as `ros2 topic list` shows it.
                    let shown = match names.layout() {
                        KeyLayout::Ugrasp => key.to_owned(),
                        KeyLayout::Ros2 { .. } => names.name_of_key(key).unwrap_or_else(|| key.to_owned()),
                    };
                    if let Ok(mut seen) = sink.lock() {
                        let entry = seen.entry(shown).or_default();
                        entry.count += 1;
                        entry.bytes += sample.payload().len() as u64;
                        if entry.type_name.is_empty() {
                            entry.type_name =
                                type_of_sample(&names, &sample).unwrap_or_else(|| sample.encoding().to_string());
                        }
                    }
                })
                .await
                .map_err(|e| anyhow::anyhow!("subscribing to '{key}': {e}"))?;
            subscribers.push(subscriber);
        }
        let started = Instant::now();
        tokio::time::sleep(Duration::from_secs_f64(self.duration_s)).await;
        let elapsed = started.elapsed().as_secs_f64();
        for subscriber in subscribers {
            subscriber.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let table = std::mem::take(&mut *seen.lock().map_err(|_| anyhow::anyhow!("topic table poisoned"))?);
        if table.is_empty() {
            println!("nothing published in namespace '{ns}' during {elapsed:.1} s");
        } else {
            println!("{:<44} {:<34} {:>9} {:>12}", "KEY", "TYPE", "RATE", "BANDWIDTH");
            for (key, s) in table.iter() {
                let rate = s.count as f64 / elapsed;
                let bandwidth = s.bytes as f64 / elapsed;
                println!("{:<44} {:<34} {:>7.1}Hz {:>12}", key, s.type_name, rate, human_rate(bandwidth));
            }
        }
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

fn human_rate(bytes_per_s: f64) -> String {
    match bytes_per_s {
        b if b >= 1e6 => format!("{:.1} MB/s", b / 1e6),
        b if b >= 1e3 => format!("{:.1} kB/s", b / 1e3),
        b => format!("{b:.0} B/s"),
    }
}

/// Print the messages on a key, decoded; long arrays (pixels) are summarized.
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Key relative to the namespace (`joint_states`), or absolute with a leading `/`.
    pub key: String,
    /// Stop after this many messages.
    #[arg(short = 'n', long)]
    pub count: Option<u64>,
    /// Decode as this ROS 2 type when the sample's encoding does not say.
    #[arg(long = "type")]
    pub type_name: Option<String>,
    /// Print every array in full.
    #[arg(long)]
    pub full: bool,
    /// Print one JSON object per line instead of YAML.
    #[arg(long)]
    pub json: bool,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl EchoArgs {
    /// Runs the command until Ctrl-C or `--count` messages.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let key = resolve_key(&ns, &self.key);
        let session = open_session(&self.bus, Role::Tool).await?;
        let subscriber =
            session.declare_subscriber(&key).await.map_err(|e| anyhow::anyhow!("subscribing to '{key}': {e}"))?;
        let shutdown = ugrasp_bus::Shutdown::on_signals()?;
        let mut printed = 0u64;
        while self.count.is_none_or(|n| printed < n) {
            let sample = tokio::select! {
                _ = shutdown.wait() => break,
                s = subscriber.recv_async() => match s { Ok(s) => s, Err(_) => break },
            };
            let type_name = self.type_name.clone().or_else(|| type_of_sample(&ns, &sample));
            let bytes = sample.payload().to_bytes();
            let sample_key = sample.key_expr().as_str();
            let decoded = match type_name.as_deref().map(|t| (t, ugrasp_msgs::lookup(t))) {
                Some((_, Some(t))) => {
                    (t.to_json)(&bytes).map_err(|e| format!("does not decode as {}: {e}", t.definition.name))
                }
                Some((t, None)) => Err(format!("unknown type '{t}'")),
                None => Err(format!("encoding '{}' names no type: use --type", sample.encoding())),
            };
            match decoded {
                Ok(value) => {
                    let value = if self.full { value } else { summarize(value) };
                    if self.json {
                        println!("{}", serde_json::json!({ "key": sample_key, "message": value }));
                    } else {
                        print!("# {sample_key}\n{}---\n", to_yaml(&value));
                    }
                }
                Err(reason) => eprintln!("'{sample_key}': {} bytes: {reason}", bytes.len()),
            }
            printed += 1;
        }
        subscriber.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

/// Print the publication rate of a key, as `ros2 topic hz` does.
#[derive(Debug, Args)]
pub struct HzArgs {
    /// Key relative to the namespace, or absolute with a leading `/`.
    pub key: String,
    /// Number of most recent intervals the statistics cover.
    #[arg(short = 'w', long, default_value_t = 1000)]
    pub window: usize,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

/// Rate statistics over a window of arrival intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct RateStats {
    /// Mean rate (Hz).
    pub rate_hz: f64,
    /// Shortest interval (s).
    pub min_s: f64,
    /// Longest interval (s).
    pub max_s: f64,
    /// Standard deviation of the intervals (s).
    pub std_dev_s: f64,
    /// Intervals counted.
    pub window: usize,
}

/// Statistics of arrival intervals; `None` with fewer than one interval.
pub fn rate_stats(intervals: &[f64]) -> Option<RateStats> {
    if intervals.is_empty() {
        return None;
    }
    let n = intervals.len() as f64;
    let mean = intervals.iter().sum::<f64>() / n;
    let var = intervals.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
    Some(RateStats {
        rate_hz: if mean > 0.0 { 1.0 / mean } else { f64::INFINITY },
        min_s: intervals.iter().copied().fold(f64::INFINITY, f64::min),
        max_s: intervals.iter().copied().fold(0.0, f64::max),
        std_dev_s: var.sqrt(),
        window: intervals.len(),
    })
}

impl HzArgs {
    /// Runs the command.
    pub async fn execute(self) -> anyhow::Result<()> {
        let ns = self.bus.namespace()?;
        let key = resolve_key(&ns, &self.key);
        let session = open_session(&self.bus, Role::Tool).await?;
        let subscriber =
            session.declare_subscriber(&key).await.map_err(|e| anyhow::anyhow!("subscribing to '{key}': {e}"))?;
        let shutdown = ugrasp_bus::Shutdown::on_signals()?;
        let deadline = self.duration_s.map(|s| Instant::now() + Duration::from_secs_f64(s));
        let mut report = tokio::time::interval(Duration::from_secs(1));
        report.tick().await;
        let mut last: Option<Instant> = None;
        let mut intervals = std::collections::VecDeque::with_capacity(self.window);
        loop {
            tokio::select! {
                _ = shutdown.wait() => break,
                s = subscriber.recv_async() => {
                    if s.is_err() { break; }
                    let now = Instant::now();
                    if let Some(prev) = last {
                        if intervals.len() == self.window.max(1) { intervals.pop_front(); }
                        intervals.push_back((now - prev).as_secs_f64());
                    }
                    last = Some(now);
                }
                _ = report.tick() => {
                    let window: Vec<f64> = intervals.iter().copied().collect();
                    match rate_stats(&window) {
                        Some(s) => println!(
                            "{key}: average rate: {:.3} Hz\n\tmin: {:.4}s max: {:.4}s std dev: {:.5}s window: {}",
                            s.rate_hz, s.min_s, s.max_s, s.std_dev_s, s.window
                        ),
                        None => println!("{key}: no messages yet"),
                    }
                    if deadline.is_some_and(|d| Instant::now() >= d) { break; }
                }
            }
        }
        subscriber.undeclare().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_statistics_of_known_intervals() {
        let s = rate_stats(&[0.1, 0.1, 0.2, 0.2]).unwrap();
        assert!((s.rate_hz - 1.0 / 0.15).abs() < 1e-9);
        assert_eq!((s.min_s, s.max_s, s.window), (0.1, 0.2, 4));
        assert!((s.std_dev_s - 0.05).abs() < 1e-12);
        assert!(rate_stats(&[]).is_none());
    }

    #[test]
    fn keys_resolve_against_the_namespace_unless_absolute() {
        let ns = Namespace::new("ugrasp/jaco").unwrap();
        assert_eq!(resolve_key(&ns, "joint_states"), "ugrasp/jaco/joint_states");
        assert_eq!(resolve_key(&ns, "/other/robot/tf"), "other/robot/tf");
        let ros = ns.with_layout(KeyLayout::Ros2 { domain_id: 5 });
        assert_eq!(resolve_key(&ros, "joint_states"), "5/ugrasp/jaco/joint_states/*/*");
        assert_eq!(resolve_key(&ros, "/other/robot/tf"), "5/other/robot/tf/*/*");
    }
}

/// Call a service of the graph, as `ros2 service call` does: `ugrasp call arm/reset`,
/// `ugrasp call world/reset '{"use_seed": true, "seed": 3}'`.
#[derive(Debug, Args)]
pub struct CallArgs {
    /// The service's path under the namespace (`ugrasp call --list` lists them).
    #[arg(required_unless_present = "list")]
    pub service: Option<String>,
    /// The request as JSON, its fields over the request type's defaults (default `{}`).
    pub request: Option<String>,
    /// List the graph's services with their request and response types.
    #[arg(long)]
    pub list: bool,
    /// How long to wait for the answer (s).
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
    /// Print the answer as JSON instead of YAML.
    #[arg(long)]
    pub json: bool,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl CallArgs {
    /// Sends one request and prints the answer; a refusal or no answer is an error.
    pub async fn execute(self) -> anyhow::Result<()> {
        let services = ugrasp_interfaces::all_services();
        if self.list {
            for s in services.iter().filter(|s| !s.path.contains('<')) {
                println!("{:<22} {} -> {}", s.path, s.request, s.response);
            }
            return Ok(());
        }
        let path = self.service.as_deref().unwrap_or_default();
        let known: Vec<&str> = services.iter().filter(|s| !s.path.contains('<')).map(|s| s.path).collect();
        let service = services
            .iter()
            .find(|s| s.path == path)
            .ok_or_else(|| anyhow::anyhow!("no service '{path}'; the graph's services: {}", known.join(", ")))?;
        let (request_type, response_type) = (registered(service.request)?, registered(service.response)?);
        let request: serde_json::Value = serde_json::from_str(self.request.as_deref().unwrap_or("{}"))
            .map_err(|e| anyhow::anyhow!("request: not JSON: {e}"))?;
        let payload = (request_type.from_json)(&request).map_err(|e| anyhow::anyhow!("request: {e}"))?;
        let ns = self.bus.namespace()?;
        let key = ns.service_key(service.path, service.definition);
        let session = open_session(&self.bus, Role::Tool).await?;
        let timeout = Duration::from_secs_f64(self.timeout_s.max(0.0));
        let answer = async {
            let client = Bus::new(session.clone(), ns.clone()).raw_client(key.clone()).await?;
            match client.call_bytes(payload, service.request, timeout).await {
                Ok((_, bytes)) => (response_type.to_json)(&bytes)
                    .map_err(|e| anyhow::anyhow!("'{key}': the answer does not decode as {}: {e}", service.response)),
                Err(BusError::NoReply { .. }) => Err(anyhow::anyhow!(
                    "'{key}': no answer within {:.1} s (is the node up, and may this identity call it?)",
                    timeout.as_secs_f64()
                )),
                Err(BusError::Refused { reason, .. }) => Err(anyhow::anyhow!("'{key}' refused the request: {reason}")),
                Err(e) => Err(anyhow::anyhow!("calling '{key}': {e}")),
            }
        }
        .await;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        let value = summarize(answer?);
        if self.json {
            println!("{value}");
        } else {
            print!("{}", to_yaml(&value));
        }
        Ok(())
    }
}

fn registered(type_name: &str) -> anyhow::Result<&'static ugrasp_msgs::RegisteredType> {
    ugrasp_msgs::lookup(type_name).ok_or_else(|| anyhow::anyhow!("type '{type_name}' is not registered"))
}

/// Publish a message on a topic of the graph, as `ros2 topic pub` does:
/// `ugrasp pub planner/gripper_command '{"position": 0.1}'`, `ugrasp pub planner/trajectory @move.json`.
#[derive(Debug, Args)]
pub struct PubArgs {
    /// The topic's path under the namespace (the topic table in docs/graph.md).
    pub topic: String,
    /// The message as JSON, its fields over the type's defaults (default `{}`); `@FILE` reads it
    /// from a file.
    pub message: Option<String>,
    /// How many times to publish it.
    #[arg(short = 'n', long, default_value_t = 1)]
    pub times: u64,
    /// Rate (Hz) when publishing more than once.
    #[arg(long, default_value_t = 1.0)]
    pub rate_hz: f64,
    /// Wait up to this long for a subscriber before the first message (s), so it is not lost.
    #[arg(long, default_value_t = 5.0)]
    pub wait_s: f64,
    /// Network flags.
    #[command(flatten)]
    pub bus: BusArgs,
}

impl PubArgs {
    /// Publishes the message `--times` times.
    pub async fn execute(self) -> anyhow::Result<()> {
        let topics = ugrasp_interfaces::all_topics();
        let known: Vec<&str> = topics.iter().filter(|t| !t.path.contains('<')).map(|t| t.path).collect();
        let topic = topics
            .iter()
            .find(|t| t.path == self.topic)
            .ok_or_else(|| anyhow::anyhow!("no topic '{}'; the graph's topics: {}", self.topic, known.join(", ")))?;
        let text = match self.message.as_deref() {
            Some(file) if file.starts_with('@') => {
                std::fs::read_to_string(&file[1..]).map_err(|e| anyhow::anyhow!("message file {}: {e}", &file[1..]))?
            }
            Some(json) => json.to_owned(),
            None => "{}".to_owned(),
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("message: not JSON: {e}"))?;
        let registered = registered(topic.type_name)?;
        let payload = (registered.from_json)(&value).map_err(|e| anyhow::anyhow!("message: {e}"))?;
        anyhow::ensure!(self.rate_hz > 0.0 && self.rate_hz.is_finite(), "--rate-hz must be positive");
        let ns = self.bus.namespace()?;
        let key = ns.data_key(topic.path, registered.definition);
        let session = open_session(&self.bus, Role::Tool).await?;
        let published = async {
            let bus = Bus::new(session.clone(), ns.clone());
            let publisher = bus.raw_publisher(key.clone(), topic.type_name, Delivery::Block).await?;
            let deadline = Instant::now() + Duration::from_secs_f64(self.wait_s.max(0.0));
            while !publisher.has_subscribers().await && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / self.rate_hz));
            for _ in 0..self.times {
                tick.tick().await;
                publisher.put_bytes(payload.clone()).await?;
            }
            println!("published {} × {} on '{key}'", self.times, topic.type_name);
            anyhow::Ok(())
        }
        .await;
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        published
    }
}
