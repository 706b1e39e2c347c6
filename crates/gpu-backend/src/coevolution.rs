//! Stage 2's per-iteration co-evolution terms on the device, the twin of
//! `train::stage2::coevolution::CoEvolution`, run by the wgpu executor as a plan's `MeshTerms`
//! say: after the view's image losses,
//! accumulate the orientation statistics, build the proxy of the current surfels
//! ([`GpuProxyChain`]), rasterise it in the view, add the mesh depth and normal losses with their
//! surfel-side gradient masked by the render's alpha (unless detached); after the render
//! backward, send the mesh-side gradient through the rasteriser and the chain into the surfels'
//! packed gradients and apply the rotation freeze. The orientation's refresh and the mesh-guided
//! density control stay on the host (the trainer downloads around them).

use gpu::backward::{upstream_len, GpuSurfelGrads};
use gpu::buffers::storage_zeroed;
use gpu::context::GpuContext;
use gpu::depth_normal::RenderMaps;
use gpu::error::GpuError;
use gpu::mesh_loss::{GpuMeshLoss, MeshLossSettings};
use gpu::orientation::GpuOrientation;
use gpu::project::GpuSurfels;
use gpu::proxy::GpuProxyChain;
use gpu::raster::{rasterize_backward_device, rasterize_device, GpuRaster};
use gpu::render::GpuFrame;
use gpu::stage2_terms::{encode_masked_add, encode_zero_rotations};
use mesh::supervision::MeshLossValues;
use splat::CameraF;
use train::backend::{MeshLoopSetup, MeshTerms};
use train::stage2::coevolution::{MESH_NEAR, MIN_ALPHA};

/// Mesh-loss scratch for one image size.
struct LossScratch {
    width: usize,
    height: usize,
    loss: GpuMeshLoss,
    /// The surfel-side gradients before the alpha mask, in the upstream layout.
    upstream: wgpu::Buffer,
}

/// What the backward of an active step needs from its forward.
struct Pending {
    raster: GpuRaster,
    camera: CameraF<f64>,
}

/// The device co-evolution state.
pub struct GpuCoEvolution {
    chain: GpuProxyChain,
    orientation: Option<GpuOrientation>,
    scratch: Option<LossScratch>,
    pending: Option<Pending>,
    /// Bound to the freeze kernel's unused read slots (a buffer may not be bound both ways).
    dummy: wgpu::Buffer,
}

fn missing(what: &str) -> GpuError {
    GpuError::Invalid {
        what: "co-evolution",
        reason: format!("{what} missing"),
    }
}

impl GpuCoEvolution {
    /// The chain of `setup`, without orientation until [`Self::set_orientation`].
    pub fn new(ctx: &GpuContext, setup: &MeshLoopSetup<'_>) -> Result<Self, GpuError> {
        Ok(Self {
            chain: GpuProxyChain::new(
                ctx,
                setup.res,
                setup.sigma,
                setup.cube,
                setup.mode,
                setup.min_opacity,
                setup.prior,
            )?,
            orientation: None,
            scratch: None,
            pending: None,
            dummy: storage_zeroed::<f32>(ctx, "unused binding", 4)?,
        })
    }

    /// Uploads the normal signs and view accumulators (one per surfel).
    pub fn set_orientation(
        &mut self,
        ctx: &GpuContext,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<(), GpuError> {
        self.orientation = None;
        self.orientation = Some(GpuOrientation::upload(ctx, signs, view_acc)?);
        Ok(())
    }

    /// Faces of the last successful build (0 before one).
    pub fn face_count(&self) -> usize {
        self.chain.face_count()
    }

    /// The view accumulators.
    pub fn view_acc(&self, ctx: &GpuContext) -> Result<Vec<[f32; 3]>, GpuError> {
        self.orientation
            .as_ref()
            .ok_or_else(|| missing("orientation"))?
            .download_view_acc(ctx)
    }

    fn orientation_for(&self, surfels: &GpuSurfels) -> Result<&GpuOrientation, GpuError> {
        let o = self
            .orientation
            .as_ref()
            .ok_or_else(|| missing("orientation"))?;
        if o.count != surfels.count {
            return Err(GpuError::Invalid {
                what: "co-evolution",
                reason: format!(
                    "orientation has {} rows for {} surfels",
                    o.count, surfels.count
                ),
            });
        }
        Ok(o)
    }

    /// The proxy mesh of `surfels` (world space), `None` when it is empty.
    pub fn proxy_mesh(
        &mut self,
        ctx: &GpuContext,
        surfels: &GpuSurfels,
    ) -> Result<Option<mesh::Mesh>, GpuError> {
        self.pending = None;
        let o = self.orientation_for(surfels)?;
        let signs = o.signs.clone();
        if !self.chain.build(ctx, surfels, &signs)? {
            return Ok(None);
        }
        Ok(Some(self.chain.read_mesh(ctx)?))
    }

    fn ensure_scratch(&mut self, ctx: &GpuContext, w: usize, h: usize) -> Result<(), GpuError> {
        if self
            .scratch
            .as_ref()
            .is_none_or(|s| (s.width, s.height) != (w, h))
        {
            self.scratch = None;
            self.scratch = Some(LossScratch {
                width: w,
                height: h,
                loss: GpuMeshLoss::new(ctx, w, h)?,
                upstream: storage_zeroed::<f32>(
                    ctx,
                    "mesh loss surfel-side grads",
                    upstream_len(w * h),
                )?,
            });
        }
        Ok(())
    }

    /// The terms after the image losses of `frame` (the view `camera` of `surfels`): the
    /// orientation statistics always; with `terms.active` the proxy, its raster and the mesh
    /// losses, their masked surfel-side gradient added into `upstream`. Returns the values
    /// (unweighted; zero count when inactive or the proxy is empty).
    pub fn forward(
        &mut self,
        ctx: &GpuContext,
        frame: &GpuFrame,
        camera: &scene::Camera,
        surfels: &GpuSurfels,
        terms: &MeshTerms,
        upstream: &wgpu::Buffer,
    ) -> Result<MeshLossValues, GpuError> {
        self.pending = None;
        let o = self.orientation_for(surfels)?;
        let mut encoder = ctx.encoder("orientation statistics");
        let centre = camera.centre().to_array();
        o.encode_accumulate(
            ctx,
            &mut encoder,
            &surfels.means,
            &frame.splats.radii,
            centre,
        )?;
        ctx.submit_and_wait("orientation statistics", encoder)?;
        if !terms.active {
            return Ok(MeshLossValues::default());
        }
        let signs = o.signs.clone();
        if !self.chain.build(ctx, surfels, &signs)? {
            return Ok(MeshLossValues::default());
        }
        let cam = CameraF::<f64>::new(camera);
        let mesh = self.chain.mesh_buffers().ok_or_else(|| missing("proxy"))?;
        let raster = rasterize_device(ctx, mesh, &cam, MESH_NEAR)?;
        let (w, h) = (cam.width, cam.height);
        self.ensure_scratch(ctx, w, h)?;
        let s = self.scratch.as_ref().ok_or_else(|| missing("scratch"))?;
        let settings = MeshLossSettings {
            extent: terms.extent,
            form: terms.form,
            w_depth: terms.depth_weight,
            w_normal: terms.normal_weight,
        };
        let mut encoder = ctx.encoder("mesh losses");
        encoder.clear_buffer(&s.upstream, 0, None);
        s.loss.encode(
            ctx,
            &mut encoder,
            &RenderMaps::of_images(&frame.images),
            &raster.depth,
            &raster.normal,
            &settings,
            &s.upstream,
        )?;
        if !terms.detach_surfel_side {
            let pixels = &frame.images.pixels;
            encode_masked_add(
                ctx,
                &mut encoder,
                pixels,
                w * h,
                &s.upstream,
                upstream,
                MIN_ALPHA,
            )?;
        }
        ctx.submit_and_wait("mesh losses", encoder)?;
        let v = s.loss.read(ctx)?;
        self.pending = Some(Pending {
            raster,
            camera: cam,
        });
        Ok(v)
    }

    /// After the render backward: the mesh-side gradient of the last active forward through the
    /// rasteriser and the proxy chain into `grads`, then the rotation freeze.
    pub fn backward(
        &mut self,
        ctx: &GpuContext,
        terms: &MeshTerms,
        grads: &GpuSurfelGrads,
    ) -> Result<(), GpuError> {
        if let Some(p) = self.pending.take() {
            let s = self.scratch.as_ref().ok_or_else(|| missing("scratch"))?;
            let mesh = self.chain.mesh_buffers().ok_or_else(|| missing("proxy"))?;
            let grad_world = rasterize_backward_device(
                ctx,
                mesh,
                &p.camera,
                &p.raster.face_id,
                &s.loss.grad_depth,
                &s.loss.grad_normal,
            )?;
            self.chain.backward(ctx, &grad_world, &grads.grads)?;
        }
        if terms.freeze_rotation {
            let mut encoder = ctx.encoder("rotation freeze");
            encode_zero_rotations(ctx, &mut encoder, &grads.grads, grads.count, &self.dummy)?;
            ctx.submit_and_wait("rotation freeze", encoder)?;
        }
        Ok(())
    }
}
