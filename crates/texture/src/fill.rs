//! Push-pull filling of the texels no training pixel constrains.
//!
//! Texels are either set (some view's bilinear footprint reads them) or unset: texels between
//! sparse samples when the texture is finer than the images, texels of faces no view sees, and
//! the gutters between charts. Unset texels must still hold sensible colours, because a test view
//! may read them (a finer footprint, a face seen only from the test side, bilinear taps across a
//! chart border). Push: a pyramid halves the texture level by level, each coarse texel the mean of
//! its set children (set if any child is). Pull: from the coarsest level down, every unset texel
//! takes the bilinear interpolation of the (by then complete) level above. Set texels are never
//! changed, so filling is idempotent and does not undo the optimiser's work.

use rayon::prelude::*;

/// Bilinear sample of a complete `side x side` RGB level at continuous texel coordinates.
fn bilinear(level: &[f32], side: usize, x: f32, y: f32) -> [f32; 3] {
    let clamp = |v: f32| v.clamp(0.0, (side - 1) as f32);
    let (x, y) = (clamp(x - 0.5), clamp(y - 0.5));
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(side - 1), (y0 + 1).min(side - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |i: usize, j: usize, c: usize| level[3 * (j * side + i) + c];
    std::array::from_fn(|c| {
        (1.0 - fy) * ((1.0 - fx) * at(x0, y0, c) + fx * at(x1, y0, c))
            + fy * ((1.0 - fx) * at(x0, y1, c) + fx * at(x1, y1, c))
    })
}

/// Fills every texel with `set[texel] == false` of the `size x size` RGB texture `data` (see the
/// module docs). `size` is a power of two. With no texel set, the texture becomes `fallback`.
pub fn push_pull(data: &mut [f32], set: &[bool], size: usize, fallback: [f32; 3]) {
    let _span = tracing::trace_span!("push_pull").entered();
    if !set.iter().any(|&s| s) {
        for px in data.chunks_exact_mut(3) {
            px.copy_from_slice(&fallback);
        }
        return;
    }
    // levels[0] is a copy of the texture; each next one is half the side.
    let mut levels: Vec<(Vec<f32>, Vec<bool>, usize)> = vec![(data.to_vec(), set.to_vec(), size)];
    while levels.last().is_some_and(|l| l.2 > 1) {
        let (fine, fine_set, side) = levels.last().map_or((&[][..], &[][..], 1), |l| {
            (l.0.as_slice(), l.1.as_slice(), l.2)
        });
        let half = side / 2;
        let (colour, valid): (Vec<[f32; 3]>, Vec<bool>) = (0..half * half)
            .into_par_iter()
            .map(|n| {
                let (i, j) = (n % half, n / half);
                let mut sum = [0.0f32; 3];
                let mut count = 0u32;
                for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let t = (2 * j + dj) * side + 2 * i + di;
                    if fine_set[t] {
                        count += 1;
                        for c in 0..3 {
                            sum[c] += fine[3 * t + c];
                        }
                    }
                }
                if count == 0 {
                    ([0.0; 3], false)
                } else {
                    (sum.map(|s| s / count as f32), true)
                }
            })
            .unzip();
        levels.push((colour.into_iter().flatten().collect(), valid, half));
    }
    // Pull: the top level (1 x 1) is set because some texel is.
    for l in (0..levels.len() - 1).rev() {
        let (upper, rest) = levels.split_at_mut(l + 1);
        let (coarse, coarse_side) = (&rest[0].0, rest[0].2);
        let (fine, fine_set, side) = (&mut upper[l].0, &mut upper[l].1, upper[l].2);
        fine.par_chunks_mut(3)
            .zip(fine_set.par_iter_mut())
            .enumerate()
            .filter(|(_, (_, s))| !**s)
            .for_each(|(n, (px, s))| {
                let (i, j) = (n % side, n / side);
                // Texel centre (i + 0.5) of this level is at (i + 0.5) / 2 on the next.
                let c = bilinear(
                    coarse,
                    coarse_side,
                    (i as f32 + 0.5) / 2.0,
                    (j as f32 + 0.5) / 2.0,
                );
                px.copy_from_slice(&c);
                *s = true;
            });
    }
    data.copy_from_slice(&levels[0].0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_texels_are_kept_and_holes_take_nearby_colours() {
        let size = 16;
        let mut data = vec![f32::NAN; size * size * 3];
        let mut set = vec![false; size * size];
        // Left half red, right half blue, with holes everywhere in a checkerboard.
        for j in 0..size {
            for i in 0..size {
                if (i + j) % 2 == 0 {
                    let t = j * size + i;
                    set[t] = true;
                    let c = if i < size / 2 {
                        [1.0, 0.0, 0.0]
                    } else {
                        [0.0, 0.0, 1.0]
                    };
                    data[3 * t..3 * t + 3].copy_from_slice(&c);
                }
            }
        }
        let before = data.clone();
        push_pull(&mut data, &set, size, [0.5; 3]);
        assert!(data.iter().all(|v| v.is_finite()));
        for t in 0..size * size {
            if set[t] {
                assert_eq!(data[3 * t..3 * t + 3], before[3 * t..3 * t + 3]);
            }
        }
        // A hole deep in the red half is red, one deep in the blue half is blue.
        let red = 3 * (5 * size + 2);
        assert!(
            data[red] > 0.9 && data[red + 2] < 0.1,
            "{:?}",
            &data[red..red + 3]
        );
        let blue = 3 * (5 * size + 13);
        assert!(data[blue] < 0.1 && data[blue + 2] > 0.9);
    }

    #[test]
    fn nothing_set_gives_the_fallback() {
        let mut data = vec![0.3f32; 4 * 4 * 3];
        push_pull(&mut data, &[false; 16], 4, [0.5, 0.6, 0.7]);
        assert_eq!(&data[..3], &[0.5, 0.6, 0.7]);
    }
}
