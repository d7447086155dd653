//! The simulated world's renderer, grasp judge and attempt tracking on hand-made scenes.

mod common;

use common::{camera, grasp_at, object, scene_of};
use ugrasp_robot::nalgebra::{Isometry3, Translation3, Vector3};
use ugrasp_sim::{
    judge, looking_down, render, AttemptTracker, DepthSensor, Failure, FingerCommand, Gripper, Scene, Shape,
};

#[test]
fn a_plane_at_a_known_distance_has_that_depth_everywhere() {
    let view = render(&Scene::empty(0.0, 0), &camera(), &looking_down(0.0, -0.5, 0.55), 2);
    let depth = DepthSensor::ideal().measure(&view, 1);
    assert_eq!(depth.len(), 160 * 120);
    for d in depth {
        assert!((d - 0.55).abs() < 1e-5, "{d}");
    }
    assert!(view.mask.iter().all(|&m| m == 0));
}

#[test]
fn a_box_is_masked_and_at_its_top_faces_depth() {
    let cam = camera();
    let half = Vector3::new(0.03, 0.04, 0.05);
    let scene = scene_of(vec![object("box_1", Shape::Box { half }, 0.0, -0.5)]);
    let view = render(&scene, &cam, &looking_down(0.0, -0.5, 0.55), 2);
    let depth = DepthSensor::ideal().measure(&view, 1);
    // The top face, 0.45 m away, is the silhouette when the box is centred below the camera.
    let (hu, hv) = (cam.fx * half.x / 0.45, cam.fy * half.y / 0.45);
    let (mut inside, mut outside) = (0, 0);
    for v in 0..cam.height as usize {
        for u in 0..cam.width as usize {
            let (du, dv) = ((u as f64 - cam.cx).abs(), (v as f64 - cam.cy).abs());
            let i = v * cam.width as usize + u;
            if du < hu - 1.0 && dv < hv - 1.0 {
                inside += 1;
                assert_eq!(view.mask[i], 1, "({u}, {v})");
                assert!((depth[i] - 0.45).abs() < 1e-5, "({u}, {v}): {}", depth[i]);
            } else if du > hu + 1.0 || dv > hv + 1.0 {
                outside += 1;
                assert_eq!(view.mask[i], 0, "({u}, {v})");
                assert!((depth[i] - 0.55).abs() < 1e-5, "({u}, {v}): {}", depth[i]);
            }
        }
    }
    assert!(inside > 200 && outside > 10_000, "{inside} inside, {outside} outside");
    // The SR300 model loses depth along the box's edges, and only there or nearly so.
    let measured = DepthSensor::default().measure(&view, 7);
    let holes: Vec<usize> = (0..measured.len()).filter(|&i| measured[i] == 0.0).collect();
    assert!(!holes.is_empty());
    let near_edge = holes
        .iter()
        .filter(|&&i| {
            let (du, dv) = (((i % 160) as f64 - cam.cx).abs(), ((i / 160) as f64 - cam.cy).abs());
            (du - hu).abs() < 2.0 && dv < hv + 2.0 || (dv - hv).abs() < 2.0 && du < hu + 2.0
        })
        .count();
    assert_eq!(near_edge, holes.len(), "holes away from the edges");
}

/// A straight approach from 15 cm above the grasp, open to `opening`.
fn approach(grasp: &Isometry3<f64>, opening: f64) -> Vec<(Isometry3<f64>, f64)> {
    (0..30)
        .map(|i| {
            let up = 0.15 * (1.0 - f64::from(i) / 30.0);
            (Translation3::new(0.0, 0.0, up) * grasp, opening)
        })
        .collect()
}

fn verdict(scene: &Scene, grasp: Isometry3<f64>, opening: f64) -> ugrasp_sim::Judgement {
    judge(scene, &Gripper::default(), &approach(&grasp, opening), &grasp, opening)
}

#[test]
fn a_centred_antipodal_grasp_holds() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.05) }, 0.0, -0.5)]);
    let j = verdict(&scene, grasp_at(0.0, -0.5, 0.07), 0.07);
    assert_eq!(j.held, Some(0), "{}", j.reason);
    assert!(j.reason.contains("50.0 mm apart"), "{}", j.reason);
}

#[test]
fn a_grasp_beside_the_object_misses() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.05) }, 0.0, -0.5)]);
    let j = verdict(&scene, grasp_at(0.0, -0.62, 0.07), 0.07);
    assert_eq!(j.held, None);
    assert_eq!(j.failure, Some(Failure::Missed), "{}", j.reason);
}

#[test]
fn an_object_wider_than_the_gripper_fails() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.08, 0.03, 0.05) }, 0.0, -0.5)]);
    let j = verdict(&scene, grasp_at(0.0, -0.5, 0.07), 0.13);
    match j.failure {
        Some(Failure::TooWide { width_m, opening_m, .. }) => {
            assert!((width_m - 0.16).abs() < 1e-6 && (opening_m - 0.13).abs() < 1e-9, "{}", j.reason)
        }
        other => panic!("{other:?}: {}", j.reason),
    }
}

#[test]
fn a_grasp_through_the_table_fails() {
    // A flat box: the fingers reach the table before the palm reaches the box.
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.01) }, 0.0, -0.5)]);
    let j = verdict(&scene, grasp_at(0.0, -0.5, -0.01), 0.07);
    assert!(matches!(j.failure, Some(Failure::HitTable { .. })), "{:?}: {}", j.failure, j.reason);
    // The same grasp 2 cm higher is fine.
    assert_eq!(verdict(&scene, grasp_at(0.0, -0.5, 0.01), 0.07).held, Some(0));
}

#[test]
fn fingers_landing_on_an_object_and_off_centre_contacts_fail() {
    let scene = scene_of(vec![object("sphere_1", Shape::Sphere { radius: 0.03 }, 0.0, -0.5)]);
    // Through the centre: normals along the closing line.
    assert_eq!(verdict(&scene, grasp_at(0.0, -0.5, 0.02), 0.08).held, Some(0));
    // 2 cm off the centre the contacts are 42° off the line, outside a μ = 0.5 cone (27°).
    let j = verdict(&scene, grasp_at(0.0, -0.48, 0.02), 0.08);
    match j.failure {
        Some(Failure::OutsideFrictionCone { angle, .. }) => {
            assert!((angle.to_degrees() - 41.8).abs() < 1.0, "{}", j.reason)
        }
        other => panic!("{other:?}: {}", j.reason),
    }
    // Opened narrower than the sphere: a finger lands on it.
    let j = verdict(&scene, grasp_at(0.0, -0.5, 0.02), 0.04);
    assert!(matches!(j.failure, Some(Failure::TooWide { .. })), "{:?}", j.failure);
}

#[test]
fn a_finger_on_a_neighbour_is_told_from_a_finger_on_the_object_grasped() {
    // A 4 cm box grasped open to 7 cm: the fingers' inner faces 3.5 cm from its centre. A slab
    // as tall standing just outside the right finger's inner face is met by that finger, and
    // the verdict names it as a neighbour (the palm on the object grasped: the next test).
    let target = object("box_1", Shape::Box { half: Vector3::new(0.02, 0.02, 0.05) }, 0.0, -0.5);
    let slab = object("box_2", Shape::Box { half: Vector3::new(0.005, 0.02, 0.05) }, 0.041, -0.5);
    let scene = scene_of(vec![target, slab]);
    let j = verdict(&scene, grasp_at(0.0, -0.5, 0.07), 0.07);
    assert!(
        matches!(&j.failure, Some(Failure::HitObject { object, on_closing_line: false }) if object == "box_2"),
        "{:?}: {}",
        j.failure,
        j.reason
    );
    assert_eq!(j.reason, "a finger hit box_2 on the way down (a neighbour, outside the fingers' span)");
}

#[test]
fn fingers_sent_deeper_than_they_are_long_put_the_palm_on_the_object() {
    // A 6 cm ball, top at 6 cm; the fingertips at the table, 6 cm past its top: the 5.5 cm
    // fingers clear it (opened 8 cm) but the palm comes down on it, and the reason says so.
    let scene = scene_of(vec![object("sphere_1", Shape::Sphere { radius: 0.03 }, 0.0, -0.5)]);
    let j = verdict(&scene, grasp_at(0.0, -0.5, 0.0), 0.08);
    assert!(
        matches!(j.failure, Some(Failure::HitObject { on_closing_line: true, .. })),
        "{:?}: {}",
        j.failure,
        j.reason
    );
    assert_eq!(j.reason, "the palm hit sphere_1 on the way down (it lies between the fingers)");
    // 4 cm past the top (the planner's half-width depth for it) the palm stays 1.5 cm above,
    // the closing line 1 cm behind the tips goes through the centre, and it holds.
    assert_eq!(verdict(&scene, grasp_at(0.0, -0.5, 0.02), 0.08).held, Some(0));
}

#[test]
fn an_attempt_is_judged_at_the_close_and_ends_at_the_lift_with_the_object_in_hand() {
    let mut scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.025, 0.04, 0.05) }, 0.0, -0.5)]);
    let start = scene.objects[0].pose;
    let mut tracker = AttemptTracker::new(Gripper::default());
    let grasp = grasp_at(0.0, -0.5, 0.07);
    let mut t = 0.0;
    for (pose, opening) in approach(&grasp, 0.07) {
        t += 0.05;
        assert_eq!(tracker.update(&mut scene, t, &pose, opening), None);
    }
    tracker.command(FingerCommand { at_s: t + 0.1, opening_m: 0.0, effort: 20.0 });
    let mut outcome = None;
    for i in 0..40 {
        t += 0.05;
        // Still for the close, then up 1 cm a step.
        let up = (f64::from(i) - 10.0).max(0.0) * 0.01;
        let hand = Translation3::new(0.0, 0.0, up) * grasp;
        if let Some(o) = tracker.update(&mut scene, t, &hand, if i < 10 { 0.07 } else { 0.05 }) {
            outcome = Some((o, up));
        }
    }
    let (outcome, at) = outcome.expect("an outcome after the lift");
    assert!(outcome.success, "{}", outcome.reason);
    assert_eq!((outcome.attempt, outcome.object.as_str()), (1, "box_1"));
    assert!((0.03..0.05).contains(&at), "outcome after {at} m of lift");
    // The box rose with the hand, 29 cm by the end.
    let rise = scene.objects[0].pose.translation.vector.z - start.translation.vector.z;
    assert!((rise - 0.29).abs() < 1e-9, "{rise}");
    // Opening the fingers drops it back onto the table.
    tracker.command(FingerCommand { at_s: t, opening_m: 0.1, effort: 0.0 });
    tracker.update(&mut scene, t + 0.01, &grasp, 0.05);
    assert!((scene.objects[0].pose.translation.vector.z - start.translation.vector.z).abs() < 1e-9);
}
