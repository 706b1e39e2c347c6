//! Random scenes for the kernel tests (this crate's and `gpu-backend`'s, hence public but hidden
//! from the docs): a tilted, off-centre camera looking at a cloud of surfels, most inside the
//! view, some far outside it or behind the camera (culled), with a mix of thin and round, faint
//! and opaque surfels and full degree-3 SH.

use glam::{DMat3, DVec3};
use scene::rng::SplitMix64;
use scene::Camera;
use splat::{Surfels, SH_COEFFS};

/// A camera of `w` x `h` pixels, 4 units from the origin, rotated about a skew axis, with an
/// off-centre principal point.
pub fn camera(w: u32, h: u32) -> Camera {
    let axis = DVec3::new(0.3, 1.0, 0.2).normalize();
    Camera::new(
        "test",
        w,
        h,
        0.9 * f64::from(w),
        0.95 * f64::from(w),
        f64::from(w) / 2.0 + 1.3,
        f64::from(h) / 2.0 - 0.7,
        DMat3::from_axis_angle(axis, 0.7),
        DVec3::new(0.1, -0.2, 4.0),
    )
    .expect("test camera")
}

/// `n` random surfels around the origin (15% spread wide enough to be culled or off-screen).
pub fn random_surfels(seed: u64, n: usize) -> Surfels {
    let mut rng = SplitMix64::new(seed);
    let mut s = Surfels::default();
    for _ in 0..n {
        let spread = if rng.next_u32() % 100 < 15 { 6.0 } else { 1.2 };
        let mean = [0, 1, 2].map(|_| rng.range_f32(-spread, spread));
        let rotation = [0, 1, 2, 3].map(|_| rng.range_f32(-1.0, 1.0));
        let thin = (rng.next_u32() % 3) as usize;
        let log_scale = [0, 1, 2].map(|k| {
            if k == thin {
                rng.range_f32(-5.0, -4.0)
            } else {
                rng.range_f32(-3.5, -1.3)
            }
        });
        let logit = rng.range_f32(-3.0, 4.0);
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        for (k, c) in sh.iter_mut().enumerate() {
            let amp = if k == 0 { 1.2 } else { 0.3 };
            *c = [0, 1, 2].map(|_| rng.range_f32(-amp, amp));
        }
        s.push(mean, rotation, log_scale, logit, &sh);
    }
    s
}
