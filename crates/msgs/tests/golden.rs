//! Golden bytes written out by hand from the CDR rules (see `cdr.rs`), offsets counted from
//! the first byte after the encapsulation header.

use ugrasp_msgs::{decode, encode, Header, Image, JointState, Time};

#[test]
fn header_bytes() {
    let msg = Header::new(Time { sec: 1, nanosec: 2 }, "cam");
    #[rustfmt::skip]
    let golden: &[u8] = &[
        0x00, 0x01, 0x00, 0x00, // encapsulation: CDR little-endian
        0x01, 0x00, 0x00, 0x00, // 0: stamp.sec = 1
        0x02, 0x00, 0x00, 0x00, // 4: stamp.nanosec = 2
        0x04, 0x00, 0x00, 0x00, // 8: frame_id length 4 (with NUL)
        b'c', b'a', b'm', 0x00, // 12: "cam\0"
    ];
    assert_eq!(encode(&msg).unwrap(), golden);
    assert_eq!(decode::<Header>(golden).unwrap(), msg);
}

#[test]
fn image_bytes() {
    let msg = Image {
        header: Header::new(Time { sec: 0x10, nanosec: 0x20 }, "c"),
        height: 2,
        width: 1,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 1,
        data: vec![0xAA, 0xBB],
    };
    #[rustfmt::skip]
    let golden: &[u8] = &[
        0x00, 0x01, 0x00, 0x00,
        0x10, 0x00, 0x00, 0x00, // 0: sec
        0x20, 0x00, 0x00, 0x00, // 4: nanosec
        0x02, 0x00, 0x00, 0x00, // 8: frame_id length 2
        b'c', 0x00,             // 12: "c\0"
        0x00, 0x00,             // 14: pad to 16
        0x02, 0x00, 0x00, 0x00, // 16: height
        0x01, 0x00, 0x00, 0x00, // 20: width
        0x06, 0x00, 0x00, 0x00, // 24: encoding length 6
        b'm', b'o', b'n', b'o', b'8', 0x00, // 28: "mono8\0"
        0x00,                   // 34: is_bigendian
        0x00,                   // 35: pad to 36
        0x01, 0x00, 0x00, 0x00, // 36: step
        0x02, 0x00, 0x00, 0x00, // 40: data length
        0xAA, 0xBB,             // 44: data
    ];
    assert_eq!(encode(&msg).unwrap(), golden);
    assert_eq!(decode::<Image>(golden).unwrap(), msg);
}

#[test]
fn joint_state_bytes() {
    let msg = JointState {
        header: Header::new(Time { sec: 3, nanosec: 4 }, ""),
        name: vec!["a".into(), "bc".into()],
        position: vec![1.0, -2.5],
        velocity: vec![],
        effort: vec![0.5],
    };
    #[rustfmt::skip]
    let golden: &[u8] = &[
        0x00, 0x01, 0x00, 0x00,
        0x03, 0x00, 0x00, 0x00, // 0: sec
        0x04, 0x00, 0x00, 0x00, // 4: nanosec
        0x01, 0x00, 0x00, 0x00, // 8: frame_id length 1: the empty string is just its NUL
        0x00,                   // 12: "\0"
        0x00, 0x00, 0x00,       // 13: pad to 16
        0x02, 0x00, 0x00, 0x00, // 16: name count
        0x02, 0x00, 0x00, 0x00, // 20: "a" length 2
        b'a', 0x00, 0x00, 0x00, // 24: "a\0", pad to 28
        0x03, 0x00, 0x00, 0x00, // 28: "bc" length 3
        b'b', b'c', 0x00, 0x00, // 32: "bc\0", pad to 36
        0x02, 0x00, 0x00, 0x00, // 36: position count
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xF0, 0x3F, // 40: 1.0 (already 8-aligned)
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04, 0xC0, // 48: -2.5
        0x00, 0x00, 0x00, 0x00, // 56: velocity count 0
        0x01, 0x00, 0x00, 0x00, // 60: effort count 1
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xE0, 0x3F, // 64: 0.5
    ];
    assert_eq!(encode(&msg).unwrap(), golden);
    assert_eq!(decode::<JointState>(golden).unwrap(), msg);
}

#[test]
fn an_image_is_encoded_into_one_exact_allocation() {
    // No growth of the buffer means no reallocation, so the pixels are copied exactly once.
    let pixels: Vec<u8> = (0..640 * 480 * 3).map(|i| (i % 251) as u8).collect();
    let msg = Image::from_rgb8(Header::default(), 640, 480, pixels);
    let bytes = encode(&msg).unwrap();
    assert_eq!(bytes.capacity(), bytes.len());
    let back: Image = decode(&bytes).unwrap();
    assert_eq!(back.data.capacity(), back.data.len());
    assert_eq!(back, msg);
}
