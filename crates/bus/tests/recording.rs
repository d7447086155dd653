//! MCAP recordings written and read back: summary counts, schemas, splitting, and damaged files.

use std::path::Path;

use ugrasp_bus::recording::RecordedMessage;
use ugrasp_bus::{RecordOptions, Recorder, Recording, Sample};
use ugrasp_msgs::{encode, Header, Image, JointState, Message, Time};

fn sample<M: Message>(key: &str, msg: &M, t: u64) -> Sample {
    Sample {
        key: key.into(),
        type_name: Some(M::DEFINITION.name.into()),
        data: encode(msg).unwrap(),
        log_time: t,
        publish_time: t,
    }
}

/// 200 joint states and 20 small images over 2 s, in arrival order.
fn session() -> Vec<Sample> {
    let mut out = Vec::new();
    for i in 0..200u64 {
        let t = 1_000_000_000 + i * 10_000_000;
        let js = JointState {
            header: Header::new(Time::from_nanos(t), ""),
            name: vec!["j".into()],
            position: vec![i as f64],
            ..Default::default()
        };
        out.push(sample("ns/joint_states", &js, t));
        if i % 10 == 0 {
            let pixels: Vec<u8> = (0..64 * 48 * 3).map(|p| ((p as u64 + i) % 251) as u8).collect();
            let image = Image::from_rgb8(Header::new(Time::from_nanos(t), "cam"), 64, 48, pixels);
            out.push(sample("ns/camera/color/image_raw", &image, t + 1));
        }
    }
    out
}

fn record(path: &Path, samples: &[Sample], chunk_size: u64) -> Vec<std::path::PathBuf> {
    let mut options = RecordOptions::new(path, "ns");
    options.chunk_size = chunk_size;
    let mut recorder = Recorder::create(options).unwrap();
    for s in samples {
        recorder.write(s).unwrap();
    }
    recorder.finish().unwrap()
}

#[test]
fn the_summary_counts_what_was_written_and_messages_read_back_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let samples = session();
    record(&path, &samples, 16 * 1024);

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, 220);
    let mut per_topic: Vec<(String, u64)> =
        stats.channel_message_counts.iter().map(|(id, n)| (summary.channels[id].topic.clone(), *n)).collect();
    per_topic.sort();
    assert_eq!(per_topic, [("/ns/camera/color/image_raw".to_owned(), 20), ("/ns/joint_states".to_owned(), 200)]);
    assert!(summary.chunk_indexes.len() > 3, "{} chunks", summary.chunk_indexes.len());
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"));
    // Schemas as ROS 2 tools want them: ros2msg with the dependencies' definitions.
    let image_channel = summary.channels.values().find(|c| c.topic.ends_with("image_raw")).unwrap();
    let schema = image_channel.schema.as_ref().unwrap();
    assert_eq!((schema.name.as_str(), schema.encoding.as_str()), ("sensor_msgs/msg/Image", "ros2msg"));
    let text = String::from_utf8(schema.data.to_vec()).unwrap();
    assert!(text.contains("MSG: std_msgs/Header") && text.contains("MSG: builtin_interfaces/Time"), "{text}");
    assert_eq!(image_channel.message_encoding, "cdr");

    let recording = Recording::open(&path).unwrap();
    let read: Vec<RecordedMessage> = recording.messages().unwrap().collect();
    assert_eq!(read.len(), samples.len());
    for (r, s) in read.iter().zip(&samples) {
        assert_eq!((r.key.as_str(), r.log_time, &r.data), (s.key.as_str(), s.log_time, &s.data));
        assert_eq!(r.path(), s.key.strip_prefix("ns/").unwrap());
    }
    let info = recording.info().unwrap();
    assert_eq!((info.messages, info.summary_messages, info.damage.clone()), (220, Some(220), None));
    let joints = info.channels.iter().find(|c| c.topic == "/ns/joint_states").unwrap();
    assert!((joints.rate_hz() - 100.0).abs() < 0.5, "{}", joints.rate_hz());
}

#[test]
fn a_file_cut_short_mid_chunk_yields_its_complete_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("whole.mcap");
    record(&path, &session(), 16 * 1024);
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    // Cut in the middle of the fourth chunk: the first three are whole.
    let fourth = &summary.chunk_indexes[3];
    let cut = (fourth.chunk_start_offset + fourth.chunk_length / 2) as usize;
    let complete: usize = summary.chunk_indexes[..3]
        .iter()
        .map(|c| summary.read_message_indexes(&bytes, c).unwrap().values().map(Vec::len).sum::<usize>())
        .sum();
    assert!(complete > 0);
    let cut_path = dir.path().join("cut.mcap");
    std::fs::write(&cut_path, &bytes[..cut]).unwrap();

    let recording = Recording::open(&cut_path).unwrap();
    let mut messages = recording.messages().unwrap();
    let read = messages.by_ref().count();
    assert_eq!(read, complete);
    let damage = messages.damage().expect("the damage is reported");
    assert!(
        damage.contains("truncated") && damage.contains(&format!("after {complete} complete messages")),
        "{damage}"
    );
    let info = recording.info().unwrap();
    assert_eq!((info.messages as usize, info.chunks), (complete, None));
}

#[test]
fn a_file_that_is_not_mcap_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mcap");
    std::fs::write(&path, b"just some text, not a recording").unwrap();
    let e = Recording::open(&path).unwrap_err().to_string();
    assert!(e.contains("notes.mcap") && e.contains("not an MCAP file"), "{e}");
    let e = Recording::open(dir.path().join("missing.mcap")).unwrap_err().to_string();
    assert!(e.contains("cannot open"), "{e}");
}

#[test]
fn recordings_split_by_size_and_by_duration() {
    let dir = tempfile::tempdir().unwrap();
    let samples = session();
    let mut options = RecordOptions::new(dir.path().join("big.mcap"), "ns");
    options.split_size = Some(40_000);
    let mut recorder = Recorder::create(options).unwrap();
    for s in &samples {
        recorder.write(s).unwrap();
    }
    let files = recorder.finish().unwrap();
    assert!(files.len() >= 3, "{files:?}");
    assert!(files[0].ends_with("big_0.mcap") && files[1].ends_with("big_1.mcap"));
    let total: usize = files.iter().map(|f| Recording::open(f).unwrap().messages().unwrap().count()).sum();
    assert_eq!(total, samples.len());

    let mut options = RecordOptions::new(dir.path().join("timed.mcap"), "ns");
    options.split_duration = Some(std::time::Duration::from_millis(500));
    let mut recorder = Recorder::create(options).unwrap();
    for s in &samples {
        recorder.write(s).unwrap();
    }
    let files = recorder.finish().unwrap();
    // 2 s of messages in half-second files.
    assert_eq!(files.len(), 4, "{files:?}");
    for f in &files {
        let info = Recording::open(f).unwrap().info().unwrap();
        assert!(info.duration_s() < 0.5, "{}: {} s", f.display(), info.duration_s());
        assert_eq!(info.damage, None);
    }
}
