//! Tile binning on the GPU: `splat::tiles::bin_and_sort` as 3DGS does it. Count the tiles each
//! splat's `tile_rect` touches, exclusive-scan the counts ([`crate::scan`]), read the total back
//! (it sizes the pair buffers), emit one `(tile_depth_key(tile, depth), surfel)` pair per
//! intersection, sort the pairs stably ([`crate::sort`]), and derive the per-tile ranges. The
//! result is the CPU's [`TileBins`] exactly, given the same splats: all of it is integer work
//! except the tile rectangle, which repeats the CPU's f32 operations.
//!
//! The sort carries each pair's emit slot rather than its surfel, so that binning also yields
//! the inverse view the backward needs: per surfel, its intersections' positions in the sorted
//! list, in list order ([`GpuBins::isect_from_slot`] over the surfel's slot range). That replaces
//! a second sort (by surfel) in the backward.

use crate::buffers::{read_back, storage_from, storage_output, storage_zeroed, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::GpuSplats;
use crate::scan::Scan;
use crate::shader_constants::{ShaderConst, TILING};
use crate::sort::{sort_pairs, tile_depth_key};
use crate::wgsl_types::shader_struct;
use splat::project::Splat;
use splat::tiles::TileBins;
use splat::TILE;

const WORKGROUP: u32 = 256;

pub(crate) static BINS: KernelSpec = KernelSpec {
    label: "bins",
    constants: &[&TILING, &[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/bins.wgsl")
    ),
    entry_points: &["count_tiles", "emit", "tile_ranges", "gather"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        count: u32,
        tiles_x: u32,
        tiles_y: u32,
        total: u32,
        n_tiles: u32,
    }
}

/// The sorted (tile, surfel) intersection list on the device, [`TileBins`]' layout.
#[derive(Debug)]
pub struct GpuBins {
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Number of intersections.
    pub total: u32,
    /// `tiles + 1` offsets: tile t's intersections are `[isect_from_tile[t], isect_from_tile[t+1])`.
    pub isect_from_tile: wgpu::Buffer,
    /// The sorted keys (two u32 words each, low word first: depth bits, tile).
    pub keys: wgpu::Buffer,
    /// Surfel of each intersection, tiles in order, front to back within a tile.
    pub surfel_from_isect: wgpu::Buffer,
    /// Per surfel, the number of tiles it touches (its intersections).
    pub tile_counts: wgpu::Buffer,
    /// Per surfel, its first slot: surfel i owns slots `isect_offsets[i] ..
    /// isect_offsets[i] + tile_counts[i]` (exclusive scan of `tile_counts`).
    pub isect_offsets: wgpu::Buffer,
    /// Per slot, the intersection's position in the sorted list. A surfel's slots follow its
    /// tiles in increasing tile id, so its positions increase: its intersections in list order.
    pub isect_from_slot: wgpu::Buffer,
}

impl GpuBins {
    /// Number of tiles.
    pub fn tiles(&self) -> usize {
        self.tiles_x as usize * self.tiles_y as usize
    }

    /// Reads the bins back in `splat`'s type.
    pub fn read(&self, ctx: &GpuContext) -> Result<TileBins, GpuError> {
        Ok(TileBins {
            tiles_x: self.tiles_x as usize,
            tiles_y: self.tiles_y as usize,
            isect_from_tile: read_back(
                ctx,
                "isect_from_tile",
                &self.isect_from_tile,
                self.tiles() + 1,
            )?,
            surfel_from_isect: read_back(
                ctx,
                "surfel_from_isect",
                &self.surfel_from_isect,
                self.total as usize,
            )?,
        })
    }

    /// Uploads CPU bins of `splats` (to test compositing apart from binning).
    pub fn upload(
        ctx: &GpuContext,
        bins: &TileBins,
        splats: &[Splat<f32>],
    ) -> Result<Self, GpuError> {
        let mut keys = Vec::with_capacity(bins.surfel_from_isect.len());
        for t in 0..bins.tiles() {
            for &s in &bins.surfel_from_isect[bins.range(t)] {
                let depth = splats.get(s as usize).map_or(0.0, |s| s.depth);
                keys.push(tile_depth_key(t as u32, depth));
            }
        }
        // The per-surfel view binning derives on the device: slots surfel by surfel, each
        // surfel's intersections in list order.
        let out_of_range = |s: u32| GpuError::Invalid {
            what: "bins upload",
            reason: format!("surfel {s} of {} splats", splats.len()),
        };
        let mut counts = vec![0u32; splats.len()];
        for &s in &bins.surfel_from_isect {
            *counts.get_mut(s as usize).ok_or_else(|| out_of_range(s))? += 1;
        }
        let mut offsets = Vec::with_capacity(splats.len());
        let mut run = 0u32;
        for &c in &counts {
            offsets.push(run);
            run += c;
        }
        let mut next = offsets.clone();
        let mut from_slot = vec![0u32; bins.surfel_from_isect.len()];
        for (j, &s) in bins.surfel_from_isect.iter().enumerate() {
            let slot = &mut next[s as usize];
            from_slot[*slot as usize] = j as u32;
            *slot += 1;
        }
        let dims = |v: usize| {
            u32::try_from(v).map_err(|_| GpuError::Invalid {
                what: "bins upload",
                reason: format!("{v} exceeds u32"),
            })
        };
        Ok(Self {
            tiles_x: dims(bins.tiles_x)?,
            tiles_y: dims(bins.tiles_y)?,
            total: dims(bins.surfel_from_isect.len())?,
            isect_from_tile: storage_from(ctx, "isect_from_tile", &bins.isect_from_tile)?,
            keys: storage_from(ctx, "bin keys", &keys)?,
            surfel_from_isect: storage_from(ctx, "surfel_from_isect", &bins.surfel_from_isect)?,
            tile_counts: storage_from(ctx, "tile counts", &counts)?,
            isect_offsets: storage_from(ctx, "isect offsets", &offsets)?,
            isect_from_slot: storage_from(ctx, "isect_from_slot", &from_slot)?,
        })
    }
}

/// Bins `splats` for an image of `width` x `height` pixels (16 x 16 tiles). Waits for the device
/// (twice: the intersection total is read back to size the sort).
pub fn bin_splats(
    ctx: &GpuContext,
    splats: &GpuSplats,
    width: u32,
    height: u32,
) -> Result<GpuBins, GpuError> {
    let _span = tracing::trace_span!("gpu_bins", count = splats.count).entered();
    let invalid = |reason: String| GpuError::Invalid {
        what: "bins",
        reason,
    };
    let n = u32::try_from(splats.count)
        .map_err(|_| invalid(format!("{} splats exceed u32 indexing", splats.count)))?;
    let tiles_x = width.div_ceil(TILE as u32);
    let tiles_y = height.div_ceil(TILE as u32);
    let n_tiles = tiles_x
        .checked_mul(tiles_y)
        .filter(|&t| t < u32::MAX)
        .ok_or_else(|| invalid(format!("{width} x {height} has too many tiles")))?;
    let kernel = ctx.kernel(&BINS)?;
    let params = |total: u32| Params {
        count: n,
        tiles_x,
        tiles_y,
        total,
        n_tiles,
    };
    let counts = storage_output::<u32>(ctx, "tile counts", splats.count)?;
    let offsets = storage_output::<u32>(ctx, "isect offsets", splats.count)?;
    let scan = Scan::new(ctx, &counts, &offsets, splats.count)?;
    // Pass 1: count and scan. The pair buffers do not exist yet: bind (distinct) placeholders,
    // which count_tiles never touches.
    let placeholders = [
        storage_zeroed::<u32>(ctx, "bins placeholder", 1)?,
        storage_zeroed::<u32>(ctx, "bins placeholder", 1)?,
        storage_zeroed::<u32>(ctx, "bins placeholder", 1)?,
        storage_zeroed::<u32>(ctx, "bins placeholder", 1)?,
    ];
    let uniform = uniform_from(ctx, "bins params", &params(0))?;
    let bind = kernel.bind(
        ctx,
        &[
            &uniform,
            &splats.splats,
            &counts,
            &offsets,
            &placeholders[0],
            &placeholders[1],
            &placeholders[2],
            &placeholders[3],
        ],
    )?;
    let mut encoder = ctx.encoder("bins count");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("bins count"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 0, &bind, n.div_ceil(WORKGROUP));
        scan.record(ctx, &mut pass);
    }
    ctx.submit_and_wait("bins count", encoder)?;
    let sums: Vec<u32> = read_back(
        ctx,
        "bins total",
        &scan.sums,
        (scan.total_offset() / 4) as usize + 1,
    )?;
    let total = sums.last().copied().unwrap_or(0);
    // Pass 2: emit, sort, ranges.
    let keys = storage_output::<u64>(ctx, "bin keys", total as usize)?;
    let values = storage_output::<u32>(ctx, "surfel_from_isect", total as usize)?;
    // tile_ranges writes every tile offset, but runs only for intersections: without any, the
    // zero-initialised offsets are the (empty) ranges.
    let isect_from_tile = if total == 0 {
        storage_zeroed::<u32>(ctx, "isect_from_tile", n_tiles as usize + 1)?
    } else {
        storage_output::<u32>(ctx, "isect_from_tile", n_tiles as usize + 1)?
    };
    let isect_from_slot = storage_output::<u32>(ctx, "isect_from_slot", total as usize)?;
    let uniform = uniform_from(ctx, "bins params", &params(total))?;
    let bind = kernel.bind(
        ctx,
        &[
            &uniform,
            &splats.splats,
            &counts,
            &offsets,
            &keys,
            &values,
            &isect_from_tile,
            &isect_from_slot,
        ],
    )?;
    let mut encoder = ctx.encoder("bins emit");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("bins emit"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 1, &bind, n.div_ceil(WORKGROUP));
    }
    ctx.submit_and_wait("bins emit", encoder)?;
    // Tile ids are below n_tiles: only their significant bits need sorting.
    let tile_bits = u32::BITS - n_tiles.saturating_sub(1).leading_zeros();
    sort_pairs(ctx, &keys, &values, total as usize, 2, 32 + tile_bits)?;
    let mut encoder = ctx.encoder("bins ranges");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("bins ranges"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, 2, &bind, total.div_ceil(WORKGROUP));
        dispatch(ctx, &mut pass, &kernel, 3, &bind, total.div_ceil(WORKGROUP));
    }
    ctx.submit_and_wait("bins ranges", encoder)?;
    Ok(GpuBins {
        tiles_x,
        tiles_y,
        total,
        isect_from_tile,
        keys,
        surfel_from_isect: values,
        tile_counts: counts,
        isect_offsets: offsets,
        isect_from_slot,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::project::{project, GpuSurfels};
    use crate::test_scenes::{camera, random_surfels};
    use crate::testing::test_context;
    use splat::project::project_all;
    use splat::tiles::bin_and_sort;
    use splat::{CameraF, RenderSettings};

    fn assert_same(gpu: &TileBins, cpu: &TileBins, what: &str) {
        assert_eq!(
            (gpu.tiles_x, gpu.tiles_y),
            (cpu.tiles_x, cpu.tiles_y),
            "{what}"
        );
        assert_eq!(gpu.isect_from_tile, cpu.isect_from_tile, "{what}");
        assert_eq!(gpu.surfel_from_isect, cpu.surfel_from_isect, "{what}");
    }

    #[test]
    fn gpu_bins_equal_the_cpu_bins_of_the_same_splats() {
        let Some(ctx) = test_context() else { return };
        let settings = RenderSettings::default();
        for (seed, n, w, h) in [
            (3u64, 5000usize, 96u32, 80u32),
            (4, 3000, 203, 117),
            (5, 50, 16, 16),
            (6, 1, 40, 20),
            (7, 0, 40, 20),
        ] {
            let surfels = random_surfels(seed, n);
            let cam = CameraF::<f32>::new(&camera(w, h));
            let mut cpu_splats = Vec::new();
            project_all(&surfels.params(), &cam, &settings, &mut cpu_splats);
            // The CPU's splats through both binnings (projection differences excluded) ...
            let mut cpu = TileBins::default();
            bin_and_sort(&cpu_splats, cam.width, cam.height, &mut cpu);
            let up = GpuSplats::upload(&ctx, &cpu_splats).expect("upload");
            let gpu = bin_splats(&ctx, &up, w, h).expect("bins");
            assert_eq!(gpu.total as usize, cpu.surfel_from_isect.len());
            assert_same(&gpu.read(&ctx).expect("read"), &cpu, "cpu splats");
            // ... and the GPU's own splats, binned on the CPU too.
            let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
            let proj = project(&ctx, &gs, &cam, &settings).expect("project");
            let gpu_splats = proj.read(&ctx).expect("read splats");
            let mut cpu2 = TileBins::default();
            bin_and_sort(&gpu_splats, cam.width, cam.height, &mut cpu2);
            let gpu2 = bin_splats(&ctx, &proj, w, h).expect("bins");
            assert_same(&gpu2.read(&ctx).expect("read"), &cpu2, "gpu splats");
            eprintln!(
                "{n} surfels, {w} x {h}: {} intersections",
                cpu.surfel_from_isect.len()
            );
        }
    }
}
