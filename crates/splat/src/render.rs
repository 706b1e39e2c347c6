//! The public renderer: settings, outputs, gradients, the reusable state, and the two entry points
//! [`render`] and [`render_backward`] (with generic-precision twins used by the f64 tests).
//!
//! Pipeline (ALGORITHM.md section 1, PGSR's planar-Gaussian rasteriser on 3DGS EWA splatting):
//! `project` (per surfel, parallel) -> `tiles` (binning by 16x16 tile, stable sort by (tile, z))
//! -> `composite` (per tile, parallel, front to back) -> plane depth per pixel. The backward
//! replays the same tiles back to front, writes per-intersection gradients into disjoint slices,
//! reduces them per surfel in a fixed order (deterministic for any thread count), then runs the
//! projection backward per surfel.
//!
//! Plane depth uses the rays through the pixel centres where the splats are evaluated
//! (`depth = D / -(N . r + 1e-8)`, `r = ((i - px)/fx, (j - py)/fy, 1)` in index coordinates, see
//! `camera_f`), i.e. the reference fixture's `depth_consistent_rays`, not PGSR's half-pixel-shifted
//! rays. `N` is the blended camera-space normal (facing the camera, so `N . r < 0` on surfaces) and
//! `D` the blended plane distance; empty pixels (N = 0, D = 0) get depth 0. Beware: there the
//! derivative of depth w.r.t. D is `-1e8`; callers mask the depth loss to covered pixels.

use crate::camera_f::CameraF;
use crate::composite;
use crate::params::SurfelParams;
use crate::project::{self, Splat};
use crate::surfels::{Surfels, SH_COEFFS};
use crate::tiles::{self, TileBins};
use crate::Real;
use scene::Camera;

/// Tile edge in pixels (16 x 16 tiles, as 3DGS).
pub const TILE: usize = 16;

/// Options of one render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Background colour composited under the splats (`rgb += T_final * background`).
    pub background: [f32; 3],
    /// Active SH degree, 0..=3 (higher coefficients are ignored and get zero gradient).
    pub sh_degree: usize,
    /// Splats whose camera-space z is `<= near` are culled (3DGS: 0.2).
    pub near: f32,
    /// Screen-space dilation added to both diagonal entries of every 2D covariance, in px^2
    /// (3DGS's and PGSR's low-pass filter: [`DILATION_3DGS`]; ours 0.1, measured in
    /// BENCHMARKS.md, quality suite `bias`). It widens every splat by the same number of
    /// pixels, which fattens silhouettes; training shrinks the geometry to compensate.
    pub dilation: f32,
    /// Scale each splat's opacity by `sqrt(det(cov) / det(cov + dilation I))` (Mip-Splatting's 2D
    /// filter, gsplat's "antialiased" mode), so the dilation blurs a splat without adding to its
    /// integrated opacity. An edge-on surfel, whose undilated footprint is a line, then vanishes
    /// instead of drawing a dilation-wide blob beyond the silhouette.
    pub opacity_compensation: bool,
}

/// The 2D covariance dilation of 3DGS and PGSR, px^2 (what their renders and runs of ours from
/// before `screen_dilation` existed assume).
pub const DILATION_3DGS: f32 = 0.3;

/// The defaults every command and the trainer start from: the dilation and compensation here are
/// the trainer's `--screen-dilation` and `--opacity-compensation` defaults.
impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            background: [0.0; 3],
            sh_degree: 3,
            near: 0.2,
            dilation: 0.1,
            opacity_compensation: false,
        }
    }
}

/// Why a render or its backward cannot run.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RenderError {
    #[error("surfel buffers disagree on the count ({means} means; rotations, scales, opacities and 16 SH per surfel must match)")]
    InconsistentSurfels { means: usize },
    #[error("SH degree {0} is not supported (0..=3)")]
    BadShDegree(usize),
    #[error("gradient '{name}' has {got} values, expected {expected} (or 0 for none)")]
    GradientSize {
        name: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("render_backward called with a state from another camera, surfel count or settings")]
    StateMismatch,
}

/// Images and per-surfel results of a forward pass. Images are row-major: pixel (column x, row y)
/// is index `y * width + x`, three-channel images interleaved.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderOutput<F = f32> {
    pub width: usize,
    pub height: usize,
    /// Colour over the background, H x W x 3 (not clamped above).
    pub rgb: Vec<F>,
    /// Accumulated opacity `1 - T_final`, H x W.
    pub alpha: Vec<F>,
    /// Alpha-blended camera-space normals (facing the camera, not normalised), H x W x 3.
    pub normal: Vec<F>,
    /// Alpha-blended plane distance `|n_c . p_c|`, H x W.
    pub distance: Vec<F>,
    /// Unbiased plane depth (camera z), H x W; 0 where nothing was drawn.
    pub depth: Vec<F>,
    /// Per surfel: screen radius in pixels (`ceil(3 sqrt(lambda_max))`), 0 when culled.
    pub radii: Vec<u32>,
    /// Per surfel: pixels where it was composited while `T > 0.5`.
    pub observe: Vec<u32>,
}

impl<F> RenderOutput<F> {
    /// Per surfel: whether it was projected into the image (3DGS `visibility_filter`, radius > 0).
    pub fn visibility(&self) -> Vec<bool> {
        self.radii.iter().map(|&r| r > 0).collect()
    }
}

/// Upstream gradients of the outputs (same layouts as [`RenderOutput`]). An empty slice means
/// "no gradient" for that output.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderGrads<'a, F = f32> {
    pub d_rgb: &'a [F],
    pub d_alpha: &'a [F],
    pub d_normal: &'a [F],
    pub d_distance: &'a [F],
    pub d_depth: &'a [F],
}

/// Gradients with respect to the pre-activation parameters, plus densification signals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfelGrads<F = f32> {
    pub means: Vec<[F; 3]>,
    /// Of the unnormalised quaternion (w, x, y, z) as stored.
    pub rotations: Vec<[F; 4]>,
    pub log_scales: Vec<[F; 3]>,
    pub opacity_logits: Vec<F>,
    /// `SH_COEFFS` per surfel; zero above the active degree.
    pub sh: Vec<[F; 3]>,
    /// `dL/d mean2D` in 3DGS's NDC-scaled units: the pixel-space gradient times `(W/2, H/2)`
    /// (3DGS's `viewspace_points.grad`; the 2e-4 densification threshold is calibrated for it).
    pub mean2d: Vec<[F; 2]>,
    /// AbsGS: per axis, the sum over pixels of `|dL/d mean2D|` for that pixel, same units.
    pub mean2d_abs: Vec<[F; 2]>,
}

impl<F: Real> SurfelGrads<F> {
    /// Zeroed gradients for `n` surfels.
    pub fn zeros(n: usize) -> Self {
        let z = F::zero();
        Self {
            means: vec![[z; 3]; n],
            rotations: vec![[z; 4]; n],
            log_scales: vec![[z; 3]; n],
            opacity_logits: vec![z; n],
            sh: vec![[z; 3]; n * SH_COEFFS],
            mean2d: vec![[z; 2]; n],
            mean2d_abs: vec![[z; 2]; n],
        }
    }

    /// Every buffer sized for `n` surfels (contents unspecified: the backward overwrites them).
    fn resize(&mut self, n: usize) {
        let z = F::zero();
        self.means.resize(n, [z; 3]);
        self.rotations.resize(n, [z; 4]);
        self.log_scales.resize(n, [z; 3]);
        self.opacity_logits.resize(n, z);
        self.sh.resize(n * SH_COEFFS, [z; 3]);
        self.mean2d.resize(n, [z; 2]);
        self.mean2d_abs.resize(n, [z; 2]);
    }

    /// `|dL/d mean2D|` of surfel `i` (what 3DGS accumulates per view for densification).
    pub fn mean2d_norm(&self, i: usize) -> F {
        let [x, y] = self.mean2d[i];
        (x * x + y * y).sqrt()
    }

    /// AbsGS: the norm of the per-axis absolute sums of surfel `i`.
    pub fn mean2d_abs_norm(&self, i: usize) -> F {
        let [x, y] = self.mean2d_abs[i];
        (x * x + y * y).sqrt()
    }
}

/// Everything the backward needs from the forward, kept between calls so its buffers are reused.
/// Create once with `RenderState::default()` and pass to every [`render`].
#[derive(Clone, Debug, Default)]
pub struct RenderState<F = f32> {
    pub(crate) camera: Option<CameraF<F>>,
    pub(crate) settings: Option<RenderSettings>,
    pub(crate) splats: Vec<Splat<F>>,
    pub(crate) bins: TileBins,
    /// Tile-major per pixel: final transmittance.
    pub(crate) t_final: Vec<F>,
    /// Tile-major per pixel: 1 + index (in the tile's list) of the last composited splat.
    pub(crate) last: Vec<u32>,
    /// Tile-major per pixel: 1 + index of the splat that took T to 0.5 or below (0: none did).
    pub(crate) median: Vec<u32>,
    /// Tile-major per pixel: the blended features (rgb, normal, distance).
    pub(crate) feat: Vec<[F; composite::FEAT]>,
    /// Per intersection (aligned with `bins`): pixels observed with T > 0.5.
    pub(crate) observe: Vec<u32>,
    /// Backward scratch, per intersection: the compositing gradients (kept so a training loop
    /// does not map, fault in and unmap a buffer of this size at every step).
    pub(crate) isect_grads: Vec<composite::IsectGrad<F>>,
    /// Backward scratch, per surfel: those gradients summed.
    pub(crate) surfel_sums: Vec<composite::IsectGrad<F>>,
}

impl<F> RenderState<F> {
    /// Number of (surfel, tile) pairs of the last render (the sorted list's length).
    pub fn intersections(&self) -> usize {
        self.bins.surfel_from_isect.len()
    }

    /// The projected splats of the last render, one per surfel (radius 0 = culled); another
    /// backend's projection is checked against these.
    pub fn splats(&self) -> &[Splat<F>] {
        &self.splats
    }

    /// The sorted tile intersection list of the last render.
    pub fn bins(&self) -> &TileBins {
        &self.bins
    }

    /// Tile-major per pixel: final transmittance of the last render.
    pub fn t_final(&self) -> &[F] {
        &self.t_final
    }

    /// Tile-major per pixel: 1 + index in the tile's list of the last splat composited.
    pub fn last(&self) -> &[u32] {
        &self.last
    }
}

impl<F: Real> RenderState<F> {
    /// Median depth (2DGS) of the last render: the camera z where each pixel's ray meets the
    /// plane of the splat after which the transmittance first fell to 0.5, row-major H x W; 0
    /// where it never did (and everywhere before any render). Forward only (no gradient); computed
    /// on request, so training renders do not pay for it.
    pub fn median_depth(&self) -> Vec<F> {
        let Some(camera) = &self.camera else {
            return Vec::new();
        };
        let (w, h) = (camera.width, camera.height);
        let tiles_x = w.div_ceil(TILE);
        let mut out = vec![F::zero(); w * h];
        for y in 0..h {
            for x in 0..w {
                let t = tiles::tile_pixel_index(x, y, tiles_x);
                let m = self.median[t];
                if m > 0 {
                    let list = self.bins.range(t / (TILE * TILE));
                    let s = self.bins.surfel_from_isect[list.start + m as usize - 1];
                    let g = &self.splats[s as usize].feat;
                    let r = camera.pixel_ray(x, y);
                    out[y * w + x] = crate::plane_depth::depth(g[6], [g[3], g[4], g[5]], r);
                }
            }
        }
        out
    }

    /// Splat-pixel pairs the last forward visited (an upper bound on alpha evaluations; for
    /// benchmarks).
    pub fn visited_pairs(&self) -> u64 {
        composite::visited_pairs(self)
    }
}

fn check_params<F>(
    params: &SurfelParams<'_, F>,
    settings: &RenderSettings,
) -> Result<(), RenderError> {
    if !params.is_consistent() {
        return Err(RenderError::InconsistentSurfels {
            means: params.count(),
        });
    }
    if settings.sh_degree > crate::sh::MAX_SH_DEGREE {
        return Err(RenderError::BadShDegree(settings.sh_degree));
    }
    Ok(())
}

/// Renders `surfels` from `camera` (f32). See the module docs for conventions.
pub fn render(
    surfels: &Surfels,
    camera: &Camera,
    settings: &RenderSettings,
    state: &mut RenderState<f32>,
) -> Result<RenderOutput<f32>, RenderError> {
    render_params(surfels.params(), &CameraF::new(camera), settings, state)
}

/// Backward of the last [`render`] made with `state`: gradients of the parameters given the
/// gradients of the outputs.
pub fn render_backward(
    surfels: &Surfels,
    camera: &Camera,
    settings: &RenderSettings,
    state: &mut RenderState<f32>,
    grads: &RenderGrads<'_, f32>,
) -> Result<SurfelGrads<f32>, RenderError> {
    let mut out = SurfelGrads::default();
    render_backward_into(surfels, camera, settings, state, grads, &mut out)?;
    Ok(out)
}

/// [`render_backward`] into `out`, whose buffers are resized and overwritten (a training loop
/// passes the same one every step).
pub fn render_backward_into(
    surfels: &Surfels,
    camera: &Camera,
    settings: &RenderSettings,
    state: &mut RenderState<f32>,
    grads: &RenderGrads<'_, f32>,
    out: &mut SurfelGrads<f32>,
) -> Result<(), RenderError> {
    render_backward_params_into(
        surfels.params(),
        &CameraF::new(camera),
        settings,
        state,
        grads,
        out,
    )
}

/// [`render`] in any precision, on borrowed parameters.
pub fn render_params<F: Real>(
    params: SurfelParams<'_, F>,
    camera: &CameraF<F>,
    settings: &RenderSettings,
    state: &mut RenderState<F>,
) -> Result<RenderOutput<F>, RenderError> {
    check_params(&params, settings)?;
    let _span = tracing::trace_span!("splat_render", surfels = params.count()).entered();
    state.camera = Some(*camera);
    state.settings = Some(*settings);
    project::project_all(&params, camera, settings, &mut state.splats);
    tiles::bin_and_sort(&state.splats, camera.width, camera.height, &mut state.bins);
    composite::forward(state);
    Ok(assemble_output(camera, settings, state))
}

/// [`render_backward`] in any precision.
pub fn render_backward_params<F: Real>(
    params: SurfelParams<'_, F>,
    camera: &CameraF<F>,
    settings: &RenderSettings,
    state: &mut RenderState<F>,
    grads: &RenderGrads<'_, F>,
) -> Result<SurfelGrads<F>, RenderError> {
    let mut out = SurfelGrads::default();
    render_backward_params_into(params, camera, settings, state, grads, &mut out)?;
    Ok(out)
}

/// [`render_backward_into`] in any precision.
pub fn render_backward_params_into<F: Real>(
    params: SurfelParams<'_, F>,
    camera: &CameraF<F>,
    settings: &RenderSettings,
    state: &mut RenderState<F>,
    grads: &RenderGrads<'_, F>,
    out: &mut SurfelGrads<F>,
) -> Result<(), RenderError> {
    check_params(&params, settings)?;
    if state.camera.as_ref() != Some(camera)
        || state.settings.as_ref() != Some(settings)
        || state.splats.len() != params.count()
    {
        return Err(RenderError::StateMismatch);
    }
    let n_pix = camera.width * camera.height;
    for (name, got, expected) in [
        ("d_rgb", grads.d_rgb.len(), 3 * n_pix),
        ("d_alpha", grads.d_alpha.len(), n_pix),
        ("d_normal", grads.d_normal.len(), 3 * n_pix),
        ("d_distance", grads.d_distance.len(), n_pix),
        ("d_depth", grads.d_depth.len(), n_pix),
    ] {
        if got != 0 && got != expected {
            return Err(RenderError::GradientSize {
                name,
                got,
                expected,
            });
        }
    }
    let _span = tracing::trace_span!("splat_render_backward", surfels = params.count()).entered();
    let mut isect_grads = std::mem::take(&mut state.isect_grads);
    composite::backward(state, camera, settings, grads, &mut isect_grads);
    let mut sums = std::mem::take(&mut state.surfel_sums);
    out.resize(params.count());
    project::backward_all(
        &params,
        camera,
        settings,
        state,
        &isect_grads,
        &mut sums,
        out,
    );
    state.isect_grads = isect_grads;
    state.surfel_sums = sums;
    Ok(())
}

/// Row-major outputs from the tile-major pixel buffers, and the plane depth.
fn assemble_output<F: Real>(
    camera: &CameraF<F>,
    settings: &RenderSettings,
    state: &RenderState<F>,
) -> RenderOutput<F> {
    let (w, h) = (camera.width, camera.height);
    let n = w * h;
    let bg = settings
        .background
        .map(|v| F::from(v).unwrap_or_else(F::zero));
    let mut out = RenderOutput {
        width: w,
        height: h,
        rgb: vec![F::zero(); 3 * n],
        alpha: vec![F::zero(); n],
        normal: vec![F::zero(); 3 * n],
        distance: vec![F::zero(); n],
        depth: vec![F::zero(); n],
        radii: state.splats.iter().map(|s| s.radius).collect(),
        observe: vec![0; state.splats.len()],
    };
    let tiles_x = w.div_ceil(TILE);
    for y in 0..h {
        for x in 0..w {
            let t = tiles::tile_pixel_index(x, y, tiles_x);
            let p = y * w + x;
            let f = &state.feat[t];
            let tf = state.t_final[t];
            for c in 0..3 {
                out.rgb[3 * p + c] = f[c] + tf * bg[c];
                out.normal[3 * p + c] = f[3 + c];
            }
            out.alpha[p] = F::one() - tf;
            out.distance[p] = f[6];
            let r = camera.pixel_ray(x, y);
            out.depth[p] = crate::plane_depth::depth(f[6], [f[3], f[4], f[5]], r);
        }
    }
    for (&s, &c) in state.bins.surfel_from_isect.iter().zip(&state.observe) {
        out.observe[s as usize] += c;
    }
    out
}
