//! One training step: which variables train at a stage, the trainable network, Adam over it,
//! and the gradients (candle's autodiff, or the CPU fast path's own backward pass).

use std::collections::{BTreeMap, HashMap};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use ugrasp_data::TrainingSample;
use ugrasp_model::{Config, Gradients, Nhwc, Outputs, Tape, UgNet, Value};

use crate::adam::Adam;
use crate::loss::{background_loss, main_loss, stage_loss, BatchTensors, Loss};
use crate::options::{candle, TrainError, TrainOptions};
use crate::stage::Stage;

/// Whether a variable trains at this stage: the background step trains only the background
/// module; the main step everything else plus the module's last decoder layer.
pub fn trains(name: &str, stage: Stage) -> bool {
    let in_background = name.starts_with("background.");
    match stage {
        Stage::Background => in_background,
        Stage::Main => !in_background || name.starts_with("background.dec.2."),
    }
}

/// The network over fresh variables holding `tensors` (for training; `VarMap` holds the variables).
pub fn trainable(config: &Config, tensors: &HashMap<String, Tensor>) -> Result<(VarMap, UgNet), TrainError> {
    let varmap = VarMap::new();
    {
        let mut data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
        for (name, t) in tensors {
            data.insert(name.clone(), Var::from_tensor(t).map_err(candle(name))?);
        }
    }
    let device = tensors.values().next().map_or(Device::Cpu, |t| t.device().clone());
    let net = network(&varmap, config, &device)?;
    Ok((varmap, net))
}

/// Adam over the variables that train at the options' stage, in name order.
pub fn optimizer(varmap: &VarMap, options: &TrainOptions) -> Result<Adam, TrainError> {
    let mut vars: Vec<(String, Var)> = {
        let data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
        data.iter().filter(|(k, _)| trains(k, options.stage)).map(|(k, v)| (k.clone(), v.clone())).collect()
    };
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    Adam::new(vars, options.adam).map_err(candle("optimizer"))
}

/// One training step on a batch: forward, loss, backward and Adam (on the CPU by the fast
/// path's own backward pass, elsewhere by candle's autodiff); `net` is rebuilt over the
/// updated variables. Returns the batch's loss.
pub fn step(
    net: &mut UgNet,
    varmap: &VarMap,
    adam: &mut Adam,
    samples: &[TrainingSample],
    options: &TrainOptions,
    device: &Device,
) -> Result<Loss, TrainError> {
    let t = BatchTensors::new(samples, device).map_err(candle("batch"))?;
    let loss = if device.is_cpu() {
        let (loss, grads) = fast_gradients(net, samples, &t, options).map_err(candle("backward"))?;
        adam.step(&grads).map_err(candle("optimizer"))?;
        loss
    } else {
        let out = net.forward(&t.rgb, &t.depth, &t.confidence).map_err(candle("forward"))?;
        let loss = stage_loss(options.stage, &out, &t, &options.lambdas).map_err(candle("loss"))?;
        adam.backward_step(&loss.total).map_err(candle("backward"))?;
        loss
    };
    // The fast path packs its own copy of the weights: repacked from the updated variables.
    *net = network(varmap, &options.model, device)?;
    Ok(loss)
}

/// `options` with the model's width head the one its width term trains, so that the saved
/// model tells perception how to read it (a checkpoint from before the field reads the same).
pub(crate) fn with_width_head(options: &TrainOptions) -> TrainOptions {
    let model = Config { width_head: options.lambdas.width_region.head(), ..options.model.clone() };
    TrainOptions { model, ..options.clone() }
}

/// The network over the variables of `varmap` (as they are now).
pub(crate) fn network(varmap: &VarMap, config: &Config, device: &Device) -> Result<UgNet, TrainError> {
    UgNet::new(config, VarBuilder::from_varmap(varmap, DType::F32, device)).map_err(candle("building the network"))
}

/// The loss of a batch and its gradients by the fast path: each sample's forward pass recorded
/// on a tape, candle's autodiff of the loss with respect to the stacked outputs, then each
/// tape's backward pass from its share of that gradient, summed over the batch.
pub fn fast_gradients(
    net: &UgNet,
    samples: &[TrainingSample],
    t: &BatchTensors,
    options: &TrainOptions,
) -> candle_core::Result<(Loss, BTreeMap<String, Tensor>)> {
    if samples.is_empty() {
        return Err(candle_core::Error::Msg("a batch of no samples".into()));
    }
    let stage = options.stage;
    let layer_trains = |layer: &str| trains(&format!("{layer}."), stage);
    let mut runs = Vec::with_capacity(samples.len());
    for s in samples {
        let mut tape = Tape::new(layer_trains);
        let [rgb, depth, conf] = s.input.nhwc().map(|m| tape.input(m));
        let outputs: Vec<(&str, Value)> = if stage == Stage::Background {
            // The pretraining step needs the module alone.
            let mask = net.run_background(&mut tape, &rgb, &depth)?;
            vec![("mask", mask.ok_or_else(|| candle_core::Error::Msg("this variant has no background module".into()))?)]
        } else {
            net.run(&mut tape, &rgb, &depth, &conf)?.named().into_iter().map(|(k, v)| (k, *v)).collect()
        };
        runs.push((tape, outputs));
    }
    // Each output stacked over the batch as a variable of its own: candle differentiates the
    // loss with respect to the outputs only.
    let device = Device::Cpu;
    let names: Vec<&str> = runs[0].1.iter().map(|(k, _)| *k).collect();
    let mut vars = Vec::with_capacity(names.len());
    for (i, name) in names.iter().enumerate() {
        let mut data = Vec::new();
        let mut size = 0;
        for (tape, outputs) in &runs {
            let map = tape.get(outputs[i].1);
            size = map.h;
            data.extend_from_slice(&map.data);
        }
        vars.push((*name, Var::from_vec(data, (runs.len(), 1, size, size), &device)?));
    }
    let output = |name: &str| vars.iter().find(|(k, _)| *k == name).map(|(_, v)| v.as_tensor().clone());
    let need = |name: &str| output(name).ok_or_else(|| candle_core::Error::Msg(format!("no `{name}` output")));
    let loss = match stage {
        Stage::Background => background_loss(&need("mask")?, t)?,
        Stage::Main => {
            let out = Outputs {
                q: need("q")?,
                cos: need("cos")?,
                sin: need("sin")?,
                width: need("width")?,
                depth: need("depth")?,
                mask: output("mask"),
            };
            main_loss(&out, t, &options.lambdas)?
        }
    };
    let store = loss.total.backward()?;
    let mut grads = Gradients::new();
    for (k, (tape, outputs)) in runs.into_iter().enumerate() {
        let mut seeds = Vec::new();
        for ((_, value), (_, var)) in outputs.iter().zip(&vars) {
            if let Some(g) = store.get(var.as_tensor()) {
                let n = g.dim(2)?;
                let data = g.get(k)?.flatten_all()?.to_vec1::<f32>()?;
                seeds.push((*value, Nhwc { h: n, w: n, c: 1, data }));
            }
        }
        tape.backward(seeds, &mut grads)?;
    }
    Ok((loss, grads.into_tensors(1.0, &device)?))
}

pub(crate) fn snapshot(varmap: &VarMap) -> Result<HashMap<String, Tensor>, TrainError> {
    let data = varmap.data().lock().map_err(|_| TrainError::Options("variable store poisoned".into()))?;
    data.iter().map(|(k, v)| Ok((k.clone(), v.as_tensor().copy().map_err(candle(k))?))).collect()
}
