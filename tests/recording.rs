//! `ugrasp record`, `replay` and `replay --offline` on a live simulated graph: a session
//! recorded, replayed into another namespace and recorded again matches byte for byte; SIGTERM
//! leaves a finished file; offline replay through perception reproduces the live outputs, twice
//! the same, and catches a changed parameter; offline replay through the planner likewise.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use common::*;
use nix::sys::signal::Signal;
use ugrasp_bus::Recording;
use ugrasp_eval::offline::{replay_offline, OfflineNode};

/// Payloads per key path, in order.
fn by_path(file: &Path) -> BTreeMap<String, Vec<Vec<u8>>> {
    let mut out: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    let mut messages = Recording::open(file).unwrap().messages().unwrap();
    for m in messages.by_ref() {
        out.entry(m.path().to_owned()).or_default().push(m.data);
    }
    assert_eq!(messages.damage(), None, "{}", file.display());
    out
}

fn record(port: u16, ns: &str, file: &Path, keys: &[&str]) -> Proc {
    let mut cmd = ugrasp();
    cmd.args(["record", "-o"]).arg(file).args(["--namespace", ns, "--connect", &format!("tcp/127.0.0.1:{port}")]);
    cmd.args(keys);
    spawn(cmd, "record")
}

const PERCEPTION: [&str; 3] = ["weights=random", "input_size=64", "post.threshold=0.0"];

#[tokio::test(flavor = "multi_thread")]
async fn a_live_session_replays_byte_for_byte_and_offline_perception_reproduces_it() {
    let (port, ns) = (free_port(), unique_namespace("record"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=5"]);
    let _arm = spawn_node("arm-driver", "arm", port, &ns, &["start=\"observation\""]);
    let _perception = spawn_node("perception", "perception", port, &ns, &PERCEPTION);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["world", "arm", "perception"], Duration::from_secs(60)).await;
    bus.session().close().await.unwrap();

    // Record the graph's data for a few seconds; SIGTERM ends it with a finished file.
    let dir = tempfile::tempdir().unwrap();
    let live = dir.path().join("live.mcap");
    let keys = ["camera/**", "joint_states", "tf", "perception/**", "world/grasp_outcome"];
    let mut recorder = record(port, ns.as_str(), &live, &keys);
    std::thread::sleep(Duration::from_secs(4));
    recorder.signal(Signal::SIGTERM);
    let exit = recorder.wait_timeout(Duration::from_secs(20)).expect("the recorder did not stop on SIGTERM");
    assert!(exit.success(), "recorder exit {exit}");
    let info = Recording::open(&live).unwrap().info().unwrap();
    assert_eq!(info.summary_messages, Some(info.messages), "the file was not finished");
    assert!(info.chunks.unwrap_or(0) >= 1);
    let recorded = by_path(&live);
    for path in ["camera/color/image_raw", "camera/depth/image_raw", "joint_states", "perception/grasp_candidates"] {
        assert!(recorded.get(path).is_some_and(|m| !m.is_empty()), "nothing on {path}: {:?}", recorded.keys());
    }

    // Replay it into another namespace while recording that namespace: the same bytes come out.
    let other = format!("{}/replayed", ns.as_str());
    let copy = dir.path().join("copy.mcap");
    let mut second = record(port, &other, &copy, &[]);
    let mut cmd = ugrasp();
    cmd.arg("replay").arg(&live).args([
        "--namespace",
        &other,
        "--connect",
        &format!("tcp/127.0.0.1:{port}"),
        "--rate",
        "2",
    ]);
    let mut replay = spawn(cmd, "replay");
    let exit = replay.wait_timeout(Duration::from_secs(60)).expect("replay did not finish");
    assert!(exit.success(), "replay exit {exit}");
    std::thread::sleep(Duration::from_millis(500));
    second.signal(Signal::SIGINT);
    assert!(second.wait_timeout(Duration::from_secs(20)).expect("second recorder did not stop").success());
    let replayed = by_path(&copy);
    assert_eq!(replayed.keys().collect::<Vec<_>>(), recorded.keys().collect::<Vec<_>>());
    for (path, messages) in &recorded {
        assert_eq!(replayed[path].len(), messages.len(), "{path}");
        assert!(replayed[path] == *messages, "{path}: payloads differ");
    }
    // At twice the rate, half the time.
    let copy_info = Recording::open(&copy).unwrap().info().unwrap();
    let ratio = copy_info.duration_s() / info.duration_s();
    assert!((0.4..0.65).contains(&ratio), "replayed span {} s of {} s", copy_info.duration_s(), info.duration_s());

    // Offline through perception with the live node's parameters: every output reproduced.
    let params: Vec<String> = PERCEPTION.iter().map(|s| s.to_string()).collect();
    let recording = Recording::open(&live).unwrap();
    let first = replay_offline(&recording, OfflineNode::Perception, &params).unwrap();
    assert!(first.compared >= 3, "{:?}", first.lines());
    assert_eq!(first.compared, recorded["perception/grasp_candidates"].len() as u64 - first.missing_inputs);
    assert!(first.differences.is_empty(), "{:#?}", first.lines());
    let again = replay_offline(&recording, OfflineNode::Perception, &params).unwrap();
    assert_eq!((again.compared, &again.differences), (first.compared, &first.differences));
    // A changed parameter shows.
    let mut changed = params.clone();
    changed.push("post.threshold=0.999".into());
    let report = replay_offline(&recording, OfflineNode::Perception, &changed).unwrap();
    // (A frame whose recorded output was empty already stays empty.)
    assert!(report.differing_outputs > 0 && report.differing_outputs * 2 >= report.compared, "{:#?}", report.lines());
    assert!(report.differences.iter().any(|d| d.contains("candidates recorded, 0 now")), "{:#?}", report.lines());
    // The command says the same, and fails when outputs differ.
    let out = ugrasp()
        .arg("replay")
        .arg(&live)
        .args([
            "--offline",
            "--through",
            "perception",
            "--param",
            "weights=random",
            "--param",
            "input_size=64",
            "--param",
            "post.threshold=0.0",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("the outputs match the recording"));
    let out = ugrasp().arg("replay").arg(&live).args(["--offline", "--through", "perception"]).output().unwrap();
    assert!(!out.status.success(), "the default input size differs from the recorded one");
}

#[test]
fn offline_planner_replay_reproduces_plans_and_catches_a_changed_parameter() {
    use ugrasp_bus::{RecordOptions, Recorder, Sample};
    use ugrasp_msgs::{encode, CameraInfo, GraspCandidate, GraspCandidates, Header, Message, Time};

    // A session as the live planner would leave it: joint states, camera info, candidates and
    // the planner's statuses, computed by the planner's own logic with its default parameters.
    let params = ugrasp_planner::Params::default();
    let planner = ugrasp_planner::planner(&params).unwrap();
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let info = CameraInfo::pinhole(
        Header::new(Time::from_nanos(1), "cam"),
        640,
        480,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plans.mcap");
    let mut recorder = Recorder::create(RecordOptions::new(&path, "ns")).unwrap();
    let mut write = |key: &str, t: u64, data: Vec<u8>, type_name: &str| {
        recorder
            .write(&Sample {
                key: format!("ns/{key}"),
                type_name: Some(type_name.into()),
                data,
                log_time: t,
                publish_time: t,
            })
            .unwrap()
    };
    let q = ugrasp_robot::OBSERVATION;
    let mut history = ugrasp_planner::JointHistory::new(10.0);
    let base = 1_000_000_000_000u64;
    write("camera/color/camera_info", base, encode(&info).unwrap(), CameraInfo::DEFINITION.name);
    for frame in 0..4u64 {
        let t = base + frame * 1_000_000_000;
        for i in 0..10 {
            let js = ugrasp_arm_driver::joint_state_at(Time::from_nanos(t + i * 10_000_000), &q);
            history.push(&planner.arm, &js).unwrap();
            write("joint_states", t + i * 10_000_000, encode(&js).unwrap(), ugrasp_msgs::JointState::DEFINITION.name);
        }
        let stamp = Time::from_nanos(t + 50_000_000);
        let candidates = GraspCandidates {
            header: Header::new(stamp, "cam"),
            candidates: vec![
                GraspCandidate {
                    u: 330.0 + frame as f32 * 10.0,
                    v: 240.0,
                    angle: 0.3,
                    width_px: 40.0,
                    width_m: 0.05,
                    quality: 0.9,
                    depth_m: 0.5,
                    depth_estimated: false,
                },
                GraspCandidate {
                    u: 5.0,
                    v: 5.0,
                    angle: 0.0,
                    width_px: 40.0,
                    width_m: 0.05,
                    quality: 0.5,
                    depth_m: 1.4,
                    depth_estimated: false,
                },
            ],
            ..Default::default()
        };
        write(
            "perception/grasp_candidates",
            t + 100_000_000,
            encode(&candidates).unwrap(),
            GraspCandidates::DEFINITION.name,
        );
        let cam = ugrasp_planner::camera_from_info(&info, (camera.min_depth_m, camera.max_depth_m)).unwrap();
        let q_frame = history.at(stamp, params.joint_state_tolerance_s).unwrap().to_vec();
        let outcome = planner.plan(&ugrasp_planner::PlanRequest {
            candidates: &candidates,
            camera: &cam,
            q_at_frame: &q_frame,
            q_now: history.latest().unwrap(),
            normals: None,
        });
        assert!(outcome.status.success, "{:?}", outcome.status.rejections);
        write(
            "planner/status",
            t + 150_000_000,
            encode(&outcome.status).unwrap(),
            ugrasp_msgs::PlanStatus::DEFINITION.name,
        );
    }
    recorder.finish().unwrap();

    let recording = Recording::open(&path).unwrap();
    let report = replay_offline(&recording, OfflineNode::Planner, &[]).unwrap();
    assert_eq!((report.recorded_outputs, report.compared), (4, 4), "{:#?}", report.lines());
    assert!(report.differences.is_empty(), "{:#?}", report.lines());
    // Slower joints make longer plans.
    let slower = replay_offline(&recording, OfflineNode::Planner, &["plan.speed_scale=0.25".into()]).unwrap();
    assert_eq!(slower.differing_outputs, 4, "{:#?}", slower.lines());
    assert!(slower.differences.iter().all(|d| d.contains("plan duration")), "{:#?}", slower.lines());
    // Normals cannot be replayed offline: refused, with the reason.
    let e = replay_offline(&recording, OfflineNode::Planner, &["orientation=\"surface-normal\"".into()]).unwrap_err();
    assert!(e.to_string().contains("orientation=viewpoint"), "{e}");
}

/// Messages readable in a file, and the damage that ended the reading.
fn readable(file: &Path) -> (u64, Option<String>) {
    let mut messages = Recording::open(file).unwrap().messages().unwrap();
    let n = messages.by_ref().count() as u64;
    (n, messages.damage().map(str::to_owned))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_recorder_loses_at_most_its_open_chunk() {
    let (port, ns) = (free_port(), unique_namespace("record-kill"));
    let _router = spawn_router(port, &ns);
    let _arm = spawn_node("arm-driver", "arm", port, &ns, &["rate_hz=100"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["arm"], Duration::from_secs(30)).await;
    let joints = bus.subscriber(ugrasp_interfaces::JOINT_STATES, ugrasp_bus::Buffering::Queue(4096)).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("killed.mcap");
    let mut recorder = record(port, ns.as_str(), &file, &["joint_states"]);
    // Count what the arm published while the recorder ran, then kill it without warning.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut seen = 0u64;
    let until = std::time::Instant::now() + Duration::from_secs(3);
    while std::time::Instant::now() < until {
        if tokio::time::timeout(Duration::from_millis(100), joints.recv()).await.is_ok() {
            seen += 1;
        }
    }
    recorder.signal(Signal::SIGKILL);
    recorder.wait_timeout(Duration::from_secs(10)).expect("SIGKILL ends the recorder");
    let (read, damage) = readable(&file);
    // Chunks close every second: at most about 1 s of 100 Hz joint states is lost, and the
    // file says it was not finished.
    assert!(read + 150 >= seen, "read {read} of the {seen}+ joint states published in the last 3 s");
    assert!(damage.is_some(), "a killed recorder's file has no summary");
    let info = ugrasp().args(["info"]).arg(&file).output().unwrap();
    assert!(info.status.success(), "{}", String::from_utf8_lossy(&info.stderr));
    assert!(String::from_utf8_lossy(&info.stdout).contains("/joint_states"));
    bus.session().close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn a_full_disk_ends_the_recording_with_a_clear_error_and_a_readable_file() {
    if !nix::unistd::geteuid().is_root() {
        // CI runs as root: there a skip would hide the test, so it fails instead.
        assert!(std::env::var_os("CI").is_none(), "CI must run this test as root (a tmpfs mount)");
        eprintln!("SKIPPED: needs root to mount a small tmpfs (CI runs as root)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let disk = dir.path().join("disk");
    std::fs::create_dir(&disk).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=6m", "tmpfs"])
        .arg(&disk)
        .status()
        .expect("run mount");
    assert!(mounted.success(), "mount a 6 MB tmpfs");
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(disk.clone());

    let (port, ns) = (free_port(), unique_namespace("record-full"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=10", "threads=1"]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["world"], Duration::from_secs(30)).await;
    let file = disk.join("full.mcap");
    let mut recorder = record(port, ns.as_str(), &file, &["camera/**"]);
    // Frames of ~2.4 MB fill 6 MB within seconds: the recorder must stop by itself.
    let exit = recorder.wait_timeout(Duration::from_secs(60)).expect("the recorder did not stop on a full disk");
    let mut stderr = String::new();
    std::io::Read::read_to_string(recorder.child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(!exit.success(), "a full disk is an error");
    assert!(stderr.contains("recording stopped") && stderr.contains("No space left on device"), "{stderr}");
    assert!(stderr.contains(&file.display().to_string()), "the error names the file: {stderr}");
    let (read, _) = readable(&file);
    assert!(read >= 1, "the chunks written before the disk filled are readable");
    bus.session().close().await.unwrap();
}
