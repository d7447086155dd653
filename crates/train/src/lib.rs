//! Training UG-Net V3 as the paper does: `Stage::Background` pretrains the background module on
//! object masks; `Stage::Main` loads it, freezes it but for its last decoder layer, and trains
//! the rest on L = L_depth + L_grasp. Adam without decay, batch 4, 20 epochs and the 80/20 split
//! by default; a checkpoint each epoch (weights and Adam's moments) that `resume` continues
//! from exactly; validation each epoch by the rectangle metric; a CSV log.
//!
//! Gradients come from candle's autodiff through the network's candle layers (the reference
//! path; `ugrasp_model::max_pool2` and `upsample2` stand in for candle's two operations whose
//! backward is wrong in 0.11).

pub mod adam;
pub mod loss;
pub mod plot;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use ugrasp_data::training::{batches, split, training_sample};
use ugrasp_data::{
    label_objects, Augment, Dataset, GraspRect, LabelRule, LoaderConfig, RectMetric, Sample, SampleError, SplitBy,
    TrainingSample,
};
use ugrasp_model::{
    grasps, Config, CropResize, Gradients, Grasp, Maps, Nhwc, Outputs, PostParams, Tape, UgNet, Value, Variant,
};

pub use adam::{Adam, AdamConfig, LrSchedule};
pub use loss::{
    background_loss, depth_loss, main_loss, stage_loss, AngleWeighting, BatchTensors, Lambdas, Loss, WidthRegion,
};

/// Which of the paper's two steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// Pretrain the background module on object masks.
    Background,
    /// Train the main network, the background module frozen but for its last decoder layer.
    Main,
}

/// Everything a run is made of; saved in its checkpoint so that a resume continues the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// The network (its `width_head` is set from `lambdas.width_region` when the run starts).
    pub model: Config,
    /// The step.
    pub stage: Stage,
    /// Epochs.
    pub epochs: usize,
    /// Samples per batch.
    pub batch: usize,
    /// Adam's settings.
    pub adam: AdamConfig,
    /// How the learning rate moves from `adam.lr` over the run's steps.
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Loss weights.
    pub lambdas: Lambdas,
    /// Seed of the initial weights, the split, the order and the augmentation.
    pub seed: u64,
    /// Share of the samples for training.
    pub train_fraction: f64,
    /// How the split is drawn.
    pub split_by: SplitBy,
    /// Augmentation of the training samples.
    pub augment: Augment,
    /// Which grasps the Q windows are drawn from (the paper's rule by default).
    #[serde(default)]
    pub labels: LabelRule,
    /// Loader threads.
    pub workers: usize,
    /// The pretrained background module (`Stage::Main` of a variant with one).
    pub background: Option<PathBuf>,
    /// Start from these weights (every tensor of the network, e.g. a shipped model), with a
    /// fresh optimizer: to continue a run whose checkpoint is not at hand, or to fine-tune.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Datasets whose every sample also trains and none validates: more data beside the
    /// split, the validation samples unchanged.
    #[serde(default)]
    pub train_also: Vec<PathBuf>,
    /// Validate on at most this many samples (all if `None`).
    pub max_val: Option<usize>,
}

impl TrainOptions {
    /// The paper's schedule for `variant` at `stage`.
    pub fn paper(variant: Variant, stage: Stage) -> Self {
        Self {
            model: Config::paper(variant),
            stage,
            epochs: 20,
            batch: 4,
            adam: AdamConfig::default(),
            lr_schedule: LrSchedule::Constant,
            lambdas: Lambdas::default(),
            seed: 1,
            train_fraction: 0.8,
            split_by: SplitBy::Image,
            augment: Augment::default(),
            labels: LabelRule::Paper,
            workers: 1,
            background: None,
            init: None,
            train_also: Vec::new(),
            max_val: None,
        }
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean training loss.
    pub train_loss: f64,
    /// Mean of each term over the epoch.
    pub terms: Vec<(String, f64)>,
    /// Mean validation loss.
    pub val_loss: f64,
    /// Top-1 rectangle-metric accuracy on the validation samples (main stage).
    pub val_accuracy: Option<f64>,
    /// Training samples per second.
    pub samples_per_s: f64,
    /// Wall time of the epoch (s).
    pub seconds: f64,
    /// Learning rate of the epoch's last step.
    #[serde(default)]
    pub lr: f64,
    /// Samples skipped (bad files), with their reasons.
    pub skipped: Vec<String>,
}

/// Why training cannot go on.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// candle failed.
    #[error("{context}: {source}")]
    Candle {
        /// What was being done.
        context: String,
        /// candle's error.
        source: candle_core::Error,
    },
    /// A file could not be read or written, or holds something else.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The options cannot work.
    #[error("{0}")]
    Options(String),
}

fn candle(context: &str) -> impl FnOnce(candle_core::Error) -> TrainError + '_ {
    move |source| TrainError::Candle { context: context.into(), source }
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::File { path: path.into(), reason: e.to_string() }
}

/// A progress report after each batch.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Batches done in this epoch.
    pub batch: usize,
    /// Batches in an epoch.
    pub batches: usize,
    /// The batch's loss.
    pub loss: f32,
    /// Samples per second over the epoch so far.
    pub samples_per_s: f64,
}

/// What [`train`] reports as it goes.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// A batch is done.
    Batch(Progress),
    /// An epoch is done, validated and saved.
    Epoch(&'a EpochLog),
}

/// The checkpoint's bookkeeping, beside its tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointInfo {
    options: TrainOptions,
    epochs_done: usize,
    adam_steps: u64,
    log: Vec<EpochLog>,
}

/// The files of a run in its folder.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// The folder.
    pub dir: PathBuf,
}

impl RunFiles {
    /// The trained weights (`model.json` beside them).
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }
    /// The weights at the end of epoch `n` (from 1; `epoch-N.json` beside them), kept for
    /// averaging the last epochs (`ugrasp model average`).
    pub fn epoch(&self, n: usize) -> PathBuf {
        self.dir.join(format!("epoch-{n}.safetensors"))
    }
    /// The weights of the epoch with the best validation so far (`best.json` beside them).
    pub fn best(&self) -> PathBuf {
        self.dir.join("best.safetensors")
    }
    /// The checkpoint's tensors: weights `w.NAME`, Adam's `m.NAME`, `v.NAME`.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.safetensors")
    }
    /// The checkpoint's bookkeeping.
    pub fn checkpoint_info(&self) -> PathBuf {
        self.dir.join("checkpoint.json")
    }
    /// One line per epoch.
    pub fn log_csv(&self) -> PathBuf {
        self.dir.join("log.csv")
    }
    /// The curves.
    pub fn plot(&self) -> PathBuf {
        self.dir.join("losses.png")
    }
}

/// Whether a variable trains at this stage: the background step trains only the background
/// module; the main step everything else plus the module's last decoder layer.
pub fn trains(name: &str, stage: Stage) -> bool {
    let in_background = name.starts_with("background.");
    match stage {
        Stage::Background => in_background,
        Stage::Main => !in_background || name.starts_with("background.dec.2."),
    }
}

/// The network over fresh variables holding `tensors` (for training; `VarMap` holds the variables).
pub fn trainable(config: &Config, tensors: &HashMap<String, Tensor>) -> Result<(VarMap, UgNet), TrainError> {
    let varmap = VarMap::new();
    {
        let mut data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
        for (name, t) in tensors {
            data.insert(name.clone(), Var::from_tensor(t).map_err(candle(name))?);
        }
    }
    let device = tensors.values().next().map_or(Device::Cpu, |t| t.device().clone());
    let net = network(&varmap, config, &device)?;
    Ok((varmap, net))
}

/// Adam over the variables that train at the options' stage, in name order.
pub fn optimizer(varmap: &VarMap, options: &TrainOptions) -> Result<Adam, TrainError> {
    let mut vars: Vec<(String, Var)> = {
        let data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
        data.iter().filter(|(k, _)| trains(k, options.stage)).map(|(k, v)| (k.clone(), v.clone())).collect()
    };
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    Adam::new(vars, options.adam).map_err(candle("optimizer"))
}

/// One training step on a batch: forward, loss, backward and Adam (on the CPU by the fast
/// path's own backward pass, elsewhere by candle's autodiff); `net` is rebuilt over the
/// updated variables. Returns the batch's loss.
pub fn step(
    net: &mut UgNet,
    varmap: &VarMap,
    adam: &mut Adam,
    samples: &[TrainingSample],
    options: &TrainOptions,
    device: &Device,
) -> Result<Loss, TrainError> {
    let t = BatchTensors::new(samples, device).map_err(candle("batch"))?;
    let loss = if device.is_cpu() {
        let (loss, grads) = fast_gradients(net, samples, &t, options).map_err(candle("backward"))?;
        adam.step(&grads).map_err(candle("optimizer"))?;
        loss
    } else {
        let out = net.forward(&t.rgb, &t.depth, &t.confidence).map_err(candle("forward"))?;
        let loss = stage_loss(options.stage, &out, &t, &options.lambdas).map_err(candle("loss"))?;
        adam.backward_step(&loss.total).map_err(candle("backward"))?;
        loss
    };
    // The fast path packs its own copy of the weights: repacked from the updated variables.
    *net = network(varmap, &options.model, device)?;
    Ok(loss)
}

/// `options` with the model's width head the one its width term trains, so that the saved
/// model tells perception how to read it (a checkpoint from before the field reads the same).
fn with_width_head(options: &TrainOptions) -> TrainOptions {
    let model = Config { width_head: options.lambdas.width_region.head(), ..options.model.clone() };
    TrainOptions { model, ..options.clone() }
}

/// The network over the variables of `varmap` (as they are now).
fn network(varmap: &VarMap, config: &Config, device: &Device) -> Result<UgNet, TrainError> {
    UgNet::new(config, VarBuilder::from_varmap(varmap, DType::F32, device)).map_err(candle("building the network"))
}

/// The loss of a batch and its gradients by the fast path: each sample's forward pass recorded
/// on a tape, candle's autodiff of the loss with respect to the stacked outputs, then each
/// tape's backward pass from its share of that gradient, summed over the batch.
pub fn fast_gradients(
    net: &UgNet,
    samples: &[TrainingSample],
    t: &BatchTensors,
    options: &TrainOptions,
) -> candle_core::Result<(Loss, BTreeMap<String, Tensor>)> {
    if samples.is_empty() {
        return Err(candle_core::Error::Msg("a batch of no samples".into()));
    }
    let stage = options.stage;
    let layer_trains = |layer: &str| trains(&format!("{layer}."), stage);
    let mut runs = Vec::with_capacity(samples.len());
    for s in samples {
        let mut tape = Tape::new(layer_trains);
        let [rgb, depth, conf] = s.input.nhwc().map(|m| tape.input(m));
        let outputs: Vec<(&str, Value)> = if stage == Stage::Background {
            // The pretraining step needs the module alone.
            let mask = net.run_background(&mut tape, &rgb, &depth)?;
            vec![("mask", mask.ok_or_else(|| candle_core::Error::Msg("this variant has no background module".into()))?)]
        } else {
            net.run(&mut tape, &rgb, &depth, &conf)?.named().into_iter().map(|(k, v)| (k, *v)).collect()
        };
        runs.push((tape, outputs));
    }
    // Each output stacked over the batch as a variable of its own: candle differentiates the
    // loss with respect to the outputs only.
    let device = Device::Cpu;
    let names: Vec<&str> = runs[0].1.iter().map(|(k, _)| *k).collect();
    let mut vars = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let mut data = Vec::new();
        let mut size = 0;
        for (tape, outputs) in &runs {
            let map = tape.get(outputs[i].1);
            size = map.h;
            data.extend_from_slice(&map.data);
        }
        vars.push((*name, Var::from_vec(data, (runs.len(), 1, size, size), &device)?));
    }
    let output = |name: &str| vars.iter().find(|(k, _)| *k == name).map(|(_, v)| v.as_tensor().clone());
    let need = |name: &str| output(name).ok_or_else(|| candle_core::Error::Msg(format!("no `{name}` output")));
    let loss = match stage {
        Stage::Background => background_loss(&need("mask")?, t)?,
        Stage::Main => {
            let out = Outputs {
                q: need("q")?,
                cos: need("cos")?,
                sin: need("sin")?,
                width: need("width")?,
                depth: need("depth")?,
                mask: output("mask"),
            };
            main_loss(&out, t, &options.lambdas)?
        }
    };
    let store = loss.total.backward()?;
    let mut grads = Gradients::new();
    for (k, (tape, outputs)) in runs.into_iter().enumerate() {
        let mut seeds = Vec::new();
        for ((_, value), (_, var)) in outputs.iter().zip(&vars) {
            if let Some(g) = store.get(var.as_tensor()) {
                let n = g.dim(2)?;
                let data = g.get(k)?.flatten_all()?.to_vec1::<f32>()?;
                seeds.push((*value, Nhwc { h: n, w: n, c: 1, data }));
            }
        }
        tape.backward(seeds, &mut grads)?;
    }
    Ok((loss, grads.into_tensors(1.0, &device)?))
}

fn snapshot(varmap: &VarMap) -> Result<HashMap<String, Tensor>, TrainError> {
    let data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
    data.iter().map(|(k, v)| Ok((k.clone(), v.as_tensor().copy().map_err(candle(k))?))).collect()
}

/// Trains on `dataset` into `dir` (created): `model.safetensors`, `checkpoint.*`, `log.csv`.
/// With `resume`, continues the checkpoint in `dir` (the options must match it).
pub fn train(
    dataset: Arc<dyn Dataset>,
    options: &TrainOptions,
    dir: &Path,
    resume: bool,
    device: &Device,
    progress: &mut dyn FnMut(Event<'_>),
) -> Result<Vec<EpochLog>, TrainError> {
    let options = &with_width_head(options);
    let files = RunFiles { dir: dir.into() };
    std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
    if options.batch == 0 || options.epochs == 0 {
        return Err(TrainError::Options("batch and epochs must be at least 1".into()));
    }
    let config = &options.model;
    if options.stage == Stage::Background && !matches!(config.variant, Variant::Background | Variant::Full) {
        return Err(TrainError::Options(format!("the {} variant has no background module", config.variant.name())));
    }
    let extra = options
        .train_also
        .iter()
        .map(|path| {
            ugrasp_data::open(path).map(Arc::from).map_err(|e| TrainError::Options(format!("--train-also: {e}")))
        })
        .collect::<Result<Vec<Arc<dyn Dataset>>, _>>()?;
    // Held and reach labels need what only some datasets record: a dataset without it fails
    // here, once, rather than as every sample skipped. Judged on the first sample that reads (a
    // bad one is the loader's to skip, not a reason to stop).
    if options.labels != LabelRule::Paper {
        for set in std::iter::once(&dataset).chain(&extra) {
            let Some(first) = (0..set.len()).find_map(|i| set.load(i).ok()) else { continue };
            let rule = options.labels;
            let lacks = match rule {
                LabelRule::Held => first.rect_held.is_none().then_some("no grasp trials of its rectangles (rect_held)"),
                LabelRule::PaperOrReach | LabelRule::ReachOrPaper => {
                    (first.mask.is_none() || first.ideal_depth.is_none() || first.rect_held.is_none())
                        .then_some("no object masks, no noise-free depth (ideal_depth) or no grasp trials (rect_held)")
                }
                _ => (first.mask.is_none() || first.ideal_depth.is_none())
                    .then_some("no object masks or no noise-free depth (ideal_depth)"),
            };
            if let Some(what) = lacks {
                return Err(TrainError::Options(format!(
                    "--labels {}: {} ({}) has {what}; train with --labels paper, or make the data with `ugrasp synth`",
                    rule.flag(),
                    set.root().display(),
                    set.format()
                )));
            }
        }
    }
    // Initial weights: the checkpoint's, or seeded random ones with the pretrained module.
    let (tensors, mut info, adam_state) = if resume {
        let text =
            std::fs::read_to_string(files.checkpoint_info()).map_err(|e| file_err(&files.checkpoint_info(), e))?;
        let info: CheckpointInfo = serde_json::from_str(&text).map_err(|e| file_err(&files.checkpoint_info(), e))?;
        // The schedule may be lengthened; everything else must be the run's own.
        let same = TrainOptions { epochs: 0, ..with_width_head(&info.options) }
            == TrainOptions { epochs: 0, ..options.clone() };
        if !same {
            return Err(TrainError::Options(format!(
                "{}: the checkpoint was made with other options; resume with the same ones (only --epochs may change)",
                files.checkpoint_info().display()
            )));
        }
        let all =
            candle_core::safetensors::load(files.checkpoint(), device).map_err(|e| file_err(&files.checkpoint(), e))?;
        let weights = all.iter().filter_map(|(k, t)| Some((k.strip_prefix("w.")?.to_owned(), t.clone()))).collect();
        let adam_state: HashMap<String, Tensor> =
            all.into_iter().filter(|(k, _)| k.starts_with("m.") || k.starts_with("v.")).collect();
        (weights, CheckpointInfo { options: options.clone(), ..info }, Some(adam_state))
    } else {
        let mut w = ugrasp_model::random_weights(config, options.seed, device)
            .map_err(|e| TrainError::Options(e.to_string()))?;
        if let Some(path) = &options.init {
            let net = ugrasp_model::load(path, device).map_err(|e| file_err(path, e))?;
            // The network is fully convolutional: its weights fit any input size, so a run may
            // start from a model trained at another one.
            // Nor need its width head be the one this run trains.
            let comparable = Config { input_size: config.input_size, width_head: config.width_head, ..net.config };
            if comparable != *config {
                return Err(file_err(path, format!("is a {:?}, not the {:?} being trained", net.config, config)));
            }
            // `load` checked every name and shape against the network.
            for (k, t) in candle_core::safetensors::load(path, device).map_err(|e| file_err(path, e))? {
                w.insert(k, t.to_dtype(DType::F32).map_err(candle("initial weights"))?);
            }
        }
        if let Some(path) = &options.background {
            let pre = candle_core::safetensors::load(path, device).map_err(|e| file_err(path, e))?;
            let mut found = 0;
            for (k, t) in pre {
                if k.starts_with("background.") && w.contains_key(&k) {
                    w.insert(k, t.to_dtype(DType::F32).map_err(candle("background weights"))?);
                    found += 1;
                }
            }
            if found == 0 {
                return Err(file_err(path, "holds no background-module weights"));
            }
        }
        (w, CheckpointInfo { options: options.clone(), epochs_done: 0, adam_steps: 0, log: Vec::new() }, None)
    };
    let (varmap, mut net) = trainable(config, &tensors)?;
    drop(tensors);
    let mut adam = optimizer(&varmap, options)?;
    if let Some(state) = adam_state {
        adam.restore(&state, info.adam_steps).map_err(|e| file_err(&files.checkpoint(), e))?;
    }

    let parts = split(dataset.as_ref(), options.train_fraction, options.split_by, options.seed);
    let mut val = parts.val.clone();
    if let Some(m) = options.max_val {
        val.truncate(m);
    }
    // The split's samples keep their indices; the other datasets' follow them, all training.
    let mut train_indices = parts.train.clone();
    let dataset: Arc<dyn Dataset> = if extra.is_empty() {
        dataset
    } else {
        let first = dataset.len();
        let joined = ugrasp_data::Joined::new(std::iter::once(dataset).chain(extra).collect());
        train_indices.extend(first..joined.len());
        Arc::new(joined)
    };
    if train_indices.is_empty() {
        return Err(TrainError::Options(format!("no training sample in {} samples", dataset.len())));
    }
    let loader = LoaderConfig {
        batch: options.batch,
        size: config.input_size,
        width_scale_px: config.width_scale_px,
        augment: options.augment,
        labels: options.labels,
        seed: options.seed,
        workers: options.workers,
        ..LoaderConfig::default()
    };
    let batches_per_epoch = train_indices.len().div_ceil(options.batch);
    // The schedule counts the optimizer's steps, which a checkpoint keeps: a resumed run takes
    // the rates it would have taken (a grown --epochs stretches the rest of the curve).
    let run_steps = (options.epochs * batches_per_epoch) as u64;
    let first_epoch = info.epochs_done + 1;
    for epoch in first_epoch..=options.epochs {
        let started = Instant::now();
        let (mut sum, mut count, mut seen) = (0.0f64, 0usize, 0usize);
        let mut term_sums: Vec<(String, f64)> = Vec::new();
        let mut skipped = Vec::new();
        for (k, batch) in batches(dataset.clone(), &train_indices, loader, epoch as u64).into_iter().enumerate() {
            skipped.extend(batch.skipped.iter().map(|e| e.to_string()));
            if batch.samples.is_empty() {
                continue;
            }
            adam.config.lr = options.lr_schedule.at(options.adam.lr, adam.steps, run_steps);
            let loss = step(&mut net, &varmap, &mut adam, &batch.samples, options, device)?;
            let value = loss.total.to_scalar::<f32>().map_err(candle("loss"))?;
            sum += f64::from(value) * batch.samples.len() as f64;
            count += batch.samples.len();
            seen += batch.samples.len();
            if term_sums.is_empty() {
                term_sums = loss.terms.iter().map(|(n, _)| ((*n).to_owned(), 0.0)).collect();
            }
            for ((_, s), (_, v)) in term_sums.iter_mut().zip(&loss.terms) {
                *s += f64::from(*v) * batch.samples.len() as f64;
            }
            progress(Event::Batch(Progress {
                epoch,
                batch: k + 1,
                batches: batches_per_epoch,
                loss: value,
                samples_per_s: seen as f64 / started.elapsed().as_secs_f64().max(1e-9),
            }));
        }
        let train_seconds = started.elapsed().as_secs_f64();
        let weights = snapshot(&varmap)?;
        let validation = evaluate(
            &net,
            dataset.as_ref(),
            &val,
            options.stage,
            &options.lambdas,
            options.labels,
            &PostParams::default(),
            device,
            &mut |_| {},
            &mut |_| {},
        )?;
        skipped.extend(validation.skipped.iter().cloned());
        let (val_loss, val_accuracy) = (validation.loss, validation.accuracy());
        let log = EpochLog {
            epoch,
            train_loss: sum / count.max(1) as f64,
            terms: term_sums.into_iter().map(|(n, s)| (n, s / count.max(1) as f64)).collect(),
            val_loss,
            val_accuracy,
            samples_per_s: count as f64 / train_seconds.max(1e-9),
            seconds: started.elapsed().as_secs_f64(),
            lr: adam.config.lr,
            skipped,
        };
        progress(Event::Epoch(&log));
        info.log.push(log);
        info.epochs_done = epoch;
        info.adam_steps = adam.steps;
        save_checkpoint(&files, &weights, &adam, &info)?;
        ugrasp_model::save(&files.model(), config, &weights).map_err(|e| file_err(&files.model(), e))?;
        let each = files.epoch(epoch);
        ugrasp_model::save(&each, config, &weights).map_err(|e| file_err(&each, e))?;
        // The best epoch so far by validation (accuracy, else loss) is kept beside the last.
        let log = info.log.last().expect("just pushed");
        let score = log.val_accuracy.unwrap_or(-log.val_loss);
        let best_so_far = info.log[..info.log.len() - 1].iter().all(|l| l.val_accuracy.unwrap_or(-l.val_loss) < score);
        if best_so_far {
            ugrasp_model::save(&files.best(), config, &weights).map_err(|e| file_err(&files.best(), e))?;
        }
        write_report(&files, options, &info.log)?;
    }
    if first_epoch > options.epochs {
        // A finished run resumed: nothing to train, its log and curves written again.
        write_report(&files, options, &info.log)?;
    }
    Ok(info.log)
}

fn save_checkpoint(
    files: &RunFiles,
    weights: &HashMap<String, Tensor>,
    adam: &Adam,
    info: &CheckpointInfo,
) -> Result<(), TrainError> {
    let mut all: HashMap<String, Tensor> = weights.iter().map(|(k, t)| (format!("w.{k}"), t.clone())).collect();
    all.extend(adam.state());
    // Written beside and renamed, so that a run killed while saving keeps its last checkpoint.
    let tmp = files.dir.join("checkpoint.safetensors.partial");
    candle_core::safetensors::save(&all, &tmp).map_err(|e| file_err(&tmp, e))?;
    std::fs::rename(&tmp, files.checkpoint()).map_err(|e| file_err(&files.checkpoint(), e))?;
    let text = serde_json::to_string_pretty(info).map_err(|e| file_err(&files.checkpoint_info(), e))?;
    std::fs::write(files.checkpoint_info(), text).map_err(|e| file_err(&files.checkpoint_info(), e))
}

/// The run's CSV log and its curves.
fn write_report(files: &RunFiles, options: &TrainOptions, log: &[EpochLog]) -> Result<(), TrainError> {
    write_csv(&files.log_csv(), log)?;
    let title = format!("{} ({:?} stage)", options.model.variant.name(), options.stage).to_lowercase();
    plot::write(log, &title, &files.plot()).map_err(|e| file_err(&files.plot(), e))
}

fn write_csv(path: &Path, log: &[EpochLog]) -> Result<(), TrainError> {
    let mut text = String::from("epoch,train_loss");
    for (n, _) in log.first().map_or(&[][..], |l| &l.terms[..]) {
        text.push(',');
        text.push_str(n);
    }
    text.push_str(",val_loss,val_accuracy,samples_per_s,seconds,lr,skipped\n");
    for l in log {
        text.push_str(&format!("{},{:.6}", l.epoch, l.train_loss));
        for (_, v) in &l.terms {
            text.push_str(&format!(",{v:.6}"));
        }
        let acc = l.val_accuracy.map_or(String::new(), |a| format!("{a:.4}"));
        text.push_str(&format!(
            ",{:.6},{acc},{:.2},{:.1},{:.3e},{}\n",
            l.val_loss,
            l.samples_per_s,
            l.seconds,
            l.lr,
            l.skipped.len()
        ));
    }
    std::fs::write(path, text).map_err(|e| file_err(path, e))
}

/// The network's maps as 1×1×n×n tensors, for the loss.
fn outputs_of(maps: &Maps, device: &Device) -> candle_core::Result<Outputs> {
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
