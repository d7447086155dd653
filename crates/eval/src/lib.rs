//! Evaluation: models scored on datasets (`score`: the paper's rectangle metric and grasp
//! trials on the sample's own scene), closed-loop grasp trials in the simulated world through
//! the live graph (`closed_loop`, `run_trials`), their statistics (SR, RGR, PT, RGG, the sign
//! test), the reports and charts they make, and the results document's sections (`results`).
//! Offline replay of a recording through the nodes' cores, compared with what they published,
//! is here too (`offline`).
//!
//! ```no_run
//! # fn f() -> anyhow::Result<()> {
//! use ugrasp_eval::{score, DatasetEval, Samples};
//! let eval = DatasetEval {
//!     data: "data/heldout".into(),
//!     models: vec!["models/full.safetensors".into()],
//!     samples: Samples::All,
//!     post: ugrasp_model::PostParams::default(),
//!     max: None,
//!     figures: None,
//!     figures_max: 0,
//!     csv: None,
//!     device: "cpu".into(),
//! };
//! let report = score(&eval, &mut |_, _, _| {}, &mut |w| eprintln!("{w}"))?;
//! println!("{}", report.text());
//! # Ok(()) }
//! ```

mod agreement;
mod closed_loop;
mod dataset;
pub mod offline;
mod report;
pub mod results;
mod stats;
mod trials;

pub use agreement::{agreement, AgreementReport, AgreementRun, Table, Tried};
pub use closed_loop::{closed_loop, ClosedLoopEval, ClosedLoopReport};
pub use dataset::{score, DatasetEval, DatasetReport, FamilyRow, Row, Samples};
pub use report::{failure_cause, outputs, report, success_chart, write_rows, FAILURE_CAUSES};
pub use stats::{figures, quantile, repeatability, sign_test, Figures, Outcomes, Paired, Repeatability};
pub use trials::{grasp_generations, model_name, run_trials, Generations, TestSet, TrialPlan, TrialRow, TEST_SETS};
