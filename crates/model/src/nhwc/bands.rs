//! How the fast path shares its work over the cores, and its one matrix product.

/// Output pixels per band: large enough for an efficient product, small enough that a band's
/// rows stay in cache.
pub(super) const BAND_PIXELS: usize = 768;

/// `dst (m×n) = lhs (m×k) · rhs (k×n)`, or `+=` with `accumulate`, on this thread. Element
/// (i, j) of `lhs` is `lhs[i * rows + j * cols]` for its strides `(rows, cols)`: rows may
/// overlap (a convolution's taps) or run down the memory (a transposed map); `dst` and `rhs`
/// are dense row-major.
#[allow(unsafe_code)]
pub(super) fn matmul(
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
pub(super) fn threads() -> usize {
    static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *THREADS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Rows per band for an h×w output: at most [`BAND_PIXELS`] pixels, and a number of bands
/// that the cores share evenly (two bands of 11 rows at 21×21, not one of 21).
pub(super) fn rows_per_band(h: usize, w: usize) -> usize {
    let threads = threads();
    let bands = h.div_ceil((BAND_PIXELS / w).max(1)).next_multiple_of(threads);
    h.div_ceil(bands).max(1)
}

/// Splits `out` into bands of `band_len` values and runs `work(band_index, band, scratch)` on
/// every core, each thread taking the next band not yet taken and keeping one scratch buffer
/// for all of them (so that per-band temporaries are allocated and zeroed once per thread).
pub(super) fn for_each_band(out: &mut [f32], band_len: usize, work: impl Fn(usize, &mut [f32], &mut Vec<f32>) + Sync) {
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

/// Rows per band for the weight gradients' products of an h×w map: a larger band than the
/// forward's (the product's length is the band's pixels), the bands still shared evenly.
pub(super) fn rows_per_gradient_band(h: usize, w: usize) -> usize {
    const PIXELS: usize = 4 * BAND_PIXELS;
    let bands = h.div_ceil((PIXELS / w).max(1)).next_multiple_of(threads());
    h.div_ceil(bands).max(1)
}

/// Runs `work(band, acc, scratch)` over bands `0..bands`, thread t taking bands t, t + T, …
/// into its own accumulator of `len` zeros, and returns the accumulators' sum in thread order:
/// a run repeats to the bit (which a resumed training relies on).
pub(super) fn sum_over_bands(
    bands: usize,
    len: usize,
    work: impl Fn(usize, &mut [f32], &mut Vec<f32>) + Sync,
) -> Vec<f32> {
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
