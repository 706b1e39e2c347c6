//! Per-image exposure compensation (PGSR's appearance model, ALGORITHM.md section 3): each
//! training image `i` has two scalars `a_i, b_i` (initialised to 0) and the L1 term compares
//! `exp(a_i) * render + b_i` (every pixel, every channel) with the image, while the SSIM term
//! keeps the raw render. Real captures (Tanks and Temples) vary in exposure and white balance
//! between images; without this the surfels bake each image's brightness into view-dependent
//! colour or floaters.
//!
//! The state is per image, not per surfel: densification never touches it, it is carried from
//! the warm-up into stage 2, and it is saved in `checkpoint.bin`. As in PGSR (one `[N, 2]`
//! tensor in one torch Adam), the `2N` values are one dense Adam group with its own step counter:
//! every step updates every image, with a zero gradient for the images not being trained, so
//! their momentum decays rather than stopping dead.
//!
//! Test views (the eval split) and the reported train PSNR are rendered without compensation:
//! the exposure of an unseen image is unknown, and the metrics measure the surfels.

use num_traits::Float;
use splat::adam::{adam_step, AdamSettings, Moments};

/// Learnt exposure of every training image, with its Adam state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Exposure {
    /// `[a_i, b_i]` of training image `i` (index into `scene.train`) at `2i, 2i + 1`. Empty when
    /// exposure compensation is off.
    pub ab: Vec<f32>,
    /// Adam moments of `ab`.
    pub moments: Moments,
    /// Adam step counter of the exposure group (continues across the stage transition).
    pub step: u64,
}

impl Exposure {
    /// Identity exposure (`a = b = 0`) for `images` images.
    pub fn zeros(images: usize) -> Self {
        Self {
            ab: vec![0.0; 2 * images],
            moments: Moments::zeros(2 * images),
            step: 0,
        }
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.ab.len() / 2
    }

    /// Whether there is no image (compensation off).
    pub fn is_empty(&self) -> bool {
        self.ab.is_empty()
    }

    /// Whether the buffers agree (an even count and moments of the same length).
    pub fn is_consistent(&self) -> bool {
        self.ab.len().is_multiple_of(2)
            && self.moments.m.len() == self.ab.len()
            && self.moments.v.len() == self.ab.len()
    }

    /// `[a, b]` of image `i`.
    pub fn get(&self, i: usize) -> [f32; 2] {
        [self.ab[2 * i], self.ab[2 * i + 1]]
    }

    /// One Adam step of every image's `[a, b]` at learning rate `lr`, where image `image` has the
    /// gradient `grad` and every other image a zero gradient.
    pub fn optimiser_step(&mut self, image: usize, grad: [f32; 2], lr: f32) {
        self.step += 1;
        let mut g = vec![0.0; self.ab.len()];
        g[2 * image] = grad[0];
        g[2 * image + 1] = grad[1];
        adam_step(
            &mut self.ab,
            &g,
            &mut self.moments,
            self.step,
            &AdamSettings::default(),
            |_| lr,
        );
    }

    /// The first non-finite value: `(image, value)`.
    pub fn first_non_finite(&self) -> Option<(usize, f32)> {
        self.ab
            .iter()
            .position(|x| !x.is_finite())
            .map(|i| (i / 2, self.ab[i]))
    }

    /// `{name: [a, b]}` for `OUT/exposure.json`, `names` in image order.
    pub fn to_json<'a>(&self, names: impl IntoIterator<Item = &'a str>) -> serde_json::Value {
        let map: serde_json::Map<String, serde_json::Value> = names
            .into_iter()
            .enumerate()
            .take(self.len())
            .map(|(i, name)| {
                let [a, b] = self.get(i);
                (name.to_string(), serde_json::json!([a, b]))
            })
            .collect();
        serde_json::Value::Object(map)
    }
}

/// Writes `exp(a) * rgb + b` into `out` (same length as `rgb`).
pub fn apply<T: Float>(rgb: &[T], a: T, b: T, out: &mut [T]) {
    let scale = a.exp();
    for (o, x) in out.iter_mut().zip(rgb) {
        *o = scale * *x + b;
    }
}

/// Backward of [`apply`]: adds `exp(a) * d_out` into `d_rgb` and returns `[dL/da, dL/db]`
/// (`exp(a) * sum(rgb * d_out)` and `sum(d_out)`, summed in f64).
pub fn backward<T: Float>(rgb: &[T], a: T, d_out: &[T], d_rgb: &mut [T]) -> [T; 2] {
    let scale = a.exp();
    let (mut da, mut db) = (0.0f64, 0.0f64);
    for ((g, x), d) in d_rgb.iter_mut().zip(rgb).zip(d_out) {
        *g = *g + scale * *d;
        let (x, d) = (
            x.to_f64().unwrap_or(f64::NAN),
            d.to_f64().unwrap_or(f64::NAN),
        );
        da += x * d;
        db += d;
    }
    let scale64 = scale.to_f64().unwrap_or(f64::NAN);
    [
        T::from(scale64 * da).unwrap_or_else(T::nan),
        T::from(db).unwrap_or_else(T::nan),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::rng::Xoshiro256PlusPlus;

    /// A smooth objective of the compensated image: `sum(w * c) + 0.5 sum(c^2)`.
    fn objective(rgb: &[f64], a: f64, b: f64, w: &[f64]) -> f64 {
        let mut c = vec![f64::NAN; rgb.len()];
        apply(rgb, a, b, &mut c);
        c.iter().zip(w).map(|(c, w)| w * c + 0.5 * c * c).sum()
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = Xoshiro256PlusPlus::new(11);
        let n = 3 * 7 * 5;
        let rgb: Vec<f64> = (0..n).map(|_| rng.uniform()).collect();
        let w: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
        let (a, b) = (0.23, -0.07);
        let mut c = vec![f64::NAN; n];
        apply(&rgb, a, b, &mut c);
        let d_out: Vec<f64> = c.iter().zip(&w).map(|(c, w)| w + c).collect();
        // backward adds into d_rgb: start from a known value and subtract it below.
        let mut d_rgb = vec![0.5; n];
        let [da, db] = backward(&rgb, a, &d_out, &mut d_rgb);
        let eps = 1e-6;
        let rel = |fd: f64, an: f64| (fd - an).abs() / fd.abs().max(1e-6);
        let fd_a =
            (objective(&rgb, a + eps, b, &w) - objective(&rgb, a - eps, b, &w)) / (2.0 * eps);
        let fd_b =
            (objective(&rgb, a, b + eps, &w) - objective(&rgb, a, b - eps, &w)) / (2.0 * eps);
        let mut worst = rel(fd_a, da).max(rel(fd_b, db));
        assert!(rel(fd_a, da) < 1e-4, "a: fd {fd_a} vs {da}");
        assert!(rel(fd_b, db) < 1e-4, "b: fd {fd_b} vs {db}");
        for i in (0..n).step_by(4) {
            let (mut p, mut m) = (rgb.clone(), rgb.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (objective(&p, a, b, &w) - objective(&m, a, b, &w)) / (2.0 * eps);
            let an = d_rgb[i] - 0.5;
            worst = worst.max(rel(fd, an));
            assert!(rel(fd, an) < 1e-4, "rgb {i}: fd {fd} vs {an}");
        }
        eprintln!("exposure backward: largest relative error {worst:.2e}");
    }

    #[test]
    fn identity_at_zero_and_dense_adam_moves_only_trained_images_first() {
        let rgb = [0.1f32, 0.5, 0.9];
        let mut out = [f32::NAN; 3];
        apply(&rgb, 0.0, 0.0, &mut out);
        assert_eq!(out, rgb);
        let mut e = Exposure::zeros(3);
        assert!(e.is_consistent() && e.len() == 3);
        e.optimiser_step(1, [0.2, -0.1], 1e-3);
        assert_eq!(e.get(0), [0.0, 0.0]);
        assert!((e.get(1)[0] + 1e-3).abs() < 1e-7 && (e.get(1)[1] - 1e-3).abs() < 1e-7);
        // Momentum keeps moving image 1 with a zero gradient, as torch Adam on a dense tensor.
        let before = e.get(1);
        e.optimiser_step(2, [0.0, 0.0], 1e-3);
        assert!(e.get(1)[0] < before[0] && e.get(2) == [0.0, 0.0]);
        let json = e.to_json(["x", "y", "z"]);
        assert_eq!(json["y"].as_array().map(Vec::len), Some(2));
        assert!(e.first_non_finite().is_none());
        e.ab[5] = f32::NAN;
        assert_eq!(e.first_non_finite().map(|x| x.0), Some(2));
    }
}
