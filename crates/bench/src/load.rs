//! `ugrasp bench load`: the whole graph under sustained camera load on the wall clock, in two
//! halves — alone, then with a second subscriber of the color frames that reads slowly — with
//! the camera's rate, perception's frame age and latency, and every node's memory (RSS) sampled
//! all along, so "stays on the newest frame", "memory stays bounded" and "a slow reader slows
//! no one" are figures in the same run.

use std::process::Stdio;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use serde::Serialize;
use tokio::io::AsyncReadExt;
use ugrasp_bus::{Buffering, Bus, BusArgs, KeyLayout, Namespace, Role, Shutdown};
use ugrasp_interfaces::{COLOR_IMAGE, GRASP_CANDIDATES};
use ugrasp_launch::{free_port, run_graph_logging_to, wait_for_nodes, Log, NodeKind, NodeSpec};
use ugrasp_msgs::{Empty, NodeStatus, Time};

use crate::Machine;

/// The graph at a high camera rate for minutes: rate, frame age, latency and memory over time.
#[derive(Debug, Args)]
pub struct LoadBench {
    /// Length of the run (minutes); the slow reader joins halfway.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// The camera's rate (Hz).
    #[arg(long, default_value_t = 60.0)]
    pub rate_hz: f64,
    /// Seconds between two samples.
    #[arg(long, default_value_t = 10.0)]
    pub sample_s: f64,
    /// The slow reader's pace: bytes of `ugrasp echo`'s output it takes every 100 ms (16: about
    /// a frame every two seconds, so it costs the machine little CPU besides what it holds up).
    #[arg(long, default_value_t = 16)]
    pub slow_bytes: usize,
    /// The graph's key layout: `ugrasp`, or `ros2` (rmw_zenoh's keys, tokens and attachments,
    /// domain 0), to compare the two in one run each.
    #[arg(long, default_value = "ugrasp")]
    pub key_layout: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One sample of the run.
#[derive(Debug, Clone, Serialize)]
struct Sample {
    /// Seconds since the graph was up.
    t_s: f64,
    /// The slow reader was attached.
    slow_reader: bool,
    /// Color frames per second that reached this benchmark's own subscriber.
    camera_hz: f64,
    /// Candidate sets per second.
    candidates_hz: f64,
    /// Age of the frame each candidate set came from, at its arrival (ms): median, p90.
    age_p50_ms: f64,
    age_p90_ms: f64,
    /// Perception's own frame-to-candidates time (ms), median.
    perceive_p50_ms: f64,
    /// Resident memory per node (MB), in the graph's order.
    rss_mb: Vec<(String, f64)>,
}

#[derive(Debug, Serialize)]
struct Half {
    slow_reader: bool,
    camera_hz: f64,
    candidates_hz: f64,
    age_p50_ms: f64,
    perceive_p50_ms: f64,
}

#[derive(Debug, Serialize)]
struct LoadReport {
    bench: &'static str,
    machine: Machine,
    key_layout: String,
    minutes: f64,
    rate_hz: f64,
    halves: [Half; 2],
    /// Second half over first: camera rate and frame age (1.0: the slow reader changed nothing).
    camera_ratio: f64,
    age_ratio: f64,
    /// RSS at the first and the last sample per node (MB).
    rss_first_last_mb: Vec<(String, f64, f64)>,
    /// Bytes the slow reader took; whether its `echo` was still running at the end.
    slow_reader_bytes: u64,
    slow_reader_alive: bool,
    /// CPU time the slow reader used (s): what it took from the others besides the network.
    slow_reader_cpu_s: f64,
    samples: Vec<Sample>,
}

const NODES: [(&str, NodeKind); 6] = [
    ("router", NodeKind::Router),
    ("world", NodeKind::SimWorld),
    ("arm", NodeKind::ArmDriver),
    ("perception", NodeKind::Perception),
    ("normals", NodeKind::NormalEst),
    ("planner", NodeKind::Planner),
];

pub(crate) fn percentile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    if values.is_empty() {
        return f64::NAN;
    }
    values[((q * (values.len() - 1) as f64).round()) as usize]
}

fn seconds(t: Time) -> f64 {
    f64::from(t.sec) + f64::from(t.nanosec) * 1e-9
}

/// Resident memory of a process (MB), from /proc.
fn rss_mb(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: f64 = status.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// User + system CPU time of a process (s), from /proc (clock ticks of 1/100 s).
pub(crate) fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

/// The simulated graph on the wall clock, each node in its own process on a loopback router,
/// with this benchmark's own session beside it: what the graph benchmarks measure.
pub(crate) struct BenchGraph {
    /// The benchmark's session.
    pub bus: Bus,
    /// The graph's namespace and key layout.
    pub ns: Namespace,
    /// The router's address, for the benchmark's own sessions and processes.
    pub connect: String,
    /// Each node's process id, in the graph's order (the router first).
    pub pids: Vec<(String, u32)>,
    trigger: ugrasp_bus::ShutdownTrigger,
    graph: tokio::task::JoinHandle<Vec<ugrasp_launch::NodeOutcome>>,
}

impl BenchGraph {
    /// Starts the graph (the camera at `rate_hz`) in namespace `bench/NAME<port>` and waits until
    /// every node answers.
    pub async fn start(name: &str, layout: KeyLayout, rate_hz: f64) -> anyhow::Result<Self> {
        let port = free_port()?;
        let ns = Namespace::new(&format!("bench/{name}{port}")).map_err(anyhow::Error::msg)?.with_layout(layout);
        let table = |text: &str| -> toml::Table { text.parse().expect("the benchmark's own parameters parse") };
        let params = |kind: NodeKind| match kind {
            NodeKind::SimWorld => table(&format!("rate_hz = {rate_hz}\nseed = 1")),
            NodeKind::ArmDriver => table("start = \"observation\""),
            _ => toml::Table::new(),
        };
        let nodes: Vec<NodeSpec> =
            NODES.iter().map(|&(name, kind)| NodeSpec::on_loopback(name, kind, params(kind), port, false)).collect();
        let (trigger, stop) = Shutdown::manual();
        // Standard output is the report's: the graph's lines go to standard error.
        let graph = tokio::spawn(run_graph_logging_to(nodes, ns.clone(), stop, Log::Stderr));
        let connect = format!("tcp/127.0.0.1:{port}");
        let args = BusArgs { connect: vec![connect.clone()], ..BusArgs::in_namespace(&ns) };
        let bus = Bus::new(ugrasp_bus::open_session(&args, Role::Node).await?, ns.clone());
        let mut this = Self { bus, ns, connect, pids: Vec::new(), trigger, graph };
        if let Err(e) = this.find_pids().await {
            this.stop().await;
            return Err(e);
        }
        Ok(this)
    }

    async fn find_pids(&mut self) -> anyhow::Result<()> {
        let names: Vec<String> = NODES.iter().filter(|n| n.0 != "router").map(|n| n.0.to_owned()).collect();
        wait_for_nodes(&self.bus, &names, Duration::from_secs(120)).await?;
        // The router is not among the nodes waited for, and a node just up may miss one query:
        // each is asked again until a minute has passed.
        let deadline = Instant::now() + Duration::from_secs(60);
        for (name, _) in NODES {
            let status: NodeStatus = loop {
                let asked =
                    self.bus.query_at(self.ns.status_key(name), &Empty::default(), Duration::from_secs(5)).await;
                match asked {
                    Ok(s) => break s,
                    Err(e) if Instant::now() >= deadline => return Err(e.into()),
                    Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
                }
            };
            self.pids.push((name.to_owned(), status.pid));
        }
        Ok(())
    }

    /// CPU time (s) the graph's processes have used so far, all together.
    pub fn cpu_s(&self) -> f64 {
        self.pids.iter().filter_map(|(_, pid)| cpu_seconds(*pid)).sum()
    }

    /// Stops the graph and closes the session.
    pub async fn stop(self) {
        self.trigger.fire();
        let _ = self.graph.await;
        let _ = self.bus.session().close().await;
    }
}

/// What perception answered over one window: candidate sets, each one's frame age at its
/// arrival and perception's own time (ms).
#[derive(Default)]
pub(crate) struct Window {
    pub sets: u64,
    pub ages_ms: Vec<f64>,
    pub perceive_ms: Vec<f64>,
}

impl Window {
    /// Candidates as they come until `tick` fires.
    pub async fn until(
        candidates: &ugrasp_bus::Subscriber<ugrasp_msgs::GraspCandidates>,
        tick: &mut tokio::time::Interval,
    ) -> Self {
        let mut w = Self::default();
        loop {
            tokio::select! {
                _ = tick.tick() => return w,
                Some(c) = candidates.recv() => {
                    w.sets += 1;
                    w.ages_ms.push((seconds(Time::now()) - seconds(c.msg.header.stamp)) * 1e3);
                    w.perceive_ms.push(c.msg.planning_time.as_secs_f64() * 1e3);
                }
            }
        }
    }
}

/// Counts the colour frames that reach a subscriber of the benchmark's own (the newest only, as
/// a viewer takes them).
pub(crate) async fn count_frames(bus: &Bus) -> anyhow::Result<(Arc<AtomicU64>, tokio::task::JoinHandle<()>)> {
    let frames = bus.subscriber(COLOR_IMAGE, Buffering::Latest).await?;
    let count = Arc::new(AtomicU64::new(0));
    let counter = count.clone();
    let task = tokio::spawn(async move {
        while frames.recv().await.is_some() {
            counter.fetch_add(1, Ordering::Relaxed);
        }
    });
    Ok((count, task))
}

impl LoadBench {
    /// Runs the graph, samples it, prints the report.
    pub async fn execute(self, progress: &mut dyn FnMut(usize, usize)) -> anyhow::Result<()> {
        anyhow::ensure!(self.minutes > 0.0 && self.rate_hz > 0.0 && self.sample_s > 0.0, "flags must be positive");
        let layout = KeyLayout::parse(&self.key_layout, 0).map_err(|e| anyhow::anyhow!("--key-layout: {e}"))?;
        let graph = BenchGraph::start("load", layout, self.rate_hz).await?;
        let measured = self.measure(&graph, progress).await;
        graph.stop().await;
        crate::print_report(&measured?, self.json, print_report)
    }

    async fn measure(&self, graph: &BenchGraph, progress: &mut dyn FnMut(usize, usize)) -> anyhow::Result<LoadReport> {
        let (bus, pids) = (&graph.bus, &graph.pids);
        let (frame_count, frame_task) = count_frames(bus).await?;
        let candidates = bus.subscriber(GRASP_CANDIDATES, Buffering::Queue(256)).await?;
        let total = Duration::from_secs_f64(self.minutes * 60.0);
        let period = Duration::from_secs_f64(self.sample_s);
        let steps = (total.as_secs_f64() / self.sample_s).ceil() as usize;
        let start = Instant::now();
        let mut slow: Option<(tokio::process::Child, tokio::task::JoinHandle<()>)> = None;
        let slow_bytes = Arc::new(AtomicU64::new(0));
        let mut samples = Vec::new();
        let mut last_frames = 0;
        let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
        while start.elapsed() < total {
            if slow.is_none() && start.elapsed() >= total / 2 {
                slow = Some(self.slow_reader(graph, slow_bytes.clone())?);
            }
            let Window { sets, mut ages_ms, mut perceive_ms } = Window::until(&candidates, &mut tick).await;
            let frames_now = frame_count.load(Ordering::Relaxed);
            samples.push(Sample {
                t_s: start.elapsed().as_secs_f64(),
                slow_reader: slow.is_some(),
                camera_hz: (frames_now - last_frames) as f64 / self.sample_s,
                candidates_hz: sets as f64 / self.sample_s,
                age_p50_ms: percentile(&mut ages_ms.clone(), 0.5),
                age_p90_ms: percentile(&mut ages_ms, 0.9),
                perceive_p50_ms: percentile(&mut perceive_ms, 0.5),
                rss_mb: pids.iter().map(|(n, pid)| (n.clone(), rss_mb(*pid).unwrap_or(f64::NAN))).collect(),
            });
            last_frames = frames_now;
            progress(samples.len(), steps);
        }
        frame_task.abort();
        let slow_reader_alive = match &mut slow {
            Some((child, _)) => child.try_wait().ok().flatten().is_none(),
            None => false,
        };
        let slow_reader_cpu_s = slow.as_ref().and_then(|(c, _)| cpu_seconds(c.id()?)).unwrap_or(f64::NAN);
        if let Some((mut child, task)) = slow {
            let _ = child.start_kill();
            task.abort();
        }
        // The first sample of each half is left out: the graph warming up, the reader joining.
        let half = |with: bool| {
            let rows: Vec<&Sample> = samples.iter().filter(|s| s.slow_reader == with).skip(1).collect();
            let mean = |f: &dyn Fn(&Sample) -> f64| {
                let v: Vec<f64> = rows.iter().map(|s| f(s)).filter(|x| x.is_finite()).collect();
                v.iter().sum::<f64>() / v.len().max(1) as f64
            };
            Half {
                slow_reader: with,
                camera_hz: mean(&|s| s.camera_hz),
                candidates_hz: mean(&|s| s.candidates_hz),
                age_p50_ms: mean(&|s| s.age_p50_ms),
                perceive_p50_ms: mean(&|s| s.perceive_p50_ms),
            }
        };
        let halves = [half(false), half(true)];
        let (first, last) = (samples.first(), samples.last());
        let rss_first_last_mb = pids
            .iter()
            .enumerate()
            .map(|(i, (n, _))| {
                let at = |s: Option<&Sample>| s.map_or(f64::NAN, |s| s.rss_mb[i].1);
                (n.clone(), at(first), at(last))
            })
            .collect();
        Ok(LoadReport {
            bench: "load",
            machine: Machine::here(),
            key_layout: graph.ns.layout().name().to_owned(),
            minutes: self.minutes,
            rate_hz: self.rate_hz,
            camera_ratio: halves[1].camera_hz / halves[0].camera_hz,
            age_ratio: halves[1].age_p50_ms / halves[0].age_p50_ms,
            halves,
            rss_first_last_mb,
            slow_reader_bytes: slow_bytes.load(Ordering::Relaxed),
            slow_reader_alive,
            slow_reader_cpu_s,
            samples,
        })
    }

    /// `ugrasp echo` of the color frames, its output read `slow_bytes` every 100 ms: a
    /// subscriber in another process that cannot keep up.
    fn slow_reader(
        &self,
        graph: &BenchGraph,
        taken: Arc<AtomicU64>,
    ) -> anyhow::Result<(tokio::process::Child, tokio::task::JoinHandle<()>)> {
        let ns = &graph.ns;
        let mut child = tokio::process::Command::new(std::env::current_exe()?)
            .args(["echo", COLOR_IMAGE.path, "--namespace", ns.as_str(), "--key-layout", ns.layout().name()])
            .args(["--connect", &graph.connect])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .kill_on_drop(true)
            .spawn()?;
        let mut out = child.stdout.take().ok_or_else(|| anyhow::anyhow!("the slow reader has no stdout"))?;
        let chunk = self.slow_bytes.max(1);
        let task = tokio::spawn(async move {
            let mut buf = vec![0u8; chunk];
            loop {
                match out.read(&mut buf).await {
                    Ok(0) | Err(_) => break,
                    Ok(n) => taken.fetch_add(n as u64, Ordering::Relaxed),
                };
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        Ok((child, task))
    }
}

fn print_report(r: &LoadReport) {
    println!(
        "load: {:.1} min, {} key layout, camera asked for {} Hz, {} ({} cores)",
        r.minutes, r.key_layout, r.rate_hz, r.machine.cpu, r.machine.cores
    );
    for h in &r.halves {
        println!(
            "  {:<22} camera {:>5.1} Hz   candidates {:>5.2} Hz   frame age median {:>6.0} ms   perceive {:>5.0} ms",
            if h.slow_reader { "with a slow reader" } else { "alone" },
            h.camera_hz,
            h.candidates_hz,
            h.age_p50_ms,
            h.perceive_p50_ms
        );
    }
    println!("  with / without the slow reader: camera {:.2}×, frame age {:.2}×", r.camera_ratio, r.age_ratio);
    for (name, first, last) in &r.rss_first_last_mb {
        println!("  RSS {name:<11} {first:>7.1} MB → {last:>7.1} MB");
    }
    println!(
        "  slow reader: took {} bytes, used {:.1} s of CPU, {}",
        r.slow_reader_bytes,
        r.slow_reader_cpu_s,
        if r.slow_reader_alive { "still connected" } else { "gone" }
    );
}
