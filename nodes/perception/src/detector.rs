//! The perception pipeline apart from the bus: a color/depth pair and its calibration in,
//! ranked grasps out, with the time each stage took.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use candle_core::Device;
use ugrasp_model::{grasps, prepare, random_weights, Config, Frame, Grasp, Maps, PostParams, Prepared, UgNet};
use ugrasp_msgs::{encodings, CameraInfo, GraspCandidate, Image};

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

/// Where the network's weights come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Weights {
    /// A safetensors file, with its JSON configuration beside it.
    File(PathBuf),
    /// Deterministic random weights of this configuration: for wiring and speed, not grasping.
    Random {
        /// The network.
        config: Config,
        /// The seed.
        seed: u64,
    },
}

/// Time spent in each stage of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Decoding, inpainting, crop, resize, scaling.
    pub preprocess: Duration,
    /// The network.
    pub network: Duration,
    /// Smoothing, peaks, conversion.
    pub postprocess: Duration,
}

/// What one frame gave.
#[derive(Debug, Clone)]
pub struct Detection {
    /// Ranked grasps.
    pub grasps: Vec<Grasp>,
    /// The network's maps (input resolution).
    pub maps: Maps,
    /// The prepared input.
    pub prepared: Prepared,
    /// Stage timings.
    pub times: StageTimes,
}

/// UG-Net V3 with its pre- and post-processing.
#[derive(Debug)]
pub struct Detector {
    net: UgNet,
    device: Device,
    /// Post-processing settings.
    pub post: PostParams,
    /// What the weights are, for the candidates' `model` field.
    pub model: String,
    /// True when the weights are random.
    pub untrained: bool,
}

impl Detector {
    /// Builds the network from its weights on `device`.
    pub fn new(weights: &Weights, post: PostParams, device: Device) -> anyhow::Result<Self> {
        let (net, model, untrained) = match weights {
            Weights::File(path) => {
                let net = ugrasp_model::load(path, &device)?;
                let model = format!("{}/{}", net.config.variant.name(), path.display());
                (net, model, false)
            }
            Weights::Random { config, seed } => {
                let tensors = random_weights(config, *seed, &device)?;
                let net = ugrasp_model::build(config, tensors, "random weights", &device)?;
                (net, format!("{}/random-seed-{seed}", config.variant.name()), true)
            }
        };
        let post = post.for_network(&net.config);
        Ok(Self { net, device, post, model, untrained })
    }

    /// The network's configuration.
    pub fn config(&self) -> &Config {
        &self.net.config
    }

    /// Where the network runs.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Detects grasps in a color/depth pair; an error says why the frame cannot be used.
    pub fn detect(&self, color: &Image, depth: &Image, info: &CameraInfo) -> Result<Detection, String> {
        let started = Instant::now();
        check_pair(color, depth)?;
        if (info.width, info.height) != (color.width, color.height) {
            return Err(format!(
                "camera info is for {}×{} but the frame is {}×{}",
                info.width, info.height, color.width, color.height
            ));
        }
        let (fx, ..) = info.intrinsics();
        if fx.is_nan() || fx <= 0.0 {
            return Err("camera info has no focal length".into());
        }
        let rgb = rgb_bytes(color);
        let depth_m = depth.depth_m()?;
        let frame = Frame { width: color.width as usize, height: color.height as usize, rgb: &rgb, depth: &depth_m };
        let prepared = prepare(&frame, self.net.config.input_size).map_err(|e| e.to_string())?;
        let preprocess = started.elapsed();
        let t = Instant::now();
        let maps = ugrasp_model::run(&self.net, &prepared, &self.device, self.post.views)
            .map_err(|e| format!("network: {e}"))?;
        let network = t.elapsed();
        let t = Instant::now();
        let grasps = grasps(&maps, &prepared, &depth_m, frame.width, fx as f32, &self.post);
        let postprocess = t.elapsed();
        Ok(Detection { grasps, maps, prepared, times: StageTimes { preprocess, network, postprocess } })
    }
}

/// Packed RGB bytes of an rgb8 or bgr8 image (rows without padding).
fn rgb_bytes(image: &Image) -> Vec<u8> {
    let (w, step) = (image.width as usize * 3, image.step as usize);
    let mut out = Vec::with_capacity(w * image.height as usize);
    for row in image.data.chunks_exact(step) {
        out.extend_from_slice(&row[..w]);
    }
    if image.encoding == encodings::BGR8 {
        for px in out.chunks_exact_mut(3) {
            px.swap(0, 2);
        }
    }
    out
}

/// A grasp as the wire message.
pub fn to_candidate(g: &Grasp) -> GraspCandidate {
    GraspCandidate {
        u: g.u,
        v: g.v,
        angle: g.angle,
        width_px: g.width_px,
        width_m: g.width_m,
        quality: g.quality,
        depth_m: g.depth_m,
        depth_estimated: g.depth_estimated,
    }
}

/// A mono8 image of a map scaled from its range to 0…255, for viewing.
pub fn map_image(header: ugrasp_msgs::Header, map: &[f32], size: usize) -> Image {
    let (lo, hi) = map.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let span = if hi > lo { hi - lo } else { 1.0 };
    let data = map.iter().map(|&v| ((v - lo) / span * 255.0).round() as u8).collect();
    Image::from_mono8(header, size as u32, size as u32, data)
}
