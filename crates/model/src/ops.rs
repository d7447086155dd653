//! The operations UG-Net V3 is made of, as one trait that the network is written over once
//! ([`crate::UgNet::run`]). Three implementations: [`CandleOps`], candle's layers on any device
//! (with candle's autodiff, the GPU's training path); [`FastOps`], the CPU's channels-last fast
//! path (inference); and [`crate::Tape`], the fast path recording what its own backward pass
//! needs (the CPU's training path). See docs/model.md.

use candle_core::{Module, Result, Tensor};

use crate::layers::{Conv, Up};
use crate::nhwc::Nhwc;

/// The network's operations on feature maps of type `Map`; `'n` is the network's lifetime.
pub trait Ops<'n> {
    /// A feature map.
    type Map;
    /// `layer` (a k×k convolution, with its ReLU if it has one) on the channel concatenation of `parts`.
    fn conv(&mut self, layer: &'n Conv, parts: &[&Self::Map]) -> Result<Self::Map>;
    /// `layer` (a 2×2 up-convolution and ReLU) on `x`.
    fn up(&mut self, layer: &'n Up, x: &Self::Map) -> Result<Self::Map>;
    /// 2×2 max-pooling, stride 2.
    fn max_pool2(&mut self, x: &Self::Map) -> Result<Self::Map>;
    /// Nearest-neighbour 2× upsampling.
    fn upsample2(&mut self, x: &Self::Map) -> Result<Self::Map>;
    /// `x` times the one-channel map `by`, pixel by pixel.
    fn scale_by(&mut self, x: &Self::Map, by: &Self::Map) -> Result<Self::Map>;
    /// Element-wise sigmoid.
    fn sigmoid(&mut self, x: Self::Map) -> Result<Self::Map>;
}

/// candle's layers: B×C×H×W tensors on any device, differentiable by candle.
#[derive(Debug, Clone, Copy, Default)]
pub struct CandleOps;

impl<'n> Ops<'n> for CandleOps {
    type Map = Tensor;

    fn conv(&mut self, layer: &'n Conv, parts: &[&Tensor]) -> Result<Tensor> {
        match parts {
            [x] => layer.forward(x),
            _ => layer.forward(&Tensor::cat(parts, 1)?),
        }
    }
    fn up(&mut self, layer: &'n Up, x: &Tensor) -> Result<Tensor> {
        layer.forward(x)
    }
    fn max_pool2(&mut self, x: &Tensor) -> Result<Tensor> {
        crate::layers::max_pool2(x)
    }
    fn upsample2(&mut self, x: &Tensor) -> Result<Tensor> {
        crate::layers::upsample2(x)
    }
    fn scale_by(&mut self, x: &Tensor, by: &Tensor) -> Result<Tensor> {
        x.broadcast_mul(by)
    }
    fn sigmoid(&mut self, x: Tensor) -> Result<Tensor> {
        candle_nn::ops::sigmoid(&x)
    }
}

/// The CPU's channels-last fast path, batch of one (see `nhwc`).
#[derive(Debug, Clone, Copy, Default)]
pub struct FastOps;

impl<'n> Ops<'n> for FastOps {
    type Map = Nhwc;

    fn conv(&mut self, layer: &'n Conv, parts: &[&Nhwc]) -> Result<Nhwc> {
        layer.fast().forward_cat(parts)
    }
    fn up(&mut self, layer: &'n Up, x: &Nhwc) -> Result<Nhwc> {
        layer.fast().forward(x)
    }
    fn max_pool2(&mut self, x: &Nhwc) -> Result<Nhwc> {
        Ok(x.max_pool2())
    }
    fn upsample2(&mut self, x: &Nhwc) -> Result<Nhwc> {
        Ok(x.upsample2())
    }
    fn scale_by(&mut self, x: &Nhwc, by: &Nhwc) -> Result<Nhwc> {
        Ok(x.scale_by(by))
    }
    fn sigmoid(&mut self, x: Nhwc) -> Result<Nhwc> {
        Ok(x.sigmoid())
    }
}
