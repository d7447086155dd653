//! The channels-last feature map, the pool its buffers come from, and the element-wise
//! operations of the network (pooling, upsampling, the confidence multiply, the sigmoid) with
//! their backward passes.

use candle_core::{Device, Result, Tensor};

use super::same_size;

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
    /// At most this many values are kept idle (4 GiB): a frame of the full model needs about
    /// 115 MB, a training step's tapes (batch 4 at 336²) about 1.9 GB, which at a 1 GiB cap
    /// were page-faulted in afresh every step (a fifth of the step's time in the kernel).
    const KEEP: usize = 1 << 30;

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
    pub(super) fn any(h: usize, w: usize, c: usize) -> Self {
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

    /// The channel concatenation of `parts`, borrowed when there is one part.
    pub(super) fn joined<'a>(parts: &[&'a Nhwc]) -> std::borrow::Cow<'a, Nhwc> {
        match parts {
            [x] => std::borrow::Cow::Borrowed(*x),
            _ => std::borrow::Cow::Owned(Nhwc::cat(parts)),
        }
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
