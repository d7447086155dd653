//! Pictures of labels for people: the image, each object's mask outline, the elliptical window,
//! the minimum-area rectangle and the grasp line; ground-truth rectangles if the sample has them.

use crate::labels::ObjectLabel;
use crate::rect::GraspRect;
use crate::sample::Sample;

/// An rgb8 canvas.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn put(&mut self, x: f64, y: f64, c: [u8; 3]) {
        let (x, y) = (x.round(), y.round());
        if x >= 0.0 && y >= 0.0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn blend(&mut self, i: usize, c: [u8; 3], alpha: f32) {
        for (p, &c) in self.px[i * 3..i * 3 + 3].iter_mut().zip(&c) {
            *p = (f32::from(*p) * (1.0 - alpha) + f32::from(c) * alpha).round() as u8;
        }
    }

    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: [u8; 3], thick: bool) {
        let steps = ((b[0] - a[0]).hypot(b[1] - a[1]) * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t);
            self.put(x, y, c);
            if thick {
                self.put(x + 1.0, y, c);
                self.put(x, y + 1.0, c);
            }
        }
    }

    fn polygon(&mut self, p: &[[f64; 2]], c: [u8; 3]) {
        for k in 0..p.len() {
            self.line(p[k], p[(k + 1) % p.len()], c, false);
        }
    }
}

const OUTLINE: [u8; 3] = [255, 220, 0];
const WINDOW: [u8; 3] = [40, 220, 90];
const RECT: [u8; 3] = [70, 140, 255];
const LINE: [u8; 3] = [255, 40, 40];
const TRUTH: [u8; 3] = [0, 230, 230];
const FAILED: [u8; 3] = [210, 60, 210];

/// The overlay of `labels` on `sample` (rgb8, the sample's size), with the sample's own
/// ground-truth rectangles: cyan, or magenta where the sample records that one failed its trial.
pub fn draw(sample: &Sample, labels: &[ObjectLabel]) -> Vec<u8> {
    let (w, h) = (sample.width, sample.height);
    let mut canvas = Canvas { w, h, px: sample.color.clone() };
    for l in labels {
        let window = l.window();
        let reach = window.length / 2.0 + 1.0;
        let (x0, x1) = ((window.x - reach).max(0.0) as usize, ((window.x + reach).max(0.0) as usize).min(w));
        let (y0, y1) = ((window.y - reach).max(0.0) as usize, ((window.y + reach).max(0.0) as usize).min(h));
        for y in y0..y1 {
            for x in x0..x1 {
                if window.radius2(x as f64, y as f64) <= 1.0 {
                    canvas.blend(y * w + x, WINDOW, 0.45);
                }
            }
        }
    }
    if let Some(mask) = &sample.mask {
        for y in 0..h {
            for x in 0..w {
                let m = mask[y * w + x];
                if m == 0 {
                    continue;
                }
                let edge = (x == 0 || mask[y * w + x - 1] != m)
                    || (x + 1 == w || mask[y * w + x + 1] != m)
                    || (y == 0 || mask[(y - 1) * w + x] != m)
                    || (y + 1 == h || mask[(y + 1) * w + x] != m);
                if edge {
                    canvas.put(x as f64, y as f64, OUTLINE);
                }
            }
        }
    }
    for (k, r) in sample.rects.iter().enumerate() {
        let failed = sample.rect_held.as_ref().is_some_and(|h| h.get(k) == Some(&false));
        canvas.polygon(&r.corners(), if failed { FAILED } else { TRUTH });
    }
    for l in labels {
        canvas.polygon(&l.min_rect, RECT);
        canvas.line(l.ends[0], l.ends[1], LINE, true);
        // The jaws: short ticks across the line at each end.
        let (nx, ny) = (l.angle.sin(), l.angle.cos());
        let jaw = (l.width_px / 4.0).max(3.0);
        for e in l.ends {
            canvas.line([e[0] - nx * jaw, e[1] - ny * jaw], [e[0] + nx * jaw, e[1] + ny * jaw], LINE, true);
        }
        canvas.put(l.centre[0], l.centre[1], [255, 255, 255]);
    }
    canvas.px
}

/// A heat-map colour for `t` in [0, 1]: dark blue through red to yellow (an "inferno"-like ramp
/// that stays readable in grey print).
fn heat(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] =
        [[0.0, 0.0, 0.05], [0.35, 0.05, 0.45], [0.8, 0.15, 0.3], [0.98, 0.55, 0.05], [1.0, 1.0, 0.65]];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f32;
    let k = (t as usize).min(STOPS.len() - 2);
    let f = t - k as f32;
    let mut c = [0u8; 3];
    for (i, c) in c.iter_mut().enumerate() {
        *c = ((STOPS[k][i] * (1.0 - f) + STOPS[k + 1][i] * f) * 255.0).round() as u8;
    }
    c
}

const HIT: [u8; 3] = [40, 230, 60];
const MISS: [u8; 3] = [255, 40, 40];

/// A network's prediction for people, like the paper's Fig. 5: on the left the image with the
/// ground-truth rectangles (cyan) and the top grasp (green where the rectangle metric counts it,
/// red where not); on the right the Q map over the crop the network saw (`q` is `crop.size`²,
/// coloured over [0, max(1, max Q)]), blended over the image in grey. rgb8, 2·width × height.
pub fn draw_prediction(
    sample: &Sample,
    crop: &ugrasp_model::CropResize,
    q: &[f32],
    truth: &[GraspRect],
    top: Option<(&GraspRect, bool)>,
) -> Vec<u8> {
    draw_q_overlay(&sample.color, sample.width, sample.height, crop, q, truth, top)
}

/// [`draw_prediction`] on a bare rgb8 image of `w` × `h`.
pub fn draw_q_overlay(
    color: &[u8],
    w: usize,
    h: usize,
    crop: &ugrasp_model::CropResize,
    q: &[f32],
    truth: &[GraspRect],
    top: Option<(&GraspRect, bool)>,
) -> Vec<u8> {
    let mut left = Canvas { w, h, px: color.to_vec() };
    for r in truth {
        left.polygon(&r.corners(), TRUTH);
    }
    if let Some((r, hit)) = top {
        let c = if hit { HIT } else { MISS };
        let corners = r.corners();
        left.polygon(&corners, c);
        // Thick jaws (the rectangle's two short sides) so the choice reads at a glance.
        left.line(corners[1], corners[2], c, true);
        left.line(corners[3], corners[0], c, true);
    }
    let n = crop.size;
    let top_q = q.iter().copied().filter(|v| v.is_finite()).fold(1.0f32, f32::max);
    let mut right = Canvas { w, h, px: vec![0; w * h * 3] };
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let grey = color[i * 3..i * 3 + 3].iter().map(|&v| u32::from(v)).sum::<u32>() / 3;
            let grey = (grey / 2) as u8;
            right.px[i * 3..i * 3 + 3].copy_from_slice(&[grey; 3]);
            let (u, v) = crop.to_input(x as f64, y as f64);
            let (u, v) = (u.round(), v.round());
            if u >= 0.0 && v >= 0.0 && (u as usize) < n && (v as usize) < n {
                let value = q[v as usize * n + u as usize];
                right.blend(i, heat(value / top_q), 0.8);
            }
        }
    }
    if let Some((r, hit)) = top {
        right.polygon(&r.corners(), if hit { HIT } else { MISS });
    }
    let mut px = Vec::with_capacity(w * h * 6);
    for y in 0..h {
        px.extend_from_slice(&left.px[y * w * 3..(y + 1) * w * 3]);
        px.extend_from_slice(&right.px[y * w * 3..(y + 1) * w * 3]);
    }
    px
}
