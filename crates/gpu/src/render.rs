//! The whole forward render on the GPU, `splat::render` stage for stage: projection
//! ([`crate::project`]) -> tile binning and sort ([`crate::bins`]) -> compositing and plane depth
//! ([`crate::composite`]). Everything stays on the device in a [`GpuFrame`] (what the backward pass
//! needs: [`crate::backward::render_backward`]); [`GpuFrame::read_output`] brings the images back
//! as a [`RenderOutput`].

use crate::bins::{bin_splats, GpuBins};
use crate::composite::{composite, GpuImages};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::project::{image_dims, project, GpuSplats, GpuSurfels};
use splat::{CameraF, RenderOutput, RenderSettings};

/// Device state of one forward render.
#[derive(Debug)]
pub struct GpuFrame {
    pub splats: GpuSplats,
    pub bins: GpuBins,
    pub images: GpuImages,
    /// The camera and settings of the render (the backward differentiates the same projection).
    pub camera: CameraF<f32>,
    pub settings: RenderSettings,
}

impl GpuFrame {
    /// The images and per-surfel results, as `splat::render` returns them.
    pub fn read_output(&self, ctx: &GpuContext) -> Result<RenderOutput<f32>, GpuError> {
        let radii = self.splats.read_radii(ctx)?;
        self.images.read_output(ctx, radii)
    }
}

/// Renders `surfels` from `cam` with `settings` (background, SH degree, near plane).
pub fn render(
    ctx: &GpuContext,
    surfels: &GpuSurfels,
    cam: &CameraF<f32>,
    settings: &RenderSettings,
) -> Result<GpuFrame, GpuError> {
    let _span = tracing::trace_span!("gpu_render", surfels = surfels.count).entered();
    let [width, height, ..] = image_dims(cam)?;
    let splats = project(ctx, surfels, cam, settings)?;
    let bins = bin_splats(ctx, &splats, width, height)?;
    let images = composite(ctx, &splats, &bins, cam, settings)?;
    Ok(GpuFrame {
        splats,
        bins,
        images,
        camera: *cam,
        settings: *settings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes::{camera, random_surfels};
    use crate::testing::test_context;
    use splat::RenderState;

    /// Worst absolute difference per output (depth relative to max(|depth|, 1)), and the number
    /// of surfels whose radius or observe count differ.
    #[derive(Debug, Default)]
    struct OutDiff {
        rgb: f32,
        alpha: f32,
        normal: f32,
        distance: f32,
        depth_rel: f32,
        radii: usize,
        observe: usize,
    }

    fn max_abs(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).fold(0.0f32, |m, (x, y)| {
            assert!(x.is_finite() == y.is_finite(), "{x} vs {y}");
            m.max((x - y).abs())
        })
    }

    fn compare(g: &RenderOutput<f32>, c: &RenderOutput<f32>) -> OutDiff {
        assert_eq!((g.width, g.height), (c.width, c.height));
        let depth_rel = g
            .depth
            .iter()
            .zip(&c.depth)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs() / y.abs().max(1.0)));
        OutDiff {
            rgb: max_abs(&g.rgb, &c.rgb),
            alpha: max_abs(&g.alpha, &c.alpha),
            normal: max_abs(&g.normal, &c.normal),
            distance: max_abs(&g.distance, &c.distance),
            depth_rel,
            radii: g.radii.iter().zip(&c.radii).filter(|(a, b)| a != b).count(),
            observe: g
                .observe
                .iter()
                .zip(&c.observe)
                .filter(|(a, b)| a != b)
                .count(),
        }
    }

    fn settings() -> RenderSettings {
        RenderSettings {
            background: [0.1, 0.2, 0.3],
            sh_degree: 3,
            near: 0.2,
            dilation: 0.3,
            opacity_compensation: false,
        }
    }

    #[test]
    fn compositing_the_cpu_splats_matches_the_cpu_images() {
        let Some(ctx) = test_context() else { return };
        for (seed, n, w, h) in [(11u64, 2000usize, 96u32, 80u32), (12, 4000, 61, 47)] {
            let surfels = random_surfels(seed, n);
            let camera = camera(w, h);
            let mut state = RenderState::default();
            let cpu = splat::render(&surfels, &camera, &settings(), &mut state).expect("cpu");
            let splats = GpuSplats::upload(&ctx, state.splats()).expect("splats");
            let bins = GpuBins::upload(&ctx, state.bins(), state.splats()).expect("bins");
            let cam = CameraF::<f32>::new(&camera);
            let images = composite(&ctx, &splats, &bins, &cam, &settings()).expect("composite");
            let radii = splats.read_radii(&ctx).expect("radii");
            let gpu = images.read_output(&ctx, radii).expect("read");
            let d = compare(&gpu, &cpu);
            eprintln!("composite only, {n} surfels {w} x {h}: {d:?}");
            assert!(d.rgb < 1e-5 && d.alpha < 1e-5 && d.normal < 1e-5, "{d:?}");
            assert!(d.distance < 1e-5 && d.depth_rel < 1e-5, "{d:?}");
            assert_eq!((d.radii, d.observe), (0, 0), "{d:?}");
        }
    }

    #[test]
    fn gpu_render_matches_splat_render() {
        let Some(ctx) = test_context() else { return };
        for (seed, n, w, h) in [(21u64, 2000usize, 96u32, 80u32), (22, 6000, 150, 101)] {
            let surfels = random_surfels(seed, n);
            let camera = camera(w, h);
            let mut state = RenderState::default();
            let cpu = splat::render(&surfels, &camera, &settings(), &mut state).expect("cpu");
            let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
            let cam = CameraF::<f32>::new(&camera);
            let frame = render(&ctx, &gs, &cam, &settings()).expect("gpu render");
            let gpu = frame.read_output(&ctx).expect("read");
            let d = compare(&gpu, &cpu);
            eprintln!(
                "render, {n} surfels {w} x {h} ({} intersections): {d:?}",
                frame.bins.total
            );
            assert_eq!(frame.bins.total as usize, state.intersections());
            // The scene exercises termination (T near 1e-4 ends a pixel) and tiles with more
            // than one 256-splat batch.
            let opaque = cpu.alpha.iter().filter(|&&a| a > 0.999).count();
            let bins = frame.bins.read(&ctx).expect("bins");
            let longest = (0..bins.tiles()).map(|t| bins.range(t).len()).max();
            eprintln!("{opaque} pixels with alpha > 0.999, longest tile list {longest:?}");
            assert!(opaque > 0 && longest > Some(256));
            assert!(d.rgb < 1e-4 && d.alpha < 1e-4 && d.normal < 1e-4, "{d:?}");
            assert!(d.distance < 1e-4 && d.depth_rel < 1e-4, "{d:?}");
            assert_eq!(d.radii, 0, "{d:?}");
            assert!(d.observe * 1000 <= n, "{d:?}");
        }
    }

    #[test]
    fn an_empty_scene_renders_the_background() {
        let Some(ctx) = test_context() else { return };
        let surfels = splat::Surfels::default();
        let gs = GpuSurfels::upload(&ctx, &surfels.params()).expect("surfels");
        let cam = CameraF::<f32>::new(&camera(20, 18));
        let out = render(&ctx, &gs, &cam, &settings())
            .expect("render")
            .read_output(&ctx)
            .expect("read");
        assert!(out.rgb.chunks(3).all(|c| c == settings().background));
        assert!(out.alpha.iter().chain(&out.normal).all(|&v| v == 0.0));
        assert!(out.depth.iter().all(|&v| v == 0.0));
    }
}
