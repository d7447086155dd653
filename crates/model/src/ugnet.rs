//! UG-Net V3: *Deep Robotic Grasping Prediction with Hierarchical RGB-D Fusion* (Song et al.).
//!
//! Inputs: RGB (B×3×H×W), inpainted depth (B×1×H×W), both min-max scaled to [0, 1], and the
//! confidence net's input (B×2×H×W: raw scaled depth with 0 where missing, and the valid mask).
//! H and W are multiples of 16 (336 in the paper). Outputs, each B×1×H×W: grasp quality Q,
//! cos 2φ, sin 2φ, width (network units), the auxiliary depth estimate (scaled like the input)
//! and, with the background module, the object mask. Choices the paper leaves open are written
//! down in docs/model.md.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::layers::{Conv, LayerCost, Up};
use crate::nhwc::Nhwc;
use crate::ops::{CandleOps, FastOps, Ops};

/// Which modules the network has: the paper's four ablation variants and a depth-only net.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// RGB and depth U-Nets, fused by plain concatenation.
    Baseline,
    /// Baseline + the confidence net re-weighting depth features.
    Confidence,
    /// Baseline + the background extraction module.
    Background,
    /// Both: UG-Net V3 as published.
    Full,
    /// One depth U-Net and the heads, for comparison (GG-CNN-like input).
    DepthOnly,
}

impl Variant {
    /// Every variant, in the order the paper's ablation lists them, then depth-only.
    pub const ALL: [Variant; 5] =
        [Variant::Baseline, Variant::Confidence, Variant::Background, Variant::Full, Variant::DepthOnly];

    /// The variant's name.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Baseline => "baseline",
            Variant::Confidence => "confidence",
            Variant::Background => "background",
            Variant::Full => "full",
            Variant::DepthOnly => "depth-only",
        }
    }

    /// The variant of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }

    fn has_rgb(self) -> bool {
        self != Variant::DepthOnly
    }
    fn has_confidence(self) -> bool {
        matches!(self, Variant::Confidence | Variant::Full)
    }
    fn has_background(self) -> bool {
        matches!(self, Variant::Background | Variant::Full)
    }
}

impl std::str::FromStr for Variant {
    type Err = String;

    /// A variant by name (`full`, `depth-only`, …), for flags.
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::from_name(s)
            .ok_or_else(|| format!("unknown variant '{s}'; one of {}", Self::ALL.map(Variant::name).join(", ")))
    }
}

/// The network's configuration, as saved next to its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Which modules it has.
    pub variant: Variant,
    /// Channels of the first U-Net level (the paper's quarter U-Net: 16; then 32, 64, 128, 256).
    pub base_channels: usize,
    /// Side of the square input (px); a multiple of 16.
    pub input_size: usize,
    /// Width represented by 1.0 of the width output (input px), GG-CNN's convention.
    pub width_scale_px: f64,
    /// What the width output was trained to be (a file without it: the paper's width term).
    #[serde(default)]
    pub width_head: WidthHead,
}

/// What a trained width output means, which decides how perception reads it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WidthHead {
    /// Trained against a width of 0 outside the label windows (the paper's width term): where
    /// the network is unsure a pixel is a grasp it predicts about Q × the opening, so the
    /// opening is the output divided by Q.
    #[default]
    QTimesOpening,
    /// Trained inside the label windows only: the opening itself, not to be divided.
    Opening,
}

impl WidthHead {
    /// Whether the post-processing divides this head's widths by Q (`PostParams::width_over_q`).
    pub fn divide_by_q(self) -> bool {
        self == Self::QTimesOpening
    }
}

impl Config {
    /// A variant at the paper's size: 336×336, channels 16–256.
    pub fn paper(variant: Variant) -> Self {
        Self { variant, base_channels: 16, input_size: 336, width_scale_px: 150.0, width_head: WidthHead::default() }
    }

    fn channels(&self) -> [usize; 5] {
        let c = self.base_channels;
        [c, 2 * c, 4 * c, 8 * c, 16 * c]
    }
}

/// Two 3×3 convolutions with ReLU: U-Net's basic block.
#[derive(Debug, Clone)]
pub struct DoubleConv {
    /// First convolution.
    pub a: Conv,
    /// Second convolution; absent where a block was cut short.
    pub b: Option<Conv>,
}

impl DoubleConv {
    /// `cin` → `cout` → `cout` at `level`; with `second = false`, only the first convolution.
    pub fn new(cin: usize, cout: usize, second: bool, level: u32, vb: VarBuilder) -> Result<Self> {
        let a = Conv::new(cin, cout, 3, true, level, vb.pp("0"))?;
        let b = if second { Some(Conv::new(cout, cout, 3, true, level, vb.pp("1"))?) } else { None };
        Ok(Self { a, b })
    }

    /// Costs of its layers.
    pub fn costs(&self) -> Vec<LayerCost> {
        std::iter::once(self.a.cost()).chain(self.b.as_ref().map(Conv::cost)).collect()
    }

    /// The block on the channel concatenation of `parts`.
    pub fn run<'n, B: Ops<'n>>(&'n self, ops: &mut B, parts: &[&B::Map]) -> Result<B::Map> {
        let y = ops.conv(&self.a, parts)?;
        match &self.b {
            Some(b) => ops.conv(b, &[&y]),
            None => Ok(y),
        }
    }
}

/// A U-Net with four pooling levels, the final 3×3 convolution and the 1×1 output of the
/// original dropped ("the last two layers"); returns decoder features at 1/8, 1/4, 1/2, 1.
#[derive(Debug, Clone)]
pub struct UNet {
    down: Vec<DoubleConv>,
    up: Vec<Up>,
    dec: Vec<DoubleConv>,
}

impl UNet {
    /// A U-Net from `cin` input channels.
    pub fn new(cin: usize, ch: [usize; 5], vb: VarBuilder) -> Result<Self> {
        let mut down = Vec::with_capacity(5);
        for (level, &c) in ch.iter().enumerate() {
            let input = if level == 0 { cin } else { ch[level - 1] };
            down.push(DoubleConv::new(input, c, true, level as u32, vb.pp(format!("down.{level}")))?);
        }
        let (mut up, mut dec) = (Vec::with_capacity(4), Vec::with_capacity(4));
        for (i, level) in (0..4).rev().enumerate() {
            up.push(Up::new(ch[level + 1], ch[level], level as u32, vb.pp(format!("up.{i}")))?);
            // The top block keeps only its first convolution.
            dec.push(DoubleConv::new(2 * ch[level], ch[level], level != 0, level as u32, vb.pp(format!("dec.{i}")))?);
        }
        Ok(Self { down, up, dec })
    }

    /// Decoder features from coarse (1/8) to full resolution.
    pub fn run<'n, B: Ops<'n>>(&'n self, ops: &mut B, x: &B::Map) -> Result<Vec<B::Map>> {
        // Each level's output is kept once, as the skip it also is.
        let mut skips: Vec<B::Map> = Vec::with_capacity(5);
        for block in &self.down {
            let h = match skips.last() {
                Some(above) => {
                    let pooled = ops.max_pool2(above)?;
                    block.run(ops, &[&pooled])?
                }
                None => block.run(ops, &[x])?,
            };
            skips.push(h);
        }
        let mut outs: Vec<B::Map> = Vec::with_capacity(4);
        for (i, (up, dec)) in self.up.iter().zip(&self.dec).enumerate() {
            let upsampled = ops.up(up, outs.last().unwrap_or(&skips[4]))?;
            let h = dec.run(ops, &[&skips[3 - i], &upsampled])?;
            outs.push(h);
        }
        Ok(outs)
    }

    fn costs(&self) -> Vec<LayerCost> {
        let mut c: Vec<LayerCost> = self.down.iter().flat_map(DoubleConv::costs).collect();
        c.extend(self.up.iter().map(Up::cost));
        c.extend(self.dec.iter().flat_map(DoubleConv::costs));
        c
    }
}

/// The confidence net: five convolutions on (raw depth, valid mask) give a one-channel map at
/// full resolution, max-pooled three times for 1/2, 1/4, 1/8 (after HFM-Net).
#[derive(Debug, Clone)]
pub struct ConfidenceNet {
    convs: Vec<Conv>,
}

impl ConfidenceNet {
    fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let widths = [2, c, c, c, c / 2, 1];
        let convs = (0..5)
            .map(|i| Conv::new(widths[i], widths[i + 1], 3, i < 4, 0, vb.pp(format!("conv.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { convs })
    }

    /// Confidence maps in (0, 1) at 1/8, 1/4, 1/2 and full resolution.
    pub fn run<'n, B: Ops<'n>>(&'n self, ops: &mut B, x: &B::Map) -> Result<Vec<B::Map>> {
        let mut h = ops.conv(&self.convs[0], &[x])?;
        for conv in &self.convs[1..] {
            h = ops.conv(conv, &[&h])?;
        }
        let full = ops.sigmoid(h)?;
        let half = ops.max_pool2(&full)?;
        let quarter = ops.max_pool2(&half)?;
        let eighth = ops.max_pool2(&quarter)?;
        Ok(vec![eighth, quarter, half, full])
    }

    fn costs(&self) -> Vec<LayerCost> {
        self.convs.iter().map(Conv::cost).collect()
    }
}

/// The background extraction module: three encoder layers per modality, concatenated, three
/// decoder layers, and a linear 1×1 output giving the object mask.
#[derive(Debug, Clone)]
pub struct Background {
    rgb: Vec<Conv>,
    depth: Vec<Conv>,
    dec: Vec<Conv>,
    out: Conv,
}

impl Background {
    fn new(ch: [usize; 5], vb: VarBuilder) -> Result<Self> {
        let enc = |cin: usize, vb: VarBuilder| -> Result<Vec<Conv>> {
            (0..3)
                .map(|i| Conv::new(if i == 0 { cin } else { ch[i - 1] }, ch[i], 3, true, i as u32, vb.pp(i)))
                .collect()
        };
        let rgb = enc(3, vb.pp("rgb"))?;
        let depth = enc(1, vb.pp("depth"))?;
        let dec = vec![
            Conv::new(2 * ch[2], ch[2], 3, true, 2, vb.pp("dec.0"))?,
            Conv::new(ch[2], ch[1], 3, true, 1, vb.pp("dec.1"))?,
            Conv::new(ch[1], ch[0], 3, true, 0, vb.pp("dec.2"))?,
        ];
        let out = Conv::new(ch[0], 1, 1, false, 0, vb.pp("out"))?;
        Ok(Self { rgb, depth, dec, out })
    }

    /// The mask and the third decoder layer's features (full resolution).
    pub fn run<'n, B: Ops<'n>>(&'n self, ops: &mut B, rgb: &B::Map, depth: &B::Map) -> Result<(B::Map, B::Map)> {
        let encode = |ops: &mut B, layers: &'n [Conv], x: &B::Map| -> Result<B::Map> {
            let mut h = ops.conv(&layers[0], &[x])?;
            for l in &layers[1..] {
                let pooled = ops.max_pool2(&h)?;
                h = ops.conv(l, &[&pooled])?;
            }
            Ok(h)
        };
        let (r, d) = (encode(ops, &self.rgb, rgb)?, encode(ops, &self.depth, depth)?);
        let mut h = ops.conv(&self.dec[0], &[&r, &d])?;
        for l in &self.dec[1..] {
            let upsampled = ops.upsample2(&h)?;
            h = ops.conv(l, &[&upsampled])?;
        }
        Ok((ops.conv(&self.out, &[&h])?, h))
    }

    fn costs(&self) -> Vec<LayerCost> {
        self.rgb.iter().chain(&self.depth).chain(&self.dec).chain(std::iter::once(&self.out)).map(Conv::cost).collect()
    }
}

/// The hierarchical fusion path: at 1/8, 1/4, 1/2 and full resolution, the RGB decoder's
/// features concatenated with the (re-weighted) depth decoder's, F_c ⊕ (F_d ⊙ C), merged with
/// the upsampled coarser fusion and reduced by a 3×3 convolution.
#[derive(Debug, Clone)]
pub struct Fusion {
    convs: Vec<Conv>,
    ups: Vec<Up>,
}

impl Fusion {
    fn new(ch: [usize; 5], vb: VarBuilder) -> Result<Self> {
        let mut convs = Vec::with_capacity(4);
        let mut ups = Vec::with_capacity(3);
        for (i, level) in (0..4).rev().enumerate() {
            let upsampled = if i == 0 { 0 } else { ch[level] };
            convs.push(Conv::new(
                2 * ch[level] + upsampled,
                ch[level],
                3,
                true,
                level as u32,
                vb.pp(format!("conv.{i}")),
            )?);
            if level > 0 {
                ups.push(Up::new(ch[level], ch[level - 1], level as u32 - 1, vb.pp(format!("up.{i}")))?);
            }
        }
        Ok(Self { convs, ups })
    }

    fn run<'n, B: Ops<'n>>(
        &'n self,
        ops: &mut B,
        rgb: &[B::Map],
        depth: &[B::Map],
        confidence: Option<&[B::Map]>,
    ) -> Result<B::Map> {
        let mut h: Option<B::Map> = None;
        for (i, conv) in self.convs.iter().enumerate() {
            let scaled = match confidence {
                Some(c) => Some(ops.scale_by(&depth[i], &c[i])?),
                None => None,
            };
            let up = match &h {
                Some(prev) => Some(ops.up(&self.ups[i - 1], prev)?),
                None => None,
            };
            let mut parts = vec![&rgb[i], scaled.as_ref().unwrap_or(&depth[i])];
            parts.extend(up.as_ref());
            h = Some(ops.conv(conv, &parts)?);
        }
        h.ok_or_else(|| candle_core::Error::Msg("fusion has no levels".into()))
    }

    fn costs(&self) -> Vec<LayerCost> {
        self.convs.iter().map(Conv::cost).chain(self.ups.iter().map(Up::cost)).collect()
    }
}

/// Three 3×3 convolutions, then linear 1×1 outputs: Q, cos 2φ, sin 2φ, width, depth.
#[derive(Debug, Clone)]
pub struct Heads {
    trunk: Vec<Conv>,
    q: Conv,
    cos: Conv,
    sin: Conv,
    width: Conv,
    depth: Conv,
}

impl Heads {
    fn new(cin: usize, c: usize, vb: VarBuilder) -> Result<Self> {
        let widths = [cin, 2 * c, 2 * c, c];
        let trunk = (0..3)
            .map(|i| Conv::new(widths[i], widths[i + 1], 3, true, 0, vb.pp(format!("trunk.{i}"))))
            .collect::<Result<_>>()?;
        let out = |name: &str| Conv::new(c, 1, 1, false, 0, vb.pp(name));
        Ok(Self { trunk, q: out("q")?, cos: out("cos")?, sin: out("sin")?, width: out("width")?, depth: out("depth")? })
    }

    /// The five outputs of the channel concatenation of `parts`.
    fn run<'n, B: Ops<'n>>(&'n self, ops: &mut B, parts: &[&B::Map]) -> Result<[B::Map; 5]> {
        let mut h = ops.conv(&self.trunk[0], parts)?;
        for conv in &self.trunk[1..] {
            h = ops.conv(conv, &[&h])?;
        }
        let mut out = |c: &'n Conv| ops.conv(c, &[&h]);
        Ok([out(&self.q)?, out(&self.cos)?, out(&self.sin)?, out(&self.width)?, out(&self.depth)?])
    }

    fn costs(&self) -> Vec<LayerCost> {
        self.trunk.iter().chain([&self.q, &self.cos, &self.sin, &self.width, &self.depth]).map(Conv::cost).collect()
    }
}

/// The network's outputs, each one channel (B×1×H×W tensors by default).
#[derive(Debug, Clone)]
pub struct Outputs<M = Tensor> {
    /// Grasp quality.
    pub q: M,
    /// cos 2φ.
    pub cos: M,
    /// sin 2φ.
    pub sin: M,
    /// Opening, in units of `width_scale_px` input pixels.
    pub width: M,
    /// Depth estimate, scaled like the input depth.
    pub depth: M,
    /// Object mask (background module only).
    pub mask: Option<M>,
}

impl<M> Outputs<M> {
    /// Each output by name, the mask last where there is one.
    pub fn named(&self) -> Vec<(&'static str, &M)> {
        let mut v = vec![
            ("q", &self.q),
            ("cos", &self.cos),
            ("sin", &self.sin),
            ("width", &self.width),
            ("depth", &self.depth),
        ];
        v.extend(self.mask.as_ref().map(|m| ("mask", m)));
        v
    }
}

/// The network's output maps of one frame, size × size each, row-major (square inputs).
#[derive(Debug, Clone)]
pub struct Maps {
    /// Side (px).
    pub size: usize,
    /// Grasp quality.
    pub q: Vec<f32>,
    /// cos 2φ.
    pub cos: Vec<f32>,
    /// sin 2φ.
    pub sin: Vec<f32>,
    /// Width in network units.
    pub width: Vec<f32>,
    /// Depth estimate, scaled like the input depth.
    pub depth: Vec<f32>,
    /// Object mask (background module only).
    pub mask: Option<Vec<f32>>,
}

/// UG-Net V3 and its variants.
#[derive(Debug, Clone)]
pub struct UgNet {
    /// Its configuration.
    pub config: Config,
    rgb: Option<UNet>,
    depth: UNet,
    confidence: Option<ConfidenceNet>,
    background: Option<Background>,
    fusion: Option<Fusion>,
    heads: Heads,
}

impl UgNet {
    /// Builds the network; tensor names are those of `vb`'s prefixes (`rgb.down.0.0.weight`, …).
    pub fn new(config: &Config, vb: VarBuilder) -> Result<Self> {
        if !config.input_size.is_multiple_of(16) || config.base_channels < 2 {
            return Err(candle_core::Error::Msg(format!(
                "input_size {} must be a multiple of 16 and base_channels {} at least 2",
                config.input_size, config.base_channels
            )));
        }
        let ch = config.channels();
        let v = config.variant;
        let rgb = if v.has_rgb() { Some(UNet::new(3, ch, vb.pp("rgb"))?) } else { None };
        let depth = UNet::new(1, ch, vb.pp("depth"))?;
        let confidence = if v.has_confidence() { Some(ConfidenceNet::new(ch[0], vb.pp("confidence"))?) } else { None };
        let background = if v.has_background() { Some(Background::new(ch, vb.pp("background"))?) } else { None };
        let fusion = if v.has_rgb() { Some(Fusion::new(ch, vb.pp("fusion"))?) } else { None };
        let heads_in = ch[0] + if background.is_some() { ch[0] } else { 0 };
        let heads = Heads::new(heads_in, ch[0], vb.pp("heads"))?;
        Ok(Self { config: config.clone(), rgb, depth, confidence, background, fusion, heads })
    }

    /// The network, written once over the operations of `ops` (see the module docs for the
    /// inputs): candle's layers, the CPU fast path, or the fast path recording for training.
    pub fn run<'n, B: Ops<'n>>(
        &'n self,
        ops: &mut B,
        rgb: &B::Map,
        depth: &B::Map,
        confidence_input: &B::Map,
    ) -> Result<Outputs<B::Map>> {
        // 1. Depth branch (every variant).
        let mut depth_features = self.depth.run(ops, depth)?;
        // 2. RGB branch and hierarchical fusion, with the confidence maps where present.
        let top = match (&self.rgb, &self.fusion) {
            (Some(rgb_net), Some(fusion)) => {
                let rgb_features = rgb_net.run(ops, rgb)?;
                let confidence = match &self.confidence {
                    Some(c) => Some(c.run(ops, confidence_input)?),
                    None => None,
                };
                fusion.run(ops, &rgb_features, &depth_features, confidence.as_deref())?
            }
            // Depth only: the full-resolution decoder features themselves.
            _ => depth_features.swap_remove(3),
        };
        // 3. Background module: its third decoder layer joins the last fusion layer.
        let (features, mask) = match &self.background {
            Some(bem) => {
                let (mask, features) = bem.run(ops, rgb, depth)?;
                (Some(features), Some(mask))
            }
            None => (None, None),
        };
        // 4. Heads.
        let mut parts = vec![&top];
        parts.extend(features.as_ref());
        let [q, cos, sin, width, depth] = self.heads.run(ops, &parts)?;
        Ok(Outputs { q, cos, sin, width, depth, mask })
    }

    /// The background module alone: its object mask (none without the module), for its
    /// pretraining step, which needs nothing else.
    pub fn run_background<'n, B: Ops<'n>>(
        &'n self,
        ops: &mut B,
        rgb: &B::Map,
        depth: &B::Map,
    ) -> Result<Option<B::Map>> {
        match &self.background {
            Some(bem) => Ok(Some(bem.run(ops, rgb, depth)?.0)),
            None => Ok(None),
        }
    }

    /// The network on candle's layers (any device, differentiable).
    pub fn forward(&self, rgb: &Tensor, depth: &Tensor, confidence_input: &Tensor) -> Result<Outputs> {
        self.run(&mut CandleOps, rgb, depth, confidence_input)
    }

    /// The network on the CPU's channels-last fast path; same weights, same outputs.
    pub fn forward_nhwc(&self, rgb: &Nhwc, depth: &Nhwc, confidence_input: &Nhwc) -> Result<Maps> {
        let out = self.run(&mut FastOps, rgb, depth, confidence_input)?;
        Ok(Maps {
            size: out.q.h,
            q: out.q.into_data(),
            cos: out.cos.into_data(),
            sin: out.sin.into_data(),
            width: out.width.into_data(),
            depth: out.depth.into_data(),
            mask: out.mask.map(Nhwc::into_data),
        })
    }

    /// Every layer's cost.
    pub fn costs(&self) -> Vec<LayerCost> {
        let mut c = self.depth.costs();
        for part in [
            self.rgb.as_ref().map(UNet::costs),
            self.confidence.as_ref().map(ConfidenceNet::costs),
            self.background.as_ref().map(Background::costs),
            self.fusion.as_ref().map(Fusion::costs),
        ]
        .into_iter()
        .flatten()
        {
            c.extend(part);
        }
        c.extend(self.heads.costs());
        c
    }

    /// Trainable parameters.
    pub fn parameter_count(&self) -> usize {
        self.costs().iter().map(|c| c.params).sum()
    }

    /// FLOPs of one forward pass at H×W.
    pub fn flops(&self, h: usize, w: usize) -> f64 {
        self.costs().iter().map(|c| c.flops(h, w)).sum()
    }
}
