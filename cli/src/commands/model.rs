//! `ugrasp model …`: what the networks are.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use clap::{Args, Subcommand};
use ugrasp_model::{Config, UgNet, Variant};

/// Inspect the UG-Net V3 variants.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// What to show.
    #[command(subcommand)]
    pub what: ModelCommand,
}

/// The model subcommands.
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Parameters, size in MB and GFLOP per 336×336 frame of every variant.
    Info {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Store trained weights for shipping: checked against their network, in 16-bit floats
    /// (loaded back as 32-bit), with the configuration beside them.
    Pack {
        /// A trained model (`ugrasp train`'s model.safetensors, model.json beside it).
        #[arg(long)]
        from: PathBuf,
        /// Where to write it (`NAME.safetensors`; `NAME.json` beside it).
        #[arg(long)]
        to: PathBuf,
        /// f16 (half the size), bf16 or f32.
        #[arg(long, default_value = "f16")]
        dtype: String,
    },
    /// Average the weights of models of one configuration (e.g. a run's last epochs,
    /// `epoch-N.safetensors`: stochastic weight averaging), written as 32-bit floats.
    Average {
        /// The models, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        from: Vec<PathBuf>,
        /// Where to write the mean (`NAME.safetensors`; `NAME.json` beside it).
        #[arg(long)]
        to: PathBuf,
    },
}

impl ModelArgs {
    /// Runs the command.
    pub fn execute(self) -> anyhow::Result<()> {
        let json = match self.what {
            ModelCommand::Info { json } => json,
            ModelCommand::Pack { from, to, dtype } => return pack(&from, &to, &dtype),
            ModelCommand::Average { from, to } => return average(&from, &to),
        };
        let mut rows = Vec::new();
        for variant in Variant::ALL {
            let config = Config::paper(variant);
            let net =
                UgNet::new(&config, candle_nn::VarBuilder::zeros(candle_core::DType::F32, &candle_core::Device::Cpu))?;
            let params = net.parameter_count();
            rows.push(serde_json::json!({
                "variant": variant.name(),
                "parameters": params,
                "size_mb": params as f64 * 4.0 / 1e6,
                "gflop_per_frame": net.flops(config.input_size, config.input_size) / 1e9,
                "input": format!("{0}×{0}", config.input_size),
            }));
        }
        if json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
            return Ok(());
        }
        println!("{:<12} {:>12} {:>10} {:>16}", "VARIANT", "PARAMETERS", "SIZE", "GFLOP/FRAME");
        for r in &rows {
            println!(
                "{:<12} {:>12} {:>7.1} MB {:>16.1}",
                r["variant"].as_str().unwrap_or(""),
                r["parameters"],
                r["size_mb"].as_f64().unwrap_or(0.0),
                r["gflop_per_frame"].as_f64().unwrap_or(0.0)
            );
        }
        println!("(float32, 336×336 input; the paper reports 19.6 MB for the full model; see docs/model.md)");
        Ok(())
    }
}

/// Writes the mean of models of one configuration (each checked against its network) as 32-bit
/// floats with that configuration.
fn average(from: &[PathBuf], to: &Path) -> anyhow::Result<()> {
    let mut config: Option<(Config, &Path)> = None;
    let mut sum: std::collections::HashMap<String, candle_core::Tensor> = std::collections::HashMap::new();
    for path in from {
        // Loading checks every tensor against the network of its configuration.
        let net = ugrasp_model::load(path, &Device::Cpu)?;
        match &config {
            None => config = Some((net.config.clone(), path)),
            Some((first, first_path)) => anyhow::ensure!(
                *first == net.config,
                "{}: its configuration {:?} is not {}'s {:?}; only models of one configuration average",
                path.display(),
                net.config,
                first_path.display(),
                first
            ),
        }
        for (name, t) in candle_core::safetensors::load(path, &Device::Cpu)? {
            let t = t.to_dtype(DType::F32)?;
            let total = match sum.remove(&name) {
                Some(s) => (s + t)?,
                None => t,
            };
            sum.insert(name, total);
        }
    }
    let (config, _) = config.expect("clap requires --from");
    let k = 1.0 / from.len() as f64;
    let mean = sum.into_iter().map(|(n, t)| Ok((n, (t * k)?))).collect::<candle_core::Result<_>>()?;
    if let Some(dir) = to.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    ugrasp_model::save(to, &config, &mean)?;
    ugrasp_model::load(to, &Device::Cpu)?;
    println!(
        "the mean of {} models → {}, {} beside it",
        from.len(),
        to.display(),
        ugrasp_model::config_path(to).display()
    );
    Ok(())
}

/// Converts a trained model's tensors to `dtype` and saves them with its configuration; prints
/// the size and the largest change to any weight.
fn pack(from: &Path, to: &Path, dtype: &str) -> anyhow::Result<()> {
    let dtype = match dtype {
        "f16" => DType::F16,
        "bf16" => DType::BF16,
        "f32" => DType::F32,
        other => anyhow::bail!("--dtype {other}: expected f16, bf16 or f32"),
    };
    // Loading checks every tensor against the network of its configuration.
    let net = ugrasp_model::load(from, &Device::Cpu)?;
    let tensors = candle_core::safetensors::load(from, &Device::Cpu)?;
    let mut packed = std::collections::HashMap::new();
    let mut worst = 0f32;
    for (name, t) in tensors {
        let p = t.to_dtype(dtype)?;
        let back = p.to_dtype(DType::F32)?;
        worst = worst.max((back - t.to_dtype(DType::F32)?)?.abs()?.max_all()?.to_scalar::<f32>()?);
        packed.insert(name, p);
    }
    if let Some(dir) = to.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    ugrasp_model::save(to, &net.config, &packed)?;
    ugrasp_model::load(to, &Device::Cpu)?;
    let size = std::fs::metadata(to)?.len() as f64 / 1e6;
    println!(
        "{} → {} ({:?}, {size:.1} MB; largest weight change {worst:.2e}), {} beside it",
        from.display(),
        to.display(),
        dtype,
        ugrasp_model::config_path(to).display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(variant: Variant, seed: u64, path: &Path) -> std::collections::HashMap<String, candle_core::Tensor> {
        let config = Config { variant, base_channels: 2, input_size: 16, ..Config::paper(variant) };
        let tensors = ugrasp_model::random_weights(&config, seed, &Device::Cpu).unwrap();
        ugrasp_model::save(path, &config, &tensors).unwrap();
        tensors
    }

    #[test]
    fn the_average_of_two_models_is_their_mean_and_other_configurations_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b, c, mean) = (
            dir.path().join("a.safetensors"),
            dir.path().join("b.safetensors"),
            dir.path().join("c.safetensors"),
            dir.path().join("mean.safetensors"),
        );
        let ta = small(Variant::Full, 1, &a);
        let tb = small(Variant::Full, 2, &b);
        average(&[a.clone(), b.clone()], &mean).unwrap();
        let got = candle_core::safetensors::load(&mean, &Device::Cpu).unwrap();
        assert_eq!(got.len(), ta.len());
        for (name, t) in &got {
            let want = ((&ta[name] + &tb[name]).unwrap() * 0.5).unwrap();
            let diff = (t - want).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(diff < 1e-6, "{name} differs from the mean by {diff}");
        }
        assert!(ta.iter().any(|(n, t)| (t - &got[n])
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
            > 1e-3));
        small(Variant::Baseline, 3, &c);
        let err = average(&[a, c], &dir.path().join("no.safetensors")).unwrap_err().to_string();
        assert!(err.contains("c.safetensors") && err.contains("configuration"), "{err}");
    }
}
