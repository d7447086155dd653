//! Test-time views: averaged over a group of symmetries, the maps of a turned or flipped frame
//! are the frame's maps turned or flipped, their angles with them.

use candle_core::Device;
use ugrasp_model::{build, decode_angle, prepare, random_weights, run, Config, Frame, Maps, Prepared, Variant, Views};

const N: usize = 32;

/// A frame of noise-like RGB and depth with holes, prepared at N².
fn frame() -> Prepared {
    let (w, h) = (40, 36);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| ((i * 37 + i / 7) % 251) as u8).collect();
    let depth: Vec<f32> =
        (0..w * h).map(|i| if i % 23 == 0 { 0.0 } else { 0.45 + 0.1 * ((i * 13 % 97) as f32 / 97.0) }).collect();
    prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, N).unwrap()
}

/// The frame as `source` shows it: pixel `i` of the result is pixel `source(i)` of `p`.
fn moved(p: &Prepared, source: &dyn Fn(usize, usize) -> (usize, usize)) -> Prepared {
    let index = |i: usize| {
        let (y, x) = source(i / N, i % N);
        y * N + x
    };
    let plane = |src: &[f32]| (0..N * N).map(|i| src[index(i)]).collect::<Vec<f32>>();
    let mut rgb = Vec::new();
    for c in 0..3 {
        rgb.extend(plane(&p.rgb[c * N * N..(c + 1) * N * N]));
    }
    Prepared { rgb, depth: plane(&p.depth), raw_depth: plane(&p.raw_depth), valid: plane(&p.valid), ..p.clone() }
}

/// Checks `after` (the maps of the moved frame) against `before` moved by `source`, with the
/// angle turned by `turn` (rad) or mirrored (`mirror`: φ → −φ).
fn assert_moved(before: &Maps, after: &Maps, source: &dyn Fn(usize, usize) -> (usize, usize), turn: f32, mirror: bool) {
    let mut angles_checked = 0;
    for i in 0..N * N {
        let (y, x) = source(i / N, i % N);
        let j = y * N + x;
        for (name, a, b) in
            [("q", &after.q, &before.q), ("width", &after.width, &before.width), ("depth", &after.depth, &before.depth)]
        {
            assert!((a[i] - b[j]).abs() < 1e-5, "{name} at {i}: {} against {}", a[i], b[j]);
        }
        let strength = before.cos[j].hypot(before.sin[j]);
        assert!((after.cos[i].hypot(after.sin[i]) - strength).abs() < 1e-5);
        if strength < 1e-3 {
            continue; // no angle to speak of
        }
        let phi = decode_angle(before.cos[j], before.sin[j]);
        let expected = if mirror { -phi } else { phi + turn };
        let got = decode_angle(after.cos[i], after.sin[i]);
        // Angles of a line: equal modulo π.
        let d = (got - expected).rem_euclid(std::f32::consts::PI);
        assert!(d.min(std::f32::consts::PI - d) < 1e-3, "angle at {i}: {got} against {expected}");
        angles_checked += 1;
    }
    assert!(angles_checked > N * N / 2, "only {angles_checked} pixels had an angle");
}

fn net(variant: Variant) -> ugrasp_model::UgNet {
    let config = Config { variant, base_channels: 4, input_size: N, ..Config::paper(variant) };
    build(&config, random_weights(&config, 11, &Device::Cpu).unwrap(), "random", &Device::Cpu).unwrap()
}

#[test]
fn averaged_over_the_flips_the_maps_of_a_mirrored_frame_are_the_mirrored_maps() {
    let net = net(Variant::Full);
    let p = frame();
    let mirror_x = |y: usize, x: usize| (y, N - 1 - x);
    let before = run(&net, &p, &Device::Cpu, Views::Flips).unwrap();
    let after = run(&net, &moved(&p, &mirror_x), &Device::Cpu, Views::Flips).unwrap();
    assert_moved(&before, &after, &mirror_x, 0.0, true);
    // A single view is not symmetric: the property above is the averaging's, not the network's.
    let one = run(&net, &p, &Device::Cpu, Views::One).unwrap();
    let one_mirrored = run(&net, &moved(&p, &mirror_x), &Device::Cpu, Views::One).unwrap();
    let differ = (0..N * N).filter(|&i| (one_mirrored.q[i] - one.q[i / N * N + N - 1 - i % N]).abs() > 1e-4).count();
    assert!(differ > 0, "the random network is already mirror-symmetric: the test shows nothing");
}

#[test]
fn averaged_over_the_square_s_symmetries_the_maps_of_a_turned_frame_turn_with_it() {
    for variant in [Variant::Full, Variant::Baseline] {
        let net = net(variant);
        let p = frame();
        // The frame turned a quarter: the result's pixel (y, x) shows the frame's (x, N−1−y).
        let quarter = |y: usize, x: usize| (x, N - 1 - y);
        let before = run(&net, &p, &Device::Cpu, Views::Dihedral).unwrap();
        let after = run(&net, &moved(&p, &quarter), &Device::Cpu, Views::Dihedral).unwrap();
        // A quarter turn of the image turns every line by 90°, either way the same line.
        assert_moved(&before, &after, &quarter, std::f32::consts::FRAC_PI_2, false);
        // And a transpose mirrors each line about the diagonal: φ → π/2 − φ.
        let transpose = |y: usize, x: usize| (x, y);
        let after = run(&net, &moved(&p, &transpose), &Device::Cpu, Views::Dihedral).unwrap();
        let mirrored: Maps = Maps {
            sin: before.sin.iter().map(|s| -s).collect(),
            cos: before.cos.iter().map(|c| -c).collect(),
            ..before.clone()
        };
        // π/2 − φ is −φ turned by π/2: mirror the turned maps' angle.
        assert_moved(&mirrored, &after, &transpose, 0.0, true);
    }
}
