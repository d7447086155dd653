//! `ugrasp synth` and `ugrasp label` as a user runs them: a dataset made, a sample damaged, the
//! labels and overlays written, the damaged sample skipped with its file and reason.

use std::process::Command;

#[test]
fn synth_then_label_skips_a_damaged_sample_and_draws_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("synth");
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "3", "--seed", "4", "--out"])
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "synth failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("3 samples") && stdout.contains("label grasps the judge says hold"), "{stdout}");
    std::fs::write(data.join("000001_mask.png"), b"not a png").unwrap();

    let labels = dir.path().join("labels");
    let out =
        Command::new(env!("CARGO_BIN_EXE_ugrasp")).arg("label").arg(&data).arg("--out").arg(&labels).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "label failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("2 samples read, 1 skipped"), "{stdout}");
    assert!(stdout.contains("000001_mask.png"), "the skipped file is named: {stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(labels.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["read"], 2);
    assert_eq!(summary["skipped"].as_array().unwrap().len(), 1);
    for name in ["000000", "000002"] {
        let overlay = labels.join(format!("{name}_overlay.png"));
        let img = ugrasp_data::codec::read_rgb8(&overlay).unwrap();
        let plain = ugrasp_data::codec::read_rgb8(&data.join(format!("{name}_color.png"))).unwrap();
        assert_eq!((img.width, img.height), (640, 480));
        assert_ne!(img.data, plain.data, "{name}: nothing drawn");
    }
    assert!(!labels.join("000001_overlay.png").exists());
    let lines = std::fs::read_to_string(labels.join("labels.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 2);
    // On what the fingers reach: a label per object, each on its object; a sample without the
    // noise-free depth is skipped by name.
    std::fs::remove_file(data.join("000002_ideal_depth.png")).unwrap();
    let reach = dir.path().join("reach");
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .arg("label")
        .arg(&data)
        .args(["--reach", "--out"])
        .arg(&reach)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "label --reach failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("1 samples read, 2 skipped"), "{stdout}");
    assert!(stdout.contains("000002: no noise-free depth"), "{stdout}");
    let labels_of = |text: &str| -> Vec<serde_json::Value> {
        let v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        v["labels"].as_array().unwrap().clone()
    };
    let (paper, reached) =
        (labels_of(&lines), labels_of(&std::fs::read_to_string(reach.join("labels.jsonl")).unwrap()));
    assert_eq!(paper.len(), reached.len(), "one label per object either way");
    // Each on its own object.
    let sample = ugrasp_data::open(&data).unwrap().load(0).unwrap();
    for l in &reached {
        let (u, v) =
            (l["centre"][0].as_f64().unwrap().round() as usize, l["centre"][1].as_f64().unwrap().round() as usize);
        assert_eq!(u64::from(sample.mask.as_ref().unwrap()[v * sample.width + u]), l["index"].as_u64().unwrap(), "{l}");
    }
    // A smaller run into the same folder leaves no stale samples; a folder of other files is refused.
    let out =
        Command::new(env!("CARGO_BIN_EXE_ugrasp")).args(["synth", "--n", "2", "--out"]).arg(&data).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(ugrasp_data::open(&data).unwrap().len(), 2);
    let out =
        Command::new(env!("CARGO_BIN_EXE_ugrasp")).args(["synth", "--n", "1", "--out"]).arg(&labels).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not empty and not a dataset"));
    // Bad arguments are refused with the flag named.
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "1", "--families", "toys", "--out"])
        .arg(dir.path().join("x"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--families"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn synth_draws_a_randomized_world_from_a_file_and_refuses_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let world = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/world/randomized.toml");
    let data = dir.path().join("randomized");
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "4", "--seed", "2", "--world", world, "--out"])
        .arg(&data)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The report counts the factors drawn; the index keeps the ranges, so the scenes can be
    // made again from it.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("depth model:") || stdout.contains("table:"), "{stdout}");
    let index: serde_json::Value = serde_json::from_slice(&std::fs::read(data.join("dataset.json")).unwrap()).unwrap();
    assert!(index["generator"]["config"]["world"]["depth"]["stereo"].is_object(), "{index}");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[lights]\nshadows = 2.0\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "1", "--world"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("--world") && stderr.contains("bad.toml") && stderr.contains("lights.shadows"), "{stderr}");
    assert!(!dir.path().join("never").exists(), "a refused run made its folder");
}

#[test]
fn mesh_checks_the_shipped_meshes_and_synth_draws_them_and_a_bad_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let objects = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/objects");
    let preview = dir.path().join("bracket.png");
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["mesh", &format!("{objects}/bracket.stl"), "--scale", "0.001", "--json", "--preview"])
        .arg(&preview)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["name"], "bracket");
    assert!((report["size_mm"][0].as_f64().unwrap() - 120.0).abs() < 1e-3, "{report}");
    assert!(report["coverage"].as_f64().unwrap() > 0.97, "{report}");
    let png = ugrasp_data::codec::read_rgb8(&preview).unwrap();
    assert_eq!((png.width, png.height), (1280, 480), "two 640×480 views side by side");

    // The same file read as metres: refused, with the file and the scale that fixes it.
    let out =
        Command::new(env!("CARGO_BIN_EXE_ugrasp")).args(["mesh", &format!("{objects}/bracket.stl")]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("bracket.stl") && stderr.contains("scale = 0.001"), "{stderr}");

    // A world of the shipped meshes plus a broken one: synth warns about the broken one by
    // name and draws the others.
    std::fs::write(dir.path().join("broken.obj"), "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nf 1 2 3\n").unwrap();
    let world = dir.path().join("world.toml");
    std::fs::write(
        &world,
        format!(
            "[objects]\nmeshes = [{{ file = \"{objects}/flask.obj\", up = \"y\" }}, {{ file = \"{objects}/mallet.obj\" }}, {{ file = \"broken.obj\" }}]\n"
        ),
    )
    .unwrap();
    let data = dir.path().join("meshes");
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "4", "--seed", "3", "--families", "meshes", "--world"])
        .arg(&world)
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("broken.obj") && stderr.contains("not closed"), "{stderr}");
    let mut names = Vec::new();
    for i in 0..4 {
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(data.join(format!("{i:06}_info.json"))).unwrap()).unwrap();
        names.extend(info["objects"].as_array().unwrap().iter().map(|o| o["name"].as_str().unwrap().to_owned()));
    }
    assert!(
        !names.is_empty() && names.iter().all(|n| n.starts_with("flask_") || n.starts_with("mallet_")),
        "{names:?}"
    );

    // The meshes family without a world that loads one is refused before anything is made.
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(["synth", "--n", "1", "--families", "meshes", "--out"])
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("objects.meshes"));
    assert!(!dir.path().join("never").exists());
}
