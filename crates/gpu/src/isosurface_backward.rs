//! The stage-2 proxy chain's vertex step around marching cubes on the device: the twin of the
//! middle of `train::stage2::proxy::ProxyChain`, between the DPSR field and the rasteriser.
//!
//! - Forward ([`GpuProxyVertices::world_vertices`]): world-space vertices of a [`GpuIsoMesh`],
//!   `cube.inverse(v / R)` of its grid-index positions, as `ProxyChain::build` maps
//!   `mesh::isosurface::vertex_positions`. Marching cubes already computes its positions as
//!   `vertex_positions` does from the same f32 field (`node0 + t e_axis`, `t = (iso - phi0) /
//!   (phi1 - phi0)`), so they are reused and only transformed.
//! - Backward ([`GpuProxyVertices::backward`]): `dL/dphi` on the `R^3` grid from `dL/d(world
//!   vertices)` (three f32 per vertex, the layout `crate::raster::rasterize_backward_device`
//!   writes), the `2 half / R` scale of `ProxyChain::backward` followed by
//!   `mesh::isosurface::vertex_positions_backward`. The result, [`GpuProxyVertices::grad_field`],
//!   is `crate::dpsr::GpuDpsr::backward_device`'s `grad_phi` input.
//!
//! The backward gathers per grid node over its six incident lattice edges rather than
//! scattering per vertex: deterministic without float atomics, every node written (so nothing
//! to clear), padding nodes never visited. It needs the vertex of an edge, which marching cubes
//! does not keep as a map, but its crossing records ([`GpuIsoMesh::crossings`]) are sorted by
//! edge key, so a binary search finds it; only edges that cross the iso value are searched.
//! Edges are visited in the CPU's vertex order with the CPU's arithmetic per term, so the sums
//! match the CPU's up to the device's division rounding (measured in the tests).

use crate::buffers::{check_len, read_back, storage_output, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::isosurface::GpuIsoMesh;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::raster::MeshBuffers;
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use mesh::points::UnitCube;

const WORKGROUP: u32 = 256;

pub(crate) static WORLD: KernelSpec = KernelSpec {
    label: "isosurface_backward_world",
    constants: &[&[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/isosurface_backward_common.wgsl"),
        include_str!("shaders/isosurface_backward_world.wgsl")
    ),
    entry_points: &["world_vertices"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static FIELD: KernelSpec = KernelSpec {
    label: "isosurface_backward_field",
    constants: &[&[ShaderConst::u32("WG", WORKGROUP)]],
    source: concat!(
        include_str!("shaders/isosurface_backward_common.wgsl"),
        include_str!("shaders/isosurface_backward_field.wgsl")
    ),
    entry_points: &["field_gradient"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    /// The uniform of both shaders (`Params` in `isosurface_backward_common.wgsl`).
    pub(crate) struct Params {
        lx: u32,
        ly: u32,
        lz: u32,
        padded: u32,
        nx: u32,
        ny: u32,
        nz: u32,
        vertices: u32,
        iso: f32,
        pad: f32,
        inv_res: f32,
        grad_scale: f32,
        centre_x: f32,
        centre_y: f32,
        centre_z: f32,
        world_scale: f32,
    }
}

/// The vertex step of the proxy chain for one grid resolution and normalisation cube, with the
/// field gradient buffer reused across iterations.
#[derive(Debug)]
pub struct GpuProxyVertices {
    res: usize,
    cube: UnitCube,
    iso: f32,
    /// `R^3` f32, layout `(i R + j) R + k`: `dL/dphi` of the last [`Self::backward`]
    /// (unspecified before the first).
    pub grad_field: wgpu::Buffer,
}

impl GpuProxyVertices {
    /// The step for meshes of an `R^3` field (`res = R`) extracted at `iso` (`ProxyChain` uses
    /// 0), normalised with `cube`.
    pub fn new(ctx: &GpuContext, res: usize, cube: UnitCube, iso: f32) -> Result<Self, GpuError> {
        if res == 0 {
            return Err(GpuError::Invalid {
                what: "proxy vertices",
                reason: "grid resolution 0".into(),
            });
        }
        if !iso.is_finite() {
            return Err(GpuError::Invalid {
                what: "proxy vertices",
                reason: format!("iso value {iso} is not finite"),
            });
        }
        if !(cube.half.is_finite() && cube.half > 0.0 && cube.centre.iter().all(|c| c.is_finite()))
        {
            return Err(GpuError::Invalid {
                what: "proxy vertices",
                reason: format!("cube {cube:?} is not finite with a positive half-size"),
            });
        }
        let nodes = res
            .checked_mul(res)
            .and_then(|n| n.checked_mul(res))
            .filter(|&n| u32::try_from(n).is_ok())
            .ok_or_else(|| GpuError::Invalid {
                what: "proxy vertices",
                reason: format!("{res}^3 grid nodes exceed u32 indexing"),
            })?;
        Ok(Self {
            res,
            cube,
            iso,
            grad_field: storage_output::<f32>(ctx, "proxy field gradient", nodes)?,
        })
    }

    /// The grid resolution `R`.
    pub fn res(&self) -> usize {
        self.res
    }

    /// The normalisation cube.
    pub fn cube(&self) -> UnitCube {
        self.cube
    }

    /// The uniform for `mesh`, refusing a mesh of another grid.
    fn params(&self, mesh: &GpuIsoMesh) -> Result<Params, GpuError> {
        let (grid, pad) = mesh.source_grid();
        if grid != [self.res; 3] {
            return Err(GpuError::Invalid {
                what: "proxy vertices",
                reason: format!(
                    "mesh of a {grid:?} grid, the step is for {}^3 fields",
                    self.res
                ),
            });
        }
        let p = u32::from(pad.is_some());
        // Fits: `new` checked R^3 against u32, and marching cubes its lattice.
        let r = self.res as u32;
        // The CPU's constants in f32, computed as ProxyChain (T = f32) computes them: 1 / R in
        // f32, and 2 half / R, 2 half and the centre in f64 then rounded.
        let res_f = self.res as f64;
        let [centre_x, centre_y, centre_z] = self.cube.centre.map(|c| c as f32);
        Ok(Params {
            lx: r + 2 * p,
            ly: r + 2 * p,
            lz: r + 2 * p,
            padded: p,
            nx: r,
            ny: r,
            nz: r,
            vertices: mesh.vertex_count as u32,
            iso: self.iso,
            pad: pad.unwrap_or(0.0),
            inv_res: 1.0 / (res_f as f32),
            grad_scale: (2.0 * self.cube.half / res_f) as f32,
            centre_x,
            centre_y,
            centre_z,
            world_scale: (2.0 * self.cube.half) as f32,
        })
    }

    /// Records the world-space vertices of `mesh` into `world` (at least three f32 per vertex).
    pub fn encode_world_vertices(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        mesh: &GpuIsoMesh,
        world: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let params = self.params(mesh)?;
        check_len("proxy world vertices", world, 3 * mesh.vertex_count)?;
        if mesh.vertex_count == 0 {
            return Ok(());
        }
        let kernel = ctx.kernel(&WORLD)?;
        let uniform = uniform_from(ctx, "proxy vertices params", &params)?;
        let bind = kernel.bind(ctx, &[&uniform, &mesh.positions, world])?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("proxy world vertices"),
            timestamp_writes: None,
        });
        dispatch(
            ctx,
            &mut pass,
            &kernel,
            0,
            &bind,
            params.vertices.div_ceil(WORKGROUP),
        );
        Ok(())
    }

    /// The world-space vertices of `mesh` (`ProxyChain::vertices`) in a new buffer of three f32
    /// per vertex, waiting for the device.
    pub fn world_vertices(
        &self,
        ctx: &GpuContext,
        mesh: &GpuIsoMesh,
    ) -> Result<wgpu::Buffer, GpuError> {
        let _span = tracing::trace_span!("gpu_proxy_world_vertices").entered();
        let world = storage_output::<[f32; 3]>(ctx, "proxy world vertices", mesh.vertex_count)?;
        let mut encoder = ctx.encoder("proxy world vertices");
        self.encode_world_vertices(ctx, &mut encoder, mesh, &world)?;
        ctx.submit_and_wait("proxy world vertices", encoder)?;
        Ok(world)
    }

    /// Records `dL/dphi` into [`Self::grad_field`] (every node written): `field` is the `R^3`
    /// f32 field `mesh` was extracted from (at the iso value of [`Self::new`]), `grad_world`
    /// `dL/d(world vertices)`, at least three f32 per vertex of `mesh`.
    pub fn encode_backward(
        &self,
        ctx: &GpuContext,
        encoder: &mut wgpu::CommandEncoder,
        mesh: &GpuIsoMesh,
        field: &wgpu::Buffer,
        grad_world: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let params = self.params(mesh)?;
        let nodes = self.res * self.res * self.res;
        check_len("proxy field", field, nodes)?;
        check_len("proxy vertex gradient", grad_world, 3 * mesh.vertex_count)?;
        if mesh.vertex_count == 0 {
            // No vertex, no gradient: only the clear the gather would have done.
            encoder.clear_buffer(&self.grad_field, 0, None);
            return Ok(());
        }
        let kernel = ctx.kernel(&FIELD)?;
        let uniform = uniform_from(ctx, "proxy vertices params", &params)?;
        let bind = kernel.bind(
            ctx,
            &[
                &uniform,
                field,
                &mesh.crossings,
                grad_world,
                &self.grad_field,
            ],
        )?;
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("proxy field gradient"),
            timestamp_writes: None,
        });
        // Fits: `new` checked R^3 against u32.
        let groups = (nodes as u32).div_ceil(WORKGROUP);
        dispatch(ctx, &mut pass, &kernel, 0, &bind, groups);
        Ok(())
    }

    /// [`Self::encode_backward`], submitted, waiting for the device; the gradient stays in
    /// [`Self::grad_field`].
    pub fn backward(
        &self,
        ctx: &GpuContext,
        mesh: &GpuIsoMesh,
        field: &wgpu::Buffer,
        grad_world: &wgpu::Buffer,
    ) -> Result<(), GpuError> {
        let _span = tracing::trace_span!("gpu_proxy_field_gradient", vertices = mesh.vertex_count)
            .entered();
        let mut encoder = ctx.encoder("proxy field gradient");
        self.encode_backward(ctx, &mut encoder, mesh, field, grad_world)?;
        ctx.submit_and_wait("proxy field gradient", encoder)
    }

    /// Reads [`Self::grad_field`] back (`R^3` values).
    pub fn read_grad_field(&self, ctx: &GpuContext) -> Result<Vec<f32>, GpuError> {
        read_back(
            ctx,
            "proxy field gradient",
            &self.grad_field,
            self.res * self.res * self.res,
        )
    }
}

/// The mesh the rasteriser sees: `world` vertices (from [`GpuProxyVertices::world_vertices`])
/// with `mesh`'s triangles.
pub fn world_mesh<'a>(mesh: &'a GpuIsoMesh, world: &'a wgpu::Buffer) -> MeshBuffers<'a> {
    MeshBuffers {
        positions: world,
        triangles: &mesh.triangles,
        vertex_count: mesh.vertex_count,
        triangle_count: mesh.triangle_count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffers::{storage_from, storage_zeroed};
    use crate::dpsr::GpuDpsr;
    use crate::isosurface::marching_cubes_device;
    use crate::testing::test_context;
    use mesh::dpsr::DpsrSolver;
    use mesh::isosurface::{
        marching_cubes_padded, vertex_positions, vertex_positions_backward, IsoMesh, NO_NODE,
    };
    use scene::rng::SplitMix64;

    /// ProxyChain's padding value.
    const PAD: f32 = mesh::dpsr::PAD as f32;

    /// `count` points on a sphere inside the unit cube with outward unit normals.
    fn sphere(rng: &mut SplitMix64, count: usize) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let (centre, radius) = ([0.5f32, 0.47, 0.52], 0.3f32);
        let mut points = Vec::with_capacity(count);
        let mut normals = Vec::with_capacity(count);
        while points.len() < count {
            let v = [0; 3].map(|_| rng.range_f32(-1.0, 1.0));
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if !(0.1..=1.0).contains(&len) {
                continue;
            }
            let nrm = v.map(|x| x / len);
            points.push([0, 1, 2].map(|a| centre[a] + radius * nrm[a]));
            normals.push(nrm);
        }
        (points, normals)
    }

    fn cube() -> UnitCube {
        UnitCube {
            centre: [0.31, -1.7, 2.4],
            half: 1.37,
        }
    }

    /// ProxyChain::build's world vertices (T = f32) of `iso`'s crossings on `phi`.
    fn cpu_world(iso: &IsoMesh, phi: &[f32], r: usize, cube: UnitCube) -> Vec<[f32; 3]> {
        let grid = vertex_positions(&iso.crossings, phi, 0.0f32, PAD);
        let inv_r = 1.0f32 / r as f32;
        grid.iter()
            .map(|v| cube.inverse(v.map(|x| x * inv_r)))
            .collect()
    }

    /// ProxyChain::backward's field gradient (T = f32) from world vertex gradients.
    fn cpu_grad_field(
        iso: &IsoMesh,
        phi: &[f32],
        r: usize,
        cube: UnitCube,
        grad_world: &[[f32; 3]],
    ) -> Vec<f32> {
        let s = (2.0 * cube.half / r as f64) as f32;
        let gv: Vec<[f32; 3]> = grad_world.iter().map(|g| g.map(|x| x * s)).collect();
        let mut gphi = vec![0.0f32; phi.len()];
        vertex_positions_backward(&iso.crossings, phi, 0.0, PAD, &gv, &mut gphi);
        gphi
    }

    /// The same in f64 from the f32 inputs, for the size of the f32 rounding itself.
    fn f64_grad_field(
        iso: &IsoMesh,
        phi: &[f32],
        r: usize,
        cube: UnitCube,
        grad_world: &[[f32; 3]],
    ) -> Vec<f64> {
        let s = 2.0 * cube.half / r as f64;
        let gv: Vec<[f64; 3]> = grad_world
            .iter()
            .map(|g| g.map(|x| f64::from(x) * s))
            .collect();
        let phi64: Vec<f64> = phi.iter().map(|&x| f64::from(x)).collect();
        let mut gphi = vec![0.0f64; phi.len()];
        vertex_positions_backward(&iso.crossings, &phi64, 0.0, f64::from(PAD), &gv, &mut gphi);
        gphi
    }

    fn random_grads(rng: &mut SplitMix64, n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| [0; 3].map(|_| rng.range_f32(-1.0, 1.0)))
            .collect()
    }

    /// Max |a - b| / max |b|, and how many values differ in bits.
    fn rel_to_max(a: &[f32], b: &[f32]) -> (f64, usize) {
        let top = b.iter().fold(0.0f64, |m, &x| m.max(f64::from(x).abs()));
        let err = a.iter().zip(b).fold(0.0f64, |m, (&x, &y)| {
            m.max((f64::from(x) - f64::from(y)).abs())
        });
        let bits = a
            .iter()
            .zip(b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        (err / top.max(1e-30), bits)
    }

    /// Grid nodes that are an end of some crossing.
    fn touched(iso: &IsoMesh, n: usize) -> Vec<bool> {
        let mut t = vec![false; n];
        for c in &iso.crossings {
            for &node in &c.nodes {
                if node != NO_NODE {
                    t[node] = true;
                }
            }
        }
        t
    }

    #[test]
    fn dpsr_sphere_vertices_and_field_gradient_match_the_cpu() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(0x1B);
        let cube = cube();
        // sigma 0 is the trainer's default; 1.5 a smoother field.
        for (r, sigma, count) in [(24usize, 0.0, 1500usize), (40, 1.5, 3000), (48, 0.0, 4000)] {
            let (points, normals) = sphere(&mut rng, count);
            let mut solver = DpsrSolver::<f32>::new(r, sigma).expect("solver");
            let phi = solver.forward(&points, &normals).expect("forward").to_vec();
            let cpu_iso = marching_cubes_padded(&phi, [r; 3], 0.0, PAD).expect("cpu mc");
            assert!(!cpu_iso.triangles.is_empty());
            let field = storage_from(&ctx, "field", &phi).expect("upload");
            let mesh = marching_cubes_device(&ctx, &field, [r; 3], 0.0, Some(PAD)).expect("mc");
            assert_eq!(mesh.vertex_count, cpu_iso.positions.len());
            let step = GpuProxyVertices::new(&ctx, r, cube, 0.0).expect("step");

            // Marching cubes' positions are vertex_positions of the same field, bit for bit on
            // a device with correctly rounded division (the reuse the forward relies on).
            let gpu_iso = mesh.read(&ctx).expect("read");
            let recomputed = vertex_positions(&gpu_iso.crossings, &phi, 0.0f32, PAD);
            let pos_bits = recomputed
                .as_flattened()
                .iter()
                .zip(gpu_iso.positions.as_flattened())
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();

            let world = step.world_vertices(&ctx, &mesh).expect("world");
            let got: Vec<[f32; 3]> =
                read_back(&ctx, "world", &world, mesh.vertex_count).expect("read");
            let want = cpu_world(&cpu_iso, &phi, r, cube);
            let mut e_world = 0f64;
            for (a, b) in got.as_flattened().iter().zip(want.as_flattened()) {
                let rel = (f64::from(*a) - f64::from(*b)).abs() / f64::from(b.abs()).max(1.0);
                e_world = e_world.max(rel);
            }
            let world_bits = got
                .as_flattened()
                .iter()
                .zip(want.as_flattened())
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count();

            let gw = random_grads(&mut rng, mesh.vertex_count);
            let gw_buf = storage_from(&ctx, "vertex grads", &gw).expect("upload");
            // Poison the output: every node must be written.
            ctx.queue.write_buffer(
                &step.grad_field,
                0,
                bytemuck::cast_slice(&vec![f32::NAN; r * r * r]),
            );
            step.backward(&ctx, &mesh, &field, &gw_buf)
                .expect("backward");
            let gphi = step.read_grad_field(&ctx).expect("read");
            let want = cpu_grad_field(&cpu_iso, &phi, r, cube, &gw);
            let (e_grad, grad_bits) = rel_to_max(&gphi, &want);
            let exact = f64_grad_field(&cpu_iso, &phi, r, cube, &gw);
            let top = exact.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let e_f64 = gphi
                .iter()
                .zip(&exact)
                .fold(0.0f64, |m, (&a, &b)| m.max((f64::from(a) - b).abs()))
                / top;
            let e_cpu_f64 = want
                .iter()
                .zip(&exact)
                .fold(0.0f64, |m, (&a, &b)| m.max((f64::from(a) - b).abs()))
                / top;
            let touched = touched(&cpu_iso, phi.len());
            let untouched_nonzero = gphi
                .iter()
                .zip(&touched)
                .filter(|(g, t)| !**t && g.to_bits() != 0)
                .count();
            eprintln!(
                "R = {r}: {} vertices, {} of {} nodes touched; positions vs vertex_positions: {} \
                 of {} differ in bits; world max rel err {e_world:.2e} ({world_bits} differ in \
                 bits); dL/dphi vs CPU f32 (max abs err / max |g|) {e_grad:.2e} ({grad_bits} \
                 differ in bits), vs f64 {e_f64:.2e} (CPU f32 vs f64 {e_cpu_f64:.2e})",
                mesh.vertex_count,
                touched.iter().filter(|t| **t).count(),
                phi.len(),
                pos_bits,
                3 * mesh.vertex_count,
            );
            assert!(e_world <= 1e-6, "world {e_world:.3e}");
            assert!(e_grad <= 1e-5, "grad vs f32 {e_grad:.3e}");
            assert!(e_f64 <= 1e-5, "grad vs f64 {e_f64:.3e}");
            assert_eq!(untouched_nonzero, 0, "nodes without a crossing must be +0");

            // Deterministic: a second run gives the same bits.
            step.backward(&ctx, &mesh, &field, &gw_buf)
                .expect("backward");
            let again = step.read_grad_field(&ctx).expect("read");
            assert!(again
                .iter()
                .zip(&gphi)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    /// Grid edges whose two nodes are finite, one below 0 and one not.
    fn finite_crossing_edges(v: &[f32], r: usize) -> usize {
        let at = |i: usize, j: usize, k: usize| v[(i * r + j) * r + k];
        let mut count = 0;
        for i in 0..r {
            for j in 0..r {
                for k in 0..r {
                    let a = at(i, j, k);
                    for (p, q, w) in [(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)] {
                        if p < r && q < r && w < r {
                            let b = at(p, q, w);
                            let crossing = (a < 0.0) != (b < 0.0);
                            count += usize::from(a.is_finite() && b.is_finite() && crossing);
                        }
                    }
                }
            }
        }
        count
    }

    #[test]
    fn noisy_unpadded_and_invalid_nodes_match_the_cpu() {
        let Some(ctx) = test_context() else { return };
        // A rough field with NaN nodes, unpadded: edges cross without a vertex (cells skipped
        // around the NaN), and the grid boundary cuts the surface.
        let r = 13usize;
        let mut rng = SplitMix64::new(0x2C);
        let mut phi: Vec<f32> = (0..r * r * r).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        for x in &mut phi {
            if rng.next_u32().is_multiple_of(29) {
                *x = f32::NAN;
            }
        }
        let cube = cube();
        let field = storage_from(&ctx, "field", &phi).expect("upload");
        let step = GpuProxyVertices::new(&ctx, r, cube, 0.0).expect("step");
        for pad in [None, Some(PAD)] {
            let cpu_iso = match pad {
                Some(p) => marching_cubes_padded(&phi, [r; 3], 0.0, p),
                None => mesh::isosurface::marching_cubes(&phi, [r; 3], 0.0),
            }
            .expect("cpu mc");
            let mesh = marching_cubes_device(&ctx, &field, [r; 3], 0.0, pad).expect("mc");
            assert_eq!(mesh.vertex_count, cpu_iso.positions.len());
            if pad.is_none() {
                // Some crossing edges between finite nodes have no vertex (only skipped cells
                // around them): the searches must miss them.
                assert!(finite_crossing_edges(&phi, r) > mesh.vertex_count);
            }
            let gw = random_grads(&mut rng, mesh.vertex_count);
            let gw_buf = storage_from(&ctx, "vertex grads", &gw).expect("upload");
            step.backward(&ctx, &mesh, &field, &gw_buf)
                .expect("backward");
            let gphi = step.read_grad_field(&ctx).expect("read");
            // The CPU reference with the pad value (unused without padding: no NO_NODE).
            let want = cpu_grad_field(&cpu_iso, &phi, r, cube, &gw);
            let (e, bits) = rel_to_max(&gphi, &want);
            eprintln!(
                "noise R = {r}, pad {pad:?}: {} vertices, dL/dphi max abs err / max |g| {e:.2e} \
                 ({bits} differ in bits)",
                mesh.vertex_count
            );
            assert!(e <= 1e-5, "{pad:?}: {e:.3e}");
            let touched = touched(&cpu_iso, phi.len());
            assert!(gphi
                .iter()
                .zip(&touched)
                .all(|(g, t)| *t || g.to_bits() == 0));
        }
    }

    #[test]
    fn device_chain_feeds_the_dpsr_backward() {
        let Some(ctx) = test_context() else { return };
        // The whole device chain: GPU DPSR field -> marching cubes -> world vertices -> field
        // gradient -> GpuDpsr::backward_device, against the host-fed backward with the CPU's
        // field gradient of the same (GPU) field.
        let r = 24usize;
        let mut rng = SplitMix64::new(0x3E);
        let (points, normals) = sphere(&mut rng, 2000);
        let mut dpsr = GpuDpsr::new(&ctx, r, 0.0).expect("dpsr");
        dpsr.forward(&ctx, &points, &normals).expect("forward");
        let phi = dpsr.read_field(&ctx).expect("field");
        let mesh =
            marching_cubes_device(&ctx, dpsr.field_buffer(), [r; 3], 0.0, Some(PAD)).expect("mc");
        let cube = cube();
        let step = GpuProxyVertices::new(&ctx, r, cube, 0.0).expect("step");
        let world = step.world_vertices(&ctx, &mesh).expect("world");
        let seen = world_mesh(&mesh, &world);
        assert_eq!(seen.vertex_count, mesh.vertex_count);
        let gw = random_grads(&mut rng, mesh.vertex_count);
        let gw_buf = storage_from(&ctx, "vertex grads", &gw).expect("upload");
        step.backward(&ctx, &mesh, dpsr.field_buffer(), &gw_buf)
            .expect("backward");
        dpsr.backward_device(&ctx, &step.grad_field)
            .expect("dpsr backward");
        let on_device = dpsr.read_grads(&ctx).expect("grads");

        let iso = mesh.read(&ctx).expect("read");
        let host = cpu_grad_field(&iso, &phi, r, cube, &gw);
        let from_host = dpsr.backward(&ctx, &host).expect("dpsr backward");
        let (ep, _) = rel_to_max(
            on_device.points.as_flattened(),
            from_host.points.as_flattened(),
        );
        let (ev, _) = rel_to_max(
            on_device.vectors.as_flattened(),
            from_host.vectors.as_flattened(),
        );
        eprintln!(
            "device chain R = {r}, {} vertices: DPSR point grads max abs err / max {ep:.2e}, \
             vector grads {ev:.2e}",
            mesh.vertex_count
        );
        assert!(
            ep <= 1e-4 && ev <= 1e-4,
            "points {ep:.3e}, vectors {ev:.3e}"
        );
    }

    #[test]
    fn empty_meshes_and_bad_inputs() {
        let Some(ctx) = test_context() else { return };
        let r = 6usize;
        let cube = cube();
        let step = GpuProxyVertices::new(&ctx, r, cube, 0.0).expect("step");
        // All outside: no vertex; the gradient is cleared (poisoned first) and the world
        // buffer is empty.
        let outside = vec![0.5f32; r * r * r];
        let field = storage_from(&ctx, "field", &outside).expect("upload");
        let mesh = marching_cubes_device(&ctx, &field, [r; 3], 0.0, Some(PAD)).expect("mc");
        assert_eq!(mesh.vertex_count, 0);
        let world = step.world_vertices(&ctx, &mesh).expect("world");
        assert!(read_back::<f32>(&ctx, "world", &world, 0)
            .expect("read")
            .is_empty());
        ctx.queue.write_buffer(
            &step.grad_field,
            0,
            bytemuck::cast_slice(&vec![f32::NAN; r * r * r]),
        );
        let no_grads = storage_zeroed::<f32>(&ctx, "grads", 0).expect("alloc");
        step.backward(&ctx, &mesh, &field, &no_grads)
            .expect("backward");
        assert!(step
            .read_grad_field(&ctx)
            .expect("read")
            .iter()
            .all(|g| g.to_bits() == 0));

        // A mesh with vertices, then short buffers and a mesh of another grid.
        let mut rng = SplitMix64::new(4);
        let phi: Vec<f32> = (0..r * r * r).map(|_| rng.range_f32(-1.0, 1.0)).collect();
        let field = storage_from(&ctx, "field", &phi).expect("upload");
        let mesh = marching_cubes_device(&ctx, &field, [r; 3], 0.0, Some(PAD)).expect("mc");
        let v = mesh.vertex_count;
        assert!(v > 0);
        let length =
            |res: Result<(), GpuError>| matches!(res, Err(GpuError::LengthMismatch { .. }));
        let grads = storage_zeroed::<f32>(&ctx, "grads", 3 * v).expect("alloc");
        let short_grads = storage_zeroed::<f32>(&ctx, "grads", 3 * v - 1).expect("alloc");
        let short_field = storage_zeroed::<f32>(&ctx, "field", r * r * r - 1).expect("alloc");
        assert!(length(step.backward(&ctx, &mesh, &field, &short_grads)));
        assert!(length(step.backward(&ctx, &mesh, &short_field, &grads)));
        let short_world = storage_zeroed::<f32>(&ctx, "world", 3 * v - 1).expect("alloc");
        let mut encoder = ctx.encoder("test");
        assert!(length(step.encode_world_vertices(
            &ctx,
            &mut encoder,
            &mesh,
            &short_world
        )));
        let other = GpuProxyVertices::new(&ctx, r + 1, cube, 0.0).expect("step");
        assert!(matches!(
            other.backward(&ctx, &mesh, &field, &grads),
            Err(GpuError::Invalid { .. })
        ));
        assert!(matches!(
            other.world_vertices(&ctx, &mesh),
            Err(GpuError::Invalid { .. })
        ));
        let invalid =
            |res: Result<GpuProxyVertices, GpuError>| matches!(res, Err(GpuError::Invalid { .. }));
        assert!(invalid(GpuProxyVertices::new(&ctx, 0, cube, 0.0)));
        assert!(invalid(GpuProxyVertices::new(&ctx, r, cube, f32::NAN)));
        assert!(invalid(GpuProxyVertices::new(
            &ctx,
            r,
            UnitCube { half: 0.0, ..cube },
            0.0
        )));
        assert!(invalid(GpuProxyVertices::new(&ctx, 1 << 11, cube, 0.0)));
    }
}
