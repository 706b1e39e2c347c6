//! The report's images: an 8-bit RGB picture, the colour maps that turn measurements into
//! colours, and PNG output.
//!
//! Maps: viridis for depth (perceptually uniform, readable in grey), inferno for image error
//! (dark = right, so a good render is a dark panel), and a blue-white-red diverging map for
//! signed distance (inside blue, outside red, white on the surface). The sequential maps are
//! piecewise-linear through nine samples of matplotlib's tables, close enough for a glance.

use anyhow::Context;
use std::path::Path;

/// Row-major RGB, 3 bytes a pixel.
pub struct Picture {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Picture {
    /// A picture whose pixel `n` (row-major) has colour `colour(n)` in [0, 1].
    pub fn from_fn(width: u32, height: u32, colour: impl Fn(usize) -> [f32; 3]) -> Self {
        let n = width as usize * height as usize;
        let rgb = (0..n).flat_map(|i| colour(i).map(to_byte)).collect();
        Self { width, height, rgb }
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        image::save_buffer(
            path,
            &self.rgb,
            self.width,
            self.height,
            image::ExtendedColorType::Rgb8,
        )
        .with_context(|| format!("writing {}", path.display()))
    }
}

fn to_byte(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

const VIRIDIS: [[f32; 3]; 9] = [
    [0.267, 0.005, 0.329],
    [0.279, 0.175, 0.483],
    [0.230, 0.322, 0.546],
    [0.173, 0.449, 0.558],
    [0.128, 0.567, 0.551],
    [0.135, 0.659, 0.518],
    [0.360, 0.786, 0.388],
    [0.677, 0.864, 0.190],
    [0.993, 0.906, 0.144],
];

const INFERNO: [[f32; 3]; 9] = [
    [0.001, 0.000, 0.014],
    [0.122, 0.047, 0.283],
    [0.331, 0.059, 0.429],
    [0.533, 0.134, 0.416],
    [0.729, 0.212, 0.333],
    [0.891, 0.347, 0.199],
    [0.976, 0.553, 0.039],
    [0.975, 0.780, 0.204],
    [0.988, 0.998, 0.645],
];

/// Blue (inside) and red (outside) ends of the diverging map.
pub const INSIDE: [f32; 3] = [0.13, 0.40, 0.67];
pub const OUTSIDE: [f32; 3] = [0.70, 0.09, 0.17];

fn ramp(table: &[[f32; 3]], t: f32) -> [f32; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (table.len() - 1) as f32;
    let k = (x.floor() as usize).min(table.len() - 2);
    let f = x - k as f32;
    std::array::from_fn(|c| table[k][c] * (1.0 - f) + table[k + 1][c] * f)
}

/// Viridis at `t` in [0, 1] (clamped).
pub fn viridis(t: f32) -> [f32; 3] {
    ramp(&VIRIDIS, t)
}

/// Inferno at `t` in [0, 1] (clamped).
pub fn inferno(t: f32) -> [f32; 3] {
    ramp(&INFERNO, t)
}

/// Blue at `t = -1`, white at 0, red at `t = 1` (clamped).
pub fn diverging(t: f32) -> [f32; 3] {
    let t = if t.is_finite() {
        t.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let end = if t < 0.0 { INSIDE } else { OUTSIDE };
    let a = t.abs();
    end.map(|e| 1.0 - a + a * e)
}

/// `colour` scaled by `shade`.
pub fn shaded(colour: [f32; 3], shade: f32) -> [f32; 3] {
    colour.map(|c| c * shade)
}

/// `colour` composited with opacity `alpha` over `background`.
pub fn over(colour: [f32; 3], alpha: f32, background: [f32; 3]) -> [f32; 3] {
    let a = alpha.clamp(0.0, 1.0);
    std::array::from_fn(|c| colour[c] * a + background[c] * (1.0 - a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_colour_maps_hit_their_ends_and_the_diverging_map_is_white_at_zero() {
        assert_eq!(viridis(0.0), VIRIDIS[0]);
        assert_eq!(viridis(2.0), VIRIDIS[8]);
        assert_eq!(inferno(f32::NAN), INFERNO[0]);
        assert_eq!(diverging(0.0), [1.0; 3]);
        assert_eq!(diverging(-1.0), INSIDE);
        assert_eq!(diverging(5.0), OUTSIDE);
        let mid = viridis(0.5);
        assert!((0..3).all(|c| (mid[c] - VIRIDIS[4][c]).abs() < 1e-6));
    }
}
