//! Runs a launch file: one process per node, logs forwarded with a prefix, restarts as the
//! policy says, and on Ctrl-C or SIGTERM every node stopped in reverse start order.

use std::io::IsTerminal;
use std::process::Stdio;
use std::time::{Duration, Instant};

use anyhow::Context;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::{mpsc, watch};
use ugrasp_bus::{param_value, Namespace, Shutdown};

use crate::file::{NodeSpec, Restart};

/// How long a node gets to stop after SIGINT before it is killed.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// A free TCP port on the loopback, for a graph's router.
pub fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// How one node's run ended.
#[derive(Debug, Clone)]
pub struct NodeOutcome {
    /// Node name.
    pub name: String,
    /// Times it was restarted.
    pub restarts: u32,
    /// Its last exit, for people.
    pub exit: String,
    /// True if it ended in failure.
    pub failed: bool,
}

/// The command line of one node: this binary's `node` subcommand with the spec's settings.
pub fn node_command(spec: &NodeSpec, namespace: &Namespace) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the ugrasp binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("node").arg(spec.kind.name()).arg("--name").arg(&spec.name).arg("--namespace").arg(namespace.as_str());
    cmd.arg("--key-layout").arg(namespace.layout().name());
    if let Some(domain_id) = namespace.layout().domain_id() {
        cmd.arg("--domain-id").arg(domain_id.to_string());
    }
    for rule in &spec.remaps {
        cmd.arg("--remap").arg(rule);
    }
    if let Some(config) = &spec.zenoh.config {
        cmd.arg("--zenoh-config").arg(config);
    }
    for ep in &spec.zenoh.connect {
        cmd.arg("--connect").arg(ep);
    }
    for ep in &spec.zenoh.listen {
        cmd.arg("--listen").arg(ep);
    }
    if let Some(keystore) = &spec.zenoh.keystore {
        cmd.arg("--keystore").arg(keystore).arg("--identity").arg(&spec.name);
    }
    if spec.sim_time {
        cmd.arg("--sim-time");
    }
    for (key, value) in &spec.params {
        cmd.arg("--param").arg(format!("{key}={}", param_value(value)));
    }
    cmd.args(&spec.args);
    cmd.envs(&spec.env);
    if let Some(host) = &spec.host {
        cmd.env("UGRASP_HOST", host);
    }
    cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    // Its own process group: the terminal's Ctrl-C reaches only the launcher, which then
    // stops the nodes in order.
    cmd.process_group(0);
    cmd.kill_on_drop(true);
    Ok(cmd)
}

const COLORS: [&str; 6] = ["\x1b[36m", "\x1b[32m", "\x1b[33m", "\x1b[35m", "\x1b[34m", "\x1b[31m"];

fn prefix(name: &str, index: usize, width: usize) -> String {
    let label = format!("[{name:<width$}]");
    if std::io::stdout().is_terminal() {
        format!("{}{label}\x1b[0m", COLORS[index % COLORS.len()])
    } else {
        label
    }
}

/// Where the launcher writes its own lines and the nodes' output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Log {
    /// Standard output (`ugrasp launch`, the evaluation).
    Stdout,
    /// Standard error, leaving standard output to a command's own result (`bench load --json`).
    Stderr,
}

impl Log {
    fn line(self, text: std::fmt::Arguments<'_>) {
        match self {
            Log::Stdout => println!("{text}"),
            Log::Stderr => eprintln!("{text}"),
        }
    }
}

fn forward<R: AsyncRead + Unpin + Send + 'static>(stream: R, prefix: String, log: Log) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut lines = BufReader::new(stream).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            log.line(format_args!("{prefix} {line}"));
        }
    })
}

fn describe(status: std::process::ExitStatus) -> (String, bool) {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => ("exited 0".into(), false),
        (Some(code), _) => (format!("exited {code}"), true),
        (None, Some(sig)) => (format!("killed by signal {sig}"), true),
        (None, None) => ("ended".into(), true),
    }
}

/// Asks a child to stop with SIGINT; kills it if it is still there after [`STOP_TIMEOUT`].
async fn stop_child(child: &mut Child) -> (String, bool) {
    if let Some(pid) = child.id() {
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGINT);
    }
    match tokio::time::timeout(STOP_TIMEOUT, child.wait()).await {
        Ok(Ok(status)) => describe(status),
        Ok(Err(e)) => (format!("wait failed: {e}"), true),
        Err(_) => {
            let _ = child.kill().await;
            (format!("did not stop within {STOP_TIMEOUT:?}: killed"), true)
        }
    }
}

/// Runs one node under its restart policy until it ends for good or `stop` fires.
async fn supervise(
    spec: NodeSpec,
    namespace: Namespace,
    prefix: String,
    mut stop: watch::Receiver<bool>,
    ended: mpsc::UnboundedSender<NodeOutcome>,
    log: Log,
) -> NodeOutcome {
    let mut restarts = 0;
    let outcome = loop {
        let mut child = match node_command(&spec, &namespace).and_then(|mut c| c.spawn().context("spawning")) {
            Ok(child) => child,
            Err(e) => break NodeOutcome { name: spec.name.clone(), restarts, exit: format!("{e:#}"), failed: true },
        };
        log.line(format_args!("{prefix} started (pid {})", child.id().unwrap_or(0)));
        let outputs = [
            child.stdout.take().map(|s| forward(s, prefix.clone(), log)),
            child.stderr.take().map(|s| forward(s, prefix.clone(), log)),
        ];
        let started = Instant::now();
        let waited = tokio::select! {
            status = child.wait() => Some(status),
            _ = stop.wait_for(|s| *s) => None,
        };
        let (exit, failed, stopped) = match waited {
            Some(Ok(status)) => {
                let (e, f) = describe(status);
                (e, f, false)
            }
            Some(Err(e)) => (format!("wait failed: {e}"), true, false),
            None => {
                let (e, f) = stop_child(&mut child).await;
                (e, f, true)
            }
        };
        for output in outputs.into_iter().flatten() {
            let _ = output.await;
        }
        log.line(format_args!("{prefix} {exit} after {:.1} s", started.elapsed().as_secs_f64()));
        let outcome = NodeOutcome { name: spec.name.clone(), restarts, exit, failed };
        if stopped || !failed {
            break outcome;
        }
        match spec.restart {
            Restart::OnFailure { max, .. } if restarts < max => {
                restarts += 1;
                let delay = spec.restart_delay().as_secs_f64();
                log.line(format_args!("{prefix} restarting ({restarts}/{max}) in {delay:.1} s"));
                tokio::select! {
                    _ = tokio::time::sleep(spec.restart_delay()) => {}
                    _ = stop.wait_for(|s| *s) => break outcome,
                }
            }
            Restart::OnFailure { max, .. } => {
                log.line(format_args!("{prefix} gave up after {max} restarts"));
                break outcome;
            }
            Restart::Never => break outcome,
        }
    };
    let _ = ended.send(outcome.clone());
    outcome
}

/// Starts `nodes` in order and runs them until `shutdown` fires, a required node ends, or
/// every node has ended; then stops them in reverse order. Returns each node's outcome. The
/// launcher's lines and the nodes' output go to standard output.
pub async fn run_graph(nodes: Vec<NodeSpec>, namespace: Namespace, shutdown: Shutdown) -> Vec<NodeOutcome> {
    run_graph_logging_to(nodes, namespace, shutdown, Log::Stdout).await
}

/// [`run_graph`], its lines going to `log`.
pub async fn run_graph_logging_to(
    nodes: Vec<NodeSpec>,
    namespace: Namespace,
    shutdown: Shutdown,
    log: Log,
) -> Vec<NodeOutcome> {
    let width = nodes.iter().map(|n| n.name.len()).max().unwrap_or(0);
    let (ended_tx, mut ended_rx) = mpsc::unbounded_channel();
    let mut running = Vec::with_capacity(nodes.len());
    for (i, spec) in nodes.iter().enumerate() {
        let (stop_tx, stop_rx) = watch::channel(false);
        let task = tokio::spawn(supervise(
            spec.clone(),
            namespace.clone(),
            prefix(&spec.name, i, width),
            stop_rx,
            ended_tx.clone(),
            log,
        ));
        running.push((spec.name.clone(), spec.required, stop_tx, task));
    }
    drop(ended_tx);
    let mut left = running.len();
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            Some(outcome) = ended_rx.recv() => {
                left -= 1;
                let required = running.iter().any(|(name, required, ..)| *required && *name == outcome.name);
                if required {
                    log.line(format_args!(
                        "[launch] required node '{}' ended ({}): stopping the graph",
                        outcome.name, outcome.exit
                    ));
                    break;
                }
                if left == 0 {
                    break;
                }
            }
        }
    }
    let mut outcomes = Vec::with_capacity(running.len());
    for (name, _, stop, task) in running.into_iter().rev() {
        let _ = stop.send(true);
        match task.await {
            Ok(outcome) => outcomes.push(outcome),
            Err(e) => {
                outcomes.push(NodeOutcome { name, restarts: 0, exit: format!("supervisor failed: {e}"), failed: true })
            }
        }
    }
    outcomes.reverse();
    outcomes
}
