//! Marching-cubes extraction over a lattice of nodes, parallel over slabs of axis 0.
//!
//! Two passes keep the output deterministic and the memory small: pass 1 (parallel over slices
//! `i`) emits one vertex per crossing edge owned by the nodes of slice `i` (the edges leaving a
//! node toward +axis), in a fixed order; a prefix sum gives every slice its global vertex offset.
//! Pass 2 (parallel over slabs `i..i+1`) rebuilds the two slices' edge-to-vertex maps in a
//! per-thread scratch (`3 ny nz` entries each, nothing of size `nx ny nz`) and emits triangles
//! from the generated case table. A lattice node may be invalid (masked out, or not finite):
//! cells touching it produce nothing.

use super::table::{cases, CaseTable, EDGE_CORNERS};
use super::{EdgeCrossing, IsoMesh, NO_NODE};
use rayon::prelude::*;

/// A lattice of nodes that the extraction walks.
pub(crate) trait Lattice: Sync {
    /// Nodes per axis.
    fn dims(&self) -> [usize; 3];
    /// Value at node `(i, j, k)`, `None` if the node is invalid.
    fn value(&self, i: usize, j: usize, k: usize) -> Option<f32>;
    /// [`node_code`] of every node `(i, j, 0..nz)` into `out` (`nz` long): the hot first step
    /// of both passes, so a lattice may give it a loop without per-node bounds logic.
    fn codes_row(&self, i: usize, j: usize, iso: f32, out: &mut [u16]) {
        for (k, c) in out.iter_mut().enumerate() {
            *c = node_code(self.value(i, j, k), iso);
        }
    }
    /// Index of node `(i, j, k)` in the caller's value buffer, [`NO_NODE`] for a constant node.
    fn source(&self, i: usize, j: usize, k: usize) -> usize;
    /// Output coordinates of node (0, 0, 0); node `(i, j, k)` sits at `origin + (i, j, k)`.
    fn origin(&self) -> [i64; 3];
    /// Whether valid crossing edges may lie only in skipped cells (so vertices need compaction).
    fn may_skip_cells(&self) -> bool;
}

struct SliceVerts {
    /// `(j nz + k) 3 + axis` of each vertex's edge.
    keys: Vec<u32>,
    positions: Vec<[f32; 3]>,
    crossings: Vec<EdgeCrossing>,
}

fn slice_vertices<L: Lattice>(
    lat: &L,
    i: usize,
    iso: f32,
    codes: (&[u16], Option<&[u16]>),
) -> SliceVerts {
    let [_, ny, nz] = lat.dims();
    let mut out = SliceVerts {
        keys: Vec::new(),
        positions: Vec::new(),
        crossings: Vec::new(),
    };
    let c = codes.0;
    for j in 0..ny {
        let row = &c[j * nz..(j + 1) * nz];
        let next_i = codes.1.map(|c1| &c1[j * nz..(j + 1) * nz]);
        let next_j = (j + 1 < ny).then(|| &c[(j + 1) * nz..(j + 2) * nz]);
        for k0 in (0..nz).step_by(RUN) {
            let k1 = (k0 + RUN).min(nz);
            // Most of a grid is runs of nodes equal to each other (and to the first node past
            // the run) and to their +i and +j neighbours: such a run owns no crossing edge.
            let first = row[k0];
            let quiet = row[k0..(k1 + 1).min(nz)]
                .iter()
                .fold(0, |acc, &x| acc | (x ^ first))
                == 0
                && next_i.is_none_or(|r| r[k0..k1] == row[k0..k1])
                && next_j.is_none_or(|r| r[k0..k1] == row[k0..k1]);
            if !quiet {
                for k in k0..k1 {
                    node_vertices(lat, [i, j, k], iso, codes, &mut out);
                }
            }
        }
    }
    out
}

/// Nodes per run that [`slice_vertices`] tests for crossings at once.
const RUN: usize = 32;

/// The vertices on the crossing edges leaving node `(i, j, k)` toward +axis.
fn node_vertices<L: Lattice>(
    lat: &L,
    [i, j, k]: [usize; 3],
    iso: f32,
    codes: (&[u16], Option<&[u16]>),
    out: &mut SliceVerts,
) {
    let [_, ny, nz] = lat.dims();
    let o = lat.origin();
    let c = codes.0;
    let n = j * nz + k;
    let a = c[n];
    if a == INVALID {
        return;
    }
    let neighbours = [
        codes.1.map(|c1| c1[n]),
        (j + 1 < ny).then(|| c[n + nz]),
        (k + 1 < nz).then(|| c[n + 1]),
    ];
    for (axis, b) in neighbours.into_iter().enumerate() {
        if b.is_none_or(|b| b == INVALID || b == a) {
            continue;
        }
        let mut m = [i, j, k];
        m[axis] += 1;
        let (Some(v0), Some(v1)) = (lat.value(i, j, k), lat.value(m[0], m[1], m[2])) else {
            continue;
        };
        let t = (iso - v0) / (v1 - v0);
        let node0 = [o[0] + i as i64, o[1] + j as i64, o[2] + k as i64];
        let mut p = node0.map(|x| x as f32);
        p[axis] += t;
        out.keys.push((n * 3 + axis) as u32);
        out.positions.push(p);
        out.crossings.push(EdgeCrossing {
            nodes: [lat.source(i, j, k), lat.source(m[0], m[1], m[2])],
            node0: node0.map(|x| x as i32),
            axis: axis as u8,
            t,
        });
    }
}

fn fill_map(map: &mut [u32], slice: &SliceVerts, offset: u32) {
    for (n, &key) in slice.keys.iter().enumerate() {
        map[key as usize] = offset + n as u32;
    }
}

/// A node's code: 0 outside, 1 inside (`value < iso`), [`INVALID`] for an invalid node.
#[inline]
fn node_code(value: Option<f32>, iso: f32) -> u16 {
    match value {
        Some(v) => u16::from(v < iso),
        None => INVALID,
    }
}

/// [`node_code`] of every node of slice `i`, layout `j nz + k`.
fn slice_codes<L: Lattice>(lat: &L, i: usize, iso: f32, codes: &mut [u16]) {
    let [_, _, nz] = lat.dims();
    for (j, row) in codes.chunks_exact_mut(nz).enumerate() {
        lat.codes_row(i, j, iso, row);
    }
}

/// Invalid-node code; shifted into any case bit it stays >= 256.
const INVALID: u16 = 0x100;

fn slab_triangles(
    dims: [usize; 3],
    codes: (&[u16], &[u16]),
    pair: &mut [u16],
    maps: (&[u32], &[u32]),
    out: &mut Vec<[u32; 3]>,
) {
    let [_, ny, nz] = dims;
    let table = cases();
    // Corner bits of the two nodes of each axis-0 edge: (di = 0) -> bit 0, (di = 1) -> bit 1.
    for (p, (&a, &b)) in pair.iter_mut().zip(codes.0.iter().zip(codes.1)) {
        *p = a | (b << 1);
    }
    for j in 0..ny - 1 {
        let row0 = &pair[j * nz..(j + 1) * nz];
        let row1 = &pair[(j + 1) * nz..(j + 2) * nz];
        for k0 in (0..nz - 1).step_by(RUN) {
            let k1 = (k0 + RUN).min(nz - 1);
            // Cells k0..k1 read pairs k0..=k1 of both rows: all both-outside (0), all
            // both-inside (3) or all invalid, they are empty.
            let p = row0[k0];
            let differs = |r: &[u16]| r[k0..=k1].iter().fold(0, |acc, &x| acc | (x ^ p));
            let same = differs(row0) | differs(row1) == 0;
            if same && (p == 0 || p == 3 || p >= INVALID) {
                continue;
            }
            for k in k0..k1 {
                cell_triangles(table, [j, k, nz], (row0, row1), maps, out);
            }
        }
    }
}

/// The triangles of cell `(i, j, k)` of a slab, from the pair codes of its two `j` rows.
#[inline]
fn cell_triangles(
    table: &CaseTable,
    [j, k, nz]: [usize; 3],
    (row0, row1): (&[u16], &[u16]),
    maps: (&[u32], &[u32]),
    out: &mut Vec<[u32; 3]>,
) {
    // Corner c = di + 2 dj + 4 dk.
    let case = usize::from(row0[k] | (row1[k] << 2) | (row0[k + 1] << 4) | (row1[k + 1] << 6));
    if case == 0 || case >= 255 {
        return;
    }
    let count = usize::from(table.count[case]);
    for tri in &table.tris[case][..count] {
        out.push(tri.map(|e| {
            let c0 = usize::from(EDGE_CORNERS[usize::from(e)][0]);
            let axis = usize::from(e) / 4;
            let (di, dj, dk) = (c0 & 1, (c0 >> 1) & 1, (c0 >> 2) & 1);
            let key = ((j + dj) * nz + k + dk) * 3 + axis;
            if di == 0 {
                maps.0[key]
            } else {
                maps.1[key]
            }
        }));
    }
}

/// Nodes below which a grid is extracted in one task.
const SMALL_GRID: usize = 32 * 32 * 32;

/// Runs marching cubes over `lat` at `iso`.
pub(crate) fn extract<L: Lattice>(lat: &L, iso: f32) -> IsoMesh {
    let [nx, ny, nz] = lat.dims();
    if nx < 2 || ny < 2 || nz < 2 {
        return IsoMesh::default();
    }
    // A small grid (a TSDF block, itself one task of a parallel loop) is one task: splitting it
    // would cost more in scheduling and scratch buffers than its cells take.
    let min_len = if nx * ny * nz < SMALL_GRID { nx } else { 1 };
    let slices: Vec<SliceVerts> = (0..nx)
        .into_par_iter()
        .with_min_len(min_len)
        .map_init(
            || (vec![0u16; ny * nz], vec![0u16; ny * nz]),
            |(c0, c1), i| {
                slice_codes(lat, i, iso, c0);
                let next = if i + 1 < nx {
                    slice_codes(lat, i + 1, iso, c1);
                    Some(&c1[..])
                } else {
                    None
                };
                slice_vertices(lat, i, iso, (c0, next))
            },
        )
        .collect();
    let mut offsets = Vec::with_capacity(nx);
    let mut total = 0u32;
    for s in &slices {
        offsets.push(total);
        total += s.keys.len() as u32;
    }
    let map_len = ny * nz * 3;
    let slab_tris: Vec<Vec<[u32; 3]>> = (0..nx - 1)
        .into_par_iter()
        .with_min_len(min_len)
        .map_init(
            || {
                (
                    vec![u32::MAX; map_len],
                    vec![u32::MAX; map_len],
                    vec![0u16; ny * nz],
                    vec![0u16; ny * nz],
                    vec![0u16; ny * nz],
                )
            },
            |(m0, m1, c0, c1, pair), i| {
                let mut tris = Vec::new();
                slice_codes(lat, i, iso, c0);
                slice_codes(lat, i + 1, iso, c1);
                fill_map(m0, &slices[i], offsets[i]);
                fill_map(m1, &slices[i + 1], offsets[i + 1]);
                slab_triangles([nx, ny, nz], (c0, c1), pair, (m0, m1), &mut tris);
                tris
            },
        )
        .collect();
    let mut mesh = IsoMesh {
        positions: Vec::with_capacity(total as usize),
        triangles: Vec::with_capacity(slab_tris.iter().map(Vec::len).sum()),
        crossings: Vec::with_capacity(total as usize),
    };
    for s in slices {
        mesh.positions.extend(s.positions);
        mesh.crossings.extend(s.crossings);
    }
    for t in slab_tris {
        mesh.triangles.extend(t);
    }
    if lat.may_skip_cells() {
        mesh.drop_unused_vertices();
    }
    mesh
}

/// A dense grid, optionally masked and optionally padded by one constant node on every side.
pub(crate) struct Dense<'a> {
    pub(crate) values: &'a [f32],
    pub(crate) valid: Option<&'a [bool]>,
    /// Grid dims (without padding).
    pub(crate) dims: [usize; 3],
    pub(crate) pad: Option<f32>,
}

impl Dense<'_> {
    #[inline]
    fn grid_index(&self, i: usize, j: usize, k: usize) -> Option<usize> {
        let [nx, ny, nz] = self.dims;
        if self.pad.is_some() {
            let (i, j, k) = (i.wrapping_sub(1), j.wrapping_sub(1), k.wrapping_sub(1));
            (i < nx && j < ny && k < nz).then(|| (i * ny + j) * nz + k)
        } else {
            Some((i * ny + j) * nz + k)
        }
    }
}

impl Lattice for Dense<'_> {
    fn dims(&self) -> [usize; 3] {
        let p = if self.pad.is_some() { 2 } else { 0 };
        self.dims.map(|d| d + p)
    }

    #[inline]
    fn value(&self, i: usize, j: usize, k: usize) -> Option<f32> {
        match self.grid_index(i, j, k) {
            Some(n) => {
                let v = self.values[n];
                let ok = v.is_finite() && self.valid.is_none_or(|m| m[n]);
                ok.then_some(v)
            }
            None => self.pad,
        }
    }

    fn codes_row(&self, i: usize, j: usize, iso: f32, out: &mut [u16]) {
        let [nx, ny, nz] = self.dims;
        let (row, values) = match self.pad {
            Some(pad) => {
                let pad = node_code(Some(pad), iso);
                let (gi, gj) = (i.wrapping_sub(1), j.wrapping_sub(1));
                if gi >= nx || gj >= ny {
                    out.fill(pad);
                    return;
                }
                out[0] = pad;
                out[nz + 1] = pad;
                ((gi * ny + gj) * nz, &mut out[1..=nz])
            }
            None => ((i * ny + j) * nz, &mut out[..nz]),
        };
        let grid = &self.values[row..row + nz];
        // Branch-free over the row so it vectorises; the mask, when present, is a second pass.
        for (c, &v) in values.iter_mut().zip(grid) {
            *c = if v.is_finite() {
                u16::from(v < iso)
            } else {
                INVALID
            };
        }
        if let Some(valid) = self.valid {
            for (c, &ok) in values.iter_mut().zip(&valid[row..row + nz]) {
                if !ok {
                    *c = INVALID;
                }
            }
        }
    }

    fn source(&self, i: usize, j: usize, k: usize) -> usize {
        self.grid_index(i, j, k).unwrap_or(NO_NODE)
    }

    fn origin(&self) -> [i64; 3] {
        if self.pad.is_some() {
            [-1; 3]
        } else {
            [0; 3]
        }
    }

    fn may_skip_cells(&self) -> bool {
        self.valid.is_some() || self.values.iter().any(|v| !v.is_finite())
    }
}
