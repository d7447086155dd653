//! The node runtime: session, liveliness token, status publication and clean shutdown.

use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use tracing::{info, warn};
use ugrasp_msgs::{Empty, Header, NodeStatus, Time};
use zenoh::liveliness::LivelinessToken;

use crate::args::{BusArgs, Role};
use crate::clock::{Clock, ClockSetter};
use crate::params::{parse_params, NodeParams};
use crate::pubsub::Buffering;
use crate::pubsub::Bus;
use crate::ros2::{self, EntityKind, Token};
use crate::shutdown::Shutdown;
use crate::topic::{KeyLayout, CLOCK, STATUS_DELIVERY};

/// Sets `setter` from every message on the `clock` topic, until the session closes.
pub async fn follow_clock(bus: &Bus, setter: Arc<ClockSetter>) -> anyhow::Result<tokio::task::JoinHandle<()>> {
    let clock = bus.subscriber(CLOCK, Buffering::Latest).await?;
    Ok(tokio::spawn(async move {
        while let Some(m) = clock.recv().await {
            setter.set(m.msg.clock);
        }
    }))
}

/// How often a node publishes its status.
pub const STATUS_PERIOD: Duration = Duration::from_secs(1);

/// Flags every node takes: its name, its parameters and how to reach the network.
#[derive(Debug, Clone)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct NodeArgs {
    /// Node name, unique in the namespace (default: the node kind).
    #[cfg_attr(feature = "clap", arg(long))]
    pub name: Option<String>,
    /// A parameter as KEY=VALUE, VALUE in TOML syntax (repeatable), e.g. `--param rate_hz=30`.
    #[cfg_attr(feature = "clap", arg(short = 'p', long = "param", value_name = "KEY=VALUE"))]
    pub params: Vec<String>,
    /// Read time from the `clock` topic (simulated time, ROS 2's `use_sim_time`), not the
    /// wall clock.
    #[cfg_attr(feature = "clap", arg(long))]
    pub sim_time: bool,
    /// Network flags.
    #[cfg_attr(feature = "clap", command(flatten))]
    pub bus: BusArgs,
}

/// A running node's handle on the system: its bus, its shutdown signal, its identity.
#[derive(Debug)]
pub struct NodeContext {
    /// Publishers, subscribers, queries; the counters in the status.
    pub bus: Bus,
    /// Fires when the node must stop.
    pub shutdown: Shutdown,
    /// Node name.
    pub name: String,
    /// Node kind.
    pub kind: &'static str,
    /// The node's time: the wall clock, or simulated time from the `clock` topic.
    pub clock: Clock,
    clock_follower: Option<(Arc<ClockSetter>, tokio::task::JoinHandle<()>)>,
    started: Instant,
    _token: LivelinessToken,
    status_task: tokio::task::JoinHandle<()>,
}

impl NodeContext {
    /// Declares the node on an open session: liveliness token, status publisher (every
    /// [`STATUS_PERIOD`]) and a status queryable answering on the same key. With `sim_time`
    /// the node's clock follows the `clock` topic.
    pub async fn start(
        bus: Bus,
        name: String,
        kind: &'static str,
        shutdown: Shutdown,
        sim_time: bool,
    ) -> anyhow::Result<Self> {
        let bus = bus.for_node(&name);
        let ns = bus.namespace().clone();
        let (clock, clock_follower) = if sim_time {
            let (clock, setter) = Clock::simulated(Time::default());
            let setter = Arc::new(setter);
            let task = follow_clock(&bus, setter.clone()).await?;
            (clock, Some((setter, task)))
        } else {
            (Clock::wall(), None)
        };
        let token_key = match bus.token(EntityKind::Node, None) {
            Some(ros2_token) => ros2_token.key(),
            None => ns.node_key(&name),
        };
        let token = bus
            .session()
            .liveliness()
            .declare_token(token_key.clone())
            .await
            .map_err(|e| anyhow::anyhow!("declaring liveliness token '{token_key}': {e}"))?;
        let started = Instant::now();
        let status_key = ns.status_key(&name);
        let publisher = bus.publisher_at::<NodeStatus>(status_key.clone(), STATUS_DELIVERY).await?;
        let queryable = bus.queryable_at::<Empty, NodeStatus>(status_key).await?;
        let status_bus = bus.clone();
        let (status_name, status_shutdown) = (name.clone(), shutdown.clone());
        let status_task = tokio::spawn(async move {
            let status = |state| build_status(&status_bus, &status_name, kind, started, state);
            let mut tick = tokio::time::interval(STATUS_PERIOD);
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        if let Err(e) = publisher.put(&status(NodeStatus::RUNNING)).await {
                            warn!("status: {e}");
                        }
                    }
                    Some(request) = queryable.recv() => {
                        if let Err(e) = request.reply(&status(NodeStatus::RUNNING)).await {
                            warn!("status query: {e}");
                        }
                    }
                    _ = status_shutdown.wait() => {
                        let _ = publisher.put(&status(NodeStatus::STOPPING)).await;
                        break;
                    }
                }
            }
        });
        info!(node = %name, kind, namespace = %ns, "node up");
        Ok(Self { bus, shutdown, name, kind, clock, clock_follower, started, _token: token, status_task })
    }

    /// For the node that makes simulated time (the simulator): stops following the `clock`
    /// topic and hands over the setter of this node's clock. `None` on the wall clock.
    pub fn clock_source(&mut self) -> Option<Arc<ClockSetter>> {
        let (setter, follower) = self.clock_follower.take()?;
        follower.abort();
        Some(setter)
    }

    /// Time since the node started.
    pub fn uptime(&self) -> Duration {
        self.started.elapsed()
    }

    /// Undeclares everything and closes the session.
    pub async fn stop(self) {
        if let Some((_, follower)) = &self.clock_follower {
            follower.abort();
        }
        self.status_task.abort();
        let _ = self.status_task.await;
        drop(self._token);
        if let Err(e) = self.bus.session().close().await {
            warn!("closing the Zenoh session: {e}");
        }
        // What the node did, once, where a user reading the log of a finished run looks.
        let s = self.bus.stats().snapshot();
        let counters: Vec<String> = s.counters.iter().map(|c| format!("{} {}", c.name, c.value)).collect();
        info!(
            node = %self.name,
            "node down: received {}, published {}, decode errors {}, rejected {}{}{}",
            s.received,
            s.published,
            s.decode_errors,
            s.rejected,
            if counters.is_empty() { "" } else { "; " },
            counters.join(", ")
        );
    }
}

fn build_status(bus: &Bus, name: &str, kind: &'static str, started: Instant, state: u8) -> NodeStatus {
    let s = bus.stats().snapshot();
    let state = if state == NodeStatus::RUNNING && !s.last_error.is_empty() { NodeStatus::DEGRADED } else { state };
    NodeStatus {
        header: Header::new(Time::now(), ""),
        node: name.to_owned(),
        kind: kind.to_owned(),
        host: hostname(),
        pid: std::process::id(),
        state,
        uptime: ugrasp_msgs::Duration::from_std(started.elapsed()),
        received: s.received,
        published: s.published,
        decode_errors: s.decode_errors,
        rejected: s.rejected,
        last_error: s.last_error,
        counters: s.counters,
    }
}

/// This machine's host name, or `UGRASP_HOST` when set (the launcher sets it to the host label).
pub fn hostname() -> String {
    if let Ok(host) = std::env::var("UGRASP_HOST") {
        return host;
    }
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "unknown".into())
}

/// Runs a node process: parses its parameters, opens the session, declares the node, runs
/// `body` until it returns (it should return when `ctx.shutdown` fires), then closes cleanly.
pub async fn run_node<P, F, Fut>(kind: &'static str, mut args: NodeArgs, body: F) -> anyhow::Result<()>
where
    P: NodeParams,
    F: FnOnce(NodeContext, P) -> Fut,
    Fut: Future<Output = anyhow::Result<NodeContext>>,
{
    let params: P = parse_params(&args.params).with_context(|| format!("node '{kind}'"))?;
    params.validate().with_context(|| format!("node '{kind}': parameters"))?;
    let name = args.name.clone().unwrap_or_else(|| kind.to_owned());
    let shutdown = Shutdown::on_signals().context("installing signal handlers")?;
    let ns = args.bus.namespace()?;
    // In a secured graph a node presents the certificate of its own name unless told otherwise.
    args.bus.identity.get_or_insert_with(|| name.clone());
    let config = args.bus.zenoh_config(Role::Node)?;
    let session = zenoh::open(config).await.map_err(|e| {
        anyhow::anyhow!("node '{name}': opening Zenoh session to {}: {e}", args.bus.describe_endpoints())
    })?;
    let ctx = NodeContext::start(Bus::new(session, ns), name, kind, shutdown, args.sim_time).await?;
    let ctx = body(ctx, params).await?;
    ctx.stop().await;
    Ok(())
}

/// Names of the nodes whose liveliness tokens are up in the namespace (in ROS 2's layout,
/// the node tokens of the domain whose namespace is this one's).
pub async fn live_nodes(
    session: &zenoh::Session,
    ns: &crate::topic::Namespace,
    timeout: Duration,
) -> anyhow::Result<Vec<String>> {
    let pattern = match ns.layout() {
        KeyLayout::Ugrasp => ns.node_key("*"),
        KeyLayout::Ros2 { domain_id } => format!("{}/{domain_id}/**", ros2::LIVELINESS_PREFIX),
    };
    let replies = session
        .liveliness()
        .get(&pattern)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("liveliness query '{pattern}': {e}"))?;
    let mut names = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let key = sample.key_expr().as_str();
        let name = match ns.layout() {
            KeyLayout::Ugrasp => ns.strip(key).and_then(|p| p.strip_prefix("node/").map(str::to_owned)),
            KeyLayout::Ros2 { .. } => Token::parse(key)
                .ok()
                .filter(|t| t.kind == EntityKind::Node && t.namespace == ns.ros_namespace())
                .map(|t| t.node),
        };
        names.extend(name);
    }
    names.sort();
    names.dedup();
    Ok(names)
}
