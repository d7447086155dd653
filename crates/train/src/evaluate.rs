//! A network scored on samples as perception sees them: the stage's loss and the paper's
//! top-1 rectangle accuracy.

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use ugrasp_data::training::training_sample;
use ugrasp_data::{label_objects, Dataset, GraspRect, LabelRule, LoaderConfig, RectMetric, Sample, SampleError};
use ugrasp_model::{grasps, CropResize, Grasp, Maps, Outputs, PostParams, UgNet};

use crate::loss::{stage_loss, BatchTensors, Lambdas};
use crate::options::{candle, TrainError};
use crate::stage::Stage;

/// The network's maps as 1×1×n×n tensors, for the loss.
pub(crate) fn outputs_of(maps: &Maps, device: &Device) -> candle_core::Result<Outputs> {
    let t = |v: &[f32]| Tensor::from_slice(v, (1, 1, maps.size, maps.size), device);
    Ok(Outputs {
        q: t(&maps.q)?,
        cos: t(&maps.cos)?,
        sin: t(&maps.sin)?,
        width: t(&maps.width)?,
        depth: t(&maps.depth)?,
        mask: maps.mask.as_deref().map(t).transpose()?,
    })
}

/// A network scored on samples as perception sees them (the centred crop, no augmentation).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Samples the loss was taken over.
    pub samples: usize,
    /// Mean loss of the stage.
    pub loss: f64,
    /// Samples with ground-truth rectangles (main stage).
    pub scored: usize,
    /// Of those, the samples whose top grasp matches one by the rectangle metric.
    pub hits: usize,
    /// Samples left out, with file and reason.
    pub skipped: Vec<String>,
}

impl Evaluation {
    /// Top-1 rectangle accuracy (image-wise), if any sample was scored.
    pub fn accuracy(&self) -> Option<f64> {
        (self.scored > 0).then(|| self.hits as f64 / self.scored as f64)
    }
}

/// One sample as `evaluate` scored it, for pictures and per-sample tables.
pub struct Scored<'a> {
    /// The sample as loaded.
    pub sample: &'a Sample,
    /// The crop the network saw.
    pub crop: &'a CropResize,
    /// The network's output maps.
    pub maps: &'a Maps,
    /// The ground-truth rectangles it was scored against.
    pub truth: &'a [GraspRect],
    /// The top grasp, if there was one.
    pub top: Option<TopGrasp>,
}

/// The grasp a sample was scored by.
#[derive(Debug, Clone, Copy)]
pub struct TopGrasp {
    /// As post-processing gave it.
    pub grasp: Grasp,
    /// Its rectangle in the original image.
    pub rect: GraspRect,
    /// Whether the rectangle metric counts it.
    pub hit: bool,
}

/// The stage's loss and, in the main stage, the top-1 rectangle accuracy (IoU > 0.25, angle
/// within 30°) of `net` as perception runs it — its fast path on the CPU, the post-processing
/// `post` (its width scale, top-k and threshold set for the network and the metric: the best
/// peak, whatever its quality) — on the samples `indices` of `dataset`; the loss's targets drawn
/// by `labels`, the metric's truth the dataset's rectangles whatever the rule. Bad samples are skipped with their
/// file and reason. `progress` hears the number of samples done before each; `on_scored` each
/// scored sample.
#[allow(clippy::too_many_arguments)] // each is one of the scoring's independent inputs
pub fn evaluate(
    net: &UgNet,
    dataset: &dyn Dataset,
    indices: &[usize],
    stage: Stage,
    lambdas: &Lambdas,
    labels: LabelRule,
    post: &PostParams,
    device: &Device,
    progress: &mut dyn FnMut(usize),
    on_scored: &mut dyn FnMut(Scored<'_>),
) -> Result<Evaluation, TrainError> {
    let config = &net.config;
    let min_area_px = LoaderConfig::default().min_area_px;
    // The metric scores the top-1 grasp whatever its quality (as GG-CNN's and the paper's
    // evaluations do): perception's threshold decides whether to act, not what the best is.
    let post = PostParams { top_k: 1, threshold: f32::NEG_INFINITY, ..post.for_network(config) };
    let metric = RectMetric::default();
    let mut e = Evaluation::default();
    let mut loss_sum = 0.0f64;
    for (done, &i) in indices.iter().enumerate() {
        progress(done);
        let sample = match dataset.load(i) {
            Ok(s) => s,
            Err(err) => {
                e.skipped.push(err.to_string());
                continue;
            }
        };
        let crop = CropResize::centered(sample.width, sample.height, config.input_size);
        let t = match training_sample(&sample, &crop, config.width_scale_px, min_area_px, labels) {
            Ok(t) => t,
            Err(reason) => {
                e.skipped.push(SampleError::new(&sample.name, dataset.root(), reason).to_string());
                continue;
            }
        };
        let bt = BatchTensors::new(std::slice::from_ref(&t), device).map_err(candle("evaluation batch"))?;
        // One run of the network for both figures.
        let maps = ugrasp_model::run(net, &t.input, device, post.views).map_err(candle("evaluation run"))?;
        let out = outputs_of(&maps, device).map_err(candle("evaluation outputs"))?;
        let loss = stage_loss(stage, &out, &bt, lambdas).map_err(candle("evaluation loss"))?;
        loss_sum += f64::from(loss.total.to_scalar::<f32>().map_err(candle("evaluation loss"))?);
        e.samples += 1;
        if stage == Stage::Background {
            continue;
        }
        let truth: Vec<GraspRect> = if sample.rects.is_empty() {
            sample
                .mask
                .as_ref()
                .map(|m| label_objects(m, sample.width, sample.height, min_area_px).iter().map(|l| l.rect()).collect())
                .unwrap_or_default()
        } else {
            sample.rects.clone()
        };
        if truth.is_empty() {
            continue;
        }
        let fx = sample.camera.map_or(1.0, |c| c.fx as f32);
        let top = grasps(&maps, &t.input, &sample.depth, sample.width, fx, &post);
        e.scored += 1;
        let top = top.first().map(|&grasp| {
            let g = grasp;
            let rect = GraspRect::from_grasp(f64::from(g.u), f64::from(g.v), f64::from(g.angle), f64::from(g.width_px));
            TopGrasp { grasp, rect, hit: metric.matches(&rect, &truth) }
        });
        e.hits += usize::from(top.as_ref().is_some_and(|t| t.hit));
        on_scored(Scored { sample: &sample, crop: &crop, maps: &maps, truth: &truth, top });
    }
    e.loss = loss_sum / e.samples.max(1) as f64;
    Ok(e)
}
