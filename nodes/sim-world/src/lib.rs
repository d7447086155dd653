//! Simulated world node: stands in for the camera and the table.
//!
//! Today the scene is an empty table seen straight down from the eye-in-hand camera: a
//! textured plane at a fixed distance, rendered as rgb8 color, 32FC1 depth and camera info at
//! the configured rate. Objects, ray casting from the arm's pose and grasp outcomes follow.

use std::time::Duration;

use serde::Deserialize;
use tracing::warn;
use ugrasp_bus::{NodeContext, NodeParams, CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE};
use ugrasp_msgs::{CameraInfo, Header, Image, Time};

/// The node kind.
pub const KIND: &str = "sim-world";

/// The optical frame of the eye-in-hand camera.
pub const CAMERA_FRAME: &str = "camera_color_optical_frame";

/// Parameters of the simulated world.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length (px), both axes.
    pub focal_px: f64,
    /// Distance from the camera to the table (m).
    pub table_distance_m: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self { rate_hz: 30.0, width: 640, height: 480, focal_px: 615.0, table_distance_m: 0.6 }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.rate_hz > 0.0 && self.rate_hz.is_finite(),
            "rate_hz must be a positive number of Hz, got {}",
            self.rate_hz
        );
        anyhow::ensure!(
            self.width > 0 && self.height > 0,
            "image size must be positive, got {}×{}",
            self.width,
            self.height
        );
        anyhow::ensure!(
            self.focal_px > 0.0 && self.table_distance_m > 0.0,
            "focal_px and table_distance_m must be positive"
        );
        Ok(())
    }
}

/// One camera frame: color, depth and calibration with the same stamp.
#[derive(Debug, Clone)]
pub struct Frame {
    /// rgb8 color.
    pub color: Image,
    /// 32FC1 depth (m).
    pub depth: Image,
    /// Calibration.
    pub info: CameraInfo,
}

/// Renders the empty table: a checkerboard of 2 cm squares on a plane `table_distance_m` away.
pub fn render_table(params: &Params, stamp: Time) -> Frame {
    let (w, h) = (params.width, params.height);
    let (cx, cy) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
    let header = Header::new(stamp, CAMERA_FRAME);
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let square_px = params.focal_px * 0.02 / params.table_distance_m;
    for v in 0..h {
        for u in 0..w {
            let check = (((f64::from(u) - cx) / square_px).floor() + ((f64::from(v) - cy) / square_px).floor()) as i64;
            let shade = if check.rem_euclid(2) == 0 { 200 } else { 150 };
            rgb.extend_from_slice(&[shade, shade, shade - 20]);
        }
    }
    let depth = vec![params.table_distance_m as f32; (w * h) as usize];
    Frame {
        color: Image::from_rgb8(header.clone(), w, h, rgb),
        depth: Image::from_depth_m(header.clone(), w, h, &depth),
        info: CameraInfo::pinhole(header, w, h, params.focal_px, params.focal_px, cx, cy),
    }
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let color = ctx.bus.publisher(COLOR_IMAGE).await?;
    let depth = ctx.bus.publisher(DEPTH_IMAGE).await?;
    let info = ctx.bus.publisher(CAMERA_INFO).await?;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / params.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let template = render_table(&params, Time::default());
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            _ = tick.tick() => {
                let stamp = Time::now();
                let mut frame = template.clone();
                for header in [&mut frame.color.header, &mut frame.depth.header, &mut frame.info.header] {
                    header.stamp = stamp;
                }
                let sent = async {
                    color.put(&frame.color).await?;
                    depth.put(&frame.depth).await?;
                    info.put(&frame.info).await
                };
                if let Err(e) = sent.await {
                    warn!("{e}");
                }
            }
        }
    }
    Ok(ctx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_frame_is_consistent() {
        let params = Params { width: 64, height: 48, ..Params::default() };
        let frame = render_table(&params, Time { sec: 1, nanosec: 0 });
        frame.color.validate().unwrap();
        frame.depth.validate().unwrap();
        assert_eq!(frame.info.intrinsics(), (615.0, 615.0, 32.0, 24.0));
        let d = f32::from_le_bytes(frame.depth.data[..4].try_into().unwrap());
        assert!((d - 0.6).abs() < 1e-6);
        // The checkerboard alternates: not every pixel is the same.
        assert!(frame.color.data.chunks(3).any(|p| p[0] != frame.color.data[0]));
    }
}
