//! Perception node: color + depth frames → UG-Net V3 → ranked grasp candidates.
//!
//! It pairs the newest color and depth frames by stamp, always works on the newest pair (a
//! frame that arrives while the network runs replaces the one waiting, never queues), checks
//! each pair (sizes, encodings, depth present) and refuses bad ones with a reason and a count,
//! and publishes the grasps of each good pair with the time from the frame's arrival to
//! publication. With `publish_maps`, it also publishes the Q heat map and the object mask.
//! publication. With `publish_maps`, it also publishes the Q heat map and the object mask.
//!
//! Use: `ugrasp node perception --param post.border=5`, or a launch file's `kind =
//! "perception"`; the core (`Pairing`, `Source`) runs without a bus, as offline replay does.

mod core;
mod detector;
mod oracle;

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use tracing::{info, warn};
use ugrasp_bus::{Buffering, NodeContext, NodeParams};
use ugrasp_interfaces::{
    CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_CANDIDATES, MASK_IMAGE, OBJECT_MASK, QUALITY_IMAGE,
};
use ugrasp_model::{Config, PostParams, Variant};
use ugrasp_msgs::{GraspCandidates, Time};

pub use core::{Found, Input, Next, Pair, Pairing, Source};
pub use detector::{check_pair, map_image, to_candidate, Detection, Detector, StageTimes, Weights};
pub use oracle::oracle_candidates;

/// The `weights` value that asks for untrained random weights.
pub const RANDOM: &str = "random";

/// The `weights` value that asks for the oracle (the paper's labels of the world's true object
/// mask; simulation only).
pub const ORACLE: &str = "oracle";

/// The `weights` value that asks for the oracle on what the fingers reach (the labels of
/// `ugrasp train --labels reach` on the world's true mask and the sensor's depth).
pub const ORACLE_REACH: &str = "oracle-reach";

/// Whether a `weights` value names an oracle rather than a file.
pub fn is_oracle(weights: &str) -> bool {
    weights == ORACLE || weights == ORACLE_REACH
}

/// Parameters of the perception node.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Largest stamp difference between a color and a depth frame of one pair (s).
    pub pair_tolerance_s: f64,
    /// Trained weights (safetensors, with its .json beside it; a relative path is also looked
    /// for above the working directory and the program), `random` for untrained random weights,
    /// or `oracle` for the paper's labels of the simulated world's true object mask.
    pub weights: String,
    /// Variant of the random network (`weights = "random"`).
    pub variant: Variant,
    /// Input side of the random network (px, a multiple of 16).
    pub input_size: usize,
    /// Seed of the random weights.
    pub seed: u64,
    /// How the network's maps become candidates (`post.top_k`, `post.threshold`,
    /// `post.border`, …: `ugrasp_model::PostParams`, its defaults GG-CNN's but where measured).
    pub post: PostParams,
    /// Also publish the Q heat map and the mask for viewing.
    pub publish_maps: bool,
    /// Where the network runs: `auto` (the first GPU of a CUDA build, else the CPU), `cpu`,
    /// `cuda` or `cuda:N`.
    pub device: String,
    /// Extra time each frame takes (ms): a slower machine or network, for tests of timing.
    pub extra_latency_ms: u64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            pair_tolerance_s: 0.02,
            weights: ugrasp_model::DEFAULT_MODEL.into(),
            variant: Variant::Full,
            input_size: 336,
            seed: 2026,
            post: PostParams::default(),
            publish_maps: false,
            device: "auto".into(),
            extra_latency_ms: 0,
        }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pair_tolerance_s >= 0.0,
            "pair_tolerance_s must not be negative, got {}",
            self.pair_tolerance_s
        );
        anyhow::ensure!(
            self.input_size >= 16 && self.input_size.is_multiple_of(16),
            "input_size must be a positive multiple of 16, got {}",
            self.input_size
        );
        self.post.validate().map_err(|e| anyhow::anyhow!(e.named(&format!("post.{}", e.field))))?;
        ugrasp_model::DeviceChoice::parse(&self.device)?.check(&self.device)?;
        if self.weights != RANDOM && !is_oracle(&self.weights) {
            anyhow::ensure!(
                ugrasp_model::find_file(std::path::Path::new(&self.weights)).is_some(),
                "weights file {} not found (from the working directory, its parents or the program's); \
                 pass --param weights=FILE, or weights=random for untrained random weights",
                self.weights
            );
        }
        Ok(())
    }
}

impl Params {
    /// The weights these parameters name.
    pub fn weights(&self) -> Weights {
        if self.weights == RANDOM {
            Weights::Random {
                config: Config { input_size: self.input_size, ..Config::paper(self.variant) },
                seed: self.seed,
            }
        } else {
            let path = PathBuf::from(&self.weights);
            Weights::File(ugrasp_model::find_file(&path).unwrap_or(path))
        }
    }

    /// Opens the device these parameters name.
    pub fn open_device(&self) -> anyhow::Result<candle_core::Device> {
        Ok(ugrasp_model::open_device(&self.device)?)
    }

    /// What makes the candidates: the oracle, or the network these parameters name, loaded.
    pub fn source(&self) -> anyhow::Result<Source> {
        Ok(if is_oracle(&self.weights) {
            Source::Oracle { reach: self.weights == ORACLE_REACH }
        } else {
            Source::Network(Arc::new(Detector::new(&self.weights(), self.post(), self.open_device()?)?))
        })
    }

    /// The post-processing these parameters give.
    pub fn post(&self) -> PostParams {
        self.post
    }
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let source = params.source()?;
    match &source {
        Source::Oracle { reach } => {
            let labels = if *reach { "the labels on what the fingers reach" } else { "the paper's labels" };
            info!("perception runs the ORACLE: {labels} of the world's true object mask, not a network")
        }
        Source::Network(detector) => {
            let on = ugrasp_model::device_name(detector.device());
            if detector.untrained {
                warn!("*** perception runs UNTRAINED random weights ({}) on {on}: its grasps are meaningless. Drop weights=random, or pass --param weights=FILE. ***", detector.model);
            } else {
                info!("perception runs {} on {on}", detector.model);
            }
        }
    }
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let colors = ctx.bus.subscriber(COLOR_IMAGE, Buffering::Latest).await?;
    let depths = ctx.bus.subscriber(DEPTH_IMAGE, Buffering::Latest).await?;
    let masks =
        if source.needs_mask() { Some(ctx.bus.subscriber(OBJECT_MASK, Buffering::Latest).await?) } else { None };
    let candidates = ctx.bus.publisher(GRASP_CANDIDATES).await?;
    let maps = if params.publish_maps {
        Some((ctx.bus.publisher(QUALITY_IMAGE).await?, ctx.bus.publisher(MASK_IMAGE).await?))
    } else {
        None
    };
    let mut pairing = Pairing::new(params.pair_tolerance_s, source.needs_mask());
    let stats = ctx.bus.stats().clone();
    let mut refusals = ugrasp_bus::Throttle::new(std::time::Duration::from_secs(5));
    let extra = std::time::Duration::from_millis(params.extra_latency_ms);
    loop {
        let next_mask = async {
            match &masks {
                Some(m) => m.recv().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(c) = colors.recv() => pairing.push(Input::Color(c.msg, c.arrived)),
            Some(d) = depths.recv() => pairing.push(Input::Depth(d.msg, d.arrived)),
            Some(i) = infos.recv() => pairing.push(Input::Info(i.msg)),
            Some(m) = next_mask => pairing.push(Input::Mask(m.msg)),
        }
        let pair = match pairing.take_pair() {
            Next::Wait => continue,
            Next::BeforeCameraInfo => {
                stats.add("frames_before_camera_info", 1);
                continue;
            }
            Next::Ready(pair) => pair,
            Next::Refused { stamp, reason } => {
                refuse(&mut refusals, &stats, stamp, &reason);
                continue;
            }
        };
        // The network is long, CPU-bound work: off the async workers. Frames that arrive
        // meanwhile replace each other in the subscribers' one-slot buffers.
        let (worker, header, arrived) = (source.clone(), pair.color.header.clone(), pair.arrived);
        let result = tokio::task::spawn_blocking(move || {
            let result = worker.process(&pair);
            std::thread::sleep(extra);
            result
        })
        .await?;
        let found = match result {
            Ok(found) => found,
            Err(reason) => {
                refuse(&mut refusals, &stats, header.stamp, &reason);
                continue;
            }
        };
        let msg = GraspCandidates {
            header: header.clone(),
            candidates: found.candidates,
            planning_time: ugrasp_msgs::Duration::from_std(arrived.elapsed()),
            model: source.model().to_owned(),
        };
        if let Err(e) = candidates.put(&msg).await {
            warn!("{e}");
        }
        stats.add("frames", 1);
        stats.set("planning_ms", arrived.elapsed().as_millis() as u64);
        let Some(detection) = found.detection else { continue };
        stats.set("network_ms", detection.times.network.as_millis() as u64);
        if let Some((quality, mask)) = &maps {
            let n = detection.maps.size;
            let sent = async {
                quality.put(&map_image(header.clone(), &detection.maps.q, n)).await?;
                match &detection.maps.mask {
                    Some(m) => mask.put(&map_image(header.clone(), m, n)).await,
                    None => Ok(()),
                }
            };
            if let Err(e) = sent.await {
                warn!("{e}");
            }
        }
    }
    Ok(ctx)
}

/// Counts a refused frame and logs it, throttled.
fn refuse(refusals: &mut ugrasp_bus::Throttle, stats: &ugrasp_bus::NodeStats, stamp: Time, reason: &str) {
    if let Some(line) = refusals.pass(reason, format!("refused frame at {:.3}: {reason}", stamp.as_secs_f64())) {
        warn!("{line}");
    }
    stats.count_rejected(format!("'{}' frame at {:.3}: {reason}", COLOR_IMAGE.path, stamp.as_secs_f64()));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_device_parameter_is_checked_before_the_node_starts() {
        let with = |device: &str| -> anyhow::Result<Params> {
            let p: Params = ugrasp_bus::parse_params(&[format!("device={device}")])?;
            p.validate()?;
            Ok(p)
        };
        assert_eq!(Params::default().device, "auto");
        assert!(with("cpu").unwrap().open_device().unwrap().is_cpu());
        assert!(with("auto").is_ok());
        // Post-processing that cannot work is refused before the node starts, named as a parameter.
        let sigma: Params = ugrasp_bus::parse_params(&["post.q_sigma=inf".into()]).unwrap();
        let e = sigma.validate().unwrap_err().to_string();
        assert!(e.starts_with("post.q_sigma: inf is not a σ"), "{e}");
        let unknown = with("tpu").unwrap_err().to_string();
        assert!(unknown.contains("unknown device 'tpu'"), "{unknown}");
        if !candle_core::utils::cuda_is_available() {
            let gpu = with("cuda:0").unwrap_err().to_string();
            assert!(gpu.contains("--features cuda"), "{gpu}");
        }
    }

    #[test]
    fn an_unset_width_over_q_follows_the_models_width_head_and_a_set_one_stands() {
        let dir = tempfile::tempdir().unwrap();
        let divides = |head: ugrasp_model::WidthHead, param: &[&str]| -> Option<bool> {
            let config = Config { input_size: 32, base_channels: 2, width_head: head, ..Config::paper(Variant::Full) };
            let path = dir.path().join("model.safetensors");
            let tensors = ugrasp_model::random_weights(&config, 1, &candle_core::Device::Cpu).unwrap();
            ugrasp_model::save(&path, &config, &tensors).unwrap();
            let mut args = vec![format!("weights={}", path.display()), "device=cpu".into()];
            args.extend(param.iter().map(|p| p.to_string()));
            let params: Params = ugrasp_bus::parse_params(&args).unwrap();
            match params.source().unwrap() {
                Source::Network(detector) => detector.post.width_over_q,
                Source::Oracle { .. } => panic!("a network was asked for"),
            }
        };
        use ugrasp_model::WidthHead::{Opening, QTimesOpening};
        assert_eq!(divides(QTimesOpening, &[]), Some(true));
        assert_eq!(divides(Opening, &[]), Some(false));
        assert_eq!(divides(Opening, &["post.width_over_q=true"]), Some(true));
        assert_eq!(divides(QTimesOpening, &["post.width_over_q=false"]), Some(false));
        // The old flat spelling is refused, naming the key.
        let flat = ugrasp_bus::parse_params::<Params>(&["width_over_q=true".into()]).unwrap_err().to_string();
        assert!(flat.contains("width_over_q"), "{flat}");
    }
}
