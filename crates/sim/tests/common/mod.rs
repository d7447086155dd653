//! Hand-made scenes for the world's tests.

// Each test file uses a part of these.
#![allow(dead_code)]

use std::f64::consts::PI;

use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion};
use ugrasp_robot::Camera;
use ugrasp_sim::{Material, Object, ObjectKind, Part, Scene, Shape, Texture};

/// A small camera, quick to render.
pub fn camera() -> Camera {
    Camera { width: 160, height: 120, fx: 120.0, fy: 120.0, cx: 79.5, cy: 59.5, min_depth_m: 0.2, max_depth_m: 1.5 }
}

/// One plain red primitive standing on the table at (x, y).
pub fn object(name: &str, shape: Shape, x: f64, y: f64) -> Object {
    let material = Material { color: [0.8, 0.2, 0.1], texture: Texture::Plain, shiny: false };
    let mut o = Object {
        name: name.into(),
        kind: ObjectKind::Box,
        parts: vec![Part::at(shape, [0.0; 3])],
        material,
        pose: Isometry3::translation(x, y, 0.0),
    };
    o.rest_on(0.0);
    o
}

/// These objects on a table at height 0.
pub fn scene_of(objects: Vec<Object>) -> Scene {
    Scene { objects, ..Scene::empty(0.0, 0) }
}

/// The gripper straight down over (x, y) with its tips at height z, closing along base x.
pub fn grasp_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(PI, 0.0, 0.0))
}
