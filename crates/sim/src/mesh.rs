//! Objects from mesh files (Wavefront OBJ, STL): loaded, checked, and cut into convex pieces
//! (parry's V-HACD) that the renderer, the judge and the engine share, so a user's own objects
//! stand on the table beside the procedural ones.
//!
//! A file is refused, with its path and the reason, when it is empty, has a vertex that is not
//! a number, is not closed (a hole, or an edge shared by more than two triangles), encloses no
//! volume, has too many triangles, or comes out absurdly large or small at its scale (a file in
//! millimetres read as metres is 1000 times too big: the message says which scale fixes it).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rapier3d_f64::parry::transformation::vhacd::{VHACDParameters, VHACD};
use rapier3d_f64::prelude::Vector;
use serde::{Deserialize, Serialize};
use ugrasp_robot::nalgebra::Vector3;

use ugrasp_robot::nalgebra::Isometry3;
use ugrasp_robot::Camera;

use crate::polytope::{signed_volume, Polytope};
use crate::render::{look_at, looking_down, render};
use crate::scene::{Material, Object, ObjectKind, Part, Scene, Texture};
use crate::shapes::convex_part;

/// Most triangles a mesh may have: more slows the decomposition down for nothing a 640×480
/// camera can see.
pub const MAX_TRIANGLES: usize = 200_000;

/// The largest object side the world takes (m): the table's objects are what a hand with an
/// 8.5 cm opening grasps, and the camera at half a metre sees some 40 cm of table.
pub const MAX_SIZE_M: f64 = 0.4;

/// The smallest largest side the world takes (m).
pub const MIN_SIZE_M: f64 = 0.01;

/// A mesh file to load, as a world file lists it: `{ file = "mug.obj", scale = 0.001 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    /// The OBJ or STL file; relative to the world file that names it.
    pub file: PathBuf,
    /// Metres per file unit (0.001 for a file in millimetres).
    #[serde(default = "unit_scale")]
    pub scale: f64,
    /// Which of the file's axes points up: `z` (CAD, STL) or `y` (most OBJ exports).
    #[serde(default = "z_up")]
    pub up: String,
    /// The object's name in scenes (`<name>_<n>`); the file's stem when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

fn unit_scale() -> f64 {
    1.0
}

fn z_up() -> String {
    "z".into()
}

impl MeshSpec {
    /// A spec of this file at scale 1, z up.
    pub fn of(file: impl Into<PathBuf>) -> Self {
        Self { file: file.into(), scale: 1.0, up: z_up(), name: None }
    }
}

/// A loaded mesh as the world uses it: its convex pieces, centred over its footprint.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshModel {
    /// The name its objects take.
    pub name: String,
    /// The file it came from.
    pub file: PathBuf,
    /// Its convex pieces, in the object's frame (centred on the bounding box).
    pub parts: Vec<Part>,
    /// The file's triangles (after dropping degenerate ones).
    pub triangles: usize,
    /// The bounding box's sides (m).
    pub size_m: [f64; 3],
    /// The volume the surface encloses (m³).
    pub volume_m3: f64,
    /// Share of the solid's volume the pieces cover (sampled on a lattice).
    pub coverage: f64,
    /// Share of the pieces' volume outside the solid (hollows they bridge), on the same lattice.
    pub excess: f64,
}

/// A triangle surface: vertices (m) and triangles over them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Surface {
    /// Vertex positions.
    pub vertices: Vec<Vector3<f64>>,
    /// Triangles, indices into `vertices`, wound outward.
    pub triangles: Vec<[u32; 3]>,
}

impl Surface {
    /// The enclosed volume (m³), signed: negative when the triangles are wound inward.
    pub fn volume(&self) -> f64 {
        signed_volume(&self.vertices, &self.triangles)
    }

    /// Writes it as a Wavefront OBJ file.
    pub fn write_obj(&self, path: &Path) -> anyhow::Result<()> {
        use std::fmt::Write as _;
        let mut text = String::from("# ugrasp mesh\n");
        for v in &self.vertices {
            let _ = writeln!(text, "v {} {} {}", v.x, v.y, v.z);
        }
        for t in &self.triangles {
            let _ = writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        std::fs::write(path, text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// Writes it as a binary STL file.
    pub fn write_stl(&self, path: &Path) -> anyhow::Result<()> {
        let point = |i: u32| {
            let v = self.vertices[i as usize];
            stl_io::Vertex::new([v.x as f32, v.y as f32, v.z as f32])
        };
        let triangles: Vec<stl_io::Triangle> = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                let n = (b - a).cross(&(c - a)).try_normalize(1e-18).unwrap_or_else(Vector3::z);
                stl_io::Triangle {
                    normal: stl_io::Normal::new([n.x as f32, n.y as f32, n.z as f32]),
                    vertices: [point(t[0]), point(t[1]), point(t[2])],
                }
            })
            .collect();
        let mut file = std::fs::File::create(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        stl_io::write_stl(&mut file, triangles.iter()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// A closed surface of revolution about z through the profile points (radius, height),
    /// from the axis at the bottom round to the axis at the top: a cup, a vase, a bottle.
    pub fn revolution(profile: &[[f64; 2]], sectors: usize) -> Self {
        let mut s = Surface::default();
        let bottom = s.vertex(Vector3::new(0.0, 0.0, profile[0][1]));
        let top = s.vertex(Vector3::new(0.0, 0.0, profile[profile.len() - 1][1]));
        let rings: Vec<u32> = profile
            .iter()
            .flat_map(|&[r, z]| {
                (0..sectors).map(move |k| {
                    let a = std::f64::consts::TAU * k as f64 / sectors as f64;
                    Vector3::new(r * a.cos(), r * a.sin(), z)
                })
            })
            .map(|v| s.vertex(v))
            .collect();
        let at = |ring: usize, k: usize| rings[ring * sectors + k % sectors];
        for k in 0..sectors {
            s.triangles.push([bottom, at(0, k + 1), at(0, k)]);
            for ring in 0..profile.len() - 1 {
                s.triangles.push([at(ring, k), at(ring, k + 1), at(ring + 1, k + 1)]);
                s.triangles.push([at(ring, k), at(ring + 1, k + 1), at(ring + 1, k)]);
            }
            let last = profile.len() - 1;
            s.triangles.push([top, at(last, k), at(last, k + 1)]);
        }
        s
    }

    /// A polygon (counter-clockwise, every vertex seen from `centre`) extruded from z = 0 to
    /// `height`: a closed prism, its caps fanned from `centre`.
    pub fn extrusion(polygon: &[[f64; 2]], centre: [f64; 2], height: f64) -> Self {
        let mut s = Surface::default();
        let n = polygon.len();
        let c0 = s.vertex(Vector3::new(centre[0], centre[1], 0.0));
        let c1 = s.vertex(Vector3::new(centre[0], centre[1], height));
        let low: Vec<u32> = polygon.iter().map(|p| s.vertex(Vector3::new(p[0], p[1], 0.0))).collect();
        let high: Vec<u32> = polygon.iter().map(|p| s.vertex(Vector3::new(p[0], p[1], height))).collect();
        for i in 0..n {
            let j = (i + 1) % n;
            s.triangles.push([c0, low[j], low[i]]);
            s.triangles.push([c1, high[i], high[j]]);
            s.triangles.push([low[i], low[j], high[j]]);
            s.triangles.push([low[i], high[j], high[i]]);
        }
        s
    }

    fn vertex(&mut self, v: Vector3<f64>) -> u32 {
        self.vertices.push(v);
        (self.vertices.len() - 1) as u32
    }
}

/// Reads a mesh file's surface, in file units: OBJ (every object and group in it, polygons
/// triangulated) or STL (ASCII or binary).
pub fn read_surface(path: &Path) -> Result<Surface, String> {
    let extension = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match extension.as_deref() {
        Some("obj") => {
            let options = tobj::LoadOptions { triangulate: true, single_index: false, ..Default::default() };
            let (models, _) = tobj::load_obj(path, &options).map_err(|e| format!("not a readable OBJ file: {e}"))?;
            let mut surface = Surface::default();
            for model in models {
                let first = surface.vertices.len() as u32;
                let m = model.mesh;
                surface.vertices.extend(
                    m.positions
                        .chunks_exact(3)
                        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))),
                );
                surface.triangles.extend(m.indices.chunks_exact(3).map(|t| [t[0] + first, t[1] + first, t[2] + first]));
            }
            Ok(surface)
        }
        Some("stl") => {
            let mut file = std::fs::File::open(path).map_err(|e| e.to_string())?;
            let mesh = stl_io::read_stl(&mut file).map_err(|e| format!("not a readable STL file: {e}"))?;
            Ok(Surface {
                vertices: mesh
                    .vertices
                    .iter()
                    .map(|v| Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
                    .collect(),
                triangles: mesh.faces.iter().map(|f| f.vertices.map(|i| i as u32)).collect(),
            })
        }
        _ => Err("not a mesh file this world reads (.obj or .stl)".into()),
    }
}

/// Merges vertices at the same place (STL repeats each triangle's corners; OBJ groups may too)
/// and drops triangles that collapse: the surface whose closedness can be checked.
fn welded(surface: &Surface) -> Surface {
    let extent = surface.vertices.iter().map(|v| v.amax()).fold(0.0, f64::max).max(1e-12);
    let grid = extent * 1e-7;
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut out = Surface::default();
    let remap: Vec<u32> = surface
        .vertices
        .iter()
        .map(|v| {
            let key = [v.x, v.y, v.z].map(|c| (c / grid).round() as i64);
            *index.entry(key).or_insert_with(|| {
                out.vertices.push(*v);
                (out.vertices.len() - 1) as u32
            })
        })
        .collect();
    out.triangles = surface
        .triangles
        .iter()
        .map(|t| t.map(|i| remap[i as usize]))
        .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
        .collect();
    out
}

/// Why the surface is not a closed one, if it is not: each edge must border exactly two
/// triangles.
fn closedness(surface: &Surface) -> Result<(), String> {
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &surface.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *edges.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let open: Vec<_> = edges.iter().filter(|(_, n)| **n == 1).map(|(e, _)| *e).collect();
    let crowded = edges.values().filter(|n| **n > 2).count();
    if let Some(&(a, b)) = open.iter().min() {
        let (p, q) = (surface.vertices[a as usize], surface.vertices[b as usize]);
        return Err(format!(
            "not closed: {} edges border one triangle only (a hole), e.g. from ({:.4}, {:.4}, {:.4}) to ({:.4}, {:.4}, {:.4})",
            open.len(),
            p.x,
            p.y,
            p.z,
            q.x,
            q.y,
            q.z
        ));
    }
    if crowded > 0 {
        return Err(format!("not a closed surface: {crowded} edges are shared by more than two triangles"));
    }
    Ok(())
}

impl MeshModel {
    /// Loads and checks the file `spec` names (relative paths against `base`) and cuts it into
    /// convex pieces. The error names the file and the reason.
    pub fn load(spec: &MeshSpec, base: &Path) -> Result<Self, String> {
        let file = if spec.file.is_absolute() { spec.file.clone() } else { base.join(&spec.file) };
        Self::from_file(&file, spec).map_err(|e| format!("{}: {e}", file.display()))
    }

    fn from_file(file: &Path, spec: &MeshSpec) -> Result<Self, String> {
        if !(spec.scale.is_finite() && spec.scale > 0.0) {
            return Err(format!("scale: a positive number, got {}", spec.scale));
        }
        let up_y = match spec.up.as_str() {
            "z" => false,
            "y" => true,
            other => return Err(format!("up: `z` or `y`, got `{other}`")),
        };
        let raw = read_surface(file)?;
        if raw.triangles.is_empty() {
            return Err("no triangles: the file is empty".into());
        }
        if raw.triangles.len() > MAX_TRIANGLES {
            return Err(format!("{} triangles, at most {MAX_TRIANGLES}: decimate it first", raw.triangles.len()));
        }
        if let Some(i) = raw.vertices.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(format!("vertex {} is not a number", i + 1));
        }
        if let Some(t) = raw.triangles.iter().find(|t| t.iter().any(|&i| i as usize >= raw.vertices.len())) {
            return Err(format!(
                "a triangle names vertex {} of {}",
                t.iter().max().unwrap_or(&0) + 1,
                raw.vertices.len()
            ));
        }
        let mut surface = welded(&raw);
        for v in &mut surface.vertices {
            *v = if up_y { Vector3::new(v.x, -v.z, v.y) } else { *v } * spec.scale;
        }
        let (lo, hi) = surface
            .vertices
            .iter()
            .fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), v| {
                (lo.inf(v), hi.sup(v))
            });
        let size = hi - lo;
        let largest = size.max();
        if largest > MAX_SIZE_M {
            return Err(format!(
                "{largest:.3} m across at scale {}: at most {MAX_SIZE_M} m{}",
                spec.scale,
                hint(largest, spec.scale)
            ));
        }
        if largest < MIN_SIZE_M {
            return Err(format!(
                "{:.1} mm across at scale {}: at least {} mm{}",
                largest * 1e3,
                spec.scale,
                MIN_SIZE_M * 1e3,
                hint(largest, spec.scale)
            ));
        }
        closedness(&surface)?;
        let mut volume = surface.volume();
        if volume < 0.0 {
            // Wound inward throughout: the same solid.
            for t in &mut surface.triangles {
                t.swap(1, 2);
            }
            volume = -volume;
        }
        if volume < 1e-4 * largest.powi(3) {
            return Err(format!("encloses no volume ({volume:.2e} m³ in a {:.0} mm box)", largest * 1e3));
        }
        let centre = (lo + hi) / 2.0;
        for v in &mut surface.vertices {
            *v -= centre;
        }
        let parts = convex_pieces(&surface, volume)?;
        let (coverage, excess) = fidelity(&surface, &parts, &(size / 2.0));
        let name = spec.name.clone().unwrap_or_else(|| {
            file.file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("mesh")
                .replace(|c: char| !c.is_ascii_alphanumeric(), "-")
        });
        Ok(Self {
            name,
            file: file.to_path_buf(),
            parts,
            triangles: surface.triangles.len(),
            size_m: [size.x, size.y, size.z],
            volume_m3: volume,
            coverage,
            excess,
        })
    }
}

/// The scale that would bring `largest` (m at `scale`) to a table object's size, in words.
fn hint(largest: f64, scale: f64) -> String {
    let per_unit = largest / scale;
    for (unit, s) in [("millimetres", 0.001), ("centimetres", 0.01), ("inches", 0.0254), ("metres", 1.0)] {
        let size = per_unit * s;
        if (MIN_SIZE_M..=MAX_SIZE_M).contains(&size) && s != scale {
            return format!(": is the file in {unit}? `scale = {s}` makes it {:.0} mm", size * 1e3);
        }
    }
    format!(": `scale = {:.3e}` makes it 100 mm", 0.1 / per_unit)
}

impl MeshModel {
    /// The model as an object standing on a table at height 0, centred at `xy` (base frame).
    pub fn object(&self, xy: [f64; 2], material: Material) -> Object {
        let mut o = Object {
            name: format!("{}_1", self.name),
            kind: ObjectKind::Mesh,
            parts: self.parts.clone(),
            material,
            pose: Isometry3::translation(xy[0], xy[1], 0.0),
        };
        o.rest_on(0.0);
        o
    }

    /// How the world shows it: the colour images of the model on the table seen straight down
    /// from 0.45 m and from 30° above the table, side by side (rgb8, `2·width × height`), each
    /// piece in its own shade so the decomposition shows.
    pub fn preview(&self, camera: &Camera) -> (usize, usize, Vec<u8>) {
        let centre = [0.0, -0.5];
        let object = self.object(centre, Material { color: [0.8, 0.5, 0.2], texture: Texture::Plain, shiny: false });
        // One object per piece: the mask and shades tell pieces apart.
        let pieces: Vec<Object> = object
            .parts
            .iter()
            .cloned()
            .enumerate()
            .map(|(i, part)| {
                let hue = i as f32 * 0.618_034 % 1.0;
                let color = [0.35 + 0.5 * hue, 0.85 - 0.5 * hue, 0.3 + 0.4 * (1.0 - (2.0 * hue - 1.0).abs())];
                Object { parts: vec![part], material: Material { color, ..object.material }, ..object.clone() }
            })
            .collect();
        let scene = Scene { objects: pieces, ..Scene::empty(0.0, 0) };
        let target = Vector3::new(centre[0], centre[1], object.height() / 2.0);
        let top = looking_down(centre[0], centre[1], 0.45);
        let (elevation, distance) = (30f64.to_radians(), 0.45);
        let eye = target + Vector3::new(0.0, -elevation.cos(), elevation.sin()) * distance;
        let side = look_at(&eye, &target, &Vector3::x());
        let (w, h) = (camera.width as usize, camera.height as usize);
        let views = [top, side].map(|pose| render(&scene, camera, &pose, 2).color);
        let mut rgb = vec![0u8; 2 * w * h * 3];
        for row in 0..h {
            for (k, view) in views.iter().enumerate() {
                let dst = (row * 2 * w + k * w) * 3;
                rgb[dst..dst + w * 3].copy_from_slice(&view[row * w * 3..(row + 1) * w * 3]);
            }
        }
        (2 * w, h, rgb)
    }
}

impl Surface {
    /// Whether a point is inside the closed surface: an odd number of its triangles cross the
    /// ray from the point along a fixed, slightly skewed direction (skewed so that it does not
    /// run along the edges of axis-aligned meshes).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        let d = Vector3::new(0.000_123_4, 0.000_345_6, 1.0).normalize();
        let crossings = self
            .triangles
            .iter()
            .filter(|t| {
                // Möller–Trumbore.
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                let (e1, e2) = (b - a, c - a);
                let q = d.cross(&e2);
                let det = e1.dot(&q);
                if det.abs() < 1e-18 {
                    return false;
                }
                let s = p - a;
                let u = s.dot(&q) / det;
                let r = s.cross(&e1);
                let v = d.dot(&r) / det;
                u >= 0.0 && v >= 0.0 && u + v <= 1.0 && e2.dot(&r) / det > 0.0
            })
            .count();
        crossings % 2 == 1
    }
}

/// How well the convex pieces stand for the solid, on a 20³ lattice over its bounding box
/// (`half` its half sides, centred at the origin): the share of the solid's points the pieces
/// hold, and the share of the pieces' points outside the solid.
fn fidelity(surface: &Surface, parts: &[Part], half: &Vector3<f64>) -> (f64, f64) {
    const N: usize = 20;
    let (mut solid, mut covered, mut pieces, mut outside) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..N * N * N {
        let cell = Vector3::new((i % N) as f64, ((i / N) % N) as f64, (i / (N * N)) as f64);
        let p = (cell.map(|c| (c + 0.5) / N as f64 * 2.0 - 1.0)).component_mul(half);
        let in_solid = surface.contains(&p);
        let in_pieces = parts.iter().any(|part| part.shape.contains_at(&part.pose, &p));
        solid += usize::from(in_solid);
        covered += usize::from(in_solid && in_pieces);
        pieces += usize::from(in_pieces);
        outside += usize::from(in_pieces && !in_solid);
    }
    (covered as f64 / solid.max(1) as f64, outside as f64 / pieces.max(1) as f64)
}

/// The surface's convex pieces: itself where it is convex (its hull's volume within 1 % of
/// its own), V-HACD's pieces (from the surface's own triangles) otherwise.
fn convex_pieces(surface: &Surface, volume: f64) -> Result<Vec<Part>, String> {
    let whole = Polytope::hull(&surface.vertices)?;
    if whole.volume() <= volume * 1.01 {
        return Ok(vec![convex_part(&surface.vertices)?]);
    }
    let points: Vec<Vector> = surface.vertices.iter().map(|v| Vector::new(v.x, v.y, v.z)).collect();
    // Measured on the shipped example meshes: these keep every one's pieces within 1 % of its
    // volume with 4–9 pieces, in a fifth of a second or less.
    let params = VHACDParameters { resolution: 64, concavity: 0.002, max_convex_hulls: 32, ..Default::default() };
    let decomposition = VHACD::decompose(&params, &points, &surface.triangles, true);
    let parts: Vec<Part> = decomposition
        .compute_exact_convex_hulls(&points, &surface.triangles)
        .into_iter()
        .filter_map(|(hull, _)| {
            let hull: Vec<Vector3<f64>> = hull.iter().map(|v| Vector3::new(v.x, v.y, v.z)).collect();
            // A sliver piece has no volume: the pieces beside it cover it.
            convex_part(&hull).ok()
        })
        .collect();
    if parts.is_empty() {
        return Err("no convex pieces came out of the decomposition".into());
    }
    Ok(parts)
}
