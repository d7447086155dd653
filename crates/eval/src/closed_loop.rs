//! The closed-loop evaluation as a whole: every model × pose option × test set as grasp trials
//! on a graph of its own, the RGG per model and set, and the report, chart and CSV they make.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use ugrasp_bus::Shutdown;
use ugrasp_data::codec::write_rgb8;
use ugrasp_model::PostParams;

use crate::report::{outputs, report, success_chart, write_rows};
use crate::stats::repeatability;
use crate::trials::{grasp_generations, model_name, pose_option, run_trials, TestSet, TrialPlan, TrialRow, TEST_SETS};

/// What a closed-loop evaluation tries.
#[derive(Debug, Clone)]
pub struct ClosedLoopEval {
    /// Trained models, `oracle` or `oracle-reach`.
    pub models: Vec<PathBuf>,
    /// The test sets by name (`TEST_SETS`).
    pub sets: Vec<String>,
    /// Trials per model, pose option and set.
    pub trials: u32,
    /// The planner's pose options: `viewpoint`, `surface-normal`.
    pub orientations: Vec<String>,
    /// Grasp generations for the RGG per model and set.
    pub generations: usize,
    /// Where the report, the chart, the Q pictures and the CSV go.
    pub out: PathBuf,
    /// Scenes `1000 × seed` onwards.
    pub seed: u64,
    /// Perception's post-processing (its `post` parameters).
    pub post: PostParams,
    /// Who decides whether a grasp held: `physics` or `judge` (the world's `outcome`).
    pub outcome: String,
    /// The command line, for the report.
    pub command: String,
}

/// Where a closed-loop evaluation wrote, and how long it took.
#[derive(Debug, Clone)]
pub struct ClosedLoopReport {
    /// The markdown report.
    pub text: String,
    /// Its file.
    pub report: PathBuf,
    /// Every trial.
    pub csv: PathBuf,
    /// Trials run.
    pub trials: usize,
    /// Wall-clock minutes.
    pub minutes: f64,
    /// Wall-clock minutes of the trials alone (without the RGG).
    pub trial_minutes: f64,
    /// Simulated minutes the trials took, move to outcome.
    pub simulated_minutes: f64,
}

impl ClosedLoopEval {
    /// The named sets, refused with the known names where one is not.
    fn test_sets(&self) -> anyhow::Result<Vec<TestSet>> {
        self.sets
            .iter()
            .map(|name| {
                TEST_SETS.iter().find(|s| s.name == name).copied().ok_or_else(|| {
                    let known: Vec<&str> = TEST_SETS.iter().map(|s| s.name).collect();
                    anyhow::anyhow!("--sets: unknown set `{name}`; known: {}", known.join(", "))
                })
            })
            .collect()
    }
}

/// Runs the closed-loop evaluation: trials of each model, pose option and set, then the RGG;
/// writes the report (`report.md`), the chart (`success.png`), the Q pictures and the CSV
/// (`trials.csv`) under `eval.out`. `log` hears each run as it starts.
pub async fn closed_loop(
    eval: &ClosedLoopEval,
    shutdown: &Shutdown,
    log: &mut dyn FnMut(&str),
) -> anyhow::Result<ClosedLoopReport> {
    let sets = eval.test_sets()?;
    eval.post.validate()?;
    for o in &eval.orientations {
        pose_option(o).map_err(|e| anyhow::anyhow!("--orientation: {e}"))?;
    }
    for m in eval.models.iter().filter(|m| !ugrasp_perception::is_oracle(&m.to_string_lossy())) {
        anyhow::ensure!(
            ugrasp_model::find_file(m).is_some(),
            "{}: no such model (from the working directory, its parents or the program's)",
            m.display()
        );
    }
    std::fs::create_dir_all(&eval.out).with_context(|| format!("{}: cannot create", eval.out.display()))?;
    let (csv, md) = outputs(&eval.out);
    let plan = |model: &Path, orientation: &str, set: &TestSet| TrialPlan {
        weights: model.display().to_string(),
        post: eval.post,
        orientation: orientation.to_owned(),
        set: *set,
        trials: eval.trials,
        // Scenes 1000·seed onwards: not any dataset's (`ugrasp synth` hashes its seeds).
        seed: 1000 * eval.seed,
        outcome: eval.outcome.clone(),
        trial_timeout_s: 120.0,
    };
    let runs = eval.models.len() * eval.orientations.len() * sets.len();
    let started = Instant::now();
    let mut rows: Vec<TrialRow> = Vec::new();
    let mut done = 0;
    for model in &eval.models {
        for orientation in &eval.orientations {
            for set in &sets {
                done += 1;
                let left = if done > 1 {
                    let per = started.elapsed().as_secs_f64() / (done - 1) as f64;
                    format!(", about {:.0} min left", per * (runs - done + 1) as f64 / 60.0)
                } else {
                    String::new()
                };
                log(&format!(
                    "run {done}/{runs}: {} {orientation} on {} ({} trials){left}",
                    model.display(),
                    set.name,
                    eval.trials
                ));
                rows.extend(run_trials(&plan(model, orientation, set), shutdown).await?);
                write_rows(&csv, &rows)?;
            }
        }
    }
    let trial_minutes = started.elapsed().as_secs_f64() / 60.0;
    let simulated_minutes = rows.iter().filter_map(|r| r.total_s).sum::<f64>() / 60.0;
    // RGG: perception alone, once per model and set. The oracle reads the true mask: no noise
    // reaches it but the depth at its centre.
    let mut rgg = Vec::new();
    for model in eval.models.iter().filter(|m| !ugrasp_perception::is_oracle(&m.to_string_lossy())) {
        for set in &sets {
            log(&format!("RGG: {} on one {} scene, {} generations", model.display(), set.name, eval.generations));
            let name = model_name(&model.display().to_string());
            let g = grasp_generations(&plan(model, "viewpoint", set), eval.generations)?;
            if let Some((px, w, h)) = &g.picture {
                let file = eval.out.join(format!("q-{name}-{}.png", set.name));
                write_rgb8(&file, *w, *h, px).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
            }
            rgg.push((name, set.name, repeatability(&g.picks)));
        }
    }
    let text = report(&rows, &rgg, &eval.command, &csv);
    std::fs::write(&md, &text).with_context(|| format!("{}: cannot write", md.display()))?;
    success_chart(&rows, &eval.out.join("success.png"))?;
    Ok(ClosedLoopReport {
        text,
        report: md,
        csv,
        trials: rows.len(),
        minutes: started.elapsed().as_secs_f64() / 60.0,
        trial_minutes,
        simulated_minutes,
    })
}
