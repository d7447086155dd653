//! The synthetic data generator: deterministic files for a seed, the families and views it is
//! asked for, labels on the true masks, and the judge's verdict on them.

use std::collections::BTreeMap;
use std::path::Path;

use ugrasp_sim::synth::{generate, synthesize, Family, SynthConfig};

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect()
}

#[test]
fn the_same_seed_gives_byte_identical_files_whatever_the_threads() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig::default();
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (report, _) = generate(&config, &camera, 4, 11, a.path(), 2, &|_| {}).unwrap();
    generate(&config, &camera, 4, 11, b.path(), 1, &|_| {}).unwrap();
    generate(&config, &camera, 4, 12, c.path(), 2, &|_| {}).unwrap();
    let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
    assert_eq!(fa.len(), 4 * 5 + 1, "color, depth, mask, ideal depth, info per sample; dataset.json");
    assert!(fa == fb, "two runs of seed 11 differ");
    assert!(fa["000000_color.png"] != fc["000000_color.png"], "seeds 11 and 12 gave the same picture");
    assert_eq!(report.samples, 4);
    // What it wrote reads back through the dataset interface, with labels and rectangles.
    let dataset = ugrasp_data::open(a.path()).unwrap();
    assert_eq!(dataset.len(), 4);
    let s = dataset.load(0).unwrap();
    assert!(s.ideal_depth.is_some() && s.camera.is_some() && !s.rects.is_empty());
    let index: serde_json::Value = serde_json::from_slice(&fa["dataset.json"]).unwrap();
    assert_eq!(index["seed"], 11);
    assert!(index["generator"]["report"]["families"].as_object().is_some_and(|f| !f.is_empty()));
}

#[test]
fn the_families_beyond_the_papers_repeat_byte_for_byte_whatever_the_threads_and_get_truth() {
    use ugrasp_sim::synth::Family;
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config =
        SynthConfig { families: vec![Family::Shapes, Family::Tools, Family::Hollow], ..SynthConfig::default() };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (report, _) = generate(&config, &camera, 6, 5, a.path(), 2, &|_| {}).unwrap();
    generate(&config, &camera, 6, 5, b.path(), 1, &|_| {}).unwrap();
    assert!(files(a.path()) == files(b.path()), "two runs of seed 5 differ");
    let names: Vec<&str> = report.families.keys().map(String::as_str).collect();
    assert!(names.iter().all(|n| ["shapes", "tools", "hollow"].contains(n)), "{names:?}");
    // Each sample has ground truth the judge accepted on these shapes too.
    let dataset = ugrasp_data::open(a.path()).unwrap();
    for i in 0..dataset.len() {
        assert!(!dataset.load(i).unwrap().rects.is_empty(), "sample {i} has no truth");
    }
}

#[test]
fn families_and_views_are_what_was_asked_and_labels_sit_on_the_objects() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig {
        families: vec![Family::Bottles],
        side_share: 1.0,
        side_elevations_deg: vec![22.5],
        ..SynthConfig::default()
    };
    for i in 0..3 {
        let made = synthesize(&config, &camera, 5, i);
        assert_eq!(made.family, Family::Bottles);
        assert_eq!(made.elevation_deg, 22.5);
        let s = &made.sample;
        assert!(s.objects.iter().all(|o| o.kind == "bottle"));
        let mask = s.mask.as_ref().unwrap();
        assert!(mask.iter().any(|&m| m > 0), "sample {i} sees no bottle");
        // The label rectangle of each object is centred on it.
        for r in s.rects.iter() {
            let p = r.y.round() as usize * s.width + r.x.round() as usize;
            assert!(mask[p] > 0, "rectangle {r:?} off the objects");
        }
        // A side view sees the far background: no depth there, and none in the ideal depth.
        let ideal = s.ideal_depth.as_ref().unwrap();
        assert!(ideal.contains(&0.0) && ideal.iter().any(|&d| d > 0.0));
    }
}

#[test]
fn the_judge_holds_most_household_labels_seen_from_above() {
    // A check of the labelling rule, not of the network: boxes, cylinders and balls grasped at
    // the centre across the shortest line mostly hold.
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig { families: vec![Family::Household], side_share: 0.0, ..SynthConfig::default() };
    let made: Vec<_> = (0..12).map(|i| synthesize(&config, &camera, 3, i)).collect();
    let checks: Vec<_> = made.iter().flat_map(|m| m.checks.iter()).collect();
    let held = checks.iter().filter(|c| c.holds).count();
    assert!(checks.len() >= 12, "{} labels", checks.len());
    assert!(held * 2 > checks.len(), "only {held} of {} household labels hold", checks.len());
    // A failure says why.
    assert!(checks.iter().filter(|c| !c.holds).all(|c| !c.reason.is_empty()));
}

#[test]
fn bottles_from_above_hold_by_the_labels_on_what_the_fingers_reach_not_by_the_papers() {
    // From above the paper's rule grasps a bottle across its body, whose centre is the cap the
    // palm meets; the labels on what the fingers reach grasp the neck.
    use ugrasp_data::{finger_reach_m, label_objects_within_reach};
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig { families: vec![Family::Bottles], side_share: 0.0, ..SynthConfig::default() };
    let made: Vec<_> = (0..12).map(|i| synthesize(&config, &camera, 3, i)).collect();
    let checks: Vec<_> = made.iter().flat_map(|m| m.checks.iter()).collect();
    let paper = checks.iter().filter(|c| c.holds).count();
    let reach = checks.iter().filter(|c| c.reach_holds == Some(true)).count();
    eprintln!("bottles from above: the paper's labels {paper}, the reach labels {reach} of {}", checks.len());
    assert!(checks.len() >= 12, "{} labels", checks.len());
    assert!(reach * 4 >= checks.len() * 3, "only {reach} of {} reach labels hold", checks.len());
    assert!(reach >= 2 * paper.max(1), "reach {reach} against the paper's {paper}");
    assert!(checks.iter().all(|c| c.reach_reason.as_ref().is_some_and(|r| !r.is_empty())), "each says why");
    // Each reach label that held is a truth rectangle, recorded as held.
    for m in &made {
        let s = &m.sample;
        let labels = label_objects_within_reach(
            s.mask.as_ref().unwrap(),
            s.ideal_depth.as_ref().unwrap(),
            s.width,
            s.height,
            finger_reach_m(),
            config.min_area_px,
        );
        for l in &labels {
            let name = &s.objects.iter().find(|o| o.index == l.index).unwrap().name;
            let c = m.checks.iter().find(|c| &c.object == name).unwrap();
            let at = s.rects.iter().position(|r| *r == l.rect());
            assert_eq!(
                at.map(|k| s.rect_held.as_ref().unwrap()[k]),
                c.reach_holds.filter(|&h| h),
                "{}: {}",
                s.name,
                c.object
            );
        }
    }
}

#[test]
fn round_objects_get_truth_at_every_angle_through_their_centre_and_the_scenes_stay_the_same() {
    use ugrasp_data::{angle_difference, label_objects};
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let swept = SynthConfig { families: vec![Family::Household], side_share: 0.0, ..SynthConfig::default() };
    let unswept = SynthConfig { angles_through_centre: 0, ..swept.clone() };
    let (mut round_objects, mut added) = (0, 0);
    for i in 0..8 {
        let (a, b) = (synthesize(&swept, &camera, 3, i), synthesize(&unswept, &camera, 3, i));
        // The sweep draws no random number: the same scene, only more truth.
        assert!(a.sample.color == b.sample.color && a.sample.mask == b.sample.mask, "sample {i} changed");
        assert!(b.sample.rects.iter().all(|r| a.sample.rects.contains(r)), "sample {i}: earlier truth changed");
        added += a.sample.rects.len() - b.sample.rects.len();
        let s = &a.sample;
        for l in label_objects(s.mask.as_ref().unwrap(), s.width, s.height, swept.min_area_px) {
            if l.elongation() > 0.05 {
                continue;
            }
            round_objects += 1;
            // Distinct angles among the rectangles centred on this object's label.
            let mut angles: Vec<f64> = s
                .rects
                .iter()
                .filter(|r| (r.x - l.centre[0]).hypot(r.y - l.centre[1]) < 3.0)
                .map(|r| r.angle)
                .collect();
            angles.sort_by(f64::total_cmp);
            angles.dedup_by(|x, y| angle_difference(*x, *y) < 5f64.to_radians());
            assert!(
                angles.len() >= 6,
                "sample {i}, a round object held at its label: truth at {} angles",
                angles.len()
            );
        }
    }
    assert!(round_objects > 0, "no round object in 8 household scenes");
    assert!(added >= 8 * 6, "the sweep added {added} rectangles over 8 scenes");
}

#[test]
fn a_bottles_neck_from_above_gets_truth_at_several_angles_across_the_neck() {
    // The neck seen from above is a disc, its reach label's direction an accident of the pixels:
    // the sweep through that label's centre adds the lines across the neck that the judge holds.
    use ugrasp_data::{angle_difference, finger_reach_m, label_objects, label_objects_within_reach};
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let swept = SynthConfig { families: vec![Family::Bottles], side_share: 0.0, ..SynthConfig::default() };
    let unswept = SynthConfig { angles_through_centre: 0, ..swept.clone() };
    let (mut necks, mut bottles, mut most) = (0, 0, 0);
    for i in 0..6 {
        let (a, b) = (synthesize(&swept, &camera, 3, i), synthesize(&unswept, &camera, 3, i));
        assert!(a.sample.color == b.sample.color && a.sample.mask == b.sample.mask, "sample {i} changed");
        let s = &a.sample;
        let (mask, ideal) = (s.mask.as_ref().unwrap(), s.ideal_depth.as_ref().unwrap());
        let held = s.rect_held.as_ref().unwrap();
        let bodies = label_objects(mask, s.width, s.height, swept.min_area_px);
        for r in label_objects_within_reach(mask, ideal, s.width, s.height, finger_reach_m(), swept.min_area_px) {
            let body = bodies.iter().find(|l| l.index == r.index).unwrap();
            let through: Vec<_> = s
                .rects
                .iter()
                .zip(held)
                .filter(|(t, _)| (t.x - r.centre[0]).hypot(t.y - r.centre[1]) < 3.0 && !b.sample.rects.contains(t))
                .collect();
            // What the sweep added there: kept only where the judge held it, and across the neck,
            // not the body (whose own sweep through the same centre, the cap, was there before).
            assert!(through.iter().all(|(_, &h)| h), "sample {i}: a line through the neck's centre that failed");
            assert!(
                through.iter().all(|(t, _)| t.width < 0.8 * body.width_px),
                "sample {i}: a line through the neck as wide as the body ({} px)",
                body.width_px
            );
            let mut angles: Vec<f64> = through.iter().map(|(t, _)| t.angle).collect();
            angles.sort_by(f64::total_cmp);
            angles.dedup_by(|x, y| angle_difference(*x, *y) < 5f64.to_radians());
            most = most.max(angles.len());
            bottles += 1;
            necks += usize::from(!angles.is_empty());
        }
    }
    // Where no neighbour stands in the fingers' way, a neck holds at most of the twelve angles.
    assert!(most >= 8, "no bottle held across its neck at more than {most} angles");
    assert!(necks * 4 >= bottles * 3, "the sweep added lines across the neck to {necks} of {bottles} bottles");
}

#[test]
fn a_datasets_index_makes_its_scenes_again_for_the_judge() {
    use ugrasp_data::folder::FolderDataset;
    use ugrasp_data::label_objects;
    use ugrasp_robot::ImageGrasp;
    use ugrasp_sim::render_lit;
    use ugrasp_sim::synth::SynthSource;
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig { side_share: 0.5, ..SynthConfig::default() };
    let dir = tempfile::tempdir().unwrap();
    generate(&config, &camera, 3, 21, dir.path(), 2, &|_| {}).unwrap();
    let folder = FolderDataset::open(dir.path()).unwrap();
    let source = SynthSource::from_index(folder.index()).unwrap();
    assert_eq!((source.seed, &source.config), (21, &config));
    let dataset = ugrasp_data::open(dir.path()).unwrap();
    let (mut label_verdicts, mut rect_verdicts) = (0, [0usize; 2]);
    for i in 0..3 {
        let sample = dataset.load(i).unwrap();
        let view = source.view(&sample.name).unwrap();
        // The scene and view behind the files: rendered again, the same mask.
        let again = render_lit(&view.scene, &camera, &view.base_t_camera, &view.look.lighting, 1);
        assert!(Some(&again.mask) == sample.mask.as_ref(), "sample {}: another scene", sample.name);
        // The judge says of each label grasp what the generator wrote (its ideal depth).
        let info = folder.info(&sample.name).unwrap().unwrap();
        let checks = info.extra["label_checks"].as_array().unwrap();
        let ideal = sample.ideal_depth.as_ref().unwrap();
        for (label, check) in
            label_objects(sample.mask.as_ref().unwrap(), sample.width, sample.height, config.min_area_px)
                .iter()
                .zip(checks)
        {
            let (u, v) = (label.centre[0].round() as usize, label.centre[1].round() as usize);
            let z = f64::from(ideal[v * sample.width + u]);
            let g = ImageGrasp {
                u: label.centre[0],
                v: label.centre[1],
                depth_m: z,
                angle: label.angle,
                width_m: label.width_px * z / camera.fx,
            };
            let j = view.judge(&g);
            assert_eq!(j.held.is_some(), check["holds"].as_bool().unwrap(), "{}: {}", sample.name, j.reason);
            assert_eq!(j.reason, check["reason"].as_str().unwrap());
            label_verdicts += 1;
        }
        // Each rectangle's recorded trial is the judge's verdict on it (what `--labels held`
        // trains on); the label's own is the label check's.
        let held = sample.rect_held.as_ref().expect("the generator records every rectangle's trial");
        assert_eq!(held.len(), sample.rects.len());
        for (r, &h) in sample.rects.iter().zip(held) {
            let (u, v) = (r.x.round() as usize, r.y.round() as usize);
            let z = f64::from(ideal[v.min(sample.height - 1) * sample.width + u.min(sample.width - 1)]);
            let g = ImageGrasp { u: r.x, v: r.y, depth_m: z, angle: r.angle, width_m: r.width * z / camera.fx };
            let holds = z > 0.0 && view.judge(&g).held.is_some();
            assert_eq!(holds, h, "{}: rectangle {r:?}", sample.name);
            rect_verdicts[usize::from(h)] += 1;
        }
    }
    assert!(label_verdicts >= 3, "{label_verdicts} labels");
    assert!(rect_verdicts[0] > 0 && rect_verdicts[1] > 0, "held and failed rectangles: {rect_verdicts:?}");
    // A name the generator does not give has no scene; an index without the generator none.
    assert!(source.view("extra").is_none() && source.view("1").is_none());
    let other = ugrasp_data::folder::DatasetIndex::new(3, 1e-4);
    let err = SynthSource::from_index(&other).unwrap_err();
    assert!(err.contains("dataset.json") && err.contains("ugrasp synth"), "{err}");
}

#[test]
fn a_run_stopped_before_its_index_is_cleared_by_the_next() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let config = SynthConfig { objects: [1, 1], ..SynthConfig::default() };
    let dir = tempfile::tempdir().unwrap();
    generate(&config, &camera, 2, 3, dir.path(), 1, &|_| {}).unwrap();
    // As if stopped before the index: sample files alone.
    std::fs::remove_file(dir.path().join("dataset.json")).unwrap();
    generate(&config, &camera, 1, 3, dir.path(), 1, &|_| {}).unwrap();
    let names = files(dir.path());
    assert_eq!(names.len(), 5 + 1, "one sample's files and the index: {:?}", names.keys().collect::<Vec<_>>());
    // Anything else in the folder still stops it.
    std::fs::remove_file(dir.path().join("dataset.json")).unwrap();
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let e = generate(&config, &camera, 1, 3, dir.path(), 1, &|_| {}).unwrap_err();
    assert!(e.contains("not empty and not a dataset"), "{e}");
    assert!(dir.path().join("notes.txt").is_file());
}
