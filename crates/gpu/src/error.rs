//! The crate's one error type: every failure a caller can act on (no adapter, a device the adapter
//! refuses, a buffer that does not fit, a validation error caught by an error scope) is a value.

/// What went wrong on the GPU side.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no wgpu adapter: {0}")]
    NoAdapter(#[from] wgpu::RequestAdapterError),
    #[error("the adapter refused the device request: {0}")]
    RequestDevice(#[from] wgpu::RequestDeviceError),
    #[error("mapping a buffer for read-back failed: {0}")]
    Map(#[from] wgpu::BufferAsyncError),
    #[error("waiting for the device failed: {0}")]
    Poll(#[from] wgpu::PollError),
    #[error("{what}: {got} values given, {expected} expected")]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{what}: {bytes} bytes exceed the device limit of {limit} bytes")]
    TooLarge {
        what: &'static str,
        bytes: u64,
        limit: u64,
    },
    #[error("laying out a shader struct: {0}")]
    Layout(#[from] encase::internal::Error),
    #[error("{what}: {reason}")]
    Invalid { what: &'static str, reason: String },
    #[error("wgpu validation failed in {what}: {message}")]
    Validation { what: &'static str, message: String },
}
