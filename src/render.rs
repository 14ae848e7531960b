//! Fitted bodies rendered into a camera: per colour pixel, the body part, the person and the
//! rendered depth, with occlusion between people (the nearest surface wins).
//!
//! This is the simulator's z-buffer rasteriser ([`crate::sim::raster`]) and its label rule
//! ([`crate::sim::shade::label_images`]: the part of the triangle corner nearest the pixel's
//! surface point) applied to the fitted meshes only, so a rendered fit and a simulated ground
//! truth are labelled the same way. Used by the pseudo labels ([`crate::pseudo`]).

use crate::body::BodyModel;
use crate::calib::PinholeCamera;
use crate::geom::{Isometry3, Point3};
use crate::image::LabelImage;
use crate::project::RayTables;
use crate::sim::mesh::{vertex_normals, Material, Mesh};
pub use crate::sim::raster::ray_table;
use crate::sim::raster::{rasterize, RasterOptions, RenderScene};
use crate::sim::shade::label_images;

/// One fitted body to render.
#[derive(Clone, Copy, Debug)]
pub struct FittedBody<'a> {
    /// The person's id (its track id); rendered as instance `person + 1`.
    pub person: u16,
    /// The fitted mesh's vertices (world frame, the model's vertex order).
    pub vertices: &'a [Point3],
}

/// What the fitted bodies look like from one camera.
#[derive(Clone, Debug)]
pub struct BodyRender {
    pub width: u32,
    pub height: u32,
    /// Canonical part id per pixel; 0 where no body is seen.
    pub parts: LabelImage,
    /// 0 where no body is seen, `person + 1` (capped at 255) where one is.
    pub instances: LabelImage,
    /// Depth of the rendered surface along the camera's optical axis, metres; 0 where no body.
    pub z_m: Vec<f32>,
}

impl BodyRender {
    /// Whether any body covers pixel index `i` (`v · width + u`).
    pub fn covers(&self, i: usize) -> bool {
        self.instances.data[i] != 0
    }
}

/// The mesh of one fitted body: the model's faces and per-vertex parts on the fitted vertices.
fn body_mesh(model: &BodyModel, body: &FittedBody) -> Mesh {
    let parts = model.vertex_parts().iter().map(|p| p.id()).collect();
    let triangles = model.faces().to_vec();
    Mesh {
        positions: body.vertices.to_vec(),
        normals: vertex_normals(body.vertices, &triangles),
        tex: vec![[0.0; 3]; body.vertices.len()],
        parts,
        materials: vec![0; triangles.len()],
        triangles,
        instance: body.person.saturating_add(1),
    }
}

/// The per-pixel rays of the cameras [`render_bodies`] renders into, computed once per camera.
static RAYS: RayTables<[f64; 2]> = RayTables::new();

/// Computes `camera`'s ray table now (it takes an undistortion per pixel), so that the first
/// [`render_bodies`] into it does not: a long-running pipeline prepares its cameras at start.
pub fn prepare(camera: &PinholeCamera) {
    RAYS.get(camera, ray_table);
}

/// Renders `bodies` (fits of `model`) into `camera` placed at `world_from_cam`. Bodies whose
/// vertex count is not the model's are skipped (they cannot carry its faces). The camera's ray
/// table is computed once per camera (see [`prepare`]) and shared by later calls.
pub fn render_bodies(model: &BodyModel, bodies: &[FittedBody], camera: &PinholeCamera, world_from_cam: &Isometry3) -> BodyRender {
    let rays = RAYS.get(camera, ray_table);
    let mut scene = RenderScene::new(vec![Material::solid([0.5; 3])]);
    for b in bodies.iter().filter(|b| b.vertices.len() == model.num_vertices()) {
        scene.add(&body_mesh(model, b));
    }
    let vis = rasterize(&scene, camera, &world_from_cam.inverse(), &rays, &RasterOptions::default());
    let (parts, instances) = label_images(&scene, &vis, camera.width, camera.height, 1);
    BodyRender {
        width: camera.width,
        height: camera.height,
        parts,
        instances,
        z_m: vis.z_m,
    }
}
