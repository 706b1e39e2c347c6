//! Marching cubes on dense scalar grids, plain and differentiable.
//!
//! Grid layout (the whole crate uses it): node `(i, j, k)` of a grid with dims `[nx, ny, nz]` is
//! `values[(i * ny + j) * nz + k]` (C order, axis 0 slowest; axis 0 is x), and sits at position
//! `(i, j, k)` in grid-index units. Callers scale positions themselves (DPSR nodes sit at `i / R`).
//!
//! Topology: marching cubes with a generated table ([`table`](self) module docs) whose ambiguous
//! faces are resolved by a rule local to the face, so neighbouring cubes always agree: the
//! surface is watertight and consistently oriented wherever it does not reach the grid boundary
//! (pad the grid, [`marching_cubes_padded`], to close it). We chose this over dual marching cubes
//! (the authors' code) because vertices stay exactly on grid edges: one vertex per crossing edge,
//! shared by the up-to-four cells around the edge, with the closed-form derivative
//! `v = x0 + t (x1 - x0)`, `t = (iso - phi0) / (phi1 - phi0)`. Marching tetrahedra would be
//! watertight too, but adds diagonal-edge vertices and about twice the triangles.
//!
//! Inside means `value < iso`; faces are counter-clockwise seen from the side of increasing
//! value, so with inside negative the normals point outward. Non-finite values and nodes masked
//! out are invalid: every cell touching one is skipped.
//!
//! Differentiation: [`IsoMesh::crossings`] records each vertex's edge; [`vertex_positions`]
//! recomputes the positions from values of any float type (for f64 checks and the chain test)
//! and [`vertex_positions_backward`] takes vertex gradients to grid values.

mod extract;
mod table;

use extract::{extract, Dense};
use num_traits::Float;

/// Corners `[from, to]` of the 12 cube edges (conventions in the [`table`](self) module docs:
/// corner `c` has offset `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`, edge `4 a + m` runs along axis
/// `a`), exposed with [`case_table_triangles`] so other backends (the GPU port) use this table.
pub const CUBE_EDGE_CORNERS: [[u8; 2]; 12] = table::EDGE_CORNERS;

/// The most triangles [`case_table_triangles`] gives one case.
pub const CASE_MAX_TRIANGLES: usize = table::MAX_TRIS;

/// The generated table's triangles for `case` (bit `c` set when corner `c` is inside), as
/// triples of cube edges in emission order.
pub fn case_table_triangles(case: u8) -> &'static [[u8; 3]] {
    let t = table::cases();
    let c = usize::from(case);
    &t.tris[c][..usize::from(t.count[c])]
}

/// Source index of a constant (padding) node in [`EdgeCrossing::nodes`].
pub const NO_NODE: usize = usize::MAX;

/// The grid edge a vertex lies on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeCrossing {
    /// Indices into the value buffer of the edge's two nodes (lower node first); [`NO_NODE`]
    /// for a padding node, whose value is the pad constant.
    pub nodes: [usize; 2],
    /// Grid coordinates of the lower node (−1 for the padding layer).
    pub node0: [i32; 3],
    /// Axis of the edge (0, 1 or 2): the upper node is `node0 + e_axis`.
    pub axis: u8,
    /// Crossing parameter in [0, 1] (a node exactly at `iso` counts as outside): the vertex is
    /// `node0 + t e_axis`.
    pub t: f32,
}

/// A marching-cubes mesh in grid-index units, with the edge of every vertex.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IsoMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// One per vertex.
    pub crossings: Vec<EdgeCrossing>,
}

/// Why a grid cannot be meshed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IsoError {
    #[error("grid dims {dims:?} need {expected} values, got {got}")]
    SizeMismatch {
        dims: [usize; 3],
        expected: usize,
        got: usize,
    },
    #[error("mask has {got} entries for {expected} grid nodes")]
    MaskMismatch { expected: usize, got: usize },
    #[error("iso value {0} is not finite")]
    BadIso(f32),
}

fn check(values: usize, dims: [usize; 3], iso: f32) -> Result<(), IsoError> {
    let expected = dims[0]
        .checked_mul(dims[1])
        .and_then(|n| n.checked_mul(dims[2]))
        .unwrap_or(usize::MAX);
    if values != expected {
        return Err(IsoError::SizeMismatch {
            dims,
            expected,
            got: values,
        });
    }
    if !iso.is_finite() {
        return Err(IsoError::BadIso(iso));
    }
    Ok(())
}

/// Marching cubes of `values` (layout in the module docs) at `iso`.
pub fn marching_cubes(values: &[f32], dims: [usize; 3], iso: f32) -> Result<IsoMesh, IsoError> {
    check(values.len(), dims, iso)?;
    let _span = tracing::trace_span!("marching_cubes").entered();
    Ok(extract(
        &Dense {
            values,
            valid: None,
            dims,
            pad: None,
        },
        iso,
    ))
}

/// Marching cubes of a block where only nodes with `valid[n]` hold data: cells touching an
/// invalid node are skipped and vertices no kept cell uses are dropped.
pub fn marching_cubes_masked(
    values: &[f32],
    valid: &[bool],
    dims: [usize; 3],
    iso: f32,
) -> Result<IsoMesh, IsoError> {
    check(values.len(), dims, iso)?;
    if valid.len() != values.len() {
        return Err(IsoError::MaskMismatch {
            expected: values.len(),
            got: valid.len(),
        });
    }
    let _span = tracing::trace_span!("marching_cubes_masked").entered();
    Ok(extract(
        &Dense {
            values,
            valid: Some(valid),
            dims,
            pad: None,
        },
        iso,
    ))
}

/// Marching cubes of the grid surrounded by one layer of nodes of value `pad` (at coordinates −1
/// and `dims`), without copying it. With `pad > iso` the surface is closed.
pub fn marching_cubes_padded(
    values: &[f32],
    dims: [usize; 3],
    iso: f32,
    pad: f32,
) -> Result<IsoMesh, IsoError> {
    check(values.len(), dims, iso)?;
    if !pad.is_finite() {
        return Err(IsoError::BadIso(pad));
    }
    let _span = tracing::trace_span!("marching_cubes_padded").entered();
    Ok(extract(
        &Dense {
            values,
            valid: None,
            dims,
            pad: Some(pad),
        },
        iso,
    ))
}

impl IsoMesh {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// The shared mesh type, positions mapped by `p scale + offset` (e.g. `1/R` and 0 for DPSR).
    pub fn to_mesh(&self, scale: f32, offset: [f32; 3]) -> crate::Mesh {
        crate::Mesh {
            positions: self
                .positions
                .iter()
                .map(|p| [0, 1, 2].map(|a| p[a] * scale + offset[a]))
                .collect(),
            triangles: self.triangles.clone(),
            ..crate::Mesh::default()
        }
    }

    /// Removes vertices no triangle uses (keeping the order of the rest).
    pub(crate) fn drop_unused_vertices(&mut self) {
        let mut used = vec![false; self.positions.len()];
        for t in &self.triangles {
            for &v in t {
                used[v as usize] = true;
            }
        }
        if used.iter().all(|&u| u) {
            return;
        }
        let mut new_from_old = vec![u32::MAX; used.len()];
        let mut n = 0usize;
        for (old, &u) in used.iter().enumerate() {
            if u {
                new_from_old[old] = n as u32;
                self.positions[n] = self.positions[old];
                self.crossings[n] = self.crossings[old];
                n += 1;
            }
        }
        self.positions.truncate(n);
        self.crossings.truncate(n);
        for t in &mut self.triangles {
            *t = t.map(|v| new_from_old[v as usize]);
        }
    }
}

fn node_value<T: Float>(values: &[T], n: usize, pad: T) -> T {
    if n == NO_NODE {
        pad
    } else {
        values[n]
    }
}

/// Vertex positions (grid-index units) recomputed from `values` for a fixed topology:
/// `v = node0 + t e_axis`, `t = (iso - phi0) / (phi1 - phi0)`. `pad` is the padding value (unused
/// without padding).
pub fn vertex_positions<T: Float>(
    crossings: &[EdgeCrossing],
    values: &[T],
    iso: T,
    pad: T,
) -> Vec<[T; 3]> {
    crossings
        .iter()
        .map(|c| {
            let p0 = node_value(values, c.nodes[0], pad);
            let p1 = node_value(values, c.nodes[1], pad);
            let t = (iso - p0) / (p1 - p0);
            let mut p = c.node0.map(|x| T::from(x).unwrap_or_else(T::zero));
            p[usize::from(c.axis)] = p[usize::from(c.axis)] + t;
            p
        })
        .collect()
}

/// Adjoint of [`vertex_positions`]: adds `dL/dvalues` to `grad_values` given `dL/dpositions`
/// (grid-index units). `dv/dphi0 = e (iso - phi1) / (phi1 - phi0)^2`,
/// `dv/dphi1 = e (phi0 - iso) / (phi1 - phi0)^2`; padding nodes receive nothing.
pub fn vertex_positions_backward<T: Float>(
    crossings: &[EdgeCrossing],
    values: &[T],
    iso: T,
    pad: T,
    grad_positions: &[[T; 3]],
    grad_values: &mut [T],
) {
    for (c, g) in crossings.iter().zip(grad_positions) {
        let p0 = node_value(values, c.nodes[0], pad);
        let p1 = node_value(values, c.nodes[1], pad);
        let d = p1 - p0;
        let ga = g[usize::from(c.axis)];
        if c.nodes[0] != NO_NODE {
            grad_values[c.nodes[0]] = grad_values[c.nodes[0]] + ga * (iso - p1) / (d * d);
        }
        if c.nodes[1] != NO_NODE {
            grad_values[c.nodes[1]] = grad_values[c.nodes[1]] + ga * (p0 - iso) / (d * d);
        }
    }
}
