//! Payloads for one message type: mutations of well-formed samples, and hostile samples.

use std::any::TypeId;

use ugrasp_msgs::{
    encode, encodings, CameraInfo, GraspCandidate, GraspCandidates, GripperCommand, Header, Image, JointState,
    JointTrajectory, JointTrajectoryPoint, Message, NormalQuery, Pixel, Time,
};
use ugrasp_robot::{SplitMix, JOINT_NAMES};

/// One payload and what kind of bad it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Payload {
    /// The kind: `random`, `truncated`, `encapsulation`, `length`, `nan`, `bitflip`, or a
    /// hostile message's name.
    pub kind: &'static str,
    /// The bytes sent.
    pub bytes: Vec<u8>,
}

/// `n` payloads for messages of type `M`, from the seed: mutations of `M`'s well-formed
/// samples (the default, and the hostile ones of this type), then every hostile sample once.
pub fn payloads<M: Message + Default + 'static>(n: usize, seed: u64) -> Vec<Payload> {
    let mut rng = SplitMix(seed ^ 0xF022_0000);
    let hostile = hostile::<M>();
    let mut valid: Vec<Vec<u8>> = encode(&M::default()).into_iter().collect();
    valid.extend(hostile.iter().map(|p| p.bytes.clone()));
    let mut out = Vec::with_capacity(n + hostile.len());
    for i in 0..n {
        let base = &valid[(rng.next_u64() as usize) % valid.len()];
        out.push(mutate(base, i % 6, &mut rng));
    }
    out.extend(hostile);
    out
}

fn below(rng: &mut SplitMix, n: usize) -> usize {
    if n == 0 {
        0
    } else {
        (rng.next_u64() % n as u64) as usize
    }
}

/// One mutation of a well-formed payload.
fn mutate(base: &[u8], which: usize, rng: &mut SplitMix) -> Payload {
    let mut bytes = base.to_vec();
    let kind = match which {
        0 => {
            let len = below(rng, 300);
            bytes = (0..len).map(|_| rng.next_u64() as u8).collect();
            "random"
        }
        1 => {
            bytes.truncate(below(rng, bytes.len().max(1)));
            "truncated"
        }
        2 => {
            // Big-endian CDR, or no known representation at all.
            let id = [[0x00, 0x00], [0x7f, 0x33], [0xff, 0xff]][below(rng, 3)];
            if bytes.len() >= 2 {
                bytes[..2].copy_from_slice(&id);
            }
            "encapsulation"
        }
        3 => {
            // A sequence or string length far past the buffer, at an aligned word.
            let words = bytes.len().saturating_sub(4) / 4;
            if words > 0 {
                let at = 4 + 4 * below(rng, words);
                bytes[at..at + 4].copy_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
            } else {
                bytes.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
            }
            "length"
        }
        4 => {
            let bits: [u8; 8] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][below(rng, 3)].to_le_bytes();
            let words = bytes.len().saturating_sub(4) / 8;
            if words > 0 {
                let at = 4 + 8 * below(rng, words);
                bytes[at..at + 8].copy_from_slice(&bits);
            }
            "nan"
        }
        _ => {
            for _ in 0..1 + below(rng, 4) {
                if !bytes.is_empty() {
                    let at = below(rng, bytes.len());
                    bytes[at] ^= 1 << below(rng, 8);
                }
            }
            "bitflip"
        }
    };
    Payload { kind, bytes }
}

fn header() -> Header {
    Header::new(Time { sec: 1, nanosec: 0 }, "camera_color_optical_frame")
}

fn encoded<M: Message>(kind: &'static str, msg: &M) -> Payload {
    Payload { kind, bytes: encode(msg).expect("the fuzzer's own messages encode") }
}

/// Well-formed messages of `M` that no node may act on.
fn hostile<M: Message + 'static>() -> Vec<Payload> {
    let is = |t: TypeId| TypeId::of::<M>() == t;
    if is(TypeId::of::<Image>()) {
        let mut short = Image::from_rgb8(header(), 640, 480, vec![0; 100]);
        short.step = 1920;
        let mut wide = Image::from_rgb8(header(), 4, 4, vec![0; 48]);
        wide.step = 1;
        let mut odd = Image::from_rgb8(header(), 2, 2, vec![0; 12]);
        odd.encoding = "yuv422".into();
        let empty = Image::from_rgb8(header(), 0, 0, Vec::new());
        let holes = Image::from_depth_m(header(), 4, 4, &[f32::NAN; 16]);
        let mut huge = Image::from_rgb8(header(), 2, 2, vec![0; 12]);
        huge.width = u32::MAX;
        huge.height = u32::MAX;
        let mut depth16 = Image::from_depth_m(header(), 2, 2, &[0.5; 4]);
        depth16.encoding = encodings::DEPTH_16UC1.into();
        vec![
            encoded("image-shorter-than-height×step", &short),
            encoded("image-step-below-width", &wide),
            encoded("image-unknown-encoding", &odd),
            encoded("image-empty", &empty),
            encoded("depth-all-nan", &holes),
            encoded("image-huge-dimensions", &huge),
            encoded("depth-16uc1-with-float-bytes", &depth16),
        ]
    } else if is(TypeId::of::<CameraInfo>()) {
        let mut nan = CameraInfo::pinhole(header(), 640, 480, 600.0, 600.0, 320.0, 240.0);
        nan.k = [f64::NAN; 9];
        let zero = CameraInfo::pinhole(header(), 0, 0, 0.0, 0.0, 0.0, 0.0);
        vec![encoded("camera-info-nan", &nan), encoded("camera-info-zero", &zero)]
    } else if is(TypeId::of::<JointState>()) {
        let names: Vec<String> = JOINT_NAMES.iter().map(|n| n.to_string()).collect();
        let nan = JointState {
            header: header(),
            name: names.clone(),
            position: vec![f64::NAN; names.len()],
            velocity: vec![f64::INFINITY; names.len()],
            effort: Vec::new(),
        };
        let unknown = JointState {
            header: header(),
            name: vec!["no_such_joint".into()],
            position: vec![0.0],
            ..JointState::default()
        };
        let short = JointState { header: header(), name: names, position: vec![0.0], ..JointState::default() };
        vec![
            encoded("joint-state-nan", &nan),
            encoded("joint-state-unknown-joint", &unknown),
            encoded("joint-state-fewer-positions-than-names", &short),
        ]
    } else if is(TypeId::of::<JointTrajectory>()) {
        let names: Vec<String> = JOINT_NAMES.iter().map(|n| n.to_string()).collect();
        let dof = names.len();
        let point = |q: f64, t: f64| JointTrajectoryPoint {
            positions: vec![q; dof],
            velocities: vec![0.0; dof],
            time_from_start: ugrasp_msgs::Duration::from_secs_f64(t),
            ..JointTrajectoryPoint::default()
        };
        let empty = JointTrajectory { header: header(), joint_names: names.clone(), points: Vec::new() };
        let unknown =
            JointTrajectory { header: header(), joint_names: vec!["elbow".into(); dof], points: vec![point(0.0, 0.0)] };
        let nan = JointTrajectory { header: header(), joint_names: names.clone(), points: vec![point(f64::NAN, 0.0)] };
        let backwards = JointTrajectory {
            header: header(),
            joint_names: names.clone(),
            points: vec![point(1.0, 2.0), point(1.0, 1.0)],
        };
        let far = JointTrajectory { header: header(), joint_names: names, points: vec![point(100.0, 0.0)] };
        vec![
            encoded("trajectory-empty", &empty),
            encoded("trajectory-unknown-joints", &unknown),
            encoded("trajectory-nan", &nan),
            encoded("trajectory-time-backwards", &backwards),
            encoded("trajectory-past-the-limits", &far),
        ]
    } else if is(TypeId::of::<GripperCommand>()) {
        let nan = GripperCommand { header: header(), position: f64::NAN, max_effort: f64::INFINITY };
        let wide = GripperCommand { header: header(), position: 1e9, max_effort: -1.0 };
        vec![encoded("gripper-nan", &nan), encoded("gripper-past-its-range", &wide)]
    } else if is(TypeId::of::<GraspCandidates>()) {
        let bad = GraspCandidate {
            u: f32::NAN,
            v: f32::INFINITY,
            angle: f32::NAN,
            width_px: -5.0,
            width_m: f32::NAN,
            quality: f32::INFINITY,
            depth_m: f32::NAN,
            depth_estimated: false,
        };
        let nan = GraspCandidates { header: header(), candidates: vec![bad; 3], ..GraspCandidates::default() };
        let many = GraspCandidates {
            header: header(),
            candidates: vec![GraspCandidate { u: 1e9, v: -1e9, ..GraspCandidate::default() }; 2000],
            ..GraspCandidates::default()
        };
        vec![encoded("candidates-nan", &nan), encoded("candidates-off-the-image", &many)]
    } else if is(TypeId::of::<NormalQuery>()) {
        let nan = NormalQuery { stamp: Time::default(), pixels: vec![Pixel { u: f32::NAN, v: f32::INFINITY }] };
        let many = NormalQuery {
            stamp: Time::default(),
            pixels: (0..5000).map(|i| Pixel { u: i as f32, v: -(i as f32) }).collect(),
        };
        vec![encoded("normal-query-nan", &nan), encoded("normal-query-5000-pixels-off-the-image", &many)]
    } else {
        Vec::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::decode;

    #[test]
    fn every_kind_is_made_and_the_same_seed_makes_the_same_bytes() {
        let a = payloads::<JointTrajectory>(60, 7);
        assert_eq!(a, payloads::<JointTrajectory>(60, 7));
        assert_ne!(a, payloads::<JointTrajectory>(60, 8));
        for kind in ["random", "truncated", "encapsulation", "length", "nan", "bitflip", "trajectory-empty"] {
            assert!(a.iter().any(|p| p.kind == kind), "no {kind} payload");
        }
        // The mutations break the encoding most of the time; the hostile ones decode.
        let undecodable = a.iter().filter(|p| decode::<JointTrajectory>(&p.bytes).is_err()).count();
        assert!(undecodable >= 25, "only {undecodable} of {} fail to decode", a.len());
        for p in a.iter().filter(|p| p.kind.starts_with("trajectory-")) {
            assert!(decode::<JointTrajectory>(&p.bytes).is_ok(), "{} does not decode", p.kind);
        }
        assert_eq!(payloads::<Image>(0, 1).len(), 7, "the hostile images alone");
    }
}
