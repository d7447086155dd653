//! The description against Kinova's numbers, and IK round trips.

use std::f64::consts::PI;

use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ugrasp_robot::{pose_error, Error, IkConfig, Jaco, SplitMix, HOME, VERTICAL};

fn arm() -> Jaco {
    Jaco::new(IkConfig::default()).unwrap()
}

#[test]
fn home_and_vertical_match_kinovas_cross_checks_to_a_millimetre() {
    let arm = arm();
    let home = arm.forward(&HOME).unwrap();
    let p = home.translation.vector;
    assert!((p - Vector3::new(0.266, -0.212, 0.503)).norm() < 1e-3, "Home at {p:?}");
    let z = home.rotation * Vector3::z();
    assert!((z - Vector3::new(0.97, -0.24, -0.04)).norm() < 0.02, "Home approach axis {z:?}");

    let frames = arm.frames(&VERTICAL).unwrap();
    let heights = [0.1568, 0.2755, 0.4805, 0.6855, 0.8928, 0.9965, 1.1003];
    for (i, (f, h)) in frames.iter().zip(heights).enumerate() {
        assert!((f.translation.vector.z - h).abs() < 1e-3, "joint {} at z {} not {h}", i + 1, f.translation.vector.z);
    }
    let ee = frames[7].translation.vector;
    assert!((ee - Vector3::new(0.0, -0.013, 1.26)).norm() < 1e-3, "Vertical end effector at {ee:?}");
    let (shoulder, reach) = arm.reach();
    assert!((shoulder.z - 0.2755).abs() < 1e-3 && (reach - 0.995).abs() < 2e-3, "{shoulder:?} {reach}");
}

#[test]
fn link_lengths_agree_with_kinovas_dh_lengths() {
    // D1 0.2755, D2 0.205, D3 0.205, D4 0.2073, D5 0.1038, D6 0.1038, D7 0.160 (driver defaults):
    // distances between successive joint origins stretched out, within 3 mm.
    let f = arm().frames(&VERTICAL).unwrap();
    let o: Vec<Vector3<f64>> = f.iter().map(|t| t.translation.vector).collect();
    let d = |a: usize, b: usize| (o[a] - o[b]).norm();
    let base_to_shoulder = o[1].z;
    let lengths = [base_to_shoulder, d(1, 2), d(2, 3), d(3, 4), d(4, 5), d(5, 6), d(6, 7)];
    let dh = [0.2755, 0.205, 0.205, 0.2073, 0.1038, 0.1038, 0.160];
    for (i, (l, h)) in lengths.iter().zip(dh).enumerate() {
        assert!((l - h).abs() < 3e-3, "link {}: {l:.4} m, DH {h}", i + 1);
    }
}

#[test]
fn ik_round_trips_from_random_configurations() {
    let arm = arm();
    let mut rng = SplitMix(5);
    let mut solved = 0;
    for _ in 0..50 {
        let q_true = arm.random_configuration(&mut rng);
        let target = arm.forward(&q_true).unwrap();
        let seed = arm.random_configuration(&mut rng);
        if let Ok(q) = arm.inverse(&target, &seed) {
            let (dp, da) = pose_error(&arm.forward(&q).unwrap(), &target);
            assert!(dp < 1.5e-3 && da < 7.5e-3, "{dp} m, {da} rad");
            arm.check_limits(&q).unwrap();
            solved += 1;
        }
    }
    assert!(solved >= 48, "{solved}/50 solved");
}

#[test]
fn the_solution_stays_near_the_seed_with_continuous_joints_unwrapped() {
    let arm = arm();
    let target = arm.forward(&HOME).unwrap();
    // The seed's continuous joints sit a whole turn away from Home's.
    let mut seed = HOME;
    seed[0] -= 2.0 * PI;
    seed[6] += 2.0 * PI;
    let q = arm.inverse(&target, &seed).unwrap();
    for (i, (a, b)) in q.iter().zip(seed).enumerate() {
        assert!((a - b).abs() < 0.05, "joint {} at {a}, seed {b}", i + 1);
    }
    // A small move from Home is solved next to Home.
    let nudged = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.02), UnitQuaternion::identity()) * target;
    let q = arm.inverse(&nudged, &HOME).unwrap();
    assert!(q.iter().zip(HOME).all(|(a, b)| (a - b).abs() < 0.3), "{q:?}");
}

#[test]
fn unreachable_targets_fail_with_their_reason() {
    let arm = arm();
    let far = Isometry3::from_parts(Translation3::new(1.5, 0.0, 0.3), UnitQuaternion::identity());
    match arm.inverse(&far, &HOME) {
        Err(Error::OutOfReach { distance_m, reach_m }) => assert!(distance_m > reach_m),
        other => panic!("{other:?}"),
    }
    let nan = Isometry3::from_parts(Translation3::new(f64::NAN, 0.0, 0.3), UnitQuaternion::identity());
    assert!(matches!(arm.inverse(&nan, &HOME), Err(Error::NotFinite { .. })));
    // Inside the reach sphere but through the base: no configuration gets there.
    let inside = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.05), UnitQuaternion::identity());
    let err = arm.inverse(&inside, &HOME).unwrap_err();
    assert!(matches!(err, Error::NoConvergence { .. } | Error::JointLimit { .. }), "{err}");
    assert!(matches!(arm.inverse(&far, &[0.0; 3]), Err(Error::WrongDof { got: 3, expected: 7 })));
    let mut q = HOME;
    q[1] = 0.1;
    assert!(matches!(arm.check_limits(&q), Err(Error::JointLimit { ref joint, .. }) if joint == "j2s7s300_joint_2"));
}
