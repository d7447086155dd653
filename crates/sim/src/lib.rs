//! The simulated world as a library: scenes of objects on a table (primitives, procedural
//! families, meshes from files), their geometry and ray casting, the camera's renderer and depth sensor models, the randomized world's ranges, the geometric grasp judge, attempt
//! tracking, the physics that decides whether a grasp holds (rapier3d), and the synthetic
//! dataset generator.
//!
//! Nothing here touches the bus or a clock: `ugrasp-sim-world` (the node) steps it in lockstep
//! with the arm and publishes its frames; `ugrasp synth` and the evaluation call it directly.
//!
//! ```no_run
//! use ugrasp_sim::{camera_frame, observation_camera_pose, Look, Scene, SceneConfig};
//! # fn main() -> anyhow::Result<()> {
//! let scene = Scene::random(&SceneConfig::default(), 7);
//! let camera = ugrasp_robot::Camera::shipped()?;
//! let header = ugrasp_msgs::Header::new(ugrasp_msgs::Time::default(), "camera");
//! let look = Look::fixed("sr300").map_err(anyhow::Error::msg)?;
//! let frame = camera_frame(&scene, &camera, &observation_camera_pose()?, &look, 7, header, 2);
//! assert_eq!(frame.color.width, camera.width);
//! # Ok(())
//! # }
//! ```

pub mod attempt;
mod frame;
pub mod judge;
pub mod mesh;
pub mod physics;
pub mod polytope;
pub mod randomize;
pub mod raycast;
pub mod render;
pub mod scene;
pub mod sensor;
pub mod shapes;
pub mod synth;

pub use attempt::{try_grasp, AttemptTracker, FingerCommand, JudgedBy, Outcome, TrialMotion};
#[cfg(feature = "fixtures")]
pub use frame::observation_frame;
pub use frame::{camera_frame, describe, observation_camera_pose, Frame};
pub use judge::{image_grasp_pose, judge, judge_image_grasp, Failure, Gripper, Judgement};
pub use mesh::{MeshModel, MeshSpec, Surface};
pub use physics::{Physics, PhysicsConfig};
pub use polytope::Polytope;
pub use randomize::{ImageEffects, Look, WorldRanges};
pub use render::{look_at, looking_down, render, render_lit, Light, Lighting, View};
pub use scene::{Material, Object, ObjectKind, Part, Scene, SceneConfig, Shape, Texture};
pub use sensor::DepthSensor;
