//! The world's physics (rapier3d) on hand-made scenes: resting poses, grasps that hold and
//! grasps that do not, pushes on the way down, objects flung away, refused settings, and
//! determinism.

mod common;

use std::f64::consts::PI;

use common::{camera, grasp_at, object, scene_of};
use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ugrasp_sim::{
    looking_down, render, try_grasp, Gripper, JudgedBy, Physics, PhysicsConfig, Scene, Shape, TrialMotion,
};

fn config() -> PhysicsConfig {
    PhysicsConfig::default()
}

#[test]
fn a_tilted_box_dropped_on_the_table_comes_to_rest_on_a_face() {
    let mut scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.03, 0.02, 0.04) }, 0.0, -0.5)]);
    // Tilted 35° about x and lifted 5 cm: it falls, topples and lies flat on one face.
    let o = &mut scene.objects[0];
    o.pose = Isometry3::from_parts(Translation3::new(0.0, -0.5, 0.0), UnitQuaternion::from_euler_angles(0.6, 0.0, 0.0));
    o.rest_on(0.05);
    Physics::new(&mut scene, &Gripper::default(), &PhysicsConfig { settle_s: 6.0, ..config() }).unwrap();
    let rest = scene.objects[0].pose;
    // One of the box's axes is vertical ...
    let up = [Vector3::x(), Vector3::y(), Vector3::z()].iter().map(|a| (rest.rotation * a).z.abs()).fold(0.0, f64::max);
    assert!(up > 0.999, "no face down: the most vertical axis is {:.1}° off", up.acos().to_degrees());
    // ... and it lies on the table (its lowest point within 1 mm of the top).
    let lowest = -scene.objects[0].support(&-Vector3::z());
    assert!(lowest.abs() < 1e-3, "lowest point at {lowest} m");
    // The camera's scene is the engine's: the pose moved from where it was drawn.
    assert!(rest.translation.vector.z < 0.05);
}

#[test]
fn a_cylinder_lying_on_its_side_rolls_and_stops() {
    let lying = UnitQuaternion::from_euler_angles(PI / 2.0, 0.0, 0.0);
    let mut o = object("cylinder_1", Shape::Cylinder { radius: 0.02, half_height: 0.05 }, 0.0, -0.5);
    o.pose = Isometry3::from_parts(Translation3::new(0.0, -0.5, 0.0), lying);
    o.rest_on(0.0);
    let mut scene = scene_of(vec![o]);
    let mut physics = Physics::new(&mut scene, &Gripper::default(), &config()).unwrap();
    let start = scene.objects[0].pose.translation.vector;
    // Its axis lies along y; a push along x, across it: it rolls, and rolling resistance (the
    // objects' angular damping) brings it to rest.
    assert!(physics.set_velocity("cylinder_1", &Vector3::new(0.15, 0.0, 0.0)));
    let took = physics.settle(8.0);
    physics.sync(&mut scene);
    let end = scene.objects[0].pose;
    assert!(took < 8.0, "still moving after {took} s");
    assert!((end.translation.vector - start).norm() > 0.02, "it did not roll: {:?}", end.translation.vector - start);
    // Still on its side, axis horizontal, its centre a radius above the table.
    assert!((end.rotation * Vector3::z()).z.abs() < 0.05);
    assert!((end.translation.vector.z - 0.02).abs() < 2e-3, "{}", end.translation.vector.z);
}

#[test]
fn a_box_grasped_across_its_faces_is_lifted() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.05) }, 0.0, -0.5)]);
    let (o, after) =
        try_grasp(&scene, &Gripper::default(), &config(), &grasp_at(0.0, -0.5, 0.07), 0.09, &TrialMotion::default())
            .unwrap();
    assert!(o.success, "{}", o.reason);
    assert_eq!((o.judged_by, o.object.as_str()), (JudgedBy::Physics, "box_1"));
    assert!(o.judge_success, "the judge disagrees: {}", o.judge_reason);
    // Lifted with the hand (10 cm, the shake ended where it began), little slip.
    assert!(o.lifted_m > 0.08, "lifted {} m", o.lifted_m);
    assert!(o.slip_m < 0.01, "slipped {} m", o.slip_m);
    assert!(o.contacts.iter().any(|c| c == "finger:box_1"), "{:?}", o.contacts);
    assert!(after.objects[0].pose.translation.vector.z > 0.13);
    // The camera sees the engine's scene: the box's top, 10 cm nearer than before the grasp.
    let camera = camera();
    let nearest = |s: &Scene| {
        let view = render(s, &camera, &looking_down(0.0, -0.5, 0.55), 1);
        (0..view.mask.len()).filter(|&i| view.mask[i] == 1).map(|i| view.depth[i]).fold(f32::INFINITY, f32::min)
    };
    let (before, lifted) = (nearest(&scene), nearest(&after));
    assert!((before - 0.45).abs() < 2e-3 && (before - lifted - o.lifted_m as f32).abs() < 5e-3, "{before} → {lifted}");
}

#[test]
fn a_grasp_whose_closing_line_passes_beside_the_box_closes_on_nothing() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.05) }, 0.0, -0.5)]);
    let start = scene.objects[0].pose;
    // 7 cm beside the box along the fingers' width: nothing between them.
    let (o, after) =
        try_grasp(&scene, &Gripper::default(), &config(), &grasp_at(0.0, -0.57, 0.07), 0.09, &TrialMotion::default())
            .unwrap();
    assert!(!o.success);
    assert!(o.reason.starts_with("the fingers closed on nothing"), "{}", o.reason);
    assert!(!o.judge_success);
    // The box was not touched.
    assert!((after.objects[0].pose.translation.vector - start.translation.vector).norm() < 1e-3);
}

#[test]
fn a_sphere_grasped_far_off_its_centre_squeezes_out() {
    let scene = scene_of(vec![object("sphere_1", Shape::Sphere { radius: 0.035 }, 0.0, -0.5)]);
    // The closing line (1 cm behind the tips: through the centre's height) 2.8 cm beside the
    // centre: the contact normals are 53° off it, far outside any of the drawn frictions' cones.
    let (o, after) =
        try_grasp(&scene, &Gripper::default(), &config(), &grasp_at(0.0, -0.528, 0.025), 0.09, &TrialMotion::default())
            .unwrap();
    assert!(!o.success, "{}", o.reason);
    assert!(!o.judge_success, "{}", o.judge_reason);
    // It was pushed out sideways and stays on the table.
    let moved = after.objects[0].pose.translation.vector - scene.objects[0].pose.translation.vector;
    assert!(moved.xy().norm() > 0.005, "not squeezed out: moved {moved:?}");
    assert!(after.objects[0].pose.translation.vector.z < 0.045);
    // Centred, the same sphere holds.
    let (o, _) =
        try_grasp(&scene, &Gripper::default(), &config(), &grasp_at(0.0, -0.5, 0.025), 0.09, &TrialMotion::default())
            .unwrap();
    assert!(o.success, "{}", o.reason);
}

#[test]
fn a_finger_landing_on_an_edge_pushes_the_object_and_the_attempt_goes_on() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.03, 0.03, 0.03) }, 0.0, -0.5)]);
    let start = scene.objects[0].pose;
    // Opened 4 cm over a 6 cm box, shifted along the closing line: the + finger comes down on
    // the box's top edge.
    let (o, after) =
        try_grasp(&scene, &Gripper::default(), &config(), &grasp_at(-0.04, -0.5, 0.03), 0.04, &TrialMotion::default())
            .unwrap();
    // The geometric judge ends it at the touch; the engine pushes the box and goes on to its
    // own verdict after the lift.
    assert!(!o.judge_success);
    assert!(o.judge_reason.contains("hit box_1"), "{}", o.judge_reason);
    assert!(o.contacts.iter().any(|c| c.ends_with(":box_1")), "{:?}", o.contacts);
    let pushed = after.objects[0].pose;
    let moved =
        (pushed.translation.vector - start.translation.vector).norm() + pushed.rotation.angle_to(&start.rotation);
    assert!(moved > 0.003, "the box was not pushed");
    assert!(pushed.translation.vector.iter().all(|v| v.is_finite()));
}

#[test]
fn the_world_keeps_stepping_when_an_object_is_flung_out_of_it() {
    let mut scene = scene_of(vec![
        object("box_1", Shape::Box { half: Vector3::new(0.03, 0.03, 0.03) }, 0.0, -0.5),
        object("sphere_2", Shape::Sphere { radius: 0.03 }, 0.12, -0.5),
    ]);
    let mut physics = Physics::new(&mut scene, &Gripper::default(), &config()).unwrap();
    // 50 m/s sideways, away from the sphere: off the table and out of the world within a second.
    assert!(physics.set_velocity("box_1", &Vector3::new(-50.0, 0.0, 5.0)));
    assert!(!physics.set_velocity("no_such_object", &Vector3::zeros()));
    physics.settle(2.0);
    assert_eq!(physics.sync(&mut scene), vec!["box_1".to_string()]);
    assert!(scene.object("box_1").is_none(), "a lost object stays in the scene");
    // Straight down into the table at 100 m/s: continuous collision keeps it above the top.
    assert!(physics.set_velocity("sphere_2", &Vector3::new(0.0, 0.0, -100.0)));
    physics.settle(2.0);
    assert!(physics.sync(&mut scene).is_empty());
    let sphere = scene.object("sphere_2").expect("the sphere stays").pose.translation.vector;
    assert!(sphere.iter().all(|v| v.is_finite()) && sphere.z > 0.02, "the sphere tunnelled: {sphere:?}");
    // A grasp still runs on what is left.
    let (o, _) = try_grasp(
        &scene,
        &Gripper::default(),
        &config(),
        &grasp_at(sphere.x, sphere.y, sphere.z - 0.01),
        0.09,
        &TrialMotion::default(),
    )
    .unwrap();
    assert!(o.success, "{}", o.reason);
}

#[test]
fn nan_or_absurd_materials_are_refused_with_the_key_named() {
    let bad = [
        (PhysicsConfig { density_kg_m3: [f64::NAN, 900.0], ..config() }, "physics.density_kg_m3"),
        (PhysicsConfig { density_kg_m3: [1e7, 2e7], ..config() }, "physics.density_kg_m3"),
        (PhysicsConfig { friction: [0.7, 0.3], ..config() }, "physics.friction"),
        (PhysicsConfig { friction: [-1.0, 0.3], ..config() }, "physics.friction"),
        (PhysicsConfig { restitution: [0.0, f64::INFINITY], ..config() }, "physics.restitution"),
        (PhysicsConfig { pad_friction: f64::NAN, ..config() }, "physics.pad_friction"),
        (PhysicsConfig { dt_s: 0.0, ..config() }, "physics.dt_s"),
    ];
    let mut scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.03, 0.03, 0.03) }, 0.0, -0.5)]);
    for (c, key) in bad {
        let e = c.validate().unwrap_err().to_string();
        assert!(e.starts_with(key), "{e}");
        let e = Physics::new(&mut scene, &Gripper::default(), &c).unwrap_err().to_string();
        assert!(e.starts_with(key), "{e}");
    }
    config().validate().unwrap();
}

#[test]
fn a_grasp_in_the_engine_repeats_bit_for_bit() {
    let scene = Scene::random(&ugrasp_sim::SceneConfig::default(), 5);
    let grasp = {
        let o = &scene.objects[0];
        let top = o.support(&Vector3::z());
        let c = o.pose.translation.vector;
        grasp_at(c.x, c.y, top - 0.03)
    };
    let run = || try_grasp(&scene, &Gripper::default(), &config(), &grasp, 0.1, &TrialMotion::default()).unwrap();
    let ((a, sa), (b, sb)) = (run(), run());
    assert_eq!(a, b);
    let bits = |s: &Scene| -> Vec<u64> {
        s.objects
            .iter()
            .flat_map(|o| {
                o.pose
                    .translation
                    .vector
                    .iter()
                    .chain(o.pose.rotation.coords.iter())
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    assert_eq!(bits(&sa), bits(&sb));
}
