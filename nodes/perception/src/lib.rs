//! Perception node: color + depth frames → grasp candidates.
//!
//! Today it pairs the newest color and depth frames by stamp and checks them (sizes,
//! encodings, depth present), counting good and refused frames; the UG-Net V3 network that
//! turns a pair into ranked candidates follows.

use serde::Deserialize;
use tracing::warn;
use ugrasp_bus::{Buffering, NodeContext, NodeParams, CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE};
use ugrasp_msgs::{encodings, Image, Time};

/// The node kind.
pub const KIND: &str = "perception";

/// Parameters of the perception node.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Largest stamp difference between a color and a depth frame of one pair (s).
    pub pair_tolerance_s: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self { pair_tolerance_s: 0.02 }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.pair_tolerance_s >= 0.0,
            "pair_tolerance_s must not be negative, got {}",
            self.pair_tolerance_s
        );
        Ok(())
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

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let colors = ctx.bus.subscriber(COLOR_IMAGE, Buffering::Latest).await?;
    let depths = ctx.bus.subscriber(DEPTH_IMAGE, Buffering::Latest).await?;
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let (mut color, mut depth): (Option<Image>, Option<Image>) = (None, None);
    let stats = ctx.bus.stats().clone();
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(c) = colors.recv() => color = Some(c.msg),
            Some(d) = depths.recv() => depth = Some(d.msg),
            Some(_) = infos.recv() => stats.add("camera_infos", 1),
        }
        if let (Some(c), Some(d)) = (&color, &depth) {
            if stamps_close(c.header.stamp, d.header.stamp, params.pair_tolerance_s) {
                match check_pair(c, d) {
                    Ok(()) => stats.add("frames", 1),
                    Err(reason) => {
                        warn!("refused frame: {reason}");
                        stats.count_rejected(format!("frame at {:.3}: {reason}", c.header.stamp.as_secs_f64()));
                    }
                }
                (color, depth) = (None, None);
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
}
