//! Image resampling for loading: bilinear undistortion to an ideal pinhole and area-filter
//! downscaling. Both work on interleaved f32 planes with any channel count (RGB images and
//! single-channel masks go through the same code, so a mask stays aligned with its image).
//!
//! Undistortion keeps the size and the intrinsics `fx, fy, cx, cy`: each output pixel centre is
//! mapped through the forward distortion and the source is sampled bilinearly there. Samples
//! that fall outside the source take the nearest border pixel (COLMAP's undistorter would crop
//! instead, which changes the intrinsics; the few border pixels of a mild distortion are not worth
//! it).
//!
//! Downscaling is an exact box ("area") filter for any ratio: output pixel i covers source
//! `[i w/W, (i+1) w/W)` and averages the source pixels weighted by their overlap, done
//! separably (rows, then columns). For integer factors this is the plain block mean that
//! PIL/OpenCV `INTER_AREA` produce.
//!
//! Both are single-threaded on purpose: the loader runs them inside its parallel loop over
//! views, and nested parallelism only added scheduling overhead there.

use crate::distortion::LensModel;

/// An interleaved plane: `data[(y * width + x) * channels + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    pub width: u32,
    pub height: u32,
    pub channels: usize,
    pub data: Vec<f32>,
}

impl Plane {
    fn at(&self, x: usize, y: usize, c: usize) -> f32 {
        self.data[(y * self.width as usize + x) * self.channels + c]
    }
}

/// Resamples `src` (an image taken through `lens`, same size as the lens) to the ideal pinhole
/// with the lens's `fx, fy, cx, cy`. Identity distortion returns the input unchanged.
pub fn undistort(src: Plane, lens: &LensModel) -> Plane {
    if lens.distortion.is_identity() {
        return src;
    }
    let (w, h, ch) = (src.width as usize, src.height as usize, src.channels);
    let mut out = vec![0.0f32; src.data.len()];
    for (j, row) in out.chunks_mut(w * ch).enumerate() {
        for i in 0..w {
            let [ud, vd] = lens.distort_pixel(i as f64 + 0.5, j as f64 + 0.5);
            // Continuous (corner) coordinates -> pixel-index coordinates, clamped to the border.
            let x = (ud - 0.5).clamp(0.0, (w - 1) as f64);
            let y = (vd - 0.5).clamp(0.0, (h - 1) as f64);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
            for c in 0..ch {
                let top = src.at(x0, y0, c) * (1.0 - fx) + src.at(x1, y0, c) * fx;
                let bottom = src.at(x0, y1, c) * (1.0 - fx) + src.at(x1, y1, c) * fx;
                row[i * ch + c] = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
    Plane { data: out, ..src }
}

/// Overlap weights of an area filter from `n` source samples to `m` output samples:
/// for each output sample, `(first source index, weights)` summing to one.
fn area_weights(n: usize, m: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = n as f64 / m as f64;
    (0..m)
        .map(|i| {
            let (a, b) = (i as f64 * scale, (i + 1) as f64 * scale);
            let first = a.floor() as usize;
            let last = (b.ceil() as usize).min(n);
            let w = (first..last)
                .map(|k| ((b.min(k as f64 + 1.0) - a.max(k as f64)) / scale) as f32)
                .collect();
            (first, w)
        })
        .collect()
}

/// Area-filter resize of `src` to `width` x `height` (both at least 1, at most the source size
/// for a true area filter; larger sizes still produce a nearest-neighbour-like result).
pub fn resize_area(src: Plane, width: u32, height: u32) -> Plane {
    if (width, height) == (src.width, src.height) {
        return src;
    }
    let ch = src.channels;
    let (sw, sh) = (src.width as usize, src.height as usize);
    let (w, h) = (width as usize, height as usize);
    let wx = area_weights(sw, w);
    let wy = area_weights(sh, h);
    // Rows first: sh x w.
    let mut tmp = vec![0.0f32; sh * w * ch];
    for (y, row) in tmp.chunks_mut(w * ch).enumerate() {
        for (x, (first, ws)) in wx.iter().enumerate() {
            for (k, wk) in ws.iter().enumerate() {
                let s = (y * sw + first + k) * ch;
                for c in 0..ch {
                    row[x * ch + c] += wk * src.data[s + c];
                }
            }
        }
    }
    let mut out = vec![0.0f32; h * w * ch];
    for (row, (first, ws)) in out.chunks_mut(w * ch).zip(&wy) {
        for (k, wk) in ws.iter().enumerate() {
            let s = (first + k) * w * ch;
            for (o, v) in row.iter_mut().zip(&tmp[s..s + w * ch]) {
                *o += wk * v;
            }
        }
    }
    Plane {
        width,
        height,
        channels: ch,
        data: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::distortion::Distortion;

    fn ramp(w: u32, h: u32) -> Plane {
        let data = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x + 10 * y) as f32))
            .collect();
        Plane {
            width: w,
            height: h,
            channels: 1,
            data,
        }
    }

    #[test]
    fn integer_factor_is_the_block_mean() {
        let out = resize_area(ramp(4, 4), 2, 2);
        // Block (0..2, 0..2) of x + 10 y has mean 0.5 + 5.
        assert_eq!(out.data, vec![5.5, 7.5, 25.5, 27.5]);
    }

    #[test]
    fn fractional_ratio_preserves_the_mean_of_a_linear_ramp() {
        let src = ramp(7, 5);
        let mean_src: f32 = src.data.iter().sum::<f32>() / src.data.len() as f32;
        let out = resize_area(src, 3, 2);
        let mean_out: f32 = out.data.iter().sum::<f32>() / out.data.len() as f32;
        assert!((mean_src - mean_out).abs() < 1e-4);
        // Brute force: the exact overlap-weighted mean of the source pixels under each output.
        let src = ramp(7, 5);
        let (sx, sy) = (7.0 / 3.0, 5.0 / 2.0);
        let overlap = |a: f64, b: f64, k: usize| (b.min(k as f64 + 1.0) - a.max(k as f64)).max(0.0);
        for j in 0..2 {
            for i in 0..3 {
                let mut acc = 0.0;
                for y in 0..5 {
                    for x in 0..7 {
                        let w = overlap(i as f64 * sx, (i + 1) as f64 * sx, x)
                            * overlap(j as f64 * sy, (j + 1) as f64 * sy, y);
                        acc += w * f64::from(src.data[y * 7 + x]);
                    }
                }
                let expected = acc / (sx * sy);
                assert!((f64::from(out.data[j * 3 + i]) - expected).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn undistortion_moves_content_to_the_ideal_projection() {
        // A source whose value is its own distorted x coordinate: after undistortion, each
        // output pixel must hold distort(u) (the place it was sampled from).
        let lens = LensModel {
            model: "SIMPLE_RADIAL".into(),
            width: 64,
            height: 48,
            fx: 60.0,
            fy: 60.0,
            cx: 32.0,
            cy: 24.0,
            distortion: Distortion {
                k1: 0.05,
                ..Distortion::default()
            },
        };
        let data = (0..48)
            .flat_map(|_| (0..64).map(|x| x as f32 + 0.5))
            .collect();
        let src = Plane {
            width: 64,
            height: 48,
            channels: 1,
            data,
        };
        let out = undistort(src, &lens);
        for &(i, j) in &[(5usize, 7usize), (40, 30), (60, 2)] {
            let [ud, _] = lens.distort_pixel(i as f64 + 0.5, j as f64 + 0.5);
            let ud = ud.clamp(0.5, 63.5);
            assert!(
                (f64::from(out.data[j * 64 + i]) - ud).abs() < 1e-4,
                "{i} {j}"
            );
        }
    }
}
