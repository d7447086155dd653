//! Weights: safetensors with stable tensor names, a JSON file with the variant's
//! configuration, checks that name the tensor and both shapes, and deterministic random
//! weights for running before a trained model ships.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

use crate::ugnet::{Config, UgNet};

/// Why weights could not be loaded or saved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// A tensor the network needs is not in the file.
    #[error("{file}: tensor '{name}' is missing (the network needs shape {expected:?})")]
    Missing {
        /// The weights file.
        file: String,
        /// Tensor name.
        name: String,
        /// Its shape in the network.
        expected: Vec<usize>,
    },
    /// A tensor in the file that the network does not have.
    #[error("{file}: tensor '{name}' (shape {found:?}) is not part of a {variant} network")]
    Unexpected {
        /// The weights file.
        file: String,
        /// Tensor name.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The configured variant.
        variant: String,
    },
    /// A tensor whose shape differs from the network's.
    #[error("{file}: tensor '{name}' has shape {found:?}, the network needs {expected:?}")]
    ShapeMismatch {
        /// The weights file.
        file: String,
        /// Tensor name.
        name: String,
        /// Shape the network needs.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// The configuration file is missing or wrong.
    #[error("{file}: {reason}")]
    Config {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// candle failed.
    #[error("{context}: {source}")]
    Candle {
        /// What was being done.
        context: String,
        /// candle's error.
        source: candle_core::Error,
    },
}

fn candle(context: impl Into<String>) -> impl FnOnce(candle_core::Error) -> WeightsError {
    let context = context.into();
    move |source| WeightsError::Candle { context, source }
}

/// The name and shape of every tensor a network of `config` has.
pub fn expected_shapes(config: &Config) -> Result<BTreeMap<String, Vec<usize>>, WeightsError> {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    UgNet::new(config, vb).map_err(candle("building the network"))?;
    let data =
        varmap.data().lock().map_err(|_| WeightsError::Config { file: "varmap".into(), reason: "poisoned".into() })?;
    Ok(data.iter().map(|(name, var)| (name.clone(), var.dims().to_vec())).collect())
}

/// Deterministic random weights: He-uniform convolution weights, small uniform biases, drawn
/// from a fixed-seed generator in tensor-name order, so every run gets the same network.
pub fn random_weights(config: &Config, seed: u64, device: &Device) -> Result<HashMap<String, Tensor>, WeightsError> {
    let mut state = seed;
    let mut uniform = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f32 / (1u64 << 53) as f32 * 2.0 - 1.0
    };
    let mut out = HashMap::new();
    for (name, shape) in expected_shapes(config)? {
        let n: usize = shape.iter().product();
        let bound = if shape.len() == 4 {
            // Conv weights are [out, in, k, k], transposed conv weights [in, out, k, k].
            let fan_in = if name.contains(".up.") { shape[0] } else { shape[1] * shape[2] * shape[3] };
            (6.0 / fan_in as f32).sqrt()
        } else {
            0.01
        };
        let values: Vec<f32> = (0..n).map(|_| uniform() * bound).collect();
        let t = Tensor::from_vec(values, shape.as_slice(), device).map_err(candle(format!("tensor {name}")))?;
        out.insert(name, t);
    }
    Ok(out)
}

/// Builds the network from named tensors after checking every name and shape against it.
pub fn build(
    config: &Config,
    tensors: HashMap<String, Tensor>,
    file: &str,
    device: &Device,
) -> Result<UgNet, WeightsError> {
    let expected = expected_shapes(config)?;
    for (name, shape) in &expected {
        match tensors.get(name) {
            None => {
                return Err(WeightsError::Missing { file: file.into(), name: name.clone(), expected: shape.clone() })
            }
            Some(t) if t.dims() != shape.as_slice() => {
                return Err(WeightsError::ShapeMismatch {
                    file: file.into(),
                    name: name.clone(),
                    expected: shape.clone(),
                    found: t.dims().to_vec(),
                })
            }
            Some(_) => {}
        }
    }
    let mut unexpected: Vec<(&String, &Tensor)> = tensors.iter().filter(|(n, _)| !expected.contains_key(*n)).collect();
    unexpected.sort_by_key(|(n, _)| n.as_str());
    if let Some((name, t)) = unexpected.first() {
        return Err(WeightsError::Unexpected {
            file: file.into(),
            name: (*name).clone(),
            found: t.dims().to_vec(),
            variant: config.variant.name().into(),
        });
    }
    let vb = VarBuilder::from_tensors(tensors, DType::F32, device);
    UgNet::new(config, vb).map_err(candle(format!("building the network from {file}")))
}

/// The model perception loads unless told otherwise (repository-relative, see [`find_file`]).
pub const DEFAULT_MODEL: &str = "models/full.safetensors";

/// A file by a repository-relative path: as given (absolute, or from the working directory),
/// else under the nearest ancestor of the working directory or of the running program that
/// has it — so that `models/full.safetensors` is found from a crate's tests and by
/// `target/release/ugrasp` started elsewhere. `None` if nowhere.
pub fn find_file(path: &Path) -> Option<PathBuf> {
    if path.is_file() {
        return Some(path.to_path_buf());
    }
    if path.is_absolute() {
        return None;
    }
    let starts = [std::env::current_dir().ok(), std::env::current_exe().ok()];
    starts.into_iter().flatten().find_map(|start| start.ancestors().map(|a| a.join(path)).find(|p| p.is_file()))
}

/// The configuration file that goes with a weights file: `model.safetensors` → `model.json`.
pub fn config_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// Saves tensors as safetensors and the configuration as JSON beside them.
pub fn save(weights: &Path, config: &Config, tensors: &HashMap<String, Tensor>) -> Result<(), WeightsError> {
    candle_core::safetensors::save(tensors, weights).map_err(candle(format!("writing {}", weights.display())))?;
    let cfg = config_path(weights);
    let text = serde_json::to_string_pretty(config)
        .map_err(|e| WeightsError::Config { file: cfg.display().to_string(), reason: e.to_string() })?;
    std::fs::write(&cfg, text + "\n")
        .map_err(|e| WeightsError::Config { file: cfg.display().to_string(), reason: e.to_string() })
}

/// Loads a network from a weights file and the configuration beside it.
pub fn load(weights: &Path, device: &Device) -> Result<UgNet, WeightsError> {
    let cfg_path = config_path(weights);
    let cfg_file = cfg_path.display().to_string();
    let text = std::fs::read_to_string(&cfg_path)
        .map_err(|e| WeightsError::Config { file: cfg_file.clone(), reason: e.to_string() })?;
    let config: Config =
        serde_json::from_str(&text).map_err(|e| WeightsError::Config { file: cfg_file, reason: e.to_string() })?;
    let file = weights.display().to_string();
    let tensors = candle_core::safetensors::load(weights, device).map_err(candle(format!("reading {file}")))?;
    build(&config, tensors, &file, device)
}
