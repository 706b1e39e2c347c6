//! The mesh losses of stage 2 on the GPU, twin of `mesh::supervision::mesh_losses`:
//! between the surfel render and the proxy mesh rendered in the same view, on the pixels where
//! both depths are positive,
//! - depth, [`MeshDepthLoss::Code`] `log(1 + |D_m - D_s| / E)` or [`MeshDepthLoss::Paper`]
//!   `|log D_s - log D_m|`,
//! - normal `1 - |<n_m, n_s / |n_s|>|` (camera space; pixels with a zero or non-finite surfel
//!   normal count but add no normal term),
//!
//! each averaged over the counted pixels, `sign(0) = 0`, the gradients of `w_depth L_MD +
//! w_normal L_MN` for both sides.
//!
//! The surfel side comes from a render's planes ([`RenderMaps`]) and its gradients are ADDED
//! into the depth and normal planes of the render backward's upstream buffer (the layout of
//! [`crate::render_backward_device`]; the backward must then be told the depth plane is a
//! gradient), as [`crate::depth_normal::GpuDepthNormalLoss`] does, so several losses can share
//! it. The mesh side is a depth (1 f32 per pixel) and a normal (3 f32 per pixel) buffer, as
//! [`crate::raster::GpuRaster`]'s; its gradients are written into [`GpuMeshLoss::grad_depth`]
//! and [`GpuMeshLoss::grad_normal`] (zero on pixels not counted), the inputs of
//! [`crate::raster::rasterize_backward_device`]. The values and the count stay on the device in
//! [`GpuMeshLoss::result`]. Four dispatches: count, its one-workgroup finish, the per-pixel loss
//! and gradients (which need `1 / count`), the value finish; every sum is a fixed tree
//! (deterministic, no float atomics).

use crate::backward::upstream_len;
use crate::buffers::{check_len, read_back, storage_output, uniform_from};
use crate::composite::{DEPTH_PLANE, NORMAL_PLANE};
use crate::context::GpuContext;
use crate::depth_normal::RenderMaps;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::raster::GpuRaster;
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use mesh::supervision::{MeshDepthLoss, MeshLossValues};

const WORKGROUP: u32 = 256;
/// The `form` of the uniform.
const FORM_CODE: u32 = 0;
const FORM_PAPER: u32 = 1;
/// f32 values of [`GpuMeshLoss::result`]: `[L_depth, L_normal, count, 0]`.
pub const RESULT_LEN: usize = 4;
/// Most pixels of one loss: the count is kept as an f32, exact up to 2^24.
pub const MAX_PIXELS: usize = 1 << 24;

/// Entry points of `shaders/mesh_loss.wgsl`, in [`MESH_LOSS`] order.
const COUNT: usize = 0;
const COUNT_FINISH: usize = 1;
const LOSS: usize = 2;
const LOSS_FINISH: usize = 3;

pub(crate) static MESH_LOSS: KernelSpec = KernelSpec {
    label: "mesh_loss",
    constants: &[&[
        ShaderConst::u32("WG", WORKGROUP),
        ShaderConst::u32("FORM_CODE", FORM_CODE),
    ]],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/mesh_loss.wgsl")
    ),
    entry_points: &["count", "count_finish", "loss", "loss_finish"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// The settings of one mesh-loss evaluation.
#[derive(Clone, Copy, Debug)]
pub struct MeshLossSettings {
    /// Scene extent E (code form).
    pub extent: f32,
    pub form: MeshDepthLoss,
    /// Weights of the depth and normal terms in the gradients.
    pub w_depth: f32,
    pub w_normal: f32,
}

shader_struct! {
    pub(crate) struct Params {
        len: u32,
        n_partials: u32,
        normal_at: u32,
        depth_at: u32,
        grad_normal_at: u32,
        grad_depth_at: u32,
        form: u32,
        extent: f32,
        w_depth: f32,
        w_normal: f32,
    }
}

/// Device scratch, mesh-side gradients and result of the mesh losses for one image size,
/// reused across steps.
#[derive(Debug)]
pub struct GpuMeshLoss {
    pub width: usize,
    pub height: usize,
    n_partials: u32,
    partials: wgpu::Buffer,
    /// `dL/d D_m`, one f32 per pixel, rewritten by each run.
    pub grad_depth: wgpu::Buffer,
    /// `dL/d n_m`, three f32 per pixel, rewritten by each run.
    pub grad_normal: wgpu::Buffer,
    /// [`RESULT_LEN`] f32: `[L_depth, L_normal, count, 0]` of the last run.
    pub result: wgpu::Buffer,
}

impl GpuMeshLoss {
    /// Allocates the buffers for `width x height` maps.
    pub fn new(ctx: &GpuContext, width: usize, height: usize) -> Result<Self, GpuError> {
        let n = width.saturating_mul(height);
        if n == 0 || n > MAX_PIXELS {
            return Err(GpuError::Invalid {
                what: "mesh loss",
                reason: format!("{width} x {height} pixels (1 to {MAX_PIXELS} supported)"),
            });
        }
        let n_partials = (n as u32).div_ceil(WORKGROUP);
        Ok(Self {
            width,
            height,
            n_partials,
            partials: storage_output::<[f32; 4]>(
                ctx,
                "mesh loss workgroup sums",
                n_partials as usize,
            )?,
            grad_depth: storage_output::<f32>(ctx, "mesh loss mesh depth grad", n)?,
            grad_normal: storage_output::<f32>(ctx, "mesh loss mesh normal grad", 3 * n)?,
            result: storage_output::<f32>(ctx, "mesh loss result", RESULT_LEN)?,
        })
    }

    /// Records the mesh losses of the surfel render `maps` against the mesh's `mesh_depth` (at
    /// least `width * height` f32) and `mesh_normal` (at least `3 * width * height` f32) into
    /// `encoder`: adds the surfel-side gradients into the normal and depth planes of `upstream`
    /// (at least [`upstream_len`] f32, its other planes left alone), writes the mesh-side ones
    /// into [`Self::grad_depth`] and [`Self::grad_normal`], the values into [`Self::result`].
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        maps: &RenderMaps<'_>,
        mesh_depth: &wgpu::Buffer,
        mesh_normal: &wgpu::Buffer,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let n = self.width * self.height;
        let need = maps
            .normal_at
            .saturating_add(3 * n)
            .max(maps.depth_at.saturating_add(n));
        check_len("mesh loss render maps", maps.buffer, need)?;
        check_len("mesh loss mesh depth", mesh_depth, n)?;
        check_len("mesh loss mesh normal", mesh_normal, 3 * n)?;
        check_len("mesh loss upstream", upstream, upstream_len(n))?;
        let at = |v: usize| {
            u32::try_from(v).map_err(|_| GpuError::Invalid {
                what: "mesh loss maps",
                reason: format!("offset {v} exceeds u32 indexing"),
            })
        };
        let params = Params {
            len: n as u32,
            n_partials: self.n_partials,
            normal_at: at(maps.normal_at)?,
            depth_at: at(maps.depth_at)?,
            grad_normal_at: at(NORMAL_PLANE * n)?,
            grad_depth_at: at(DEPTH_PLANE * n)?,
            form: match settings.form {
                MeshDepthLoss::Code => FORM_CODE,
                MeshDepthLoss::Paper => FORM_PAPER,
            },
            extent: settings.extent,
            w_depth: settings.w_depth,
            w_normal: settings.w_normal,
        };
        let kernel = ctx.kernel(&MESH_LOSS)?;
        // A fresh uniform per call, so two encodes before one submit keep their own settings.
        let uniform = uniform_from(ctx, "mesh loss params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                maps.buffer,
                mesh_depth,
                mesh_normal,
                upstream,
                &self.grad_depth,
                &self.grad_normal,
                &self.partials,
                &self.result,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("mesh loss"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, COUNT, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, COUNT_FINISH, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, LOSS, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, LOSS_FINISH, &bind, 1);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device (the outputs stay on the device).
    pub fn run(
        &self,
        ctx: &GpuContext,
        maps: &RenderMaps<'_>,
        mesh_depth: &wgpu::Buffer,
        mesh_normal: &wgpu::Buffer,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_mesh_loss", width = self.width).entered();
        let mut encoder = ctx.encoder("mesh loss");
        self.encode(
            ctx,
            &mut encoder,
            maps,
            mesh_depth,
            mesh_normal,
            settings,
            upstream,
        )?;
        ctx.submit_and_wait("mesh loss", encoder)
    }

    /// [`Self::run`] with the mesh side from a rasterisation of the same view.
    pub fn run_raster(
        &self,
        ctx: &GpuContext,
        maps: &RenderMaps<'_>,
        raster: &GpuRaster,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        if (raster.width, raster.height) != (self.width, self.height) {
            return Err(GpuError::Invalid {
                what: "mesh loss raster",
                reason: format!(
                    "{} x {} for a loss of {} x {}",
                    raster.width, raster.height, self.width, self.height
                ),
            });
        }
        self.run(ctx, maps, &raster.depth, &raster.normal, settings, upstream)
    }

    /// Reads the values of the last run back: unweighted, with the count, as the CPU's
    /// `mesh_losses` returns them.
    pub fn read(&self, ctx: &GpuContext) -> Result<MeshLossValues, GpuError> {
        let r: Vec<f32> = read_back(ctx, "mesh loss result", &self.result, RESULT_LEN)?;
        Ok(MeshLossValues {
            depth: f64::from(r[0]),
            normal: f64::from(r[1]),
            count: r[2] as usize,
        })
    }

    /// Reads the mesh-side gradients of the last run back: per pixel `dL/d D_m` and `dL/d n_m`.
    pub fn read_mesh_grads(&self, ctx: &GpuContext) -> Result<(Vec<f32>, Vec<[f32; 3]>), GpuError> {
        let n = self.width * self.height;
        Ok((
            read_back(ctx, "mesh loss mesh depth grad", &self.grad_depth, n)?,
            read_back(ctx, "mesh loss mesh normal grad", &self.grad_normal, n)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{storage_from, storage_zeroed};
    use crate::testing::test_context;

    #[test]
    fn no_counted_pixel_gives_zero() {
        let Some(ctx) = test_context() else { return };
        let n = 10;
        let planes = vec![0.0f32; 9 * n];
        let maps_buf = storage_from(&ctx, "planes", &planes).expect("upload");
        let md = storage_from(&ctx, "mesh depth", &[1.0f32; 10]).expect("upload");
        let mn = storage_from(&ctx, "mesh normal", &[0.5f32; 30]).expect("upload");
        let up = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
        let loss = GpuMeshLoss::new(&ctx, 5, 2).expect("alloc");
        let settings = MeshLossSettings {
            extent: 1.0,
            form: MeshDepthLoss::Code,
            w_depth: 1.0,
            w_normal: 1.0,
        };
        let maps = RenderMaps::render_layout(&maps_buf, n);
        loss.run(&ctx, &maps, &md, &mn, &settings, &up)
            .expect("run");
        assert_eq!(loss.read(&ctx).expect("read"), MeshLossValues::default());
        let up1: Vec<f32> = read_back(&ctx, "upstream", &up, upstream_len(n)).expect("read");
        assert!(up1.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let Some(ctx) = test_context() else { return };
        let (w, h) = (6, 5);
        let n = w * h;
        let loss = GpuMeshLoss::new(&ctx, w, h).expect("alloc");
        assert!(matches!(
            GpuMeshLoss::new(&ctx, 0, 4),
            Err(GpuError::Invalid { .. })
        ));
        let planes = storage_zeroed::<f32>(&ctx, "planes", 9 * n).expect("alloc");
        let short = storage_zeroed::<f32>(&ctx, "short", n - 1).expect("alloc");
        let depth = storage_zeroed::<f32>(&ctx, "depth", n).expect("alloc");
        let normal = storage_zeroed::<f32>(&ctx, "normal", 3 * n).expect("alloc");
        let up = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
        let maps = RenderMaps::render_layout(&planes, n);
        let settings = MeshLossSettings {
            extent: 1.0,
            form: MeshDepthLoss::Paper,
            w_depth: 1.0,
            w_normal: 1.0,
        };
        let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        assert!(length(
            loss.run(&ctx, &maps, &short, &normal, &settings, &up)
        ));
        assert!(length(
            loss.run(&ctx, &maps, &depth, &depth, &settings, &up)
        ));
        assert!(length(
            loss.run(&ctx, &maps, &depth, &normal, &settings, &normal)
        ));
        let small_maps = RenderMaps::render_layout(&normal, n);
        assert!(length(loss.run(
            &ctx,
            &small_maps,
            &depth,
            &normal,
            &settings,
            &up
        )));
        // The maps of a larger image do not fit this loss's planes either.
        let other = GpuMeshLoss::new(&ctx, w + 1, h).expect("alloc");
        assert!(length(
            other.run(&ctx, &maps, &depth, &normal, &settings, &up)
        ));
        // The right sizes run.
        loss.run(&ctx, &maps, &depth, &normal, &settings, &up)
            .expect("run");
    }
}
