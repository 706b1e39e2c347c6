//! Marching cubes on dense grids on the GPU: `mesh::isosurface` (its generated case table, one
//! vertex per crossing grid edge, the padded and non-finite-node variants) with the same mesh in
//! the same order, so the DPSR proxy can mesh its indicator grid where it was solved.
//!
//! The classic two-scan scheme, every step on the device: per lattice node, the case of the cell
//! it is the lower corner of and which of its three +axis edges get a vertex; exclusive scans
//! ([`Scan`]) of the per-node vertex and triangle counts; a small read-back of the two totals to
//! size the outputs; then vertices per node and triangles per cell. Scanning per node (not per
//! edge) keeps every buffer at one u32 per node, and numbers vertices in (node, axis) order and
//! triangles in cell order, which are exactly the CPU's orders, so results compare index for
//! index. The case table is uploaded from `mesh::isosurface::case_table_triangles`: one source.
//!
//! [`marching_cubes_device`] leaves the mesh on the device ([`GpuIsoMesh`], for a rasteriser);
//! [`GpuIsoMesh::read`] brings it back as a `mesh::isosurface::IsoMesh`.

use crate::buffers::{read_back, storage_from, storage_output, storage_zeroed, uniform_from};
use crate::context::GpuContext;
use crate::error::GpuError;
use crate::pipeline::{dispatch, Binding, KernelSpec};
use crate::scan::Scan;
use crate::shader_constants::ShaderConst;
use crate::wgsl_types::shader_struct;
use mesh::isosurface::{
    case_table_triangles, EdgeCrossing, IsoMesh, CASE_MAX_TRIANGLES, CUBE_EDGE_CORNERS, NO_NODE,
};

const WORKGROUP: u32 = 256;
/// Cases of the table (one bit per cube corner).
const CASES: usize = 256;
/// u32 per case in the uploaded table: the count, then the most triangles of 3 edge codes.
const TABLE_STRIDE: usize = 1 + 3 * CASE_MAX_TRIANGLES;
/// The most triangles of one cell, which bounds the triangle total.
const MAX_CELL_TRIS: u64 = CASE_MAX_TRIANGLES as u64;

/// The header of the three shaders (`marching_cubes_lattice.wgsl`): the workgroup size, the code
/// of an invalid cell (above every case index) and the table's row length.
static CONSTANTS: &[&[ShaderConst]] = &[&[
    ShaderConst::u32("WG", WORKGROUP),
    ShaderConst::count("INVALID", CASES),
    ShaderConst::count("TABLE_STRIDE", TABLE_STRIDE),
]];

pub(crate) static COUNT: KernelSpec = KernelSpec {
    label: "marching_cubes_count",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/marching_cubes_lattice.wgsl"),
        include_str!("shaders/marching_cubes_values.wgsl"),
        include_str!("shaders/marching_cubes_count.wgsl")
    ),
    entry_points: &["classify_cells", "mark_edges"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static VERTICES: KernelSpec = KernelSpec {
    label: "marching_cubes_vertices",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/marching_cubes_lattice.wgsl"),
        include_str!("shaders/marching_cubes_values.wgsl"),
        include_str!("shaders/marching_cubes_vertices.wgsl")
    ),
    entry_points: &["emit_vertices"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
        Binding::StorageReadWrite,
    ],
};

pub(crate) static TRIANGLES: KernelSpec = KernelSpec {
    label: "marching_cubes_triangles",
    constants: CONSTANTS,
    source: concat!(
        include_str!("shaders/marching_cubes_lattice.wgsl"),
        include_str!("shaders/marching_cubes_triangles.wgsl")
    ),
    entry_points: &["emit_triangles"],
    bindings: &[
        Binding::uniform::<Params>(),
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageRead,
        Binding::StorageReadWrite,
    ],
};

shader_struct! {
    pub(crate) struct Params {
        lx: u32,
        ly: u32,
        lz: u32,
        nodes: u32,
        nx: u32,
        ny: u32,
        nz: u32,
        padded: u32,
        iso: f32,
        pad: f32,
    }
}

/// The lattice the cubes walk: the grid, or the grid inside one virtual layer of `pad` nodes.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Lattice {
    grid: [usize; 3],
    pad: Option<f32>,
}

impl Lattice {
    fn dims(&self) -> [usize; 3] {
        let p = if self.pad.is_some() { 2 } else { 0 };
        self.grid.map(|d| d + p)
    }

    fn offset(&self) -> usize {
        usize::from(self.pad.is_some())
    }

    /// Node count, checked so that every per-node buffer fits one storage binding and edge
    /// keys (`3 n + axis`) and the triangle total (at most 12 per cell) fit u32.
    fn checked_nodes(&self, limits: &wgpu::Limits) -> Result<u32, GpuError> {
        let [lx, ly, lz] = self.dims().map(|d| d as u64);
        let nodes = lx.saturating_mul(ly).saturating_mul(lz);
        let limit = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let bytes = nodes.saturating_mul(4);
        if bytes > limit {
            return Err(GpuError::TooLarge {
                what: "marching cubes per-node buffer (one u32 per lattice node)",
                bytes,
                limit,
            });
        }
        if nodes.saturating_mul(MAX_CELL_TRIS) > u64::from(u32::MAX) {
            return Err(GpuError::Invalid {
                what: "marching cubes",
                reason: format!(
                    "lattice of {lx}x{ly}x{lz} nodes: up to {} triangles exceed u32 indexing",
                    nodes.saturating_mul(MAX_CELL_TRIS)
                ),
            });
        }
        // Fits: nodes * MAX_CELL_TRIS <= u32::MAX.
        Ok(nodes as u32)
    }

    /// Value-buffer index of lattice node `c`, [`NO_NODE`] for a padding node.
    fn source(&self, c: [usize; 3]) -> usize {
        let o = self.offset();
        let [nx, ny, nz] = self.grid;
        let g = c.map(|x| x.wrapping_sub(o));
        if g[0] < nx && g[1] < ny && g[2] < nz {
            (g[0] * ny + g[1]) * nz + g[2]
        } else {
            NO_NODE
        }
    }

    /// The CPU's record of the vertex on lattice edge `key = 3 n + axis` at parameter `t`.
    fn crossing(&self, key: u32, t: f32) -> EdgeCrossing {
        let [_, ly, lz] = self.dims();
        let axis = (key % 3) as usize;
        let n = (key / 3) as usize;
        let c = [n / (ly * lz), (n / lz) % ly, n % lz];
        let mut upper = c;
        upper[axis] += 1;
        let o = self.offset() as i32;
        EdgeCrossing {
            nodes: [self.source(c), self.source(upper)],
            // Lattice coordinates fit i32: the node count fits u32.
            node0: c.map(|x| x as i32 - o),
            axis: axis as u8,
            t,
        }
    }
}

/// A marching-cubes mesh left on the device, in `mesh::isosurface::IsoMesh`'s layout and order.
#[derive(Debug)]
pub struct GpuIsoMesh {
    /// Three f32 per vertex, grid-index units (the padding layer at −1).
    pub positions: wgpu::Buffer,
    /// Three u32 vertex indices per triangle, counter-clockwise seen from increasing value.
    pub triangles: wgpu::Buffer,
    /// Two u32 per vertex: the lattice edge `3 n + axis` (n the lattice index of the lower node,
    /// lattice = grid plus the padding layer when padded) and the bits of the f32 crossing `t`.
    pub crossings: wgpu::Buffer,
    pub vertex_count: usize,
    pub triangle_count: usize,
    lattice: Lattice,
}

impl GpuIsoMesh {
    fn empty(ctx: &GpuContext, lattice: Lattice) -> Result<Self, GpuError> {
        Ok(Self {
            positions: storage_zeroed::<f32>(ctx, "marching cubes positions", 0)?,
            triangles: storage_zeroed::<u32>(ctx, "marching cubes triangles", 0)?,
            crossings: storage_zeroed::<u32>(ctx, "marching cubes crossings", 0)?,
            vertex_count: 0,
            triangle_count: 0,
            lattice,
        })
    }

    /// The grid the mesh was extracted from and its padding value: what a kernel needs to
    /// decode the edge keys of [`Self::crossings`] (`crate::isosurface_backward`).
    pub(crate) fn source_grid(&self) -> ([usize; 3], Option<f32>) {
        (self.lattice.grid, self.lattice.pad)
    }

    /// Reads the mesh back as the CPU's `IsoMesh` (crossings rebuilt from the edge keys).
    pub fn read(&self, ctx: &GpuContext) -> Result<IsoMesh, GpuError> {
        let _span = tracing::trace_span!("gpu_marching_cubes_read").entered();
        let positions: Vec<[f32; 3]> = read_back(
            ctx,
            "marching cubes positions",
            &self.positions,
            self.vertex_count,
        )?;
        let triangles: Vec<[u32; 3]> = read_back(
            ctx,
            "marching cubes triangles",
            &self.triangles,
            self.triangle_count,
        )?;
        let records: Vec<[u32; 2]> = read_back(
            ctx,
            "marching cubes crossings",
            &self.crossings,
            self.vertex_count,
        )?;
        let crossings = records
            .iter()
            .map(|&[key, t]| self.lattice.crossing(key, f32::from_bits(t)))
            .collect();
        Ok(IsoMesh {
            positions,
            triangles,
            crossings,
        })
    }
}

/// The case table as the shaders read it: per case the triangle count, then each triangle's
/// edges as `lower corner | axis << 3`.
fn table_rows() -> Vec<u32> {
    let mut rows = vec![0u32; CASES * TABLE_STRIDE];
    for case in 0..=255u8 {
        let row = &mut rows[usize::from(case) * TABLE_STRIDE..][..TABLE_STRIDE];
        let tris = case_table_triangles(case);
        row[0] = tris.len() as u32;
        for (slot, &e) in row[1..].iter_mut().zip(tris.iter().flatten()) {
            let [from, to] = CUBE_EDGE_CORNERS[usize::from(e)];
            *slot = u32::from(from) | ((to ^ from).trailing_zeros() << 3);
        }
    }
    rows
}

fn check_values(
    values: usize,
    dims: [usize; 3],
    iso: f32,
    pad: Option<f32>,
) -> Result<(), GpuError> {
    let expected = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .unwrap_or(usize::MAX);
    if values != expected {
        return Err(GpuError::LengthMismatch {
            what: "marching cubes grid values",
            expected,
            got: values,
        });
    }
    for (name, v) in [("iso value", Some(iso)), ("pad value", pad)] {
        if let Some(v) = v.filter(|v| !v.is_finite()) {
            return Err(GpuError::Invalid {
                what: "marching cubes",
                reason: format!("{name} {v} is not finite"),
            });
        }
    }
    Ok(())
}

/// Marching cubes of `values` (`mesh::isosurface` layout: node `(i, j, k)` at
/// `(i ny + j) nz + k`) at `iso`, read back; the same mesh as `mesh::isosurface::marching_cubes`.
pub fn marching_cubes(
    ctx: &GpuContext,
    values: &[f32],
    dims: [usize; 3],
    iso: f32,
) -> Result<IsoMesh, GpuError> {
    extract_host(ctx, values, dims, iso, None)
}

/// Marching cubes of the grid inside one virtual layer of value `pad` (no copy of the grid), as
/// `mesh::isosurface::marching_cubes_padded`: with `pad > iso` the surface is closed.
pub fn marching_cubes_padded(
    ctx: &GpuContext,
    values: &[f32],
    dims: [usize; 3],
    iso: f32,
    pad: f32,
) -> Result<IsoMesh, GpuError> {
    extract_host(ctx, values, dims, iso, Some(pad))
}

/// Marching cubes where only nodes with `valid[n]` hold data, as
/// `mesh::isosurface::marching_cubes_masked`: masked-out nodes are uploaded as NaN, which the
/// shaders treat exactly as the CPU treats a masked node.
pub fn marching_cubes_masked(
    ctx: &GpuContext,
    values: &[f32],
    valid: &[bool],
    dims: [usize; 3],
    iso: f32,
) -> Result<IsoMesh, GpuError> {
    if valid.len() != values.len() {
        return Err(GpuError::LengthMismatch {
            what: "marching cubes mask",
            expected: values.len(),
            got: valid.len(),
        });
    }
    let masked: Vec<f32> = values
        .iter()
        .zip(valid)
        .map(|(&v, &ok)| if ok { v } else { f32::NAN })
        .collect();
    extract_host(ctx, &masked, dims, iso, None)
}

fn extract_host(
    ctx: &GpuContext,
    values: &[f32],
    dims: [usize; 3],
    iso: f32,
    pad: Option<f32>,
) -> Result<IsoMesh, GpuError> {
    check_values(values.len(), dims, iso, pad)?;
    let lattice = Lattice { grid: dims, pad };
    // Fail on the size before uploading anything.
    lattice.checked_nodes(&ctx.limits)?;
    let buffer = storage_from(ctx, "marching cubes grid values", values)?;
    marching_cubes_device(ctx, &buffer, dims, iso, pad)?.read(ctx)
}

/// Marching cubes of a grid already on the device (`dims` f32 values in `mesh::isosurface`
/// layout), padded by a virtual layer of value `pad` when given; the mesh stays on the device.
/// Two submissions: counts and scans, a read-back of the two totals (8 bytes) to size the
/// outputs, then the vertices and triangles.
pub fn marching_cubes_device(
    ctx: &GpuContext,
    values: &wgpu::Buffer,
    dims: [usize; 3],
    iso: f32,
    pad: Option<f32>,
) -> Result<GpuIsoMesh, GpuError> {
    let _span = tracing::trace_span!("gpu_marching_cubes").entered();
    let n_values = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .unwrap_or(usize::MAX);
    if (n_values as u64).saturating_mul(4) > values.size() {
        return Err(GpuError::LengthMismatch {
            what: "marching cubes grid buffer",
            expected: n_values,
            got: (values.size() / 4) as usize,
        });
    }
    check_values(n_values, dims, iso, pad)?;
    let lattice = Lattice { grid: dims, pad };
    let nodes = lattice.checked_nodes(&ctx.limits)?;
    let ldims = lattice.dims();
    if ldims.iter().any(|&d| d < 2) {
        return GpuIsoMesh::empty(ctx, lattice);
    }
    let len = nodes as usize;
    let [lx, ly, lz] = ldims.map(|d| d as u32);
    let [nx, ny, nz] = dims.map(|d| d as u32);
    let params = uniform_from(
        ctx,
        "marching cubes params",
        &Params {
            lx,
            ly,
            lz,
            nodes,
            nx,
            ny,
            nz,
            padded: u32::from(pad.is_some()),
            iso,
            pad: pad.unwrap_or(0.0),
        },
    )?;
    let table = storage_from(ctx, "marching cubes table", &table_rows())?;
    let cell_case = storage_output::<u32>(ctx, "marching cubes cell cases", len)?;
    let tri_count = storage_output::<u32>(ctx, "marching cubes triangle counts", len)?;
    let node_mask = storage_output::<u32>(ctx, "marching cubes edge masks", len)?;
    let vert_count = storage_output::<u32>(ctx, "marching cubes vertex counts", len)?;
    let vert_offset = storage_output::<u32>(ctx, "marching cubes vertex offsets", len)?;
    let tri_offset = storage_output::<u32>(ctx, "marching cubes triangle offsets", len)?;
    let totals = storage_output::<u32>(ctx, "marching cubes totals", 2)?;
    let vert_scan = Scan::new(ctx, &vert_count, &vert_offset, len)?;
    let tri_scan = Scan::new(ctx, &tri_count, &tri_offset, len)?;
    let count = ctx.kernel(&COUNT)?;
    let count_bind = count.bind(
        ctx,
        &[
            &params,
            values,
            &table,
            &cell_case,
            &tri_count,
            &node_mask,
            &vert_count,
        ],
    )?;
    let groups = nodes.div_ceil(WORKGROUP);
    let mut encoder = ctx.encoder("marching cubes count");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("marching cubes count"),
            timestamp_writes: None,
        });
        dispatch(ctx, &mut pass, &count, 0, &count_bind, groups);
        dispatch(ctx, &mut pass, &count, 1, &count_bind, groups);
        vert_scan.record(ctx, &mut pass);
        tri_scan.record(ctx, &mut pass);
    }
    encoder.copy_buffer_to_buffer(&vert_scan.sums, vert_scan.total_offset(), &totals, 0, 4);
    encoder.copy_buffer_to_buffer(&tri_scan.sums, tri_scan.total_offset(), &totals, 4, 4);
    ctx.submit_and_wait("marching cubes count", encoder)?;
    let [vertex_count, triangle_count] =
        match read_back::<u32>(ctx, "marching cubes totals", &totals, 2)?[..] {
            [v, t] => [v as usize, t as usize],
            _ => {
                return Err(GpuError::Invalid {
                    what: "marching cubes",
                    reason: "totals read-back is short".into(),
                })
            }
        };

    let positions = storage_output::<[f32; 3]>(ctx, "marching cubes positions", vertex_count)?;
    let crossings = storage_output::<[u32; 2]>(ctx, "marching cubes crossings", vertex_count)?;
    let triangles = storage_output::<[u32; 3]>(ctx, "marching cubes triangles", triangle_count)?;
    let vertices = ctx.kernel(&VERTICES)?;
    let vertices_bind = vertices.bind(
        ctx,
        &[
            &params,
            values,
            &node_mask,
            &vert_offset,
            &positions,
            &crossings,
        ],
    )?;
    let tris = ctx.kernel(&TRIANGLES)?;
    let tris_bind = tris.bind(
        ctx,
        &[
            &params,
            &table,
            &cell_case,
            &node_mask,
            &vert_offset,
            &tri_offset,
            &triangles,
        ],
    )?;
    let mut encoder = ctx.encoder("marching cubes emit");
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("marching cubes emit"),
            timestamp_writes: None,
        });
        if vertex_count > 0 {
            dispatch(ctx, &mut pass, &vertices, 0, &vertices_bind, groups);
        }
        if triangle_count > 0 {
            dispatch(ctx, &mut pass, &tris, 0, &tris_bind, groups);
        }
    }
    ctx.submit_and_wait("marching cubes emit", encoder)?;
    Ok(GpuIsoMesh {
        positions,
        triangles,
        crossings,
        vertex_count,
        triangle_count,
        lattice,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::test_context;
    use mesh::cleanup::edge_manifold_report;
    use scene::rng::SplitMix64;

    fn grid(dims: [usize; 3], mut f: impl FnMut(f64, f64, f64) -> f64) -> Vec<f32> {
        let mut v = Vec::with_capacity(dims.iter().product());
        for i in 0..dims[0] {
            for j in 0..dims[1] {
                for k in 0..dims[2] {
                    v.push(f(i as f64, j as f64, k as f64) as f32);
                }
            }
        }
        v
    }

    fn sphere(dims: [usize; 3], c: [f64; 3], r: f64) -> Vec<f32> {
        grid(dims, |x, y, z| {
            ((x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2)).sqrt() - r
        })
    }

    /// Grid edges whose two nodes are finite, one below `0` and one not.
    fn finite_crossing_edges(v: &[f32], dims: [usize; 3]) -> usize {
        let [nx, ny, nz] = dims;
        let mut count = 0;
        for i in 0..nx {
            for j in 0..ny {
                for k in 0..nz {
                    let a = v[(i * ny + j) * nz + k];
                    for (di, dj, dk) in [(1, 0, 0), (0, 1, 0), (0, 0, 1)] {
                        let (p, q, r) = (i + di, j + dj, k + dk);
                        if p < nx && q < ny && r < nz {
                            let b = v[(p * ny + q) * nz + r];
                            let crossing = (a < 0.0) != (b < 0.0);
                            count += usize::from(a.is_finite() && b.is_finite() && crossing);
                        }
                    }
                }
            }
        }
        count
    }

    /// Largest differences (positions relative to max(1, |p|), t) between two meshes that must have the same topology
    /// index for index: same triangles, same edges per vertex.
    fn compare(what: &str, cpu: &IsoMesh, gpu: &IsoMesh) -> (f32, f32) {
        assert_eq!(
            cpu.positions.len(),
            gpu.positions.len(),
            "{what}: vertex count"
        );
        assert_eq!(
            cpu.crossings.len(),
            gpu.crossings.len(),
            "{what}: crossings"
        );
        assert_eq!(
            cpu.triangles.len(),
            gpu.triangles.len(),
            "{what}: triangle count"
        );
        assert!(cpu.triangles == gpu.triangles, "{what}: triangles differ");
        let (mut dp, mut dt) = (0f32, 0f32);
        for (v, (a, b)) in cpu.crossings.iter().zip(&gpu.crossings).enumerate() {
            assert_eq!(
                (a.nodes, a.node0, a.axis),
                (b.nodes, b.node0, b.axis),
                "{what}: edge of vertex {v}"
            );
            dt = dt.max((a.t - b.t).abs());
        }
        // Positions relative to their size: a t one ulp off (a device whose division is not
        // correctly rounded) can move `node0 + t` by one ulp of the coordinate.
        for (a, b) in cpu.positions.iter().zip(&gpu.positions) {
            for d in 0..3 {
                dp = dp.max((a[d] - b[d]).abs() / a[d].abs().max(1.0));
            }
        }
        assert!(dp <= 1e-6 && dt <= 1e-6, "{what}: |dp| {dp}, |dt| {dt}");
        eprintln!(
            "{what}: {} vertices, {} triangles, max rel |dp| {dp:e}, max |dt| {dt:e}",
            gpu.positions.len(),
            gpu.triangles.len()
        );
        (dp, dt)
    }

    fn assert_watertight_like_cpu(what: &str, cpu: &IsoMesh, gpu: &IsoMesh) {
        let rc = edge_manifold_report(&cpu.to_mesh(1.0, [0.0; 3]));
        let rg = edge_manifold_report(&gpu.to_mesh(1.0, [0.0; 3]));
        assert_eq!(rc, rg, "{what}: edge reports");
        if rc.is_watertight() {
            assert!(
                rg.is_watertight() && rg.is_consistently_oriented(),
                "{what}: {rg:?}"
            );
        }
    }

    #[test]
    fn table_rows_follow_the_cpu_table() {
        let rows = table_rows();
        for case in 0..=255u8 {
            let row = &rows[usize::from(case) * TABLE_STRIDE..][..TABLE_STRIDE];
            let tris = case_table_triangles(case);
            assert_eq!(row[0] as usize, tris.len());
            for (code, &e) in row[1..].iter().zip(tris.iter().flatten()) {
                let (corner, axis) = (code & 7, code >> 3);
                assert_eq!(axis, u32::from(e) / 4, "case {case} edge {e}");
                assert_eq!(corner, u32::from(CUBE_EDGE_CORNERS[usize::from(e)][0]));
            }
        }
    }

    #[test]
    fn lattices_too_big_for_a_binding_are_errors() {
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: 1 << 20,
            ..wgpu::Limits::default()
        };
        let small = Lattice {
            grid: [62, 62, 62],
            pad: Some(0.5),
        };
        assert_eq!(small.checked_nodes(&limits).ok(), Some(64 * 64 * 64));
        let big = Lattice {
            grid: [64, 64, 64],
            ..small
        };
        match big.checked_nodes(&limits) {
            Err(GpuError::TooLarge { bytes, limit, .. }) => {
                assert_eq!((bytes, limit), (66 * 66 * 66 * 4, 1 << 20));
            }
            other => panic!("expected TooLarge, got {other:?}"),
        }
        let huge = Lattice {
            grid: [1 << 20, 1 << 20, 1 << 20],
            ..small
        };
        let unlimited = wgpu::Limits {
            max_storage_buffer_binding_size: u64::MAX,
            max_buffer_size: u64::MAX,
            ..wgpu::Limits::default()
        };
        assert!(matches!(
            huge.checked_nodes(&unlimited),
            Err(GpuError::Invalid { .. })
        ));
    }

    #[test]
    fn sphere_grids_match_the_cpu() {
        let Some(ctx) = test_context() else { return };
        for (dims, c, r) in [
            ([24usize, 24, 24], [11.3, 11.7, 12.1], 8.2),
            ([17, 20, 23], [8.1, 9.6, 11.2], 6.7),
        ] {
            let v = sphere(dims, c, r);
            let cpu = mesh::isosurface::marching_cubes(&v, dims, 0.0).expect("cpu");
            let gpu = marching_cubes(&ctx, &v, dims, 0.0).expect("gpu");
            assert!(!cpu.triangles.is_empty());
            compare(&format!("sphere {dims:?}"), &cpu, &gpu);
            assert_watertight_like_cpu("sphere", &cpu, &gpu);
            assert!(edge_manifold_report(&gpu.to_mesh(1.0, [0.0; 3])).is_watertight());
        }
    }

    #[test]
    fn noise_grids_with_ambiguous_cases_match_the_cpu() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(0x51);
        for (dims, levels) in [
            ([13usize, 11, 9], 0),
            ([3, 2, 2], 0),
            ([2, 7, 3], 0),
            // Values in {-1, 0, 1}: nodes exactly at the iso value (outside, t = 0 or 1).
            ([9, 8, 10], 3),
        ] {
            let v = grid(dims, |_, _, _| {
                if levels == 0 {
                    f64::from(rng.range_f32(-1.0, 1.0))
                } else {
                    f64::from(rng.next_u32() % levels) - 1.0
                }
            });
            let cpu = mesh::isosurface::marching_cubes(&v, dims, 0.0).expect("cpu");
            let gpu = marching_cubes(&ctx, &v, dims, 0.0).expect("gpu");
            compare(&format!("noise {dims:?}"), &cpu, &gpu);
            let cpu = mesh::isosurface::marching_cubes_padded(&v, dims, 0.0, 1.0).expect("cpu");
            let gpu = marching_cubes_padded(&ctx, &v, dims, 0.0, 1.0).expect("gpu");
            compare(&format!("noise {dims:?} padded"), &cpu, &gpu);
            assert_watertight_like_cpu("noise padded", &cpu, &gpu);
            assert!(edge_manifold_report(&gpu.to_mesh(1.0, [0.0; 3])).is_watertight());
        }
    }

    #[test]
    fn non_finite_and_masked_nodes_match_the_cpu() {
        let Some(ctx) = test_context() else { return };
        let mut rng = SplitMix64::new(0x77);
        let dims = [12usize, 10, 11];
        let mut v = sphere(dims, [5.6, 4.3, 5.2], 4.1);
        for (n, x) in v.iter_mut().enumerate() {
            match rng.next_u32() % 23 {
                0 => *x = f32::NAN,
                1 => {
                    *x = if n % 2 == 0 {
                        f32::INFINITY
                    } else {
                        f32::NEG_INFINITY
                    }
                }
                _ => {}
            }
        }
        let cpu = mesh::isosurface::marching_cubes(&v, dims, 0.0).expect("cpu");
        let gpu = marching_cubes(&ctx, &v, dims, 0.0).expect("gpu");
        assert!(!cpu.triangles.is_empty());
        // Some crossing edges between finite nodes lie only in skipped cells: the CPU drops
        // their vertices, and so must the GPU.
        assert!(
            finite_crossing_edges(&v, dims) > cpu.positions.len(),
            "the test field drops no vertex"
        );
        compare("sphere with NaN / inf nodes", &cpu, &gpu);
        let cpu = mesh::isosurface::marching_cubes_padded(&v, dims, 0.0, 0.5).expect("cpu");
        let gpu = marching_cubes_padded(&ctx, &v, dims, 0.0, 0.5).expect("gpu");
        compare("sphere with NaN / inf nodes, padded", &cpu, &gpu);
        let noise = grid(dims, |_, _, _| f64::from(rng.range_f32(-1.0, 1.0)));
        let valid: Vec<bool> = (0..noise.len())
            .map(|_| !rng.next_u32().is_multiple_of(5))
            .collect();
        let cpu = mesh::isosurface::marching_cubes_masked(&noise, &valid, dims, 0.0).expect("cpu");
        let gpu = marching_cubes_masked(&ctx, &noise, &valid, dims, 0.0).expect("gpu");
        compare("masked noise", &cpu, &gpu);
        let all_nan = vec![f32::NAN; 5 * 5 * 5];
        let gpu = marching_cubes(&ctx, &all_nan, [5, 5, 5], 0.0).expect("gpu");
        assert!(gpu.positions.is_empty() && gpu.triangles.is_empty());
    }

    #[test]
    fn padded_dpsr_like_field_matches_the_cpu_and_is_closed() {
        let Some(ctx) = test_context() else { return };
        // An indicator-like field, 0.5 far outside and negative inside two blobs, one cut by the
        // grid boundary so that only the padding closes it (as the DPSR proxy meshes its grid).
        let dims = [20usize, 18, 16];
        let mut rng = SplitMix64::new(0x3D);
        let v = grid(dims, |x, y, z| {
            let d1 = ((x - 7.2).powi(2) + (y - 8.4).powi(2) + (z - 7.9).powi(2)).sqrt() - 5.1;
            let d2 = ((x - 18.5).powi(2) + (y - 3.1).powi(2) + (z - 12.2).powi(2)).sqrt() - 4.3;
            0.5 * (d1.min(d2) / 1.5).tanh() + 0.02 * f64::from(rng.range_f32(-1.0, 1.0))
        });
        let cpu = mesh::isosurface::marching_cubes_padded(&v, dims, 0.0, 0.5).expect("cpu");
        let gpu = marching_cubes_padded(&ctx, &v, dims, 0.0, 0.5).expect("gpu");
        assert!(cpu.crossings.iter().any(|c| c.nodes.contains(&NO_NODE)));
        compare("dpsr-like padded", &cpu, &gpu);
        assert_watertight_like_cpu("dpsr-like padded", &cpu, &gpu);
        assert!(edge_manifold_report(&gpu.to_mesh(1.0, [0.0; 3])).is_watertight());

        // The device-resident variant: the same buffers, counts and read-back.
        let buffer = storage_from(&ctx, "values", &v).expect("upload");
        let on_device = marching_cubes_device(&ctx, &buffer, dims, 0.0, Some(0.5)).expect("device");
        assert_eq!(on_device.vertex_count, cpu.positions.len());
        assert_eq!(on_device.triangle_count, cpu.triangles.len());
        let read = on_device.read(&ctx).expect("read");
        assert!(read == gpu, "device variant differs from the host one");
    }

    #[test]
    fn degenerate_and_bad_inputs() {
        let Some(ctx) = test_context() else { return };
        let v = vec![-1.0f32; 6];
        let flat = marching_cubes(&ctx, &v, [1, 2, 3], 0.0).expect("flat grid");
        assert!(flat.positions.is_empty() && flat.triangles.is_empty());
        // A single inside node padded: one closed octahedron-like cell surface.
        let one = marching_cubes_padded(&ctx, &[-1.0], [1, 1, 1], 0.0, 1.0).expect("padded");
        let cpu =
            mesh::isosurface::marching_cubes_padded(&[-1.0], [1, 1, 1], 0.0, 1.0).expect("cpu");
        compare("one padded node", &cpu, &one);
        let empty = marching_cubes_padded(&ctx, &[], [0, 3, 3], 0.0, 1.0).expect("empty");
        assert!(empty.triangles.is_empty());
        assert!(matches!(
            marching_cubes(&ctx, &v, [2, 2, 2], 0.0),
            Err(GpuError::LengthMismatch { .. })
        ));
        assert!(matches!(
            marching_cubes(&ctx, &v, [1, 2, 3], f32::NAN),
            Err(GpuError::Invalid { .. })
        ));
        assert!(matches!(
            marching_cubes_padded(&ctx, &v, [1, 2, 3], 0.0, f32::INFINITY),
            Err(GpuError::Invalid { .. })
        ));
        let small = storage_from(&ctx, "small", &v).expect("upload");
        assert!(matches!(
            marching_cubes_device(&ctx, &small, [2, 2, 2], 0.0, None),
            Err(GpuError::LengthMismatch { .. })
        ));
    }
}
