//! Test-time views: the network also sees the frame flipped and transposed, and each view's
//! maps come back into the frame's pixels, the angle maps turned with them, to be averaged.

use crate::preprocess::Prepared;
use crate::ugnet::{Maps, UgNet};

/// Which views of a frame the network sees; their maps are averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Views {
    /// The frame as it is (the paper).
    #[default]
    One,
    /// The frame and its three flips (left-right, up-down, both): 4 runs.
    Flips,
    /// The eight symmetries of the square: the four flips, each also transposed: 8 runs.
    Dihedral,
}

impl Views {
    /// Every choice, as flags and parameters name them.
    pub const ALL: [Views; 3] = [Views::One, Views::Flips, Views::Dihedral];

    /// The choice's name.
    pub fn name(self) -> &'static str {
        match self {
            Views::One => "one",
            Views::Flips => "flips",
            Views::Dihedral => "dihedral",
        }
    }

    /// The views, the frame itself first.
    fn list(self) -> &'static [View] {
        const ALL: [View; 8] = [
            View { transpose: false, flip_x: false, flip_y: false },
            View { transpose: false, flip_x: true, flip_y: false },
            View { transpose: false, flip_x: false, flip_y: true },
            View { transpose: false, flip_x: true, flip_y: true },
            View { transpose: true, flip_x: false, flip_y: false },
            View { transpose: true, flip_x: true, flip_y: false },
            View { transpose: true, flip_x: false, flip_y: true },
            View { transpose: true, flip_x: true, flip_y: true },
        ];
        match self {
            Self::One => &ALL[..1],
            Self::Flips => &ALL[..4],
            Self::Dihedral => &ALL,
        }
    }

    /// Runs of the network per frame.
    pub fn count(self) -> usize {
        self.list().len()
    }
}

impl std::str::FromStr for Views {
    type Err = String;

    /// A choice by name (`one`, `flips`, `dihedral`), for flags.
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("unknown views '{s}'; one of {}", Self::ALL.map(Views::name).join(", ")))
    }
}

/// One symmetry of the square: transpose, then flip.
#[derive(Debug, Clone, Copy)]
struct View {
    transpose: bool,
    flip_x: bool,
    flip_y: bool,
}

impl View {
    /// The frame's pixel index that the view's pixel (row `y`, column `x`) shows.
    fn source(self, y: usize, x: usize, n: usize) -> usize {
        let (y, x) = if self.transpose { (x, y) } else { (y, x) };
        let y = if self.flip_y { n - 1 - y } else { y };
        let x = if self.flip_x { n - 1 - x } else { x };
        y * n + x
    }

    /// For each of the view's pixels, the frame's pixel it shows.
    fn sources(self, n: usize) -> Vec<usize> {
        (0..n * n).map(|i| self.source(i / n, i % n, n)).collect()
    }

    /// What the view does to (cos 2φ, sin 2φ): a transpose takes φ to π/2 − φ (cos 2φ changes
    /// sign), one flip takes φ to −φ (sin 2φ changes sign), two flips are a half turn. Each
    /// factor is its own inverse, so the same factors take a view's angle back to the frame.
    fn angle_signs(self) -> (f32, f32) {
        let cos = if self.transpose { -1.0 } else { 1.0 };
        let sin = if self.flip_x != self.flip_y { -1.0 } else { 1.0 };
        (cos, sin)
    }

    /// The frame's input as this view shows it.
    fn input(self, p: &Prepared, sources: &[usize]) -> Prepared {
        let plane = |src: &[f32]| sources.iter().map(|&s| src[s]).collect::<Vec<f32>>();
        let nn = p.size * p.size;
        let mut rgb = Vec::with_capacity(3 * nn);
        for c in 0..3 {
            rgb.extend(plane(&p.rgb[c * nn..(c + 1) * nn]));
        }
        Prepared {
            size: p.size,
            rgb,
            depth: plane(&p.depth),
            raw_depth: plane(&p.raw_depth),
            valid: plane(&p.valid),
            depth_range: p.depth_range,
            crop: p.crop,
        }
    }
}

/// Runs the network on each of `views` of a prepared frame and returns the maps averaged in the
/// frame's own pixels (one run, the paper's, for [`Views::One`]).
pub fn run(net: &UgNet, prepared: &Prepared, device: &candle_core::Device, views: Views) -> candle_core::Result<Maps> {
    if views == Views::One {
        return run_once(net, prepared, device);
    }
    let n = prepared.size;
    let mut sum: Option<Maps> = None;
    for &view in views.list() {
        let sources = view.sources(n);
        let maps = run_once(net, &view.input(prepared, &sources), device)?;
        let (cs, ss) = view.angle_signs();
        let acc = sum.get_or_insert_with(|| Maps {
            size: n,
            q: vec![0.0; n * n],
            cos: vec![0.0; n * n],
            sin: vec![0.0; n * n],
            width: vec![0.0; n * n],
            depth: vec![0.0; n * n],
            mask: maps.mask.as_ref().map(|_| vec![0.0; n * n]),
        });
        for (i, &s) in sources.iter().enumerate() {
            acc.q[s] += maps.q[i];
            acc.cos[s] += cs * maps.cos[i];
            acc.sin[s] += ss * maps.sin[i];
            acc.width[s] += maps.width[i];
            acc.depth[s] += maps.depth[i];
        }
        if let (Some(acc), Some(m)) = (acc.mask.as_mut(), maps.mask.as_ref()) {
            for (i, &s) in sources.iter().enumerate() {
                acc[s] += m[i];
            }
        }
    }
    let mut maps = sum.expect("every Views lists the frame itself");
    let k = 1.0 / views.count() as f32;
    let all = [&mut maps.q, &mut maps.cos, &mut maps.sin, &mut maps.width, &mut maps.depth];
    for map in all.into_iter().chain(maps.mask.as_mut()) {
        map.iter_mut().for_each(|v| *v *= k);
    }
    Ok(maps)
}

/// Runs the network once on prepared input and returns its maps (batch of one): on the CPU
/// through the channels-last fast path, elsewhere through candle's layers.
fn run_once(net: &UgNet, prepared: &Prepared, device: &candle_core::Device) -> candle_core::Result<Maps> {
    use candle_core::Tensor;
    let n = prepared.size;
    if device.is_cpu() {
        let [rgb, depth, conf] = prepared.nhwc();
        return net.forward_nhwc(&rgb, &depth, &conf);
    }
    let rgb = Tensor::from_slice(&prepared.rgb, (1, 3, n, n), device)?;
    let depth = Tensor::from_slice(&prepared.depth, (1, 1, n, n), device)?;
    let mut conf = prepared.raw_depth.clone();
    conf.extend_from_slice(&prepared.valid);
    let conf = Tensor::from_vec(conf, (1, 2, n, n), device)?;
    let out = net.forward(&rgb, &depth, &conf)?;
    let flat = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
    let mask = match &out.mask {
        Some(m) => Some(flat(m)?),
        None => None,
    };
    Ok(Maps {
        size: n,
        q: flat(&out.q)?,
        cos: flat(&out.cos)?,
        sin: flat(&out.sin)?,
        width: flat(&out.width)?,
        depth: flat(&out.depth)?,
        mask,
    })
}
