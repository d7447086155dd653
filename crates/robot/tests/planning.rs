//! Image grasps to base poses, straight approaches, and trajectories within limits.

use std::f64::consts::{FRAC_PI_2, PI};

use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ugrasp_robot::{
    align_with_normal, cartesian_line, distance_to_segment, grasp_in_base, grasp_in_camera, observation_at_pitch,
    plan_grasp, Camera, CameraMount, Error, GraspDepth, IkConfig, ImageGrasp, Jaco, Phase, PlanConfig, HOME,
    OBSERVATION,
};

fn arm() -> Jaco {
    Jaco::new(IkConfig::default()).unwrap()
}

/// A top-down grasp below Home's reach: z down, closing along base y rotated by `yaw`.
fn top_down(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(PI, 0.0, yaw))
}

#[test]
fn image_to_base_on_a_case_computed_by_hand() {
    let camera = Camera {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
        min_depth_m: 0.2,
        max_depth_m: 1.5,
    };
    let grasp = ImageGrasp { u: 370.0, v: 240.0, depth_m: 0.5, angle: FRAC_PI_2, width_m: 0.04 };
    // p_cam = ((370 − 320)·0.5/500, 0, 0.5) = (0.05, 0, 0.5); closing line vertical on screen:
    // image direction (0, −1), the optical frame's −y.
    let in_camera = grasp_in_camera(&camera, &grasp).unwrap();
    assert!((in_camera.translation.vector - Vector3::new(0.05, 0.0, 0.5)).norm() < 1e-12);
    assert!((in_camera.rotation * Vector3::x() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    // ee_T_camera: 0.065 m along ee y, 0.14 m back along ee z; base_T_ee: at (0.4, 0, 0.6),
    // turned π about x (approach straight down).
    let ee_t_camera = Isometry3::translation(0.0, 0.065, -0.14);
    let base_t_ee =
        Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.6), UnitQuaternion::from_euler_angles(PI, 0.0, 0.0));
    let g = grasp_in_base(&base_t_ee, &ee_t_camera, &in_camera);
    // p_ee = (0.05, 0.065, 0.36); Rx(π) maps it to (0.05, −0.065, −0.36); plus (0.4, 0, 0.6).
    assert!((g.translation.vector - Vector3::new(0.45, -0.065, 0.24)).norm() < 1e-12, "{:?}", g.translation);
    assert!((g.rotation * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    assert!((g.rotation * Vector3::x() - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);

    // Aligned with a surface normal tilted 20° about the optical x axis: the approach follows
    // the inward normal, the closing line stays perpendicular to it.
    let inward = UnitQuaternion::from_euler_angles(20f64.to_radians(), 0.0, 0.0) * Vector3::z();
    let approach = UnitQuaternion::rotation_between(&Vector3::z(), &inward).unwrap();
    let aligned = align_with_normal(&in_camera, &approach);
    assert!((aligned.rotation * Vector3::z() - inward).norm() < 1e-12);
    assert!((aligned.rotation * Vector3::x()).dot(&inward).abs() < 1e-12);
    assert_eq!(aligned.translation, in_camera.translation);
}

#[test]
fn the_cartesian_approach_stays_on_its_line() {
    let arm = arm();
    let grasp = top_down(0.45, -0.2, 0.05, 0.3);
    let pre = grasp * Translation3::new(0.0, 0.0, -0.15);
    let seed = arm.inverse(&pre, &HOME).unwrap();
    let path = cartesian_line(&arm, &pre, &grasp, &seed, 0.01, 0.005).unwrap();
    assert!(path.len() >= 16, "{} points for 15 cm", path.len());
    let (a, b) = (pre.translation.vector, grasp.translation.vector);
    // The solved points and the joint-space interpolation between them stay within 5 mm.
    for w in path.windows(2) {
        for f in [0.0, 0.25, 0.5, 0.75] {
            let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(x, y)| x + f * (y - x)).collect();
            let d = distance_to_segment(&arm.forward(&q).unwrap().translation.vector, &a, &b);
            assert!(d < 0.005, "{:.2} mm off the line", d * 1e3);
        }
    }
    let end = arm.forward(path.last().unwrap()).unwrap();
    assert!((end.translation.vector - b).norm() < 1.5e-3);
}

#[test]
fn a_grasp_plan_respects_every_limit_and_follows_algorithm_1() {
    let arm = arm();
    let config = PlanConfig::default();
    let grasp = top_down(0.45, -0.25, 0.06, -0.4);
    let plan = plan_grasp(&arm, &HOME, &grasp, 0.05, &config).unwrap();
    let phases: Vec<Phase> = plan.phases.iter().map(|p| p.0).collect();
    assert_eq!(phases, [Phase::PreGrasp, Phase::Approach, Phase::Close, Phase::Lift, Phase::Retreat]);
    let v_max: Vec<f64> = arm.limits().iter().map(|l| l.velocity * config.speed_scale).collect();
    for (i, p) in plan.points.iter().enumerate() {
        arm.check_limits(&p.positions).unwrap_or_else(|e| panic!("point {i}: {e}"));
        assert_eq!((p.positions.len(), p.velocities.len()), (7, 7));
        for (j, (v, m)) in p.velocities.iter().zip(&v_max).enumerate() {
            assert!(v.abs() <= m + 1e-9, "point {i} joint {}: {v} rad/s > {m}", j + 1);
        }
        for a in &p.accelerations {
            assert!(a.abs() <= config.acceleration + 1e-9, "point {i}: {a} rad/s²");
        }
        if i > 0 {
            let prev = &plan.points[i - 1];
            let dt = p.t - prev.t;
            assert!(dt > 0.0 && dt <= config.dt + 1e-9, "point {i}: step {dt}");
            // Positions move as the velocities say (trapezoid rule), within a small error.
            for j in 0..7 {
                let predicted = prev.positions[j] + 0.5 * (prev.velocities[j] + p.velocities[j]) * dt;
                assert!(
                    (predicted - p.positions[j]).abs() < 2e-3,
                    "point {i} joint {j}: velocity does not match motion"
                );
            }
        }
    }
    let (first, last) = (&plan.points[0], plan.points.last().unwrap());
    assert_eq!(first.positions, HOME.to_vec());
    assert!(first.velocities.iter().chain(&last.velocities).all(|v| *v == 0.0));
    assert!(last.positions.iter().zip(HOME).all(|(a, b)| (a - b).abs() < 1e-9));
    // The fingertips go half the 5 cm width plus the pads' 1 cm past the seen surface point,
    // along the approach (the table leaves room: the point is 6 cm above it).
    let expected = grasp * Translation3::new(0.0, 0.0, 0.035);
    assert!((plan.grasp.translation.vector - expected.translation.vector).norm() < 1e-12);
    let grasp = plan.grasp;
    // Pre-grasp 10 cm back along the approach, grasp reached when the fingers close, lifted 10 cm.
    let at = |t: f64| plan.points.iter().find(|p| p.t >= t - 1e-9).unwrap();
    let approach_start = plan.phases[1].1;
    let pre = arm.forward(&at(approach_start).positions).unwrap();
    assert!((pre.translation.vector - plan.pre_grasp.translation.vector).norm() < 2e-3);
    assert!(((pre.translation.vector - grasp.translation.vector).norm() - 0.10).abs() < 2e-3);
    let close = plan.phases[2].1;
    let at_grasp = arm.forward(&at(close).positions).unwrap();
    assert!((at_grasp.translation.vector - grasp.translation.vector).norm() < 2e-3);
    let lifted = arm.forward(&at(plan.phases[4].1).positions).unwrap();
    assert!((lifted.translation.vector - grasp.translation.vector - Vector3::new(0.0, 0.0, 0.10)).norm() < 2e-3);
    // The gripper opens to width + margin first, closes when the approach ends.
    assert_eq!(plan.gripper.len(), 2);
    assert!((plan.gripper[0].opening_m - 0.09).abs() < 1e-12 && plan.gripper[0].t == 0.0);
    assert_eq!((plan.gripper[1].opening_m, plan.gripper[1].t), (0.0, close));
    // Wider than the gripper: clamped.
    let wide = plan_grasp(&arm, &HOME, &grasp, 0.5, &config).unwrap();
    assert_eq!(wide.gripper[0].opening_m, 0.13);
}

#[test]
fn the_fingertips_reach_a_round_objects_centre_and_stop_above_the_table() {
    let half_width = PlanConfig::default();
    assert_eq!(half_width.grasp_depth, GraspDepth::HalfWidth);
    let fixed = PlanConfig { grasp_depth: GraspDepth::Fixed, ..PlanConfig::default() };
    let seen = top_down(0.45, -0.25, 0.09, 0.3);
    // Fixed: 2.5 cm whatever the width.
    for w in [0.01, 0.05, 0.09] {
        assert!((fixed.depth(&seen, w) - 0.025).abs() < 1e-12);
    }
    // A 6 cm ball seen at its top: the closing line, 1 cm behind the fingertips, at its centre
    // 3 cm down; a narrow grasp keeps the 2.5 cm least; a 9 cm ball would take the fingertips
    // 5.5 cm down, the palm onto its top: they stop 1 cm short of the 5.5 cm fingers.
    assert!((half_width.depth(&seen, 0.06) - 0.04).abs() < 1e-12);
    assert!((half_width.depth(&seen, 0.01) - 0.025).abs() < 1e-12);
    assert!((half_width.depth(&seen, 0.09) - 0.045).abs() < 1e-12);
    let tips = half_width.fingertips(&seen, 0.06);
    assert!((tips.translation.vector - (seen * Translation3::new(0.0, 0.0, 0.04)).translation.vector).norm() < 1e-12);
    // A flat box 3 cm high, 8 cm across: the table stops the fingertips 1 cm above it, above
    // even the fixed 2.5 cm.
    let low = top_down(0.45, -0.25, 0.03, 0.0);
    assert!((half_width.depth(&low, 0.08) - 0.02).abs() < 1e-12);
    // An approach tilted 40° about base y tilts the closing line: the lower fingertip, half the
    // opening (width and margin) along it, is the one that stays 1 cm above the table.
    let tilted = Isometry3::from_parts(
        Translation3::new(0.45, -0.25, 0.07),
        UnitQuaternion::from_euler_angles(0.0, 40f64.to_radians(), 0.0)
            * UnitQuaternion::from_euler_angles(PI, 0.0, 0.0),
    );
    let w = 0.09;
    let d = half_width.depth(&tilted, w);
    assert!(d < 0.045, "the table does not limit it: {d}");
    let tips = tilted * Translation3::new(0.0, 0.0, d);
    let x = tilted.rotation * Vector3::x();
    let lower = (tips.translation.vector - x * (w + half_width.open_margin_m) / 2.0)
        .z
        .min((tips.translation.vector + x * (w + half_width.open_margin_m) / 2.0).z);
    assert!((lower - half_width.table_clearance_m).abs() < 1e-12, "lower fingertip at {lower}");
    // A horizontal approach never comes nearer the table: only the width decides.
    let sideways = Isometry3::from_parts(
        Translation3::new(0.45, -0.25, 0.02),
        UnitQuaternion::from_euler_angles(0.0, FRAC_PI_2, 0.0),
    );
    assert!((half_width.depth(&sideways, 0.06) - 0.04).abs() < 1e-12);
    // Below the clearance already: not past the seen point at all.
    let sunk = top_down(0.45, -0.25, 0.005, 0.0);
    assert_eq!(half_width.depth(&sunk, 0.06), 0.0);
    let bad = PlanConfig { table_clearance_m: -0.01, ..PlanConfig::default() };
    assert!(bad.validate().is_err());
}

#[test]
fn an_unreachable_grasp_is_refused_with_its_reason() {
    let arm = arm();
    let far = top_down(1.2, 0.0, 0.1, 0.0);
    match plan_grasp(&arm, &HOME, &far, 0.05, &PlanConfig::default()) {
        Err(Error::OutOfReach { distance_m, .. }) => assert!(distance_m > 1.0),
        other => panic!("{other:?}"),
    }
    let bad = PlanConfig { speed_scale: 2.0, ..PlanConfig::default() };
    assert!(matches!(
        plan_grasp(&arm, &HOME, &top_down(0.45, -0.25, 0.06, 0.0), 0.05, &bad),
        Err(Error::Config { .. })
    ));
}

#[test]
fn a_pitched_observation_tilts_the_camera_about_the_spot_it_looks_at() {
    let arm = arm();
    let mount = CameraMount::shipped().unwrap();
    let camera_at = |q: &[f64]| arm.forward(q).unwrap() * mount.ee_t_camera();
    let on_table = |c: &Isometry3<f64>| {
        let axis = c.rotation * Vector3::z();
        (c.translation.vector + axis * (-c.translation.vector.z / axis.z), axis)
    };
    let (spot, down) = on_table(&camera_at(&OBSERVATION));
    assert_eq!(observation_at_pitch(&arm, &mount, 0.0).unwrap(), OBSERVATION);
    for pitch in [22.5f64, 45.0] {
        let q = observation_at_pitch(&arm, &mount, pitch).unwrap();
        arm.check_limits(&q).unwrap();
        let (seen, axis) = on_table(&camera_at(&q));
        assert!((seen - spot).norm() < 0.005, "at {pitch}° the camera looks at {seen:?}, not {spot:?}");
        let tilt = axis.angle(&down).to_degrees();
        assert!((tilt - pitch).abs() < 0.5, "tilted {tilt:.2}°, asked {pitch}°");
    }
}
