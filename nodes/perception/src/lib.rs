//! Perception node: color + depth frames → UG-Net V3 → ranked grasp candidates.
//!
//! It pairs the newest color and depth frames by stamp, always works on the newest pair (a
//! frame that arrives while the network runs replaces the one waiting, never queues), checks
//! each pair (sizes, encodings, depth present) and refuses bad ones with a reason and a count,
//! and publishes the grasps of each good pair with the time from the frame's arrival to
//! publication. With `publish_maps`, it also publishes the Q heat map and the object mask.

mod detector;
mod oracle;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use serde::Deserialize;
use tracing::{info, warn};
use ugrasp_bus::{
    Buffering, NodeContext, NodeParams, CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_CANDIDATES, MASK_IMAGE,
    OBJECT_MASK, QUALITY_IMAGE,
};
use ugrasp_model::{Config, PostParams, Variant};
use ugrasp_msgs::{encodings, CameraInfo, GraspCandidates, Image, Time};

pub use detector::{map_image, to_candidate, Detection, Detector, StageTimes, Weights};
pub use oracle::oracle_candidates;

/// The `weights` value that asks for untrained random weights.
pub const RANDOM: &str = "random";

/// The `weights` value that asks for the oracle (the paper's labels of the world's true object
/// mask; simulation only).
pub const ORACLE: &str = "oracle";

/// The node kind.
pub const KIND: &str = "perception";

/// Parameters of the perception node.
#[derive(Debug, Clone, Deserialize)]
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
    /// Most candidates published per frame.
    pub top_k: usize,
    /// Peaks must exceed this quality.
    pub threshold: f32,
    /// Smallest distance between candidates (network input px).
    pub min_distance: usize,
    /// Also publish the Q heat map and the mask for viewing.
    pub publish_maps: bool,
    /// Zero Q where the sensor has no depth; off, grasps on holes use the network's depth.
    pub zero_q_on_holes: bool,
    /// Where the network runs: `auto` (the first GPU of a CUDA build, else the CPU), `cpu`,
    /// `cuda` or `cuda:N`.
    pub device: String,
    /// Extra time each frame takes (ms): a slower machine or network, for tests of timing.
    pub extra_latency_ms: u64,
}

impl Default for Params {
    fn default() -> Self {
        let post = PostParams::default();
        Self {
            pair_tolerance_s: 0.02,
            weights: ugrasp_model::DEFAULT_MODEL.into(),
            variant: Variant::Full,
            input_size: 336,
            seed: 2026,
            top_k: post.top_k,
            threshold: post.threshold,
            min_distance: post.min_distance,
            publish_maps: false,
            zero_q_on_holes: post.zero_q_on_holes,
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
        anyhow::ensure!(self.top_k >= 1, "top_k must be at least 1");
        ugrasp_model::DeviceChoice::parse(&self.device)?.check(&self.device)?;
        if self.weights != RANDOM && self.weights != ORACLE {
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

    /// The post-processing these parameters give.
    pub fn post(&self) -> PostParams {
        PostParams {
            top_k: self.top_k,
            threshold: self.threshold,
            min_distance: self.min_distance,
            zero_q_on_holes: self.zero_q_on_holes,
            ..PostParams::default()
        }
    }
}

/// Why a color/depth pair cannot be used.
pub fn check_pair(color: &Image, depth: &Image) -> Result<(), String> {
    color.validate().map_err(|e| format!("color: {e}"))?;
    depth.validate().map_err(|e| format!("depth: {e}"))?;
    if ![encodings::RGB8, encodings::BGR8].contains(&color.encoding.as_str()) {
        return Err(format!("color encoding '{}' is not rgb8 or bgr8", color.encoding));
    }
    if (color.width, color.height) != (depth.width, depth.height) {
        return Err(format!("color is {}×{} but depth is {}×{}", color.width, color.height, depth.width, depth.height));
    }
    let any_depth = match depth.encoding.as_str() {
        encodings::DEPTH_32FC1 => depth.data.chunks_exact(4).any(|b| {
            let d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            d.is_finite() && d > 0.0
        }),
        encodings::DEPTH_16UC1 => depth.data.chunks_exact(2).any(|b| u16::from_le_bytes([b[0], b[1]]) > 0),
        other => return Err(format!("depth encoding '{other}' is not 32FC1 or 16UC1")),
    };
    if !any_depth {
        return Err("every depth pixel is missing".into());
    }
    Ok(())
}

fn stamps_close(a: Time, b: Time, tolerance_s: f64) -> bool {
    (a.as_secs_f64() - b.as_secs_f64()).abs() <= tolerance_s
}

/// What makes the candidates: the network, or the oracle on the world's true mask.
enum Source {
    Network(Arc<Detector>),
    Oracle,
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let source = if params.weights == ORACLE {
        info!("perception runs the ORACLE: the paper's labels of the world's true object mask, not a network");
        Source::Oracle
    } else {
        let detector = Arc::new(Detector::new(&params.weights(), params.post(), params.open_device()?)?);
        let on = ugrasp_model::device_name(detector.device());
        if detector.untrained {
            warn!("*** perception runs UNTRAINED random weights ({}) on {on}: its grasps are meaningless. Drop weights=random, or pass --param weights=FILE. ***", detector.model);
        } else {
            info!("perception runs {} on {on}", detector.model);
        }
        Source::Network(detector)
    };
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let colors = ctx.bus.subscriber(COLOR_IMAGE, Buffering::Latest).await?;
    let depths = ctx.bus.subscriber(DEPTH_IMAGE, Buffering::Latest).await?;
    let masks = match source {
        Source::Oracle => Some(ctx.bus.subscriber(OBJECT_MASK, Buffering::Latest).await?),
        Source::Network(_) => None,
    };
    let candidates = ctx.bus.publisher(GRASP_CANDIDATES).await?;
    let maps = if params.publish_maps {
        Some((ctx.bus.publisher(QUALITY_IMAGE).await?, ctx.bus.publisher(MASK_IMAGE).await?))
    } else {
        None
    };
    // The newest frame of each stream and when it arrived.
    let mut color: Option<(Image, Instant)> = None;
    let mut depth: Option<(Image, Instant)> = None;
    let mut mask: Option<Image> = None;
    let mut info: Option<CameraInfo> = None;
    let stats = ctx.bus.stats().clone();
    let mut refusals = ugrasp_bus::Throttle::new(std::time::Duration::from_secs(5));
    loop {
        let next_mask = async {
            match &masks {
                Some(m) => m.recv().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(c) = colors.recv() => color = Some((c.msg, c.arrived)),
            Some(d) = depths.recv() => depth = Some((d.msg, d.arrived)),
            Some(i) = infos.recv() => info = Some(i.msg),
            Some(m) = next_mask => mask = Some(m.msg),
        }
        let (Some((c, c_at)), Some((d, d_at))) = (&color, &depth) else { continue };
        if !stamps_close(c.header.stamp, d.header.stamp, params.pair_tolerance_s) {
            continue;
        }
        // The oracle waits for the mask of the same frame.
        if matches!(source, Source::Oracle) && mask.as_ref().is_none_or(|m| m.header.stamp != c.header.stamp) {
            continue;
        }
        // Normal at start-up, before the first camera info: not an error.
        let Some(camera) = info.clone() else {
            stats.add("frames_before_camera_info", 1);
            (color, depth) = (None, None);
            continue;
        };
        let arrived = (*c_at).max(*d_at);
        let (Some((c, _)), Some((d, _))) = (color.take(), depth.take()) else { continue };
        let extra = std::time::Duration::from_millis(params.extra_latency_ms);
        let (result, model) = match &source {
            Source::Oracle => {
                let m = mask.take().expect("checked above");
                let found = check_pair(&c, &d).and_then(|()| oracle_candidates(&m, &d, &camera));
                (found.map(|c| (c, None)), ORACLE.to_owned())
            }
            Source::Network(detector) => {
                // The network is long, CPU-bound work: off the async workers. Frames that
                // arrive meanwhile replace each other in the subscribers' one-slot buffers.
                let (det, color) = (detector.clone(), c.clone());
                let result = tokio::task::spawn_blocking(move || {
                    let result = det.detect(&color, &d, &camera);
                    std::thread::sleep(extra);
                    result
                })
                .await?;
                (result.map(|d| (d.grasps.iter().map(to_candidate).collect(), Some(d))), detector.model.clone())
            }
        };
        match result {
            Ok((found, detection)) => {
                let msg = GraspCandidates {
                    header: c.header.clone(),
                    candidates: found,
                    planning_time: ugrasp_msgs::Duration::from_std(arrived.elapsed()),
                    model,
                };
                if let Err(e) = candidates.put(&msg).await {
                    warn!("{e}");
                }
                stats.add("frames", 1);
                stats.set("planning_ms", arrived.elapsed().as_millis() as u64);
                let Some(detection) = detection else { continue };
                stats.set("network_ms", detection.times.network.as_millis() as u64);
                if let Some((quality, mask)) = &maps {
                    let n = detection.maps.size;
                    let sent = async {
                        quality.put(&map_image(c.header.clone(), &detection.maps.q, n)).await?;
                        match &detection.maps.mask {
                            Some(m) => mask.put(&map_image(c.header.clone(), m, n)).await,
                            None => Ok(()),
                        }
                    };
                    if let Err(e) = sent.await {
                        warn!("{e}");
                    }
                }
            }
            Err(reason) => {
                if let Some(line) =
                    refusals.pass(&reason, format!("refused frame at {:.3}: {reason}", c.header.stamp.as_secs_f64()))
                {
                    warn!("{line}");
                }
                stats.count_rejected(format!(
                    "'{}' frame at {:.3}: {reason}",
                    COLOR_IMAGE.path,
                    c.header.stamp.as_secs_f64()
                ));
            }
        }
    }
    Ok(ctx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::Header;

    #[test]
    fn bad_pairs_are_refused_with_their_reason() {
        let h = Header::default();
        let color = Image::from_rgb8(h.clone(), 2, 2, vec![0; 12]);
        let depth = Image::from_depth_m(h.clone(), 2, 2, &[0.5, 0.0, f32::NAN, 0.7]);
        assert_eq!(check_pair(&color, &depth), Ok(()));
        let small = Image::from_depth_m(h.clone(), 1, 2, &[0.5, 0.5]);
        assert!(check_pair(&color, &small).unwrap_err().contains("2×2 but depth is 1×2"));
        let empty = Image::from_depth_m(h.clone(), 2, 2, &[0.0, f32::NAN, 0.0, -1.0]);
        assert!(check_pair(&color, &empty).unwrap_err().contains("missing"));
        let mut odd = color.clone();
        odd.encoding = "yuv422".into();
        assert!(check_pair(&odd, &depth).unwrap_err().contains("unknown encoding"));
        let mut short = color;
        short.data.pop();
        assert!(check_pair(&short, &depth).unwrap_err().contains("11 bytes"));
    }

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
        let unknown = with("tpu").unwrap_err().to_string();
        assert!(unknown.contains("unknown device 'tpu'"), "{unknown}");
        if !candle_core::utils::cuda_is_available() {
            let gpu = with("cuda:0").unwrap_err().to_string();
            assert!(gpu.contains("--features cuda"), "{gpu}");
        }
    }
}
