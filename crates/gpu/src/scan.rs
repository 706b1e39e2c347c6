//! Exclusive prefix sum of u32 values on the GPU (three dispatches, see the shader), recorded
//! into a caller's compute pass so binning can count, scan and read back its total in one
//! submission. Sums are exact integers: the result equals the CPU's running sum as long as the
//! total fits in u32.

use crate::buffers::{storage_output, storage_zeroed, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, ComputeKernel, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use std::sync::Arc;

/// Values per block: one workgroup's share of the scan (its shader's `BLOCK`).
const BLOCK: u32 = 1024;

pub(crate) static SCAN: KernelSpec = KernelSpec {
    label: "scan",
    constants: &[&[ShaderConst::u32("BLOCK", BLOCK)]],
    source: include_str!("shaders/scan.wgsl"),
    entry_points: &["reduce_blocks", "scan_block_sums", "scan_blocks"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        len: u32,
        n_blocks: u32,
    }
}

/// A prepared scan of `len` values of `input` into `output`.
#[derive(Debug)]
pub struct Scan {
    kernel: Arc<ComputeKernel>,
    bind: wgpu::BindGroup,
    n_blocks: u32,
    /// Block offsets, then the total at index `n_blocks`.
    pub sums: wgpu::Buffer,
}

impl Scan {
    /// Prepares the scan (buffers must hold `len` u32 values).
    pub fn new(
        ctx: &GpuContext,
        input: &wgpu::Buffer,
        output: &wgpu::Buffer,
        len: usize,
    ) -> Result<Self, GpuError> {
        let n = u32::try_from(len)
            .ok()
            .filter(|_| (len as u64) * 4 <= input.size().min(output.size()))
            .ok_or_else(|| GpuError::Invalid {
                what: "scan",
                reason: format!("{len} values do not fit the given buffers or u32 indexing"),
            })?;
        let n_blocks = n.div_ceil(BLOCK);
        let kernel = ctx.kernel(&SCAN)?;
        // The kernels write every block sum and the total, but an empty input runs none of
        // them: its total is the zero-initialised word.
        let sums = if n_blocks == 0 {
            storage_zeroed::<u32>(ctx, "scan sums", 1)?
        } else {
            storage_output::<u32>(ctx, "scan sums", n_blocks as usize + 1)?
        };
        let uniform = uniform_from(ctx, "scan params", &Params { len: n, n_blocks })?;
        let bind = kernel.bind(ctx, &[&uniform, input, output, &sums])?;
        Ok(Self {
            kernel,
            bind,
            n_blocks,
            sums,
        })
    }

    /// Records the three dispatches (nothing for an empty input: `sums` stays `[0]`).
    pub fn record(&self, ctx: &GpuContext, pass: &mut wgpu::ComputePass<'_>) {
        if self.n_blocks == 0 {
            return;
        }
        dispatch(ctx, pass, &self.kernel, 0, &self.bind, self.n_blocks);
        dispatch(ctx, pass, &self.kernel, 1, &self.bind, 1);
        dispatch(ctx, pass, &self.kernel, 2, &self.bind, self.n_blocks);
    }

    /// Byte offset of the total in [`Scan::sums`].
    pub fn total_offset(&self) -> u64 {
        u64::from(self.n_blocks) * 4
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{read_back, storage_from};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    #[test]
    fn exclusive_scan_matches_the_running_sum() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(21);
        for &n in &[0usize, 1, 5, 1023, 1024, 1025, 4097, 300_001] {
            let vals: Vec<u32> = (0..n).map(|_| rng.next_u32() % 50).collect();
            let ib = storage_from(&ctx, "in", &vals).expect("in");
            let ob = storage_output::<u32>(&ctx, "out", n).expect("out");
            let scan = Scan::new(&ctx, &ib, &ob, n).expect("scan");
            let mut encoder = ctx.encoder("scan test");
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: None,
                    timestamp_writes: None,
                });
                scan.record(&ctx, &mut pass);
            }
            ctx.submit_and_wait("scan test", encoder).expect("submit");
            let got: Vec<u32> = read_back(&ctx, "out", &ob, n).expect("read");
            let sums: Vec<u32> =
                read_back(&ctx, "sums", &scan.sums, scan.n_blocks as usize + 1).expect("read");
            let mut run = 0u32;
            let want: Vec<u32> = vals
                .iter()
                .map(|&v| {
                    let r = run;
                    run += v;
                    r
                })
                .collect();
            assert_eq!(got, want, "n = {n}");
            assert_eq!(sums[scan.n_blocks as usize], run, "total, n = {n}");
        }
    }
}
