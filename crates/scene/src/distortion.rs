//! Lens models of the supported inputs and their distortion, in normalised camera coordinates.
//!
//! Every supported model (COLMAP SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV and the
//! instant-ngp `k1 k2 k3 p1 p2` fields) is a special case of the Brown-Conrady model that COLMAP's
//! OPENCV model implements, so one [`Distortion`] covers them all:
//! `r2 = x^2 + y^2`, `radial = k1 r2 + k2 r2^2 + k3 r2^3`,
//! `xd = x + x radial + 2 p1 x y + p2 (r2 + 2 x^2)`, `yd = y + y radial + 2 p2 x y + p1 (r2 + 2 y^2)`.
//! Pixels relate to normalised coordinates through `u = fx x + cx` in the corner convention of
//! `camera` (COLMAP's own), so the distortion never depends on the pixel convention.
//!
//! Undistorting a *point* needs the inverse, found by Newton iterations with the analytic 2x2
//! Jacobian, started at the distorted point (COLMAP's `IterativeUndistortion` does the same with
//! a numeric Jacobian). Undistorting an *image* only needs the forward map (see `undistort`).

use serde::Serialize;

/// Brown-Conrady distortion coefficients (all zero for a pinhole).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    pub p1: f64,
    pub p2: f64,
}

/// Intrinsics of an input camera before undistortion: the ideal pinhole part and the distortion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LensModel {
    /// The model's name as the input file states it (e.g. `SIMPLE_RADIAL`), kept for `info`.
    pub model: String,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: Distortion,
}

impl Distortion {
    /// True when every coefficient is zero (nothing to resample).
    pub fn is_identity(&self) -> bool {
        *self == Self::default()
    }

    /// True when every coefficient is finite.
    pub fn is_finite(&self) -> bool {
        [self.k1, self.k2, self.k3, self.p1, self.p2]
            .iter()
            .all(|v| v.is_finite())
    }

    /// Ideal normalised coordinates -> distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let r2 = x * x + y * y;
        let radial = r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        [
            x + x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y + y * radial + 2.0 * self.p2 * x * y + self.p1 * (r2 + 2.0 * y * y),
        ]
    }

    /// Jacobian of [`Self::distort`] as `[[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]`.
    fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let radial = r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r2
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let (dr2x, dr2y) = (2.0 * x, 2.0 * y);
        [
            [
                1.0 + radial + x * dradial * dr2x + 2.0 * self.p1 * y + self.p2 * (dr2x + 4.0 * x),
                x * dradial * dr2y + 2.0 * self.p1 * x + self.p2 * dr2y,
            ],
            [
                y * dradial * dr2x + 2.0 * self.p2 * y + self.p1 * dr2x,
                1.0 + radial + y * dradial * dr2y + 2.0 * self.p2 * x + self.p1 * (dr2y + 4.0 * y),
            ],
        ]
    }

    /// Distorted normalised coordinates -> ideal ones, by Newton iterations. Returns `None` when
    /// the iteration does not converge (a point outside the region where the model is invertible).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<[f64; 2]> {
        if self.is_identity() {
            return Some([xd, yd]);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let [fx, fy] = self.distort(x, y);
            let (rx, ry) = (fx - xd, fy - yd);
            if rx * rx + ry * ry < 1e-26 {
                return Some([x, y]);
            }
            let [[a, b], [c, d]] = self.jacobian(x, y);
            let det = a * d - b * c;
            // Also catches a NaN determinant.
            if det.abs().partial_cmp(&1e-12) != Some(std::cmp::Ordering::Greater) {
                return None;
            }
            x -= (d * rx - b * ry) / det;
            y -= (a * ry - c * rx) / det;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        let [fx, fy] = self.distort(x, y);
        ((fx - xd).hypot(fy - yd) < 1e-9).then_some([x, y])
    }
}

impl LensModel {
    /// Distorted pixel (continuous, corner convention) -> ideal pinhole pixel with the same
    /// `fx, fy, cx, cy`. `None` where the distortion cannot be inverted.
    pub fn undistort_pixel(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let [x, y] = self.distortion.undistort(xd, yd)?;
        Some([self.fx * x + self.cx, self.fy * y + self.cy])
    }

    /// Ideal pinhole pixel -> distorted pixel (the map an image resampler needs).
    pub fn distort_pixel(&self, u: f64, v: f64) -> [f64; 2] {
        let x = (u - self.cx) / self.fx;
        let y = (v - self.cy) / self.fy;
        let [xd, yd] = self.distortion.distort(x, y);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OPENCV: Distortion = Distortion {
        k1: 0.0578,
        k2: -0.0784,
        k3: 0.01,
        p1: -0.0017,
        p2: -0.0021,
    };

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = 1e-6;
        for &(x, y) in &[(0.3, -0.2), (-0.5, 0.4), (0.05, 0.6)] {
            let j = OPENCV.jacobian(x, y);
            let dx = {
                let (a, b) = (OPENCV.distort(x + h, y), OPENCV.distort(x - h, y));
                [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)]
            };
            let dy = {
                let (a, b) = (OPENCV.distort(x, y + h), OPENCV.distort(x, y - h));
                [(a[0] - b[0]) / (2.0 * h), (a[1] - b[1]) / (2.0 * h)]
            };
            assert!((j[0][0] - dx[0]).abs() < 1e-8 && (j[1][0] - dx[1]).abs() < 1e-8);
            assert!((j[0][1] - dy[0]).abs() < 1e-8 && (j[1][1] - dy[1]).abs() < 1e-8);
        }
    }

    #[test]
    fn newton_inverts_the_distortion() {
        for i in 0..50 {
            let x = -0.6 + 0.024 * f64::from(i);
            let y = 0.45 - 0.017 * f64::from(i);
            let [xd, yd] = OPENCV.distort(x, y);
            let [ux, uy] = OPENCV.undistort(xd, yd).expect("converges");
            assert!((ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10, "{x} {y}");
        }
    }

    #[test]
    fn pixel_maps_are_inverse_and_fix_the_principal_point() {
        let lens = LensModel {
            model: "SIMPLE_RADIAL".into(),
            width: 720,
            height: 1280,
            fx: 1105.1,
            fy: 1105.1,
            cx: 360.0,
            cy: 640.0,
            distortion: Distortion {
                k1: 0.0578,
                ..Distortion::default()
            },
        };
        assert_eq!(lens.distort_pixel(360.0, 640.0), [360.0, 640.0]);
        let d = lens.distort_pixel(10.5, 1270.5);
        // Positive k1 pushes points outward.
        assert!(d[0] < 10.5 && d[1] > 1270.5);
        let u = lens.undistort_pixel(d[0], d[1]).expect("converges");
        assert!((u[0] - 10.5).abs() < 1e-8 && (u[1] - 1270.5).abs() < 1e-8);
    }
}
