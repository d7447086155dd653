//! From a camera frame to the network's input: missing-depth mask, inpainting, a square crop
//! resized to the input size (with the mapping back to original pixels kept), and min-max
//! scaling of RGB and depth to [0, 1] as in the paper.

use std::collections::VecDeque;

/// Why a frame cannot be prepared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PrepareError {
    /// The buffers do not match the stated size.
    #[error("{what} holds {got} values, a {width}×{height} frame needs {needed}")]
    Size {
        /// Which buffer.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values needed.
        needed: usize,
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
    },
    /// No depth pixel is valid.
    #[error("every depth pixel is missing (0 or NaN)")]
    NoDepth,
    /// The frame is smaller than the network input.
    #[error("the {width}×{height} frame is smaller than a {size}×{size} crop")]
    TooSmall {
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Network input side.
        size: usize,
    },
}

/// A square crop of the original image, turned about its centre and resized to the network's
/// input, and the way back. Perception uses the centred, unturned crop; training's augmentation
/// turns and zooms it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropResize {
    /// Left edge of the unturned crop in original pixels.
    pub x0: f64,
    /// Top edge of the unturned crop in original pixels.
    pub y0: f64,
    /// Side of the crop in original pixels.
    pub side: f64,
    /// Side of the network input in pixels.
    pub size: usize,
    /// How far the content appears turned in the input, anticlockwise as seen (rad).
    pub angle: f64,
}

impl CropResize {
    /// The largest square centred in a `width`×`height` image, resized to `size`.
    pub fn centered(width: usize, height: usize, size: usize) -> Self {
        let side = width.min(height) as f64;
        Self { x0: (width as f64 - side) / 2.0, y0: (height as f64 - side) / 2.0, side, size, angle: 0.0 }
    }

    /// A square of `side` original pixels centred at pixel (u, v), its content turned by `angle`
    /// (anticlockwise as seen) in the `size`×`size` input.
    pub fn around(u: f64, v: f64, side: f64, angle: f64, size: usize) -> Self {
        Self { x0: u + 0.5 - side / 2.0, y0: v + 0.5 - side / 2.0, side, size, angle }
    }

    /// Network-input pixels per original pixel.
    pub fn scale(&self) -> f64 {
        self.size as f64 / self.side
    }

    /// The original pixel of input pixel (x, y) (pixel centres map to pixel centres).
    pub fn to_original(&self, x: f64, y: f64) -> (f64, f64) {
        let s = self.scale();
        let half = self.side / 2.0;
        let (dx, dy) = ((x + 0.5) / s - half, (y + 0.5) / s - half);
        let (c, sn) = (self.angle.cos(), self.angle.sin());
        // Input offsets turn back by −angle into the original (image y points down).
        let (ox, oy) = (c * dx - sn * dy, sn * dx + c * dy);
        (self.x0 + half + ox - 0.5, self.y0 + half + oy - 0.5)
    }

    /// `to_original` as an affine map, for loops over every input pixel (no trigonometry per
    /// pixel).
    pub fn steps(&self) -> CropSteps {
        let origin = self.to_original(0.0, 0.0);
        let (a, b) = (self.to_original(1.0, 0.0), self.to_original(0.0, 1.0));
        CropSteps { origin, per_column: (a.0 - origin.0, a.1 - origin.1), per_row: (b.0 - origin.0, b.1 - origin.1) }
    }

    /// The input pixel of original pixel (u, v).
    pub fn to_input(&self, u: f64, v: f64) -> (f64, f64) {
        let s = self.scale();
        let half = self.side / 2.0;
        let (ox, oy) = (u + 0.5 - self.x0 - half, v + 0.5 - self.y0 - half);
        let (c, sn) = (self.angle.cos(), self.angle.sin());
        let (dx, dy) = (c * ox + sn * oy, -sn * ox + c * oy);
        ((dx + half) * s - 0.5, (dy + half) * s - 0.5)
    }
}

/// A crop's `to_original` as an affine map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropSteps {
    /// The original pixel of input pixel (0, 0).
    pub origin: (f64, f64),
    /// Its change per input column.
    pub per_column: (f64, f64),
    /// Its change per input row.
    pub per_row: (f64, f64),
}

impl CropSteps {
    /// The original pixel of input pixel (x, y).
    pub fn at(&self, x: usize, y: usize) -> (f64, f64) {
        let (x, y) = (x as f64, y as f64);
        (
            self.origin.0 + self.per_column.0 * x + self.per_row.0 * y,
            self.origin.1 + self.per_column.1 * x + self.per_row.1 * y,
        )
    }
}

/// A camera frame: rgb8 pixels and depth in metres (0 or NaN where missing), same size.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major RGB bytes.
    pub rgb: &'a [u8],
    /// Row-major depth (m).
    pub depth: &'a [f32],
}

/// The network's input for one frame, and what post-processing needs to map back.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Input side (px).
    pub size: usize,
    /// RGB, channel-major (3 × size × size), min-max scaled to [0, 1].
    pub rgb: Vec<f32>,
    /// Inpainted depth (size × size), min-max scaled to [0, 1].
    pub depth: Vec<f32>,
    /// Raw depth scaled like `depth`, 0 where missing: the confidence net's first input.
    pub raw_depth: Vec<f32>,
    /// 1 where the raw depth was valid, else 0: the confidence net's second input.
    pub valid: Vec<f32>,
    /// Depth (m) that 0 and 1 of the scaled depth stand for.
    pub depth_range: (f32, f32),
    /// The crop and resize.
    pub crop: CropResize,
}

impl Prepared {
    /// The network's three inputs as channels-last maps (the CPU fast path's): RGB, depth, and
    /// the confidence net's (raw depth, valid).
    pub fn nhwc(&self) -> [crate::Nhwc; 3] {
        let n = self.size;
        let plane = |i: usize| &self.rgb[i * n * n..(i + 1) * n * n];
        [
            crate::Nhwc::from_planes(n, n, &[plane(0), plane(1), plane(2)]),
            crate::Nhwc::from_planes(n, n, &[&self.depth]),
            crate::Nhwc::from_planes(n, n, &[&self.raw_depth, &self.valid]),
        ]
    }

    /// Metres of a scaled depth value.
    pub fn depth_m(&self, scaled: f32) -> f32 {
        self.depth_range.0 + scaled * (self.depth_range.1 - self.depth_range.0)
    }
}

/// True where depth is missing: 0, negative, NaN or infinite.
pub fn is_missing(d: f32) -> bool {
    !(d.is_finite() && d > 0.0)
}

/// Passes of harmonic relaxation after the front has filled a hole.
const RELAX_PASSES: usize = 20;

/// Fills missing depth from the known pixels inward, nearest first: each missing pixel, in
/// order of its 4-connected distance from the known region, takes the mean of its neighbours
/// that are known or already filled (what OpenCV's inpainting at radius 1 comes down to).
/// Then a few Gauss–Seidel passes move each filled pixel to the mean of all four neighbours,
/// which undoes the front's bias toward the nearer side of a hole (a sloped surface across a
/// hole comes back sloped). Known pixels never change. Returns `None` if no pixel is known.
pub fn inpaint(depth: &[f32], width: usize, height: usize) -> Option<Vec<f32>> {
    let mut out = depth.to_vec();
    let mut filled: Vec<bool> = depth.iter().map(|&d| !is_missing(d)).collect();
    if !filled.iter().any(|&f| f) {
        return None;
    }
    // Breadth-first from every known pixel: the queue holds missing pixels by distance.
    let mut queued = filled.clone();
    let mut queue = VecDeque::new();
    let mut order = Vec::new();
    let neighbours = |i: usize| {
        let (x, y) = (i % width, i / width);
        [
            (x > 0).then(|| i - 1),
            (x + 1 < width).then(|| i + 1),
            (y > 0).then(|| i - width),
            (y + 1 < height).then(|| i + width),
        ]
    };
    for (i, &known) in filled.iter().enumerate() {
        if known {
            for n in neighbours(i).into_iter().flatten() {
                if !queued[n] {
                    queued[n] = true;
                    queue.push_back(n);
                }
            }
        }
    }
    while let Some(i) = queue.pop_front() {
        let (mut sum, mut count) = (0.0f32, 0u32);
        for n in neighbours(i).into_iter().flatten() {
            if filled[n] {
                sum += out[n];
                count += 1;
            } else if !queued[n] {
                queued[n] = true;
                queue.push_back(n);
            }
        }
        // Every queued pixel touches a filled one: it was queued from it.
        out[i] = sum / count.max(1) as f32;
        filled[i] = true;
        order.push(i);
    }
    for _ in 0..RELAX_PASSES {
        for &i in &order {
            let (mut sum, mut count) = (0.0f32, 0u32);
            for n in neighbours(i).into_iter().flatten() {
                sum += out[n];
                count += 1;
            }
            out[i] = sum / count as f32;
        }
    }
    Some(out)
}

/// Bilinear samples of a `channels`-channel interleaved image over the crop, size × size per
/// channel, channel-major. Samples beyond the image take the nearest edge pixel.
pub fn resize_bilinear(src: &[f32], width: usize, height: usize, channels: usize, crop: &CropResize) -> Vec<f32> {
    let n = crop.size;
    let mut out = vec![0.0f32; channels * n * n];
    // Where a sample falls between four pixels: the lower index, the upper one, the fraction.
    let split = |s: f64, len: usize| {
        let lo = s.floor().clamp(0.0, (len - 1) as f64);
        (lo as usize, (lo as usize + 1).min(len - 1), (s - lo).clamp(0.0, 1.0) as f32)
    };
    let mut sample = |x: usize, y: usize, (r0, r1, fv): (usize, usize, f32), (c0, c1, fu): (usize, usize, f32)| {
        for c in 0..channels {
            let at = |r: usize, col: usize| src[(r * width + col) * channels + c];
            let top = at(r0, c0) * (1.0 - fu) + at(r0, c1) * fu;
            let bottom = at(r1, c0) * (1.0 - fu) + at(r1, c1) * fu;
            out[c * n * n + y * n + x] = top * (1.0 - fv) + bottom * fv;
        }
    };
    if crop.angle == 0.0 {
        // Unturned (every perception frame): rows and columns sample independently.
        let cols: Vec<_> = (0..n).map(|x| split(crop.to_original(x as f64, 0.0).0, width)).collect();
        for y in 0..n {
            let row = split(crop.to_original(0.0, y as f64).1, height);
            for (x, &col) in cols.iter().enumerate() {
                sample(x, y, row, col);
            }
        }
        return out;
    }
    let steps = crop.steps();
    for y in 0..n {
        for x in 0..n {
            let (su, sv) = steps.at(x, y);
            sample(x, y, split(sv, height), split(su, width));
        }
    }
    out
}

/// Nearest-pixel samples of a one-channel image over the crop (labels and masks, which must
/// not be blended); `outside` where the sample falls off the image.
pub fn resize_nearest<T: Copy>(src: &[T], width: usize, height: usize, crop: &CropResize, outside: T) -> Vec<T> {
    let n = crop.size;
    let mut out = vec![outside; n * n];
    let steps = crop.steps();
    for y in 0..n {
        for x in 0..n {
            let (su, sv) = steps.at(x, y);
            let (u, v) = (su.round(), sv.round());
            if u >= 0.0 && v >= 0.0 && (u as usize) < width && (v as usize) < height {
                out[y * n + x] = src[v as usize * width + u as usize];
            }
        }
    }
    out
}

fn min_max(values: &[f32]) -> (f32, f32) {
    values.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
}

fn scale_into(values: &mut [f32], (lo, hi): (f32, f32)) {
    let span = hi - lo;
    for v in values {
        *v = if span > 0.0 { (*v - lo) / span } else { 0.0 };
    }
}

/// For each input pixel, whether the crop takes it from within a `width`×`height` image.
pub fn on_image(width: usize, height: usize, crop: &CropResize) -> Vec<bool> {
    let n = crop.size;
    let steps = crop.steps();
    let (w, h) = (width as f64 - 0.5, height as f64 - 0.5);
    let mut out = Vec::with_capacity(n * n);
    for y in 0..n {
        for x in 0..n {
            let (u, v) = steps.at(x, y);
            out.push(u >= -0.5 && v >= -0.5 && u < w && v < h);
        }
    }
    out
}

/// Prepares a frame for a `size`×`size` network: inpaint, crop the centred square, resize,
/// scale (what perception does to every frame).
pub fn prepare(frame: &Frame<'_>, size: usize) -> Result<Prepared, PrepareError> {
    if frame.width.min(frame.height) < size {
        return Err(PrepareError::TooSmall { width: frame.width, height: frame.height, size });
    }
    prepare_with(frame, &CropResize::centered(frame.width, frame.height, size))
}

/// Prepares a frame through any crop (training's augmentation turns and zooms it): inpaint,
/// resample, scale. The valid mask is resampled too; a pixel is valid if all four of its
/// bilinear neighbours were and it falls on the image.
pub fn prepare_with(frame: &Frame<'_>, crop: &CropResize) -> Result<Prepared, PrepareError> {
    let (w, h) = (frame.width, frame.height);
    let size_err = |what, got, per| PrepareError::Size { what, got, needed: w * h * per, width: w, height: h };
    if frame.rgb.len() != w * h * 3 {
        return Err(size_err("rgb", frame.rgb.len(), 3));
    }
    if frame.depth.len() != w * h {
        return Err(size_err("depth", frame.depth.len(), 1));
    }
    if w == 0 || h == 0 {
        return Err(PrepareError::TooSmall { width: w, height: h, size: crop.size });
    }
    let inpainted = inpaint(frame.depth, w, h).ok_or(PrepareError::NoDepth)?;
    let rgb_f: Vec<f32> = frame.rgb.iter().map(|&b| f32::from(b)).collect();
    let mut rgb = resize_bilinear(&rgb_f, w, h, 3, crop);
    let mut depth = resize_bilinear(&inpainted, w, h, 1, crop);
    let valid_src: Vec<f32> = frame.depth.iter().map(|&d| if is_missing(d) { 0.0 } else { 1.0 }).collect();
    let on_image = on_image(w, h, crop);
    let valid: Vec<f32> = resize_bilinear(&valid_src, w, h, 1, crop)
        .iter()
        .zip(&on_image)
        .map(|(&v, &on)| if v > 0.999 && on { 1.0 } else { 0.0 })
        .collect();
    let rgb_range = min_max(&rgb);
    scale_into(&mut rgb, rgb_range);
    let depth_range = min_max(&depth);
    scale_into(&mut depth, depth_range);
    let raw_depth = depth.iter().zip(&valid).map(|(d, v)| d * v).collect();
    Ok(Prepared { size: crop.size, rgb, depth, raw_depth, valid, depth_range, crop: *crop })
}
