//! The whole proxy-mesh forward for plain use (`toposurfel poisson`, tests): oriented points ->
//! unit cube -> DPSR field -> marching cubes at 0 (grid padded with +0.5 so the surface closes)
//! -> mesh in input coordinates. Node `i` of the field sits at `i / R` exactly, so a vertex at grid
//! coordinate `x` is at `x / R` in the unit cube (no `R - 1` offset).

use super::{DpsrError, DpsrSolver};
use crate::isosurface::marching_cubes_padded;
use crate::points::UnitCube;
use crate::Mesh;

/// Options of [`poisson_mesh`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoissonOptions {
    /// Grid resolution R.
    pub res: usize,
    /// Gaussian filter sigma (0 = none).
    pub sigma: f64,
    /// Normalise the points into the unit cube (bounding box + 10% padding); without it the
    /// points must already lie in `[0, 1]^3`.
    pub normalize: bool,
}

impl Default for PoissonOptions {
    fn default() -> Self {
        Self {
            res: 128,
            sigma: 0.0,
            normalize: true,
        }
    }
}

/// Reconstructs a closed mesh from oriented points with optional weights (default 1). A field
/// without a sign change gives an empty mesh and a warning.
pub fn poisson_mesh(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    weights: Option<&[f32]>,
    options: &PoissonOptions,
) -> Result<Mesh, DpsrError> {
    if positions.is_empty() {
        return Err(DpsrError::EmptyPoints);
    }
    if normals.len() != positions.len() {
        return Err(DpsrError::LengthMismatch {
            what: "normals",
            expected: positions.len(),
            got: normals.len(),
        });
    }
    if let Some(w) = weights {
        if w.len() != positions.len() {
            return Err(DpsrError::LengthMismatch {
                what: "weights",
                expected: positions.len(),
                got: w.len(),
            });
        }
    }
    let cube = if options.normalize {
        match UnitCube::around(positions) {
            Some(c) => Some(c),
            None => {
                let index = positions
                    .iter()
                    .position(|p| !p.iter().all(|x| x.is_finite()))
                    .unwrap_or(0);
                return Err(
                    if positions.iter().all(|p| p.iter().all(|x| x.is_finite())) {
                        DpsrError::Degenerate
                    } else {
                        DpsrError::NonFinite { index }
                    },
                );
            }
        }
    } else {
        None
    };
    let points: Vec<[f32; 3]> = match &cube {
        Some(c) => positions.iter().map(|&p| c.forward(p)).collect(),
        None => positions.to_vec(),
    };
    let vectors: Vec<[f32; 3]> = normals
        .iter()
        .enumerate()
        .map(|(n, v)| {
            let w = weights.map_or(1.0, |w| w[n]);
            v.map(|x| x * w)
        })
        .collect();
    let mut solver = DpsrSolver::<f32>::new(options.res, options.sigma)?;
    let r = options.res;
    let phi = solver.forward(&points, &vectors)?;
    let iso = marching_cubes_padded(phi, [r; 3], 0.0, super::PAD as f32)?;
    if iso.triangles.is_empty() {
        tracing::warn!("the Poisson field has no sign change: empty mesh");
    }
    let mut mesh = iso.to_mesh(1.0 / r as f32, [0.0; 3]);
    if let Some(c) = &cube {
        for p in &mut mesh.positions {
            *p = c.inverse(*p);
        }
    }
    Ok(mesh)
}
