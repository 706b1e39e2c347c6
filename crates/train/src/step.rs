//! The pieces of one training iteration as plain functions, so the trainer, the benchmarks and
//! the CPU backend compose the same steps: losses of a rendered view with their gradients
//! with respect to the render's outputs (and the view's exposure, when compensated), and the
//! Adam update of every parameter group.

use crate::backend::MaskTerm;
use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::losses::multiview::{geometric_loss, ncc_loss, MultiViewScratch, NccInputs};
use crate::losses::photometric::rgb_loss_exposed;
use crate::losses::ssim::SsimScratch;
use crate::losses::{depth_normal_loss, rgb_loss, scale_loss};
use crate::model::Model;
use scene::rng::Xoshiro256PlusPlus;
use splat::adam::{adam_step, log_linear_lr, AdamSettings, GroupRates};
use splat::mask_loss::mask_loss;
use splat::multiview::MultiViewSettings;
use splat::multiview::{grey_size, sample_pixels, MultiViewError, ViewPair};
use splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;
use splat::{CameraF, RenderOutput, SurfelGrads, SH_COEFFS};

/// Loss values of one iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossValues {
    pub total: f64,
    pub l1: f64,
    pub ssim: f64,
    pub scale: f64,
    pub single_view: f64,
    /// Multi-view geometric loss (0 when off or without a neighbour).
    pub geometric: f64,
    /// Multi-view NCC loss (0 when off or without a neighbour).
    pub ncc: f64,
    /// Mask loss (0 when off).
    pub mask: f64,
}

/// Upstream gradients of the render outputs (empty = none), reused between iterations.
#[derive(Clone, Debug, Default)]
pub struct OutputGrads {
    pub d_rgb: Vec<f32>,
    pub d_normal: Vec<f32>,
    pub d_depth: Vec<f32>,
    pub d_distance: Vec<f32>,
    /// Written by the mask loss only (empty when it is off).
    pub d_alpha: Vec<f32>,
    /// Gradient of the view's exposure `[a, b]` (zero without exposure compensation).
    pub d_exposure: [f32; 2],
    ssim: SsimScratch<f32>,
    /// The render's depth normal times its alpha.
    depth_normal: Vec<f32>,
    d_depth_normal: Vec<f32>,
    difference_grads: splat::DifferenceGrads<f32>,
    /// The exposure-compensated render (empty without compensation).
    compensated: Vec<f32>,
}

/// Photometric and single-view losses of `out` against the ground truth `gt` (HWC RGB), with
/// `edge_weight` the single-view weight map of the view (see `losses::edge_weight`).
/// `single_view_weight` (0: off) weights the depth-normal term. With `exposure` (the view's `[a, b]`) the L1
/// term compares `exp(a) rgb + b` with `gt` (SSIM keeps the raw render, PGSR) and
/// `grads.d_exposure` receives its gradient; `LossValues::l1` is then the compensated L1.
#[allow(clippy::too_many_arguments)]
pub fn image_losses(
    out: &RenderOutput,
    gt: &[f32],
    camera: &CameraF<f32>,
    edge_weight: &[f32],
    lambda_dssim: f32,
    single_view_weight: f32,
    exposure: Option<[f32; 2]>,
    grads: &mut OutputGrads,
) -> Result<LossValues, splat::RenderError> {
    let (w, h) = (out.width, out.height);
    let n = w * h;
    grads.d_rgb.resize(3 * n, 0.0);
    grads.d_exposure = [0.0; 2];
    let lambda = lambda_dssim;
    let rgb = match exposure {
        None => {
            grads.compensated.clear();
            rgb_loss(
                &out.rgb,
                gt,
                w,
                h,
                3,
                lambda,
                &mut grads.d_rgb,
                &mut grads.ssim,
            )
        }
        Some(ab) => {
            grads.compensated.resize(3 * n, 0.0);
            let (rgb, d_ab) = rgb_loss_exposed(
                &out.rgb,
                gt,
                w,
                h,
                3,
                lambda,
                ab,
                &mut grads.d_rgb,
                &mut grads.ssim,
                &mut grads.compensated,
            );
            grads.d_exposure = d_ab;
            rgb
        }
    };
    let mut values = LossValues {
        total: f64::from(rgb.total),
        l1: f64::from(rgb.l1),
        ssim: f64::from(rgb.ssim),
        ..LossValues::default()
    };
    grads.d_normal.clear();
    grads.d_depth.clear();
    grads.d_distance.clear();
    if single_view_weight > 0.0 {
        splat::depth_normal_into(&out.depth, camera, &mut grads.depth_normal)?;
        // depth_normal * detached alpha, as PGSR.
        for (i, v) in grads.depth_normal.iter_mut().enumerate() {
            *v *= out.alpha[i / 3];
        }
        grads.d_normal.resize(3 * n, 0.0);
        grads.d_normal.fill(0.0);
        grads.d_depth_normal.resize(3 * n, 0.0);
        grads.d_depth_normal.fill(0.0);
        let weight = single_view_weight;
        let sv = depth_normal_loss(
            &out.normal,
            &grads.depth_normal,
            edge_weight,
            weight,
            &mut grads.d_normal,
            &mut grads.d_depth_normal,
        );
        for (i, g) in grads.d_depth_normal.iter_mut().enumerate() {
            *g *= out.alpha[i / 3];
        }
        splat::depth_normal_backward_into(
            &out.depth,
            camera,
            &grads.d_depth_normal,
            &mut grads.difference_grads,
            &mut grads.d_depth,
        )?;
        for (g, a) in grads.d_depth.iter_mut().zip(&out.alpha) {
            if *a < DEPTH_GRADIENT_MIN_ALPHA {
                *g = 0.0;
            }
        }
        values.single_view = f64::from(sv);
        values.total += f64::from(weight * sv);
    }
    Ok(values)
}

/// Gradients and scratch of the multi-view losses, reused between iterations.
#[derive(Clone, Debug, Default)]
pub struct MultiViewGrads {
    /// Upstream gradient of the neighbour render's plane depth (empty = none).
    pub d_depth: Vec<f32>,
    reference_d_depth: Vec<f32>,
    reference_d_normal: Vec<f32>,
    reference_d_distance: Vec<f32>,
    scratch: MultiViewScratch<f32>,
}

/// The neighbour side of the multi-view losses.
#[derive(Clone, Copy, Debug)]
pub struct MultiViewInputs<'a> {
    pub reference: &'a scene::Camera,
    pub neighbour: &'a scene::Camera,
    /// The neighbour's render (same settings as the reference's).
    pub neighbour_out: &'a RenderOutput,
    /// Grey images of both views at `splat::multiview::grey_size(.., settings.ncc_scale)`.
    pub reference_grey: &'a [f32],
    pub neighbour_grey: &'a [f32],
}

/// Adds `src` to `dst` where the render's alpha allows a plane-depth gradient.
fn add_where_covered(dst: &mut Vec<f32>, src: &[f32], alpha: &[f32], channels: usize) {
    dst.resize(src.len(), 0.0);
    for (i, (d, s)) in dst.iter_mut().zip(src).enumerate() {
        if alpha[i / channels] >= DEPTH_GRADIENT_MIN_ALPHA {
            *d += *s;
        }
    }
}

/// PGSR's multi-view losses of the reference render `out` against one neighbour render
/// (geometric term, then NCC on its mask with samples drawn from `rng`). Adds the weighted
/// gradients into `grads` (reference depth, normal and distance) and `mv.d_depth` (neighbour
/// depth), masked like the single-view depth gradient on pixels of low alpha, and the values
/// into `values`.
pub fn multi_view_losses(
    out: &RenderOutput,
    inputs: &MultiViewInputs<'_>,
    settings: &MultiViewSettings,
    rng: &mut Xoshiro256PlusPlus,
    grads: &mut OutputGrads,
    mv: &mut MultiViewGrads,
    values: &mut LossValues,
) -> Result<(), MultiViewError> {
    let _span = tracing::trace_span!("multi_view_losses").entered();
    let nout = inputs.neighbour_out;
    let (n, nn) = (out.width * out.height, nout.width * nout.height);
    let pair = ViewPair::<f32>::new(inputs.reference, inputs.neighbour);
    let reset = |v: &mut Vec<f32>, len: usize| {
        v.clear();
        v.resize(len, 0.0);
    };
    reset(&mut mv.reference_d_depth, n);
    reset(&mut mv.d_depth, nn);
    let geo_weight = settings.geo_weight;
    let geo = geometric_loss(
        &pair,
        &out.depth,
        &nout.depth,
        settings.max_error,
        geo_weight,
        &mut mv.reference_d_depth,
        &mut mv.d_depth,
        &mut mv.scratch.geo,
    )?;
    values.geometric = f64::from(geo.value);
    values.total += f64::from(geo_weight * geo.value);
    for (d, a) in mv.d_depth.iter_mut().zip(&nout.alpha) {
        if *a < DEPTH_GRADIENT_MIN_ALPHA {
            *d = 0.0;
        }
    }
    add_where_covered(&mut grads.d_depth, &mv.reference_d_depth, &out.alpha, 1);

    let ncc_weight = settings.ncc_weight;
    if ncc_weight > 0.0 && geo.count > 0 {
        let ref_size = grey_size(out.width, out.height, settings.ncc_scale);
        let nbr_size = grey_size(nout.width, nout.height, settings.ncc_scale);
        let grey_pair = pair.resized(ref_size, nbr_size);
        let ncc_in = NccInputs {
            grey_pair: &grey_pair,
            reference_grey: inputs.reference_grey,
            neighbour_grey: inputs.neighbour_grey,
            render_width: out.width,
            render_height: out.height,
            normal: &out.normal,
            distance: &out.distance,
        };
        let s = &mut mv.scratch;
        sample_pixels(&s.geo, settings.max_samples, rng, &mut s.samples);
        reset(&mut mv.reference_d_normal, 3 * n);
        reset(&mut mv.reference_d_distance, n);
        let ncc = ncc_loss(
            &ncc_in,
            &s.samples,
            ncc_weight,
            &mut mv.reference_d_normal,
            &mut mv.reference_d_distance,
            &mut s.ncc,
        )?;
        values.ncc = f64::from(ncc.value);
        values.total += f64::from(ncc_weight * ncc.value);
        add_where_covered(&mut grads.d_normal, &mv.reference_d_normal, &out.alpha, 3);
        add_where_covered(
            &mut grads.d_distance,
            &mv.reference_d_distance,
            &out.alpha,
            1,
        );
    }
    Ok(())
}

/// Adds the parameter gradients of `src` (another view's backward) into `dst`; the screen-space
/// densification signals stay those of `dst`'s view, as in PGSR.
pub fn add_parameter_grads(dst: &mut SurfelGrads, src: &SurfelGrads) {
    let pairs = [
        (dst.means.as_flattened_mut(), src.means.as_flattened()),
        (
            dst.rotations.as_flattened_mut(),
            src.rotations.as_flattened(),
        ),
        (
            dst.log_scales.as_flattened_mut(),
            src.log_scales.as_flattened(),
        ),
        (&mut dst.opacity_logits[..], &src.opacity_logits[..]),
        (dst.sh.as_flattened_mut(), src.sh.as_flattened()),
    ];
    for (d, s) in pairs {
        for (a, b) in d.iter_mut().zip(s) {
            *a += *b;
        }
    }
}

/// Adds the scale loss over the visible surfels into `grads` and returns its value.
pub fn add_scale_loss(
    model: &Model,
    visible: &[bool],
    weight: f64,
    grads: &mut SurfelGrads,
) -> f64 {
    if weight <= 0.0 {
        return 0.0;
    }
    f64::from(scale_loss(
        &model.surfels.log_scales,
        visible,
        weight as f32,
        &mut grads.log_scales,
    ))
}

/// The mask loss of `out` against `term`'s mask (`None`: off, `grads.d_alpha` left empty):
/// `grads.d_alpha` gets `weight dL_mask/d alpha`, `losses` the value and its weighted share of the
/// total. A mask of another size than the render is an error naming the view.
pub fn add_mask_loss(
    out: &RenderOutput,
    term: Option<&MaskTerm<'_>>,
    view: &str,
    grads: &mut OutputGrads,
    losses: &mut LossValues,
) -> Result<(), TrainError> {
    grads.d_alpha.clear();
    let Some(term) = term else {
        return Ok(());
    };
    if term.mask.len() != out.alpha.len() {
        return Err(TrainError::Scene(format!(
            "view '{view}': its mask has {} pixels, the render {}",
            term.mask.len(),
            out.alpha.len()
        )));
    }
    let value = f64::from(mask_loss(
        &out.alpha,
        term.mask,
        term.weight,
        &mut grads.d_alpha,
    ));
    losses.mask = value;
    losses.total += f64::from(term.weight) * value;
    Ok(())
}

/// The learning rates of one iteration: the surfel groups' and the per-image exposure's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearningRates {
    pub groups: GroupRates,
    /// Per-image exposure `a`, `b`.
    pub exposure: f32,
}

impl LearningRates {
    /// Rates at 1-based `iteration`: the position rate decays log-linearly over the run, times E.
    pub fn at(config: &TrainConfig, iteration: usize, extent: f64) -> Self {
        let position = log_linear_lr(
            iteration,
            config.position_lr_init * extent,
            config.position_lr_final * extent,
            config.iterations,
        );
        Self {
            groups: GroupRates {
                position: position as f32,
                sh_dc: config.sh_dc_lr as f32,
                sh_rest: config.sh_rest_lr as f32,
                opacity: config.opacity_lr as f32,
                scaling: config.scaling_lr as f32,
                rotation: config.rotation_lr as f32,
            },
            exposure: config.exposure_lr as f32,
        }
    }
}

/// One Adam step of every parameter group.
pub fn optimiser_step(model: &mut Model, grads: &SurfelGrads, lr: &GroupRates) {
    model.step += 1;
    let step = model.step;
    let a = AdamSettings::default();
    let s = &mut model.surfels;
    adam_step(
        s.means.as_flattened_mut(),
        grads.means.as_flattened(),
        &mut model.means_moments,
        step,
        &a,
        |_| lr.position,
    );
    adam_step(
        s.rotations.as_flattened_mut(),
        grads.rotations.as_flattened(),
        &mut model.rotations_moments,
        step,
        &a,
        |_| lr.rotation,
    );
    adam_step(
        s.log_scales.as_flattened_mut(),
        grads.log_scales.as_flattened(),
        &mut model.log_scales_moments,
        step,
        &a,
        |_| lr.scaling,
    );
    adam_step(
        &mut s.opacity_logits,
        &grads.opacity_logits,
        &mut model.opacity_moments,
        step,
        &a,
        |_| lr.opacity,
    );
    let row = 3 * SH_COEFFS;
    adam_step(
        s.sh.as_flattened_mut(),
        grads.sh.as_flattened(),
        &mut model.sh_moments,
        step,
        &a,
        |i| if i % row < 3 { lr.sh_dc } else { lr.sh_rest },
    );
}

/// Accumulates the densification statistics of one view (3DGS `add_densification_stats`).
pub fn accumulate_density_stats(model: &mut Model, out: &RenderOutput, grads: &SurfelGrads) {
    for (i, &r) in out.radii.iter().enumerate() {
        if r == 0 {
            continue;
        }
        model.grad_accum[i] += grads.mean2d_norm(i);
        model.abs_grad_accum[i] += grads.mean2d_abs_norm(i);
        model.denom[i] += 1;
        model.max_radii[i] = model.max_radii[i].max(r as f32);
    }
}
