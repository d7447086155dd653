//! `ugrasp bench view`: what a live Foxglove viewer costs the graph. The graph on the wall clock
//! in rounds of three phases of equal length — alone; with `ugrasp view` and a Foxglove WebSocket
//! client subscribed to every channel it offers, reading all of it; with that client stalled (it
//! stops reading, as a frozen browser tab does) — with the graph's CPU time, the viewer's, the
//! camera's rate and perception's frame age in each, so "the view adds < 5 % CPU" and "a slow
//! viewer never slows the graph" are figures of one run. The rounds interleave the phases, so the
//! graph's drift over the run (what its grasp loop is doing) falls on all three alike.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio_tungstenite::tungstenite::{client::IntoClientRequest, Message};
use ugrasp_bus::{Buffering, KeyLayout};
use ugrasp_interfaces::GRASP_CANDIDATES;

use crate::load::{count_frames, cpu_seconds, percentile, BenchGraph, Window};
use crate::Machine;

/// The graph alone, with a Foxglove viewer reading everything, and with that viewer stalled, in rounds.
#[derive(Debug, Args)]
pub struct ViewBench {
    /// Length of the run (minutes), split into `rounds` × 3 equal phases.
    #[arg(long, default_value_t = 4.5)]
    pub minutes: f64,
    /// Rounds of the three phases.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// The camera's rate (Hz): the live world's.
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f64,
    /// Seconds between two samples (the first of each phase is left out as warm-up).
    #[arg(long, default_value_t = 5.0)]
    pub sample_s: f64,
    /// The graph's key layout: `ugrasp` or `ros2`.
    #[arg(long, default_value = "ugrasp")]
    pub key_layout: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One kind of phase's figures over every round, each phase's first sample left out.
#[derive(Debug, Clone, Serialize)]
struct Phase {
    /// `alone`, `viewer` or `stalled viewer`.
    phase: &'static str,
    /// Wall seconds measured.
    seconds: f64,
    /// Cores' worth of CPU the graph's processes used (CPU s per wall s).
    graph_cores: f64,
    /// And `ugrasp view`'s process.
    view_cores: f64,
    /// And this benchmark's own process: its frame and candidate subscriptions, and the
    /// Foxglove client reading everything the view sends.
    bench_cores: f64,
    /// Colour frames per second at the benchmark's own subscriber.
    camera_hz: f64,
    /// Candidate sets per second.
    candidates_hz: f64,
    /// Median age of the frame each candidate set came from, at its arrival (ms).
    age_p50_ms: f64,
    /// Messages and megabytes per second the Foxglove client read.
    client_msgs_per_s: f64,
    client_mb_per_s: f64,
}

#[derive(Debug, Serialize)]
struct ViewReport {
    bench: &'static str,
    machine: Machine,
    key_layout: String,
    minutes: f64,
    rate_hz: f64,
    rounds: usize,
    /// Channels the server offered, all subscribed to (per viewer, the mean over the rounds).
    channels: usize,
    phases: Vec<Phase>,
    /// The viewer's CPU over the graph's while the client reads everything.
    view_share: f64,
    /// The graph's own CPU with the viewer over without it.
    graph_cpu_ratio: f64,
    /// Camera rate and frame age with the reading viewer, and with the stalled one, over alone.
    camera_ratio_viewer: f64,
    camera_ratio_stalled: f64,
    age_ratio_viewer: f64,
    age_ratio_stalled: f64,
    /// The viewers' own counts at their stops, over the rounds: messages passed on, and dropped
    /// because the queue was full (the graph never waits on it).
    forwarded: Option<u64>,
    dropped: Option<u64>,
}

/// What the benchmark's Foxglove client has read.
#[derive(Default)]
struct ClientCounts {
    channels: AtomicU64,
    messages: AtomicU64,
    bytes: AtomicU64,
}

/// Foxglove's WebSocket protocol: binary frames with this first byte carry a message.
const MESSAGE_DATA: u8 = 0x01;

impl ViewBench {
    /// Runs the three phases and prints the report.
    pub async fn execute(self, progress: &mut dyn FnMut(usize, usize)) -> anyhow::Result<()> {
        anyhow::ensure!(self.minutes > 0.0 && self.rate_hz > 0.0 && self.sample_s > 0.0, "flags must be positive");
        anyhow::ensure!(self.rounds > 0, "--rounds must be at least 1");
        let phase_s = self.minutes * 60.0 / (3 * self.rounds) as f64;
        anyhow::ensure!(
            phase_s >= 2.0 * self.sample_s,
            "--minutes {} leaves {phase_s:.0} s a phase: at least two samples of --sample-s {} are needed",
            self.minutes,
            self.sample_s
        );
        let layout = KeyLayout::parse(&self.key_layout, 0).map_err(|e| anyhow::anyhow!("--key-layout: {e}"))?;
        let graph = BenchGraph::start("view", layout, self.rate_hz).await?;
        let measured = self.measure(&graph, phase_s, progress).await;
        graph.stop().await;
        crate::print_report(&measured?, self.json, print_report)
    }

    async fn measure(
        &self,
        graph: &BenchGraph,
        phase_s: f64,
        progress: &mut dyn FnMut(usize, usize),
    ) -> anyhow::Result<ViewReport> {
        let (frames, frame_task) = count_frames(&graph.bus).await?;
        let candidates = graph.bus.subscriber(GRASP_CANDIDATES, Buffering::Queue(256)).await?;
        let per_phase = (phase_s / self.sample_s).floor() as usize;
        let steps = 3 * self.rounds * per_phase;
        let mut done = 0;
        let mut totals: [Totals; 3] = Default::default();
        let counts = Arc::new(ClientCounts::default());
        let stalled = Arc::new(AtomicBool::new(false));
        let mut viewer: Option<Viewer> = None;
        let mut stops: Vec<(Option<u64>, Option<u64>)> = Vec::new();
        for _ in 0..self.rounds {
            for (kind, total) in totals.iter_mut().enumerate() {
                match kind {
                    0 => {
                        if let Some(v) = viewer.take() {
                            stops.push(v.stop().await);
                        }
                    }
                    1 => {
                        stalled.store(false, Ordering::Relaxed);
                        viewer = Some(Viewer::start(graph, counts.clone(), stalled.clone()).await?);
                    }
                    _ => stalled.store(true, Ordering::Relaxed),
                }
                let period = Duration::from_secs_f64(self.sample_s);
                let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
                // The first sample warms up: the viewer subscribing, the client's reading stopping.
                let _ = Window::until(&candidates, &mut tick).await;
                done += 1;
                progress(done, steps);
                let start = Instant::now();
                let (cpu0, view0, own0) = (graph.cpu_s(), viewer.as_ref().map_or(0.0, Viewer::cpu_s), own_cpu_s());
                let (frames0, msgs0, bytes0) = (
                    frames.load(Ordering::Relaxed),
                    counts.messages.load(Ordering::Relaxed),
                    counts.bytes.load(Ordering::Relaxed),
                );
                for _ in 1..per_phase {
                    let w = Window::until(&candidates, &mut tick).await;
                    total.sets += w.sets;
                    total.ages_ms.extend(w.ages_ms);
                    done += 1;
                    progress(done, steps);
                }
                total.seconds += start.elapsed().as_secs_f64();
                total.graph_cpu_s += graph.cpu_s() - cpu0;
                total.view_cpu_s += viewer.as_ref().map_or(0.0, Viewer::cpu_s) - view0;
                total.bench_cpu_s += own_cpu_s() - own0;
                total.frames += frames.load(Ordering::Relaxed) - frames0;
                total.messages += counts.messages.load(Ordering::Relaxed) - msgs0;
                total.bytes += counts.bytes.load(Ordering::Relaxed) - bytes0;
            }
        }
        if let Some(v) = viewer.take() {
            stops.push(v.stop().await);
        }
        frame_task.abort();
        // Each viewer's own count at its stop, summed; unknown if any went unsaid.
        let forwarded = stops.iter().map(|s| s.0).sum::<Option<u64>>();
        let dropped = stops.iter().map(|s| s.1).sum::<Option<u64>>();
        let phases: Vec<Phase> =
            totals.into_iter().zip(["alone", "viewer", "stalled viewer"]).map(|(t, name)| t.phase(name)).collect();
        let [alone, reading, stalled] = [&phases[0], &phases[1], &phases[2]];
        Ok(ViewReport {
            bench: "view",
            machine: Machine::here(),
            key_layout: graph.ns.layout().name().to_owned(),
            minutes: self.minutes,
            rate_hz: self.rate_hz,
            rounds: self.rounds,
            channels: (counts.channels.load(Ordering::Relaxed) as usize) / self.rounds,
            view_share: reading.view_cores / reading.graph_cores,
            graph_cpu_ratio: reading.graph_cores / alone.graph_cores,
            camera_ratio_viewer: reading.camera_hz / alone.camera_hz,
            camera_ratio_stalled: stalled.camera_hz / alone.camera_hz,
            age_ratio_viewer: reading.age_p50_ms / alone.age_p50_ms,
            age_ratio_stalled: stalled.age_p50_ms / alone.age_p50_ms,
            forwarded,
            dropped,
            phases,
        })
    }
}

/// One kind of phase summed over the rounds.
#[derive(Default)]
struct Totals {
    seconds: f64,
    graph_cpu_s: f64,
    view_cpu_s: f64,
    bench_cpu_s: f64,
    frames: u64,
    sets: u64,
    ages_ms: Vec<f64>,
    messages: u64,
    bytes: u64,
}

impl Totals {
    fn phase(mut self, phase: &'static str) -> Phase {
        let per_s = |n: u64| n as f64 / self.seconds;
        Phase {
            phase,
            seconds: self.seconds,
            graph_cores: self.graph_cpu_s / self.seconds,
            view_cores: self.view_cpu_s / self.seconds,
            bench_cores: self.bench_cpu_s / self.seconds,
            camera_hz: per_s(self.frames),
            candidates_hz: per_s(self.sets),
            age_p50_ms: percentile(&mut self.ages_ms, 0.5),
            client_msgs_per_s: per_s(self.messages),
            client_mb_per_s: per_s(self.bytes) / 1e6,
        }
    }
}

/// `ugrasp view` in its own process, and a Foxglove WebSocket client of the benchmark's own on it.
struct Viewer {
    child: tokio::process::Child,
    lines: tokio::io::Lines<BufReader<tokio::process::ChildStdout>>,
    client: tokio::task::JoinHandle<anyhow::Result<()>>,
}

impl Viewer {
    /// Starts the viewer on a free port, connects the client and waits for its first message.
    async fn start(graph: &BenchGraph, counts: Arc<ClientCounts>, stalled: Arc<AtomicBool>) -> anyhow::Result<Self> {
        let mut child = tokio::process::Command::new(std::env::current_exe()?)
            .args(["view", "--port", "0", "--namespace", graph.ns.as_str(), "--key-layout", graph.ns.layout().name()])
            .args(["--connect", &graph.connect])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .kill_on_drop(true)
            .spawn()?;
        let stdout = child.stdout.take().ok_or_else(|| anyhow::anyhow!("`ugrasp view` has no stdout"))?;
        let mut lines = BufReader::new(stdout).lines();
        let ready = tokio::time::timeout(Duration::from_secs(60), lines.next_line())
            .await
            .map_err(|_| anyhow::anyhow!("`ugrasp view` said nothing in 60 s"))??
            .ok_or_else(|| anyhow::anyhow!("`ugrasp view` exited before serving"))?;
        let url = ready
            .split_whitespace()
            .find(|w| w.starts_with("ws://"))
            .map(|w| w.trim_end_matches([':', ';']).to_owned())
            .ok_or_else(|| anyhow::anyhow!("no ws:// address in `ugrasp view`'s first line: {ready}"))?;
        let client = tokio::spawn(read_everything(url, counts.clone(), stalled));
        let deadline = Instant::now() + Duration::from_secs(60);
        while counts.messages.load(Ordering::Relaxed) == 0 {
            anyhow::ensure!(Instant::now() < deadline, "the Foxglove client got no message from `ugrasp view` in 60 s");
            if client.is_finished() {
                return Err(client.await?.err().unwrap_or_else(|| anyhow::anyhow!("the Foxglove client ended")));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Ok(Self { child, lines, client })
    }

    fn cpu_s(&self) -> f64 {
        self.child.id().and_then(cpu_seconds).unwrap_or(f64::NAN)
    }

    /// Stops the viewer as Ctrl-C does and reads its own count: (passed on, dropped).
    async fn stop(mut self) -> (Option<u64>, Option<u64>) {
        self.client.abort();
        if let Some(pid) = self.child.id() {
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGINT);
        }
        let mut counts = (None, None);
        let read = async {
            while let Ok(Some(line)) = self.lines.next_line().await {
                // "[view] done: N messages passed on, M dropped (…), K channels"
                if let Some(rest) = line.strip_prefix("[view] done: ") {
                    let numbers: Vec<u64> =
                        rest.split(|c: char| !c.is_ascii_digit()).filter_map(|t| t.parse().ok()).collect();
                    counts = (numbers.first().copied(), numbers.get(1).copied());
                }
            }
        };
        let _ = tokio::time::timeout(Duration::from_secs(20), read).await;
        let _ = self.child.kill().await;
        counts
    }
}

/// CPU time (s) this process has used so far.
fn own_cpu_s() -> f64 {
    cpu_seconds(std::process::id()).unwrap_or(f64::NAN)
}

/// A Foxglove WebSocket client that subscribes to every channel the server advertises and reads
/// every message, until `stalled`: then it stops reading and holds the connection open.
async fn read_everything(url: String, counts: Arc<ClientCounts>, stalled: Arc<AtomicBool>) -> anyhow::Result<()> {
    let mut request = url.as_str().into_client_request()?;
    // The SDK's servers speak the protocol's v1 as `foxglove.sdk.v1`; the app offers both names.
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1, foxglove.websocket.v1".parse()?);
    let (socket, _) = tokio_tungstenite::connect_async(request).await.map_err(|e| anyhow::anyhow!("{url}: {e}"))?;
    let (mut write, mut read) = socket.split();
    let mut next_id = 1u64;
    loop {
        if stalled.load(Ordering::Relaxed) {
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        }
        let Some(message) = read.next().await else { return Ok(()) };
        match message.map_err(|e| anyhow::anyhow!("{url}: {e}"))? {
            Message::Text(text) => {
                let value: serde_json::Value = serde_json::from_str(text.as_str())?;
                if value["op"] != "advertise" {
                    continue;
                }
                let subscriptions: Vec<serde_json::Value> = value["channels"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|c| c["id"].as_u64())
                    .map(|channel| {
                        next_id += 1;
                        serde_json::json!({ "id": next_id, "channelId": channel })
                    })
                    .collect();
                counts.channels.fetch_add(subscriptions.len() as u64, Ordering::Relaxed);
                let subscribe = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
                write.send(Message::text(subscribe.to_string())).await?;
            }
            Message::Binary(data) if data.first() == Some(&MESSAGE_DATA) => {
                counts.messages.fetch_add(1, Ordering::Relaxed);
                counts.bytes.fetch_add(data.len() as u64, Ordering::Relaxed);
            }
            _ => {}
        }
    }
}

fn print_report(r: &ViewReport) {
    println!(
        "view: {:.1} min in {} rounds, {} key layout, camera asked for {} Hz, {} channels, {}",
        r.minutes,
        r.rounds,
        r.key_layout,
        r.rate_hz,
        r.channels,
        r.machine.describe()
    );
    for p in &r.phases {
        println!(
            "  {:<15} graph {:>4.2} cores   view {:>4.2}   bench and client {:>4.2}   camera {:>5.1} Hz   \
             candidates {:>5.2} Hz   frame age {:>5.0} ms   client {:>6.1} msg/s {:>5.1} MB/s",
            p.phase,
            p.graph_cores,
            p.view_cores,
            p.bench_cores,
            p.camera_hz,
            p.candidates_hz,
            p.age_p50_ms,
            p.client_msgs_per_s,
            p.client_mb_per_s
        );
    }
    println!(
        "  the view's CPU is {:.1} % of the graph's; the graph's own CPU with it {:.2}×; camera {:.2}× (viewer), \
         {:.2}× (stalled); frame age {:.2}×, {:.2}×",
        100.0 * r.view_share,
        r.graph_cpu_ratio,
        r.camera_ratio_viewer,
        r.camera_ratio_stalled,
        r.age_ratio_viewer,
        r.age_ratio_stalled
    );
    if let (Some(f), Some(d)) = (r.forwarded, r.dropped) {
        println!("  the view passed on {f} messages and dropped {d} (its queue full: the graph does not wait)");
    }
}
