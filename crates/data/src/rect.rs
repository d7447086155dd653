//! Grasp rectangles in an image and the rectangle metric (Cornell / Jacquard "IoU accuracy").
//!
//! Conventions used everywhere in the project: pixel centres sit at integer coordinates, x to the
//! right, y down; an angle φ is anticlockwise as seen, so the closing line points along
//! (cos φ, −sin φ); angles are kept in [−π/2, π/2).

use geo::{Area, BooleanOps, Coord, LineString, Polygon};
use serde::{Deserialize, Serialize};

pub use ugrasp_model::wrap_angle;

/// The difference of two line angles, in [0, π/2] (the metric's angle wrap).
pub fn angle_difference(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

/// A grasp rectangle: centre, angle of the closing line, opening along it and jaw size across.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspRect {
    /// Centre column (px).
    pub x: f64,
    /// Centre row (px).
    pub y: f64,
    /// Angle of the closing line, anticlockwise as seen (rad, [−π/2, π/2)).
    pub angle: f64,
    /// Opening: the rectangle's side along the closing line (px).
    pub width: f64,
    /// Jaw size: the side across the closing line (px).
    pub jaw: f64,
}

impl GraspRect {
    /// A rectangle whose jaw is half its opening, as predicted grasps are drawn.
    pub fn from_grasp(x: f64, y: f64, angle: f64, width: f64) -> Self {
        Self { x, y, angle: wrap_angle(angle), width, jaw: width / 2.0 }
    }

    /// The unit vector of the closing line in image coordinates.
    pub fn direction(&self) -> [f64; 2] {
        [self.angle.cos(), -self.angle.sin()]
    }

    /// The corners in Cornell's order: p0→p1 is the opening edge, p1→p2 the jaw edge.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let [dx, dy] = self.direction();
        let (nx, ny) = (-dy, dx);
        let (hw, hj) = (self.width / 2.0, self.jaw / 2.0);
        let at = |a: f64, b: f64| [self.x + dx * a + nx * b, self.y + dy * a + ny * b];
        [at(-hw, -hj), at(hw, -hj), at(hw, hj), at(-hw, hj)]
    }

    /// The rectangle of four corners in Cornell's order; `None` if a coordinate is not finite
    /// or the opening edge has no length.
    pub fn from_corners(p: &[[f64; 2]; 4]) -> Option<Self> {
        if p.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let (dx, dy) = (p[1][0] - p[0][0], p[1][1] - p[0][1]);
        let width = dx.hypot(dy);
        if width <= 0.0 {
            return None;
        }
        let jaw = (p[2][0] - p[1][0]).hypot(p[2][1] - p[1][1]);
        let x = p.iter().map(|c| c[0]).sum::<f64>() / 4.0;
        let y = p.iter().map(|c| c[1]).sum::<f64>() / 4.0;
        Some(Self { x, y, angle: wrap_angle((-dy).atan2(dx)), width, jaw })
    }

    /// Whether every field is a finite number and the sides are positive.
    pub fn is_valid(&self) -> bool {
        [self.x, self.y, self.angle, self.width, self.jaw].iter().all(|v| v.is_finite())
            && self.width > 0.0
            && self.jaw > 0.0
    }

    /// The rectangle as a polygon.
    pub fn polygon(&self) -> Polygon<f64> {
        let c = self.corners();
        Polygon::new(LineString::from(c.iter().map(|p| Coord { x: p[0], y: p[1] }).collect::<Vec<_>>()), vec![])
    }

    /// Intersection over union with another rectangle, by exact polygon intersection.
    pub fn iou(&self, other: &GraspRect) -> f64 {
        let (a, b) = (self.polygon(), other.polygon());
        let inter = a.intersection(&b).unsigned_area();
        let union = a.unsigned_area() + b.unsigned_area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// The rectangle metric's thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RectMetric {
    /// IoU must exceed this.
    pub min_iou: f64,
    /// The angle difference must not exceed this (rad).
    pub max_angle: f64,
}

impl Default for RectMetric {
    fn default() -> Self {
        Self { min_iou: 0.25, max_angle: 30f64.to_radians() }
    }
}

impl RectMetric {
    /// Whether `predicted` matches one of `truth`: IoU above the threshold and the angle close enough.
    pub fn matches(&self, predicted: &GraspRect, truth: &[GraspRect]) -> bool {
        truth.iter().any(|t| {
            angle_difference(predicted.angle, t.angle) <= self.max_angle + 1e-12 && predicted.iou(t) > self.min_iou
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn corners_round_trip_and_angles_wrap() {
        for angle in [-1.5, -0.7, 0.0, 0.3, 1.2] {
            let r = GraspRect { x: 100.0, y: 80.0, angle, width: 40.0, jaw: 15.0 };
            let back = GraspRect::from_corners(&r.corners()).unwrap();
            assert!((back.x - r.x).abs() < 1e-9 && (back.y - r.y).abs() < 1e-9);
            assert!(angle_difference(back.angle, r.angle) < 1e-9);
            assert!((back.width - 40.0).abs() < 1e-9 && (back.jaw - 15.0).abs() < 1e-9);
        }
        assert!((wrap_angle(PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_difference(1.5, -1.5) - (PI - 3.0)).abs() < 1e-12);
        assert!(GraspRect::from_corners(&[[f64::NAN, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]).is_none());
    }

    #[test]
    fn iou_is_exact_for_shifted_and_turned_rectangles() {
        let a = GraspRect { x: 0.0, y: 0.0, angle: 0.0, width: 20.0, jaw: 10.0 };
        let shifted = GraspRect { x: 5.0, ..a };
        // Overlap 15×10 over the union 25×10.
        assert!((a.iou(&shifted) - 150.0 / 250.0).abs() < 1e-9);
        // A square against itself turned 45°: the octagon over the union.
        let sq = GraspRect { x: 0.0, y: 0.0, angle: 0.0, width: 2.0, jaw: 2.0 };
        let turned = GraspRect { angle: PI / 4.0, ..sq };
        let octagon = 8.0 * (2f64.sqrt() - 1.0);
        assert!((sq.iou(&turned) - octagon / (8.0 - octagon)).abs() < 1e-9);
        let metric = RectMetric::default();
        assert!(metric.matches(&shifted, &[a]));
        assert!(!metric.matches(&GraspRect { angle: 0.6, ..a }, &[a]), "34° off");
        assert!(!metric.matches(&GraspRect { x: 18.0, ..a }, &[a]), "IoU 2/38");
    }
}
