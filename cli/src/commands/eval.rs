//! `ugrasp eval`: the paper's dataset metric — top-1 rectangle accuracy (IoU > 0.25, angle
//! within 30°, exact polygon intersection) — for trained models on any dataset the loaders read,
//! and on a `ugrasp synth` dataset also the top grasp tried by the world's grasp judge
//! (Jacquard's simulated grasp trial).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde::Serialize;
use ugrasp_data::folder::FolderDataset;
use ugrasp_data::{codec::write_rgb8, overlay, training::split, Dataset};
use ugrasp_robot::ImageGrasp;
use ugrasp_sim_world::synth::{LabelCheck, SynthSource, SynthView};
use ugrasp_sim_world::{Failure, Judgement};
use ugrasp_train::{evaluate, Lambdas, Scored, Stage};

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

/// Which views of each frame the network sees (`ugrasp_model::Views`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ViewsArg {
    /// The frame as it is (the paper).
    One,
    /// The frame and its three flips: 4 runs.
    Flips,
    /// The eight symmetries of the square: 8 runs.
    Dihedral,
}

impl From<ViewsArg> for ugrasp_model::Views {
    fn from(v: ViewsArg) -> Self {
        match v {
            ViewsArg::One => Self::One,
            ViewsArg::Flips => Self::Flips,
            ViewsArg::Dihedral => Self::Dihedral,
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
    /// Closed loop: the test sets (adversarial, household, bottles, bottles-22.5, bottles-45).
    #[arg(long, value_delimiter = ',', default_value = "adversarial,household,bottles,bottles-22.5,bottles-45")]
    pub sets: Vec<String>,
    /// Closed loop: trials per model, pose option and set.
    #[arg(long, default_value_t = 20)]
    pub trials: u32,
    /// Closed loop: the planner's pose options (viewpoint, surface-normal).
    #[arg(long, value_delimiter = ',', default_value = "viewpoint,surface-normal")]
    pub orientation: Vec<String>,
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
    /// Zero Q where the sensor has no depth (perception's `zero_q_on_holes`; closed-loop trials too).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().zero_q_on_holes, action = clap::ArgAction::Set)]
    pub zero_q_on_holes: bool,
    /// Divide each peak's width by its Q (perception's `width_over_q`; closed-loop trials too);
    /// unset, as each model's width head says (its .json's `width_head`).
    #[arg(long, action = clap::ArgAction::Set)]
    pub width_over_q: Option<bool>,
    /// The views of each frame whose maps are averaged (perception's `views`; closed-loop trials too).
    #[arg(long, value_enum, default_value = "one")]
    pub views: ViewsArg,
    /// Peaks keep at least this far from the network input's edge (input px; perception's
    /// `border`; closed-loop trials too).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().border)]
    pub border: usize,
    /// Gaussian σ on Q before the peaks are taken (input px; scoring on a dataset only).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().q_sigma)]
    pub q_sigma: f32,
    /// Gaussian σ on cos 2φ and sin 2φ (input px; scoring on a dataset only).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().angle_sigma)]
    pub angle_sigma: f32,
    /// Gaussian σ on the width (input px; scoring on a dataset only).
    #[arg(long, default_value_t = ugrasp_model::PostParams::default().width_sigma)]
    pub width_sigma: f32,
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
}

#[derive(Debug, Serialize)]
struct Row {
    model: String,
    variant: &'static str,
    /// Whether its widths were divided by Q (`--width-over-q`, else its width head's).
    width_over_q: bool,
    samples: usize,
    scored: usize,
    hits: usize,
    accuracy: Option<f64>,
    /// Top grasps tried by the judge (`ugrasp synth` datasets only).
    judged: usize,
    /// Of those, the ones that held.
    judged_held: usize,
    /// `judged_held / judged`.
    judged_accuracy: Option<f64>,
    /// The judged samples by family and view.
    by_family: Vec<FamilyRow>,
    /// Sample by sample against the first model (every model but the first).
    paired: Option<Paired>,
    loss: f64,
    skipped: Vec<String>,
}

/// Each scored sample's outcome by name: (rectangle hit, trial held where tried).
type Outcomes = BTreeMap<String, (bool, Option<bool>)>;

/// Two models on the same samples: what the second gains and loses against the first, by
/// rectangles and by trials, each with the exact two-sided sign test's p (how often chance
/// alone would split the changed samples at least this unevenly).
#[derive(Debug, Serialize)]
struct Paired {
    against: String,
    samples: usize,
    rect_gained: usize,
    rect_lost: usize,
    rect_p: f64,
    trials_gained: usize,
    trials_lost: usize,
    trials_p: f64,
}

impl Paired {
    /// `outcomes` against `first`'s, sample by sample.
    fn new(against: &str, first: &Outcomes, outcomes: &Outcomes) -> Self {
        let (mut samples, mut rect, mut trials) = (0, [0usize; 2], [0usize; 2]);
        for (name, &(hit, held)) in outcomes {
            let Some(&(first_hit, first_held)) = first.get(name) else { continue };
            samples += 1;
            if hit != first_hit {
                rect[usize::from(first_hit)] += 1;
            }
            if let (Some(a), Some(b)) = (first_held, held) {
                if a != b {
                    trials[usize::from(a)] += 1;
                }
            }
        }
        Self {
            against: against.to_owned(),
            samples,
            rect_gained: rect[0],
            rect_lost: rect[1],
            rect_p: sign_test(rect[0], rect[1]),
            trials_gained: trials[0],
            trials_lost: trials[1],
            trials_p: sign_test(trials[0], trials[1]),
        }
    }
}

/// The exact two-sided sign test: the chance that a fair coin over `a + b` changed samples
/// splits them at least as unevenly as `a` against `b` (1 when nothing changed).
fn sign_test(a: usize, b: usize) -> f64 {
    let (n, k) = (a + b, a.min(b));
    // P(X ≤ k) for X ~ Binomial(n, ½), its terms built in logs so that large n does not underflow.
    let mut ln_term = n as f64 * 0.5f64.ln();
    let mut tail = 0.0;
    for i in 0..=k {
        tail += ln_term.exp();
        ln_term += ((n - i) as f64 / (i + 1) as f64).ln();
    }
    (2.0 * tail).min(1.0)
}

/// The judged samples of one family and view: rectangles, trials, and the judge on the
/// samples' own labels (the generator's checks).
#[derive(Debug, Default, Serialize)]
struct FamilyRow {
    family: &'static str,
    view: &'static str,
    samples: usize,
    hits: usize,
    judged_held: usize,
    labels: usize,
    labels_hold: usize,
    reach_labels_hold: usize,
}

/// The generator's verdicts on a sample's own labels: how many, how many hold, and how many of
/// the labels on what the fingers reach hold (none where its info file has no checks).
fn label_checks(folder: &FolderDataset, name: &str) -> (usize, usize, usize) {
    let Ok(Some(info)) = folder.info(name) else { return (0, 0, 0) };
    let checks = LabelCheck::recorded(&info.extra);
    let count = |f: &dyn Fn(&LabelCheck) -> bool| checks.iter().filter(|c| f(c)).count();
    (checks.len(), count(&|c| c.holds), count(&|c| c.reach_holds == Some(true)))
}

/// One scored sample, a CSV row.
#[derive(Debug, Serialize)]
struct CsvRow {
    model: String,
    sample: String,
    truth_rects: usize,
    hit: bool,
    u: Option<f32>,
    v: Option<f32>,
    angle_deg: Option<f32>,
    width_px: Option<f32>,
    quality: Option<f32>,
    best_iou: Option<f64>,
    /// Whether the top grasp held when the judge tried it (`ugrasp synth` datasets only).
    judged_held: Option<bool>,
    /// The judge's reason.
    judged_reason: Option<String>,
}

impl CsvRow {
    fn new(model: &str, s: &Scored<'_>, judged: Option<&Judgement>) -> Self {
        let g = s.top.map(|t| t.grasp);
        let best_iou = s.top.map(|t| s.truth.iter().map(|r| t.rect.iou(r)).fold(0.0, f64::max));
        Self {
            model: model.to_owned(),
            sample: s.sample.name.clone(),
            truth_rects: s.truth.len(),
            hit: s.top.is_some_and(|t| t.hit),
            u: g.map(|g| g.u),
            v: g.map(|g| g.v),
            angle_deg: g.map(|g| g.angle.to_degrees()),
            width_px: g.map(|g| g.width_px),
            quality: g.map(|g| g.quality),
            best_iou,
            judged_held: judged.map(|j| j.held.is_some()),
            judged_reason: judged.map(|j| j.reason.clone()),
        }
    }
}

/// The sample's top grasp tried by the judge on the scene it was made from, as the loop would
/// execute it (perception's depth at the centre, its opening), and that scene; no grasp found is a miss. `None`
/// where the scene cannot be made again (a sample the generator does not name so, or one whose
/// objects are not those the generator makes today).
fn trial(source: &SynthSource, s: &Scored<'_>) -> Option<(Judgement, SynthView)> {
    let view = source.view(&s.sample.name)?;
    let made = view.scene.objects.iter().map(|o| (o.name.as_str(), o.kind.name()));
    if !made.eq(s.sample.objects.iter().map(|o| (o.name.as_str(), o.kind.as_str()))) {
        return None;
    }
    let Some(top) = &s.top else {
        let missed = Judgement { held: None, failure: Some(Failure::Missed), reason: "no grasp found".into() };
        return Some((missed, view));
    };
    let g = &top.grasp;
    let grasp = ImageGrasp {
        u: f64::from(g.u),
        v: f64::from(g.v),
        depth_m: f64::from(g.depth_m),
        angle: f64::from(g.angle),
        width_m: f64::from(g.width_m),
    };
    Some((view.judge(&source.camera, &grasp), view))
}

impl EvalArgs {
    /// Closed-loop trials of each model, pose option and set; writes the report and the CSV.
    async fn closed_loop(self) -> anyhow::Result<()> {
        use crate::launch::trials::{
            grasp_generations, model_name, outputs, repeatability, report, run_trials, success_chart, write_rows,
            TestSet, TrialPlan, TEST_SETS,
        };
        let (sets, trials, orientations) = if self.quick {
            (vec!["household".to_owned(), "adversarial".to_owned()], 4, vec!["viewpoint".to_owned()])
        } else {
            (self.sets.clone(), self.trials, self.orientation.clone())
        };
        let sets: Vec<_> = sets
            .iter()
            .map(|name| {
                TEST_SETS.iter().find(|s| s.name == name).copied().ok_or_else(|| {
                    let known: Vec<&str> = TEST_SETS.iter().map(|s| s.name).collect();
                    anyhow::anyhow!("--sets: unknown set `{name}`; known: {}", known.join(", "))
                })
            })
            .collect::<anyhow::Result<_>>()?;
        for o in &orientations {
            anyhow::ensure!(
                o == "viewpoint" || o == "surface-normal",
                "--orientation: `{o}` is not viewpoint or surface-normal"
            );
        }
        // Perception has no σ parameters: refuse them rather than run trials that ignore them.
        let post = ugrasp_model::PostParams::default();
        for (flag, value, default) in [
            ("--q-sigma", self.q_sigma, post.q_sigma),
            ("--angle-sigma", self.angle_sigma, post.angle_sigma),
            ("--width-sigma", self.width_sigma, post.width_sigma),
        ] {
            anyhow::ensure!(
                value == default,
                "{flag} scores on a dataset only (--data): perception has no such parameter"
            );
        }
        for m in self.model.iter().filter(|m| !ugrasp_perception::is_oracle(&m.to_string_lossy())) {
            anyhow::ensure!(
                ugrasp_model::find_file(m).is_some(),
                "{}: no such model (from the working directory, its parents or the program's)",
                m.display()
            );
        }
        std::fs::create_dir_all(&self.out).with_context(|| format!("{}: cannot create", self.out.display()))?;
        let (csv, md) = outputs(&self.out);
        let shutdown = ugrasp_bus::Shutdown::on_signals()?;
        // Perception's post-processing from the flags it shares with offline scoring.
        let mut perception = toml::Table::new();
        perception.insert("zero_q_on_holes".into(), self.zero_q_on_holes.into());
        perception.insert("border".into(), i64::try_from(self.border)?.into());
        if let Some(divide) = self.width_over_q {
            perception.insert("width_over_q".into(), divide.into());
        }
        perception.insert("views".into(), toml::Value::try_from(ugrasp_model::Views::from(self.views))?);
        let plan = |model: &PathBuf, orientation: &str, set: &TestSet| TrialPlan {
            weights: model.display().to_string(),
            perception: perception.clone(),
            orientation: orientation.to_owned(),
            set: *set,
            trials,
            // Scenes 1000·seed onwards: not any dataset's (`ugrasp synth` hashes its seeds).
            seed: 1000 * self.split.seed,
            trial_timeout_s: 120.0,
        };
        let runs = self.model.len() * orientations.len() * sets.len();
        let started = std::time::Instant::now();
        let mut rows = Vec::new();
        let mut done = 0;
        for model in &self.model {
            for orientation in &orientations {
                for set in &sets {
                    done += 1;
                    let plan = plan(model, orientation, set);
                    let left = if done > 1 {
                        let per = started.elapsed().as_secs_f64() / (done - 1) as f64;
                        format!(", about {:.0} min left", per * (runs - done + 1) as f64 / 60.0)
                    } else {
                        String::new()
                    };
                    println!(
                        "[eval] run {done}/{runs}: {} {orientation} on {} ({trials} trials){left}",
                        model.display(),
                        set.name
                    );
                    rows.extend(run_trials(&plan, &shutdown).await?);
                    write_rows(&csv, &rows)?;
                }
            }
        }
        // RGG: perception alone, once per model and set.
        let generations = if self.quick { 20 } else { self.generations };
        let mut rgg = Vec::new();
        // The oracle reads the true mask: no noise reaches it but the depth at its centre.
        for model in self.model.iter().filter(|m| !ugrasp_perception::is_oracle(&m.to_string_lossy())) {
            for set in &sets {
                println!("[eval] RGG: {} on one {} scene, {generations} generations", model.display(), set.name);
                let name = model_name(&model.display().to_string());
                let g = grasp_generations(&plan(model, "viewpoint", set), generations)?;
                if let Some((px, w, h)) = &g.picture {
                    let file = self.out.join(format!("q-{name}-{}.png", set.name));
                    write_rgb8(&file, *w, *h, px).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
                }
                rgg.push((name, set.name, repeatability(&g.picks)));
            }
        }
        let command: Vec<String> = std::env::args().collect();
        let text = report(&rows, &rgg, &command.join(" "), &csv);
        std::fs::write(&md, &text).with_context(|| format!("{}: cannot write", md.display()))?;
        success_chart(&rows, &self.out.join("success.png"))?;
        println!("{text}");
        println!(
            "[eval] {} trials in {:.1} min: {} and {}",
            rows.len(),
            started.elapsed().as_secs_f64() / 60.0,
            md.display(),
            csv.display()
        );
        Ok(())
    }

    /// Scores each model, with a progress bar per model.
    pub async fn execute(self) -> anyhow::Result<()> {
        let Some(data) = self.data.clone() else { return self.closed_loop().await };
        let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&data)?);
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
        anyhow::ensure!(!indices.is_empty(), "{}: no samples to score", data.display());
        for (flag, sigma) in
            [("--q-sigma", self.q_sigma), ("--angle-sigma", self.angle_sigma), ("--width-sigma", self.width_sigma)]
        {
            anyhow::ensure!(
                sigma.is_finite() && sigma >= 0.0,
                "{flag}: {sigma} is not a σ (a finite number ≥ 0, 0 for none)"
            );
        }
        // The top grasps are tried by the judge where the scenes can be made again.
        let folder = FolderDataset::open(&data).ok();
        let source = match &folder {
            Some(d) => SynthSource::from_index(d.index()),
            None => Err(format!("{}: not a ugrasp dataset", data.display())),
        };
        if let (Err(why), false) = (&source, self.json) {
            eprintln!("[eval] no grasp trials: {why}");
        }
        let mut rows = Vec::new();
        let mut csv = self.csv.as_ref().map(|_| Vec::new());
        // Every model loads before the first is scored: a wrong path fails at once, not after
        // the others' minutes.
        let nets = self
            .model
            .iter()
            .map(|path| ugrasp_model::load(path, &device).with_context(|| format!("--model {}", path.display())))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let mut first_outcomes: Option<(String, Outcomes)> = None;
        for (path, net) in self.model.iter().zip(&nets) {
            let bar = (!self.json).then(|| progress_bar(indices.len(), &path.display().to_string()));
            let post = ugrasp_model::PostParams {
                zero_q_on_holes: self.zero_q_on_holes,
                width_over_q: self.width_over_q,
                views: self.views.into(),
                border: self.border,
                q_sigma: self.q_sigma,
                angle_sigma: self.angle_sigma,
                width_sigma: self.width_sigma,
                ..Default::default()
            };
            let mut progress = |done: usize| {
                if let Some(b) = &bar {
                    b.set_position(done as u64);
                }
            };
            let figures = match &self.figures {
                Some(root) => {
                    let dir = root.join(crate::launch::trials::model_name(&path.display().to_string()));
                    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
                    Some(dir)
                }
                None => None,
            };
            let (mut drawn, mut figure_errors) = (0usize, Vec::new());
            let mut by_family: BTreeMap<(&'static str, &'static str), FamilyRow> = BTreeMap::new();
            let mut outcomes = Outcomes::new();
            let mut on_scored = |s: Scored<'_>| {
                let tried = source.as_ref().ok().and_then(|src| trial(src, &s));
                let judgement = tried.as_ref().map(|(j, _)| j.clone());
                outcomes.insert(
                    s.sample.name.clone(),
                    (s.top.is_some_and(|t| t.hit), judgement.as_ref().map(|j| j.held.is_some())),
                );
                if let (Some((j, view)), Some(folder)) = (&tried, &folder) {
                    let key = (view.family.name(), if view.elevation_deg == 90.0 { "top-down" } else { "side" });
                    let row = by_family.entry(key).or_insert_with(|| FamilyRow {
                        family: key.0,
                        view: key.1,
                        ..FamilyRow::default()
                    });
                    let (labels, labels_hold, reach_labels_hold) = label_checks(folder, &s.sample.name);
                    row.samples += 1;
                    row.hits += usize::from(s.top.is_some_and(|t| t.hit));
                    row.judged_held += usize::from(j.held.is_some());
                    row.labels += labels;
                    row.labels_hold += labels_hold;
                    row.reach_labels_hold += reach_labels_hold;
                }
                if let Some(csv) = csv.as_mut() {
                    let model = path.display().to_string();
                    csv.push(CsvRow::new(&model, &s, judgement.as_ref()));
                }
                let Some(dir) = &figures else { return };
                if drawn >= self.figures_max {
                    return;
                }
                drawn += 1;
                let top = s.top.as_ref().map(|t| (&t.rect, t.hit));
                let px = overlay::draw_prediction(s.sample, s.crop, &s.maps.q, s.truth, top);
                let file = dir.join(format!("{}.png", s.sample.name.replace(['/', '\\'], "_")));
                if let Err(e) = write_rgb8(&file, 2 * s.sample.width, s.sample.height, &px) {
                    figure_errors.push(format!("{}: {e}", file.display()));
                }
            };
            let e = evaluate(
                net,
                dataset.as_ref(),
                &indices,
                Stage::Main,
                &Lambdas::default(),
                ugrasp_data::LabelRule::Paper,
                &post,
                &device,
                &mut progress,
                &mut on_scored,
            )?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            let judged = by_family.values().map(|r| r.samples).sum::<usize>();
            let judged_held = by_family.values().map(|r| r.judged_held).sum::<usize>();
            rows.push(Row {
                model: path.display().to_string(),
                variant: net.config.variant.name(),
                width_over_q: post.for_network(&net.config).divides_width_by_q(),
                samples: e.samples,
                scored: e.scored,
                hits: e.hits,
                accuracy: e.accuracy(),
                judged,
                judged_held,
                judged_accuracy: (judged > 0).then(|| judged_held as f64 / judged as f64),
                by_family: by_family.into_values().collect(),
                paired: first_outcomes.as_ref().map(|(name, first)| Paired::new(name, first, &outcomes)),
                loss: e.loss,
                skipped: e.skipped.into_iter().chain(figure_errors).collect(),
            });
            if let (Some(dir), false) = (&figures, self.json) {
                eprintln!("{} pictures in {}", drawn, dir.display());
            }
            if first_outcomes.is_none() {
                first_outcomes = Some((path.display().to_string(), outcomes));
            }
        }
        if let (Some(file), Some(rows)) = (&self.csv, &csv) {
            crate::launch::trials::write_rows(file, rows)?;
        }
        if self.json {
            let report = serde_json::json!({
                "data": data.display().to_string(),
                "samples": format!("{:?}", self.samples).to_lowercase(),
                "metric": "top-1 rectangle: IoU > 0.25 and angle within 30°",
                "zero_q_on_holes": self.zero_q_on_holes,
                "border": self.border,
                "grasp_trials": match &source {
                    Ok(_) => "the top grasp tried by the world's grasp judge on the sample's scene".to_owned(),
                    Err(why) => format!("none: {why}"),
                },
                "rows": rows,
            });
            println!("{}", serde_json::to_string_pretty(&report)?);
            return Ok(());
        }
        println!("{} ({} samples, {:?}): top-1 rectangle accuracy", data.display(), indices.len(), self.samples);
        println!(
            "{:<40} {:<11} {:>7} {:>8} {:>10} {:>9} {:>9}",
            "model", "variant", "width÷Q", "scored", "accuracy", "judged", "loss"
        );
        let percent = |a: Option<f64>| a.map_or("–".to_owned(), |a| format!("{:.1} %", 100.0 * a));
        for r in &rows {
            println!(
                "{:<40} {:<11} {:>7} {:>8} {:>10} {:>9} {:>9.5}",
                r.model,
                r.variant,
                if r.width_over_q { "yes" } else { "no" },
                r.scored,
                percent(r.accuracy),
                percent(r.judged_accuracy),
                r.loss
            );
            for s in &r.skipped {
                println!("  skipped: {s}");
            }
            for f in &r.by_family {
                let share = |k: usize, n: usize| format!("{k}/{n} ({:.0} %)", 100.0 * k as f64 / n.max(1) as f64);
                println!(
                    "  {:<12} {:<9} rectangles {:<16} trials {:<16} labels that hold {:<16} reach labels {}",
                    f.family,
                    f.view,
                    share(f.hits, f.samples),
                    share(f.judged_held, f.samples),
                    share(f.labels_hold, f.labels),
                    share(f.reach_labels_hold, f.labels)
                );
            }
            if let Some(p) = &r.paired {
                let p_text = |p: f64| if p < 0.001 { "p < 0.001".to_owned() } else { format!("p = {p:.3}") };
                println!(
                    "  against {} on the same {} samples: rectangles +{} −{} (sign test {}), trials +{} −{} ({})",
                    p.against,
                    p.samples,
                    p.rect_gained,
                    p.rect_lost,
                    p_text(p.rect_p),
                    p.trials_gained,
                    p.trials_lost,
                    p_text(p.trials_p)
                );
            }
            if source.is_ok() && r.judged < r.scored {
                println!(
                    "  grasp trials on {} of {} samples: the others' scenes are not what the generator makes today",
                    r.judged, r.scored
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::sign_test;

    #[test]
    fn the_sign_test_gives_the_binomial_tail_both_ways() {
        assert_eq!(sign_test(0, 0), 1.0);
        // Five of five one way: 2 × (½)⁵.
        assert!((sign_test(5, 0) - 0.0625).abs() < 1e-12);
        assert_eq!(sign_test(3, 7), sign_test(7, 3));
        // 32 against 19: 2 × P(X ≤ 19) for X ~ B(51, ½), 0.09191.
        assert!((sign_test(32, 19) - 0.0919).abs() < 5e-4, "{}", sign_test(32, 19));
        assert_eq!(sign_test(10, 10), 1.0);
        // Large counts do not underflow.
        assert!(sign_test(600, 400) > 0.0 && sign_test(600, 400) < 1e-9);
    }
}
