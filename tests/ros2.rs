//! The graph in ROS 2's key layout, seen and driven by a client that speaks rmw_zenoh's wire
//! format itself: its own key strings, the published type hash of `sensor_msgs/msg/Image`, its
//! own reading of attachments and liveliness tokens, plain Zenoh calls. It shares no key code
//! with the bus, so a drift from rmw_zenoh's format in either shows here.

mod common;

use std::time::{Duration, Instant};

use common::*;
use ugrasp_bus::{KeyLayout, Namespace};
use ugrasp_msgs::{decode, encode, GraspCandidates, Image, Message, SceneDescription, Time};
use zenoh::query::{ConsolidationMode, QueryTarget};

const T: Duration = Duration::from_secs(60);
const DOMAIN: u32 = 7;
/// `sensor_msgs/msg/Image`'s type hash as ROS 2 Jazzy publishes it.
const IMAGE_HASH: &str = "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";

fn ros2_namespace(test: &str) -> Namespace {
    unique_namespace(test).with_layout(KeyLayout::Ros2 { domain_id: DOMAIN })
}

/// rmw_zenoh's attachment, read by hand: sequence number, source time, GID.
fn read_attachment(bytes: &[u8]) -> (i64, i64, Vec<u8>) {
    assert_eq!(bytes.len(), 33, "an rmw_zenoh attachment is 33 bytes: {bytes:?}");
    assert_eq!(bytes[16], 16, "the GID's length");
    let seq = i64::from_le_bytes(bytes[0..8].try_into().unwrap());
    let time = i64::from_le_bytes(bytes[8..16].try_into().unwrap());
    (seq, time, bytes[17..].to_vec())
}

fn write_attachment(seq: i64, gid: [u8; 16]) -> Vec<u8> {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as i64;
    let mut out = seq.to_le_bytes().to_vec();
    out.extend(now.to_le_bytes());
    out.push(16);
    out.extend(gid);
    out
}

/// Every liveliness token of the domain, split into its chunks.
async fn tokens(session: &zenoh::Session) -> Vec<Vec<String>> {
    let replies =
        session.liveliness().get(format!("@ros2_lv/{DOMAIN}/**")).timeout(Duration::from_secs(2)).await.unwrap();
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push(sample.key_expr().as_str().split('/').map(str::to_owned).collect());
        }
    }
    out
}

/// Waits until a token with these chunks at these positions is up; returns it.
async fn wait_token(session: &zenoh::Session, want: &[(usize, &str)]) -> Vec<String> {
    let deadline = Instant::now() + T;
    loop {
        let all = tokens(session).await;
        if let Some(t) = all.iter().find(|t| want.iter().all(|(i, v)| t.get(*i).is_some_and(|c| c == v))) {
            return t.clone();
        }
        assert!(Instant::now() < deadline, "no token with {want:?}; tokens: {all:#?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn an_rmw_zenoh_client_sees_the_graph_reads_its_samples_and_calls_its_service() {
    let (port, ns) = (free_port(), ros2_namespace("ros2_graph"));
    let _router = spawn_router(port, &ns);
    let _world = spawn_node("sim-world", "world", port, &ns, &["rate_hz=5.0", "seed=3"]);
    let session = test_bus(port, &ns).await.session().clone();
    // `/test/ros2_graph/<pid>`, mangled as rmw_zenoh mangles names in tokens.
    let mangled_ns = format!("%{}", ns.as_str().replace('/', "%"));

    // The node, as `ros2 node list` finds it: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<name>`.
    let node = wait_token(&session, &[(5, "NN"), (7, &mangled_ns), (8, "world")]).await;
    assert_eq!(node.len(), 9, "{node:?}");
    assert_eq!(node[3], node[4], "a node token repeats its id");
    assert_eq!(node[6], "%", "the default enclave");

    // Its image publisher, with the type and the hash ROS 2 gives sensor_msgs/msg/Image.
    let topic = format!("{mangled_ns}%camera%color%image_raw");
    let publisher = wait_token(&session, &[(5, "MP"), (9, &topic)]).await;
    assert_eq!(publisher[2], node[2], "the publisher lives in the node's session");
    assert_eq!(publisher[8], "world");
    assert_eq!(publisher[10], "sensor_msgs::msg::dds_::Image_");
    assert_eq!(publisher[11], IMAGE_HASH);
    assert!(publisher[12].contains(":,"), "a QoS field: {}", publisher[12]);

    // Its samples, on the key rmw_zenoh would subscribe to, with the attachment it requires.
    let key = format!("{DOMAIN}/{}/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/{IMAGE_HASH}", ns.as_str());
    let images = session.declare_subscriber(&key).await.unwrap();
    let mut last_seq = 0;
    for _ in 0..3 {
        let sample = tokio::time::timeout(T, images.recv_async()).await.expect("no image").unwrap();
        let (seq, time, gid) = read_attachment(&sample.attachment().expect("rmw_zenoh's attachment").to_bytes());
        assert!(seq > last_seq, "sequence numbers rise: {seq} after {last_seq}");
        last_seq = seq;
        assert!(time > 1_600_000_000_000_000_000, "a source time in ns since the epoch: {time}");
        assert_eq!(gid.len(), 16);
        let image: Image = decode(&sample.payload().to_bytes()).unwrap();
        assert_eq!(image.encoding, "rgb8");
    }

    // Its reset service, called as an rmw_zenoh client calls: the key and hash of the server's
    // token, complete servers only, no consolidation, the client's attachment echoed back.
    let service = format!("{mangled_ns}%world%reset");
    let server = wait_token(&session, &[(5, "SS"), (9, &service)]).await;
    assert_eq!(server[10], "ugrasp_msgs::srv::dds_::ResetWorld_");
    let service_key = format!("{DOMAIN}/{}/world/reset/{}/{}", ns.as_str(), server[10], server[11]);
    let gid = [9u8; 16];
    let request = ugrasp_msgs::ResetWorld { use_seed: true, seed: 11 };
    let replies = session
        .get(&service_key)
        .payload(encode(&request).unwrap())
        .attachment(write_attachment(1, gid))
        .target(QueryTarget::AllComplete)
        .consolidation(ConsolidationMode::None)
        .timeout(T)
        .await
        .unwrap();
    let reply = replies.recv_async().await.expect("the server answers");
    let sample = reply.result().expect("a reply, not an error");
    let (seq, _, echoed) = read_attachment(&sample.attachment().expect("the reply's attachment").to_bytes());
    assert_eq!((seq, echoed.as_slice()), (1, gid.as_slice()), "the reply names the request it answers");
    let scene: SceneDescription = decode(&sample.payload().to_bytes()).unwrap();
    assert_eq!(scene.seed, 11);

    // ugrasp's own tools, in the same layout.
    let tool = |args: &[&str]| {
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let out = ugrasp()
            .args(args)
            .args(["--namespace", ns.as_str(), "--connect", &endpoint])
            .args(layout_args(&ns))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success(), "{args:?}: {text}\n{}", String::from_utf8_lossy(&out.stderr));
        text
    };
    let nodes = tool(&["nodes", "--json"]);
    assert!(nodes.contains("\"node\":\"world\"") && nodes.contains("\"kind\":\"sim-world\""), "{nodes}");
    let echoed = tool(&["echo", "camera/color/image_raw", "-n", "1", "--json"]);
    assert!(echoed.contains("\"encoding\":\"rgb8\""), "{echoed}");
    let topics = tool(&["topics", "--duration-s", "1.5"]);
    let row = format!("/{}/camera/color/image_raw", ns.as_str());
    assert!(topics.lines().any(|l| l.starts_with(&row) && l.contains("sensor_msgs/msg/Image")), "{topics}");
    let called = tool(&["call", "world/reset", "{\"use_seed\": true, \"seed\": 12}", "--json"]);
    assert!(called.contains("\"seed\":12"), "{called}");
    session.close().await.unwrap();
}

/// A ROS 2 camera driver as rmw_zenoh would publish it: its own keys, token and attachments.
struct RosCamera {
    session: zenoh::Session,
    ns: String,
    seq: i64,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl RosCamera {
    fn key<M: Message>(&self, topic: &str, hash: &str) -> String {
        let dds = M::DEFINITION.name.replace("/msg/", "::msg::dds_::") + "_";
        format!("{DOMAIN}/{}/{topic}/{dds}/{hash}", self.ns)
    }

    async fn put<M: Message>(&mut self, topic: &str, hash: &str, msg: &M, attach: bool) {
        self.seq += 1;
        let put = self.session.put(self.key::<M>(topic, hash), encode(msg).unwrap());
        let put = if attach { put.attachment(write_attachment(self.seq, [5; 16])) } else { put };
        put.await.unwrap();
    }

    /// One frame: its camera info, colour and depth images.
    async fn send(&mut self, frame: &ugrasp_sim::Frame, info_hash: &str, attach: bool) {
        self.put("camera/color/camera_info", info_hash, &frame.info, attach).await;
        self.put("camera/color/image_raw", IMAGE_HASH, &frame.color, attach).await;
        self.put("camera/depth/image_raw", IMAGE_HASH, &frame.depth, attach).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_ros_2_camera_feeds_perception_and_samples_without_attachment_are_refused() {
    let (port, ns) = (free_port(), ros2_namespace("ros2_camera"));
    let _router = spawn_router(port, &ns);
    let _perception = spawn_random_perception(port, &ns);
    let bus = test_bus(port, &ns).await;
    wait_for_nodes(&bus, &["perception"], T).await;
    let session = bus.session().clone();
    let info_hash = ugrasp_msgs::CAMERA_INFO.type_hash().unwrap();
    let mut camera = RosCamera { session: session.clone(), ns: ns.as_str().to_owned(), seq: 0, _tokens: Vec::new() };
    for (topic, dds, hash) in [
        ("camera%color%image_raw", "sensor_msgs::msg::dds_::Image_", IMAGE_HASH),
        ("camera%depth%image_raw", "sensor_msgs::msg::dds_::Image_", IMAGE_HASH),
        ("camera%color%camera_info", "sensor_msgs::msg::dds_::CameraInfo_", info_hash.as_str()),
    ] {
        let token = format!(
            "@ros2_lv/{DOMAIN}/{}/0/{}/MP/%/%{}/camera_driver/%{}%{topic}/{dds}/{hash}/::,10:,:,:,,",
            session.zid(),
            camera._tokens.len() + 1,
            ns.as_str().replace('/', "%"),
            ns.as_str().replace('/', "%"),
        );
        camera._tokens.push(session.liveliness().declare_token(token).await.unwrap());
    }
    let candidates_key = format!("{DOMAIN}/{}/perception/grasp_candidates/*/*", ns.as_str());
    let out = session.declare_subscriber(&candidates_key).await.unwrap();

    let stamp = Time { sec: 42, nanosec: 7 };
    let frame = table_frame(stamp);

    // Without rmw_zenoh's attachment the samples are refused, counted, and named (sent until
    // they are: perception's subscribers come up after its token).
    let deadline = Instant::now() + T;
    let s = loop {
        camera.send(&frame, &info_hash, false).await;
        let s = status(&bus, "perception").await;
        if s.decode_errors >= 1 {
            break s;
        }
        assert!(Instant::now() < deadline, "samples without attachment were never refused: {s:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(s.last_error.contains("attachment"), "{}", s.last_error);
    assert!(out.try_recv().unwrap().is_none(), "frames without attachment became candidates");

    // With it, the frame becomes candidates, published with an attachment of their own.
    let deadline = Instant::now() + T;
    let got = loop {
        camera.send(&frame, &info_hash, true).await;
        if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(500), out.recv_async()).await {
            let key = sample.key_expr().as_str().to_owned();
            assert!(key.ends_with(&format!(
                "/ugrasp_msgs::msg::dds_::GraspCandidates_/{}",
                GraspCandidates::DEFINITION.type_hash().unwrap()
            )));
            read_attachment(&sample.attachment().expect("an attachment").to_bytes());
            let c: GraspCandidates = decode(&sample.payload().to_bytes()).unwrap();
            if c.header.stamp == stamp {
                break c;
            }
        }
        assert!(Instant::now() < deadline, "no candidates for the ROS 2 camera's frame");
    };
    assert_eq!(got.candidates.len(), 3);
    session.close().await.unwrap();
}
