//! Every message type survives encode → decode, and its schema text names every dependency.

use ugrasp_msgs::*;

fn header(frame: &str) -> Header {
    Header::new(Time { sec: 1_700_000_000, nanosec: 999_999_999 }, frame)
}

fn round_trip<M: Message + PartialEq + std::fmt::Debug>(msg: M) {
    let bytes = encode(&msg).unwrap();
    assert_eq!(&bytes[..4], &CDR_LE_HEADER);
    let back: M = decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", M::DEFINITION.name));
    assert_eq!(back, msg, "{}", M::DEFINITION.name);
    // A payload cut anywhere before its end is refused, never misread.
    for cut in [bytes.len().saturating_sub(5), 4] {
        if cut < bytes.len() - 3 {
            assert!(decode::<M>(&bytes[..cut]).is_err(), "{} decoded from {cut} bytes", M::DEFINITION.name);
        }
    }
}

fn transform_stamped() -> TransformStamped {
    TransformStamped {
        header: header("base_link"),
        child_frame_id: "camera_color_optical_frame".into(),
        transform: Transform {
            translation: Vector3 { x: 0.1, y: -0.2, z: 0.3 },
            rotation: Quaternion { x: 0.0, y: 0.707, z: 0.0, w: 0.707 },
        },
    }
}

#[test]
fn every_type_round_trips() {
    round_trip(Time { sec: -5, nanosec: 7 });
    round_trip(Duration { sec: 3, nanosec: 500 });
    round_trip(header("camera"));
    round_trip(Empty::default());
    round_trip(Point { x: 1.0, y: 2.0, z: 3.0 });
    round_trip(Vector3 { x: -1.0, y: 0.5, z: 1e-9 });
    round_trip(Quaternion::IDENTITY);
    let pose =
        Pose { position: Point { x: 0.4, y: 0.0, z: 0.2 }, orientation: Quaternion { x: 1.0, y: 0.0, z: 0.0, w: 0.0 } };
    round_trip(pose);
    round_trip(PoseStamped { header: header("base_link"), pose });
    round_trip(transform_stamped().transform);
    round_trip(transform_stamped());
    round_trip(TFMessage { transforms: vec![transform_stamped(), transform_stamped()] });
    round_trip(Image::from_rgb8(header("cam"), 3, 2, (0..18).collect()));
    round_trip(Image::from_depth_m(header("cam"), 2, 2, &[0.5, f32::MAX, 0.0, 1.25]));
    round_trip(CameraInfo::pinhole(header("cam"), 640, 480, 615.0, 615.5, 320.0, 240.0));
    round_trip(RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: true });
    round_trip(JointState {
        header: header(""),
        name: (1..=7).map(|i| format!("j2s7s300_joint_{i}")).collect(),
        position: vec![4.71, 2.84, 0.0, 0.75, 4.62, 4.48, 4.88],
        velocity: vec![0.0; 7],
        effort: vec![],
    });
    let point = JointTrajectoryPoint {
        positions: vec![1.0, 2.0],
        velocities: vec![0.1, 0.2],
        accelerations: vec![],
        effort: vec![],
        time_from_start: Duration { sec: 1, nanosec: 5 },
    };
    round_trip(point.clone());
    round_trip(JointTrajectory {
        header: header("base_link"),
        joint_names: vec!["a".into(), "b".into()],
        points: vec![point.clone(), point],
    });
    let candidate = GraspCandidate {
        u: 320.5,
        v: 240.0,
        angle: -0.7,
        width_px: 40.0,
        width_m: 0.05,
        quality: 0.9,
        depth_m: 0.45,
        depth_estimated: true,
    };
    round_trip(candidate);
    round_trip(GraspCandidates {
        header: header("cam"),
        candidates: vec![candidate; 3],
        planning_time: Duration { sec: 0, nanosec: 150_000_000 },
        model: "full/random".into(),
    });
    round_trip(GripperCommand { header: header(""), position: 0.085, max_effort: 20.0 });
    round_trip(ExecutionStatus {
        header: header(""),
        goal_id: u64::MAX,
        state: ExecutionStatus::ABORTED,
        error_code: ExecutionStatus::PATH_TOLERANCE_VIOLATED,
        message: "watchdog".into(),
    });
    round_trip(GraspOutcome {
        header: header(""),
        attempt: 3,
        success: false,
        object: "box-2".into(),
        reason: "slipped".into(),
        judged_by: "physics".into(),
        judge_success: true,
        judge_reason: "antipodal".into(),
        lifted_m: 0.004,
        slip_m: 0.012,
        contacts: vec!["finger:box-2".into(), "palm:box-2".into()],
    });
    round_trip(ResetWorld { use_seed: true, seed: u64::MAX - 3 });
    round_trip(SceneDescription {
        header: header("j2s7s300_link_base"),
        seed: 42,
        attempts: 7,
        objects: vec![
            SceneObject {
                name: "bottle_1".into(),
                kind: "bottle".into(),
                pose: Pose {
                    position: Point { x: 0.1, y: -0.5, z: 0.0 },
                    orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
                },
                size: Vector3 { x: 0.06, y: 0.06, z: 0.2 },
            };
            2
        ],
    });
    round_trip(Pixel { u: 1.5, v: 2.5 });
    round_trip(NormalQuery { stamp: Time { sec: 1, nanosec: 2 }, pixels: vec![Pixel { u: 1.0, v: 2.0 }; 3] });
    let normal = SurfaceNormal {
        valid: true,
        error: String::new(),
        normal: Vector3 { x: 0.0, y: 0.0, z: -1.0 },
        point: Point { x: 0.1, y: 0.0, z: 0.5 },
        approach: Quaternion::IDENTITY,
        residual_m: 0.001,
        points_used: 225,
    };
    round_trip(normal.clone());
    round_trip(NormalResponse {
        header: header("cam"),
        normals: vec![normal, SurfaceNormal { error: "outside".into(), ..Default::default() }],
    });
    round_trip(PlanStatus {
        header: header("cam"),
        success: true,
        chosen: 1,
        rejections: vec!["out of reach".into()],
        plan_duration: Duration { sec: 9, nanosec: 1 },
        planning_time: Duration { sec: 0, nanosec: 3_000_000 },
    });
    round_trip(Counter { name: "frames".into(), value: 42 });
    round_trip(NodeStatus {
        header: header(""),
        node: "perception".into(),
        kind: "perception".into(),
        host: "robot".into(),
        pid: 1234,
        state: NodeStatus::DEGRADED,
        uptime: Duration { sec: 12, nanosec: 0 },
        received: 10,
        published: 9,
        decode_errors: 1,
        rejected: 2,
        last_error: "bad frame".into(),
        counters: vec![Counter { name: "frames".into(), value: 7 }],
    });
}

#[test]
fn registry_holds_every_type_once_with_decodable_schemas() {
    let mut names: Vec<_> = TYPES.iter().map(|t| t.definition.name).collect();
    let n = names.len();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), n, "a type is registered twice");
    for t in TYPES {
        let schema = t.definition.schema_text();
        for dep in t.definition.dependencies {
            assert!(
                schema.contains(&format!("MSG: {}\n", dep.short_name())),
                "{} lacks {}",
                t.definition.name,
                dep.name
            );
        }
        // Every type named in a field is defined somewhere in the schema.
        for line in schema.lines().filter(|l| !l.starts_with('#') && !l.starts_with('=') && !l.starts_with("MSG:")) {
            if let Some(ty) = line.split_whitespace().next().filter(|ty| ty.contains('/')) {
                let ty = ty.split('[').next().unwrap_or(ty);
                assert!(schema.contains(&format!("MSG: {ty}\n")), "{}: field type {ty} undefined", t.definition.name);
            }
        }
    }
    let image = lookup("sensor_msgs/Image").unwrap();
    let bytes = encode(&Image::from_rgb8(Header::default(), 1, 1, vec![1, 2, 3])).unwrap();
    let json = (image.to_json)(&bytes).unwrap();
    assert_eq!(json["encoding"], "rgb8");
    assert!(lookup("sensor_msgs/msg/Nope").is_none());
}

#[test]
fn transitive_dependencies_appear_once_in_rosbag2_layout() {
    let schema = TF_MESSAGE.schema_text();
    let rule = "=".repeat(80);
    assert!(schema.starts_with("geometry_msgs/TransformStamped[] transforms\n"));
    for dep in [
        "geometry_msgs/TransformStamped",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3",
        "geometry_msgs/Quaternion",
    ] {
        assert_eq!(schema.matches(&format!("{rule}\nMSG: {dep}\n")).count(), 1, "{dep}");
    }
}
