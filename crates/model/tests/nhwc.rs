//! The CPU fast path computes what candle's layers compute, for every variant.

use candle_core::{Device, Tensor};
use ugrasp_model::{build, random_weights, Config, Nhwc, Variant};

fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / (1u32 << 24) as f32)
        .collect()
}

#[test]
fn the_fast_path_matches_candle_for_every_variant() {
    let n = 48;
    let d = Device::Cpu;
    for variant in Variant::ALL {
        let config = Config { input_size: n, ..Config::paper(variant) };
        let net = build(&config, random_weights(&config, 11, &d).unwrap(), "random", &d).unwrap();
        let rgb = Tensor::from_vec(pseudo_random(3 * n * n, 1), (1, 3, n, n), &d).unwrap();
        let depth = Tensor::from_vec(pseudo_random(n * n, 2), (1, 1, n, n), &d).unwrap();
        let conf = Tensor::from_vec(pseudo_random(2 * n * n, 3), (1, 2, n, n), &d).unwrap();
        let reference = net.forward(&rgb, &depth, &conf).unwrap();
        let fast = net
            .forward_nhwc(
                &Nhwc::from_nchw(&rgb).unwrap(),
                &Nhwc::from_nchw(&depth).unwrap(),
                &Nhwc::from_nchw(&conf).unwrap(),
            )
            .unwrap();
        let pairs = [
            ("q", &reference.q, &fast.q),
            ("cos", &reference.cos, &fast.cos),
            ("sin", &reference.sin, &fast.sin),
            ("width", &reference.width, &fast.width),
            ("depth", &reference.depth, &fast.depth),
        ];
        for (name, a, b) in pairs {
            let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let scale = a.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3);
            let worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
            assert!(worst <= 1e-4 * scale, "{variant:?} {name}: differs by {worst} (scale {scale})");
        }
        assert_eq!(reference.mask.is_some(), fast.mask.is_some());
        if let (Some(a), Some(b)) = (&reference.mask, &fast.mask) {
            let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-4 * (1.0 + x.abs())), "{variant:?} mask");
        }
    }
}

#[test]
fn layout_conversions_and_pooling_agree_with_candle() {
    let d = Device::Cpu;
    let t = Tensor::from_vec(pseudo_random(2 * 4 * 6, 5), (1, 2, 4, 6), &d).unwrap();
    let m = Nhwc::from_nchw(&t).unwrap();
    assert_eq!((m.h, m.w, m.c), (4, 6, 2));
    assert_eq!(
        m.to_nchw(&d).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    let pooled = Nhwc::from_nchw(&t.max_pool2d(2).unwrap()).unwrap();
    assert_eq!(m.max_pool2(), pooled);
    let up = Nhwc::from_nchw(&t.upsample_nearest2d(8, 12).unwrap()).unwrap();
    assert_eq!(m.upsample2(), up);
}

#[test]
fn every_convolution_kernel_matches_candle_on_concatenated_inputs() {
    use candle_core::Module;
    let d = Device::Cpu;
    // (h, w, input parts, cout, k): the single-output, direct (≤ 8 outputs), 16- and 32-output
    // (AVX-512 where the CPU has it: whole blocks of pixels and the rest of a row) and
    // matrix-product kernels, 1×1 convolutions, one- and multi-part inputs, maps narrower than
    // a band and taller than wide, so that bands, borders and the padded grid's extra columns
    // all show; the large ones use kept buffers, and the second round gets them back holding
    // the first round's values.
    let cases: [(usize, usize, &[usize], usize, usize); 10] = [
        (7, 5, &[8], 1, 3),
        (9, 4, &[3, 5], 8, 3),
        (6, 11, &[2], 5, 3),
        (21, 21, &[16, 16], 16, 3),
        (13, 3, &[4, 4, 8], 32, 3),
        (20, 17, &[8, 24], 32, 3),
        (40, 40, &[32], 64, 3),
        (72, 72, &[16, 16], 16, 3),
        (5, 7, &[6, 10], 3, 1),
        (64, 64, &[16, 16], 20, 1),
    ];
    for (case, &(h, w, parts, cout, k)) in cases.iter().chain(&cases).enumerate() {
        let cin: usize = parts.iter().sum();
        let maps: Vec<Tensor> = parts
            .iter()
            .enumerate()
            .map(|(i, &c)| Tensor::from_vec(pseudo_random(c * h * w, 10 * case as u32 + i as u32), (1, c, h, w), &d))
            .collect::<candle_core::Result<_>>()
            .unwrap();
        let weight =
            (Tensor::from_vec(pseudo_random(cout * cin * k * k, 99), (cout, cin, k, k), &d).unwrap() - 0.5).unwrap();
        let bias = (Tensor::from_vec(pseudo_random(cout, 7), cout, &d).unwrap() - 0.5).unwrap();
        let conv = candle_nn::Conv2d::new(
            weight.clone(),
            Some(bias.clone()),
            candle_nn::Conv2dConfig { padding: k / 2, ..Default::default() },
        );
        let reference = conv.forward(&Tensor::cat(&maps, 1).unwrap()).unwrap().relu().unwrap();
        let fast = ugrasp_model::FastConv::new(&weight, &bias, true).unwrap();
        let inputs: Vec<Nhwc> = maps.iter().map(|m| Nhwc::from_nchw(m).unwrap()).collect();
        let out = fast.forward_cat(&inputs.iter().collect::<Vec<_>>()).unwrap();
        assert_eq!((out.h, out.w, out.c), (h, w, cout), "case {case}");
        let expected = Nhwc::from_nchw(&reference).unwrap();
        let worst = expected.data.iter().zip(&out.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(worst < 1e-4 * cin as f32, "case {case} ({h}×{w}, {parts:?} → {cout}, {k}×{k}): off by {worst}");
    }
}

#[test]
fn a_convolution_refuses_inputs_of_the_wrong_width_or_size() {
    let d = Device::Cpu;
    let weight = Tensor::zeros((4, 6, 3, 3), candle_core::DType::F32, &d).unwrap();
    let bias = Tensor::zeros(4, candle_core::DType::F32, &d).unwrap();
    let conv = ugrasp_model::FastConv::new(&weight, &bias, true).unwrap();
    let map = |h, w, c| Nhwc { h, w, c, data: vec![0.0; h * w * c] };
    let err = conv.forward(&map(4, 4, 5)).unwrap_err().to_string();
    assert!(err.contains("expects 6 channels") && err.contains("4×4×5"), "{err}");
    let err = conv.forward_cat(&[&map(4, 4, 3), &map(4, 5, 3)]).unwrap_err().to_string();
    assert!(err.contains("4×4×3 + 4×5×3"), "{err}");
    assert!(conv.forward_cat(&[&map(4, 4, 3), &map(4, 4, 3)]).is_ok());
}

#[test]
fn layers_of_inconsistent_sizes_are_refused_when_built() {
    use candle_core::DType;
    use ugrasp_model::{FastConv, FastUp};
    let d = Device::Cpu;
    let w = Tensor::zeros((8, 4, 3, 3), DType::F32, &d).unwrap();
    // A bias shorter than the outputs would have been read past its end by the kernels.
    let short = FastConv::new(&w, &Tensor::zeros(5, DType::F32, &d).unwrap(), true).unwrap_err();
    assert!(short.to_string().contains("bias [5] for 8 outputs"), "{short}");
    assert!(FastConv::new(&w, &Tensor::zeros(8, DType::F32, &d).unwrap(), true).is_ok());
    let odd = Tensor::zeros((8, 4, 3, 2), DType::F32, &d).unwrap();
    assert!(FastConv::new(&odd, &Tensor::zeros(8, DType::F32, &d).unwrap(), true).is_err());
    let five = Tensor::zeros((8, 4, 5, 5), DType::F32, &d).unwrap();
    assert!(FastConv::new(&five, &Tensor::zeros(8, DType::F32, &d).unwrap(), true).is_err());
    let up = Tensor::zeros((8, 4, 2, 2), DType::F32, &d).unwrap();
    assert!(FastUp::new(&up, &Tensor::zeros(4, DType::F32, &d).unwrap()).is_ok());
    assert!(FastUp::new(&up, &Tensor::zeros(3, DType::F32, &d).unwrap()).is_err());
    assert!(FastUp::new(
        &Tensor::zeros((8, 4, 3, 3), DType::F32, &d).unwrap(),
        &Tensor::zeros(4, DType::F32, &d).unwrap()
    )
    .is_err());
}
