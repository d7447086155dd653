//! Adam without weight decay, as the paper trains, with its moments kept where a checkpoint can
//! save them (candle's AdamW keeps them private, so a resumed run would restart them).

use std::collections::{BTreeMap, HashMap};

use candle_core::{Result, Tensor, Var};
use candle_nn::optim::Optimizer;
use candle_nn::AdamW;

/// Adam's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator guard.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
}

/// Adam over named variables.
#[derive(Debug)]
pub struct Adam {
    /// Settings.
    pub config: AdamConfig,
    /// Steps taken.
    pub steps: u64,
    vars: Vec<(String, Var, Tensor, Tensor)>,
}

impl Adam {
    /// Adam over `vars` (name, variable), moments at zero.
    pub fn new(vars: Vec<(String, Var)>, config: AdamConfig) -> Result<Self> {
        let vars = vars
            .into_iter()
            .map(|(name, var)| {
                let zeros = var.as_tensor().zeros_like()?;
                Ok((name, var, zeros.clone(), zeros))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { config, steps: 0, vars })
    }

    /// One step on the gradients of `loss` (candle's autodiff).
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.apply(|_, var| grads.get(var.as_tensor()).cloned())
    }

    /// One step on gradients by variable name (the fast path's backward pass); a variable
    /// without one keeps its value and moments.
    pub fn step(&mut self, grads: &BTreeMap<String, Tensor>) -> Result<()> {
        self.apply(|name, _| grads.get(name).cloned())
    }

    fn apply(&mut self, grad: impl Fn(&str, &Var) -> Option<Tensor>) -> Result<()> {
        self.steps += 1;
        let c = self.config;
        let t = self.steps as i32;
        let (bc1, bc2) = (1.0 - c.beta1.powi(t), 1.0 - c.beta2.powi(t));
        for (name, var, m, v) in &mut self.vars {
            let Some(g) = grad(name, var) else { continue };
            if g.dims() != var.dims() {
                return Err(candle_core::Error::Msg(format!("gradient of `{name}` has shape {:?}", g.dims())));
            }
            *m = ((&*m * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            *v = ((&*v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let update = ((&*m / bc1)? / ((&*v / bc2)?.sqrt()? + c.eps)?)?;
            var.set(&(var.as_tensor() - (update * c.lr)?)?)?;
        }
        Ok(())
    }

    /// The moments, named `m.NAME` and `v.NAME`, for a checkpoint.
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (name, _, m, v) in &self.vars {
            out.insert(format!("m.{name}"), m.clone());
            out.insert(format!("v.{name}"), v.clone());
        }
        out
    }

    /// Restores the moments and the step count of a checkpoint.
    pub fn restore(&mut self, state: &HashMap<String, Tensor>, steps: u64) -> Result<()> {
        for (name, var, m, v) in &mut self.vars {
            let get = |k: String| {
                state.get(&k).cloned().ok_or_else(|| candle_core::Error::Msg(format!("checkpoint has no `{k}`")))
            };
            let (mm, vv) = (get(format!("m.{name}"))?, get(format!("v.{name}"))?);
            if mm.dims() != var.dims() || vv.dims() != var.dims() {
                return Err(candle_core::Error::Msg(format!("checkpoint moments of `{name}` have another shape")));
            }
            (*m, *v) = (mm, vv);
        }
        self.steps = steps;
        Ok(())
    }
}

/// How the learning rate moves over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// Adam's rate throughout (the paper).
    #[default]
    Constant,
    /// Half a cosine from Adam's rate at the first step to `min` at the run's last.
    Cosine {
        /// The rate at the last step.
        min: f64,
    },
}

impl LrSchedule {
    /// The rate of step `step` (from 0) of `steps`, starting from `lr`.
    pub fn at(self, lr: f64, step: u64, steps: u64) -> f64 {
        match self {
            Self::Constant => lr,
            Self::Cosine { min } => {
                // Step 0 is at `lr` and the last step at `min`: the curve spans steps − 1 intervals.
                let t = if steps <= 1 { 1.0 } else { step.min(steps - 1) as f64 / (steps - 1) as f64 };
                min + 0.5 * (lr - min) * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

// Kept for comparison in the tests: candle's AdamW with no decay is the same update.
#[doc(hidden)]
pub fn candle_adam(vars: Vec<Var>, c: AdamConfig) -> Result<AdamW> {
    AdamW::new(vars, candle_nn::ParamsAdamW { lr: c.lr, beta1: c.beta1, beta2: c.beta2, eps: c.eps, weight_decay: 0.0 })
}
