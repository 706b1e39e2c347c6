//! The 3D complex FFT of an `R^3` grid on the device: mixed-radix (4, 2, 3, 5) Stockham passes
//! along each axis (`shaders/fft_stockham.wgsl`), ping-ponging between two grid buffers. Only the
//! forward transform exists: the solve runs its inverse as `conj(fft(conj x))`, folding both
//! conjugates into the kernels around it.

use crate::buffers::{storage_from, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;

pub(crate) static FFT: KernelSpec = KernelSpec {
    label: "fft_stockham",
    constants: &[&[ShaderConst::u32("WG", WORKGROUP)]],
    source: include_str!("../shaders/fft_stockham.wgsl"),
    entry_points: &["fft_pass"],
    bindings: &[
        Binding::uniform::<PassParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

const WORKGROUP: u32 = 64;

/// The radices supported by the butterfly kernel (4 is two radix-2 stages in one pass).
pub const SUPPORTED_FACTORS: &str = "2, 3 and 5";

shader_struct! {
    pub(crate) struct PassParams {
        n: u32,
        radix: u32,
        ns: u32,
        stride: u32,
        lines: u32,
        count: u32,
        tw_step: u32,
        contiguous: u32,
    }
}

/// The pass radices of a length-`n` transform, or `None` if `n` has a prime factor above 5.
/// Radix 4 first because it halves the passes of the powers of two.
pub(crate) fn radices(n: usize) -> Option<Vec<u32>> {
    let mut rest = n;
    let mut out = Vec::new();
    for p in [4usize, 2, 3, 5] {
        while rest.is_multiple_of(p) {
            out.push(p as u32);
            rest /= p;
        }
    }
    (rest == 1 && n > 1).then_some(out)
}

/// One pass's uniform and workgroup count.
struct Pass {
    params: wgpu::Buffer,
    groups: u32,
}

/// The passes of a 3D transform of one resolution and their twiddle table; bind groups are made
/// per buffer pair with [`Fft3::bind`].
pub(crate) struct Fft3 {
    passes: Vec<Pass>,
    twiddle: wgpu::Buffer,
}

/// Bind groups of all passes of one 3D transform that starts in `x`; the result lands in `x` if
/// the number of passes is even, else in the other buffer.
pub(crate) struct FftBindings {
    groups: Vec<wgpu::BindGroup>,
    pub(crate) result_in_first: bool,
}

impl Fft3 {
    /// Passes for an `r^3` grid (the caller has checked `r` with [`radices`]).
    pub(crate) fn new(ctx: &GpuContext, r: usize, radices: &[u32]) -> Result<Self, GpuError> {
        let r32 = u32::try_from(r).map_err(|_| GpuError::Invalid {
            what: "fft",
            reason: format!("R = {r} exceeds u32"),
        })?;
        // exp(-2 pi i m / R) in f64, rounded once: f32 recurrences would lose ~log2(R) bits.
        let table: Vec<[f32; 2]> = (0..r)
            .map(|m| {
                let a = -2.0 * std::f64::consts::PI * m as f64 / r as f64;
                [a.cos() as f32, a.sin() as f32]
            })
            .collect();
        let twiddle = storage_from(ctx, "fft twiddles", &table)?;
        let lines = r32 * r32;
        let mut passes = Vec::new();
        // Axis 2 first (contiguous), then 1 and 0; any order gives the same transform.
        for stride in [1, r32, lines] {
            let mut ns = 1u32;
            for &p in radices {
                let count = lines * (r32 / p);
                let params = PassParams {
                    n: r32,
                    radix: p,
                    ns,
                    stride,
                    lines,
                    count,
                    tw_step: r32 / (ns * p),
                    contiguous: u32::from(stride == 1),
                };
                passes.push(Pass {
                    params: uniform_from(ctx, "fft pass", &params)?,
                    groups: count.div_ceil(WORKGROUP),
                });
                ns *= p;
            }
        }
        Ok(Self { passes, twiddle })
    }

    /// Bind groups for a transform of `x` using `y` as the ping-pong partner.
    pub(crate) fn bind(
        &self,
        ctx: &GpuContext,
        x: &wgpu::Buffer,
        y: &wgpu::Buffer,
    ) -> Result<FftBindings, GpuError> {
        let kernel = ctx.kernel(&FFT)?;
        let groups = self
            .passes
            .iter()
            .enumerate()
            .map(|(q, pass)| {
                let (src, dst) = if q % 2 == 0 { (x, y) } else { (y, x) };
                kernel.bind(ctx, &[&pass.params, &self.twiddle, src, dst])
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(FftBindings {
            groups,
            result_in_first: self.passes.len().is_multiple_of(2),
        })
    }

    /// Records the transform into `pass`.
    pub(crate) fn record(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        bindings: &FftBindings,
    ) -> Result<(), GpuError> {
        let kernel = ctx.kernel(&FFT)?;
        for (p, group) in self.passes.iter().zip(&bindings.groups) {
            dispatch(ctx, pass, &kernel, 0, group, p.groups);
        }
        Ok(())
    }
}
