//! A cycle's report, and the summary over many.

/// The stages of a cycle, in order.
pub const STAGES: [&str; 6] = ["move", "observe", "perceive", "plan", "execute", "total"];

/// One cycle's result.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleReport {
    /// Cycle number, from 1.
    pub attempt: u32,
    /// The object was held after the lift.
    pub success: bool,
    /// The object closed on, if any.
    pub object: String,
    /// Why it held or not.
    pub reason: String,
    /// Seconds in each of [`STAGES`]; `None` where the cycle did not get there.
    pub stages: [Option<f64>; 6],
    /// The candidate the planner chose, where a plan was made.
    pub chosen: Option<ugrasp_msgs::GraspCandidate>,
    /// Where physics decided: the geometric judge's verdict and reason, recorded beside it.
    pub judge: Option<(bool, String)>,
}

impl CycleReport {
    /// One line for people.
    pub fn line(&self, of: u32) -> String {
        let verdict = if self.success { "HELD  " } else { "FAILED" };
        let times: Vec<String> = STAGES
            .iter()
            .zip(&self.stages)
            .filter_map(|(name, t)| t.map(|t| format!("{name} {}", seconds(t))))
            .collect();
        let object = if self.object.is_empty() { String::new() } else { format!(" {}", self.object) };
        // The judge is named only where it says otherwise: its reason explains the difference.
        let judge = match &self.judge {
            Some((held, why)) if *held != self.success => {
                format!(" (the judge: {}: {why})", if *held { "would hold" } else { "would fail" })
            }
            _ => String::new(),
        };
        format!("attempt {}/{of}: {verdict}{object}: {}{judge} [{}]", self.attempt, self.reason, times.join(", "))
    }
}

/// The success rate and each stage's median over the reports, as lines for people.
pub fn summary(reports: &[CycleReport]) -> Vec<String> {
    let held = reports.iter().filter(|r| r.success).count();
    let rate = if reports.is_empty() { 0.0 } else { 100.0 * held as f64 / reports.len() as f64 };
    let mut lines = vec![format!("success rate: {held}/{} ({rate:.0} %)", reports.len())];
    let judged: Vec<bool> = reports.iter().filter_map(|r| r.judge.as_ref().map(|(held, _)| *held)).collect();
    if !judged.is_empty() {
        let agree = reports.iter().filter(|r| r.judge.as_ref().is_some_and(|(held, _)| *held == r.success)).count();
        let judge_held = judged.iter().filter(|h| **h).count();
        lines.push(format!(
            "  physics decided; the geometric judge agrees on {agree}/{} (it would hold {judge_held})",
            judged.len()
        ));
    }
    for (i, name) in STAGES.iter().enumerate() {
        let mut times: Vec<f64> = reports.iter().filter_map(|r| r.stages[i]).collect();
        if times.is_empty() {
            continue;
        }
        times.sort_by(f64::total_cmp);
        let median = times[times.len() / 2];
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        let max = times[times.len() - 1];
        lines.push(format!(
            "  {name:<8} median {:>8}  mean {:>8}  max {:>8}  (n {})",
            seconds(median),
            seconds(mean),
            seconds(max),
            times.len()
        ));
    }
    lines
}

/// A duration for people: milliseconds below a second.
pub fn seconds(t: f64) -> String {
    if t < 1.0 {
        format!("{:.0} ms", t * 1e3)
    } else {
        format!("{t:.2} s")
    }
}
