//! Compute pipelines from WGSL with an explicit bind group layout, and 1D dispatch over any
//! number of workgroups.
//!
//! The layout is spelled out in Rust (not derived by wgpu from the shader) so one bind group can
//! serve every entry point of a shader and a mismatch between Rust and WGSL fails loudly at
//! pipeline creation. Dispatches larger than the per-dimension limit (65535 workgroups) are split
//! over y; shaders rebuild the linear workgroup index as `wid.x + wid.y * nwg.x` and guard it.

use crate::context::GpuContext;
use crate::error::GpuError;
use crate::shader_constants::{header, ShaderConst};
use encase::ShaderSize;
use std::num::NonZeroU64;

/// How a shader binding is used, in `@binding` order starting at 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    /// A uniform of the given byte size ([`Binding::uniform`]), the layout's `min_binding_size`:
    /// wgpu then checks the shader's struct against it once, at pipeline creation, instead of
    /// the buffer size at every dispatch.
    Uniform(NonZeroU64),
    StorageRead,
    StorageReadWrite,
}

impl Binding {
    /// The uniform binding of `T`, the host twin of the shader's uniform struct.
    pub const fn uniform<T: ShaderSize>() -> Self {
        Self::Uniform(T::SHADER_SIZE)
    }
}

/// A shader, its entry points and its bindings (all in group 0).
#[derive(Debug)]
pub struct KernelSpec {
    /// Unique name: the cache key in [`GpuContext::kernel`] and the wgpu label.
    pub label: &'static str,
    /// The Rust constants the source uses, compiled in front of it as a WGSL header
    /// ([`crate::shader_constants`]).
    pub constants: &'static [&'static [ShaderConst]],
    /// The WGSL, without the constants header.
    pub source: &'static str,
    pub entry_points: &'static [&'static str],
    pub bindings: &'static [Binding],
}

impl KernelSpec {
    /// The WGSL that is compiled: the constants header, then the source.
    pub fn wgsl(&self) -> String {
        header(self.constants) + self.source
    }
}

/// A compiled shader: one pipeline per entry point, all sharing one bind group layout.
#[derive(Debug)]
pub struct ComputeKernel {
    pub label: &'static str,
    pub layout: wgpu::BindGroupLayout,
    pub pipelines: Vec<wgpu::ComputePipeline>,
    bindings: &'static [Binding],
}

impl ComputeKernel {
    /// Compiles `spec` inside a validation error scope, so a WGSL or layout error comes back
    /// as [`GpuError::Validation`].
    pub fn new(ctx: &GpuContext, spec: &KernelSpec) -> Result<Self, GpuError> {
        let _span = tracing::trace_span!("gpu_compile", kernel = spec.label).entered();
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(spec.label),
                source: wgpu::ShaderSource::Wgsl(spec.wgsl().into()),
            });
        let entries: Vec<wgpu::BindGroupLayoutEntry> = spec
            .bindings
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match *b {
                    Binding::Uniform(size) => buffer(wgpu::BufferBindingType::Uniform, Some(size)),
                    // Sized by the run (runtime-sized arrays): wgpu checks them per dispatch.
                    Binding::StorageRead => {
                        buffer(wgpu::BufferBindingType::Storage { read_only: true }, None)
                    }
                    Binding::StorageReadWrite => {
                        buffer(wgpu::BufferBindingType::Storage { read_only: false }, None)
                    }
                },
                count: None,
            })
            .collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(spec.label),
                entries: &entries,
            });
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(spec.label),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipelines = spec
            .entry_points
            .iter()
            .map(|entry| {
                ctx.device
                    .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some(entry),
                        layout: Some(&pipeline_layout),
                        module: &module,
                        entry_point: Some(entry),
                        compilation_options: wgpu::PipelineCompilationOptions::default(),
                        cache: None,
                    })
            })
            .collect();
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Validation {
                what: spec.label,
                message: e.to_string(),
            });
        }
        Ok(Self {
            label: spec.label,
            layout,
            pipelines,
            bindings: spec.bindings,
        })
    }

    /// A bind group with `buffers[i]` at binding `i` (all of each buffer).
    pub fn bind(
        &self,
        ctx: &GpuContext,
        buffers: &[&wgpu::Buffer],
    ) -> Result<wgpu::BindGroup, GpuError> {
        if buffers.len() != self.bindings.len() {
            return Err(GpuError::LengthMismatch {
                what: self.label,
                expected: self.bindings.len(),
                got: buffers.len(),
            });
        }
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        Ok(ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.label),
            layout: &self.layout,
            entries: &entries,
        }))
    }
}

fn buffer(ty: wgpu::BufferBindingType, min_binding_size: Option<NonZeroU64>) -> wgpu::BindingType {
    wgpu::BindingType::Buffer {
        ty,
        has_dynamic_offset: false,
        min_binding_size,
    }
}

/// Workgroup grid `(x, y)` covering `groups` workgroups within the per-dimension limit.
pub fn grid(ctx: &GpuContext, groups: u32) -> (u32, u32) {
    grid_within(ctx.limits.max_compute_workgroups_per_dimension, groups)
}

/// `(x, y)` with `x, y <= max` and `x * y >= groups`, `x * y - groups < y` (shaders guard the
/// excess workgroups of the last row), for `groups <= max^2`: 4.3e9 workgroups with the usual
/// limit, more than any u32-indexed buffer needs.
fn grid_within(max: u32, groups: u32) -> (u32, u32) {
    let max = max.max(1);
    if groups <= max {
        (groups, 1)
    } else {
        let y = groups.div_ceil(max);
        (groups.div_ceil(y), y)
    }
}

/// Records one dispatch of entry point `entry` of `kernel` over `groups` workgroups.
pub fn dispatch(
    ctx: &GpuContext,
    pass: &mut wgpu::ComputePass<'_>,
    kernel: &ComputeKernel,
    entry: usize,
    bind_group: &wgpu::BindGroup,
    groups: u32,
) {
    if groups == 0 {
        return;
    }
    let (x, y) = grid(ctx, groups);
    pass.set_pipeline(&kernel.pipelines[entry]);
    pass.set_bind_group(0, bind_group, &[]);
    pass.dispatch_workgroups(x, y, 1);
}

#[cfg(test)]
mod tests {
    use super::grid_within;

    #[test]
    fn grids_cover_every_workgroup_within_the_limit() {
        for &(max, groups) in &[
            (65_535, 0),
            (65_535, 1),
            (65_535, 65_535),
            (65_535, 65_536),
            (65_535, 1_000_000),
            (65_535, 16_777_216),
            (7, 45),
            (7, 49),
            (2, 3),
        ] {
            let (x, y) = grid_within(max, groups);
            let covered = u64::from(x) * u64::from(y);
            assert!(x <= max && y <= max, "{max} {groups}: {x} x {y}");
            assert!(covered >= u64::from(groups), "{max} {groups}: {x} x {y}");
            assert!(
                covered - u64::from(groups) < u64::from(y.max(1)),
                "{max} {groups}"
            );
        }
    }
}
