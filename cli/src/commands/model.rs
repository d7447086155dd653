//! `ugrasp model …`: what the networks are.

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
}

impl ModelArgs {
    /// Runs the command.
    pub fn execute(self) -> anyhow::Result<()> {
        let ModelCommand::Info { json } = self.what;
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
