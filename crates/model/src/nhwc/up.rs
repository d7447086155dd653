//! The 2×2 stride-2 up-convolution (and ReLU), forward and backward.

use candle_core::{Device, Result, Tensor};

use super::bands::{for_each_band, matmul, rows_per_band, rows_per_gradient_band, sum_over_bands};
use super::map::Nhwc;
use super::{same_size, LayerGrads};

/// A 2×2 stride-2 transposed convolution followed by ReLU.
#[derive(Debug, Clone)]
pub struct FastUp {
    /// [cin, 4·cout], columns ordered (ky, kx, co).
    weight: Vec<f32>,
    bias: Vec<f32>,
    cin: usize,
    cout: usize,
}

impl FastUp {
    /// From candle's `[cin, cout, 2, 2]` weight and `[cout]` bias.
    pub fn new(weight: &Tensor, bias: &Tensor) -> Result<Self> {
        let (cin, cout, kh, kw) = weight.dims4()?;
        if (kh, kw) != (2, 2) || cin == 0 || cout == 0 {
            return Err(candle_core::Error::Msg(format!(
                "fast up-conv: weight {:?} is not [cin, cout, 2, 2]",
                weight.dims()
            )));
        }
        if bias.dims() != [cout] {
            return Err(candle_core::Error::Msg(format!("fast up-conv: bias {:?} for {cout} outputs", bias.dims())));
        }
        let packed = weight.permute((0, 2, 3, 1))?.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        Ok(Self { weight: packed, bias: bias.to_vec1::<f32>()?, cin, cout })
    }

    /// Applies the up-convolution: one product per input row, scattered to the 2×2 blocks.
    pub fn forward(&self, x: &Nhwc) -> Result<Nhwc> {
        if x.c != self.cin {
            return Err(candle_core::Error::Msg(format!("up-conv expects {} channels, got {}", self.cin, x.c)));
        }
        let (h, w, co) = (x.h, x.w, self.cout);
        let ow = 2 * w;
        let mut out = Nhwc::any(2 * h, ow, co);
        // One band = one input row = two output rows.
        for_each_band(&mut out.data, 2 * ow * co, |py, dst, y| {
            // Overwritten by the product: only its size matters.
            y.resize(w * 4 * co, 0.0);
            matmul(y, &x.data[py * w * x.c..(py + 1) * w * x.c], (x.c, 1), &self.weight, (w, 4 * co, x.c), false);
            for px in 0..w {
                let src = &y[px * 4 * co..(px + 1) * 4 * co];
                for ky in 0..2 {
                    for kx in 0..2 {
                        let d = (ky * ow + 2 * px + kx) * co;
                        for c in 0..co {
                            dst[d + c] = (src[(ky * 2 + kx) * co + c] + self.bias[c]).max(0.0);
                        }
                    }
                }
            }
        });
        Ok(out)
    }
}

impl FastUp {
    /// The candle-layout [cin, cout, 2, 2] tensor of weights packed as this layer packs them.
    pub fn unpack_weight(&self, packed: Vec<f32>, device: &Device) -> Result<Tensor> {
        Tensor::from_vec(packed, (self.cin, 2, 2, self.cout), device)?.permute((0, 3, 1, 2))?.contiguous()
    }

    /// The backward pass of `forward(x) = out` for the output's gradient `dy`: the gradient
    /// gathered from each 2×2 block into one row per input pixel (the scatter undone), then
    /// the weights' as one product with the input and the input's as one with the weights.
    pub fn backward(&self, x: &Nhwc, out: &Nhwc, dy: &Nhwc, params: bool, input: bool) -> Result<LayerGrads> {
        same_size("up-conv backward", dy, out)?;
        let (h, w, ci, co) = (x.h, x.w, self.cin, self.cout);
        if (2 * h, 2 * w, co) != (out.h, out.w, out.c) || x.c != ci {
            return Err(candle_core::Error::Msg(format!(
                "up-conv backward: input {h}×{w}×{} for an output of {}×{}×{}",
                x.c, out.h, out.w, out.c
            )));
        }
        let ow = 2 * w;
        let row = 4 * co;
        let mut g = Nhwc::any(h, w, row);
        for_each_band(&mut g.data, w * row, |py, dst, _| {
            for px in 0..w {
                for ky in 0..2 {
                    for kx in 0..2 {
                        let s = ((2 * py + ky) * ow + 2 * px + kx) * co;
                        let d = &mut dst[px * row + (ky * 2 + kx) * co..px * row + (ky * 2 + kx + 1) * co];
                        for ((d, &gy), &y) in d.iter_mut().zip(&dy.data[s..s + co]).zip(&out.data[s..s + co]) {
                            *d = if y > 0.0 { gy } else { 0.0 };
                        }
                    }
                }
            }
        });
        let (mut weight, mut bias) = (Vec::new(), Vec::new());
        if params {
            let wlen = ci * row;
            let rows = rows_per_gradient_band(h, w);
            let mut acc = sum_over_bands(h.div_ceil(rows), wlen + co, |band, acc, _| {
                let p0 = band * rows * w;
                let pixels = (rows * w).min(h * w - p0);
                let gb = &g.data[p0 * row..(p0 + pixels) * row];
                let (aw, ab) = acc.split_at_mut(wlen);
                matmul(aw, &x.data[p0 * ci..], (1, ci), gb, (ci, row, pixels), true);
                for block in gb.chunks_exact(co) {
                    ab.iter_mut().zip(block).for_each(|(a, v)| *a += v);
                }
            });
            bias = acc.split_off(wlen);
            weight = acc;
        }
        let input = if input {
            let mut wt = vec![0.0; row * ci];
            for i in 0..ci {
                for j in 0..row {
                    wt[j * ci + i] = self.weight[i * row + j];
                }
            }
            let mut dx = Nhwc::any(h, w, ci);
            let rows = rows_per_band(h, w);
            for_each_band(&mut dx.data, rows * w * ci, |band, dst, _| {
                let p0 = band * rows * w;
                let pixels = dst.len() / ci;
                matmul(dst, &g.data[p0 * row..(p0 + pixels) * row], (row, 1), &wt, (pixels, ci, row), false);
            });
            Some(dx)
        } else {
            None
        };
        Ok(LayerGrads { weight, bias, input })
    }
}
