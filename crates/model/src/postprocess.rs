//! From the network's maps to ranked grasps: Gaussian smoothing, peak finding, angle and width
//! decoding, and the way back to original pixels and metres.

use crate::preprocess::Prepared;
use crate::ugnet::Maps;

/// How maps become grasps (defaults after GG-CNN).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostParams {
    /// Gaussian σ on Q (input px).
    pub q_sigma: f32,
    /// Gaussian σ on cos 2φ and sin 2φ before the angle is decoded (input px).
    pub angle_sigma: f32,
    /// Gaussian σ on width (input px).
    pub width_sigma: f32,
    /// Smallest distance between two peaks (input px).
    pub min_distance: usize,
    /// Peaks keep at least this far from the map's edge (input px). 5 by default: GG-CNN's
    /// `peak_local_max` kept `min_distance` (20) away, which at 160² loses every grasp on an
    /// object within an eighth of the image's side of its edge, and none at all let the weaker
    /// models peak on the edge itself (chosen on a tuning set: `models/README.md`).
    pub border: usize,
    /// Peaks must exceed this quality. 0.05 by default: the trained network's Q on a small
    /// object seen from the observation pose can stay near 0.1, and at 0.2 the loop then saw
    /// nothing to grasp for 20 frames on its first scene.
    pub threshold: f32,
    /// Most grasps returned.
    pub top_k: usize,
    /// Width of the network's width output 1.0 (input px).
    pub width_scale_px: f32,
    /// Zero Q where the raw depth was missing (GG-CNN's rule). Off (the default), a grasp on a
    /// hole takes the network's depth estimate (the paper's auxiliary depth head, its
    /// Algorithm 1); chosen by measurement (`models/README.md`).
    pub zero_q_on_holes: bool,
    /// Divide the width at a peak by the peak's Q (clamped to [0.1, 1]). Trained by MSE with
    /// width 0 outside the label windows, the width head predicts about Q × the width where
    /// the network is unsure a pixel is in one (the mean of w and 0), and Q is that
    /// uncertainty: dividing undoes it (chosen by measurement, `models/README.md`). Unset (the
    /// default), the network's own width head decides ([`PostParams::for_network`]): on for
    /// the paper's width term, off for a head trained inside the windows only.
    pub width_over_q: Option<bool>,
    /// The views of the frame whose maps are averaged before the peaks (test-time
    /// augmentation; one, the paper's, by default).
    pub views: crate::views::Views,
}

/// A post-processing parameter that cannot work: which field, and why. Each layer names the
/// field its own way (`--q-sigma`, `post.q_sigma`) with [`InvalidPost::named`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidPost {
    /// The field of [`PostParams`].
    pub field: &'static str,
    /// What is wrong with its value.
    pub problem: String,
}

impl InvalidPost {
    /// The message, the field called `name`.
    pub fn named(&self, name: &str) -> String {
        format!("{name}: {}", self.problem)
    }
}

impl std::fmt::Display for InvalidPost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.named(self.field))
    }
}

impl std::error::Error for InvalidPost {}

impl Default for PostParams {
    fn default() -> Self {
        Self {
            q_sigma: 2.0,
            angle_sigma: 2.0,
            width_sigma: 1.0,
            min_distance: 20,
            border: 5,
            threshold: 0.05,
            top_k: 5,
            width_scale_px: 150.0,
            zero_q_on_holes: false,
            width_over_q: None,
            views: crate::views::Views::One,
        }
    }
}

impl PostParams {
    /// These parameters for a network of `config`: its width scale, and `width_over_q` as its
    /// width head says where it was not set.
    pub fn for_network(self, config: &crate::Config) -> Self {
        Self {
            width_scale_px: config.width_scale_px as f32,
            width_over_q: Some(self.width_over_q.unwrap_or(config.width_head.divide_by_q())),
            ..self
        }
    }

    /// Checks the values that deserialize but cannot work: a Gaussian σ that is not finite or is
    /// negative (an infinite one would size its kernel to the whole address space), no grasps.
    pub fn validate(&self) -> Result<(), InvalidPost> {
        for (field, sigma) in
            [("q_sigma", self.q_sigma), ("angle_sigma", self.angle_sigma), ("width_sigma", self.width_sigma)]
        {
            if !(sigma.is_finite() && sigma >= 0.0) {
                return Err(InvalidPost {
                    field,
                    problem: format!("{sigma} is not a σ (a finite number ≥ 0, 0 for none)"),
                });
            }
        }
        if self.top_k == 0 {
            return Err(InvalidPost { field: "top_k", problem: "must be at least 1, got 0".into() });
        }
        Ok(())
    }

    /// Whether widths are divided by Q: as set, else as the paper's width term needs.
    pub fn divides_width_by_q(&self) -> bool {
        self.width_over_q.unwrap_or(crate::WidthHead::default().divide_by_q())
    }
}

/// A grasp in the original image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grasp {
    /// Column in the network input (px).
    pub x: usize,
    /// Row in the network input (px).
    pub y: usize,
    /// Column in the original image (px).
    pub u: f32,
    /// Row in the original image (px).
    pub v: f32,
    /// Angle of the closing line (rad, in (−π/2, π/2]).
    pub angle: f32,
    /// Opening in original pixels.
    pub width_px: f32,
    /// Opening (m).
    pub width_m: f32,
    /// Smoothed quality.
    pub quality: f32,
    /// Depth of the centre (m).
    pub depth_m: f32,
    /// True if the depth is the network's estimate because the sensor had none there.
    pub depth_estimated: bool,
}

/// A separable Gaussian blur with σ (px), edges clamped; σ ≤ 0 returns the map unchanged.
pub fn gaussian_blur(map: &[f32], size: usize, sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 {
        return map.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-radius..=radius).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let clamp = |i: i64| i.clamp(0, size as i64 - 1) as usize;
    let mut tmp = vec![0.0; map.len()];
    for y in 0..size {
        for x in 0..size {
            tmp[y * size + x] =
                kernel.iter().enumerate().map(|(k, w)| w * map[y * size + clamp(x as i64 + k as i64 - radius)]).sum();
        }
    }
    let mut out = vec![0.0; map.len()];
    for y in 0..size {
        for x in 0..size {
            out[y * size + x] =
                kernel.iter().enumerate().map(|(k, w)| w * tmp[clamp(y as i64 + k as i64 - radius) * size + x]).sum();
        }
    }
    out
}

/// The grasp angle of (cos 2φ, sin 2φ): φ = ½·atan2(sin, cos), in (−π/2, π/2].
pub fn decode_angle(cos: f32, sin: f32) -> f32 {
    0.5 * sin.atan2(cos)
}

/// Local maxima of `map` strictly above `threshold` and at least `border` from its edge:
/// pixels that are the largest of their (2·min_distance + 1)² window (clipped at the edge),
/// taken best first and each kept only if no kept peak lies within `min_distance` (so a
/// plateau yields peaks at least that far apart), at most `top_k`.
pub fn peaks(
    map: &[f32],
    size: usize,
    min_distance: usize,
    border: usize,
    threshold: f32,
    top_k: usize,
) -> Vec<(usize, usize, f32)> {
    let d = min_distance;
    if size <= 2 * border {
        return Vec::new();
    }
    let window = |c: usize| c.saturating_sub(d)..=(c + d).min(size - 1);
    let mut maxima = Vec::new();
    for y in border..size - border {
        for x in border..size - border {
            let v = map[y * size + x];
            if v > threshold && window(y).all(|yy| window(x).all(|xx| map[yy * size + xx] <= v)) {
                maxima.push((x, y, v));
            }
        }
    }
    maxima.sort_by(|a, b| b.2.total_cmp(&a.2));
    let mut kept: Vec<(usize, usize, f32)> = Vec::new();
    for m in maxima {
        if kept.len() == top_k {
            break;
        }
        if kept.iter().all(|k| k.0.abs_diff(m.0).max(k.1.abs_diff(m.1)) > d) {
            kept.push(m);
        }
    }
    kept
}

/// An angle of a closing line folded into [−π/2, π/2) (a line has no direction).
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let w = (a + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    // rem_euclid can return PI itself for inputs a hair below a multiple of PI.
    if w >= FRAC_PI_2 {
        w - PI
    } else {
        w
    }
}

/// An input angle in the original image: a turned crop turns it back.
fn original_angle(input: f32, crop_angle: f64) -> f32 {
    if crop_angle == 0.0 {
        return input;
    }
    wrap_angle(f64::from(input) - crop_angle) as f32
}

/// Ranked grasps from the maps. With `zero_q_on_holes` Q is zeroed where the raw depth was
/// missing; a grasp's depth is the raw depth at its original pixel, or the network's estimate
/// where there is none (flagged); its width is converted to original pixels and, with `fx` and the depth, to metres.
pub fn grasps(
    maps: &Maps,
    prepared: &Prepared,
    raw_depth: &[f32],
    frame_width: usize,
    fx: f32,
    params: &PostParams,
) -> Vec<Grasp> {
    let n = maps.size;
    let q: Vec<f32> = if params.zero_q_on_holes {
        maps.q.iter().zip(&prepared.valid).map(|(q, v)| q * v).collect()
    } else {
        maps.q.clone()
    };
    let q = gaussian_blur(&q, n, params.q_sigma);
    let cos = gaussian_blur(&maps.cos, n, params.angle_sigma);
    let sin = gaussian_blur(&maps.sin, n, params.angle_sigma);
    let width = gaussian_blur(&maps.width, n, params.width_sigma);
    let scale = prepared.crop.scale() as f32;
    let frame_height = raw_depth.len() / frame_width.max(1);
    peaks(&q, n, params.min_distance, params.border, params.threshold, params.top_k)
        .into_iter()
        .map(|(x, y, quality)| {
            let i = y * n + x;
            let (u, v) = prepared.crop.to_original(x as f64, y as f64);
            let (pu, pv) = (
                u.round().clamp(0.0, (frame_width - 1) as f64) as usize,
                v.round().clamp(0.0, (frame_height.max(1) - 1) as f64) as usize,
            );
            let raw = raw_depth[pv * frame_width + pu];
            let (depth_m, depth_estimated) =
                if crate::preprocess::is_missing(raw) { (prepared.depth_m(maps.depth[i]), true) } else { (raw, false) };
            let shrink = if params.divides_width_by_q() { maps.q[i].clamp(0.1, 1.0) } else { 1.0 };
            // The width head can dip below 0 where Q is near 0; an opening cannot.
            let width_px = width[i].max(0.0) / shrink * params.width_scale_px / scale;
            Grasp {
                x,
                y,
                u: u as f32,
                v: v as f32,
                angle: original_angle(decode_angle(cos[i], sin[i]), prepared.crop.angle),
                width_px,
                width_m: width_px * depth_m / fx,
                quality,
                depth_m,
                depth_estimated,
            }
        })
        .collect()
}
