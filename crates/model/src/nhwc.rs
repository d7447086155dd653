//! A CPU fast path for the network's layers: channels-last (NHWC) feature maps; 3×3
//! convolutions from a zero-padded copy of the input (which is also where channel
//! concatenations happen), by an AVX-512 kernel for 16 and 32 outputs, a direct kernel for
//! at most 8, and otherwise three matrix products per band of rows read straight from the
//! padded copy, with the bias and ReLU applied while the band is still in cache; 2×2
//! up-convolutions as one product and a scatter; buffers reused from map to map (see
//! docs/model.md). Same weights and same results as the candle layers (checked by
//! `tests/nhwc.rs`); candle still runs everything else, and every non-CPU device.

use std::sync::atomic::{AtomicU8, Ordering};

use candle_core::{Device, Result, Tensor};

/// The instruction sets the convolution kernels are written for, best first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kernel {
    /// The 16- and 32-output kernel (and everything below).
    Avx512,
    /// The direct kernel compiled for AVX2.
    Avx2,
    /// Plain Rust, whatever the CPU.
    Portable,
}

/// 0: the best the CPU has; otherwise 1 + the forced kernel's index.
static FORCED: AtomicU8 = AtomicU8::new(0);

impl Kernel {
    /// Every kernel, best first.
    pub const ALL: [Kernel; 3] = [Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    /// Whether this CPU can run it.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            Kernel::Portable => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// Whether the fast path may use it now: available, and not above a forced kernel.
    fn allowed(self) -> bool {
        let forced = FORCED.load(Ordering::Relaxed);
        self.available() && (forced == 0 || self as u8 + 1 >= forced)
    }
}

/// Makes the fast path use at best `kernel` (the best the CPU has with `None`), so that every
/// kernel can be tested and compared on one CPU. Process-wide; an error if the CPU lacks it.
pub fn force_kernel(kernel: Option<Kernel>) -> Result<()> {
    if let Some(k) = kernel {
        if !k.available() {
            return Err(candle_core::Error::Msg(format!("this CPU cannot run the {k:?} kernel")));
        }
    }
    FORCED.store(kernel.map_or(0, |k| k as u8 + 1), Ordering::Relaxed);
    Ok(())
}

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

/// Feature-map buffers kept for reuse. A fresh multi-megabyte allocation is mapped from the
/// OS and page-faulted in on its first write, which cost as much as the convolution itself at
/// full resolution (half of a 16→16 layer's time went to the kernel's page faults); a map's
/// buffer comes back here when the map is dropped.
mod buffers {
    use std::sync::Mutex;

    /// Smaller buffers are left to the allocator, which reuses them well.
    const SMALLEST: usize = 1 << 16;
    /// At most this many values are kept idle (1 GiB), enough for a frame of the full model.
    const KEEP: usize = 1 << 28;

    static FREE: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

    /// `n` values, in a kept buffer when one is large enough: whatever that buffer held, or
    /// zeros where it was shorter. For maps whose every value is about to be written.
    pub(super) fn any(n: usize) -> Vec<f32> {
        let kept = (n >= SMALLEST).then(|| FREE.lock().ok()).flatten().and_then(|mut free| {
            let best = (0..free.len()).filter(|&i| free[i].capacity() >= n).min_by_key(|&i| free[i].capacity())?;
            Some(free.swap_remove(best))
        });
        // A fresh buffer is calloc's: its pages are zeroed lazily, where the kernels write.
        let Some(mut v) = kept else { return vec![0.0; n] };
        v.truncate(n);
        v.resize(n, 0.0);
        v
    }

    /// Keeps a buffer for a later [`any`], unless it is small or enough are kept.
    pub(super) fn recycle(v: Vec<f32>) {
        if v.capacity() < SMALLEST {
            return;
        }
        if let Ok(mut free) = FREE.lock() {
            if free.iter().map(Vec::capacity).sum::<usize>() + v.capacity() <= KEEP {
                free.push(v);
            }
        }
    }
}

impl Drop for Nhwc {
    fn drop(&mut self) {
        buffers::recycle(std::mem::take(&mut self.data));
    }
}

impl Nhwc {
    /// A map whose values are unspecified (a reused buffer's), for code that writes them all.
    fn any(h: usize, w: usize, c: usize) -> Self {
        Self { h, w, c, data: buffers::any(h * w * c) }
    }

    /// The planes (each h×w, row-major) interleaved channels last.
    pub fn from_planes(h: usize, w: usize, planes: &[&[f32]]) -> Self {
        let mut map = Self::any(h, w, planes.len());
        for (px, out) in map.data.chunks_exact_mut(planes.len()).enumerate() {
            for (o, plane) in out.iter_mut().zip(planes) {
                *o = plane[px];
            }
        }
        map
    }

    /// A copy of its values: the map's own buffer goes back to be reused, so that what the
    /// network hands out never drains the kept buffers (which would page-fault fresh ones in
    /// on every frame).
    pub fn into_data(self) -> Vec<f32> {
        self.data.clone()
    }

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
        let mut out = Nhwc::any(h, w, c);
        let mut offset = 0;
        for p in parts {
            for (d, s) in out.data.chunks_exact_mut(c).zip(p.data.chunks_exact(p.c)) {
                d[offset..offset + p.c].copy_from_slice(s);
            }
            offset += p.c;
        }
        out
    }

    /// 2×2 max-pooling, stride 2.
    pub fn max_pool2(&self) -> Nhwc {
        let (h, w, c) = (self.h / 2, self.w / 2, self.c);
        let mut out = Nhwc::any(h, w, c);
        for y in 0..h {
            for x in 0..w {
                let o = &mut out.data[(y * w + x) * c..(y * w + x + 1) * c];
                let i = (2 * y * self.w + 2 * x) * c;
                o.copy_from_slice(&self.data[i..i + c]);
                for (dy, dx) in [(0, 1), (1, 0), (1, 1)] {
                    let i = ((2 * y + dy) * self.w + 2 * x + dx) * c;
                    for (o, v) in o.iter_mut().zip(&self.data[i..i + c]) {
                        *o = o.max(*v);
                    }
                }
            }
        }
        out
    }

    /// Nearest-neighbour 2× upsampling.
    pub fn upsample2(&self) -> Nhwc {
        let (h, w, c) = (self.h * 2, self.w * 2, self.c);
        let mut out = Nhwc::any(h, w, c);
        for (px, o) in out.data.chunks_exact_mut(c).enumerate() {
            let i = ((px / w / 2) * self.w + (px % w) / 2) * c;
            o.copy_from_slice(&self.data[i..i + c]);
        }
        out
    }

    /// Element-wise product with a one-channel map of the same size.
    pub fn scale_by(&self, map: &Nhwc) -> Nhwc {
        let mut out = Nhwc::any(self.h, self.w, self.c);
        for ((o, v), s) in out.data.chunks_exact_mut(self.c).zip(self.data.chunks_exact(self.c)).zip(&map.data) {
            o.iter_mut().zip(v).for_each(|(o, v)| *o = v * s);
        }
        out
    }
}

/// Output pixels per band: large enough for an efficient product, small enough that a band's
/// rows stay in cache.
const BAND_PIXELS: usize = 768;

/// `dst (m×n) = lhs (m×k) · rhs (k×n)`, or `+=` with `accumulate`, on this thread. Element
/// (i, j) of `lhs` is `lhs[i * rows + j * cols]` for its strides `(rows, cols)`: rows may
/// overlap (a convolution's taps) or run down the memory (a transposed map); `dst` and `rhs`
/// are dense row-major.
#[allow(unsafe_code)]
fn matmul(
    dst: &mut [f32],
    lhs: &[f32],
    (rows, cols): (usize, usize),
    rhs: &[f32],
    (m, n, k): (usize, usize, usize),
    accumulate: bool,
) {
    assert!(
        m > 0 && k > 0 && dst.len() >= m * n && lhs.len() > (m - 1) * rows + (k - 1) * cols && rhs.len() >= k * n,
        "matrix sizes"
    );
    // SAFETY: the assert bounds every element gemm touches: dst is m×n with row stride n, lhs
    // m×k with the given strides, rhs k×n with row stride n and column stride 1; `dst` is a
    // unique borrow, so it overlaps neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            cols as isize,
            rows as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// The cores the fast path shares its bands over (asked once: the query reads cgroup files).
fn threads() -> usize {
    static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *THREADS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Rows per band for an h×w output: at most [`BAND_PIXELS`] pixels, and a number of bands
/// that the cores share evenly (two bands of 11 rows at 21×21, not one of 21).
fn rows_per_band(h: usize, w: usize) -> usize {
    let threads = threads();
    let bands = h.div_ceil((BAND_PIXELS / w).max(1)).next_multiple_of(threads);
    h.div_ceil(bands).max(1)
}

/// Splits `out` into bands of `band_len` values and runs `work(band_index, band, scratch)` on
/// every core, each thread taking the next band not yet taken and keeping one scratch buffer
/// for all of them (so that per-band temporaries are allocated and zeroed once per thread).
fn for_each_band(out: &mut [f32], band_len: usize, work: impl Fn(usize, &mut [f32], &mut Vec<f32>) + Sync) {
    let threads = threads();
    let single = band_len >= out.len();
    let bands = std::sync::Mutex::new(out.chunks_mut(band_len.max(1)).enumerate());
    let run = || {
        let mut scratch = Vec::new();
        // The lock is held only to take a band: a poisoned one means another thread panicked,
        // and its panic is what the scope reports.
        while let Some((i, band)) = bands.lock().ok().and_then(|mut b| b.next()) {
            work(i, band, &mut scratch);
        }
    };
    if threads <= 1 || single {
        run();
        return;
    }
    std::thread::scope(|scope| {
        for _ in 1..threads {
            scope.spawn(run);
        }
        run();
    });
}

/// The channel concatenation of `parts` with a one-pixel zero border: (h+2)×(w+2) pixels.
/// With it a 3×3 convolution needs no bounds checks, and the three taps of a kernel row are
/// `3·c` contiguous values: output pixel (y, x) reads padded row y + ky from column x.
fn padded_cat(parts: &[&Nhwc]) -> Nhwc {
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
    /// From candle's [cout, cin, k, k] weight and [cout] bias.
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
            let cat;
            let x = match parts {
                [x] => *x,
                _ => {
                    cat = Nhwc::cat(parts);
                    &cat
                }
            };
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

// ---------------------------------------------------------------------------------------------
// Backward passes: what training needs of each operation, on the same maps and kernels.

/// Rows per band for the weight gradients' products of an h×w map: a larger band than the
/// forward's (the product's length is the band's pixels), the bands still shared evenly.
fn rows_per_gradient_band(h: usize, w: usize) -> usize {
    const PIXELS: usize = 4 * BAND_PIXELS;
    let bands = h.div_ceil((PIXELS / w).max(1)).next_multiple_of(threads());
    h.div_ceil(bands).max(1)
}

/// Runs `work(band, acc, scratch)` over bands `0..bands`, thread t taking bands t, t + T, …
/// into its own accumulator of `len` zeros, and returns the accumulators' sum in thread order:
/// a run repeats to the bit (which a resumed training relies on).
fn sum_over_bands(bands: usize, len: usize, work: impl Fn(usize, &mut [f32], &mut Vec<f32>) + Sync) -> Vec<f32> {
    let threads = threads().min(bands).max(1);
    let run = |t: usize| {
        let mut acc = vec![0.0f32; len];
        let mut scratch = Vec::new();
        for band in (t..bands).step_by(threads) {
            work(band, &mut acc, &mut scratch);
        }
        acc
    };
    let run = &run;
    let mut parts = if threads == 1 {
        vec![run(0)]
    } else {
        std::thread::scope(|scope| {
            let others: Vec<_> = (1..threads).map(|t| scope.spawn(move || run(t))).collect();
            let mut parts = vec![run(0)];
            parts.extend(others.into_iter().map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))));
            parts
        })
    };
    let mut total = parts.swap_remove(0);
    for p in &parts {
        total.iter_mut().zip(p).for_each(|(t, v)| *t += v);
    }
    total
}

/// What a layer's backward pass gives: its parameters' gradients (packed as the layer packs
/// its weights; empty when not asked for) and its input's (when asked for).
#[derive(Debug)]
pub struct LayerGrads {
    /// Gradient of the packed weights.
    pub weight: Vec<f32>,
    /// Gradient of the bias.
    pub bias: Vec<f32>,
    /// Gradient of the input (the concatenation of the parts, for a convolution).
    pub input: Option<Nhwc>,
}

/// Zeroes `dy` where the layer's ReLU output was not positive (ReLU passes no gradient there).
fn mask_by_relu(dy: &mut Nhwc, out: &Nhwc) {
    dy.data.iter_mut().zip(&out.data).for_each(|(g, &y)| {
        if y <= 0.0 {
            *g = 0.0;
        }
    });
}

fn same_size(what: &str, a: &Nhwc, b: &Nhwc) -> Result<()> {
    if (a.h, a.w, a.c) != (b.h, b.w, b.c) || a.data.len() != a.h * a.w * a.c {
        return Err(candle_core::Error::Msg(format!(
            "{what}: gradient {}×{}×{} for a map of {}×{}×{}",
            a.h, a.w, a.c, b.h, b.w, b.c
        )));
    }
    Ok(())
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
                let cat;
                let x = match parts {
                    [x] => *x,
                    _ => {
                        cat = Nhwc::cat(parts);
                        &cat
                    }
                };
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

impl Nhwc {
    /// The gradient of this map through [`Nhwc::max_pool2`] (which gave `pooled`), for the
    /// pooled map's gradient `dy`: each value to the first maximum of its window.
    pub fn max_pool2_backward(&self, pooled: &Nhwc, dy: &Nhwc) -> Result<Nhwc> {
        same_size("max-pool backward", dy, pooled)?;
        let (h, w, c) = (pooled.h, pooled.w, self.c);
        let mut dx = Nhwc::any(self.h, self.w, c);
        dx.data.fill(0.0);
        for y in 0..h {
            for x in 0..w {
                let o = (y * w + x) * c;
                for ch in 0..c {
                    let best = pooled.data[o + ch];
                    let at = [(0, 0), (0, 1), (1, 0), (1, 1)]
                        .into_iter()
                        .map(|(dy, dx)| ((2 * y + dy) * self.w + 2 * x + dx) * c + ch)
                        .find(|&i| self.data[i] == best);
                    if let Some(i) = at {
                        dx.data[i] = dy.data[o + ch];
                    }
                }
            }
        }
        Ok(dx)
    }

    /// The gradient through [`Nhwc::upsample2`] for the upsampled map's gradient: the sum of
    /// each 2×2 block.
    pub fn upsample2_backward(dy: &Nhwc) -> Nhwc {
        let (h, w, c) = (dy.h / 2, dy.w / 2, dy.c);
        let mut dx = Nhwc::any(h, w, c);
        for y in 0..h {
            for x in 0..w {
                let o = &mut dx.data[(y * w + x) * c..(y * w + x + 1) * c];
                o.fill(0.0);
                for (ky, kx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let i = ((2 * y + ky) * dy.w + 2 * x + kx) * c;
                    o.iter_mut().zip(&dy.data[i..i + c]).for_each(|(o, g)| *o += g);
                }
            }
        }
        dx
    }

    /// The gradients through `self.scale_by(by)` for the product's gradient `dy`: of this map
    /// (`dy · by`) and of the one-channel scale (the sum over channels of `dy · self`).
    pub fn scale_by_backward(&self, by: &Nhwc, dy: &Nhwc) -> Result<(Nhwc, Nhwc)> {
        same_size("scale backward", dy, self)?;
        let mut dx = Nhwc::any(self.h, self.w, self.c);
        let mut ds = Nhwc::any(self.h, self.w, 1);
        let rows = dx.data.chunks_exact_mut(self.c).zip(&mut ds.data);
        for (((dx, ds), g), (x, s)) in
            rows.zip(dy.data.chunks_exact(self.c)).zip(self.data.chunks_exact(self.c).zip(&by.data))
        {
            dx.iter_mut().zip(g).for_each(|(d, g)| *d = g * s);
            *ds = g.iter().zip(x).map(|(g, x)| g * x).sum();
        }
        Ok((dx, ds))
    }

    /// The gradient through an element-wise sigmoid that gave this map, for its gradient `dy`.
    pub fn sigmoid_backward(&self, dy: &Nhwc) -> Result<Nhwc> {
        same_size("sigmoid backward", dy, self)?;
        let mut dx = Nhwc::any(self.h, self.w, self.c);
        dx.data.iter_mut().zip(&dy.data).zip(&self.data).for_each(|((d, g), s)| *d = g * s * (1.0 - s));
        Ok(dx)
    }

    /// Element-wise sigmoid, in place.
    pub fn sigmoid(mut self) -> Nhwc {
        self.data.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
        self
    }

    /// The channels `from..from + c` as a map of their own (a concatenation's part).
    pub fn channels(&self, from: usize, c: usize) -> Nhwc {
        let mut out = Nhwc::any(self.h, self.w, c);
        for (o, s) in out.data.chunks_exact_mut(c).zip(self.data.chunks_exact(self.c)) {
            o.copy_from_slice(&s[from..from + c]);
        }
        out
    }

    /// Adds `other` (same size) into this map.
    pub fn add_assign(&mut self, other: &Nhwc) {
        self.data.iter_mut().zip(&other.data).for_each(|(a, b)| *a += b);
    }
}
