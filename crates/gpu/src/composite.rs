//! Forward compositing on the GPU: `splat`'s per-tile front-to-back blending
//! (`composite::forward`) and its output assembly (`render::assemble_output`, plane depth) in one
//! dispatch of one 256-invocation workgroup per 16x16 tile. Images come back in
//! [`splat::RenderOutput`]'s row-major layout; the final transmittance and last contributor per
//! pixel stay on the device for a backward pass.

use crate::bins::GpuBins;
use crate::buffers::{read_back, storage_output, storage_zeroed, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::{image_dims, GpuSplats};
use crate::shader_constants::{ShaderConst, COMPOSITING, IMAGE_PLANES, TILING};
use crate::wgsl_types::{shader_struct, Vec4};
use splat::{CameraF, RenderOutput, RenderSettings};

pub(crate) static COMPOSITE: KernelSpec = KernelSpec {
    label: "composite",
    constants: &[
        &TILING,
        &COMPOSITING,
        &IMAGE_PLANES,
        &[ShaderConst::f32("T_MIN", splat::T_MIN as f32)],
    ],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/composite.wgsl")
    ),
    entry_points: &["composite"],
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

/// Where each image starts in [`GpuImages::pixels`], in units of the pixel count `n` (rgb at 0,
/// three values per pixel, and so the normal); the backward's upstream buffer has the same planes
/// up to depth ([`crate::backward::upstream_len`]).
pub const ALPHA_PLANE: usize = 3;
pub const NORMAL_PLANE: usize = 4;
pub const DISTANCE_PLANE: usize = 7;
pub const DEPTH_PLANE: usize = 8;
pub const T_FINAL_PLANE: usize = 9;
/// Planes of [`GpuImages::pixels`], each `width * height` values (rgb and normal three each).
const PLANES: usize = T_FINAL_PLANE + 1;

shader_struct! {
    pub(crate) struct Params {
        background: Vec4,
        fx: f32,
        fy: f32,
        px: f32,
        py: f32,
        width: u32,
        height: u32,
        tiles_x: u32,
        tiles_y: u32,
    }
}

/// The composited images of one render, on the device.
#[derive(Debug)]
pub struct GpuImages {
    pub width: usize,
    pub height: usize,
    /// Row-major planes `[rgb 3n | alpha n | normal 3n | distance n | depth n | t_final n]`.
    pub pixels: wgpu::Buffer,
    /// Per pixel, row-major: 1 + the tile-list index of the last composited splat (0: none).
    pub last: wgpu::Buffer,
    /// Per surfel: pixels composited while `T > 0.5`.
    pub observe: wgpu::Buffer,
    /// Number of surfels (length of `observe`).
    pub count: usize,
}

impl GpuImages {
    /// Reads the images back as a [`RenderOutput`] with the given per-surfel `radii`.
    pub fn read_output(
        &self,
        ctx: &GpuContext,
        radii: Vec<u32>,
    ) -> Result<RenderOutput<f32>, GpuError> {
        let n = self.width * self.height;
        let px: Vec<f32> = read_back(ctx, "composite pixels", &self.pixels, PLANES * n)?;
        let observe = read_back(ctx, "observe", &self.observe, self.count)?;
        Ok(RenderOutput {
            width: self.width,
            height: self.height,
            rgb: px[..ALPHA_PLANE * n].to_vec(),
            alpha: px[ALPHA_PLANE * n..NORMAL_PLANE * n].to_vec(),
            normal: px[NORMAL_PLANE * n..DISTANCE_PLANE * n].to_vec(),
            distance: px[DISTANCE_PLANE * n..DEPTH_PLANE * n].to_vec(),
            depth: px[DEPTH_PLANE * n..T_FINAL_PLANE * n].to_vec(),
            // The device compositor does not track the median contributor (the TSDF renders
            // on the CPU).
            radii,
            observe,
        })
    }

    /// Reads the final transmittance per pixel (row-major).
    pub fn read_t_final(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        let n = self.width * self.height;
        let px: Vec<f32> = read_back(ctx, "composite pixels", &self.pixels, PLANES * n)?;
        Ok(px[T_FINAL_PLANE * n..].to_vec())
    }

    /// Reads the last contributor per pixel (row-major).
    pub fn read_last(&self, ctx: &GpuContext) -> Result<Vec<u32>, GpuError> {
        read_back(ctx, "last", &self.last, self.width * self.height)
    }
}

/// Composites `splats` binned by `bins` into the image of `cam`, over `settings.background`.
/// Waits for the device.
pub fn composite(
    ctx: &GpuContext,
    splats: &GpuSplats,
    bins: &GpuBins,
    cam: &CameraF<f32>,
    settings: &RenderSettings,
) -> Result<GpuImages, GpuError> {
    let _span = tracing::trace_span!("gpu_composite", tiles = bins.tiles()).entered();
    let [width, height, tiles_x, tiles_y] = image_dims(cam)?;
    if (tiles_x, tiles_y) != (bins.tiles_x, bins.tiles_y) {
        return Err(GpuError::Invalid {
            what: "composite",
            reason: format!(
                "bins of {} x {} tiles for an image of {} x {} tiles",
                bins.tiles_x, bins.tiles_y, tiles_x, tiles_y
            ),
        });
    }
    let n = cam.width * cam.height;
    let images = GpuImages {
        width: cam.width,
        height: cam.height,
        pixels: storage_output::<f32>(ctx, "composite pixels", PLANES * n)?,
        last: storage_output::<u32>(ctx, "last", n)?,
        // Added into with atomics.
        observe: storage_zeroed::<u32>(ctx, "observe", splats.count)?,
        count: splats.count,
    };
    let bg = settings.background;
    let uniform = uniform_from(
        ctx,
        "composite params",
        &Params {
            background: Vec4([bg[0], bg[1], bg[2], 0.0]),
            fx: cam.fx,
            fy: cam.fy,
            px: cam.px,
            py: cam.py,
            width,
            height,
            tiles_x,
            tiles_y,
        },
    )?;
    let kernel = ctx.kernel(&COMPOSITE)?;
    let bind = kernel.bind(
        ctx,
        &[
            &uniform,
            &splats.splats,
            &bins.isect_from_tile,
            &bins.surfel_from_isect,
            &images.pixels,
            &images.last,
            &images.observe,
        ],
    )?;
    let mut encoder = ctx.encoder("composite");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("composite"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, tiles_x * tiles_y);
    }
    ctx.submit_and_wait("composite", encoder)?;
    Ok(images)
}
