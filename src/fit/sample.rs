//! Mesh helpers: area-weighted vertex normals and uniform (barycentric) surface sampling — the
//! completed per-person cloud of seed 002: the fitted body's whole surface, including the parts
//! no camera saw.

use crate::geom::{Point3, Vector3};
use crate::parts::Part;
use rand::{Rng, SeedableRng};

/// Area-weighted vertex normals (unit; zero for isolated vertices).
pub fn vertex_normals(vertices: &[Point3], faces: &[[u32; 3]]) -> Vec<Vector3> {
    let mut n = vec![Vector3::zeros(); vertices.len()];
    for f in faces {
        let (a, b, c) = (f[0] as usize, f[1] as usize, f[2] as usize);
        if a >= vertices.len() || b >= vertices.len() || c >= vertices.len() {
            continue;
        }
        let fa = (vertices[b] - vertices[a]).cross(&(vertices[c] - vertices[a]));
        n[a] += fa;
        n[b] += fa;
        n[c] += fa;
    }
    for v in &mut n {
        let l = v.norm();
        if l > 0.0 {
            *v /= l;
        }
    }
    n
}

/// A point on the surface with the part of the face it lies on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceSample {
    pub p: Point3,
    pub normal: Vector3,
    pub part: Part,
}

/// `n` points distributed uniformly by area over the mesh (barycentric sampling with the
/// √u trick), deterministic for a given `seed`. Each sample takes the part of the face's
/// nearest corner. Empty when the mesh has no area.
pub fn sample_surface(vertices: &[Point3], faces: &[[u32; 3]], vertex_parts: &[Part], n: usize, seed: u64) -> Vec<SurfaceSample> {
    let valid: Vec<&[u32; 3]> = faces.iter().filter(|f| f.iter().all(|&i| (i as usize) < vertices.len())).collect();
    let mut cdf = Vec::with_capacity(valid.len());
    let mut total = 0.0;
    for f in &valid {
        let (a, b, c) = (vertices[f[0] as usize], vertices[f[1] as usize], vertices[f[2] as usize]);
        total += 0.5 * (b - a).cross(&(c - a)).norm();
        cdf.push(total);
    }
    if !(total > 0.0) || n == 0 {
        return Vec::new();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let t = rng.random::<f64>() * total;
        let k = cdf.partition_point(|&c| c < t).min(valid.len() - 1);
        let f = valid[k];
        let (a, b, c) = (vertices[f[0] as usize], vertices[f[1] as usize], vertices[f[2] as usize]);
        let (u, v): (f64, f64) = (rng.random(), rng.random());
        let su = u.sqrt();
        let (w0, w1, w2) = (1.0 - su, su * (1.0 - v), su * v);
        let p = Point3::from(w0 * a.coords + w1 * b.coords + w2 * c.coords);
        let nrm = (b - a).cross(&(c - a));
        let normal = if nrm.norm() > 0.0 { nrm.normalize() } else { Vector3::zeros() };
        let corner = if w0 >= w1 && w0 >= w2 {
            0
        } else if w1 >= w2 {
            1
        } else {
            2
        };
        let part = vertex_parts.get(f[corner] as usize).copied().unwrap_or(Part::Background);
        out.push(SurfaceSample { p, normal, part });
    }
    out
}

/// Total surface area of a mesh (m²).
pub fn surface_area(vertices: &[Point3], faces: &[[u32; 3]]) -> f64 {
    faces
        .iter()
        .filter(|f| f.iter().all(|&i| (i as usize) < vertices.len()))
        .map(|f| {
            let (a, b, c) = (vertices[f[0] as usize], vertices[f[1] as usize], vertices[f[2] as usize]);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .sum()
}
