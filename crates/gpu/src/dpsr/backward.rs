//! The backward of the device Poisson solve (`mesh::dpsr::DpsrSolver::backward`): `dL/dphi` on
//! the grid -> `dL/dpoints` and `dL/dvectors` per point of the last forward.
//!
//! - Steps 4 and 3 (`shaders/dpsr_backward_grid.wgsl`): the closed form of the CPU, with
//!   fixed-order workgroup tree sums; the shift's adjoint spreads `gs / P` over the points'
//!   trilinear weights with the forward's fixed-point integer atomics (order-independent).
//! - Step 2: `m_d` is purely imaginary, so `conj(m_d) = -m_d` and the spectral operator's adjoint
//!   is its negative: the forward's own transforms and spectral kernel (with its Nyquist
//!   convention) run on `-dL/dr`, one channel at a time from one transform of it, no new FFT code.
//! - Step 1 (`shaders/dpsr_backward_points.wgsl`): per point, the trilinear sample of each
//!   channel's adjoint field and the weights' gradient; each point writes only its own outputs.
//!
//! The backward reuses the transform buffers that hold the forward's raw solve, so its first run
//! after a forward copies the unblended field out (`R^3` f32 more, allocated on first use; the
//! host variant adds another for the uploaded gradient); it can then run any number of times for
//! the same forward, and it leaves the field buffer alone.

use super::fft::FftBindings;
use super::{
    dpsr_error, GpuDpsr, SpectralParams, FIXED_POINT_RANGE, SPECTRAL, WG_HEADER, WORKGROUP,
};
use crate::buffers::{read_back, storage_output, uniform_bytes, uniform_for, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::wgsl_types::shader_struct;
use mesh::dpsr::{DpsrError, DpsrGrads};
use std::sync::atomic::Ordering;

pub(crate) static GRID: KernelSpec = KernelSpec {
    label: "dpsr_backward_grid",
    constants: &[&WG_HEADER],
    source: include_str!("../shaders/dpsr_backward_grid.wgsl"),
    entry_points: &[
        "save_field",
        "node_partials",
        "reduce_grads",
        "build_adjoint",
    ],
    bindings: &[
        Binding::uniform::<BackwardParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static POINTS: KernelSpec = KernelSpec {
    label: "dpsr_backward_points",
    constants: &[&WG_HEADER],
    source: include_str!("../shaders/dpsr_backward_points.wgsl"),
    entry_points: &["scatter_ones", "shift_grad", "sample_channel"],
    bindings: &[
        Binding::uniform::<BackwardParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// Entry points of [`GRID`] and [`POINTS`].
const SAVE_FIELD: usize = 0;
const NODE_PARTIALS: usize = 1;
const REDUCE_GRADS: usize = 2;
const BUILD_ADJOINT: usize = 3;
const SCATTER_ONES: usize = 0;
const SHIFT_GRAD: usize = 1;
const SAMPLE_CHANNEL: usize = 2;

shader_struct! {
    pub(crate) struct BackwardParams {
        res: u32,
        n_points: u32,
        has_prior: u32,
        n_nodes: u32,
        res_f: f32,
        n_partials: u32,
        channel: u32,
        scale: f32,
        inv_scale: f32,
    }
}

/// Per-point gradient buffers (3 packed f32 per point), grown with the point count.
struct GradBuffers {
    points: wgpu::Buffer,
    vectors: wgpu::Buffer,
    capacity: usize,
    /// Points of the backward that wrote them.
    count: usize,
}

/// What the backward allocates on its first run.
pub(super) struct BackwardState {
    /// `phi` before the prior blend, `(r - s) 0.5 / c`.
    unblended: wgpu::Buffer,
    partials: wgpu::Buffer,
    /// `(gc, gs / P, 0.5 / c, 2 c)`.
    stats: wgpu::Buffer,
    /// One per channel (the channel is the only difference).
    params: [wgpu::Buffer; 3],
    spectral_groups: Vec<wgpu::BindGroup>,
    /// The transform of `-dL/dr`: starts in `fft_input` and lands in `grid_b`, which the
    /// per-channel spectral multiplies and inverse transforms (`spec`, `grid_a`) leave alone.
    fft: FftBindings,
    fft_input: wgpu::Buffer,
    /// Host gradients of [`GpuDpsr::backward`], allocated on its first use.
    upload: Option<wgpu::Buffer>,
    grads: Option<GradBuffers>,
}

impl GpuDpsr {
    fn backward_state(&mut self, ctx: &GpuContext) -> Result<&mut BackwardState, GpuError> {
        if self.backward.is_none() {
            let n = self.res * self.res * self.res;
            let node_groups = n.div_ceil(WORKGROUP as usize);
            // The forward transform has as many passes as the inverse: an even count ends where
            // it starts.
            let (fft_input, partner) = if self.forward_fft.result_in_first {
                (&self.grid_b, &self.grid_a)
            } else {
                (&self.grid_a, &self.grid_b)
            };
            let fft = self.fft.bind(ctx, fft_input, partner)?;
            let fft_input = fft_input.clone();
            let spectral = ctx.kernel(&SPECTRAL)?;
            let spectral_groups = (0..3u32)
                .map(|d| {
                    let params = uniform_from(
                        ctx,
                        "dpsr backward spectral params",
                        &SpectralParams {
                            res: self.res as u32,
                            channel: d,
                            accumulate: 0,
                            n_nodes: n as u32,
                        },
                    )?;
                    spectral.bind(ctx, &[&params, &self.tables, &self.grid_b, &self.spec])
                })
                .collect::<Result<Vec<_>, _>>()?;
            self.backward = Some(BackwardState {
                unblended: storage_output::<f32>(ctx, "dpsr unblended field", n)?,
                partials: storage_output::<f32>(ctx, "dpsr backward partials", 2 * node_groups)?,
                stats: storage_output::<f32>(ctx, "dpsr backward stats", 4)?,
                // Written by each backward.
                params: [0, 1, 2]
                    .map(|_| uniform_for::<BackwardParams>(ctx, "dpsr backward params")),
                spectral_groups,
                fft,
                fft_input,
                upload: None,
                grads: None,
            });
        }
        self.backward.as_mut().ok_or_else(|| GpuError::Invalid {
            what: "dpsr backward",
            reason: "no backward state after allocation".into(),
        })
    }

    /// Gradients w.r.t. the points and vectors of the last successful forward, given `dL/dphi`
    /// (`R^3` values, layout `(i R + j) R + k`) for its field; as `DpsrSolver::backward`.
    pub fn backward(
        &mut self,
        ctx: &GpuContext,
        grad_phi: &[f32],
    ) -> Result<DpsrGrads<f32>, GpuError> {
        let n = self.res * self.res * self.res;
        if grad_phi.len() != n {
            return Err(GpuError::LengthMismatch {
                what: "dpsr field gradient",
                expected: n,
                got: grad_phi.len(),
            });
        }
        if self.saved.is_none() {
            return Err(dpsr_error(&DpsrError::NoForward));
        }
        let state = self.backward_state(ctx)?;
        let upload = match &state.upload {
            Some(u) => u.clone(),
            None => {
                let u = storage_output::<f32>(ctx, "dpsr field gradient", n)?;
                state.upload = Some(u.clone());
                u
            }
        };
        ctx.queue
            .write_buffer(&upload, 0, bytemuck::cast_slice(grad_phi));
        self.backward_device(ctx, &upload)?;
        self.read_grads(ctx)
    }

    /// [`Self::backward`] with `dL/dphi` in a device buffer (at least `R^3` f32), leaving the
    /// gradients in [`Self::grad_buffers`].
    pub fn backward_device(
        &mut self,
        ctx: &GpuContext,
        grad_phi: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_dpsr_backward").entered();
        if self.saved.is_none() {
            return Err(dpsr_error(&DpsrError::NoForward));
        }
        let r = self.res;
        let n = r * r * r;
        let bytes = (n * std::mem::size_of::<f32>()) as u64;
        if grad_phi.size() < bytes {
            return Err(GpuError::LengthMismatch {
                what: "dpsr field gradient",
                expected: n,
                got: (grad_phi.size() / 4) as usize,
            });
        }
        let raw_in_transform = self.raw_in_transform.load(Ordering::Relaxed);
        if !raw_in_transform && !self.unblended_saved {
            return Err(GpuError::Invalid {
                what: "dpsr backward",
                reason: "the last forward's solve is gone (overwritten by fft_only, or a backward \
                         failed since); run the forward again"
                    .into(),
            });
        }
        let count = self.point_count;
        self.backward_state(ctx)?;
        let Some(pb) = self.points.as_ref() else {
            return Err(dpsr_error(&DpsrError::NoForward));
        };
        let Some(state) = self.backward.as_mut() else {
            return Err(GpuError::Invalid {
                what: "dpsr backward",
                reason: "no backward state".into(),
            });
        };
        if state.grads.as_ref().is_none_or(|g| g.capacity < count) {
            let capacity = count.next_power_of_two();
            state.grads = Some(GradBuffers {
                points: storage_output::<f32>(ctx, "dpsr point gradients", 3 * capacity)?,
                vectors: storage_output::<f32>(ctx, "dpsr vector gradients", 3 * capacity)?,
                capacity,
                count,
            });
        }
        if let Some(g) = state.grads.as_mut() {
            g.count = count;
        }
        let state = &*state;
        let Some(grads) = state.grads.as_ref() else {
            return Err(GpuError::Invalid {
                what: "dpsr backward",
                reason: "no gradient buffers after allocation".into(),
            });
        };

        // Checked to fit u32 by `new` and the forward.
        let (r32, n32, count32) = (r as u32, n as u32, count as u32);
        let node_groups = n32.div_ceil(WORKGROUP);
        let point_groups = count32.div_ceil(WORKGROUP);
        // Every point adds at most 1 to a node, so the sum of a node stays below 2^30 + P / 2.
        let scale = FIXED_POINT_RANGE / count as f64;
        for (d, params) in state.params.iter().enumerate() {
            let p = BackwardParams {
                res: r32,
                n_points: count32,
                has_prior: u32::from(self.keep.is_some()),
                n_nodes: n32,
                res_f: r as f32,
                n_partials: node_groups,
                channel: d as u32,
                scale: scale as f32,
                inv_scale: (1.0 / scale) as f32,
            };
            ctx.queue.write_buffer(params, 0, &uniform_bytes(&p)?);
        }

        let grid = ctx.kernel(&GRID)?;
        let points = ctx.kernel(&POINTS)?;
        let spectral = ctx.kernel(&SPECTRAL)?;
        // The forward's raw solve and, later, each channel's adjoint field: where the inverse
        // transform leaves its result.
        let inverse_out = if self.inverse_fft.result_in_first {
            &self.spec
        } else {
            &self.grid_a
        };
        let keep = self.keep.as_ref().unwrap_or(&self.dummy_keep);
        let grid_group = |target: &wgpu::Buffer| {
            grid.bind(
                ctx,
                &[
                    &state.params[0],
                    grad_phi,
                    keep,
                    &self.stats,
                    &state.unblended,
                    &state.partials,
                    &state.stats,
                    &self.acc,
                    target,
                ],
            )
        };
        let save_group = grid_group(inverse_out)?;
        let build_group = grid_group(&state.fft_input)?;
        let point_groups_per_channel = state
            .params
            .iter()
            .map(|params| {
                points.bind(
                    ctx,
                    &[
                        params,
                        &pb.points,
                        &pb.vectors,
                        &state.unblended,
                        &state.stats,
                        &self.acc,
                        inverse_out,
                        &grads.points,
                        &grads.vectors,
                    ],
                )
            })
            .collect::<Result<Vec<_>, _>>()?;

        let mut encoder = ctx.encoder("dpsr backward");
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("dpsr backward"),
                timestamp_writes: None,
            });
            if raw_in_transform {
                dispatch(ctx, &mut pass, &grid, SAVE_FIELD, &save_group, node_groups);
            }
            dispatch(
                ctx,
                &mut pass,
                &grid,
                NODE_PARTIALS,
                &save_group,
                node_groups,
            );
            dispatch(ctx, &mut pass, &grid, REDUCE_GRADS, &save_group, 1);
            let first = &point_groups_per_channel[0];
            dispatch(ctx, &mut pass, &points, SCATTER_ONES, first, point_groups);
            dispatch(
                ctx,
                &mut pass,
                &grid,
                BUILD_ADJOINT,
                &build_group,
                node_groups,
            );
            dispatch(ctx, &mut pass, &points, SHIFT_GRAD, first, point_groups);
            self.fft.record(ctx, &mut pass, &state.fft)?;
            for (spectral_group, point_group) in
                state.spectral_groups.iter().zip(&point_groups_per_channel)
            {
                dispatch(ctx, &mut pass, &spectral, 0, spectral_group, node_groups);
                self.fft.record(ctx, &mut pass, &self.inverse_fft)?;
                dispatch(
                    ctx,
                    &mut pass,
                    &points,
                    SAMPLE_CHANNEL,
                    point_group,
                    point_groups,
                );
            }
        }
        // From here the transform buffers no longer hold the raw solve.
        self.raw_in_transform.store(false, Ordering::Relaxed);
        self.unblended_saved = false;
        ctx.submit_and_wait("dpsr backward", encoder)?;
        self.unblended_saved = true;
        Ok(())
    }

    /// The per-point gradient buffers of the last backward: `(dL/dpoints, dL/dvectors)`, 3
    /// packed f32 per point of its forward (the buffers may be longer).
    pub fn grad_buffers(&self) -> Option<(&wgpu::Buffer, &wgpu::Buffer)> {
        let grads = self.backward.as_ref()?.grads.as_ref()?;
        Some((&grads.points, &grads.vectors))
    }

    fn grad_count(&self) -> usize {
        self.backward
            .as_ref()
            .and_then(|b| b.grads.as_ref())
            .map_or(0, |g| g.count)
    }

    /// Reads the gradients of the last backward back.
    pub fn read_grads(&self, ctx: &GpuContext) -> Result<DpsrGrads<f32>, GpuError> {
        let Some((points, vectors)) = self.grad_buffers() else {
            return Err(GpuError::Invalid {
                what: "dpsr backward",
                reason: "no gradients: run a backward first".into(),
            });
        };
        let len = 3 * self.grad_count();
        let unpack = |v: Vec<f32>| -> Vec<[f32; 3]> {
            v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        };
        Ok(DpsrGrads {
            points: unpack(read_back(ctx, "dpsr point gradients", points, len)?),
            vectors: unpack(read_back(ctx, "dpsr vector gradients", vectors, len)?),
        })
    }
}

#[cfg(test)]
#[path = "backward_tests.rs"]
mod tests;
