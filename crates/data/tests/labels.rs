//! The paper's labels on analytic masks: centre, angle and opening within a pixel and a degree.

use std::f64::consts::{FRAC_PI_2, PI};

use ugrasp_data::{angle_difference, grasp_maps, label_objects, ObjectLabel};

const W: usize = 320;
const H: usize = 240;

/// A mask of the pixels whose centres satisfy `inside`.
fn mask_of(inside: impl Fn(f64, f64) -> bool) -> Vec<u8> {
    (0..W * H).map(|i| u8::from(inside((i % W) as f64, (i / W) as f64))).collect()
}

fn only_label(mask: &[u8]) -> ObjectLabel {
    let labels = label_objects(mask, W, H, 1);
    assert_eq!(labels.len(), 1, "one object");
    labels.into_iter().next().unwrap()
}

fn assert_label(l: &ObjectLabel, centre: [f64; 2], angle: f64, width: f64, what: &str) {
    let d = (l.centre[0] - centre[0]).hypot(l.centre[1] - centre[1]);
    assert!(d <= 1.0, "{what}: centre {:?}, expected {centre:?}", l.centre);
    let da = angle_difference(l.angle, angle).to_degrees();
    eprintln!("{what}: centre off by {d:.2} px, angle by {da:.2}°, width by {:.2} px", l.width_px - width);
    assert!(da <= 1.0, "{what}: angle {:.2}°, expected {:.2}°", l.angle.to_degrees(), angle.to_degrees());
    assert!((l.width_px - width).abs() <= 1.0, "{what}: width {:.2} px, expected {width:.2}", l.width_px);
    assert!((-FRAC_PI_2..FRAC_PI_2).contains(&l.angle), "{what}: angle {} outside [−π/2, π/2)", l.angle);
}

#[test]
fn an_axis_aligned_ellipse_is_grasped_across_its_minor_axis() {
    let (cx, cy, a, b) = (150.3, 120.7, 60.0, 25.0);
    let l = only_label(&mask_of(|x, y| ((x - cx) / a).powi(2) + ((y - cy) / b).powi(2) <= 1.0));
    assert_label(&l, [cx, cy], FRAC_PI_2, 2.0 * b, "ellipse");
}

#[test]
fn a_rotated_rectangle_is_grasped_across_its_short_side() {
    // 100 × 40 px, its long side turned 30° anticlockwise as seen (image y down).
    let (cx, cy, turn) = (160.0, 118.0, 30f64.to_radians());
    let (ux, uy) = (turn.cos(), -turn.sin());
    let l = only_label(&mask_of(|x, y| {
        let (dx, dy) = (x - cx, y - cy);
        (dx * ux + dy * uy).abs() <= 50.0 && (-dx * uy + dy * ux).abs() <= 20.0
    }));
    assert_label(&l, [cx, cy], turn + FRAC_PI_2, 40.0, "rectangle");
}

#[test]
fn a_disc_is_grasped_through_its_centre() {
    let (cx, cy, r) = (100.0, 90.0, 30.0);
    let l = only_label(&mask_of(|x, y| (x - cx).hypot(y - cy) <= r));
    // Any angle is shortest; the centre and the diameter are what is fixed.
    let d = (l.centre[0] - cx).hypot(l.centre[1] - cy);
    assert!(d <= 1.0, "disc centre {:?}", l.centre);
    assert!((l.width_px - 2.0 * r).abs() <= 1.0, "disc width {}", l.width_px);
}

/// Where the line from `p` along `d` first meets the polygon's boundary (analytic).
fn ray_to_polygon(poly: &[[f64; 2]], p: [f64; 2], d: [f64; 2]) -> f64 {
    let mut best = f64::INFINITY;
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let den = d[0] * e[1] - d[1] * e[0];
        if den.abs() < 1e-12 {
            continue;
        }
        let w = [a[0] - p[0], a[1] - p[1]];
        let t = (w[0] * e[1] - w[1] * e[0]) / den;
        let s = (w[0] * d[1] - w[1] * d[0]) / den;
        if t > 1e-9 && (-1e-9..=1.0 + 1e-9).contains(&s) {
            best = best.min(t);
        }
    }
    best
}

#[test]
fn an_l_shape_gets_the_minimum_rectangle_centre_and_the_shortest_chord_through_it() {
    // Two bars of pixels: x 40…160 × y 40…100 and x 40…100 × y 40…160 (pixel centres).
    let inside = |x: f64, y: f64| {
        ((40.0..=160.0).contains(&x) && (40.0..=100.0).contains(&y))
            || ((40.0..=100.0).contains(&x) && (40.0..=160.0).contains(&y))
    };
    let l = only_label(&mask_of(inside));
    // The expected values from the exact outline (pixel edges), independently of the crate:
    // the minimum-area rectangle has a side along a hull edge; try each.
    let outline: [[f64; 2]; 6] =
        [[39.5, 39.5], [160.5, 39.5], [160.5, 100.5], [100.5, 100.5], [100.5, 160.5], [39.5, 160.5]];
    let hull: [[f64; 2]; 5] = [[39.5, 39.5], [160.5, 39.5], [160.5, 100.5], [100.5, 160.5], [39.5, 160.5]];
    let mut best = (f64::INFINITY, [0.0, 0.0]);
    for k in 0..hull.len() {
        let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let (u, v) = ([(b[0] - a[0]) / len, (b[1] - a[1]) / len], [-(b[1] - a[1]) / len, (b[0] - a[0]) / len]);
        let proj = |q: [f64; 2], e: [f64; 2]| q[0] * e[0] + q[1] * e[1];
        let (us, vs): (Vec<f64>, Vec<f64>) = hull.iter().map(|&q| (proj(q, u), proj(q, v))).unzip();
        let range = |s: &[f64]| {
            (s.iter().copied().fold(f64::INFINITY, f64::min), s.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        };
        let ((u0, u1), (v0, v1)) = (range(&us), range(&vs));
        let area = (u1 - u0) * (v1 - v0);
        if area < best.0 - 1e-9 {
            let (mu, mv) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
            best = (area, [mu * u[0] + mv * v[0], mu * u[1] + mv * v[1]]);
        }
    }
    let centre = best.1;
    assert!(inside(centre[0].round(), centre[1].round()), "the L's rectangle centre {centre:?} lies on it");
    let mut shortest = (f64::INFINITY, 0.0);
    for k in 0..3600 {
        let a = -FRAC_PI_2 + PI * f64::from(k) / 3600.0;
        let d = [a.cos(), -a.sin()];
        let len = ray_to_polygon(&outline, centre, d) + ray_to_polygon(&outline, centre, [-d[0], -d[1]]);
        if len < shortest.0 {
            shortest = (len, a);
        }
    }
    assert_label(&l, centre, shortest.1, shortest.0, "L-shape");
}

#[test]
fn each_object_gets_its_window_and_the_maps_fill_it() {
    // Two discs, values 1 and 2.
    let mask: Vec<u8> = (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f64, (i / W) as f64);
            if (x - 80.0).hypot(y - 120.0) <= 20.0 {
                1
            } else if (x - 220.0).hypot(y - 120.0) <= 30.0 {
                2
            } else {
                0
            }
        })
        .collect();
    let labels = label_objects(&mask, W, H, 1);
    assert_eq!(labels.iter().map(|l| l.index).collect::<Vec<_>>(), vec![1, 2]);
    let windows: Vec<_> = labels.iter().map(|l| l.window()).collect();
    let maps = grasp_maps(&windows, W, H, 150.0);
    for l in &labels {
        let i = l.centre[1].round() as usize * W + l.centre[0].round() as usize;
        assert_eq!(maps.q[i], 1.0);
        assert!((maps.opening[i] - (l.width_px / 150.0) as f32).abs() < 1e-6);
        let (c, s) = ((2.0 * l.angle).cos() as f32, (2.0 * l.angle).sin() as f32);
        assert!((maps.cos[i] - c).abs() < 1e-6 && (maps.sin[i] - s).abs() < 1e-6);
        // The window: the full line long, half as wide: inside at 0.45 × length along the
        // line, outside at 0.3 × length across it.
        let (dx, dy) = (l.angle.cos(), -l.angle.sin());
        let at = |t: f64, n: f64| {
            let (x, y) = (l.centre[0] + dx * t - dy * n, l.centre[1] + dy * t + dx * n);
            maps.q[y.round() as usize * W + x.round() as usize]
        };
        assert_eq!(at(0.45 * l.width_px, 0.0), 1.0);
        assert_eq!(at(0.0, 0.3 * l.width_px), 0.0);
        assert_eq!(at(0.0, 0.2 * l.width_px), 1.0);
    }
    // The window's area is π·a·b = π·(L/2)·(L/4) within a few per cent.
    let ones = maps.q.iter().filter(|&&q| q == 1.0).count() as f64;
    let expected: f64 = labels.iter().map(|l| PI * l.width_px * l.width_px / 8.0).sum();
    assert!((ones / expected - 1.0).abs() < 0.06, "{ones} px in windows, {expected:.0} expected");
}

#[test]
fn the_angle_weight_is_zero_on_a_disc_and_full_on_a_bar() {
    let (w, h) = (W, H);
    let mask: Vec<u8> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            if (x - 80.0).hypot(y - 120.0) <= 30.0 {
                1
            } else if (x - 220.0).abs() <= 15.0 && (y - 120.0).abs() <= 60.0 {
                2
            } else {
                0
            }
        })
        .collect();
    let labels = label_objects(&mask, w, h, 1);
    let (disc, bar) = (&labels[0], &labels[1]);
    assert!(disc.elongation() < 0.05, "disc elongation {}", disc.elongation());
    assert!((bar.elongation() - 0.75).abs() < 0.02, "bar 30 × 120 px: elongation {}", bar.elongation());
    let maps = grasp_maps(&labels.iter().map(|l| l.window()).collect::<Vec<_>>(), w, h, 150.0);
    let at = |l: &ObjectLabel| maps.angle_weight[l.centre[1].round() as usize * w + l.centre[0].round() as usize];
    assert!(at(disc) < 0.2, "disc centre weight {}", at(disc));
    assert_eq!(at(bar), 1.0);
    // Outside every window the angle terms keep their weight (they teach 0 there).
    assert_eq!(maps.angle_weight[5 * w + 5], 1.0);
}

/// A bottle seen from above, off the optical axis: its body a disc at 0.70 m, its cap a disc
/// at 0.60 m, and between them the side of the neck the camera sees beside the cap, a strip
/// running from the cap towards the image centre at 0.60–0.64 m.
fn bottle_from_above() -> (Vec<u8>, Vec<f32>) {
    let (body, cap) = ([200.0, 150.0], [210.0, 155.0]);
    let mut mask = vec![0u8; W * H];
    let mut depth = vec![0.9f32; W * H];
    for i in 0..W * H {
        let (x, y) = ((i % W) as f64, (i / W) as f64);
        let in_disc = |c: [f64; 2], r: f64| (x - c[0]).hypot(y - c[1]) <= r;
        // The neck's side: within the neck's radius of the segment from the cap 20 px left.
        let along = (cap[0] - x).clamp(0.0, 20.0);
        let on_side = (x - (cap[0] - along)).hypot(y - cap[1]) <= 8.0 && x <= cap[0];
        if in_disc(cap, 8.0) {
            (mask[i], depth[i]) = (1, 0.60);
        } else if on_side {
            (mask[i], depth[i]) = (1, 0.60 + 0.04 * (along / 20.0) as f32);
        } else if in_disc(body, 45.0) {
            (mask[i], depth[i]) = (1, 0.70);
        }
    }
    (mask, depth)
}

#[test]
fn within_reach_keeps_what_the_fingers_reach_below_each_objects_top() {
    let (mask, mut depth) = bottle_from_above();
    // A pixel of the cap without depth is left out; so is the body, 10 cm below the cap.
    let hole = 155 * W + 212;
    depth[hole] = 0.0;
    let reach = ugrasp_data::within_reach(&mask, &depth, W, H, 0.045, 1);
    assert_eq!(reach[hole], 0, "no depth: left out");
    let kept = (0..W * H).filter(|&i| reach[i] == 1).count();
    let near = (0..W * H).filter(|&i| mask[i] == 1 && depth[i] > 0.0 && depth[i] <= 0.645).count();
    assert_eq!(kept, near, "every pixel within 4.5 cm of the cap, nothing else");
    assert!(kept > 0 && kept < mask.iter().filter(|&&m| m == 1).count() / 4, "the body is left out: {kept}");
    // A reach past the body keeps the whole object but the hole.
    let all = ugrasp_data::within_reach(&mask, &depth, W, H, 0.2, 1);
    assert_eq!(all.iter().filter(|&&m| m == 1).count(), mask.iter().filter(|&&m| m == 1).count() - 1);
    // An object smaller than the least area is left out; a mask of another size gives nothing.
    assert!(ugrasp_data::within_reach(&mask, &depth, W, H, 0.045, W * H).iter().all(|&m| m == 0));
    assert!(ugrasp_data::within_reach(&mask[1..], &depth, W, H, 0.045, 1).iter().all(|&m| m == 0));
}

#[test]
fn the_reach_label_goes_through_the_top_across_what_the_fingers_reach() {
    let (mask, depth) = bottle_from_above();
    let paper = only_label(&mask);
    let reach = ugrasp_data::label_objects_within_reach(&mask, &depth, W, H, 0.045, 1);
    assert_eq!(reach.len(), 1);
    let l = &reach[0];
    // Through the cap's centre (not the middle of the cap and the neck's side beside it, 10 px
    // off), across the neck: the strip's 16 px, not the body's 90.
    assert_label(l, [210.0, 155.0], FRAC_PI_2, 16.0, "bottle from above");
    assert!((paper.width_px - 90.0).abs() <= 1.5, "the paper's label spans the body: {}", paper.width_px);
    // An object whose visible depth spans less than the reach: the paper's label.
    let (cx, cy, a, b) = (150.3, 120.7, 60.0, 25.0);
    let ellipse = mask_of(|x, y| ((x - cx) / a).powi(2) + ((y - cy) / b).powi(2) <= 1.0);
    let flat: Vec<f32> = ellipse.iter().map(|&m| if m > 0 { 0.5 } else { 0.9 }).collect();
    let same = ugrasp_data::label_objects_within_reach(&ellipse, &flat, W, H, 0.045, 1);
    assert_eq!(same.len(), 1);
    let p = only_label(&ellipse);
    assert!(angle_difference(same[0].angle, p.angle) < 1e-3 && (same[0].width_px - p.width_px).abs() < 0.1);
    assert!((same[0].centre[0] - p.centre[0]).hypot(same[0].centre[1] - p.centre[1]) < 0.5);
}
