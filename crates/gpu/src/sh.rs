//! SH colour on the GPU: the view-dependent colour part of `splat`'s per-surfel projection
//! (`dir = normalise(mean - camera centre)`, `max(sh::eval(degree, dir, coeffs) + 0.5, 0)`),
//! for every surfel at once. The evaluation itself (`shaders/sh_eval.wgsl`) is shared with the
//! full projection in [`crate::project`].

use crate::buffers::uniform_from;
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::{ShaderConst, SH_BASIS};
use crate::wgsl_types::{shader_struct, Vec4};
use splat::sh::MAX_SH_DEGREE;
use splat::SH_COEFFS;

const WORKGROUP: u32 = 256;

pub(crate) static SH: KernelSpec = KernelSpec {
    label: "sh_colors",
    constants: &[&SH_BASIS, &[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/sh_eval.wgsl"),
        include_str!("shaders/sh.wgsl")
    ),
    entry_points: &["sh_colors"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        centre: Vec4,
        count: u32,
        degree: u32,
    }
}

/// Writes the clamped colour of each of `count` surfels seen from `centre` into `colors`
/// (3 f32 per surfel) from `means` (3 f32 per surfel) and `sh` (48 f32 per surfel).
pub fn sh_colors(
    ctx: &GpuContext,
    means: &wgpu::Buffer,
    sh: &wgpu::Buffer,
    colors: &wgpu::Buffer,
    count: usize,
    degree: u32,
    centre: [f32; 3],
) -> Result<(), GpuError> {
    let _span = tracing::trace_span!("gpu_sh_colors", count).entered();
    if degree as usize > MAX_SH_DEGREE {
        return Err(GpuError::Invalid {
            what: "sh colors",
            reason: format!("SH degree {degree} above {MAX_SH_DEGREE}"),
        });
    }
    if count == 0 {
        return Ok(());
    }
    let n = u32::try_from(count)
        .ok()
        .filter(|_| (count as u64) * (SH_COEFFS as u64) * 12 <= sh.size())
        .filter(|_| (count as u64) * 12 <= means.size().min(colors.size()))
        .ok_or_else(|| GpuError::Invalid {
            what: "sh colors",
            reason: format!("{count} surfels do not fit the given buffers"),
        })?;
    let kernel = ctx.kernel(&SH)?;
    let uniform = uniform_from(
        ctx,
        "sh params",
        &Params {
            centre: Vec4([centre[0], centre[1], centre[2], 0.0]),
            count: n,
            degree,
        },
    )?;
    let bind = kernel.bind(ctx, &[&uniform, means, sh, colors])?;
    let mut encoder = ctx.encoder("sh colors");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("sh colors"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, n.div_ceil(WORKGROUP));
    }
    ctx.submit_and_wait("sh colors", encoder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{read_back, storage_from, storage_zeroed};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn sh_colors_match_the_cpu_evaluation_at_every_degree() {
        let Some(ctx) = test_context() else { return };
        let n = 10_007;
        let mut rng = SplitMix64::new(3);
        let centre = [0.3f32, -1.2, -4.0];
        let means: Vec<[f32; 3]> = (0..n)
            .map(|_| [0, 1, 2].map(|_| rng.range_f32(-2.0, 2.0)))
            .collect();
        let sh: Vec<[f32; 3]> = (0..n * SH_COEFFS)
            .map(|_| [0, 1, 2].map(|_| rng.range_f32(-1.0, 1.0)))
            .collect();
        let mb = storage_from(&ctx, "means", &means).expect("means");
        let sb = storage_from(&ctx, "sh", &sh).expect("sh");
        let cb = storage_zeroed::<f32>(&ctx, "colors", 3 * n).expect("colors");
        for degree in 0..=MAX_SH_DEGREE {
            // Poison the output so an unwritten value fails the comparison.
            ctx.queue
                .write_buffer(&cb, 0, bytemuck::cast_slice(&vec![f32::NAN; 3 * n]));
            sh_colors(&ctx, &mb, &sb, &cb, n, degree as u32, centre).expect("sh colors");
            let got: Vec<[f32; 3]> = read_back(&ctx, "colors", &cb, n).expect("read");
            let mut worst = 0.0f32;
            for i in 0..n {
                // What splat's projection does for surfel i.
                let v = [0, 1, 2].map(|k| means[i][k] - centre[k]);
                let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                let dir = v.map(|c| c / len);
                let coeffs = &sh[i * SH_COEFFS..(i + 1) * SH_COEFFS];
                let raw = splat::sh::eval(degree, dir, coeffs);
                let want = raw.map(|c| (c + 0.5).max(0.0));
                for ch in 0..3 {
                    let err = (got[i][ch] - want[ch]).abs();
                    assert!(!err.is_nan(), "surfel {i} channel {ch}: {:?}", got[i]);
                    worst = worst.max(err);
                }
            }
            eprintln!("sh degree {degree}: max absolute colour error {worst:e}");
            assert!(worst < 1e-5, "degree {degree}: {worst:e}");
        }
        assert!(sh_colors(&ctx, &mb, &sb, &cb, n, 4, centre).is_err());
        assert!(sh_colors(&ctx, &mb, &sb, &cb, n + 1, 3, centre).is_err());
    }
}
