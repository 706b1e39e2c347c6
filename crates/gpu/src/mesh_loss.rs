//! The mesh losses of stage 2 on the GPU, twin of `train::stage2::mesh_loss::mesh_losses`:
//! between the surfel render and the proxy mesh rendered in the same view, on the pixels where
//! both depths are positive,
//! - depth, [`MeshDepthForm::Code`] `log(1 + |D_m - D_s| / E)` or [`MeshDepthForm::Paper`]
//!   `|log D_s - log D_m|`,
//! - normal `1 - |<n_m, n_s / |n_s|>|` (camera space; pixels with a zero or non-finite surfel
//!   normal count but add no normal term),
//!
//! each averaged over the counted pixels, `sign(0) = 0`, the gradients of `w_depth L_MD +
//! w_normal L_MN` for both sides.
//!
//! The surfel side comes from a render's planes ([`RenderMaps`]) and its gradients are ADDED
//! into the depth and normal planes of the render backward's upstream buffer (the layout of
//! [`crate::render_backward_device`]; the backward must then be told the depth plane is a
//! gradient), as [`crate::depth_normal::GpuDepthNormalLoss`] does, so several losses can share
//! it. The mesh side is a depth (1 f32 per pixel) and a normal (3 f32 per pixel) buffer, as
//! [`crate::raster::GpuRaster`]'s; its gradients are written into [`GpuMeshLoss::grad_depth`]
//! and [`GpuMeshLoss::grad_normal`] (zero on pixels not counted), the inputs of
//! [`crate::raster::rasterize_backward_device`]. The values and the count stay on the device in
//! [`GpuMeshLoss::result`]. Four dispatches: count, its one-workgroup finish, the per-pixel loss
//! and gradients (which need `1 / count`), the value finish; every sum is a fixed tree
//! (deterministic, no float atomics).

use crate::backward::upstream_len;
use crate::buffers::{check_len, read_back, storage_output, uniform_from};
use crate::composite::{DEPTH_PLANE, NORMAL_PLANE};
use crate::context::GpuContext;
use crate::depth_normal::RenderMaps;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::raster::GpuRaster;
use crate::shader_constants::ShaderConst;

const WORKGROUP: u32 = 256;
/// The `form` of the uniform.
const FORM_CODE: u32 = 0;
const FORM_PAPER: u32 = 1;
/// f32 values of [`GpuMeshLoss::result`]: `[L_depth, L_normal, count, 0]`.
pub const RESULT_LEN: usize = 4;
/// Most pixels of one loss: the count is kept as an f32, exact up to 2^24.
pub const MAX_PIXELS: usize = 1 << 24;

/// Entry points of `shaders/mesh_loss.wgsl`, in [`MESH_LOSS`] order.
const COUNT: usize = 0;
const COUNT_FINISH: usize = 1;
const LOSS: usize = 2;
const LOSS_FINISH: usize = 3;

pub(crate) static MESH_LOSS: KernelSpec = KernelSpec {
    label: "mesh_loss",
    constants: &[&[
        ShaderConst::u32("WG", WORKGROUP),
        ShaderConst::u32("FORM_CODE", FORM_CODE),
    ]],
    source: concat!(
        include_str!("shaders/workgroup_sum.wgsl"),
        include_str!("shaders/mesh_loss.wgsl")
    ),
    entry_points: &["count", "count_finish", "loss", "loss_finish"],
    bindings: &[
        Binding::Uniform,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

/// The form of the mesh depth loss (`train::stage2::MeshDepthLoss`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshDepthForm {
    /// The authors' code: `log(1 + |D_m - D_s| / E)`.
    Code,
    /// The paper: `|log D_s - log D_m|`.
    Paper,
}

/// The settings of one mesh-loss evaluation.
#[derive(Clone, Copy, Debug)]
pub struct MeshLossSettings {
    /// Scene extent E (code form).
    pub extent: f32,
    pub form: MeshDepthForm,
    /// Weights of the depth and normal terms in the gradients.
    pub w_depth: f32,
    pub w_normal: f32,
}

/// Values read back from [`GpuMeshLoss::result`] (unweighted, as the CPU's `MeshLossValues`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GpuMeshLossValues {
    pub depth: f32,
    pub normal: f32,
    pub count: usize,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    len: u32,
    n_partials: u32,
    normal_at: u32,
    depth_at: u32,
    grad_normal_at: u32,
    grad_depth_at: u32,
    form: u32,
    _pad0: u32,
    extent: f32,
    w_depth: f32,
    w_normal: f32,
    _pad1: f32,
}

/// Device scratch, mesh-side gradients and result of the mesh losses for one image size,
/// reused across steps.
#[derive(Debug)]
pub struct GpuMeshLoss {
    pub width: usize,
    pub height: usize,
    n_partials: u32,
    partials: wgpu::Buffer,
    /// `dL/d D_m`, one f32 per pixel, rewritten by each run.
    pub grad_depth: wgpu::Buffer,
    /// `dL/d n_m`, three f32 per pixel, rewritten by each run.
    pub grad_normal: wgpu::Buffer,
    /// [`RESULT_LEN`] f32: `[L_depth, L_normal, count, 0]` of the last run.
    pub result: wgpu::Buffer,
}

impl GpuMeshLoss {
    /// Allocates the buffers for `width x height` maps.
    pub fn new(ctx: &GpuContext, width: usize, height: usize) -> Result<Self, GpuError> {
        let n = width.saturating_mul(height);
        if n == 0 || n > MAX_PIXELS {
            return Err(GpuError::Invalid {
                what: "mesh loss",
                reason: format!("{width} x {height} pixels (1 to {MAX_PIXELS} supported)"),
            });
        }
        let n_partials = (n as u32).div_ceil(WORKGROUP);
        Ok(Self {
            width,
            height,
            n_partials,
            partials: storage_output::<[f32; 4]>(
                ctx,
                "mesh loss workgroup sums",
                n_partials as usize,
            )?,
            grad_depth: storage_output::<f32>(ctx, "mesh loss mesh depth grad", n)?,
            grad_normal: storage_output::<f32>(ctx, "mesh loss mesh normal grad", 3 * n)?,
            result: storage_output::<f32>(ctx, "mesh loss result", RESULT_LEN)?,
        })
    }

    /// Records the mesh losses of the surfel render `maps` against the mesh's `mesh_depth` (at
    /// least `width * height` f32) and `mesh_normal` (at least `3 * width * height` f32) into
    /// `encoder`: adds the surfel-side gradients into the normal and depth planes of `upstream`
    /// (at least [`upstream_len`] f32, its other planes left alone), writes the mesh-side ones
    /// into [`Self::grad_depth`] and [`Self::grad_normal`], the values into [`Self::result`].
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        maps: &RenderMaps<'_>,
        mesh_depth: &wgpu::Buffer,
        mesh_normal: &wgpu::Buffer,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let n = self.width * self.height;
        let need = maps
            .normal_at
            .saturating_add(3 * n)
            .max(maps.depth_at.saturating_add(n));
        check_len("mesh loss render maps", maps.buffer, need)?;
        check_len("mesh loss mesh depth", mesh_depth, n)?;
        check_len("mesh loss mesh normal", mesh_normal, 3 * n)?;
        check_len("mesh loss upstream", upstream, upstream_len(n))?;
        let at = |v: usize| {
            u32::try_from(v).map_err(|_| GpuError::Invalid {
                what: "mesh loss maps",
                reason: format!("offset {v} exceeds u32 indexing"),
            })
        };
        let params = Params {
            len: n as u32,
            n_partials: self.n_partials,
            normal_at: at(maps.normal_at)?,
            depth_at: at(maps.depth_at)?,
            grad_normal_at: at(NORMAL_PLANE * n)?,
            grad_depth_at: at(DEPTH_PLANE * n)?,
            form: match settings.form {
                MeshDepthForm::Code => FORM_CODE,
                MeshDepthForm::Paper => FORM_PAPER,
            },
            _pad0: 0,
            extent: settings.extent,
            w_depth: settings.w_depth,
            w_normal: settings.w_normal,
            _pad1: 0.0,
        };
        let kernel = ctx.kernel(&MESH_LOSS)?;
        // A fresh uniform per call, so two encodes before one submit keep their own settings.
        let uniform = uniform_from(ctx, "mesh loss params", &params);
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                maps.buffer,
                mesh_depth,
                mesh_normal,
                upstream,
                &self.grad_depth,
                &self.grad_normal,
                &self.partials,
                &self.result,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("mesh loss"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &kernel, COUNT, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, COUNT_FINISH, &bind, 1);
        dispatch(ctx, &mut pass, &kernel, LOSS, &bind, self.n_partials);
        dispatch(ctx, &mut pass, &kernel, LOSS_FINISH, &bind, 1);
        Ok(())
    }

    /// [`Self::encode`], submitted, waiting for the device (the outputs stay on the device).
    pub fn run(
        &self,
        ctx: &GpuContext,
        maps: &RenderMaps<'_>,
        mesh_depth: &wgpu::Buffer,
        mesh_normal: &wgpu::Buffer,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_mesh_loss", width = self.width).entered();
        let mut encoder = ctx.encoder("mesh loss");
        self.encode(
            ctx,
            &mut encoder,
            maps,
            mesh_depth,
            mesh_normal,
            settings,
            upstream,
        )?;
        ctx.submit_and_wait("mesh loss", encoder)
    }

    /// [`Self::run`] with the mesh side from a rasterisation of the same view.
    pub fn run_raster(
        &self,
        ctx: &GpuContext,
        maps: &RenderMaps<'_>,
        raster: &GpuRaster,
        settings: &MeshLossSettings,
        upstream: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        if (raster.width, raster.height) != (self.width, self.height) {
            return Err(GpuError::Invalid {
                what: "mesh loss raster",
                reason: format!(
                    "{} x {} for a loss of {} x {}",
                    raster.width, raster.height, self.width, self.height
                ),
            });
        }
        self.run(ctx, maps, &raster.depth, &raster.normal, settings, upstream)
    }

    /// Reads the values of the last run back.
    pub fn read(&self, ctx: &GpuContext) -> Result<GpuMeshLossValues, GpuError> {
        let r: Vec<f32> = read_back(ctx, "mesh loss result", &self.result, RESULT_LEN)?;
        Ok(GpuMeshLossValues {
            depth: r[0],
            normal: r[1],
            count: r[2] as usize,
        })
    }

    /// Reads the mesh-side gradients of the last run back: per pixel `dL/d D_m` and `dL/d n_m`.
    pub fn read_mesh_grads(&self, ctx: &GpuContext) -> Result<(Vec<f32>, Vec<[f32; 3]>), GpuError> {
        let n = self.width * self.height;
        Ok((
            read_back(ctx, "mesh loss mesh depth grad", &self.grad_depth, n)?,
            read_back(ctx, "mesh loss mesh normal grad", &self.grad_normal, n)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{storage_from, storage_zeroed};
    use crate::testing::test_context;
    use scene::rng::SplitMix64;
    use train::stage2::mesh_loss::{mesh_losses, MeshLossGrads, MeshLossInputs};
    use train::stage2::MeshDepthLoss;

    /// Random maps of one view in the render's layout: surfel depth in [1, 3] and mesh depth
    /// in [1, 3] each with ~10% zeros, surfel normals in [-1, 1]^3 with a few zero, unit mesh
    /// normals.
    struct Case {
        n: usize,
        planes: Vec<f32>,
        mesh_depth: Vec<f32>,
        mesh_normal: Vec<[f32; 3]>,
    }

    fn random_case(n: usize, seed: u64) -> Case {
        let mut rng = SplitMix64::new(seed);
        let mut planes: Vec<f32> = (0..9 * n).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        for p in 0..n {
            planes[8 * n + p] = if rng.next_u32().is_multiple_of(10) {
                0.0
            } else {
                rng.range_f32(1.0, 3.0)
            };
            if rng.next_u32().is_multiple_of(25) {
                planes[4 * n + 3 * p..4 * n + 3 * p + 3].fill(0.0);
            }
        }
        let mesh_depth = (0..n)
            .map(|_| {
                if rng.next_u32().is_multiple_of(10) {
                    0.0
                } else {
                    rng.range_f32(1.0, 3.0)
                }
            })
            .collect();
        let mesh_normal = (0..n)
            .map(|_| {
                let v = [0; 3].map(|_| rng.range_f32(-1.0, 1.0));
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-3);
                v.map(|x| x / l)
            })
            .collect();
        Case {
            n,
            planes,
            mesh_depth,
            mesh_normal,
        }
    }

    fn to64(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&x| f64::from(x)).collect()
    }

    /// `max |a - b| / max |b|`.
    fn rel_err(a: &[f32], b: &[f64]) -> f64 {
        assert_eq!(a.len(), b.len());
        assert!(a.iter().all(|x| x.is_finite()), "non-finite GPU values");
        let top = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
        err / top.max(1e-30)
    }

    fn cpu<T: splat::Real>(
        c: &Case,
        conv: impl Fn(f32) -> T,
        extent: f32,
        form: MeshDepthLoss,
        w: (f32, f32),
    ) -> (train::stage2::mesh_loss::MeshLossValues, MeshLossGrads<T>) {
        let n = c.n;
        let v = |s: &[f32]| s.iter().map(|&x| conv(x)).collect::<Vec<T>>();
        let (ds, ns, dm) = (
            v(&c.planes[8 * n..9 * n]),
            v(&c.planes[4 * n..7 * n]),
            v(&c.mesh_depth),
        );
        let nm: Vec<[T; 3]> = c.mesh_normal.iter().map(|m| m.map(&conv)).collect();
        let inputs = MeshLossInputs {
            surfel_depth: &ds,
            surfel_normal: &ns,
            mesh_depth: &dm,
            mesh_normal: &nm,
            extent: conv(extent),
            form,
        };
        let mut g = MeshLossGrads::default();
        let values = mesh_losses(&inputs, conv(w.0), conv(w.1), &mut g);
        (values, g)
    }

    #[test]
    fn mesh_losses_match_train_for_both_forms() {
        let Some(ctx) = test_context() else { return };
        let (w, h) = (37usize, 23usize);
        let n = w * h;
        for (form, seed) in [(MeshDepthForm::Code, 1u64), (MeshDepthForm::Paper, 2)] {
            let c = random_case(n, seed);
            let settings = MeshLossSettings {
                extent: 2.5,
                form,
                w_depth: 0.7,
                w_normal: 0.3,
            };
            let cpu_form = match form {
                MeshDepthForm::Code => MeshDepthLoss::Code,
                MeshDepthForm::Paper => MeshDepthLoss::Paper,
            };
            let wts = (settings.w_depth, settings.w_normal);
            let (v32, g32) = cpu(&c, |x| x, settings.extent, cpu_form, wts);
            let (v64, g64) = cpu(&c, f64::from, settings.extent, cpu_form, wts);
            assert_eq!(v32.count, v64.count);

            let maps_buf = storage_from(&ctx, "planes", &c.planes).expect("upload");
            let maps = RenderMaps::render_layout(&maps_buf, n);
            let md = storage_from(&ctx, "mesh depth", &c.mesh_depth).expect("upload");
            let mn = storage_from(&ctx, "mesh normal", &c.mesh_normal).expect("upload");
            // A non-zero upstream: the surfel side must add into it.
            let mut rng = SplitMix64::new(seed + 50);
            let up0: Vec<f32> = (0..upstream_len(n))
                .map(|_| rng.range_f32(-0.01, 0.01))
                .collect();
            let up = storage_from(&ctx, "upstream", &up0).expect("upload");
            let loss = GpuMeshLoss::new(&ctx, w, h).expect("alloc");
            loss.run(&ctx, &maps, &md, &mn, &settings, &up)
                .expect("run");
            let gv = loss.read(&ctx).expect("read");
            let (gd, gn) = loss.read_mesh_grads(&ctx).expect("read");
            let up1: Vec<f32> = read_back(&ctx, "upstream", &up, upstream_len(n)).expect("read");

            assert_eq!(gv.count, v64.count, "{form:?} count");
            let rel = |a: f32, b: f64| (f64::from(a) - b).abs() / b.abs().max(1e-30);
            let (ed, en) = (rel(gv.depth, v64.depth), rel(gv.normal, v64.normal));
            let (ed32, en32) = (rel(gv.depth, v32.depth), rel(gv.normal, v32.normal));
            // Other planes untouched, bit for bit.
            let other = |i: usize| i < 4 * n || (7 * n..8 * n).contains(&i);
            assert!((0..upstream_len(n))
                .filter(|&i| other(i))
                .all(|i| up1[i].to_bits() == up0[i].to_bits()));
            // The added gradients against the CPU's, plus the initial upstream in f64.
            let added = |at: usize, g: &[f64]| -> Vec<f64> {
                g.iter()
                    .enumerate()
                    .map(|(i, &x)| f64::from(up0[at + i]) + x)
                    .collect()
            };
            let added_err = |at: usize, len: usize, g: &[f64]| {
                // Error relative to the largest gradient (not to the upstream noise).
                let top = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let want = added(at, g);
                let err = up1[at..at + len]
                    .iter()
                    .zip(&want)
                    .fold(0.0f64, |m, (x, y)| m.max((f64::from(*x) - y).abs()));
                err / top.max(1e-30)
            };
            let e_sd = added_err(8 * n, n, &g64.surfel_depth);
            let e_sn = added_err(4 * n, 3 * n, &g64.surfel_normal);
            let e_md = rel_err(&gd, &g64.mesh_depth);
            let flat = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
            let gm64: Vec<f64> = g64.mesh_normal.iter().flatten().copied().collect();
            let e_mn = rel_err(&flat(&gn), &gm64);
            let e_md32 = rel_err(&gd, &to64(&g32.mesh_depth));
            let e_mn32 = rel_err(&flat(&gn), &to64(&flat(&g32.mesh_normal)));
            eprintln!(
                "mesh loss {form:?} {w}x{h} ({} counted): values vs f64 {ed:.2e} {en:.2e}, vs \
                 f32 {ed32:.2e} {en32:.2e}; grads (max abs err / max |grad|) vs f64: surfel \
                 depth {e_sd:.2e} normal {e_sn:.2e}, mesh depth {e_md:.2e} normal {e_mn:.2e}; \
                 mesh vs f32 {e_md32:.2e} {e_mn32:.2e}",
                gv.count
            );
            for (what, e) in [
                ("depth value", ed),
                ("normal value", en),
                ("surfel depth grad", e_sd),
                ("surfel normal grad", e_sn),
                ("mesh depth grad", e_md),
                ("mesh normal grad", e_mn),
            ] {
                assert!(e < 1e-5, "{form:?} {what}: {e:.3e}");
            }
            // Pixels not counted get exactly zero mesh gradient, as the CPU's.
            for p in 0..n {
                if !(c.planes[8 * n + p] > 0.0 && c.mesh_depth[p] > 0.0) {
                    assert!(gd[p] == 0.0 && gn[p] == [0.0; 3]);
                }
            }
        }
    }

    #[test]
    fn no_counted_pixel_gives_zero() {
        let Some(ctx) = test_context() else { return };
        let n = 10;
        let planes = vec![0.0f32; 9 * n];
        let maps_buf = storage_from(&ctx, "planes", &planes).expect("upload");
        let md = storage_from(&ctx, "mesh depth", &[1.0f32; 10]).expect("upload");
        let mn = storage_from(&ctx, "mesh normal", &[0.5f32; 30]).expect("upload");
        let up = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
        let loss = GpuMeshLoss::new(&ctx, 5, 2).expect("alloc");
        let settings = MeshLossSettings {
            extent: 1.0,
            form: MeshDepthForm::Code,
            w_depth: 1.0,
            w_normal: 1.0,
        };
        let maps = RenderMaps::render_layout(&maps_buf, n);
        loss.run(&ctx, &maps, &md, &mn, &settings, &up)
            .expect("run");
        assert_eq!(loss.read(&ctx).expect("read"), GpuMeshLossValues::default());
        let up1: Vec<f32> = read_back(&ctx, "upstream", &up, upstream_len(n)).expect("read");
        assert!(up1.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let Some(ctx) = test_context() else { return };
        let (w, h) = (6, 5);
        let n = w * h;
        let loss = GpuMeshLoss::new(&ctx, w, h).expect("alloc");
        assert!(matches!(
            GpuMeshLoss::new(&ctx, 0, 4),
            Err(GpuError::Invalid { .. })
        ));
        let planes = storage_zeroed::<f32>(&ctx, "planes", 9 * n).expect("alloc");
        let short = storage_zeroed::<f32>(&ctx, "short", n - 1).expect("alloc");
        let depth = storage_zeroed::<f32>(&ctx, "depth", n).expect("alloc");
        let normal = storage_zeroed::<f32>(&ctx, "normal", 3 * n).expect("alloc");
        let up = storage_zeroed::<f32>(&ctx, "upstream", upstream_len(n)).expect("alloc");
        let maps = RenderMaps::render_layout(&planes, n);
        let settings = MeshLossSettings {
            extent: 1.0,
            form: MeshDepthForm::Paper,
            w_depth: 1.0,
            w_normal: 1.0,
        };
        let length = |r: Result<(), GpuError>| matches!(r, Err(GpuError::LengthMismatch { .. }));
        assert!(length(
            loss.run(&ctx, &maps, &short, &normal, &settings, &up)
        ));
        assert!(length(
            loss.run(&ctx, &maps, &depth, &depth, &settings, &up)
        ));
        assert!(length(
            loss.run(&ctx, &maps, &depth, &normal, &settings, &normal)
        ));
        let small_maps = RenderMaps::render_layout(&normal, n);
        assert!(length(loss.run(
            &ctx,
            &small_maps,
            &depth,
            &normal,
            &settings,
            &up
        )));
        // The maps of a larger image do not fit this loss's planes either.
        let other = GpuMeshLoss::new(&ctx, w + 1, h).expect("alloc");
        assert!(length(
            other.run(&ctx, &maps, &depth, &normal, &settings, &up)
        ));
        // The right sizes run.
        loss.run(&ctx, &maps, &depth, &normal, &settings, &up)
            .expect("run");
    }
}
