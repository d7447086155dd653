//! Feeding training: a sample through perception's own preprocessing (`prepare_with`) and the
//! paper's targets, augmentation by rotation and zoom, the seeded 80/20 split, and a loader that
//! shuffles each epoch and prefetches batches on worker threads.

use std::collections::BTreeMap;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ugrasp_model::{on_image, prepare_with, resize_bilinear, resize_nearest, CropResize, Frame, Prepared};
use ugrasp_robot::SplitMix;

use crate::labels::{finger_reach_m, grasp_maps, label_objects, label_objects_within_reach, Window};
use crate::rect::GraspRect;
use crate::sample::{Dataset, Sample, SampleError};

/// What the network is trained to output for one sample, at the input size.
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    /// Side (px).
    pub size: usize,
    /// Q: 1 inside a label window.
    pub q: Vec<f32>,
    /// cos 2φ over the windows.
    pub cos: Vec<f32>,
    /// sin 2φ over the windows.
    pub sin: Vec<f32>,
    /// Opening / `width_scale_px` over the windows.
    pub width: Vec<f32>,
    /// Weight of the angle terms per pixel (`GraspMaps::angle_weight`).
    pub angle_weight: Vec<f32>,
    /// Object (1) or table (0): the background module's target.
    pub mask: Vec<f32>,
    /// Depth, scaled like the input depth: the auxiliary head's target.
    pub depth: Vec<f32>,
    /// 1 where `depth` is known.
    pub depth_valid: Vec<f32>,
    /// The label windows in input pixels.
    pub windows: Vec<Window>,
}

/// A sample ready for the network: its input and its targets.
#[derive(Debug, Clone)]
pub struct TrainingSample {
    /// The sample's name.
    pub name: String,
    /// The network's input (perception's preprocessing).
    pub input: Prepared,
    /// The targets.
    pub targets: Targets,
}

/// How samples are augmented.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// Largest turn either way (rad); 0 turns nothing.
    pub max_angle: f64,
    /// Crop side as a fraction of the image's shorter side: drawn in [min, max] (1, 1: no zoom).
    pub zoom: [f64; 2],
}

impl Augment {
    /// No augmentation: perception's centred crop.
    pub const NONE: Augment = Augment { max_angle: 0.0, zoom: [1.0, 1.0] };
}

impl Default for Augment {
    fn default() -> Self {
        Self { max_angle: std::f64::consts::PI, zoom: [0.8, 1.0] }
    }
}

impl Augment {
    /// The crop for a `width`×`height` image drawn from `rng`.
    pub fn crop(&self, width: usize, height: usize, size: usize, rng: &mut SplitMix) -> CropResize {
        let base = CropResize::centered(width, height, size);
        let zoom = rng.range(self.zoom[0], self.zoom[1].max(self.zoom[0]));
        let angle = if self.max_angle > 0.0 { rng.range(-self.max_angle, self.max_angle) } else { 0.0 };
        if zoom == 1.0 && angle == 0.0 {
            return base;
        }
        let (cu, cv) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        CropResize::around(cu, cv, base.side * zoom, angle, size)
    }
}

/// Which grasps the Q windows are drawn from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LabelRule {
    /// The paper's rule on the object mask (one window per object), or where a sample has no
    /// mask, its ground-truth rectangles.
    #[default]
    Paper,
    /// The rectangles that held when tried (`Sample::rect_held`, Jacquard's truth): per object
    /// the held one nearest the paper's label (the label where it held), none on an object where
    /// nothing held, so that Q learns where grasps succeed.
    Held,
    /// The paper's rule on what the fingers can reach from the camera ([`within_reach`](crate::within_reach) of the
    /// noise-free depth, [`finger_reach_m`]): from above a bottle's neck and cap rather than its
    /// whole silhouette, whose centre the palm meets; the same as `paper` wherever an object's
    /// visible depth spans less than the fingers.
    Reach,
    /// Per object the paper's label where it held when tried (`Sample::rect_held`), else the
    /// label on what the fingers reach where that held, else the paper's: each window is a
    /// rectangle of the metric's truth, and one that held wherever either rule's did.
    PaperOrReach,
    /// As `PaperOrReach` with the reach label first: per object the reach label where it held,
    /// else the paper's (whether or not that held), so that objects that look alike (a bottle
    /// from above) are taught the same grasp wherever it holds.
    ReachOrPaper,
}

impl LabelRule {
    /// The rule's `--labels` name.
    pub fn flag(self) -> &'static str {
        match self {
            LabelRule::Paper => "paper",
            LabelRule::Held => "held",
            LabelRule::Reach => "reach",
            LabelRule::PaperOrReach => "paper-or-reach",
            LabelRule::ReachOrPaper => "reach-or-paper",
        }
    }
}

/// Whether `rect` is one of `held` (the same grasp: centre within 1.5 px, angle within 5°,
/// opening within 10 %): the dataset's verdict on a label drawn again here, from depth stored
/// in millimetres where the generator drew it from the float depth.
fn held_when_tried<'a>(mut held: impl Iterator<Item = &'a GraspRect>, rect: &GraspRect) -> bool {
    held.any(|h| {
        (h.x - rect.x).hypot(h.y - rect.y) <= 1.5
            && crate::rect::angle_difference(h.angle, rect.angle) <= 5f64.to_radians()
            && (h.width - rect.width).abs() <= 0.1 * rect.width.max(1.0)
    })
}

/// The label windows of a sample in its own pixels, by `rule`.
pub fn sample_windows(sample: &Sample, min_area_px: usize, rule: LabelRule) -> Result<Vec<Window>, String> {
    if matches!(rule, LabelRule::PaperOrReach | LabelRule::ReachOrPaper) {
        let (Some(mask), Some(depth), Some(held_rects)) = (&sample.mask, &sample.ideal_depth, sample.held_rects())
        else {
            return Err(format!(
                "--labels {} needs each sample's object mask, noise-free depth (ideal_depth) and grasp \
                 trials (rect_held): train with --labels paper, or make the data with `ugrasp synth`",
                rule.flag()
            ));
        };
        let (w, h) = (sample.width, sample.height);
        let reach = label_objects_within_reach(mask, depth, w, h, finger_reach_m(), min_area_px);
        let held = |r: &GraspRect| held_when_tried(held_rects.clone(), r);
        return Ok(label_objects(mask, w, h, min_area_px)
            .iter()
            .map(|paper| {
                let reach = reach.iter().find(|r| r.index == paper.index).filter(|r| held(&r.rect()));
                match (rule, reach) {
                    (LabelRule::PaperOrReach, Some(r)) if !held(&paper.rect()) => r.window(),
                    (LabelRule::ReachOrPaper, Some(r)) => r.window(),
                    _ => paper.window(),
                }
            })
            .collect());
    }
    if rule == LabelRule::Reach {
        let (Some(mask), Some(depth)) = (&sample.mask, &sample.ideal_depth) else {
            return Err("--labels reach needs each sample's object mask and noise-free depth (ideal_depth): \
                 train with --labels paper, or make the data with `ugrasp synth`"
                .into());
        };
        let labels =
            label_objects_within_reach(mask, depth, sample.width, sample.height, finger_reach_m(), min_area_px);
        return Ok(labels.iter().map(|l| l.window()).collect());
    }
    let labels = sample.mask.as_ref().map(|m| label_objects(m, sample.width, sample.height, min_area_px));
    if rule == LabelRule::Held {
        let held_rects = sample.held_rects().ok_or(
            "the dataset records no grasp trials of its rectangles (rect_held): train with --labels paper, \
             or make the data again with `ugrasp synth`",
        )?;
        let window =
            |r: &GraspRect, elongation: f64| Window { x: r.x, y: r.y, angle: r.angle, length: r.width, elongation };
        let (Some(mask), Some(labels)) = (&sample.mask, &labels) else {
            // No objects to assign them to: every held rectangle is a window.
            return Ok(held_rects.map(|r| window(r, 1.0)).collect());
        };
        // The object under a rectangle's centre (mask value; 0 off every object).
        let object_at = |r: &GraspRect| {
            let (u, v) = (r.x.round(), r.y.round());
            if u < 0.0 || v < 0.0 || u as usize >= sample.width || v as usize >= sample.height {
                return 0;
            }
            mask[v as usize * sample.width + u as usize]
        };
        // Per object the held rectangle nearest its paper label (the label itself where it
        // held), by centre and then angle: one window per object as the paper draws them, so Q
        // peaks on a grasp that held rather than in the middle of a union of them.
        return Ok(labels
            .iter()
            .filter_map(|l| {
                let key = |r: &GraspRect| {
                    ((r.x - l.centre[0]).hypot(r.y - l.centre[1]), crate::rect::angle_difference(r.angle, l.angle))
                };
                held_rects
                    .clone()
                    .filter(|r| object_at(r) == l.index)
                    .min_by(|a, b| key(a).partial_cmp(&key(b)).unwrap_or(std::cmp::Ordering::Equal))
                    .map(|r| window(r, l.elongation()))
            })
            .collect());
    }
    if let Some(labels) = labels {
        return Ok(labels.iter().map(|l| l.window()).collect());
    }
    if sample.rects.is_empty() {
        return Err("no object mask and no grasp rectangles to label from".into());
    }
    Ok(sample
        .rects
        .iter()
        .map(|r| Window { x: r.x, y: r.y, angle: r.angle, length: r.width, elongation: 1.0 })
        .collect())
}

/// A sample through `crop`: perception's preprocessing and the targets drawn in the input.
pub fn training_sample(
    sample: &Sample,
    crop: &CropResize,
    width_scale_px: f64,
    min_area_px: usize,
    rule: LabelRule,
) -> Result<TrainingSample, String> {
    let frame = Frame { width: sample.width, height: sample.height, rgb: &sample.color, depth: &sample.depth };
    let input = prepare_with(&frame, crop).map_err(|e| e.to_string())?;
    let windows: Vec<Window> = sample_windows(sample, min_area_px, rule)?.iter().map(|w| w.in_crop(crop)).collect();
    let (w, h, n) = (sample.width, sample.height, crop.size);
    let maps = grasp_maps(&windows, n, n, width_scale_px);
    let mask = match &sample.mask {
        Some(m) => resize_nearest(m, w, h, crop, 0).into_iter().map(|v| f32::from(u8::from(v > 0))).collect(),
        None => vec![0.0; n * n],
    };
    // The depth target: noise-free depth where the dataset has it, else the valid raw depth.
    let source = sample.ideal_depth.as_ref().unwrap_or(&sample.depth);
    let known: Vec<f32> = source.iter().map(|&d| f32::from(u8::from(!ugrasp_model::is_missing(d)))).collect();
    let on_image = on_image(w, h, crop);
    let depth_m = resize_bilinear(source, w, h, 1, crop);
    let depth_known = resize_bilinear(&known, w, h, 1, crop);
    let (lo, hi) = input.depth_range;
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut depth = vec![0.0f32; n * n];
    let mut depth_valid = vec![0.0f32; n * n];
    for i in 0..n * n {
        if depth_known[i] > 0.999 && on_image[i] {
            depth[i] = (depth_m[i] - lo) / span;
            depth_valid[i] = 1.0;
        }
    }
    Ok(TrainingSample {
        name: sample.name.clone(),
        input,
        targets: Targets {
            size: n,
            q: maps.q,
            cos: maps.cos,
            sin: maps.sin,
            width: maps.opening,
            angle_weight: maps.angle_weight,
            mask,
            depth,
            depth_valid,
            windows,
        },
    })
}

/// How the dataset is split into training and validation samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SplitBy {
    /// Samples at random.
    Image,
    /// Whole objects (or scenes) at random: no identity in both parts.
    Object,
}

/// A split of sample indices.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Split {
    /// Training samples.
    pub train: Vec<usize>,
    /// Validation samples.
    pub val: Vec<usize>,
    /// How it was split (object-wise falls back to image-wise where no identity is known).
    pub by: SplitBy,
}

/// Splits `dataset` into `train_fraction` for training and the rest for validation, the same
/// way for the same seed.
pub fn split(dataset: &dyn Dataset, train_fraction: f64, by: SplitBy, seed: u64) -> Split {
    let mut rng = SplitMix(seed ^ 0x0005_B117);
    let n = dataset.len();
    let groups: Vec<Option<String>> =
        if by == SplitBy::Object { (0..n).map(|i| dataset.group(i)).collect() } else { vec![None; n] };
    if by == SplitBy::Object && groups.iter().all(Option::is_some) {
        let mut by_group: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (i, g) in groups.into_iter().enumerate() {
            by_group.entry(g.unwrap_or_default()).or_default().push(i);
        }
        let mut keys: Vec<String> = by_group.keys().cloned().collect();
        shuffle(&mut keys, &mut rng);
        let cut = ((keys.len() as f64) * train_fraction).round() as usize;
        let pick = |ks: &[String]| {
            let mut v: Vec<usize> = ks.iter().flat_map(|k| by_group[k].iter().copied()).collect();
            v.sort_unstable();
            v
        };
        return Split { train: pick(&keys[..cut]), val: pick(&keys[cut..]), by: SplitBy::Object };
    }
    let mut order: Vec<usize> = (0..n).collect();
    shuffle(&mut order, &mut rng);
    let cut = ((n as f64) * train_fraction).round() as usize;
    let (mut train, mut val) = (order[..cut].to_vec(), order[cut..].to_vec());
    train.sort_unstable();
    val.sort_unstable();
    Split { train, val, by: SplitBy::Image }
}

/// Fisher–Yates with the project's generator.
pub fn shuffle<T>(items: &mut [T], rng: &mut SplitMix) {
    for i in (1..items.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        items.swap(i, j);
    }
}

/// How the loader makes batches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoaderConfig {
    /// Samples per batch.
    pub batch: usize,
    /// Network input side (px).
    pub size: usize,
    /// Opening that maps to width 1 (px of the input).
    pub width_scale_px: f64,
    /// Objects smaller than this are not labelled (px).
    pub min_area_px: usize,
    /// Which grasps the windows are drawn from.
    pub labels: LabelRule,
    /// Augmentation (training) or none (validation).
    pub augment: Augment,
    /// Shuffle the order each epoch.
    pub shuffle: bool,
    /// Seed of the order and of the augmentation.
    pub seed: u64,
    /// Worker threads preparing samples.
    pub workers: usize,
    /// Batches prepared ahead.
    pub prefetch: usize,
}

impl Default for LoaderConfig {
    fn default() -> Self {
        Self {
            batch: 4,
            size: 336,
            width_scale_px: 150.0,
            min_area_px: 30,
            labels: LabelRule::Paper,
            augment: Augment::default(),
            shuffle: true,
            seed: 0,
            workers: 1,
            prefetch: 2,
        }
    }
}

/// A batch: its samples, and the samples it had to skip with their file and reason.
#[derive(Debug)]
pub struct Batch {
    /// Ready samples.
    pub samples: Vec<TrainingSample>,
    /// Skipped samples.
    pub skipped: Vec<SampleError>,
}

/// The order of one epoch.
pub fn epoch_order(indices: &[usize], config: &LoaderConfig, epoch: u64) -> Vec<usize> {
    let mut order = indices.to_vec();
    if config.shuffle {
        shuffle(&mut order, &mut SplitMix(config.seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15)));
    }
    order
}

/// One sample of an epoch, augmented reproducibly (the same seed, epoch and index give the
/// same crop whatever thread makes it).
pub fn load_training_sample(
    dataset: &dyn Dataset,
    index: usize,
    config: &LoaderConfig,
    epoch: u64,
) -> Result<TrainingSample, SampleError> {
    let sample = dataset.load(index)?;
    let mut rng = SplitMix(config.seed ^ epoch.rotate_left(40) ^ (index as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
    let crop = config.augment.crop(sample.width, sample.height, config.size, &mut rng);
    training_sample(&sample, &crop, config.width_scale_px, config.min_area_px, config.labels)
        .map_err(|reason| SampleError::new(&sample.name, dataset.root(), reason))
}

/// Batches of one epoch, prepared ahead on worker threads; the receiver yields them in order.
pub fn batches(dataset: Arc<dyn Dataset>, indices: &[usize], config: LoaderConfig, epoch: u64) -> Receiver<Batch> {
    let order = epoch_order(indices, &config, epoch);
    let (tx, rx) = sync_channel(config.prefetch.max(1));
    std::thread::spawn(move || {
        let workers = config.workers.max(1);
        for chunk in order.chunks(config.batch.max(1)) {
            // The chunk's samples shared over the workers; results kept in the chunk's order.
            let results: Vec<Result<TrainingSample, SampleError>> = std::thread::scope(|s| {
                let handles: Vec<_> = (0..workers)
                    .map(|w| {
                        let dataset = &dataset;
                        s.spawn(move || {
                            chunk
                                .iter()
                                .enumerate()
                                .filter(|(k, _)| k % workers == w)
                                .map(|(k, &i)| (k, load_training_sample(dataset.as_ref(), i, &config, epoch)))
                                .collect::<Vec<_>>()
                        })
                    })
                    .collect();
                let mut all: Vec<_> = handles.into_iter().flat_map(|h| h.join().unwrap_or_default()).collect();
                all.sort_by_key(|(k, _)| *k);
                all.into_iter().map(|(_, r)| r).collect()
            });
            let mut batch = Batch { samples: Vec::new(), skipped: Vec::new() };
            for r in results {
                match r {
                    Ok(s) => batch.samples.push(s),
                    Err(e) => batch.skipped.push(e),
                }
            }
            if tx.send(batch).is_err() {
                return;
            }
        }
    });
    rx
}
