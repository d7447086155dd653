//! `ugrasp synth` (a synthetic dataset from the simulated world) and `ugrasp label` (the paper's
//! labels of any dataset, with overlays to look at).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use ugrasp_data::{codec, label_objects, overlay, LoadSummary, ObjectLabel};
use ugrasp_sim::synth::{generate, Family, SynthConfig, SynthReport};
use ugrasp_sim::WorldRanges;

/// A progress bar with rate and time left (drawn only on a terminal).
pub fn progress_bar(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    let style = ProgressStyle::with_template(&format!(
        "{what} {{wide_bar}} {{pos}}/{{len}} [{{elapsed_precise}} < {{eta_precise}}, {{per_sec}}] {{msg}}"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.enable_steady_tick(Duration::from_millis(250));
    bar
}

/// A progress bar per stage of a long run (an epoch, a model): a stage's first report makes its
/// bar and clears the previous stage's.
#[derive(Debug, Default)]
pub struct StageBars(Option<(String, ProgressBar)>);

impl StageBars {
    /// The bar of `stage`, `total` steps long.
    pub fn bar(&mut self, stage: &str, total: usize) -> &ProgressBar {
        if self.0.as_ref().is_none_or(|(s, _)| s != stage) {
            self.finish();
            self.0 = Some((stage.to_owned(), progress_bar(total, stage)));
        }
        &self.0.as_ref().expect("the stage's bar was just made").1
    }

    /// Clears the current stage's bar.
    pub fn finish(&mut self) {
        if let Some((_, b)) = self.0.take() {
            b.finish_and_clear();
        }
    }
}

/// Render a synthetic dataset with the simulated world's scenes, ray caster and SR300 model.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Samples to make.
    #[arg(long, default_value_t = 2000)]
    pub n: usize,
    /// Seed: the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (created; files in it are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Object families, comma-separated: adversarial, household, bottles (the paper's), shapes
    /// (hulls, superquadrics, capsules, extrusions), tools, hollow (mugs, bowls), meshes (the
    /// world file's `objects.meshes`).
    #[arg(long, value_delimiter = ',', default_value = "adversarial,household,bottles")]
    pub families: Vec<String>,
    /// Fewest and most objects per scene.
    #[arg(long, num_args = 2, value_names = ["FEWEST", "MOST"], default_values_t = [1, 4])]
    pub objects: Vec<usize>,
    /// Share of samples seen from the side (elevations from --side-elevations).
    #[arg(long, default_value_t = 0.25)]
    pub side_share: f64,
    /// Side-view elevations above the table (deg; top-down is 90).
    #[arg(long, value_delimiter = ',', default_value = "0,22.5,45")]
    pub side_elevations: Vec<f64>,
    /// A randomized world's ranges (e.g. `config/world/randomized.toml`): each view's camera,
    /// lights, table, object appearances, colour pipeline and depth model drawn from them.
    /// Without it, the fixed world (the live world's look).
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// Threads (0: every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

impl SynthArgs {
    /// The generator settings these arguments give.
    pub fn config(&self) -> anyhow::Result<SynthConfig> {
        let families = self.families.iter().map(|f| Family::parse(f.trim())).collect::<Result<Vec<_>, _>>();
        let world = self.world.as_deref().map(WorldRanges::from_file).transpose().context("--world")?;
        for refused in world.iter().flat_map(|w| &w.objects.refused) {
            eprintln!("warning: {refused}; going on without it");
        }
        let config = SynthConfig {
            families: families.map_err(anyhow::Error::msg).context("--families")?,
            objects: [self.objects[0], self.objects[1]],
            side_share: self.side_share,
            side_elevations_deg: self.side_elevations.clone(),
            world,
            ..SynthConfig::default()
        };
        config.validate().map_err(anyhow::Error::msg)?;
        Ok(config)
    }

    /// Runs the generator.
    pub fn execute(self) -> anyhow::Result<()> {
        let config = self.config()?;
        let camera = ugrasp_robot::Camera::shipped()?;
        let threads = if self.threads == 0 { cores() } else { self.threads };
        let bar = progress_bar(self.n, "synth");
        let started = Instant::now();
        let (report, _) = generate(&config, &camera, self.n, self.seed, &self.out, threads, &|_| bar.inc(1))
            .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        let secs = started.elapsed().as_secs_f64();
        println!(
            "{} samples in {} ({:.1} s, {:.1} samples/s on {threads} threads), seed {}",
            self.n,
            self.out.display(),
            secs,
            self.n as f64 / secs,
            self.seed
        );
        print_report(&report);
        Ok(())
    }
}

/// Logical cores.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Prints the judge's verdict on the labels, per family.
pub fn print_report(report: &SynthReport) {
    // A side or straight-down view is named by its elevation, a pitched one by its bucket.
    let view = |v: &str| if v.parse::<f64>().is_ok() { format!("{v}°") } else { v.to_owned() };
    println!("views (elevation deg or pitch: samples): {:?}", report.views);
    for (factor, values) in report.factors.iter().filter(|(_, values)| values.len() > 1) {
        let counts: Vec<String> = values.iter().map(|(v, n)| format!("{v} {n}")).collect();
        println!("  {factor}: {}", counts.join(", "));
    }
    println!("ground-truth rectangles per sample: {:.1}", report.rects_per_sample);
    println!("label grasps the judge says hold, per family:");
    for (name, f) in &report.families {
        println!(
            "  {name:<12} {:>5} of {:>5} ({:>5.1} %)  [{} samples; sampled grasps accepted {} of {}]",
            f.labels_hold,
            f.labels,
            100.0 * f.hold_share,
            f.samples,
            f.sampled_accepted,
            f.sampled_tried
        );
        let views: Vec<String> = f
            .by_view
            .iter()
            .map(|(v, [n, held])| {
                format!("{}: {held}/{n} ({:.0} %)", view(v), 100.0 * *held as f64 / (*n).max(1) as f64)
            })
            .collect();
        println!("  {:<12} by view: {}", "", views.join(", "));
        let reach: Vec<String> = f
            .by_view
            .iter()
            .map(|(v, [n, _])| {
                let held = f.reach_by_view.get(v).copied().unwrap_or(0);
                format!("{}: {held}/{n} ({:.0} %)", view(v), 100.0 * held as f64 / (*n).max(1) as f64)
            })
            .collect();
        println!(
            "  {:<12} labels on what the fingers reach: {} of {} hold; by view: {}",
            "",
            f.reach_labels_hold,
            f.labels,
            reach.join(", ")
        );
        if !f.failures.is_empty() {
            let why: Vec<String> = f.failures.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!("  {:<12} failures: {}", "", why.join(", "));
        }
    }
}

/// Label a dataset with the paper's rule (or on what the fingers reach) and draw each sample's labels.
#[derive(Debug, Args)]
pub struct LabelArgs {
    /// The dataset folder (ours, Cornell or Jacquard; found by its files).
    pub dataset: PathBuf,
    /// Output folder: `labels.jsonl`, `summary.json`, and an overlay PNG per sample.
    #[arg(long)]
    pub out: PathBuf,
    /// Only the first N samples.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Also write each sample's Q, angle and width maps as PNGs.
    #[arg(long)]
    pub maps: bool,
    /// Objects smaller than this are not labelled (px).
    #[arg(long, default_value_t = 30)]
    pub min_area: usize,
    /// Label what the fingers reach below each object's top (`ugrasp train --labels reach`),
    /// not the whole silhouette; needs the noise-free depth `ugrasp synth` writes.
    #[arg(long)]
    pub reach: bool,
}

#[derive(Serialize)]
struct LabelLine<'a> {
    sample: &'a str,
    labels: &'a [ObjectLabel],
}

#[derive(Serialize)]
struct LabelSummary {
    dataset: String,
    format: &'static str,
    samples: usize,
    objects_labelled: usize,
    #[serde(flatten)]
    load: LoadSummary,
}

fn file_stem(name: &str) -> String {
    name.replace(['/', '\\'], "_")
}

impl LabelArgs {
    /// Labels every sample.
    pub fn execute(self) -> anyhow::Result<()> {
        let dataset = ugrasp_data::open(&self.dataset)?;
        std::fs::create_dir_all(&self.out).with_context(|| format!("{}: cannot create", self.out.display()))?;
        let n = self.limit.unwrap_or(usize::MAX).min(dataset.len());
        let bar = progress_bar(n, "label");
        let mut lines = String::new();
        let mut load = LoadSummary::default();
        let mut objects = 0;
        for i in 0..n {
            bar.inc(1);
            let sample = match dataset.load(i) {
                Ok(s) => s,
                Err(e) => {
                    bar.suspend(|| eprintln!("skipped {}: {e}", e.sample));
                    load.skipped.push(e.to_string());
                    continue;
                }
            };
            let labels = match (&sample.mask, &sample.ideal_depth) {
                (Some(mask), Some(depth)) if self.reach => {
                    let (w, h) = (sample.width, sample.height);
                    ugrasp_data::label_objects_within_reach(
                        mask,
                        depth,
                        w,
                        h,
                        ugrasp_data::finger_reach_m(),
                        self.min_area,
                    )
                }
                (Some(_), None) if self.reach => {
                    let reason = format!("{}: no noise-free depth (ideal_depth) for --reach", sample.name);
                    bar.suspend(|| eprintln!("skipped {reason}"));
                    load.skipped.push(reason);
                    continue;
                }
                (Some(mask), _) => label_objects(mask, sample.width, sample.height, self.min_area),
                (None, _) => Vec::new(),
            };
            load.read += 1;
            objects += labels.len();
            lines.push_str(&serde_json::to_string(&LabelLine { sample: &sample.name, labels: &labels })?);
            lines.push('\n');
            let stem = file_stem(&sample.name);
            let picture = overlay::draw(&sample, &labels);
            codec::write_rgb8(&self.out.join(format!("{stem}_overlay.png")), sample.width, sample.height, &picture)
                .map_err(anyhow::Error::msg)?;
            if self.maps {
                write_maps(&self.out, &stem, &sample, &labels).map_err(anyhow::Error::msg)?;
            }
        }
        bar.finish_and_clear();
        std::fs::write(self.out.join("labels.jsonl"), lines)?;
        let summary = LabelSummary {
            dataset: self.dataset.display().to_string(),
            format: dataset.format(),
            samples: n,
            objects_labelled: objects,
            load,
        };
        std::fs::write(self.out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
        println!(
            "{} ({}): {}, {} objects labelled; overlays and labels.jsonl in {}",
            self.dataset.display(),
            dataset.format(),
            summary.load,
            objects,
            self.out.display()
        );
        for reason in &summary.load.skipped {
            println!("  skipped: {reason}");
        }
        Ok(())
    }
}

/// Q (0/255), angle ([−90°, 90°) over 0…255) and opening (px, 16-bit) maps at the sample's size.
fn write_maps(out: &Path, stem: &str, sample: &ugrasp_data::Sample, labels: &[ObjectLabel]) -> Result<(), String> {
    let windows: Vec<_> = labels.iter().map(|l| l.window()).collect();
    let (w, h) = (sample.width, sample.height);
    // Openings up to this many pixels fit the map's [0, 1].
    const SCALE: f64 = 4096.0;
    let maps = ugrasp_data::grasp_maps(&windows, w, h, SCALE);
    let q: Vec<u8> = maps.q.iter().map(|&v| (v * 255.0) as u8).collect();
    let angle: Vec<u8> = maps
        .sin
        .iter()
        .zip(&maps.cos)
        .zip(&maps.q)
        .map(|((&s, &c), &q)| {
            if q == 0.0 {
                return 0;
            }
            let a = 0.5 * f64::from(s).atan2(f64::from(c));
            (((a + std::f64::consts::FRAC_PI_2) / std::f64::consts::PI) * 255.0).round() as u8
        })
        .collect();
    codec::write_gray8(&out.join(format!("{stem}_q.png")), w, h, &q)?;
    codec::write_gray8(&out.join(format!("{stem}_angle.png")), w, h, &angle)?;
    // Openings in pixels as a 16-bit PNG (one step a pixel).
    let opening: Vec<f32> = maps.opening.iter().map(|&o| o * SCALE as f32).collect();
    codec::write_depth_png(&out.join(format!("{stem}_width.png")), w, h, &opening, 1.0)
}
