//! `ugrasp eval`: the paper's dataset metric — top-1 rectangle accuracy (IoU > 0.25, angle
//! within 30°, exact polygon intersection) — for trained models on any dataset the loaders read.

use std::path::PathBuf;
use std::sync::Arc;

use clap::{Args, ValueEnum};
use serde::Serialize;
use ugrasp_data::{training::split, Dataset};
use ugrasp_train::{evaluate, Lambdas, Stage};

use super::data::progress_bar;
use super::train::SplitArgs;

/// Which samples of the dataset are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Samples {
    /// The held-out part of the training split (same --seed, --train-fraction and --split as
    /// `ugrasp train`).
    Val,
    /// Every sample (a set the models never saw, e.g. `ugrasp synth` with another seed).
    All,
}

/// Score trained models on a dataset with the rectangle metric.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The dataset folder (ours, Cornell or Jacquard).
    #[arg(long)]
    pub data: PathBuf,
    /// Trained models (`NAME.safetensors`, `NAME.json` beside it), comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub model: Vec<PathBuf>,
    /// Which samples.
    #[arg(long, value_enum, default_value = "val")]
    pub samples: Samples,
    /// The training run's split (with `--samples val`).
    #[command(flatten)]
    pub split: SplitArgs,
    /// Zero Q where the sensor has no depth (perception's `zero_q_on_holes`).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().zero_q_on_holes, action = clap::ArgAction::Set)]
    pub zero_q_on_holes: bool,
    /// Score at most this many samples.
    #[arg(long)]
    pub max: Option<usize>,
    /// Where the networks run: auto, cpu, cuda, cuda:N.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct Row {
    model: String,
    variant: &'static str,
    samples: usize,
    scored: usize,
    hits: usize,
    accuracy: Option<f64>,
    loss: f64,
    skipped: Vec<String>,
}

impl EvalArgs {
    /// Scores each model, with a progress bar per model.
    pub fn execute(self) -> anyhow::Result<()> {
        let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&self.data)?);
        let device = ugrasp_model::open_device(&self.device)?;
        let mut indices: Vec<usize> = match self.samples {
            Samples::All => (0..dataset.len()).collect(),
            Samples::Val => {
                let s = &self.split;
                split(dataset.as_ref(), s.train_fraction, s.by.into(), s.seed).val
            }
        };
        if let Some(m) = self.max {
            indices.truncate(m);
        }
        anyhow::ensure!(!indices.is_empty(), "{}: no samples to score", self.data.display());
        let mut rows = Vec::new();
        for path in &self.model {
            let net = ugrasp_model::load(path, &device)?;
            let bar = (!self.json).then(|| progress_bar(indices.len(), &path.display().to_string()));
            let post = ugrasp_model::PostParams { zero_q_on_holes: self.zero_q_on_holes, ..Default::default() };
            let mut progress = |done: usize| {
                if let Some(b) = &bar {
                    b.set_position(done as u64);
                }
            };
            let e = evaluate(
                &net,
                dataset.as_ref(),
                &indices,
                Stage::Main,
                &Lambdas::default(),
                &post,
                &device,
                &mut progress,
            )?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            rows.push(Row {
                model: path.display().to_string(),
                variant: net.config.variant.name(),
                samples: e.samples,
                scored: e.scored,
                hits: e.hits,
                accuracy: e.accuracy(),
                loss: e.loss,
                skipped: e.skipped,
            });
        }
        if self.json {
            let report = serde_json::json!({
                "data": self.data.display().to_string(),
                "samples": format!("{:?}", self.samples).to_lowercase(),
                "metric": "top-1 rectangle: IoU > 0.25 and angle within 30°",
                "zero_q_on_holes": self.zero_q_on_holes,
                "rows": rows,
            });
            println!("{}", serde_json::to_string_pretty(&report)?);
            return Ok(());
        }
        println!("{} ({} samples, {:?}): top-1 rectangle accuracy", self.data.display(), indices.len(), self.samples);
        println!("{:<40} {:<11} {:>8} {:>10} {:>9}", "model", "variant", "scored", "accuracy", "loss");
        for r in &rows {
            let acc = r.accuracy.map_or("–".to_owned(), |a| format!("{:.1} %", 100.0 * a));
            println!("{:<40} {:<11} {:>8} {:>10} {:>9.5}", r.model, r.variant, r.scored, acc, r.loss);
            for s in &r.skipped {
                println!("  skipped: {s}");
            }
        }
        Ok(())
    }
}
