//! A CPU fast path for the network's layers: channels-last (NHWC) feature maps, 3×3
//! convolutions as one matrix product per band of rows over a channels-last im2col, with the
//! bias and ReLU applied while the band is still in cache, 2×2 up-convolutions as one product
//! and a scatter. Same weights and same results as the candle layers (checked by
//! `tests/nhwc.rs`); candle still runs everything else, and every non-CPU device.

use candle_core::{Device, Result, Tensor};

/// A batch-of-one feature map, channels last: `data[(y * w + x) * c + ch]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Nhwc {
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
    /// Channels.
    pub c: usize,
    /// Values.
    pub data: Vec<f32>,
}

impl Nhwc {
    /// A map from a 1×C×H×W tensor.
    pub fn from_nchw(t: &Tensor) -> Result<Self> {
        let (_, c, h, w) = t.dims4()?;
        let data = t.squeeze(0)?.permute((1, 2, 0))?.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        Ok(Self { h, w, c, data })
    }

    /// The 1×C×H×W tensor of the map.
    pub fn to_nchw(&self, device: &Device) -> Result<Tensor> {
        Tensor::from_slice(&self.data, (self.h, self.w, self.c), device)?.permute((2, 0, 1))?.contiguous()?.unsqueeze(0)
    }

    /// Channel-wise concatenation.
    pub fn cat(parts: &[&Nhwc]) -> Nhwc {
        let (h, w) = (parts[0].h, parts[0].w);
        let c: usize = parts.iter().map(|p| p.c).sum();
        let mut data = Vec::with_capacity(h * w * c);
        for px in 0..h * w {
            for p in parts {
                data.extend_from_slice(&p.data[px * p.c..(px + 1) * p.c]);
            }
        }
        Nhwc { h, w, c, data }
    }

    /// 2×2 max-pooling, stride 2.
    pub fn max_pool2(&self) -> Nhwc {
        let (h, w, c) = (self.h / 2, self.w / 2, self.c);
        let mut data = vec![f32::NEG_INFINITY; h * w * c];
        for y in 0..h {
            for x in 0..w {
                let out = &mut data[(y * w + x) * c..(y * w + x + 1) * c];
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let i = ((2 * y + dy) * self.w + 2 * x + dx) * c;
                    for (o, v) in out.iter_mut().zip(&self.data[i..i + c]) {
                        *o = o.max(*v);
                    }
                }
            }
        }
        Nhwc { h, w, c, data }
    }

    /// Nearest-neighbour 2× upsampling.
    pub fn upsample2(&self) -> Nhwc {
        let (h, w, c) = (self.h * 2, self.w * 2, self.c);
        let mut data = Vec::with_capacity(h * w * c);
        for y in 0..h {
            for x in 0..w {
                let i = ((y / 2) * self.w + x / 2) * c;
                data.extend_from_slice(&self.data[i..i + c]);
            }
        }
        Nhwc { h, w, c, data }
    }

    /// Element-wise product with a one-channel map of the same size.
    pub fn scale_by(&self, map: &Nhwc) -> Nhwc {
        let mut data = self.data.clone();
        for (px, chunk) in data.chunks_exact_mut(self.c).enumerate() {
            let s = map.data[px];
            chunk.iter_mut().for_each(|v| *v *= s);
        }
        Nhwc { h: self.h, w: self.w, c: self.c, data }
    }
}

/// Rows of the im2col matrix per matrix product: large enough for an efficient product,
/// small enough to stay in cache.
const BAND_PIXELS: usize = 8192;

/// A k×k "same" convolution (k = 1 or 3) with its weights packed for channels-last input.
#[derive(Debug, Clone)]
pub struct FastConv {
    /// [k·k·cin, cout], rows ordered (ky, kx, ci).
    weight: Tensor,
    bias: Vec<f32>,
    k: usize,
    cin: usize,
    cout: usize,
    relu: bool,
}

impl FastConv {
    /// From candle's [cout, cin, k, k] weight and [cout] bias.
    pub fn new(weight: &Tensor, bias: &Tensor, relu: bool) -> Result<Self> {
        let (cout, cin, k, _) = weight.dims4()?;
        let packed = weight.permute((2, 3, 1, 0))?.contiguous()?.reshape((k * k * cin, cout))?;
        Ok(Self { weight: packed, bias: bias.to_vec1::<f32>()?, k, cin, cout, relu })
    }

    /// Applies the convolution.
    pub fn forward(&self, x: &Nhwc) -> Result<Nhwc> {
        assert_eq!(x.c, self.cin, "channels");
        let (h, w, cin, k) = (x.h, x.w, x.c, self.k);
        let r = (k / 2) as i64;
        let cols = k * k * cin;
        let mut out = Vec::with_capacity(h * w * self.cout);
        let rows_per_band = (BAND_PIXELS / w).max(1);
        for y0 in (0..h).step_by(rows_per_band) {
            let y1 = (y0 + rows_per_band).min(h);
            let pixels = (y1 - y0) * w;
            let band = if k == 1 {
                Tensor::from_slice(&x.data[y0 * w * cin..y1 * w * cin], (pixels, cin), self.weight.device())?
            } else {
                let mut m = vec![0.0f32; pixels * cols];
                for y in y0..y1 {
                    for xx in 0..w {
                        let row = &mut m[((y - y0) * w + xx) * cols..((y - y0) * w + xx + 1) * cols];
                        for ky in 0..k {
                            let sy = y as i64 + ky as i64 - r;
                            if sy < 0 || sy >= h as i64 {
                                continue;
                            }
                            for kx in 0..k {
                                let sx = xx as i64 + kx as i64 - r;
                                if sx < 0 || sx >= w as i64 {
                                    continue;
                                }
                                let src = (sy as usize * w + sx as usize) * cin;
                                let dst = (ky * k + kx) * cin;
                                row[dst..dst + cin].copy_from_slice(&x.data[src..src + cin]);
                            }
                        }
                    }
                }
                Tensor::from_vec(m, (pixels, cols), self.weight.device())?
            };
            let mut y = band.matmul(&self.weight)?.flatten_all()?.to_vec1::<f32>()?;
            for px in y.chunks_exact_mut(self.cout) {
                for (v, b) in px.iter_mut().zip(&self.bias) {
                    *v += b;
                    if self.relu && *v < 0.0 {
                        *v = 0.0;
                    }
                }
            }
            out.extend_from_slice(&y);
        }
        Ok(Nhwc { h, w, c: self.cout, data: out })
    }
}

/// A 2×2 stride-2 transposed convolution followed by ReLU.
#[derive(Debug, Clone)]
pub struct FastUp {
    /// [cin, 4·cout], columns ordered (ky, kx, co).
    weight: Tensor,
    bias: Vec<f32>,
    cout: usize,
}

impl FastUp {
    /// From candle's [cin, cout, 2, 2] weight and [cout] bias.
    pub fn new(weight: &Tensor, bias: &Tensor) -> Result<Self> {
        let (cin, cout, _, _) = weight.dims4()?;
        let packed = weight.permute((0, 2, 3, 1))?.contiguous()?.reshape((cin, 4 * cout))?;
        Ok(Self { weight: packed, bias: bias.to_vec1::<f32>()?, cout })
    }

    /// Applies the up-convolution.
    pub fn forward(&self, x: &Nhwc) -> Result<Nhwc> {
        let (h, w, co) = (x.h, x.w, self.cout);
        let m = Tensor::from_slice(&x.data, (h * w, x.c), self.weight.device())?;
        let y = m.matmul(&self.weight)?.flatten_all()?.to_vec1::<f32>()?;
        let (oh, ow) = (2 * h, 2 * w);
        let mut out = vec![0.0f32; oh * ow * co];
        for py in 0..h {
            for px in 0..w {
                let src = &y[(py * w + px) * 4 * co..(py * w + px + 1) * 4 * co];
                for ky in 0..2 {
                    for kx in 0..2 {
                        let dst = ((2 * py + ky) * ow + 2 * px + kx) * co;
                        for c in 0..co {
                            out[dst + c] = (src[(ky * 2 + kx) * co + c] + self.bias[c]).max(0.0);
                        }
                    }
                }
            }
        }
        Ok(Nhwc { h: oh, w: ow, c: co, data: out })
    }
}
