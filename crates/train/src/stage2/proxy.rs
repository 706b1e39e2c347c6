//! The differentiable proxy mesh of stage 2 (ALGORITHM.md section 5) as one reusable chain:
//! surfels -> weighted oriented points -> fixed unit cube -> DPSR field -> marching cubes ->
//! world-space vertices, and the backward from vertex gradients to surfel gradients.
//!
//! Generic over the float type so training (f32) and the finite-difference test (f64) run the
//! same code. The solver (FFT plans and its four grid buffers) and the f32 copy of the field that
//! marching cubes reads are kept across iterations; only the per-point arrays are rebuilt. The
//! marching-cubes topology comes from the f32 field, vertex positions are recomputed in `T` from
//! the edge crossings, so the f64 chain is exact for its topology. Grid node `i` sits at `i / R`
//! in the unit cube (the solver's convention); the grid is padded with +0.5 (outside) so the
//! proxy is closed. Opacities enter as logits (the sigmoid is differentiated here).

use crate::backend::MeshLoopSetup;
use mesh::dpsr::prior::surface_prior_keep;
use mesh::dpsr::{DpsrError, DpsrSolver, PAD};
use mesh::isosurface::{
    marching_cubes_padded, vertex_positions, vertex_positions_backward, IsoError, IsoMesh,
};
use mesh::points::{
    sample_points, sample_points_backward, OrientedPoints, PointsError, SampleMode, SurfelArrays,
    UnitCube,
};
use num_traits::Float;
use realfft::FftNum;

/// Why the proxy mesh cannot be built or differentiated.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ProxyError {
    #[error(transparent)]
    Points(#[from] PointsError),
    #[error(transparent)]
    Dpsr(#[from] DpsrError),
    #[error(transparent)]
    Iso(#[from] IsoError),
    #[error("backward called before a successful build")]
    NoBuild,
}

/// Surfel parameters as the chain reads them (structure of arrays, one row per surfel).
#[derive(Clone, Copy, Debug)]
pub struct ProxyInputs<'a, T> {
    pub means: &'a [[T; 3]],
    pub rotations: &'a [[T; 4]],
    pub log_scales: &'a [[T; 3]],
    pub opacity_logits: &'a [T],
    /// +1 or -1 per surfel (the orientation cache).
    pub normal_signs: &'a [T],
}

/// Gradients w.r.t. [`ProxyInputs`] (opacity as logits).
#[derive(Clone, Debug, PartialEq)]
pub struct ProxyGrads<T> {
    pub means: Vec<[T; 3]>,
    pub rotations: Vec<[T; 4]>,
    pub log_scales: Vec<[T; 3]>,
    pub opacity_logits: Vec<T>,
}

/// The reusable chain state.
pub struct ProxyChain<T: FftNum + Float> {
    solver: DpsrSolver<T>,
    cube: UnitCube,
    mode: SampleMode,
    min_opacity: T,
    opacities: Vec<T>,
    points: Option<OrientedPoints<T>>,
    unit: Vec<[T; 3]>,
    phi32: Vec<f32>,
    iso: IsoMesh,
    world: Vec<[T; 3]>,
    /// Seconds of the last build: points and DPSR solve, marching cubes.
    pub last_times: [f64; 2],
}

fn cst<T: Float>(x: f64) -> T {
    T::from(x).unwrap_or_else(T::zero)
}

fn sigmoid<T: Float>(x: T) -> T {
    T::one() / (T::one() + (-x).exp())
}

impl<T: FftNum + Float> ProxyChain<T> {
    /// A chain at grid resolution `res` normalising with `cube`; `prior_vertices` (world, e.g.
    /// the initial mesh's) switch the surface prior on.
    /// The chain a backend's mesh loop is set up with ([`MeshLoopSetup`]'s fields, as
    /// [`Self::new`]).
    pub fn from_setup(setup: &MeshLoopSetup<'_>) -> Result<Self, ProxyError> {
        Self::new(
            setup.res,
            setup.sigma,
            setup.cube,
            setup.mode,
            setup.min_opacity,
            setup.prior,
        )
    }

    pub fn new(
        res: usize,
        sigma: f64,
        cube: UnitCube,
        mode: SampleMode,
        min_opacity: f64,
        prior_vertices: Option<&[[f32; 3]]>,
    ) -> Result<Self, ProxyError> {
        let mut solver = DpsrSolver::new(res, sigma)?;
        if let Some(v) = prior_vertices {
            let unit: Vec<[T; 3]> = v
                .iter()
                .map(|p| cube.forward(p.map(|x| cst::<T>(f64::from(x)))))
                .collect();
            solver.set_surface_prior(Some(surface_prior_keep(&unit, res)))?;
        }
        Ok(Self {
            solver,
            cube,
            mode,
            min_opacity: cst(min_opacity),
            opacities: Vec::new(),
            points: None,
            unit: Vec::new(),
            phi32: Vec::new(),
            iso: IsoMesh::default(),
            world: Vec::new(),
            last_times: [0.0; 2],
        })
    }

    /// The grid resolution.
    pub fn res(&self) -> usize {
        self.solver.res()
    }

    /// The normalisation cube.
    pub fn cube(&self) -> UnitCube {
        self.cube
    }

    fn arrays<'a>(&'a self, s: &ProxyInputs<'a, T>) -> SurfelArrays<'a, T> {
        SurfelArrays {
            means: s.means,
            rotations: s.rotations,
            log_scales: s.log_scales,
            opacities: &self.opacities,
            normal_signs: s.normal_signs,
        }
    }

    /// Builds the proxy mesh of `surfels`. `Ok(false)` when no surfel is opaque enough to give a
    /// point (the mesh is then empty).
    pub fn build(&mut self, surfels: &ProxyInputs<'_, T>) -> Result<bool, ProxyError> {
        let start = std::time::Instant::now();
        self.points = None;
        self.iso = IsoMesh::default();
        self.world.clear();
        self.opacities.clear();
        self.opacities
            .extend(surfels.opacity_logits.iter().map(|&x| sigmoid(x)));
        let points = tracing::trace_span!("proxy_points")
            .in_scope(|| sample_points(&self.arrays(surfels), self.mode, self.min_opacity))?;
        if points.positions.is_empty() {
            return Ok(false);
        }
        let cube = self.cube;
        self.unit.clear();
        self.unit
            .extend(points.positions.iter().map(|&p| cube.forward(p)));
        let span = tracing::trace_span!("proxy_dpsr").entered();
        let r = self.solver.res();
        let phi = self.solver.forward(&self.unit, &points.vectors)?;
        drop(span);
        self.phi32.clear();
        self.phi32
            .extend(phi.iter().map(|x| x.to_f32().unwrap_or(f32::NAN)));
        self.last_times[0] = start.elapsed().as_secs_f64();
        let start = std::time::Instant::now();
        self.iso = marching_cubes_padded(&self.phi32, [r; 3], 0.0, PAD as f32)?;
        let grid = vertex_positions(&self.iso.crossings, phi, T::zero(), cst(PAD));
        let inv_r = T::one() / cst(r as f64);
        self.world
            .extend(grid.iter().map(|v| cube.inverse(v.map(|x| x * inv_r))));
        self.points = Some(points);
        self.last_times[1] = start.elapsed().as_secs_f64();
        Ok(true)
    }

    /// World-space vertices of the last build.
    pub fn vertices(&self) -> &[[T; 3]] {
        &self.world
    }

    /// Triangles of the last build (outward, counter-clockwise).
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.iso.triangles
    }

    /// Number of DPSR points of the last build.
    pub fn point_count(&self) -> usize {
        self.points.as_ref().map_or(0, |p| p.positions.len())
    }

    /// The last build as a shared f32 mesh.
    pub fn mesh(&self) -> mesh::Mesh {
        mesh::Mesh {
            positions: self
                .world
                .iter()
                .map(|p| p.map(|x| x.to_f32().unwrap_or(f32::NAN)))
                .collect(),
            triangles: self.iso.triangles.clone(),
            ..mesh::Mesh::default()
        }
    }

    /// Gradients w.r.t. the surfels of the last build (`surfels` must be its inputs) from
    /// `dL/dvertices` (world space).
    pub fn backward(
        &mut self,
        surfels: &ProxyInputs<'_, T>,
        grad_vertices: &[[T; 3]],
    ) -> Result<ProxyGrads<T>, ProxyError> {
        let _span = tracing::trace_span!("proxy_backward").entered();
        let points = self.points.take().ok_or(ProxyError::NoBuild)?;
        let r = self.solver.res();
        // x = inverse(v / R): dx/dv = 2 half / R.
        let s = cst::<T>(2.0 * self.cube.half / r as f64);
        let gv: Vec<[T; 3]> = grad_vertices.iter().map(|g| g.map(|x| x * s)).collect();
        let phi = self.solver.field();
        let mut gphi = vec![T::zero(); phi.len()];
        vertex_positions_backward(
            &self.iso.crossings,
            phi,
            T::zero(),
            cst(PAD),
            &gv,
            &mut gphi,
        );
        let g = self.solver.backward(&self.unit, &points.vectors, &gphi)?;
        let cube = self.cube;
        let gp: Vec<[T; 3]> = points
            .positions
            .iter()
            .zip(&g.points)
            .map(|(&x, &gp)| cube.backward(x, gp))
            .collect();
        let gs = sample_points_backward(
            &self.arrays(surfels),
            self.mode,
            self.min_opacity,
            &points,
            &gp,
            &g.vectors,
        )?;
        let opacity_logits = gs
            .opacities
            .iter()
            .zip(&self.opacities)
            .map(|(&g, &a)| g * a * (T::one() - a))
            .collect();
        self.points = Some(points);
        Ok(ProxyGrads {
            means: gs.means,
            rotations: gs.rotations,
            log_scales: gs.log_scales,
            opacity_logits,
        })
    }
}
