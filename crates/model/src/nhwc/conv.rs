//! 3×3 and 1×1 convolutions: the forward kernels (AVX-512, direct, matrix product) and the
//! backward pass, whose input gradient runs on the same kernels.

use candle_core::{Device, Result, Tensor};

use super::bands::{for_each_band, matmul, rows_per_band, rows_per_gradient_band, sum_over_bands};
use super::map::Nhwc;
use super::{mask_by_relu, same_size, Kernel, LayerGrads};

/// The channel concatenation of `parts` with a one-pixel zero border: (h+2)×(w+2) pixels.
/// With it a 3×3 convolution needs no bounds checks, and the three taps of a kernel row are
/// `3·c` contiguous values: output pixel (y, x) reads padded row y + ky from column x.
pub(super) fn padded_cat(parts: &[&Nhwc]) -> Nhwc {
    let (h, w) = (parts[0].h, parts[0].w);
    let c: usize = parts.iter().map(|p| p.c).sum();
    let pw = w + 2;
    let mut padded = Nhwc::any(h + 2, pw, c);
    // Bands of padded rows in parallel, borders zeroed (the buffer is a reused one).
    let rows = 16;
    for_each_band(&mut padded.data, rows * pw * c, |band, dst, _| {
        for (r, row) in dst.chunks_exact_mut(pw * c).enumerate() {
            let y = (band * rows + r).wrapping_sub(1);
            if y >= h {
                row.fill(0.0);
                continue;
            }
            row[..c].fill(0.0);
            row[(w + 1) * c..].fill(0.0);
            let inner = &mut row[c..(w + 1) * c];
            if let [p] = parts {
                inner.copy_from_slice(&p.data[y * w * c..(y + 1) * w * c]);
                continue;
            }
            let mut offset = 0;
            for p in parts {
                let src = p.data[y * w * p.c..(y + 1) * w * p.c].chunks_exact(p.c);
                for (d, s) in inner.chunks_exact_mut(c).zip(src) {
                    d[offset..offset + p.c].copy_from_slice(s);
                }
                offset += p.c;
            }
        }
    });
    padded
}

/// Output widths up to this (but above one, which has its own kernel) go through the direct
/// 3×3 kernel: a matrix product with so few columns runs far below peak. At 16 the product is
/// already faster, even from 1–3 input channels.
const DIRECT_MAX_COUT: usize = 8;

/// A k×k "same" convolution (k = 1 or 3) with its weights packed for channels-last input.
#[derive(Debug, Clone)]
pub struct FastConv {
    /// [k·k·cin, cout], rows ordered (ky, kx, ci).
    weight: Vec<f32>,
    /// The same rows padded to [`DIRECT_MAX_COUT`] columns, for the direct kernel; empty for
    /// the other kernels.
    padded: Vec<f32>,
    bias: Vec<f32>,
    k: usize,
    cin: usize,
    cout: usize,
    relu: bool,
}

impl FastConv {
    /// From candle's `[cout, cin, k, k]` weight and `[cout]` bias.
    pub fn new(weight: &Tensor, bias: &Tensor, relu: bool) -> Result<Self> {
        let (cout, cin, k, k2) = weight.dims4()?;
        // The kernels index the bias and the packed weight by these sizes without checks.
        if !(k == k2 && (k == 1 || k == 3)) || cin == 0 || cout == 0 {
            return Err(candle_core::Error::Msg(format!(
                "fast conv: weight {:?} is not [cout, cin, k, k] with k 1 or 3",
                weight.dims()
            )));
        }
        if bias.dims() != [cout] {
            return Err(candle_core::Error::Msg(format!("fast conv: bias {:?} for {cout} outputs", bias.dims())));
        }
        let packed = weight.permute((2, 3, 1, 0))?.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        Ok(Self::from_packed(packed, bias.to_vec1::<f32>()?, k, cin, cout, relu))
    }

    /// From weights already packed as [`FastConv::weight`] is (sizes checked by the caller).
    fn from_packed(weight: Vec<f32>, bias: Vec<f32>, k: usize, cin: usize, cout: usize, relu: bool) -> Self {
        let padded = if k == 3 && (2..=DIRECT_MAX_COUT).contains(&cout) {
            weight
                .chunks(cout)
                .flat_map(|row| row.iter().copied().chain(std::iter::repeat_n(0.0, DIRECT_MAX_COUT - cout)))
                .collect()
        } else {
            Vec::new()
        };
        Self { weight, padded, bias, k, cin, cout, relu }
    }

    /// Applies the convolution to one map.
    pub fn forward(&self, x: &Nhwc) -> Result<Nhwc> {
        self.forward_cat(&[x])
    }

    /// Applies the convolution to the channel concatenation of `parts` (same size, channels
    /// adding up to the input width) without building the concatenation: bands of rows in
    /// parallel, each by the kernel that suits the layer's width (see the module docs).
    pub fn forward_cat(&self, parts: &[&Nhwc]) -> Result<Nhwc> {
        let first = parts.first().ok_or_else(|| candle_core::Error::Msg("conv of no input".into()))?;
        let (h, w) = (first.h, first.w);
        let cin: usize = parts.iter().map(|p| p.c).sum();
        if cin != self.cin || parts.iter().any(|p| (p.h, p.w) != (h, w) || p.data.len() != h * w * p.c) {
            let shapes: Vec<String> = parts.iter().map(|p| format!("{}×{}×{}", p.h, p.w, p.c)).collect();
            return Err(candle_core::Error::Msg(format!(
                "conv expects {} channels of one size, got {}",
                self.cin,
                shapes.join(" + ")
            )));
        }
        let cout = self.cout;
        let rows_per_band = rows_per_band(h, w);
        let mut out = Nhwc::any(h, w, cout);
        if self.k == 1 {
            let x = Nhwc::joined(parts);
            for_each_band(&mut out.data, rows_per_band * w * cout, |band, dst, _| {
                let p0 = band * rows_per_band * w;
                let pixels = dst.len() / cout;
                matmul(dst, &x.data[p0 * cin..(p0 + pixels) * cin], (cin, 1), &self.weight, (pixels, cout, cin), false);
                self.finish(dst.chunks_exact_mut(cout));
            });
            return Ok(out);
        }
        let p = padded_cat(parts);
        for_each_band(&mut out.data, rows_per_band * w * cout, |band, dst, scratch| {
            let y0 = band * rows_per_band;
            let rows = dst.len() / (w * cout);
            if self.cout == 1 {
                self.direct3_single(&p, y0, dst);
            } else if self.blocked3(&p, y0, dst) {
                // Done by the AVX-512 kernel.
            } else if !self.padded.is_empty() {
                self.direct3(&p, y0, dst);
            } else {
                self.gemm3(&p, y0, rows, dst, scratch);
            }
        });
        Ok(out)
    }

    /// Adds the bias to each output pixel and applies ReLU where the layer has it.
    fn finish<'a>(&self, pixels: impl Iterator<Item = &'a mut [f32]>) {
        for px in pixels {
            for (v, b) in px.iter_mut().zip(&self.bias) {
                *v += b;
                if self.relu {
                    *v = v.max(0.0);
                }
            }
        }
    }

    /// `rows` output rows from `y0` as three products, one per kernel row, over the padded
    /// grid (w + 2 pixels a row, the two past the edge computed and dropped).
    fn gemm3(&self, p: &Nhwc, y0: usize, rows: usize, dst: &mut [f32], grid: &mut Vec<f32>) {
        let (pw, cin, cout) = (p.w, self.cin, self.cout);
        let w = pw - 2;
        let m = rows * pw - 2;
        // Overwritten by the first product: only its size matters.
        grid.resize(m * cout, 0.0);
        for ky in 0..3 {
            let lhs = &p.data[(y0 + ky) * pw * cin..];
            let rhs = &self.weight[ky * 3 * cin * cout..(ky + 1) * 3 * cin * cout];
            matmul(grid, lhs, (cin, 1), rhs, (m, cout, 3 * cin), ky > 0);
        }
        for (r, out_row) in dst.chunks_exact_mut(w * cout).enumerate() {
            out_row.copy_from_slice(&grid[r * pw * cout..(r * pw + w) * cout]);
            self.finish(out_row.chunks_exact_mut(cout));
        }
    }

    /// The band from row `y0` pixel by pixel (see [`FastConv::direct3_body`]), compiled for
    /// AVX2 where the CPU has it: the portable build's vectors are half as wide.
    fn direct3(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if Kernel::Avx2.allowed() {
            // SAFETY: `direct3_avx2` needs AVX2, which this CPU has (`allowed` checks).
            #[allow(unsafe_code)]
            return unsafe { self.direct3_avx2(p, y0, dst) };
        }
        self.direct3_body(p, y0, dst)
    }

    /// The band from row `y0` by the AVX-512 kernel, for 16 or 32 outputs on a CPU that has
    /// AVX-512; false (and nothing written) otherwise. There it runs at 1.5–2× the matrix
    /// product's speed, whose packing costs as much as the arithmetic with so few columns.
    fn blocked3(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if Kernel::Avx512.allowed() {
            // SAFETY: the kernel needs AVX-512F, which this CPU has (`allowed` checks).
            #[allow(unsafe_code)]
            match self.cout {
                16 => unsafe { self.blocked3_avx512::<1, 8>(p, y0, dst) },
                32 => unsafe { self.blocked3_avx512::<2, 6>(p, y0, dst) },
                _ => return false,
            }
            return true;
        }
        let _ = (p, y0, dst);
        false
    }

    /// P pixels of a row at a time, V·16 = cout outputs each, with AVX-512: per input value
    /// one weight row in V registers, multiplied into the P pixels' accumulators (P chains,
    /// enough to cover the multiply-add's latency on both of its ports).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[allow(unsafe_code)]
    unsafe fn blocked3_avx512<const V: usize, const P: usize>(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) {
        use std::arch::x86_64::*;
        let (pw, cin, n) = (p.w, self.cin, 16 * V);
        let w = pw - 2;
        let row = 3 * cin;
        let rows = dst.len() / (w * n);
        assert!(n == self.cout && self.weight.len() == 3 * row * n && p.data.len() >= (y0 + rows + 2) * pw * cin);
        let bias: [__m512; V] = std::array::from_fn(|v| unsafe { _mm512_loadu_ps(self.bias.as_ptr().add(16 * v)) });
        let zero = _mm512_setzero_ps();
        for r in 0..rows {
            let y = y0 + r;
            let out_row = &mut dst[r * w * n..(r + 1) * w * n];
            let mut x = 0;
            while x < w {
                let pix = if x + P <= w { P } else { 1 };
                let mut acc = [[zero; V]; P];
                for ky in 0..3 {
                    // SAFETY: pixel (y, x + q) of kernel row ky reads padded values from
                    // ((y + ky)·pw + x + q)·cin to that + 3·cin, inside the asserted length
                    // since y < y0 + rows and x + q < w; the weights hold 3·row rows of n.
                    let src = unsafe { p.data.as_ptr().add(((y + ky) * pw + x) * cin) };
                    let taps = unsafe { self.weight.as_ptr().add(ky * row * n) };
                    for k in 0..row {
                        let wv: [__m512; V] =
                            std::array::from_fn(|v| unsafe { _mm512_loadu_ps(taps.add(k * n + 16 * v)) });
                        if pix == P {
                            for (q, a) in acc.iter_mut().enumerate() {
                                let b = _mm512_set1_ps(unsafe { *src.add(q * cin + k) });
                                for v in 0..V {
                                    a[v] = _mm512_fmadd_ps(b, wv[v], a[v]);
                                }
                            }
                        } else {
                            let b = _mm512_set1_ps(unsafe { *src.add(k) });
                            for v in 0..V {
                                acc[0][v] = _mm512_fmadd_ps(b, wv[v], acc[0][v]);
                            }
                        }
                    }
                }
                for (q, a) in acc.iter().enumerate().take(pix) {
                    let o = &mut out_row[(x + q) * n..(x + q + 1) * n];
                    for v in 0..V {
                        let mut val = _mm512_add_ps(a[v], bias[v]);
                        if self.relu {
                            val = _mm512_max_ps(val, zero);
                        }
                        // SAFETY: `o` holds n = 16·V values.
                        unsafe { _mm512_storeu_ps(o.as_mut_ptr().add(16 * v), val) };
                    }
                }
                x += pix;
            }
        }
    }

    /// [`FastConv::direct3_body`] compiled with AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn direct3_avx2(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) {
        self.direct3_body(p, y0, dst)
    }

    /// Per input value one [`DIRECT_MAX_COUT`]-wide multiply-add over the (padded) output
    /// channels, which the compiler vectorizes, into four accumulators taken in turn so that
    /// the additions do not wait on each other.
    #[inline(always)]
    fn direct3_body(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) {
        const N: usize = DIRECT_MAX_COUT;
        const U: usize = 4;
        let (pw, cin, cout) = (p.w, self.cin, self.cout);
        let w = pw - 2;
        let row = 3 * cin;
        for (i, out) in dst.chunks_exact_mut(cout).enumerate() {
            let (y, x) = (y0 + i / w, i % w);
            let mut acc = [[0.0f32; N]; U];
            for ky in 0..3 {
                let start = ((y + ky) * pw + x) * cin;
                let src = &p.data[start..start + row];
                let taps = &self.padded[ky * row * N..(ky + 1) * row * N];
                let (taps, _) = taps.as_chunks::<N>();
                let (groups, rest) = src.as_chunks::<U>();
                for (g, v) in groups.iter().enumerate() {
                    for u in 0..U {
                        let t = &taps[g * U + u];
                        for c in 0..N {
                            acc[u][c] += v[u] * t[c];
                        }
                    }
                }
                for (v, t) in rest.iter().zip(&taps[groups.len() * U..]) {
                    for c in 0..N {
                        acc[0][c] += v * t[c];
                    }
                }
            }
            for (c, o) in out.iter_mut().enumerate() {
                let v = self.bias[c] + (acc[0][c] + acc[1][c]) + (acc[2][c] + acc[3][c]);
                *o = if self.relu { v.max(0.0) } else { v };
            }
        }
    }

    /// The band from row `y0` for a single output channel: a dot product per kernel row,
    /// summed in eight lanes so that it vectorizes.
    fn direct3_single(&self, p: &Nhwc, y0: usize, dst: &mut [f32]) {
        const L: usize = 8;
        let (pw, cin) = (p.w, self.cin);
        let w = pw - 2;
        let row = 3 * cin;
        for (i, out) in dst.iter_mut().enumerate() {
            let (y, x) = (y0 + i / w, i % w);
            let mut lanes = [0.0f32; L];
            let mut tail = 0.0f32;
            for ky in 0..3 {
                let start = ((y + ky) * pw + x) * cin;
                let src = &p.data[start..start + row];
                let taps = &self.weight[ky * row..(ky + 1) * row];
                let (s8, t8) = (src.chunks_exact(L), taps.chunks_exact(L));
                tail += s8.remainder().iter().zip(t8.remainder()).map(|(a, b)| a * b).sum::<f32>();
                for (s, t) in s8.zip(t8) {
                    for l in 0..L {
                        lanes[l] += s[l] * t[l];
                    }
                }
            }
            let v = lanes.iter().sum::<f32>() + tail + self.bias[0];
            *out = if self.relu { v.max(0.0) } else { v };
        }
    }
}

impl FastConv {
    /// The convolution's name-free size: (k, cin, cout).
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.k, self.cin, self.cout)
    }

    /// The candle-layout [cout, cin, k, k] tensor of weights packed as this layer packs them.
    pub fn unpack_weight(&self, packed: Vec<f32>, device: &Device) -> Result<Tensor> {
        Tensor::from_vec(packed, (self.k, self.k, self.cin, self.cout), device)?.permute((3, 2, 0, 1))?.contiguous()
    }

    /// The convolution whose forward pass is this one's input gradient: the kernel turned by
    /// 180° and its input and output channels swapped, no bias, no ReLU. So the input gradient
    /// runs on the forward's own kernels.
    fn transposed(&self) -> FastConv {
        let (k, cin, cout) = (self.k, self.cin, self.cout);
        let taps = k * k;
        let mut weight = vec![0.0; taps * cout * cin];
        for t in 0..taps {
            let from = &self.weight[(taps - 1 - t) * cin * cout..(taps - t) * cin * cout];
            let to = &mut weight[t * cout * cin..(t + 1) * cout * cin];
            for ci in 0..cin {
                for co in 0..cout {
                    to[co * cin + ci] = from[ci * cout + co];
                }
            }
        }
        FastConv::from_packed(weight, vec![0.0; cin], k, cout, cin, false)
    }

    /// The backward pass of `forward_cat(parts) = out` for the output's gradient `dy`: the
    /// weight and bias gradients when `params` (as products over bands of the padded input,
    /// like the forward's), the input's when `input` (the transposed convolution of `dy`).
    pub fn backward(&self, parts: &[&Nhwc], out: &Nhwc, mut dy: Nhwc, params: bool, input: bool) -> Result<LayerGrads> {
        same_size("conv backward", &dy, out)?;
        let (h, w, cin, cout) = (out.h, out.w, self.cin, self.cout);
        if parts.iter().map(|p| p.c).sum::<usize>() != cin || parts.iter().any(|p| (p.h, p.w) != (h, w)) {
            return Err(candle_core::Error::Msg(format!(
                "conv backward: inputs do not make {cin} channels of {h}×{w}"
            )));
        }
        if self.relu {
            mask_by_relu(&mut dy, out);
        }
        let (mut weight, mut bias) = (Vec::new(), Vec::new());
        if params {
            let wlen = self.weight.len();
            let rows = rows_per_gradient_band(h, w);
            let bands = h.div_ceil(rows);
            let add_bias = |acc: &mut [f32], dy_rows: &[f32]| {
                for px in dy_rows.chunks_exact(cout) {
                    acc.iter_mut().zip(px).for_each(|(a, g)| *a += g);
                }
            };
            let mut acc = if self.k == 1 {
                let x = Nhwc::joined(parts);
                sum_over_bands(bands, wlen + cout, |band, acc, _| {
                    let p0 = band * rows * w;
                    let pixels = (rows * w).min(h * w - p0);
                    let g = &dy.data[p0 * cout..(p0 + pixels) * cout];
                    let (aw, ab) = acc.split_at_mut(wlen);
                    matmul(aw, &x.data[p0 * cin..], (1, cin), g, (cin, cout, pixels), true);
                    add_bias(ab, g);
                })
            } else {
                let p = padded_cat(parts);
                let pw = w + 2;
                sum_over_bands(bands, wlen + cout, |band, acc, grid| {
                    let y0 = band * rows;
                    let rows = rows.min(h - y0);
                    // dy on the padded grid (w + 2 pixels a row), zero on the two columns the
                    // forward computed and dropped, so that one product covers the band.
                    let m = rows * pw - 2;
                    grid.clear();
                    grid.resize(m * cout, 0.0);
                    for r in 0..rows {
                        let src = &dy.data[(y0 + r) * w * cout..(y0 + r + 1) * w * cout];
                        grid[r * pw * cout..(r * pw + w) * cout].copy_from_slice(src);
                    }
                    let (aw, ab) = acc.split_at_mut(wlen);
                    for ky in 0..3 {
                        let lhs = &p.data[(y0 + ky) * pw * cin..];
                        let dst = &mut aw[ky * 3 * cin * cout..(ky + 1) * 3 * cin * cout];
                        matmul(dst, lhs, (1, cin), grid, (3 * cin, cout, m), true);
                    }
                    add_bias(ab, &dy.data[y0 * w * cout..(y0 + rows) * w * cout]);
                })
            };
            bias = acc.split_off(wlen);
            weight = acc;
        }
        let input = if input { Some(self.input_gradient(&dy)?) } else { None };
        Ok(LayerGrads { weight, bias, input })
    }

    /// The input's gradient for an output gradient already masked by the ReLU.
    fn input_gradient(&self, dy: &Nhwc) -> Result<Nhwc> {
        if self.k == 3 {
            return self.transposed().forward(dy);
        }
        let (cin, cout) = (self.cin, self.cout);
        let mut wt = vec![0.0; cin * cout];
        for ci in 0..cin {
            for co in 0..cout {
                wt[co * cin + ci] = self.weight[ci * cout + co];
            }
        }
        let mut dx = Nhwc::any(dy.h, dy.w, cin);
        let rows = rows_per_band(dy.h, dy.w);
        for_each_band(&mut dx.data, rows * dy.w * cin, |band, dst, _| {
            let p0 = band * rows * dy.w;
            let pixels = dst.len() / cin;
            matmul(dst, &dy.data[p0 * cout..(p0 + pixels) * cout], (cout, 1), &wt, (pixels, cin, cout), false);
        });
        Ok(dx)
    }
}
