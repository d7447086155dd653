//! `ugrasp view`: the running graph live in Foxglove (or Lichtblick) over the Foxglove
//! WebSocket protocol. Every topic of the graph becomes a channel named by its ROS name, its
//! CDR bytes passed through unchanged with the type's `ros2msg` schema, so images, joint states,
//! transforms and every ugrasp message show as they are. Two channels are the viewer's own:
//! each frame's grasp candidates drawn as rectangles over the camera image
//! (`foxglove.ImageAnnotations`) and as parallel-jaw grasps in 3D in the camera's optical frame,
//! and the scene's objects as boxes in 3D (`foxglove.SceneUpdate`); the arm's URDF is offered as
//! `robot_description`.
//!
//! The graph never waits for a viewer: samples reach the server through a bounded queue that
//! drops (and counts) what a slow viewer cannot take, and the server keeps a bounded backlog per
//! client.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use foxglove::messages::{
    points_annotation, Color, CubePrimitive, ImageAnnotations, Point2, PointsAnnotation, Pose, Quaternion, SceneEntity,
    SceneUpdate, TextAnnotation, Timestamp, Vector3,
};
use foxglove::{Channel, ChannelBuilder, Context, Encode, RawChannel, Schema, WebSocketServer};
use tracing::{info, warn};
use ugrasp_bus::{type_of_sample, Namespace, NodeContext, NodeParams, NodeStats, Shutdown};
use ugrasp_data::GraspRect;
use ugrasp_msgs::{decode, CameraInfo, GraspCandidates, Message, SceneDescription, Time};

/// Where the viewer's server listens and how much it queues; also the `view` node's parameters
/// in a launch file (`kind = "view"`, `params = { port = 8765 }`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewOptions {
    /// Host to listen on (`127.0.0.1`: this machine only; `0.0.0.0` for the lab's network).
    pub host: String,
    /// Port (Foxglove's default 8765; 0 picks a free one).
    pub port: u16,
    /// Samples held between the graph and the server; beyond it they are dropped and counted.
    pub queue: usize,
}

impl Default for ViewOptions {
    fn default() -> Self {
        Self { host: "127.0.0.1".into(), port: 8765, queue: 256 }
    }
}

impl NodeParams for ViewOptions {
    fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.queue > 0, "queue must hold at least one sample");
        Ok(())
    }
}

/// The `view` node of a launch file: serves the graph until the node stops, and counts what
/// it passed on and dropped in its status.
pub async fn run(ctx: NodeContext, options: ViewOptions) -> anyhow::Result<NodeContext> {
    serve(ctx.bus.session(), ctx.bus.namespace(), &options, &ctx.shutdown, ctx.bus.stats(), &mut |_| {}).await?;
    Ok(ctx)
}

/// What a viewing session did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ViewReport {
    /// Samples passed to the server.
    pub forwarded: u64,
    /// Samples dropped because the queue was full.
    pub dropped: u64,
    /// Channels the server offered.
    pub channels: usize,
}

/// The suffix of the annotations channel beside a candidates topic.
pub const ANNOTATIONS: &str = "annotations";
/// The suffix of the 3D channel beside a scene topic.
pub const ENTITIES: &str = "entities";
/// The channel of the arm's URDF, under the namespace.
pub const ROBOT_DESCRIPTION: &str = "robot_description";

/// Colour of the best candidate's rectangle, and of the others.
const BEST: Color = Color { r: 0.1, g: 0.9, b: 0.2, a: 1.0 };
const OTHERS: Color = Color { r: 1.0, g: 0.75, b: 0.0, a: 0.8 };

fn timestamp(t: Time) -> Timestamp {
    Timestamp::new(u32::try_from(t.sec).unwrap_or(0), t.nanosec)
}

/// Grasp candidates as rectangles over the image they were found in (the frame's stamp, so the
/// Image panel pairs them with that frame), the best green, each labelled with its rank and
/// quality. Candidates with a coordinate that is not finite are left out.
pub fn candidate_annotations(candidates: &GraspCandidates) -> ImageAnnotations {
    let stamp = timestamp(candidates.header.stamp);
    let mut annotations = ImageAnnotations { timestamp: Some(stamp), ..Default::default() };
    for (rank, c) in candidates.candidates.iter().enumerate() {
        let rect = GraspRect::from_grasp(f64::from(c.u), f64::from(c.v), f64::from(c.angle), f64::from(c.width_px));
        let corners = rect.corners();
        if corners.iter().flatten().any(|v| !v.is_finite()) {
            continue;
        }
        let color = if rank == 0 { BEST } else { OTHERS };
        annotations.points.push(PointsAnnotation {
            timestamp: Some(stamp),
            r#type: points_annotation::Type::LineLoop as i32,
            points: corners.iter().map(|[x, y]| Point2 { x: *x, y: *y }).collect(),
            outline_color: Some(color),
            thickness: if rank == 0 { 3.0 } else { 1.5 },
            ..Default::default()
        });
        annotations.texts.push(TextAnnotation {
            timestamp: Some(stamp),
            position: Some(Point2 { x: corners[0][0], y: corners[0][1] - 4.0 }),
            text: format!("#{} q={:.2}", rank + 1, c.quality),
            font_size: 12.0,
            text_color: Some(color),
            background_color: Some(Color { r: 0.0, g: 0.0, b: 0.0, a: 0.5 }),
            ..Default::default()
        });
    }
    annotations
}

/// Grasp candidates as parallel-jaw grasps in 3D, in the camera's optical frame (so the 3D panel
/// places them in the base frame through tf): each centre back-projected through the camera's
/// intrinsics `k` (`CameraInfo.k`, row-major) at its depth, two finger blocks `width_m` apart
/// along its closing line in the image plane and a bar between them, the best green; replacing
/// the last frame's. Candidates without a finite position or a positive depth are left out.
pub fn candidate_entities(candidates: &GraspCandidates, k: &[f64; 9]) -> SceneUpdate {
    let stamp = timestamp(candidates.header.stamp);
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let mut entities = Vec::new();
    for (rank, c) in candidates.candidates.iter().enumerate() {
        let (u, v, z, a, w) =
            (f64::from(c.u), f64::from(c.v), f64::from(c.depth_m), f64::from(c.angle), f64::from(c.width_m));
        let centre = [(u - cx) / fx * z, (v - cy) / fy * z, z];
        if !(z > 0.0 && w.is_finite() && a.is_finite() && centre.iter().all(|x| x.is_finite())) {
            continue;
        }
        // The image's closing line (x right, y down) turned about the optical axis.
        let (dx, dy) = (a.cos(), -a.sin());
        let yaw = dy.atan2(dx);
        let orientation = Quaternion { x: 0.0, y: 0.0, z: (yaw / 2.0).sin(), w: (yaw / 2.0).cos() };
        let color = if rank == 0 { BEST } else { Color { a: 0.5, ..OTHERS } };
        // A block `along` the closing line from the centre and `back` towards the camera.
        let block = |along: f64, back: f64, size: [f64; 3]| CubePrimitive {
            pose: Some(Pose {
                position: Some(Vector3 { x: centre[0] + dx * along, y: centre[1] + dy * along, z: centre[2] - back }),
                orientation: Some(orientation),
            }),
            size: Some(Vector3 { x: size[0], y: size[1], z: size[2] }),
            color: Some(color),
        };
        // Fingers 1 cm thick and 2 cm wide reaching 3 cm back from the grasp's depth; the bar
        // joins them at the palm's end.
        let (finger, reach) = (0.01, 0.03);
        entities.push(SceneEntity {
            timestamp: Some(stamp),
            frame_id: candidates.header.frame_id.clone(),
            id: format!("grasp_{}", rank + 1),
            cubes: vec![
                block(-(w + finger) / 2.0, reach / 2.0, [finger, 0.02, reach]),
                block((w + finger) / 2.0, reach / 2.0, [finger, 0.02, reach]),
                block(0.0, reach, [w + 2.0 * finger, 0.02, finger]),
            ],
            ..Default::default()
        });
    }
    SceneUpdate { deletions: vec![delete_all(stamp)], entities }
}

/// A deletion of every entity of the channel: the new frame or scene may hold fewer.
fn delete_all(stamp: Timestamp) -> foxglove::messages::SceneEntityDeletion {
    foxglove::messages::SceneEntityDeletion {
        timestamp: Some(stamp),
        r#type: foxglove::messages::scene_entity_deletion::Type::All as i32,
        id: String::new(),
    }
}

/// The scene's objects as boxes (their axis-aligned extent around their position, in the frame
/// the scene names), replacing the last scene's.
pub fn scene_entities(scene: &SceneDescription) -> SceneUpdate {
    let stamp = timestamp(scene.header.stamp);
    let entities = scene
        .objects
        .iter()
        .map(|o| SceneEntity {
            timestamp: Some(stamp),
            frame_id: scene.header.frame_id.clone(),
            id: o.name.clone(),
            cubes: vec![CubePrimitive {
                pose: Some(Pose {
                    position: Some(Vector3 { x: o.pose.position.x, y: o.pose.position.y, z: o.pose.position.z }),
                    orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
                }),
                size: Some(Vector3 { x: o.size.x, y: o.size.y, z: o.size.z }),
                color: Some(Color { r: 0.3, g: 0.5, b: 0.9, a: 0.6 }),
            }],
            ..Default::default()
        })
        .collect();
    SceneUpdate { deletions: vec![delete_all(stamp)], entities }
}

/// A `std_msgs/msg/String` in CDR (little-endian, with its encapsulation header).
fn cdr_string(text: &str) -> Vec<u8> {
    let mut out = ugrasp_msgs::CDR_LE_HEADER.to_vec();
    out.extend(u32::try_from(text.len() + 1).unwrap_or(u32::MAX).to_le_bytes());
    out.extend(text.as_bytes());
    out.push(0);
    out
}

/// One sample on its way to the server.
struct Forward {
    name: String,
    type_name: Option<String>,
    bytes: Vec<u8>,
}

/// The channel `<name>/<suffix>` of what the viewer derives from topic `name`, made on first use.
fn derived<'a, T: Encode>(
    channels: &'a mut HashMap<String, Channel<T>>,
    ctx: &Arc<Context>,
    name: &str,
    suffix: &str,
) -> &'a Channel<T> {
    let topic = format!("{name}/{suffix}");
    channels.entry(topic.clone()).or_insert_with(|| ChannelBuilder::new(topic).context(ctx).build::<T>())
}

/// The channels of the server, made as topics first appear.
struct Channels {
    ctx: Arc<Context>,
    raw: HashMap<String, Option<Arc<RawChannel>>>,
    annotations: HashMap<String, Channel<ImageAnnotations>>,
    scene: HashMap<String, Channel<SceneUpdate>>,
    /// The latest intrinsics of each optical frame (`CameraInfo.k`), for the candidates in 3D.
    intrinsics: HashMap<String, [f64; 9]>,
}

impl Channels {
    /// The raw channel of a topic; `None` (said once) when its type has no schema here.
    fn raw(&mut self, name: &str, type_name: Option<&str>) -> Option<&Arc<RawChannel>> {
        let ctx = &self.ctx;
        self.raw
            .entry(name.to_owned())
            .or_insert_with(|| {
                let Some(registered) = type_name.and_then(ugrasp_msgs::lookup) else {
                    warn!("view: '{name}' carries {} with no known schema; not shown", type_name.unwrap_or("no type"));
                    return None;
                };
                let schema = Schema::new(
                    registered.definition.name,
                    "ros2msg",
                    registered.definition.schema_text().into_bytes(),
                );
                match ChannelBuilder::new(name).message_encoding("cdr").schema(schema).context(ctx).build_raw() {
                    Ok(channel) => Some(channel),
                    Err(e) => {
                        warn!("view: channel '{name}': {e}");
                        None
                    }
                }
            })
            .as_ref()
    }

    /// Passes a sample on, and what the viewer derives from it.
    fn forward(&mut self, f: &Forward) {
        let type_name = f.type_name.as_deref();
        if let Some(channel) = self.raw(&f.name, type_name) {
            channel.log(&f.bytes);
        }
        if type_name == Some(GraspCandidates::DEFINITION.name) {
            if let Ok(candidates) = decode::<GraspCandidates>(&f.bytes) {
                derived(&mut self.annotations, &self.ctx, &f.name, ANNOTATIONS)
                    .log(&candidate_annotations(&candidates));
                // In 3D once the camera's intrinsics are known.
                if let Some(k) = self.intrinsics.get(&candidates.header.frame_id) {
                    derived(&mut self.scene, &self.ctx, &f.name, ENTITIES).log(&candidate_entities(&candidates, k));
                }
            }
        } else if type_name == Some(CameraInfo::DEFINITION.name) {
            if let Ok(info) = decode::<CameraInfo>(&f.bytes) {
                if info.k.iter().all(|v| v.is_finite()) && info.k[0] > 0.0 && info.k[4] > 0.0 {
                    self.intrinsics.insert(info.header.frame_id, info.k);
                }
            }
        } else if type_name == Some(SceneDescription::DEFINITION.name) {
            if let Ok(scene) = decode::<SceneDescription>(&f.bytes) {
                derived(&mut self.scene, &self.ctx, &f.name, ENTITIES).log(&scene_entities(&scene));
            }
        }
    }

    fn count(&self) -> usize {
        self.raw.values().flatten().count() + self.annotations.len() + self.scene.len() + 1
    }
}

/// Serves the graph of `ns` on `session` to Foxglove until `shutdown`, counting in `stats`
/// (`forwarded`, `dropped`) as it goes; `on_ready` hears the port the server listens on (the
/// one asked for, or the free one picked for 0).
pub async fn serve(
    session: &zenoh::Session,
    ns: &Namespace,
    options: &ViewOptions,
    shutdown: &Shutdown,
    stats: &NodeStats,
    on_ready: &mut dyn FnMut(u16),
) -> anyhow::Result<ViewReport> {
    let ctx = Context::new();
    let server = WebSocketServer::new()
        .name("ugrasp")
        .bind(options.host.clone(), options.port)
        .context(&ctx)
        .start()
        .await
        .map_err(|e| anyhow::anyhow!("the Foxglove server on {}:{}: {e}", options.host, options.port))?;
    let port = server.port();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Forward>(options.queue.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    let mut subscribers = Vec::new();
    for key in ns.all() {
        let (tx, dropped, names) = (tx.clone(), dropped.clone(), ns.clone());
        let subscriber = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let forward = Forward {
                    // A key outside the domain's layout (none is subscribed to) keeps its text.
                    name: names.name_of_key(key).unwrap_or_else(|| format!("/{key}")),
                    type_name: type_of_sample(&names, &sample),
                    bytes: sample.payload().to_bytes().into_owned(),
                };
                // Never wait on the viewer: Zenoh's callbacks hold up the session.
                if tx.try_send(forward).is_err() {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to '{key}': {e}"))?;
        subscribers.push(subscriber);
    }
    drop(tx);
    let mut channels = Channels {
        ctx: ctx.clone(),
        raw: HashMap::new(),
        annotations: HashMap::new(),
        scene: HashMap::new(),
        intrinsics: HashMap::new(),
    };
    // The arm's URDF, offered again every few seconds for viewers that join later.
    let description_schema = Schema::new("std_msgs/msg/String", "ros2msg", b"string data\n".to_vec());
    let description = ChannelBuilder::new(format!("{}/{ROBOT_DESCRIPTION}", ns.ros_namespace()))
        .message_encoding("cdr")
        .schema(description_schema)
        .context(&ctx)
        .build_raw()
        .map_err(|e| anyhow::anyhow!("the robot_description channel: {e}"))?;
    let urdf = cdr_string(ugrasp_robot::JACO_URDF);
    let mut every = tokio::time::interval(Duration::from_secs(2));
    info!("Foxglove: open ws://{}:{port} (namespace {ns})", options.host);
    on_ready(port);
    let (mut forwarded, mut dropped_counted) = (0u64, 0u64);
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            _ = every.tick() => {
                description.log(&urdf);
                let now = dropped.load(Ordering::Relaxed);
                stats.add("dropped", now - dropped_counted);
                dropped_counted = now;
            }
            f = rx.recv() => match f {
                Some(f) => {
                    channels.forward(&f);
                    forwarded += 1;
                    stats.add("forwarded", 1);
                }
                None => break,
            },
        }
    }
    for subscriber in subscribers {
        let _ = subscriber.undeclare().await;
    }
    let report = ViewReport { forwarded, dropped: dropped.load(Ordering::Relaxed), channels: channels.count() };
    server.stop().wait().await;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugrasp_msgs::{GraspCandidate, Header, SceneObject};

    #[test]
    fn candidates_become_3d_grasps_back_projected_through_the_intrinsics() {
        // fx 500, fy 400, principal point (320, 240).
        let k = [500.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0];
        let c = |u: f32, v: f32, angle: f32, depth_m: f32| GraspCandidate {
            u,
            v,
            angle,
            width_m: 0.04,
            depth_m,
            quality: 0.8,
            ..Default::default()
        };
        let msg = GraspCandidates {
            header: Header::new(Time { sec: 3, nanosec: 0 }, "camera_color_optical_frame"),
            candidates: vec![
                c(420.0, 280.0, std::f32::consts::FRAC_PI_2, 0.5),
                c(320.0, 240.0, 0.0, 0.0),
                c(f32::NAN, 240.0, 0.0, 0.5),
                c(320.0, 240.0, 0.0, 0.4),
            ],
            ..Default::default()
        };
        let update = candidate_entities(&msg, &k);
        assert_eq!(update.deletions.len(), 1, "the last frame's grasps go");
        let ids: Vec<&str> = update.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, ["grasp_1", "grasp_4"], "no depth and NaN are left out; ranks kept");
        let best = &update.entities[0];
        assert_eq!(best.frame_id, "camera_color_optical_frame");
        let at = |cube: &CubePrimitive| {
            let p = cube.pose.as_ref().unwrap().position.as_ref().unwrap();
            [p.x, p.y, p.z]
        };
        // The centre: ((420 − 320) / 500 · 0.5, (280 − 240) / 400 · 0.5, 0.5) = (0.1, 0.05, 0.5);
        // at angle π/2 the closing line runs up the image (−y), so the fingers sit 2.5 cm above
        // and below it, their centres 1.5 cm back towards the camera.
        let [a, b, bar] = [at(&best.cubes[0]), at(&best.cubes[1]), at(&best.cubes[2])];
        for (p, want) in [(a, [0.1, 0.075, 0.485]), (b, [0.1, 0.025, 0.485]), (bar, [0.1, 0.05, 0.47])] {
            for (x, w) in p.iter().zip(want) {
                assert!((x - w).abs() < 1e-6, "{p:?} against {want:?}");
            }
        }
        assert_eq!(best.cubes[0].color, Some(BEST));
        assert!(update.entities[1].cubes[0].color != Some(BEST));
    }

    #[test]
    fn candidates_become_rectangles_at_their_frame_and_bad_ones_are_left_out() {
        let good = GraspCandidate { u: 80.0, v: 60.0, angle: 0.0, width_px: 20.0, quality: 0.9, ..Default::default() };
        let second =
            GraspCandidate { u: 40.0, v: 30.0, angle: 0.5, width_px: 10.0, quality: 0.5, ..Default::default() };
        let bad = GraspCandidate { u: f32::NAN, ..good };
        let stamp = Time { sec: 12, nanosec: 34 };
        let msg = GraspCandidates {
            header: Header::new(stamp, "cam"),
            candidates: vec![good, bad, second],
            ..Default::default()
        };
        let a = candidate_annotations(&msg);
        assert_eq!(a.timestamp, Some(Timestamp::new(12, 34)));
        assert_eq!(a.points.len(), 2, "the NaN candidate is left out");
        assert_eq!(a.points[0].outline_color, Some(BEST));
        assert_eq!(a.points[1].outline_color, Some(OTHERS));
        // The best one, at angle 0: its opening runs along x, 20 px wide, jaw 10 px.
        let xs: Vec<f64> = a.points[0].points.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = a.points[0].points.iter().map(|p| p.y).collect();
        assert_eq!(xs, [70.0, 90.0, 90.0, 70.0]);
        assert_eq!(ys, [55.0, 55.0, 65.0, 65.0]);
        assert_eq!(a.texts[0].text, "#1 q=0.90");
    }

    #[test]
    fn a_scene_replaces_the_last_ones_boxes() {
        let mut object = SceneObject { name: "cup".into(), kind: "cylinder".into(), ..Default::default() };
        object.pose.position.x = 0.4;
        object.size.z = 0.1;
        let scene = SceneDescription {
            header: Header::new(Time { sec: 1, nanosec: 0 }, "j2s7s300_link_base"),
            objects: vec![object],
            ..Default::default()
        };
        let update = scene_entities(&scene);
        assert_eq!(update.deletions.len(), 1);
        assert_eq!(update.entities.len(), 1);
        let e = &update.entities[0];
        assert_eq!((e.id.as_str(), e.frame_id.as_str()), ("cup", "j2s7s300_link_base"));
        assert_eq!(e.cubes[0].pose.unwrap().position.unwrap().x, 0.4);
        assert_eq!(e.cubes[0].size.unwrap().z, 0.1);
    }

    #[test]
    fn the_shipped_layout_names_only_channels_the_viewer_offers() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../../../config/foxglove/ugrasp.json")).expect("the layout is JSON");
        fn strings<'a>(v: &'a serde_json::Value, out: &mut Vec<&'a str>) {
            match v {
                serde_json::Value::String(s) => out.push(s),
                serde_json::Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
                serde_json::Value::Object(o) => o.iter().for_each(|(k, v)| {
                    out.push(k);
                    strings(v, out)
                }),
                _ => {}
            }
        }
        let mut all = Vec::new();
        strings(&layout, &mut all);
        let topics = ugrasp_interfaces::all_topics();
        let named: Vec<&str> = all.iter().filter_map(|s| s.strip_prefix("/ugrasp/jaco/")).collect();
        assert!(named.len() >= 8, "{named:?}");
        for path in named {
            // A message path (`joint_states.position[0]`) names its topic first.
            let path = path.split('.').next().unwrap();
            let derived = path == ROBOT_DESCRIPTION
                || path.strip_suffix(&format!("/{ANNOTATIONS}")) == Some(ugrasp_interfaces::GRASP_CANDIDATES.path)
                || [ugrasp_interfaces::SCENE.path, ugrasp_interfaces::GRASP_CANDIDATES.path]
                    .iter()
                    .any(|topic| path.strip_suffix(&format!("/{ENTITIES}")) == Some(*topic));
            assert!(
                derived || topics.iter().any(|t| t.path == path),
                "the layout names '{path}', which the graph does not publish"
            );
        }
    }

    #[test]
    fn a_string_in_cdr_has_its_header_length_and_terminator() {
        let bytes = cdr_string("ab");
        assert_eq!(bytes, [0, 1, 0, 0, 3, 0, 0, 0, b'a', b'b', 0]);
    }
}
