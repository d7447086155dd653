//! `ugrasp bench ik`: inverse kinematics of the Jaco.

use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::{Latency, Machine};

/// IK success and speed: random joint vectors within limits → forward kinematics → IK from a
/// random seed within limits.
#[derive(Debug, Args)]
pub struct IkBench {
    /// Number of poses.
    #[arg(long, default_value_t = 10_000)]
    pub n: usize,
    /// Seed of the random poses.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct IkReport {
    bench: &'static str,
    machine: Machine,
    n: usize,
    success_rate: f64,
    solve: Latency,
    max_position_error_m: f64,
    max_angle_error_rad: f64,
    failures: std::collections::BTreeMap<String, usize>,
    config: String,
}

impl IkBench {
    /// Runs the benchmark.
    pub fn execute(self) -> anyhow::Result<()> {
        let arm = ugrasp_robot::Jaco::new(ugrasp_robot::IkConfig::default())?;
        let mut rng = ugrasp_robot::SplitMix(self.seed);
        let mut times = Vec::with_capacity(self.n);
        let (mut ok, mut max_dp, mut max_da) = (0usize, 0.0f64, 0.0f64);
        let mut failures = std::collections::BTreeMap::new();
        for _ in 0..self.n {
            let target = arm.forward(&arm.random_configuration(&mut rng))?;
            let seed = arm.random_configuration(&mut rng);
            let t = Instant::now();
            let result = arm.inverse(&target, &seed);
            times.push(t.elapsed());
            match result {
                Ok(q) => {
                    let (dp, da) = ugrasp_robot::pose_error(&arm.forward(&q)?, &target);
                    (max_dp, max_da) = (max_dp.max(dp), max_da.max(da));
                    ok += 1;
                }
                Err(e) => {
                    let kind = format!("{e:?}").split([' ', '{', '(']).next().unwrap_or("?").to_owned();
                    *failures.entry(kind).or_insert(0) += 1;
                }
            }
        }
        let report = IkReport {
            bench: "ik",
            machine: Machine::here(),
            n: self.n,
            success_rate: ok as f64 / self.n.max(1) as f64,
            solve: Latency::of(&times),
            max_position_error_m: max_dp,
            max_angle_error_rad: max_da,
            failures,
            config: format!("{:?}", arm.ik_config()),
        };
        if self.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            println!(
                "ik on {} random reachable poses, random seeds ({} cores: {})",
                report.n, report.machine.cores, report.machine.cpu
            );
            println!("success {:.2} %   failures {:?}", 100.0 * report.success_rate, report.failures);
            println!("{}", report.solve.line("solve"));
            println!("largest error of accepted solutions: {:.2} mm, {:.3} °", 1e3 * max_dp, max_da.to_degrees());
        }
        Ok(())
    }
}
