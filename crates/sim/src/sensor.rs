//! The depth sensor models: what a real depth camera makes of the renderer's ideal depth.
//!
//! One parametrised model covers the families a randomized world draws from: the SR300's
//! (holes at edges, on dark and specular surfaces, axial noise growing with distance), Dex-Net
//! 2.0's (a Gamma-distributed depth scale per frame with spatially correlated Gaussian noise), a stereo or
//! structured-light camera's (shadows where the projector cannot see, depth from a quantized
//! disparity), and any mix of them: each effect is off at its zero value.

use serde::{Deserialize, Serialize};
use ugrasp_robot::SplitMix;

use crate::render::View;

/// A depth sensor: range limits, holes, noise and quantization (each field's doc says its
/// effect; each is off at 0 or `false` unless said otherwise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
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
    /// A specular surface facing the camera closer than this cosine gives no depth (above 1:
    /// never).
    pub specular_cos: f32,
    /// A surface seen more obliquely than this cosine gives no depth (below −1: never).
    pub grazing_cos: f32,
    /// Axial noise σ = 1.2 mm + 1.9 mm·(z − 0.4)² (the Kinect model of Nguyen et al. 2012).
    pub axial_noise: bool,
    /// A depth scale error: each frame's depth times one Gamma draw of this shape k and scale
    /// 1/k (mean 1, σ 1/√k; Dex-Net 2.0's camera bias, k = 1000).
    pub gamma_shape: f64,
    /// Spatially correlated additive noise σ (m): Gaussian on a coarse grid, interpolated.
    pub correlated_sigma_m: f64,
    /// That grid's cell (px).
    pub correlated_cell_px: f64,
    /// A projector (or second camera) this far to the camera's right (m): surfaces it cannot
    /// see have no depth (the shadow beside every object of a stereo or structured-light camera).
    pub projector_baseline_m: f64,
    /// Depth from disparity quantized to this many pixels (needs the baseline): steps growing
    /// with the square of the distance.
    pub disparity_quantum_px: f64,
    /// Depth unit (m): the SR300 reports 1/8 mm steps.
    pub quantum_m: f64,
}

impl Default for DepthSensor {
    /// The SR300 model.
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
            axial_noise: true,
            gamma_shape: 0.0,
            correlated_sigma_m: 0.0,
            correlated_cell_px: 16.0,
            projector_baseline_m: 0.0,
            disparity_quantum_px: 0.0,
            quantum_m: 0.000_125,
        }
    }
}

impl DepthSensor {
    /// The SR300-like sensor of the live world (the default).
    pub fn sr300() -> Self {
        Self::default()
    }

    /// A perfect sensor: only the range limits apply.
    pub fn ideal() -> Self {
        Self {
            edge_hole_probability: 0.0,
            dark_hole_probability: 0.0,
            specular_cos: 2.0,
            grazing_cos: -2.0,
            axial_noise: false,
            quantum_m: 0.0,
            ..Self::default()
        }
    }

    /// Dex-Net 2.0's noise: a Gamma depth scale per frame (k = 1000) and correlated Gaussian noise
    /// (σ 2 mm on 16 px cells), light edge dropouts, no IR-specific holes.
    pub fn dexnet() -> Self {
        Self {
            edge_hole_probability: 0.2,
            dark_hole_probability: 0.0,
            specular_cos: 2.0,
            grazing_cos: 0.05,
            axial_noise: false,
            gamma_shape: 1000.0,
            correlated_sigma_m: 0.002,
            correlated_cell_px: 16.0,
            quantum_m: 0.001,
            ..Self::default()
        }
    }

    /// An active stereo camera: a projector 5 cm to the right casting shadows, disparity in
    /// 1/8 px steps, edge dropouts and holes on dark and specular surfaces.
    pub fn stereo() -> Self {
        Self {
            edge_hole_probability: 0.8,
            dark_hole_probability: 0.5,
            dark_albedo: 0.06,
            axial_noise: false,
            correlated_sigma_m: 0.0008,
            correlated_cell_px: 4.0,
            projector_baseline_m: 0.05,
            disparity_quantum_px: 0.125,
            quantum_m: 0.0001,
            ..Self::default()
        }
    }

    /// The model of a name (`sr300`, `ideal`, `dexnet`, `stereo`).
    pub fn named(name: &str) -> Result<Self, String> {
        match name {
            "sr300" => Ok(Self::sr300()),
            "ideal" => Ok(Self::ideal()),
            "dexnet" => Ok(Self::dexnet()),
            "stereo" => Ok(Self::stereo()),
            other => Err(format!("unknown depth model `{other}` (sr300, ideal, dexnet, stereo)")),
        }
    }

    /// Checks the values; the reason names the field.
    pub fn validate(&self) -> Result<(), String> {
        let probability = |name: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(format!("{name}: a probability in [0, 1], got {p}"))
            }
        };
        if !(self.min_m >= 0.0 && self.min_m < self.max_m && self.max_m.is_finite()) {
            return Err(format!("min_m, max_m: 0 ≤ min_m < max_m, got {} and {}", self.min_m, self.max_m));
        }
        if !(self.edge_jump_m > 0.0 && self.edge_jump_m.is_finite()) {
            return Err(format!("edge_jump_m: a positive distance (m), got {}", self.edge_jump_m));
        }
        probability("edge_hole_probability", self.edge_hole_probability)?;
        probability("dark_hole_probability", self.dark_hole_probability)?;
        if !(0.0..=1.0).contains(&self.dark_albedo) {
            return Err(format!("dark_albedo: a luminance in [0, 1], got {}", self.dark_albedo));
        }
        if self.specular_cos.is_nan() || self.grazing_cos.is_nan() {
            return Err("specular_cos, grazing_cos: numbers (above 1 or below −1 turn them off)".into());
        }
        if !(self.gamma_shape == 0.0 || (self.gamma_shape >= 1.0 && self.gamma_shape.is_finite())) {
            return Err(format!("gamma_shape: 0 (off) or at least 1, got {}", self.gamma_shape));
        }
        if !(0.0..=0.05).contains(&self.correlated_sigma_m) {
            return Err(format!("correlated_sigma_m: in [0, 0.05] m, got {}", self.correlated_sigma_m));
        }
        if !(self.correlated_cell_px >= 1.0 && self.correlated_cell_px <= 1000.0) {
            return Err(format!("correlated_cell_px: in [1, 1000] px, got {}", self.correlated_cell_px));
        }
        if !(0.0..=0.5).contains(&self.projector_baseline_m) {
            return Err(format!("projector_baseline_m: in [0, 0.5] m, got {}", self.projector_baseline_m));
        }
        if !(0.0..=4.0).contains(&self.disparity_quantum_px) {
            return Err(format!("disparity_quantum_px: in [0, 4] px, got {}", self.disparity_quantum_px));
        }
        if self.disparity_quantum_px > 0.0 && self.projector_baseline_m == 0.0 {
            return Err("disparity_quantum_px: needs projector_baseline_m > 0 (a disparity needs a baseline)".into());
        }
        if !(0.0..=0.01).contains(&self.quantum_m) {
            return Err(format!("quantum_m: in [0, 0.01] m, got {}", self.quantum_m));
        }
        Ok(())
    }

    /// The measured depth (m, 0 where missing) of a view; `seed` makes the noise reproducible.
    pub fn measure(&self, view: &View, seed: u64) -> Vec<f32> {
        let (w, h) = (view.width, view.height);
        let mut rng = SplitMix(seed);
        // The effects beyond the SR300's draw from streams of their own, so that turning one
        // on leaves the others' numbers as they were.
        let gain = if self.gamma_shape > 0.0 {
            gamma_unit(self.gamma_shape, &mut SplitMix(seed ^ 0x6A44_A000_0000_0001))
        } else {
            1.0
        };
        let correlated = (self.correlated_sigma_m > 0.0)
            .then(|| CorrelatedNoise::new(w, h, self.correlated_cell_px, SplitMix(seed ^ 0xC022_E1A7_ED00_0002)));
        let shadowed = (self.projector_baseline_m > 0.0).then(|| self.projector_shadows(view));
        let disparity_scale = view.focal_px * self.projector_baseline_m;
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
                if shadowed.as_ref().is_some_and(|s| s[i]) {
                    continue;
                }
                let mut measured = z;
                if self.axial_noise {
                    measured += noise_draw * (0.0012 + 0.0019 * (z - 0.4).powi(2));
                }
                measured *= gain;
                if let Some(c) = &correlated {
                    measured += self.correlated_sigma_m * c.at(u as f64, v as f64);
                }
                if self.disparity_quantum_px > 0.0 && measured > 0.0 {
                    let d = disparity_scale / measured;
                    let stepped = (d / self.disparity_quantum_px).round().max(1.0) * self.disparity_quantum_px;
                    measured = disparity_scale / stepped;
                }
                if self.quantum_m > 0.0 {
                    measured = (measured / self.quantum_m).round() * self.quantum_m;
                }
                out[i] = measured as f32;
            }
        }
        out
    }

    /// Pixels the projector, `projector_baseline_m` to the camera's right, cannot see: a point
    /// at column u and depth z falls on the projector's column u − f·b/z; scanning each row from
    /// the right, a point whose projector column is not left of every point before it is behind
    /// one of them.
    fn projector_shadows(&self, view: &View) -> Vec<bool> {
        let (w, h) = (view.width, view.height);
        let fb = view.focal_px * self.projector_baseline_m;
        let mut shadowed = vec![false; w * h];
        for v in 0..h {
            let mut leftmost = f64::INFINITY;
            for u in (0..w).rev() {
                let z = f64::from(view.depth[v * w + u]);
                if z <= 0.0 {
                    continue;
                }
                let column = u as f64 - fb / z;
                // Half a pixel of slack: a slanted surface's own samples do not shadow each other.
                if column > leftmost + 0.5 {
                    shadowed[v * w + u] = true;
                } else {
                    leftmost = leftmost.min(column);
                }
            }
        }
        shadowed
    }
}

/// A Gamma(k, 1/k) draw (mean 1), by Marsaglia and Tsang's method (k ≥ 1).
fn gamma_unit(k: f64, rng: &mut SplitMix) -> f64 {
    let d = k - 1.0 / 3.0;
    let c = 1.0 / (9.0 * d).sqrt();
    loop {
        let x = rng.normal();
        let v = (1.0 + c * x).powi(3);
        if v <= 0.0 {
            continue;
        }
        let u = rng.uniform();
        if u.ln() < 0.5 * x * x + d - d * v + d * v.ln() {
            return d * v / k;
        }
    }
}

/// Unit Gaussian noise on a grid of cells, bilinearly interpolated: neighbouring pixels move
/// together, as a depth camera's low-frequency error does.
struct CorrelatedNoise {
    cell: f64,
    columns: usize,
    grid: Vec<f64>,
}

impl CorrelatedNoise {
    fn new(w: usize, h: usize, cell: f64, mut rng: SplitMix) -> Self {
        let columns = (w as f64 / cell).ceil() as usize + 2;
        let rows = (h as f64 / cell).ceil() as usize + 2;
        // Bilinear interpolation averages four draws, shrinking σ between the grid points;
        // the draws are scaled so that a pixel's σ is 1 on average over a cell.
        let scale = 1.0 / (4.0f64 / 9.0).sqrt();
        let grid = (0..columns * rows).map(|_| rng.normal() * scale).collect();
        Self { cell, columns, grid }
    }

    fn at(&self, u: f64, v: f64) -> f64 {
        let (x, y) = (u / self.cell, v / self.cell);
        let (cx, cy) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = (x - cx as f64, y - cy as f64);
        let g = |i: usize, j: usize| self.grid[j * self.columns + i];
        g(cx, cy) * (1.0 - fx) * (1.0 - fy)
            + g(cx + 1, cy) * fx * (1.0 - fy)
            + g(cx, cy + 1) * (1.0 - fx) * fy
            + g(cx + 1, cy + 1) * fx * fy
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
