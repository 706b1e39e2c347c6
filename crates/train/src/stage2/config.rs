//! Settings of stage 2 (ALGORITHM.md sections 4-7): the stage transition (initial mesh, repair,
//! re-initialisation, hybrid background), the proxy-mesh loop (DPSR resolution, point sampling,
//! mesh losses), normal orientation, mesh-guided density control, snapshots and the final mesh.
//! Flattened into [`crate::TrainConfig`] under the key `stage2`, so the same struct parses the
//! flags of `toposurfel train`, is written to `config.json` and is read back by `--resume`.
//! Iterations here count from the start of stage 2.

use mesh::supervision::MeshDepthLoss;
use serde::{Deserialize, Serialize};

/// `--mesh-depth-loss`: the forms' names with their descriptions in `--help` (the type lives in
/// `mesh`, below the command line, so clap's derive cannot reach it).
fn mesh_depth_loss_parser() -> impl clap::builder::TypedValueParser<Value = MeshDepthLoss> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    let values = MeshDepthLoss::NAMES.map(|(_, name, help)| PossibleValue::new(name).help(help));
    PossibleValuesParser::new(values).try_map(|name| name.parse::<MeshDepthLoss>())
}

/// Where the sign of each surfel normal used by DPSR comes from (section 6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalFlip {
    /// Initial-mesh face normal where the surfel is close and aligned, else view statistics.
    Mesh,
    /// View-direction statistics only.
    View,
    /// Random signs (redrawn at each refresh): the paper's worst ablation.
    Random,
}

/// Whether far warm-up surfels are kept as background at the re-initialisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Hybrid {
    /// Decide from the share of opaque warm-up surfels the initial mesh covers.
    Auto,
    On,
    Off,
}

/// Which mesh is written as `mesh/final.ply`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FinalMesh {
    /// TSDF fusion of the surfels' rendered depth (the method).
    Tsdf,
    /// The DPSR proxy mesh at `--final-proxy-res`.
    Proxy,
}

/// Every setting of stage 2.
#[derive(Clone, Debug, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default)]
pub struct Stage2Config {
    /// Train surfels only (stage 1) and fuse the final mesh from them: no stage 2.
    #[arg(long, help_heading = "Stage 2")]
    pub no_mesh_loop: bool,
    /// Skip the warm-up: stage 2 starts from the initial surfels, with the unit cube from their
    /// bounds and no initial mesh (no surface prior, view-statistics orientation).
    #[arg(long, help_heading = "Stage 2")]
    pub no_warmup: bool,
    /// Stage-2 iterations.
    #[arg(long, default_value_t = 10_000, help_heading = "Stage 2")]
    pub stage2_iterations: usize,
    /// The mesh losses are on from this stage-2 iteration (paper: 500; code: 1000).
    #[arg(long, default_value_t = 500, help_heading = "Stage 2")]
    pub mesh_loss_from: usize,
    /// Weight of the mesh depth loss.
    #[arg(long, default_value_t = 0.05, help_heading = "Stage 2")]
    pub mesh_depth_weight: f64,
    /// Weight of the mesh normal loss (paper 0.05; the authors' release 0).
    #[arg(long, default_value_t = 0.05, help_heading = "Stage 2")]
    pub mesh_normal_weight: f64,
    /// Form of the mesh depth loss.
    #[arg(long, default_value_t = MeshDepthLoss::Code, value_parser = mesh_depth_loss_parser(), help_heading = "Stage 2")]
    pub mesh_depth_loss: MeshDepthLoss,
    /// The mesh losses reach the surfels only through the proxy mesh (not through their render).
    #[arg(long, help_heading = "Stage 2")]
    pub detach_surfel_side: bool,

    /// DPSR grid resolution R (paper 512, release 360; memory about 16 R^3 bytes).
    #[arg(long, default_value_t = 256, help_heading = "Proxy mesh")]
    pub dpsr_res: usize,
    /// Gaussian smoothing sigma of the spectral solve (code: 0).
    #[arg(long, default_value_t = 0.0, help_heading = "Proxy mesh")]
    pub dpsr_sigma: f64,
    /// Points per surfel: 5 (paper: centre and four tangent offsets) or 1 (code: centre).
    #[arg(long, default_value_t = 5, help_heading = "Proxy mesh")]
    pub points_per_surfel: usize,
    /// Surfels at or below this opacity give no points.
    #[arg(long, default_value_t = 0.05, help_heading = "Proxy mesh")]
    pub point_min_opacity: f64,
    /// Do not blend the field with the initial-mesh surface prior (code default: on).
    #[arg(long, help_heading = "Proxy mesh")]
    pub no_surface_prior: bool,
    /// Write mesh/proxy_iteration_N.ply every this many stage-2 iterations (0 = never).
    #[arg(long, default_value_t = 1000, help_heading = "Proxy mesh")]
    pub proxy_snapshot_interval: usize,

    /// Normal orientation for DPSR.
    #[arg(long, value_enum, default_value_t = NormalFlip::Mesh, help_heading = "Mesh-guided evolution")]
    pub normal_flip: NormalFlip,
    /// A surfel takes its face's normal when closer than gamma x sqrt(s_mid s_max).
    #[arg(long, default_value_t = 3.0, help_heading = "Mesh-guided evolution")]
    pub orientation_gamma: f64,
    /// ... and when |n . n_face| reaches this.
    #[arg(long, default_value_t = 0.5, help_heading = "Mesh-guided evolution")]
    pub orientation_tau_cos: f64,
    /// Correspondences, orientation refresh and mesh-guided density every this many iterations.
    #[arg(long, default_value_t = 100, help_heading = "Mesh-guided evolution")]
    pub geo_interval: usize,
    /// Exact nearest face (point-to-triangle) instead of the nearest face centroid (code).
    #[arg(long, help_heading = "Mesh-guided evolution")]
    pub exact_nearest: bool,
    /// Turn off mesh-guided densification and pruning.
    #[arg(long, help_heading = "Mesh-guided evolution")]
    pub no_geo_density: bool,
    /// Mesh-guided prune: surfels farther than this x E from the proxy mesh ...
    #[arg(long, default_value_t = 0.05, help_heading = "Mesh-guided evolution")]
    pub geo_prune_distance: f64,
    /// ... and with opacity below this are removed.
    #[arg(long, default_value_t = 0.1, help_heading = "Mesh-guided evolution")]
    pub geo_prune_opacity: f64,
    /// Standard densification stops at this stage-2 iteration.
    #[arg(long, default_value_t = 7000, help_heading = "Mesh-guided evolution")]
    pub stage2_densify_until: usize,
    /// The rotations are frozen for this many stage-2 iterations (code: 100).
    #[arg(long, default_value_t = 100, help_heading = "Mesh-guided evolution")]
    pub freeze_rotation_for: usize,

    /// Keep far warm-up surfels as background at the re-initialisation.
    #[arg(long, value_enum, default_value_t = Hybrid::Auto, help_heading = "Re-initialisation")]
    pub hybrid: Hybrid,
    /// Background surfels are farther than beta x E from the initial mesh.
    #[arg(long, default_value_t = 0.03, help_heading = "Re-initialisation")]
    pub hybrid_beta: f64,
    /// `--hybrid auto` keeps the background when the initial mesh covers less than this share
    /// of the opaque warm-up surfels (weighted by opacity).
    #[arg(long, default_value_t = 0.5, help_heading = "Re-initialisation")]
    pub hybrid_coverage: f64,
    /// Keep the warm-up surfels as they are: no re-initialisation from the initial mesh.
    #[arg(long, help_heading = "Re-initialisation")]
    pub no_hybrid_init: bool,
    /// Do not repair the initial mesh (merge near-duplicate vertices, drop degenerate faces,
    /// close small holes).
    #[arg(long, help_heading = "Re-initialisation")]
    pub no_repair: bool,
    /// The repair closes holes bounded by at most this many edges (0 = none).
    #[arg(long, default_value_t = 32, help_heading = "Re-initialisation")]
    pub repair_max_hole_edges: usize,

    /// Which mesh is the result.
    #[arg(long, value_enum, default_value_t = FinalMesh::Tsdf, help_heading = "Stage 2")]
    pub final_mesh: FinalMesh,
    /// DPSR resolution of `--final-mesh proxy` (0 = --dpsr-res).
    #[arg(long, default_value_t = 0, help_heading = "Stage 2")]
    pub final_proxy_res: usize,
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            no_mesh_loop: false,
            no_warmup: false,
            stage2_iterations: 10_000,
            mesh_loss_from: 500,
            mesh_depth_weight: 0.05,
            mesh_normal_weight: 0.05,
            mesh_depth_loss: MeshDepthLoss::Code,
            detach_surfel_side: false,
            dpsr_res: 256,
            dpsr_sigma: 0.0,
            points_per_surfel: 5,
            point_min_opacity: 0.05,
            no_surface_prior: false,
            proxy_snapshot_interval: 1000,
            normal_flip: NormalFlip::Mesh,
            orientation_gamma: 3.0,
            orientation_tau_cos: 0.5,
            geo_interval: 100,
            exact_nearest: false,
            no_geo_density: false,
            geo_prune_distance: 0.05,
            geo_prune_opacity: 0.1,
            stage2_densify_until: 7000,
            freeze_rotation_for: 100,
            hybrid: Hybrid::Auto,
            hybrid_beta: 0.03,
            hybrid_coverage: 0.5,
            no_hybrid_init: false,
            no_repair: false,
            repair_max_hole_edges: 32,
            final_mesh: FinalMesh::Tsdf,
            final_proxy_res: 0,
        }
    }
}

impl Stage2Config {
    /// Checks values that would make stage 2 meaningless or crash.
    pub fn validate(&self) -> Result<(), crate::TrainError> {
        let bad = |what: String| Err(crate::TrainError::Config(what));
        if self.no_mesh_loop {
            return Ok(());
        }
        if self.points_per_surfel != 1 && self.points_per_surfel != 5 {
            return bad(format!(
                "--points-per-surfel {} must be 1 or 5",
                self.points_per_surfel
            ));
        }
        for (name, r) in [
            ("dpsr-res", self.dpsr_res),
            ("final-proxy-res", self.final_proxy_res),
        ] {
            if (r != 0 || name == "dpsr-res") && !(8..=1024).contains(&r) {
                return bad(format!("--{name} {r} must be in 8..=1024"));
            }
        }
        if self.geo_interval == 0 {
            return bad("--geo-interval must be at least 1".into());
        }
        for (name, v) in [
            ("mesh-depth-weight", self.mesh_depth_weight),
            ("mesh-normal-weight", self.mesh_normal_weight),
            ("dpsr-sigma", self.dpsr_sigma),
            ("orientation-gamma", self.orientation_gamma),
            ("orientation-tau-cos", self.orientation_tau_cos),
            ("geo-prune-distance", self.geo_prune_distance),
            ("geo-prune-opacity", self.geo_prune_opacity),
            ("hybrid-beta", self.hybrid_beta),
            ("hybrid-coverage", self.hybrid_coverage),
            ("point-min-opacity", self.point_min_opacity),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("--{name} {v} must be finite and not negative"));
            }
        }
        Ok(())
    }
}
