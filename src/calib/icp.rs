//! Point-to-plane ICP between depth clouds (Chen & Medioni), with a Huber loss and shrinking
//! correspondence gates, plus the surface clouds it runs on (points with normals from a depth
//! image's pixel grid).

use super::rig::RgbdCamera;
use crate::geom::{Isometry3, Point2, Point3, Vector3};
use crate::image::DepthImage;
use kiddo::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::{Matrix3, Matrix3x6, Matrix6, Vector6};

/// Points with unit normals (world frame).
#[derive(Clone, Debug, Default)]
pub struct SurfaceCloud {
    pub points: Vec<Point3>,
    pub normals: Vec<Vector3>,
    /// Relative confidence per point (1 on average; empty = all 1).
    pub weights: Vec<f64>,
}

impl SurfaceCloud {
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// The same surface moved by `a_from_b` (points and normals).
    pub fn transformed(&self, a_from_b: &Isometry3) -> SurfaceCloud {
        SurfaceCloud {
            points: self.points.iter().map(|p| a_from_b * p).collect(),
            normals: self.normals.iter().map(|n| a_from_b.rotation * n).collect(),
            weights: self.weights.clone(),
        }
    }
    /// Appends another cloud.
    pub fn extend(&mut self, other: &SurfaceCloud) {
        let (mine, theirs) = (self.len(), other.len());
        if self.weights.len() != mine || other.weights.len() != theirs {
            self.weights.resize(mine, 1.0);
            self.weights
                .extend((0..theirs).map(|i| other.weights.get(i).copied().unwrap_or(1.0)));
        } else {
            self.weights.extend_from_slice(&other.weights);
        }
        self.points.extend_from_slice(&other.points);
        self.normals.extend_from_slice(&other.normals);
    }
    /// Weight of point i (1 when the cloud has none).
    pub fn weight(&self, i: usize) -> f64 {
        self.weights.get(i).copied().unwrap_or(1.0)
    }
    /// The points at the given indices.
    pub fn subset(&self, idx: &[usize]) -> SurfaceCloud {
        SurfaceCloud {
            points: idx.iter().map(|&i| self.points[i]).collect(),
            normals: idx.iter().map(|&i| self.normals[i]).collect(),
            weights: idx.iter().map(|&i| self.weight(i)).collect(),
        }
    }
}

/// Builds a surface cloud from a depth image of `camera`'s depth sensor placed at
/// `world_from_depth`: every `stride`-th pixel in u and v with a valid depth up to `max_depth_m`
/// and `keep(u, v)` true. Its normal is that of the least-squares plane through the 7 × 7 pixels
/// (every second pixel within 6) around it that lie on the same surface (depth within 2 % + 1 cm),
/// turned towards the camera: a plane fit over that window averages the depth noise that
/// neighbouring-pixel normals would amplify. Points with fewer than 30 such pixels (depth edges),
/// off a plane (curvature), or seen at more than 75° incidence are dropped.
pub fn surface_from_depth(
    depth: &DepthImage,
    camera: &RgbdCamera,
    world_from_depth: &Isometry3,
    stride: u32,
    max_depth_m: f64,
    keep: impl Fn(u32, u32) -> bool,
) -> SurfaceCloud {
    let s = stride.max(1);
    let min_cos_incidence = 75f64.to_radians().cos();
    let point = |u: i64, v: i64| -> Option<Point3> {
        if u < 0 || v < 0 || u >= depth.width as i64 || v >= depth.height as i64 {
            return None;
        }
        let raw = depth.get(u as u32, v as u32);
        let z = raw as f64 / camera.depth_units_per_m;
        (raw != 0 && z <= max_depth_m).then(|| camera.depth.unproject(&Point2::new(u as f64, v as f64), z))
    };
    let mut out = SurfaceCloud::default();
    for v in (0..depth.height).step_by(s as usize) {
        for u in (0..depth.width).step_by(s as usize) {
            if !keep(u, v) {
                continue;
            }
            let Some(p) = point(u as i64, v as i64) else { continue };
            let Some(n) = window_normal(&point, u as i64, v as i64, &p) else {
                continue;
            };
            if n.dot(&p.coords).abs() < min_cos_incidence * p.coords.norm() {
                continue;
            }
            out.points.push(world_from_depth * p);
            out.normals.push(world_from_depth.rotation * n);
            // Depth noise grows about as z²: weight by 1/σ² ∝ 1/z⁴ (normalised below).
            out.weights.push(1.0 / p.z.powi(4));
        }
    }
    let mean = out.weights.iter().sum::<f64>() / out.weights.len().max(1) as f64;
    if mean > 0.0 {
        out.weights.iter_mut().for_each(|w| *w /= mean);
    }
    out
}

/// The unit normal (towards the camera) of the plane fitted to the window around pixel (u, v),
/// or None at depth edges and on curved surfaces.
fn window_normal(point: &impl Fn(i64, i64) -> Option<Point3>, u: i64, v: i64, p: &Point3) -> Option<Vector3> {
    let tol = 0.01 + 0.02 * p.z;
    let mut pts = Vec::with_capacity(49);
    for dv in (-6..=6).step_by(2) {
        for du in (-6..=6).step_by(2) {
            if let Some(q) = point(u + du, v + dv) {
                if (q.z - p.z).abs() < tol {
                    pts.push(q.coords);
                }
            }
        }
    }
    if pts.len() < 30 {
        return None;
    }
    let mean = pts.iter().sum::<Vector3>() / pts.len() as f64;
    let cov = pts
        .iter()
        .fold(nalgebra::Matrix3::<f64>::zeros(), |c, q| c + (q - mean) * (q - mean).transpose());
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let total = eig.eigenvalues.sum();
    // Curvature (smallest eigenvalue's share): a plane has ~0, noise adds a little.
    if !(total > 0.0) || eig.eigenvalues[k] / total > 0.05 {
        return None;
    }
    let mut n: Vector3 = eig.eigenvectors.column(k).into_owned();
    if n.dot(&p.coords) > 0.0 {
        n = -n;
    }
    Some(n)
}

/// A k-d tree over a surface cloud's points.
pub struct SurfaceIndex {
    tree: ImmutableKdTree<f64, 3>,
}

impl SurfaceIndex {
    pub fn new(cloud: &SurfaceCloud) -> Self {
        let pts: Vec<[f64; 3]> = cloud.points.iter().map(|p| [p.x, p.y, p.z]).collect();
        SurfaceIndex {
            tree: ImmutableKdTree::new_from_slice(&pts),
        }
    }
    /// Index of the nearest point and its distance, metres.
    pub fn nearest(&self, p: &Point3) -> (usize, f64) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
        (nn.item as usize, nn.distance.sqrt())
    }
}

/// Settings of [`align_point_to_plane`].
#[derive(Clone, Debug)]
pub struct IcpOptions {
    pub max_iterations: usize,
    /// First correspondence gate, metres; it shrinks by `gate_shrink` per iteration down to `final_gate_m`.
    pub initial_gate_m: f64,
    pub final_gate_m: f64,
    pub gate_shrink: f64,
    /// Huber threshold on the point-to-plane distance, metres.
    pub huber_m: f64,
    /// Fewer matches than this: no alignment.
    pub min_matches: usize,
    /// Matched normals must agree to this angle, degrees.
    pub max_normal_angle_deg: f64,
    /// Give each dominant normal direction the same weight (see [`normal_balance`]).
    pub balance_normals: bool,
    /// Directions whose normal-matrix eigenvalue is below this fraction of the largest are not
    /// moved along (see [`constrained_step`]).
    pub min_direction_ratio: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        IcpOptions {
            max_iterations: 40,
            initial_gate_m: 0.2,
            final_gate_m: 0.04,
            gate_shrink: 0.8,
            huber_m: 0.01,
            min_matches: 200,
            max_normal_angle_deg: 45.0,
            balance_normals: true,
            min_direction_ratio: 0.02,
        }
    }
}

/// Result of one alignment.
#[derive(Clone, Debug)]
pub struct IcpResult {
    /// Moves the source cloud onto the target (both given in the same frame).
    pub target_from_source: Isometry3,
    /// Source points matched in the last iteration.
    pub matches: usize,
    /// RMS point-to-plane distance of those matches, metres.
    pub rms_m: f64,
    /// Smallest over largest eigenvalue of the last normal matrix (scaled): near 0 means the
    /// overlap does not fix all six degrees of freedom (e.g. a floor alone).
    pub conditioning: f64,
    /// How well the last matches fix the motion in its least-constrained direction, and which.
    pub observability: Observability,
    pub iterations: usize,
}

/// The least-constrained motion of an alignment: the generalised eigenvector of the point-to-plane
/// normal matrix H against the point-displacement matrix M (`H u = λ M u`). λ is the share of a
/// small move's mean squared point displacement that shows as point-to-plane distance: about 1
/// along a direction the surfaces face, about 0 for a slide along a floor or a wall (the move
/// cannot be measured there).
#[derive(Clone, Copy, Debug)]
pub struct Observability {
    /// The smallest λ (0 to 1).
    pub weakest: f64,
    /// That direction, scaled to move the matched points by 10 mm RMS: rotation about
    /// `centre` (axis × angle, radians), then translation (metres), in the clouds' frame.
    pub weakest_rotation: Vector3,
    pub weakest_translation: Vector3,
    pub centre: Point3,
}

impl Observability {
    /// Neither matrix measured (no matches).
    pub fn unknown() -> Self {
        Observability {
            weakest: 0.0,
            weakest_rotation: Vector3::zeros(),
            weakest_translation: Vector3::zeros(),
            centre: Point3::origin(),
        }
    }
}

/// The displacement Jacobian of a point at `arm` from the rotation centre: d = ω × arm + t.
fn displacement_jacobian(arm: &Vector3) -> Matrix3x6<f64> {
    let mut d = Matrix3x6::<f64>::zeros();
    let skew = Matrix3::new(0.0, arm.z, -arm.y, -arm.z, 0.0, arm.x, arm.y, -arm.x, 0.0);
    d.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew);
    d.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    d
}

/// The weakest direction of `h` against `m` (both summed with the same weights, `weight_sum`).
fn observability_of(h: &Matrix6<f64>, m: &Matrix6<f64>, weight_sum: f64, centre: Point3) -> Observability {
    let Some(chol) = m.cholesky() else {
        return Observability::unknown();
    };
    let Some(l_inv) = chol.l().try_inverse() else {
        return Observability::unknown();
    };
    let eig = (l_inv * h * l_inv.transpose()).symmetric_eigen();
    let k = eig.eigenvalues.imin();
    // u with uᵀ M u = 1: its mean squared displacement is 1 / weight_sum.
    let u = l_inv.transpose() * eig.eigenvectors.column(k);
    let scale = 0.01 * weight_sum.max(f64::MIN_POSITIVE).sqrt();
    Observability {
        weakest: eig.eigenvalues[k].clamp(0.0, 1.0),
        weakest_rotation: Vector3::new(u[0], u[1], u[2]) * scale,
        weakest_translation: Vector3::new(u[3], u[4], u[5]) * scale,
        centre,
    }
}

/// Aligns `source` onto `target` by point-to-plane ICP, starting from the identity. None when
/// fewer than `min_matches` source points find a partner.
pub fn align_point_to_plane(source: &SurfaceCloud, target: &SurfaceCloud, index: &SurfaceIndex, opts: &IcpOptions) -> Option<IcpResult> {
    if source.is_empty() || target.is_empty() {
        return None;
    }
    let centre = Point3::from(source.points.iter().map(|p| p.coords).sum::<Vector3>() / source.len() as f64);
    let balance = if opts.balance_normals {
        normal_balance(&source.normals)
    } else {
        vec![1.0; source.len()]
    };
    let cos_max = opts.max_normal_angle_deg.to_radians().cos();
    let mut t = Isometry3::identity();
    let mut gate = opts.initial_gate_m;
    let mut last = None;
    for it in 0..opts.max_iterations {
        let c = t * centre;
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let mut displacement = Matrix6::<f64>::zeros();
        let mut weight_sum = 0.0;
        let (mut sq, mut matches) = (0.0, 0usize);
        for (i, ((p, n_src), b)) in source.points.iter().zip(&source.normals).zip(&balance).enumerate() {
            let p = t * p;
            let (j, d) = index.nearest(&p);
            if d > gate || (t.rotation * n_src).dot(&target.normals[j]) < cos_max {
                continue;
            }
            let n = target.normals[j];
            let r = n.dot(&(p - target.points[j]));
            let w = b * source.weight(i) * target.weight(j) * if r.abs() <= opts.huber_m { 1.0 } else { opts.huber_m / r.abs() };
            let arm = (p - c).cross(&n);
            let jrow = Vector6::new(arm.x, arm.y, arm.z, n.x, n.y, n.z);
            h += w * jrow * jrow.transpose();
            g += w * r * jrow;
            let d = displacement_jacobian(&(p - c));
            displacement += w * d.transpose() * d;
            weight_sum += w;
            sq += r * r;
            matches += 1;
        }
        if matches < opts.min_matches {
            return None;
        }
        let conditioning = conditioning_of(&h);
        let delta = constrained_step(&h, &g, opts.min_direction_ratio)?;
        // Rotation about the source centroid, then translation.
        let step = Isometry3::translation(c.x, c.y, c.z)
            * Isometry3::new(
                Vector3::new(delta[3], delta[4], delta[5]),
                Vector3::new(delta[0], delta[1], delta[2]),
            )
            * Isometry3::translation(-c.x, -c.y, -c.z);
        t = step * t;
        last = Some(IcpResult {
            target_from_source: t,
            matches,
            rms_m: (sq / matches as f64).sqrt(),
            conditioning,
            observability: observability_of(&h, &displacement, weight_sum, c),
            iterations: it + 1,
        });
        let small = delta.fixed_rows::<3>(0).norm() < 1e-6 && delta.fixed_rows::<3>(3).norm() < 1e-6;
        if small && gate <= opts.final_gate_m {
            break;
        }
        gate = (gate * opts.gate_shrink).max(opts.final_gate_m);
    }
    last
}

/// Per-point weights that give each of the six dominant normal directions (±x, ±y, ±z) the
/// same total weight, so that a large floor does not drown the few walls and boxes that fix the
/// motion along it (normal-space balancing, after Rusinkiewicz & Levoy 2001).
fn normal_balance(normals: &[Vector3]) -> Vec<f64> {
    let bucket = |n: &Vector3| {
        let a = n.iamax();
        2 * a + usize::from(n[a] < 0.0)
    };
    let mut count = [0usize; 6];
    for n in normals {
        count[bucket(n)] += 1;
    }
    let used = count.iter().filter(|&&c| c > 0).count().max(1) as f64;
    let total = normals.len() as f64;
    normals
        .iter()
        .map(|n| (total / (used * count[bucket(n)] as f64)).min(50.0))
        .collect()
}

/// The Gauss-Newton step `-H⁻¹ g` restricted to the directions the overlap constrains: along
/// eigenvectors of H whose eigenvalue is below `min_ratio` of the largest the step is zero, so
/// noise cannot slide the clouds along a floor or a wall (degeneracy-aware solution remapping,
/// after Zhang, Kaess & Singh 2016).
fn constrained_step(h: &Matrix6<f64>, g: &Vector6<f64>, min_ratio: f64) -> Option<Vector6<f64>> {
    let eig = h.symmetric_eigen();
    let max = eig.eigenvalues.max();
    if !(max > 0.0) {
        return None;
    }
    let mut step = Vector6::zeros();
    for k in 0..6 {
        let lambda = eig.eigenvalues[k];
        if lambda >= min_ratio * max && lambda > 0.0 {
            let v = eig.eigenvectors.column(k);
            step -= v * (v.dot(g) / lambda);
        }
    }
    Some(step)
}

/// Eigenvalue ratio of the normal matrix with rotations scaled to metres at 1 m lever.
fn conditioning_of(h: &Matrix6<f64>) -> f64 {
    let eig = h.symmetric_eigenvalues();
    let max = eig.max();
    if max <= 0.0 {
        return 0.0;
    }
    (eig.min() / max).max(0.0)
}
