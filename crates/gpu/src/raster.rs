//! The mesh rasteriser of stage 2 on the GPU: `mesh::raster` (face id, camera-space depth, flat
//! normal and per-face visibility per pixel, and the backward to vertex positions) as compute
//! shaders, so the proxy mesh from [`crate::isosurface`] can be rendered where it was extracted.
//!
//! Compute, not a render pipeline, so the coverage rule is the CPU's to the letter: pixel centres,
//! edge functions `>= 0` (a centre on a shared edge is covered by both faces), faces with a vertex
//! at `z <= near` skipped, no culling, and the nearer face kept with the lower id on a tie. The
//! nearest face comes from two integer-atomic passes (the minimum of the depth's f32 bits, then
//! the minimum id among faces at that depth), deterministic without 64-bit atomics. The arithmetic
//! is f32 where the CPU's is f64, so a pixel centre within about 1e-6 px of an edge, or two faces
//! within f32 rounding of each other in depth, can go the other way (none does in the tests).
//!
//! The backward sums without float atomics: per face over the pixels it owns (row-major, boxes
//! from the face ids), then per vertex over its corners in corner order, found through a stable
//! radix sort of the corners by vertex ([`crate::sort::sort_pairs`]). Like the CPU it has no
//! silhouette term.

use crate::buffers::{
    read_back, storage_from, storage_output, storage_zeroed, stride, uniform_from,
};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::isosurface::GpuIsoMesh;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::sort::sort_pairs;
use crate::wgsl_types::{shader_struct, UVec4, Vec4};
use mesh::raster::{RasterError, RasterOutput, NO_FACE};
use splat::CameraF;

const WORKGROUP: u32 = 64;

/// The header of every raster shader (`raster_common.wgsl`).
static CONSTANTS: &[&[ShaderConst]] = &[&[
    ShaderConst::u32("WG", WORKGROUP),
    ShaderConst::u32("NO_FACE", NO_FACE),
]];

pub(crate) static COVER: KernelSpec = KernelSpec {
    label: "raster_cover",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/raster_common.wgsl"),
        include_str!("shaders/raster_cover.wgsl")
    ),
    entry_points: &["clear_pixels", "setup_faces", "depth_test", "resolve_ids"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static SHADE: KernelSpec = KernelSpec {
    label: "raster_shade",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/raster_common.wgsl"),
        include_str!("shaders/raster_shade.wgsl")
    ),
    entry_points: &["shade"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static FACE_GRADS: KernelSpec = KernelSpec {
    label: "raster_face_grads",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/raster_common.wgsl"),
        include_str!("shaders/raster_face_grads.wgsl")
    ),
    entry_points: &["clear_boxes", "face_boxes", "face_grads"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static VERTEX_GRADS: KernelSpec = KernelSpec {
    label: "raster_vertex_grads",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/raster_common.wgsl"),
        include_str!("shaders/raster_vertex_grads.wgsl")
    ),
    entry_points: &["check_corners", "gather"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        rot0: Vec4,
        rot1: Vec4,
        rot2: Vec4,
        trans: Vec4,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        near: f32,
        width: u32,
        height: u32,
        faces: u32,
        vertices: u32,
    }
}

shader_struct! {
    /// One face as the cover pass stores it for the later passes (the WGSL `Face` of
    /// `raster_common.wgsl`); the host only allocates the records.
    pub(crate) struct Face {
        s01: Vec4,
        s2: Vec4,
        plane: Vec4,
        bounds: UVec4,
    }
}

/// A mesh on the device: positions as three f32 per vertex, triangles as three u32 per face
/// (the layout of [`GpuIsoMesh`], which converts with `From`).
#[derive(Clone, Copy, Debug)]
pub struct MeshBuffers<'a> {
    pub positions: &'a wgpu::Buffer,
    pub triangles: &'a wgpu::Buffer,
    pub vertex_count: usize,
    pub triangle_count: usize,
}

impl<'a> From<&'a GpuIsoMesh> for MeshBuffers<'a> {
    fn from(mesh: &'a GpuIsoMesh) -> Self {
        Self {
            positions: &mesh.positions,
            triangles: &mesh.triangles,
            vertex_count: mesh.vertex_count,
            triangle_count: mesh.triangle_count,
        }
    }
}

/// What one camera sees of a mesh, left on the device in `RasterOutput`'s layout: per pixel
/// (row-major) a u32 face id ([`NO_FACE`] off the mesh), an f32 depth and three f32 of normal;
/// per face a u32 visibility flag (0 or 1).
#[derive(Debug)]
pub struct GpuRaster {
    pub face_id: wgpu::Buffer,
    pub depth: wgpu::Buffer,
    pub normal: wgpu::Buffer,
    pub face_visible: wgpu::Buffer,
    pub width: usize,
    pub height: usize,
    pub face_count: usize,
}

impl GpuRaster {
    /// Reads the result back as the CPU's `RasterOutput`.
    pub fn read(&self, ctx: &GpuContext) -> Result<RasterOutput, GpuError> {
        let _span = tracing::trace_span!("gpu_raster_read").entered();
        let pixels = self.width * self.height;
        let visible: Vec<u32> = read_back(
            ctx,
            "raster face visibility",
            &self.face_visible,
            self.face_count,
        )?;
        Ok(RasterOutput {
            width: self.width,
            height: self.height,
            face_id: read_back(ctx, "raster face ids", &self.face_id, pixels)?,
            depth: read_back(ctx, "raster depth", &self.depth, pixels)?,
            normal: read_back(ctx, "raster normal", &self.normal, pixels)?,
            face_visible: visible.into_iter().map(|v| v != 0).collect(),
        })
    }
}

fn raster_error(e: &RasterError) -> GpuError {
    GpuError::Invalid {
        what: "raster",
        reason: e.to_string(),
    }
}

fn invalid(reason: String) -> GpuError {
    GpuError::Invalid {
        what: "raster",
        reason,
    }
}

/// The first face with an out-of-range vertex, as `mesh::raster` reports it.
fn check_indices(vertices: usize, triangles: &[[u32; 3]]) -> Result<(), GpuError> {
    for (face, t) in triangles.iter().enumerate() {
        if let Some(&vertex) = t.iter().find(|&&v| v as usize >= vertices) {
            return Err(raster_error(&RasterError::BadIndex {
                face,
                vertex,
                count: vertices,
            }));
        }
    }
    Ok(())
}

/// Sizes checked for u32 indexing of every buffer (three values per pixel, vertex and face)
/// and the device buffers' lengths.
fn check_sizes(camera: &CameraF<f64>, mesh: &MeshBuffers<'_>) -> Result<(), GpuError> {
    let pixels = camera.width.saturating_mul(camera.height);
    for (what, n) in [
        ("pixels", pixels),
        ("vertices", mesh.vertex_count),
        ("faces", mesh.triangle_count),
    ] {
        if u32::try_from(n.saturating_mul(4)).is_err() {
            return Err(invalid(format!("{n} {what} exceed u32 indexing")));
        }
    }
    if pixels == 0 {
        return Err(invalid(format!(
            "empty image {}x{}",
            camera.width, camera.height
        )));
    }
    for (what, buffer, n) in [
        ("raster positions buffer", mesh.positions, mesh.vertex_count),
        (
            "raster triangles buffer",
            mesh.triangles,
            mesh.triangle_count,
        ),
    ] {
        if (n as u64) * 12 > buffer.size() {
            return Err(GpuError::LengthMismatch {
                what,
                expected: 3 * n,
                got: (buffer.size() / 4) as usize,
            });
        }
    }
    Ok(())
}

#[allow(clippy::cast_possible_truncation)]
fn params(camera: &CameraF<f64>, near: f64, mesh: &MeshBuffers<'_>) -> Params {
    let xyz0 = |[x, y, z]: [f64; 3]| Vec4([x as f32, y as f32, z as f32, 0.0]);
    let [rot0, rot1, rot2] = camera.rot.map(xyz0);
    // Sizes were checked to fit u32 (check_sizes).
    Params {
        rot0,
        rot1,
        rot2,
        trans: xyz0(camera.trans),
        fx: camera.fx as f32,
        fy: camera.fy as f32,
        // `CameraF` keeps the principal point in pixel-index coordinates; the CPU rasteriser
        // works in continuous ones (centres at i + 0.5).
        cx: (camera.px + 0.5) as f32,
        cy: (camera.py + 0.5) as f32,
        near: near as f32,
        width: camera.width as u32,
        height: camera.height as u32,
        faces: mesh.triangle_count as u32,
        vertices: mesh.vertex_count as u32,
    }
}

/// Ray x per column then ray y per row (z = 1), computed in f64 and rounded as the CPU's
/// `pixel_ray::<f32>` does: `(i + 0.5 - cx) / fx` equals `(i - px) / fx` exactly.
#[allow(clippy::cast_possible_truncation, clippy::cast_precision_loss)]
fn rays(camera: &CameraF<f64>) -> Vec<f32> {
    let xs = (0..camera.width).map(|i| ((i as f64 - camera.px) / camera.fx) as f32);
    let ys = (0..camera.height).map(|j| ((j as f64 - camera.py) / camera.fy) as f32);
    xs.chain(ys).collect()
}

fn workgroups(n: usize) -> u32 {
    // Callers checked n fits u32.
    u32::try_from(n).unwrap_or(u32::MAX).div_ceil(WORKGROUP)
}

/// The first bad face the shaders recorded in `status` (`u32::MAX` when none), as an error.
fn check_status(ctx: &GpuContext, status: &wgpu::Buffer, vertices: usize) -> Result<(), GpuError> {
    let first = read_back::<u32>(ctx, "raster status", status, 1)?;
    match first.first() {
        Some(&f) if f != u32::MAX => Err(invalid(format!(
            "face {f} refers to a vertex beyond the {vertices} vertices"
        ))),
        _ => Ok(()),
    }
}

/// Rasterises a world-space mesh into `camera` (see the module docs); the same result as
/// `mesh::raster::rasterize` for the `scene::Camera` that `camera` was made from, up to the
/// f32 arithmetic. Errors as the CPU's (bad index, bad near plane) come back as
/// [`GpuError::Invalid`] with the CPU's message.
pub fn rasterize(
    ctx: &GpuContext,
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    camera: &CameraF<f64>,
    near: f64,
) -> Result<RasterOutput, GpuError> {
    if !(near.is_finite() && near > 0.0) {
        return Err(raster_error(&RasterError::BadNear(near)));
    }
    check_indices(positions.len(), triangles)?;
    let pb = storage_from(ctx, "raster positions", positions)?;
    let tb = storage_from(ctx, "raster triangles", triangles)?;
    let mesh = MeshBuffers {
        positions: &pb,
        triangles: &tb,
        vertex_count: positions.len(),
        triangle_count: triangles.len(),
    };
    rasterize_device(ctx, mesh, camera, near)?.read(ctx)
}

/// [`rasterize`] of a mesh already on the device, the result left there. Out-of-range vertex
/// indices are found by the shaders and reported after the run (one 4-byte read-back).
pub fn rasterize_device(
    ctx: &GpuContext,
    mesh: MeshBuffers<'_>,
    camera: &CameraF<f64>,
    near: f64,
) -> Result<GpuRaster, GpuError> {
    let _span = tracing::trace_span!("gpu_raster").entered();
    if !(near.is_finite() && near > 0.0) {
        return Err(raster_error(&RasterError::BadNear(near)));
    }
    check_sizes(camera, &mesh)?;
    let pixels = camera.width * camera.height;
    let faces = mesh.triangle_count;
    let uniform = uniform_from(ctx, "raster params", &params(camera, near, &mesh))?;
    let rays = storage_from(ctx, "raster rays", &rays(camera))?;
    // At least one record: the shader's binding size is one `Face`, even for an empty mesh.
    let face_records = storage_output::<u8>(ctx, "raster faces", faces.max(1) * stride::<Face>())?;
    let depth_bits = storage_output::<u32>(ctx, "raster depth bits", pixels)?;
    let status = storage_from(ctx, "raster status", &[u32::MAX])?;
    let out = GpuRaster {
        face_id: storage_output::<u32>(ctx, "raster face ids", pixels)?,
        depth: storage_output::<f32>(ctx, "raster depth", pixels)?,
        normal: storage_output::<[f32; 3]>(ctx, "raster normal", pixels)?,
        // Only visible faces are flagged.
        face_visible: storage_zeroed::<u32>(ctx, "raster face visibility", faces)?,
        width: camera.width,
        height: camera.height,
        face_count: faces,
    };
    let cover = ctx.kernel(&COVER)?;
    let cover_bind = cover.bind(
        ctx,
        &[
            &uniform,
            mesh.positions,
            mesh.triangles,
            &rays,
            &face_records,
            &depth_bits,
            &out.face_id,
            &status,
        ],
    )?;
    let shade = ctx.kernel(&SHADE)?;
    let shade_bind = shade.bind(
        ctx,
        &[
            &uniform,
            &rays,
            &face_records,
            &out.face_id,
            &out.depth,
            &out.normal,
            &out.face_visible,
        ],
    )?;
    let mut encoder = ctx.encoder("raster");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("raster"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &cover, 0, &cover_bind, workgroups(pixels));
        for entry in 1..=3 {
            dispatch(
                ctx,
                &mut pass,
                &cover,
                entry,
                &cover_bind,
                workgroups(faces),
            );
        }
        dispatch(ctx, &mut pass, &shade, 0, &shade_bind, workgroups(pixels));
    }
    ctx.submit_and_wait("raster", encoder)?;
    check_status(ctx, &status, mesh.vertex_count)?;
    Ok(out)
}

/// Backward of [`rasterize`] (`mesh::raster::rasterize_backward`): `dL/dpositions` (world) from
/// `dL/ddepth` and `dL/dnormal` per pixel, for the face ids of `raster` (which may come from
/// either rasteriser).
pub fn rasterize_backward(
    ctx: &GpuContext,
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    camera: &CameraF<f64>,
    raster: &RasterOutput,
    grad_depth: &[f32],
    grad_normal: &[[f32; 3]],
) -> Result<Vec<[f32; 3]>, GpuError> {
    check_indices(positions.len(), triangles)?;
    let n = raster.face_id.len();
    if n != camera.width * camera.height {
        return Err(raster_error(&RasterError::LengthMismatch {
            what: "face ids",
            expected: camera.width * camera.height,
            got: n,
        }));
    }
    for (what, got) in [
        ("depth gradient", grad_depth.len()),
        ("normal gradient", grad_normal.len()),
    ] {
        if got != n {
            return Err(raster_error(&RasterError::LengthMismatch {
                what,
                expected: n,
                got,
            }));
        }
    }
    if let Some(&f) = raster
        .face_id
        .iter()
        .find(|&&f| f != NO_FACE && f as usize >= triangles.len())
    {
        return Err(raster_error(&RasterError::BadIndex {
            face: f as usize,
            vertex: 0,
            count: positions.len(),
        }));
    }
    let pb = storage_from(ctx, "raster positions", positions)?;
    let tb = storage_from(ctx, "raster triangles", triangles)?;
    let ib = storage_from(ctx, "raster face ids", &raster.face_id)?;
    let gd = storage_from(ctx, "raster depth gradient", grad_depth)?;
    let gn = storage_from(ctx, "raster normal gradient", grad_normal)?;
    let mesh = MeshBuffers {
        positions: &pb,
        triangles: &tb,
        vertex_count: positions.len(),
        triangle_count: triangles.len(),
    };
    let out = rasterize_backward_device(ctx, mesh, camera, &ib, &gd, &gn)?;
    read_back(ctx, "raster position gradient", &out, positions.len())
}

/// [`rasterize_backward`] on device buffers: `face_id` one u32 per pixel (a
/// [`GpuRaster::face_id`]; ids at or beyond the face count are ignored), `grad_depth` one f32
/// and `grad_normal` three f32 per pixel. Returns three f32 per vertex. Waits for the device
/// twice (the index check before the sort, and the sort itself).
pub fn rasterize_backward_device(
    ctx: &GpuContext,
    mesh: MeshBuffers<'_>,
    camera: &CameraF<f64>,
    face_id: &wgpu::Buffer,
    grad_depth: &wgpu::Buffer,
    grad_normal: &wgpu::Buffer,
) -> Result<wgpu::Buffer, GpuError> {
    let _span = tracing::trace_span!("gpu_raster_backward").entered();
    check_sizes(camera, &mesh)?;
    let pixels = camera.width * camera.height;
    for (what, buffer, per_pixel) in [
        ("raster face ids buffer", face_id, 1),
        ("raster depth gradient buffer", grad_depth, 1),
        ("raster normal gradient buffer", grad_normal, 3),
    ] {
        if (pixels * per_pixel * 4) as u64 > buffer.size() {
            return Err(GpuError::LengthMismatch {
                what,
                expected: pixels * per_pixel,
                got: (buffer.size() / 4) as usize,
            });
        }
    }
    let faces = mesh.triangle_count;
    let corners = 3 * faces;
    // The near plane plays no part in the backward.
    let uniform = uniform_from(ctx, "raster params", &params(camera, 1.0, &mesh))?;
    let rays = storage_from(ctx, "raster rays", &rays(camera))?;
    let boxes = storage_output::<[u32; 4]>(ctx, "raster face boxes", faces)?;
    let corner_grad = storage_output::<[f32; 4]>(ctx, "raster corner gradients", corners)?;
    let sorted_vertex = storage_output::<u32>(ctx, "raster sorted corner vertices", corners)?;
    let corner_from_sorted = storage_output::<u32>(ctx, "raster corner order", corners)?;
    let grad_positions =
        storage_output::<[f32; 3]>(ctx, "raster position gradient", mesh.vertex_count)?;
    let status = storage_from(ctx, "raster status", &[u32::MAX])?;

    let face_kernel = ctx.kernel(&FACE_GRADS)?;
    let face_bind = face_kernel.bind(
        ctx,
        &[
            &uniform,
            mesh.positions,
            mesh.triangles,
            &rays,
            face_id,
            grad_depth,
            grad_normal,
            &boxes,
            &corner_grad,
        ],
    )?;
    let vertex_kernel = ctx.kernel(&VERTEX_GRADS)?;
    let vertex_bind = vertex_kernel.bind(
        ctx,
        &[
            &uniform,
            mesh.triangles,
            &sorted_vertex,
            &corner_from_sorted,
            &corner_grad,
            &grad_positions,
            &status,
        ],
    )?;
    let mut encoder = ctx.encoder("raster backward");
    if corners > 0 {
        encoder.copy_buffer_to_buffer(mesh.triangles, 0, &sorted_vertex, 0, (corners * 4) as u64);
    }
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("raster backward faces"),
            timestamp_writes: None,
        });
        dispatch(
            ctx,
            &mut pass,
            &vertex_kernel,
            0,
            &vertex_bind,
            workgroups(corners),
        );
        dispatch(
            ctx,
            &mut pass,
            &face_kernel,
            0,
            &face_bind,
            workgroups(faces),
        );
        dispatch(
            ctx,
            &mut pass,
            &face_kernel,
            1,
            &face_bind,
            workgroups(pixels),
        );
        dispatch(
            ctx,
            &mut pass,
            &face_kernel,
            2,
            &face_bind,
            workgroups(faces),
        );
    }
    ctx.submit_and_wait("raster backward faces", encoder)?;
    // Sorting keys beyond the key bits would scramble the runs: check the indices first.
    check_status(ctx, &status, mesh.vertex_count)?;
    // Fits: check_sizes bounds the vertex count.
    let max_vertex = u32::try_from(mesh.vertex_count.saturating_sub(1)).unwrap_or(u32::MAX);
    let key_bits = (32 - max_vertex.leading_zeros()).max(1);
    sort_pairs(
        ctx,
        &sorted_vertex,
        &corner_from_sorted,
        corners,
        1,
        key_bits,
    )?;
    let mut encoder = ctx.encoder("raster backward vertices");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("raster backward vertices"),
            timestamp_writes: None,
        });
        dispatch(
            ctx,
            &mut pass,
            &vertex_kernel,
            1,
            &vertex_bind,
            workgroups(mesh.vertex_count),
        );
    }
    ctx.submit_and_wait("raster backward vertices", encoder)?;
    Ok(grad_positions)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::test_context;
    use glam::{DMat3, DVec3};
    use scene::rng::SplitMix64;
    use scene::Camera;

    /// Camera at `centre` looking at `target`, `w x h` pixels, horizontal FOV 50 degrees,
    /// slightly different focal lengths and an off-centre principal point so no symmetry hides
    /// an axis mix-up.
    fn look_at(centre: DVec3, target: DVec3, w: u32, h: u32) -> Camera {
        let z = (target - centre).normalize();
        let up = if z.z.abs() > 0.9 { DVec3::X } else { DVec3::Z };
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        let f = f64::from(w) / (2.0 * 25f64.to_radians().tan());
        Camera::new(
            "c",
            w,
            h,
            f,
            1.03 * f,
            f64::from(w) / 2.0 + 1.3,
            f64::from(h) / 2.0 - 0.7,
            rotation,
            -(rotation * centre),
        )
        .expect("valid camera")
    }

    /// A UV sphere of radius `r` at `c` (shared vertices, so pixel centres fall on shared edges).
    fn uv_sphere(c: [f32; 3], r: f32, rings: u32, segments: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut p = vec![[c[0], c[1], c[2] + r], [c[0], c[1], c[2] - r]];
        for i in 1..rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segments {
                let ph = 2.0 * std::f32::consts::PI * j as f32 / segments as f32;
                p.push([
                    c[0] + r * th.sin() * ph.cos(),
                    c[1] + r * th.sin() * ph.sin(),
                    c[2] + r * th.cos(),
                ]);
            }
        }
        let v = |i: u32, j: u32| 2 + (i - 1) * segments + j % segments;
        let mut t = Vec::new();
        for j in 0..segments {
            t.push([0, v(1, j), v(1, j + 1)]);
            t.push([1, v(rings - 1, j + 1), v(rings - 1, j)]);
            for i in 1..rings - 1 {
                t.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                t.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
        (p, t)
    }

    /// The sphere plus a soup of random overlapping triangles, some reaching behind the camera
    /// (at `eye`), and an exact duplicate of an earlier face (a depth tie: the lower id wins).
    fn scene_mesh(eye: DVec3) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let (mut p, mut t) = uv_sphere([0.0, 0.0, 0.0], 1.0, 10, 20);
        let mut rng = SplitMix64::new(7);
        for k in 0..48 {
            let base = p.len() as u32;
            let c = [0; 3].map(|_| rng.range_f32(-1.3, 1.3));
            for _ in 0..3 {
                p.push([0, 1, 2].map(|a| c[a] + rng.range_f32(-0.6, 0.6)));
            }
            if k % 12 == 0 {
                // A vertex behind the camera: the face must be skipped, not clipped.
                let e = eye.as_vec3().to_array();
                p[base as usize + 2] = [0, 1, 2].map(|a| 1.5 * e[a]);
            }
            t.push([base, base + 1, base + 2]);
        }
        let dup = t[t.len() - 5];
        t.push(dup);
        (p, t)
    }

    struct Diff {
        id_mismatch: usize,
        covered: usize,
        depth_rel: f32,
        /// Relative depth error times the cosine between the pixel's ray and the face normal:
        /// an f32 rounding of the camera-space vertices moves a depth by about its relative
        /// size over that cosine, so grazing faces are compared on this scale.
        depth_rel_cos: f32,
        normal_abs: f32,
    }

    fn compare(gpu: &RasterOutput, cpu: &RasterOutput, cam: &Camera) -> Diff {
        assert_eq!((gpu.width, gpu.height), (cpu.width, cpu.height));
        let mut d = Diff {
            id_mismatch: 0,
            covered: 0,
            depth_rel: 0.0,
            depth_rel_cos: 0.0,
            normal_abs: 0.0,
        };
        for n in 0..cpu.face_id.len() {
            if gpu.face_id[n] != cpu.face_id[n] {
                d.id_mismatch += 1;
                continue;
            }
            if cpu.face_id[n] == NO_FACE {
                assert_eq!(gpu.depth[n], 0.0);
                assert_eq!(gpu.normal[n], [0.0; 3]);
                continue;
            }
            d.covered += 1;
            let rel = (gpu.depth[n] - cpu.depth[n]).abs() / cpu.depth[n].abs();
            let [u, v] = Camera::pixel_centre((n % cpu.width) as u32, (n / cpu.width) as u32);
            let r = cam.ray_camera(u, v).normalize();
            let c = cpu.normal[n];
            let cos = (f64::from(c[0]) * r.x + f64::from(c[1]) * r.y + f64::from(c[2]) * r.z).abs();
            d.depth_rel = d.depth_rel.max(rel);
            d.depth_rel_cos = d.depth_rel_cos.max(rel * cos as f32);
            for a in 0..3 {
                d.normal_abs = d
                    .normal_abs
                    .max((gpu.normal[n][a] - cpu.normal[n][a]).abs());
            }
        }
        d
    }

    #[test]
    fn gpu_raster_matches_the_cpu_on_a_sphere_and_a_soup() {
        let Some(ctx) = test_context() else { return };
        let eye = DVec3::new(3.0, 0.9, 1.1);
        let (p, t) = scene_mesh(eye);
        for (k, (centre, target)) in [
            (eye, DVec3::ZERO),
            (DVec3::new(-0.4, -2.8, -0.9), DVec3::new(0.2, 0.1, 0.0)),
        ]
        .into_iter()
        .enumerate()
        {
            let cam = look_at(centre, target, 64, 48);
            let cpu = mesh::raster::rasterize(&p, &t, &cam, 1e-3).expect("cpu raster");
            let gpu = rasterize(&ctx, &p, &t, &CameraF::new(&cam), 1e-3).expect("gpu raster");
            let d = compare(&gpu, &cpu, &cam);
            eprintln!(
                "raster view {k}: {} faces, {} covered pixels, {} id mismatches, max rel |d depth| \
                 {:e} (x cos {:e}), max |d normal| {:e}, {} visible faces",
                t.len(),
                d.covered,
                d.id_mismatch,
                d.depth_rel,
                d.depth_rel_cos,
                d.normal_abs,
                cpu.face_visible.iter().filter(|&&v| v).count()
            );
            assert!(d.covered > 1000, "the view must see the mesh");
            assert_eq!(d.id_mismatch, 0);
            assert_eq!(gpu.face_visible, cpu.face_visible);
            assert!(d.depth_rel <= 1e-6 && d.normal_abs <= 1e-6);
            // The duplicate face ties its original everywhere and never wins.
            assert!(!gpu.face_visible[t.len() - 1]);
        }
    }

    #[test]
    fn gpu_raster_skips_faces_behind_the_near_plane() {
        let Some(ctx) = test_context() else { return };
        let (p, t) = uv_sphere([0.0, 0.0, 0.0], 1.0, 12, 24);
        let cam = look_at(DVec3::new(0.3, -2.9, 0.6), DVec3::ZERO, 64, 48);
        let camf = CameraF::new(&cam);
        // Depths on the sphere run from about 2 to 4: near = 2.6 drops the front cap, so the
        // inside of the back half shows through the hole.
        for near in [1e-3, 2.6, 3.2, 10.0] {
            let cpu = mesh::raster::rasterize(&p, &t, &cam, near).expect("cpu raster");
            let gpu = rasterize(&ctx, &p, &t, &camf, near).expect("gpu raster");
            let d = compare(&gpu, &cpu, &cam);
            eprintln!(
                "raster near {near}: {} covered, {} id mismatches, depth rel {:e} (x cos {:e}), \
                 normal {:e}",
                d.covered, d.id_mismatch, d.depth_rel, d.depth_rel_cos, d.normal_abs
            );
            assert_eq!(d.id_mismatch, 0);
            assert_eq!(gpu.face_visible, cpu.face_visible);
            assert!(d.depth_rel <= 1e-6 && d.normal_abs <= 1e-6);
            let min_depth = cpu
                .face_id
                .iter()
                .zip(&gpu.depth)
                .filter(|(&f, _)| f != NO_FACE)
                .map(|(_, &z)| z)
                .fold(f32::INFINITY, f32::min);
            if near >= 10.0 {
                assert_eq!(d.covered, 0);
            } else {
                assert!(
                    d.covered > 100 && f64::from(min_depth) > near,
                    "near {near}"
                );
            }
        }
    }

    /// Max |gpu - cpu| over all components relative to the largest |cpu| component, and the max
    /// per-vertex relative error among vertices whose gradient is at least 1% of the largest.
    fn grad_diff(gpu: &[[f32; 3]], cpu: &[[f32; 3]]) -> (f32, f32) {
        assert_eq!(gpu.len(), cpu.len());
        let norm = |g: &[f32; 3]| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        let scale = cpu.iter().map(norm).fold(0.0f32, f32::max);
        assert!(scale > 0.0);
        let (mut global, mut local) = (0.0f32, 0.0f32);
        for (g, c) in gpu.iter().zip(cpu) {
            let e = norm(&[g[0] - c[0], g[1] - c[1], g[2] - c[2]]);
            global = global.max(e / scale);
            if norm(c) >= 0.01 * scale {
                local = local.max(e / norm(c));
            }
        }
        (global, local)
    }

    #[test]
    fn gpu_raster_backward_matches_the_cpu() {
        let Some(ctx) = test_context() else { return };
        let eye = DVec3::new(3.0, 0.9, 1.1);
        let (p, t) = scene_mesh(eye);
        let cam = look_at(eye, DVec3::ZERO, 64, 48);
        let camf = CameraF::new(&cam);
        let cpu = mesh::raster::rasterize(&p, &t, &cam, 1e-3).expect("cpu raster");
        let mut rng = SplitMix64::new(99);
        let n = cpu.face_id.len();
        let gd: Vec<f32> = (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let gn: Vec<[f32; 3]> = (0..n)
            .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
            .collect();
        let want =
            mesh::raster::rasterize_backward(&p, &t, &cam, &cpu, &gd, &gn).expect("cpu backward");
        let got = rasterize_backward(&ctx, &p, &t, &camf, &cpu, &gd, &gn).expect("gpu backward");
        let (global, local) = grad_diff(&got, &want);
        let f32_path = mesh::raster::shade_backward::<f32>(&p, &t, &cam, &cpu.face_id, &gd, &gn);
        let (global32, local32) = grad_diff(&f32_path, &want);
        eprintln!(
            "raster backward, the CPU's f32 path: global {global32:e}, per-vertex {local32:e}"
        );
        let again = rasterize_backward(&ctx, &p, &t, &camf, &cpu, &gd, &gn).expect("gpu backward");
        eprintln!(
            "raster backward: {} vertices, max |d g| / max |g| {global:e}, max per-vertex relative \
             {local:e} (vertices with |g| >= 1% of the max)",
            p.len()
        );
        assert_eq!(got, again, "the backward is deterministic");
        assert!(global <= 1e-5 && local <= 1e-4);
        // Vertices of faces that own no pixel get exactly zero.
        for (v, g) in got.iter().enumerate() {
            let used = t
                .iter()
                .zip(&cpu.face_visible)
                .any(|(f, &vis)| vis && f.contains(&(v as u32)));
            if !used {
                assert_eq!(*g, [0.0; 3], "vertex {v}");
            }
        }
    }

    #[test]
    fn gpu_raster_of_a_device_mesh_matches_the_cpu() {
        let Some(ctx) = test_context() else { return };
        // A sphere of radius 5.3 grid units in a 14^3 grid, meshed on the device.
        let dims = [14usize; 3];
        let values: Vec<f32> = (0..dims.iter().product::<usize>())
            .map(|n| {
                let c = [n / 196, (n / 14) % 14, n % 14].map(|x| x as f32 - 6.5);
                (c[0] * c[0] + c[1] * c[1] + 1.2 * c[2] * c[2]).sqrt() - 5.3
            })
            .collect();
        let vb = storage_from(&ctx, "values", &values).expect("values");
        let iso = crate::isosurface::marching_cubes_device(&ctx, &vb, dims, 0.0, None)
            .expect("marching cubes");
        let host = iso.read(&ctx).expect("read mesh");
        assert!(host.triangles.len() > 200);
        let centre = DVec3::splat(6.5);
        let cam = look_at(centre + DVec3::new(14.0, -5.0, 6.0), centre, 64, 48);
        let camf = CameraF::new(&cam);
        let cpu = mesh::raster::rasterize(&host.positions, &host.triangles, &cam, 1e-3)
            .expect("cpu raster");
        let out = rasterize_device(&ctx, MeshBuffers::from(&iso), &camf, 1e-3).expect("gpu raster");
        let gpu = out.read(&ctx).expect("read raster");
        let d = compare(&gpu, &cpu, &cam);
        eprintln!(
            "raster device mesh: {} faces, {} covered, {} id mismatches, depth rel {:e} (x cos \
             {:e}), normal {:e}",
            host.triangles.len(),
            d.covered,
            d.id_mismatch,
            d.depth_rel,
            d.depth_rel_cos,
            d.normal_abs
        );
        assert!(d.covered > 500);
        assert_eq!(d.id_mismatch, 0);
        assert_eq!(gpu.face_visible, cpu.face_visible);
        // Marching-cubes slivers seen at grazing angles: see `Diff::depth_rel_cos`.
        assert!(d.depth_rel_cos <= 1e-6 && d.depth_rel <= 2e-5 && d.normal_abs <= 1e-6);

        let mut rng = SplitMix64::new(3);
        let n = cpu.face_id.len();
        let gd: Vec<f32> = (0..n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let gn: Vec<[f32; 3]> = (0..n)
            .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
            .collect();
        let want = mesh::raster::rasterize_backward(
            &host.positions,
            &host.triangles,
            &cam,
            &cpu,
            &gd,
            &gn,
        )
        .expect("cpu backward");
        let gdb = storage_from(&ctx, "gd", &gd).expect("gd");
        let gnb = storage_from(&ctx, "gn", &gn).expect("gn");
        let gb = rasterize_backward_device(
            &ctx,
            MeshBuffers::from(&iso),
            &camf,
            &out.face_id,
            &gdb,
            &gnb,
        )
        .expect("gpu backward");
        let got: Vec<[f32; 3]> = read_back(&ctx, "grad", &gb, host.positions.len()).expect("read");
        let (global, local) = grad_diff(&got, &want);
        // The CPU's own f32 path on the same pixels: how far f32 arithmetic alone gets from the
        // f64 result on this mesh (slivers seen edge-on make the backward ill-conditioned).
        let f32_path = mesh::raster::shade_backward::<f32>(
            &host.positions,
            &host.triangles,
            &cam,
            &cpu.face_id,
            &gd,
            &gn,
        );
        let (global32, local32) = grad_diff(&f32_path, &want);
        eprintln!(
            "raster device backward: global {global:e}, per-vertex {local:e}; the CPU's f32 \
             path: global {global32:e}, per-vertex {local32:e}"
        );
        // Globally within a few times the f32 path's own error; per vertex (a few vertices of
        // edge-on slivers dominate) within 10 times.
        assert!(global <= 1e-5_f32.max(4.0 * global32));
        assert!(local <= 1e-4_f32.max(10.0 * local32));
    }

    #[test]
    fn gpu_raster_rejects_bad_inputs() {
        let Some(ctx) = test_context() else { return };
        let (p, mut t) = uv_sphere([0.0, 0.0, 0.0], 1.0, 4, 6);
        let cam = look_at(DVec3::new(3.0, 0.0, 0.0), DVec3::ZERO, 16, 12);
        let camf = CameraF::new(&cam);
        for near in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let cpu = mesh::raster::rasterize(&p, &t, &cam, near).expect_err("cpu near");
            let gpu = rasterize(&ctx, &p, &t, &camf, near).expect_err("gpu near");
            assert!(gpu.to_string().contains(&cpu.to_string()), "{gpu}");
        }
        let good = rasterize(&ctx, &p, &t, &camf, 1e-3).expect("raster");
        t[3][1] = p.len() as u32 + 2;
        let cpu = mesh::raster::rasterize(&p, &t, &cam, 1e-3).expect_err("cpu index");
        let gpu = rasterize(&ctx, &p, &t, &camf, 1e-3).expect_err("gpu index");
        assert!(gpu.to_string().contains(&cpu.to_string()), "{gpu}");
        // On device buffers the shaders find the bad face.
        let pb = storage_from(&ctx, "p", &p).expect("p");
        let tb = storage_from(&ctx, "t", &t).expect("t");
        let mesh = MeshBuffers {
            positions: &pb,
            triangles: &tb,
            vertex_count: p.len(),
            triangle_count: t.len(),
        };
        let err = rasterize_device(&ctx, mesh, &camf, 1e-3).expect_err("device index");
        assert!(err.to_string().contains("face 3 "), "{err}");
        let n = good.face_id.len();
        let gd = storage_zeroed::<f32>(&ctx, "gd", n).expect("gd");
        let gn = storage_zeroed::<[f32; 3]>(&ctx, "gn", n).expect("gn");
        let ib = storage_from(&ctx, "ids", &good.face_id).expect("ids");
        let err =
            rasterize_backward_device(&ctx, mesh, &camf, &ib, &gd, &gn).expect_err("device index");
        assert!(err.to_string().contains("face 3 "), "{err}");
        // Short buffers and gradient slices.
        let short = MeshBuffers {
            vertex_count: p.len() + 1,
            ..mesh
        };
        assert!(rasterize_device(&ctx, short, &camf, 1e-3).is_err());
        t[3][1] = 0;
        let zeros = vec![0.0f32; n];
        let zeros3 = vec![[0.0f32; 3]; n - 1];
        assert!(rasterize_backward(&ctx, &p, &t, &camf, &good, &zeros, &zeros3).is_err());
        assert!(
            rasterize_backward(&ctx, &p, &t, &camf, &good, &zeros[1..], &[[0.0; 3]; 0]).is_err()
        );
        // An empty mesh sees nothing.
        let empty = rasterize(&ctx, &p, &[], &camf, 1e-3).expect("empty mesh");
        assert!(empty.face_id.iter().all(|&f| f == NO_FACE));
        assert!(empty.face_visible.is_empty());
    }
}
