//! Stable GPU radix sort of (key, u32 value) pairs, keys one u32 or one u64 (two u32 words, low
//! first: a `&[u64]` uploaded as bytes). This is the sort 3DGS runs for tile binning: the key
//! [`tile_depth_key`] puts the tile id in the high word and the depth's f32 bits in the low word,
//! so one sort orders intersections by tile, then front to back, and (being stable) keeps
//! surfel order among equal depths exactly as `splat`'s CPU binning does when the intersections
//! are generated surfel by surfel.
//!
//! LSD over 6-bit digits, three dispatches per digit (count, scan, scatter; see the shader), one
//! command buffer for the whole sort. Only `ceil(key_bits / 6)` digits are sorted, so a caller
//! that knows its tile count (`key_bits = 32 + bits(tiles)`) skips the empty high digits: 7
//! passes for up to 1024 tiles. The scatter ranks each pair with a per-workgroup table of digit
//! counts (O(1) per pair), which made the sort about 8x faster on lavapipe than ranking by
//! comparison with every earlier pair of a 256-pair round.

use crate::buffers::{storage_output, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;

/// Pairs per block: one workgroup's share of a count or scatter (the shader's `BLOCK`).
const BLOCK: u32 = 2048;
/// Bits per LSD digit (the shader's `DIGIT_BITS`).
const DIGIT_BITS: u32 = 6;

pub(crate) static RADIX: KernelSpec = KernelSpec {
    label: "radix_sort",
    constants: &[&[
        ShaderConst::u32("BLOCK", BLOCK),
        ShaderConst::u32("DIGIT_BITS", DIGIT_BITS),
    ]],
    source: include_str!("shaders/radix_sort.wgsl"),
    entry_points: &["count", "scan", "scatter"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// The 64-bit sort key of a tile intersection: tile in the high word, the depth's bit pattern in
/// the low word (bit order equals numeric order for positive depths, which projection ensures:
/// culled splats have no intersections).
pub fn tile_depth_key(tile: u32, depth: f32) -> u64 {
    (u64::from(tile) << 32) | u64::from(depth.to_bits())
}

shader_struct! {
    pub(crate) struct Params {
        len: u32,
        shift: u32,
        words: u32,
        word: u32,
        n_blocks: u32,
    }
}

/// Sorts the first `len` pairs of `keys` (`key_words` u32 words per key: 1 or 2) and `values`
/// in place by key, stably. Keys must be below `2^key_bits`. Waits for the device.
pub fn sort_pairs(
    ctx: &GpuContext,
    keys: &wgpu::Buffer,
    values: &wgpu::Buffer,
    len: usize,
    key_words: u32,
    key_bits: u32,
) -> Result<(), GpuError> {
    let _span = tracing::trace_span!("gpu_radix_sort", len).entered();
    let invalid = |reason: String| GpuError::Invalid {
        what: "radix sort",
        reason,
    };
    if !(1..=2).contains(&key_words) {
        return Err(invalid(format!("{key_words} words per key (1 or 2)")));
    }
    if key_bits > 32 * key_words {
        return Err(invalid(format!(
            "{key_bits} key bits do not fit {key_words} words"
        )));
    }
    let words = len
        .checked_mul(key_words as usize)
        .and_then(|w| u32::try_from(w).ok())
        .ok_or_else(|| invalid(format!("{len} pairs exceed u32 indexing")))?;
    if u64::from(words) * 4 > keys.size() || (len as u64) * 4 > values.size() {
        return Err(invalid(format!(
            "{len} pairs do not fit buffers of {} and {} bytes",
            keys.size(),
            values.size()
        )));
    }
    let passes = key_bits.div_ceil(DIGIT_BITS);
    if len <= 1 || passes == 0 {
        return Ok(());
    }
    let n = len as u32;
    let n_blocks = n.div_ceil(BLOCK);
    let kernel = ctx.kernel(&RADIX)?;
    let keys_alt = storage_output::<u32>(ctx, "radix keys scratch", words as usize)?;
    let values_alt = storage_output::<u32>(ctx, "radix values scratch", len)?;
    let bins = 1u32 << DIGIT_BITS;
    let hist = storage_output::<u32>(ctx, "radix histogram", (bins * n_blocks) as usize)?;
    // One small uniform per pass: all passes go into one command buffer, so a single uniform
    // rewritten between passes would be seen at its last value by every pass.
    let mut binds = Vec::with_capacity(passes as usize);
    for p in 0..passes {
        let bit = p * DIGIT_BITS;
        let uniform = uniform_from(
            ctx,
            "radix params",
            &Params {
                len: n,
                shift: bit % 32,
                words: key_words,
                word: bit / 32,
                n_blocks,
            },
        )?;
        let (src_k, src_v, dst_k, dst_v) = if p % 2 == 0 {
            (keys, values, &keys_alt, &values_alt)
        } else {
            (&keys_alt, &values_alt, keys, values)
        };
        binds.push(kernel.bind(ctx, &[&uniform, src_k, src_v, dst_k, dst_v, &hist])?);
    }
    let mut encoder = ctx.encoder("radix sort");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("radix sort"),
            timestamp_writes: None,
        });
        // wgpu orders the dispatches of a pass (each is its own usage scope with barriers).
        for bind in &binds {
            dispatch(ctx, &mut pass, &kernel, 0, bind, n_blocks);
            dispatch(ctx, &mut pass, &kernel, 1, bind, 1);
            dispatch(ctx, &mut pass, &kernel, 2, bind, n_blocks);
        }
    }
    if passes % 2 == 1 {
        encoder.copy_buffer_to_buffer(&keys_alt, 0, keys, 0, u64::from(words) * 4);
        encoder.copy_buffer_to_buffer(&values_alt, 0, values, 0, u64::from(n) * 4);
    }
    ctx.submit_and_wait("radix sort", encoder)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{read_back, storage_from};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;

    fn gpu_sort_u32(ctx: &GpuContext, keys: &[u32], key_bits: u32) -> (Vec<u32>, Vec<u32>) {
        let values: Vec<u32> = (0..keys.len() as u32).collect();
        let kb = storage_from(ctx, "keys", keys).expect("keys");
        let vb = storage_from(ctx, "values", &values).expect("values");
        sort_pairs(ctx, &kb, &vb, keys.len(), 1, key_bits).expect("sort");
        (
            read_back(ctx, "keys", &kb, keys.len()).expect("read keys"),
            read_back(ctx, "values", &vb, keys.len()).expect("read values"),
        )
    }

    fn cpu_sort<K: Ord + Copy>(keys: &[K]) -> (Vec<K>, Vec<u32>) {
        let mut pairs: Vec<(K, u32)> = keys.iter().copied().zip(0..).collect();
        pairs.sort_by_key(|p| p.0); // stable
        pairs.into_iter().unzip()
    }

    #[test]
    fn u32_sort_matches_std_stable_sort() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(11);
        for &n in &[0usize, 1, 2, 255, 256, 257, 1023, 1024, 1025, 5000, 100_000] {
            // Full-range keys, and keys from a small range (many ties: checks stability).
            let full: Vec<u32> = (0..n).map(|_| rng.next_u32()).collect();
            let ties: Vec<u32> = (0..n).map(|_| rng.next_u32() % 37).collect();
            assert_eq!(
                gpu_sort_u32(&ctx, &full, 32),
                cpu_sort(&full),
                "n = {n}, full"
            );
            assert_eq!(
                gpu_sort_u32(&ctx, &ties, 6),
                cpu_sort(&ties),
                "n = {n}, ties"
            );
        }
    }

    #[test]
    fn tile_depth_keys_sort_by_tile_then_depth_then_surfel() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(5);
        let tiles = 300u32; // 9 bits of tile id: 41 key bits, an odd number of 6-bit passes
        for &n in &[1usize, 777, 50_001] {
            // Depths on a coarse grid so equal depths within a tile occur.
            let keys: Vec<u64> = (0..n)
                .map(|_| {
                    let depth = 0.2 + (rng.next_u32() % 64) as f32 * 0.25;
                    tile_depth_key(rng.next_u32() % tiles, depth)
                })
                .collect();
            let values: Vec<u32> = (0..n as u32).collect();
            let kb = storage_from(&ctx, "keys", &keys).expect("keys");
            let vb = storage_from(&ctx, "values", &values).expect("values");
            sort_pairs(&ctx, &kb, &vb, n, 2, 32 + 9).expect("sort");
            let gk: Vec<u64> = read_back(&ctx, "keys", &kb, n).expect("read keys");
            let gv: Vec<u32> = read_back(&ctx, "values", &vb, n).expect("read values");
            // Reference: what tile binning does, by (tile, depth as f32), stable.
            let mut order: Vec<u32> = values.clone();
            order.sort_by(|&a, &b| {
                let (ka, kb) = (keys[a as usize], keys[b as usize]);
                let da = f32::from_bits(ka as u32);
                let db = f32::from_bits(kb as u32);
                (ka >> 32)
                    .cmp(&(kb >> 32))
                    .then(da.partial_cmp(&db).unwrap_or(std::cmp::Ordering::Equal))
            });
            let want: Vec<u64> = order.iter().map(|&i| keys[i as usize]).collect();
            assert_eq!(gv, order, "n = {n}");
            assert_eq!(gk, want, "n = {n}");
        }
    }

    /// Wall time of a tile-binning-sized sort (`cargo test -p gpu --release -- --ignored
    /// sort_timing --nocapture`).
    #[test]
    #[ignore = "timing, not a check"]
    fn sort_timing() {
        use std::time::Instant;
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(3);
        let n = 600_000;
        let keys: Vec<u64> = (0..n)
            .map(|_| tile_depth_key(rng.next_u32() % 625, rng.range_f32(0.5, 9.0)))
            .collect();
        let values: Vec<u32> = (0..n as u32).collect();
        for round in 0..3 {
            let kb = storage_from(&ctx, "keys", &keys).expect("keys");
            let vb = storage_from(&ctx, "values", &values).expect("values");
            ctx.device
                .poll(wgpu::PollType::wait_indefinitely())
                .expect("poll");
            let t = Instant::now();
            sort_pairs(&ctx, &kb, &vb, n, 2, 32 + 10).expect("sort");
            eprintln!("round {round}: {n} pairs, 42 key bits: {:?}", t.elapsed());
            let t = Instant::now();
            sort_pairs(&ctx, &kb, &vb, n, 2, 4).expect("sort");
            eprintln!("round {round}: {n} pairs, one pass: {:?}", t.elapsed());
        }
    }

    #[test]
    fn bad_arguments_are_errors() {
        let Some(ctx) = test_context() else { return };
        let kb = storage_from(&ctx, "keys", &[3u32, 1, 2]).expect("keys");
        let vb = storage_from(&ctx, "values", &[0u32, 1, 2]).expect("values");
        assert!(sort_pairs(&ctx, &kb, &vb, 3, 3, 32).is_err());
        assert!(sort_pairs(&ctx, &kb, &vb, 3, 1, 33).is_err());
        assert!(sort_pairs(&ctx, &kb, &vb, 4, 1, 32).is_err());
    }
}
