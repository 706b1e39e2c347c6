//! PGSR's single-view geometric loss on the GPU: the rendered normal must agree with the normal
//! of the back-projected plane depth, weighted down across ground-truth image edges. Twins:
//! `splat::depth_normal::{depth_normal, depth_normal_backward}` ([`depth_normal()`],
//! [`depth_normal_backward`]) and `train::losses::depth_normal::{edge_weight,
//! depth_normal_loss}` ([`GpuEdgeWeight`], [`GpuDepthNormalLoss`]), composed as
//! `train::step::image_losses` does (depth normal times the detached alpha, no depth gradient
//! where alpha < 0.1).
//!
//! The loss adds its gradients into the render backward's upstream buffer (the normal and depth
//! planes of [`crate::render_backward_device`]) so several losses can share it; the value stays
//! on the device ([`GpuDepthNormalLoss::result`]) for the caller to log and read in batches.
//! The edge weight depends on the ground truth only, so it is computed once per image (its
//! min-max normalisation is a device reduction, no read-back). One loss is two dispatches: the
//! depth-normal backward is a gather that recomputes each neighbour's cross product instead of
//! round-tripping per-pixel partials through memory. Sums are fixed-order trees: deterministic.
//! [`GpuImageLosses`] shows the whole composition with the photometric loss.

use crate::backward::upstream_len;
use crate::buffers::{check_len, read_back, storage_output, storage_zeroed, uniform_from};
use crate::composite::{ALPHA_PLANE, DEPTH_PLANE, NORMAL_PLANE};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::losses::GpuRgbLoss;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::image_dims;
use crate::render::GpuFrame;
use crate::shader_constants::{ShaderConst, TILING};
use crate::step::GpuImage;
use crate::wgsl_types::shader_struct;
use splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;
use splat::CameraF;

const WORKGROUP: u32 = 256;
/// f32 values of [`GpuDepthNormalLoss::result`]: `[L_sv, scale * L_sv, 0, 0]`.
pub const RESULT_LEN: usize = 4;

/// Entry points of `shaders/depth_normal.wgsl`, in [`DEPTH_NORMAL`] order.
const FORWARD_MAP: usize = 0;
const BACKWARD_MAP: usize = 1;
const LOSS: usize = 2;
const LOSS_FINISH: usize = 3;
const EDGE_GRADIENT: usize = 4;
const EDGE_MINMAX: usize = 5;
const EDGE_WEIGHT: usize = 6;

pub(crate) static DEPTH_NORMAL: KernelSpec = KernelSpec {
    label: "depth_normal",
    constants: &[
        &TILING,
        &[
            ShaderConst::u32("WG", WORKGROUP),
            ShaderConst::f32("EPS", splat::depth_normal::EPS as f32),
        ],
    ],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/depth_normal.wgsl")
    ),
    entry_points: &[
        "forward_map",
        "backward_map",
        "loss",
        "loss_finish",
        "edge_gradient",
        "edge_minmax",
        "edge_weight",
    ],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    #[derive(Default)]
    pub(crate) struct Params {
        width: u32,
        height: u32,
        channels: u32,
        len: u32,
        n_partials: u32,
        normal_at: u32,
        depth_at: u32,
        alpha_at: u32,
        grad_normal_at: u32,
        grad_depth_at: u32,
        fx: f32,
        fy: f32,
        px: f32,
        py: f32,
        k: f32,
        inv_n: f32,
        inv_c: f32,
        scale: f32,
        min_alpha: f32,
    }
}

impl Params {
    fn new(width: u32, height: u32) -> Self {
        let len = width * height;
        Self {
            width,
            height,
            len,
            n_partials: len.div_ceil(WORKGROUP),
            ..Self::default()
        }
    }

    /// For the depth maps of `cam` (its size and the pixel rays).
    fn of_camera(cam: &CameraF<f32>) -> Result<Self, GpuError> {
        let [width, height, ..] = image_dims(cam)?;
        Ok(Self {
            fx: cam.fx,
            fy: cam.fy,
            px: cam.px,
            py: cam.py,
            ..Self::new(width, height)
        })
    }
}

fn pass<'e>(encoder: &'e mut wgpu::CommandEncoder, label: &str) -> wgpu::ComputePass<'e> {
    encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some(label),
        timestamp_writes: None,
    })
}

/// Scratch for the bindings an entry point does not use (a binding must hold some buffer, and
/// writable bindings must not alias).
fn unused(ctx: &GpuContext) -> Result<wgpu::Buffer, GpuError> {
    storage_zeroed::<f32>(ctx, "depth normal unused", 4)
}

/// Where a render's maps are: one device buffer of row-major f32 planes and the offset (in
/// values) of each plane, the normal's 3 values per pixel interleaved.
#[derive(Clone, Copy, Debug)]
pub struct RenderMaps<'a> {
    pub buffer: &'a wgpu::Buffer,
    pub normal_at: usize,
    pub depth_at: usize,
    pub alpha_at: usize,
}

impl<'a> RenderMaps<'a> {
    /// The planes of a forward render, [`crate::composite::GpuImages::pixels`].
    pub fn of_images(images: &'a crate::composite::GpuImages) -> Self {
        Self::render_layout(&images.pixels, images.width * images.height)
    }

    /// `buffer` laid out as the render's planes `[rgb 3n | alpha n | normal 3n | distance n |
    /// depth n | ..]` for `pixels = n`.
    pub fn render_layout(buffer: &'a wgpu::Buffer, pixels: usize) -> Self {
        Self {
            buffer,
            normal_at: NORMAL_PLANE * pixels,
            depth_at: DEPTH_PLANE * pixels,
            alpha_at: ALPHA_PLANE * pixels,
        }
    }
}

/// The single-view weight map of one ground-truth image, `train::losses::edge_weight`, kept on
/// the device.
#[derive(Debug)]
pub struct GpuEdgeWeight {
    pub width: usize,
    pub height: usize,
    /// `width * height` f32, row-major.
    pub weight: wgpu::Buffer,
}

impl GpuEdgeWeight {
    /// The weight of an uploaded RGB ground truth. Waits for the device.
    pub fn new(ctx: &GpuContext, gt: &GpuImage) -> Result<Self, GpuError> {
        Self::from_buffer(ctx, &gt.buffer, gt.width, gt.height, 3)
    }

    /// The weight of an HWC image of `channels` channels in `gt` (at least `width * height *
    /// channels` f32). Waits for the device.
    pub fn from_buffer(
        ctx: &GpuContext,
        gt: &wgpu::Buffer,
        width: usize,
        height: usize,
        channels: usize,
    ) -> Result<Self, GpuError> {
        let _span = tracing::trace_span!("gpu_edge_weight", width, height).entered();
        let invalid = |reason: String| GpuError::Invalid {
            what: "edge weight",
            reason,
        };
        let values = width
            .checked_mul(height)
            .and_then(|v| v.checked_mul(channels))
            .filter(|&v| v > 0)
            .ok_or_else(|| invalid(format!("empty image {width} x {height} x {channels}")))?;
        let fits = |v: usize| u32::try_from(v).ok();
        let (Some(w), Some(h), Some(c), Some(_)) =
            (fits(width), fits(height), fits(channels), fits(values))
        else {
            return Err(invalid(format!(
                "{width} x {height} x {channels} exceeds u32 indexing"
            )));
        };
        check_len("edge weight gt", gt, values)?;
        let params = Params {
            channels: c,
            // The CPU's f32 reciprocal.
            inv_c: 1.0 / channels as f32,
            ..Params::new(w, h)
        };
        let out = Self {
            width,
            height,
            weight: storage_output::<f32>(ctx, "edge weight", width * height)?,
        };
        let partials = storage_output::<[f32; 4]>(
            ctx,
            "edge weight workgroup min max",
            params.n_partials as usize,
        )?;
        let minmax = storage_output::<f32>(ctx, "edge weight min max", 4)?;
        let uniform = uniform_from(ctx, "edge weight params", &params)?;
        let kernel = ctx.kernel(&DEPTH_NORMAL)?;
        let bind = kernel.bind(ctx, &[&uniform, gt, gt, &out.weight, &partials, &minmax])?;
        let mut encoder = ctx.encoder("edge weight");
        {
            let mut pass = pass(&mut encoder, "edge weight");
            let groups = params.n_partials;
            dispatch(ctx, &mut pass, &kernel, EDGE_GRADIENT, &bind, groups);
            dispatch(ctx, &mut pass, &kernel, EDGE_MINMAX, &bind, 1);
            dispatch(ctx, &mut pass, &kernel, EDGE_WEIGHT, &bind, groups);
        }
        ctx.submit_and_wait("edge weight", encoder)?;
        Ok(out)
    }

    /// Reads the weights back (row-major).
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(ctx, "edge weight", &self.weight, self.width * self.height)
    }
}

/// The normal map of the plane depth `depth` (the first `width * height` f32) of `cam`:
/// `3 * width * height` f32, row-major, 0 on the border. Waits for the device.
pub fn depth_normal(
    ctx: &GpuContext,
    depth: &wgpu::Buffer,
    cam: &CameraF<f32>,
) -> Result<wgpu::Buffer, GpuError> {
    let params = Params::of_camera(cam)?;
    let n = params.len as usize;
    check_len("depth normal depth", depth, n)?;
    let out = storage_output::<f32>(ctx, "depth normal", 3 * n)?;
    run_map(ctx, &params, FORWARD_MAP, depth, depth, &out)?;
    Ok(out)
}

/// Backward of [`depth_normal()`]: `dL/d depth` (`width * height` f32) for `d_normal`
/// (`3 * width * height` f32). Waits for the device.
pub fn depth_normal_backward(
    ctx: &GpuContext,
    depth: &wgpu::Buffer,
    cam: &CameraF<f32>,
    d_normal: &wgpu::Buffer,
) -> Result<wgpu::Buffer, GpuError> {
    let params = Params::of_camera(cam)?;
    let n = params.len as usize;
    check_len("depth normal depth", depth, n)?;
    check_len("depth normal d_normal", d_normal, 3 * n)?;
    let out = storage_output::<f32>(ctx, "depth normal d_depth", n)?;
    run_map(ctx, &params, BACKWARD_MAP, depth, d_normal, &out)?;
    Ok(out)
}

fn run_map(
    ctx: &GpuContext,
    params: &Params,
    entry: usize,
    maps: &wgpu::Buffer,
    aux: &wgpu::Buffer,
    out: &wgpu::Buffer,
) -> Result<(), GpuError> {
    let kernel = ctx.kernel(&DEPTH_NORMAL)?;
    let uniform = uniform_from(ctx, "depth normal params", params)?;
    let (partials, result) = (unused(ctx)?, unused(ctx)?);
    let bind = kernel.bind(ctx, &[&uniform, maps, aux, out, &partials, &result])?;
    let mut encoder = ctx.encoder("depth normal");
    {
        let mut pass = pass(&mut encoder, "depth normal");
        dispatch(ctx, &mut pass, &kernel, entry, &bind, params.n_partials);
    }
    ctx.submit_and_wait("depth normal", encoder)
}

/// Device scratch and result of the single-view loss for one image size, reused across steps.
#[derive(Debug)]
pub struct GpuDepthNormalLoss {
    pub width: usize,
    pub height: usize,
    n_partials: u32,
    partials: wgpu::Buffer,
    /// [`RESULT_LEN`] f32: `[L_sv, scale * L_sv, 0, 0]` of the last run.
    pub result: wgpu::Buffer,
}

impl GpuDepthNormalLoss {
    /// Allocates the scratch for `width x height` maps.
    pub fn new(ctx: &GpuContext, width: usize, height: usize) -> Result<Self, GpuError> {
        let n = width.saturating_mul(height);
        if n == 0 {
            return Err(GpuError::Invalid {
                what: "depth normal loss",
                reason: format!("empty image {width} x {height}"),
            });
        }
        let n_partials = u32::try_from(n)
            .map_err(|_| GpuError::Invalid {
                what: "depth normal loss",
                reason: format!("{n} pixels exceed u32 indexing"),
            })?
            .div_ceil(WORKGROUP);
        Ok(Self {
            width,
            height,
            n_partials,
            partials: storage_output::<[f32; 4]>(
                ctx,
                "depth normal loss workgroup sums",
                n_partials as usize,
            )?,
            result: storage_output::<f32>(ctx, "depth normal loss result", RESULT_LEN)?,
        })
    }

    /// Records `L_sv` of the render `maps` of `cam` with the view's `weight` into `encoder`,
    /// adding `scale * dL/d normal` into the normal plane and `scale * dL/d depth` (zero where
    /// alpha < [`DEPTH_GRADIENT_MIN_ALPHA`]) into the depth plane of `upstream` (the layout of
    /// [`crate::render_backward_device`], at least [`upstream_len`] f32; its other planes are
    /// left alone). The backward must then be told the depth plane is a gradient.
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        maps: &RenderMaps<'_>,
        weight: &GpuEdgeWeight,
        cam: &CameraF<f32>,
        scale: f32,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let size = (self.width, self.height);
        for (what, got) in [
            ("depth normal camera", (cam.width, cam.height)),
            ("depth normal edge weight", (weight.width, weight.height)),
        ] {
            if got != size {
                return Err(GpuError::Invalid {
                    what,
                    reason: format!(
                        "{} x {} for a loss of {} x {}",
                        got.0, got.1, size.0, size.1
                    ),
                });
            }
        }
        let n = self.width * self.height;
        let need = [
            maps.normal_at.saturating_add(3 * n),
            maps.depth_at.saturating_add(n),
            maps.alpha_at.saturating_add(n),
        ];
        check_len(
            "depth normal maps",
            maps.buffer,
            need.into_iter().max().unwrap_or(0),
        )?;
        check_len("depth normal upstream", upstream, upstream_len(n))?;
        let at = |v: usize| {
            u32::try_from(v).map_err(|_| GpuError::Invalid {
                what: "depth normal maps",
                reason: format!("offset {v} exceeds u32 indexing"),
            })
        };
        // The CPU's f32 arithmetic: 1 / n, then scale * (1 / n).
        let inv_n = 1.0 / n as f32;
        let params = Params {
            normal_at: at(maps.normal_at)?,
            depth_at: at(maps.depth_at)?,
            alpha_at: at(maps.alpha_at)?,
            grad_normal_at: at(NORMAL_PLANE * n)?,
            grad_depth_at: at(DEPTH_PLANE * n)?,
            k: scale * inv_n,
            inv_n,
            scale,
            min_alpha: DEPTH_GRADIENT_MIN_ALPHA,
            ..Params::of_camera(cam)?
        };
        let kernel = ctx.kernel(&DEPTH_NORMAL)?;
        // A fresh uniform per call, so two encodes before one submit keep their own settings.
        let uniform = uniform_from(ctx, "depth normal loss params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                maps.buffer,
                &weight.weight,
                upstream,
                &self.partials,
                &self.result,
            ],
        )?;
        let mut pass = pass(encoder, "depth normal loss");
        dispatch(ctx, &mut pass, &kernel, LOSS, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, LOSS_FINISH, &bind, 1);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device (the outputs stay on the device).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        ctx: &GpuContext,
        maps: &RenderMaps<'_>,
        weight: &GpuEdgeWeight,
        cam: &CameraF<f32>,
        scale: f32,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_depth_normal_loss", width = self.width).entered();
        let mut encoder = ctx.encoder("depth normal loss");
        self.encode(ctx, &mut encoder, maps, weight, cam, scale, upstream)?;
        ctx.submit_and_wait("depth normal loss", encoder)
    }

    /// Reads `L_sv` of the last run back (unscaled, as `train`'s `LossValues::single_view`).
    pub fn read(&self, ctx: &GpuContext) -> Result<f32, GpuError> {
        let r: Vec<f32> = read_back(ctx, "depth normal loss result", &self.result, RESULT_LEN)?;
        Ok(r[0])
    }
}

/// The image losses of one view as `train::step::image_losses`: L1 (of the render compensated by
/// the view's exposure `[a, b]`, `[0, 0]` for none) + SSIM,
/// plus the single-view term when its weight is positive, with the render backward's upstream
/// buffer they fill. A composition of [`GpuRgbLoss`] and [`GpuDepthNormalLoss`] for the device
/// training step (`gpu_backend::WgpuBackend`).
#[derive(Debug)]
pub struct GpuImageLosses {
    pub rgb: GpuRgbLoss,
    pub single_view: GpuDepthNormalLoss,
    /// The upstream gradients of [`crate::render_backward_device`], rewritten by each encode.
    pub upstream: wgpu::Buffer,
}

impl GpuImageLosses {
    /// Allocates the scratch for `width x height` RGB views.
    pub fn new(ctx: &GpuContext, width: usize, height: usize) -> Result<Self, GpuError> {
        Ok(Self {
            rgb: GpuRgbLoss::new(ctx, width, height, 3)?,
            single_view: GpuDepthNormalLoss::new(ctx, width, height)?,
            // Each encode copies the rgb gradient in and clears the rest: written in full.
            upstream: storage_output::<f32>(ctx, "upstream grads", upstream_len(width * height))?,
        })
    }

    /// Records the losses of `frame` against `gt` (with its `weight`) into `encoder`:
    /// [`Self::upstream`] gets `dL/d rgb`, `single_view_weight * dL_sv/d normal` and `.. / d
    /// depth`, zeros elsewhere; the values stay in `rgb.result` and `single_view.result`.
    /// Returns the `has_depth` to pass to [`crate::render_backward_device`].
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        frame: &GpuFrame,
        gt: &GpuImage,
        weight: &GpuEdgeWeight,
        lambda_dssim: f32,
        exposure: [f32; 2],
        single_view_weight: f32,
    ) -> Result<bool, GpuError> {
        let (w, h) = (frame.camera.width, frame.camera.height);
        if (gt.width, gt.height) != (w, h) || (self.rgb.width, self.rgb.height) != (w, h) {
            return Err(GpuError::Invalid {
                what: "image losses",
                reason: format!(
                    "ground truth of {} x {} and scratch of {} x {} for a render of {w} x {h}",
                    gt.width, gt.height, self.rgb.width, self.rgb.height
                ),
            });
        }
        self.rgb.encode(
            ctx,
            encoder,
            &frame.images.pixels,
            &gt.buffer,
            lambda_dssim,
            exposure,
        )?;
        let rgb_bytes = (self.rgb.len() * 4) as u64;
        encoder.copy_buffer_to_buffer(&self.rgb.grad, 0, &self.upstream, 0, rgb_bytes);
        // The single-view loss adds into the normal and depth planes.
        encoder.clear_buffer(&self.upstream, rgb_bytes, None);
        if single_view_weight <= 0.0 {
            return Ok(false);
        }
        self.single_view.encode(
            ctx,
            encoder,
            &RenderMaps::of_images(&frame.images),
            weight,
            &frame.camera,
            single_view_weight,
            &self.upstream,
        )?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::storage_from;
    use crate::test_scenes::camera;
    use crate::testing::test_context;
    use crate::testing::{rel_err, to64};
    use scene::rng::SplitMix64;

    /// [`depth_normal()`] of a host depth map (uploads, runs, reads back).
    fn depth_normal_host(
        ctx: &GpuContext,
        depth: &[f32],
        cam: &CameraF<f32>,
    ) -> Result<Vec<f32>, GpuError> {
        let d = storage_from(ctx, "depth", depth)?;
        let out = depth_normal(ctx, &d, cam)?;
        read_back(ctx, "depth normal", &out, 3 * cam.width * cam.height)
    }

    /// A random depth map: depth in [1, 3] with 10% zeros (the depth plane of `gpu-backend`'s
    /// `random_maps`, the same values from the same seed).
    fn random_depth(w: usize, h: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        (0..w * h)
            .map(|_| {
                if rng.next_u32() % 10 < 1 {
                    0.0
                } else {
                    rng.range_f32(1.0, 3.0)
                }
            })
            .collect()
    }

    fn cameras(w: u32, h: u32) -> (CameraF<f32>, CameraF<f64>) {
        let c = camera(w, h);
        (CameraF::new(&c), CameraF::new(&c))
    }

    #[test]
    fn depth_normal_map_matches_splat() {
        let Some(ctx) = test_context() else { return };
        let (w, h) = (48, 40);
        let (cam, cam64) = cameras(w, h);
        let depth = random_depth(w as usize, h as usize, 1);
        let gpu = depth_normal_host(&ctx, &depth, &cam).expect("gpu");
        let c32 = splat::depth_normal(&depth, &cam).expect("cpu");
        let c64 = splat::depth_normal(&to64(&depth), &cam64).expect("cpu f64");
        let (e32, e64) = (rel_err(&gpu, &to64(&c32)), rel_err(&gpu, &c64));
        eprintln!("depth normal {w}x{h}: max abs error vs f32 {e32:.2e}, vs f64 {e64:.2e}");
        assert!(e32 < 1e-5 && e64 < 1e-5, "{e32} {e64}");
        // The border is exactly zero, as the CPU's.
        let border = |i: usize| {
            let (x, y) = ((i / 3) % w as usize, (i / 3) / w as usize);
            x == 0 || y == 0 || x + 1 == w as usize || y + 1 == h as usize
        };
        assert!(gpu.iter().enumerate().all(|(i, v)| !border(i) || *v == 0.0));
    }

    #[test]
    fn depth_normal_backward_matches_splat() {
        let Some(ctx) = test_context() else { return };
        for (w, h, seed) in [(48u32, 40u32, 2u64), (17, 3, 3)] {
            let (cam, cam64) = cameras(w, h);
            let n = (w * h) as usize;
            let depth_map = random_depth(w as usize, h as usize, seed);
            let mut rng = SplitMix64::new(seed + 100);
            let g: Vec<f32> = (0..3 * n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
            let depth = storage_from(&ctx, "depth", &depth_map).expect("upload");
            let gb = storage_from(&ctx, "d normal", &g).expect("upload");
            let out = depth_normal_backward(&ctx, &depth, &cam, &gb).expect("gpu");
            let gpu: Vec<f32> = read_back(&ctx, "d depth", &out, n).expect("read");
            let c32 = splat::depth_normal_backward(&depth_map, &cam, &g).expect("cpu");
            let c64 = splat::depth_normal_backward(&to64(&depth_map), &cam64, &to64(&g))
                .expect("cpu f64");
            let (e32, e64) = (rel_err(&gpu, &to64(&c32)), rel_err(&gpu, &c64));
            eprintln!(
                "depth normal backward {w}x{h}: max abs error / max |grad| vs f32 {e32:.2e}, \
                 vs f64 {e64:.2e}"
            );
            assert!(e32 < 1e-5 && e64 < 1e-5, "{e32} {e64}");
        }
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let Some(ctx) = test_context() else { return };
        let (cam, _) = cameras(12, 10);
        let n = 120;
        let small = storage_from(&ctx, "small", &vec![1.0f32; n - 1]).expect("upload");
        let depth = storage_from(&ctx, "depth", &vec![1.0f32; n]).expect("upload");
        let is_len =
            |r: Result<wgpu::Buffer, GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        assert!(is_len(depth_normal(&ctx, &small, &cam)));
        assert!(is_len(depth_normal_backward(&ctx, &depth, &cam, &depth)));
        let e = GpuEdgeWeight::from_buffer(&ctx, &depth, 12, 10, 3);
        assert!(matches!(e, Err(GpuError::LengthMismatch { .. })), "{e:?}");
        assert!(GpuEdgeWeight::from_buffer(&ctx, &depth, 12, 10, 0).is_err());
        assert!(GpuDepthNormalLoss::new(&ctx, 0, 10).is_err());

        let weight = GpuEdgeWeight::from_buffer(&ctx, &depth, 12, 10, 1).expect("weight");
        let loss = GpuDepthNormalLoss::new(&ctx, 12, 10).expect("scratch");
        let planes = storage_zeroed::<f32>(&ctx, "planes", 9 * n).expect("alloc");
        let upstream = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
        let maps = RenderMaps::render_layout(&planes, n);
        let run = |maps: &RenderMaps<'_>, cam: &CameraF<f32>, up: &wgpu::Buffer| {
            loss.run(&ctx, maps, &weight, cam, 1.0, up)
        };
        run(&maps, &cam, &upstream).expect("matching sizes");
        let (other, _) = cameras(10, 12);
        assert!(matches!(
            run(&maps, &other, &upstream),
            Err(GpuError::Invalid { .. })
        ));
        let short = RenderMaps::render_layout(&small, n);
        assert!(matches!(
            run(&short, &cam, &upstream),
            Err(GpuError::LengthMismatch { .. })
        ));
        let short_up = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n) - 1).expect("alloc");
        assert!(matches!(
            run(&maps, &cam, &short_up),
            Err(GpuError::LengthMismatch { .. })
        ));
    }
}
