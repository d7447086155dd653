//! Scoring models on a dataset: the paper's top-1 rectangle metric for any dataset the loaders
//! read, and on a `ugrasp synth` dataset also each top grasp tried by the world's judge on the
//! sample's own scene (Jacquard's simulated grasp trial), by family and view, with models
//! compared sample by sample.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use serde::Serialize;
use ugrasp_data::folder::FolderDataset;
use ugrasp_data::{codec::write_rgb8, overlay, training::split, Dataset, SplitBy};
use ugrasp_model::PostParams;
use ugrasp_robot::ImageGrasp;
use ugrasp_sim::synth::{LabelCheck, SynthSource, SynthView};
use ugrasp_sim::{Failure, Judgement};
use ugrasp_train::{evaluate, Lambdas, Scored, Stage};

use crate::report::write_rows;
use crate::stats::{Outcomes, Paired};
use crate::trials::model_name;

/// Which samples of a dataset are scored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Samples {
    /// The held-out part of a training split.
    Val {
        /// Share of samples for training.
        train_fraction: f64,
        /// How the split is drawn.
        #[serde(skip)]
        by: SplitBy,
        /// The split's seed.
        seed: u64,
    },
    /// Every sample.
    All,
}

/// What to score, and how.
#[derive(Debug, Clone)]
pub struct DatasetEval {
    /// The dataset folder (ours, Cornell or Jacquard).
    pub data: PathBuf,
    /// Trained models (`NAME.safetensors`, `NAME.json` beside it).
    pub models: Vec<PathBuf>,
    /// Which samples.
    pub samples: Samples,
    /// Perception's post-processing.
    pub post: PostParams,
    /// Score at most this many samples.
    pub max: Option<usize>,
    /// Write a picture per scored sample under `DIR/MODEL/NAME.png`.
    pub figures: Option<PathBuf>,
    /// Pictures per model at most.
    pub figures_max: usize,
    /// Write every scored sample's top grasp and outcome to this CSV.
    pub csv: Option<PathBuf>,
    /// Where the networks run: auto, cpu, cuda, cuda:N.
    pub device: String,
}

/// The figures of every model on one dataset.
#[derive(Debug, Serialize)]
pub struct DatasetReport {
    /// The dataset folder.
    pub data: String,
    /// Samples scored per model.
    pub samples: usize,
    /// Which samples.
    pub which: Samples,
    /// The metric.
    pub metric: &'static str,
    /// How the top grasps were tried, or why they were not.
    pub grasp_trials: String,
    /// Whether they were.
    #[serde(skip)]
    pub judged: bool,
    /// Pictures written, per model.
    #[serde(skip)]
    pub pictures: Vec<(usize, PathBuf)>,
    /// A row per model.
    pub rows: Vec<Row>,
}

/// One model's figures on the dataset.
#[derive(Debug, Serialize)]
pub struct Row {
    /// The model's path.
    pub model: String,
    /// Its variant.
    pub variant: &'static str,
    /// Whether its widths were divided by Q (`--width-over-q`, else its width head's).
    pub width_over_q: bool,
    /// Samples asked for.
    pub samples: usize,
    /// Samples scored (with truth).
    pub scored: usize,
    /// Top-1 rectangle hits.
    pub hits: usize,
    /// `hits / scored`.
    pub accuracy: Option<f64>,
    /// Top grasps tried by the judge (`ugrasp synth` datasets only).
    pub judged: usize,
    /// Of those, the ones that held.
    pub judged_held: usize,
    /// `judged_held / judged`.
    pub judged_accuracy: Option<f64>,
    /// The judged samples by family and view.
    pub by_family: Vec<FamilyRow>,
    /// The judged samples by each factor the generator drew (pitch bucket, depth model, lights,
    /// shadows, table) that took more than one value.
    pub by_factor: Vec<FactorRow>,
    /// Sample by sample against the first model (every model but the first).
    pub paired: Option<Paired>,
    /// Mean validation loss.
    pub loss: f64,
    /// Samples skipped, with why.
    pub skipped: Vec<String>,
}

/// The judged samples of one family and view: rectangles, trials, and the judge on the
/// samples' own labels (the generator's checks).
#[derive(Debug, Default, Serialize)]
pub struct FamilyRow {
    /// The generator's family.
    pub family: &'static str,
    /// `top-down`, `pitched` (more than 10° from straight down) or `side`.
    pub view: String,
    /// Samples.
    pub samples: usize,
    /// Rectangle hits.
    pub hits: usize,
    /// Top grasps that held.
    pub judged_held: usize,
    /// The samples' own labels.
    pub labels: usize,
    /// Of those, the ones the judge holds.
    pub labels_hold: usize,
    /// The reach labels the judge holds.
    pub reach_labels_hold: usize,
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

/// The judged samples that one factor of the generator's draw took one value in.
#[derive(Debug, Default, Serialize)]
pub struct FactorRow {
    /// The factor (`pitch`, `depth model`, `lights`, `shadows`, `table`).
    pub factor: &'static str,
    /// Its value.
    pub value: String,
    /// Samples.
    pub samples: usize,
    /// Rectangle hits.
    pub hits: usize,
    /// Top grasps that held.
    pub judged_held: usize,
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
    Some((view.judge(&grasp), view))
}

/// Scores each model of `eval` on its dataset. `progress(model, done, total)` is called as
/// samples are scored; `warn` hears what is skipped as a whole (no grasp trials, and why).
pub fn score(
    eval: &DatasetEval,
    progress: &mut dyn FnMut(&Path, usize, usize),
    warn: &mut dyn FnMut(&str),
) -> anyhow::Result<DatasetReport> {
    let data = &eval.data;
    let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(data)?);
    let device = ugrasp_model::open_device(&eval.device)?;
    let mut indices: Vec<usize> = match eval.samples {
        Samples::All => (0..dataset.len()).collect(),
        Samples::Val { train_fraction, by, seed } => split(dataset.as_ref(), train_fraction, by, seed).val,
    };
    if let Some(m) = eval.max {
        indices.truncate(m);
    }
    anyhow::ensure!(!indices.is_empty(), "{}: no samples to score", data.display());
    let post = &eval.post;
    post.validate()?;
    // The top grasps are tried by the judge where the scenes can be made again.
    let folder = FolderDataset::open(data).ok();
    let source = match &folder {
        Some(d) => SynthSource::from_index(d.index()),
        None => Err(format!("{}: not a ugrasp dataset", data.display())),
    };
    if let Err(why) = &source {
        warn(&format!("no grasp trials: {why}"));
    }
    let mut rows = Vec::new();
    let mut csv = eval.csv.as_ref().map(|_| Vec::new());
    let mut pictures = Vec::new();
    // Every model loads before the first is scored: a wrong path fails at once, not after
    // the others' minutes.
    let nets = eval
        .models
        .iter()
        .map(|path| ugrasp_model::load(path, &device).with_context(|| format!("--model {}", path.display())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut first_outcomes: Option<(String, Outcomes)> = None;
    for (path, net) in eval.models.iter().zip(&nets) {
        let mut on_progress = |done: usize| progress(path, done, indices.len());
        let figures = match &eval.figures {
            Some(root) => {
                let dir = root.join(model_name(&path.display().to_string()));
                std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
                Some(dir)
            }
            None => None,
        };
        let (mut drawn, mut figure_errors) = (0usize, Vec::new());
        let mut by_family: BTreeMap<(&'static str, String), FamilyRow> = BTreeMap::new();
        let mut by_factor: BTreeMap<(&'static str, String), FactorRow> = BTreeMap::new();
        let mut outcomes = Outcomes::new();
        let mut on_scored = |s: Scored<'_>| {
            let tried = source.as_ref().ok().and_then(|src| trial(src, &s));
            let judgement = tried.as_ref().map(|(j, _)| j.clone());
            outcomes.insert(
                s.sample.name.clone(),
                (s.top.is_some_and(|t| t.hit), judgement.as_ref().map(|j| j.held.is_some())),
            );
            if let (Some((j, view)), Some(folder)) = (&tried, &folder) {
                let factors = view.factors();
                let hit = usize::from(s.top.is_some_and(|t| t.hit));
                for (factor, value) in factors.iter().filter(|(f, _)| !matches!(*f, "family" | "view")) {
                    let row = by_factor.entry((factor, value.clone())).or_insert_with(|| FactorRow {
                        factor,
                        value: value.clone(),
                        ..FactorRow::default()
                    });
                    row.samples += 1;
                    row.hits += hit;
                    row.judged_held += usize::from(j.held.is_some());
                }
                let kind = factors.iter().find(|(f, _)| *f == "view").map_or(String::new(), |(_, v)| v.clone());
                let key = (view.family.name(), kind);
                let row = by_family.entry(key.clone()).or_insert_with(|| FamilyRow {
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
            if drawn >= eval.figures_max {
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
            post,
            &device,
            &mut on_progress,
            &mut on_scored,
        )?;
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
            by_factor: {
                // A factor that took one value says nothing about where the network breaks.
                let varied = |factor: &str| by_factor.keys().filter(|(f, _)| *f == factor).count() > 1;
                let varied: Vec<&'static str> = by_factor.keys().map(|(f, _)| *f).filter(|f| varied(f)).collect();
                by_factor.into_values().filter(|r| varied.contains(&r.factor)).collect()
            },
            paired: first_outcomes.as_ref().map(|(name, first)| Paired::new(name, first, &outcomes)),
            loss: e.loss,
            skipped: e.skipped.into_iter().chain(figure_errors).collect(),
        });
        if let Some(dir) = figures {
            pictures.push((drawn, dir));
        }
        if first_outcomes.is_none() {
            first_outcomes = Some((path.display().to_string(), outcomes));
        }
    }
    if let (Some(file), Some(rows)) = (&eval.csv, &csv) {
        write_rows(file, rows)?;
    }
    Ok(DatasetReport {
        data: data.display().to_string(),
        samples: indices.len(),
        which: eval.samples,
        metric: "top-1 rectangle: IoU > 0.25 and angle within 30°",
        grasp_trials: match &source {
            Ok(_) => "the top grasp tried by the world's grasp judge on the sample's scene".to_owned(),
            Err(why) => format!("none: {why}"),
        },
        judged: source.is_ok(),
        pictures,
        rows,
    })
}

impl DatasetReport {
    /// The report as people read it: a line per model, its families and views, its comparison
    /// with the first model.
    pub fn text(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        let which = match self.which {
            Samples::All => "all",
            Samples::Val { .. } => "val",
        };
        let _ = writeln!(out, "{} ({} samples, {which}): top-1 rectangle accuracy", self.data, self.samples);
        let _ = writeln!(
            out,
            "{:<40} {:<11} {:>7} {:>8} {:>10} {:>9} {:>9}",
            "model", "variant", "width÷Q", "scored", "accuracy", "judged", "loss"
        );
        let percent = |a: Option<f64>| a.map_or("–".to_owned(), |a| format!("{:.1} %", 100.0 * a));
        for r in &self.rows {
            let _ = writeln!(
                out,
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
                let _ = writeln!(out, "  skipped: {s}");
            }
            for f in &r.by_family {
                let share = |k: usize, n: usize| format!("{k}/{n} ({:.0} %)", 100.0 * k as f64 / n.max(1) as f64);
                let _ = writeln!(
                    out,
                    "  {:<12} {:<9} rectangles {:<16} trials {:<16} labels that hold {:<16} reach labels {}",
                    f.family,
                    f.view,
                    share(f.hits, f.samples),
                    share(f.judged_held, f.samples),
                    share(f.labels_hold, f.labels),
                    share(f.reach_labels_hold, f.labels)
                );
            }
            for f in &r.by_factor {
                let share = |k: usize, n: usize| format!("{k}/{n} ({:.0} %)", 100.0 * k as f64 / n.max(1) as f64);
                let _ = writeln!(
                    out,
                    "  {:<12} {:<12} rectangles {:<16} trials {}",
                    f.factor,
                    f.value,
                    share(f.hits, f.samples),
                    share(f.judged_held, f.samples)
                );
            }
            if let Some(p) = &r.paired {
                let _ = writeln!(
                    out,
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
            if self.judged && r.judged < r.scored {
                let _ = writeln!(
                    out,
                    "  grasp trials on {} of {} samples: the others' scenes are not what the generator makes today",
                    r.judged, r.scored
                );
            }
        }
        for (drawn, dir) in &self.pictures {
            let _ = writeln!(out, "{drawn} pictures in {}", dir.display());
        }
        out
    }

    /// The report as a markdown table: a row per model (rectangles, trials, loss), then each
    /// model's families and views.
    pub fn markdown(&self) -> String {
        use std::fmt::Write;
        let mut out =
            String::from("| model | variant | scored | rectangles | trials held | loss |\n|---|---|---|---|---|---|\n");
        let percent = |k: usize, n: usize| {
            if n == 0 {
                "–".to_owned()
            } else {
                format!("{:.1} % ({k}/{n})", 100.0 * k as f64 / n as f64)
            }
        };
        for r in &self.rows {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {:.4} |",
                model_name(&r.model),
                r.variant,
                r.scored,
                percent(r.hits, r.scored),
                percent(r.judged_held, r.judged),
                r.loss
            );
        }
        // The breakdowns: per model, a row per (family, view) and per factor's value.
        type Cells = (String, String, usize, usize, usize);
        let mut breakdown = |columns: &str, cells: &dyn Fn(&Row) -> Vec<Cells>| {
            let rows: Vec<(&Row, Cells)> =
                self.rows.iter().flat_map(|r| cells(r).into_iter().map(move |c| (r, c))).collect();
            if rows.is_empty() {
                return;
            }
            let _ = write!(
                out,
                "\n| model | {columns} | samples | rectangles | trials held |\n|---|---|---|---|---|---|\n"
            );
            for (r, (a, b, samples, hits, held)) in rows {
                let (name, hits, held) = (model_name(&r.model), percent(hits, samples), percent(held, samples));
                let _ = writeln!(out, "| {name} | {a} | {b} | {samples} | {hits} | {held} |");
            }
        };
        breakdown("family | view", &|r| {
            r.by_family
                .iter()
                .map(|f| (f.family.to_owned(), f.view.clone(), f.samples, f.hits, f.judged_held))
                .collect()
        });
        breakdown("factor | value", &|r| {
            r.by_factor
                .iter()
                .map(|f| (f.factor.to_owned(), f.value.clone(), f.samples, f.hits, f.judged_held))
                .collect()
        });
        let compared: Vec<&Row> = self.rows.iter().filter(|r| r.paired.is_some()).collect();
        if !compared.is_empty() {
            out.push_str(
                "\n| model | against | rectangles +/− (sign test) | trials +/− (sign test) |\n|---|---|---|---|\n",
            );
            for r in compared {
                let p = r.paired.as_ref().expect("filtered on paired");
                let _ = writeln!(
                    out,
                    "| {} | {} | +{} −{} ({}) | +{} −{} ({}) |",
                    model_name(&r.model),
                    model_name(&p.against),
                    p.rect_gained,
                    p.rect_lost,
                    p_text(p.rect_p),
                    p.trials_gained,
                    p.trials_lost,
                    p_text(p.trials_p)
                );
            }
        }
        out
    }
}

/// A sign test's p for people.
fn p_text(p: f64) -> String {
    if p < 0.001 {
        "p < 0.001".to_owned()
    } else {
        format!("p = {p:.3}")
    }
}
