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
