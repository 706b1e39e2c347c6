//! Two small per-iteration terms of stage 2 on the device (`shaders/stage2_terms.wgsl`): the
//! mesh losses' surfel-side gradients added into the render backward's upstream buffer where
//! the render's alpha is at least 0.1 (`train::stage2::coevolution`'s masked add), and the
//! rotation freeze of the first stage-2 iterations (the rotation slots of the packed gradient
//! records zeroed, `CoEvolution::add_surfel_grads`).

use crate::backward::{upstream_len, GRAD_STRIDE};
use crate::buffers::{check_len, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::{ShaderConst, GRAD_LAYOUT};
use crate::wgsl_types::shader_struct;

const WORKGROUP: u32 = 256;

pub(crate) static STAGE2_TERMS: KernelSpec = KernelSpec {
    label: "stage2_terms",
    constants: &[&GRAD_LAYOUT, &[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/stage2_terms.wgsl")
    ),
    entry_points: &["masked_add", "zero_rotations"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        count: u32,
        alpha_at: u32,
        normal_at: u32,
        depth_at: u32,
        min_alpha: f32,
    }
}

fn u32_of(what: &'static str, v: usize) -> Result<u32, GpuError> {
    u32::try_from(v).map_err(|_| GpuError::Invalid {
        what,
        reason: format!("{v} exceeds u32 indexing"),
    })
}

/// Records `dst[normal, depth planes] += src[same]` at the pixels where the render's alpha
/// (`pixels`, a `GpuImages::pixels` buffer of `pixels_count` pixels) is at least `min_alpha`.
/// `src` and `dst` are upstream buffers in `crate::backward`'s layout.
pub fn encode_masked_add(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    pixels: &wgpu::Buffer,
    pixels_count: usize,
    src: &wgpu::Buffer,
    dst: &wgpu::Buffer,
    min_alpha: f32,
) -> Result<(), GpuError> {
    let n = pixels_count;
    check_len("masked add render", pixels, 4 * n)?;
    check_len("masked add source", src, upstream_len(n))?;
    check_len("masked add target", dst, upstream_len(n))?;
    let what = "masked add";
    let params = Params {
        count: u32_of(what, n)?,
        alpha_at: u32_of(what, 3 * n)?,
        normal_at: u32_of(what, 4 * n)?,
        depth_at: u32_of(what, 8 * n)?,
        min_alpha,
    };
    let kernel = ctx.kernel(&STAGE2_TERMS)?;
    let uniform = uniform_from(ctx, "masked add params", &params)?;
    let bind = kernel.bind(ctx, &[&uniform, pixels, src, dst])?;
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some("masked add"),
        timestamp_writes: None,
    });
    dispatch(
        ctx,
        &mut pass,
        &kernel,
        0,
        &bind,
        params.count.div_ceil(WORKGROUP),
    );
    Ok(())
}

/// Records the zeroing of the rotation slots of `count` packed gradient records in `grads`.
/// `dummy` is any storage buffer (the kernel's read bindings are unused here).
pub fn encode_zero_rotations(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    grads: &wgpu::Buffer,
    count: usize,
    dummy: &wgpu::Buffer,
) -> Result<(), GpuError> {
    check_len("rotation freeze grads", grads, GRAD_STRIDE * count)?;
    let params = Params {
        count: u32_of("rotation freeze", count)?,
        alpha_at: 0,
        normal_at: 0,
        depth_at: 0,
        min_alpha: 0.0,
    };
    if count == 0 {
        return Ok(());
    }
    let kernel = ctx.kernel(&STAGE2_TERMS)?;
    let uniform = uniform_from(ctx, "rotation freeze params", &params)?;
    let bind = kernel.bind(ctx, &[&uniform, dummy, dummy, grads])?;
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some("rotation freeze"),
        timestamp_writes: None,
    });
    dispatch(
        ctx,
        &mut pass,
        &kernel,
        1,
        &bind,
        params.count.div_ceil(WORKGROUP),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{read_back, storage_from};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn masked_add_and_rotation_freeze_match_the_cpu_rules() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(9);
        let n = 1000;
        let pixels: Vec<f32> = (0..10 * n).map(|_| rng.range_f32(0.0, 1.0)).collect();
        let len = upstream_len(n);
        let src: Vec<f32> = (0..len).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let dst0: Vec<f32> = (0..len).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let (pb, sb, db) = (
            storage_from(&ctx, "pixels", &pixels).expect("up"),
            storage_from(&ctx, "src", &src).expect("up"),
            storage_from(&ctx, "dst", &dst0).expect("up"),
        );
        let mut encoder = ctx.encoder("test");
        encode_masked_add(&ctx, &mut encoder, &pb, n, &sb, &db, 0.1).expect("encode");
        ctx.submit_and_wait("test", encoder).expect("run");
        let got: Vec<f32> = read_back(&ctx, "dst", &db, len).expect("read");
        let mut want = dst0.clone();
        for i in 0..n {
            if pixels[3 * n + i] >= 0.1 {
                want[8 * n + i] += src[8 * n + i];
                for c in 0..3 {
                    want[4 * n + 3 * i + c] += src[4 * n + 3 * i + c];
                }
            }
        }
        assert_eq!(got, want);
        assert!(encode_masked_add(&ctx, &mut ctx.encoder("x"), &pb, n + 1, &sb, &db, 0.1).is_err());

        let count = 300;
        let g0: Vec<f32> = (0..64 * count).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let gb = storage_from(&ctx, "grads", &g0).expect("up");
        let mut encoder = ctx.encoder("test");
        encode_zero_rotations(&ctx, &mut encoder, &gb, count, &pb).expect("encode");
        ctx.submit_and_wait("test", encoder).expect("run");
        let got: Vec<f32> = read_back(&ctx, "grads", &gb, 64 * count).expect("read");
        for (k, (a, b)) in got.iter().zip(&g0).enumerate() {
            let slot = k % 64;
            if (3..7).contains(&slot) {
                assert_eq!(*a, 0.0);
            } else {
                assert_eq!(a, b);
            }
        }
    }
}
