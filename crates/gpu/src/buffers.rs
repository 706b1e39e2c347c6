//! Storage and uniform buffers from plain slices, and read-back into `Vec`s.
//!
//! Every storage buffer carries `COPY_SRC | COPY_DST` so it can be read back, refilled with
//! `queue.write_buffer`, or copied between ping-pong buffers without a second kind of buffer.
//! Sizes are rounded up to at least 4 bytes because wgpu refuses zero-sized bindings; the logical
//! length travels separately (in the kernels' uniforms).

use crate::context::GpuContext;
use crate::error::GpuError;
use bytemuck::Pod;

/// Usage of every storage buffer made here.
pub const STORAGE_USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

fn check_size(ctx: &GpuContext, what: &'static str, bytes: u64) -> Result<u64, GpuError> {
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    if bytes > limit {
        return Err(GpuError::TooLarge { what, bytes, limit });
    }
    Ok(bytes.max(4).next_multiple_of(4))
}

/// A storage buffer holding `data` (any plain type: `f32`, `u32`, `[f32; 4]`, ...).
pub fn storage_from<T: Pod>(
    ctx: &GpuContext,
    what: &'static str,
    data: &[T],
) -> Result<wgpu::Buffer, GpuError> {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    let size = check_size(ctx, what, bytes.len() as u64)?;
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(what),
        size,
        usage: STORAGE_USAGE,
        mapped_at_creation: false,
    });
    if !bytes.is_empty() {
        ctx.queue.write_buffer(&buffer, 0, bytes);
    }
    Ok(buffer)
}

/// A zero-filled storage buffer of `len` values of `T`.
pub fn storage_zeroed<T: Pod>(
    ctx: &GpuContext,
    what: &'static str,
    len: usize,
) -> Result<wgpu::Buffer, GpuError> {
    let size = check_size(ctx, what, (len * std::mem::size_of::<T>()) as u64)?;
    // wgpu zero-initialises new buffers.
    Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(what),
        size,
        usage: STORAGE_USAGE,
        mapped_at_creation: false,
    }))
}

/// A uniform buffer holding one `value` (a `#[repr(C)]` struct laid out as the WGSL struct).
pub fn uniform_from<T: Pod>(ctx: &GpuContext, what: &'static str, value: &T) -> wgpu::Buffer {
    let bytes = bytemuck::bytes_of(value);
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(what),
        size: (bytes.len() as u64).max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    ctx.queue.write_buffer(&buffer, 0, bytes);
    buffer
}

/// Reads the first `len` values of `T` back from `buffer` (which needs `COPY_SRC`), through a
/// staging buffer, blocking until the copy is done.
pub fn read_back<T: Pod>(
    ctx: &GpuContext,
    what: &'static str,
    buffer: &wgpu::Buffer,
    len: usize,
) -> Result<Vec<T>, GpuError> {
    let bytes = (len * std::mem::size_of::<T>()) as u64;
    if bytes > buffer.size() {
        return Err(GpuError::LengthMismatch {
            what,
            expected: (buffer.size() as usize) / std::mem::size_of::<T>().max(1),
            got: len,
        });
    }
    if bytes == 0 {
        return Ok(Vec::new());
    }
    let padded = bytes.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read_back staging"),
        size: padded,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = ctx.encoder("read_back");
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, padded);
    ctx.submit_and_wait(what, encoder)?;
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        // The receiver lives until after the poll below; a failed send cannot happen.
        let _ = tx.send(r);
    });
    ctx.device.poll(wgpu::PollType::wait_indefinitely())?;
    rx.recv().map_err(|_| GpuError::Invalid {
        what,
        reason: "map callback was dropped without running".into(),
    })??;
    let out = {
        let view = staging
            .get_mapped_range(..)
            .map_err(|e| GpuError::Invalid {
                what,
                reason: e.to_string(),
            })?;
        // Staging memory is only byte-aligned as far as we know: copy out via pod_collect.
        bytemuck::pod_collect_to_vec::<u8, T>(&view[..bytes as usize])
    };
    staging.unmap();
    Ok(out)
}

/// Fails unless `buffer` holds at least `need` 4-byte values (`what` names it in the error).
pub(crate) fn check_len(
    what: &'static str,
    buffer: &wgpu::Buffer,
    need: usize,
) -> Result<(), GpuError> {
    let got = (buffer.size() / 4) as usize;
    if got < need {
        return Err(GpuError::LengthMismatch {
            what,
            expected: need,
            got,
        });
    }
    Ok(())
}
