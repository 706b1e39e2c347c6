//! Texture optimisation: the texels are the only parameters, fitted to the training images with
//! `(1 - lambda) L1 + lambda (1 - SSIM)` (the 3DGS photometric loss; SSIM is `train`'s 3DGS
//! variant with its hand-written backward) and Adam.
//!
//! One training view per iteration, views visited in a seeded shuffled order each epoch. The
//! gradient of a view reaches only the texels its fetch reads, so Adam is sparse ("lazy"): only
//! those texels' moments and values change in that iteration (the bias correction uses the global
//! step); the learning rate decays exponentially to 1% over the run. Texels are kept in [0, 1].
//! Only texels the bake marked as constrained are optimised. Pixels on an edge of a view
//! (silhouette, depth discontinuity) are left out of the loss. Every scatter and update runs in a
//! fixed order, so a run is deterministic for a fixed thread count (the texture does not depend
//! on it at all; only the reported loss sums may differ in the last bits). After the last step,
//! the texels no training pixel constrains are filled again by push-pull from the optimised ones.

use crate::fetch::{render, render_backward, touched_texels, Texture, ViewFetch};
use crate::fill::push_pull;
use crate::TextureError;
use num_traits::Float;
use scene::rng::SplitMix64;

const BETA1: f32 = 0.9;
const BETA2: f32 = 0.999;
const EPS: f32 = 1e-8;
/// The learning rate decays exponentially to this fraction of `lr` at the last iteration.
const LR_FINAL_RATIO: f32 = 0.01;

/// How to optimise.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiseOptions {
    pub iterations: usize,
    /// Initial Adam learning rate (texel values are in [0, 1]); it decays exponentially to 1% of
    /// this at the last iteration.
    pub lr: f32,
    /// Weight of D-SSIM in the loss (0: L1 only).
    pub lambda_ssim: f32,
    /// Colour of pixels that see no face.
    pub background: [f32; 3],
    pub seed: u64,
}

impl Default for OptimiseOptions {
    fn default() -> Self {
        Self {
            iterations: 3000,
            lr: 0.005,
            lambda_ssim: 0.2,
            background: [1.0; 3],
            seed: 0,
        }
    }
}

/// A training view: its texel fetch and its image (HWC RGB in [0, 1], `fetch.width x
/// fetch.height`).
#[derive(Clone, Copy, Debug)]
pub struct TrainView<'a> {
    pub name: &'a str,
    pub fetch: &'a ViewFetch,
    pub image: &'a [f32],
}

/// What the optimisation did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OptimiseReport {
    pub iterations: usize,
    /// Mean loss over the first epoch (one visit of each view), and over the last one.
    pub first_epoch_loss: f64,
    pub last_epoch_loss: f64,
}

/// Loss of one view and its gradient with respect to the rendered image.
///
/// `rendered` and `target` are HWC RGB `width x height`; `grad_image` gets `dL/drendered`.
/// Pixels with `ignore[pixel]` (an empty slice: none) are left out of the L1 term and get no
/// gradient (SSIM, a windowed statistic, still sees them).
#[allow(clippy::too_many_arguments)]
pub fn image_loss<T: Float + Send + Sync>(
    rendered: &[T],
    target: &[T],
    width: usize,
    height: usize,
    lambda_ssim: T,
    ignore: &[bool],
    grad_image: &mut [T],
) -> T {
    let n = T::from(rendered.len()).unwrap_or_else(T::one);
    let one = T::one();
    let mut l1 = T::zero();
    for (i, ((g, &r), &t)) in grad_image.iter_mut().zip(rendered).zip(target).enumerate() {
        let d = r - t;
        *g = T::zero();
        if d != T::zero() && !ignore.get(i / 3).copied().unwrap_or(false) {
            l1 = l1 + d.abs();
            *g = (one - lambda_ssim) * d.signum() / n;
        }
    }
    let mut loss = (one - lambda_ssim) * l1 / n;
    if lambda_ssim > T::zero() {
        let mut grad_ssim = vec![T::zero(); rendered.len()];
        let ssim = train::losses::ssim_backward(rendered, target, width, height, 3, &mut grad_ssim);
        loss = loss + lambda_ssim * (one - ssim);
        for (i, (g, &s)) in grad_image.iter_mut().zip(&grad_ssim).enumerate() {
            if !ignore.get(i / 3).copied().unwrap_or(false) {
                *g = *g - lambda_ssim * s;
            }
        }
    }
    loss
}

/// Loss of one view for `texture` (edge pixels left out of L1) and its gradient with respect to
/// the texels, added into `grad_texture`. `rendered` and `grad_image` are scratch buffers of
/// `width * height * 3`.
#[allow(clippy::too_many_arguments)]
pub fn view_loss_and_gradient<T: Float + Send + Sync>(
    fetch: &ViewFetch,
    texture: &[T],
    target: &[T],
    background: [T; 3],
    lambda_ssim: T,
    rendered: &mut [T],
    grad_image: &mut [T],
    grad_texture: &mut [T],
) -> T {
    render(fetch, texture, background, rendered);
    // Edge pixels are left out of the loss (see `ViewFetch::edge`).
    let mut ignore = Vec::new();
    if fetch.edge.iter().any(|&e| e) {
        ignore = vec![false; fetch.width * fetch.height];
        for (&p, _) in fetch.pixel.iter().zip(&fetch.edge).filter(|(_, &e)| e) {
            ignore[p as usize] = true;
        }
    }
    let loss = image_loss(
        rendered,
        target,
        fetch.width,
        fetch.height,
        lambda_ssim,
        &ignore,
        grad_image,
    );
    render_backward(fetch, grad_image, grad_texture);
    loss
}

/// Optimises `texture` against `views` (see the module docs); `set` marks the texels some
/// training pixel constrains (from the bake), the others are refilled at the end. `progress` is
/// called after every iteration with its index and loss.
pub fn optimise(
    texture: &mut Texture,
    set: &[bool],
    views: &[TrainView<'_>],
    options: &OptimiseOptions,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<OptimiseReport, TextureError> {
    let _span = tracing::trace_span!("texture_optimise").entered();
    let size = texture.size as usize;
    let mut report = OptimiseReport {
        iterations: options.iterations,
        ..OptimiseReport::default()
    };
    if views.is_empty() || options.iterations == 0 {
        return Ok(report);
    }
    for v in views {
        if v.image.len() != 3 * v.fetch.width * v.fetch.height || v.fetch.size != texture.size {
            return Err(TextureError::ImageSize {
                view: v.name.to_string(),
                got_w: (v.image.len() / 3 / v.fetch.height.max(1)) as u32,
                got_h: v.fetch.height as u32,
                want_w: v.fetch.width as u32,
                want_h: v.fetch.height as u32,
            });
        }
    }
    // Only constrained texels are optimised; the others are refilled from them at the end.
    let touched: Vec<Vec<u32>> = views
        .iter()
        .map(|v| {
            let mut t = touched_texels(v.fetch);
            t.retain(|&t| set.get(t as usize).copied().unwrap_or(false));
            t
        })
        .collect();
    let mut grad = vec![0.0f32; texture.data.len()];
    let mut m = vec![0.0f32; texture.data.len()];
    let mut v2 = vec![0.0f32; texture.data.len()];
    let largest = views
        .iter()
        .map(|v| 3 * v.fetch.width * v.fetch.height)
        .max()
        .unwrap_or(0);
    let mut rendered = vec![0.0f32; largest];
    let mut grad_image = vec![0.0f32; largest];
    let mut rng = SplitMix64::new(options.seed);
    let mut order: Vec<usize> = Vec::new();
    let epoch = views.len();
    let mut first = Vec::with_capacity(epoch);
    let mut last = std::collections::VecDeque::with_capacity(epoch);
    let (mut bias1, mut bias2) = (1.0f32, 1.0f32);
    for it in 0..options.iterations {
        if order.is_empty() {
            order = (0..views.len()).collect();
            rng.shuffle(&mut order);
            order.reverse();
        }
        let vi = order.pop().unwrap_or(0);
        let view = &views[vi];
        let n = 3 * view.fetch.width * view.fetch.height;
        let loss = view_loss_and_gradient(
            view.fetch,
            &texture.data,
            view.image,
            options.background,
            options.lambda_ssim,
            &mut rendered[..n],
            &mut grad_image[..n],
            &mut grad,
        );
        let loss = f64::from(loss);
        if !loss.is_finite() {
            return Err(TextureError::NonFinite {
                iteration: it,
                view: view.name.to_string(),
                loss,
            });
        }
        bias1 *= BETA1;
        bias2 *= BETA2;
        // Exponential decay from lr to lr / 100: large early steps correct a poor start, small
        // late ones let the per-view noise of the stochastic L1 gradient average out.
        let progress_01 = it as f32 / options.iterations.max(2).saturating_sub(1) as f32;
        let lr = options.lr * (LR_FINAL_RATIO.ln() * progress_01).exp();
        let step = lr / (1.0 - bias1);
        let correct2 = 1.0 / (1.0 - bias2);
        for &t in &touched[vi] {
            for c in 0..3 {
                let i = 3 * t as usize + c;
                let g = grad[i];
                grad[i] = 0.0;
                m[i] = BETA1 * m[i] + (1.0 - BETA1) * g;
                v2[i] = BETA2 * v2[i] + (1.0 - BETA2) * g * g;
                let update = step * m[i] / ((v2[i] * correct2).sqrt() + EPS);
                texture.data[i] = (texture.data[i] - update).clamp(0.0, 1.0);
            }
        }
        if first.len() < epoch {
            first.push(loss);
        }
        if last.len() == epoch {
            last.pop_front();
        }
        last.push_back(loss);
        progress(it, loss);
    }
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
        s / n.max(1) as f64
    };
    report.first_epoch_loss = mean(&mut first.iter().copied());
    report.last_epoch_loss = mean(&mut last.iter().copied());
    push_pull(&mut texture.data, set, size, options.background);
    Ok(report)
}
