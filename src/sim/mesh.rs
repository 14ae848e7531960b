//! Triangle meshes of the simulated world: materials, procedural textures and primitives
//! (boxes, cylinders, spheres, capsules, tessellated planes).
//!
//! All positions are world-frame metres. Each vertex carries an object-space texture coordinate
//! (`tex`, metres) so procedural patterns stay attached to a moving object.

use crate::geom::{Isometry3, Point3, Vector3};

/// Procedural surface patterns, evaluated on the object-space coordinate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    /// Stripes of `period_m` across `axis` (object space).
    Stripes {
        period_m: f32,
        axis: [f32; 3],
    },
    /// A 3D checker of cell `size_m`.
    Checker {
        size_m: f32,
    },
    /// Blotchy value noise at `scale_m` (fabric, hair, wood).
    Noise {
        scale_m: f32,
    },
}

/// A surface material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// sRGB albedo in [0, 1].
    pub base: [f32; 3],
    /// Second colour of the pattern.
    pub alt: [f32; 3],
    pub pattern: Pattern,
    /// Near-infrared reflectivity in [0, 1] (drives depth dropouts on dark surfaces).
    pub ir_reflectivity: f32,
    /// Specular highlight strength (0 = matte).
    pub specular: f32,
}

impl Material {
    pub fn solid(rgb: [f32; 3]) -> Self {
        Material {
            base: rgb,
            alt: rgb,
            pattern: Pattern::Solid,
            ir_reflectivity: ir_from_rgb(rgb),
            specular: 0.0,
        }
    }
    pub fn with_pattern(mut self, alt: [f32; 3], pattern: Pattern) -> Self {
        self.alt = alt;
        self.pattern = pattern;
        self
    }
    pub fn with_specular(mut self, s: f32) -> Self {
        self.specular = s;
        self
    }

    /// Albedo at object-space point `t`.
    pub fn albedo(&self, t: [f32; 3]) -> [f32; 3] {
        let mix = |w: f32| -> [f32; 3] {
            let w = w.clamp(0.0, 1.0);
            [0, 1, 2].map(|i| self.base[i] * (1.0 - w) + self.alt[i] * w)
        };
        match self.pattern {
            Pattern::Solid => self.base,
            Pattern::Stripes { period_m, axis } => {
                let s = (t[0] * axis[0] + t[1] * axis[1] + t[2] * axis[2]) / period_m;
                mix(if s.rem_euclid(1.0) < 0.5 { 0.0 } else { 1.0 })
            }
            Pattern::Checker { size_m } => {
                let k = (t[0] / size_m).floor() as i64 + (t[1] / size_m).floor() as i64 + (t[2] / size_m).floor() as i64;
                mix(if k.rem_euclid(2) == 0 { 0.0 } else { 1.0 })
            }
            Pattern::Noise { scale_m } => {
                let n = 0.65 * value_noise([t[0] / scale_m, t[1] / scale_m, t[2] / scale_m])
                    + 0.35 * value_noise([t[0] * 3.1 / scale_m, t[1] * 3.1 / scale_m, t[2] * 3.1 / scale_m]);
                mix(n)
            }
        }
    }
}

/// Rough NIR reflectivity from a colour: dark (especially black) fabrics return little.
pub fn ir_from_rgb(rgb: [f32; 3]) -> f32 {
    let lum = 0.3 * rgb[0] + 0.59 * rgb[1] + 0.11 * rgb[2];
    (0.02 + 0.95 * lum).clamp(0.02, 1.0)
}

fn hash3(x: i32, y: i32, z: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343) ^ (y as u32).wrapping_mul(0xd816_3841) ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xffff) as f32 / 65535.0
}

/// Trilinear value noise in [0, 1].
pub fn value_noise(p: [f32; 3]) -> f32 {
    let f = p.map(|c| c.floor());
    let i = f.map(|c| c as i32);
    let d = [p[0] - f[0], p[1] - f[1], p[2] - f[2]].map(|t| t * t * (3.0 - 2.0 * t));
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { d[0] } else { 1.0 - d[0] })
                    * (if dy == 1 { d[1] } else { 1.0 - d[1] })
                    * (if dz == 1 { d[2] } else { 1.0 - d[2] });
                acc += w * hash3(i[0] + dx, i[1] + dy, i[2] + dz);
            }
        }
    }
    acc
}

/// What a surface is, for the ground-truth images: a person's part, or nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SurfaceLabel {
    /// Canonical part id (0 = not a person).
    pub part: u8,
    /// 0 = no person, k + 1 = person k.
    pub instance: u16,
}

/// One object's triangles. Per-vertex: position, normal, texture coordinate, part label.
/// Per-triangle: a material index (into the frame's material list).
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub positions: Vec<Point3>,
    pub normals: Vec<Vector3>,
    pub tex: Vec<[f32; 3]>,
    /// Canonical part id per vertex (0 for non-person geometry).
    pub parts: Vec<u8>,
    pub triangles: Vec<[u32; 3]>,
    pub materials: Vec<u16>,
    /// 0 = not a person, k + 1 = person k.
    pub instance: u16,
}

impl Mesh {
    /// Appends another mesh (its vertex indices shifted).
    pub fn append(&mut self, other: &Mesh) {
        let off = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.tex.extend_from_slice(&other.tex);
        self.parts.extend_from_slice(&other.parts);
        self.triangles
            .extend(other.triangles.iter().map(|t| [t[0] + off, t[1] + off, t[2] + off]));
        self.materials.extend_from_slice(&other.materials);
    }

    /// Applies a rigid transform to positions and normals (texture coordinates stay).
    pub fn transform(&mut self, world_from_object: &Isometry3) {
        for p in &mut self.positions {
            *p = world_from_object * *p;
        }
        for n in &mut self.normals {
            *n = world_from_object.rotation * *n;
        }
    }

    pub fn transformed(mut self, world_from_object: &Isometry3) -> Mesh {
        self.transform(world_from_object);
        self
    }

    /// Sets every triangle's material.
    pub fn with_material(mut self, m: u16) -> Mesh {
        self.materials.iter_mut().for_each(|x| *x = m);
        self
    }

    /// Recomputes area-weighted vertex normals from the triangles.
    pub fn recompute_normals(&mut self) {
        self.normals = vertex_normals(&self.positions, &self.triangles);
    }

    pub fn num_triangles(&self) -> usize {
        self.triangles.len()
    }

    fn push_vertex(&mut self, p: Point3, n: Vector3, t: [f32; 3]) -> u32 {
        self.positions.push(p);
        self.normals.push(n);
        self.tex.push(t);
        self.parts.push(0);
        (self.positions.len() - 1) as u32
    }

    fn push_tri(&mut self, t: [u32; 3]) {
        self.triangles.push(t);
        self.materials.push(0);
    }
}

/// Area-weighted vertex normals.
pub fn vertex_normals(positions: &[Point3], triangles: &[[u32; 3]]) -> Vec<Vector3> {
    let mut n = vec![Vector3::zeros(); positions.len()];
    for t in triangles {
        let (a, b, c) = (positions[t[0] as usize], positions[t[1] as usize], positions[t[2] as usize]);
        let f = (b - a).cross(&(c - a));
        for &i in t {
            n[i as usize] += f;
        }
    }
    for v in &mut n {
        let l = v.norm();
        *v = if l > 0.0 { *v / l } else { Vector3::z() };
    }
    n
}

fn tex_of(p: &Point3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// A tessellated rectangle `origin + s·u + t·v`, s,t in [0,1], with `nu × nv` cells; the normal is
/// `u × v` (counter-clockwise seen from the front).
pub fn grid(origin: Point3, u: Vector3, v: Vector3, nu: usize, nv: usize) -> Mesh {
    let mut m = Mesh::default();
    let n = u.cross(&v).normalize();
    let (nu, nv) = (nu.max(1), nv.max(1));
    for j in 0..=nv {
        for i in 0..=nu {
            let p = origin + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64);
            m.push_vertex(p, n, tex_of(&p));
        }
    }
    let idx = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    for j in 0..nv {
        for i in 0..nu {
            m.push_tri([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            m.push_tri([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
    m
}

/// An axis-aligned box centred on the origin with half extents `h`, each face tessellated into
/// cells of at most `cell_m`. Faces point outwards.
pub fn cuboid(h: Vector3, cell_m: f64) -> Mesh {
    let mut m = Mesh::default();
    let cells = |len: f64| ((len / cell_m).ceil() as usize).clamp(1, 64);
    let faces: [(Vector3, Vector3, Vector3); 6] = [
        (
            Vector3::new(h.x, -h.y, -h.z),
            Vector3::new(0.0, 2.0 * h.y, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * h.z),
        ),
        (
            Vector3::new(-h.x, -h.y, -h.z),
            Vector3::new(0.0, 0.0, 2.0 * h.z),
            Vector3::new(0.0, 2.0 * h.y, 0.0),
        ),
        (
            Vector3::new(-h.x, h.y, -h.z),
            Vector3::new(0.0, 0.0, 2.0 * h.z),
            Vector3::new(2.0 * h.x, 0.0, 0.0),
        ),
        (
            Vector3::new(-h.x, -h.y, -h.z),
            Vector3::new(2.0 * h.x, 0.0, 0.0),
            Vector3::new(0.0, 0.0, 2.0 * h.z),
        ),
        (
            Vector3::new(-h.x, -h.y, h.z),
            Vector3::new(2.0 * h.x, 0.0, 0.0),
            Vector3::new(0.0, 2.0 * h.y, 0.0),
        ),
        (
            Vector3::new(-h.x, -h.y, -h.z),
            Vector3::new(0.0, 2.0 * h.y, 0.0),
            Vector3::new(2.0 * h.x, 0.0, 0.0),
        ),
    ];
    for (o, u, v) in faces {
        m.append(&grid(Point3::from(o), u, v, cells(u.norm()), cells(v.norm())));
    }
    m
}

/// A UV sphere of `radius` centred on the origin.
pub fn sphere(radius: f64, n_lat: usize, n_lon: usize) -> Mesh {
    let mut m = Mesh::default();
    let (n_lat, n_lon) = (n_lat.max(3), n_lon.max(3));
    for i in 0..=n_lat {
        let th = std::f64::consts::PI * i as f64 / n_lat as f64;
        for j in 0..=n_lon {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / n_lon as f64;
            let n = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
            let p = Point3::from(n * radius);
            m.push_vertex(p, n, tex_of(&p));
        }
    }
    let idx = |i: usize, j: usize| (i * (n_lon + 1) + j) as u32;
    for i in 0..n_lat {
        for j in 0..n_lon {
            if i > 0 {
                m.push_tri([idx(i, j), idx(i + 1, j), idx(i, j + 1)]);
            }
            if i + 1 < n_lat {
                m.push_tri([idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)]);
            }
        }
    }
    m
}

/// A closed cylinder along +z from z = 0 to z = `length`, `radius`, with `n` sides.
pub fn cylinder(radius: f64, length: f64, n: usize) -> Mesh {
    let mut m = Mesh::default();
    let n = n.max(3);
    let rings = ((length / 0.1).ceil() as usize).clamp(1, 40);
    for r in 0..=rings {
        let z = length * r as f64 / rings as f64;
        for j in 0..=n {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / n as f64;
            let nn = Vector3::new(ph.cos(), ph.sin(), 0.0);
            let p = Point3::new(radius * ph.cos(), radius * ph.sin(), z);
            m.push_vertex(p, nn, tex_of(&p));
        }
    }
    let idx = |r: usize, j: usize| (r * (n + 1) + j) as u32;
    for r in 0..rings {
        for j in 0..n {
            m.push_tri([idx(r, j), idx(r, j + 1), idx(r + 1, j + 1)]);
            m.push_tri([idx(r, j), idx(r + 1, j + 1), idx(r + 1, j)]);
        }
    }
    for (z, up) in [(0.0, -1.0), (length, 1.0)] {
        let c = m.push_vertex(Point3::new(0.0, 0.0, z), Vector3::new(0.0, 0.0, up), [0.0, 0.0, z as f32]);
        let first = m.positions.len() as u32;
        for j in 0..=n {
            let ph = 2.0 * std::f64::consts::PI * j as f64 / n as f64;
            let p = Point3::new(radius * ph.cos(), radius * ph.sin(), z);
            m.push_vertex(p, Vector3::new(0.0, 0.0, up), tex_of(&p));
        }
        for j in 0..n as u32 {
            if up > 0.0 {
                m.push_tri([c, first + j, first + j + 1]);
            } else {
                m.push_tri([c, first + j + 1, first + j]);
            }
        }
    }
    m
}

/// A capsule (cylinder with hemispherical caps) from `a` to `b`, in world coordinates.
pub fn capsule(a: Point3, b: Point3, radius: f64) -> Mesh {
    let d = b - a;
    let len = d.norm();
    let mut body = cylinder(radius, len.max(1e-6), 16);
    // Drop the flat caps: the spheres close the ends.
    let keep = body.triangles.len() - 2 * 16;
    body.triangles.truncate(keep);
    body.materials.truncate(keep);
    let mut m = body;
    for z in [0.0, len] {
        let s = sphere(radius, 8, 16).transformed(&Isometry3::translation(0.0, 0.0, z));
        m.append(&s);
    }
    let rot = nalgebra::UnitQuaternion::rotation_between(&Vector3::z(), &d).unwrap_or_else(|| {
        if d.z < 0.0 {
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        } else {
            nalgebra::UnitQuaternion::identity()
        }
    });
    m.transform(&Isometry3::from_parts(nalgebra::Translation3::from(a.coords), rot));
    m
}
