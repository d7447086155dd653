//! The paper's losses ("Proposed loss function and training"): the background module's mask
//! MSE; L = L_depth + L_grasp for the main network, every term weighted by its λ.

use candle_core::{Device, Result, Tensor, D};
use serde::{Deserialize, Serialize};
use ugrasp_data::TrainingSample;
use ugrasp_model::{Outputs, WidthHead};

/// The weight of each loss term (the paper sets all to 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lambdas {
    /// λ_d: the depth head (both of its terms).
    pub depth: f64,
    /// λ_q: grasp quality.
    pub q: f64,
    /// λ_cos: cos 2φ.
    pub cos: f64,
    /// λ_sin: sin 2φ.
    pub sin: f64,
    /// λ_w: opening.
    pub width: f64,
    /// How the angle terms weight each pixel.
    #[serde(default)]
    pub angle: AngleWeighting,
    /// Where the width term is taken.
    #[serde(default)]
    pub width_region: WidthRegion,
}

impl Default for Lambdas {
    fn default() -> Self {
        Self {
            depth: 1.0,
            q: 1.0,
            cos: 1.0,
            sin: 1.0,
            width: 1.0,
            angle: AngleWeighting::Uniform,
            width_region: WidthRegion::Everywhere,
        }
    }
}

/// How the cos 2φ and sin 2φ terms weight each pixel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AngleWeighting {
    /// Every pixel alike (the paper).
    #[default]
    Uniform,
    /// Inside a label window by how well its object's shape defines the angle
    /// (`ugrasp_data::labels::angle_weight`): a disc's label angle is arbitrary, so it is not
    /// taught.
    Elongation,
}

/// Where the width term is taken.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WidthRegion {
    /// Every pixel, width 0 outside the windows (the paper): where the network is unsure
    /// whether a pixel is a grasp, the width it learns shrinks with its Q (perception's
    /// `width_over_q` undoes that).
    #[default]
    Everywhere,
    /// Only inside the label windows: the width head learns the opening alone, not Q × it.
    Windows,
}

impl WidthRegion {
    /// The width head this term trains (saved with the model, read by perception).
    pub fn head(self) -> WidthHead {
        match self {
            Self::Everywhere => WidthHead::QTimesOpening,
            Self::Windows => WidthHead::Opening,
        }
    }
}

/// A batch as tensors, B × C × n × n.
#[derive(Debug, Clone)]
pub struct BatchTensors {
    /// RGB input.
    pub rgb: Tensor,
    /// Inpainted depth input.
    pub depth: Tensor,
    /// The confidence net's input (raw depth, valid).
    pub confidence: Tensor,
    /// Q target.
    pub q: Tensor,
    /// cos 2φ target.
    pub cos: Tensor,
    /// sin 2φ target.
    pub sin: Tensor,
    /// Width target.
    pub width: Tensor,
    /// Weight of the angle terms per pixel.
    pub angle_weight: Tensor,
    /// Object mask target.
    pub mask: Tensor,
    /// Depth target.
    pub depth_target: Tensor,
    /// Where the depth target is known.
    pub depth_valid: Tensor,
}

impl BatchTensors {
    /// Stacks samples (all of one input size) into tensors on `device`.
    pub fn new(samples: &[TrainingSample], device: &Device) -> Result<Self> {
        let n = samples.first().map_or(0, |s| s.input.size);
        let b = samples.len();
        let stack = |parts: &dyn Fn(&TrainingSample) -> Vec<&[f32]>, channels: usize| -> Result<Tensor> {
            let mut v = Vec::with_capacity(b * channels * n * n);
            for s in samples {
                for p in parts(s) {
                    v.extend_from_slice(p);
                }
            }
            Tensor::from_vec(v, (b, channels, n, n), device)
        };
        Ok(Self {
            rgb: stack(&|s| vec![&s.input.rgb[..]], 3)?,
            depth: stack(&|s| vec![&s.input.depth[..]], 1)?,
            confidence: stack(&|s| vec![&s.input.raw_depth[..], &s.input.valid[..]], 2)?,
            q: stack(&|s| vec![&s.targets.q[..]], 1)?,
            cos: stack(&|s| vec![&s.targets.cos[..]], 1)?,
            sin: stack(&|s| vec![&s.targets.sin[..]], 1)?,
            width: stack(&|s| vec![&s.targets.width[..]], 1)?,
            angle_weight: stack(&|s| vec![&s.targets.angle_weight[..]], 1)?,
            mask: stack(&|s| vec![&s.targets.mask[..]], 1)?,
            depth_target: stack(&|s| vec![&s.targets.depth[..]], 1)?,
            depth_valid: stack(&|s| vec![&s.targets.depth_valid[..]], 1)?,
        })
    }
}

/// A loss and its terms' values.
#[derive(Debug, Clone)]
pub struct Loss {
    /// The weighted sum, to differentiate.
    pub total: Tensor,
    /// Each term, unweighted, by name.
    pub terms: Vec<(&'static str, f32)>,
}

fn mse(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    (a - b)?.sqr()?.mean_all()
}

/// The mean of `weight` × squared error over every pixel.
fn weighted_mse(a: &Tensor, b: &Tensor, weight: &Tensor) -> Result<Tensor> {
    ((a - b)?.sqr()? * weight)?.mean_all()
}

/// L_depth over valid pixels: λ_d/n Σ d² + λ_d/n Σ (∇x d)² + (∇y d)², d = D − D*, the gradient
/// taken only between two valid neighbours; n the number of valid pixels. Returns the two
/// terms unweighted.
pub fn depth_loss(predicted: &Tensor, target: &Tensor, valid: &Tensor) -> Result<(Tensor, Tensor)> {
    let n = (valid.sum_all()? + 1.0)?;
    let d = ((predicted - target)? * valid)?;
    let value = d.sqr()?.sum_all()?.broadcast_div(&n)?;
    let (_, _, h, w) = d.dims4()?;
    let gx = (d.narrow(D::Minus1, 1, w - 1)? - d.narrow(D::Minus1, 0, w - 1)?)?;
    let vx = (valid.narrow(D::Minus1, 1, w - 1)? * valid.narrow(D::Minus1, 0, w - 1)?)?;
    let gy = (d.narrow(2, 1, h - 1)? - d.narrow(2, 0, h - 1)?)?;
    let vy = (valid.narrow(2, 1, h - 1)? * valid.narrow(2, 0, h - 1)?)?;
    let grad = ((gx * vx)?.sqr()?.sum_all()? + (gy * vy)?.sqr()?.sum_all()?)?.broadcast_div(&n)?;
    Ok((value, grad))
}

/// The main network's loss: L_depth + L_grasp.
pub fn main_loss(out: &Outputs, t: &BatchTensors, l: &Lambdas) -> Result<Loss> {
    let q = mse(&out.q, &t.q)?;
    let (cos, sin) = match l.angle {
        AngleWeighting::Uniform => (mse(&out.cos, &t.cos)?, mse(&out.sin, &t.sin)?),
        AngleWeighting::Elongation => {
            (weighted_mse(&out.cos, &t.cos, &t.angle_weight)?, weighted_mse(&out.sin, &t.sin, &t.angle_weight)?)
        }
    };
    let width = match l.width_region {
        WidthRegion::Everywhere => mse(&out.width, &t.width)?,
        // The Q target is 1 inside a window and 0 outside.
        WidthRegion::Windows => weighted_mse(&out.width, &t.width, &t.q)?,
    };
    let (depth, depth_grad) = depth_loss(&out.depth, &t.depth_target, &t.depth_valid)?;
    let total = ((&q * l.q)? + (&cos * l.cos)? + (&sin * l.sin)? + (&width * l.width)?)?;
    let total = (total + ((&depth + &depth_grad)? * l.depth)?)?;
    let value = |t: &Tensor| t.to_scalar::<f32>();
    Ok(Loss {
        terms: vec![
            ("q", value(&q)?),
            ("cos", value(&cos)?),
            ("sin", value(&sin)?),
            ("width", value(&width)?),
            ("depth", value(&depth)?),
            ("depth_grad", value(&depth_grad)?),
        ],
        total,
    })
}

/// The loss of a training step: the background module's at `Stage::Background`, the main
/// network's at `Stage::Main`.
pub fn stage_loss(stage: crate::Stage, out: &Outputs, t: &BatchTensors, l: &Lambdas) -> Result<Loss> {
    match stage {
        crate::Stage::Background => background_loss(
            out.mask.as_ref().ok_or_else(|| candle_core::Error::Msg("this variant has no background module".into()))?,
            t,
        ),
        crate::Stage::Main => main_loss(out, t, l),
    }
}

/// The background module's loss: MSE between its mask and the object mask.
pub fn background_loss(mask: &Tensor, t: &BatchTensors) -> Result<Loss> {
    let total = mse(mask, &t.mask)?;
    Ok(Loss { terms: vec![("mask", total.to_scalar::<f32>()?)], total })
}
