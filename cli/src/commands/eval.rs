//! `ugrasp eval`: the paper's dataset metric — top-1 rectangle accuracy (IoU > 0.25, angle
//! within 30°, exact polygon intersection) — for trained models on any dataset the loaders read,
//! and on a `ugrasp synth` dataset also the top grasp tried by the world's grasp judge; without
//! `--data`, closed-loop trials in the simulated world. The work is `ugrasp_eval`'s.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use ugrasp_eval::{closed_loop, results, score, ClosedLoopEval, DatasetEval};
use ugrasp_model::PostParams;

use super::data::StageBars;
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

/// Perception's post-processing as flags: each defaults to `PostParams::default()`'s value, so
/// the defaults are spelled once.
#[derive(Debug, Clone, Args)]
pub struct PostArgs {
    /// Zero Q where the sensor has no depth (perception's `post.zero_q_on_holes`).
    #[arg(long, default_value_t = PostParams::default().zero_q_on_holes, action = clap::ArgAction::Set)]
    pub zero_q_on_holes: bool,
    /// Divide each peak's width by its Q (perception's `post.width_over_q`); unset, as each model's width head says (its .json's `width_head`).
    #[arg(long, action = clap::ArgAction::Set)]
    pub width_over_q: Option<bool>,
    /// The views of each frame whose maps are averaged: one, flips or dihedral (perception's `post.views`).
    #[arg(long, default_value = "one")]
    pub views: ugrasp_model::Views,
    /// Peaks keep at least this far from the network input's edge (input px; perception's
    /// `post.border`).
    #[arg(long, default_value_t = PostParams::default().border)]
    pub border: usize,
    /// Gaussian σ on Q before the peaks are taken (input px; perception's `post.q_sigma`).
    #[arg(long, default_value_t = PostParams::default().q_sigma)]
    pub q_sigma: f32,
    /// Gaussian σ on cos 2φ and sin 2φ (input px).
    #[arg(long, default_value_t = PostParams::default().angle_sigma)]
    pub angle_sigma: f32,
    /// Gaussian σ on the width (input px).
    #[arg(long, default_value_t = PostParams::default().width_sigma)]
    pub width_sigma: f32,
}

impl From<&PostArgs> for PostParams {
    fn from(a: &PostArgs) -> Self {
        PostParams {
            zero_q_on_holes: a.zero_q_on_holes,
            width_over_q: a.width_over_q,
            views: a.views,
            border: a.border,
            q_sigma: a.q_sigma,
            angle_sigma: a.angle_sigma,
            width_sigma: a.width_sigma,
            ..PostParams::default()
        }
    }
}

/// Score trained models: on a dataset with the rectangle metric (`--data`), or, without
/// `--data`, in closed-loop grasp trials in the simulated world.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The dataset folder (ours, Cornell or Jacquard); without it, closed-loop trials.
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Trained models (`NAME.safetensors`, `NAME.json` beside it), comma-separated; in the
    /// closed loop also `oracle` (the paper's labels of the world's true mask: the loop's ceiling)
    /// and `oracle-reach` (the labels on what the fingers reach: `ugrasp train --labels reach`'s).
    #[arg(long, value_delimiter = ',', default_value = ugrasp_model::DEFAULT_MODEL)]
    pub model: Vec<PathBuf>,
    /// Closed loop: a few minutes' check (household and adversarial, 4 trials each, viewpoint).
    #[arg(long)]
    pub quick: bool,
    /// Closed loop: the test sets (adversarial, household, bottles, bottles-22.5, bottles-45; and
    /// beyond the paper's: shapes, tools, hollow).
    #[arg(long, value_delimiter = ',', default_value = "adversarial,household,bottles,bottles-22.5,bottles-45")]
    pub sets: Vec<String>,
    /// Closed loop: trials per model, pose option and set.
    #[arg(long, default_value_t = 20)]
    pub trials: u32,
    /// Closed loop: the planner's pose options (viewpoint, surface-normal).
    #[arg(long, value_delimiter = ',', default_value = "viewpoint,surface-normal")]
    pub orientation: Vec<String>,
    /// Closed loop: who decides whether a grasp held: `physics` (rapier3d: the close, the lift
    /// and a shake) or `judge` (the geometric judge at the close).
    #[arg(long, default_value = "physics", value_parser = ["physics", "judge"])]
    pub outcome: String,
    /// Closed loop: grasp generations for the RGG (per model and set; 20 with --quick).
    #[arg(long, default_value_t = 200)]
    pub generations: usize,
    /// Closed loop: where the report (`report.md`) and every trial (`trials.csv`) go.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// Which samples.
    #[arg(long, value_enum, default_value = "val")]
    pub samples: Samples,
    /// The training run's split (with `--samples val`).
    #[command(flatten)]
    pub split: SplitArgs,
    /// Perception's post-processing.
    #[command(flatten)]
    pub post: PostArgs,
    /// Score at most this many samples.
    #[arg(long)]
    pub max: Option<usize>,
    /// Write a picture per scored sample here (image with truth and top grasp, beside the Q
    /// map; like the paper's Fig. 5): `MODEL/NAME.png`.
    #[arg(long)]
    pub figures: Option<PathBuf>,
    /// Pictures per model at most (the first samples scored).
    #[arg(long, default_value_t = 24)]
    pub figures_max: usize,
    /// Write every scored sample's top grasp and outcome to this CSV (all models).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Where the networks run: auto, cpu, cuda, cuda:N.
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the figures as a section of this markdown file (e.g. docs/results.md), headed by
    /// the command, the machine and the time; a section of the same title is replaced.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// The section's title with `--report` (default: the dataset and samples, or the closed
    /// loop's sets).
    #[arg(long)]
    pub title: Option<String>,
}

impl EvalArgs {
    /// Scores the models on the dataset, or runs the closed loop without `--data`.
    pub async fn execute(self) -> anyhow::Result<()> {
        // The command as a reader would type it, whatever path ran the binary.
        let quoted = |a: String| if a.contains(char::is_whitespace) { format!("\"{a}\"") } else { a };
        let command: Vec<String> =
            std::iter::once("ugrasp".to_owned()).chain(std::env::args().skip(1).map(quoted)).collect();
        let command = command.join(" ");
        // The post-processing is checked before any work, each field named by its flag.
        let post = PostParams::from(&self.post);
        post.validate().map_err(|e| anyhow::anyhow!(e.named(&format!("--{}", e.field.replace('_', "-")))))?;
        let started = std::time::Instant::now();
        let (title, body) = match &self.data {
            Some(data) => {
                let eval = DatasetEval {
                    data: data.clone(),
                    models: self.model.clone(),
                    samples: match self.samples {
                        Samples::All => ugrasp_eval::Samples::All,
                        Samples::Val => ugrasp_eval::Samples::Val {
                            train_fraction: self.split.train_fraction,
                            by: self.split.by.into(),
                            seed: self.split.seed,
                        },
                    },
                    post,
                    max: self.max,
                    figures: self.figures.clone(),
                    figures_max: self.figures_max,
                    csv: self.csv.clone(),
                    device: self.device.clone(),
                };
                let mut bars = StageBars::default();
                let mut progress = |model: &std::path::Path, done: usize, total: usize| {
                    if !self.json {
                        bars.bar(&model.display().to_string(), total).set_position(done as u64);
                    }
                };
                let json = self.json;
                let report = score(&eval, &mut progress, &mut |w| {
                    if !json {
                        eprintln!("[eval] {w}");
                    }
                })?;
                bars.finish();
                if self.json {
                    println!("{}", serde_json::to_string_pretty(&report)?);
                } else {
                    print!("{}", report.text());
                }
                let which = if self.samples == Samples::Val { "validation split" } else { "every sample" };
                (format!("{} ({which})", data.display()), report.markdown())
            }
            None => {
                let (sets, trials, orientations, generations) = if self.quick {
                    (vec!["household".to_owned(), "adversarial".to_owned()], 4, vec!["viewpoint".to_owned()], 20)
                } else {
                    (self.sets.clone(), self.trials, self.orientation.clone(), self.generations)
                };
                let eval = ClosedLoopEval {
                    models: self.model.clone(),
                    sets: sets.clone(),
                    trials,
                    orientations,
                    generations,
                    out: self.out.clone(),
                    seed: self.split.seed,
                    post,
                    outcome: self.outcome.clone(),
                    command: command.clone(),
                };
                let shutdown = ugrasp_bus::Shutdown::on_signals()?;
                let r = closed_loop(&eval, &shutdown, &mut |line| println!("[eval] {line}")).await?;
                println!("{}", r.text);
                println!(
                    "[eval] {} trials in {:.1} min: {} and {}",
                    r.trials,
                    r.minutes,
                    r.report.display(),
                    r.csv.display()
                );
                println!(
                    "[eval] the trials simulated {:.1} min in {:.1} min of wall time: {:.2}× real time",
                    r.simulated_minutes,
                    r.trial_minutes,
                    r.simulated_minutes / r.trial_minutes.max(1e-9)
                );
                (format!("Closed loop: {}", sets.join(", ")), r.text)
            }
        };
        if let Some(file) = &self.report {
            let title = self.title.clone().unwrap_or(title);
            let minutes = started.elapsed().as_secs_f64() / 60.0;
            results::write_section(file, &results::section(&title, &command, minutes, &body))?;
            if !self.json {
                println!("[eval] section \"{title}\" written to {}", file.display());
            }
        }
        Ok(())
    }
}

/// The engine against the geometric judge: the generator's label grasps (good and bad) and
/// perturbations of them, each tried by both verdicts; prints the agreement table.
#[derive(Debug, Args)]
pub struct AgreementArgs {
    /// Samples of the generator to draw grasps from.
    #[arg(long, default_value_t = 60)]
    pub samples: usize,
    /// The generator's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Label rectangles per sample at most (each also tried perturbed).
    #[arg(long, default_value_t = 3)]
    pub per_sample: usize,
    /// Print JSON (every grasp with both verdicts and reasons).
    #[arg(long)]
    pub json: bool,
    /// Write the table as a section of this markdown file (e.g. docs/results.md).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

impl AgreementArgs {
    /// Tries the grasps and prints the table.
    pub fn execute(self) -> anyhow::Result<()> {
        let command: Vec<String> = std::iter::once("ugrasp".to_owned()).chain(std::env::args().skip(1)).collect();
        let started = std::time::Instant::now();
        let run = ugrasp_eval::AgreementRun {
            samples: self.samples,
            seed: self.seed,
            per_sample: self.per_sample,
            synth: ugrasp_sim::synth::SynthConfig::default(),
            physics: ugrasp_sim::PhysicsConfig::default(),
        };
        let camera = ugrasp_robot::Camera::shipped()?;
        let bar = (!self.json).then(|| super::data::progress_bar(self.samples, "samples"));
        let report = ugrasp_eval::agreement(&run, &camera, &mut |done, _| {
            if let Some(b) = &bar {
                b.set_position(done as u64);
            }
        })?;
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("{}", report.markdown());
        }
        if let Some(file) = &self.report {
            let title = "Physics against the geometric judge";
            let minutes = started.elapsed().as_secs_f64() / 60.0;
            let body = format!(
                "{}\nBoth are the project's own models of a grasp on its own scenes: agreement says how far they tell the same story, not which is right.\n",
                report.markdown()
            );
            results::write_section(file, &results::section(title, &command.join(" "), minutes, &body))?;
            if !self.json {
                println!("[agreement] section \"{title}\" written to {}", file.display());
            }
        }
        Ok(())
    }
}
