//! The `ugrasp` command: launch graphs, run nodes, and look into a running graph.

pub mod commands;
pub mod logging;

use clap::{Parser, Subcommand};
use commands::data::{LabelArgs, SynthArgs};
use commands::eval::{AgreementArgs, EvalArgs};
use commands::fuzz::FuzzArgs;
use commands::introspect::{CallArgs, EchoArgs, HzArgs, NodesArgs, PubArgs, TopicsArgs};
use commands::launch::LaunchArgs;
use commands::mesh::MeshArgs;
use commands::model::ModelArgs;
use commands::node::{NodeCommand, RouterCommand};
use commands::record::{InfoArgs, RecordArgs, ReplayArgs};
use commands::security::SecurityArgs;
use commands::train::TrainArgs;
use commands::view::ViewArgs;
use ugrasp_bench::BenchArgs;

/// ugrasp: RGB-D grasping for the Kinova Jaco, distributed over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "ugrasp", version, about, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start a graph from a launch file (e.g. launch/sim.toml).
    Launch(LaunchArgs),
    /// Run one node in this process.
    Node(NodeCommand),
    /// Run a Zenoh router for graphs that span processes or machines.
    Router(RouterCommand),
    /// List live nodes and their status.
    Nodes(NodesArgs),
    /// List keys carrying data, with type, rate and bandwidth.
    Topics(TopicsArgs),
    /// Print the messages on a key, decoded.
    Echo(EchoArgs),
    /// Print the publication rate of a key.
    Hz(HzArgs),
    /// Publish a message on a topic: `ugrasp pub planner/gripper_command '{"position": 0.1}'`.
    Pub(PubArgs),
    /// Call a service: `ugrasp call arm/reset`, `ugrasp call --list`.
    Call(CallArgs),
    /// Record topics to an MCAP file (Foxglove and ROS 2 tools read it).
    Record(RecordArgs),
    /// Publish a recording with its timing, or feed it through a node offline and compare.
    Replay(ReplayArgs),
    /// Print what a recording holds: channels, types, counts, rates, duration.
    Info(InfoArgs),
    /// Serve the running graph live to Foxglove: every topic, candidates drawn on the image.
    View(ViewArgs),
    /// Render a synthetic dataset from the simulated world (labels, judged rectangles).
    Synth(SynthArgs),
    /// Label a dataset with the paper's rule and draw the labels over each image.
    Label(LabelArgs),
    /// Check a mesh file (OBJ, STL) as the world loads it: size, volume, convex pieces, a picture.
    Mesh(MeshArgs),
    /// Train UG-Net V3 (or a variant) on a dataset: the paper's losses and two steps.
    Train(TrainArgs),
    /// Score trained models on a dataset: top-1 rectangle accuracy (the paper's dataset metric).
    Eval(EvalArgs),
    /// The world's two verdicts on the same grasps: physics (rapier3d) against the geometric
    /// judge, as an agreement table.
    Agreement(AgreementArgs),
    /// Send malformed and hostile payloads to every key and service of a running graph; fail if
    /// a node is lost.
    Fuzz(FuzzArgs),
    /// Measure speed: `ugrasp bench normals|ik|perception|world|synth [--json]`.
    Bench(BenchArgs),
    /// Inspect the networks: `ugrasp model info`.
    Model(ModelArgs),
    /// Keys and certificates of a secured graph: `ugrasp security create-keystore DIR`.
    Security(SecurityArgs),
}

impl Command {
    /// Runs the subcommand.
    pub async fn execute(self) -> anyhow::Result<()> {
        match self {
            Command::Launch(c) => c.execute().await,
            Command::Node(c) => c.execute().await,
            Command::Router(c) => c.execute().await,
            Command::Nodes(c) => c.execute().await,
            Command::Topics(c) => c.execute().await,
            Command::Echo(c) => c.execute().await,
            Command::Hz(c) => c.execute().await,
            Command::Pub(c) => c.execute().await,
            Command::Call(c) => c.execute().await,
            Command::Record(c) => c.execute().await,
            Command::Replay(c) => c.execute().await,
            Command::Info(c) => c.execute(),
            Command::View(c) => c.execute().await,
            Command::Synth(c) => c.execute(),
            Command::Label(c) => c.execute(),
            Command::Mesh(c) => c.execute(),
            Command::Train(c) => c.execute(),
            Command::Eval(c) => c.execute().await,
            Command::Agreement(c) => c.execute(),
            Command::Fuzz(c) => c.execute().await,
            Command::Bench(c) => {
                let mut bars = commands::data::StageBars::default();
                let result = c.execute(&mut |done, total| bars.bar("bench", total).set_position(done as u64)).await;
                bars.finish();
                result
            }
            Command::Model(c) => c.execute(),
            Command::Security(c) => c.execute(),
        }
    }
}
