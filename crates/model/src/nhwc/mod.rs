//! A CPU fast path for the network's layers: channels-last (NHWC) feature maps; 3×3
//! convolutions from a zero-padded copy of the input (which is also where channel
//! concatenations happen), by an AVX-512 kernel for 16 and 32 outputs, a direct kernel for
//! at most 8, and otherwise three matrix products per band of rows read straight from the
//! padded copy, with the bias and ReLU applied while the band is still in cache; 2×2
//! up-convolutions as one product and a scatter; buffers reused from map to map (see
//! docs/model.md). Same weights and same results as the candle layers (checked by
//! `tests/nhwc.rs`), and the backward pass of each operation for training on the CPU (checked
//! against candle's autodiff by `tests/gradients.rs`). Split by concern: `map` (the feature
//! map, its buffer pool and the element-wise operations), `bands` (how work is shared over the
//! cores, and the matrix product), `conv` and `up` (the layers, forward and backward).

use std::sync::atomic::{AtomicU8, Ordering};

use candle_core::Result;

mod bands;
mod conv;
mod map;
mod up;

pub use conv::FastConv;
pub use map::Nhwc;
pub use up::FastUp;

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
pub(crate) fn mask_by_relu(dy: &mut Nhwc, out: &Nhwc) {
    dy.data.iter_mut().zip(&out.data).for_each(|(g, &y)| {
        if y <= 0.0 {
            *g = 0.0;
        }
    });
}

pub(crate) fn same_size(what: &str, a: &Nhwc, b: &Nhwc) -> Result<()> {
    if (a.h, a.w, a.c) != (b.h, b.w, b.c) || a.data.len() != a.h * a.w * a.c {
        return Err(candle_core::Error::Msg(format!(
            "{what}: gradient {}×{}×{} for a map of {}×{}×{}",
            a.h, a.w, a.c, b.h, b.w, b.c
        )));
    }
    Ok(())
}
