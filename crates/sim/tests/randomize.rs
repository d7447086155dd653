//! The randomized world: each factor changes the image within its range, a seed repeats byte
//! for byte, the depth models' statistics are what their parameters say, and bad world files
//! are refused with the file and key named.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{camera, object, scene_of};
use ugrasp_robot::nalgebra::Vector3;
use ugrasp_robot::SplitMix;
use ugrasp_sim::synth::{generate, synthesize, SynthConfig, SynthView};
use ugrasp_sim::{
    looking_down, render, render_lit, DepthSensor, ImageEffects, Light, Lighting, Scene, Shape, Texture, View,
    WorldRanges,
};

fn shipped_world() -> WorldRanges {
    WorldRanges::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/world/randomized.toml")).unwrap()
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n.max(1) as f64
}

fn luminance(rgb: &[u8]) -> f64 {
    mean(rgb.iter().map(|&c| f64::from(c)))
}

/// A box 6 cm tall standing in the middle of the small camera's view from 0.5 m.
fn box_view(lighting: &Lighting) -> View {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.03, 0.03, 0.03) }, 0.0, -0.5)]);
    render_lit(&scene, &camera(), &looking_down(0.0, -0.5, 0.5), lighting, 1)
}

#[test]
fn the_shipped_world_file_says_what_the_defaults_say() {
    assert_eq!(shipped_world(), WorldRanges::default());
    assert_eq!(WorldRanges::default().validate(), Ok(()));
}

#[test]
fn shadows_darken_the_table_beside_an_object_only_where_the_light_is_blocked() {
    // A low light from +x: the box's shadow falls on the table towards −x.
    let light = Light { direction: Vector3::new(1.0, 0.0, 0.6).normalize(), color: [0.7; 3] };
    let lit = Lighting { lights: vec![light], ambient: 0.3, shadows: false };
    let shaded = Lighting { shadows: true, ..lit.clone() };
    let (a, b) = (box_view(&lit), box_view(&shaded));
    let w = a.width;
    let pixel = |v: &View, u: usize, row: usize| luminance(&v.color[(row * w + u) * 3..(row * w + u) * 3 + 3]);
    // The box spans about u 72–87 at v 60; the shadow reaches 0.06/0.6·0.8 = 8 cm to its −x side
    // (image −u looking down with x along the base's x).
    let (row, beside, far) = (60, 66, 150);
    assert_eq!(a.mask[row * w + beside], 0, "the pixel beside is table");
    assert!(pixel(&b, beside, row) < 0.7 * pixel(&a, beside, row), "no shadow beside the box");
    assert_eq!(pixel(&b, far, row), pixel(&a, far, row), "a shadow far from the box");
    // The depth and mask are the renderer's, whatever the light.
    assert_eq!(a.depth, b.depth);
    assert_eq!(a.mask, b.mask);
}

#[test]
fn lights_add_and_take_their_colour() {
    let white = Lighting::single(Vector3::z(), 0.2, 0.6);
    let warm = Lighting {
        lights: vec![Light { direction: Vector3::z(), color: [0.66, 0.6, 0.54] }],
        ambient: 0.2,
        shadows: false,
    };
    let two = Lighting { lights: vec![white.lights[0], white.lights[0]], ..white.clone() };
    let table = |l: &Lighting| {
        let v = render_lit(&Scene::empty(0.0, 0), &camera(), &looking_down(0.0, -0.5, 0.5), l, 1);
        let channel = |c: usize| mean(v.color.chunks(3).map(|p| f64::from(p[c])));
        [channel(0), channel(1), channel(2)]
    };
    let (w, r, t) = (table(&white), table(&warm), table(&two));
    assert!(r[0] > w[0] && r[2] < w[2], "a warm light: more red, less blue ({r:?} vs {w:?})");
    assert!(t.iter().zip(&w).all(|(t, w)| t > &(w * 1.4)), "two lights brighter than one ({t:?} vs {w:?})");
}

#[test]
fn every_table_look_is_a_pattern_of_its_own() {
    let ranges = WorldRanges::default();
    // Per look: the largest spread of the table's pixels over its draws, and one image.
    let mut seen: BTreeMap<String, (f64, Vec<u8>)> = BTreeMap::new();
    let mut rng = SplitMix(3);
    for _ in 0..150 {
        let look = ranges.draw_look(&mut rng);
        let scene = Scene { table: look.table, ..Scene::empty(0.0, 0) };
        let view = render(&scene, &camera(), &looking_down(0.0, -0.5, 0.5), 1);
        // The spread of the pixels' brightness (summed over the channels).
        let spread = {
            let sums: Vec<f64> = view.color.chunks(3).map(|p| p.iter().map(|&c| f64::from(c)).sum()).collect();
            let m = mean(sums.iter().cloned());
            mean(sums.iter().map(|s| (s - m).powi(2))).sqrt()
        };
        // A plain table is one colour (light falls evenly on a plane).
        if look.table_look == "plain" {
            assert!(spread < 0.5, "plain table varies: σ {spread}");
        }
        let entry = seen.entry(look.table_look.clone()).or_insert((0.0, view.color.clone()));
        entry.0 = entry.0.max(spread);
    }
    assert_eq!(seen.len(), 5, "looks drawn: {:?}", seen.keys().collect::<Vec<_>>());
    for (look, (spread, _)) in &seen {
        assert!(look == "plain" || *spread > 3.0, "{look} shows no pattern: σ {spread}");
    }
    let images: Vec<&Vec<u8>> = seen.values().map(|(_, image)| image).collect();
    assert!(images.iter().enumerate().all(|(i, a)| images[i + 1..].iter().all(|b| a != b)));
    // A texture's colour comes from its two colours only where it says so.
    let speckle = Texture::Speckle { cell_m: 0.01, density: 0.0, second: [0.0; 3] };
    let m = ugrasp_sim::Material { color: [0.5; 3], texture: speckle, shiny: false };
    assert_eq!(m.albedo_at(&Vector3::new(0.123, 0.456, 0.0)), [0.5; 3]);
}

#[test]
fn image_effects_do_what_they_say_and_only_that() {
    let view = box_view(&Lighting::default());
    let base = view.color.clone();
    let none = ImageEffects { gain: 1.0, white_balance: [1.0; 3], blur_sigma_px: 0.0, noise_sigma: 0.0, noise_seed: 1 };
    let apply = |e: &ImageEffects| {
        let mut c = base.clone();
        e.apply(&mut c, view.width);
        c
    };
    assert_eq!(apply(&none), base, "no effect changes nothing");
    let brighter = apply(&ImageEffects { gain: 1.3, ..none.clone() });
    let ratio = luminance(&brighter) / luminance(&base);
    assert!((ratio - 1.3).abs() < 0.05, "exposure ×1.3 gave ×{ratio}");
    // Blur: the box's edges soften (less energy in the differences between neighbours), the
    // mean stays.
    let gradient =
        |c: &[u8]| mean(c.chunks(3).zip(c.chunks(3).skip(1)).map(|(a, b)| (f64::from(a[0]) - f64::from(b[0])).powi(2)));
    let blurred = apply(&ImageEffects { blur_sigma_px: 1.2, ..none.clone() });
    assert!(gradient(&blurred) < 0.8 * gradient(&base));
    assert!((luminance(&blurred) - luminance(&base)).abs() < 1.0);
    // Noise: σ in units of full scale.
    let noisy = apply(&ImageEffects { noise_sigma: 0.02, ..none.clone() });
    let sigma = mean(noisy.iter().zip(&base).map(|(a, b)| (f64::from(*a) - f64::from(*b)).powi(2))).sqrt() / 255.0;
    assert!((sigma - 0.02).abs() < 0.004, "noise σ {sigma}");
    assert_eq!(noisy, apply(&ImageEffects { noise_sigma: 0.02, ..none.clone() }), "the same seed, the same noise");
}

#[test]
fn drawn_views_stay_inside_their_ranges() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let world = shipped_world();
    let config = SynthConfig { world: Some(world.clone()), ..SynthConfig::default() };
    let (mut pitches, mut fovs, mut models, mut lights) = (Vec::new(), Vec::new(), BTreeMap::new(), BTreeMap::new());
    for i in 0..120 {
        let v = SynthView::of(&config, &camera, 9, i);
        let fov = 2.0 * (f64::from(v.camera.height) / 2.0 / v.camera.fy).atan().to_degrees();
        assert!((world.camera.vertical_fov_deg[0] - 1e-9..=world.camera.vertical_fov_deg[1] + 1e-9).contains(&fov));
        assert!((v.camera.cx - 319.5).abs() <= 10.0 && (v.camera.cy - 239.5).abs() <= 10.0);
        fovs.push(fov);
        if !v.side {
            let pitch = 90.0 - v.elevation_deg;
            assert!((0.0..=45.0).contains(&pitch), "pitch {pitch}");
            // The optical axis is that far from straight down.
            let axis = v.base_t_camera.rotation * Vector3::z();
            assert!((axis.dot(&-Vector3::z()).acos().to_degrees() - pitch).abs() < 1e-6);
            pitches.push(pitch);
        }
        let n = v.look.lighting.lights.len();
        assert!((1..=3).contains(&n));
        let total: f64 = v.look.lighting.lights.iter().map(|l| l.color[1]).sum();
        assert!((0.4 - 1e-9..=0.9 + 1e-9).contains(&total), "summed strength {total}");
        *lights.entry(n).or_insert(0) += 1;
        *models.entry(v.look.depth_model.clone()).or_insert(0) += 1;
    }
    let spread = |x: &[f64]| x.iter().cloned().fold(f64::MIN, f64::max) - x.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread(&pitches) > 30.0 && spread(&fovs) > 10.0, "ranges not covered");
    assert_eq!(models.len(), 3, "{models:?}");
    assert_eq!(lights.len(), 3, "{lights:?}");
}

#[test]
fn a_randomized_seed_gives_byte_identical_files_and_the_fixed_world_stays_itself() {
    let camera = ugrasp_robot::Camera::shipped().unwrap();
    let fixed = SynthConfig::default();
    let randomized = SynthConfig { world: Some(shipped_world()), ..SynthConfig::default() };
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (report, _) = generate(&randomized, &camera, 3, 4, a.path(), 2, &|_| {}).unwrap();
    generate(&randomized, &camera, 3, 4, b.path(), 1, &|_| {}).unwrap();
    generate(&fixed, &camera, 3, 4, c.path(), 1, &|_| {}).unwrap();
    let read = |dir: &Path, name: &str| std::fs::read(dir.join(name)).unwrap();
    for i in 0..3 {
        for part in ["color.png", "depth.png", "mask.png", "info.json"] {
            let name = format!("{i:06}_{part}");
            assert!(read(a.path(), &name) == read(b.path(), &name), "{name} differs between two runs");
        }
        let name = format!("{i:06}_color.png");
        assert!(read(a.path(), &name) != read(c.path(), &name), "{name}: randomized and fixed alike");
    }
    // The same scenes (objects and poses) under another look: the fixed world's draws are kept.
    for i in 0..3 {
        let (r, f) = (SynthView::of(&randomized, &camera, 4, i), SynthView::of(&fixed, &camera, 4, i));
        let poses = |v: &SynthView| v.scene.objects.iter().map(|o| (o.name.clone(), o.pose)).collect::<Vec<_>>();
        assert_eq!(poses(&r), poses(&f));
        assert_eq!(f.look.depth_model, "sr300");
        assert_eq!(f.look.lighting.lights.len(), 1);
    }
    // The info file and the report name each sample's factors.
    let info: serde_json::Value = serde_json::from_slice(&read(a.path(), "000000_info.json")).unwrap();
    let factors = &info["extra"]["factors"];
    assert!(factors["depth model"].is_string() && factors["table"].is_string(), "{info}");
    assert_eq!(report.factors["depth model"].values().sum::<usize>(), 3);
    // The sample's own camera is the drawn one.
    let made = synthesize(&randomized, &camera, 4, 0);
    assert_eq!(made.sample.camera, Some(SynthView::of(&randomized, &camera, 4, 0).camera));
}

/// A flat table seen straight down from `height` through `sensor`.
fn table_depth(sensor: &DepthSensor, height: f64, seed: u64) -> (View, Vec<f32>) {
    let view = render(&Scene::empty(0.0, 0), &camera(), &looking_down(0.0, -0.5, height), 1);
    let depth = sensor.measure(&view, seed);
    (view, depth)
}

fn quiet() -> DepthSensor {
    DepthSensor { axial_noise: false, quantum_m: 0.0, ..DepthSensor::ideal() }
}

#[test]
fn gamma_noise_scales_each_frame_by_one_draw_of_the_configured_spread() {
    for k in [400.0, 2000.0] {
        let sensor = DepthSensor { gamma_shape: k, ..quiet() };
        for height in [0.4, 0.9] {
            // One scale per frame (a depth camera's bias), so a flat table stays flat …
            let scales: Vec<f64> = (0..300)
                .map(|seed| {
                    let (_, d) = table_depth(&sensor, height, seed);
                    let first = f64::from(d[0]);
                    assert!(d.iter().all(|&z| (f64::from(z) - first).abs() < 1e-6), "k {k}: not one scale");
                    first / height
                })
                .collect();
            // … and over frames the scale has mean 1 and σ 1/√k.
            let m = mean(scales.iter().cloned());
            let sigma = mean(scales.iter().map(|r| (r - m).powi(2))).sqrt();
            let expected = 1.0 / f64::sqrt(k);
            assert!((m - 1.0).abs() < 3.0 * expected / 300f64.sqrt(), "k {k}: mean scale {m}");
            assert!((sigma / expected - 1.0).abs() < 0.15, "k {k} at {height} m: σ {sigma} vs {expected}");
        }
    }
}

#[test]
fn correlated_noise_has_its_sigma_and_moves_neighbours_together() {
    let sensor = DepthSensor { correlated_sigma_m: 0.003, correlated_cell_px: 16.0, ..quiet() };
    let (view, d) = table_depth(&sensor, 0.5, 8);
    let err: Vec<f64> = d.iter().map(|&z| f64::from(z) - 0.5).collect();
    let sigma = mean(err.iter().map(|e| e * e)).sqrt();
    assert!((sigma / 0.003 - 1.0).abs() < 0.35, "σ {sigma}");
    let w = view.width;
    let neighbours: Vec<(f64, f64)> =
        (0..err.len()).filter(|i| (i + 1) % w != 0).map(|i| (err[i], err[i + 1])).collect();
    let correlation = mean(neighbours.iter().map(|(a, b)| a * b)) / (sigma * sigma);
    assert!(correlation > 0.9, "neighbours' correlation {correlation}");
    // Axial noise, by contrast, is drawn per pixel.
    let (_, d) = table_depth(&DepthSensor { axial_noise: true, ..quiet() }, 0.5, 8);
    let e: Vec<f64> = d.iter().map(|&z| f64::from(z) - 0.5).collect();
    let s2 = mean(e.iter().map(|x| x * x));
    let c = mean((0..e.len() - 1).map(|i| e[i] * e[i + 1])) / s2;
    assert!(c.abs() < 0.1, "axial noise correlated: {c}");
}

#[test]
fn a_projector_casts_a_shadow_as_wide_as_the_baseline_says() {
    let tall = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.03, 0.03, 0.1) }, 0.0, -0.5)]);
    let cam = camera();
    let view = render(&tall, &cam, &looking_down(0.0, -0.5, 0.5), 1);
    let (w, row) = (view.width, 60);
    let holes = |sensor: &DepthSensor| {
        let d = sensor.measure(&view, 1);
        (0..w).filter(|&u| d[row * w + u] == 0.0 && view.depth[row * w + u] > 0.0).collect::<Vec<_>>()
    };
    assert!(holes(&quiet()).is_empty());
    let sensor = DepthSensor { projector_baseline_m: 0.05, ..quiet() };
    let shadow = holes(&sensor);
    // Top at 0.3 m, table at 0.5 m: f·b·(1/0.3 − 1/0.5) = 120·0.05·1.333 = 8 px, on the table
    // to the box's left (the projector is to the right).
    let box_left = (0..w).find(|&u| view.mask[row * w + u] > 0).unwrap();
    assert!((6..=9).contains(&shadow.len()), "shadow {shadow:?}");
    assert!(shadow.iter().all(|&u| u < box_left && box_left - u <= 9), "shadow {shadow:?}, box from {box_left}");
    // Twice the baseline, twice the shadow.
    let wider = holes(&DepthSensor { projector_baseline_m: 0.1, ..quiet() });
    assert!((14..=17).contains(&wider.len()), "shadow {wider:?}");
}

#[test]
fn disparity_steps_grow_with_the_square_of_the_distance() {
    let sensor = DepthSensor { projector_baseline_m: 0.05, disparity_quantum_px: 0.25, ..quiet() };
    // Heights whose disparity (f·b/z = 6/z px) is off the 1/4 px grid.
    for height in [0.53, 1.07] {
        let (_, d) = table_depth(&sensor, height, 1);
        let z = f64::from(d[0]);
        // The step there: z² · q / (f · b).
        let step = height * height * 0.25 / (120.0 * 0.05);
        assert!((z - height).abs() <= step / 2.0 + 1e-6, "at {height} m measured {z} (step {step})");
        let disparity = 120.0 * 0.05 / z;
        // (From the f32 depth: to a few parts in a million.)
        assert!((disparity / 0.25 - (disparity / 0.25).round()).abs() < 1e-4, "disparity {disparity} not on the grid");
    }
}

#[test]
fn edge_dropout_takes_its_share_of_edge_pixels_and_no_others() {
    let scene = scene_of(vec![object("box_1", Shape::Box { half: Vector3::new(0.04, 0.04, 0.03) }, 0.0, -0.5)]);
    let view = render(&scene, &camera(), &looking_down(0.0, -0.5, 0.5), 1);
    let (w, h) = (view.width, view.height);
    let edge = |i: usize| {
        let (u, v) = (i % w, i / w);
        [(u > 0).then(|| i - 1), (u + 1 < w).then(|| i + 1), (v > 0).then(|| i - w), (v + 1 < h).then(|| i + w)]
            .into_iter()
            .flatten()
            .any(|n| view.mask[n] != view.mask[i])
    };
    for p in [0.3, 0.8] {
        let sensor = DepthSensor { edge_hole_probability: p, ..quiet() };
        let mut share = [0usize; 4];
        for seed in 0..20 {
            let d = sensor.measure(&view, seed);
            for (i, z) in d.iter().enumerate() {
                let k = usize::from(edge(i)) * 2 + usize::from(*z == 0.0);
                share[k] += 1;
            }
        }
        let edge_holes = share[3] as f64 / (share[2] + share[3]) as f64;
        assert!((edge_holes - p).abs() < 0.05, "edge hole share {edge_holes} for {p}");
        assert_eq!(share[1], 0, "holes away from edges");
    }
}

#[test]
fn every_shipped_depth_model_keeps_its_hole_share_in_a_plausible_band() {
    let scene = Scene::random(&ugrasp_sim::SceneConfig::default(), 4);
    let view = render(&scene, &camera(), &looking_down(0.0, -0.5, 0.5), 1);
    for (name, model) in &shipped_world().depth {
        let d = model.sensor(name).unwrap().measure(&view, 2);
        let holes = d.iter().filter(|&&z| z == 0.0).count() as f64 / d.len() as f64;
        assert!(holes < 0.25, "{name}: {:.1} % holes", 100.0 * holes);
        let m: Vec<f64> =
            d.iter().zip(&view.depth).filter(|(z, _)| **z > 0.0).map(|(z, t)| f64::from(*z - *t).abs()).collect();
        // Dex-Net's scale error alone is 3 % (1.5 cm here) at k = 1000.
        assert!(mean(m.into_iter()) < 0.03, "{name}: mean error over 3 cm");
    }
}

#[test]
fn bad_world_files_are_refused_with_the_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("[lights]\ncount = [0, 2]\n", "lights.count"),
        ("[camera]\npitch_deg = [10.0, nan]\n", "camera.pitch_deg"),
        ("[table]\nlooks = [\"marble\"]\n", "table.looks"),
        ("[image]\nnoise = 0.1\n", "noise"),
        ("[depth.weird]\nweight = 1.0\nsensor = { gamma_shape = 0.5 }\n", "depth.weird.sensor.gamma_shape"),
        ("[depth.stereo]\nweight = 1.0\nsensor = { disparity_quantum_px = 0.25 }\n", "disparity_quantum_px"),
        ("[depth.none]\nweight = 0.0\nsensor = {}\n", "weight is 0"),
        ("[depth.tof]\nweight = 1.0\n", "depth.tof: unknown depth model `tof`"),
        ("[objects]\nglossy = 1.5\n", "objects.glossy"),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let file = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let e = format!("{:#}", WorldRanges::from_file(&file).unwrap_err());
        assert!(e.contains(&file.display().to_string()) && e.contains(key), "{text}: {e}");
    }
    let missing = WorldRanges::from_file(&dir.path().join("none.toml")).unwrap_err();
    assert!(format!("{missing:#}").contains("none.toml"));
}

#[test]
fn every_shipped_world_file_reads_and_each_held_out_world_leaves_its_factor_out_of_training() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/world");
    let read = |name: &str| WorldRanges::from_file(&dir.join(name)).unwrap();
    let files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    assert!(files.len() >= 5, "{files:?}");
    for name in &files {
        read(name);
    }
    let (train, depth, view, table) =
        (read("train.toml"), read("held-out-depth.toml"), read("held-out-view.toml"), read("held-out-table.toml"));
    // Each held-out world is the training world but for its one factor, which does not overlap.
    assert!(depth.depth.keys().all(|m| !train.depth.contains_key(m)));
    assert_eq!(WorldRanges { depth: train.depth.clone(), ..depth.clone() }, train);
    assert!(view.camera.pitch_deg[0] >= train.camera.pitch_deg[1]);
    assert!(view.camera.distance_m[0] >= train.camera.distance_m[1]);
    assert_eq!(WorldRanges { camera: train.camera.clone(), ..view.clone() }, train);
    assert!(table.table.looks.iter().all(|l| !train.table.looks.contains(l)));
    assert_eq!(WorldRanges { table: train.table.clone(), ..table.clone() }, train);
}
