//! The layers UG-Net V3 is built from: 3×3 and 1×1 convolutions with optional ReLU, and 2×2
//! stride-2 transposed convolutions for upsampling. Each layer knows its cost, so the model
//! can report its size and FLOPs without running.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, VarBuilder};

use crate::nhwc::{FastConv, FastUp};

/// What a layer costs at a given resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerCost {
    /// Trainable parameters.
    pub params: usize,
    /// Multiply-adds per output pixel × 2 (FLOPs per pixel of the layer's resolution).
    pub flops_per_pixel: f64,
    /// Resolution divisor: the layer runs at (H / 2^level) × (W / 2^level) output pixels.
    pub level: u32,
}

impl LayerCost {
    /// FLOPs of the layer for an H×W network input.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        let d = 2f64.powi(self.level as i32);
        self.flops_per_pixel * (h as f64 / d) * (w as f64 / d)
    }
}

/// 2×2 max-pooling, written as a reshape and two reductions so that its gradient is right
/// (candle 0.11's `max_pool2d` backward scales a unique maximum's gradient by 1/4).
pub fn max_pool2(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    x.reshape((b, c, h / 2, 2, w / 2, 2))?.max(5)?.max(3)
}

/// 2× nearest upsampling, written as a broadcast so that its gradient is the sum over each 2×2
/// block (candle 0.11's `upsample_nearest2d` backward overwrites instead of accumulating).
pub fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    x.reshape((b, c, h, 1, w, 1))?.broadcast_as((b, c, h, 2, w, 2))?.reshape((b, c, 2 * h, 2 * w))
}

/// A convolution with "same" padding, followed by ReLU unless it is an output layer.
#[derive(Debug, Clone)]
pub struct Conv {
    conv: Conv2d,
    fast: FastConv,
    relu: bool,
    cost: LayerCost,
    name: String,
}

impl Conv {
    /// A k×k convolution (k odd) at resolution `level`, with ReLU when `relu`.
    pub fn new(cin: usize, cout: usize, k: usize, relu: bool, level: u32, vb: VarBuilder) -> Result<Self> {
        let cfg = Conv2dConfig { padding: k / 2, ..Default::default() };
        let name = vb.prefix();
        let conv = candle_nn::conv2d(cin, cout, k, cfg, vb)?;
        let bias = conv.bias().cloned().ok_or_else(|| candle_core::Error::Msg("conv without bias".into()))?;
        let fast = FastConv::new(conv.weight(), &bias, relu)?;
        let cost =
            LayerCost { params: cout * cin * k * k + cout, flops_per_pixel: (2 * cin * cout * k * k) as f64, level };
        Ok(Self { conv, fast, relu, cost, name })
    }

    /// Its weights' name prefix (`rgb.down.0.0`: `.weight` and `.bias` follow).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The CPU fast path's implementation.
    pub fn fast(&self) -> &FastConv {
        &self.fast
    }

    /// Its cost.
    pub fn cost(&self) -> LayerCost {
        self.cost
    }
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv.forward(x)?;
        if self.relu {
            y.relu()
        } else {
            Ok(y)
        }
    }
}

/// U-Net's up-convolution: a 2×2 transposed convolution of stride 2, then ReLU.
#[derive(Debug, Clone)]
pub struct Up {
    conv: ConvTranspose2d,
    fast: FastUp,
    cost: LayerCost,
    name: String,
}

impl Up {
    /// Doubles the resolution from `level + 1` to `level`, `cin` → `cout` channels.
    pub fn new(cin: usize, cout: usize, level: u32, vb: VarBuilder) -> Result<Self> {
        let cfg = ConvTranspose2dConfig { stride: 2, ..Default::default() };
        let name = vb.prefix();
        let conv = candle_nn::conv_transpose2d(cin, cout, 2, cfg, vb)?;
        let bias = conv.bias().cloned().ok_or_else(|| candle_core::Error::Msg("up-conv without bias".into()))?;
        let fast = FastUp::new(conv.weight(), &bias)?;
        // Each output pixel takes one input pixel through one of the four kernel taps.
        let cost = LayerCost { params: cin * cout * 4 + cout, flops_per_pixel: (2 * cin * cout) as f64, level };
        Ok(Self { conv, fast, cost, name })
    }

    /// Its weights' name prefix.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The CPU fast path's implementation.
    pub fn fast(&self) -> &FastUp {
        &self.fast
    }

    /// Its cost.
    pub fn cost(&self) -> LayerCost {
        self.cost
    }
}

impl Module for Up {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.conv.forward(x)?.relu()
    }
}
