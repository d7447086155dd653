//! Output shapes of every head for every variant, sizes, and the weights' round trip and errors.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use ugrasp_model::{
    build, expected_shapes, load, random_weights, save, Config, UgNet, Variant, WeightsError, WidthHead,
};

fn zeros_net(config: &Config) -> UgNet {
    UgNet::new(config, VarBuilder::zeros(DType::F32, &Device::Cpu)).unwrap()
}

fn inputs(n: usize) -> (Tensor, Tensor, Tensor) {
    let d = Device::Cpu;
    (
        Tensor::zeros((1, 3, n, n), DType::F32, &d).unwrap(),
        Tensor::zeros((1, 1, n, n), DType::F32, &d).unwrap(),
        Tensor::zeros((1, 2, n, n), DType::F32, &d).unwrap(),
    )
}

#[test]
fn every_head_of_every_variant_has_the_input_size_at_a_small_size() {
    for variant in Variant::ALL {
        let config = Config { input_size: 32, ..Config::paper(variant) };
        let net = zeros_net(&config);
        let (rgb, depth, conf) = inputs(32);
        let out = net.forward(&rgb, &depth, &conf).unwrap();
        for (name, t) in
            [("q", &out.q), ("cos", &out.cos), ("sin", &out.sin), ("width", &out.width), ("depth", &out.depth)]
        {
            assert_eq!(t.dims(), &[1, 1, 32, 32], "{variant:?} {name}");
        }
        let has_mask = matches!(variant, Variant::Background | Variant::Full);
        assert_eq!(
            out.mask.as_ref().map(|m| m.dims().to_vec()),
            has_mask.then(|| vec![1, 1, 32, 32]),
            "{variant:?} mask"
        );
    }
}

#[test]
fn the_full_network_at_336_gives_336_maps_and_both_paths_agree() {
    let d = Device::Cpu;
    let config = Config::paper(Variant::Full);
    let net = build(&config, random_weights(&config, 5, &d).unwrap(), "random", &d).unwrap();
    // Inputs that vary, so that every layer's output does.
    let ramp = |c: usize, k: f32| {
        let v: Vec<f32> = (0..c * 336 * 336).map(|i| ((i as f32 * k).sin() + 1.0) / 2.0).collect();
        Tensor::from_vec(v, (1, c, 336, 336), &d).unwrap()
    };
    let (rgb, depth, conf) = (ramp(3, 0.013), ramp(1, 0.007), ramp(2, 0.011));
    let out = net.forward(&rgb, &depth, &conf).unwrap();
    assert_eq!(out.q.dims(), &[1, 1, 336, 336]);
    assert_eq!(out.mask.as_ref().unwrap().dims(), &[1, 1, 336, 336]);
    assert_eq!(out.depth.dims(), &[1, 1, 336, 336]);
    let nhwc = |t: &Tensor| ugrasp_model::Nhwc::from_nchw(t).unwrap();
    let fast = net.forward_nhwc(&nhwc(&rgb), &nhwc(&depth), &nhwc(&conf)).unwrap();
    for (name, reference, ours) in
        [("q", &out.q, &fast.q), ("width", &out.width, &fast.width), ("depth", &out.depth, &fast.depth)]
    {
        let a = reference.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let scale = a.iter().fold(0f32, |m, v| m.max(v.abs()));
        let spread =
            a.iter().fold(f32::INFINITY, |m, v| m.min(*v)) < a.iter().fold(f32::NEG_INFINITY, |m, v| m.max(*v));
        assert!(spread, "{name}: a constant map tells nothing");
        let worst = a.iter().zip(ours).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst <= 1e-4 * scale.max(1e-3), "{name} at 336²: the fast path differs by {worst} (scale {scale})");
    }
}

#[test]
fn sizes_follow_the_paper_and_the_counts_agree_with_the_tensors() {
    let mut params = HashMap::new();
    for variant in Variant::ALL {
        let config = Config::paper(variant);
        let net = zeros_net(&config);
        let from_tensors: usize = expected_shapes(&config).unwrap().values().map(|s| s.iter().product::<usize>()).sum();
        assert_eq!(net.parameter_count(), from_tensors, "{variant:?}");
        params.insert(variant, net.parameter_count());
    }
    // Two quarter U-Nets alone come to about 3.9 M parameters; the full model lands near the
    // paper's 19.6 MB (4.9 M float32).
    let full_mb = params[&Variant::Full] as f64 * 4.0 / 1e6;
    assert!((16.0..22.0).contains(&full_mb), "full model {full_mb:.1} MB");
    assert!(
        params[&Variant::Baseline] < params[&Variant::Confidence]
            && params[&Variant::Confidence] < params[&Variant::Full]
    );
    assert!(params[&Variant::Background] < params[&Variant::Full]);
    assert!(params[&Variant::DepthOnly] * 2 < params[&Variant::Baseline]);
    let gflop = zeros_net(&Config::paper(Variant::Full)).flops(336, 336) / 1e9;
    assert!((20.0..40.0).contains(&gflop), "{gflop} GFLOP");
}

#[test]
fn safetensors_round_trip_and_mismatches_name_the_tensor_and_both_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    let config = Config { input_size: 32, ..Config::paper(Variant::Full) };
    let tensors = random_weights(&config, 3, &Device::Cpu).unwrap();
    save(&path, &config, &tensors).unwrap();
    assert!(dir.path().join("model.json").is_file());
    let loaded = load(&path, &Device::Cpu).unwrap();
    let original = build(&config, tensors.clone(), "memory", &Device::Cpu).unwrap();
    let (rgb, depth, conf) = inputs(32);
    let rgb = (rgb + 0.5).unwrap();
    let a = loaded.forward(&rgb, &depth, &conf).unwrap().q.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = original.forward(&rgb, &depth, &conf).unwrap().q.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(a, b);
    // The width head travels in the .json; a file from before the field reads as the paper's.
    assert_eq!(loaded.config.width_head, WidthHead::QTimesOpening);
    let opening = Config { width_head: WidthHead::Opening, ..config.clone() };
    save(&path, &opening, &tensors).unwrap();
    assert_eq!(load(&path, &Device::Cpu).unwrap().config, opening);
    let json = dir.path().join("model.json");
    let old = std::fs::read_to_string(&json).unwrap().replace(",\n  \"width_head\": \"opening\"", "");
    assert!(!old.contains("width_head"), "{old}");
    std::fs::write(&json, old).unwrap();
    assert_eq!(load(&path, &Device::Cpu).unwrap().config.width_head, WidthHead::QTimesOpening);
    save(&path, &config, &tensors).unwrap();
    // Same seed, same weights; another seed, others.
    let again = random_weights(&config, 3, &Device::Cpu).unwrap();
    let name = "heads.q.weight";
    let values = |t: &HashMap<String, Tensor>| t[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(values(&again), values(&tensors));
    assert_ne!(values(&random_weights(&config, 4, &Device::Cpu).unwrap()), values(&tensors));

    let mut wrong = tensors.clone();
    wrong.insert("rgb.down.0.0.weight".into(), Tensor::zeros((16, 4, 3, 3), DType::F32, &Device::Cpu).unwrap());
    match build(&config, wrong, "wrong.safetensors", &Device::Cpu) {
        Err(e @ WeightsError::ShapeMismatch { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("'rgb.down.0.0.weight'")
                    && text.contains("[16, 4, 3, 3]")
                    && text.contains("[16, 3, 3, 3]"),
                "{text}"
            );
        }
        other => panic!("{other:?}"),
    }
    let mut missing = tensors.clone();
    missing.remove("heads.width.bias");
    assert!(
        matches!(build(&config, missing, "m", &Device::Cpu), Err(WeightsError::Missing { ref name, .. }) if name == "heads.width.bias")
    );
    // Confidence-net weights loaded as a baseline network: the extra module's tensors are named.
    let with_confidence = Config { variant: Variant::Confidence, ..config.clone() };
    let baseline = Config { variant: Variant::Baseline, ..config };
    match build(&baseline, random_weights(&with_confidence, 1, &Device::Cpu).unwrap(), "c.safetensors", &Device::Cpu) {
        Err(e @ WeightsError::Unexpected { .. }) => {
            let text = e.to_string();
            assert!(
                text.starts_with("c.safetensors: tensor 'confidence.conv.0.bias' (shape [16])")
                    && text.contains("baseline"),
                "{text}"
            );
        }
        other => panic!("{other:?}"),
    }
}
