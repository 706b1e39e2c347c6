//! Adam over flat parameter buffers (torch semantics, eps 1e-15 as 3DGS uses), with one step
//! counter per parameter group for the bias correction. Rows appended by densification start
//! with zero moments while the group's step counter continues, as 3DGS's optimiser surgery does.
//!
//! Here, below the trainer and the wgpu kernels, so that both step with the same settings,
//! rates and moment types, and the device's Adam has its CPU twin ([`adam_step`]) in reach.

use rayon::prelude::*;

/// First and second moments of one parameter buffer, same length as the buffer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Moments {
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl Moments {
    /// Zero moments for `n` values.
    pub fn zeros(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Keeps the rows (of `row` values each) where `keep[i]`.
    pub fn retain_rows(&mut self, row: usize, keep: &[bool]) {
        retain_rows(&mut self.m, row, keep);
        retain_rows(&mut self.v, row, keep);
    }

    /// Appends `rows` zero rows of `row` values.
    pub fn extend_zero(&mut self, row: usize, rows: usize) {
        self.m.resize(self.m.len() + row * rows, 0.0);
        self.v.resize(self.v.len() + row * rows, 0.0);
    }
}

/// Keeps the rows (of `row` values each) of a flat buffer where `keep[i]`.
pub fn retain_rows<T: Copy>(values: &mut Vec<T>, row: usize, keep: &[bool]) {
    let mut w = 0;
    for (i, k) in keep.iter().enumerate() {
        if *k {
            if w != i {
                values.copy_within(i * row..(i + 1) * row, w * row);
            }
            w += 1;
        }
    }
    values.truncate(w * row);
}

/// The learning rate of each surfel parameter group for one step (the trainer's per-image
/// exposure rate is not a surfel group and stays beside it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupRates {
    pub position: f32,
    pub sh_dc: f32,
    pub sh_rest: f32,
    pub opacity: f32,
    pub scaling: f32,
    pub rotation: f32,
}

/// Adam hyper-parameters shared by every group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamSettings {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamSettings {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-15,
        }
    }
}

/// One Adam step on `params` with gradient `grads` at 1-based `step`; `lr_of(i)` gives the
/// learning rate of value `i` (so groups sharing a buffer, like SH DC and rest, get their own).
pub fn adam_step(
    params: &mut [f32],
    grads: &[f32],
    moments: &mut Moments,
    step: u64,
    settings: &AdamSettings,
    lr_of: impl Fn(usize) -> f32 + Sync,
) {
    let t = step.max(1) as i32;
    let bc1 = 1.0 - f64::from(settings.beta1).powi(t);
    let bc2 = 1.0 - f64::from(settings.beta2).powi(t);
    let step_scale = (1.0 / bc1) as f32;
    let sqrt_bc2 = bc2.sqrt() as f32;
    let (b1, b2, eps) = (settings.beta1, settings.beta2, settings.eps);
    // Chunks large enough that rayon's per-task cost vanishes and the inner loop vectorises.
    const CHUNK: usize = 4096;
    params
        .par_chunks_mut(CHUNK)
        .zip(grads.par_chunks(CHUNK))
        .zip(moments.m.par_chunks_mut(CHUNK))
        .zip(moments.v.par_chunks_mut(CHUNK))
        .enumerate()
        .for_each(|(chunk, (((p, g), m), v))| {
            let base = chunk * CHUNK;
            for i in 0..p.len() {
                m[i] = b1 * m[i] + (1.0 - b1) * g[i];
                v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
                // torch: p -= lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps)
                p[i] -= lr_of(base + i) * step_scale * m[i] / (v[i].sqrt() / sqrt_bc2 + eps);
            }
        });
}

/// The log-linear learning-rate schedule of 3DGS (`get_expon_lr_func` without delay): `init`
/// at step 0, `end` at `max_steps`, geometric in between, `end` afterwards.
pub fn log_linear_lr(step: usize, init: f64, end: f64, max_steps: usize) -> f64 {
    if init <= 0.0 || end <= 0.0 || max_steps == 0 {
        return end.max(0.0);
    }
    let t = (step as f64 / max_steps as f64).clamp(0.0, 1.0);
    (init.ln() * (1.0 - t) + end.ln() * t).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_minimises_a_quadratic_and_matches_torch_first_step() {
        // First step of Adam moves every value by lr * sign(g) (up to eps), as in torch.
        let mut p = vec![1.0f32, -2.0, 0.5];
        let g = vec![0.3f32, -4.0, 0.0];
        let mut m = Moments::zeros(3);
        adam_step(&mut p, &g, &mut m, 1, &AdamSettings::default(), |_| 0.1);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] + 1.9).abs() < 1e-6 && p[2] == 0.5);
        // Minimise sum (p - 3)^2.
        let mut p = vec![0.0f32; 4];
        let mut m = Moments::zeros(4);
        for step in 1..=500 {
            let g: Vec<f32> = p.iter().map(|x| 2.0 * (x - 3.0)).collect();
            adam_step(&mut p, &g, &mut m, step, &AdamSettings::default(), |_| 0.05);
        }
        assert!(p.iter().all(|x| (x - 3.0).abs() < 1e-2), "{p:?}");
    }

    #[test]
    fn schedule_is_log_linear_and_rows_are_retained() {
        assert!((log_linear_lr(0, 1e-2, 1e-4, 100) - 1e-2).abs() < 1e-12);
        assert!((log_linear_lr(50, 1e-2, 1e-4, 100) - 1e-3).abs() < 1e-12);
        assert!((log_linear_lr(200, 1e-2, 1e-4, 100) - 1e-4).abs() < 1e-12);
        let mut v = vec![1, 1, 2, 2, 3, 3];
        retain_rows(&mut v, 2, &[true, false, true]);
        assert_eq!(v, vec![1, 1, 3, 3]);
    }
}
