//! The per-iteration co-evolution terms of stage 2 (ALGORITHM.md section 5) on the CPU, run by
//! [`crate::cpu_backend::CpuBackend`] as a plan's [`MeshTerms`] say: after the view's image
//! losses, build the proxy mesh of the current surfels (points -> DPSR -> marching cubes),
//! rasterise it in the same view, add the mesh depth and normal losses, send their surfel-side
//! gradient into the render's upstream gradients (unless detached) and their mesh-side gradient
//! back through the rasteriser, marching cubes, the Poisson solve and the point sampling into
//! the surfel parameters. It also accumulates the orientation statistics and freezes the
//! rotations for the first iterations. The wgpu twin is
//! `gpu_backend::coevolution::GpuCoEvolution`.

use super::orientation::Orientation;
use super::proxy::{ProxyChain, ProxyGrads, ProxyInputs};
use crate::backend::MeshTerms;
use crate::error::TrainError;
use crate::model::Model;
use crate::step::{LossValues, OutputGrads};
use mesh::raster::{rasterize, rasterize_backward, RasterOutput};
use mesh::supervision::{mesh_losses, MeshLossGrads, MeshLossInputs, MeshLossValues};
use splat::RenderOutput;
use std::time::Instant;

/// Near plane of the mesh rasteriser (camera z).
pub const MESH_NEAR: f64 = 0.01;
/// Surfel-side depth gradients are dropped where the render's alpha is below this (as for the
/// other depth losses: the plane depth is near-singular there).
pub const MIN_ALPHA: f32 = splat::plane_depth::DEPTH_GRADIENT_MIN_ALPHA;

/// Seconds spent in each part of the co-evolution terms of one iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct CoTimes {
    pub points_and_dpsr: f64,
    pub marching_cubes: f64,
    pub mesh_raster: f64,
    pub mesh_loss: f64,
    pub backward: f64,
}

impl CoTimes {
    /// Adds another iteration's times.
    pub fn add(&mut self, o: &CoTimes) {
        self.points_and_dpsr += o.points_and_dpsr;
        self.marching_cubes += o.marching_cubes;
        self.mesh_raster += o.mesh_raster;
        self.mesh_loss += o.mesh_loss;
        self.backward += o.backward;
    }
}

/// The co-evolution state: the proxy chain, the orientation cache and this iteration's results.
pub struct CoEvolution {
    pub chain: ProxyChain<f32>,
    pub orientation: Orientation,
    /// Mesh losses of the last iteration.
    pub values: MeshLossValues,
    pub times: CoTimes,
    /// Raster of the proxy in the last view.
    pub raster: Option<RasterOutput>,
    /// Faces of the proxy built in the last iteration (0: none built).
    pub built_faces: usize,
    grads: MeshLossGrads<f32>,
    pending: Option<ProxyGrads<f32>>,
}

fn proxy_error(iteration: usize, e: impl std::fmt::Display) -> TrainError {
    TrainError::Mesh(format!("stage-2 iteration {iteration}: proxy mesh: {e}"))
}

/// The proxy chain's inputs: `model`'s surfels with the orientation's `signs`.
pub fn proxy_inputs<'a>(model: &'a Model, signs: &'a [f32]) -> ProxyInputs<'a, f32> {
    let s = &model.surfels;
    ProxyInputs {
        means: &s.means,
        rotations: &s.rotations,
        log_scales: &s.log_scales,
        opacity_logits: &s.opacity_logits,
        normal_signs: signs,
    }
}

impl CoEvolution {
    /// The co-evolution over `chain` with `orientation` rows for the current surfels.
    pub fn new(chain: ProxyChain<f32>, orientation: Orientation) -> Self {
        Self {
            chain,
            orientation,
            values: MeshLossValues::default(),
            times: CoTimes::default(),
            raster: None,
            built_faces: 0,
            grads: MeshLossGrads::default(),
            pending: None,
        }
    }

    /// Builds the proxy of `model`'s surfels (timed); `false` when no surfel gives a point.
    pub fn build(&mut self, iteration: usize, model: &Model) -> Result<bool, TrainError> {
        if self.orientation.signs.len() != model.count() {
            return Err(TrainError::Mesh(format!(
                "stage-2 iteration {iteration}: orientation has {} rows for {} surfels",
                self.orientation.signs.len(),
                model.count()
            )));
        }
        let inputs = proxy_inputs(model, &self.orientation.signs);
        let built = self
            .chain
            .build(&inputs)
            .map_err(|e| proxy_error(iteration, e))?;
        let t = self.chain.last_times;
        self.times.points_and_dpsr = t[0];
        self.times.marching_cubes = t[1];
        Ok(built && !self.chain.triangles().is_empty())
    }

    /// Rasterises the last build into `camera`.
    pub fn rasterize(
        &mut self,
        iteration: usize,
        camera: &scene::Camera,
    ) -> Result<(), TrainError> {
        let t = Instant::now();
        let r = rasterize(
            self.chain.vertices(),
            self.chain.triangles(),
            camera,
            MESH_NEAR,
        )
        .map_err(|e| proxy_error(iteration, e))?;
        self.times.mesh_raster = t.elapsed().as_secs_f64();
        self.raster = Some(r);
        Ok(())
    }
}

fn add_masked(dst: &mut Vec<f32>, src: &[f32], alpha: &[f32], channels: usize) {
    dst.resize(src.len(), 0.0);
    for (i, (d, s)) in dst.iter_mut().zip(src).enumerate() {
        if alpha[i / channels] >= MIN_ALPHA {
            *d += *s;
        }
    }
}

impl CoEvolution {
    /// The terms after the image losses of the view `camera` rendered as `out` at 1-based
    /// `iteration`: the orientation statistics always; with `terms.active` the proxy, its raster
    /// and the mesh losses (values into `losses`, the masked surfel-side gradient into `grads`).
    #[allow(clippy::too_many_arguments)] // the step's inputs, each used
    pub fn after_losses(
        &mut self,
        iteration: usize,
        terms: &MeshTerms,
        camera: &scene::Camera,
        out: &RenderOutput,
        model: &Model,
        grads: &mut OutputGrads,
        losses: &mut LossValues,
    ) -> Result<(), TrainError> {
        self.orientation
            .accumulate(&model.surfels.means, &out.radii, camera.centre());
        self.pending = None;
        self.values = MeshLossValues::default();
        self.times = CoTimes::default();
        self.raster = None;
        self.built_faces = 0;
        if !terms.active {
            return Ok(());
        }
        if !self.build(iteration, model)? {
            return Ok(());
        }
        self.built_faces = self.chain.triangles().len();
        self.rasterize(iteration, camera)?;
        let Some(raster) = self.raster.as_ref() else {
            return Ok(());
        };
        let t = Instant::now();
        let inputs = MeshLossInputs {
            surfel_depth: &out.depth,
            surfel_normal: &out.normal,
            mesh_depth: &raster.depth,
            mesh_normal: &raster.normal,
            extent: terms.extent,
            form: terms.form,
        };
        let (wd, wn) = (terms.depth_weight, terms.normal_weight);
        let v = mesh_losses(&inputs, wd, wn, &mut self.grads);
        let total = f64::from(wd) * v.depth + f64::from(wn) * v.normal;
        if !total.is_finite() {
            let (tensor, value) = if v.depth.is_finite() {
                ("mesh normal loss", v.normal)
            } else {
                ("mesh depth loss", v.depth)
            };
            return Err(TrainError::non_finite(
                iteration,
                tensor,
                value,
                &camera.name,
            ));
        }
        losses.total += total;
        self.values = v;
        if !terms.detach_surfel_side {
            add_masked(&mut grads.d_depth, &self.grads.surfel_depth, &out.alpha, 1);
            add_masked(
                &mut grads.d_normal,
                &self.grads.surfel_normal,
                &out.alpha,
                3,
            );
        }
        self.times.mesh_loss = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let gv = rasterize_backward(
            self.chain.vertices(),
            self.chain.triangles(),
            camera,
            raster,
            &self.grads.mesh_depth,
            &self.grads.mesh_normal,
        )
        .map_err(|e| proxy_error(iteration, e))?;
        let inputs = proxy_inputs(model, &self.orientation.signs);
        self.pending = Some(
            self.chain
                .backward(&inputs, &gv)
                .map_err(|e| proxy_error(iteration, e))?,
        );
        self.times.backward = t.elapsed().as_secs_f64();
        Ok(())
    }

    /// After the render backward: the mesh-side gradient of the last active
    /// [`Self::after_losses`] into `grads`, then the rotation freeze.
    pub fn add_surfel_grads(&mut self, terms: &MeshTerms, grads: &mut splat::SurfelGrads) {
        if let Some(p) = self.pending.take() {
            let pairs = [
                (grads.means.as_flattened_mut(), p.means.as_flattened()),
                (
                    grads.rotations.as_flattened_mut(),
                    p.rotations.as_flattened(),
                ),
                (
                    grads.log_scales.as_flattened_mut(),
                    p.log_scales.as_flattened(),
                ),
                (&mut grads.opacity_logits[..], &p.opacity_logits[..]),
            ];
            for (d, s) in pairs {
                for (a, b) in d.iter_mut().zip(s) {
                    *a += *b;
                }
            }
        }
        if terms.freeze_rotation {
            grads.rotations.iter_mut().for_each(|g| *g = [0.0; 4]);
        }
    }
}
