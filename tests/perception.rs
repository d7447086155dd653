//! The perception node over Zenoh on synthetic frames: candidates come out, bad frames are
//! refused with a reason and counted, and the node carries on.

mod common;

use std::time::Duration;

use common::*;
use ugrasp_bus::{Buffering, Bus, Publisher, Subscriber};
use ugrasp_interfaces::{CAMERA_INFO, COLOR_IMAGE, DEPTH_IMAGE, GRASP_CANDIDATES};
use ugrasp_msgs::{CameraInfo, GraspCandidates, Header, Image, NodeStatus, Time};

const T: Duration = Duration::from_secs(60);

/// The camera's keys, as a test drives them. Camera frames are best effort on the wall clock (a
/// congested queue drops them), so a frame is sent again, as a camera would, until perception
/// has acted on it.
struct CameraKeys {
    infos: Publisher<CameraInfo>,
    colors: Publisher<Image>,
    depths: Publisher<Image>,
}

impl CameraKeys {
    /// Sends `frame` until perception's candidates for it (its stamp) arrive on `out`.
    async fn until_candidates(&self, out: &Subscriber<GraspCandidates>, frame: &ugrasp_sim::Frame) -> GraspCandidates {
        let deadline = std::time::Instant::now() + T;
        loop {
            self.infos.put(&frame.info).await.unwrap();
            self.colors.put(&frame.color).await.unwrap();
            self.depths.put(&frame.depth).await.unwrap();
            if let Ok(Some(c)) = tokio::time::timeout(Duration::from_millis(500), out.recv()).await {
                if c.msg.header.stamp == frame.depth.header.stamp {
                    return c.msg;
                }
            }
            assert!(
                std::time::Instant::now() < deadline,
                "no candidates for the frame of {:?}",
                frame.depth.header.stamp
            );
        }
    }

    /// Sends a colour and depth pair until perception has refused more than `before` frames.
    async fn until_refused(&self, bus: &Bus, color: &Image, depth: &Image, before: u64, reason: &str) -> NodeStatus {
        let deadline = std::time::Instant::now() + T;
        loop {
            self.colors.put(color).await.unwrap();
            self.depths.put(depth).await.unwrap();
            let s = status(bus, "perception").await;
            // The pair is put again until it is refused, so a status may still report an
            // earlier pair's refusal, refused once more: wait for this pair's reason.
            if s.rejected > before && s.last_error.contains(reason) {
                return s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "the pair of {:?} was never refused: {s:?}",
                depth.header.stamp
            );
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn frames_become_ranked_candidates_and_bad_frames_are_counted() {
    let (port, ns) = (free_port(), unique_namespace("perception"));
    let _router = spawn_router(port, &ns);
    let _perception = spawn_random_perception(port, &ns);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["perception"], T).await;
    let out = bus.subscriber(GRASP_CANDIDATES, Buffering::Queue(8)).await.unwrap();
    let cam = CameraKeys {
        infos: bus.publisher(CAMERA_INFO).await.unwrap(),
        colors: bus.publisher(COLOR_IMAGE).await.unwrap(),
        depths: bus.publisher(DEPTH_IMAGE).await.unwrap(),
    };
    // A good frame: candidates with the frame's stamp, inside the image, with metres.
    let stamp = Time { sec: 42, nanosec: 7 };
    let frame = table_frame(stamp);
    let got = cam.until_candidates(&out, &frame).await;
    assert_eq!(got.header.stamp, stamp);
    assert_eq!(got.candidates.len(), 3);
    assert!(got.model.contains("random"), "{}", got.model);
    for c in &got.candidates {
        assert!((0.0..160.0).contains(&c.u) && (0.0..120.0).contains(&c.v), "{c:?}");
        assert!((c.depth_m - 0.6).abs() < 1e-4 && !c.depth_estimated);
        assert!((c.width_m - c.width_px * 0.6 / 150.0).abs() < 1e-5);
        assert!(c.angle.abs() <= std::f32::consts::FRAC_PI_2 + 1e-6);
    }
    assert!(got.candidates.windows(2).all(|w| w[0].quality >= w[1].quality));
    assert!(got.planning_time.as_secs_f64() > 0.0);

    // Bad frames: sizes that differ, depth all missing. Each refused, counted, and the next
    // good frame is still processed.
    let bad_stamp = Time { sec: 43, nanosec: 0 };
    let small_depth = Image::from_depth_m(Header::new(bad_stamp, "cam"), 80, 60, &vec![0.5; 80 * 60]);
    let mut color = frame.color.clone();
    color.header.stamp = bad_stamp;
    let s = cam.until_refused(&bus, &color, &small_depth, 0, "color is 160×120 but depth is 80×60").await;
    assert!(s.last_error.contains("43.000"), "the refusal names the frame: {}", s.last_error);
    let empty_stamp = Time { sec: 44, nanosec: 0 };
    color.header.stamp = empty_stamp;
    let empty = Image::from_depth_m(Header::new(empty_stamp, "cam"), 160, 120, &vec![f32::NAN; 160 * 120]);
    let s = cam.until_refused(&bus, &color, &empty, s.rejected, "every depth pixel is missing").await;
    assert!(s.last_error.contains("44.000"), "the refusal names the frame: {}", s.last_error);

    cam.until_candidates(&out, &table_frame(Time { sec: 45, nanosec: 0 })).await;
    bus.session().close().await.unwrap();
}

#[test]
fn the_perception_benchmark_reports_json() {
    let out = ugrasp()
        .args([
            "bench",
            "perception",
            "--variant",
            "depth-only",
            "--size",
            "64",
            "--n",
            "2",
            "--warmup",
            "0",
            "--device",
            "cpu",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = &report["variants"][0];
    assert_eq!(row["variant"], "depth-only");
    assert_eq!(report["device"], "cpu");
    assert!(
        row["network_ms"][0].as_f64().unwrap() > 0.0 && report["sgemm_peak_gflops"].as_f64().unwrap() > 0.0,
        "{report}"
    );
}
