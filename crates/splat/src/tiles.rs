//! Tile binning and per-tile depth order: every projected splat is listed in each 16x16 tile its
//! `radius` rectangle touches (3DGS `getRect`, same integer truncation), then each tile's list is
//! sorted front to back by camera z. The result equals 3DGS's radix sort on (tile, depth) keys:
//! the counting pass keeps surfel order inside a tile and the per-tile sort is stable.

use crate::project::Splat;
use crate::render::TILE;
use crate::Real;
use rayon::prelude::*;

/// The sorted (tile, surfel) intersection list.
#[derive(Clone, Debug, Default)]
pub struct TileBins {
    pub tiles_x: usize,
    pub tiles_y: usize,
    /// `isect_from_tile[t]..isect_from_tile[t + 1]` is tile t's range (length tiles + 1).
    pub isect_from_tile: Vec<u32>,
    /// Surfel of each intersection, tiles in order, front to back within a tile.
    pub surfel_from_isect: Vec<u32>,
}

impl TileBins {
    /// Number of tiles.
    pub fn tiles(&self) -> usize {
        self.tiles_x * self.tiles_y
    }

    /// The intersection range of tile `t`.
    pub fn range(&self, t: usize) -> std::ops::Range<usize> {
        self.isect_from_tile[t] as usize..self.isect_from_tile[t + 1] as usize
    }
}

/// Tile-major index of pixel (x, y): tile `(y / 16) * tiles_x + x / 16`, 256 pixels per tile,
/// row-major inside the tile.
pub fn tile_pixel_index(x: usize, y: usize, tiles_x: usize) -> usize {
    let t = (y / TILE) * tiles_x + x / TILE;
    t * TILE * TILE + (y % TILE) * TILE + x % TILE
}

/// Tiles touched by a splat at `xy` with `radius`: `[x0, x1) x [y0, y1)` (3DGS `getRect`).
pub fn tile_rect<F: Real>(xy: [F; 2], radius: u32, tiles_x: usize, tiles_y: usize) -> [usize; 4] {
    let r = F::from(radius).unwrap_or_else(F::zero);
    let tile = F::from(TILE).unwrap_or_else(F::one);
    let edge = F::from(TILE - 1).unwrap_or_else(F::zero);
    // `as` truncates toward zero like the C cast; negatives then clamp to 0.
    let trunc = |v: F, hi: usize| -> usize {
        let i = v.to_i64().unwrap_or(0).max(0) as usize;
        i.min(hi)
    };
    [
        trunc((xy[0] - r) / tile, tiles_x),
        trunc((xy[0] + r + edge) / tile, tiles_x),
        trunc((xy[1] - r) / tile, tiles_y),
        trunc((xy[1] + r + edge) / tile, tiles_y),
    ]
}

/// Builds `bins` for an image of `width` x `height` from the projected splats (radius 0 = culled).
pub fn bin_and_sort<F: Real>(
    splats: &[Splat<F>],
    width: usize,
    height: usize,
    bins: &mut TileBins,
) {
    let _span = tracing::trace_span!("splat_bin_sort").entered();
    let tiles_x = width.div_ceil(TILE);
    let tiles_y = height.div_ceil(TILE);
    let n_tiles = tiles_x * tiles_y;
    bins.tiles_x = tiles_x;
    bins.tiles_y = tiles_y;
    let offsets = &mut bins.isect_from_tile;
    offsets.clear();
    offsets.resize(n_tiles + 1, 0);
    for s in splats.iter().filter(|s| s.radius > 0) {
        let [x0, x1, y0, y1] = tile_rect(s.xy, s.radius, tiles_x, tiles_y);
        for ty in y0..y1 {
            for tx in x0..x1 {
                offsets[ty * tiles_x + tx + 1] += 1;
            }
        }
    }
    for t in 0..n_tiles {
        offsets[t + 1] += offsets[t];
    }
    let total = offsets[n_tiles] as usize;
    let list = &mut bins.surfel_from_isect;
    list.clear();
    list.resize(total, 0);
    let mut cursor: Vec<u32> = offsets[..n_tiles].to_vec();
    for (i, s) in splats.iter().enumerate().filter(|(_, s)| s.radius > 0) {
        let [x0, x1, y0, y1] = tile_rect(s.xy, s.radius, tiles_x, tiles_y);
        for ty in y0..y1 {
            for tx in x0..x1 {
                let c = &mut cursor[ty * tiles_x + tx];
                list[*c as usize] = i as u32;
                *c += 1;
            }
        }
    }
    let mut segments: Vec<&mut [u32]> = Vec::with_capacity(n_tiles);
    let mut rest: &mut [u32] = list;
    for t in 0..n_tiles {
        let len = (offsets[t + 1] - offsets[t]) as usize;
        let (head, tail) = rest.split_at_mut(len);
        segments.push(head);
        rest = tail;
    }
    // Each tile's list is in surfel order, so an unstable sort of (depth key, surfel) is the
    // stable sort by depth, on packed integers rather than through the splats per comparison.
    segments
        .into_par_iter()
        .for_each_init(Vec::new, |keys: &mut Vec<u64>, seg| {
            keys.clear();
            keys.extend(seg.iter().map(|&i| {
                let d = splats[i as usize].depth.to_f32().unwrap_or(f32::NAN);
                u64::from(depth_key(d)) << 32 | u64::from(i)
            }));
            keys.sort_unstable();
            for (out, k) in seg.iter_mut().zip(keys.iter()) {
                *out = *k as u32;
            }
        });
}

/// `d` as an unsigned integer in the same order as the floats (negatives below positives).
fn depth_key(d: f32) -> u32 {
    let b = d.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | 0x8000_0000
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rect_matches_the_3dgs_truncation() {
        // A splat at (20.5, 3.2) with radius 5 in a 4 x 3 tile grid: x from (15.5/16 -> 0) to
        // (40.5/16 -> 2), y from (0) to (23.2/16 -> 1).
        assert_eq!(tile_rect([20.5f32, 3.2], 5, 4, 3), [0, 2, 0, 1]);
        // Far off-screen to the left: empty rectangle.
        assert_eq!(tile_rect([-100.0f32, 10.0], 3, 4, 3)[..2], [0, 0]);
        assert_eq!(tile_pixel_index(17, 2, 3), 256 + 2 * 16 + 1);
    }

    #[test]
    fn each_tile_is_the_stable_depth_sort_of_its_splats() {
        let mut rng = scene::rng::SplitMix64::new(7);
        // Depths from a few values (ties keep surfel order) and of both signs.
        let splats: Vec<Splat<f32>> = (0..400)
            .map(|i| Splat {
                xy: [rng.range(-8.0, 72.0) as f32, rng.range(-8.0, 56.0) as f32],
                depth: [3.5f32, -0.25, 1.0, 0.0, 3.5, 1e-3][i % 6] * (1 + i % 3) as f32,
                radius: if i % 11 == 0 {
                    0
                } else {
                    rng.range(1.0, 20.0) as u32
                },
                ..Splat::default()
            })
            .collect();
        let mut bins = TileBins::default();
        bin_and_sort(&splats, 64, 48, &mut bins);
        let mut covered = 0;
        for t in 0..bins.tiles() {
            let (tx, ty) = (t % bins.tiles_x, t / bins.tiles_x);
            let mut expected: Vec<u32> = (0..splats.len() as u32)
                .filter(|&i| {
                    let s = &splats[i as usize];
                    let [x0, x1, y0, y1] = tile_rect(s.xy, s.radius, 4, 3);
                    s.radius > 0 && (x0..x1).contains(&tx) && (y0..y1).contains(&ty)
                })
                .collect();
            expected.sort_by(|&a, &b| {
                splats[a as usize]
                    .depth
                    .total_cmp(&splats[b as usize].depth)
            });
            assert_eq!(
                &bins.surfel_from_isect[bins.range(t)],
                &expected[..],
                "tile {t}"
            );
            covered += expected.len();
        }
        assert!(covered > 400, "{covered} intersections");
    }
}
