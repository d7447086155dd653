//! Pre- and post-processing on hand-made inputs and maps.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

use ugrasp_model::{
    decode_angle, gaussian_blur, grasps, inpaint, peaks, prepare, Config, CropResize, Frame, Maps, PostParams, Variant,
    WidthHead,
};

#[test]
fn inpainting_fills_holes_of_known_shape() {
    let (w, h) = (40, 30);
    // A constant plane with a square hole and a thin slit: filled exactly.
    let mut depth = vec![0.6f32; w * h];
    for y in 10..20 {
        for x in 12..22 {
            depth[y * w + x] = 0.0;
        }
        depth[y * w + 30] = f32::NAN;
    }
    let filled = inpaint(&depth, w, h).unwrap();
    assert!(filled.iter().all(|&d| (d - 0.6).abs() < 1e-6));
    // A ramp in x with a disc hole: known pixels untouched, filled ones between the hole's
    // boundary values, close to the ramp.
    let ramp = |x: usize| 0.4 + 0.01 * x as f32;
    let mut depth: Vec<f32> = (0..w * h).map(|i| ramp(i % w)).collect();
    let hole = |x: usize, y: usize| (x as f32 - 20.0).powi(2) + (y as f32 - 15.0).powi(2) <= 36.0;
    for y in 0..h {
        for x in 0..w {
            if hole(x, y) {
                depth[y * w + x] = 0.0;
            }
        }
    }
    let filled = inpaint(&depth, w, h).unwrap();
    for y in 0..h {
        for x in 0..w {
            let d = filled[y * w + x];
            if hole(x, y) {
                assert!((ramp(13)..=ramp(27)).contains(&d), "({x}, {y}) = {d}");
                assert!((d - ramp(x)).abs() < 0.015, "({x}, {y}) = {d} vs {}", ramp(x));
            } else {
                assert_eq!(d, ramp(x));
            }
        }
    }
    // A frame with no depth at all cannot be inpainted.
    assert!(inpaint(&[0.0, f32::NAN], 2, 1).is_none());
}

#[test]
fn the_pixel_mapping_survives_crop_and_resize() {
    let crop = CropResize::centered(640, 480, 336);
    assert_eq!((crop.x0, crop.y0, crop.side), (80.0, 0.0, 480.0));
    for (u, v) in [(80.0, 0.0), (320.0, 240.0), (559.0, 479.0), (100.3, 37.9)] {
        let (x, y) = crop.to_input(u, v);
        let (u2, v2) = crop.to_original(x, y);
        assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9);
    }
    // The centre maps to the centre; the corners to within half an input pixel of the edges.
    let (x, y) = crop.to_input(319.5, 239.5);
    assert!((x - 167.5).abs() < 1e-9 && (y - 167.5).abs() < 1e-9);
    let (u, v) = crop.to_original(0.0, 0.0);
    assert!((u - 80.0).abs() < 1.0 && v.abs() < 1.0);

    // A bright spot in the original lands where the mapping says after prepare().
    let (w, h) = (640, 480);
    let mut rgb = vec![0u8; w * h * 3];
    let depth = vec![0.5f32; w * h];
    for y in 298..302 {
        for x in 398..402 {
            rgb[(y * w + x) * 3] = 255;
        }
    }
    let prepared = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, 336).unwrap();
    let n = prepared.size;
    let (best, _) =
        prepared.rgb[..n * n].iter().enumerate().fold((0, f32::MIN), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
    let (u, v) = prepared.crop.to_original((best % n) as f64, (best / n) as f64);
    assert!((u - 399.5).abs() < 2.0 && (v - 299.5).abs() < 2.0, "spot at ({u}, {v})");
    // Scaled to [0, 1].
    assert_eq!(prepared.rgb.iter().copied().fold(f32::MIN, f32::max), 1.0);
    assert_eq!(prepared.rgb.iter().copied().fold(f32::MAX, f32::min), 0.0);
}

#[test]
fn prepare_scales_depth_and_marks_what_was_missing() {
    let (w, h) = (64, 48);
    let rgb = vec![100u8; w * h * 3];
    let mut depth: Vec<f32> = (0..w * h).map(|i| 0.5 + 0.001 * (i / w) as f32).collect();
    for x in 20..30 {
        depth[24 * w + x] = 0.0;
    }
    let p = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, 32).unwrap();
    assert!(p.depth.iter().all(|d| (0.0..=1.0).contains(d)));
    assert!(p.valid.contains(&0.0) && p.valid.iter().filter(|&&v| v == 1.0).count() > 900);
    assert!(p.raw_depth.iter().zip(&p.valid).all(|(r, v)| *v == 1.0 || *r == 0.0));
    assert!((p.depth_m(0.0) - p.depth_range.0).abs() < 1e-6 && p.depth_range.0 >= 0.5 && p.depth_range.1 <= 0.548);
    let none = vec![0.0f32; w * h];
    assert!(prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &none }, 32)
        .unwrap_err()
        .to_string()
        .contains("every depth pixel is missing"));
    assert!(prepare(&Frame { width: w, height: h, rgb: &rgb[1..], depth: &depth }, 32).is_err());
    assert!(prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, 64).is_err());
}

fn maps(n: usize) -> Maps {
    Maps {
        size: n,
        q: vec![0.0; n * n],
        cos: vec![1.0; n * n],
        sin: vec![0.0; n * n],
        width: vec![0.2; n * n],
        depth: vec![0.5; n * n],
        mask: None,
    }
}

#[test]
fn angles_decode_and_wrap_at_plus_minus_half_pi() {
    for phi in [0.0f32, 0.3, -0.7, FRAC_PI_4, -FRAC_PI_4, 1.5, -1.5] {
        assert!((decode_angle((2.0 * phi).cos(), (2.0 * phi).sin()) - phi).abs() < 1e-5, "{phi}");
    }
    // ±π/2 are the same grasp: both decode to one end of the range.
    let a = decode_angle((2.0 * FRAC_PI_2).cos(), (2.0 * FRAC_PI_2).sin());
    let b = decode_angle((-2.0 * FRAC_PI_2).cos(), (-2.0 * FRAC_PI_2).sin());
    assert!((a.abs() - FRAC_PI_2).abs() < 1e-5 && (b.abs() - FRAC_PI_2).abs() < 1e-5);
    // Smoothing cos/sin rather than the angle keeps a field of near-vertical grasps near-vertical
    // across the wrap: half the pixels at +89°, half at −89°.
    let n = 32;
    let mut m = maps(n);
    for i in 0..n * n {
        let phi: f32 = if i % 2 == 0 { 89f32.to_radians() } else { -89f32.to_radians() };
        m.cos[i] = (2.0 * phi).cos();
        m.sin[i] = (2.0 * phi).sin();
    }
    let (c, s) = (gaussian_blur(&m.cos, n, 2.0), gaussian_blur(&m.sin, n, 2.0));
    let i = 16 * n + 16;
    assert!((decode_angle(c[i], s[i]).abs() - FRAC_PI_2).abs() < 0.02);
}

#[test]
fn a_known_peak_becomes_a_grasp_with_metres_and_a_missing_depth_is_estimated() {
    let (w, h) = (64, 48);
    let rgb = vec![50u8; w * h * 3];
    let mut depth = vec![0.5f32; w * h];
    let prepared = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, 32).unwrap();
    let n = 32;
    let mut m = maps(n);
    // One bump of quality at input (20, 12), angle 0.4 rad there, width 0.2 × 150 = 30 input px.
    for y in 0..n {
        for x in 0..n {
            let r2 = (x as f32 - 20.0).powi(2) + (y as f32 - 12.0).powi(2);
            m.q[y * n + x] = 0.9 * (-r2 / 8.0).exp();
            m.cos[y * n + x] = 0.8f32.cos();
            m.sin[y * n + x] = 0.8f32.sin();
        }
    }
    let params = PostParams { min_distance: 4, width_over_q: Some(false), ..PostParams::default() };
    let g = grasps(&m, &prepared, &depth, w, 600.0, &params);
    assert_eq!(g.len(), 1, "{g:?}");
    let g = g[0];
    assert_eq!((g.x, g.y), (20, 12));
    assert!((g.angle - 0.4).abs() < 1e-4);
    let (u, v) = prepared.crop.to_original(20.0, 12.0);
    assert!((g.u as f64 - u).abs() < 1e-4 && (g.v as f64 - v).abs() < 1e-4);
    // 30 input px at 32/48 input px per original px → 45 original px; at 0.5 m and f = 600: 3.75 cm.
    assert!((g.width_px - 45.0).abs() < 0.1 && (g.width_m - 0.0375).abs() < 1e-4, "{g:?}");
    assert!(!g.depth_estimated && g.depth_m == 0.5);
    // Where the sensor has no depth at the peak, the network's estimate stands in.
    depth[(v.round() as usize) * w + u.round() as usize] = 0.0;
    let prepared = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, 32).unwrap();
    m.depth = vec![0.25; n * n];
    let mut m_far = m.clone();
    // Q is zeroed where raw depth was missing; the neighbourhood keeps the peak.
    m_far.q[12 * n + 20] = 0.95;
    let g = grasps(&m_far, &prepared, &depth, w, 600.0, &params);
    assert_eq!(g.len(), 1);
    let at_missing = g[0];
    let expected_depth = prepared.depth_m(0.25);
    if (at_missing.u.round(), at_missing.v.round()) == (u.round() as f32, v.round() as f32) {
        assert!(at_missing.depth_estimated && (at_missing.depth_m - expected_depth).abs() < 1e-6);
    } else {
        assert!(!at_missing.depth_estimated);
    }
}

#[test]
fn width_over_q_undoes_the_width_heads_shrinking_where_q_is_low() {
    let (w, h) = (64, 48);
    let (rgb, depth) = (vec![50u8; w * h * 3], vec![0.5f32; w * h]);
    let n = 32;
    let prepared = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, n).unwrap();
    let width_at = |peak_q: f32, width_over_q: bool| {
        let mut m = maps(n);
        for y in 0..n {
            for x in 0..n {
                let r2 = (x as f32 - 20.0).powi(2) + (y as f32 - 12.0).powi(2);
                m.q[y * n + x] = peak_q * (-r2 / 8.0).exp();
            }
        }
        let params = PostParams {
            min_distance: 4,
            threshold: 0.0,
            q_sigma: 0.0,
            width_over_q: Some(width_over_q),
            ..PostParams::default()
        };
        let g = grasps(&m, &prepared, &depth, w, 600.0, &params);
        assert_eq!((g[0].x, g[0].y), (20, 12));
        g[0].width_px
    };
    let plain = width_at(0.45, false);
    assert!((plain - 45.0).abs() < 0.1, "{plain}");
    // Q 0.45 at the peak: the width doubles and a bit.
    assert!((width_at(0.45, true) - 45.0 / 0.45).abs() < 0.1);
    // Q above 1 does not narrow it; Q near 0 widens it at most tenfold.
    assert!((width_at(1.5, true) - 45.0).abs() < 0.1);
    assert!((width_at(0.02, true) - 450.0).abs() < 0.5);
    // Unset, the network's width head decides: divided for the paper's width term, not for a
    // head trained inside the windows; set, the setting stands.
    let config = |width_head| Config { width_head, ..Config::paper(Variant::Full) };
    assert!(PostParams::default().width_over_q.is_none() && PostParams::default().divides_width_by_q());
    assert!(PostParams::default().for_network(&config(WidthHead::QTimesOpening)).divides_width_by_q());
    assert!(!PostParams::default().for_network(&config(WidthHead::Opening)).divides_width_by_q());
    let forced = PostParams { width_over_q: Some(true), ..PostParams::default() };
    assert!(forced.for_network(&config(WidthHead::Opening)).divides_width_by_q());
    let scaled = PostParams::default().for_network(&Config { width_scale_px: 40.0, ..config(WidthHead::Opening) });
    assert_eq!(scaled.width_scale_px, 40.0);
}

#[test]
fn a_peak_on_a_depth_hole_is_dropped_or_takes_the_estimated_depth_as_asked() {
    let (w, h) = (64, 48);
    let rgb = vec![50u8; w * h * 3];
    let mut depth = vec![0.5f32; w * h];
    let n = 32;
    let probe = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, n).unwrap();
    let (u, v) = probe.crop.to_original(20.0, 12.0);
    // A 9×9 hole around the peak's pixel.
    for y in v.round() as usize - 4..=v.round() as usize + 4 {
        for x in u.round() as usize - 4..=u.round() as usize + 4 {
            depth[y * w + x] = 0.0;
        }
    }
    let prepared = prepare(&Frame { width: w, height: h, rgb: &rgb, depth: &depth }, n).unwrap();
    let mut m = maps(n);
    for y in 0..n {
        for x in 0..n {
            let r2 = (x as f32 - 20.0).powi(2) + (y as f32 - 12.0).powi(2);
            m.q[y * n + x] = 0.9 * (-r2 / 8.0).exp();
        }
    }
    m.depth = vec![0.25; n * n];
    let zeroed = PostParams { min_distance: 4, zero_q_on_holes: true, ..PostParams::default() };
    let kept = PostParams { zero_q_on_holes: false, ..zeroed };
    // Zeroed: the best grasp left is off the hole, with measured depth.
    for g in grasps(&m, &prepared, &depth, w, 600.0, &zeroed) {
        assert!(!g.depth_estimated && (g.x, g.y) != (20, 12), "{g:?}");
    }
    // Kept: the peak itself, its depth the network's estimate.
    let g = grasps(&m, &prepared, &depth, w, 600.0, &kept)[0];
    assert_eq!((g.x, g.y), (20, 12));
    assert!(g.depth_estimated && (g.depth_m - prepared.depth_m(0.25)).abs() < 1e-6, "{g:?}");
}

#[test]
fn peaks_keep_their_distance_and_threshold() {
    let n = 50;
    let mut q = vec![0.0f32; n * n];
    q[10 * n + 10] = 0.9;
    q[10 * n + 14] = 0.8; // too close to the first
    q[30 * n + 30] = 0.5;
    q[40 * n + 20] = 0.15; // below the threshold
    q[n + 1] = 0.99; // on the border, at (1, 1)
    let p = peaks(&q, n, 5, 5, 0.2, 10);
    assert_eq!(p.iter().map(|&(x, y, _)| (x, y)).collect::<Vec<_>>(), [(10, 10), (30, 30)]);
    assert_eq!(peaks(&q, n, 5, 5, 0.2, 1).len(), 1);
    // With a border of 0 or 1 the corner peak is found: its window is clipped at the edge.
    for border in [0, 1] {
        let p = peaks(&q, n, 5, border, 0.2, 10);
        assert_eq!(p.iter().map(|&(x, y, _)| (x, y)).collect::<Vec<_>>(), [(1, 1), (10, 10), (30, 30)]);
    }
    // The default border keeps a peak at its distance from the edge and drops one closer.
    let b = PostParams::default().border;
    assert!(b > 0 && b < 20, "the default border is neither none nor GG-CNN's 20: {b}");
    let mut near = vec![0.0f32; n * n];
    near[b * n + b] = 0.6; // (b, b): b from the top and the left edge
    near[40 * n + n - b] = 0.7; // (n - b, 40): b - 1 from the right edge
    let p = peaks(&near, n, 5, b, 0.2, 10);
    assert_eq!(p.iter().map(|&(x, y, _)| (x, y)).collect::<Vec<_>>(), [(b, b)]);
    // A peak beside the edge still has to be the largest of its clipped window.
    let mut edge = vec![0.0f32; n * n];
    edge[3 * n] = 0.7; // (0, 3), at the edge
    edge[5 * n + 2] = 0.9; // (2, 5), within its window
    let p = peaks(&edge, n, 5, 0, 0.2, 10);
    assert_eq!(p.iter().map(|&(x, y, _)| (x, y)).collect::<Vec<_>>(), [(2, 5)]);
    // A plateau yields peaks no closer than the distance.
    let flat = vec![0.5f32; n * n];
    let p = peaks(&flat, n, 5, 5, 0.2, 100);
    assert!(p.len() > 1);
    for (i, a) in p.iter().enumerate() {
        for b in &p[i + 1..] {
            assert!(a.0.abs_diff(b.0).max(a.1.abs_diff(b.1)) > 5);
        }
    }
}

#[test]
fn a_turned_zoomed_crop_maps_back_and_forth_and_its_steps_agree() {
    let crop = CropResize::around(300.0, 250.0, 400.0, 0.7, 128);
    let steps = crop.steps();
    for (x, y) in [(0usize, 0usize), (127, 5), (64, 64), (10, 120)] {
        let (u, v) = crop.to_original(x as f64, y as f64);
        let (x2, y2) = crop.to_input(u, v);
        assert!((x2 - x as f64).abs() < 1e-9 && (y2 - y as f64).abs() < 1e-9);
        let (su, sv) = steps.at(x, y);
        assert!((su - u).abs() < 1e-9 && (sv - v).abs() < 1e-9);
    }
    // The centre stays; content turned anticlockwise as seen: an original point to the right of
    // the centre appears up and to the right in the input (image y down).
    let (cx, cy) = crop.to_input(300.0, 250.0);
    assert!((cx - 63.5).abs() < 1e-9 && (cy - 63.5).abs() < 1e-9);
    let (rx, ry) = crop.to_input(400.0, 250.0);
    let s = crop.scale() * 100.0;
    assert!((rx - (63.5 + s * 0.7f64.cos())).abs() < 1e-9 && (ry - (63.5 - s * 0.7f64.sin())).abs() < 1e-9);
}

#[test]
fn post_processing_that_cannot_work_is_refused_naming_the_field() {
    assert_eq!(PostParams::default().validate(), Ok(()));
    let zero = PostParams { q_sigma: 0.0, ..PostParams::default() };
    assert_eq!(zero.validate(), Ok(()), "0 is no blur");
    for bad in [f32::NAN, f32::INFINITY, -1.0] {
        let e = PostParams { angle_sigma: bad, ..PostParams::default() }.validate().unwrap_err();
        assert_eq!(e.field, "angle_sigma");
        assert!(e.named("--angle-sigma").starts_with("--angle-sigma: ") && e.problem.contains("not a σ"), "{e}");
    }
    let e = PostParams { top_k: 0, ..PostParams::default() }.validate().unwrap_err();
    assert_eq!(e.to_string(), "top_k: must be at least 1, got 0");
}
