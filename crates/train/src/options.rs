//! What a run is made of (`TrainOptions`), what it reports as it goes (`Event`) and
//! why it stops (`TrainError`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ugrasp_data::{Augment, LabelRule, SplitBy};
use ugrasp_model::{Config, Variant};

use crate::adam::{AdamConfig, LrSchedule};
use crate::loss::Lambdas;
use crate::stage::Stage;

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

pub(crate) fn candle(context: &str) -> impl FnOnce(candle_core::Error) -> TrainError + '_ {
    move |source| TrainError::Candle { context: context.into(), source }
}

pub(crate) fn file_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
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

/// What [`train`](crate::train) reports as it goes.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// A batch is done.
    Batch(Progress),
    /// An epoch is done, validated and saved.
    Epoch(&'a EpochLog),
}
