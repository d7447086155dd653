//! Training UG-Net V3 as the paper does: `Stage::Background` pretrains the background module on
//! object masks; `Stage::Main` loads it, freezes it but for its last decoder layer, and trains
//! the rest on L = L_depth + L_grasp. Adam without decay, batch 4, 20 epochs and the 80/20 split
//! by default; a checkpoint each epoch (weights and Adam's moments) that `resume` continues
//! from exactly; validation each epoch by the rectangle metric; a CSV log.
//!
//! Gradients come from candle's autodiff through the network's candle layers (the reference
//! path; `ugrasp_model::max_pool2` and `upsample2` stand in for candle's two operations whose
//! backward is wrong in 0.11).
//!
//! Use: `ugrasp train` builds `TrainOptions` from its flags and calls [`train`] with a dataset,
//! the run's folder and a progress callback; [`evaluate`] scores a network the same way on any
//! samples (`ugrasp eval` calls it).

pub mod adam;
pub mod loss;
pub mod plot;

mod evaluate;
mod files;
mod options;
mod run;
mod stage;
mod step;

pub use adam::{Adam, AdamConfig, LrSchedule};
pub use evaluate::{evaluate, Evaluation, Scored, TopGrasp};
pub use files::RunFiles;
pub use loss::{
    background_loss, depth_loss, main_loss, stage_loss, AngleWeighting, BatchTensors, Lambdas, Loss, WidthRegion,
};
pub use options::{EpochLog, Event, Progress, TrainError, TrainOptions};
pub use run::train;
pub use stage::Stage;
pub use step::{fast_gradients, optimizer, step, trainable, trains};
