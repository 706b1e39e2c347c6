//! `GpuContext`: the adapter, device and queue every kernel runs on, plus a cache of compiled
//! kernels so that a plain function like `adam_step(ctx, ..)` compiles its shader only on first
//! use (30-70 ms on lavapipe) and reuses the pipeline afterwards.
//!
//! The device is requested with the adapter's own limits rather than wgpu's defaults, because
//! training buffers (SH coefficients of millions of surfels) exceed the default 128 MiB storage
//! binding.

use crate::error::GpuError;
use crate::pipeline::{ComputeKernel, KernelSpec};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// An opened wgpu device with its queue and a kernel cache.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    kernels: Mutex<HashMap<&'static str, Arc<ComputeKernel>>>,
    /// Fill every [`crate::buffers::storage_output`] with [`crate::buffers::POISON`]: set by
    /// [`testing::test_context`] only, so kernel tests (here and in `gpu-backend`) see a cell
    /// no kernel wrote, while training gets wgpu's zeroed buffers without the extra writes.
    pub(crate) poison_outputs: bool,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.describe())
            .finish_non_exhaustive()
    }
}

impl GpuContext {
    /// Opens the default adapter (high performance preference; a software adapter such as
    /// lavapipe is accepted when it is the only one) and a device with the adapter's limits.
    /// Vulkan, Metal and DX12 are tried first and GL only when they find nothing, because the GL
    /// backend's results differ from the CPU by a few units more and probing it logs EGL noise;
    /// `WGPU_BACKEND` (e.g. `WGPU_BACKEND=gl`) overrides the choice.
    pub fn new() -> Result<Self, GpuError> {
        let _span = tracing::trace_span!("gpu_context_new").entered();
        pollster::block_on(Self::new_async())
    }

    /// Async twin of [`GpuContext::new`].
    pub async fn new_async() -> Result<Self, GpuError> {
        let from_env = wgpu::Backends::from_env().is_some();
        let adapter = match request_adapter(wgpu::Backends::PRIMARY).await {
            Err(_) if !from_env => request_adapter(wgpu::Backends::all()).await?,
            other => other?,
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("toposurfel"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await?;
        Ok(Self {
            device,
            queue,
            info,
            limits,
            kernels: Mutex::new(HashMap::new()),
            poison_outputs: false,
        })
    }

    /// Whether the adapter runs on the CPU (lavapipe / llvmpipe, WARP, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// One line for logs and test output: adapter name, backend, device type, driver.
    pub fn describe(&self) -> String {
        let kind = if self.is_software() {
            "software (CPU) adapter"
        } else {
            "hardware adapter"
        };
        format!(
            "{} ({:?}, {:?}, {kind}; driver {} {})",
            self.info.name,
            self.info.backend,
            self.info.device_type,
            self.info.driver,
            self.info.driver_info
        )
    }

    /// The compiled kernel for `spec`, compiling it on first use. Keyed by `spec.label`, which
    /// therefore must be unique per shader.
    pub fn kernel(&self, spec: &'static KernelSpec) -> Result<Arc<ComputeKernel>, GpuError> {
        // A poisoned lock only means another thread panicked mid-insert; the map is still valid.
        let mut cache = self
            .kernels
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(k) = cache.get(spec.label) {
            return Ok(Arc::clone(k));
        }
        let k = Arc::new(ComputeKernel::new(self, spec)?);
        cache.insert(spec.label, Arc::clone(&k));
        Ok(k)
    }

    /// Submits `encoder` inside a validation error scope and waits for the device to finish, so
    /// an invalid dispatch becomes a [`GpuError::Validation`] naming `what` instead of a panic
    /// in wgpu's default error handler.
    pub fn submit_and_wait(
        &self,
        what: &'static str,
        encoder: wgpu::CommandEncoder,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("submit_and_wait", what).entered();
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.queue.submit(Some(encoder.finish()));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Validation {
                what,
                message: e.to_string(),
            });
        }
        self.device.poll(wgpu::PollType::wait_indefinitely())?;
        Ok(())
    }

    /// A command encoder labelled `what`.
    pub fn encoder(&self, what: &str) -> wgpu::CommandEncoder {
        self.device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(what) })
    }
}

/// The default adapter among `backends` (`WGPU_BACKEND` overriding them).
async fn request_adapter(backends: wgpu::Backends) -> Result<wgpu::Adapter, GpuError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    let instance = wgpu::Instance::new(desc.with_env());
    Ok(instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        })
        .await?)
}

/// Helpers for tests of GPU kernels (used by this crate's tests and by anyone comparing a GPU
/// kernel against its CPU twin).
#[doc(hidden)]
pub mod testing {
    use super::GpuContext;

    /// A context on whatever adapter exists (lavapipe on machines without a GPU), or `None`
    /// after printing why the test skips. Only a missing adapter skips: any other failure
    /// (a device request the adapter refuses) is a real error and panics. Its output buffers
    /// are poisoned ([`crate::buffers::storage_output`]).
    pub fn test_context() -> Option<GpuContext> {
        match GpuContext::new() {
            Ok(mut ctx) => {
                ctx.poison_outputs = true;
                eprintln!("gpu tests on {}", ctx.describe());
                Some(ctx)
            }
            Err(crate::GpuError::NoAdapter(e)) => {
                eprintln!("skipping: no wgpu adapter ({e})");
                None
            }
            Err(e) => panic!("a wgpu adapter exists but the device failed: {e}"),
        }
    }

    /// `v` in f64.
    pub fn to64(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&x| f64::from(x)).collect()
    }

    /// `max |a - b| / max |b|` of a GPU result `a` against an f64 reference `b`; panics on a
    /// length mismatch or a non-finite GPU value.
    pub fn rel_err(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        assert!(a.iter().all(|x| x.is_finite()), "non-finite GPU values");
        let top = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
        err / top.max(1e-30)
    }

    /// An image pair `(render, gt)`: `gt` uniform in [0, 1], `render = gt + noise` clamped to
    /// [0, 1], with every 101st value exactly equal (ties for L1's subgradient).
    pub fn noisy_image_pair(w: usize, h: usize, c: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        let mut rng = scene::rng::SplitMix64::new(seed);
        let gt: Vec<f32> = (0..w * h * c).map(|_| rng.range_f32(0.0, 1.0)).collect();
        let render = gt
            .iter()
            .enumerate()
            .map(|(i, &g)| {
                if i % 101 == 0 {
                    g
                } else {
                    (g + rng.range_f32(-0.15, 0.15)).clamp(0.0, 1.0)
                }
            })
            .collect();
        (render, gt)
    }
}
