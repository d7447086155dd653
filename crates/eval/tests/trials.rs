//! The closed-loop figures and report: SR, RGR, PT and RGG by their definitions, failures by
//! cause, and the report's tables.

use std::path::Path;

use ugrasp_eval::{failure_cause, figures, quantile, repeatability, report, TrialRow};

fn row(success: bool, quality: Option<f32>, pt: Option<f64>) -> TrialRow {
    TrialRow {
        model: "full".into(),
        orientation: "viewpoint".into(),
        set: "household",
        seed: 1,
        trial: 1,
        object: "box_1".into(),
        success,
        u: None,
        v: None,
        angle_deg: None,
        width_px: None,
        quality,
        perception_s: pt,
        total_s: None,
        reason: String::new(),
        judge_success: None,
        judge_reason: None,
    }
}

#[test]
fn sr_rgr_and_pt_follow_their_definitions() {
    let rows = [
        row(true, Some(0.9), Some(0.1)),
        row(true, Some(0.4), Some(0.2)),
        row(false, Some(0.8), Some(0.3)),
        row(false, None, None),
    ];
    let f = figures(&rows);
    assert_eq!((f.trials, f.held), (4, 2));
    assert!((f.sr - 0.5).abs() < 1e-12);
    // Only the first held with Q > 0.5.
    assert!((f.rgr - 0.25).abs() < 1e-12);
    assert_eq!(f.pt_median_s, Some(0.2));
    assert_eq!(f.pt_p90_s, Some(0.3));
    assert_eq!(quantile(&[], 0.5), None);
}

#[test]
fn rgg_is_the_spread_of_the_centre_and_the_angle_wraps_at_90_degrees() {
    let still = repeatability(&[Some((100.0, 50.0, 0.3)); 5]);
    assert!(still.position_var_px2 < 1e-12 && still.angle_std_deg < 1e-3, "{still:?}");
    // Centres 2 px either side of the mean: 4 px²; one draw without a grasp is left out.
    let spread = repeatability(&[Some((98.0, 50.0, 0.0)), Some((102.0, 50.0, 0.0)), None]);
    assert_eq!((spread.generations, spread.found), (3, 2));
    assert!((spread.position_var_px2 - 4.0).abs() < 1e-12);
    // +89° and −89° are 2° apart, not 178°.
    let wrap = repeatability(&[Some((0.0, 0.0, 89f64.to_radians())), Some((0.0, 0.0, (-89f64).to_radians()))]);
    assert!(wrap.angle_std_deg < 1.5, "{wrap:?}");
    // One draw: no spread, and a report prints it as 0.0°, not -0.0°.
    let one = repeatability(&[Some((10.0, 10.0, 0.0))]);
    assert_eq!(format!("{:.1}", one.angle_std_deg), "0.0", "{one:?}");
}

#[test]
fn failures_are_counted_by_cause() {
    // The reasons as the judge and the grasp loop word them.
    let reasons = [
        "bottle_1 slips: a contact is 40° off the closing line, outside the 27° friction cone",
        "a finger hit bottle_1 on the way down",
        "the fingers hit the table (3.0 mm deep) on the way down",
        "no candidate could be planned in 20 frames; last: #0 at (1, 2): unreachable",
        "execution ended (rejected) without a grasp outcome: joint limit",
        "a cosmic ray",
    ];
    let causes: Vec<&str> = reasons.iter().map(|r| failure_cause(r)).collect();
    assert_eq!(
        causes,
        [
            "slipped (a contact outside the friction cone)",
            "the fingers hit something on the way down",
            "the fingers hit something on the way down",
            "no candidate could be planned",
            "the arm refused or aborted the trajectory",
            "other"
        ]
    );
    let mut rows: Vec<TrialRow> =
        reasons.iter().map(|r| TrialRow { reason: (*r).into(), ..row(false, None, None) }).collect();
    rows.push(row(true, Some(0.9), None));
    let text = report(&rows, &[], "ugrasp eval", Path::new("trials.csv"));
    assert!(
        text.contains("| model | pose | failed | slipped (a contact outside the friction cone) | the fingers hit something on the way down | no candidate could be planned | the arm refused or aborted the trajectory | other |"),
        "{text}"
    );
    assert!(text.contains("| full | viewpoint | 6 | 1 | 2 | 1 | 1 | 1 |"), "{text}");
}

#[test]
fn the_report_has_a_row_per_run() {
    let mut rows = vec![row(true, Some(0.9), Some(0.1)), row(false, Some(0.2), Some(0.3))];
    let mut other = row(true, Some(0.7), Some(0.2));
    other.set = "adversarial";
    rows.push(other);
    let text = report(&rows, &[], "ugrasp eval --quick", Path::new("trials.csv"));
    assert!(text.contains("| full | viewpoint | household | 2 | 50 % (1/2) | 50 % | 100 ms | 300 ms |"), "{text}");
    assert!(text.contains("| full | viewpoint | adversarial | 1 | 100 % (1/1) | 100 % | 200 ms | 200 ms |"), "{text}");
    assert!(!text.contains("## Table I:"), "one model: no ablation table");
    // A second model: Table I, a row per model, SR (RGR) per set, RGG where measured.
    let mut base = row(false, Some(0.1), Some(0.4));
    base.model = "baseline".into();
    rows.push(base);
    let rgg = [("full".to_owned(), "household", repeatability(&[Some((98.0, 5.0, 0.0)), Some((102.0, 5.0, 0.0))]))];
    let text = report(&rows, &rgg, "ugrasp eval", Path::new("trials.csv"));
    assert!(
        text.contains("| model | pose | household | adversarial | RGG household | RGG adversarial | PT median |"),
        "{text}"
    );
    assert!(text.contains("| full | viewpoint | 50 % (50 %) | 100 % (100 %) | 4.00 | – | 200 ms |"), "{text}");
    assert!(text.contains("| baseline | viewpoint | 0 % (0 %) | – | – | – | 400 ms |"), "{text}");
}

#[test]
fn physics_verdicts_are_counted_by_cause_and_set_beside_the_judges() {
    assert_eq!(
        failure_cause(
            "box_1 slipped out of the fingers during the lift or the shake (it is 0.2 cm above where it was)"
        ),
        "slipped out during the lift or the shake"
    );
    assert_eq!(failure_cause("the fingers closed on nothing"), "closed on nothing");
    assert_eq!(
        failure_cause("box_1 stayed between the fingers but rose only 0.5 cm"),
        "stayed between the fingers, not lifted"
    );
    let judged = |success: bool, judge: bool| TrialRow { judge_success: Some(judge), ..row(success, None, None) };
    let rows =
        [judged(true, true), judged(true, false), judged(false, true), judged(false, true), judged(false, false)];
    let text = report(&rows, &[], "ugrasp eval", Path::new("trials.csv"));
    assert!(text.contains("## Physics and the geometric judge"), "{text}");
    assert!(text.contains("| full | viewpoint | 5 | 1 | 1 | 2 | 1 | 40 % |"), "{text}");
    // Without physics (the judge decided) the table is left out.
    assert!(!report(&[row(true, None, None)], &[], "ugrasp eval", Path::new("t.csv")).contains("geometric judge"));
}
