//! Surface normals from a depth image: a robust plane fit over the back-projected
//! neighbours of a pixel, and the shortest-arc rotation onto the normal.
//!
//! The paper's second grasp-pose option aligns the approach with the surface normal; it used
//! a learned estimator (GeoNet, 470 ms per query). A plane fit over a window answers in
//! microseconds and says how good its answer is (residual, points used).

use ugrasp_robot::nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// A pinhole camera: focal lengths and principal point in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
}

impl Pinhole {
    /// The point at pixel (u, v) and depth z, in the optical frame (x right, y down, z forward).
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }
}

/// A depth image in metres, row-major, NaN (or ≤ 0) where missing.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width × height` depths (m).
    pub depth: &'a [f32],
}

impl DepthView<'_> {
    fn at(&self, u: usize, v: usize) -> Option<f64> {
        let d = self.depth[v * self.width + u];
        (d.is_finite() && d > 0.0).then_some(f64::from(d))
    }
}

/// How the fit chooses its points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalParams {
    /// Half the window side, in samples: the window holds `(2·radius + 1)²` samples.
    pub radius: usize,
    /// Pixels between samples (dilation): a wider window for the same cost, which averages
    /// depth noise better (the slope error falls with the window's width).
    pub stride: usize,
    /// Fewest valid points the fit needs.
    pub min_points: usize,
    /// A neighbour further than this from the reference depth belongs to another surface (m) …
    pub max_depth_jump_m: f64,
    /// … plus this fraction of the reference depth, since noise grows with distance.
    pub max_depth_jump_rel: f64,
}

impl Default for NormalParams {
    fn default() -> Self {
        Self { radius: 7, stride: 2, min_points: 12, max_depth_jump_m: 0.01, max_depth_jump_rel: 0.03 }
    }
}

/// A surface normal and how well the plane fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalEstimate {
    /// Unit normal in the optical frame, facing the camera (n · p < 0).
    pub normal: Vector3<f64>,
    /// The surface point at the pixel, on the fitted plane (m).
    pub point: Vector3<f64>,
    /// RMS distance of the inliers from the plane (m).
    pub residual_m: f64,
    /// Inliers used by the final fit.
    pub points_used: usize,
}

/// Why no normal could be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NormalError {
    /// The pixel lies outside the image.
    #[error("pixel ({u}, {v}) is outside the {width}×{height} image")]
    OutsideImage {
        /// Column.
        u: f64,
        /// Row.
        v: f64,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// Too few valid neighbours on the pixel's surface.
    #[error("only {found} valid neighbours on the surface at ({u}, {v}), {needed} needed")]
    TooFewPoints {
        /// Column.
        u: f64,
        /// Row.
        v: f64,
        /// Points found.
        found: usize,
        /// Points needed.
        needed: usize,
    },
}

/// The surface normal at pixel (u, v).
///
/// Neighbours in the window are back-projected; those missing, or further in depth from the
/// reference (the pixel's own depth, or the window's median where the pixel has none) than
/// the jump threshold, are left out, so a window across an object's edge fits only the
/// pixel's own surface. A least-squares plane is fitted (smallest eigenvector of the points'
/// covariance), points further than 2.5 robust deviations from it are dropped, and the plane
/// is fitted again.
pub fn estimate_normal(
    depth: &DepthView<'_>,
    camera: &Pinhole,
    u: f64,
    v: f64,
    params: &NormalParams,
) -> Result<NormalEstimate, NormalError> {
    let (width, height) = (depth.width, depth.height);
    if !(u >= 0.0 && v >= 0.0 && u < width as f64 && v < height as f64) {
        return Err(NormalError::OutsideImage { u, v, width, height });
    }
    let (pu, pv) = (u as i64, v as i64);
    let (r, step) = (params.radius as i64, params.stride.max(1) as i64);
    let too_few = |found| NormalError::TooFewPoints { u, v, found, needed: params.min_points };

    let mut samples: Vec<(usize, usize, f64)> = Vec::with_capacity((2 * params.radius + 1).pow(2));
    for dy in -r..=r {
        let y = pv + dy * step;
        if y < 0 || y >= height as i64 {
            continue;
        }
        for dx in -r..=r {
            let x = pu + dx * step;
            if x < 0 || x >= width as i64 {
                continue;
            }
            if let Some(z) = depth.at(x as usize, y as usize) {
                samples.push((x as usize, y as usize, z));
            }
        }
    }
    let (pu, pv) = (pu as usize, pv as usize);
    let reference = match depth.at(pu, pv) {
        Some(z) => z,
        None => {
            if samples.is_empty() {
                return Err(too_few(0));
            }
            let mut zs: Vec<f64> = samples.iter().map(|s| s.2).collect();
            let mid = zs.len() / 2;
            *zs.select_nth_unstable_by(mid, f64::total_cmp).1
        }
    };
    let jump = params.max_depth_jump_m + params.max_depth_jump_rel * reference;
    let mut points: Vec<Vector3<f64>> = samples
        .iter()
        .filter(|s| (s.2 - reference).abs() <= jump)
        .map(|&(x, y, z)| camera.back_project(x as f64, y as f64, z))
        .collect();
    if points.len() < params.min_points.max(3) {
        return Err(too_few(points.len()));
    }

    let (mut centroid, mut normal) = fit_plane(&points);
    // One robust pass: drop points far from the first plane (outliers, a second surface at a
    // similar depth), then fit again.
    let distances: Vec<f64> = points.iter().map(|p| (p - centroid).dot(&normal).abs()).collect();
    let mut sorted = distances.clone();
    let mid = sorted.len() / 2;
    let mad = *sorted.select_nth_unstable_by(mid, f64::total_cmp).1;
    let cut = (2.5 * 1.4826 * mad).max(1e-4);
    if distances.iter().any(|&d| d > cut) {
        let kept: Vec<Vector3<f64>> =
            points.iter().zip(&distances).filter(|(_, &d)| d <= cut).map(|(p, _)| *p).collect();
        if kept.len() >= params.min_points.max(3) {
            points = kept;
            (centroid, normal) = fit_plane(&points);
        }
    }
    let residual_m =
        (points.iter().map(|p| (p - centroid).dot(&normal).powi(2)).sum::<f64>() / points.len() as f64).sqrt();

    // Face the camera (at the origin of the optical frame).
    if normal.dot(&centroid) > 0.0 {
        normal = -normal;
    }
    // The surface point at the pixel: where the pixel's ray meets the plane.
    let ray = camera.back_project(u, v, 1.0);
    let t = centroid.dot(&normal) / ray.dot(&normal);
    let point = if t.is_finite() && t > 0.0 { ray * t } else { centroid };
    Ok(NormalEstimate { normal, point, residual_m, points_used: points.len() })
}

/// Centroid and unit normal of the least-squares plane through `points`.
fn fit_plane(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    let eigen = cov.symmetric_eigen();
    let (i, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .fold((0, f64::INFINITY), |best, (i, &l)| if l < best.1 { (i, l) } else { best });
    (centroid, eigen.eigenvectors.column(i).normalize())
}

/// The shortest-arc rotation taking unit vector `from` onto unit vector `to`.
///
/// Parallel vectors give the identity; opposite vectors, for which the shortest arc is not
/// unique, give a half turn about an axis perpendicular to `from`.
pub fn shortest_arc(from: &Vector3<f64>, to: &Vector3<f64>) -> UnitQuaternion<f64> {
    let (a, b) = (from.normalize(), to.normalize());
    let dot = a.dot(&b);
    if dot < -1.0 + 1e-12 {
        // Any axis perpendicular to `a`: cross with the basis vector least aligned with it.
        let helper = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let axis = ugrasp_robot::nalgebra::Unit::new_normalize(a.cross(&helper));
        return UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
    }
    let c = a.cross(&b);
    UnitQuaternion::from_quaternion(ugrasp_robot::nalgebra::Quaternion::new(1.0 + dot, c.x, c.y, c.z))
}

/// The rotation that takes the optical axis (+z) onto the inward normal (−`normal`).
pub fn approach_rotation(normal: &Vector3<f64>) -> UnitQuaternion<f64> {
    shortest_arc(&Vector3::z(), &-normal)
}
