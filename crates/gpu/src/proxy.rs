//! Stage 2's differentiable proxy mesh on the device, the twin of `train::stage2::proxy::
//! ProxyChain<f32>`: surfels -> oriented points in the unit cube ([`crate::points`]) -> DPSR
//! ([`crate::dpsr::GpuDpsr::forward_device`], with the surface prior) -> marching cubes padded
//! with +0.5 ([`crate::isosurface::marching_cubes_device`]) -> world vertices
//! ([`crate::isosurface_backward`]), and back: world-vertex gradients -> field gradient -> DPSR
//! adjoint -> point gradients -> surfel gradients added into the render backward's packed
//! records. Nothing but the point header, the mesh sizes and the DPSR statistics is read back.
//!
//! The field differs from the CPU's by the DPSR's rounding (within 1e-6 of its scale), so a grid
//! node within that of the iso level can fall on the other side and change the topology: the
//! comparison with the CPU chain is by geometry and by gradients of a topology-insensitive loss.

use crate::dpsr::GpuDpsr;
use crate::error::GpuError;
use crate::isosurface::{marching_cubes_device, GpuIsoMesh};
use crate::isosurface_backward::{world_mesh, GpuProxyVertices};
use crate::points::{GpuPointSampler, PointStats};
use crate::project::GpuSurfels;
use crate::raster::MeshBuffers;
use crate::GpuContext;
use mesh::dpsr::prior::surface_prior_keep;
use mesh::points::{SampleMode, UnitCube};

/// Value of the padding layer around the grid (outside), as the CPU proxy chain's.
const PAD: f32 = mesh::dpsr::PAD as f32;

/// A built proxy: the device mesh and its world vertices.
struct Built {
    mesh: GpuIsoMesh,
    world: wgpu::Buffer,
}

/// The reusable device chain.
pub struct GpuProxyChain {
    dpsr: GpuDpsr,
    vertices: GpuProxyVertices,
    sampler: Option<GpuPointSampler>,
    cube: UnitCube,
    mode: SampleMode,
    min_opacity: f64,
    built: Option<Built>,
    /// Header of the last point sampling.
    stats: Option<PointStats>,
}

impl GpuProxyChain {
    /// A chain at grid resolution `res` normalising with `cube`; `prior_vertices` (world, e.g.
    /// the initial mesh's) switch the surface prior on (as `ProxyChain::new`).
    pub fn new(
        ctx: &GpuContext,
        res: usize,
        sigma: f64,
        cube: UnitCube,
        mode: SampleMode,
        min_opacity: f64,
        prior_vertices: Option<&[[f32; 3]]>,
    ) -> Result<Self, GpuError> {
        let mut dpsr = GpuDpsr::new(ctx, res, sigma)?;
        if let Some(v) = prior_vertices {
            let unit: Vec<[f32; 3]> = v.iter().map(|p| cube.forward(*p)).collect();
            let keep: Vec<f32> = surface_prior_keep(&unit, res);
            dpsr.set_surface_prior(Some(keep))?;
        }
        Ok(Self {
            vertices: GpuProxyVertices::new(ctx, res, cube, 0.0)?,
            dpsr,
            sampler: None,
            cube,
            mode,
            min_opacity,
            built: None,
            stats: None,
        })
    }

    /// The grid resolution.
    pub fn res(&self) -> usize {
        self.dpsr.res()
    }

    /// Points of the last build.
    pub fn point_count(&self) -> usize {
        self.stats.map_or(0, |s| s.point_count)
    }

    /// Builds the proxy of `surfels` with their `normal_signs` (1 f32 per surfel, +1 or -1).
    /// `Ok(false)` when no surfel is opaque enough to give a point, or the mesh is empty.
    pub fn build(
        &mut self,
        ctx: &GpuContext,
        surfels: &GpuSurfels,
        normal_signs: &wgpu::Buffer,
    ) -> Result<bool, GpuError> {
        let _span = tracing::trace_span!("gpu_proxy_build", surfels = surfels.count).entered();
        self.built = None;
        if self.sampler.as_ref().map(GpuPointSampler::count) != Some(surfels.count) {
            self.sampler = None;
            self.sampler = Some(GpuPointSampler::new(
                ctx,
                surfels.count,
                self.mode,
                self.min_opacity,
                self.cube,
            )?);
        }
        let sampler = self.sampler.as_mut().ok_or_else(|| GpuError::Invalid {
            what: "proxy build",
            reason: "no point sampler".into(),
        })?;
        let s = sampler.forward(ctx, surfels, normal_signs)?;
        self.stats = Some(s);
        if s.point_count == 0 {
            return Ok(false);
        }
        if s.non_finite_vectors > 0 {
            return Err(GpuError::Invalid {
                what: "proxy build",
                reason: format!("{} non-finite point normals", s.non_finite_vectors),
            });
        }
        let sums = s.vector_abs_sums.map(f64::from);
        self.dpsr.forward_device(
            ctx,
            &sampler.positions,
            &sampler.vectors,
            s.point_count,
            sums,
        )?;
        let r = self.dpsr.res();
        let mesh = marching_cubes_device(ctx, self.dpsr.field_buffer(), [r; 3], 0.0, Some(PAD))?;
        if mesh.triangle_count == 0 {
            return Ok(false);
        }
        let world = self.vertices.world_vertices(ctx, &mesh)?;
        self.built = Some(Built { mesh, world });
        Ok(true)
    }

    /// Faces of the last build (0 before a successful one).
    pub fn face_count(&self) -> usize {
        self.built.as_ref().map_or(0, |b| b.mesh.triangle_count)
    }

    /// The last build's world mesh for the rasteriser (`None` before a successful build).
    pub fn mesh_buffers(&self) -> Option<MeshBuffers<'_>> {
        self.built.as_ref().map(|b| world_mesh(&b.mesh, &b.world))
    }

    /// The last build read back as a world-space mesh (empty before a successful build).
    pub fn read_mesh(&self, ctx: &GpuContext) -> Result<mesh::Mesh, GpuError> {
        let Some(b) = &self.built else {
            return Ok(mesh::Mesh::default());
        };
        let iso = b.mesh.read(ctx)?;
        let world: Vec<f32> = crate::buffers::read_back(
            ctx,
            "proxy world vertices",
            &b.world,
            3 * iso.vertex_count(),
        )?;
        Ok(mesh::Mesh {
            positions: world.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            triangles: iso.triangles,
            ..mesh::Mesh::default()
        })
    }

    /// Adds the gradients w.r.t. the surfels (means, rotations, log-scales, opacity logits) of
    /// the last build's world vertices' gradients `grad_world` (3 f32 per vertex) into the
    /// packed per-surfel records `grads` (`crate::GpuSurfelGrads::grads`).
    pub fn backward(
        &mut self,
        ctx: &GpuContext,
        grad_world: &wgpu::Buffer,
        grads: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_proxy_backward").entered();
        let no_build = || GpuError::Invalid {
            what: "proxy backward",
            reason: "no successful build to differentiate".into(),
        };
        let b = self.built.as_ref().ok_or_else(no_build)?;
        let sampler = self.sampler.as_ref().ok_or_else(no_build)?;
        self.vertices
            .backward(ctx, &b.mesh, self.dpsr.field_buffer(), grad_world)?;
        self.dpsr.backward_device(ctx, &self.vertices.grad_field)?;
        let (gp, gv) = self.dpsr.grad_buffers().ok_or_else(no_build)?;
        sampler.backward(ctx, gp, gv, grads)
    }
}
