//! Per-surfel projection on the GPU: `splat::project::project_all` in f32 (activations, SH
//! colour, EWA 2D covariance with 3DGS's ratio clamp and 0.3 low-pass, conic, radius, culling by
//! near plane / singular covariance / empty tile rectangle, the 1/255 pixel box, camera-facing
//! normal and plane distance) for every surfel at once, into a device buffer of [`GpuSplat`]s
//! that binning and compositing read.
//!
//! The shader follows the CPU operation for operation, so the two differ only where the GPU's
//! `exp`, `log`, `sqrt` or division round differently from Rust's (a few ulp), or where a driver
//! contracts a multiply-add. See the test for the measured differences.

use crate::buffers::{
    read_back, read_records, storage_from, storage_from_records, storage_output, stride,
    uniform_from,
};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::{ShaderConst, SH_BASIS, TILING};
use crate::wgsl_types::{shader_struct, Vec4};
use splat::project::Splat;
use splat::{CameraF, RenderSettings, SurfelParams, SH_COEFFS, TILE};

const WORKGROUP: u32 = 256;

pub(crate) static PROJECT: KernelSpec = KernelSpec {
    label: "project",
    constants: &[&TILING, &SH_BASIS, &[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/common.wgsl"),
        include_str!("shaders/sh_eval.wgsl"),
        include_str!("shaders/camera.wgsl"),
        include_str!("shaders/project.wgsl")
    ),
    entry_points: &["project"],
    bindings: &[
        Binding::uniform::<CameraParams>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    /// One projected splat as the shaders store it (the WGSL `Splat` of `common.wgsl`): the
    /// fields of [`splat::project::Splat`] flattened into 19 four-byte scalars.
    #[derive(Clone, Copy, Debug, Default, PartialEq)]
    pub struct GpuSplat {
        pub x: f32,
        pub y: f32,
        pub conic_a: f32,
        pub conic_b: f32,
        pub conic_c: f32,
        pub opacity: f32,
        pub r: f32,
        pub g: f32,
        pub b: f32,
        /// Camera-space normal.
        pub nx: f32,
        pub ny: f32,
        pub nz: f32,
        /// Plane distance.
        pub dist: f32,
        pub depth: f32,
        /// Inclusive pixel box (empty when bx0 > bx1).
        pub bx0: i32,
        pub bx1: i32,
        pub by0: i32,
        pub by1: i32,
        pub radius: u32,
    }
}

impl From<&Splat<f32>> for GpuSplat {
    fn from(s: &Splat<f32>) -> Self {
        let [x, y] = s.xy;
        let [conic_a, conic_b, conic_c] = s.conic;
        let [r, g, b, nx, ny, nz, dist] = s.feat;
        let [bx0, bx1, by0, by1] = s.bbox;
        Self {
            x,
            y,
            conic_a,
            conic_b,
            conic_c,
            opacity: s.opacity,
            r,
            g,
            b,
            nx,
            ny,
            nz,
            dist,
            depth: s.depth,
            bx0,
            bx1,
            by0,
            by1,
            radius: s.radius,
        }
    }
}

impl From<GpuSplat> for Splat<f32> {
    fn from(s: GpuSplat) -> Self {
        Self {
            xy: [s.x, s.y],
            conic: [s.conic_a, s.conic_b, s.conic_c],
            opacity: s.opacity,
            feat: [s.r, s.g, s.b, s.nx, s.ny, s.nz, s.dist],
            depth: s.depth,
            bbox: [s.bx0, s.bx1, s.by0, s.by1],
            radius: s.radius,
        }
    }
}

/// Surfel parameters on the device, flat f32 per surfel: means 3, quaternions (w, x, y, z) 4,
/// log-scales 3, opacity logits 1, SH 48 (as [`splat::Surfels`]).
#[derive(Debug)]
pub struct GpuSurfels {
    pub means: wgpu::Buffer,
    pub rotations: wgpu::Buffer,
    pub log_scales: wgpu::Buffer,
    pub opacity_logits: wgpu::Buffer,
    pub sh: wgpu::Buffer,
    pub count: usize,
}

impl GpuSurfels {
    /// Uploads `params` (which must be consistent: one rotation, scale, logit and 16 SH
    /// coefficients per mean).
    pub fn upload(ctx: &GpuContext, params: &SurfelParams<'_, f32>) -> Result<Self, GpuError> {
        if !params.is_consistent() {
            return Err(GpuError::Invalid {
                what: "surfels",
                reason: format!(
                    "buffers disagree on the count ({} means; rotations, scales, opacities and \
                     {SH_COEFFS} SH per surfel must match)",
                    params.count()
                ),
            });
        }
        Ok(Self {
            means: storage_from(ctx, "surfel means", params.means)?,
            rotations: storage_from(ctx, "surfel rotations", params.rotations)?,
            log_scales: storage_from(ctx, "surfel log-scales", params.log_scales)?,
            opacity_logits: storage_from(ctx, "surfel opacity logits", params.opacity_logits)?,
            sh: storage_from(ctx, "surfel sh", params.sh)?,
            count: params.count(),
        })
    }
}

/// The projection of every surfel: one [`GpuSplat`] and its radius (0 = culled) per surfel.
#[derive(Debug)]
pub struct GpuSplats {
    pub splats: wgpu::Buffer,
    pub radii: wgpu::Buffer,
    pub count: usize,
}

impl GpuSplats {
    /// Uploads splats projected elsewhere (the CPU's, to test binning and compositing apart
    /// from projection).
    pub fn upload(ctx: &GpuContext, splats: &[Splat<f32>]) -> Result<Self, GpuError> {
        let gs: Vec<GpuSplat> = splats.iter().map(GpuSplat::from).collect();
        let radii: Vec<u32> = splats.iter().map(|s| s.radius).collect();
        Ok(Self {
            splats: storage_from_records(ctx, "splats", &gs)?,
            radii: storage_from(ctx, "splat radii", &radii)?,
            count: splats.len(),
        })
    }

    /// Reads the splats back in `splat`'s type.
    pub fn read(&self, ctx: &GpuContext) -> Result<Vec<Splat<f32>>, GpuError> {
        let gs: Vec<GpuSplat> = read_records(ctx, "splats", &self.splats, self.count)?;
        Ok(gs.into_iter().map(Splat::from).collect())
    }

    /// Reads the radii back.
    pub fn read_radii(&self, ctx: &GpuContext) -> Result<Vec<u32>, GpuError> {
        read_back(ctx, "splat radii", &self.radii, self.count)
    }
}

shader_struct! {
    /// The WGSL `Camera` uniform of the projection shaders (forward and backward).
    pub(crate) struct CameraParams {
        rot0: Vec4,
        rot1: Vec4,
        rot2: Vec4,
        trans: Vec4,
        centre: Vec4,
        fx: f32,
        fy: f32,
        px: f32,
        py: f32,
        tan_x: f32,
        tan_y: f32,
        near: f32,
        dilation: f32,
        width: u32,
        height: u32,
        tiles_x: u32,
        tiles_y: u32,
        count: u32,
        degree: u32,
        compensate: u32,
    }
}

/// The camera uniform for `count` surfels projected with `settings`.
pub(crate) fn camera_params(
    cam: &CameraF<f32>,
    settings: &RenderSettings,
    count: u32,
) -> Result<CameraParams, GpuError> {
    let [width, height, tiles_x, tiles_y] = image_dims(cam)?;
    let [rot0, rot1, rot2] = cam.rot.map(|[x, y, z]| Vec4([x, y, z, 0.0]));
    let [tx, ty, tz] = cam.trans;
    let [cx, cy, cz] = cam.centre;
    Ok(CameraParams {
        rot0,
        rot1,
        rot2,
        trans: Vec4([tx, ty, tz, 0.0]),
        centre: Vec4([cx, cy, cz, 0.0]),
        fx: cam.fx,
        fy: cam.fy,
        px: cam.px,
        py: cam.py,
        tan_x: cam.tan_half_fov_x,
        tan_y: cam.tan_half_fov_y,
        near: settings.near,
        dilation: settings.dilation,
        width,
        height,
        tiles_x,
        tiles_y,
        count,
        degree: settings.sh_degree as u32,
        compensate: u32::from(settings.opacity_compensation),
    })
}

/// Image size as u32 with its tile grid, or an error for images u32 cannot index.
pub(crate) fn image_dims(cam: &CameraF<f32>) -> Result<[u32; 4], GpuError> {
    let w = u32::try_from(cam.width).ok();
    let h = u32::try_from(cam.height).ok();
    match (w, h) {
        (Some(w), Some(h)) if u64::from(w) * u64::from(h) * 10 < u64::from(u32::MAX) => {
            Ok([w, h, w.div_ceil(TILE as u32), h.div_ceil(TILE as u32)])
        }
        _ => Err(GpuError::Invalid {
            what: "image size",
            reason: format!("{} x {} exceeds u32 pixel indexing", cam.width, cam.height),
        }),
    }
}

/// Projects every surfel of `surfels` seen by `cam` with `settings` (its SH degree and near
/// plane; the background is for compositing). Waits for the device.
pub fn project(
    ctx: &GpuContext,
    surfels: &GpuSurfels,
    cam: &CameraF<f32>,
    settings: &RenderSettings,
) -> Result<GpuSplats, GpuError> {
    let _span = tracing::trace_span!("gpu_project", count = surfels.count).entered();
    let out = GpuSplats {
        // At least one element: a binding of an array of structs must hold one.
        splats: storage_output::<u8>(ctx, "splats", surfels.count.max(1) * stride::<GpuSplat>())?,
        radii: storage_output::<u32>(ctx, "splat radii", surfels.count)?,
        count: surfels.count,
    };
    let mut encoder = ctx.encoder("project");
    record_project(ctx, &mut encoder, surfels, cam, settings, &out)?;
    ctx.submit_and_wait("project", encoder)?;
    Ok(out)
}

/// Records the projection of `surfels` into `out` (which must hold `surfels.count` splats).
pub(crate) fn record_project(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    surfels: &GpuSurfels,
    cam: &CameraF<f32>,
    settings: &RenderSettings,
    out: &GpuSplats,
) -> Result<(), GpuError> {
    let invalid = |reason: String| GpuError::Invalid {
        what: "project",
        reason,
    };
    if settings.sh_degree > splat::sh::MAX_SH_DEGREE {
        return Err(invalid(format!(
            "SH degree {} above {}",
            settings.sh_degree,
            splat::sh::MAX_SH_DEGREE
        )));
    }
    if out.count != surfels.count {
        return Err(invalid(format!(
            "{} output splats for {} surfels",
            out.count, surfels.count
        )));
    }
    let n = u32::try_from(surfels.count)
        .map_err(|_| invalid(format!("{} surfels exceed u32 indexing", surfels.count)))?;
    if n == 0 {
        return Ok(());
    }
    let params = camera_params(cam, settings, n)?;
    let kernel = ctx.kernel(&PROJECT)?;
    let uniform = uniform_from(ctx, "project params", &params)?;
    let bind = kernel.bind(
        ctx,
        &[
            &uniform,
            &surfels.means,
            &surfels.rotations,
            &surfels.log_scales,
            &surfels.opacity_logits,
            &surfels.sh,
            &out.splats,
            &out.radii,
        ],
    )?;
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some("project"),
        timestamp_writes: None,
    });
    dispatch(ctx, &mut pass, &kernel, 0, &bind, n.div_ceil(WORKGROUP));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes::{camera, random_surfels};
    use crate::testing::test_context;
    use splat::project::project_all;

    /// Worst differences between GPU and CPU splats, and counts of discrete mismatches.
    #[derive(Debug, Default)]
    struct Diff {
        both_visible: usize,
        culling: usize,
        radius: usize,
        bbox: usize,
        bbox_max: i32,
        xy_rel: f32,
        conic_rel: f32,
        opacity: f32,
        feat: f32,
        depth_rel: f32,
    }

    fn compare(gpu: &[Splat<f32>], cpu: &[Splat<f32>]) -> Diff {
        assert_eq!(gpu.len(), cpu.len());
        let empty = Splat {
            bbox: [0, -1, 0, -1],
            ..Splat::default()
        };
        let mut d = Diff::default();
        for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
            if (g.radius == 0) != (c.radius == 0) {
                d.culling += 1;
                continue;
            }
            if c.radius == 0 {
                assert_eq!(*g, empty, "culled splat {i}");
                continue;
            }
            d.both_visible += 1;
            d.radius += usize::from(g.radius != c.radius);
            if g.bbox != c.bbox {
                d.bbox += 1;
                for k in 0..4 {
                    d.bbox_max = d.bbox_max.max((g.bbox[k] - c.bbox[k]).abs());
                }
            }
            for k in 0..2 {
                let e = (g.xy[k] - c.xy[k]).abs() / c.xy[k].abs().max(1.0);
                d.xy_rel = d.xy_rel.max(e);
            }
            let scale = c.conic.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for k in 0..3 {
                d.conic_rel = d.conic_rel.max((g.conic[k] - c.conic[k]).abs() / scale);
            }
            d.opacity = d.opacity.max((g.opacity - c.opacity).abs());
            for k in 0..7 {
                d.feat = d.feat.max((g.feat[k] - c.feat[k]).abs());
            }
            d.depth_rel = d.depth_rel.max((g.depth - c.depth).abs() / c.depth.abs());
        }
        d
    }

    #[test]
    fn projection_matches_the_cpu_splats() {
        let Some(ctx) = test_context() else { return };
        let n = 20_000;
        let surfels = random_surfels(7, n);
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("upload");
        for (w, h, degree, compensated) in [
            (96u32, 80u32, 3usize, false),
            (203, 117, 1, false),
            (96, 80, 3, true),
        ] {
            let cam = CameraF::<f32>::new(&camera(w, h));
            let settings = RenderSettings {
                background: [0.1, 0.2, 0.3],
                sh_degree: degree,
                near: 0.2,
                dilation: 0.17, // Not 3DGS's 0.3, so a shader that ignored the uniform would fail.
                opacity_compensation: compensated,
            };
            let mut cpu = Vec::new();
            project_all(&surfels.params(), &cam, &settings, &mut cpu);
            let out = project(&ctx, &gs, &cam, &settings).expect("project");
            let gpu = out.read(&ctx).expect("read");
            let radii = out.read_radii(&ctx).expect("radii");
            assert!(radii.iter().zip(&gpu).all(|(r, s)| *r == s.radius));
            let d = compare(&gpu, &cpu);
            eprintln!("{w} x {h}, degree {degree}, compensation {compensated}: {d:?}");
            // The scene must exercise both culling and visible splats.
            assert!(d.both_visible > n / 4 && d.both_visible < n, "{d:?}");
            // Discrete outputs: exact but for values that land on a rounding boundary.
            let frac = |k: usize| k as f64 / d.both_visible as f64;
            assert!(frac(d.culling) < 1e-3, "{d:?}");
            assert!(frac(d.radius) < 1e-3, "{d:?}");
            assert!(frac(d.bbox) < 1e-3 && d.bbox_max <= 1, "{d:?}");
            assert!(d.xy_rel < 1e-5, "{d:?}");
            // Conic: the GPU's exp of the log-scales differs by an ulp or two, and det = a c - b^2
            // cancels up to ~100x for thin surfels seen edge-on.
            assert!(d.conic_rel < 1e-4, "{d:?}");
            assert!(d.depth_rel < 1e-6, "{d:?}");
            // Compensated opacities go through det_raw = (a - s)(c - s) - b^2, which cancels like
            // det (measured 8.5e-6 on lavapipe).
            let opacity_tol = if compensated { 2e-5 } else { 1e-6 };
            assert!(d.opacity < opacity_tol, "{d:?}");
            assert!(d.feat < 1e-5, "{d:?}");
        }
    }

    #[test]
    fn bad_projection_arguments_are_errors() {
        let Some(ctx) = test_context() else { return };
        let mut surfels = random_surfels(1, 10);
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("upload");
        let cam = CameraF::<f32>::new(&camera(32, 32));
        let settings = RenderSettings {
            sh_degree: 4,
            ..RenderSettings::default()
        };
        assert!(project(&ctx, &gs, &cam, &settings).is_err());
        surfels.opacity_logits.pop();
        assert!(GpuSurfels::upload(&ctx, &surfels.params()).is_err());
    }
}
