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

/// Pixels of the im2col matrix per matrix product: large enough for an efficient product,
/// small enough that a band's im2col stays in cache.
const BAND_PIXELS: usize = 768;

/// `dst (m×n) += lhs (m×k) · rhs (k×n)`, all row-major and dense, on this thread.
#[allow(unsafe_code)]
fn matmul_acc(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, n: usize, k: usize) {
    assert!(dst.len() >= m * n && lhs.len() >= m * k && rhs.len() >= k * n, "matrix sizes");
    // SAFETY: the assert bounds every element gemm touches: dst is m×n with row stride n, lhs
    // m×k with row stride k, rhs k×n with row stride n, all with column stride 1; `dst` is a
    // unique borrow, so it overlaps neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            true,
            lhs.as_ptr(),
            1,
            k as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// Splits `out` into bands of `band_len` values and runs `work(band_index, band)` on every
/// core, each thread taking every n-th band.
fn for_each_band(out: &mut [f32], band_len: usize, work: impl Fn(usize, &mut [f32]) + Sync) {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let bands: Vec<(usize, &mut [f32])> = out.chunks_mut(band_len.max(1)).enumerate().collect();
    if threads <= 1 || bands.len() <= 1 {
        bands.into_iter().for_each(|(i, b)| work(i, b));
        return;
    }
    let mut per_thread: Vec<Vec<(usize, &mut [f32])>> = (0..threads).map(|_| Vec::new()).collect();
    for (n, band) in bands.into_iter().enumerate() {
        per_thread[n % threads].push(band);
    }
    std::thread::scope(|scope| {
        for jobs in per_thread {
            let work = &work;
            scope.spawn(move || jobs.into_iter().for_each(|(i, b)| work(i, b)));
        }
    });
}

/// Output widths up to this go through the direct 3×3 kernel: a matrix product with so few
/// columns runs far below peak, and the im2col copy costs more than the arithmetic.
const DIRECT_MAX_COUT: usize = 8;

/// A k×k "same" convolution (k = 1 or 3) with its weights packed for channels-last input.
#[derive(Debug, Clone)]
pub struct FastConv {
    /// [k·k·cin, cout], rows ordered (ky, kx, ci).
    weight: Vec<f32>,
    /// The same rows padded to [`DIRECT_MAX_COUT`] columns, for the direct kernel.
    padded: Vec<f32>,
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
        let packed = weight.permute((2, 3, 1, 0))?.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let padded = if k == 3 && cout <= DIRECT_MAX_COUT {
            packed
                .chunks(cout)
                .flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, DIRECT_MAX_COUT - cout)))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Self { weight: packed, padded, bias: bias.to_vec1::<f32>()?, k, cin, cout, relu })
    }

    /// Applies the convolution: bands of rows in parallel, each an im2col (for 3×3) and one
    /// product accumulated onto the bias, then ReLU while the band is in cache.
    pub fn forward(&self, x: &Nhwc) -> Result<Nhwc> {
        if x.c != self.cin {
            return Err(candle_core::Error::Msg(format!("conv expects {} channels, got {}", self.cin, x.c)));
        }
        let (h, w, cin, k, cout) = (x.h, x.w, x.c, self.k, self.cout);
        let cols = k * k * cin;
        let rows_per_band = (BAND_PIXELS / w).max(1);
        let mut out: Vec<f32> = std::iter::repeat_n(&self.bias, h * w).flatten().copied().collect();
        for_each_band(&mut out, rows_per_band * w * cout, |band, dst| {
            let y0 = band * rows_per_band;
            let pixels = dst.len() / cout;
            if k == 1 {
                matmul_acc(dst, &x.data[y0 * w * cin..(y0 * w + pixels) * cin], &self.weight, pixels, cout, cin);
            } else if !self.padded.is_empty() {
                self.direct3(x, y0, dst);
            } else {
                let m = im2col3(x, y0, pixels / w);
                matmul_acc(dst, &m, &self.weight, pixels, cout, cols);
            }
            if self.relu {
                dst.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        });
        Ok(Nhwc { h, w, c: cout, data: out })
    }
}

impl FastConv {
    /// The 3×3 convolution of the band starting at row `y0` computed pixel by pixel, without
    /// an im2col: for each tap and input channel, one fixed-width multiply-add over the
    /// (padded) output channels, which the compiler vectorizes. `dst` holds the bias.
    fn direct3(&self, x: &Nhwc, y0: usize, dst: &mut [f32]) {
        const N: usize = DIRECT_MAX_COUT;
        let (h, w, cin, cout) = (x.h, x.w, x.c, self.cout);
        for (i, out) in dst.chunks_exact_mut(cout).enumerate() {
            let (y, xx) = (y0 + i / w, i % w);
            let mut acc = [0.0f32; N];
            acc[..cout].copy_from_slice(out);
            for (ty, sy) in [y.wrapping_sub(1), y, y + 1].into_iter().enumerate() {
                if sy >= h {
                    continue;
                }
                for (tx, sx) in [xx.wrapping_sub(1), xx, xx + 1].into_iter().enumerate() {
                    if sx >= w {
                        continue;
                    }
                    let src = &x.data[(sy * w + sx) * cin..(sy * w + sx + 1) * cin];
                    let taps = &self.padded[(ty * 3 + tx) * cin * N..(ty * 3 + tx + 1) * cin * N];
                    for (v, wrow) in src.iter().zip(taps.chunks_exact(N)) {
                        for c in 0..N {
                            acc[c] += v * wrow[c];
                        }
                    }
                }
            }
            out.copy_from_slice(&acc[..cout]);
        }
    }
}

/// The 3×3 im2col rows of `rows` image rows from `y0`: per pixel its nine neighbours'
/// channels, (ky, kx, ci) order, zeros beyond the border.
fn im2col3(x: &Nhwc, y0: usize, rows: usize) -> Vec<f32> {
    let (h, w, cin) = (x.h, x.w, x.c);
    let mut m = Vec::with_capacity(rows * w * 9 * cin);
    let zeros = vec![0.0f32; 3 * cin];
    for y in y0..y0 + rows {
        for xx in 0..w {
            for sy in [y.wrapping_sub(1), y, y + 1] {
                if sy >= h {
                    // Above the first row (wrapped) or below the last: zero padding.
                    m.extend_from_slice(&zeros);
                } else if xx > 0 && xx + 1 < w {
                    // Inside: the three neighbours of a row are contiguous in channels-last order.
                    let src = (sy * w + xx - 1) * cin;
                    m.extend_from_slice(&x.data[src..src + 3 * cin]);
                } else {
                    for sx in [xx.wrapping_sub(1), xx, xx + 1] {
                        if sx >= w {
                            m.extend_from_slice(&zeros[..cin]);
                        } else {
                            let src = (sy * w + sx) * cin;
                            m.extend_from_slice(&x.data[src..src + cin]);
                        }
                    }
                }
            }
        }
    }
    m
}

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
    /// From candle's [cin, cout, 2, 2] weight and [cout] bias.
    pub fn new(weight: &Tensor, bias: &Tensor) -> Result<Self> {
        let (cin, cout, _, _) = weight.dims4()?;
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
        let mut out = vec![0.0f32; 2 * h * ow * co];
        // One band = one input row = two output rows.
        for_each_band(&mut out, 2 * ow * co, |py, dst| {
            let mut y = vec![0.0f32; w * 4 * co];
            matmul_acc(&mut y, &x.data[py * w * x.c..(py + 1) * w * x.c], &self.weight, w, 4 * co, x.c);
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
        Ok(Nhwc { h: 2 * h, w: ow, c: co, data: out })
    }
}
