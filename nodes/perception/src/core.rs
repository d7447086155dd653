//! Perception's core, apart from the bus: which color/depth pair to work on next, whether it can
//! be used, and the candidates it gives. Events in, outputs out, synchronous: the node's process
//! wires the bus to it, and offline replay (`ugrasp replay --offline`) feeds a recording through
//! the very same core.

use std::collections::VecDeque;
use std::sync::Arc;

use ugrasp_msgs::{CameraInfo, GraspCandidate, Image, Time};

use crate::detector::{check_pair, to_candidate, Detection, Detector};
use crate::oracle::oracle_candidates;

/// One input of the core. `A` is when a frame arrived, in whatever clock the caller keeps
/// (the live node: `Instant`; offline replay: nothing).
// Each input is moved once, never stored in bulk: boxing the small ones would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Input<A> {
    /// A color frame.
    Color(Image, A),
    /// A depth frame registered to color.
    Depth(Image, A),
    /// The color camera's calibration.
    Info(CameraInfo),
    /// The simulated world's object mask (the oracle's input).
    Mask(Image),
}

/// A color/depth pair ready for the network or the oracle.
#[derive(Debug, Clone)]
pub struct Pair<A> {
    /// The color frame; its header is the candidates' header.
    pub color: Image,
    /// The depth frame nearest it in time.
    pub depth: Image,
    /// The newest calibration.
    pub info: CameraInfo,
    /// The object mask of the same frame (the oracle only).
    pub mask: Option<Image>,
    /// When the later of the two frames arrived.
    pub arrived: A,
}

/// What the core says after an input.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Next<A> {
    /// Nothing to do yet.
    Wait,
    /// A pair arrived before the first camera info (normal at start-up); it was dropped.
    BeforeCameraInfo,
    /// A pair to process.
    Ready(Pair<A>),
    /// A pair that cannot be used, with the color frame's stamp and why.
    Refused {
        /// The color frame's stamp.
        stamp: Time,
        /// Why.
        reason: String,
    },
}

/// Pairs the newest color frame with its depth frame: a color replaces the one still waiting
/// (the network always works on the newest pair, never a queue), a pair forms with the depth
/// nearest it in time within the tolerance, and each frame is used at most once. A depth is a
/// color's only if no other recent color lies nearer it: when the next color arrived before
/// this one's depth, the depth still waiting is the previous frame's, and pairing it with the
/// next color would make a pair that no one can tell from the right one by their stamps (and
/// that offline replay, pairing in log order, would not make).
#[derive(Debug)]
pub struct Pairing<A> {
    tolerance_s: f64,
    needs_mask: bool,
    color: Option<(Image, A)>,
    /// The stamps of the last few colors, the waiting one's among them.
    recent_colors: VecDeque<Time>,
    /// The last few depth frames not yet used, oldest first.
    depths: VecDeque<(Image, A)>,
    mask: Option<Image>,
    info: Option<CameraInfo>,
}

/// How many frames of each stream the pairing remembers: enough to know a depth's own color
/// when the streams arrive interleaved out of step.
const REMEMBERED: usize = 4;

/// Appends `item`, forgetting the oldest beyond [`REMEMBERED`].
fn remember<T>(queue: &mut VecDeque<T>, item: T) {
    if queue.len() == REMEMBERED {
        queue.pop_front();
    }
    queue.push_back(item);
}

impl<A: Copy + Ord> Pairing<A> {
    /// A pairing with this stamp tolerance (s); `needs_mask` waits for the object mask of the
    /// same frame too (the oracle).
    pub fn new(tolerance_s: f64, needs_mask: bool) -> Self {
        Self {
            tolerance_s,
            needs_mask,
            color: None,
            recent_colors: VecDeque::new(),
            depths: VecDeque::new(),
            mask: None,
            info: None,
        }
    }

    /// Takes one input.
    pub fn push(&mut self, input: Input<A>) {
        match input {
            Input::Color(image, at) => {
                remember(&mut self.recent_colors, image.header.stamp);
                self.color = Some((image, at));
            }
            Input::Depth(image, at) => remember(&mut self.depths, (image, at)),
            Input::Info(info) => self.info = Some(info),
            Input::Mask(mask) => self.mask = Some(mask),
        }
    }

    /// The pair to work on now, if there is one; the frames it uses are taken out.
    pub fn take_pair(&mut self) -> Next<A> {
        let Some((c, _)) = &self.color else { return Next::Wait };
        let stamp = c.header.stamp;
        let apart = |a: Time, b: Time| (a.as_secs_f64() - b.as_secs_f64()).abs();
        // The depth nearest the color, within the tolerance, and no nearer another color.
        let partner = self
            .depths
            .iter()
            .enumerate()
            .map(|(i, (d, _))| (i, d.header.stamp, apart(d.header.stamp, stamp)))
            .filter(|&(_, at, gap)| {
                gap <= self.tolerance_s && self.recent_colors.iter().all(|&other| apart(at, other) >= gap)
            })
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(i, _, _)| i);
        let Some(i) = partner else { return Next::Wait };
        if self.needs_mask && self.mask.as_ref().is_none_or(|m| m.header.stamp != stamp) {
            return Next::Wait;
        }
        let Some((color, c_at)) = self.color.take() else { return Next::Wait };
        // Older depths than the one used belong to frames already passed over.
        let Some((depth, d_at)) = self.depths.drain(..=i).last() else { return Next::Wait };
        let Some(info) = self.info.clone() else { return Next::BeforeCameraInfo };
        if let Err(reason) = check_pair(&color, &depth) {
            return Next::Refused { stamp, reason };
        }
        let mask = if self.needs_mask { self.mask.take() } else { None };
        Next::Ready(Pair { color, depth, info, mask, arrived: c_at.max(d_at) })
    }
}

/// What makes the candidates: the network, or the oracle on the world's true mask.
#[derive(Debug, Clone)]
pub enum Source {
    /// UG-Net V3 with its pre- and post-processing.
    Network(Arc<Detector>),
    /// The paper's labels of the world's object mask; with `reach`, on what the fingers reach
    /// below each object's top (the sensor's depth).
    Oracle {
        /// The labels of `ugrasp train --labels reach`.
        reach: bool,
    },
}

/// The candidates of one pair, and the network's detection they came from (none for the oracle).
#[derive(Debug)]
pub struct Found {
    /// Ranked candidates.
    pub candidates: Vec<GraspCandidate>,
    /// The network's maps and times.
    pub detection: Option<Detection>,
}

impl Source {
    /// Whether pairs must wait for the object mask.
    pub fn needs_mask(&self) -> bool {
        matches!(self, Source::Oracle { .. })
    }

    /// What the candidates' `model` field says.
    pub fn model(&self) -> &str {
        match self {
            Source::Network(d) => &d.model,
            Source::Oracle { reach: false } => crate::ORACLE,
            Source::Oracle { reach: true } => crate::ORACLE_REACH,
        }
    }

    /// The candidates of a pair; an error says why the pair cannot be used.
    pub fn process<A>(&self, pair: &Pair<A>) -> Result<Found, String> {
        match self {
            Source::Network(detector) => {
                let detection = detector.detect(&pair.color, &pair.depth, &pair.info)?;
                Ok(Found {
                    candidates: detection.grasps.iter().map(to_candidate).collect(),
                    detection: Some(detection),
                })
            }
            Source::Oracle { reach } => {
                let mask = pair.mask.as_ref().ok_or("the oracle needs the world's object mask")?;
                Ok(Found { candidates: oracle_candidates(mask, &pair.depth, &pair.info, *reach)?, detection: None })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::Header;

    fn at(stamp_ms: u64) -> Header {
        Header { stamp: ms(stamp_ms), frame_id: "camera".into() }
    }
    fn ms(ms: u64) -> Time {
        Time::from_nanos(ms * 1_000_000)
    }
    fn color(stamp_s: u64) -> Image {
        Image::from_rgb8(at(stamp_s), 2, 2, vec![0; 12])
    }
    fn depth(stamp_s: u64) -> Image {
        Image::from_depth_m(at(stamp_s), 2, 2, &[0.5; 4])
    }
    fn info() -> CameraInfo {
        CameraInfo { width: 2, height: 2, ..CameraInfo::default() }
    }
    fn ready(next: Next<u32>) -> Pair<u32> {
        match next {
            Next::Ready(p) => p,
            other => panic!("expected a pair, got {other:?}"),
        }
    }

    #[test]
    fn bad_pairs_are_refused_with_their_reason() {
        let h = Header::default();
        let color = Image::from_rgb8(h.clone(), 2, 2, vec![0; 12]);
        let depth = Image::from_depth_m(h.clone(), 2, 2, &[0.5, 0.0, f32::NAN, 0.7]);
        assert_eq!(check_pair(&color, &depth), Ok(()));
        let small = Image::from_depth_m(h.clone(), 1, 2, &[0.5, 0.5]);
        assert!(check_pair(&color, &small).unwrap_err().contains("2×2 but depth is 1×2"));
        let empty = Image::from_depth_m(h.clone(), 2, 2, &[0.0, f32::NAN, 0.0, -1.0]);
        assert!(check_pair(&color, &empty).unwrap_err().contains("missing"));
        let mut odd = color.clone();
        odd.encoding = "yuv422".into();
        assert!(check_pair(&odd, &depth).unwrap_err().contains("unknown encoding"));
        let mut short = color;
        short.data.pop();
        assert!(check_pair(&short, &depth).unwrap_err().contains("11 bytes"));
    }

    #[test]
    fn a_late_frame_replaces_the_waiting_one_and_pairs_by_stamp() {
        let mut p = Pairing::new(0.02, false);
        p.push(Input::Info(info()));
        p.push(Input::Color(color(1000), 10));
        assert!(matches!(p.take_pair(), Next::Wait), "no depth yet");
        // A newer color arrives before any depth: it replaces the first.
        p.push(Input::Color(color(1100), 11));
        p.push(Input::Depth(depth(1000), 12));
        assert!(matches!(p.take_pair(), Next::Wait), "1.1 and 1.0 are 100 ms apart");
        p.push(Input::Depth(depth(1110), 13));
        let pair = ready(p.take_pair());
        assert_eq!(pair.color.header.stamp, ms(1100));
        assert_eq!(pair.depth.header.stamp, ms(1110));
        assert_eq!(pair.arrived, 13, "the later arrival of the two");
        // Each frame is used once.
        assert!(matches!(p.take_pair(), Next::Wait));
        p.push(Input::Color(color(1200), 14));
        assert!(matches!(p.take_pair(), Next::Wait));
    }

    #[test]
    fn a_depth_still_waiting_is_its_own_frames_not_the_next_colors() {
        // Frames 10 ms apart, within the tolerance: the next color came before this one's depth.
        let mut p = Pairing::new(0.02, false);
        p.push(Input::Info(info()));
        p.push(Input::Color(color(1000), 1));
        p.push(Input::Color(color(1010), 2));
        p.push(Input::Depth(depth(1000), 3));
        assert!(matches!(p.take_pair(), Next::Wait), "the depth at 1.000 is the color at 1.000's");
        p.push(Input::Depth(depth(1010), 4));
        let pair = ready(p.take_pair());
        assert_eq!((pair.color.header.stamp, pair.depth.header.stamp), (ms(1010), ms(1010)));
        // The depth came first this time, then the next frame's: each color takes its own.
        p.push(Input::Depth(depth(1020), 5));
        p.push(Input::Depth(depth(1030), 6));
        p.push(Input::Color(color(1020), 7));
        let pair = ready(p.take_pair());
        assert_eq!(pair.depth.header.stamp, ms(1020), "the nearest, not the newest");
        p.push(Input::Color(color(1030), 8));
        assert_eq!(ready(p.take_pair()).depth.header.stamp, ms(1030), "the newer depth was kept for it");
        // A depth beside no color still pairs within the tolerance (streams of a real camera).
        p.push(Input::Color(color(2000), 9));
        p.push(Input::Depth(depth(2015), 10));
        assert_eq!(ready(p.take_pair()).depth.header.stamp, ms(2015));
    }

    #[test]
    fn pairs_before_the_camera_info_are_dropped_and_bad_ones_refused() {
        let mut p = Pairing::new(0.02, false);
        p.push(Input::Color(color(1000), 1));
        p.push(Input::Depth(depth(1000), 1));
        assert!(matches!(p.take_pair(), Next::BeforeCameraInfo));
        assert!(matches!(p.take_pair(), Next::Wait), "the pair was dropped, not kept");
        p.push(Input::Info(info()));
        p.push(Input::Color(color(2000), 2));
        p.push(Input::Depth(Image::from_depth_m(at(2000), 2, 2, &[f32::NAN; 4]), 2));
        match p.take_pair() {
            Next::Refused { stamp, reason } => {
                assert_eq!(stamp, ms(2000));
                assert!(reason.contains("missing"), "{reason}");
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        p.push(Input::Color(color(3000), 3));
        p.push(Input::Depth(depth(3000), 3));
        assert_eq!(ready(p.take_pair()).color.header.stamp, ms(3000), "good traffic right after");
    }

    #[test]
    fn the_oracle_waits_for_the_mask_of_the_same_frame() {
        let mut p = Pairing::new(0.02, true);
        p.push(Input::Info(info()));
        p.push(Input::Color(color(1000), 1));
        p.push(Input::Depth(depth(1000), 1));
        p.push(Input::Mask(Image::from_mono8(at(900), 2, 2, vec![0; 4])));
        assert!(matches!(p.take_pair(), Next::Wait), "the mask is of another frame");
        p.push(Input::Mask(Image::from_mono8(at(1000), 2, 2, vec![1; 4])));
        let pair = ready(p.take_pair());
        assert_eq!(pair.mask.expect("mask").header.stamp, ms(1000));
    }
}
