//! Feeding training: perception's preprocessing, augmentation that keeps the labels on their
//! objects, the seeded split, and the prefetching loader that skips bad samples.

use std::sync::Arc;

use ugrasp_data::folder::{write_index, write_sample, DatasetIndex};
use ugrasp_data::training::{batches, split, training_sample};
use ugrasp_data::{angle_difference, label_objects, open, Augment, LabelRule, LoaderConfig, Sample, SplitBy};
use ugrasp_model::{prepare, resize_nearest, CropResize, Frame};
use ugrasp_robot::SplitMix;

const W: usize = 200;
const H: usize = 150;

/// A bar (70 × 24 px, turned 25°) and a disc on a table, with a depth hole.
fn scene_sample(name: &str) -> Sample {
    let turn = 25f64.to_radians();
    let (ux, uy) = (turn.cos(), -turn.sin());
    let mut color = Vec::new();
    let mut depth = Vec::new();
    let mut mask = Vec::new();
    for y in 0..H {
        for x in 0..W {
            let (dx, dy) = (x as f64 - 80.0, y as f64 - 70.0);
            let bar = (dx * ux + dy * uy).abs() <= 35.0 && (-dx * uy + dy * ux).abs() <= 12.0;
            let disc = (x as f64 - 150.0).hypot(y as f64 - 90.0) <= 15.0;
            let m = if bar {
                1
            } else if disc {
                2
            } else {
                0
            };
            mask.push(m);
            color.extend_from_slice(match m {
                1 => &[200, 40, 40],
                2 => &[40, 40, 200],
                _ => &[120, 110, 100],
            });
            let hole = (10..20).contains(&x) && (10..20).contains(&y);
            depth.push(if hole {
                0.0
            } else if m > 0 {
                0.52
            } else {
                0.55 + 0.0002 * y as f32
            });
        }
    }
    Sample {
        name: name.into(),
        width: W,
        height: H,
        color,
        depth: depth.clone(),
        mask: Some(mask),
        camera: None,
        rects: Vec::new(),
        rect_held: None,
        ideal_depth: None,
        objects: Vec::new(),
        group: None,
    }
}

#[test]
fn without_augmentation_the_input_is_perceptions_own() {
    let s = scene_sample("a");
    let crop = CropResize::centered(W, H, 96);
    let t = training_sample(&s, &crop, 150.0, 10, LabelRule::Paper).unwrap();
    let p = prepare(&Frame { width: W, height: H, rgb: &s.color, depth: &s.depth }, 96).unwrap();
    assert_eq!(t.input.rgb, p.rgb);
    assert_eq!(t.input.depth, p.depth);
    assert_eq!(t.input.valid, p.valid);
    // The depth target: raw depth scaled like the input, known where the raw depth was.
    let (lo, hi) = p.depth_range;
    let i = 48 * 96 + 60;
    assert_eq!(t.targets.depth_valid[i], 1.0);
    assert!((t.targets.depth[i] - p.depth[i]).abs() < 1e-3, "{} vs {}", t.targets.depth[i], p.depth[i]);
    assert!(hi > lo);
    assert_eq!(t.targets.windows.len(), 2);
}

#[test]
fn held_labels_take_per_object_the_held_grasp_nearest_its_label_and_none_where_none_held() {
    use ugrasp_data::training::sample_windows;
    use ugrasp_data::GraspRect;
    let mut s = scene_sample("a");
    let across = (25f64 + 90.0).to_radians() - std::f64::consts::PI;
    // On the bar: across at its centre (the paper's label), across 16.6 px along it, along it at
    // its centre; on the disc, one across its centre.
    s.rects = vec![
        GraspRect::from_grasp(80.0, 70.0, across, 26.0),
        GraspRect::from_grasp(95.0, 63.0, across, 26.0),
        GraspRect::from_grasp(80.0, 70.0, 25f64.to_radians(), 72.0),
        GraspRect::from_grasp(150.0, 90.0, 0.0, 30.0),
        // Off every object: never a window.
        GraspRect::from_grasp(20.0, 130.0, 0.0, 20.0),
    ];
    let paper = sample_windows(&s, 10, LabelRule::Paper).unwrap();
    assert_eq!(paper.len(), 2, "the paper's rule: one window per object");
    let err = sample_windows(&s, 10, LabelRule::Held).unwrap_err();
    assert!(err.contains("rect_held") && err.contains("--labels paper"), "{err}");
    let bar = *paper.iter().find(|p| (p.x - 80.0).abs() < 3.0).unwrap();
    let held_windows = |held: [bool; 5]| {
        let mut s = s.clone();
        s.rect_held = Some(held.to_vec());
        sample_windows(&s, 10, LabelRule::Held).unwrap()
    };
    let is = |w: &ugrasp_data::Window, r: &GraspRect| (w.x, w.y, w.angle, w.length) == (r.x, r.y, r.angle, r.width);

    // The label held: it is the bar's window (nearest, then by angle); nothing held on the disc.
    let w = held_windows([true, true, true, false, true]);
    assert_eq!(w.len(), 1);
    assert!(is(&w[0], &s.rects[0]), "{w:?}");
    assert_eq!(w[0].elongation, bar.elongation, "the object's angle weight");
    // The label failed: the held grasp nearest it on the same object, whatever its angle.
    let w = held_windows([false, true, true, true, true]);
    assert_eq!(w.len(), 2);
    assert!(is(&w[0], &s.rects[2]) || is(&w[1], &s.rects[2]), "{w:?}");
    assert!(w.iter().any(|w| is(w, &s.rects[3])), "the disc's: {w:?}");
    let w = held_windows([false, true, false, false, true]);
    assert_eq!(w.len(), 1);
    assert!(is(&w[0], &s.rects[1]), "{w:?}");

    // In the targets: Q on the held grasp, none on the disc, which stays an object.
    let mut s = s.clone();
    s.rect_held = Some(vec![false, true, false, false, true]);
    let crop = CropResize::centered(W, H, 96);
    let t = training_sample(&s, &crop, 150.0, 10, LabelRule::Held).unwrap();
    let index = |x: f64, y: f64| {
        let (u, v) = crop.to_input(x, y);
        v.round() as usize * 96 + u.round() as usize
    };
    assert_eq!(t.targets.q[index(95.0, 63.0)], 1.0, "the held grasp is the window");
    assert_eq!(t.targets.q[index(80.0, 70.0)], 0.0, "the failed label is not");
    assert_eq!(t.targets.q[index(150.0, 90.0)], 0.0, "nor the disc, where nothing held");
    assert_eq!(t.targets.mask[index(150.0, 90.0)], 1.0, "which the background module still learns");
    // A verdict count that does not match the rectangles is a bad sample, named.
    s.rect_held = Some(vec![true]);
    let err = s.check().unwrap_err();
    assert!(err.contains("rect_held") && err.contains("5 grasp rectangles"), "{err}");
}

#[test]
fn the_overlay_draws_a_failed_rectangle_apart_from_the_held_ones() {
    use ugrasp_data::{overlay, GraspRect};
    let mut s = scene_sample("a");
    // One rectangle on the table at the top left, one at the bottom right; the second failed.
    s.rects = vec![GraspRect::from_grasp(30.0, 30.0, 0.0, 20.0), GraspRect::from_grasp(170.0, 130.0, 0.0, 20.0)];
    s.rect_held = Some(vec![true, false]);
    let px = overlay::draw(&s, &[]);
    let at = |x: usize, y: usize| [px[(y * W + x) * 3], px[(y * W + x) * 3 + 1], px[(y * W + x) * 3 + 2]];
    // The left edge of each (centre − opening/2, centre row).
    assert_eq!(at(20, 30), [0, 230, 230], "held: cyan");
    assert_eq!(at(160, 130), [210, 60, 210], "failed: magenta");
    s.rect_held = None;
    assert_eq!(overlay::draw(&s, &[])[(130 * W + 160) * 3..(130 * W + 160) * 3 + 3], [0, 230, 230], "no trials: cyan");
}

#[test]
fn rotation_and_zoom_keep_each_label_on_its_object_and_turn_its_angle() {
    let s = scene_sample("a");
    let mask = s.mask.as_ref().unwrap();
    let augment = Augment::default();
    let mut rng = SplitMix(7);
    let mut seen = 0;
    for _ in 0..12 {
        let crop = augment.crop(W, H, 128, &mut rng);
        let t = training_sample(&s, &crop, 150.0, 10, LabelRule::Paper).unwrap();
        // The labels of the warped mask itself, to compare with the mapped ones.
        let warped = resize_nearest(mask, W, H, &crop, 0);
        let relabelled = label_objects(&warped, 128, 128, 10);
        for w in &t.targets.windows {
            let (x, y) = (w.x.round(), w.y.round());
            if !(0.0..128.0).contains(&x) || !(0.0..128.0).contains(&y) {
                continue; // turned out of the crop
            }
            let i = y as usize * 128 + x as usize;
            assert_eq!(t.targets.mask[i], 1.0, "window centre ({x}, {y}) off the object, crop {crop:?}");
            assert_eq!(t.targets.q[i], 1.0);
            seen += 1;
            // The bar's mapped label agrees with labelling the turned image (its angle is
            // well-defined; a disc's is not).
            if let Some(bar) = relabelled.iter().find(|l| l.index == warped[i] && l.index == 1) {
                // Across the bar: its long side at 25°, turned with the crop.
                let truth = (25f64 + 90.0).to_radians() + crop.angle;
                let mapped = angle_difference(w.angle, truth).to_degrees();
                assert!(
                    mapped < 1.5,
                    "mapped angle {:.1}°, the bar's {:.1}°",
                    w.angle.to_degrees(),
                    truth.to_degrees()
                );
                assert!(
                    (w.length - 24.0 * crop.scale()).abs() < 1.5,
                    "mapped width {} at scale {}",
                    w.length,
                    crop.scale()
                );
                // Labelling the turned (jaggier, smaller) mask agrees to a few degrees: a wrong
                // sense of turn would be off by twice the crop's angle.
                let da = angle_difference(bar.angle, w.angle).to_degrees();
                assert!(da < 8.0, "bar angle {:.1}° vs mapped {:.1}°", bar.angle.to_degrees(), w.angle.to_degrees());
                assert!((bar.width_px - w.length).abs() < 2.0, "bar width {} vs mapped {}", bar.width_px, w.length);
            }
        }
    }
    assert!(seen >= 20, "only {seen} windows stayed in the crops");
}

fn write_dataset(root: &std::path::Path, n: usize, broken: usize) {
    for k in 0..n {
        let mut s = scene_sample(&format!("{k:06}"));
        s.group = Some(format!("object-{}", k % 5));
        write_sample(root, &s, 0.0001, serde_json::Value::Null).unwrap();
    }
    std::fs::write(root.join(format!("{broken:06}_depth.png")), b"broken").unwrap();
    let index = DatasetIndex::new(n, 0.0001);
    write_index(root, &index).unwrap();
}

#[test]
fn the_split_is_seeded_and_object_wise_keeps_objects_apart() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 20, 3);
    let dataset = open(dir.path()).unwrap();
    let a = split(dataset.as_ref(), 0.8, SplitBy::Image, 1);
    assert_eq!((a.train.len(), a.val.len()), (16, 4));
    assert_eq!(a, split(dataset.as_ref(), 0.8, SplitBy::Image, 1));
    assert_ne!(a.val, split(dataset.as_ref(), 0.8, SplitBy::Image, 2).val);
    let o = split(dataset.as_ref(), 0.8, SplitBy::Object, 1);
    assert_eq!(o.by, SplitBy::Object);
    let group = |i: &usize| dataset.group(*i).unwrap();
    let train_groups: std::collections::BTreeSet<String> = o.train.iter().map(group).collect();
    assert!(o.val.iter().all(|i| !train_groups.contains(&group(i))), "an object in both parts");
    assert_eq!((train_groups.len(), o.train.len() + o.val.len()), (4, 20));
}

#[test]
fn the_loader_prefetches_every_sample_once_per_epoch_and_skips_bad_ones_with_their_file() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 7, 3);
    let dataset: Arc<dyn ugrasp_data::Dataset> = Arc::from(open(dir.path()).unwrap());
    let config = LoaderConfig { batch: 3, size: 64, workers: 2, seed: 5, ..LoaderConfig::default() };
    let indices: Vec<usize> = (0..7).collect();
    let collect = |epoch: u64| {
        let mut names = Vec::new();
        let mut skipped = Vec::new();
        let mut sizes = Vec::new();
        for b in batches(dataset.clone(), &indices, config, epoch) {
            sizes.push(b.samples.len() + b.skipped.len());
            names.extend(b.samples.iter().map(|s| s.name.clone()));
            skipped.extend(b.skipped);
        }
        (names, skipped, sizes)
    };
    let (names, skipped, sizes) = collect(0);
    assert_eq!(sizes, vec![3, 3, 1]);
    assert_eq!(names.len(), 6);
    assert_eq!(skipped.len(), 1);
    assert!(skipped[0].to_string().contains("000003_depth.png"), "{}", skipped[0]);
    let mut sorted = names.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), 6, "each sample once");
    // Shuffled per epoch, the same way for the same seed and epoch.
    assert_eq!(collect(0).0, names);
    assert_ne!(collect(1).0, names);
}

#[test]
fn reach_labels_need_the_noise_free_depth_and_follow_it() {
    use ugrasp_data::training::sample_windows;
    let mut s = scene_sample("a");
    let err = sample_windows(&s, 10, LabelRule::Reach).unwrap_err();
    assert!(err.contains("ideal_depth") && err.contains("--labels paper"), "{err}");
    // Flat objects (the bar and the disc lie 0.52 m away, all of them): the paper's windows.
    s.ideal_depth = Some(s.depth.clone());
    let paper = sample_windows(&s, 10, LabelRule::Paper).unwrap();
    let reach = sample_windows(&s, 10, LabelRule::Reach).unwrap();
    assert_eq!(reach.len(), paper.len());
    for (r, p) in reach.iter().zip(&paper) {
        assert!((r.x - p.x).hypot(r.y - p.y) < 1.0 && (r.length - p.length).abs() < 1.0, "{r:?} vs {p:?}");
    }
    // The bar's left half 10 cm nearer the camera: its window moves onto that half, across it.
    let depth: Vec<f32> = (0..W * H)
        .map(|i| {
            let (x, m) = (i % W, s.mask.as_ref().unwrap()[i]);
            if m == 1 && x < 80 {
                0.42
            } else {
                s.depth[i]
            }
        })
        .collect();
    s.ideal_depth = Some(depth);
    let reach = sample_windows(&s, 10, LabelRule::Reach).unwrap();
    let bar = reach.iter().find(|w| w.x < 100.0).unwrap();
    assert!(bar.x < 75.0, "on the near half: {bar:?}");
    // Across the bar as the paper's is (its 24 px), through the middle of the near half.
    let bar_paper = paper.iter().find(|w| w.x < 100.0).unwrap();
    assert!(angle_difference(bar.angle, bar_paper.angle) < 0.02 && (bar.length - 24.0).abs() < 1.5, "{bar:?}");
    assert!(bar.elongation < bar_paper.elongation, "half a bar is less elongated: {bar:?}");
}

#[test]
fn paper_or_reach_and_reach_or_paper_take_the_first_label_that_held_in_their_order() {
    use ugrasp_data::training::sample_windows;
    use ugrasp_data::{finger_reach_m, label_objects_within_reach, GraspRect};
    let mut s = scene_sample("a");
    // The bar's left half 10 cm nearer the camera: its reach label lies on that half.
    let near: Vec<f32> =
        (0..W * H).map(|i| if s.mask.as_ref().unwrap()[i] == 1 && i % W < 80 { 0.42 } else { s.depth[i] }).collect();
    s.ideal_depth = Some(near.clone());
    let mask = s.mask.clone().unwrap();
    let paper = label_objects(&mask, W, H, 10);
    let reach = label_objects_within_reach(&mask, &near, W, H, finger_reach_m(), 10);
    let (bar_paper, disc) = (paper[0].rect(), paper[1].rect());
    let bar_reach = reach[0].rect();
    assert!(bar_reach.x + 5.0 < bar_paper.x, "the two rules differ on the bar: {bar_reach:?} {bar_paper:?}");
    // The generator's order: each object's label, then its reach label where that held.
    s.rects = vec![bar_paper, bar_reach, disc];
    let err = sample_windows(&s, 10, LabelRule::PaperOrReach).unwrap_err();
    assert!(err.contains("rect_held") && err.contains("--labels paper"), "{err}");
    let windows_of = |s: &Sample, held: [bool; 3], rule: LabelRule| {
        let mut s = s.clone();
        s.rect_held = Some(held.to_vec());
        let windows = sample_windows(&s, 10, rule).unwrap();
        assert_eq!(windows.len(), 2, "one window per object, whatever held: {windows:?}");
        // The disc's reach label is its paper label drawn again (within the match's 1.5 px).
        let on_disc = (windows[1].x - disc.x).hypot(windows[1].y - disc.y);
        assert!(on_disc <= 1.5, "the disc keeps its label: {windows:?}");
        (windows[0].x, windows[0].y)
    };
    let bar_window = |s: &Sample, held: [bool; 3]| windows_of(s, held, LabelRule::PaperOrReach);
    let (at_paper, at_reach) = ((bar_paper.x, bar_paper.y), (bar_reach.x, bar_reach.y));
    assert_eq!(bar_window(&s, [true, true, true]), at_paper, "the paper's label held: it is the window");
    assert_eq!(bar_window(&s, [false, true, false]), at_reach, "it failed and the reach label held");
    assert_eq!(bar_window(&s, [false, false, false]), at_paper, "neither held: the paper's");
    // Reach first: the reach label wherever it held, else the paper's whether or not that held.
    let reach_first = |held: [bool; 3]| windows_of(&s, held, LabelRule::ReachOrPaper);
    assert_eq!(reach_first([true, true, true]), at_reach, "both held: the reach label");
    assert_eq!(reach_first([true, false, true]), at_paper, "the reach label failed");
    assert_eq!(reach_first([false, false, false]), at_paper, "neither held: the paper's");
    let err = sample_windows(&s, 10, LabelRule::ReachOrPaper).unwrap_err();
    assert!(err.contains("--labels reach-or-paper") && err.contains("rect_held"), "{err}");
    // The dataset's rectangle a pixel off the label drawn here (depth read back in millimetres)
    // is the same grasp; four pixels off is another.
    let mut moved = s.clone();
    moved.rects[1] = GraspRect { x: bar_reach.x + 1.0, ..bar_reach };
    assert_eq!(bar_window(&moved, [false, true, false]), at_reach);
    moved.rects[1] = GraspRect { x: bar_reach.x + 4.0, ..bar_reach };
    assert_eq!(bar_window(&moved, [false, true, false]), at_paper);
}
