//! Procedural object families beyond the primitives: random convex hulls, superquadrics,
//! capsules, extrusions of random polygons, two-part tools, and hollow shapes (mugs, bowls).
//! Each is a union of convex parts in its object's frame, so the renderer, the judge and the
//! engine see one geometry.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::sync::Arc;

use ugrasp_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use ugrasp_robot::SplitMix;

use crate::polytope::Polytope;
use crate::scene::{Part, Shape};

/// A convex part holding `points` (object frame): the hull about the points' mean, placed
/// there, so that the part's bounding sphere is tight.
pub fn convex_part(points: &[Vector3<f64>]) -> Result<Part, String> {
    let mean = points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64;
    let local: Vec<Vector3<f64>> = points.iter().map(|p| p - mean).collect();
    let hull = Polytope::hull(&local)?;
    Ok(Part { shape: Shape::Convex { hull: Arc::new(hull) }, pose: Isometry3::translation(mean.x, mean.y, mean.z) })
}

/// `sign(v) |v|^e`: the superquadric's signed power.
fn signed_power(v: f64, e: f64) -> f64 {
    v.signum() * v.abs().powf(e)
}

/// A superellipsoid of half axes `half` and shape exponents `e1` (latitude) and `e2`
/// (longitude): 1 and 1 an ellipsoid, towards 0 a box, 2 an octahedron. Convex for exponents
/// in (0, 2], which is checked; sampled at 9 latitudes and 16 longitudes.
pub fn superquadric(half: [f64; 3], e1: f64, e2: f64) -> Result<Part, String> {
    if !(e1 > 0.0 && e1 <= 2.0 && e2 > 0.0 && e2 <= 2.0) {
        return Err(format!("superquadric exponents in (0, 2] (convex), got {e1} and {e2}"));
    }
    let mut points = Vec::new();
    for i in 0..=8 {
        let eta = -FRAC_PI_2 + PI * f64::from(i) / 8.0;
        for j in 0..16 {
            let omega = TAU * f64::from(j) / 16.0;
            let ring = signed_power(eta.cos(), e1);
            points.push(Vector3::new(
                half[0] * ring * signed_power(omega.cos(), e2),
                half[1] * ring * signed_power(omega.sin(), e2),
                half[2] * signed_power(eta.sin(), e1),
            ));
        }
    }
    convex_part(&points)
}

/// A capsule of `radius` whose axis runs along x, `half_length` from the centre to each
/// hemisphere's centre.
pub fn capsule(radius: f64, half_length: f64) -> Result<Part, String> {
    let mut points = Vec::new();
    for side in [-1.0, 1.0] {
        for i in 0..=6 {
            // Each end's hemisphere only: its inner half lies inside the hull anyway.
            let polar = FRAC_PI_2 * f64::from(i) / 6.0;
            for j in 0..12 {
                let a = TAU * f64::from(j) / 12.0;
                let r = radius * polar.sin();
                points.push(Vector3::new(side * (half_length + radius * polar.cos()), r * a.cos(), r * a.sin()));
            }
        }
    }
    convex_part(&points)
}

/// A polygon (counter-clockwise, star-shaped about the origin: every vertex seen from it)
/// extruded `height` along z, centred on z = 0: one triangular prism per edge.
pub fn extrusion(polygon: &[[f64; 2]], height: f64) -> Result<Vec<Part>, String> {
    if polygon.len() < 3 {
        return Err(format!("a polygon of {} vertices (at least 3)", polygon.len()));
    }
    let h = height / 2.0;
    (0..polygon.len())
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % polygon.len()]);
            if a[0] * b[1] - a[1] * b[0] <= 0.0 {
                return Err(format!("the polygon is not star-shaped about the origin at its edge {i}"));
            }
            let prism: Vec<Vector3<f64>> = [[0.0, 0.0], a, b]
                .iter()
                .flat_map(|p| [Vector3::new(p[0], p[1], -h), Vector3::new(p[0], p[1], h)])
                .collect();
            convex_part(&prism)
        })
        .collect()
}

/// A body of revolution about z whose wall runs between two profiles (radius, height) of
/// equal length, `sectors` around: each band of each sector a convex part.
fn revolved_wall(outer: &[[f64; 2]], inner: &[[f64; 2]], sectors: usize) -> Result<Vec<Part>, String> {
    let mut parts = Vec::new();
    for k in 0..sectors {
        let (a0, a1) = (TAU * k as f64 / sectors as f64, TAU * (k + 1) as f64 / sectors as f64);
        for band in 0..outer.len() - 1 {
            let mut points = Vec::with_capacity(8);
            for profile in [outer, inner] {
                for [r, z] in [profile[band], profile[band + 1]] {
                    for a in [a0, a1] {
                        points.push(Vector3::new(r * a.cos(), r * a.sin(), z));
                    }
                }
            }
            parts.push(convex_part(&points)?);
        }
    }
    Ok(parts)
}

/// A mug: a wall of `outer_radius` and `wall` thickness, `height` tall, a bottom, and a
/// C-shaped handle on the +x side.
pub fn mug(outer_radius: f64, wall: f64, height: f64) -> Result<Vec<Part>, String> {
    let bottom = 0.006;
    let mut parts = revolved_wall(
        &[[outer_radius, 0.0], [outer_radius, height]],
        &[[outer_radius - wall, 0.0], [outer_radius - wall, height]],
        16,
    )?;
    parts.push(Part::at(
        Shape::Cylinder { radius: outer_radius - wall / 2.0, half_height: bottom / 2.0 },
        [0.0, 0.0, bottom / 2.0],
    ));
    // The handle: two bars out of the wall and one down between them.
    let (reach, bar, width) = (0.024, 0.006, 0.012);
    let span = height * 0.6;
    let x = outer_radius - wall / 2.0 + reach / 2.0;
    for z in [height / 2.0 - span / 2.0, height / 2.0 + span / 2.0] {
        let half = Vector3::new(reach / 2.0, width / 2.0, bar / 2.0);
        parts.push(Part::at(Shape::Box { half }, [x, 0.0, z]));
    }
    let half = Vector3::new(bar / 2.0, width / 2.0, span / 2.0 + bar / 2.0);
    parts.push(Part::at(Shape::Box { half }, [outer_radius - wall / 2.0 + reach, 0.0, height / 2.0]));
    Ok(parts)
}

/// A bowl: a rounded shell from a foot of `0.45 rim_radius` to the rim, `depth` deep, with a
/// wall `thickness` thick, on a flat foot.
pub fn bowl(rim_radius: f64, depth: f64, thickness: f64) -> Result<Vec<Part>, String> {
    let foot = 0.45 * rim_radius;
    let outer: Vec<[f64; 2]> = (0..=4)
        .map(|j| {
            let phi = FRAC_PI_2 * f64::from(j) / 4.0;
            [foot + (rim_radius - foot) * phi.sin(), depth * (1.0 - phi.cos())]
        })
        .collect();
    let inner: Vec<[f64; 2]> = outer.iter().map(|[r, z]| [r - thickness, z + thickness]).collect();
    let mut parts = revolved_wall(&outer, &inner, 16)?;
    parts.push(Part::at(Shape::Cylinder { radius: foot, half_height: thickness / 2.0 }, [0.0, 0.0, thickness / 2.0]));
    Ok(parts)
}

/// A two-part tool lying on the table: a handle along x (a rod or a flat bar) and a head across
/// its end, centred on it (a T: a hammer, a mallet) or to one side (an L: a hook, a key).
pub fn tool(
    handle_radius: f64,
    handle_half_length: f64,
    head_half: [f64; 3],
    l_shaped: bool,
    round: bool,
) -> Vec<Part> {
    let handle = if round {
        Part {
            shape: Shape::Cylinder { radius: handle_radius, half_height: handle_half_length },
            pose: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, handle_radius),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2),
            ),
        }
    } else {
        let half = Vector3::new(handle_half_length, handle_radius * 1.4, handle_radius * 0.6);
        Part::at(Shape::Box { half }, [0.0, 0.0, half.z])
    };
    let y = if l_shaped { head_half[1] - handle_radius } else { 0.0 };
    let head = Part::at(
        Shape::Box { half: Vector3::new(head_half[0], head_half[1], head_half[2]) },
        [handle_half_length + head_half[0] * 0.8, y, head_half[2]],
    );
    // Centred along x on its length, so that its bounding sphere and footprint are tight.
    let shift = Translation3::new(-head_half[0] * 0.9, 0.0, 0.0);
    [handle, head].into_iter().map(|p| Part { pose: shift * p.pose, ..p }).collect()
}

/// A random convex hull resting on its most stable face, or why it could not be made (never
/// expected for the drawn ranges).
pub(crate) fn random_hull(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    let half = [rng.range(0.015, 0.05), rng.range(0.015, 0.05), rng.range(0.015, 0.045)];
    let n = 8 + (rng.next_u64() % 9) as usize;
    let points: Vec<Vector3<f64>> = (0..n)
        .map(|_| {
            // Points on the ellipsoid's surface, pushed in a little at random: irregular faces.
            let d = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * rng.range(0.7, 1.0);
            Vector3::new(d.x * half[0], d.y * half[1], d.z * half[2])
        })
        .collect();
    let part = convex_part(&points)?;
    // Set down on its most stable face, as a dropped stone comes to rest.
    let Shape::Convex { hull } = &part.shape else { unreachable!("convex_part makes convex parts") };
    let rest = hull.resting_rotation();
    convex_part(&points.iter().map(|p| rest * p).collect::<Vec<_>>()).map(|p| vec![p])
}

/// A random convex superellipsoid, lying with its shortest axis up (its stable pose).
pub(crate) fn random_superquadric(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    let mut half = [rng.range(0.015, 0.05), rng.range(0.015, 0.05), rng.range(0.015, 0.05)];
    half.sort_by(|a, b| b.total_cmp(a));
    superquadric(half, rng.range(0.25, 1.6), rng.range(0.25, 1.6)).map(|p| vec![p])
}

/// A random capsule lying on its side.
pub(crate) fn random_capsule(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    capsule(rng.range(0.012, 0.03), rng.range(0.015, 0.055)).map(|p| vec![p])
}

/// A random star-shaped polygon extruded into a flat prism.
pub(crate) fn random_extrusion(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    let n = 5 + (rng.next_u64() % 5) as usize;
    let radius = rng.range(0.025, 0.055);
    let polygon: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let a = TAU * (i as f64 + rng.range(-0.25, 0.25)) / n as f64;
            let r = radius * rng.range(0.45, 1.0);
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    extrusion(&polygon, rng.range(0.015, 0.05))
}

/// A random T- or L-shaped tool.
pub(crate) fn random_tool(rng: &mut SplitMix) -> Vec<Part> {
    let radius = rng.range(0.009, 0.016);
    let half_length = rng.range(0.05, 0.085);
    let head = [rng.range(0.01, 0.02), rng.range(0.025, 0.05), rng.range(radius + 0.002, 0.024)];
    tool(radius, half_length, head, rng.uniform() < 0.5, rng.uniform() < 0.5)
}

/// A random mug.
pub(crate) fn random_mug(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    mug(rng.range(0.03, 0.045), rng.range(0.004, 0.007), rng.range(0.06, 0.1))
}

/// A random bowl.
pub(crate) fn random_bowl(rng: &mut SplitMix) -> Result<Vec<Part>, String> {
    bowl(rng.range(0.05, 0.075), rng.range(0.035, 0.055), 0.005)
}
