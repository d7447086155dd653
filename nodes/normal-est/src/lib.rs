//! Normal estimation node: surface normals at pixels of a depth frame, on query.
//!
//! The node keeps the newest depth frames with their calibration and answers
//! `normal_est/query` ([`ugrasp_interfaces::NORMAL_SERVICE`]) queries (one or several pixels, the newest frame or one by stamp) with
//! the normal, its fit quality and the approach rotation. Optionally it publishes a normal map
//! for viewing.
//!
//! Use: `ugrasp node normal-est`, or a launch file's `kind = "normal-est"`; the planner queries
//! it for the paper's surface-normal pose option.

mod normals;
#[cfg(any(test, feature = "fixtures"))]
pub mod scenes;
mod service;

use serde::Deserialize;
use tracing::warn;
use ugrasp_bus::{Buffering, NodeContext, NodeParams};
use ugrasp_interfaces::{CAMERA_INFO, DEPTH_IMAGE, NORMAL_MAP, NORMAL_SERVICE};
use ugrasp_msgs::{CameraInfo, Image};

pub use normals::{
    approach_rotation, estimate_normal, shortest_arc, DepthView, NormalError, NormalEstimate, NormalParams, Pinhole,
};
pub use service::{DepthFrame, NormalService};

/// Parameters of the normal estimator.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Half the fit window's side, in samples.
    pub radius: usize,
    /// Pixels between the window's samples.
    pub stride: usize,
    /// Fewest valid points a fit needs.
    pub min_points: usize,
    /// Depth jump that separates surfaces (m), plus `max_depth_jump_rel` of the depth.
    pub max_depth_jump_m: f64,
    /// Depth jump that separates surfaces, as a fraction of the depth.
    pub max_depth_jump_rel: f64,
    /// Frames kept for queries by stamp.
    pub history: usize,
    /// Publish a normal map of every depth frame.
    pub publish_normal_map: bool,
    /// Pixel stride of the normal map (it costs a fit per sampled pixel).
    pub normal_map_stride: usize,
}

impl Default for Params {
    fn default() -> Self {
        let fit = NormalParams::default();
        Self {
            radius: fit.radius,
            stride: fit.stride,
            min_points: fit.min_points,
            max_depth_jump_m: fit.max_depth_jump_m,
            max_depth_jump_rel: fit.max_depth_jump_rel,
            history: 30,
            publish_normal_map: false,
            normal_map_stride: 8,
        }
    }
}

impl NodeParams for Params {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.radius >= 1 && self.stride >= 1, "radius and stride must be at least 1");
        anyhow::ensure!(self.min_points >= 3, "min_points must be at least 3");
        anyhow::ensure!(
            self.max_depth_jump_m >= 0.0 && self.max_depth_jump_rel >= 0.0,
            "depth jumps must not be negative"
        );
        anyhow::ensure!(
            self.history >= 1 && self.normal_map_stride >= 1,
            "history and normal_map_stride must be at least 1"
        );
        Ok(())
    }
}

impl Params {
    fn fit(&self) -> NormalParams {
        NormalParams {
            radius: self.radius,
            stride: self.stride,
            min_points: self.min_points,
            max_depth_jump_m: self.max_depth_jump_m,
            max_depth_jump_rel: self.max_depth_jump_rel,
        }
    }
}

/// An rgb8 image of the normals at every `stride`-th pixel, each block filled with its sample.
pub fn normal_map(frame: &DepthFrame, params: &NormalParams, stride: usize) -> Image {
    let (w, h) = (frame.width, frame.height);
    let mut rgb = vec![0u8; w * h * 3];
    let view = DepthView { width: w, height: h, depth: &frame.depth };
    for by in (0..h).step_by(stride) {
        for bx in (0..w).step_by(stride) {
            let Ok(est) = estimate_normal(&view, &frame.camera, bx as f64, by as f64, params) else { continue };
            let color = [est.normal.x, est.normal.y, est.normal.z].map(|c| ((c + 1.0) * 127.5).round() as u8);
            for y in by..(by + stride).min(h) {
                for x in bx..(bx + stride).min(w) {
                    rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&color);
                }
            }
        }
    }
    Image::from_rgb8(frame.header.clone(), w as u32, h as u32, rgb)
}

/// Runs the node until shutdown.
pub async fn run(ctx: NodeContext, params: Params) -> anyhow::Result<NodeContext> {
    let depths = ctx.bus.subscriber(DEPTH_IMAGE, Buffering::Latest).await?;
    let infos = ctx.bus.subscriber(CAMERA_INFO, Buffering::Latest).await?;
    let queries = ctx.bus.queryable(NORMAL_SERVICE).await?;
    let map_publisher = if params.publish_normal_map { Some(ctx.bus.publisher(NORMAL_MAP).await?) } else { None };
    let mut service = NormalService::new(params.fit(), params.history);
    let mut info: Option<CameraInfo> = None;
    let stats = ctx.bus.stats().clone();
    loop {
        tokio::select! {
            _ = ctx.shutdown.wait() => break,
            Some(i) = infos.recv() => info = Some(i.msg),
            Some(d) = depths.recv() => {
                // Normal at start-up, before the first camera info: not an error.
                let Some(info) = &info else {
                    stats.add("frames_before_camera_info", 1);
                    continue;
                };
                match DepthFrame::new(&d.msg, info) {
                    Ok(frame) => {
                        stats.add("depth_frames", 1);
                        if let Some(publisher) = &map_publisher {
                            if let Err(e) = publisher.put(&normal_map(&frame, &service.params, params.normal_map_stride)).await {
                                warn!("{e}");
                            }
                        }
                        service.push(frame);
                    }
                    Err(reason) => {
                        warn!("'{}': refused depth frame: {reason}", d.key);
                        stats.count_rejected(format!("'{}': {reason}", d.key));
                    }
                }
            }
            Some(request) = queries.recv() => {
                let started = std::time::Instant::now();
                let sent = match service.answer(&request.msg) {
                    Ok(response) => {
                        stats.add("normals", response.normals.len() as u64);
                        request.reply(&response).await
                    }
                    Err(reason) => {
                        stats.add("refused_queries", 1);
                        request.reply_err(&reason).await
                    }
                };
                stats.set("last_query_us", started.elapsed().as_micros() as u64);
                if let Err(e) = sent {
                    warn!("{e}");
                }
            }
        }
    }
    Ok(ctx)
}
