//! The shipped full model is what its card says: perception loads it by default, and on a
//! held-out synthetic set it never saw (scenes of another seed) `ugrasp eval` reproduces the
//! card's figure (`models/README.md`, "Results").

use std::process::Command;

/// The card's held-out figure: `ugrasp synth --n 40 --seed 77` scored by `ugrasp eval
/// --samples all` (top-1 rectangle accuracy, image-wise), on a 2-core AMD EPYC VM (AVX2 kernels).
const HELD_OUT_SAMPLES: u64 = 40;
const HELD_OUT_HITS: u64 = 29;
/// Of the same top grasps, those that hold when the world's grasp judge tries them on the
/// sample's scene (the card's "grasp trials" figure).
const HELD_OUT_JUDGED: u64 = 20;
/// The same with `--width-over-q false`.
const HELD_OUT_HITS_PLAIN: u64 = 28;
/// Another CPU's kernels (AVX-512, portable) round differently in the last bits, which can tip
/// a sample whose top peak is a near tie: one sample either way is the same model.
const HELD_OUT_SLACK: u64 = 1;

#[test]
fn perception_loads_the_shipped_model_unless_told_otherwise() {
    use ugrasp_bus::NodeParams;
    let params = ugrasp_perception::Params::default();
    params.validate().unwrap();
    let ugrasp_perception::Weights::File(path) = params.weights() else { panic!("default weights are not a file") };
    assert!(path.ends_with("models/full.safetensors") && path.is_file(), "{}", path.display());
    let net = ugrasp_model::load(&path, &candle_core::Device::Cpu).unwrap();
    assert_eq!(net.config.variant, ugrasp_model::Variant::Full);
    // Asking for random weights is explicit, and a missing file says what to do.
    let random = ugrasp_perception::Params { weights: "random".into(), ..Default::default() };
    assert!(matches!(random.weights(), ugrasp_perception::Weights::Random { .. }));
    let missing = ugrasp_perception::Params { weights: "models/nothing.safetensors".into(), ..Default::default() };
    let err = missing.validate().unwrap_err().to_string();
    assert!(err.contains("models/nothing.safetensors") && err.contains("weights=random"), "{err}");
}

#[test]
fn the_shipped_model_scores_its_cards_figure_on_scenes_it_never_saw() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("heldout");
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_ugrasp")).args(args).output().unwrap();
        assert!(out.status.success(), "ugrasp {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let n = HELD_OUT_SAMPLES.to_string();
    run(&["synth", "--n", &n, "--seed", "77", "--out", data.to_str().unwrap()]);
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/full.safetensors");
    let (csv, figures) = (dir.path().join("eval.csv"), dir.path().join("figures"));
    // `ugrasp eval` of the model on the held-out scenes, as JSON, with more flags.
    fn eval_args<'a>(data: &'a str, model: &'a str, more: &[&'a str]) -> Vec<&'a str> {
        let mut args = vec!["eval", "--data", data, "--model", model, "--samples", "all", "--json"];
        args.extend_from_slice(more);
        args
    }
    let data_dir = data.to_str().unwrap();
    let eval = |more: &[&str]| run(&eval_args(data_dir, model, more));
    let report = eval(&["--csv", csv.to_str().unwrap(), "--figures", figures.to_str().unwrap(), "--figures-max", "5"]);
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    let row = &report["rows"][0];
    assert_eq!(row["variant"], "full");
    assert_eq!(row["scored"], HELD_OUT_SAMPLES, "{row}");
    assert!(row["skipped"].as_array().unwrap().is_empty(), "{row}");
    let hits = row["hits"].as_u64().unwrap();
    assert!(
        hits.abs_diff(HELD_OUT_HITS) <= HELD_OUT_SLACK,
        "held-out accuracy differs from the card ({HELD_OUT_HITS}/{HELD_OUT_SAMPLES}): {row}"
    );
    // Every top grasp was tried on its scene (a `ugrasp synth` set), as many held as the card says.
    assert_eq!(row["judged"], HELD_OUT_SAMPLES, "{row}");
    let held = row["judged_held"].as_u64().unwrap();
    assert!(held.abs_diff(HELD_OUT_JUDGED) <= HELD_OUT_SLACK, "{held} held, the card says {HELD_OUT_JUDGED}: {row}");
    // By family and view, the same samples, hits and trials; the labels are the generator's.
    let by = row["by_family"].as_array().unwrap();
    let sum = |k: &str| by.iter().map(|f| f[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!((sum("samples"), sum("hits"), sum("judged_held")), (HELD_OUT_SAMPLES, hits, held), "{row}");
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("dataset.json")).unwrap()).unwrap();
    let families = index["generator"]["report"]["families"].as_object().unwrap();
    let report = |k: &str| families.values().map(|f| f[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!(
        (sum("labels"), sum("labels_hold"), sum("reach_labels_hold")),
        (report("labels"), report("labels_hold"), report("reach_labels_hold")),
        "{row}"
    );
    assert!(by.iter().all(|f| f["view"] == "top-down" || f["view"] == "side"), "{row}");
    // The per-sample table says the same as the summary, one row per scored sample.
    let table = std::fs::read_to_string(&csv).unwrap();
    let mut lines = table.lines();
    assert_eq!(
        lines.next().unwrap(),
        "model,sample,truth_rects,hit,u,v,angle_deg,width_px,quality,best_iou,judged_held,judged_reason"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len() as u64, HELD_OUT_SAMPLES);
    assert_eq!(rows.iter().filter(|r| r.split(',').nth(3) == Some("true")).count() as u64, hits);
    assert_eq!(rows.iter().filter(|r| r.split(',').nth(10) == Some("true")).count() as u64, held);
    // Each verdict says why (a grasp that holds names its contacts, a failure its cause).
    assert!(rows.iter().all(|r| r.split(',').nth(11).is_some_and(|why| why.len() > 10)), "{rows:?}");
    // Five pictures, each the image and its Q map side by side.
    let pictures: Vec<_> = std::fs::read_dir(figures.join("full")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(pictures.len(), 5, "{pictures:?}");
    let picture = ugrasp_data::codec::read_rgb8(&pictures[0]).unwrap();
    let sample = ugrasp_data::codec::read_rgb8(&data.join("000000_color.png")).unwrap();
    assert_eq!((picture.width, picture.height), (2 * sample.width, sample.height));
    // Without perception's width_over_q, the card's other figure.
    let plain = eval(&["--width-over-q", "false"]);
    let plain: serde_json::Value = serde_json::from_str(&plain).unwrap();
    let plain_hits = plain["rows"][0]["hits"].as_u64().unwrap();
    assert!(
        plain_hits.abs_diff(HELD_OUT_HITS_PLAIN) <= HELD_OUT_SLACK,
        "without width_over_q: {plain_hits}, the card says {HELD_OUT_HITS_PLAIN}"
    );
    // Two models on the same samples: the second against the first, sample by sample, as the
    // per-sample table has them.
    let other = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/depth-only.safetensors");
    let (pair_csv, pair) = (dir.path().join("pair.csv"), format!("{model},{other}"));
    let paired = run(&eval_args(data_dir, &pair, &["--max", "12", "--csv", pair_csv.to_str().unwrap()]));
    let paired: serde_json::Value = serde_json::from_str(&paired).unwrap();
    assert!(paired["rows"][0]["paired"].is_null(), "{paired}");
    // Each model's widths read as its .json's width head says: the full model's divided by Q
    // (the paper's width term), the depth-only network's not (trained inside the windows).
    assert_eq!((&paired["rows"][0]["width_over_q"], &paired["rows"][1]["width_over_q"]), (&true.into(), &false.into()));
    let p = &paired["rows"][1]["paired"];
    assert_eq!((p["against"].as_str(), &p["samples"]), (Some(model), &12.into()), "{p}");
    let table = std::fs::read_to_string(&pair_csv).unwrap();
    let outcome = |m: &str, column: usize| -> Vec<bool> {
        table.lines().skip(1).filter(|l| l.starts_with(m)).map(|l| l.split(',').nth(column) == Some("true")).collect()
    };
    for (column, gained, lost) in [(3, "rect_gained", "rect_lost"), (10, "trials_gained", "trials_lost")] {
        let (a, b) = (outcome(model, column), outcome(other, column));
        assert_eq!(a.len(), 12);
        let count = |x: bool| a.iter().zip(&b).filter(|(f, s)| **f == x && **s != x).count() as u64;
        assert_eq!((p[gained].as_u64(), p[lost].as_u64()), (Some(count(false)), Some(count(true))), "{p}");
    }
    assert!(p["rect_gained"].as_u64().unwrap() + p["rect_lost"].as_u64().unwrap() > 0, "two models alike: {p}");
    let prob = p["rect_p"].as_f64().unwrap();
    assert!(prob > 0.0 && prob <= 1.0, "{p}");
    // A sample whose objects are not the ones its seed makes is not tried on the wrong scene.
    let info_file = data.join("000000_info.json");
    let mut info: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&info_file).unwrap()).unwrap();
    info["objects"][0]["name"] = "renamed".into();
    std::fs::write(&info_file, info.to_string()).unwrap();
    let renamed: serde_json::Value = serde_json::from_str(&eval(&["--max", "4"])).unwrap();
    assert_eq!((&renamed["rows"][0]["judged"], &renamed["rows"][0]["scored"]), (&3.into(), &4.into()), "{renamed}");
    // A dataset whose index does not say how its scenes were made is scored without trials,
    // and the report says why.
    let index_file = data.join("dataset.json");
    let mut index: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&index_file).unwrap()).unwrap();
    index.as_object_mut().unwrap().remove("generator");
    std::fs::write(&index_file, index.to_string()).unwrap();
    let bare: serde_json::Value = serde_json::from_str(&eval(&["--max", "4"])).unwrap();
    assert_eq!((&bare["rows"][0]["judged"], &bare["rows"][0]["scored"]), (&0.into(), &4.into()), "{bare}");
    let why = bare["grasp_trials"].as_str().unwrap();
    assert!(why.starts_with("none") && why.contains("ugrasp synth"), "{why}");
    // A model that is not there fails the run before any other is scored, naming it.
    let both = format!("{model},{}", dir.path().join("nothing.safetensors").display());
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp")).args(eval_args(data_dir, &both, &[])).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--model") && err.contains("nothing"), "{err}");
    assert!(out.stdout.is_empty(), "scored before failing: {}", String::from_utf8_lossy(&out.stdout));
    // A filter that is not a σ is refused, naming the flag.
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(eval_args(data_dir, model, &["--q-sigma", "NaN"]))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--q-sigma"), "{err}");
}
