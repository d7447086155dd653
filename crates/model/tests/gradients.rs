//! The fast path's backward pass gives candle's autodiff gradients, for every operation of the
//! network, under every convolution kernel this CPU can run (each one forced in turn).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use ugrasp_model::{force_kernel, random_weights, Config, Gradients, Kernel, Nhwc, Tape, UgNet, Variant};

fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed.wrapping_mul(7919)) >> 8) as f32
                / (1u32 << 24) as f32
        })
        .collect()
}

/// The network over candle variables holding seeded random weights.
fn network(config: &Config, seed: u64) -> (VarMap, UgNet) {
    let d = Device::Cpu;
    let varmap = VarMap::new();
    for (name, t) in random_weights(config, seed, &d).unwrap() {
        varmap.data().lock().unwrap().insert(name, Var::from_tensor(&t).unwrap());
    }
    let net = UgNet::new(config, VarBuilder::from_varmap(&varmap, DType::F32, &d)).unwrap();
    (varmap, net)
}

/// Tape gradients against candle's for L = Σ r_o · output_o (random r per output), for the
/// parameters `trains` selects; returns how many tensors were compared.
fn compare(variant: Variant, trains: fn(&str) -> bool, what: &str) -> usize {
    compare_at(variant, 32, 8, 2e-3, trains, what)
}

/// [`compare`] at input side `n` with `base_channels`, each gradient within `tolerance` of
/// candle's largest entry of it.
fn compare_at(
    variant: Variant,
    n: usize,
    base_channels: usize,
    tolerance: f32,
    trains: fn(&str) -> bool,
    what: &str,
) -> usize {
    let d = Device::Cpu;
    let config = Config { variant, base_channels, input_size: n, width_scale_px: 40.0, ..Config::paper(variant) };
    let (varmap, net) = network(&config, 3);
    let input = |c: usize, seed: u32| Tensor::from_vec(pseudo_random(c * n * n, seed), (1, c, n, n), &d).unwrap();
    let (rgb, depth, conf) = (input(3, 1), input(1, 2), input(2, 3));
    let out = net.forward(&rgb, &depth, &conf).unwrap();
    let outputs = out.named();
    let coefficients: Vec<Tensor> = (0..outputs.len()).map(|i| (input(1, 10 + i as u32) - 0.5).unwrap()).collect();
    let mut loss = Tensor::zeros((), DType::F32, &d).unwrap();
    for ((_, o), r) in outputs.iter().zip(&coefficients) {
        loss = (loss + (*o * r).unwrap().sum_all().unwrap()).unwrap();
    }
    let reference = loss.backward().unwrap();

    let mut tape = Tape::new(trains);
    let (r, dd, c) = (
        tape.input(Nhwc::from_nchw(&rgb).unwrap()),
        tape.input(Nhwc::from_nchw(&depth).unwrap()),
        tape.input(Nhwc::from_nchw(&conf).unwrap()),
    );
    let fast = net.run(&mut tape, &r, &dd, &c).unwrap();
    // The recorded forward is the network's forward.
    let q = out.q.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let worst = q.iter().zip(&tape.get(fast.q).data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(worst < 1e-4, "{what}: recorded forward differs by {worst}");
    let seeds = fast.named().iter().zip(&coefficients).map(|((_, v), r)| (**v, Nhwc::from_nchw(r).unwrap())).collect();
    let mut grads = Gradients::new();
    tape.backward(seeds, &mut grads).unwrap();
    let grads = grads.into_tensors(1.0, &d).unwrap();

    let vars: HashMap<String, Var> = varmap.data().lock().unwrap().clone();
    let mut compared = 0;
    for (name, var) in &vars {
        let ours = grads.get(name);
        if !trains(name.rsplit_once('.').unwrap().0) {
            assert!(ours.is_none(), "{what}: `{name}` is frozen but got a gradient");
            continue;
        }
        let theirs =
            reference.get(var.as_tensor()).unwrap_or_else(|| panic!("{what}: candle has no gradient for `{name}`"));
        let ours = ours.unwrap_or_else(|| panic!("{what}: no gradient for `{name}`"));
        assert_eq!(ours.dims(), theirs.dims(), "{what}: `{name}`");
        let a = theirs.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = ours.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let scale = a.iter().fold(0f32, |m, v| m.max(v.abs()));
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst <= tolerance * scale + 1e-6, "{what}: `{name}` off by {worst} (largest {scale})");
        compared += 1;
    }
    compared
}

#[test]
fn the_backward_pass_matches_candles_autodiff_under_every_kernel() {
    let kernels: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.available()).collect();
    eprintln!("kernels on this CPU: {kernels:?}");
    assert!(kernels.contains(&Kernel::Portable));
    for kernel in kernels {
        force_kernel(Some(kernel)).unwrap();
        // The full model has every operation: convolutions of 1–128 outputs (each kernel),
        // up-convolutions, pooling, upsampling, concatenations, the confidence scaling and
        // its sigmoid; depth-only has the heads straight on a U-Net.
        let all = compare(Variant::Full, |_| true, &format!("{kernel:?} full"));
        assert!(all > 100, "{all} tensors compared");
        compare(Variant::DepthOnly, |_| true, &format!("{kernel:?} depth-only"));
        // The paper's main step: the background module frozen but for its last decoder layer.
        compare(
            Variant::Full,
            |n| !n.starts_with("background.") || n.starts_with("background.dec.2"),
            &format!("{kernel:?} main stage"),
        );
    }
    force_kernel(None).unwrap();
}

/// The same at the size the shipped model trains at (many bands per layer, every thread's share
/// of the weight gradients): `cargo test -p ugrasp-model --test gradients -- --ignored` (10 s,
/// 3 GB: candle's autodiff at 160²). Measured 2026-12-15: the heads agree to 7e-5 of their
/// largest entry, the deepest layers to 2.3 % (random weights put many activations at the
/// ReLU's edge, where the two sums' last bits decide which side; a wrong backward pass is off
/// by its whole size), hence 3 %.
#[test]
#[ignore = "10 s and 3 GB; run on demand"]
fn the_backward_pass_matches_candles_autodiff_at_training_size() {
    let all = compare_at(Variant::Full, 160, 16, 0.03, |_| true, "full at 160²");
    assert!(all > 100, "{all} tensors compared");
}
