//! The differentiable Poisson solve (`mesh::dpsr::DpsrSolver`, forward and backward) on the
//! device: oriented points -> indicator-like field `phi` on an `R^3` periodic grid (layout
//! `(i R + j) R + k`), left in [`GpuDpsr::field_buffer`] for `isosurface::marching_cubes_device`.
//!
//! - Scatter (`shaders/dpsr_scatter.wgsl`): WGSL has no float atomics, so contributions are
//!   rounded to fixed point and summed with `atomicAdd` on `i32`. Integer sums do not depend on
//!   the order, so the grid is deterministic. The scale `2^30 / sum_p |v_p|` (per channel, on the
//!   host in f64) rules out overflow for up to 2^30 points; each contribution is off by at most
//!   `0.5 / scale`, so a node fed by `m` contributions is off by at most `m sum_p |v_p| / 2^31`.
//! - FFT ([`fft`]): a full complex Stockham FFT, radices 4, 2, 3 and 5, so `R` must be a product
//!   of 2, 3 and 5 (48, 64, 96, 128, 160 ...). The real grid goes in with imaginary part 0, which
//!   does twice the arithmetic of a real transform; simpler to get right for a first version.
//!   Twiddles come from f64. The inverse is run as a forward transform of the conjugate.
//! - Spectral multiply (`shaders/dpsr_spectral.wgsl`): the CPU's kernel, with the rfftn/irfftn
//!   Nyquist-bin convention mapped onto the full spectrum (see the shader header).
//! - Shift, scale and prior blend (`shaders/dpsr_normalise.wgsl`): fixed-order tree sums; shift
//!   and corner are read back (8 bytes) so a degenerate field is an error, as on the CPU.
//! - Backward (`dpsr/backward.rs`): `mesh::dpsr::DpsrSolver::backward`, per-point gradients left
//!   on the device ([`GpuDpsr::backward_device`]) or read back ([`GpuDpsr::backward`]).

pub(crate) mod backward;
pub(crate) mod fft;

use crate::buffers::{
    read_back, storage_from, storage_output, storage_zeroed, uniform_bytes, uniform_for,
    uniform_from,
};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use fft::{radices, Fft3, FftBindings, SUPPORTED_FACTORS};
use mesh::dpsr::DpsrError;
use std::sync::atomic::{AtomicBool, Ordering};

pub use fft::SUPPORTED_FACTORS as FFT_FACTORS;

const WORKGROUP: u32 = 256;
/// Fixed-point headroom: sums of `|q|` stay below `2^30 + points / 2`.
const FIXED_POINT_RANGE: f64 = (1u64 << 30) as f64;
/// Most points the fixed-point scatter accepts without possible overflow.
const MAX_POINTS: usize = 1 << 30;

/// The header of every DPSR shader but the spectral multiply's.
static WG_HEADER: [ShaderConst; 1] = [ShaderConst::u32("WG", WORKGROUP)];

pub(crate) static SCATTER: KernelSpec = KernelSpec {
    label: "dpsr_scatter",
    constants: &[&WG_HEADER],
    source: include_str!("shaders/dpsr_scatter.wgsl"),
    entry_points: &["scatter", "to_complex"],
    bindings: &[
        Binding::uniform::<ScatterParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static SPECTRAL: KernelSpec = KernelSpec {
    label: "dpsr_spectral",
    constants: &[
        &WG_HEADER,
        &[
            ShaderConst::f32("TAU", std::f64::consts::TAU as f32),
            ShaderConst::f32("LAPLACIAN_EPS", mesh::dpsr::LAPLACIAN_EPS as f32),
        ],
    ],
    source: include_str!("shaders/dpsr_spectral.wgsl"),
    entry_points: &["multiply"],
    bindings: &[
        Binding::uniform::<SpectralParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static NORMALISE: KernelSpec = KernelSpec {
    label: "dpsr_normalise",
    constants: &[&WG_HEADER],
    source: include_str!("shaders/dpsr_normalise.wgsl"),
    entry_points: &["sample_partials", "reduce_stats", "normalise"],
    bindings: &[
        Binding::uniform::<NormaliseParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageRead,
    ],
};

shader_struct! {
    pub(crate) struct ScatterParams {
        res: u32,
        n_points: u32,
        channel: u32,
        n_nodes: u32,
        scale: f32,
        inv_scale: f32,
        res_f: f32,
    }
}

shader_struct! {
    pub(crate) struct SpectralParams {
        res: u32,
        channel: u32,
        accumulate: u32,
        n_nodes: u32,
    }
}

shader_struct! {
    pub(crate) struct NormaliseParams {
        res: u32,
        n_points: u32,
        has_prior: u32,
        n_nodes: u32,
        res_f: f32,
        n_partials: u32,
    }
}

/// A CPU-side DPSR error as this crate's error (same message).
fn dpsr_error(e: &DpsrError) -> GpuError {
    GpuError::Invalid {
        what: "dpsr",
        reason: e.to_string(),
    }
}

/// Point buffers, grown when a forward brings more points.
struct PointBuffers {
    points: wgpu::Buffer,
    vectors: wgpu::Buffer,
    partials: wgpu::Buffer,
    capacity: usize,
}

/// A DPSR forward solver for one resolution with its grids on the device.
pub struct GpuDpsr {
    res: usize,
    sigma: f64,
    fft: Fft3,
    /// Scatter target and ping-pong partner of the forward transforms.
    grid_a: wgpu::Buffer,
    grid_b: wgpu::Buffer,
    /// Accumulated conjugate spectrum; the inverse transform runs in it (partner `grid_a`).
    spec: wgpu::Buffer,
    acc: wgpu::Buffer,
    phi: wgpu::Buffer,
    stats: wgpu::Buffer,
    keep: Option<wgpu::Buffer>,
    pending_keep: Option<Option<Vec<f32>>>,
    dummy_keep: wgpu::Buffer,
    scatter_params: [wgpu::Buffer; 3],
    normalise_params: wgpu::Buffer,
    forward_fft: FftBindings,
    inverse_fft: FftBindings,
    spectral_groups: Vec<wgpu::BindGroup>,
    points: Option<PointBuffers>,
    saved: Option<(f32, f32)>,
    /// Per-axis (signed frequency, Gaussian factor), shared with the backward's spectral step.
    tables: wgpu::Buffer,
    /// Points of the last successful forward.
    point_count: usize,
    /// Whether the transform buffers still hold the last forward's raw solve (an atomic so that
    /// [`Self::fft_only`], which overwrites it, can take `&self`).
    raw_in_transform: AtomicBool,
    /// Whether the backward state holds the last forward's unblended field.
    unblended_saved: bool,
    backward: Option<backward::BackwardState>,
}

impl std::fmt::Debug for GpuDpsr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuDpsr")
            .field("res", &self.res)
            .field("sigma", &self.sigma)
            .finish_non_exhaustive()
    }
}

impl GpuDpsr {
    /// A solver for an `res^3` grid with Gaussian filter `sigma`, checked as
    /// `mesh::dpsr::DpsrSolver::new` does, plus: `res` must be a product of 2, 3 and 5 (the FFT's
    /// radices) and the complex grid (`8 res^3` bytes) must fit one storage binding.
    pub fn new(ctx: &GpuContext, res: usize, sigma: f64) -> Result<Self, GpuError> {
        let _span = tracing::trace_span!("gpu_dpsr_new").entered();
        if !(4..=2048).contains(&res) {
            return Err(dpsr_error(&DpsrError::Resolution(res)));
        }
        if !(sigma.is_finite() && sigma >= 0.0) {
            return Err(dpsr_error(&DpsrError::Sigma(sigma)));
        }
        let Some(rad) = radices(res) else {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: format!(
                    "grid resolution R = {res} is not supported by the GPU FFT: R must be a \
                     product of the factors {SUPPORTED_FACTORS} (e.g. 48, 64, 96, 128, 160)"
                ),
            });
        };
        let n = res * res * res;
        let limit = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let bytes = (n as u64) * 8;
        if bytes > limit {
            return Err(GpuError::TooLarge {
                what: "dpsr complex grid",
                bytes,
                limit,
            });
        }
        let n32 = u32::try_from(n).map_err(|_| GpuError::TooLarge {
            what: "dpsr grid nodes",
            bytes,
            limit,
        })?;
        let fft = Fft3::new(ctx, res, &rad)?;
        let grid_a = storage_output::<[f32; 2]>(ctx, "dpsr grid a", n)?;
        let grid_b = storage_output::<[f32; 2]>(ctx, "dpsr grid b", n)?;
        let spec = storage_output::<[f32; 2]>(ctx, "dpsr spectrum", n)?;
        // Added into with atomics (and reset to 0 by each read).
        let acc = storage_zeroed::<i32>(ctx, "dpsr scatter accumulator", n)?;
        let phi = storage_output::<f32>(ctx, "dpsr field", n)?;
        let stats = storage_output::<f32>(ctx, "dpsr stats", 4)?;
        // Bound in place of the prior, never read.
        let dummy_keep = storage_zeroed::<f32>(ctx, "dpsr no prior", 1)?;

        // Per-axis (signed frequency, Gaussian factor), computed as the CPU's tables in f64.
        let signed = |i: usize| {
            if i <= (res - 1) / 2 {
                i as f64
            } else {
                i as f64 - res as f64
            }
        };
        let tables: Vec<[f32; 2]> = (0..res)
            .map(|i| {
                let k = signed(i);
                let g = (-0.5 * (sigma * 2.0 * k / res as f64).powi(2)).exp();
                [k as f32, g as f32]
            })
            .collect();
        let tables = storage_from(ctx, "dpsr frequency tables", &tables)?;

        let forward_fft = fft.bind(ctx, &grid_a, &grid_b)?;
        let inverse_fft = fft.bind(ctx, &spec, &grid_a)?;
        let spectrum = if forward_fft.result_in_first {
            &grid_a
        } else {
            &grid_b
        };
        let spectral = ctx.kernel(&SPECTRAL)?;
        let spectral_groups = (0..3u32)
            .map(|d| {
                let params = uniform_from(
                    ctx,
                    "dpsr spectral params",
                    &SpectralParams {
                        res: res as u32,
                        channel: d,
                        accumulate: u32::from(d > 0),
                        n_nodes: n32,
                    },
                )?;
                spectral.bind(ctx, &[&params, &tables, spectrum, &spec])
            })
            .collect::<Result<Vec<_>, _>>()?;
        // Written by each forward.
        let scatter_params =
            [0, 1, 2].map(|_| uniform_for::<ScatterParams>(ctx, "dpsr scatter params"));
        let normalise_params = uniform_for::<NormaliseParams>(ctx, "dpsr normalise params");
        Ok(Self {
            res,
            sigma,
            fft,
            grid_a,
            grid_b,
            spec,
            acc,
            phi,
            stats,
            keep: None,
            pending_keep: None,
            dummy_keep,
            scatter_params,
            normalise_params,
            forward_fft,
            inverse_fft,
            spectral_groups,
            points: None,
            saved: None,
            tables,
            point_count: 0,
            raw_in_transform: AtomicBool::new(false),
            unblended_saved: false,
            backward: None,
        })
    }

    /// Grid resolution R.
    pub fn res(&self) -> usize {
        self.res
    }

    /// The Gaussian filter width.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Sets (or clears) the surface-prior blend weights `keep` (`R^3` values, see
    /// `mesh::dpsr::prior::surface_prior_keep`); uploaded by the next forward.
    pub fn set_surface_prior(&mut self, keep: Option<Vec<f32>>) -> Result<(), GpuError> {
        if let Some(k) = &keep {
            let expected = self.res * self.res * self.res;
            if k.len() != expected {
                return Err(GpuError::LengthMismatch {
                    what: "dpsr surface prior",
                    expected,
                    got: k.len(),
                });
            }
        }
        self.pending_keep = Some(keep);
        Ok(())
    }

    /// Shift (mean of the raw solve at the points) and corner value before scaling, of the last
    /// successful forward (as `mesh::dpsr::DpsrSolver::shift_and_corner`).
    pub fn shift_and_corner(&self) -> Option<(f32, f32)> {
        self.saved
    }

    /// The device-resident field `phi` (`R^3` f32, layout `(i R + j) R + k`, blended with the
    /// prior if one is set). Valid after a successful [`Self::forward`].
    pub fn field_buffer(&self) -> &wgpu::Buffer {
        &self.phi
    }

    /// Reads the field back.
    pub fn read_field(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(ctx, "dpsr field", &self.phi, self.res * self.res * self.res)
    }

    /// Host checks mirroring `DpsrSolver::check`; returns the per-channel `sum |v|` in f64.
    fn check(points: &[[f32; 3]], vectors: &[[f32; 3]]) -> Result<[f64; 3], GpuError> {
        if points.is_empty() {
            return Err(dpsr_error(&DpsrError::EmptyPoints));
        }
        if vectors.len() != points.len() {
            return Err(GpuError::LengthMismatch {
                what: "dpsr vectors",
                expected: points.len(),
                got: vectors.len(),
            });
        }
        if points.len() > MAX_POINTS {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: format!(
                    "{} points exceed the fixed-point scatter's {MAX_POINTS}",
                    points.len()
                ),
            });
        }
        let mut sums = [0.0f64; 3];
        for (index, (p, v)) in points.iter().zip(vectors).enumerate() {
            if !p.iter().chain(v).all(|x| x.is_finite()) {
                return Err(dpsr_error(&DpsrError::NonFinite { index }));
            }
            if !p.iter().all(|&x| (0.0..=1.0).contains(&x)) {
                return Err(dpsr_error(&DpsrError::OutsideUnitCube { index }));
            }
            for d in 0..3 {
                sums[d] += f64::from(v[d].abs());
            }
        }
        Ok(sums)
    }

    /// Makes sure the point buffers hold `count` points.
    fn point_buffers(&mut self, ctx: &GpuContext, count: usize) -> Result<(), GpuError> {
        if self.points.as_ref().is_some_and(|p| p.capacity >= count) {
            return Ok(());
        }
        let capacity = count.next_power_of_two();
        self.points = Some(PointBuffers {
            points: storage_output::<f32>(ctx, "dpsr points", 3 * capacity)?,
            vectors: storage_output::<f32>(ctx, "dpsr vectors", 3 * capacity)?,
            partials: storage_output::<f32>(
                ctx,
                "dpsr shift partials",
                capacity.div_ceil(WORKGROUP as usize),
            )?,
            capacity,
        });
        Ok(())
    }

    /// Solves for the field of `points` (in `[0, 1]^3`) with vectors `w n`, leaving it in
    /// [`Self::field_buffer`]. Input errors are those of the CPU forward (empty, mismatched,
    /// non-finite, outside the unit cube, degenerate field). After an error the field buffer's
    /// contents are unspecified and [`Self::shift_and_corner`] is `None`.
    pub fn forward(
        &mut self,
        ctx: &GpuContext,
        points: &[[f32; 3]],
        vectors: &[[f32; 3]],
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_dpsr_forward").entered();
        self.saved = None;
        self.raw_in_transform.store(false, Ordering::Relaxed);
        self.unblended_saved = false;
        let sums = Self::check(points, vectors)?;
        // All-zero vectors give an all-zero raw solve, whose corner equals its mean.
        if sums.iter().all(|&s| s == 0.0) {
            return Err(dpsr_error(&DpsrError::Degenerate));
        }
        if let Some(keep) = self.pending_keep.take() {
            self.keep = match keep {
                Some(k) => Some(storage_from(ctx, "dpsr surface prior", &k)?),
                None => None,
            };
        }
        let count = points.len();
        self.point_buffers(ctx, count)?;
        let Some(pb) = self.points.as_ref() else {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: "no point buffers after allocation".into(),
            });
        };
        ctx.queue
            .write_buffer(&pb.points, 0, bytemuck::cast_slice(points));
        ctx.queue
            .write_buffer(&pb.vectors, 0, bytemuck::cast_slice(vectors));
        self.solve(ctx, count, sums)
    }

    /// [`Self::forward`] of `count` points already on the device (3 f32 each in `points` and
    /// `vectors`, e.g. `crate::points::GpuPointSampler`'s), with the per-channel `sum |v|` that
    /// scales the fixed-point scatter. The host checks of [`Self::forward`] cannot see device
    /// data: the points must be finite and inside the unit cube (the sampler guarantees the
    /// cube; its `non_finite_vectors` must be 0).
    pub fn forward_device(
        &mut self,
        ctx: &GpuContext,
        points: &wgpu::Buffer,
        vectors: &wgpu::Buffer,
        count: usize,
        abs_sums: [f64; 3],
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_dpsr_forward_device").entered();
        self.saved = None;
        self.raw_in_transform.store(false, Ordering::Relaxed);
        self.unblended_saved = false;
        if count == 0 {
            return Err(dpsr_error(&DpsrError::EmptyPoints));
        }
        if count > MAX_POINTS {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: format!("{count} points exceed the fixed-point scatter's {MAX_POINTS}"),
            });
        }
        let bytes = (3 * count * std::mem::size_of::<f32>()) as u64;
        for (what, b) in [
            ("dpsr device points", points),
            ("dpsr device vectors", vectors),
        ] {
            if b.size() < bytes {
                return Err(GpuError::LengthMismatch {
                    what,
                    expected: 3 * count,
                    got: (b.size() / 4) as usize,
                });
            }
        }
        if !abs_sums.iter().all(|s| s.is_finite() && *s >= 0.0) {
            return Err(dpsr_error(&DpsrError::NonFinite { index: 0 }));
        }
        if abs_sums.iter().all(|&s| s == 0.0) {
            return Err(dpsr_error(&DpsrError::Degenerate));
        }
        if let Some(keep) = self.pending_keep.take() {
            self.keep = match keep {
                Some(k) => Some(storage_from(ctx, "dpsr surface prior", &k)?),
                None => None,
            };
        }
        self.point_buffers(ctx, count)?;
        let Some(pb) = self.points.as_ref() else {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: "no point buffers after allocation".into(),
            });
        };
        let mut encoder = ctx.encoder("dpsr device points");
        encoder.copy_buffer_to_buffer(points, 0, &pb.points, 0, bytes);
        encoder.copy_buffer_to_buffer(vectors, 0, &pb.vectors, 0, bytes);
        ctx.queue.submit([encoder.finish()]);
        self.solve(ctx, count, abs_sums)
    }

    /// The solve of the `count` points in the point buffers (scatter, FFTs, spectral solve,
    /// normalisation), `sums` the per-channel `sum |v|`.
    fn solve(&mut self, ctx: &GpuContext, count: usize, sums: [f64; 3]) -> Result<(), GpuError> {
        let Some(pb) = self.points.as_ref() else {
            return Err(GpuError::Invalid {
                what: "dpsr",
                reason: "no point buffers".into(),
            });
        };
        let r = self.res;
        let n = r * r * r;
        // Both fit u32: checked in `new` and `check`.
        let (r32, n32, count32) = (r as u32, n as u32, count as u32);
        let res_f = r as f32;
        for (d, params) in self.scatter_params.iter().enumerate() {
            // A zero channel scatters nothing; any finite scale will do.
            let scale = if sums[d] > 0.0 {
                FIXED_POINT_RANGE / sums[d]
            } else {
                1.0
            };
            let p = ScatterParams {
                res: r32,
                n_points: count32,
                channel: d as u32,
                n_nodes: n32,
                scale: scale as f32,
                inv_scale: (1.0 / scale) as f32,
                res_f,
            };
            ctx.queue.write_buffer(params, 0, &uniform_bytes(&p)?);
        }
        let n_partials = count.div_ceil(WORKGROUP as usize) as u32;
        let np = NormaliseParams {
            res: r32,
            n_points: count32,
            has_prior: u32::from(self.keep.is_some()),
            n_nodes: n32,
            res_f,
            n_partials,
        };
        ctx.queue
            .write_buffer(&self.normalise_params, 0, &uniform_bytes(&np)?);

        let scatter = ctx.kernel(&SCATTER)?;
        let spectral = ctx.kernel(&SPECTRAL)?;
        let normalise = ctx.kernel(&NORMALISE)?;
        let scatter_groups = self
            .scatter_params
            .iter()
            .map(|params| {
                scatter.bind(
                    ctx,
                    &[params, &pb.points, &pb.vectors, &self.acc, &self.grid_a],
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let raw = if self.inverse_fft.result_in_first {
            &self.spec
        } else {
            &self.grid_a
        };
        let keep = self.keep.as_ref().unwrap_or(&self.dummy_keep);
        let normalise_group = normalise.bind(
            ctx,
            &[
                &self.normalise_params,
                &pb.points,
                raw,
                &pb.partials,
                &self.stats,
                &self.phi,
                keep,
            ],
        )?;

        let point_groups = count32.div_ceil(WORKGROUP);
        let node_groups = n32.div_ceil(WORKGROUP);
        let mut encoder = ctx.encoder("dpsr forward");
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("dpsr forward"),
                timestamp_writes: None,
            });
            // One channel at a time, as the CPU: the scatter target is reused.
            for (scatter_group, spectral_group) in scatter_groups.iter().zip(&self.spectral_groups)
            {
                dispatch(ctx, &mut pass, &scatter, 0, scatter_group, point_groups);
                dispatch(ctx, &mut pass, &scatter, 1, scatter_group, node_groups);
                self.fft.record(ctx, &mut pass, &self.forward_fft)?;
                dispatch(ctx, &mut pass, &spectral, 0, spectral_group, node_groups);
            }
            self.fft.record(ctx, &mut pass, &self.inverse_fft)?;
            dispatch(
                ctx,
                &mut pass,
                &normalise,
                0,
                &normalise_group,
                point_groups,
            );
            dispatch(ctx, &mut pass, &normalise, 1, &normalise_group, 1);
            dispatch(ctx, &mut pass, &normalise, 2, &normalise_group, node_groups);
        }
        ctx.submit_and_wait("dpsr forward", encoder)?;
        let stats = read_back::<f32>(ctx, "dpsr stats", &self.stats, 2)?;
        let (shift, corner) = (stats[0], stats[1]);
        if !(corner.is_finite() && corner != 0.0) {
            return Err(dpsr_error(&DpsrError::Degenerate));
        }
        self.saved = Some((shift, corner));
        self.point_count = count;
        self.raw_in_transform.store(true, Ordering::Relaxed);
        Ok(())
    }

    /// The 3D forward FFT alone of a complex `R^3` grid (`[re, im]` per node), unnormalised,
    /// numpy's sign convention; for tests and benchmarks. It overwrites the forward's raw solve,
    /// so a backward that has not yet run for the last forward fails afterwards.
    pub fn fft_only(&self, ctx: &GpuContext, data: &[[f32; 2]]) -> Result<Vec<[f32; 2]>, GpuError> {
        let n = self.res * self.res * self.res;
        if data.len() != n {
            return Err(GpuError::LengthMismatch {
                what: "dpsr fft input",
                expected: n,
                got: data.len(),
            });
        }
        self.raw_in_transform.store(false, Ordering::Relaxed);
        ctx.queue
            .write_buffer(&self.grid_a, 0, bytemuck::cast_slice(data));
        let mut encoder = ctx.encoder("dpsr fft");
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("dpsr fft"),
                timestamp_writes: None,
            });
            self.fft.record(ctx, &mut pass, &self.forward_fft)?;
        }
        ctx.submit_and_wait("dpsr fft", encoder)?;
        let out = if self.forward_fft.result_in_first {
            &self.grid_a
        } else {
            &self.grid_b
        };
        read_back(ctx, "dpsr fft output", out, n)
    }
}

#[cfg(test)]
mod tests;
