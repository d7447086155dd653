//! The normal-estimation node over Zenoh: a query and each error reply.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_bus::Error;
use ugrasp_interfaces::NORMAL_SERVICE;
use ugrasp_interfaces::{CAMERA_INFO, DEPTH_IMAGE};
use ugrasp_msgs::{CameraInfo, Header, Image, NormalQuery, Pixel, Time};
use ugrasp_normal_est::scenes::{render, tilted_plane, CAMERA, HEIGHT, WIDTH};

const T: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread")]
async fn normals_are_answered_over_zenoh_and_errors_are_clear() {
    let (port, ns) = (free_port(), unique_namespace("normals"));
    let _router = spawn_router(port, &ns);
    let _normals = spawn_node("normal-est", "normals", port, &ns, &[]);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["normals"], T).await;
    let query = |pixels: Vec<Pixel>| NormalQuery { stamp: Time::default(), pixels };
    let centre = vec![Pixel { u: 320.0, v: 240.0 }];

    // Before any frame: a clear error.
    match bus.query(NORMAL_SERVICE, &query(centre.clone()), T).await {
        Err(Error::Refused { reason, .. }) => assert_eq!(reason, "no depth frame received yet"),
        other => panic!("{other:?}"),
    }

    // A plane tilted 30° about x, 0.5 m away.
    let plane = tilted_plane(0.5, 30f64.to_radians(), 0.0);
    let stamp = Time { sec: 100, nanosec: 5 };
    let header = Header::new(stamp, "camera_color_optical_frame");
    let info =
        CameraInfo::pinhole(header.clone(), WIDTH as u32, HEIGHT as u32, CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy);
    let depth = Image::from_depth_m(header, WIDTH as u32, HEIGHT as u32, &render(&[plane]));
    let infos = bus.publisher(CAMERA_INFO).await.unwrap();
    let depths = bus.publisher(DEPTH_IMAGE).await.unwrap();
    let deadline = tokio::time::Instant::now() + T;
    while counter(&status(&bus, "normals").await, "depth_frames") == 0 {
        assert!(tokio::time::Instant::now() < deadline, "the node never took a depth frame");
        infos.put(&info).await.unwrap();
        depths.put(&depth).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    let pixels = vec![Pixel { u: 320.0, v: 240.0 }, Pixel { u: 1000.0, v: 5.0 }];
    let answer = bus.query(NORMAL_SERVICE, &NormalQuery { stamp, pixels }, T).await.unwrap();
    assert_eq!(answer.header.stamp, stamp);
    let n = &answer.normals[0];
    assert!(n.valid, "{}", n.error);
    // The true normal, facing the camera: (0, sin 30°, −cos 30°) up to the tilt's sign.
    let angle = (n.normal.y.abs() - 0.5).abs() + (n.normal.z + 30f64.to_radians().cos()).abs() + n.normal.x.abs();
    assert!(angle < 0.02, "{:?}", n.normal);
    assert!((n.point.z - 0.5).abs() < 1e-3, "{:?}", n.point);
    assert!(!answer.normals[1].valid && answer.normals[1].error.contains("outside the 640×480 image"));

    // A frame it does not hold, and a request that is not a NormalQuery.
    let old = NormalQuery { stamp: Time { sec: 1, nanosec: 0 }, pixels: centre };
    match bus.query(NORMAL_SERVICE, &old, T).await {
        Err(Error::Refused { reason, .. }) => assert!(reason.contains("no depth frame with stamp 1.0"), "{reason}"),
        other => panic!("{other:?}"),
    }
    let replies = bus.session().get(ns.key(NORMAL_SERVICE.path)).payload(vec![1u8, 2, 3]).timeout(T).await.unwrap();
    let reply = replies.recv_async().await.unwrap();
    let err = reply.result().unwrap_err().payload().try_to_string().unwrap().into_owned();
    assert!(err.contains("is not a ugrasp_msgs/msg/NormalQuery"), "{err}");
    let s = status(&bus, "normals").await;
    assert_eq!(s.decode_errors, 1);
    bus.session().close().await.unwrap();
}

#[test]
fn the_normals_benchmark_reports_json() {
    let out = ugrasp().args(["bench", "normals", "--n", "200", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["fit"]["n"], 200);
    assert_eq!(report["zenoh_query"]["n"], 200);
    assert!(report["fit"]["p99_us"].as_f64().unwrap() >= report["fit"]["p50_us"].as_f64().unwrap());
    assert!(report["valid_fraction"].as_f64().unwrap() > 0.9, "{report}");
}
