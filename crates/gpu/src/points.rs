//! Stage 2's point sampling on the device: the weighted oriented points DPSR reads, sampled from
//! the surfels where they live ([`GpuSurfels`]), and the backward from the points' gradients to
//! the surfels. Twin of what `train::stage2::proxy::ProxyChain` does around the Poisson solve:
//!
//! - forward ([`GpuPointSampler::forward`]): opacity `sigmoid(logit)`, `mesh::points::sample_points`
//!   (kept surfels: opacity above `min_opacity` and a finite mean; [`SampleMode::Paper`] 5 points
//!   per surfel in the CPU's order centre, `+a, -a, +b, -b`, [`SampleMode::CentreOnly`] 1 point of
//!   weight `alpha / max alpha`) and `UnitCube::forward` of every position, as `ProxyChain::build`
//!   feeds `DpsrSolver::forward`;
//! - backward ([`GpuPointSampler::backward`]): `UnitCube::backward`, then
//!   `mesh::points::sample_points_backward`, then the sigmoid chain `g * alpha * (1 - alpha)` of
//!   `ProxyChain::backward`, added into the packed per-surfel gradients of the render backward
//!   ([`GRAD_STRIDE`] f32 per surfel, [`crate::backward::GRAD_OFFSETS`]: means, rotations,
//!   log-scales, opacity logit), so stage 2's proxy gradient and the photometric one meet in one
//!   buffer.
//!
//! How, and why:
//! - Compaction in the CPU's order: every surfel gets a point count (0, 1 or 5) and the
//!   exclusive prefix sum of the counts ([`Scan`]) gives the first point of each, so the kept
//!   surfels' points come in index order with no sort and the same surfel / offset lists as the
//!   CPU. The points of a surfel are contiguous, which is what makes the backward a per-surfel
//!   gather: each invocation sums its own points in the CPU's order and adds into its own
//!   record, deterministic without float atomics.
//! - `CentreOnly`'s max opacity is a (max, lowest index) tree reduction, exactly the CPU's
//!   sequential argmax in any order. Its backward cross term (every point depends on the argmax
//!   surfel through `1 / max`) is a fixed-order tree sum added to the argmax surfel only.
//! - A per-surfel record written once by the forward (unit quaternion and its norm, opacity,
//!   sign, normal axis, tangent scales, point count) is what the backward reads, so the backward
//!   differentiates exactly the forward's points even if the surfel buffers changed in between
//!   (an Adam step), as `ProxyChain::backward` requires ("surfels must be its inputs").
//! - Shaders stay within 8 storage bindings (WebGPU's default per stage), hence the record and
//!   one scratch buffer for the header and every reduction's partials.
//!
//! Against the CPU (see the tests, lavapipe): the same kept surfels, point order, surfel and
//! offset lists and argmax; unit-cube positions within 1.2e-7 (absolute), vectors within 1.2e-7
//! of the largest; surfel gradients within 4e-7 of each group's largest (means, rotations,
//! log-scales, opacity logit) against the CPU's f32, and as close to f64 as the CPU's f32 is
//! (2.4e-6 for CentreOnly's opacity logit, whose argmax entry sums every point's cross term).
//! The one deliberate departure: a surfel with a NaN opacity logit is skipped on both sides,
//! but `ProxyChain::backward`'s chain `0 * a (1 - a)` then gives it a NaN logit gradient, where
//! this backward adds nothing (skipped surfels' records are left bit for bit). And
//! `min_opacity` must be `>= 0` here: the CPU accepts any, but below 0 a kept opacity of 0 can
//! make the max 0, which `CentreOnly` divides by.
//!
//! Read-backs: [`GpuPointSampler::forward`] reads 32 bytes ([`PointStats`]: the point count,
//! the max opacity and its surfel, the per-channel `sum |v|` of the vectors and the number of
//! non-finite ones); [`GpuPointSampler::read_points`] reads the compacted points for the host.
//!
//! The next step: [`crate::dpsr::GpuDpsr::forward`] takes host points, so today a caller runs
//! `forward`, `read_points`, `GpuDpsr::forward(&points.positions, &points.vectors)`, the DPSR
//! backward ([`crate::dpsr::GpuDpsr::backward_device`]) and [`GpuPointSampler::backward`] with
//! [`crate::dpsr::GpuDpsr::grad_buffers`] (same point order, so no gather on the host). A
//! device-input DPSR entry (points and vectors as buffers, [`PointStats::point_count`] points)
//! is the next step: everything its host checks need is in [`PointStats`] (the count for
//! `EmptyPoints`, the per-channel `sum |v|` for the fixed-point scale, the non-finite count for
//! `NonFinite`; positions are inside the unit cube by construction).

use crate::backward::GRAD_STRIDE;
use crate::buffers::{check_len, read_back, storage_output, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::GpuSurfels;
use crate::scan::Scan;
use crate::shader_constants::{ShaderConst, GRAD_LAYOUT};
use crate::wgsl_types::shader_struct;
use mesh::points::{SampleMode, UnitCube, CLAMP};

pub use mesh::points::MIN_OPACITY;

const WORKGROUP: u32 = 256;
/// u32 words of a surfel's record (`REC` in `shaders/points_common.wgsl`, which lays it out).
const RECORD: usize = 16;
/// The words of the scratch header: max opacity of a kept surfel (f32 bits), its surfel
/// ([`NONE`] when none), the point total, CentreOnly's backward cross term (f32 bits), the
/// per-channel sums of `|vector|` (3 f32 bits) and the count of non-finite vectors; then
/// [`S_HEADER`] words in all.
const S_MAX: usize = 0;
const S_ARG: usize = 1;
const S_TOTAL: usize = 2;
const S_CROSS: usize = 3;
const S_SUMS: usize = 4;
const S_NON_FINITE: usize = 7;
const S_HEADER: usize = 8;
/// "No surfel": the argmax when nothing is kept.
const NONE: u32 = u32::MAX;
/// The `mode` of the uniform.
const MODE_PAPER: u32 = 0;
const MODE_CENTRE: u32 = 1;

/// The header of the three shaders (the backward's adds the packed gradient record).
static LAYOUT: [ShaderConst; 12] = [
    ShaderConst::u32("WG", WORKGROUP),
    ShaderConst::count("REC", RECORD),
    ShaderConst::count("S_MAX", S_MAX),
    ShaderConst::count("S_ARG", S_ARG),
    ShaderConst::count("S_TOTAL", S_TOTAL),
    ShaderConst::count("S_CROSS", S_CROSS),
    ShaderConst::count("S_SUMS", S_SUMS),
    ShaderConst::count("S_NON_FINITE", S_NON_FINITE),
    ShaderConst::count("S_HEADER", S_HEADER),
    ShaderConst::u32("NONE", NONE),
    ShaderConst::u32("MODE_PAPER", MODE_PAPER),
    ShaderConst::u32("MODE_CENTRE", MODE_CENTRE),
];

pub(crate) static CLASSIFY: KernelSpec = KernelSpec {
    label: "points_classify",
    constants: &[&LAYOUT],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/points_common.wgsl"),
        include_str!("shaders/points_classify.wgsl")
    ),
    entry_points: &["classify"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// Entry points of `shaders/points_emit.wgsl`, in [`EMIT`] order.
const FINISH_MAX: usize = 0;
const EMIT_POINTS: usize = 1;
const FINISH_SUMS: usize = 2;

pub(crate) static EMIT: KernelSpec = KernelSpec {
    label: "points_emit",
    constants: &[&LAYOUT],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/points_common.wgsl"),
        include_str!("shaders/points_emit.wgsl")
    ),
    entry_points: &["finish_max", "emit", "finish_sums"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// Entry points of `shaders/points_backward.wgsl`, in [`BACKWARD`] order.
const CROSS_PARTIALS: usize = 0;
const CROSS_FINISH: usize = 1;
const GATHER: usize = 2;

pub(crate) static BACKWARD: KernelSpec = KernelSpec {
    label: "points_backward",
    constants: &[&LAYOUT, &GRAD_LAYOUT],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/points_common.wgsl"),
        include_str!("shaders/points_backward.wgsl")
    ),
    entry_points: &["cross_partials", "cross_finish", "gather"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    /// The uniform of the three shaders (`Params` in `shaders/points_common.wgsl`).
    pub(crate) struct Params {
        count: u32,
        mode: u32,
        n_partials: u32,
        min_opacity: f32,
        clamp_lo: f32,
        clamp_hi: f32,
        cube_scale: f32,
        centre_x: f32,
        centre_y: f32,
        centre_z: f32,
    }
}

/// Points per kept surfel.
fn points_per_surfel(mode: SampleMode) -> usize {
    match mode {
        SampleMode::Paper => 5,
        SampleMode::CentreOnly => 1,
    }
}

/// What the forward leaves in its 32-byte header, read back by [`GpuPointSampler::forward`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointStats {
    /// Points sampled: 0 when no surfel is kept (then `ProxyChain::build` returns `Ok(false)`
    /// and DPSR must not run: it refuses empty input).
    pub point_count: usize,
    /// The largest opacity of a kept surfel (0 when none), in both modes.
    pub max_opacity: f32,
    /// Its surfel, the first on ties (`None` when no surfel is kept).
    pub argmax: Option<u32>,
    /// Per channel, the sum of `|vector|` over the points: what `GpuDpsr`'s host check computes
    /// (in f64) for its fixed-point scale. Here an f32 tree sum.
    pub vector_abs_sums: [f32; 3],
    /// Points whose vector is not finite (DPSR refuses them; 0 for finite surfels and signs).
    pub non_finite_vectors: u32,
}

/// The compacted points on the host, in the CPU's order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SampledPoints {
    /// Unit-cube positions (`UnitCube::forward` of the sampled positions), DPSR's input.
    pub positions: Vec<[f32; 3]>,
    /// `w sign n` per point, DPSR's input.
    pub vectors: Vec<[f32; 3]>,
    /// Surfel of each point (`OrientedPoints::surfel`).
    pub surfel: Vec<u32>,
    /// 0 the centre, 1..=4 the tangent offsets `(+a, -a, +b, -b)` (`OrientedPoints::offset`).
    pub offset: Vec<u8>,
}

/// Device state of the point sampling for a fixed surfel count, mode, threshold and cube, reused
/// across iterations (make a new one when densification changes the count). The point buffers
/// hold room for every surfel's points; the first [`PointStats::point_count`] are valid after a
/// forward.
#[derive(Debug)]
pub struct GpuPointSampler {
    mode: SampleMode,
    count: usize,
    capacity: usize,
    n_partials: u32,
    uniform: wgpu::Buffer,
    /// [`RECORD`] u32 per surfel (see `shaders/points_common.wgsl`).
    records: wgpu::Buffer,
    point_counts: wgpu::Buffer,
    /// u32 per surfel: index of its first point (exclusive scan of the point counts).
    pub first_point: wgpu::Buffer,
    /// Header (max, argmax, total, cross term, vector sums, non-finite count), then partials.
    scratch: wgpu::Buffer,
    scan: Scan,
    emit_bind: wgpu::BindGroup,
    /// 3 f32 per point: unit-cube positions.
    pub positions: wgpu::Buffer,
    /// 3 f32 per point: `w sign n`.
    pub vectors: wgpu::Buffer,
    /// u32 per point: its surfel.
    pub surfel_from_point: wgpu::Buffer,
    /// u32 per point: its offset (0 centre, 1..=4 tangent offsets).
    pub offset_of_point: wgpu::Buffer,
    /// The header of the last forward, once read back.
    stats: Option<PointStats>,
}

impl GpuPointSampler {
    /// Allocates the sampling of `count` surfels in `mode`, skipping opacities `<=
    /// min_opacity` ([`MIN_OPACITY`] in the method), normalising with `cube` (ProxyChain's).
    /// `min_opacity` must be finite and `>= 0` (so a kept opacity, hence the max, is positive:
    /// the CPU divides by it), the cube's centre finite and its half-size positive.
    pub fn new(
        ctx: &GpuContext,
        count: usize,
        mode: SampleMode,
        min_opacity: f64,
        cube: UnitCube,
    ) -> Result<Self, GpuError> {
        let invalid = |reason: String| GpuError::Invalid {
            what: "point sampling",
            reason,
        };
        if !(min_opacity.is_finite() && min_opacity >= 0.0) {
            return Err(invalid(format!(
                "min_opacity {min_opacity} (a finite value >= 0 is needed)"
            )));
        }
        // cst::<f32> of the CPU's f64 constants, so both sides compute with the same values.
        let cube_scale = (0.5 / cube.half) as f32;
        let centre = cube.centre.map(|c| c as f32);
        if !(cube_scale.is_finite() && cube_scale > 0.0 && centre.iter().all(|c| c.is_finite())) {
            return Err(invalid(format!("degenerate cube {cube:?}")));
        }
        // The packed gradients (GRAD_STRIDE f32 per surfel, the largest per-surfel array) and
        // the points (at most 5 x 3 f32 per surfel) are indexed in u32.
        let count32 = count
            .checked_mul(GRAD_STRIDE)
            .and_then(|v| u32::try_from(v).ok())
            .map(|_| count as u32)
            .ok_or_else(|| {
                invalid(format!(
                    "{count} surfels exceed u32 indexing of the packed gradients"
                ))
            })?;
        let capacity = points_per_surfel(mode) * count;
        let n_partials = count32.div_ceil(WORKGROUP);
        let params = Params {
            count: count32,
            mode: match mode {
                SampleMode::Paper => MODE_PAPER,
                SampleMode::CentreOnly => MODE_CENTRE,
            },
            n_partials,
            min_opacity: min_opacity as f32,
            clamp_lo: CLAMP as f32,
            clamp_hi: (1.0 - CLAMP) as f32,
            cube_scale,
            centre_x: centre[0],
            centre_y: centre[1],
            centre_z: centre[2],
        };
        let uniform = uniform_from(ctx, "points params", &params)?;
        let records = storage_output::<u32>(ctx, "points surfel records", RECORD * count)?;
        let point_counts = storage_output::<u32>(ctx, "points per surfel", count)?;
        let first_point = storage_output::<u32>(ctx, "points first point", count)?;
        // Header, then 2 (max), 4 (vector sums) and 1 (cross term) words per partial.
        let scratch =
            storage_output::<u32>(ctx, "points scratch", S_HEADER + 7 * n_partials as usize)?;
        let scan = Scan::new(ctx, &point_counts, &first_point, count)?;
        let positions = storage_output::<f32>(ctx, "points positions", 3 * capacity)?;
        let vectors = storage_output::<f32>(ctx, "points vectors", 3 * capacity)?;
        let surfel_from_point = storage_output::<u32>(ctx, "points surfel", capacity)?;
        let offset_of_point = storage_output::<u32>(ctx, "points offset", capacity)?;
        let emit = ctx.kernel(&EMIT)?;
        let emit_bind = emit.bind(
            ctx,
            &[
                &uniform,
                &records,
                &first_point,
                &scratch,
                &positions,
                &vectors,
                &surfel_from_point,
                &offset_of_point,
            ],
        )?;
        Ok(Self {
            mode,
            count,
            capacity,
            n_partials,
            uniform,
            records,
            point_counts,
            first_point,
            scratch,
            scan,
            emit_bind,
            positions,
            vectors,
            surfel_from_point,
            offset_of_point,
            stats: None,
        })
    }

    /// The sampling mode.
    pub fn mode(&self) -> SampleMode {
        self.mode
    }

    /// Surfels sampled.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Points the buffers hold room for (every surfel kept).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The header of the last forward, if it has been read back ([`Self::forward`] or
    /// [`Self::read_stats`]).
    pub fn stats(&self) -> Option<PointStats> {
        self.stats
    }

    /// Records the forward into `encoder` (two compute passes and a 4-byte copy) without reading
    /// anything back: `surfels` must hold [`Self::count`] surfels, `normal_signs` one f32 (+1 or
    /// -1) per surfel. Call [`Self::read_stats`] after submitting before [`Self::backward`] or
    /// [`Self::read_points`], which need the point count.
    pub fn encode_forward(
        &mut self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        surfels: &GpuSurfels,
        normal_signs: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let n = self.count;
        if surfels.count != n {
            return Err(GpuError::LengthMismatch {
                what: "point sampling surfels",
                expected: n,
                got: surfels.count,
            });
        }
        check_len("point sampling means", &surfels.means, 3 * n)?;
        check_len("point sampling rotations", &surfels.rotations, 4 * n)?;
        check_len("point sampling log-scales", &surfels.log_scales, 3 * n)?;
        check_len("point sampling opacity logits", &surfels.opacity_logits, n)?;
        check_len("point sampling normal signs", normal_signs, n)?;
        self.stats = None;
        let classify = ctx.kernel(&CLASSIFY)?;
        let emit = ctx.kernel(&EMIT)?;
        let bind = classify.bind(
            ctx,
            &[
                &self.uniform,
                &surfels.means,
                &surfels.rotations,
                &surfels.log_scales,
                &surfels.opacity_logits,
                normal_signs,
                &self.records,
                &self.point_counts,
                &self.scratch,
            ],
        )?;
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("points classify"),
                timestamp_writes: None,
            });
            dispatch(ctx, &mut pass, &classify, 0, &bind, self.n_partials);
            self.scan.record(ctx, &mut pass);
        }
        // The total into the header, so one read-back brings every statistic.
        encoder.copy_buffer_to_buffer(
            &self.scan.sums,
            self.scan.total_offset(),
            &self.scratch,
            (S_TOTAL * 4) as u64,
            4,
        );
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("points emit"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &emit, FINISH_MAX, &self.emit_bind, 1);
        dispatch(
            ctx,
            &mut pass,
            &emit,
            EMIT_POINTS,
            &self.emit_bind,
            self.n_partials,
        );
        dispatch(ctx, &mut pass, &emit, FINISH_SUMS, &self.emit_bind, 1);
        Ok(())
    }

    /// Reads the header of the last submitted forward (32 bytes) and keeps it for the backward.
    pub fn read_stats(&mut self, ctx: &GpuContext) -> Result<PointStats, GpuError> {
        let h: Vec<u32> = read_back(ctx, "points header", &self.scratch, S_HEADER)?;
        let point_count = h[S_TOTAL] as usize;
        if point_count > self.capacity {
            // Only a forward that was never submitted leaves garbage here.
            return Err(GpuError::Invalid {
                what: "point sampling",
                reason: format!(
                    "header says {point_count} points, room for {}: was the forward submitted?",
                    self.capacity
                ),
            });
        }
        let stats = PointStats {
            point_count,
            max_opacity: f32::from_bits(h[S_MAX]),
            argmax: (h[S_ARG] != NONE).then_some(h[S_ARG]),
            vector_abs_sums: [0, 1, 2].map(|c| f32::from_bits(h[S_SUMS + c])),
            non_finite_vectors: h[S_NON_FINITE],
        };
        self.stats = Some(stats);
        Ok(stats)
    }

    /// Samples the points of `surfels` ([`Self::encode_forward`], submitted) and reads the
    /// header back. Zero points (no surfel kept) is a valid, empty result.
    pub fn forward(
        &mut self,
        ctx: &GpuContext,
        surfels: &GpuSurfels,
        normal_signs: &wgpu::Buffer,
    ) -> Result<PointStats, GpuError> {
        let _span = tracing::trace_span!("gpu_sample_points", count = self.count).entered();
        let mut encoder = ctx.encoder("points forward");
        self.encode_forward(ctx, &mut encoder, surfels, normal_signs)?;
        ctx.submit_and_wait("points forward", encoder)?;
        self.read_stats(ctx)
    }

    /// The point count of the last forward, or an error if its header has not been read.
    fn point_count(&self, what: &'static str) -> Result<usize, GpuError> {
        self.stats
            .map(|s| s.point_count)
            .ok_or_else(|| GpuError::Invalid {
                what,
                reason: "no forward read back: run forward (or encode_forward, submit and \
                         read_stats) first"
                    .into(),
            })
    }

    /// Reads the points of the last forward back (empty when none was kept): the input of the
    /// host-side [`crate::dpsr::GpuDpsr::forward`]. Four read-backs of 32 bytes per point in all.
    pub fn read_points(&self, ctx: &GpuContext) -> Result<SampledPoints, GpuError> {
        let np = self.point_count("point sampling read")?;
        let triples = |v: Vec<f32>| -> Vec<[f32; 3]> {
            v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        };
        let offset: Vec<u32> = read_back(ctx, "points offset", &self.offset_of_point, np)?;
        Ok(SampledPoints {
            positions: triples(read_back(ctx, "points positions", &self.positions, 3 * np)?),
            vectors: triples(read_back(ctx, "points vectors", &self.vectors, 3 * np)?),
            surfel: read_back(ctx, "points surfel", &self.surfel_from_point, np)?,
            // Offsets are 0..=4 by construction.
            offset: offset.into_iter().map(|k| k as u8).collect(),
        })
    }

    /// Records the backward of the last forward into `encoder`: `grad_positions` and
    /// `grad_vectors` hold dL/d(unit-cube position) and dL/d(vector), 3 f32 per point of that
    /// forward (at least [`PointStats::point_count`] points, e.g.
    /// [`crate::dpsr::GpuDpsr::grad_buffers`]); the surfel gradients (means, unnormalised
    /// rotations, log-scales, opacity logits) are added into `grads`, packed records of
    /// [`GRAD_STRIDE`] f32 per surfel at [`crate::backward::GRAD_OFFSETS`] (e.g.
    /// [`crate::GpuSurfelGrads::grads`]). Skipped surfels and every other slot are left alone;
    /// zero points record nothing.
    pub fn encode_backward(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        grad_positions: &wgpu::Buffer,
        grad_vectors: &wgpu::Buffer,
        grads: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let np = self.point_count("point sampling backward")?;
        check_len("point sampling position gradients", grad_positions, 3 * np)?;
        check_len("point sampling vector gradients", grad_vectors, 3 * np)?;
        check_len(
            "point sampling packed grads",
            grads,
            GRAD_STRIDE * self.count,
        )?;
        if np == 0 {
            return Ok(());
        }
        let kernel = ctx.kernel(&BACKWARD)?;
        let bind = kernel.bind(
            ctx,
            &[
                &self.uniform,
                &self.records,
                &self.first_point,
                &self.positions,
                grad_positions,
                grad_vectors,
                &self.scratch,
                grads,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("points backward"),
            timestamp_writes: None,
        });
        if self.mode == SampleMode::CentreOnly {
            dispatch(
                ctx,
                &mut pass,
                &kernel,
                CROSS_PARTIALS,
                &bind,
                self.n_partials,
            );
            dispatch(ctx, &mut pass, &kernel, CROSS_FINISH, &bind, 1);
        }
        dispatch(ctx, &mut pass, &kernel, GATHER, &bind, self.n_partials);
        Ok(())
    }

    /// [`Self::encode_backward`], submitted, waiting for the device.
    pub fn backward(
        &self,
        ctx: &GpuContext,
        grad_positions: &wgpu::Buffer,
        grad_vectors: &wgpu::Buffer,
        grads: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span =
            tracing::trace_span!("gpu_sample_points_backward", count = self.count).entered();
        let mut encoder = ctx.encoder("points backward");
        self.encode_backward(ctx, &mut encoder, grad_positions, grad_vectors, grads)?;
        ctx.submit_and_wait("points backward", encoder)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{storage_from, storage_zeroed};
    use crate::dpsr::GpuDpsr;
    use crate::test_scenes::random_surfels;
    use crate::testing::test_context;
    use mesh::points::{sample_points, sample_points_backward, OrientedPoints, SurfelArrays};
    use scene::rng::SplitMix64;
    use splat::Surfels;

    const MODES: [SampleMode; 2] = [SampleMode::Paper, SampleMode::CentreOnly];

    /// Random surfels with every case the sampling treats apart: opacities below the threshold,
    /// NaN and -inf logits, NaN and infinite means, zero and NaN quaternions, tied smallest
    /// log-scales, two surfels tied at the largest opacity (the first is the argmax); random
    /// signs; and a cube around the central surfels only, so the wide ones hit the clamp.
    fn scene(seed: u64, n: usize) -> (Surfels, Vec<f32>, UnitCube) {
        let mut s = random_surfels(seed, n);
        for i in 0..n {
            match i % 37 {
                3 | 20 => s.opacity_logits[i] = -4.0,
                5 => s.means[i][1] = f32::NAN,
                11 => s.means[i][2] = f32::INFINITY,
                17 => s.log_scales[i][2] = s.log_scales[i][0],
                29 => s.log_scales[i][1] = s.log_scales[i][2],
                _ => {}
            }
        }
        s.opacity_logits[1] = f32::NAN;
        s.opacity_logits[8] = f32::NEG_INFINITY;
        s.rotations[2] = [0.0; 4];
        s.rotations[4] = [f32::NAN, 0.5, 0.5, 0.5];
        // Above every random logit (at most 4): the max opacity, tied.
        s.opacity_logits[6] = 6.0;
        s.opacity_logits[9] = 6.0;
        let mut rng = SplitMix64::new(seed ^ 0x00c0_ffee);
        let signs = (0..n)
            .map(|_| {
                if rng.next_u32().is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                }
            })
            .collect();
        let core: Vec<[f32; 3]> = s
            .means
            .iter()
            .copied()
            .filter(|m| m.iter().all(|x| x.abs() <= 1.2))
            .collect();
        let cube = UnitCube::around(&core).expect("cube");
        (s, signs, cube)
    }

    fn sigmoid32(x: f32) -> f32 {
        1.0 / (1.0 + (-x).exp())
    }

    fn sigmoid64(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    fn wide<const N: usize>(v: &[[f32; N]]) -> Vec<[f64; N]> {
        v.iter().map(|a| a.map(f64::from)).collect()
    }

    /// The CPU's f32 and f64 inputs of `sample_points` (opacities activated, as ProxyChain).
    struct Host {
        opacities32: Vec<f32>,
        means64: Vec<[f64; 3]>,
        rotations64: Vec<[f64; 4]>,
        log_scales64: Vec<[f64; 3]>,
        opacities64: Vec<f64>,
        signs64: Vec<f64>,
    }

    impl Host {
        fn new(s: &Surfels, signs: &[f32]) -> Self {
            Self {
                opacities32: s.opacity_logits.iter().map(|&x| sigmoid32(x)).collect(),
                means64: wide(&s.means),
                rotations64: wide(&s.rotations),
                log_scales64: wide(&s.log_scales),
                opacities64: s
                    .opacity_logits
                    .iter()
                    .map(|&x| sigmoid64(f64::from(x)))
                    .collect(),
                signs64: signs.iter().copied().map(f64::from).collect(),
            }
        }

        fn arrays32<'a>(&'a self, s: &'a Surfels, signs: &'a [f32]) -> SurfelArrays<'a, f32> {
            SurfelArrays {
                means: &s.means,
                rotations: &s.rotations,
                log_scales: &s.log_scales,
                opacities: &self.opacities32,
                normal_signs: signs,
            }
        }

        fn arrays64(&self) -> SurfelArrays<'_, f64> {
            SurfelArrays {
                means: &self.means64,
                rotations: &self.rotations64,
                log_scales: &self.log_scales64,
                opacities: &self.opacities64,
                normal_signs: &self.signs64,
            }
        }
    }

    /// A sampler whose point buffers and records are poisoned (NaN, `u32::MAX`), so a read of
    /// anything the forward did not write shows up.
    fn poisoned_sampler(
        ctx: &GpuContext,
        n: usize,
        mode: SampleMode,
        cube: UnitCube,
    ) -> GpuPointSampler {
        let sampler = GpuPointSampler::new(ctx, n, mode, MIN_OPACITY, cube).expect("sampler");
        let cap = sampler.capacity();
        let nan = vec![f32::NAN; 3 * cap];
        let ones = vec![u32::MAX; (RECORD * n).max(cap)];
        for (b, bytes) in [
            (&sampler.positions, bytemuck::cast_slice::<f32, u8>(&nan)),
            (&sampler.vectors, bytemuck::cast_slice(&nan)),
            (
                &sampler.surfel_from_point,
                bytemuck::cast_slice(&ones[..cap]),
            ),
            (&sampler.offset_of_point, bytemuck::cast_slice(&ones[..cap])),
            (&sampler.records, bytemuck::cast_slice(&ones[..RECORD * n])),
        ] {
            if !bytes.is_empty() {
                ctx.queue.write_buffer(b, 0, bytes);
            }
        }
        sampler
    }

    fn upload(ctx: &GpuContext, s: &Surfels, signs: &[f32]) -> (GpuSurfels, wgpu::Buffer) {
        (
            GpuSurfels::upload(ctx, &s.params()).expect("surfels"),
            storage_from(ctx, "signs", signs).expect("signs"),
        )
    }

    /// Max over `a` of `|a - b|` (f64).
    fn max_abs(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        assert!(a.iter().all(|x| x.is_finite()), "non-finite GPU values");
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (&x, &y)| m.max((f64::from(x) - y).abs()))
    }

    fn max_mag(b: &[f64]) -> f64 {
        b.iter().fold(0.0f64, |m, y| m.max(y.abs()))
    }

    fn widen_flat(v: &[f32]) -> Vec<f64> {
        v.iter().copied().map(f64::from).collect()
    }

    /// The CPU's argmax of `kept` (first strict improvement over 0).
    fn cpu_argmax(s: &Surfels, opacities: &[f32]) -> Option<u32> {
        let (mut max, mut arg) = (0.0f32, None);
        for (i, &a) in opacities.iter().enumerate() {
            if a > MIN_OPACITY as f32 && s.means[i].iter().all(|x| x.is_finite()) && a > max {
                max = a;
                arg = Some(i as u32);
            }
        }
        arg
    }

    #[test]
    fn forward_matches_sample_points_and_the_unit_cube() {
        let Some(ctx) = test_context() else { return };
        let n = 3001;
        let (s, signs, cube) = scene(7, n);
        let host = Host::new(&s, &signs);
        let (gs, gsigns) = upload(&ctx, &s, &signs);
        for mode in MODES {
            let cpu = sample_points(&host.arrays32(&s, &signs), mode, MIN_OPACITY as f32)
                .expect("cpu points");
            let cpu64 = sample_points(&host.arrays64(), mode, MIN_OPACITY).expect("f64 points");
            let unit32: Vec<[f32; 3]> = cpu.positions.iter().map(|&p| cube.forward(p)).collect();
            let unit64: Vec<[f64; 3]> = cpu64.positions.iter().map(|&p| cube.forward(p)).collect();

            let mut sampler = poisoned_sampler(&ctx, n, mode, cube);
            let stats = sampler.forward(&ctx, &gs, &gsigns).expect("forward");
            let got = sampler.read_points(&ctx).expect("read");
            assert_eq!(stats.point_count, cpu.positions.len(), "{mode:?}");
            assert_eq!(got.surfel, cpu.surfel, "{mode:?} surfels");
            assert_eq!(got.offset, cpu.offset, "{mode:?} offsets");
            assert_eq!(
                cpu.surfel, cpu64.surfel,
                "{mode:?}: f32 and f64 keep the same"
            );
            assert_eq!(stats.argmax, cpu_argmax(&s, &host.opacities32), "{mode:?}");
            assert_eq!(stats.argmax, Some(6), "the first of the tied maxima");
            assert_eq!(stats.non_finite_vectors, 0);

            let flat = |v: &[[f32; 3]]| v.as_flattened().to_vec();
            let e_pos = max_abs(&flat(&got.positions), &widen_flat(&flat(&unit32)));
            let e_pos64 = max_abs(&flat(&got.positions), unit64.as_flattened());
            let cpu_vec = widen_flat(&flat(&cpu.vectors));
            let e_vec = max_abs(&flat(&got.vectors), &cpu_vec) / max_mag(&cpu_vec);
            let e_vec64 =
                max_abs(&flat(&got.vectors), cpu64.vectors.as_flattened()) / max_mag(&cpu_vec);
            let cpu_max = f64::from(host.opacities32[6]);
            let e_max = (f64::from(stats.max_opacity) - cpu_max).abs() / cpu_max;
            let sums64: [f64; 3] = [0, 1, 2].map(|d| {
                got.vectors
                    .iter()
                    .map(|v| f64::from(v[d].abs()))
                    .sum::<f64>()
            });
            let e_sums = (0..3).fold(0.0f64, |m, d| {
                m.max((f64::from(stats.vector_abs_sums[d]) - sums64[d]).abs() / sums64[d])
            });
            let clamped = unit32
                .as_flattened()
                .iter()
                .filter(|&&x| x <= 1e-6 || x >= (1.0 - 1e-6) as f32)
                .count();
            let differ = got
                .positions
                .as_flattened()
                .iter()
                .zip(unit32.as_flattened())
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();
            eprintln!(
                "points forward {mode:?}, {n} surfels -> {} points ({clamped} clamped \
                 coordinates): unit positions max abs err vs f32 {e_pos:.2e} ({differ} of {} \
                 differ in bits), vs f64 {e_pos64:.2e}; vectors (max abs err / max |v|) vs f32 \
                 {e_vec:.2e}, vs f64 {e_vec64:.2e}; max opacity rel err {e_max:.2e}; |v| sums \
                 rel err vs f64 {e_sums:.2e}",
                stats.point_count,
                3 * stats.point_count
            );
            assert!(clamped > 0, "the test cube should clamp some points");
            // Measured on lavapipe: positions 1.2e-7 (abs, in the unit cube), vectors 1.2e-7
            // (3.5e-7 vs f64), max opacity 0, |v| sums 1e-7 (Paper, 13280 points).
            assert!(e_pos < 5e-7, "{mode:?} positions {e_pos:.3e}");
            assert!(e_pos64 < 5e-7, "{mode:?} positions vs f64 {e_pos64:.3e}");
            assert!(e_vec < 1e-6, "{mode:?} vectors {e_vec:.3e}");
            assert!(e_vec64 < 2e-6, "{mode:?} vectors vs f64 {e_vec64:.3e}");
            assert!(e_max < 1e-6, "{mode:?} max opacity {e_max:.3e}");
            assert!(e_sums < 1e-6, "{mode:?} |v| sums {e_sums:.3e}");

            // Deterministic: a second forward gives the same bits.
            sampler.forward(&ctx, &gs, &gsigns).expect("forward");
            assert_eq!(sampler.read_points(&ctx).expect("read"), got);
        }
    }

    /// `points`' world positions' gradients from unit-cube ones (`UnitCube::backward`).
    fn cube_backward<T: Copy>(
        cube: &UnitCube,
        points: &OrientedPoints<T>,
        grad_unit: &[[T; 3]],
        back: impl Fn(&UnitCube, [T; 3], [T; 3]) -> [T; 3],
    ) -> Vec<[T; 3]> {
        points
            .positions
            .iter()
            .zip(grad_unit)
            .map(|(&x, &g)| back(cube, x, g))
            .collect()
    }

    /// The packed layout of `mesh::points::SurfelGrads` with logit gradients, f64: means,
    /// rotations, log-scales, opacity per surfel (11 values).
    fn packed_groups(
        means: &[[f64; 3]],
        rotations: &[[f64; 4]],
        log_scales: &[[f64; 3]],
        logits: &[f64],
    ) -> Vec<[f64; 11]> {
        (0..means.len())
            .map(|i| {
                let mut r = [0.0; 11];
                r[0..3].copy_from_slice(&means[i]);
                r[3..7].copy_from_slice(&rotations[i]);
                r[7..10].copy_from_slice(&log_scales[i]);
                r[10] = logits[i];
                r
            })
            .collect()
    }

    fn show(e: &[f64]) -> String {
        let parts: Vec<String> = e.iter().map(|x| format!("{x:.2e}")).collect();
        parts.join(", ")
    }

    /// The one place the device departs from ProxyChain on purpose: a surfel with a NaN logit is
    /// skipped (no points, zero sampling gradient), and ProxyChain's chain `0 * a (1 - a)` with
    /// `a = NaN` makes its logit gradient NaN, where the device adds nothing.
    fn nan_logits_get_nothing(want: &mut [[f64; 11]], logits: &[f32]) {
        for (w, l) in want.iter_mut().zip(logits) {
            if l.is_nan() {
                assert!(w[10].is_nan() && w[..10].iter().all(|&x| x == 0.0));
                w[10] = 0.0;
            }
        }
    }

    /// Per group (means, rotations, log-scales, opacity), max `|got - want|` / max `|want|`
    /// (the plain max `|got - want|` for a group that is zero, as CentreOnly's log-scales).
    fn group_errors(got: &[[f64; 11]], want: &[[f64; 11]]) -> [f64; 4] {
        let groups = [0..3, 3..7, 7..10, 10..11];
        groups.map(|r| {
            let (mut err, mut top) = (0.0f64, 0.0f64);
            for (g, w) in got.iter().zip(want) {
                for k in r.clone() {
                    assert!(g[k].is_finite() && w[k].is_finite(), "non-finite gradient");
                    err = err.max((g[k] - w[k]).abs());
                    top = top.max(w[k].abs());
                }
            }
            if top > 0.0 {
                err / top
            } else {
                err
            }
        })
    }

    #[test]
    fn backward_matches_sample_points_backward_and_the_logit_chain() {
        let Some(ctx) = test_context() else { return };
        let n = 2503;
        let (s, signs, cube) = scene(19, n);
        let host = Host::new(&s, &signs);
        let (gs, gsigns) = upload(&ctx, &s, &signs);
        let mut rng = SplitMix64::new(77);
        for mode in MODES {
            let cpu = sample_points(&host.arrays32(&s, &signs), mode, MIN_OPACITY as f32)
                .expect("cpu points");
            let cpu64 = sample_points(&host.arrays64(), mode, MIN_OPACITY).expect("f64 points");
            let np = cpu.positions.len();
            let grad_unit: Vec<[f32; 3]> = (0..np)
                .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
                .collect();
            let grad_vec: Vec<[f32; 3]> = (0..np)
                .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
                .collect();

            // The CPU chain of ProxyChain::backward, in f32 and in f64.
            let gp32 = cube_backward(&cube, &cpu, &grad_unit, |c, x, g| c.backward(x, g));
            let g32 = sample_points_backward(
                &host.arrays32(&s, &signs),
                mode,
                MIN_OPACITY as f32,
                &cpu,
                &gp32,
                &grad_vec,
            )
            .expect("cpu backward");
            let logit32: Vec<f64> = g32
                .opacities
                .iter()
                .zip(&host.opacities32)
                .map(|(&g, &a)| f64::from(g * a * (1.0 - a)))
                .collect();
            let mut want32 = packed_groups(
                &wide(&g32.means),
                &wide(&g32.rotations),
                &wide(&g32.log_scales),
                &logit32,
            );
            let (gu64, gv64) = (wide(&grad_unit), wide(&grad_vec));
            let gp64 = cube_backward(&cube, &cpu64, &gu64, |c, x, g| c.backward(x, g));
            let g64 =
                sample_points_backward(&host.arrays64(), mode, MIN_OPACITY, &cpu64, &gp64, &gv64)
                    .expect("f64 backward");
            let logit64: Vec<f64> = g64
                .opacities
                .iter()
                .zip(&host.opacities64)
                .map(|(&g, &a)| g * a * (1.0 - a))
                .collect();
            let mut want64 = packed_groups(&g64.means, &g64.rotations, &g64.log_scales, &logit64);
            nan_logits_get_nothing(&mut want32, &s.opacity_logits);
            nan_logits_get_nothing(&mut want64, &s.opacity_logits);

            // The device: a nonzero packed buffer (a render backward's output) at about the
            // gradients' size, and gradient buffers longer than the points with a NaN tail, as
            // GpuDpsr's are longer, which must not be read.
            let mut sampler = poisoned_sampler(&ctx, n, mode, cube);
            sampler.forward(&ctx, &gs, &gsigns).expect("forward");
            let start: Vec<f32> = (0..GRAD_STRIDE * n)
                .map(|_| rng.range_f32(-0.1, 0.1))
                .collect();
            let mut gu_flat = grad_unit.as_flattened().to_vec();
            let mut gv_flat = grad_vec.as_flattened().to_vec();
            gu_flat.extend([f32::NAN; 21]);
            gv_flat.extend([f32::NAN; 21]);
            let gub = storage_from(&ctx, "grad unit", &gu_flat).expect("upload");
            let gvb = storage_from(&ctx, "grad vectors", &gv_flat).expect("upload");
            let packed = storage_from(&ctx, "packed", &start).expect("upload");
            sampler
                .backward(&ctx, &gub, &gvb, &packed)
                .expect("backward");
            let after: Vec<f32> =
                read_back(&ctx, "packed", &packed, GRAD_STRIDE * n).expect("read");

            // Untouched: every slot past the opacity, and every slot of a skipped surfel.
            let mut kept = vec![false; n];
            for &i in &cpu.surfel {
                kept[i as usize] = true;
            }
            for (i, &k) in kept.iter().enumerate() {
                let from = if k { 11 } else { 0 };
                for j in from..GRAD_STRIDE {
                    let at = i * GRAD_STRIDE + j;
                    assert_eq!(
                        after[at].to_bits(),
                        start[at].to_bits(),
                        "{mode:?} surfel {i} slot {j}"
                    );
                }
            }
            // The added amounts against the CPU's f32 and f64 gradients, and the CPU's own f32
            // result against f64 (what f32 itself costs).
            let added: Vec<[f64; 11]> = (0..n)
                .map(|i| {
                    let at = i * GRAD_STRIDE;
                    std::array::from_fn(|k| f64::from(after[at + k]) - f64::from(start[at + k]))
                })
                .collect();
            let e32 = group_errors(&added, &want32);
            let e64 = group_errors(&added, &want64);
            let cpu_e64 = group_errors(&want32, &want64);
            // And the sum as stored, against the CPU's f32 addition into the same start.
            let summed32: Vec<[f64; 11]> = (0..n)
                .map(|i| {
                    let at = i * GRAD_STRIDE;
                    std::array::from_fn(|k| f64::from(start[at + k] + want32[i][k] as f32))
                })
                .collect();
            let stored: Vec<[f64; 11]> = (0..n)
                .map(|i| std::array::from_fn(|k| f64::from(after[i * GRAD_STRIDE + k])))
                .collect();
            let e_sum = group_errors(&stored, &summed32);
            eprintln!(
                "points backward {mode:?}, {n} surfels, {np} points: (max abs err / max |grad|) \
                 per group [means, rotations, log-scales, opacity logit]: vs f32 \
                 [{}], vs f64 [{}] (CPU f32 vs f64 [{}]); stored sums vs \
                 the CPU's f32 addition [{}]",
                show(&e32),
                show(&e64),
                show(&cpu_e64),
                show(&e_sum)
            );
            // Measured on lavapipe: at most 3.8e-7 vs f32 and 2.4e-6 vs f64 (CentreOnly's
            // opacity logit, whose argmax entry sums every point's cross term; the CPU's own f32
            // result is as far from f64).
            for (g, ((&a, &b), &c)) in e32.iter().zip(&e64).zip(&e_sum).enumerate() {
                assert!(a < 2e-6, "{mode:?} group {g} vs f32 {a:.3e}");
                assert!(b < 1e-5, "{mode:?} group {g} vs f64 {b:.3e}");
                assert!(c < 2e-6, "{mode:?} group {g} stored vs f32 sum {c:.3e}");
            }

            // Deterministic: the same start gives the same bits again.
            let again = storage_from(&ctx, "packed", &start).expect("upload");
            sampler
                .backward(&ctx, &gub, &gvb, &again)
                .expect("backward");
            let after2: Vec<f32> =
                read_back(&ctx, "packed", &again, GRAD_STRIDE * n).expect("read");
            assert!(after
                .iter()
                .zip(&after2)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn feeds_gpu_dpsr_and_takes_its_gradients() {
        let Some(ctx) = test_context() else { return };
        let n = 400;
        let r = 32;
        let (s, signs, cube) = scene(3, n);
        let host = Host::new(&s, &signs);
        let (gs, gsigns) = upload(&ctx, &s, &signs);
        let mut rng = SplitMix64::new(12);
        for mode in MODES {
            let mut sampler = GpuPointSampler::new(&ctx, n, mode, MIN_OPACITY, cube).expect("new");
            let stats = sampler.forward(&ctx, &gs, &gsigns).expect("forward");
            let pts = sampler.read_points(&ctx).expect("read");
            // The caller's sequence of a stage-2 iteration with today's host-input DPSR.
            let mut dpsr = GpuDpsr::new(&ctx, r, 2.0).expect("dpsr");
            dpsr.forward(&ctx, &pts.positions, &pts.vectors)
                .expect("dpsr forward");
            let grad_phi: Vec<f32> = (0..r * r * r).map(|_| rng.range_f32(-1.0, 1.0)).collect();
            let gpb = storage_from(&ctx, "grad phi", &grad_phi).expect("upload");
            dpsr.backward_device(&ctx, &gpb).expect("dpsr backward");
            let (gp, gv) = dpsr.grad_buffers().expect("dpsr grads");
            let packed = storage_zeroed::<f32>(&ctx, "packed", GRAD_STRIDE * n).expect("alloc");
            sampler.backward(&ctx, gp, gv, &packed).expect("backward");
            let after: Vec<f32> =
                read_back(&ctx, "packed", &packed, GRAD_STRIDE * n).expect("read");

            // The CPU's sampling backward from the same per-point gradients.
            let dg = dpsr.read_grads(&ctx).expect("read grads");
            assert_eq!(dg.points.len(), stats.point_count);
            let cpu = sample_points(&host.arrays32(&s, &signs), mode, MIN_OPACITY as f32)
                .expect("cpu points");
            let gp32 = cube_backward(&cube, &cpu, &dg.points, |c, x, g| c.backward(x, g));
            let g32 = sample_points_backward(
                &host.arrays32(&s, &signs),
                mode,
                MIN_OPACITY as f32,
                &cpu,
                &gp32,
                &dg.vectors,
            )
            .expect("cpu backward");
            let logits: Vec<f64> = g32
                .opacities
                .iter()
                .zip(&host.opacities32)
                .map(|(&g, &a)| f64::from(g * a * (1.0 - a)))
                .collect();
            let mut want = packed_groups(
                &wide(&g32.means),
                &wide(&g32.rotations),
                &wide(&g32.log_scales),
                &logits,
            );
            nan_logits_get_nothing(&mut want, &s.opacity_logits);
            let got: Vec<[f64; 11]> = (0..n)
                .map(|i| std::array::from_fn(|k| f64::from(after[i * GRAD_STRIDE + k])))
                .collect();
            let e = group_errors(&got, &want);
            let sums64: [f64; 3] = [0, 1, 2].map(|d| {
                pts.vectors
                    .iter()
                    .map(|v| f64::from(v[d].abs()))
                    .sum::<f64>()
            });
            eprintln!(
                "points -> GpuDpsr (R {r}) -> points backward, {mode:?}, {} points: per group \
                 vs the CPU sampling backward [{}]; |v| sums {:?} vs f64 {sums64:?}",
                stats.point_count,
                show(&e),
                stats.vector_abs_sums
            );
            // Measured on lavapipe: at most 1.8e-7.
            for (g, &a) in e.iter().enumerate() {
                assert!(a < 2e-6, "{mode:?} group {g} {a:.3e}");
            }
            let e_sums = (0..3).fold(0.0f64, |m, d| {
                m.max((f64::from(stats.vector_abs_sums[d]) - sums64[d]).abs() / sums64[d])
            });
            assert!(e_sums < 1e-6, "{mode:?} |v| sums {e_sums:.3e}");
        }
    }

    #[test]
    fn no_kept_surfel_gives_no_points() {
        let Some(ctx) = test_context() else { return };
        let n = 600;
        let (mut s, signs, cube) = scene(5, n);
        // Everything transparent, or with a non-finite mean.
        for (i, l) in s.opacity_logits.iter_mut().enumerate() {
            *l = if i % 2 == 0 { -10.0 } else { f32::NAN };
        }
        s.opacity_logits[7] = 3.0;
        s.means[7] = [f32::NAN, 0.0, 0.0];
        let host = Host::new(&s, &signs);
        let (gs, gsigns) = upload(&ctx, &s, &signs);
        let mut rng = SplitMix64::new(9);
        let start: Vec<f32> = (0..GRAD_STRIDE * n)
            .map(|_| rng.range_f32(-1.0, 1.0))
            .collect();
        for mode in MODES {
            let cpu = sample_points(&host.arrays32(&s, &signs), mode, MIN_OPACITY as f32)
                .expect("cpu points");
            assert!(cpu.positions.is_empty());
            let mut sampler = GpuPointSampler::new(&ctx, n, mode, MIN_OPACITY, cube).expect("new");
            let stats = sampler.forward(&ctx, &gs, &gsigns).expect("forward");
            assert_eq!(
                stats,
                PointStats {
                    point_count: 0,
                    max_opacity: 0.0,
                    argmax: None,
                    vector_abs_sums: [0.0; 3],
                    non_finite_vectors: 0,
                }
            );
            let pts = sampler.read_points(&ctx).expect("read");
            assert_eq!(pts, SampledPoints::default());
            // DPSR refuses the empty input (the caller skips it, as ProxyChain::build's
            // Ok(false)).
            let mut dpsr = GpuDpsr::new(&ctx, 16, 2.0).expect("dpsr");
            assert!(matches!(
                dpsr.forward(&ctx, &pts.positions, &pts.vectors),
                Err(GpuError::Invalid { .. })
            ));
            // The backward of zero points adds nothing (any gradient buffers will do).
            let packed = storage_from(&ctx, "packed", &start).expect("upload");
            let empty = storage_zeroed::<f32>(&ctx, "empty", 0).expect("alloc");
            sampler
                .backward(&ctx, &empty, &empty, &packed)
                .expect("backward");
            let after: Vec<f32> =
                read_back(&ctx, "packed", &packed, GRAD_STRIDE * n).expect("read");
            assert!(after
                .iter()
                .zip(&start)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }

        // Zero surfels: a valid, empty sampling.
        let none = Surfels::default();
        let (gs0, signs0) = upload(&ctx, &none, &[]);
        let mut sampler =
            GpuPointSampler::new(&ctx, 0, SampleMode::Paper, MIN_OPACITY, cube).expect("new");
        let stats = sampler.forward(&ctx, &gs0, &signs0).expect("forward");
        assert_eq!(stats.point_count, 0);
        assert_eq!(stats.argmax, None);
        assert_eq!(sampler.read_points(&ctx).expect("read").surfel.len(), 0);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let Some(ctx) = test_context() else { return };
        let n = 300;
        let (s, signs, cube) = scene(11, n);
        let (gs, gsigns) = upload(&ctx, &s, &signs);
        let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        let invalid = |r: Result<(), GpuError>| matches!(r, Err(GpuError::Invalid { .. }));

        // Construction.
        let mode = SampleMode::Paper;
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(invalid(
                GpuPointSampler::new(&ctx, n, mode, bad, cube).map(|_| ())
            ));
        }
        for bad in [
            UnitCube { half: 0.0, ..cube },
            UnitCube {
                centre: [f64::NAN, 0.0, 0.0],
                ..cube
            },
        ] {
            assert!(invalid(
                GpuPointSampler::new(&ctx, n, mode, MIN_OPACITY, bad).map(|_| ())
            ));
        }
        assert!(invalid(
            GpuPointSampler::new(&ctx, usize::MAX / 2, mode, MIN_OPACITY, cube).map(|_| ())
        ));

        let mut sampler = GpuPointSampler::new(&ctx, n, mode, MIN_OPACITY, cube).expect("new");
        let packed = storage_zeroed::<f32>(&ctx, "packed", GRAD_STRIDE * n).expect("alloc");
        let big = storage_zeroed::<f32>(&ctx, "big", 15 * n).expect("alloc");
        // Backward or read before a forward.
        assert!(invalid(sampler.backward(&ctx, &big, &big, &packed)));
        assert!(invalid(sampler.read_points(&ctx).map(|_| ())));

        // Surfels of another count, short signs.
        let fewer = {
            let mut t = s.clone();
            t.means.pop();
            t.rotations.pop();
            t.log_scales.pop();
            t.opacity_logits.pop();
            t.sh.truncate(t.sh.len() - splat::SH_COEFFS);
            GpuSurfels::upload(&ctx, &t.params()).expect("surfels")
        };
        assert!(length(sampler.forward(&ctx, &fewer, &gsigns).map(|_| ())));
        let short_signs = storage_from(&ctx, "signs", &signs[..n - 1]).expect("upload");
        assert!(length(sampler.forward(&ctx, &gs, &short_signs).map(|_| ())));

        // Short gradient buffers after a forward.
        let np = sampler
            .forward(&ctx, &gs, &gsigns)
            .expect("forward")
            .point_count;
        assert!(np > 0);
        let exact = storage_zeroed::<f32>(&ctx, "grads", 3 * np).expect("alloc");
        let short = storage_zeroed::<f32>(&ctx, "grads", 3 * np - 1).expect("alloc");
        let short_packed =
            storage_zeroed::<f32>(&ctx, "packed", GRAD_STRIDE * n - 1).expect("alloc");
        assert!(length(sampler.backward(&ctx, &short, &exact, &packed)));
        assert!(length(sampler.backward(&ctx, &exact, &short, &packed)));
        assert!(length(sampler.backward(
            &ctx,
            &exact,
            &exact,
            &short_packed
        )));
        sampler
            .backward(&ctx, &exact, &exact, &packed)
            .expect("exact lengths");

        // A forward recorded but not read back: the backward needs the count.
        let mut encoder = ctx.encoder("test");
        sampler
            .encode_forward(&ctx, &mut encoder, &gs, &gsigns)
            .expect("encode");
        ctx.submit_and_wait("test", encoder).expect("submit");
        assert!(invalid(sampler.backward(&ctx, &exact, &exact, &packed)));
        assert_eq!(
            sampler.read_stats(&ctx).expect("stats").point_count,
            np,
            "encode + read_stats = forward"
        );
        sampler
            .backward(&ctx, &exact, &exact, &packed)
            .expect("after read_stats");
    }
}
