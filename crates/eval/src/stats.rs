//! The statistics of an evaluation: the paper's SR, RGR and PT of a run's trials, RGG's spread
//! of grasps over fresh sensor noise, quantiles, and the exact sign test that compares two
//! models sample by sample.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::trials::TrialRow;

/// The figures of one run (a model, a pose option, a set).
#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    /// Trials run.
    pub trials: usize,
    /// Held.
    pub held: usize,
    /// SR: held / trials.
    pub sr: f64,
    /// RGR: trials whose chosen grasp had Q > 0.5 and held, / trials.
    pub rgr: f64,
    /// PT median (s).
    pub pt_median_s: Option<f64>,
    /// PT 90th percentile (s).
    pub pt_p90_s: Option<f64>,
}

/// The value at quantile `q` (nearest rank) of `values`.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

/// SR, RGR and PT of a run's rows.
pub fn figures(rows: &[TrialRow]) -> Figures {
    let trials = rows.len();
    let held = rows.iter().filter(|r| r.success).count();
    let reliable = rows.iter().filter(|r| r.success && r.quality.is_some_and(|q| q > 0.5)).count();
    let pt: Vec<f64> = rows.iter().filter_map(|r| r.perception_s).collect();
    let share = |n: usize| if trials == 0 { 0.0 } else { n as f64 / trials as f64 };
    Figures {
        trials,
        held,
        sr: share(held),
        rgr: share(reliable),
        pt_median_s: quantile(&pt, 0.5),
        pt_p90_s: quantile(&pt, 0.9),
    }
}

/// RGG: how far the top grasp of one static observation moves over fresh draws of the depth
/// sensor's noise (holes and axial noise; the color image and the arm stay still).
#[derive(Debug, Clone, Serialize)]
pub struct Repeatability {
    /// Draws (grasp generations).
    pub generations: usize,
    /// Of those, the ones that gave a grasp.
    pub found: usize,
    /// Mean squared distance of the grasp centre from its mean (px² of the 640×480 image):
    /// the RGG figure.
    pub position_var_px2: f64,
    /// Circular standard deviation of the grasp angle (deg), on the doubled angle so that
    /// ±90° are one.
    pub angle_std_deg: f64,
}

/// The spread of `picks` (centre u, v in px and angle in rad; `None` where no grasp came).
pub fn repeatability(picks: &[Option<(f64, f64, f64)>]) -> Repeatability {
    let found: Vec<(f64, f64, f64)> = picks.iter().flatten().copied().collect();
    let n = found.len().max(1) as f64;
    let (mu, mv) = (found.iter().map(|p| p.0).sum::<f64>() / n, found.iter().map(|p| p.1).sum::<f64>() / n);
    let position_var_px2 = found.iter().map(|p| (p.0 - mu).powi(2) + (p.1 - mv).powi(2)).sum::<f64>() / n;
    let (c, s) = (
        found.iter().map(|p| (2.0 * p.2).cos()).sum::<f64>() / n,
        found.iter().map(|p| (2.0 * p.2).sin()).sum::<f64>() / n,
    );
    let r = c.hypot(s).clamp(1e-12, 1.0);
    // `abs`: at r = 1 the product is -0.0, which would print as "-0.0°".
    let angle_std_deg = ((-2.0 * r.ln()).abs().sqrt() / 2.0).to_degrees();
    Repeatability { generations: picks.len(), found: found.len(), position_var_px2, angle_std_deg }
}

/// Each scored sample's outcome by name: (rectangle hit, trial held where tried).
pub type Outcomes = BTreeMap<String, (bool, Option<bool>)>;

/// Two models on the same samples: what the second gains and loses against the first, by
/// rectangles and by trials, each with the exact two-sided sign test's p (how often chance
/// alone would split the changed samples at least this unevenly).
#[derive(Debug, Clone, Serialize)]
pub struct Paired {
    /// The model compared against (the first).
    pub against: String,
    /// Samples both scored.
    pub samples: usize,
    /// Rectangle hits this model has and the first has not.
    pub rect_gained: usize,
    /// Rectangle hits the first has and this model has not.
    pub rect_lost: usize,
    /// The sign test's p on the rectangle changes.
    pub rect_p: f64,
    /// Trials this model holds and the first does not.
    pub trials_gained: usize,
    /// Trials the first holds and this model does not.
    pub trials_lost: usize,
    /// The sign test's p on the trial changes.
    pub trials_p: f64,
}

impl Paired {
    /// `outcomes` against `first`'s, sample by sample.
    pub fn new(against: &str, first: &Outcomes, outcomes: &Outcomes) -> Self {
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
pub fn sign_test(a: usize, b: usize) -> f64 {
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
