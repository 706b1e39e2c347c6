//! Stage 2's normal-orientation state on the device, twin of
//! `train::stage2::orientation::Orientation`: the per-surfel view accumulator that
//! `Orientation::accumulate` fills every iteration, and the normal signs the point sampling
//! reads (`crate::points`).
//!
//! Only the accumulation runs here ([`GpuOrientation::accumulate`]): it is the per-iteration
//! part and reads the forward's radii, which stay on the device. The refresh (every 100
//! iterations, a nearest-face query against the initial mesh) stays on the host: download the
//! accumulator, run `Orientation::refresh`, upload the new signs and the decayed accumulator.
//! The kernel repeats glam's `normalize_or_zero` operation for operation, so on a device with
//! correctly rounded `sqrt` and division the sums are the CPU's bit for bit (measured in the
//! tests).

use crate::buffers::{check_len, read_back, storage_from, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;

const WORKGROUP: u32 = 256;

pub(crate) static ACCUMULATE: KernelSpec = KernelSpec {
    label: "orientation_accumulate",
    constants: &[&[ShaderConst::u32("WG", WORKGROUP)]],
    source: include_str!("shaders/orientation_accumulate.wgsl"),
    entry_points: &["accumulate"],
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
        centre_x: f32,
        centre_y: f32,
        centre_z: f32,
    }
}

/// Fails unless a host slice has `count` rows.
fn check_rows(what: &'static str, got: usize, count: usize) -> Result<(), GpuError> {
    if got != count {
        return Err(GpuError::LengthMismatch {
            what,
            expected: count,
            got,
        });
    }
    Ok(())
}

/// The orientation state of a fixed number of surfels (upload a new one when densification
/// changes the count).
#[derive(Debug)]
pub struct GpuOrientation {
    /// Three f32 per surfel: the accumulated unit view directions (`Orientation::view_acc`).
    pub view_acc: wgpu::Buffer,
    /// One f32 per surfel, +1 or -1 (`Orientation::signs`), the point sampling's
    /// `normal_signs`.
    pub signs: wgpu::Buffer,
    /// Number of surfels.
    pub count: usize,
}

impl GpuOrientation {
    /// Uploads the state of `signs.len()` surfels; `view_acc` must have as many rows.
    pub fn upload(
        ctx: &GpuContext,
        signs: &[f32],
        view_acc: &[[f32; 3]],
    ) -> Result<Self, GpuError> {
        let count = signs.len();
        check_rows("orientation view accumulator", view_acc.len(), count)?;
        // Indices 3 i + 2 must fit the shader's u32.
        if count
            .checked_mul(3)
            .and_then(|n| u32::try_from(n).ok())
            .is_none()
        {
            return Err(GpuError::Invalid {
                what: "orientation",
                reason: format!("{count} surfels exceed u32 indexing"),
            });
        }
        Ok(Self {
            view_acc: storage_from(ctx, "orientation view accumulator", view_acc)?,
            signs: storage_from(ctx, "orientation normal signs", signs)?,
            count,
        })
    }

    /// Replaces the accumulator (e.g. after the host refresh decayed it).
    pub fn upload_view_acc(&self, ctx: &GpuContext, view_acc: &[[f32; 3]]) -> Result<(), GpuError> {
        check_rows("orientation view accumulator", view_acc.len(), self.count)?;
        if !view_acc.is_empty() {
            ctx.queue
                .write_buffer(&self.view_acc, 0, bytemuck::cast_slice(view_acc));
        }
        Ok(())
    }

    /// Replaces the normal signs (after a refresh).
    pub fn upload_signs(&self, ctx: &GpuContext, signs: &[f32]) -> Result<(), GpuError> {
        check_rows("orientation normal signs", signs.len(), self.count)?;
        if !signs.is_empty() {
            ctx.queue
                .write_buffer(&self.signs, 0, bytemuck::cast_slice(signs));
        }
        Ok(())
    }

    /// Reads the accumulator back.
    pub fn download_view_acc(&self, ctx: &GpuContext) -> Result<Vec<[f32; 3]>, GpuError> {
        read_back(
            ctx,
            "orientation view accumulator",
            &self.view_acc,
            self.count,
        )
    }

    /// Reads the signs back.
    pub fn download_signs(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(ctx, "orientation normal signs", &self.signs, self.count)
    }

    /// Records one view's accumulation into `encoder`: `means` three f32 per surfel
    /// ([`crate::project::GpuSurfels::means`]), `radii` the view's u32 radius per surfel
    /// ([`crate::project::GpuSplats::radii`], 0 when culled), `camera_centre` in world
    /// coordinates (rounded to f32 as `DVec3::as_vec3` rounds it).
    pub fn encode_accumulate(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        means: &wgpu::Buffer,
        radii: &wgpu::Buffer,
        camera_centre: [f64; 3],
    ) -> Result<(), GpuError> {
        check_len("orientation means", means, 3 * self.count)?;
        check_len("orientation radii", radii, self.count)?;
        if self.count == 0 {
            return Ok(());
        }
        // Fits: `upload` checked 3 count against u32.
        let count = self.count as u32;
        let [centre_x, centre_y, centre_z] = camera_centre.map(|c| c as f32);
        let params = Params {
            count,
            centre_x,
            centre_y,
            centre_z,
        };
        let kernel = ctx.kernel(&ACCUMULATE)?;
        // A fresh uniform per call, so views encoded before one submit keep their own centre.
        let uniform = uniform_from(ctx, "orientation params", &params)?;
        let bind = kernel.bind(ctx, &[&uniform, means, radii, &self.view_acc])?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("orientation accumulate"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, count.div_ceil(WORKGROUP));
        Ok(())
    }

    /// [`Self::encode_accumulate`], submitted, waiting for the device.
    pub fn accumulate(
        &self,
        ctx: &GpuContext,
        means: &wgpu::Buffer,
        radii: &wgpu::Buffer,
        camera_centre: [f64; 3],
    ) -> Result<(), GpuError> {
        let _span =
            tracing::trace_span!("gpu_orientation_accumulate", count = self.count).entered();
        let mut encoder = ctx.encoder("orientation accumulate");
        self.encode_accumulate(ctx, &mut encoder, means, radii, camera_centre)?;
        ctx.submit_and_wait("orientation accumulate", encoder)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::storage_zeroed;
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn uploads_and_lengths() {
        let Some(ctx) = test_context() else { return };
        let n = 300;
        let mut rng = SplitMix64::new(3);
        let acc: Vec<[f32; 3]> = (0..n)
            .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
            .collect();
        let signs = vec![1.0f32; n];
        let gpu = GpuOrientation::upload(&ctx, &signs, &acc).expect("upload");
        assert_eq!(gpu.count, n);
        assert_eq!(gpu.download_view_acc(&ctx).expect("download"), acc);
        let flipped: Vec<f32> = (0..n)
            .map(|i| if i % 3 == 0 { -1.0 } else { 1.0 })
            .collect();
        gpu.upload_signs(&ctx, &flipped).expect("signs");
        assert_eq!(gpu.download_signs(&ctx).expect("download"), flipped);
        let halved: Vec<[f32; 3]> = acc.iter().map(|a| a.map(|x| x * 0.5)).collect();
        gpu.upload_view_acc(&ctx, &halved).expect("acc");
        assert_eq!(gpu.download_view_acc(&ctx).expect("download"), halved);

        let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        assert!(length(gpu.upload_signs(&ctx, &flipped[1..])));
        assert!(length(gpu.upload_view_acc(&ctx, &halved[..n - 1])));
        assert!(matches!(
            GpuOrientation::upload(&ctx, &signs, &acc[1..]),
            Err(GpuError::LengthMismatch { .. })
        ));
        let means = storage_zeroed::<f32>(&ctx, "means", 3 * n).expect("alloc");
        let short_means = storage_zeroed::<f32>(&ctx, "means", 3 * n - 1).expect("alloc");
        let radii = storage_zeroed::<u32>(&ctx, "radii", n).expect("alloc");
        let short_radii = storage_zeroed::<u32>(&ctx, "radii", n - 1).expect("alloc");
        assert!(length(gpu.accumulate(&ctx, &short_means, &radii, [0.0; 3])));
        assert!(length(gpu.accumulate(&ctx, &means, &short_radii, [0.0; 3])));
        // All radii zero: nothing changes.
        gpu.accumulate(&ctx, &means, &radii, [1.0, 2.0, 3.0])
            .expect("accumulate");
        assert_eq!(gpu.download_view_acc(&ctx).expect("download"), halved);

        // Zero surfels: a valid, empty state.
        let empty = GpuOrientation::upload(&ctx, &[], &[]).expect("upload");
        empty
            .accumulate(&ctx, &means, &radii, [0.0; 3])
            .expect("accumulate");
        assert!(empty.download_view_acc(&ctx).expect("download").is_empty());
    }
}
