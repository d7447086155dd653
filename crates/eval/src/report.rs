//! The closed-loop report: the markdown tables (per run, the paper's Table I and Table II, why
//! grasps failed), the success chart and the trials' CSV.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::agreement::Table;
use crate::stats::{figures, Repeatability};
use crate::trials::TrialRow;

/// The kind of an object from its scene name (`box_2` → `box`).
fn kind_of(object: &str) -> &str {
    object.rsplit_once('_').map_or(object, |(k, _)| k)
}

/// The paper's Table I laid out for this run: a row per model and pose option, SR (RGR) per
/// set, RGG per set, PT over all the model's trials. Empty for fewer than two models.
fn ablation_table(rows: &[TrialRow], rgg: &[(String, &'static str, Repeatability)]) -> String {
    let models = first_seen(rows, |r| r.model.clone());
    if models.len() < 2 {
        return String::new();
    }
    let sets = first_seen(rows, |r| r.set);
    let mut out = String::from(
        "\n## Table I: the ablation\n\nSR (RGR) per set, a row per model and pose option, on the same scenes; RGG \
         (px²) of each set's static observation; PT median over all the model's trials. The paper's Table I \
         compares the same variants (baseline, +confidence net, +background module, full) on its adversarial \
         set.\n\n| model | pose |",
    );
    for set in &sets {
        out.push_str(&format!(" {set} |"));
    }
    for set in &sets {
        out.push_str(&format!(" RGG {set} |"));
    }
    out.push_str(" PT median |\n|---|---|");
    out.push_str(&"---|".repeat(2 * sets.len() + 1));
    out.push('\n');
    for (model, orientation) in first_seen(rows, |r| (r.model.clone(), r.orientation.clone())) {
        out.push_str(&format!("| {model} | {orientation} |"));
        for set in &sets {
            let of: Vec<TrialRow> = rows
                .iter()
                .filter(|r| r.model == model && r.orientation == orientation && r.set == *set)
                .cloned()
                .collect();
            let cell = if of.is_empty() {
                "–".to_owned()
            } else {
                let f = figures(&of);
                format!("{} ({})", pct(f.sr), pct(f.rgr))
            };
            out.push_str(&format!(" {cell} |"));
        }
        for set in &sets {
            let cell = rgg
                .iter()
                .find(|(m, s, _)| *m == model && s == set)
                .filter(|(_, _, r)| r.found > 0)
                .map_or("–".to_owned(), |(_, _, r)| format!("{:.2}", r.position_var_px2));
            out.push_str(&format!(" {cell} |"));
        }
        let all: Vec<TrialRow> =
            rows.iter().filter(|r| r.model == model && r.orientation == orientation).cloned().collect();
        out.push_str(&format!(" {} |\n", ms(figures(&all).pt_median_s)));
    }
    out
}

/// The distinct keys of `rows`, in the order they first appear.
fn first_seen<K: PartialEq>(rows: &[TrialRow], key: impl Fn(&TrialRow) -> K) -> Vec<K> {
    let mut keys = Vec::new();
    for r in rows {
        let k = key(r);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys
}

/// A bar chart of the success rate per object kind, a bar per model and pose option (PNG).
pub fn success_chart(rows: &[TrialRow], file: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    ugrasp_train::plot::fonts();
    let mut kinds: Vec<&str> = rows.iter().filter(|r| !r.object.is_empty()).map(|r| kind_of(&r.object)).collect();
    kinds.sort_unstable();
    kinds.dedup();
    let runs = first_seen(rows, |r| (r.model.clone(), r.orientation.clone()));
    let (w, h) = (900u32, 420u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: drawing: {e}", file.display());
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let per = runs.len() + 1;
        let slots = (kinds.len() * per).max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption("grasps held per object kind", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..slots, 0f64..105f64)
            .map_err(|e| err(&e))?;
        let kind_names = kinds.clone();
        let centre = runs.len() / 2;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(kinds.len().max(1) * per + 1)
            .x_label_formatter(&|x| {
                let slot = x.round() as usize;
                if slot % per == centre {
                    kind_names.get(slot / per).map_or(String::new(), |k| (*k).to_owned())
                } else {
                    String::new()
                }
            })
            .y_desc("held (%)")
            .draw()
            .map_err(|e| err(&e))?;
        for (ri, (model, orientation)) in runs.iter().enumerate() {
            let colour = Palette99::pick(ri).to_rgba();
            let bars: Vec<Rectangle<(f64, f64)>> = kinds
                .iter()
                .enumerate()
                .filter_map(|(ki, kind)| {
                    let of: Vec<&TrialRow> = rows
                        .iter()
                        .filter(|r| &r.model == model && &r.orientation == orientation && kind_of(&r.object) == *kind)
                        .collect();
                    if of.is_empty() {
                        return None;
                    }
                    let sr = 100.0 * of.iter().filter(|r| r.success).count() as f64 / of.len() as f64;
                    let x = (ki * per + ri) as f64;
                    Some(Rectangle::new([(x + 0.1, 0.0), (x + 0.9, sr)], colour.filled()))
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(|e| err(&e))?
                .label(format!("{model} ({orientation})"))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    ugrasp_data::codec::write_rgb8(file, w as usize, h as usize, &buf)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
}

/// Writes `rows` to `file` as CSV, a header from their fields.
pub fn write_rows<R: Serialize>(file: &Path, rows: &[R]) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(file).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    for r in rows {
        w.serialize(r).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    }
    w.flush().map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok(())
}

/// A share as a percentage.
fn pct(x: f64) -> String {
    format!("{:.0} %", 100.0 * x)
}

/// Seconds as milliseconds, or a dash.
fn ms(x: Option<f64>) -> String {
    x.map_or("–".into(), |s| format!("{:.0} ms", s * 1e3))
}

/// The paper's Table II (adversarial set), quoted as published: method, SR, RGR, planning time.
const PUBLISHED: [(&str, &str, &str, &str); 4] = [
    ("GQ-CNN (published)", "80 %", "43 %", "800 ms (GTX 1080)"),
    ("GG-CNN (published)", "84 ± 8 %", "–", "19 ms (GTX 1070)"),
    ("UG-Net V3 baseline (published)", "79 ± 2 %", "80 ± 1 %", "28 ms (GTX 1080 Ti)"),
    ("UG-Net V3 best (published)", "95 ± 1 %", "97 ± 1 %", "32 ms (GTX 1080 Ti)"),
];

/// The markdown report: per run (model × pose option × set) SR, RGR and PT, per model and set
/// the RGG, with the command and the trials' file.
pub fn report(rows: &[TrialRow], rgg: &[(String, &'static str, Repeatability)], command: &str, csv: &Path) -> String {
    let runs = first_seen(rows, |r| (r.model.clone(), r.orientation.clone(), r.set));
    let run_figures = |model: &str, orientation: &str, set: &str| {
        let of: Vec<TrialRow> =
            rows.iter().filter(|r| r.model == model && r.orientation == orientation && r.set == set).cloned().collect();
        figures(&of)
    };
    let mut out = String::new();
    out.push_str("# Closed-loop evaluation\n\n");
    out.push_str(&format!("Command: `{command}`. Every trial: `{}`.\n\n", csv.display()));
    out.push_str(
        "Each trial is a fresh scene of one object of the set at a random pose, tried once, on simulated time \
         with the world holding time while each frame is planned on. SR: held / trials. RGR: trials whose chosen \
         grasp had Q > 0.5 and held / trials. PT: raw frame received → grasp output (wall clock), median and \
         90th percentile.\n\n",
    );
    out.push_str(
        "| model | pose | set | trials | SR | RGR | PT median | PT p90 |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (model, orientation, set) in &runs {
        let f = run_figures(model, orientation, set);
        out.push_str(&format!(
            "| {model} | {orientation} | {set} | {} | {} ({}/{}) | {} | {} | {} |\n",
            f.trials,
            pct(f.sr),
            f.held,
            f.trials,
            pct(f.rgr),
            ms(f.pt_median_s),
            ms(f.pt_p90_s)
        ));
    }
    out.push_str(&ablation_table(rows, rgg));
    out.push_str(&failure_table(rows));
    out.push_str(&verdict_table(rows));
    if !rgg.is_empty() {
        out.push_str(
            "\n## RGG: repeatability of one static observation\n\nThe top grasp of one scene of the set, seen from the \
             observation pose, over fresh draws of the depth sensor's noise: the mean squared distance of its centre \
             from their mean (px² of the 640×480 image; the paper's RGG), and the angle's circular standard deviation.\n\n\
             | model | set | generations | with a grasp | RGG (px²) | angle σ |\n|---|---|---|---|---|---|\n",
        );
        for (model, set, r) in rgg {
            let (rgg, sigma) = if r.found == 0 {
                ("–".to_owned(), "–".to_owned())
            } else {
                (format!("{:.2}", r.position_var_px2), format!("{:.1}°", r.angle_std_deg))
            };
            out.push_str(&format!("| {model} | {set} | {} | {} | {rgg} | {sigma} |\n", r.generations, r.found));
        }
    }
    out.push_str("\n## Against the paper's Table II (adversarial set)\n\n");
    out.push_str(
        "The published figures are the paper's, on real objects and a real arm; ours are this implementation's \
                  in its simulated world, on the CPU this ran on.\n\n",
    );
    out.push_str("| method | SR | RGR | PT |\n|---|---|---|---|\n");
    for (method, sr, rgr, pt) in PUBLISHED {
        out.push_str(&format!("| {method} | {sr} | {rgr} | {pt} |\n"));
    }
    for (model, orientation, set) in runs.iter().filter(|r| r.2 == "adversarial") {
        let f = run_figures(model, orientation, set);
        out.push_str(&format!(
            "| ugrasp {model} ({orientation}, {} trials) | {} | {} | {} median |\n",
            f.trials,
            pct(f.sr),
            pct(f.rgr),
            ms(f.pt_median_s)
        ));
    }
    out
}

/// Why a trial failed, from its reason (the world's judge and the grasp loop word each cause
/// one way): the causes in the order the report lists them.
pub const FAILURE_CAUSES: [(&str, &str); 12] = [
    ("slipped out of the fingers", "slipped out during the lift or the shake"),
    ("but rose only", "stayed between the fingers, not lifted"),
    ("closed on nothing", "closed on nothing"),
    ("slips: a contact is", "slipped (a contact outside the friction cone)"),
    ("on the way down", "the fingers hit something on the way down"),
    ("wide along the closing line", "wider than the opening"),
    ("crosses no object", "closed on nothing"),
    ("close on two objects", "closed on two objects"),
    ("could be planned", "no candidate could be planned"),
    ("no candidates", "no candidate could be planned"),
    ("without a grasp outcome", "the arm refused or aborted the trajectory"),
    ("timed out", "timed out"),
];

/// The cause of a failed trial's `reason` ([`FAILURE_CAUSES`]), "other" if none fits.
pub fn failure_cause(reason: &str) -> &'static str {
    FAILURE_CAUSES.iter().find(|(pattern, _)| reason.contains(pattern)).map_or("other", |(_, cause)| cause)
}

/// The table of why grasps failed: a row per model and pose option, a column per cause seen.
fn failure_table(rows: &[TrialRow]) -> String {
    let failed: Vec<&TrialRow> = rows.iter().filter(|r| !r.success).collect();
    if failed.is_empty() {
        return String::new();
    }
    let mut causes: Vec<&'static str> = Vec::new();
    for (_, cause) in FAILURE_CAUSES.iter().copied().chain(std::iter::once(("", "other"))) {
        if !causes.contains(&cause) && failed.iter().any(|r| failure_cause(&r.reason) == cause) {
            causes.push(cause);
        }
    }
    let mut out = String::from(
        "\n## Why grasps failed\n\nFailed trials by cause (the judge's or the loop's reason; every reason is in the CSV), \
         over all sets.\n\n| model | pose | failed |",
    );
    for c in &causes {
        out.push_str(&format!(" {c} |"));
    }
    out.push_str(&format!("\n|---|---|---|{}\n", "---|".repeat(causes.len())));
    for (model, orientation) in first_seen(rows, |r| (r.model.clone(), r.orientation.clone())) {
        let of: Vec<&&TrialRow> = failed.iter().filter(|r| r.model == model && r.orientation == orientation).collect();
        out.push_str(&format!("| {model} | {orientation} | {} |", of.len()));
        for c in &causes {
            out.push_str(&format!(" {} |", of.iter().filter(|r| failure_cause(&r.reason) == *c).count()));
        }
        out.push('\n');
    }
    out
}

/// Where physics decided, the geometric judge's verdict on the same trials beside it: a row per
/// model and pose option.
fn verdict_table(rows: &[TrialRow]) -> String {
    if rows.iter().all(|r| r.judge_success.is_none()) {
        return String::new();
    }
    let mut out = String::from(
        "\n## Physics and the geometric judge\n\nThe trials physics decided, with the judge's verdict on the same \
         attempt (the judge at the close, physics after the lift and a shake; both the project's own models).\n\n\
         | model | pose | trials | both hold | physics only | judge only | neither | agreement |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for (model, orientation) in first_seen(rows, |r| (r.model.clone(), r.orientation.clone())) {
        let mut t = Table::default();
        for r in rows.iter().filter(|r| r.model == model && r.orientation == orientation) {
            if let Some(judge) = r.judge_success {
                t.add(judge, r.success);
            }
        }
        out.push_str(&format!(
            "| {model} | {orientation} | {} | {} | {} | {} | {} | {} |\n",
            t.total(),
            t.both,
            t.physics_only,
            t.judge_only,
            t.neither,
            pct(t.agreement())
        ));
    }
    out
}

/// Where the evaluation writes: `DIR/trials.csv`, `DIR/report.md`.
pub fn outputs(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join("trials.csv"), dir.join("report.md"))
}
