//! `ugrasp train`: the paper's two training steps on any dataset the loaders read.

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, ValueEnum};
use ugrasp_data::{Augment, Dataset, LabelRule, SplitBy};
use ugrasp_model::Config;
use ugrasp_train::{train, AdamConfig, AngleWeighting, Event, Lambdas, LrSchedule, Stage, TrainOptions, WidthRegion};

use super::data::StageBars;

/// Which training step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StageArg {
    /// Pretrain the background module on object masks.
    Background,
    /// Train the main network (the background module loaded and frozen but for its last decoder layer).
    Main,
}

/// How the angle terms weight each pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AngleWeightArg {
    /// Every pixel alike (the paper).
    Uniform,
    /// Inside a label window by its object's elongation: a disc's arbitrary label angle is not taught.
    Elongation,
}

/// Where the width term is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum WidthLossArg {
    /// Every pixel, width 0 outside the windows (the paper).
    Everywhere,
    /// Only inside the label windows: the width head learns the opening, not Q × the opening.
    Windows,
}

/// How the learning rate moves over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LrScheduleArg {
    /// --lr throughout (the paper).
    Constant,
    /// Half a cosine from --lr at the first step to --lr-min at the last of --epochs.
    Cosine,
}

/// Which grasps the Q windows are drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LabelsArg {
    /// The paper's rule on each object's mask.
    Paper,
    /// The dataset's rectangles that held when tried (`ugrasp synth`'s grasp trials, Jacquard's grasps).
    Held,
    /// The paper's rule on what the fingers reach below each object's nearest point (a bottle's
    /// neck from above); needs the noise-free depth `ugrasp synth` writes.
    Reach,
    /// Per object the paper's label where the dataset's grasp trial held it, else the label on
    /// what the fingers reach where that held, else the paper's (`ugrasp synth`'s data).
    PaperOrReach,
    /// Per object the label on what the fingers reach where the dataset's grasp trial held it,
    /// else the paper's (`ugrasp synth`'s data).
    ReachOrPaper,
}

/// How the split is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SplitArg {
    /// Samples at random.
    Image,
    /// Whole objects at random (image-wise where identities are unknown).
    Object,
}

impl From<SplitArg> for SplitBy {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Image => SplitBy::Image,
            SplitArg::Object => SplitBy::Object,
        }
    }
}

/// A training run's seed and how it splits the dataset (the same flags score its validation
/// samples in `ugrasp eval`).
#[derive(Debug, Clone, Args)]
pub struct SplitArgs {
    /// Seed of the weights, split, order and augmentation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Share of samples for training (the rest validates).
    #[arg(long, default_value_t = 0.8)]
    pub train_fraction: f64,
    /// How the split is drawn.
    #[arg(long = "split", value_name = "SPLIT", value_enum, default_value = "image")]
    pub by: SplitArg,
}

/// Train UG-Net V3 (a variant) on a dataset.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The dataset folder (ours, Cornell or Jacquard).
    #[arg(long)]
    pub data: PathBuf,
    /// baseline, confidence, background, full or depth-only.
    #[arg(long, default_value = "full")]
    pub variant: ugrasp_model::Variant,
    /// The run's folder: model.safetensors (+ .json), checkpoint.*, log.csv.
    #[arg(long)]
    pub out: PathBuf,
    /// The step.
    #[arg(long, value_enum, default_value = "main")]
    pub stage: StageArg,
    /// The pretrained background module (a background-stage run's model.safetensors).
    #[arg(long)]
    pub background: Option<PathBuf>,
    /// Start from these weights (a model of the same configuration, e.g. models/full.safetensors)
    /// with a fresh optimizer: to go on where a run's checkpoint is not at hand, or to fine-tune.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// More datasets, comma-separated, whose every sample also trains (none validates): more
    /// data, e.g. `ugrasp synth --side-share 1`, without moving --data's validation split.
    #[arg(long, value_delimiter = ',')]
    pub train_also: Vec<PathBuf>,
    /// Epochs.
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Samples per batch.
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// How the learning rate moves from --lr over the run.
    #[arg(long, value_enum, default_value = "constant")]
    pub lr_schedule: LrScheduleArg,
    /// The last step's learning rate of a cosine schedule.
    #[arg(long, default_value_t = 1e-6)]
    pub lr_min: f64,
    /// The run's seed and its split of the dataset.
    #[command(flatten)]
    pub split: SplitArgs,
    /// λ_d.
    #[arg(long, default_value_t = 1.0)]
    pub lambda_depth: f64,
    /// λ_q.
    #[arg(long, default_value_t = 1.0)]
    pub lambda_q: f64,
    /// λ_cos.
    #[arg(long, default_value_t = 1.0)]
    pub lambda_cos: f64,
    /// λ_sin.
    #[arg(long, default_value_t = 1.0)]
    pub lambda_sin: f64,
    /// λ_w.
    #[arg(long, default_value_t = 1.0)]
    pub lambda_width: f64,
    /// How the cos 2φ and sin 2φ terms weight each pixel.
    #[arg(long, value_enum, default_value = "uniform")]
    pub angle_weight: AngleWeightArg,
    /// Where the width term is taken.
    #[arg(long, value_enum, default_value = "everywhere")]
    pub width_loss: WidthLossArg,
    /// Which grasps the Q windows are drawn from.
    #[arg(long, value_enum, default_value = "paper")]
    pub labels: LabelsArg,
    /// No rotation or zoom augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Network input side (px, a multiple of 16).
    #[arg(long, default_value_t = 336)]
    pub size: usize,
    /// Channels of the first level (the paper: 16).
    #[arg(long, default_value_t = 16)]
    pub base_channels: usize,
    /// Validate on at most this many samples each epoch.
    #[arg(long)]
    pub max_val: Option<usize>,
    /// Loader threads.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Continue the checkpoint in --out (same options; --epochs may grow).
    #[arg(long)]
    pub resume: bool,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
}

impl TrainArgs {
    /// The run these arguments describe.
    pub fn options(&self) -> TrainOptions {
        let stage = match self.stage {
            StageArg::Background => Stage::Background,
            StageArg::Main => Stage::Main,
        };
        TrainOptions {
            model: Config { base_channels: self.base_channels, input_size: self.size, ..Config::paper(self.variant) },
            stage,
            epochs: self.epochs,
            batch: self.batch,
            adam: AdamConfig { lr: self.lr, ..AdamConfig::default() },
            lr_schedule: match self.lr_schedule {
                LrScheduleArg::Constant => LrSchedule::Constant,
                LrScheduleArg::Cosine => LrSchedule::Cosine { min: self.lr_min },
            },
            lambdas: Lambdas {
                depth: self.lambda_depth,
                q: self.lambda_q,
                cos: self.lambda_cos,
                sin: self.lambda_sin,
                width: self.lambda_width,
                angle: match self.angle_weight {
                    AngleWeightArg::Uniform => AngleWeighting::Uniform,
                    AngleWeightArg::Elongation => AngleWeighting::Elongation,
                },
                width_region: match self.width_loss {
                    WidthLossArg::Everywhere => WidthRegion::Everywhere,
                    WidthLossArg::Windows => WidthRegion::Windows,
                },
            },
            seed: self.split.seed,
            train_fraction: self.split.train_fraction,
            split_by: self.split.by.into(),
            augment: if self.no_augment { Augment::NONE } else { Augment::default() },
            labels: match self.labels {
                LabelsArg::Paper => LabelRule::Paper,
                LabelsArg::Held => LabelRule::Held,
                LabelsArg::Reach => LabelRule::Reach,
                LabelsArg::PaperOrReach => LabelRule::PaperOrReach,
                LabelsArg::ReachOrPaper => LabelRule::ReachOrPaper,
            },
            workers: self.workers,
            background: self.background.clone(),
            init: self.init.clone(),
            train_also: self.train_also.clone(),
            max_val: self.max_val,
        }
    }

    /// Trains, with a progress bar per epoch and a line per epoch.
    pub fn execute(self) -> anyhow::Result<()> {
        let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&self.data)?);
        let device = ugrasp_model::open_device(&self.device)?;
        let options = self.options();
        println!(
            "training {} ({} stage) on {} ({} samples, {}) on {}",
            options.model.variant.name(),
            self.stage.to_possible_value().map_or(String::new(), |v| v.get_name().to_owned()),
            self.data.display(),
            dataset.len(),
            dataset.format(),
            ugrasp_model::device_name(&device)
        );
        for extra in &self.train_also {
            println!("  every sample of {} also trains", extra.display());
        }
        // On a terminal a bar per epoch; in a log (a background run) a line per tenth of one.
        let terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
        let mut bars = StageBars::default();
        let started = std::time::Instant::now();
        train(dataset, &options, &self.out, self.resume, &device, &mut |event| match event {
            Event::Batch(p) if terminal => {
                let b = bars.bar(&format!("epoch {}/{}", p.epoch, options.epochs), p.batches);
                b.set_position(p.batch as u64);
                b.set_message(format!("loss {:.4}, {:.2} samples/s", p.loss, p.samples_per_s));
            }
            Event::Batch(p) => {
                if p.batch == p.batches || p.batch % (p.batches / 10).max(1) == 0 {
                    let left = (p.batches - p.batch) as f64 * options.batch as f64 / p.samples_per_s.max(1e-9);
                    eprintln!(
                        "epoch {}/{}: batch {}/{}, loss {:.4}, {:.2} samples/s, epoch ends in {:.0} s ({:.0} s so far)",
                        p.epoch,
                        options.epochs,
                        p.batch,
                        p.batches,
                        p.loss,
                        p.samples_per_s,
                        left,
                        started.elapsed().as_secs_f64()
                    );
                }
            }
            Event::Epoch(l) => {
                bars.finish();
                let acc = l.val_accuracy.map_or("–".to_owned(), |a| format!("{:.1} %", 100.0 * a));
                println!(
                    "epoch {:>3}: train loss {:.5}, val loss {:.5}, val accuracy {acc}, {:.2} samples/s, {:.0} s, lr {:.2e}{}",
                    l.epoch,
                    l.train_loss,
                    l.val_loss,
                    l.samples_per_s,
                    l.seconds,
                    l.lr,
                    if l.skipped.is_empty() { String::new() } else { format!(", {} skipped", l.skipped.len()) }
                );
                for s in &l.skipped {
                    println!("  skipped: {s}");
                }
            }
        })?;
        println!("model: {}", self.out.join("model.safetensors").display());
        Ok(())
    }
}
