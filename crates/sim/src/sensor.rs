//! The depth sensor models: what a real depth camera makes of the renderer's ideal depth.

use ugrasp_robot::SplitMix;

use crate::render::View;

/// An SR300-like depth sensor: range limits, holes at edges, on dark and on specular surfaces
/// seen head-on and at grazing angles, and axial noise growing with distance.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthSensor {
    /// Nearest measured depth (m).
    pub min_m: f64,
    /// Farthest measured depth (m).
    pub max_m: f64,
    /// A jump to a 4-neighbour beyond this marks an edge pixel (m).
    pub edge_jump_m: f64,
    /// Chance that an edge pixel has no depth.
    pub edge_hole_probability: f64,
    /// Albedo luminance below which a surface is too dark for the IR pattern.
    pub dark_albedo: f32,
    /// Chance that a dark pixel has no depth.
    pub dark_hole_probability: f64,
    /// A specular surface facing the camera closer than this cosine gives no depth.
    pub specular_cos: f32,
    /// A surface seen more obliquely than this cosine gives no depth.
    pub grazing_cos: f32,
    /// Add axial noise σ = 1.2 mm + 1.9 mm·(z − 0.4)² (the Kinect model of Nguyen et al. 2012).
    pub noise: bool,
    /// Depth unit (m): the SR300 reports 1/8 mm steps.
    pub quantum_m: f64,
}

impl Default for DepthSensor {
    fn default() -> Self {
        Self {
            min_m: 0.2,
            max_m: 1.5,
            edge_jump_m: 0.01,
            edge_hole_probability: 0.6,
            dark_albedo: 0.1,
            dark_hole_probability: 0.7,
            specular_cos: 0.985,
            grazing_cos: 0.12,
            noise: true,
            quantum_m: 0.000_125,
        }
    }
}

impl DepthSensor {
    /// A perfect sensor: only the range limits apply.
    pub fn ideal() -> Self {
        Self {
            edge_hole_probability: 0.0,
            dark_hole_probability: 0.0,
            specular_cos: 2.0,
            grazing_cos: -2.0,
            noise: false,
            quantum_m: 0.0,
            ..Self::default()
        }
    }

    /// The measured depth (m, 0 where missing) of a view; `seed` makes the noise reproducible.
    pub fn measure(&self, view: &View, seed: u64) -> Vec<f32> {
        let (w, h) = (view.width, view.height);
        let mut rng = SplitMix(seed);
        let mut out = vec![0.0f32; w * h];
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = f64::from(view.depth[i]);
                // Draw every pixel's random numbers, so a hole does not shift the others' noise.
                let (edge_draw, dark_draw, noise_draw) = (rng.uniform(), rng.uniform(), rng.normal());
                if !(z >= self.min_m && z <= self.max_m) {
                    continue;
                }
                let jump = [
                    (u > 0).then(|| i - 1),
                    (u + 1 < w).then(|| i + 1),
                    (v > 0).then(|| i - w),
                    (v + 1 < h).then(|| i + w),
                ]
                .into_iter()
                .flatten()
                .any(|n| (f64::from(view.depth[n]) - z).abs() > self.edge_jump_m || view.mask[n] != view.mask[i]);
                if jump && edge_draw < self.edge_hole_probability {
                    continue;
                }
                if view.albedo[i] < self.dark_albedo && dark_draw < self.dark_hole_probability {
                    continue;
                }
                if (view.shiny[i] && view.facing[i] > self.specular_cos) || view.facing[i] < self.grazing_cos {
                    continue;
                }
                let mut measured = z;
                if self.noise {
                    measured += noise_draw * (0.0012 + 0.0019 * (z - 0.4).powi(2));
                }
                if self.quantum_m > 0.0 {
                    measured = (measured / self.quantum_m).round() * self.quantum_m;
                }
                out[i] = measured as f32;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_robot::nalgebra::Isometry3;
    use ugrasp_robot::Camera;

    use crate::render::{looking_down, render};
    use crate::scene::Scene;

    fn small_camera() -> Camera {
        Camera { width: 80, height: 60, fx: 60.0, fy: 60.0, cx: 39.5, cy: 29.5, min_depth_m: 0.2, max_depth_m: 1.5 }
    }

    fn down(height: f64) -> Isometry3<f64> {
        looking_down(0.0, -0.5, height)
    }

    #[test]
    fn noise_grows_with_distance_and_holes_follow_the_rules() {
        let camera = small_camera();
        let sensor = DepthSensor::default();
        let spread = |height: f64| {
            let view = render(&Scene::empty(0.0, 0), &camera, &down(height), 1);
            let d = sensor.measure(&view, 3);
            let n = d.len() as f64;
            let mean = d.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
            let var = d.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / n;
            (mean, var.sqrt())
        };
        let (near_mean, near) = spread(0.45);
        let (far_mean, far) = spread(1.2);
        assert!(near > 0.0005 && near < 0.003, "σ at 0.45 m: {near}");
        assert!(far > 2.0 * near, "σ {far} at 1.2 m vs {near} at 0.45 m");
        // Depth along the optical axis is the plane's distance everywhere, not the ray length.
        assert!((near_mean - 0.45).abs() < 0.001 && (far_mean - 1.2).abs() < 0.002);
        // Out of range: nothing.
        let view = render(&Scene::empty(0.0, 0), &camera, &down(1.6), 1);
        assert!(sensor.measure(&view, 1).iter().all(|&d| d == 0.0));
        // The same seed gives the same frame.
        let view = render(&Scene::empty(0.0, 0), &camera, &down(0.5), 1);
        assert_eq!(sensor.measure(&view, 9), sensor.measure(&view, 9));
    }
}
