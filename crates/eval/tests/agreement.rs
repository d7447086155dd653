//! Physics against the geometric judge on the generator's scenes: every grasp tried by both,
//! counted once, the same verdicts from the same seed.

use ugrasp_eval::{agreement, AgreementRun};

fn run() -> AgreementRun {
    AgreementRun {
        samples: 3,
        seed: 4,
        per_sample: 2,
        synth: ugrasp_sim::synth::SynthConfig::default(),
        physics: ugrasp_sim::PhysicsConfig::default(),
    }
}

#[test]
fn every_grasp_is_tried_by_both_verdicts_and_a_seed_repeats() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let mut seen = Vec::new();
    let report = agreement(&run(), &camera, &mut |done, total| seen.push((done, total))).unwrap();
    assert_eq!(seen, vec![(1, 3), (2, 3), (3, 3)]);
    let t = report.table;
    assert!(t.total() >= 6, "{t:?}");
    assert_eq!(t.total(), report.tried.len());
    assert_eq!(report.labels.total() + report.perturbed.total(), t.total());
    assert!(report.labels.total() > 0 && report.perturbed.total() > 0);
    for tried in &report.tried {
        assert!(!tried.judge_reason.is_empty() && !tried.physics_reason.is_empty(), "{tried:?}");
    }
    // The engine runs a whole approach, close, lift and shake: dearer than the judge's test.
    assert!(report.physics_ms > report.judge_ms, "{} ms vs {} ms", report.physics_ms, report.judge_ms);
    let again = agreement(&run(), &camera, &mut |_, _| {}).unwrap();
    let verdicts = |r: &ugrasp_eval::AgreementReport| r.tried.iter().map(|t| (t.judge, t.physics)).collect::<Vec<_>>();
    assert_eq!(verdicts(&report), verdicts(&again));
    assert!(report.markdown().contains("| all | "), "{}", report.markdown());
}

#[test]
fn absurd_physics_settings_are_refused_before_any_work() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let mut bad = run();
    bad.physics.friction = [f64::NAN, 0.5];
    let mut calls = 0;
    let e = agreement(&bad, &camera, &mut |_, _| calls += 1).unwrap_err().to_string();
    assert!(e.contains("physics.friction"), "{e}");
    assert_eq!(calls, 0);
}
