//! Bad payloads never crash a decoder: random bytes and mutations of real messages (flipped
//! bytes, lengths far past the buffer, cuts, insertions, a wrong encapsulation) given to the
//! decoder of every registered type come back as a value or an error, never a panic or an
//! allocation the payload cannot back. (A bounded proptest, so it runs in CI on stable Rust;
//! cargo-fuzz would need a nightly toolchain.)

use proptest::prelude::*;
use ugrasp_msgs::*;

/// Real encodings to mutate: images, joint states and trajectories, candidates, transforms.
fn seeds() -> Vec<Vec<u8>> {
    let h = Header::new(Time { sec: 1_700_000_000, nanosec: 5 }, "camera_color_optical_frame");
    let joints: Vec<String> = (1..=7).map(|i| format!("j2s7s300_joint_{i}")).collect();
    let point = JointTrajectoryPoint {
        positions: vec![0.5; 7],
        velocities: vec![0.0; 7],
        accelerations: Vec::new(),
        effort: Vec::new(),
        time_from_start: Duration { sec: 1, nanosec: 0 },
    };
    vec![
        encode(&Image::from_rgb8(h.clone(), 4, 2, (0..24).collect())).unwrap(),
        encode(&Image::from_depth_m(h.clone(), 2, 2, &[0.5, 0.0, f32::NAN, 0.7])).unwrap(),
        encode(&CameraInfo::pinhole(h.clone(), 640, 480, 615.0, 615.0, 320.0, 240.0)).unwrap(),
        encode(&JointState {
            header: h.clone(),
            name: joints.clone(),
            position: vec![1.0; 7],
            velocity: vec![0.0; 7],
            effort: vec![],
        })
        .unwrap(),
        encode(&JointTrajectory { header: h.clone(), joint_names: joints, points: vec![point.clone(), point] })
            .unwrap(),
        encode(&GripperCommand { header: h.clone(), position: 0.05, max_effort: 10.0 }).unwrap(),
        encode(&ExecutionStatus { header: h.clone(), goal_id: 7, state: 1, error_code: 0, message: "ok".into() })
            .unwrap(),
        encode(&TFMessage::default()).unwrap(),
        encode(&Clock { clock: h.stamp }).unwrap(),
        encode(&Empty::default()).unwrap(),
    ]
}

/// One change to a payload.
#[derive(Debug, Clone)]
enum Mutation {
    Flip {
        at: usize,
        bits: u8,
    },
    /// A 32-bit little-endian value written at an aligned offset: lengths past the buffer.
    Length {
        at: usize,
        value: u32,
    },
    Cut {
        at: usize,
    },
    Insert {
        at: usize,
        bytes: Vec<u8>,
    },
    /// Another encapsulation (big-endian, XCDR2, garbage).
    Encapsulation([u8; 4]),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(at, bits)| Mutation::Flip { at, bits }),
        (any::<usize>(), prop_oneof![Just(u32::MAX), Just(0x7FFF_FFFF), Just(0x1000_0000), 0u32..4096])
            .prop_map(|(at, value)| Mutation::Length { at, value }),
        any::<usize>().prop_map(|at| Mutation::Cut { at }),
        (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        any::<[u8; 4]>().prop_map(Mutation::Encapsulation),
    ]
}

fn apply(mut bytes: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let n = bytes.len().max(1);
    match m {
        Mutation::Flip { at, bits } => {
            if let Some(b) = bytes.get_mut(at % n) {
                *b ^= bits;
            }
        }
        Mutation::Length { at, value } => {
            let at = (at % n) & !3;
            if at + 4 <= bytes.len() {
                bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
        }
        Mutation::Cut { at } => bytes.truncate(at % n),
        Mutation::Insert { at, bytes: extra } => {
            let at = at % n;
            bytes.splice(at.min(bytes.len())..at.min(bytes.len()), extra.iter().copied());
        }
        Mutation::Encapsulation(e) => {
            if bytes.len() >= 4 {
                bytes[..4].copy_from_slice(e);
            }
        }
    }
    bytes
}

/// Every registered type's decoder on `bytes`: each returns, none panics; an image that decodes
/// is also checked and read as depth (what every image subscriber does first).
fn decode_with_every_type(bytes: &[u8]) {
    for t in TYPES {
        let _ = (t.to_json)(bytes);
    }
    if let Ok(image) = decode::<Image>(bytes) {
        let _ = image.validate();
        let _ = image.depth_m();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn mutated_messages_are_refused_or_read_never_a_crash(
        seed in 0usize..10,
        mutations in proptest::collection::vec(mutation(), 1..6),
    ) {
        let payload = mutations.iter().fold(seeds()[seed].clone(), apply);
        decode_with_every_type(&payload);
    }

    #[test]
    fn random_bytes_are_refused_or_read_never_a_crash(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_with_every_type(&bytes);
        // With a valid encapsulation header in front, the body is read.
        let mut framed = CDR_LE_HEADER.to_vec();
        framed.extend_from_slice(&bytes);
        decode_with_every_type(&framed);
    }
}

#[test]
fn an_image_whose_sizes_overflow_is_refused_not_a_crash() {
    // Found by `ugrasp fuzz`: width × height at u32::MAX overflowed the size check itself.
    let h = Header::default();
    let mut huge = Image::from_rgb8(h.clone(), 2, 2, vec![0; 12]);
    (huge.width, huge.height, huge.step) = (u32::MAX, u32::MAX, u32::MAX);
    assert!(huge.validate().unwrap_err().contains("shorter than width"));
    huge.step = 2;
    huge.width = 1;
    huge.encoding = "16UC1".into();
    assert!(huge.depth_m().unwrap_err().contains("needs"), "{:?}", huge.validate());
    // Also found by it: an empty image passed the check and its 0-byte rows crashed the reader.
    let empty = Image::from_depth_m(h, 0, 0, &[]);
    assert!(empty.depth_m().unwrap_err().contains("no pixels"));
}

#[test]
fn a_length_far_past_the_buffer_is_an_error_that_says_so() {
    // A JointState whose frame_id length claims 4 GiB.
    let mut bytes = seeds()[3].clone();
    bytes[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let err = decode::<JointState>(&bytes).unwrap_err().to_string();
    assert!(err.contains("4294967295 bytes needed") && err.contains("left"), "{err}");
}
