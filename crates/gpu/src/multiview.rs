//! PGSR's multi-view losses on the GPU, for one (reference, neighbour) pair of device renders.
//! Twins: `train::step::multi_view_losses` ([`GpuMultiViewLoss::run`], with its
//! `add_where_covered` and the neighbour's alpha gate), `train::losses::multiview::{
//! geometric_loss, ncc_loss}` ([`GpuMultiViewLoss::encode_geometric`],
//! [`GpuMultiViewLoss::encode_ncc`]) and `train::step::add_parameter_grads`
//! ([`encode_add_parameter_grads`]). The two-view geometry, the constants of both terms, the
//! NCC sampling ([`GpuMultiViewLoss::sample`]) and the grey images ([`GpuGreyImage`]) are
//! `splat::multiview`'s, which the CPU terms use as well.
//!
//! One step, as the CPU backend's (`train::cpu_backend::CpuBackend`):
//! 1. Geometric term (`shaders/multiview_geometric.wgsl`), one submission: per reference pixel
//!    the forward-backward reprojection through the neighbour's plane depth, the mask and its
//!    weights ([`GpuMultiViewLoss::geo`], [`GpuMultiViewLoss::mask`]); the value by fixed-order
//!    tree sums; `scale dL/d depth` added into the reference upstream's depth plane where the
//!    reference alpha >= [`DEPTH_GRADIENT_MIN_ALPHA`], and the neighbour-depth gradient written
//!    into [`GpuMultiViewLoss::neighbour_upstream`] (zero where the neighbour alpha is below the
//!    same threshold). Several reference pixels feed one neighbour pixel through the bilinear
//!    taps; that scatter uses integer atomics on 64-bit fixed point (deterministic; a pixel fed
//!    by `m` terms is at most `m 2^-30 max |term|` from the exact sum, see the shader header),
//!    everything else is a gather or a per-pixel write: no float atomics anywhere, and two runs
//!    from the same inputs give the same bits.
//! 2. The NCC samples are drawn on the host with the trainer's generator, so the device trainer
//!    draws the same stream as the CPU one: the mask comes back as one bit per reference pixel
//!    (`ceil(n / 32)` u32, 1/32 of a plane), is expanded to the `GeoPixel` list the CPU's
//!    `sample_pixels` takes, and the chosen pixels go up again (4 bytes each). This is the one
//!    read-back of a step (a wait for the geometric pass); with the NCC weight at 0 there is
//!    none. The weights `exp(-e)` stay on the device (the NCC pass reads them by pixel).
//! 3. NCC term (`shaders/multiview_ncc.wgsl`), one submission: per sample the 7x7 patch warped
//!    by the reference render's plane, value by tree sums, `scale dL/d normal` and `dL/d
//!    distance` added into the reference upstream where covered (samples are distinct pixels:
//!    plain writes).
//!
//! Grey images are made on the host once per view with the CPU's own `grey_image` and uploaded
//! ([`GpuGreyImage::from_rgb`]): they depend on the training image only, and the host function
//! is then the reference by construction.
//!
//! The values stay in [`GpuMultiViewLoss::scalars`] (`[L_geo, L_ncc, mask pixels, NCC samples
//! kept]`, the first [`RESULT_LEN`] f32) for a caller to copy or read ([`GpuMultiViewLoss::read`]).
//! Afterwards the caller runs [`crate::render_backward_device`] on the reference frame with its
//! upstream (`has_depth = true`) and on the neighbour frame with `neighbour_upstream` (only the
//! depth plane is nonzero, `has_depth = true`), then adds the neighbour's parameter gradients
//! into the reference's with [`encode_add_parameter_grads`].
//!
//! Measured on lavapipe against the CPU trainer on the same renders (see the tests): the same
//! mask, samples and generator state; values within 4e-6 (relative); gradients within 3e-5 of
//! their maximum, except at reference pixels whose error `e` is below 1e-3 px, where `|x' - x|`
//! has its kink and the direction `(x' - x) / e` is set by rounding on either side (up to 5e-3
//! of the maximum there and at the neighbour pixels their taps feed). Against the f64 CPU
//! term, both f32 sides are within 3e-5 of the maximum elsewhere.

use crate::backward::{upstream_len, GpuSurfelGrads, GRAD_OFFSETS, GRAD_STRIDE};
use crate::buffers::{check_len, read_back, storage_output, storage_zeroed, stride, uniform_from};
use crate::composite::{ALPHA_PLANE, DEPTH_PLANE, DISTANCE_PLANE, NORMAL_PLANE};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::project::image_dims;
use crate::render::GpuFrame;
use crate::shader_constants::{ShaderConst, TILING};
use crate::wgsl_types::{shader_struct, Vec4};
use scene::rng::Xoshiro256PlusPlus;
use splat::multiview::{
    grey_image, grey_size, sample_pixels, GeoPixel, MultiViewSettings, Pinhole, PixelSample,
    ViewPair, MIN_NEIGHBOUR_Z, MIN_Z, NCC_EPS, NCC_KEEP_BELOW, PATCH_EDGE, PATCH_POINTS,
    PATCH_RADIUS,
};
use splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;

const WORKGROUP: usize = 256;
/// f32 values of the result at the start of [`GpuMultiViewLoss::scalars`]: `[L_geo, L_ncc,
/// mask pixels, NCC samples kept]` (counts as f32, exact below 2^24).
pub const RESULT_LEN: usize = 4;
/// vec4 slots of [`GpuMultiViewLoss::scalars`] before the per-workgroup partials (result, then
/// the state the gradient kernels read; the shaders' `PARTIALS`).
const HEADER: usize = 2;
/// u32 words per reference pixel of [`GpuMultiViewLoss::geo`] (the shader's `GeoRec`).
pub const GEO_RECORD_WORDS: usize = stride::<GeoRec>() / 4;

/// Planes of a render read here (up to the depth plane).
const PLANES_READ: usize = DEPTH_PLANE + 1;

/// Entry points of `shaders/multiview_geometric.wgsl`, in [`GEOMETRIC`] order.
const GEO_FORWARD: usize = 0;
const GEO_FINISH: usize = 1;
const GEO_GRADS: usize = 2;
const GEO_NEIGHBOUR: usize = 3;
/// Entry points of `shaders/multiview_ncc.wgsl`, in [`NCC`] order.
const NCC_FORWARD: usize = 0;
const NCC_FINISH: usize = 1;
const NCC_GRADS: usize = 2;

/// The workgroup size and the scalars layout, for every multi-view shader.
static LAYOUT: [ShaderConst; 2] = [
    ShaderConst::count("WG", WORKGROUP),
    ShaderConst::count("PARTIALS", HEADER),
];

pub(crate) static GEOMETRIC: KernelSpec = KernelSpec {
    label: "multiview_geometric",
    constants: &[&TILING, &LAYOUT],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/multiview_common.wgsl"),
        include_str!("shaders/multiview_geometric.wgsl")
    ),
    entry_points: &["geo_forward", "geo_finish", "geo_grads", "geo_neighbour"],
    bindings: &[
        Binding::uniform::<GeoParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static NCC: KernelSpec = KernelSpec {
    label: "multiview_ncc",
    constants: &[
        &TILING,
        &LAYOUT,
        &[
            ShaderConst::i32("PATCH_RADIUS", PATCH_RADIUS),
            ShaderConst::count("PATCH_EDGE", PATCH_EDGE),
            ShaderConst::count("PATCH_POINTS", PATCH_POINTS),
        ],
    ],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/multiview_common.wgsl"),
        include_str!("shaders/multiview_ncc.wgsl")
    ),
    entry_points: &["ncc_forward", "ncc_finish", "ncc_grads"],
    bindings: &[
        Binding::uniform::<NccParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static ADD: KernelSpec = KernelSpec {
    label: "multiview_add_parameter_grads",
    constants: &[&[ShaderConst::count("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/multiview_add.wgsl")
    ),
    entry_points: &["add_parameter_grads"],
    bindings: &[
        Binding::uniform::<AddParams>(),
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct GeoParams {
        rot0: Vec4,
        rot1: Vec4,
        rot2: Vec4,
        trans: Vec4,
        ref_cam: Vec4,
        nb_cam: Vec4,
        ref_width: u32,
        ref_height: u32,
        nb_width: u32,
        nb_height: u32,
        ref_len: u32,
        nb_len: u32,
        n_groups: u32,
        n_words: u32,
        ref_alpha_at: u32,
        ref_depth_at: u32,
        nb_alpha_at: u32,
        nb_depth_at: u32,
        up_depth_at: u32,
        nb_up_depth_at: u32,
        max_error: f32,
        scale: f32,
        min_alpha: f32,
        min_neighbour_z: f32,
        min_z: f32,
    }
}

shader_struct! {
    pub(crate) struct NccParams {
        rot0: Vec4,
        rot1: Vec4,
        rot2: Vec4,
        trans: Vec4,
        ref_cam: Vec4,
        nb_cam: Vec4,
        render_width: u32,
        render_height: u32,
        ref_grey_width: u32,
        ref_grey_height: u32,
        nb_grey_width: u32,
        nb_grey_height: u32,
        n_samples: u32,
        n_groups: u32,
        normal_at: u32,
        distance_at: u32,
        alpha_at: u32,
        up_normal_at: u32,
        up_distance_at: u32,
        sx: f32,
        sy: f32,
        scale: f32,
        min_alpha: f32,
        keep_below: f32,
        min_z: f32,
        eps: f32,
    }
}

shader_struct! {
    pub(crate) struct AddParams {
        len: u32,
        stride: u32,
        skip_from: u32,
        skip_to: u32,
    }
}

shader_struct! {
    /// One reference pixel of the geometric term as the shaders store it (`GeoRec` of
    /// `multiview_common.wgsl`); the host sizes the records and reads them as words.
    pub(crate) struct GeoRec {
        valid: u32,
        tap: u32,
        weight: f32,
        error: f32,
        d_reference: f32,
        d_sample: f32,
        fx: f32,
        fy: f32,
    }
}

shader_struct! {
    /// One NCC sample as the forward stores it for the gradient pass (`NccRec` of
    /// `multiview_ncc.wgsl`); the host only allocates the records.
    pub(crate) struct NccRec {
        keep: u32,
        ncc: f32,
        weight: f32,
        d_distance: f32,
        d_normal_x: f32,
        d_normal_y: f32,
        d_normal_z: f32,
    }
}

fn pass<'e>(encoder: &'e mut wgpu::CommandEncoder, label: &str) -> wgpu::ComputePass<'e> {
    encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some(label),
        timestamp_writes: None,
    })
}

/// `v` as u32 (every index here is below the image-size limit of [`image_dims`]).
fn to_u32(what: &'static str, v: usize) -> Result<u32, GpuError> {
    u32::try_from(v).map_err(|_| GpuError::Invalid {
        what,
        reason: format!("{v} exceeds u32 indexing"),
    })
}

/// Workgroups covering `len` invocations.
fn groups(what: &'static str, len: usize) -> Result<u32, GpuError> {
    to_u32(what, len.div_ceil(WORKGROUP))
}

/// Pixel count of a `width x height` render, refusing empty ones and sizes the renderer
/// cannot index.
fn pixels_of(what: &'static str, (width, height): (usize, usize)) -> Result<usize, GpuError> {
    let n = width.saturating_mul(height);
    let fits = u32::try_from(n)
        .ok()
        .is_some_and(|n| u64::from(n) * 10 < u64::from(u32::MAX));
    if n == 0 || !fits {
        return Err(GpuError::Invalid {
            what,
            reason: format!("{width} x {height} pixels (empty or beyond u32 indexing)"),
        });
    }
    Ok(n)
}

/// The relative pose as the shaders take it: rotation rows and translation, in vec4s (w unused).
fn pose(pair: &ViewPair<f32>) -> ([Vec4; 3], Vec4) {
    let xyz0 = |[x, y, z]: [f32; 3]| Vec4([x, y, z, 0.0]);
    (pair.rotation.map(xyz0), xyz0(pair.translation))
}

fn intrinsics(p: &Pinhole<f32>) -> Vec4 {
    Vec4([p.fx, p.fy, p.px, p.py])
}

/// A grey image of one view on the device (`splat::multiview::grey_image`), made once
/// per view.
#[derive(Debug)]
pub struct GpuGreyImage {
    pub width: usize,
    pub height: usize,
    /// `width * height` f32, row-major.
    pub buffer: wgpu::Buffer,
}

impl GpuGreyImage {
    /// Uploads a row-major grey image.
    pub fn upload(
        ctx: &GpuContext,
        grey: &[f32],
        width: usize,
        height: usize,
    ) -> Result<Self, GpuError> {
        let n = pixels_of("grey image", (width, height))?;
        if grey.len() != n {
            return Err(GpuError::LengthMismatch {
                what: "grey image",
                expected: n,
                got: grey.len(),
            });
        }
        Ok(Self {
            width,
            height,
            buffer: crate::buffers::storage_from(ctx, "grey image", grey)?,
        })
    }

    /// The grey image of an HWC RGB training image at `ncc_scale`, as the CPU trainer makes it
    /// (`grey_size`, then `grey_image` on the host), uploaded.
    pub fn from_rgb(
        ctx: &GpuContext,
        rgb: &[f32],
        width: usize,
        height: usize,
        ncc_scale: f64,
    ) -> Result<Self, GpuError> {
        let (gw, gh) = grey_size(width, height, ncc_scale);
        let mut grey = Vec::new();
        grey_image(rgb, width, height, gw, gh, &mut grey).map_err(|e| GpuError::Invalid {
            what: "grey image",
            reason: e.to_string(),
        })?;
        Self::upload(ctx, &grey, gw, gh)
    }
}

/// The two device renders of a step, their scene cameras (the renders' cameras) and the grey
/// images of both views at [`MultiViewSettings::ncc_scale`].
#[derive(Clone, Copy, Debug)]
pub struct MultiViewFrames<'a> {
    pub reference: &'a GpuFrame,
    pub neighbour: &'a GpuFrame,
    pub reference_camera: &'a scene::Camera,
    pub neighbour_camera: &'a scene::Camera,
    pub reference_grey: &'a GpuGreyImage,
    pub neighbour_grey: &'a GpuGreyImage,
}

/// Values of one evaluation, as `train::step::LossValues::{geometric, ncc}` (unweighted).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MultiViewValues {
    pub geometric: f64,
    pub ncc: f64,
    /// Reference pixels in the geometric mask.
    pub mask_pixels: usize,
    /// NCC samples kept (`ncc < 0.9`).
    pub ncc_kept: usize,
}

/// Device scratch and results of the multi-view losses for one pair of render sizes, reused
/// across steps.
#[derive(Debug)]
pub struct GpuMultiViewLoss {
    /// Reference and neighbour render sizes (width, height).
    pub reference_size: (usize, usize),
    pub neighbour_size: (usize, usize),
    /// Per reference pixel, [`GEO_RECORD_WORDS`] u32 (`GeoPixel`): valid (0/1), top-left tap
    /// index in the neighbour depth, then f32 bits of `exp(-e)`, `e`, `de/dz_ref`, `de/dz_n`,
    /// tap fractions x and y; all 0 outside the mask.
    pub geo: wgpu::Buffer,
    /// The geometric mask, bit `i % 32` of word `i / 32` for reference pixel `i`.
    pub mask: wgpu::Buffer,
    /// vec4 slots: the result (`[L_geo, L_ncc, mask pixels, kept]`, [`RESULT_LEN`] f32), the
    /// kernels' state, then per-workgroup partials.
    pub scalars: wgpu::Buffer,
    /// The upstream gradients of the neighbour render's backward ([`upstream_len`] of its
    /// pixels): the geometric term's `scale dL/d depth` in the depth plane, zeros elsewhere;
    /// rewritten by each [`Self::encode_geometric`].
    pub neighbour_upstream: wgpu::Buffer,
    /// Fixed-point neighbour-depth sums, two u32 per neighbour pixel.
    accumulator: wgpu::Buffer,
    /// The chosen reference pixels and one NCC record per sample (grown on demand).
    samples: wgpu::Buffer,
    ncc_records: wgpu::Buffer,
    sample_capacity: usize,
    /// Host copy of the samples of the last [`Self::sample`].
    chosen: Vec<u32>,
    /// Host scratch for `sample_pixels`.
    pixels: Vec<GeoPixel<f32>>,
    drawn: Vec<PixelSample<f32>>,
}

impl GpuMultiViewLoss {
    /// Allocates the scratch for `reference` and `neighbour` renders of the given (width,
    /// height).
    pub fn new(
        ctx: &GpuContext,
        reference: (usize, usize),
        neighbour: (usize, usize),
    ) -> Result<Self, GpuError> {
        let n = pixels_of("multiview reference size", reference)?;
        let nn = pixels_of("multiview neighbour size", neighbour)?;
        let partials = n.div_ceil(WORKGROUP);
        Ok(Self {
            reference_size: reference,
            neighbour_size: neighbour,
            geo: storage_output::<u32>(ctx, "multiview geo records", GEO_RECORD_WORDS * n)?,
            mask: storage_output::<u32>(ctx, "multiview mask", n.div_ceil(32))?,
            scalars: storage_output::<[f32; 4]>(ctx, "multiview scalars", HEADER + partials)?,
            // Both cleared by each encode_geometric: the accumulator is added into with atomics,
            // the neighbour upstream is written in its depth plane only.
            neighbour_upstream: storage_zeroed::<f32>(
                ctx,
                "multiview neighbour upstream",
                upstream_len(nn),
            )?,
            accumulator: storage_zeroed::<u32>(ctx, "multiview neighbour accumulator", 2 * nn)?,
            samples: storage_output::<u32>(ctx, "multiview samples", 1)?,
            ncc_records: storage_output::<u8>(ctx, "multiview ncc records", stride::<NccRec>())?,
            sample_capacity: 1,
            chosen: Vec::new(),
            pixels: Vec::new(),
            drawn: Vec::new(),
        })
    }

    fn reference_pixels(&self) -> usize {
        self.reference_size.0 * self.reference_size.1
    }

    fn neighbour_pixels(&self) -> usize {
        self.neighbour_size.0 * self.neighbour_size.1
    }

    /// The pair of `frames` after checking its sizes against the scratch and `upstream`
    /// against the reference render.
    fn check_frames(
        &self,
        frames: &MultiViewFrames<'_>,
        upstream: &wgpu::Buffer,
    ) -> Result<ViewPair<f32>, GpuError> {
        let frame_size = |f: &GpuFrame| (f.camera.width, f.camera.height);
        let camera_size = |c: &scene::Camera| (c.width as usize, c.height as usize);
        for (what, got, want) in [
            (
                "multiview reference render",
                frame_size(frames.reference),
                self.reference_size,
            ),
            (
                "multiview neighbour render",
                frame_size(frames.neighbour),
                self.neighbour_size,
            ),
            (
                "multiview reference camera",
                camera_size(frames.reference_camera),
                self.reference_size,
            ),
            (
                "multiview neighbour camera",
                camera_size(frames.neighbour_camera),
                self.neighbour_size,
            ),
        ] {
            if got != want {
                return Err(GpuError::Invalid {
                    what,
                    reason: format!(
                        "{} x {} for a loss of {} x {}",
                        got.0, got.1, want.0, want.1
                    ),
                });
            }
        }
        image_dims(&frames.reference.camera)?;
        image_dims(&frames.neighbour.camera)?;
        let (n, nn) = (self.reference_pixels(), self.neighbour_pixels());
        check_len(
            "multiview reference render",
            &frames.reference.images.pixels,
            PLANES_READ * n,
        )?;
        check_len(
            "multiview neighbour render",
            &frames.neighbour.images.pixels,
            PLANES_READ * nn,
        )?;
        check_len("multiview reference upstream", upstream, upstream_len(n))?;
        // A buffer bound for reading and for writing in one dispatch fails wgpu's validation
        // (a panic in a caller's plain submit): refuse it here.
        if upstream == &frames.reference.images.pixels
            || upstream == &frames.neighbour.images.pixels
            || upstream == &self.neighbour_upstream
        {
            return Err(GpuError::Invalid {
                what: "multiview reference upstream",
                reason: "aliases a render or the neighbour upstream".into(),
            });
        }
        Ok(ViewPair::new(
            frames.reference_camera,
            frames.neighbour_camera,
        ))
    }

    /// The grey pair and checks of the grey images against `grey_size` of the renders.
    fn check_greys(
        &self,
        frames: &MultiViewFrames<'_>,
        pair: &ViewPair<f32>,
        settings: &MultiViewSettings,
    ) -> Result<ViewPair<f32>, GpuError> {
        let (rw, rh) = self.reference_size;
        let (nw, nh) = self.neighbour_size;
        let ref_size = grey_size(rw, rh, settings.ncc_scale);
        let nbr_size = grey_size(nw, nh, settings.ncc_scale);
        for (what, grey, want) in [
            ("multiview reference grey", frames.reference_grey, ref_size),
            ("multiview neighbour grey", frames.neighbour_grey, nbr_size),
        ] {
            if (grey.width, grey.height) != want {
                return Err(GpuError::Invalid {
                    what,
                    reason: format!(
                        "{} x {} where ncc_scale {} needs {} x {}",
                        grey.width, grey.height, settings.ncc_scale, want.0, want.1
                    ),
                });
            }
            pixels_of(what, want)?;
            check_len(what, &grey.buffer, want.0 * want.1)?;
        }
        Ok(pair.resized(ref_size, nbr_size))
    }

    /// Records the geometric term of `frames` into `encoder`: the mask and per-pixel records,
    /// `L_geo` into the result, `settings.geo_weight dL/d depth` added into the depth plane of
    /// `reference_upstream` (the reference render backward's buffer, at least [`upstream_len`]
    /// f32; other planes untouched) where the reference alpha >= [`DEPTH_GRADIENT_MIN_ALPHA`],
    /// and [`Self::neighbour_upstream`] rewritten. Clears the NCC fields of the result.
    pub fn encode_geometric(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        frames: &MultiViewFrames<'_>,
        settings: &MultiViewSettings,
        reference_upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let pair = self.check_frames(frames, reference_upstream)?;
        let (n, nn) = (self.reference_pixels(), self.neighbour_pixels());
        let ([rot0, rot1, rot2], trans) = pose(&pair);
        let what = "multiview geometric";
        let n_groups = groups(what, n)?;
        let params = GeoParams {
            rot0,
            rot1,
            rot2,
            trans,
            ref_cam: intrinsics(&pair.reference),
            nb_cam: intrinsics(&pair.neighbour),
            ref_width: to_u32(what, self.reference_size.0)?,
            ref_height: to_u32(what, self.reference_size.1)?,
            nb_width: to_u32(what, self.neighbour_size.0)?,
            nb_height: to_u32(what, self.neighbour_size.1)?,
            ref_len: to_u32(what, n)?,
            nb_len: to_u32(what, nn)?,
            n_groups,
            n_words: to_u32(what, n.div_ceil(32))?,
            ref_alpha_at: to_u32(what, ALPHA_PLANE * n)?,
            ref_depth_at: to_u32(what, DEPTH_PLANE * n)?,
            nb_alpha_at: to_u32(what, ALPHA_PLANE * nn)?,
            nb_depth_at: to_u32(what, DEPTH_PLANE * nn)?,
            up_depth_at: to_u32(what, DEPTH_PLANE * n)?,
            nb_up_depth_at: to_u32(what, DEPTH_PLANE * nn)?,
            max_error: settings.max_error,
            scale: settings.geo_weight,
            min_alpha: DEPTH_GRADIENT_MIN_ALPHA,
            min_neighbour_z: MIN_NEIGHBOUR_Z as f32,
            min_z: MIN_Z as f32,
        };
        let kernel = ctx.kernel(&GEOMETRIC)?;
        // A fresh uniform per call, so two encodes before one submit keep their own settings.
        let uniform = uniform_from(ctx, "multiview geometric params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                &frames.reference.images.pixels,
                &frames.neighbour.images.pixels,
                &self.geo,
                &self.scalars,
                reference_upstream,
                &self.accumulator,
                &self.mask,
                &self.neighbour_upstream,
            ],
        )?;
        encoder.clear_buffer(&self.accumulator, 0, None);
        encoder.clear_buffer(&self.neighbour_upstream, 0, None);
        let mut pass = pass(encoder, what);
        dispatch(ctx, &mut pass, &kernel, GEO_FORWARD, &bind, n_groups);
        dispatch(ctx, &mut pass, &kernel, GEO_FINISH, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, GEO_GRADS, &bind, n_groups);
        dispatch(
            ctx,
            &mut pass,
            &kernel,
            GEO_NEIGHBOUR,
            &bind,
            groups(what, nn)?,
        );
        Ok(())
    }

    /// Draws the NCC samples of the last geometric pass (which must have been submitted) as
    /// the CPU trainer does: nothing when `settings.ncc_weight <= 0` (no read-back, `rng`
    /// untouched) or the mask is empty; otherwise reads the mask back (the step's one
    /// read-back, `ceil(n / 32)` u32, waiting for the device), calls `sample_pixels` with
    /// `rng` and uploads the chosen pixels for [`Self::encode_ncc`]. Returns their number.
    pub fn sample(
        &mut self,
        ctx: &GpuContext,
        settings: &MultiViewSettings,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<usize, GpuError> {
        self.chosen.clear();
        // The CPU's test (a NaN weight is off too).
        let ncc_on = settings.ncc_weight > 0.0;
        if !ncc_on {
            return Ok(0);
        }
        let n = self.reference_pixels();
        let words: Vec<u32> = read_back(ctx, "multiview mask", &self.mask, n.div_ceil(32))?;
        if words.iter().all(|w| *w == 0) {
            return Ok(0);
        }
        // The CPU's input: one GeoPixel per reference pixel, of which only `valid` matters to
        // the choice (the weights the samples carry stay on the device).
        self.pixels.clear();
        self.pixels.resize(n, GeoPixel::default());
        for (j, &word) in words.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                let i = 32 * j + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if let Some(p) = self.pixels.get_mut(i) {
                    p.valid = true;
                }
            }
        }
        sample_pixels(&self.pixels, settings.max_samples, rng, &mut self.drawn);
        self.chosen.extend(self.drawn.iter().map(|s| s.pixel));
        if self.chosen.len() > self.sample_capacity {
            // Grown to the largest count seen so far (at most the reference pixel count).
            let cap = self.chosen.len().next_power_of_two().min(n);
            self.samples = storage_output::<u32>(ctx, "multiview samples", cap)?;
            self.ncc_records =
                storage_output::<u8>(ctx, "multiview ncc records", stride::<NccRec>() * cap)?;
            self.sample_capacity = cap;
        }
        ctx.queue
            .write_buffer(&self.samples, 0, bytemuck::cast_slice(&self.chosen));
        Ok(self.chosen.len())
    }

    /// The reference pixels chosen by the last [`Self::sample`], increasing.
    pub fn samples(&self) -> &[u32] {
        &self.chosen
    }

    /// Records the NCC term over the samples of the last [`Self::sample`] (nothing without
    /// samples, leaving `L_ncc = 0` from the geometric pass): `L_ncc` and the kept count into
    /// the result, `settings.ncc_weight dL/d normal` and `dL/d distance` added into the
    /// normal and distance planes of `reference_upstream` where the reference alpha >=
    /// [`DEPTH_GRADIENT_MIN_ALPHA`]. Must follow the geometric pass it samples (its weights).
    pub fn encode_ncc(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        frames: &MultiViewFrames<'_>,
        settings: &MultiViewSettings,
        reference_upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let pair = self.check_frames(frames, reference_upstream)?;
        let grey_pair = self.check_greys(frames, &pair, settings)?;
        let count = self.chosen.len();
        if count == 0 {
            return Ok(());
        }
        let n = self.reference_pixels();
        let (rw, rh) = self.reference_size;
        let (rp, np) = (&grey_pair.reference, &grey_pair.neighbour);
        let ([rot0, rot1, rot2], trans) = pose(&grey_pair);
        let what = "multiview ncc";
        let n_groups = groups(what, count)?;
        let params = NccParams {
            rot0,
            rot1,
            rot2,
            trans,
            ref_cam: intrinsics(rp),
            nb_cam: intrinsics(np),
            render_width: to_u32(what, rw)?,
            render_height: to_u32(what, rh)?,
            ref_grey_width: to_u32(what, rp.width)?,
            ref_grey_height: to_u32(what, rp.height)?,
            nb_grey_width: to_u32(what, np.width)?,
            nb_grey_height: to_u32(what, np.height)?,
            n_samples: to_u32(what, count)?,
            n_groups,
            normal_at: to_u32(what, NORMAL_PLANE * n)?,
            distance_at: to_u32(what, DISTANCE_PLANE * n)?,
            alpha_at: to_u32(what, ALPHA_PLANE * n)?,
            up_normal_at: to_u32(what, NORMAL_PLANE * n)?,
            up_distance_at: to_u32(what, DISTANCE_PLANE * n)?,
            // The CPU's f32 ratio of the grey size to the render size.
            sx: rp.width as f32 / rw as f32,
            sy: rp.height as f32 / rh as f32,
            scale: settings.ncc_weight,
            min_alpha: DEPTH_GRADIENT_MIN_ALPHA,
            keep_below: NCC_KEEP_BELOW as f32,
            min_z: MIN_Z as f32,
            eps: NCC_EPS as f32,
        };
        let kernel = ctx.kernel(&NCC)?;
        let uniform = uniform_from(ctx, "multiview ncc params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                &frames.reference.images.pixels,
                &frames.reference_grey.buffer,
                &frames.neighbour_grey.buffer,
                &self.samples,
                &self.geo,
                &self.ncc_records,
                &self.scalars,
                reference_upstream,
            ],
        )?;
        let mut pass = pass(encoder, what);
        dispatch(ctx, &mut pass, &kernel, NCC_FORWARD, &bind, n_groups);
        dispatch(ctx, &mut pass, &kernel, NCC_FINISH, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, NCC_GRADS, &bind, n_groups);
        Ok(())
    }

    /// One step's multi-view losses, `train::step::multi_view_losses` on the device: the
    /// geometric pass, the sampling with `rng` (one read-back when the NCC term is on), the
    /// NCC pass; the gradients added into `reference_upstream` (see [`Self::encode_geometric`]
    /// and [`Self::encode_ncc`]) and [`Self::neighbour_upstream`] rewritten. Waits for the
    /// device and reads the values back (a second small read-back; [`Self::scalars`] holds
    /// them for callers that batch). Every input is checked before `rng` is drawn from.
    pub fn run(
        &mut self,
        ctx: &GpuContext,
        frames: &MultiViewFrames<'_>,
        settings: &MultiViewSettings,
        rng: &mut Xoshiro256PlusPlus,
        reference_upstream: &wgpu::Buffer,
    ) -> Result<MultiViewValues, GpuError> {
        let _span = tracing::trace_span!("gpu_multi_view_losses").entered();
        let pair = self.check_frames(frames, reference_upstream)?;
        if settings.ncc_weight > 0.0 {
            self.check_greys(frames, &pair, settings)?;
        }
        let mut encoder = ctx.encoder("multiview geometric");
        self.encode_geometric(ctx, &mut encoder, frames, settings, reference_upstream)?;
        ctx.submit_and_wait("multiview geometric", encoder)?;
        if self.sample(ctx, settings, rng)? > 0 {
            let mut encoder = ctx.encoder("multiview ncc");
            self.encode_ncc(ctx, &mut encoder, frames, settings, reference_upstream)?;
            ctx.submit_and_wait("multiview ncc", encoder)?;
        }
        self.read(ctx)
    }

    /// Reads the values of the last evaluation back.
    pub fn read(&self, ctx: &GpuContext) -> Result<MultiViewValues, GpuError> {
        let r: Vec<f32> = read_back(ctx, "multiview result", &self.scalars, RESULT_LEN)?;
        // Counts are exact integers in f32 (below 2^24); `as` saturates anything else.
        Ok(MultiViewValues {
            geometric: f64::from(r[0]),
            ncc: f64::from(r[1]),
            mask_pixels: r[2] as usize,
            ncc_kept: r[3] as usize,
        })
    }

    /// Reads the geometric mask of the last evaluation back, one flag per reference pixel.
    pub fn read_mask(&self, ctx: &GpuContext) -> Result<Vec<bool>, GpuError> {
        let n = self.reference_pixels();
        let words: Vec<u32> = read_back(ctx, "multiview mask", &self.mask, n.div_ceil(32))?;
        Ok((0..n).map(|i| words[i / 32] >> (i % 32) & 1 == 1).collect())
    }
}

/// Records `dst += src` for the parameter gradients of two packed gradient buffers of the same
/// surfels (`train::step::add_parameter_grads`): means, rotations, log-scales, opacity logit
/// and SH; the mean2D / AbsGS slots (and the padding after them) stay `dst`'s. Bit-exact: one
/// f32 addition per value.
pub fn encode_add_parameter_grads(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    dst: &GpuSurfelGrads,
    src: &GpuSurfelGrads,
) -> Result<(), GpuError> {
    let what = "add parameter grads";
    if dst.count != src.count {
        return Err(GpuError::Invalid {
            what,
            reason: format!("{} surfels plus {} surfels", dst.count, src.count),
        });
    }
    if dst.grads == src.grads {
        return Err(GpuError::Invalid {
            what,
            reason: "source and destination are one buffer".into(),
        });
    }
    let len = dst
        .count
        .checked_mul(GRAD_STRIDE)
        .ok_or_else(|| GpuError::Invalid {
            what,
            reason: format!("{} surfels overflow", dst.count),
        })?;
    check_len("add parameter grads dst", &dst.grads, len)?;
    check_len("add parameter grads src", &src.grads, len)?;
    if len == 0 {
        return Ok(());
    }
    // The opacity logit is the last slot before the screen-space signals; SH starts after them.
    let params = AddParams {
        len: to_u32(what, len)?,
        stride: to_u32(what, GRAD_STRIDE)?,
        skip_from: to_u32(what, GRAD_OFFSETS[3] + 1)?,
        skip_to: to_u32(what, GRAD_OFFSETS[4])?,
    };
    let kernel = ctx.kernel(&ADD)?;
    let uniform = uniform_from(ctx, "add parameter grads params", &params)?;
    let bind = kernel.bind(ctx, &[&uniform, &src.grads, &dst.grads])?;
    let mut pass = pass(encoder, what);
    dispatch(ctx, &mut pass, &kernel, 0, &bind, groups(what, len)?);
    Ok(())
}

/// [`encode_add_parameter_grads`], submitted, waiting for the device.
pub fn add_parameter_grads(
    ctx: &GpuContext,
    dst: &GpuSurfelGrads,
    src: &GpuSurfelGrads,
) -> Result<(), GpuError> {
    let mut encoder = ctx.encoder("add parameter grads");
    encode_add_parameter_grads(ctx, &mut encoder, dst, src)?;
    ctx.submit_and_wait("add parameter grads", encoder)
}
