//! A randomized world (domain randomization, Tobin et al. 2017): the named ranges each scene's
//! camera, lights, table, object appearances, colour image and depth sensor are drawn from
//! (`config/world/randomized.toml`), and the draws. Today's fixed world (one white light, the
//! checkered table, the SR300 model) lies inside the shipped ranges.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ugrasp_robot::nalgebra::{Isometry3, Vector3};
use ugrasp_robot::{Camera, SplitMix};

use crate::mesh::{MeshModel, MeshSpec};
use crate::render::{look_at, Light, Lighting};
use crate::scene::{Material, Scene, Texture};
use crate::sensor::DepthSensor;

/// Every range a randomized world draws from, by section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldRanges {
    /// The camera's intrinsics and framing (a dataset's views; the live camera stays on the arm).
    pub camera: CameraRanges,
    /// The lights.
    pub lights: LightRanges,
    /// The table's appearance.
    pub table: TableRanges,
    /// The objects' appearances.
    pub objects: ObjectRanges,
    /// The colour image's exposure, blur and noise.
    pub image: ImageRanges,
    /// The depth sensor models, by name, one drawn per scene by weight.
    pub depth: BTreeMap<String, DepthModel>,
}

/// The camera's intrinsics and framing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraRanges {
    /// Vertical field of view (deg); the image size stays the camera's.
    pub vertical_fov_deg: [f64; 2],
    /// Largest shift of the principal point from the camera's, each axis (px).
    pub principal_offset_px: f64,
    /// Distance from the camera to the point it looks at (m).
    pub distance_m: [f64; 2],
    /// Tilt of the optical axis from straight down, for the views that are not side views (deg).
    pub pitch_deg: [f64; 2],
    /// Rotation of the image about the optical axis (deg).
    pub roll_deg: [f64; 2],
}

/// The lights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightRanges {
    /// Fewest and most distant lights.
    pub count: [usize; 2],
    /// Each light's elevation above the table (deg).
    pub elevation_deg: [f64; 2],
    /// The lights' summed strength on a surface facing them.
    pub strength: [f64; 2],
    /// The ambient share.
    pub ambient: [f64; 2],
    /// Largest relative change of a light's red and blue from white (its colour temperature).
    pub tint: f64,
    /// Share of scenes whose objects cast shadows.
    pub shadows: f64,
}

/// The table's appearance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableRanges {
    /// Patterns drawn from, uniformly: `plain`, `noise`, `wood`, `checker`, `speckle`.
    pub looks: Vec<String>,
    /// Luminance of its base colour.
    pub brightness: [f64; 2],
    /// Saturation of its base colour (0 grey).
    pub saturation: [f64; 2],
    /// How much darker the pattern's second colour is (share of the base).
    pub contrast: [f64; 2],
    /// The pattern's size (m).
    pub scale_m: [f64; 2],
}

/// The objects' appearances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectRanges {
    /// Share of objects whose colour is redrawn from any hue instead of the scene's palette.
    pub recolor: f64,
    /// Share of objects with a pattern (stripes, checker, noise, wood, speckle).
    pub textured: f64,
    /// Share of glossy objects (a highlight, and a hole in the depth seen head-on).
    pub glossy: f64,
    /// Mesh files the `meshes` family (the `mesh` kind) draws from, uniformly; paths relative
    /// to the world file.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub meshes: Vec<MeshSpec>,
    /// The meshes loaded from `meshes` (by [`WorldRanges::from_file`] or
    /// [`ObjectRanges::load_meshes`]).
    #[serde(skip)]
    pub loaded: Vec<Arc<MeshModel>>,
    /// Each mesh file refused, with its reason: the world goes on without it.
    #[serde(skip)]
    pub refused: Vec<String>,
}

impl ObjectRanges {
    /// Loads every file of `meshes` (relative to `base`): the good ones into `loaded`, each bad
    /// one's error (naming the file) into `refused`. Each path is rewritten as resolved, so the
    /// ranges written into a dataset's index name files that load from where it was made.
    pub fn load_meshes(&mut self, base: &Path) {
        self.loaded.clear();
        self.refused.clear();
        for spec in &mut self.meshes {
            if spec.file.is_relative() {
                spec.file = base.join(&spec.file);
            }
            match MeshModel::load(spec, Path::new("")) {
                Ok(model) => self.loaded.push(Arc::new(model)),
                Err(e) => self.refused.push(e),
            }
        }
    }
}

/// The colour image's exposure, blur and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImageRanges {
    /// Exposure change (stops: the image times 2^ev).
    pub exposure_ev: [f64; 2],
    /// Gaussian blur σ (px; 0 sharp).
    pub blur_sigma_px: [f64; 2],
    /// Per-pixel colour noise σ (share of full scale).
    pub noise_sigma: [f64; 2],
    /// Largest relative white-balance error per channel.
    pub white_balance: f64,
}

/// A depth sensor model of the mix: its weight and parameters. Without `sensor`, the table's
/// name must be a known model (`sr300`, `ideal`, `dexnet`, `stereo`: [`DepthSensor::named`]);
/// with it, each field left out takes the SR300 model's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthModel {
    /// Relative chance of being drawn.
    pub weight: f64,
    /// The sensor, if not the named model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<DepthSensor>,
}

impl DepthModel {
    /// A known model by weight.
    pub fn named(weight: f64) -> Self {
        Self { weight, sensor: None }
    }

    /// The sensor of the model named `name`.
    pub fn sensor(&self, name: &str) -> Result<DepthSensor, String> {
        match &self.sensor {
            Some(sensor) => Ok(sensor.clone()),
            None => DepthSensor::named(name).map_err(|e| format!("{e}; or give its `sensor = {{ … }}`")),
        }
    }
}

impl Default for CameraRanges {
    fn default() -> Self {
        // The SR300's 53.8° lies inside, so do today's 0.40–0.60 m top-down views.
        Self {
            vertical_fov_deg: [43.0, 58.0],
            principal_offset_px: 10.0,
            distance_m: [0.35, 0.65],
            pitch_deg: [0.0, 45.0],
            roll_deg: [-180.0, 180.0],
        }
    }
}

impl Default for LightRanges {
    fn default() -> Self {
        Self {
            count: [1, 3],
            elevation_deg: [25.0, 88.0],
            strength: [0.4, 0.9],
            ambient: [0.15, 0.45],
            tint: 0.15,
            shadows: 0.75,
        }
    }
}

impl Default for TableRanges {
    fn default() -> Self {
        Self {
            looks: ["plain", "noise", "wood", "checker", "speckle"].map(String::from).to_vec(),
            brightness: [0.2, 0.85],
            saturation: [0.0, 0.45],
            contrast: [0.05, 0.45],
            scale_m: [0.008, 0.08],
        }
    }
}

impl Default for ObjectRanges {
    fn default() -> Self {
        Self { recolor: 0.5, textured: 0.5, glossy: 0.2, meshes: Vec::new(), loaded: Vec::new(), refused: Vec::new() }
    }
}

impl Default for ImageRanges {
    fn default() -> Self {
        Self { exposure_ev: [-0.7, 0.5], blur_sigma_px: [0.0, 1.2], noise_sigma: [0.0, 0.03], white_balance: 0.08 }
    }
}

impl Default for WorldRanges {
    fn default() -> Self {
        Self {
            camera: CameraRanges::default(),
            lights: LightRanges::default(),
            table: TableRanges::default(),
            objects: ObjectRanges::default(),
            image: ImageRanges::default(),
            depth: ["sr300", "dexnet", "stereo"].map(|name| (name.to_owned(), DepthModel::named(1.0))).into(),
        }
    }
}

/// The table patterns a config may name.
pub const TABLE_LOOKS: [&str; 5] = ["plain", "noise", "wood", "checker", "speckle"];

impl WorldRanges {
    /// Reads and checks a world file and loads the meshes it lists; the error names the file
    /// and the key.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let mut ranges = Self::read(path)?;
        ranges.objects.load_meshes(path.parent().unwrap_or(Path::new(".")));
        Ok(ranges)
    }

    /// Reads and checks a world file without loading its meshes (`objects.loaded` stays
    /// empty): a check of the file that costs no mesh decomposition.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let ranges: Self = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        ranges.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(ranges)
    }

    /// Checks every range; the reason names the key (`lights.count: …`).
    pub fn validate(&self) -> Result<(), String> {
        let span = |key: &str, r: [f64; 2], lo: f64, hi: f64| {
            if r[0].is_finite() && r[1].is_finite() && lo <= r[0] && r[0] <= r[1] && r[1] <= hi {
                Ok(())
            } else {
                Err(format!("{key}: [low, high] with {lo} ≤ low ≤ high ≤ {hi}, got {r:?}"))
            }
        };
        let share = |key: &str, p: f64| {
            if (0.0..=1.0).contains(&p) {
                Ok(())
            } else {
                Err(format!("{key}: a share in [0, 1], got {p}"))
            }
        };
        let c = &self.camera;
        span("camera.vertical_fov_deg", c.vertical_fov_deg, 10.0, 120.0)?;
        span("camera.distance_m", c.distance_m, 0.2, 1.5)?;
        span("camera.pitch_deg", c.pitch_deg, 0.0, 80.0)?;
        span("camera.roll_deg", c.roll_deg, -180.0, 180.0)?;
        if !(0.0..=100.0).contains(&c.principal_offset_px) {
            return Err(format!("camera.principal_offset_px: in [0, 100] px, got {}", c.principal_offset_px));
        }
        let l = &self.lights;
        if !(l.count[0] >= 1 && l.count[0] <= l.count[1] && l.count[1] <= 8) {
            return Err(format!("lights.count: [fewest, most] with 1 ≤ fewest ≤ most ≤ 8, got {:?}", l.count));
        }
        span("lights.elevation_deg", l.elevation_deg, 1.0, 90.0)?;
        span("lights.strength", l.strength, 0.0, 3.0)?;
        span("lights.ambient", l.ambient, 0.0, 1.0)?;
        share("lights.tint", l.tint)?;
        share("lights.shadows", l.shadows)?;
        let t = &self.table;
        if t.looks.is_empty() {
            return Err(format!("table.looks: at least one of {}", TABLE_LOOKS.join(", ")));
        }
        if let Some(bad) = t.looks.iter().find(|n| !TABLE_LOOKS.contains(&n.as_str())) {
            return Err(format!("table.looks: unknown look `{bad}` ({})", TABLE_LOOKS.join(", ")));
        }
        span("table.brightness", t.brightness, 0.0, 1.0)?;
        span("table.saturation", t.saturation, 0.0, 1.0)?;
        span("table.contrast", t.contrast, 0.0, 1.0)?;
        span("table.scale_m", t.scale_m, 0.001, 1.0)?;
        share("objects.recolor", self.objects.recolor)?;
        share("objects.textured", self.objects.textured)?;
        share("objects.glossy", self.objects.glossy)?;
        let i = &self.image;
        span("image.exposure_ev", i.exposure_ev, -4.0, 4.0)?;
        span("image.blur_sigma_px", i.blur_sigma_px, 0.0, 10.0)?;
        span("image.noise_sigma", i.noise_sigma, 0.0, 0.5)?;
        share("image.white_balance", i.white_balance)?;
        if self.depth.is_empty() {
            return Err("depth: at least one model (e.g. [depth.sr300] weight = 1)".into());
        }
        for (name, model) in &self.depth {
            if !(model.weight >= 0.0 && model.weight.is_finite()) {
                return Err(format!("depth.{name}.weight: a non-negative number, got {}", model.weight));
            }
            model
                .sensor(name)
                .map_err(|e| format!("depth.{name}: {e}"))?
                .validate()
                .map_err(|e| format!("depth.{name}.sensor.{e}"))?;
        }
        if self.depth.values().all(|m| m.weight == 0.0) {
            return Err("depth: every model's weight is 0".into());
        }
        Ok(())
    }

    /// One scene's look drawn from the ranges (the same `rng` state gives the same look).
    pub fn draw_look(&self, rng: &mut SplitMix) -> Look {
        let l = &self.lights;
        let count = l.count[0] + (rng.next_u64() % (l.count[1] - l.count[0] + 1) as u64) as usize;
        let total = rng.range(l.strength[0], l.strength[1]);
        let shares: Vec<f64> = (0..count).map(|_| rng.range(0.3, 1.0)).collect();
        let sum: f64 = shares.iter().sum();
        let lights = shares
            .iter()
            .map(|share| {
                let (elevation, azimuth) = (
                    rng.range(l.elevation_deg[0], l.elevation_deg[1]).to_radians(),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                let warmth = rng.range(-l.tint, l.tint);
                let strength = total * share / sum;
                Light {
                    direction: Vector3::new(
                        elevation.cos() * azimuth.cos(),
                        elevation.cos() * azimuth.sin(),
                        elevation.sin(),
                    ),
                    color: [strength * (1.0 + warmth), strength, strength * (1.0 - warmth)],
                }
            })
            .collect();
        let lighting =
            Lighting { lights, ambient: rng.range(l.ambient[0], l.ambient[1]), shadows: rng.uniform() < l.shadows };
        let t = &self.table;
        let look = t.looks[(rng.next_u64() % t.looks.len() as u64) as usize].clone();
        let base = random_colour(rng, t.brightness, t.saturation);
        let darker = 1.0 - rng.range(t.contrast[0], t.contrast[1]) as f32;
        let second = base.map(|c| c * darker);
        let scale = rng.range(t.scale_m[0], t.scale_m[1]);
        let texture = match look.as_str() {
            "noise" => Texture::Noise { scale_m: scale, second },
            "wood" => Texture::Wood { period_m: scale, second },
            "checker" => Texture::Checker { cell_m: scale, second },
            "speckle" => Texture::Speckle { cell_m: scale * 0.25, density: rng.range(0.05, 0.3), second },
            _ => Texture::Plain,
        };
        let table = Material { color: base, texture, shiny: false };
        let i = &self.image;
        let image = Some(ImageEffects {
            gain: 2f64.powf(rng.range(i.exposure_ev[0], i.exposure_ev[1])),
            white_balance: [0; 3].map(|_| 1.0 + rng.range(-i.white_balance, i.white_balance)),
            blur_sigma_px: rng.range(i.blur_sigma_px[0], i.blur_sigma_px[1]),
            noise_sigma: rng.range(i.noise_sigma[0], i.noise_sigma[1]),
            noise_seed: rng.next_u64(),
        });
        let total_weight: f64 = self.depth.values().map(|m| m.weight).sum();
        let mut pick = rng.uniform() * total_weight;
        let (depth_model, sensor) = self
            .depth
            .iter()
            .find(|(_, m)| {
                pick -= m.weight;
                m.weight > 0.0 && pick < 0.0
            })
            .or_else(|| self.depth.iter().rev().find(|(_, m)| m.weight > 0.0))
            .map(|(name, m)| (name.clone(), m.sensor(name).unwrap_or_default()))
            .expect("validated: a model with weight");
        Look { lighting, table, table_look: look, image, depth_model, sensor }
    }

    /// Redraws the objects' appearances of `scene` (their shapes and poses stay).
    pub fn restyle_objects(&self, scene: &mut Scene, rng: &mut SplitMix) {
        let o = &self.objects;
        for object in &mut scene.objects {
            let (recolor, textured, glossy) =
                (rng.uniform() < o.recolor, rng.uniform() < o.textured, rng.uniform() < o.glossy);
            let colour = random_colour(rng, [0.05, 0.9], [0.2, 1.0]);
            let second = random_colour(rng, [0.05, 0.9], [0.0, 1.0]);
            let scale = rng.range(0.006, 0.03);
            let pattern = rng.next_u64() % 5;
            let material = &mut object.material;
            if recolor {
                material.color = colour;
            }
            if textured {
                material.texture = match pattern {
                    0 => Texture::Stripes { period_m: scale, second },
                    1 => Texture::Checker { cell_m: scale, second },
                    2 => Texture::Noise { scale_m: scale, second },
                    3 => Texture::Wood { period_m: scale * 0.5, second },
                    _ => Texture::Speckle { cell_m: scale * 0.3, density: 0.2, second },
                };
            } else {
                material.texture = Texture::Plain;
            }
            material.shiny = glossy;
        }
    }

    /// The camera's intrinsics for one view: `camera`'s image size, a field of view and a
    /// principal point drawn from the ranges.
    pub fn draw_intrinsics(&self, camera: &Camera, rng: &mut SplitMix) -> Camera {
        let c = &self.camera;
        let fov = rng.range(c.vertical_fov_deg[0], c.vertical_fov_deg[1]).to_radians();
        let focal = f64::from(camera.height) / 2.0 / (fov / 2.0).tan();
        let offset = c.principal_offset_px;
        Camera {
            fx: focal,
            fy: focal,
            cx: (f64::from(camera.width) - 1.0) / 2.0 + rng.range(-offset, offset),
            cy: (f64::from(camera.height) - 1.0) / 2.0 + rng.range(-offset, offset),
            ..*camera
        }
    }

    /// A view of `target` from `distance_m`, its optical axis `pitch_deg` from straight down,
    /// standing on the side of azimuth `azimuth` (rad), the image turned by `roll_deg`.
    pub fn pitched_view(
        target: &Vector3<f64>,
        distance_m: f64,
        pitch_deg: f64,
        azimuth: f64,
        roll_deg: f64,
    ) -> Isometry3<f64> {
        let pitch = pitch_deg.to_radians();
        let horizontal = Vector3::new(azimuth.cos(), azimuth.sin(), 0.0);
        let eye = target + (Vector3::z() * pitch.cos() - horizontal * pitch.sin()) * distance_m;
        let z = (target - eye).normalize();
        // Unrolled: image x along the tilt's axis (the table at the bottom of a pitched view).
        let x0 = horizontal.cross(&Vector3::z());
        let x0 = (x0 - z * x0.dot(&z)).normalize();
        let y0 = z.cross(&x0);
        let roll = roll_deg.to_radians();
        look_at(&eye, target, &(x0 * roll.cos() + y0 * roll.sin()))
    }
}

/// A colour of a random hue with a luminance and saturation drawn from the ranges.
fn random_colour(rng: &mut SplitMix, luminance: [f64; 2], saturation: [f64; 2]) -> [f32; 3] {
    let hue = rng.range(0.0, 6.0);
    let (s, y) = (rng.range(saturation[0], saturation[1]), rng.range(luminance[0], luminance[1]));
    // A fully saturated colour of the hue, then mixed with grey.
    let x = 1.0 - (hue % 2.0 - 1.0).abs();
    let pure = match hue as u32 {
        0 => [1.0, x, 0.0],
        1 => [x, 1.0, 0.0],
        2 => [0.0, 1.0, x],
        3 => [0.0, x, 1.0],
        4 => [x, 0.0, 1.0],
        _ => [1.0, 0.0, x],
    };
    let mixed = pure.map(|c| 1.0 - s + s * c);
    let luma = 0.299 * mixed[0] + 0.587 * mixed[1] + 0.114 * mixed[2];
    mixed.map(|c| (c * y / luma).clamp(0.0, 1.0) as f32)
}

/// One scene's look: what a renderer and a sensor take from the ranges.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// The lights.
    pub lighting: Lighting,
    /// The table's material.
    pub table: Material,
    /// The table's pattern's name.
    pub table_look: String,
    /// What happens to the colour image (none: it stays as rendered).
    pub image: Option<ImageEffects>,
    /// The depth model's name.
    pub depth_model: String,
    /// The depth sensor.
    pub sensor: DepthSensor,
}

impl Look {
    /// The fixed world's look: the default light, the checkered table, the image as rendered,
    /// and the depth model of this name ([`DepthSensor::named`]).
    pub fn fixed(depth_model: &str) -> Result<Self, String> {
        Ok(Self {
            lighting: Lighting::default(),
            table: Scene::empty(0.0, 0).table,
            table_look: "checker".into(),
            image: None,
            depth_model: depth_model.into(),
            sensor: DepthSensor::named(depth_model)?,
        })
    }
}

/// What a camera's colour pipeline does to the rendered image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEffects {
    /// Exposure gain.
    pub gain: f64,
    /// Per-channel white-balance gain.
    pub white_balance: [f64; 3],
    /// Gaussian blur σ (px).
    pub blur_sigma_px: f64,
    /// Per-pixel noise σ (share of full scale).
    pub noise_sigma: f64,
    /// The noise's seed.
    pub noise_seed: u64,
}

impl ImageEffects {
    /// Applies the effects to an rgb8 image of `width` columns, in place.
    pub fn apply(&self, rgb: &mut [u8], width: usize) {
        let height = rgb.len() / 3 / width.max(1);
        let mut image: Vec<f32> = rgb.iter().map(|&c| f32::from(c) / 255.0).collect();
        if self.blur_sigma_px > 0.05 {
            blur(&mut image, width, height, self.blur_sigma_px);
        }
        let mut rng = SplitMix(self.noise_seed);
        for (k, value) in image.iter_mut().enumerate() {
            let gain = self.gain * self.white_balance[k % 3];
            let noisy = f64::from(*value) * gain + self.noise_sigma * pixel_noise(&mut rng);
            *value = noisy.clamp(0.0, 1.0) as f32;
        }
        for (out, value) in rgb.iter_mut().zip(image) {
            *out = (value * 255.0).round() as u8;
        }
    }
}

/// A unit-variance, nearly Gaussian draw for the colour noise: the sum of four 16-bit uniforms
/// of one 64-bit draw (Irwin–Hall), centred and scaled; its tails end at ±3.46 σ. A million
/// draws a frame: Box–Muller's logarithm and cosine were a fifth of a randomized sample's time.
fn pixel_noise(rng: &mut SplitMix) -> f64 {
    let bits = rng.next_u64();
    let sum: u64 = (0..4).map(|k| (bits >> (16 * k)) & 0xFFFF).sum();
    // Four uniforms on [0, 1): mean 2, variance 1/3.
    (sum as f64 / 65536.0 - 2.0) * 3f64.sqrt()
}

/// Separable Gaussian blur of an interleaved rgb image (edges clamped). Each pass adds the
/// weighted taps in order into a zeroed row, whole rows at a time (the compiler vectorises it).
fn blur(image: &mut [f32], w: usize, h: usize, sigma: f64) {
    let radius = (3.0 * sigma).ceil() as usize;
    let taps = 2 * radius + 1;
    let kernel: Vec<f32> =
        (0..taps).map(|k| (-((k as f64 - radius as f64).powi(2)) / (2.0 * sigma * sigma)).exp() as f32).collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let stride = w * 3;
    // Across: each row padded with copies of its edge pixels.
    let mut padded = vec![0.0f32; (w + 2 * radius) * 3];
    let mut across = vec![0.0f32; image.len()];
    for (row, out) in image.chunks(stride).zip(across.chunks_mut(stride)) {
        for x in 0..w + 2 * radius {
            let source = x.saturating_sub(radius).min(w - 1);
            padded[x * 3..x * 3 + 3].copy_from_slice(&row[source * 3..source * 3 + 3]);
        }
        for (k, weight) in kernel.iter().enumerate() {
            for (o, p) in out.iter_mut().zip(&padded[k * 3..k * 3 + stride]) {
                *o += weight * p;
            }
        }
    }
    // Down: each row the weighted rows around it.
    image.fill(0.0);
    for (y, out) in image.chunks_mut(stride).enumerate() {
        for (k, weight) in kernel.iter().enumerate() {
            let source = (y + k).saturating_sub(radius).min(h - 1);
            for (o, p) in out.iter_mut().zip(&across[source * stride..(source + 1) * stride]) {
                *o += weight * p;
            }
        }
    }
}
