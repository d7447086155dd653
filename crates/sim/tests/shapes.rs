//! The object families beyond the primitives and meshes from files: each family stands on the
//! table, renders and settles in the engine; hollow shapes are hollow; a mesh file round-trips
//! through the loader (OBJ and STL) and renders where its surface is; bad mesh files are refused
//! with the file and the reason, and the world goes on without them.

mod common;

use common::{camera, scene_of};
use ugrasp_robot::nalgebra::{Isometry3, Vector3};
use ugrasp_sim::mesh::{MeshModel, MeshSpec, Surface};
use ugrasp_sim::raycast::{CastScene, Ray};
use ugrasp_sim::shapes::{bowl, extrusion, mug, superquadric};
use ugrasp_sim::{
    looking_down, render, Gripper, Material, Object, ObjectKind, Part, Physics, PhysicsConfig, Scene, SceneConfig,
    Shape, Texture, WorldRanges,
};

/// The procedural kinds beyond the paper's (meshes come from files).
fn new_kinds() -> impl Iterator<Item = ObjectKind> {
    ObjectKind::ALL.into_iter().filter(|k| !ObjectKind::PAPER.contains(k) && *k != ObjectKind::Mesh)
}

fn one_of(kind: ObjectKind, seed: u64) -> Scene {
    let config = SceneConfig { objects: [1, 1], kinds: vec![kind], ..SceneConfig::default() };
    Scene::random(&config, seed)
}

fn named(name: &str, parts: Vec<Part>) -> Object {
    let material = Material { color: [0.2, 0.5, 0.8], texture: Texture::Plain, shiny: false };
    let mut o = Object {
        name: name.into(),
        kind: ObjectKind::Mesh,
        parts,
        material,
        pose: Isometry3::translation(0.0, -0.5, 0.0),
    };
    o.rest_on(0.0);
    o
}

/// Pixels of object 1 in a top-down view from 0.5 m over it.
fn covered(scene: &Scene) -> usize {
    let (x, y) = (scene.objects[0].pose.translation.x, scene.objects[0].pose.translation.y);
    render(scene, &camera(), &looking_down(x, y, 0.5), 1).mask.iter().filter(|&&m| m == 1).count()
}

fn down_at(cast: &CastScene, x: f64, y: f64) -> Option<f64> {
    cast.cast_objects(&Ray { origin: Vector3::new(x, y, 1.0), dir: -Vector3::z() }, 10.0).map(|h| 1.0 - h.t)
}

#[test]
fn every_new_family_stands_on_the_table_renders_and_repeats_for_a_seed() {
    assert_eq!(new_kinds().count(), 7);
    for kind in new_kinds() {
        for seed in 0..6 {
            let scene = one_of(kind, seed);
            assert_eq!(scene, one_of(kind, seed), "{kind:?} seed {seed}");
            let o = &scene.objects[0];
            assert_eq!(o.kind, kind);
            assert!(o.name.starts_with(kind.name()), "{}", o.name);
            let lowest = -o.support(&-Vector3::z());
            assert!(lowest.abs() < 1e-9, "{} floats at {lowest}", o.name);
            assert!((0.01..0.2).contains(&o.height()), "{} is {} m tall", o.name, o.height());
            // Visible from above, and no bigger than the hand could take in its footprint.
            let pixels = covered(&scene);
            assert!(pixels > 60, "{}: {pixels} px", o.name);
            assert!(o.footprint_radius() < 0.12, "{}: {} m", o.name, o.footprint_radius());
        }
        assert_ne!(one_of(kind, 1), one_of(kind, 2), "{kind:?}");
    }
}

#[test]
fn every_new_family_settles_in_the_engine_on_the_table() {
    for kind in new_kinds() {
        for seed in 0..3 {
            let mut scene = one_of(kind, seed);
            let before = scene.objects[0].pose.translation.vector;
            Physics::new(&mut scene, &Gripper::default(), &PhysicsConfig::default()).unwrap();
            assert_eq!(scene.objects.len(), 1, "{kind:?} seed {seed} fell off the table");
            let o = &scene.objects[0];
            let lowest = -o.support(&-Vector3::z());
            assert!(lowest.abs() < 0.004, "{} rests {lowest} m off the table", o.name);
            let moved = (o.pose.translation.vector.xy() - before.xy()).norm();
            assert!(moved < 0.05, "{} moved {moved} m while settling", o.name);
        }
    }
}

#[test]
fn a_mug_and_a_bowl_are_hollow() {
    let m = named("mug_1", mug(0.04, 0.005, 0.09).unwrap());
    let cast = CastScene::new(&scene_of(vec![m.clone()]), |_| true);
    let (x, y) = (m.pose.translation.x, m.pose.translation.y);
    // Down the seam between two of the wall's sectors too.
    let rim = down_at(&cast, x + 0.0375, y).unwrap();
    assert!((down_at(&cast, x + 0.0375 * 0.1f64.cos(), y + 0.0375 * 0.1f64.sin()).unwrap() - rim).abs() < 1e-9);
    let inside = down_at(&cast, x, y).unwrap();
    assert!((rim - 0.09).abs() < 1e-3, "rim at {rim}");
    assert!(inside < 0.01, "the mug's inside bottom at {inside}: not hollow");
    assert!(down_at(&cast, x + 0.055, y + 0.05).is_none(), "beside the handle");
    assert!(down_at(&cast, x + 0.06, y).is_some(), "the handle");
    // The same from the judge's side: a point in the mug's hollow is not in it, one in its wall is.
    assert!(!m.contains(&Vector3::new(x, y, 0.05)) && m.contains(&Vector3::new(x + 0.0375, y, 0.05)));

    let b = named("bowl_1", bowl(0.06, 0.045, 0.005).unwrap());
    let cast = CastScene::new(&scene_of(vec![b.clone()]), |_| true);
    let (x, y) = (b.pose.translation.x, b.pose.translation.y);
    let centre = down_at(&cast, x, y).unwrap();
    let near_rim = down_at(&cast, x + 0.058, y).unwrap();
    assert!(centre < 0.012 && near_rim > 0.035, "bowl centre {centre}, rim {near_rim}");
}

#[test]
fn a_superquadric_of_unit_exponents_is_an_ellipsoid_and_an_l_extrusion_keeps_its_notch() {
    let Shape::Convex { hull } = superquadric([0.05, 0.03, 0.02], 1.0, 1.0).unwrap().shape else { panic!() };
    for (axis, half) in [(Vector3::x(), 0.05), (Vector3::y(), 0.03), (Vector3::z(), 0.02)] {
        assert!((hull.support(&axis) - half).abs() < 1e-9, "{axis:?}");
    }
    let ellipsoid = 4.0 / 3.0 * std::f64::consts::PI * 0.05 * 0.03 * 0.02;
    assert!((0.85..1.0).contains(&(hull.volume() / ellipsoid)), "{}", hull.volume() / ellipsoid);
    assert!(superquadric([0.05, 0.03, 0.02], 2.5, 1.0).unwrap_err().contains("convex"));

    // An L whose notch is the +x +y quadrant, shifted by 1.5 cm so that the origin sees every
    // edge: the notch stays empty, the arms are solid.
    let l = [[-0.03, -0.03], [0.03, -0.03], [0.03, 0.0], [0.0, 0.0], [0.0, 0.03], [-0.03, 0.03]];
    let shift = |[x, y]: [f64; 2]| [x + 0.015, y + 0.015];
    let o = named("l_1", extrusion(&l.map(shift), 0.02).unwrap());
    let at = |p: [f64; 2]| o.pose.translation.vector + Vector3::new(shift(p)[0], shift(p)[1], 0.0);
    assert!(!o.contains(&at([0.015, 0.015])), "the notch is solid");
    assert!(o.contains(&at([-0.02, 0.015])) && o.contains(&at([0.015, -0.02])));
    assert!(extrusion(&l, 0.02).unwrap_err().contains("not star-shaped"), "the origin at the notch's corner");
    assert!(extrusion(&[[0.0, 0.01], [0.01, 0.0]], 0.02).unwrap_err().contains("2 vertices"));
}

/// A closed bottle-like surface of revolution (body, shoulder, neck): not convex.
fn bottle_surface() -> Surface {
    Surface::revolution(&[[0.03, 0.0], [0.03, 0.08], [0.012, 0.1], [0.012, 0.13]], 24)
}

/// An L-shaped plate 8 × 8 cm, 2 cm thick (the polygon in millimetres, as CAD files are).
fn l_plate_mm() -> Surface {
    let l = [[0.0, 0.0], [80.0, 0.0], [80.0, 30.0], [30.0, 30.0], [30.0, 80.0], [0.0, 80.0]];
    // Caps fanned from a point every edge is seen from.
    Surface::extrusion(&l, [15.0, 15.0], 20.0)
}

#[test]
fn a_mesh_file_round_trips_through_the_loader_and_renders_where_its_surface_is() {
    let dir = tempfile::tempdir().unwrap();
    let bottle = bottle_surface();
    bottle.write_obj(&dir.path().join("bottle.obj")).unwrap();
    bottle.write_stl(&dir.path().join("bottle.stl")).unwrap();
    l_plate_mm().write_stl(&dir.path().join("l-plate.stl")).unwrap();

    let obj = MeshModel::load(&MeshSpec::of("bottle.obj"), dir.path()).unwrap();
    let stl = MeshModel::load(&MeshSpec::of("bottle.stl"), dir.path()).unwrap();
    assert_eq!(obj.name, "bottle");
    assert_eq!(obj.triangles, bottle.triangles.len());
    assert_eq!(stl.triangles, bottle.triangles.len(), "STL's repeated corners welded");
    for m in [&obj, &stl] {
        assert!((m.size_m[0] - 0.06).abs() < 1e-6 && (m.size_m[2] - 0.13).abs() < 1e-6, "{:?}", m.size_m);
        assert!((m.volume_m3 - bottle.volume()).abs() < 1e-9);
        assert!(m.parts.len() > 1, "a bottle is not convex: {} piece", m.parts.len());
        assert!(m.coverage > 0.97 && m.excess < 0.03, "pieces cover {}, {} outside", m.coverage, m.excess);
    }

    // Rendered: the neck is seen at the neck's height, the body's edge at the shoulder's, and
    // the footprint is the body's disc.
    let o = named("bottle_1", obj.parts.clone());
    let cast = CastScene::new(&scene_of(vec![o.clone()]), |_| true);
    let (x, y) = (o.pose.translation.x, o.pose.translation.y);
    assert!((down_at(&cast, x, y).unwrap() - 0.13).abs() < 0.004, "{:?}", down_at(&cast, x, y));
    assert!((down_at(&cast, x + 0.026, y).unwrap() - 0.08).abs() < 0.01, "{:?}", down_at(&cast, x + 0.026, y));
    assert!(down_at(&cast, x + 0.034, y).is_none(), "outside the body");
    let scene = scene_of(vec![o]);
    let disc_px = std::f64::consts::PI * (0.03f64 * 120.0 / (0.5 - 0.13)).powi(2);
    let pixels = covered(&scene) as f64;
    assert!(
        pixels > 0.5 * disc_px && pixels < 1.3 * disc_px,
        "{pixels} px for a {disc_px} px disc at the neck's depth"
    );

    // Millimetres at scale 0.001: an 8 cm L whose notch stays empty.
    let plate = MeshModel::load(&MeshSpec { scale: 0.001, ..MeshSpec::of("l-plate.stl") }, dir.path()).unwrap();
    assert!((plate.size_m[0] - 0.08).abs() < 1e-6 && (plate.size_m[2] - 0.02).abs() < 1e-6);
    let o = named("l-plate_1", plate.parts.clone());
    let c = o.pose.translation.vector;
    assert!(o.contains(&(c + Vector3::new(-0.03, -0.03, 0.0))));
    assert!(!o.contains(&(c + Vector3::new(0.025, 0.025, 0.0))), "the L's notch is filled");
    // And the engine takes it: dropped, it lies flat.
    let mut scene = scene_of(vec![o]);
    Physics::new(&mut scene, &Gripper::default(), &PhysicsConfig::default()).unwrap();
    assert!((scene.objects[0].height() - 0.02).abs() < 0.003, "{}", scene.objects[0].height());
}

#[test]
fn bad_mesh_files_are_refused_with_the_file_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let write = |name: &str, text: &str| std::fs::write(d.join(name), text).unwrap();
    write("empty.obj", "# nothing\n");
    write("nan.obj", "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 nan\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n");
    write("garbage.stl", "solid x\nthis is not an stl file\n");
    write("notes.txt", "v 0 0 0\n");
    let mut open = bottle_surface();
    open.triangles.pop();
    open.write_obj(&d.join("open.obj")).unwrap();
    let mut doubled = bottle_surface();
    let first = doubled.triangles[0];
    doubled.triangles.push(first);
    doubled.write_obj(&d.join("doubled.obj")).unwrap();
    let flat = Surface {
        vertices: vec![Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.05, 0.0, 0.0), Vector3::new(0.0, 0.05, 0.0)],
        triangles: vec![[0, 1, 2], [0, 2, 1]],
    };
    flat.write_obj(&d.join("flat.obj")).unwrap();
    l_plate_mm().write_stl(&d.join("plate-mm.stl")).unwrap();

    let cases: [(MeshSpec, &str); 10] = [
        (MeshSpec::of("empty.obj"), "no triangles"),
        (MeshSpec::of("nan.obj"), "not a number"),
        (MeshSpec::of("garbage.stl"), "not a readable STL"),
        (MeshSpec::of("notes.txt"), ".obj or .stl"),
        (MeshSpec::of("missing.obj"), "not a readable OBJ"),
        (MeshSpec::of("open.obj"), "not closed"),
        (MeshSpec::of("doubled.obj"), "more than two triangles"),
        (MeshSpec::of("flat.obj"), "encloses no volume"),
        (MeshSpec::of("plate-mm.stl"), "is the file in millimetres? `scale = 0.001`"),
        (MeshSpec { scale: 1e-5, ..MeshSpec::of("plate-mm.stl") }, "at least 10 mm"),
    ];
    for (spec, reason) in cases {
        let e = MeshModel::load(&spec, d).unwrap_err();
        assert!(e.contains(&spec.file.display().to_string()), "{e}");
        assert!(e.contains(reason), "{}: {e}", spec.file.display());
    }
    let e = MeshModel::load(&MeshSpec { up: "x".into(), ..MeshSpec::of("plate-mm.stl") }, d).unwrap_err();
    assert!(e.contains("up:"), "{e}");

    // A world file naming a good and a bad mesh: the good one loads, the bad one is named.
    bottle_surface().write_stl(&d.join("good.stl")).unwrap();
    let world = d.join("world.toml");
    std::fs::write(&world, "[objects]\nmeshes = [{ file = \"good.stl\" }, { file = \"open.obj\" }]\n").unwrap();
    let ranges = WorldRanges::from_file(&world).unwrap();
    assert_eq!(ranges.objects.loaded.len(), 1);
    assert_eq!(ranges.objects.refused.len(), 1);
    assert!(ranges.objects.refused[0].contains("open.obj") && ranges.objects.refused[0].contains("not closed"));
    // Scenes of the mesh family draw the good one, named after its file.
    let config = SceneConfig {
        objects: [2, 2],
        kinds: vec![ObjectKind::Mesh],
        meshes: ranges.objects.loaded.clone(),
        ..SceneConfig::default()
    };
    let scene = Scene::random(&config, 4);
    assert_eq!(scene.objects.len(), 2);
    assert!(scene.objects.iter().all(|o| o.name.starts_with("good_")), "{:?}", scene.objects[0].name);
    // Without meshes the family draws nothing rather than failing.
    assert!(Scene::random(&SceneConfig { meshes: vec![], ..config }, 4).objects.is_empty());
}
