//! TSDF fusion on the GPU: the integration step of `mesh::tsdf` (Open3D `ScalableTSDFVolume`
//! semantics, hashed 8^3 blocks) with the voxels on the device, so fusing many rendered depth
//! maps costs one small upload and one dispatch per frame instead of the CPU's per-voxel loop.
//!
//! Block allocation stays on the CPU: it back-projects every usable pixel and hashes block keys,
//! which is cheap, branchy and needs a hash map, and reusing `mesh::tsdf::touched_block_keys`
//! guarantees both backends allocate the same blocks in the same order. The GPU then updates
//! every voxel of the touched blocks, one invocation each, with the CPU's arithmetic (each
//! block's camera-space origin, the voxel steps and the per-pixel `|ray| / z` are computed on
//! the host by the CPU's own functions). Extraction also stays on the CPU for now:
//! [`GpuTsdfVolume::download`] gives back a `mesh::tsdf::TsdfVolume` for `extract_mesh`.

use crate::buffers::{storage_from, storage_from_records, storage_zeroed, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::{shader_struct, Vec3, Vec4};
use mesh::tsdf::{DepthFrame, TsdfError, TsdfParams, TsdfVolume, BLOCK, BLOCK_VOXELS};
use std::collections::HashMap;

const WORKGROUP: u32 = 256;

/// Bytes per block of the largest voxel buffer (colour, three floats per voxel), which sets how
/// many blocks fit one storage binding.
const COLOR_BYTES_PER_BLOCK: u64 = (BLOCK_VOXELS * 3 * 4) as u64;

pub(crate) static INTEGRATE: KernelSpec = KernelSpec {
    label: "tsdf_integrate",
    constants: &[&[
        ShaderConst::u32("WG", WORKGROUP),
        ShaderConst::count("BLOCK", BLOCK),
        ShaderConst::count("BLOCK_VOXELS", BLOCK_VOXELS),
    ]],
    source: include_str!("shaders/tsdf_integrate.wgsl"),
    entry_points: &["integrate"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        step0: Vec4,
        step1: Vec4,
        step2: Vec4,
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        width_f: f32,
        height_f: f32,
        trunc: f32,
        inv_trunc: f32,
        width: u32,
        height: u32,
        voxels: u32,
        has_color: u32,
    }
}

shader_struct! {
    /// One touched block as the shader reads it (WGSL `Slot`: the block's camera-space origin
    /// and its index; `block` fills the vec3's fourth lane).
    pub(crate) struct Slot {
        base: Vec3,
        block: u32,
    }
}

/// The voxel buffers of a volume, room for `capacity` blocks: block `b`'s voxel `n` (x slowest,
/// as `mesh::tsdf`) at `b * 512 + n` in `tsdf` and `weight`, and its colour at `3 (b * 512 + n)`
/// in `color`. Zero where nothing was observed.
#[derive(Debug)]
pub struct VoxelBuffers {
    pub tsdf: wgpu::Buffer,
    pub weight: wgpu::Buffer,
    pub color: wgpu::Buffer,
    pub capacity: usize,
}

/// The camera intrinsics the cached `|ray| / z` buffer was made for (f64 bits and size).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct IntrinsicsKey([u64; 4], u32, u32);

impl IntrinsicsKey {
    fn of(frame: &DepthFrame) -> Self {
        let cam = frame.camera;
        Self(
            [cam.fx, cam.fy, cam.cx, cam.cy].map(f64::to_bits),
            cam.width,
            cam.height,
        )
    }
}

/// A sparse TSDF volume whose voxels live on the device (see the module docs); the same
/// integration as `mesh::tsdf::TsdfVolume::integrate`, read back with [`Self::download`].
#[derive(Debug)]
pub struct GpuTsdfVolume {
    params: TsdfParams,
    /// Block index from block coordinates, in the CPU volume's allocation order.
    block_from_key: HashMap<[i32; 3], usize>,
    keys: Vec<[i32; 3]>,
    voxels: Option<VoxelBuffers>,
    /// `|ray| / z` per pixel for the last intrinsics seen, re-uploaded only when they change
    /// (the renders fused from one scene mostly share one camera model).
    multiplier: Option<(IntrinsicsKey, wgpu::Buffer)>,
}

/// A `mesh::tsdf` error (bad frame or parameters) as this crate's error.
fn tsdf_error(e: &TsdfError) -> GpuError {
    GpuError::Invalid {
        what: "tsdf",
        reason: e.to_string(),
    }
}

impl GpuTsdfVolume {
    /// An empty volume (no device memory until the first frame); the parameters are checked as
    /// by `mesh::tsdf::TsdfVolume::new`.
    pub fn new(params: TsdfParams) -> Result<Self, GpuError> {
        TsdfVolume::new(params).map_err(|e| tsdf_error(&e))?;
        Ok(Self {
            params,
            block_from_key: HashMap::new(),
            keys: Vec::new(),
            voxels: None,
            multiplier: None,
        })
    }

    /// The settings.
    pub fn params(&self) -> TsdfParams {
        self.params
    }

    /// Number of allocated blocks.
    pub fn block_count(&self) -> usize {
        self.keys.len()
    }

    /// Block keys in allocation order (the order of `mesh::tsdf::TsdfVolume::block_keys` for
    /// the same frames).
    pub fn block_keys(&self) -> &[[i32; 3]] {
        &self.keys
    }

    /// The device voxel buffers, `None` before the first block is allocated.
    pub fn voxel_buffers(&self) -> Option<&VoxelBuffers> {
        self.voxels.as_ref()
    }

    /// Integrates one frame (semantics of `mesh::tsdf`): blocks are allocated on the host, the
    /// voxels of every block the frame touches are updated on the device. Frame sizes are
    /// checked as on the CPU; on any error the volume is unchanged.
    pub fn integrate(&mut self, ctx: &GpuContext, frame: &DepthFrame) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_tsdf_integrate").entered();
        let pixels = TsdfVolume::check_frame(frame).map_err(|e| tsdf_error(&e))?;
        let cam = frame.camera;
        let invalid = |reason: String| GpuError::Invalid {
            what: "tsdf",
            reason,
        };
        if u32::try_from(pixels).is_err() || u32::try_from(3 * pixels).is_err() {
            return Err(invalid(format!(
                "camera '{}': {}x{} pixels exceed u32 indexing",
                cam.name, cam.width, cam.height
            )));
        }
        let keys = mesh::tsdf::touched_block_keys(&self.params, frame);
        if keys.is_empty() {
            return Ok(());
        }
        let voxels = u32::try_from(keys.len() * BLOCK_VOXELS)
            .map_err(|_| invalid(format!("{} touched blocks exceed u32 indexing", keys.len())))?;
        let fresh = keys
            .iter()
            .filter(|k| !self.block_from_key.contains_key(*k))
            .count();
        let blocks = self.keys.len() + fresh;
        if u32::try_from(blocks * BLOCK_VOXELS * 3).is_err() {
            return Err(invalid(format!("{blocks} blocks exceed u32 indexing")));
        }

        let mut encoder = ctx.encoder("tsdf integrate");
        // Nothing is committed to `self` until the device has run the frame, so an error
        // anywhere leaves the volume as it was.
        let grown = self.grow(ctx, &mut encoder, blocks)?;
        let Some(storage) = grown.as_ref().or(self.voxels.as_ref()) else {
            return Err(invalid("no voxel storage after allocation".into()));
        };
        // Same insertion order as `TsdfVolume::integrate`, hence the same block indices.
        let voxel_length = self.params.voxel_length;
        let mut fresh_keys = Vec::with_capacity(fresh);
        let slots: Vec<Slot> = keys
            .iter()
            .map(|&key| {
                let index = self.block_from_key.get(&key).copied().unwrap_or_else(|| {
                    fresh_keys.push(key);
                    self.keys.len() + fresh_keys.len() - 1
                });
                Slot {
                    base: Vec3(mesh::tsdf::block_base(cam, voxel_length, key)),
                    // Fits: checked against `blocks` above.
                    block: index as u32,
                }
            })
            .collect();

        // The CPU's usability rule, applied here so the shader only tests `depth > 0`.
        let depth: Vec<f32> = (0..pixels)
            .map(|p| mesh::tsdf::usable_depth(frame, p, self.params.depth_trunc).unwrap_or(0.0))
            .collect();
        let intrinsics = IntrinsicsKey::of(frame);
        let new_multiplier = match &self.multiplier {
            Some((k, _)) if *k == intrinsics => None,
            _ => {
                let m = mesh::tsdf::distance_multipliers(cam);
                Some(storage_from(ctx, "tsdf multiplier", &m)?)
            }
        };
        let Some(multiplier) = new_multiplier
            .as_ref()
            .or(self.multiplier.as_ref().map(|(_, b)| b))
        else {
            return Err(invalid("no multiplier buffer".into()));
        };
        let [step0, step1, step2] =
            mesh::tsdf::voxel_steps(cam, voxel_length).map(|[x, y, z]| Vec4([x, y, z, 0.0]));
        #[allow(clippy::cast_possible_truncation, clippy::cast_precision_loss)]
        let params = Params {
            step0,
            step1,
            step2,
            fx: cam.fx as f32,
            fy: cam.fy as f32,
            cx: cam.cx as f32,
            cy: cam.cy as f32,
            width_f: cam.width as f32,
            height_f: cam.height as f32,
            trunc: self.params.sdf_trunc,
            inv_trunc: 1.0 / self.params.sdf_trunc,
            width: cam.width,
            height: cam.height,
            voxels,
            has_color: u32::from(frame.color.is_some()),
        };
        let uniform = uniform_from(ctx, "tsdf params", &params)?;
        let slots = storage_from_records(ctx, "tsdf slots", &slots)?;
        let depth = storage_from(ctx, "tsdf depth", &depth)?;
        let color = storage_from(ctx, "tsdf frame colour", frame.color.unwrap_or(&[]))?;
        let kernel = ctx.kernel(&INTEGRATE)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                &slots,
                &depth,
                multiplier,
                &color,
                &storage.tsdf,
                &storage.weight,
                &storage.color,
            ],
        )?;
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("tsdf integrate"),
                timestamp_writes: None,
            });
            dispatch(
                ctx,
                &mut pass,
                &kernel,
                0,
                &bind,
                voxels.div_ceil(WORKGROUP),
            );
        }
        ctx.submit_and_wait("tsdf integrate", encoder)?;
        for key in fresh_keys {
            self.block_from_key.insert(key, self.keys.len());
            self.keys.push(key);
        }
        if let Some(g) = grown {
            self.voxels = Some(g);
        }
        if let Some(m) = new_multiplier {
            self.multiplier = Some((intrinsics, m));
        }
        Ok(())
    }

    /// New voxel buffers with room for at least `blocks` blocks when the current ones are too
    /// small, the old contents copied over in `encoder`; `None` when they suffice. Capacity
    /// doubles (up to the binding limit) so a growing volume reallocates O(log n) times.
    fn grow(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        blocks: usize,
    ) -> Result<Option<VoxelBuffers>, GpuError> {
        let old = self.voxels.as_ref();
        let capacity = old.map_or(0, |v| v.capacity);
        if blocks <= capacity {
            return Ok(None);
        }
        let limit = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let max_blocks = usize::try_from(limit / COLOR_BYTES_PER_BLOCK).unwrap_or(usize::MAX);
        // Past the limit, ask for exactly `blocks` so the error names the real need.
        let capacity = blocks.max((2 * capacity).min(max_blocks));
        let voxels = capacity * BLOCK_VOXELS;
        let new = VoxelBuffers {
            tsdf: storage_zeroed::<f32>(ctx, "tsdf values", voxels)?,
            weight: storage_zeroed::<f32>(ctx, "tsdf weights", voxels)?,
            color: storage_zeroed::<[f32; 3]>(ctx, "tsdf colours", voxels)?,
            capacity,
        };
        if let Some(old) = old {
            for (from, to) in [
                (&old.tsdf, &new.tsdf),
                (&old.weight, &new.weight),
                (&old.color, &new.color),
            ] {
                encoder.copy_buffer_to_buffer(from, 0, to, 0, from.size());
            }
        }
        Ok(Some(new))
    }

    /// Reads the volume back as a `mesh::tsdf::TsdfVolume` (same blocks, same order), for
    /// `extract_mesh` or inspection.
    pub fn download(&self, ctx: &GpuContext) -> Result<TsdfVolume, GpuError> {
        let _span = tracing::trace_span!("gpu_tsdf_download").entered();
        let n = self.keys.len() * BLOCK_VOXELS;
        let (tsdf, weight, color) = match self.voxels.as_ref() {
            Some(v) => (
                crate::buffers::read_back::<f32>(ctx, "tsdf values", &v.tsdf, n)?,
                crate::buffers::read_back::<f32>(ctx, "tsdf weights", &v.weight, n)?,
                crate::buffers::read_back::<[f32; 3]>(ctx, "tsdf colours", &v.color, n)?,
            ),
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        TsdfVolume::from_blocks(self.params, self.keys.clone(), &tsdf, &weight, &color)
            .map_err(|e| tsdf_error(&e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::test_context;
    use glam::{DMat3, DVec3};
    use mesh::tsdf::BLOCK;
    use scene::Camera;

    /// Camera at `centre` looking at the origin, `size` x `size` pixels, horizontal FOV 50
    /// degrees, principal point off centre so no symmetry hides an axis mix-up.
    fn look_at(name: &str, centre: DVec3, size: u32) -> Camera {
        let z = (-centre).normalize();
        let up = if z.z.abs() > 0.9 { DVec3::X } else { DVec3::Z };
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        let f = f64::from(size) / (2.0 * 25f64.to_radians().tan());
        let half = f64::from(size) / 2.0;
        Camera::new(
            name,
            size,
            size,
            f,
            1.03 * f,
            half + 1.3,
            half - 0.7,
            rotation,
            -(rotation * centre),
        )
        .expect("valid camera")
    }

    /// Depth and colour `(p + 1) / 2` of the unit sphere seen by `cam`, 0 where the ray misses.
    fn render_sphere(cam: &Camera) -> (Vec<f32>, Vec<f32>) {
        let (w, h) = (cam.width, cam.height);
        let (mut depth, mut color) = (Vec::new(), Vec::new());
        let o = cam.centre();
        for j in 0..h {
            for i in 0..w {
                let [u, v] = Camera::pixel_centre(i, j);
                // World ray with camera z = 1, so the ray parameter is the depth.
                let d = cam.rotation.transpose() * cam.ray_camera(u, v);
                let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
                let disc = b * b - 4.0 * a * c;
                if disc >= 0.0 {
                    let s = (-b - disc.sqrt()) / (2.0 * a);
                    let p = o + d * s;
                    depth.push(s as f32);
                    color.extend([p.x, p.y, p.z].map(|x| ((x + 1.0) / 2.0) as f32));
                } else {
                    depth.push(0.0);
                    color.extend([0.0; 3]);
                }
            }
        }
        (depth, color)
    }

    struct View {
        camera: Camera,
        depth: Vec<f32>,
        color: Option<Vec<f32>>,
        mask: Option<Vec<bool>>,
    }

    impl View {
        fn frame(&self) -> DepthFrame<'_> {
            DepthFrame {
                camera: &self.camera,
                depth: &self.depth,
                color: self.color.as_deref(),
                mask: self.mask.as_deref(),
            }
        }
    }

    /// Four 64 x 64 views of the unit sphere from distance 2.6-3.2, exercising every skip rule:
    /// a checkered mask on one view, NaN / infinite / negative depths sprinkled in, a depth
    /// truncation (2.5) that cuts the rim of the sphere (depths 1.8-2.8), and one view without
    /// colour.
    fn sphere_views() -> Vec<View> {
        let centres = [
            DVec3::new(3.0, 0.4, 0.8),
            DVec3::new(-1.2, 2.5, 0.3),
            DVec3::new(0.5, -1.0, -2.6),
            DVec3::new(-1.8, -1.9, 1.2),
        ];
        centres
            .iter()
            .enumerate()
            .map(|(n, &c)| {
                let camera = look_at(&format!("v{n}"), c, 64);
                let (mut depth, color) = render_sphere(&camera);
                for (p, d) in depth.iter_mut().enumerate() {
                    match p % 97 {
                        0 => *d = f32::NAN,
                        1 => *d = f32::INFINITY,
                        2 => *d = -1.0,
                        _ => {}
                    }
                }
                let mask = (n == 1).then(|| {
                    (0..64 * 64)
                        .map(|p| ((p % 64) / 8 + (p / 64) / 8) % 3 != 0)
                        .collect()
                });
                View {
                    camera,
                    depth,
                    color: (n != 2).then_some(color),
                    mask,
                }
            })
            .collect()
    }

    fn params() -> TsdfParams {
        TsdfParams {
            depth_trunc: 2.5,
            ..TsdfParams::new(0.05)
        }
    }

    #[test]
    fn gpu_integration_matches_the_cpu_on_a_sphere() {
        let Some(ctx) = test_context() else { return };
        let views = sphere_views();
        let mut cpu = TsdfVolume::new(params()).expect("params");
        let mut gpu = GpuTsdfVolume::new(params()).expect("params");
        let mut capacities = Vec::new();
        for view in &views {
            cpu.integrate(&view.frame()).expect("cpu integrate");
            gpu.integrate(&ctx, &view.frame()).expect("gpu integrate");
            capacities.push(gpu.voxel_buffers().map_or(0, |v| v.capacity));
        }
        // The later views allocate new blocks, so the voxel buffers grew (and were copied).
        assert!(
            capacities.windows(2).any(|w| w[1] > w[0]),
            "capacities {capacities:?}"
        );
        let down = gpu.download(&ctx).expect("download");
        assert_eq!(down.block_keys(), cpu.block_keys());
        assert_eq!(gpu.block_keys(), cpu.block_keys());
        assert!(
            (100..2000).contains(&cpu.block_count()),
            "{} blocks",
            cpu.block_count()
        );

        let (mut d_tsdf, mut d_color, mut weight_mismatch) = (0.0f32, 0.0f32, 0usize);
        let b = BLOCK as i32;
        for key in cpu.block_keys() {
            for n in 0..BLOCK_VOXELS as i32 {
                let local = [n / (b * b), (n / b) % b, n % b];
                let voxel = [0, 1, 2].map(|a| key[a] * b + local[a]);
                let (ct, cw, cc) = cpu.voxel(voxel).expect("cpu voxel");
                let (gt, gw, gc) = down.voxel(voxel).expect("gpu voxel");
                if cw != gw {
                    weight_mismatch += 1;
                    continue;
                }
                d_tsdf = d_tsdf.max((ct - gt).abs());
                for a in 0..3 {
                    d_color = d_color.max((cc[a] - gc[a]).abs());
                }
            }
        }
        let observed = cpu.observed_voxels();
        eprintln!(
            "tsdf gpu vs cpu: {} blocks, {observed} observed voxels, max |d tsdf| {d_tsdf:e}, \
             max |d colour| {d_color:e}, {weight_mismatch} weight mismatches",
            cpu.block_count()
        );
        assert_eq!(down.observed_voxels(), observed);
        assert_eq!(weight_mismatch, 0);
        assert!(d_tsdf <= 1e-5 && d_color <= 1e-5);

        let (cm, gm) = (cpu.extract_mesh(), down.extract_mesh());
        // Same voxels observed, so marching cubes sees the same cells and signs (a tsdf value
        // within 1e-5 of zero could flip a sign; none does here): identical topology, vertices
        // within the tsdf difference times the voxel length.
        assert!(!cm.triangles.is_empty());
        assert_eq!(cm.triangles, gm.triangles);
        let d_pos = cm
            .positions
            .iter()
            .zip(&gm.positions)
            .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
            .fold(0.0f32, f32::max);
        eprintln!(
            "tsdf meshes: {} faces each, max |d position| {d_pos:e}",
            cm.triangles.len()
        );
        assert!(d_pos <= 1e-5);
    }

    #[test]
    fn gpu_integration_rejects_bad_frames_and_params() {
        let Some(ctx) = test_context() else { return };
        let views = sphere_views();
        let view = &views[0];
        let mut gpu = GpuTsdfVolume::new(params()).expect("params");
        let short = &view.depth[..view.depth.len() - 1];
        let bad_depth = DepthFrame {
            depth: short,
            ..view.frame()
        };
        let err = gpu.integrate(&ctx, &bad_depth).expect_err("short depth");
        assert!(err.to_string().contains("depth"), "{err}");
        let short_color = &view.color.as_deref().expect("colour")[1..];
        let bad_color = DepthFrame {
            color: Some(short_color),
            ..view.frame()
        };
        assert!(gpu.integrate(&ctx, &bad_color).is_err());
        let short_mask = vec![true; 10];
        let bad_mask = DepthFrame {
            mask: Some(&short_mask),
            ..view.frame()
        };
        assert!(gpu.integrate(&ctx, &bad_mask).is_err());
        assert_eq!(gpu.block_count(), 0);
        assert!(gpu.voxel_buffers().is_none());
        assert_eq!(gpu.download(&ctx).expect("empty").block_count(), 0);
        assert!(GpuTsdfVolume::new(TsdfParams::new(0.0)).is_err());
        // A valid frame still integrates afterwards.
        gpu.integrate(&ctx, &view.frame()).expect("valid frame");
        assert!(gpu.block_count() > 0);
    }
}
