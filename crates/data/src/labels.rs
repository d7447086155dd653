//! The paper's grasp labels from object masks ("Grasp labeling"): per object, the centre of the
//! minimum-area bounding rectangle, the shortest line through it between two edge points of the
//! mask (the angle and the opening), and the elliptical window the Q, angle and width maps are
//! filled over.

use std::f64::consts::{FRAC_PI_2, PI};

use geo::{ConvexHull, MinimumRotatedRect, MultiPoint, Point};
use serde::{Deserialize, Serialize};

use ugrasp_model::CropResize;

use crate::rect::{wrap_angle, GraspRect};

/// One object's label grasp, in the pixels of the image it was computed on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectLabel {
    /// The object's value in the mask (its index + 1).
    pub index: u8,
    /// Pixels of the object.
    pub area_px: usize,
    /// Centre of the minimum-area bounding rectangle (px).
    pub rect_centre: [f64; 2],
    /// Corners of the minimum-area bounding rectangle (px).
    pub min_rect: [[f64; 2]; 4],
    /// The grasp centre (px): the rectangle's centre, or where the centre falls off the object
    /// (a non-convex shape), the object pixel nearest to it.
    pub centre: [f64; 2],
    /// Angle of the grasp line, anticlockwise as seen (rad, [−π/2, π/2)).
    pub angle: f64,
    /// Length of the grasp line between the two edge points: the opening (px).
    pub width_px: f64,
    /// The two edge points (px).
    pub ends: [[f64; 2]; 2],
}

impl ObjectLabel {
    /// The label as a grasp rectangle (jaw half the opening, as the metric draws grasps).
    pub fn rect(&self) -> GraspRect {
        GraspRect::from_grasp(self.centre[0], self.centre[1], self.angle, self.width_px)
    }

    /// The elliptical window: the label's grasp line, centre, angle and opening.
    pub fn window(&self) -> Window {
        Window {
            x: self.centre[0],
            y: self.centre[1],
            angle: self.angle,
            length: self.width_px,
            elongation: self.elongation(),
        }
    }

    /// 1 − short/long side of the minimum-area rectangle: 0 for a disc or a square, whose
    /// shortest line has no preferred direction, towards 1 for a thin bar.
    pub fn elongation(&self) -> f64 {
        let side = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        let (s0, s1) = (side(self.min_rect[0], self.min_rect[1]), side(self.min_rect[1], self.min_rect[2]));
        let long = s0.max(s1);
        if long > 0.0 {
            1.0 - s0.min(s1) / long
        } else {
            0.0
        }
    }
}

/// An elliptical label window: centred on the grasp, its long axis the grasp line (full length
/// `length`), its short axis half as long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Centre column (px).
    pub x: f64,
    /// Centre row (px).
    pub y: f64,
    /// Angle of the grasp line (rad).
    pub angle: f64,
    /// Length of the grasp line, the opening (px).
    pub length: f64,
    /// How well the object's shape defines the angle ([`ObjectLabel::elongation`]; 1 for a
    /// rectangle given by a dataset).
    #[serde(default = "defined")]
    pub elongation: f64,
}

fn defined() -> f64 {
    1.0
}

impl Window {
    /// The window, given in original pixels, in the network input that `crop` makes: its
    /// centre through the crop, its angle turned and its length scaled with it.
    pub fn in_crop(&self, crop: &CropResize) -> Self {
        let (x, y) = crop.to_input(self.x, self.y);
        Self { x, y, angle: wrap_angle(self.angle + crop.angle), length: self.length * crop.scale(), ..*self }
    }

    /// (x/a)² + (y/b)² of a point in the window's axes: ≤ 1 inside.
    pub fn radius2(&self, px: f64, py: f64) -> f64 {
        let (c, s) = (self.angle.cos(), -self.angle.sin());
        let (dx, dy) = (px - self.x, py - self.y);
        let along = dx * c + dy * s;
        let across = -dx * s + dy * c;
        let a = (self.length / 2.0).max(0.5);
        let b = (self.length / 4.0).max(0.5);
        (along / a).powi(2) + (across / b).powi(2)
    }
}

/// The grasp maps of the paper, filled over the windows.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspMaps {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// 1 inside a window, 0 outside.
    pub q: Vec<f32>,
    /// cos 2φ inside a window, 0 outside.
    pub cos: Vec<f32>,
    /// sin 2φ inside a window, 0 outside.
    pub sin: Vec<f32>,
    /// Opening / `width_scale_px` inside a window, 0 outside.
    pub opening: Vec<f32>,
    /// The angle terms' weight: inside a window how well its object defines the angle
    /// ([`angle_weight`] of its elongation), 1 outside.
    pub angle_weight: Vec<f32>,
}

/// Elongation from which an object's angle counts fully in the angle terms: a shape whose short
/// side is 3/4 of its long one or less.
pub const ELONGATION_DEFINED: f64 = 0.25;

/// The angle terms' weight of a window of `elongation`: 0 for a disc, rising to 1 at
/// [`ELONGATION_DEFINED`].
pub fn angle_weight(elongation: f64) -> f32 {
    (elongation / ELONGATION_DEFINED).clamp(0.0, 1.0) as f32
}

/// Fills the grasp maps of a `width`×`height` image over `windows`; where windows overlap, a
/// pixel takes the window it lies deepest in. `width_scale_px` is the opening that maps to 1.
pub fn grasp_maps(windows: &[Window], width: usize, height: usize, width_scale_px: f64) -> GraspMaps {
    let n = width * height;
    let mut maps = GraspMaps {
        width,
        height,
        q: vec![0.0; n],
        cos: vec![0.0; n],
        sin: vec![0.0; n],
        opening: vec![0.0; n],
        angle_weight: vec![1.0; n],
    };
    let mut depth_in = vec![f64::INFINITY; n];
    for w in windows {
        let reach = w.length / 2.0 + 1.0;
        let x0 = (w.x - reach).floor().max(0.0) as usize;
        let y0 = (w.y - reach).floor().max(0.0) as usize;
        let x1 = ((w.x + reach).ceil().max(0.0) as usize).min(width);
        let y1 = ((w.y + reach).ceil().max(0.0) as usize).min(height);
        let (c2, s2) = ((2.0 * w.angle).cos() as f32, (2.0 * w.angle).sin() as f32);
        let opening = (w.length / width_scale_px).clamp(0.0, 1.0) as f32;
        let weight = angle_weight(w.elongation);
        for y in y0..y1 {
            for x in x0..x1 {
                let r2 = w.radius2(x as f64, y as f64);
                let i = y * width + x;
                if r2 <= 1.0 && r2 < depth_in[i] {
                    depth_in[i] = r2;
                    maps.q[i] = 1.0;
                    maps.cos[i] = c2;
                    maps.sin[i] = s2;
                    maps.opening[i] = opening;
                    maps.angle_weight[i] = weight;
                }
            }
        }
    }
    maps
}

/// Angles tried for the shortest line (0.25° apart).
const STEPS: usize = 720;

/// The labels of every object of an object-index mask (0 the background, else index + 1),
/// ordered by mask value. Objects smaller than `min_area_px` pixels are left out.
pub fn label_objects(mask: &[u8], width: usize, height: usize, min_area_px: usize) -> Vec<ObjectLabel> {
    label_objects_with_fields(mask, width, height, min_area_px).into_iter().map(|(l, _)| l).collect()
}

/// [`label_objects`], each label with the object's field (for chords through other points).
pub fn label_objects_with_fields(
    mask: &[u8],
    width: usize,
    height: usize,
    min_area_px: usize,
) -> Vec<(ObjectLabel, ObjectField)> {
    let mut area = [0usize; 256];
    for &m in mask {
        area[m as usize] += 1;
    }
    (1..=255u8)
        .filter(|&v| area[v as usize] >= min_area_px.max(1))
        .filter_map(|v| label_object_with_field(mask, width, height, v))
        .collect()
}

/// How far past an object's nearest point a grasp from the camera reaches (m): the planner's
/// finger length less the clearance it keeps the palm above the seen point (5.5 − 1 cm).
pub fn finger_reach_m() -> f64 {
    let plan = ugrasp_robot::PlanConfig::default();
    plan.finger_length_m - plan.palm_clearance_m
}

/// Share of an object's depths nearer than what counts as its nearest point: a sensor's stray
/// pixels (an edge's flying pixel, a speck of noise) must not stand for the object's top.
const NEAREST_QUANTILE: f64 = 0.01;

/// The mask of what a grasp from the camera can reach: each object's pixels whose depth lies
/// within `reach_m` of the object's nearest point (its 1 % depth quantile; pixels without depth
/// left out). From above, a bottle's reachable part is its neck and cap, which the whole
/// silhouette's rule never labels; an object whose visible depth spans less than the reach
/// keeps every pixel. Objects smaller than `min_area_px` in the full mask are left out, as
/// [`label_objects`] leaves them.
pub fn within_reach(
    mask: &[u8],
    depth: &[f32],
    width: usize,
    height: usize,
    reach_m: f64,
    min_area_px: usize,
) -> Vec<u8> {
    match NearestPoints::of(mask, depth, width, height, min_area_px) {
        Some(nearest) => nearest.within(mask, depth, reach_m),
        None => vec![0; mask.len()],
    }
}

/// Whether a depth was measured.
fn seen(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Each object's nearest depth (its 1 % quantile), or none for an object left out (too small,
/// or no depth): what [`within_reach`] measures from.
struct NearestPoints([Option<f64>; 256]);

impl NearestPoints {
    /// `None` where the mask and the depth are not both `width`×`height`.
    fn of(mask: &[u8], depth: &[f32], width: usize, height: usize, min_area_px: usize) -> Option<Self> {
        if mask.len() != width * height || depth.len() != mask.len() {
            return None;
        }
        let mut area = [0usize; 256];
        let mut depths: Vec<Vec<f32>> = vec![Vec::new(); 256];
        for (&m, &d) in mask.iter().zip(depth) {
            area[m as usize] += 1;
            if m > 0 && seen(d) {
                depths[m as usize].push(d);
            }
        }
        let mut nearest = [None; 256];
        for (m, d) in depths.iter_mut().enumerate() {
            if !d.is_empty() && area[m] >= min_area_px.max(1) {
                let k = (NEAREST_QUANTILE * d.len() as f64) as usize;
                nearest[m] = Some(f64::from(*d.select_nth_unstable_by(k, f32::total_cmp).1));
            }
        }
        Some(Self(nearest))
    }

    /// The mask of each object's pixels within `reach_m` of its nearest point.
    fn within(&self, mask: &[u8], depth: &[f32], reach_m: f64) -> Vec<u8> {
        let keep = |m: u8, d: f32| self.0[m as usize].is_some_and(|n| seen(d) && f64::from(d) <= n + reach_m);
        mask.iter().zip(depth).map(|(&m, &d)| if keep(m, d) { m } else { 0 }).collect()
    }
}

/// How far past an object's nearest point its top lies (m): a bottle's cap, a box's top face.
const TOP_BAND_M: f64 = 0.005;

/// The labels on what a grasp can reach: per object the shortest line, across the part of it
/// within `reach_m` of its nearest point ([`within_reach`]), through the middle of its top (the
/// pixels within 5 mm of that point). The top, not the middle of the reachable part, because a
/// camera sees the side of what sticks up (a bottle's neck) beside its top, and a line through
/// the middle of both misses the neck's axis by its radius.
pub fn label_objects_within_reach(
    mask: &[u8],
    depth: &[f32],
    width: usize,
    height: usize,
    reach_m: f64,
    min_area_px: usize,
) -> Vec<ObjectLabel> {
    label_objects_within_reach_with_fields(mask, depth, width, height, reach_m, min_area_px)
        .into_iter()
        .map(|(l, _)| l)
        .collect()
}

/// [`label_objects_within_reach`], each label with the field of the object's reachable part
/// (for chords across it through other points or at other angles).
pub fn label_objects_within_reach_with_fields(
    mask: &[u8],
    depth: &[f32],
    width: usize,
    height: usize,
    reach_m: f64,
    min_area_px: usize,
) -> Vec<(ObjectLabel, ObjectField)> {
    let Some(nearest) = NearestPoints::of(mask, depth, width, height, min_area_px) else { return Vec::new() };
    let reachable = nearest.within(mask, depth, reach_m);
    let top = nearest.within(mask, depth, TOP_BAND_M.min(reach_m));
    let mut sums = vec![[0.0f64; 3]; 256];
    for (i, &m) in top.iter().enumerate() {
        let s = &mut sums[m as usize];
        *s = [s[0] + (i % width) as f64, s[1] + (i / width) as f64, s[2] + 1.0];
    }
    (1..=255u8)
        .filter(|&v| sums[v as usize][2] > 0.0)
        .filter_map(|v| {
            let [x, y, n] = sums[v as usize];
            label_object_through(&reachable, width, height, v, Some([x / n, y / n]))
        })
        .collect()
}

/// The label of the object with mask value `index`, or `None` if it has no pixel.
pub fn label_object(mask: &[u8], width: usize, height: usize, index: u8) -> Option<ObjectLabel> {
    label_object_with_field(mask, width, height, index).map(|(l, _)| l)
}

/// [`label_object`] with the object's field.
fn label_object_with_field(mask: &[u8], width: usize, height: usize, index: u8) -> Option<(ObjectLabel, ObjectField)> {
    label_object_through(mask, width, height, index, None)
}

/// [`label_object_with_field`] with the grasp line through `through` where given (the object
/// pixel nearest it where it falls off the object), else through the minimum-area rectangle's
/// centre as the paper draws it.
fn label_object_through(
    mask: &[u8],
    width: usize,
    height: usize,
    index: u8,
    through: Option<[f64; 2]>,
) -> Option<(ObjectLabel, ObjectField)> {
    if mask.len() != width * height {
        return None;
    }
    let field = ObjectField::new(mask, width, height, index)?;
    // The hull of the object's pixel squares: each row's outermost pixels' corners suffice.
    let mut corners = Vec::new();
    let mut area_px = 0;
    for y in 0..height {
        let row = &mask[y * width..(y + 1) * width];
        let mut first = None;
        let mut last = 0;
        for (x, &m) in row.iter().enumerate() {
            if m == index {
                area_px += 1;
                first.get_or_insert(x);
                last = x;
            }
        }
        if let Some(first) = first {
            let (l, r, t, b) = (first as f64 - 0.5, last as f64 + 0.5, y as f64 - 0.5, y as f64 + 0.5);
            corners.extend([Point::new(l, t), Point::new(l, b), Point::new(r, t), Point::new(r, b)]);
        }
    }
    if area_px == 0 {
        return None;
    }
    let hull = MultiPoint::from(corners).convex_hull();
    let rect = hull.minimum_rotated_rect()?;
    let pts: Vec<[f64; 2]> = rect.exterior().coords().take(4).map(|c| [c.x, c.y]).collect();
    let min_rect: [[f64; 2]; 4] = pts.clone().try_into().ok()?;
    let rect_centre = [pts.iter().map(|p| p[0]).sum::<f64>() / 4.0, pts.iter().map(|p| p[1]).sum::<f64>() / 4.0];
    let wanted = through.unwrap_or(rect_centre);
    let centre =
        if field.inside(wanted[0], wanted[1]) { wanted } else { nearest_pixel(mask, width, height, index, wanted)? };

    let chord = |a: f64| field.reach(centre, a, 1.0) + field.reach(centre, a, -1.0);
    // Every angle, then the middle of the run of angles within a hair of the shortest: for a
    // rectangle the shortest chord is flat around the normal and the pixel edges' noise would
    // otherwise pick a side of it.
    let lengths: Vec<f64> = (0..STEPS).map(|k| chord(-FRAC_PI_2 + PI * k as f64 / STEPS as f64)).collect();
    let (best_k, best_len) =
        lengths.iter().copied().enumerate().fold((0, f64::INFINITY), |b, (k, l)| if l < b.1 { (k, l) } else { b });
    let near = |k: usize| lengths[k % STEPS] <= best_len + (0.005 * best_len).max(0.25);
    let (mut lo, mut hi) = (0usize, 0usize);
    while lo + 1 < STEPS && near(best_k + STEPS - lo - 1) {
        lo += 1;
    }
    while hi + 1 < STEPS && near(best_k + hi + 1) {
        hi += 1;
    }
    let middle = best_k as f64 + (hi as f64 - lo as f64) / 2.0;
    let angle = wrap_angle(-FRAC_PI_2 + PI * middle / STEPS as f64);
    let (ends, width_px) = field.span(centre, angle);
    Some((ObjectLabel { index, area_px, rect_centre, min_rect, centre, angle, width_px, ends }, field))
}

/// σ of the blur that smooths an object's edges (px), and the kernel's reach.
const BLUR_SIGMA: f32 = 1.5;
const BLUR_RADIUS: i64 = 5;

/// One object of a mask as a smooth field: its indicator blurred by a Gaussian of σ = 1.5 px,
/// read bilinearly, with the edge where it crosses ½. The blur takes the staircase out of
/// slanted edges, so that chord lengths, and the angle of the shortest, do not jump with it.
#[derive(Debug, Clone)]
pub struct ObjectField {
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    values: Vec<f32>,
}

impl ObjectField {
    /// The field of the object with value `index` in a `width`×`height` mask; `None` if the mask
    /// has another size or no such pixel.
    pub fn new(mask: &[u8], width: usize, height: usize, index: u8) -> Option<Self> {
        if mask.len() != width * height {
            return None;
        }
        let (mut x_lo, mut y_lo, mut x_hi, mut y_hi) = (usize::MAX, usize::MAX, 0, 0);
        for (i, _) in mask.iter().enumerate().filter(|(_, &m)| m == index) {
            let (x, y) = (i % width, i / width);
            (x_lo, y_lo, x_hi, y_hi) = (x_lo.min(x), y_lo.min(y), x_hi.max(x), y_hi.max(y));
        }
        if x_lo == usize::MAX {
            return None;
        }
        const MARGIN: i64 = BLUR_RADIUS + 1;
        let (x0, y0) = (x_lo as i64 - MARGIN, y_lo as i64 - MARGIN);
        let (w, h) = ((x_hi - x_lo) + 1 + 2 * MARGIN as usize, (y_hi - y_lo) + 1 + 2 * MARGIN as usize);
        let mut values = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (u, v) = (x0 + x as i64, y0 + y as i64);
                if u >= 0 && v >= 0 && (u as usize) < width && (v as usize) < height {
                    values[y * w + x] = f32::from(u8::from(mask[v as usize * width + u as usize] == index));
                }
            }
        }
        let kernel: Vec<f32> =
            (-BLUR_RADIUS..=BLUR_RADIUS).map(|k| (-((k * k) as f32) / (2.0 * BLUR_SIGMA * BLUR_SIGMA)).exp()).collect();
        let total: f32 = kernel.iter().sum();
        let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
        let pass = |src: &[f32], along_x: bool| -> Vec<f32> {
            let mut out = vec![0.0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    let mut acc = 0.0;
                    for (k, kv) in kernel.iter().enumerate() {
                        let o = k as i64 - BLUR_RADIUS;
                        let (u, v) = if along_x { (x as i64 + o, y as i64) } else { (x as i64, y as i64 + o) };
                        if u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h {
                            acc += kv * src[v as usize * w + u as usize];
                        }
                    }
                    out[y * w + x] = acc;
                }
            }
            out
        };
        let values = pass(&pass(&values, true), false);
        Some(Self { x0, y0, w, h, values })
    }

    /// Whether (x, y) lies on the object.
    pub fn inside(&self, x: f64, y: f64) -> bool {
        let (fx, fy) = (x - self.x0 as f64, y - self.y0 as f64);
        if !(fx >= 0.0 && fy >= 0.0 && fx < (self.w - 1) as f64 && fy < (self.h - 1) as f64) {
            return false;
        }
        let (u, v) = (fx.floor() as usize, fy.floor() as usize);
        let (a, b) = ((fx - u as f64) as f32, (fy - v as f64) as f32);
        let at = |u: usize, v: usize| self.values[v * self.w + u];
        let top = at(u, v) * (1.0 - a) + at(u + 1, v) * a;
        let bottom = at(u, v + 1) * (1.0 - a) + at(u + 1, v + 1) * a;
        top * (1.0 - b) + bottom * b >= 0.5
    }

    /// How far the object reaches from `from` along angle `a` (`sign` 1 forwards, −1
    /// backwards): to the edge, found to 1/1000 px.
    pub fn reach(&self, from: [f64; 2], a: f64, sign: f64) -> f64 {
        let (dx, dy) = (a.cos() * sign, -a.sin() * sign);
        let (mut lo, mut t) = (0.0f64, 0.25f64);
        while self.inside(from[0] + dx * t, from[1] + dy * t) {
            lo = t;
            t += 0.25;
        }
        let mut hi = t;
        for _ in 0..8 {
            let mid = 0.5 * (lo + hi);
            if self.inside(from[0] + dx * mid, from[1] + dy * mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// The chord through `through` at angle `a`: its two edge points, or `None` if `through` is
    /// not on the object.
    pub fn chord(&self, through: [f64; 2], a: f64) -> Option<[[f64; 2]; 2]> {
        self.inside(through[0], through[1]).then(|| self.span(through, a).0)
    }

    /// The edge points reached from `from` both ways along angle `a`, and the distance between
    /// them (`from` need not be inside: a label centre on a sliver the blur thins out still gets
    /// its line).
    fn span(&self, from: [f64; 2], a: f64) -> ([[f64; 2]; 2], f64) {
        let (plus, minus) = (self.reach(from, a, 1.0), self.reach(from, a, -1.0));
        let (dx, dy) = (a.cos(), -a.sin());
        ([[from[0] + dx * plus, from[1] + dy * plus], [from[0] - dx * minus, from[1] - dy * minus]], plus + minus)
    }
}

fn nearest_pixel(mask: &[u8], width: usize, height: usize, index: u8, to: [f64; 2]) -> Option<[f64; 2]> {
    let mut best: Option<(f64, [f64; 2])> = None;
    for y in 0..height {
        for x in 0..width {
            if mask[y * width + x] == index {
                let d = (x as f64 - to[0]).powi(2) + (y as f64 - to[1]).powi(2);
                if best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, [x as f64, y as f64]));
                }
            }
        }
    }
    best.map(|(_, p)| p)
}
