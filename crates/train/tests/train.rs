//! Training: the optimizer, the losses and the differentiable pooling are right; a small network
//! overfits a handful of samples; a resumed run continues exactly where it stopped; the two
//! steps train and freeze what the paper says.

use std::path::Path;
use std::sync::Arc;

use candle_core::{Device, Tensor, Var};
use candle_nn::optim::Optimizer;
use ugrasp_data::folder::{write_index, write_sample, DatasetIndex};
use ugrasp_data::{Augment, Dataset, LabelRule, Sample};
use ugrasp_model::{max_pool2, upsample2, Config, Variant, WidthHead};
use ugrasp_train::{
    adam::candle_adam, depth_loss, main_loss, train, Adam, AdamConfig, AngleWeighting, BatchTensors, Event, Lambdas,
    LrSchedule, Stage, TrainOptions, WidthRegion,
};

#[test]
fn adam_matches_candles_adamw_without_decay() {
    let dev = Device::Cpu;
    let start = Tensor::new(&[1.0f32, -2.0, 0.5], &dev).unwrap();
    let target = Tensor::new(&[0.3f32, 0.1, -0.4], &dev).unwrap();
    let (a, b) = (Var::from_tensor(&start).unwrap(), Var::from_tensor(&start).unwrap());
    let config = AdamConfig { lr: 0.05, ..AdamConfig::default() };
    let mut ours = Adam::new(vec![("x".into(), a.clone())], config).unwrap();
    let mut theirs = candle_adam(vec![b.clone()], config).unwrap();
    for _ in 0..5 {
        let loss = |v: &Var| (v.as_tensor() - &target).unwrap().sqr().unwrap().sum_all().unwrap();
        ours.backward_step(&loss(&a)).unwrap();
        theirs.backward_step(&loss(&b)).unwrap();
    }
    let (x, y) = (a.as_tensor().to_vec1::<f32>().unwrap(), b.as_tensor().to_vec1::<f32>().unwrap());
    assert_ne!(x, start.to_vec1::<f32>().unwrap());
    for (p, q) in x.iter().zip(&y) {
        assert!((p - q).abs() < 1e-6, "{x:?} vs {y:?}");
    }
    assert_eq!(ours.steps, 5);
}

#[test]
fn pooling_and_upsampling_pass_whole_gradients() {
    let dev = Device::Cpu;
    let x = Var::from_tensor(&Tensor::arange(0f32, 16.0, &dev).unwrap().reshape((1, 1, 4, 4)).unwrap()).unwrap();
    let g = max_pool2(x.as_tensor()).unwrap().sum_all().unwrap().backward().unwrap();
    let gx = g.get(x.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    // The maxima of the four 2×2 blocks (5, 7, 13, 15) get 1 each, the rest 0.
    let expect: Vec<f32> = (0..16).map(|i| if [5, 7, 13, 15].contains(&i) { 1.0 } else { 0.0 }).collect();
    assert_eq!(gx, expect);
    let y = Var::from_tensor(&Tensor::ones((1, 2, 3, 3), candle_core::DType::F32, &dev).unwrap()).unwrap();
    let up = upsample2(y.as_tensor()).unwrap();
    assert_eq!(up.dims(), &[1, 2, 6, 6]);
    let w = Tensor::arange(0f32, 72.0, &dev).unwrap().reshape((1, 2, 6, 6)).unwrap();
    let g = (up * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let gy = g.get(y.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    // Each input gets the sum of its 2×2 block of weights: block (0, 0) of channel 0 is 0+1+6+7.
    assert_eq!(gy[0], 14.0);
    assert_eq!(gy[1], 2.0 + 3.0 + 8.0 + 9.0);
}

#[test]
fn the_depth_loss_counts_only_valid_pixels_and_their_gradients() {
    let dev = Device::Cpu;
    let shape = (1, 1, 2, 3);
    let p = Tensor::new(&[1.0f32, 2.0, 4.0, 0.0, 0.0, 0.0], &dev).unwrap().reshape(shape).unwrap();
    let t = Tensor::zeros(shape, candle_core::DType::F32, &dev).unwrap();
    let v = Tensor::new(&[1.0f32, 1.0, 1.0, 1.0, 0.0, 0.0], &dev).unwrap().reshape(shape).unwrap();
    let (value, grad) = depth_loss(&p, &t, &v).unwrap();
    // n = 4 valid (+1 guard): Σd² = 1 + 4 + 16 = 21; gradients between valid neighbours only:
    // x: (2−1)² + (4−2)² = 5; y: (0−1)² = 1 (the other two columns' lower pixels are invalid).
    assert!((value.to_scalar::<f32>().unwrap() - 21.0 / 5.0).abs() < 1e-6);
    assert!((grad.to_scalar::<f32>().unwrap() - 6.0 / 5.0).abs() < 1e-6);
}

/// Four pixels in a row: one channel's values.
fn row(v: [f32; 4]) -> Tensor {
    Tensor::new(&v[..], &Device::Cpu).unwrap().reshape((1, 1, 1, 4)).unwrap()
}

/// Targets of four pixels: `q`, `cos`, `width` and `angle_weight` as given, the rest 0.
fn four_pixel_targets(q: [f32; 4], cos: [f32; 4], width: [f32; 4], angle_weight: [f32; 4]) -> BatchTensors {
    let zeros = row([0.0; 4]);
    BatchTensors {
        rgb: zeros.clone(),
        depth: zeros.clone(),
        confidence: zeros.clone(),
        q: row(q),
        cos: row(cos),
        sin: zeros.clone(),
        width: row(width),
        mask: zeros.clone(),
        depth_target: zeros.clone(),
        depth_valid: zeros,
        angle_weight: row(angle_weight),
    }
}

/// Outputs of four pixels: `cos` and `width` as given, the rest 0.
fn four_pixel_outputs(cos: [f32; 4], width: [f32; 4]) -> ugrasp_model::Outputs {
    let zeros = row([0.0; 4]);
    ugrasp_model::Outputs {
        q: zeros.clone(),
        cos: row(cos),
        sin: zeros.clone(),
        width: row(width),
        depth: zeros,
        mask: None,
    }
}

/// The unweighted value of the main loss's term `name`.
fn term(out: &ugrasp_model::Outputs, targets: &BatchTensors, lambdas: &Lambdas, name: &str) -> f32 {
    main_loss(out, targets, lambdas).unwrap().terms.iter().find(|(n, _)| *n == name).unwrap().1
}

#[test]
fn elongation_weighting_leaves_a_discs_angle_untaught_and_keeps_a_bars() {
    // Four pixels: a disc's window (weight 0), half-defined (0.5), a bar's (1), the table (1).
    let targets = four_pixel_targets([0.0; 4], [1.0, 1.0, 1.0, 0.0], [0.0; 4], [0.0, 0.5, 1.0, 1.0]);
    // The network says cos 2φ = −1 on every object pixel: an error of 2, squared 4.
    let out = four_pixel_outputs([-1.0, -1.0, -1.0, 0.0], [0.0; 4]);
    let cos_term = |angle| term(&out, &targets, &Lambdas { angle, ..Lambdas::default() }, "cos");
    assert!((cos_term(AngleWeighting::Uniform) - 12.0 / 4.0).abs() < 1e-6);
    // The disc's pixel counts nothing, the half-defined one half: (0 + 2 + 4) / 4.
    assert!((cos_term(AngleWeighting::Elongation) - 6.0 / 4.0).abs() < 1e-6);
}

#[test]
fn a_width_loss_in_the_windows_leaves_the_table_untaught() {
    // Two pixels in windows (width 0.5), two on the table (width 0).
    let targets = four_pixel_targets([1.0, 1.0, 0.0, 0.0], [0.0; 4], [0.5, 0.5, 0.0, 0.0], [1.0; 4]);
    // The network says 0.25 everywhere: an error of 0.25 on each pixel, squared 1/16.
    let out = four_pixel_outputs([0.0; 4], [0.25; 4]);
    let width_term = |width_region| term(&out, &targets, &Lambdas { width_region, ..Lambdas::default() }, "width");
    assert!((width_term(WidthRegion::Everywhere) - 4.0 / 16.0 / 4.0).abs() < 1e-7);
    assert!((width_term(WidthRegion::Windows) - 2.0 / 16.0 / 4.0).abs() < 1e-7);
    // Such a network's widths are not divided by Q.
    assert!(WidthRegion::Everywhere.head().divide_by_q() && !WidthRegion::Windows.head().divide_by_q());
}

const W: usize = 64;
const H: usize = 48;

/// Bars of different sizes and angles on a table.
fn write_bars(root: &Path, n: usize) {
    for k in 0..n {
        let turn = (k as f64 * 37.0).to_radians();
        let (cx, cy) = (26.0 + (k % 3) as f64 * 6.0, 20.0 + (k % 2) as f64 * 6.0);
        let (ux, uy) = (turn.cos(), -turn.sin());
        let (mut color, mut depth, mut mask) = (Vec::new(), Vec::new(), Vec::new());
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let on = (dx * ux + dy * uy).abs() <= 11.0 && (-dx * uy + dy * ux).abs() <= 4.0 + (k % 2) as f64;
                mask.push(u8::from(on));
                color.extend_from_slice(if on { &[210, 50, 40] } else { &[110, 105, 100] });
                depth.push(if on { 0.50 } else { 0.55 });
            }
        }
        let sample = Sample {
            name: format!("{k:06}"),
            width: W,
            height: H,
            color,
            depth: depth.clone(),
            mask: Some(mask),
            camera: None,
            rects: Vec::new(),
            rect_held: None,
            ideal_depth: Some(depth),
            objects: Vec::new(),
            group: None,
        };
        write_sample(root, &sample, 0.0001, serde_json::Value::Null).unwrap();
    }
    let index = DatasetIndex::new(n, 0.0001);
    write_index(root, &index).unwrap();
}

/// `n` bar samples in `root/data`, opened.
fn bars_dataset(root: &Path, n: usize) -> (std::path::PathBuf, Arc<dyn Dataset>) {
    let data = root.join("data");
    std::fs::create_dir_all(&data).unwrap();
    write_bars(&data, n);
    let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&data).unwrap());
    (data, dataset)
}

fn small(variant: Variant, epochs: usize) -> TrainOptions {
    TrainOptions {
        model: Config { variant, base_channels: 4, input_size: 32, width_scale_px: 40.0, ..Config::paper(variant) },
        epochs,
        batch: 2,
        adam: AdamConfig { lr: 3e-3, ..AdamConfig::default() },
        augment: Augment::NONE,
        train_fraction: 1.0,
        max_val: Some(0),
        ..TrainOptions::paper(variant, Stage::Main)
    }
}

#[test]
fn train_also_trains_on_every_sample_of_another_dataset_and_never_validates_on_it() {
    let dir = tempfile::tempdir().unwrap();
    let (data, dataset) = bars_dataset(dir.path(), 4);
    let extra = dir.path().join("extra");
    std::fs::create_dir_all(&extra).unwrap();
    write_bars(&extra, 3);
    // One damaged sample in each: where each is reported says what it was used for.
    std::fs::write(data.join("000002_color.png"), b"not a png").unwrap();
    std::fs::write(extra.join("000001_color.png"), b"not a png").unwrap();
    // Every sample of --data validates: alone, nothing is left to train on.
    let alone = TrainOptions { train_fraction: 0.0, max_val: None, ..small(Variant::Baseline, 1) };
    let err = train(dataset.clone(), &alone, &dir.path().join("alone"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("no training sample"), "{err}");

    let with = TrainOptions { train_also: vec![extra.clone()], ..alone.clone() };
    let mut batches = None;
    let log = train(dataset.clone(), &with, &dir.path().join("with"), false, &Device::Cpu, &mut |e| {
        if let Event::Batch(p) = e {
            batches = Some(p.batches);
        }
    })
    .unwrap();
    assert_eq!(batches, Some(2), "the other dataset's 3 samples in batches of 2");
    let skipped = &log[0].skipped;
    let count = |file: &Path| skipped.iter().filter(|s| s.contains(&*file.to_string_lossy())).count();
    assert_eq!(count(&extra.join("000001_color.png")), 1, "trained on once, never validated: {skipped:?}");
    assert_eq!(count(&data.join("000002_color.png")), 1, "validated once, never trained on: {skipped:?}");
    assert_eq!(skipped.len(), 2, "{skipped:?}");

    let missing = TrainOptions { train_also: vec![dir.path().join("nothing")], ..with };
    let err = train(dataset, &missing, &dir.path().join("missing"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
    let text = err.to_string();
    assert!(text.starts_with("--train-also: ") && text.contains("nothing: not a folder"), "{err}");
    assert_eq!(text.matches("nothing").count(), 1, "the folder named once: {err}");
}

#[test]
fn held_labels_need_a_dataset_that_records_its_grasp_trials() {
    let dir = tempfile::tempdir().unwrap();
    let (data, dataset) = bars_dataset(dir.path(), 2);
    // A damaged first sample is skipped as anywhere else; the next one decides.
    std::fs::write(data.join("000000_color.png"), b"not a png").unwrap();
    let options = TrainOptions { labels: LabelRule::Held, ..small(Variant::Baseline, 1) };
    let err = train(dataset, &options, &dir.path().join("run"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
    let text = err.to_string();
    assert!(text.contains("rect_held") && text.contains("--labels paper"), "{text}");
    assert!(text.contains(&data.display().to_string()), "names the dataset: {text}");
    // The paper's label or the reach label by the trials: refused alike, under its own name.
    for (labels, flag) in [(LabelRule::PaperOrReach, "paper-or-reach"), (LabelRule::ReachOrPaper, "reach-or-paper")] {
        let options = TrainOptions { labels, ..small(Variant::Baseline, 1) };
        let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&data).unwrap());
        let err = train(dataset, &options, &dir.path().join("run"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
        let text = err.to_string();
        assert!(text.contains(&format!("--labels {flag}:")) && text.contains("rect_held"), "{text}");
    }
}

#[test]
fn reach_labels_need_a_dataset_with_the_noise_free_depth() {
    let dir = tempfile::tempdir().unwrap();
    let (data, _) = bars_dataset(dir.path(), 2);
    let options = TrainOptions { labels: LabelRule::Reach, epochs: 1, ..small(Variant::Baseline, 1) };
    // With it, a run trains.
    let log = train(
        Arc::from(ugrasp_data::open(&data).unwrap()),
        &options,
        &dir.path().join("ok"),
        false,
        &Device::Cpu,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(log.len(), 1);
    // Without it, refused once with the reason and the dataset's name.
    for entry in std::fs::read_dir(&data).unwrap() {
        let path = entry.unwrap().path();
        if path.to_string_lossy().ends_with("_ideal_depth.png") {
            std::fs::remove_file(path).unwrap();
        }
    }
    let dataset: Arc<dyn Dataset> = Arc::from(ugrasp_data::open(&data).unwrap());
    let err = train(dataset, &options, &dir.path().join("run"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("--labels reach") && text.contains("ideal_depth") && text.contains("--labels paper"),
        "{text}"
    );
    assert!(text.contains(&data.display().to_string()), "names the dataset: {text}");
}

#[test]
fn a_small_network_overfits_a_handful_of_samples() {
    let dir = tempfile::tempdir().unwrap();
    let (_, dataset) = bars_dataset(dir.path(), 4);
    let log =
        train(dataset, &small(Variant::Full, 100), &dir.path().join("run"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let (first, last) = (log[0].train_loss, log.last().unwrap().train_loss);
    eprintln!("overfit: loss {first:.4} → {last:.4} over {} epochs", log.len());
    assert!(first > 10.0 * last, "loss {first:.4} → {last:.4}: not 10× lower; terms {:?}", log.last().unwrap().terms);
    // The run's files: the model (loadable), the checkpoint, the log.
    let run = dir.path().join("run");
    ugrasp_model::load(&run.join("model.safetensors"), &Device::Cpu).unwrap();
    // The best epoch by validation is kept too (validation is empty here: all tie, the first stays).
    ugrasp_model::load(&run.join("best.safetensors"), &Device::Cpu).unwrap();
    // Each epoch's weights are kept (for averaging): the last is the model, the first is not.
    let weights = |name: &str| candle_core::safetensors::load(run.join(name), &Device::Cpu).unwrap();
    let (model, last, first) =
        (weights("model.safetensors"), weights("epoch-100.safetensors"), weights("epoch-1.safetensors"));
    let max_diff = |a: &std::collections::HashMap<String, Tensor>, b: &std::collections::HashMap<String, Tensor>| {
        a.iter()
            .map(|(n, t)| (t - &b[n]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap())
            .fold(0f32, f32::max)
    };
    assert_eq!(max_diff(&model, &last), 0.0);
    assert!(max_diff(&model, &first) > 1e-3);
    let csv = std::fs::read_to_string(run.join("log.csv")).unwrap();
    assert_eq!(csv.lines().count(), 101);
    assert!(csv.starts_with("epoch,train_loss,q,cos,sin,width,depth,depth_grad,val_loss"));
    // The curves: a picture with something drawn on it.
    let plot = ugrasp_data::codec::read_rgb8(&run.join("losses.png")).unwrap();
    assert_eq!((plot.width, plot.height), (1100, 420));
    let coloured = plot.data.chunks(3).filter(|p| p[0] != p[1] || p[1] != p[2]).count();
    assert!(coloured > 500, "{coloured} coloured pixels: no curves");
}

#[test]
fn a_resumed_run_continues_to_the_same_loss() {
    let dir = tempfile::tempdir().unwrap();
    let (data, dataset) = bars_dataset(dir.path(), 4);
    let options = TrainOptions { augment: Augment::default(), ..small(Variant::Baseline, 4) };
    let whole = train(dataset.clone(), &options, &dir.path().join("whole"), false, &Device::Cpu, &mut |_| {}).unwrap();
    // Stopped after two epochs (a run with epochs = 2 writes the same checkpoint), then resumed
    // with the schedule lengthened to four.
    let part = dir.path().join("part");
    train(dataset.clone(), &TrainOptions { epochs: 2, ..options.clone() }, &part, false, &Device::Cpu, &mut |_| {})
        .unwrap();
    let resumed = train(dataset.clone(), &options, &part, true, &Device::Cpu, &mut |_| {}).unwrap();
    assert_eq!(resumed.len(), 4);
    for (a, b) in whole.iter().zip(&resumed) {
        assert!(
            (a.train_loss - b.train_loss).abs() <= 1e-6 * a.train_loss.abs().max(1e-9),
            "epoch {}: {} vs {}",
            a.epoch,
            a.train_loss,
            b.train_loss
        );
    }
    // A finished run resumed trains nothing and writes its log and curves again.
    std::fs::remove_file(part.join("log.csv")).unwrap();
    std::fs::remove_file(part.join("losses.png")).unwrap();
    let again = train(dataset.clone(), &options, &part, true, &Device::Cpu, &mut |_| {}).unwrap();
    assert_eq!(
        again.iter().map(|l| l.train_loss).collect::<Vec<_>>(),
        resumed.iter().map(|l| l.train_loss).collect::<Vec<_>>()
    );
    assert_eq!(std::fs::read_to_string(part.join("log.csv")).unwrap().lines().count(), 5);
    assert!(part.join("losses.png").is_file());
    // Resuming with other options is refused, naming the checkpoint.
    let other = TrainOptions { seed: 9, ..options };
    let err = train(Arc::from(ugrasp_data::open(&data).unwrap()), &other, &part, true, &Device::Cpu, &mut |_| {})
        .unwrap_err();
    assert!(err.to_string().contains("checkpoint.json"), "{err}");
}

#[test]
fn the_two_steps_train_what_the_paper_says() {
    let dir = tempfile::tempdir().unwrap();
    let (_, dataset) = bars_dataset(dir.path(), 4);
    // Step 1: the background module alone learns the masks.
    let bem = TrainOptions { stage: Stage::Background, ..small(Variant::Full, 30) };
    let log = train(dataset.clone(), &bem, &dir.path().join("bem"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let (first, last) = (log[0].train_loss, log.last().unwrap().train_loss);
    assert!(first > 3.0 * last, "mask loss {first:.5} → {last:.5}");
    let pre = candle_core::safetensors::load(dir.path().join("bem/model.safetensors"), &Device::Cpu).unwrap();
    let fresh = ugrasp_model::random_weights(&bem.model, bem.seed, &Device::Cpu).unwrap();
    let same =
        |a: &Tensor, b: &Tensor| (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() == 0.0;
    for (name, t) in &pre {
        assert_eq!(same(t, &fresh[name]), !name.starts_with("background."), "`{name}` after the background step");
    }
    // Step 2: loaded, frozen but for the last decoder layer; the rest trains.
    let main = TrainOptions { background: Some(dir.path().join("bem/model.safetensors")), ..small(Variant::Full, 2) };
    train(dataset, &main, &dir.path().join("main"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let after = candle_core::safetensors::load(dir.path().join("main/model.safetensors"), &Device::Cpu).unwrap();
    for (name, t) in &after {
        let moved = !same(t, &pre[name]);
        let expect = !name.starts_with("background.") || name.starts_with("background.dec.2.");
        assert_eq!(moved, expect, "`{name}` after the main step");
    }
}

#[test]
fn a_run_can_start_from_a_models_weights() {
    let dir = tempfile::tempdir().unwrap();
    let (_, dataset) = bars_dataset(dir.path(), 2);
    let first = small(Variant::Baseline, 2);
    train(dataset.clone(), &first, &dir.path().join("a"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let model = dir.path().join("a/model.safetensors");
    // Started from it with a negligible step, the new run's weights are its weights.
    let tiny = AdamConfig { lr: 1e-12, ..AdamConfig::default() };
    let options = TrainOptions { init: Some(model.clone()), adam: tiny, seed: 8, ..small(Variant::Baseline, 1) };
    train(dataset.clone(), &options, &dir.path().join("b"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let a = candle_core::safetensors::load(&model, &Device::Cpu).unwrap();
    let b = candle_core::safetensors::load(dir.path().join("b/model.safetensors"), &Device::Cpu).unwrap();
    for (name, t) in &a {
        let diff = (t - &b[name]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(diff < 1e-6, "`{name}` moved by {diff}");
    }
    // The same network at another input size starts from them too (fully convolutional).
    let larger = Config { input_size: 48, ..first.model };
    let options = TrainOptions { model: larger, ..options };
    train(dataset.clone(), &options, &dir.path().join("d"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let d = candle_core::safetensors::load(dir.path().join("d/model.safetensors"), &Device::Cpu).unwrap();
    let moved = a
        .iter()
        .map(|(name, t)| (t - &d[name]).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap())
        .fold(0.0f32, f32::max);
    assert!(moved < 1e-6, "at 48² the weights moved by {moved}");
    // Fine-tuned with the width term inside the windows, the saved model says its width head
    // is the opening itself, which perception then does not divide by Q.
    let windows =
        TrainOptions { lambdas: Lambdas { width_region: WidthRegion::Windows, ..options.lambdas }, ..options };
    train(dataset.clone(), &windows, &dir.path().join("e"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let head = |run: &str| ugrasp_model::load(&dir.path().join(run), &Device::Cpu).unwrap().config.width_head;
    assert_eq!(head("a/model.safetensors"), WidthHead::QTimesOpening);
    assert_eq!(head("e/model.safetensors"), WidthHead::Opening);
    // Weights of another network are refused, naming the file.
    let other = TrainOptions { init: Some(model), ..small(Variant::Full, 1) };
    let err = train(dataset, &other, &dir.path().join("c"), false, &Device::Cpu, &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("model.safetensors") && err.to_string().contains("Baseline"), "{err}");
}

#[test]
fn a_cosine_schedule_falls_from_lr_to_its_minimum() {
    let s = LrSchedule::Cosine { min: 1e-6 };
    assert_eq!(s.at(1e-3, 0, 100), 1e-3);
    assert!((s.at(1e-3, 99, 100) - 1e-6).abs() < 1e-15);
    assert!((s.at(1e-3, 1000, 100) - 1e-6).abs() < 1e-15, "past the end it stays at the minimum");
    let mid = s.at(1e-3, 50, 101);
    assert!((mid - (1e-3 + 1e-6) / 2.0).abs() < 1e-12, "half way {mid}");
    let rates: Vec<f64> = (0..100).map(|k| s.at(1e-3, k, 100)).collect();
    assert!(rates.windows(2).all(|w| w[1] < w[0]), "not falling");
    assert_eq!(LrSchedule::Constant.at(1e-3, 57, 100), 1e-3);
}

#[test]
fn an_interrupted_cosine_run_resumes_on_the_same_rates_and_loss() {
    let dir = tempfile::tempdir().unwrap();
    let (_, dataset) = bars_dataset(dir.path(), 4);
    let options = TrainOptions { lr_schedule: LrSchedule::Cosine { min: 1e-5 }, ..small(Variant::Baseline, 4) };
    let whole = train(dataset.clone(), &options, &dir.path().join("whole"), false, &Device::Cpu, &mut |_| {}).unwrap();
    let rates: Vec<f64> = whole.iter().map(|l| l.lr).collect();
    assert!(rates.windows(2).all(|w| w[1] < w[0]) && rates[0] < 3e-3, "rates {rates:?}");
    assert!((rates[3] - 1e-5).abs() < 1e-12, "last epoch ends at the minimum: {rates:?}");
    // Killed in the third epoch (after the second's checkpoint), then resumed with the same options.
    let part = dir.path().join("part");
    let killed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        train(dataset.clone(), &options, &part, false, &Device::Cpu, &mut |e| {
            if matches!(e, Event::Batch(p) if p.epoch == 3) {
                panic!("killed");
            }
        })
    }));
    assert!(killed.is_err());
    let resumed = train(dataset, &options, &part, true, &Device::Cpu, &mut |_| {}).unwrap();
    assert_eq!(resumed.len(), 4);
    for (a, b) in whole.iter().zip(&resumed) {
        assert_eq!(a.lr, b.lr, "epoch {}", a.epoch);
        assert!((a.train_loss - b.train_loss).abs() <= 1e-6 * a.train_loss.abs().max(1e-9), "epoch {}", a.epoch);
    }
}
