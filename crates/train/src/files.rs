//! A run's files in its folder: weights, checkpoints (written beside and renamed), the CSV log
//! and its curves.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::options::{file_err, EpochLog, TrainError, TrainOptions};
use crate::plot;

/// The checkpoint's bookkeeping, beside its tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct CheckpointInfo {
    pub(crate) options: TrainOptions,
    pub(crate) epochs_done: usize,
    pub(crate) adam_steps: u64,
    pub(crate) log: Vec<EpochLog>,
}

/// The files of a run in its folder.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// The folder.
    pub dir: PathBuf,
}

impl RunFiles {
    /// The trained weights (`model.json` beside them).
    pub fn model(&self) -> PathBuf {
        self.dir.join("model.safetensors")
    }
    /// The weights at the end of epoch `n` (from 1; `epoch-N.json` beside them), kept for
    /// averaging the last epochs (`ugrasp model average`).
    pub fn epoch(&self, n: usize) -> PathBuf {
        self.dir.join(format!("epoch-{n}.safetensors"))
    }
    /// The weights of the epoch with the best validation so far (`best.json` beside them).
    pub fn best(&self) -> PathBuf {
        self.dir.join("best.safetensors")
    }
    /// The checkpoint's tensors: weights `w.NAME`, Adam's `m.NAME`, `v.NAME`.
    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint.safetensors")
    }
    /// The checkpoint's bookkeeping.
    pub fn checkpoint_info(&self) -> PathBuf {
        self.dir.join("checkpoint.json")
    }
    /// One line per epoch.
    pub fn log_csv(&self) -> PathBuf {
        self.dir.join("log.csv")
    }
    /// The curves.
    pub fn plot(&self) -> PathBuf {
        self.dir.join("losses.png")
    }
}

pub(crate) fn save_checkpoint(
    files: &RunFiles,
    weights: &HashMap<String, Tensor>,
    adam: &Adam,
    info: &CheckpointInfo,
) -> Result<(), TrainError> {
    let mut all: HashMap<String, Tensor> = weights.iter().map(|(k, t)| (format!("w.{k}"), t.clone())).collect();
    all.extend(adam.state());
    // Written beside and renamed, so that a run killed while saving keeps its last checkpoint.
    let tmp = files.dir.join("checkpoint.safetensors.partial");
    candle_core::safetensors::save(&all, &tmp).map_err(|e| file_err(&tmp, e))?;
    std::fs::rename(&tmp, files.checkpoint()).map_err(|e| file_err(&files.checkpoint(), e))?;
    let text = serde_json::to_string_pretty(info).map_err(|e| file_err(&files.checkpoint_info(), e))?;
    std::fs::write(files.checkpoint_info(), text).map_err(|e| file_err(&files.checkpoint_info(), e))
}

/// The run's CSV log and its curves.
pub(crate) fn write_report(files: &RunFiles, options: &TrainOptions, log: &[EpochLog]) -> Result<(), TrainError> {
    write_csv(&files.log_csv(), log)?;
    let title = format!("{} ({:?} stage)", options.model.variant.name(), options.stage).to_lowercase();
    plot::write(log, &title, &files.plot()).map_err(|e| file_err(&files.plot(), e))
}

pub(crate) fn write_csv(path: &Path, log: &[EpochLog]) -> Result<(), TrainError> {
    let mut text = String::from("epoch,train_loss");
    for (n, _) in log.first().map_or(&[][..], |l| &l.terms[..]) {
        text.push(',');
        text.push_str(n);
    }
    text.push_str(",val_loss,val_accuracy,samples_per_s,seconds,lr,skipped\n");
    for l in log {
        text.push_str(&format!("{},{:.6}", l.epoch, l.train_loss));
        for (_, v) in &l.terms {
            text.push_str(&format!(",{v:.6}"));
        }
        let acc = l.val_accuracy.map_or(String::new(), |a| format!("{a:.4}"));
        text.push_str(&format!(
            ",{:.6},{acc},{:.2},{:.1},{:.3e},{}\n",
            l.val_loss,
            l.samples_per_s,
            l.seconds,
            l.lr,
            l.skipped.len()
        ));
    }
    std::fs::write(path, text).map_err(|e| file_err(path, e))
}
