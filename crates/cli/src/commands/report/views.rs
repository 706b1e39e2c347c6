//! The surfel panels of one view: ground truth, the run's render, their error, and the rendered
//! depth and normal, each as a [`Picture`] of the view's size.
//!
//! Error is the mean absolute difference over the three channels of the clamped colours, on a
//! fixed scale ([`ERROR_FULL_SCALE`] is the brightest) so that panels of different runs compare.
//! Depth and normal are shown where the surfels cover the pixel (accumulated opacity above one
//! half for depth, composited by opacity for normals) over white; depth is coloured between the
//! nearest and farthest covered pixel of that view (near is yellow). Normals are camera-space and
//! drawn in the usual normal-map convention: x right is red, y up is green, toward the viewer
//! is blue.

use super::picture::{inferno, over, viridis, Picture};
use anyhow::Context;
use splat::{RenderSettings, RenderState, Surfels};

/// Mean absolute colour error drawn at full brightness.
pub const ERROR_FULL_SCALE: f32 = 0.2;

/// Opacity above which a pixel counts as covered for the depth panel.
const COVERED: f32 = 0.5;

const WHITE: [f32; 3] = [1.0; 3];

/// The five surfel panels of a view, in [`SURFEL_COLUMNS`] order.
pub fn surfel_panels(
    view: &scene::View,
    surfels: &Surfels,
    settings: &RenderSettings,
    state: &mut RenderState,
) -> anyhow::Result<[Picture; 5]> {
    let cam = &view.camera;
    let out = splat::render(surfels, cam, settings, state)
        .with_context(|| format!("rendering {}", cam.name))?;
    let (w, h) = (cam.width, cam.height);
    let rgb = |data: &[f32], n: usize| std::array::from_fn(|c| data[3 * n + c].clamp(0.0, 1.0));
    let gt = Picture::from_fn(w, h, |n| rgb(&view.image.data, n));
    let render = Picture::from_fn(w, h, |n| rgb(&out.rgb, n));
    let error = Picture::from_fn(w, h, |n| {
        let (a, b): ([f32; 3], [f32; 3]) = (rgb(&out.rgb, n), rgb(&view.image.data, n));
        let e = (0..3).map(|c| (a[c] - b[c]).abs()).sum::<f32>() / 3.0;
        inferno(e / ERROR_FULL_SCALE)
    });
    let covered = |n: usize| out.alpha[n] > COVERED && out.depth[n] > 0.0;
    let (near, far) = (0..out.depth.len())
        .filter(|&n| covered(n))
        .fold((f32::INFINITY, 0.0f32), |(lo, hi), n| {
            (lo.min(out.depth[n]), hi.max(out.depth[n]))
        });
    let span = (far - near).max(1e-6);
    let depth = Picture::from_fn(w, h, |n| {
        if covered(n) {
            viridis((far - out.depth[n]) / span)
        } else {
            WHITE
        }
    });
    let normal = Picture::from_fn(w, h, |n| {
        let v: [f32; 3] = std::array::from_fn(|c| out.normal[3 * n + c]);
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if len <= 0.0 || !len.is_finite() {
            return WHITE;
        }
        // Camera space is x right, y down, z forward: flip y and z for the normal-map colours.
        let colour = [v[0], -v[1], -v[2]].map(|x| 0.5 + 0.5 * x / len);
        over(colour, out.alpha[n], WHITE)
    });
    Ok([gt, render, error, depth, normal])
}

/// File suffix and column caption of each surfel panel.
pub const SURFEL_COLUMNS: [(&str, &str); 5] = [
    ("gt", "ground truth"),
    ("render", "render"),
    ("error", "|render − GT|"),
    ("depth", "rendered depth"),
    ("normal", "rendered normal"),
];
