//! The plane fit on exactly rendered scenes: tilted planes, a sphere, noise, holes, edges;
//! and the shortest-arc rotation on cases computed by hand.

use ugrasp_normal_est::scenes::{render, tilted_plane, Surface, CAMERA, HEIGHT, WIDTH};
use ugrasp_normal_est::{approach_rotation, estimate_normal, shortest_arc, DepthView, NormalError, NormalParams};
use ugrasp_robot::nalgebra::{UnitQuaternion, Vector3};
use ugrasp_robot::SplitMix;

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

fn view(depth: &[f32]) -> DepthView<'_> {
    DepthView { width: WIDTH, height: HEIGHT, depth }
}

/// Error (degrees) of the estimate at (u, v) against the surface's true normal.
fn error_at(depth: &[f32], surface: &Surface, u: f64, v: f64, params: &NormalParams) -> f64 {
    let est = estimate_normal(&view(depth), &CAMERA, u, v, params).unwrap();
    let z = surface.depth_at(&CAMERA, u, v).unwrap();
    let truth = surface.normal_at(&CAMERA.back_project(u, v, z));
    assert!(est.normal.dot(&est.point) < 0.0, "normal does not face the camera");
    angle_deg(&est.normal, &truth)
}

#[test]
fn planes_at_known_tilts_within_a_degree() {
    let params = NormalParams::default();
    for tilt_deg in [0.0f64, 15.0, 30.0, 45.0, 60.0] {
        for axis in [0.0, 1.0, 2.5] {
            let plane = tilted_plane(0.5, tilt_deg.to_radians(), axis);
            let depth = render(&[plane]);
            for (u, v) in [(320.0, 240.0), (100.0, 80.0), (600.0, 400.0)] {
                if plane.depth_at(&CAMERA, u, v).is_some_and(|z| (0.2..1.5).contains(&z)) {
                    let e = error_at(&depth, &plane, u, v, &params);
                    assert!(e < 1.0, "tilt {tilt_deg}° axis {axis}: {e}° at ({u}, {v})");
                }
            }
        }
    }
}

#[test]
fn a_sphere_gives_normals_along_its_radius() {
    let sphere = Surface::Sphere { centre: Vector3::new(0.02, -0.01, 0.6), radius: 0.1 };
    let depth = render(&[sphere]);
    let params = NormalParams { radius: 4, ..NormalParams::default() };
    // Pixels from the sphere's centre out to 60° from the view direction.
    for (u, v) in [(340.0, 229.0), (380.0, 229.0), (420.0, 250.0), (300.0, 180.0), (340.0, 290.0)] {
        let e = error_at(&depth, &sphere, u, v, &params);
        assert!(e < 1.0, "{e}° at ({u}, {v})");
    }
}

#[test]
fn a_noisy_plane_stays_within_the_stated_bound() {
    // σ = 1 mm of depth noise at 0.5 m (about the SR300's), default window (15×15 samples at
    // stride 2, 29 px wide). Theory: slope error ≈ σ / (lateral spread · √N) ≈ 0.6° per axis.
    // Stated bound: mean error under 1°, worst of 200 pixels under 4° (measured: 0.70°, 2.53°).
    let plane = tilted_plane(0.5, 30f64.to_radians(), 0.7);
    let mut noise = SplitMix(7);
    let depth: Vec<f32> = render(&[plane]).iter().map(|&d| d + (0.001 * noise.normal()) as f32).collect();
    let params = NormalParams::default();
    let errors: Vec<f64> = (0..200)
        .map(|_| (40.0 + noise.uniform() * 560.0, 40.0 + noise.uniform() * 400.0))
        .map(|(u, v)| error_at(&depth, &plane, u, v, &params))
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().copied().fold(0.0, f64::max);
    eprintln!("noisy plane: mean {mean:.2}°, worst {worst:.2}° over {} pixels", errors.len());
    assert!(mean < 1.0 && worst < 4.0, "mean {mean:.2}°, worst {worst:.2}°");
}

#[test]
fn a_plane_with_holes_even_at_the_pixel() {
    let plane = tilted_plane(0.6, 40f64.to_radians(), 2.0);
    let mut depth = render(&[plane]);
    let mut noise = SplitMix(3);
    for d in depth.iter_mut() {
        if noise.uniform() < 0.4 {
            *d = f32::NAN;
        }
    }
    for v in 237..=243 {
        for u in 317..=323 {
            depth[v * WIDTH + u] = if u % 2 == 0 { 0.0 } else { f32::NAN };
        }
    }
    let e = error_at(&depth, &plane, 320.0, 240.0, &NormalParams::default());
    assert!(e < 1.0, "{e}°");
}

#[test]
fn a_pixel_on_a_depth_edge_takes_its_own_surface() {
    // A box face 0.4 m away on the left of column 320, a tilted table 0.6 m away behind it.
    let table = tilted_plane(0.6, 35f64.to_radians(), 1.0);
    let face = Surface::Plane { point: Vector3::new(0.0, 0.0, 0.4), normal: Vector3::new(0.1, 0.0, -1.0).normalize() };
    let mut depth = render(&[table]);
    let face_depth = render(&[face]);
    for v in 0..HEIGHT {
        for u in 0..320 {
            depth[v * WIDTH + u] = face_depth[v * WIDTH + u];
        }
    }
    let params = NormalParams::default();
    assert!(error_at(&depth, &face, 319.0, 240.0, &params) < 1.0);
    assert!(error_at(&depth, &table, 320.0, 240.0, &params) < 1.0);
}

#[test]
fn errors_outside_the_image_and_with_too_few_points() {
    let depth = render(&[tilted_plane(0.5, 0.0, 0.0)]);
    let params = NormalParams::default();
    for (u, v) in [(-1.0, 10.0), (640.0, 10.0), (10.0, 480.0), (f64::NAN, 1.0)] {
        assert!(matches!(
            estimate_normal(&view(&depth), &CAMERA, u, v, &params),
            Err(NormalError::OutsideImage { .. })
        ));
    }
    let mut sparse = vec![f32::NAN; WIDTH * HEIGHT];
    for i in 0..5 {
        sparse[240 * WIDTH + 316 + 2 * i] = 0.5; // on the default stride of 2
    }
    let err = estimate_normal(&view(&sparse), &CAMERA, 320.0, 240.0, &params).unwrap_err();
    assert_eq!(err, NormalError::TooFewPoints { u: 320.0, v: 240.0, found: 5, needed: 12 });
    assert!(err.to_string().contains("only 5 valid neighbours"));
    // The corner pixel has a clipped window but still fits.
    assert!(estimate_normal(&view(&depth), &CAMERA, 0.0, 0.0, &params).is_ok());
}

#[test]
fn shortest_arc_on_hand_computed_cases() {
    let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
    assert!(shortest_arc(&z, &z).angle() < 1e-12);
    // z onto x: a quarter turn about +y, q = (w, x, y, z) = (cos 45°, 0, sin 45°, 0).
    let q = shortest_arc(&z, &x);
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert!((q.w - h).abs() < 1e-12 && q.i.abs() < 1e-12 && (q.j - h).abs() < 1e-12 && q.k.abs() < 1e-12, "{q:?}");
    // x onto y: a quarter turn about +z.
    let q = shortest_arc(&x, &y);
    assert!((q.w - h).abs() < 1e-12 && (q.k - h).abs() < 1e-12, "{q:?}");
    // Opposite vectors: a half turn, about an axis perpendicular to the first.
    for a in [z, x, Vector3::new(1.0, 2.0, -3.0).normalize()] {
        let q = shortest_arc(&a, &-a);
        assert!(((q * a) + a).norm() < 1e-12, "{a:?} → {:?}", q * a);
        assert!((q.angle() - std::f64::consts::PI).abs() < 1e-9);
        assert!(q.axis().unwrap().dot(&a).abs() < 1e-12);
    }
    // Random pairs: lands on the target, by the angle between them, about their common normal.
    let mut noise = SplitMix(11);
    for _ in 0..100 {
        let mut random = || Vector3::new(noise.normal(), noise.normal(), noise.normal()).normalize();
        let (a, b) = (random(), random());
        let q = shortest_arc(&a, &b);
        assert!((q * a - b).norm() < 1e-9);
        assert!((q.angle() - a.dot(&b).acos()).abs() < 1e-9);
    }
    // The approach rotation takes the optical axis onto the inward normal.
    let n = Vector3::new(0.3, -0.2, -1.0).normalize();
    let q: UnitQuaternion<f64> = approach_rotation(&n);
    assert!((q * z + n).norm() < 1e-12);
}
