//! Every reader on a fixture the test writes in its format, each with a damaged sample that is
//! skipped with its file and reason; the angle conventions of Cornell and Jacquard round-trip.

use std::path::Path;

use std::sync::Arc;
use ugrasp_data::folder::{write_index, write_sample, DatasetIndex};
use ugrasp_data::jacquard::grasp_line;
use ugrasp_data::{angle_difference, codec, open, Dataset, GraspRect, Joined, ObjectInfo, Sample};

const W: usize = 64;
const H: usize = 48;

/// A sample with a 20×12 object at (20…39, 18…29) at 0.5 m on a table at 0.6 m.
fn fixture_sample(name: &str) -> Sample {
    let on_object = |x: usize, y: usize| (20..40).contains(&x) && (18..30).contains(&y);
    let mut color = Vec::new();
    let mut depth = Vec::new();
    let mut mask = Vec::new();
    for y in 0..H {
        for x in 0..W {
            let o = on_object(x, y);
            color.extend_from_slice(if o { &[200, 30, 30] } else { &[90, 90, 90] });
            depth.push(if x == 0 {
                0.0
            } else if o {
                0.5
            } else {
                0.6
            });
            mask.push(u8::from(o));
        }
    }
    Sample {
        name: name.into(),
        width: W,
        height: H,
        color,
        depth: depth.clone(),
        mask: Some(mask),
        camera: Some(ugrasp_robot::Camera {
            width: W as u32,
            height: H as u32,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
            min_depth_m: 0.2,
            max_depth_m: 1.5,
        }),
        rects: vec![GraspRect { x: 29.5, y: 23.5, angle: 1.2, width: 14.0, jaw: 7.0 }],
        rect_held: Some(vec![true]),
        ideal_depth: Some(depth.iter().map(|d| if *d == 0.0 { 0.6 } else { *d }).collect()),
        objects: vec![ObjectInfo { index: 1, name: "box_1".into(), kind: "box".into(), family: None }],
        group: Some("scene-a".into()),
    }
}

#[test]
fn our_folder_format_reads_back_what_was_written_and_skips_damaged_samples() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let unit = 0.0001;
    let good = fixture_sample("000000");
    write_sample(root, &good, unit, serde_json::Value::Null).unwrap();
    write_sample(root, &fixture_sample("000001"), unit, serde_json::Value::Null).unwrap();
    write_sample(root, &fixture_sample("000002"), unit, serde_json::Value::Null).unwrap();
    // Damage: a corrupt color PNG, and a mask of another size.
    std::fs::write(root.join("000001_color.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    codec::write_gray8(&root.join("000002_mask.png"), 10, 10, &[0; 100]).unwrap();
    let index = DatasetIndex::new(3, unit);
    write_index(root, &index).unwrap();

    let dataset = open(root).unwrap();
    assert_eq!((dataset.format(), dataset.len()), ("ugrasp", 3));
    assert_eq!(dataset.group(0).as_deref(), Some("scene-a"));
    let back = dataset.load(0).unwrap();
    assert_eq!((back.width, back.height), (W, H));
    assert_eq!(back.color, good.color);
    assert_eq!(back.mask, good.mask);
    for (a, b) in back.depth.iter().zip(&good.depth) {
        assert!((a - b).abs() <= unit as f32, "depth {a} read back for {b}");
    }
    assert_eq!(back.depth[0], 0.0, "missing depth stays missing");
    assert_eq!(back.camera, good.camera);
    assert_eq!(back.rects, good.rects);
    assert_eq!(back.rect_held, good.rect_held);
    assert_eq!(back.objects, good.objects);
    assert!(back.ideal_depth.is_some());

    let corrupt = dataset.load(1).unwrap_err();
    assert!(corrupt.file.ends_with("000001_color.png"), "{corrupt}");
    assert!(corrupt.reason.contains("not a readable image"), "{corrupt}");
    let sized = dataset.load(2).unwrap_err();
    assert!(sized.file.ends_with("000002_mask.png"), "{sized}");
    assert!(sized.reason.contains("10×10") && sized.reason.contains("64×48"), "{sized}");
    // Float TIFF depth in metres is read as well as 16-bit PNG.
    std::fs::remove_file(root.join("000000_depth.png")).unwrap();
    codec::write_tiff_f32(&root.join("000000_depth.tiff"), W, H, &good.depth).unwrap();
    assert_eq!(open(root).unwrap().load(0).unwrap().depth, good.depth);
}

fn write_cornell_sample(folder: &Path, number: &str, rects: &str) {
    let s = fixture_sample("x");
    codec::write_rgb8(&folder.join(format!("pcd{number}r.png")), W, H, &s.color).unwrap();
    // The point cloud: mm, one point per pixel with depth, its pixel in `index`.
    let mut pcd = String::from("# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\n");
    pcd.push_str("TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH 253674\nHEIGHT 1\nPOINTS 3071\nDATA ascii\n");
    for (i, &d) in s.depth.iter().enumerate() {
        if d > 0.0 {
            // A point 30 mm to the side: the depth is the norm.
            let z = ((f64::from(d) * 1000.0).powi(2) - 900.0).sqrt();
            pcd.push_str(&format!("30 0 {z} 4.2108e+06 {i}\n"));
        }
    }
    std::fs::write(folder.join(format!("pcd{number}.txt")), pcd).unwrap();
    std::fs::write(folder.join(format!("pcd{number}cpos.txt")), rects).unwrap();
    std::fs::write(folder.join(format!("pcd{number}cneg.txt")), "").unwrap();
}

#[test]
fn cornell_reads_clouds_rectangles_and_masks_from_backgrounds() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let folder = root.join("01");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::create_dir_all(root.join("backgrounds")).unwrap();
    // Two rectangles, the second with a NaN line (as some Cornell files have): left out.
    let rects = "22 20\n38 20\n38 28\n22 28\nNaN NaN\n30 20\n30 28\nNaN NaN\n";
    write_cornell_sample(&folder, "0100", rects);
    write_cornell_sample(&folder, "0101", rects);
    std::fs::write(folder.join("pcd0101r.png"), b"garbage").unwrap();
    let background: Vec<u8> = std::iter::repeat_n([90u8, 90, 90], W * H).flatten().collect();
    codec::write_rgb8(&root.join("backgrounds/pcdb_0002.png"), W, H, &background).unwrap();
    std::fs::write(root.join("backgroundMapping.txt"), "pcd0100r.png pcdb_0002.png\npcd0101r.png pcdb_0002.png\n")
        .unwrap();
    std::fs::write(root.join("z.txt"), "0100 7 mug\n0101 7 mug\n").unwrap();

    let dataset = open(root).unwrap();
    assert_eq!((dataset.format(), dataset.len()), ("cornell", 2));
    assert_eq!(dataset.sample_name(0), "01/pcd0100");
    assert_eq!(dataset.group(0).as_deref(), Some("7"));
    let s = dataset.load(0).unwrap();
    let truth = fixture_sample("x");
    for (a, b) in s.depth.iter().zip(&truth.depth) {
        assert!((a - b).abs() < 1e-4, "depth {a} for {b}");
    }
    assert_eq!(s.rects.len(), 1, "the NaN rectangle is left out");
    let r = s.rects[0];
    // p0→p1 is the opening edge: horizontal, 16 px; jaw 8 px; centre (30, 24).
    assert!((r.width - 16.0).abs() < 1e-9 && (r.jaw - 8.0).abs() < 1e-9 && r.angle.abs() < 1e-9);
    assert!((r.x - 30.0).abs() < 1e-9 && (r.y - 24.0).abs() < 1e-9);
    assert_eq!(s.mask.as_ref(), truth.mask.as_ref(), "the mask is what differs from the background");
    let bad = dataset.load(1).unwrap_err();
    assert!(bad.file.ends_with("01/pcd0101r.png"), "{bad}");
}

#[test]
fn joined_datasets_read_as_one_in_order_with_names_that_stay_unique() {
    let dir = tempfile::tempdir().unwrap();
    let ours = dir.path().join("ours");
    std::fs::create_dir_all(&ours).unwrap();
    for name in ["000000", "000001"] {
        write_sample(&ours, &fixture_sample(name), 0.0001, serde_json::Value::Null).unwrap();
    }
    write_index(&ours, &DatasetIndex::new(2, 0.0001)).unwrap();
    let cornell = dir.path().join("cornell");
    std::fs::create_dir_all(cornell.join("01")).unwrap();
    write_cornell_sample(&cornell.join("01"), "0100", "22 20\n38 20\n38 28\n22 28\n");
    write_cornell_sample(&cornell.join("01"), "0101", "22 20\n38 20\n38 28\n22 28\n");
    std::fs::write(cornell.join("01/pcd0101r.png"), b"garbage").unwrap();
    std::fs::write(cornell.join("z.txt"), "0100 7 mug\n0101 7 mug\n").unwrap();
    let parts: Vec<Arc<dyn Dataset>> = vec![Arc::from(open(&ours).unwrap()), Arc::from(open(&cornell).unwrap())];
    let joined = Joined::new(parts);

    assert_eq!((joined.len(), joined.format(), joined.root()), (4, "ugrasp", ours.as_path()));
    let names: Vec<String> = (0..4).map(|i| joined.sample_name(i)).collect();
    assert_eq!(names[..2], ["000000", "000001"], "the first dataset's names are its own");
    assert_eq!(names[2], format!("{}/01/pcd0100", cornell.display()), "a later one's name its folder");
    assert_eq!(joined.group(0).as_deref(), Some("scene-a"));
    assert_eq!(joined.group(2), Some(format!("{}/7", cornell.display())), "a later one's groups its folder's");
    // Sample 2 is the Cornell folder's first (one rectangle of 16 px), sample 3 its damaged one.
    assert_eq!(joined.load(0).unwrap().rects, fixture_sample("000000").rects);
    assert_eq!(joined.load(2).unwrap().rects.len(), 1);
    assert!((joined.load(2).unwrap().rects[0].width - 16.0).abs() < 1e-9);
    let bad = joined.load(3).unwrap_err();
    assert!(bad.file.ends_with("01/pcd0101r.png"), "{bad}");
}

#[test]
fn jacquard_reads_its_files_and_mirrors_the_angle() {
    let dir = tempfile::tempdir().unwrap();
    let object = dir.path().join("1a2b3c");
    std::fs::create_dir_all(&object).unwrap();
    let s = fixture_sample("x");
    let truth = GraspRect { x: 30.0, y: 24.0, angle: 0.5, width: 18.0, jaw: 6.0 };
    for k in 0..2 {
        let prefix = object.join(format!("{k}_1a2b3c_"));
        let file = |suffix: &str| {
            let mut p = prefix.clone().into_os_string();
            p.push(suffix);
            std::path::PathBuf::from(p)
        };
        codec::write_rgb8(&file("RGB.png"), W, H, &s.color).unwrap();
        codec::write_tiff_f32(&file("perfect_depth.tiff"), W, H, s.ideal_depth.as_ref().unwrap()).unwrap();
        codec::write_tiff_f32(&file("stereo_depth.tiff"), W, H, &s.depth).unwrap();
        let mask: Vec<u8> = s.mask.as_ref().unwrap().iter().map(|&m| m * 255).collect();
        if k == 0 {
            codec::write_gray8(&file("mask.png"), W, H, &mask).unwrap();
        } else {
            codec::write_gray8(&file("mask.png"), W / 2, H, &mask[..W * H / 2]).unwrap();
        }
        std::fs::write(file("grasps.txt"), format!("{}\n", grasp_line(&truth))).unwrap();
    }
    let dataset = open(dir.path()).unwrap();
    assert_eq!((dataset.format(), dataset.len()), ("jacquard", 2));
    assert_eq!(dataset.group(0).as_deref(), Some("1a2b3c"));
    let sample = dataset.load(0).unwrap();
    assert_eq!(sample.mask, s.mask);
    assert_eq!(sample.depth, s.depth);
    assert_eq!(sample.ideal_depth, s.ideal_depth);
    let r = sample.rects[0];
    assert_eq!(sample.rect_held, Some(vec![true; sample.rects.len()]), "Jacquard's grasps held in its trials");
    assert!(angle_difference(r.angle, truth.angle) < 1e-4 && (r.width - 18.0).abs() < 1e-3);
    // Jacquard's θ is clockwise as seen: our 0.5 rad is written as −28.648°.
    assert!(grasp_line(&truth).contains(";-28.648;"), "{}", grasp_line(&truth));
    let bad = dataset.load(1).unwrap_err();
    assert!(bad.file.to_string_lossy().ends_with("1_1a2b3c_mask.png") && bad.reason.contains("32×48"), "{bad}");
}

#[test]
fn cornell_corners_give_the_anticlockwise_angle() {
    // An opening edge from (10, 20) to (20, 10): up and to the right on screen, +45°.
    let r = GraspRect::from_corners(&[[10.0, 20.0], [20.0, 10.0], [25.0, 15.0], [15.0, 25.0]]).unwrap();
    assert!((r.angle - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    let back = GraspRect::from_corners(&r.corners()).unwrap();
    assert!(angle_difference(back.angle, r.angle) < 1e-12 && (back.width - r.width).abs() < 1e-12);
}
