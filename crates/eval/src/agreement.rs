//! The engine against the geometric judge: grasps from the generator's labels (good and bad, as
//! the generator tried them) and perturbations of them, each tried by both verdicts on the
//! scene the label was drawn on, settled in the engine first; the agreement table and what
//! each costs.
//!
//! Both are the project's own models of a grasp (the engine's contact mechanics, the judge's
//! friction cone): agreement says how far they tell the same story, not which is right.

use std::time::Instant;

use serde::Serialize;
use ugrasp_data::GraspRect;
use ugrasp_robot::{Camera, ImageGrasp, SplitMix};
use ugrasp_sim::synth::{synthesize_with, SynthConfig};
use ugrasp_sim::{Gripper, Physics, PhysicsConfig};

/// What the agreement run tries.
#[derive(Debug, Clone)]
pub struct AgreementRun {
    /// Samples of the generator (top-down and side views, as `ugrasp synth` draws them).
    pub samples: usize,
    /// The generator's seed.
    pub seed: u64,
    /// Label rectangles tried per sample at most (each also perturbed once).
    pub per_sample: usize,
    /// The generator's settings.
    pub synth: SynthConfig,
    /// The engine's.
    pub physics: PhysicsConfig,
}

/// One grasp tried by both.
#[derive(Debug, Clone, Serialize)]
pub struct Tried {
    /// The sample.
    pub sample: usize,
    /// `label` (as the generator drew it) or `perturbed`.
    pub source: &'static str,
    /// The judge's verdict.
    pub judge: bool,
    /// The engine's.
    pub physics: bool,
    /// The judge's reason.
    pub judge_reason: String,
    /// The engine's reason.
    pub physics_reason: String,
}

/// The four cells of the agreement table.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Table {
    /// Both say it holds.
    pub both: usize,
    /// Only the engine.
    pub physics_only: usize,
    /// Only the judge.
    pub judge_only: usize,
    /// Neither.
    pub neither: usize,
}

impl Table {
    /// Counts a pair of verdicts.
    pub fn add(&mut self, judge: bool, physics: bool) {
        match (judge, physics) {
            (true, true) => self.both += 1,
            (false, true) => self.physics_only += 1,
            (true, false) => self.judge_only += 1,
            (false, false) => self.neither += 1,
        }
    }

    /// Grasps counted.
    pub fn total(&self) -> usize {
        self.both + self.physics_only + self.judge_only + self.neither
    }

    /// Share of grasps on which both agree.
    pub fn agreement(&self) -> f64 {
        (self.both + self.neither) as f64 / self.total().max(1) as f64
    }

    /// Cohen's kappa: agreement beyond what the two verdicts' rates give by chance.
    pub fn kappa(&self) -> f64 {
        let n = self.total().max(1) as f64;
        let judge = (self.both + self.judge_only) as f64 / n;
        let physics = (self.both + self.physics_only) as f64 / n;
        let chance = judge * physics + (1.0 - judge) * (1.0 - physics);
        if chance >= 1.0 {
            return 1.0;
        }
        (self.agreement() - chance) / (1.0 - chance)
    }
}

/// The run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct AgreementReport {
    /// Every grasp tried.
    pub table: Table,
    /// The label grasps only.
    pub labels: Table,
    /// The perturbed ones only.
    pub perturbed: Table,
    /// Mean time of one judge verdict (ms).
    pub judge_ms: f64,
    /// Mean time of one engine trial: settle, approach, close, lift and shake (ms).
    pub physics_ms: f64,
    /// Each grasp.
    pub tried: Vec<Tried>,
}

impl AgreementReport {
    /// The table as markdown.
    pub fn markdown(&self) -> String {
        let row = |name: &str, t: &Table| {
            format!(
                "| {name} | {} | {} | {} | {} | {} | {:.1} % | {:.2} |\n",
                t.total(),
                t.both,
                t.physics_only,
                t.judge_only,
                t.neither,
                100.0 * t.agreement(),
                t.kappa()
            )
        };
        let mut s = String::from(
            "| grasps | n | both hold | physics only | judge only | neither | agreement | κ |\n|---|---|---|---|---|---|---|---|\n",
        );
        s += &row("labels", &self.labels);
        s += &row("perturbed", &self.perturbed);
        s += &row("all", &self.table);
        s += &format!(
            "\nOne verdict costs {:.1} ms with the judge and {:.0} ms in the engine (settling, approach, close, lift, shake).\n",
            self.judge_ms, self.physics_ms
        );
        s
    }
}

/// The image grasp of a rectangle at the ideal depth under its centre, if there is depth there.
fn image_grasp(rect: &GraspRect, ideal: &[f32], width: usize, camera: &Camera) -> Option<ImageGrasp> {
    let (u, v) = (rect.x.round() as isize, rect.y.round() as isize);
    let inside = u >= 0 && v >= 0 && (u as usize) < width && (v as usize) < ideal.len() / width;
    let z = if inside { f64::from(ideal[v as usize * width + u as usize]) } else { 0.0 };
    (z > 0.0).then(|| ImageGrasp {
        u: rect.x,
        v: rect.y,
        depth_m: z,
        angle: rect.angle,
        width_m: rect.width * z / camera.fx,
    })
}

/// Tries the run's grasps with both verdicts; `progress(done, total)` after each sample.
pub fn agreement(
    run: &AgreementRun,
    camera: &Camera,
    progress: &mut dyn FnMut(usize, usize),
) -> anyhow::Result<AgreementReport> {
    run.physics.validate()?;
    let mut tried = Vec::new();
    let (mut judge_s, mut physics_s) = (0.0, 0.0);
    for i in 0..run.samples {
        // The scene settled in the engine first (as the live world settles each scene), then
        // rendered and labelled: both verdicts see the objects where they rest.
        let mut view = None;
        let made = synthesize_with(&run.synth, camera, run.seed, i, |v| {
            Physics::new(&mut v.scene, &Gripper::default(), &run.physics)?;
            view = Some(v.clone());
            Ok(())
        })?;
        let view = view.expect("the view was drawn");
        let sample = &made.sample;
        let ideal = sample.ideal_depth.as_deref().unwrap_or_default();
        // An even spread of the sample's rectangles, good and bad, up to `per_sample`.
        let n = sample.rects.len();
        let step = n.div_ceil(run.per_sample.max(1)).max(1);
        let mut rng = SplitMix(run.seed ^ (i as u64).wrapping_mul(0x2545_F491_4F6C_DD1D));
        for k in (0..n).step_by(step) {
            let rect = sample.rects[k];
            let perturbed = GraspRect {
                x: rect.x + 6.0 * rng.normal(),
                y: rect.y + 6.0 * rng.normal(),
                angle: rect.angle + 0.35 * rng.normal(),
                width: rect.width * rng.range(0.8, 1.2),
                ..rect
            };
            for (source, r) in [("label", rect), ("perturbed", perturbed)] {
                let Some(g) = image_grasp(&r, ideal, sample.width, &view.camera) else { continue };
                let t0 = Instant::now();
                let j = view.judge(&g);
                let t1 = Instant::now();
                let o = view.try_in_engine(&g, &run.physics)?;
                let t2 = Instant::now();
                judge_s += (t1 - t0).as_secs_f64();
                physics_s += (t2 - t1).as_secs_f64();
                tried.push(Tried {
                    sample: i,
                    source,
                    judge: j.held.is_some(),
                    physics: o.success,
                    judge_reason: j.reason,
                    physics_reason: o.reason,
                });
            }
        }
        progress(i + 1, run.samples);
    }
    let mut report = AgreementReport {
        table: Table::default(),
        labels: Table::default(),
        perturbed: Table::default(),
        judge_ms: 1e3 * judge_s / tried.len().max(1) as f64,
        physics_ms: 1e3 * physics_s / tried.len().max(1) as f64,
        tried: Vec::new(),
    };
    for t in &tried {
        report.table.add(t.judge, t.physics);
        let part = if t.source == "label" { &mut report.labels } else { &mut report.perturbed };
        part.add(t.judge, t.physics);
    }
    report.tried = tried;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_counts_each_cell_and_kappa_tells_agreement_from_chance() {
        let mut t = Table::default();
        for (j, p) in [(true, true), (true, true), (false, false), (true, false), (false, true), (false, false)] {
            t.add(j, p);
        }
        assert_eq!(t, Table { both: 2, physics_only: 1, judge_only: 1, neither: 2 });
        assert!((t.agreement() - 4.0 / 6.0).abs() < 1e-12);
        // Both say "holds" half the time: chance agreement 0.5, so κ = (2/3 − 1/2) / (1/2).
        assert!((t.kappa() - 1.0 / 3.0).abs() < 1e-12);
        let opposite = Table { both: 0, physics_only: 5, judge_only: 5, neither: 0 };
        assert!(opposite.kappa() < -0.99);
    }
}
