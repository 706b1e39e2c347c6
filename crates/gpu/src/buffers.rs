//! Storage and uniform buffers from plain slices, and read-back into `Vec`s.
//!
//! Every storage buffer carries `COPY_SRC | COPY_DST` so it can be read back, refilled with
//! `queue.write_buffer`, or copied between ping-pong buffers without a second kind of buffer.
//! Sizes are rounded up to at least 4 bytes because wgpu refuses zero-sized bindings; the logical
//! length travels separately (in the kernels' uniforms).

use crate::context::GpuContext;
use crate::error::GpuError;
use bytemuck::Pod;
use encase::internal::{CreateFrom, WriteInto};
use encase::{ShaderSize, ShaderType};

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

/// A zero-filled storage buffer of `len` values of `T`, for buffers whose zero start the
/// algorithm relies on (atomic or `+=` accumulators, counters, flags only ever set); outputs a
/// kernel writes in full take [`storage_output`].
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

/// The 32-bit word every 4 bytes of a [`storage_output`] buffer hold in kernel tests: a quiet
/// NaN as f32 (it fails every tolerance, equality and finiteness check) and about 2^31 as u32 or
/// i32 (no plausible index, count or offset, and not the `u32::MAX` "none" sentinel kernels
/// write on purpose).
pub const POISON: u32 = 0x7FC0_DEAD;

/// A storage buffer of `len` values of `T` that a kernel (or a copy) writes completely before
/// anything reads it: an output or scratch whose initial value the algorithm never uses. Its
/// contents are unspecified. In production they are zero (wgpu zero-initialises), but on a
/// kernel test's context (`testing::test_context`, this crate's tests and `gpu-backend`'s) every
/// word is [`POISON`], so a cell a kernel forgets to write fails the test that reads it instead
/// of passing as a plausible 0. Accumulators, counters and anything else that relies
/// on starting at zero take [`storage_zeroed`].
pub fn storage_output<T: Pod>(
    ctx: &GpuContext,
    what: &'static str,
    len: usize,
) -> Result<wgpu::Buffer, GpuError> {
    let buffer = storage_zeroed::<T>(ctx, what, len)?;
    if ctx.poison_outputs {
        // Queued writes land before the next submission, so before any kernel sees the buffer.
        let words = vec![POISON; (buffer.size() / 4) as usize];
        ctx.queue
            .write_buffer(&buffer, 0, bytemuck::cast_slice(&words));
    }
    Ok(buffer)
}

/// `value` laid out as its WGSL struct, by WGSL's uniform layout rules (encase's), for a
/// uniform buffer: [`uniform_from`], or a `queue.write_buffer` into one made earlier.
pub fn uniform_bytes<T: ShaderType + WriteInto>(value: &T) -> Result<Vec<u8>, GpuError> {
    let mut bytes = encase::UniformBuffer::new(Vec::<u8>::new());
    bytes.write(value)?;
    Ok(bytes.into_inner())
}

/// A uniform buffer holding one `value` (the host twin of the shader's uniform struct).
pub fn uniform_from<T: ShaderSize + WriteInto>(
    ctx: &GpuContext,
    what: &'static str,
    value: &T,
) -> Result<wgpu::Buffer, GpuError> {
    let buffer = uniform_for::<T>(ctx, what);
    ctx.queue.write_buffer(&buffer, 0, &uniform_bytes(value)?);
    Ok(buffer)
}

/// A zeroed uniform buffer for one `T`, for a value written later ([`uniform_bytes`] through
/// `queue.write_buffer`).
pub fn uniform_for<T: ShaderSize>(ctx: &GpuContext, what: &'static str) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(what),
        size: (stride::<T>() as u64).max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Bytes of one `T` in a WGSL storage array (its array stride), for sizing a buffer of records.
pub const fn stride<T: ShaderSize>() -> usize {
    T::SHADER_SIZE.get() as usize
}

/// A storage buffer holding `records` laid out as a WGSL `array<T>` (one zeroed record when
/// `records` is empty: a binding of an array of structs must hold one).
pub fn storage_from_records<T: ShaderSize + WriteInto>(
    ctx: &GpuContext,
    what: &'static str,
    records: &[T],
) -> Result<wgpu::Buffer, GpuError> {
    let mut bytes = encase::StorageBuffer::new(Vec::<u8>::new());
    bytes.write(records)?;
    storage_from(ctx, what, &bytes.into_inner())
}

/// Reads the first `len` records of a WGSL `array<T>` back from `buffer`, as [`read_back`].
pub fn read_records<T: ShaderSize + CreateFrom>(
    ctx: &GpuContext,
    what: &'static str,
    buffer: &wgpu::Buffer,
    len: usize,
) -> Result<Vec<T>, GpuError> {
    if len == 0 {
        // encase sizes a runtime array as holding at least one record.
        return Ok(Vec::new());
    }
    let bytes: Vec<u8> = read_back(ctx, what, buffer, len * stride::<T>())?;
    Ok(encase::StorageBuffer::new(bytes).create()?)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::test_context;

    #[test]
    fn output_buffers_are_poisoned_in_tests() {
        // The guarantee every kernel test leans on: an output cell no kernel wrote reads back as
        // NaN / about 2^31, not as a 0 that an expected 0 would accept.
        let Some(ctx) = test_context() else { return };
        let floats = storage_output::<f32>(&ctx, "poisoned f32", 5).expect("alloc");
        let got: Vec<f32> = read_back(&ctx, "poisoned f32", &floats, 5).expect("read");
        assert!(got.iter().all(|v| v.is_nan()), "{got:?}");
        let words = storage_output::<[u32; 3]>(&ctx, "poisoned u32", 3).expect("alloc");
        let got: Vec<u32> = read_back(&ctx, "poisoned u32", &words, 9).expect("read");
        assert!(got.iter().all(|&w| w == POISON), "{got:x?}");
        // An empty output still gets its 4-byte minimum, poisoned too.
        let empty = storage_output::<u32>(&ctx, "poisoned empty", 0).expect("alloc");
        let got: Vec<u32> = read_back(&ctx, "poisoned empty", &empty, 1).expect("read");
        assert_eq!(got, [POISON]);
        // Zeroed buffers stay zero: accumulators rely on it.
        let zeroed = storage_zeroed::<f32>(&ctx, "zeroed", 5).expect("alloc");
        let got: Vec<f32> = read_back(&ctx, "zeroed", &zeroed, 5).expect("read");
        assert!(got.iter().all(|v| v.to_bits() == 0), "{got:?}");
    }
}
