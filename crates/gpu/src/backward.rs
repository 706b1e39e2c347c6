//! The renderer's backward pass on the GPU, `splat::render_backward` stage for stage, from the
//! device state of a forward [`GpuFrame`]:
//!
//! 1. Compositing backward (`composite_backward.wgsl`): one workgroup per tile replays the tile's
//!    list back to front from the stored final transmittance and last contributor, and writes one
//!    16-float gradient record per (tile, splat) intersection, reduced over the tile's pixels in
//!    workgroup memory in a fixed order (no float atomics).
//! 2. Per-surfel reduction (`surfel_reduce.wgsl`): one invocation per surfel walks its
//!    intersections in list order through the binning's per-surfel slots
//!    ([`crate::bins::GpuBins::isect_from_slot`]; no sort by surfel) and adds their records to
//!    its sum in that order (the CPU's order).
//! 3. Projection backward (`project_backward.wgsl`): `backward_one` per surfel, including the
//!    mean2D and AbsGS accumulators.
//!
//! Steps 1 and 2 run in chunks of consecutive tiles (a tile range's records are contiguous in
//! the sorted list) so that the 64-byte records of one chunk fit the adapter's storage binding
//! size (128 MiB, 2M intersections, on lavapipe); the per-surfel sums continue from chunk to
//! chunk in tile order, so they are formed in the same order, and the result is bit-identical,
//! whatever the chunking. One chunk, the usual case, costs no extra read-back.
//!
//! Every step is deterministic: the same inputs give the same bits on the same device. The
//! results differ from the CPU's by float summation order over pixels (step 1) and by the
//! GPU's `exp`/`sqrt`/division rounding; see the test for the measured differences.

use crate::buffers::{read_back, storage_from, storage_zeroed, uniform_from};
use crate::composite::{ALPHA_PLANE, DEPTH_PLANE, DISTANCE_PLANE, NORMAL_PLANE};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::{camera_params, image_dims, CameraParams, GpuSurfels};
use crate::render::GpuFrame;
use crate::shader_constants::{
    ShaderConst, COMPOSITING, GRAD_LAYOUT, IMAGE_PLANES, SH_BASIS, TILING,
};
use crate::wgsl_types::{shader_struct, Vec4};
use splat::{RenderGrads, SurfelGrads, SH_COEFFS};

const WORKGROUP: u32 = 256;
/// Floats per intersection record and per summed surfel record.
const REC: usize = 16;
/// Floats per surfel record of [`GpuSurfelGrads::grads`].
pub const GRAD_STRIDE: usize = 64;
/// Offset of each parameter group in a record of [`GpuSurfelGrads::grads`]: means, rotations,
/// log-scales, opacity logit, SH (the order of [`crate::model::GROUPS`]).
pub const GRAD_OFFSETS: [usize; 5] = [0, 3, 7, 10, 16];
/// Offset of the mean2D gradient (x, y) in a record of [`GpuSurfelGrads::grads`].
pub const MEAN2D_AT: usize = 11;
/// Offset of the AbsGS accumulator (x, y) in a record of [`GpuSurfelGrads::grads`].
pub const MEAN2D_ABS_AT: usize = 13;

pub(crate) static COMPOSITE_BACKWARD: KernelSpec = KernelSpec {
    label: "composite_backward",
    constants: &[
        &TILING,
        &COMPOSITING,
        &IMAGE_PLANES,
        &[ShaderConst::count("REC", REC)],
    ],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/composite_backward.wgsl")
    ),
    entry_points: &["composite_backward"],
    bindings: &[
        Binding::uniform::<CompositeParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static SURFEL_REDUCE: KernelSpec = KernelSpec {
    label: "surfel_reduce",
    constants: &[&[
        ShaderConst::count("REC", REC),
        ShaderConst::u32("WG", WORKGROUP),
    ]],
    source: include_str!("shaders/surfel_reduce.wgsl"),
    entry_points: &["reduce"],
    bindings: &[
        Binding::uniform::<ReduceParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static PROJECT_BACKWARD: KernelSpec = KernelSpec {
    label: "project_backward",
    constants: &[
        &TILING,
        &SH_BASIS,
        &GRAD_LAYOUT,
        &[
            ShaderConst::count("REC", REC),
            ShaderConst::u32("WG", WORKGROUP),
        ],
    ],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/sh_eval.wgsl"),
        include_str!("shaders/camera.wgsl"),
        include_str!("shaders/project_backward.wgsl")
    ),
    entry_points: &["project_backward"],
    bindings: &[
        Binding::uniform::<CameraParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct CompositeParams {
        background: Vec4,
        fx: f32,
        fy: f32,
        px: f32,
        py: f32,
        width: u32,
        height: u32,
        tiles_x: u32,
        tiles_y: u32,
        has_depth: u32,
        tile_begin: u32,
        tile_end: u32,
        isect_begin: u32,
    }
}

shader_struct! {
    pub(crate) struct ReduceParams {
        count: u32,
        isect_begin: u32,
        isect_end: u32,
    }
}

/// Parameter gradients of one backward pass, on the device.
#[derive(Debug)]
pub struct GpuSurfelGrads {
    /// 64 f32 per surfel: means 3 | rotations 4 | log-scales 3 | opacity logit 1 | mean2d 2 |
    /// mean2d_abs 2 | 0 | SH 48 (coefficient-major, as [`splat::Surfels::sh`]).
    pub grads: wgpu::Buffer,
    /// Number of surfels.
    pub count: usize,
}

impl GpuSurfelGrads {
    /// Reads the gradients back in `splat`'s type.
    pub fn read(&self, ctx: &GpuContext) -> Result<SurfelGrads<f32>, GpuError> {
        let raw: Vec<f32> = read_back(ctx, "surfel grads", &self.grads, GRAD_STRIDE * self.count)?;
        let mut g = SurfelGrads::zeros(self.count);
        let [means, rotations, log_scales, opacity, sh] = GRAD_OFFSETS;
        for (i, r) in raw.chunks_exact(GRAD_STRIDE).enumerate() {
            g.means[i] = std::array::from_fn(|k| r[means + k]);
            g.rotations[i] = std::array::from_fn(|k| r[rotations + k]);
            g.log_scales[i] = std::array::from_fn(|k| r[log_scales + k]);
            g.opacity_logits[i] = r[opacity];
            g.mean2d[i] = [r[MEAN2D_AT], r[MEAN2D_AT + 1]];
            g.mean2d_abs[i] = [r[MEAN2D_ABS_AT], r[MEAN2D_ABS_AT + 1]];
            for k in 0..SH_COEFFS {
                let c = sh + 3 * k;
                g.sh[i * SH_COEFFS + k] = [r[c], r[c + 1], r[c + 2]];
            }
        }
        Ok(g)
    }
}

/// Upstream gradients as one buffer of planes `[d_rgb 3n | d_alpha n | d_normal 3n |
/// d_distance n | d_depth n]` (zeros for an absent output), checking sizes as `splat` does.
fn upstream_planes(grads: &RenderGrads<'_, f32>, n: usize) -> Result<Vec<f32>, GpuError> {
    let mut planes = vec![0.0f32; UPSTREAM_PLANES * n];
    for (name, src, at, len) in [
        ("d_rgb", grads.d_rgb, 0, 3 * n),
        ("d_alpha", grads.d_alpha, ALPHA_PLANE * n, n),
        ("d_normal", grads.d_normal, NORMAL_PLANE * n, 3 * n),
        ("d_distance", grads.d_distance, DISTANCE_PLANE * n, n),
        ("d_depth", grads.d_depth, DEPTH_PLANE * n, n),
    ] {
        if src.is_empty() {
            continue;
        }
        if src.len() != len {
            return Err(GpuError::LengthMismatch {
                what: name,
                expected: len,
                got: src.len(),
            });
        }
        planes[at..at + len].copy_from_slice(src);
    }
    Ok(planes)
}

/// Backward of the forward render `frame` of `surfels`: parameter gradients given the gradients
/// of the outputs (an empty slice is no gradient, as [`splat::RenderGrads`]). Waits for the
/// device (the radix sort submits on its own).
pub fn render_backward(
    ctx: &GpuContext,
    surfels: &GpuSurfels,
    frame: &GpuFrame,
    grads: &RenderGrads<'_, f32>,
) -> Result<GpuSurfelGrads, GpuError> {
    let n_pix = frame.camera.width * frame.camera.height;
    let upstream = storage_from(ctx, "upstream grads", &upstream_planes(grads, n_pix)?)?;
    render_backward_device(ctx, surfels, frame, &upstream, !grads.d_depth.is_empty())
}

/// Floats of the upstream buffer of [`render_backward_device`] for an image of `pixels` pixels.
pub fn upstream_len(pixels: usize) -> usize {
    UPSTREAM_PLANES * pixels
}

/// Planes of the upstream gradient buffer: the render's, up to depth.
const UPSTREAM_PLANES: usize = DEPTH_PLANE + 1;

/// [`render_backward`] with the upstream gradients already on the device: `upstream` holds at
/// least [`upstream_len`] f32, the row-major planes `[d_rgb 3n | d_alpha n | d_normal 3n |
/// d_distance n | d_depth n]` (zeros for an output without a gradient), and `has_depth` says
/// whether the depth plane is a gradient (the plane depth's backward is skipped otherwise, as
/// an empty `d_depth` in `splat`). Nothing is read back.
pub fn render_backward_device(
    ctx: &GpuContext,
    surfels: &GpuSurfels,
    frame: &GpuFrame,
    upstream: &wgpu::Buffer,
    has_depth: bool,
) -> Result<GpuSurfelGrads, GpuError> {
    render_backward_chunked(
        ctx,
        surfels,
        frame,
        upstream,
        has_depth,
        max_chunk_records(ctx),
    )
}

/// The most intersection records one chunk may hold: the records buffer must fit one storage
/// binding (and one buffer).
fn max_chunk_records(ctx: &GpuContext) -> u32 {
    let bytes = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    u32::try_from(bytes / (REC as u64 * 4)).unwrap_or(u32::MAX)
}

/// A tile range `[tiles.0, tiles.1)` of the sorted list and its intersections
/// `[isects.0, isects.1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Chunk {
    tiles: (u32, u32),
    isects: (u32, u32),
}

/// Splits the tiles into consecutive ranges of at most `max_records` intersections each (a
/// range is at least one tile, so a single tile above the limit gets a chunk of its own; the
/// caller's buffer check rejects it if it exceeds the binding size). `isect_from_tile` has
/// `tiles + 1` entries.
fn plan_chunks(isect_from_tile: &[u32], max_records: u32) -> Vec<Chunk> {
    let tiles = isect_from_tile.len().saturating_sub(1);
    let mut chunks = Vec::new();
    let mut t0 = 0;
    while t0 < tiles {
        let j0 = isect_from_tile[t0];
        let mut t1 = t0 + 1;
        while t1 < tiles && isect_from_tile[t1 + 1] - j0 <= max_records {
            t1 += 1;
        }
        chunks.push(Chunk {
            tiles: (t0 as u32, t1 as u32),
            isects: (j0, isect_from_tile[t1]),
        });
        t0 = t1;
    }
    chunks
}

/// [`render_backward_device`] with the records of at most `max_records` intersections per
/// chunk (tests force small chunks; the result does not depend on the chunking).
pub(crate) fn render_backward_chunked(
    ctx: &GpuContext,
    surfels: &GpuSurfels,
    frame: &GpuFrame,
    upstream: &wgpu::Buffer,
    has_depth: bool,
    max_records: u32,
) -> Result<GpuSurfelGrads, GpuError> {
    let _span = tracing::trace_span!("gpu_render_backward", surfels = surfels.count).entered();
    let invalid = |reason: String| GpuError::Invalid {
        what: "render_backward",
        reason,
    };
    let cam = &frame.camera;
    let settings = &frame.settings;
    if surfels.count != frame.splats.count {
        return Err(invalid(format!(
            "{} surfels for a frame of {} splats",
            surfels.count, frame.splats.count
        )));
    }
    let [width, height, tiles_x, tiles_y] = image_dims(cam)?;
    let n_pix = cam.width * cam.height;
    let count = u32::try_from(surfels.count)
        .map_err(|_| invalid(format!("{} surfels exceed u32 indexing", surfels.count)))?;
    let total = frame.bins.total;
    let n_tiles = tiles_x * tiles_y;
    let surfel_groups = count.div_ceil(WORKGROUP);
    let out = GpuSurfelGrads {
        // Zeroed: culled surfels and the record's pad slot are never written, and later terms
        // add into the records.
        grads: storage_zeroed::<f32>(ctx, "surfel grads", GRAD_STRIDE * surfels.count)?,
        count: surfels.count,
    };
    if count == 0 {
        return Ok(out);
    }
    let need = upstream_len(n_pix);
    if (upstream.size() / 4) < need as u64 {
        return Err(GpuError::LengthMismatch {
            what: "upstream grads",
            expected: need,
            got: (upstream.size() / 4) as usize,
        });
    }
    // The common case, everything in one chunk, needs no read-back of the tile ranges.
    let chunks = if total <= max_records.max(1) {
        vec![Chunk {
            tiles: (0, n_tiles),
            isects: (0, total),
        }]
    } else {
        let ranges: Vec<u32> = read_back(
            ctx,
            "isect_from_tile",
            &frame.bins.isect_from_tile,
            n_tiles as usize + 1,
        )?;
        plan_chunks(&ranges, max_records.max(1))
    };
    let chunk_len = chunks
        .iter()
        .map(|c| c.isects.1 - c.isects.0)
        .max()
        .unwrap_or(0);
    // One records buffer for every chunk, cleared between chunks (the compositing backward
    // leaves the records of non-contributing intersections unwritten).
    let records = storage_zeroed::<f32>(ctx, "isect grads", REC * chunk_len as usize)?;
    // Running sums over the chunks, from zero.
    let summed = storage_zeroed::<f32>(ctx, "summed grads", REC * surfels.count)?;
    let composite = ctx.kernel(&COMPOSITE_BACKWARD)?;
    let reduce = ctx.kernel(&SURFEL_REDUCE)?;
    let bg = settings.background;
    // Per chunk its own uniforms and bind groups: all chunks go into one command buffer.
    let mut binds = Vec::with_capacity(chunks.len());
    for chunk in &chunks {
        let uniform = uniform_from(
            ctx,
            "composite_backward params",
            &CompositeParams {
                background: Vec4([bg[0], bg[1], bg[2], 0.0]),
                fx: cam.fx,
                fy: cam.fy,
                px: cam.px,
                py: cam.py,
                width,
                height,
                tiles_x,
                tiles_y,
                has_depth: u32::from(has_depth),
                tile_begin: chunk.tiles.0,
                tile_end: chunk.tiles.1,
                isect_begin: chunk.isects.0,
            },
        )?;
        let composite_bind = composite.bind(
            ctx,
            &[
                &uniform,
                &frame.splats.splats,
                &frame.bins.isect_from_tile,
                &frame.bins.surfel_from_isect,
                &frame.images.pixels,
                &frame.images.last,
                upstream,
                &records,
            ],
        )?;
        let reduce_uniform = uniform_from(
            ctx,
            "surfel_reduce params",
            &ReduceParams {
                count,
                isect_begin: chunk.isects.0,
                isect_end: chunk.isects.1,
            },
        )?;
        let reduce_bind = reduce.bind(
            ctx,
            &[
                &reduce_uniform,
                &frame.bins.tile_counts,
                &frame.bins.isect_offsets,
                &frame.bins.isect_from_slot,
                &records,
                &summed,
            ],
        )?;
        binds.push((composite_bind, reduce_bind));
    }
    let project = ctx.kernel(&PROJECT_BACKWARD)?;
    let cam_uniform = uniform_from(
        ctx,
        "project_backward params",
        &camera_params(cam, settings, count)?,
    )?;
    let project_bind = project.bind(
        ctx,
        &[
            &cam_uniform,
            &surfels.means,
            &surfels.rotations,
            &surfels.log_scales,
            &surfels.opacity_logits,
            &surfels.sh,
            &frame.splats.radii,
            &summed,
            &out.grads,
        ],
    )?;
    let mut encoder = ctx.encoder("render backward");
    for (k, (chunk, (composite_bind, reduce_bind))) in chunks.iter().zip(&binds).enumerate() {
        let used = k
            .checked_sub(1)
            .map_or(0, |p| u64::from(chunks[p].isects.1 - chunks[p].isects.0));
        if used > 0 {
            encoder.clear_buffer(&records, 0, Some(used * REC as u64 * 4));
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("backward chunk"),
            timestamp_writes: None,
        });
        // 1. Compositing backward of the chunk's tiles; 2. their records added to each
        // surfel's running sum (chunks in tile order: list order).
        let tiles = chunk.tiles.1 - chunk.tiles.0;
        dispatch(ctx, &mut pass, &composite, 0, composite_bind, tiles);
        dispatch(ctx, &mut pass, &reduce, 0, reduce_bind, surfel_groups);
    }
    {
        // 3. Projection backward per surfel.
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("project backward"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &project, 0, &project_bind, surfel_groups);
    }
    ctx.submit_and_wait("render backward", encoder)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render;
    use crate::test_scenes::{camera, random_surfels};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;
    use splat::{CameraF, RenderSettings, RenderState};

    /// Worst difference of each parameter group relative to the group's largest CPU magnitude.
    #[derive(Debug, Default)]
    struct GradDiff {
        means: f32,
        rotations: f32,
        log_scales: f32,
        opacity_logits: f32,
        sh: f32,
        mean2d: f32,
        mean2d_abs: f32,
    }

    fn rel(g: &[f32], c: &[f32]) -> f32 {
        assert_eq!(g.len(), c.len());
        assert!(g.iter().all(|v| v.is_finite()), "non-finite GPU gradient");
        let scale = c.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        if scale == 0.0 {
            // A group the upstream gradients do not reach (SH without an rgb gradient).
            assert!(
                g.iter().all(|&v| v == 0.0),
                "GPU gradient where the CPU has none"
            );
            return 0.0;
        }
        let worst = g
            .iter()
            .zip(c)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        worst / scale
    }

    fn compare(g: &SurfelGrads<f32>, c: &SurfelGrads<f32>) -> GradDiff {
        GradDiff {
            means: rel(g.means.as_flattened(), c.means.as_flattened()),
            rotations: rel(g.rotations.as_flattened(), c.rotations.as_flattened()),
            log_scales: rel(g.log_scales.as_flattened(), c.log_scales.as_flattened()),
            opacity_logits: rel(&g.opacity_logits, &c.opacity_logits),
            sh: rel(g.sh.as_flattened(), c.sh.as_flattened()),
            mean2d: rel(g.mean2d.as_flattened(), c.mean2d.as_flattened()),
            mean2d_abs: rel(g.mean2d_abs.as_flattened(), c.mean2d_abs.as_flattened()),
        }
    }

    fn settings(sh_degree: usize) -> RenderSettings {
        RenderSettings {
            background: [0.1, 0.2, 0.3],
            sh_degree,
            near: 0.2,
            dilation: 0.17, // Not 3DGS's 0.3, so a shader that ignored the uniform would fail.
            opacity_compensation: false,
        }
    }

    /// Random upstream gradients in [-1, 1] for every output; the depth gradient only where the
    /// CPU image is covered (alpha > 0.5), as training masks it: on empty pixels d depth / d D
    /// is -1e8 (see `splat::render`).
    struct Upstream {
        rgb: Vec<f32>,
        alpha: Vec<f32>,
        normal: Vec<f32>,
        distance: Vec<f32>,
        depth: Vec<f32>,
    }

    fn upstream(seed: u64, alpha: &[f32]) -> Upstream {
        let mut rng = SplitMix64::new(seed);
        let n = alpha.len();
        let mut v = |k: usize| (0..k).map(|_| rng.range_f32(-1.0, 1.0)).collect::<Vec<_>>();
        let (rgb, al, normal, distance, raw_depth) = (v(3 * n), v(n), v(3 * n), v(n), v(n));
        let depth = raw_depth
            .iter()
            .zip(alpha)
            .map(|(&d, &a)| if a > 0.5 { 0.1 * d } else { 0.0 })
            .collect();
        Upstream {
            rgb,
            alpha: al,
            normal,
            distance,
            depth,
        }
    }

    /// GPU and CPU backward of the same scene; returns the differences (and checks the GPU
    /// backward is bit-for-bit repeatable).
    fn run_case(
        ctx: &GpuContext,
        seed: u64,
        n: usize,
        w: u32,
        h: u32,
        settings: RenderSettings,
        which: [bool; 5],
    ) -> GradDiff {
        let surfels = random_surfels(seed, n);
        let camera = camera(w, h);
        let (degree, opacity_compensation) = (settings.sh_degree, settings.opacity_compensation);
        let mut state = RenderState::default();
        let cpu_out = splat::render(&surfels, &camera, &settings, &mut state).expect("cpu");
        let up = upstream(seed + 100, &cpu_out.alpha);
        let pick = |on: bool, v: &[f32]| if on { v.to_vec() } else { Vec::new() };
        let [a, b, c, d, e] = which;
        let (rgb, al, nor, dis, dep) = (
            pick(a, &up.rgb),
            pick(b, &up.alpha),
            pick(c, &up.normal),
            pick(d, &up.distance),
            pick(e, &up.depth),
        );
        let grads = RenderGrads {
            d_rgb: &rgb,
            d_alpha: &al,
            d_normal: &nor,
            d_distance: &dis,
            d_depth: &dep,
        };
        let cpu = splat::render_backward(&surfels, &camera, &settings, &mut state, &grads)
            .expect("cpu backward");
        let gs = GpuSurfels::upload(ctx, &surfels.params()).expect("surfels");
        let cam = CameraF::<f32>::new(&camera);
        let frame = render(ctx, &gs, &cam, &settings).expect("gpu render");
        // The forward state the backward starts from equals the CPU's (tile-major there).
        let t_final = frame.images.read_t_final(ctx).expect("t_final");
        let last = frame.images.read_last(ctx).expect("last");
        let tiles_x = (w as usize).div_ceil(splat::TILE);
        let (mut t_diff, mut last_diff) = (0.0f32, 0usize);
        for y in 0..h as usize {
            for x in 0..w as usize {
                let t = splat::tiles::tile_pixel_index(x, y, tiles_x);
                let p = y * w as usize + x;
                t_diff = t_diff.max((t_final[p] - state.t_final()[t]).abs());
                last_diff += usize::from(last[p] != state.last()[t]);
            }
        }
        let gpu_grads = render_backward(ctx, &gs, &frame, &grads).expect("gpu backward");
        let gpu = gpu_grads.read(ctx).expect("read");
        let again = render_backward(ctx, &gs, &frame, &grads)
            .expect("gpu backward")
            .read(ctx)
            .expect("read");
        assert_eq!(gpu, again, "the GPU backward is not deterministic");
        let diff = compare(&gpu, &cpu);
        eprintln!(
            "{n} surfels {w} x {h}, degree {degree}, grads {which:?}, compensation \
             {opacity_compensation} ({} intersections; \
             forward t_final {t_diff:e}, {last_diff} last differ): {diff:?}",
            frame.bins.total
        );
        assert!(t_diff < 1e-5 && last_diff * 1000 <= (w * h) as usize);
        diff
    }

    #[test]
    fn gpu_render_backward_matches_splat_render_backward() {
        let Some(ctx) = test_context() else { return };
        for (seed, n, w, h, degree, which, compensated) in [
            (31u64, 2000usize, 96u32, 80u32, 3usize, [true; 5], false),
            (32, 6000, 150, 101, 3, [true; 5], false),
            (
                33,
                3000,
                61,
                47,
                1,
                [true, false, true, false, false],
                false,
            ),
            (34, 3000, 64, 64, 0, [false, true, false, true, true], false),
            (35, 3000, 96, 80, 3, [true; 5], true),
        ] {
            let settings = RenderSettings {
                opacity_compensation: compensated,
                ..settings(degree)
            };
            let d = run_case(&ctx, seed, n, w, h, settings, which);
            // Relative to the group's largest gradient. The compositing terms are summed over
            // pixels in another order (measured <= 2e-6 on lavapipe for means, opacities, SH and
            // mean2D). Rotations and log-scales go through the conic -> covariance chain, whose
            // 1/det^2 terms amplify the forward's ulp-level differences on thin surfels seen
            // edge-on (the projection test allows 1e-4 on the conic): measured <= 5.4e-5.
            assert!(
                d.means < 2e-5 && d.opacity_logits < 2e-5 && d.sh < 2e-5,
                "{d:?}"
            );
            assert!(d.mean2d < 2e-5 && d.mean2d_abs < 2e-5, "{d:?}");
            assert!(d.rotations < 3e-4 && d.log_scales < 3e-4, "{d:?}");
        }
    }

    #[test]
    fn bad_backward_arguments_are_errors() {
        let Some(ctx) = test_context() else { return };
        let surfels = random_surfels(1, 10);
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("upload");
        let cam = CameraF::<f32>::new(&camera(32, 32));
        let frame = render(&ctx, &gs, &cam, &settings(3)).expect("render");
        let short = vec![0.0f32; 5];
        let grads = RenderGrads {
            d_rgb: &short,
            ..RenderGrads::default()
        };
        assert!(render_backward(&ctx, &gs, &frame, &grads).is_err());
        let other = GpuSurfels::upload(&ctx, &random_surfels(2, 11).params()).expect("upload");
        assert!(render_backward(&ctx, &other, &frame, &RenderGrads::default()).is_err());
    }

    #[test]
    fn chunk_plans_cover_the_tiles_in_order_within_the_limit() {
        let ranges = [0u32, 0, 3, 3, 10, 11, 11, 20];
        for max in [1u32, 2, 3, 5, 9, 10, 20, 100] {
            let chunks = plan_chunks(&ranges, max);
            let mut next = (0u32, 0u32);
            for c in &chunks {
                assert_eq!((c.tiles.0, c.isects.0), next, "max {max}: {chunks:?}");
                assert!(c.tiles.1 > c.tiles.0);
                assert_eq!(
                    c.isects,
                    (ranges[c.tiles.0 as usize], ranges[c.tiles.1 as usize])
                );
                // Over the limit only as a single tile.
                assert!(c.isects.1 - c.isects.0 <= max || c.tiles.1 - c.tiles.0 == 1);
                next = (c.tiles.1, c.isects.1);
            }
            assert_eq!(next, (7, 20), "max {max}");
        }
        assert!(plan_chunks(&[0], 4).is_empty());
    }

    #[test]
    fn chunked_backward_is_bit_identical_to_one_chunk() {
        let Some(ctx) = test_context() else { return };
        for (seed, n, w, h) in [(32u64, 6000usize, 150u32, 101u32), (35, 3000, 61, 47)] {
            let surfels = random_surfels(seed, n);
            let camera = camera(w, h);
            let cam = CameraF::<f32>::new(&camera);
            let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
            let frame = render(&ctx, &gs, &cam, &settings(3)).expect("gpu render");
            let alpha = vec![1.0f32; (w * h) as usize];
            let up = upstream(seed + 7, &alpha);
            let grads = RenderGrads {
                d_rgb: &up.rgb,
                d_alpha: &up.alpha,
                d_normal: &up.normal,
                d_distance: &up.distance,
                d_depth: &up.depth,
            };
            let planes = upstream_planes(&grads, (w * h) as usize).expect("planes");
            let upstream = storage_from(&ctx, "upstream", &planes).expect("upload");
            let run = |max: u32| {
                render_backward_chunked(&ctx, &gs, &frame, &upstream, true, max)
                    .expect("backward")
                    .read(&ctx)
                    .expect("read")
            };
            let whole = run(u32::MAX);
            let total = frame.bins.total;
            // Many chunks of a few tiles, chunks of one tile (the limit below every tile), and
            // about three chunks.
            for max in [total / 40, 1, total / 3] {
                assert_eq!(
                    run(max),
                    whole,
                    "{n} surfels, {total} intersections, max {max}"
                );
            }
            let default = render_backward(&ctx, &gs, &frame, &grads).expect("default");
            assert_eq!(whole, default.read(&ctx).expect("read"));
        }
    }

    /// A view with more intersection records than one storage binding holds (2M on lavapipe),
    /// which failed with `TooLarge` before the backward was chunked (`cargo test -p gpu
    /// --release -- --ignored backward_beyond_one_binding --nocapture`; slow on lavapipe).
    #[test]
    #[ignore = "large scene: a few seconds on lavapipe"]
    fn backward_beyond_one_binding() {
        let Some(ctx) = test_context() else { return };
        let mut surfels = random_surfels(9, 20_000);
        // Large, opaque surfels: many tiles each, and compositing stops early.
        for s in &mut surfels.log_scales {
            for v in s.iter_mut() {
                if *v > -4.0 {
                    *v += 1.6;
                }
            }
        }
        for o in &mut surfels.opacity_logits {
            *o += 3.0;
        }
        let (w, h) = (400u32, 400u32);
        let camera = camera(w, h);
        let settings = settings(3);
        let cam = CameraF::<f32>::new(&camera);
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
        let frame = render(&ctx, &gs, &cam, &settings).expect("gpu render");
        let limit = max_chunk_records(&ctx);
        eprintln!(
            "{} intersections, {limit} records per chunk",
            frame.bins.total
        );
        assert!(frame.bins.total > limit, "the scene fits one binding");
        let mut state = RenderState::default();
        let cpu_out = splat::render(&surfels, &camera, &settings, &mut state).expect("cpu");
        let up = upstream(77, &cpu_out.alpha);
        let grads = RenderGrads {
            d_rgb: &up.rgb,
            d_alpha: &up.alpha,
            ..RenderGrads::default()
        };
        let gpu = render_backward(&ctx, &gs, &frame, &grads)
            .expect("gpu backward")
            .read(&ctx)
            .expect("read");
        let cpu = splat::render_backward(&surfels, &camera, &settings, &mut state, &grads)
            .expect("cpu backward");
        let d = compare(&gpu, &cpu);
        eprintln!("{d:?}");
        assert!(
            d.means < 1e-4 && d.opacity_logits < 1e-4 && d.sh < 1e-4,
            "{d:?}"
        );
    }

    /// Wall time of each stage at the benchmark size (`cargo test -p gpu --release -- --ignored
    /// stage_timings --nocapture`): where a frame's time goes on the current adapter.
    #[test]
    #[ignore = "timing, not a check"]
    fn stage_timings() {
        use crate::bins::bin_splats;
        use crate::composite::composite;
        use crate::project::project;
        use std::time::Instant;
        let Some(ctx) = test_context() else { return };
        let surfels = random_surfels(5, 20_000);
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
        let cam = CameraF::<f32>::new(&camera(400, 400));
        let settings = settings(3);
        let d_rgb = vec![1e-3f32; 3 * 400 * 400];
        let grads = RenderGrads {
            d_rgb: &d_rgb,
            ..RenderGrads::default()
        };
        for round in 0..2 {
            let t = Instant::now();
            let splats = project(&ctx, &gs, &cam, &settings).expect("project");
            let t_project = t.elapsed();
            let t = Instant::now();
            let bins = bin_splats(&ctx, &splats, 400, 400).expect("bins");
            let t_bins = t.elapsed();
            let t = Instant::now();
            let images = composite(&ctx, &splats, &bins, &cam, &settings).expect("composite");
            let t_composite = t.elapsed();
            let frame = GpuFrame {
                splats,
                bins,
                images,
                camera: cam,
                settings,
            };
            let t = Instant::now();
            render_backward(&ctx, &gs, &frame, &grads).expect("backward");
            let t_backward = t.elapsed();
            eprintln!(
                "round {round}, {} intersections: project {t_project:?}, bins + sort \
                 {t_bins:?}, composite {t_composite:?}, backward {t_backward:?}",
                frame.bins.total
            );
        }
    }
}
