//! The shipped full model is what its card says: perception loads it by default, and on a
//! held-out synthetic set it never saw (scenes of another seed) `ugrasp eval` reproduces the
//! card's figure (`models/README.md`, "Held-out check").

use std::process::Command;

/// The card's held-out figure: `ugrasp synth --n 40 --seed 77` scored by `ugrasp eval
/// --samples all` (top-1 rectangle accuracy, image-wise), on the development VM (AVX-512).
const HELD_OUT_SAMPLES: u64 = 40;
const HELD_OUT_HITS: u64 = 32;
/// The same with `--width-over-q false`.
const HELD_OUT_HITS_PLAIN: u64 = 29;
/// Another CPU's kernels (AVX2, portable) round differently in the last bits, which can tip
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
    // The per-sample table says the same as the summary, one row per scored sample.
    let table = std::fs::read_to_string(&csv).unwrap();
    let mut lines = table.lines();
    assert_eq!(lines.next().unwrap(), "model,sample,truth_rects,hit,u,v,angle_deg,width_px,quality,best_iou");
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len() as u64, HELD_OUT_SAMPLES);
    assert_eq!(rows.iter().filter(|r| r.split(',').nth(3) == Some("true")).count() as u64, hits);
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
    // A filter that is not a σ is refused, naming the flag.
    let out = Command::new(env!("CARGO_BIN_EXE_ugrasp"))
        .args(eval_args(data_dir, model, &["--q-sigma", "NaN"]))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--q-sigma"), "{err}");
}
