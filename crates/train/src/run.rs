//! The training loop: epochs of batches, validation, a checkpoint each epoch, exact resume.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use ugrasp_data::training::{batches, split};
use ugrasp_data::{Dataset, LabelRule, LoaderConfig};
use ugrasp_model::{Config, PostParams, Variant};

use crate::evaluate::evaluate;
use crate::files::{save_checkpoint, write_report, CheckpointInfo, RunFiles};
use crate::options::{candle, file_err, EpochLog, Event, Progress, TrainError, TrainOptions};
use crate::stage::Stage;
use crate::step::{optimizer, snapshot, step, trainable, with_width_head};

/// Trains on `dataset` into `dir` (created): `model.safetensors`, `checkpoint.*`, `log.csv`.
/// With `resume`, continues the checkpoint in `dir` (the options must match it).
pub fn train(
    dataset: Arc<dyn Dataset>,
    options: &TrainOptions,
    dir: &Path,
    resume: bool,
    device: &Device,
    progress: &mut dyn FnMut(Event<'_>),
) -> Result<Vec<EpochLog>, TrainError> {
    let options = &with_width_head(options);
    let files = RunFiles { dir: dir.into() };
    std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
    if options.batch == 0 || options.epochs == 0 {
        return Err(TrainError::Options("batch and epochs must be at least 1".into()));
    }
    let config = &options.model;
    if options.stage == Stage::Background && !matches!(config.variant, Variant::Background | Variant::Full) {
        return Err(TrainError::Options(format!("the {} variant has no background module", config.variant.name())));
    }
    let extra = options
        .train_also
        .iter()
        .map(|path| {
            ugrasp_data::open(path).map(Arc::from).map_err(|e| TrainError::Options(format!("--train-also: {e}")))
        })
        .collect::<Result<Vec<Arc<dyn Dataset>>, _>>()?;
    // Held and reach labels need what only some datasets record: a dataset without it fails
    // here, once, rather than as every sample skipped. Judged on the first sample that reads (a
    // bad one is the loader's to skip, not a reason to stop).
    if options.labels != LabelRule::Paper {
        for set in std::iter::once(&dataset).chain(&extra) {
            let Some(first) = (0..set.len()).find_map(|i| set.load(i).ok()) else { continue };
            let rule = options.labels;
            let lacks = match rule {
                LabelRule::Held => first.rect_held.is_none().then_some("no grasp trials of its rectangles (rect_held)"),
                LabelRule::PaperOrReach | LabelRule::ReachOrPaper => {
                    (first.mask.is_none() || first.ideal_depth.is_none() || first.rect_held.is_none())
                        .then_some("no object masks, no noise-free depth (ideal_depth) or no grasp trials (rect_held)")
                }
                _ => (first.mask.is_none() || first.ideal_depth.is_none())
                    .then_some("no object masks or no noise-free depth (ideal_depth)"),
            };
            if let Some(what) = lacks {
                return Err(TrainError::Options(format!(
                    "--labels {}: {} ({}) has {what}; train with --labels paper, or make the data with `ugrasp synth`",
                    rule.flag(),
                    set.root().display(),
                    set.format()
                )));
            }
        }
    }
    // Initial weights: the checkpoint's, or seeded random ones with the pretrained module.
    let (tensors, mut info, adam_state) = if resume {
        let text =
            std::fs::read_to_string(files.checkpoint_info()).map_err(|e| file_err(&files.checkpoint_info(), e))?;
        let info: CheckpointInfo = serde_json::from_str(&text).map_err(|e| file_err(&files.checkpoint_info(), e))?;
        // The schedule may be lengthened; everything else must be the run's own.
        let same = TrainOptions { epochs: 0, ..with_width_head(&info.options) }
            == TrainOptions { epochs: 0, ..options.clone() };
        if !same {
            return Err(TrainError::Options(format!(
                "{}: the checkpoint was made with other options; resume with the same ones (only --epochs may change)",
                files.checkpoint_info().display()
            )));
        }
        let all =
            candle_core::safetensors::load(files.checkpoint(), device).map_err(|e| file_err(&files.checkpoint(), e))?;
        let weights = all.iter().filter_map(|(k, t)| Some((k.strip_prefix("w.")?.to_owned(), t.clone()))).collect();
        let adam_state: HashMap<String, Tensor> =
            all.into_iter().filter(|(k, _)| k.starts_with("m.") || k.starts_with("v.")).collect();
        (weights, CheckpointInfo { options: options.clone(), ..info }, Some(adam_state))
    } else {
        let mut w = ugrasp_model::random_weights(config, options.seed, device)
            .map_err(|e| TrainError::Options(e.to_string()))?;
        if let Some(path) = &options.init {
            let net = ugrasp_model::load(path, device).map_err(|e| file_err(path, e))?;
            // The network is fully convolutional: its weights fit any input size, so a run may
            // start from a model trained at another one.
            // Nor need its width head be the one this run trains.
            let comparable = Config { input_size: config.input_size, width_head: config.width_head, ..net.config };
            if comparable != *config {
                return Err(file_err(path, format!("is a {:?}, not the {:?} being trained", net.config, config)));
            }
            // `load` checked every name and shape against the network.
            for (k, t) in candle_core::safetensors::load(path, device).map_err(|e| file_err(path, e))? {
                w.insert(k, t.to_dtype(DType::F32).map_err(candle("initial weights"))?);
            }
        }
        if let Some(path) = &options.background {
            let pre = candle_core::safetensors::load(path, device).map_err(|e| file_err(path, e))?;
            let mut found = 0;
            for (k, t) in pre {
                if k.starts_with("background.") && w.contains_key(&k) {
                    w.insert(k, t.to_dtype(DType::F32).map_err(candle("background weights"))?);
                    found += 1;
                }
            }
            if found == 0 {
                return Err(file_err(path, "holds no background-module weights"));
            }
        }
        (w, CheckpointInfo { options: options.clone(), epochs_done: 0, adam_steps: 0, log: Vec::new() }, None)
    };
    let (varmap, mut net) = trainable(config, &tensors)?;
    drop(tensors);
    let mut adam = optimizer(&varmap, options)?;
    if let Some(state) = adam_state {
        adam.restore(&state, info.adam_steps).map_err(|e| file_err(&files.checkpoint(), e))?;
    }

    let parts = split(dataset.as_ref(), options.train_fraction, options.split_by, options.seed);
    let mut val = parts.val.clone();
    if let Some(m) = options.max_val {
        val.truncate(m);
    }
    // The split's samples keep their indices; the other datasets' follow them, all training.
    let mut train_indices = parts.train.clone();
    let dataset: Arc<dyn Dataset> = if extra.is_empty() {
        dataset
    } else {
        let first = dataset.len();
        let joined = ugrasp_data::Joined::new(std::iter::once(dataset).chain(extra).collect());
        train_indices.extend(first..joined.len());
        Arc::new(joined)
    };
    if train_indices.is_empty() {
        return Err(TrainError::Options(format!("no training sample in {} samples", dataset.len())));
    }
    let loader = LoaderConfig {
        batch: options.batch,
        size: config.input_size,
        width_scale_px: config.width_scale_px,
        augment: options.augment,
        labels: options.labels,
        seed: options.seed,
        workers: options.workers,
        ..LoaderConfig::default()
    };
    let batches_per_epoch = train_indices.len().div_ceil(options.batch);
    // The schedule counts the optimizer's steps, which a checkpoint keeps: a resumed run takes
    // the rates it would have taken (a grown --epochs stretches the rest of the curve).
    let run_steps = (options.epochs * batches_per_epoch) as u64;
    let first_epoch = info.epochs_done + 1;
    for epoch in first_epoch..=options.epochs {
        let started = Instant::now();
        let (mut sum, mut count, mut seen) = (0.0f64, 0usize, 0usize);
        let mut term_sums: Vec<(String, f64)> = Vec::new();
        let mut skipped = Vec::new();
        for (k, batch) in batches(dataset.clone(), &train_indices, loader, epoch as u64).into_iter().enumerate() {
            skipped.extend(batch.skipped.iter().map(|e| e.to_string()));
            if batch.samples.is_empty() {
                continue;
            }
            adam.config.lr = options.lr_schedule.at(options.adam.lr, adam.steps, run_steps);
            let loss = step(&mut net, &varmap, &mut adam, &batch.samples, options, device)?;
            let value = loss.total.to_scalar::<f32>().map_err(candle("loss"))?;
            sum += f64::from(value) * batch.samples.len() as f64;
            count += batch.samples.len();
            seen += batch.samples.len();
            if term_sums.is_empty() {
                term_sums = loss.terms.iter().map(|(n, _)| ((*n).to_owned(), 0.0)).collect();
            }
            for ((_, s), (_, v)) in term_sums.iter_mut().zip(&loss.terms) {
                *s += f64::from(*v) * batch.samples.len() as f64;
            }
            progress(Event::Batch(Progress {
                epoch,
                batch: k + 1,
                batches: batches_per_epoch,
                loss: value,
                samples_per_s: seen as f64 / started.elapsed().as_secs_f64().max(1e-9),
            }));
        }
        let train_seconds = started.elapsed().as_secs_f64();
        let weights = snapshot(&varmap)?;
        let validation = evaluate(
            &net,
            dataset.as_ref(),
            &val,
            options.stage,
            &options.lambdas,
            options.labels,
            &PostParams::default(),
            device,
            &mut |_| {},
            &mut |_| {},
        )?;
        skipped.extend(validation.skipped.iter().cloned());
        let (val_loss, val_accuracy) = (validation.loss, validation.accuracy());
        let log = EpochLog {
            epoch,
            train_loss: sum / count.max(1) as f64,
            terms: term_sums.into_iter().map(|(n, s)| (n, s / count.max(1) as f64)).collect(),
            val_loss,
            val_accuracy,
            samples_per_s: count as f64 / train_seconds.max(1e-9),
            seconds: started.elapsed().as_secs_f64(),
            lr: adam.config.lr,
            skipped,
        };
        progress(Event::Epoch(&log));
        info.log.push(log);
        info.epochs_done = epoch;
        info.adam_steps = adam.steps;
        save_checkpoint(&files, &weights, &adam, &info)?;
        ugrasp_model::save(&files.model(), config, &weights).map_err(|e| file_err(&files.model(), e))?;
        let each = files.epoch(epoch);
        ugrasp_model::save(&each, config, &weights).map_err(|e| file_err(&each, e))?;
        // The best epoch so far by validation (accuracy, else loss) is kept beside the last.
        let log = info.log.last().expect("just pushed");
        let score = log.val_accuracy.unwrap_or(-log.val_loss);
        let best_so_far = info.log[..info.log.len() - 1].iter().all(|l| l.val_accuracy.unwrap_or(-l.val_loss) < score);
        if best_so_far {
            ugrasp_model::save(&files.best(), config, &weights).map_err(|e| file_err(&files.best(), e))?;
        }
        write_report(&files, options, &info.log)?;
    }
    if first_epoch > options.epochs {
        // A finished run resumed: nothing to train, its log and curves written again.
        write_report(&files, options, &info.log)?;
    }
    Ok(info.log)
}
