//! The training configuration: one struct that parses the flags of `toposurfel train` (doc
//! comments are the `--help` text), is written to `OUT/config.json` with every default resolved,
//! and is read back by `--resume`. Presets carry the paper's values for each dataset; flags given
//! explicitly on the command line override the preset ([`TrainConfig::resolve`]).

use serde::{Deserialize, Serialize};

/// TSDF fusion settings (ALGORITHM.md section 8), shared by `train` and `extract`.
#[derive(Clone, Debug, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default)]
pub struct MeshConfig {
    /// TSDF voxel length in scene units; 0 = automatic (scene extent E / --voxel-divisor).
    #[arg(long, default_value_t = 0.0, help_heading = "Mesh")]
    pub voxel_size: f64,
    /// With --voxel-size 0 the voxel is E / this (TNT: 2048).
    #[arg(long, default_value_t = 512.0, help_heading = "Mesh")]
    pub voxel_divisor: f64,
    /// TSDF truncation distance; 0 = 4 voxels (Open3D ScalableTSDFVolume convention).
    #[arg(long, default_value_t = 0.0, help_heading = "Mesh")]
    pub sdf_trunc: f64,
    /// Depths beyond this are ignored; 0 = no limit.
    #[arg(long, default_value_t = 0.0, help_heading = "Mesh")]
    pub depth_trunc: f64,
    /// Which connected components to keep: `auto` = every component the training views see
    /// enough of (screen coverage at least 1% of the best-covered one's, in at least 2 views);
    /// N = the N largest; 0 = all.
    #[arg(long, default_value = "auto", value_parser = parse_clusters, help_heading = "Mesh")]
    pub clusters: Clusters,
    /// Zero the rendered depth outside the views' object masks (Blender alpha, DTU masks) where
    /// the scene has them; `--mask-depth false` fuses every pixel.
    #[arg(long, default_value_t = true, num_args = 0..=1, default_missing_value = "true",
          action = clap::ArgAction::Set, help_heading = "Mesh")]
    pub mask_depth: bool,
    /// Which depth the views fuse: `plane` = PGSR's unbiased plane depth of the blended normal
    /// and distance (the warm-up's own), `median` = 2DGS's median depth, the plane of the
    /// splat where the transmittance falls to 0.5 (the front surface, not a layer's mean).
    #[arg(long, value_enum, default_value_t = TsdfDepth::Plane, help_heading = "Mesh")]
    pub tsdf_depth: TsdfDepth,
}

/// The depth map TSDF fusion reads (`--tsdf-depth`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TsdfDepth {
    #[default]
    Plane,
    Median,
}

impl Default for MeshConfig {
    fn default() -> Self {
        Self {
            voxel_size: 0.0,
            voxel_divisor: 512.0,
            sdf_trunc: 0.0,
            depth_trunc: 0.0,
            clusters: Clusters::Supported,
            mask_depth: true,
            tsdf_depth: TsdfDepth::Plane,
        }
    }
}

/// The component rule of the final mesh's cleanup (`--clusters`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clusters {
    /// Every component the training views support (`mesh::support`).
    Supported,
    /// The N largest by face count (DTU's single-object rule is `Largest(1)`).
    Largest(usize),
    /// Every component.
    All,
}

impl std::fmt::Display for Clusters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Clusters::Supported => write!(f, "auto"),
            Clusters::Largest(n) => write!(f, "{n}"),
            Clusters::All => write!(f, "0"),
        }
    }
}

/// `auto`, or a count (0 = all).
pub fn parse_clusters(text: &str) -> Result<Clusters, String> {
    match text.trim() {
        "auto" => Ok(Clusters::Supported),
        t => match t.parse::<usize>() {
            Ok(0) => Ok(Clusters::All),
            Ok(n) => Ok(Clusters::Largest(n)),
            Err(_) => Err(format!(
                "'{text}' is neither `auto` nor a component count (0 = all)"
            )),
        },
    }
}

// As in `config.json`: "auto" or the count, so configurations written before the rule existed
// (a number) still load.
impl Serialize for Clusters {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Clusters::Supported => s.serialize_str("auto"),
            Clusters::Largest(n) => s.serialize_u64(*n as u64),
            Clusters::All => s.serialize_u64(0),
        }
    }
}

impl<'de> Deserialize<'de> for Clusters {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Count(usize),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Count(n) => Ok(parse_clusters(&n.to_string()).map_err(serde::de::Error::custom)?),
            Raw::Text(t) => parse_clusters(&t).map_err(serde::de::Error::custom),
        }
    }
}

impl MeshConfig {
    /// `base` (e.g. a run's own mesh settings) with the `parsed` value of every flag whose id is
    /// in `explicit` (the flags the user typed).
    pub fn resolve(base: &MeshConfig, parsed: &MeshConfig, explicit: &[String]) -> Self {
        let (Ok(mut base_json), Ok(parsed_json)) =
            (serde_json::to_value(base), serde_json::to_value(parsed))
        else {
            return parsed.clone();
        };
        if let (Some(target), Some(fields)) = (base_json.as_object_mut(), parsed_json.as_object()) {
            for (key, v) in fields {
                if explicit.iter().any(|e| e == key) {
                    target.insert(key.clone(), v.clone());
                }
            }
        }
        serde_json::from_value(base_json).unwrap_or_else(|_| parsed.clone())
    }

    /// The voxel length for a scene of extent `extent`.
    pub fn voxel(&self, extent: f64) -> f64 {
        if self.voxel_size > 0.0 {
            self.voxel_size
        } else {
            extent / self.voxel_divisor.max(1.0)
        }
    }

    /// The truncation distance for a voxel length.
    pub fn truncation(&self, voxel: f64) -> f64 {
        if self.sdf_trunc > 0.0 {
            self.sdf_trunc
        } else {
            4.0 * voxel
        }
    }
}

/// Every setting of the warm-up training (ALGORITHM.md sections 1-4).
#[derive(Clone, Debug, PartialEq, clap::Args, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Image size: 1|2|4|8 divide the size, -1 caps the width at 1600 px, a value > 8 caps it there.
    #[arg(short = 'r', long, default_value_t = -1, allow_negative_numbers = true, help_heading = "Scene")]
    pub resolution: i32,
    /// Composite RGBA images over white (Blender scenes) and render with a white background.
    #[arg(long, help_heading = "Scene")]
    pub white_background: bool,
    /// Hold out every 8th image as the test split (COLMAP, DTU, instant-ngp).
    #[arg(long, help_heading = "Scene")]
    pub eval: bool,

    /// Warm-up iterations.
    #[arg(long, default_value_t = 10_000, help_heading = "Optimiser")]
    pub iterations: usize,
    /// Seed of the trainer's random numbers (same seed and thread count: same result).
    #[arg(long, default_value_t = 0, help_heading = "Optimiser")]
    pub seed: u64,
    /// Position learning rate at the start, times the scene extent E.
    #[arg(long, default_value_t = 1.6e-4, help_heading = "Optimiser")]
    pub position_lr_init: f64,
    /// Position learning rate at the end (log-linear in between), times E.
    #[arg(long, default_value_t = 1.6e-6, help_heading = "Optimiser")]
    pub position_lr_final: f64,
    /// Learning rate of the SH DC coefficients.
    #[arg(long, default_value_t = 2.5e-3, help_heading = "Optimiser")]
    pub sh_dc_lr: f64,
    /// Learning rate of the higher SH coefficients.
    #[arg(long, default_value_t = 2.5e-3 / 20.0, help_heading = "Optimiser")]
    pub sh_rest_lr: f64,
    /// Learning rate of the opacity logits.
    #[arg(long, default_value_t = 5e-2, help_heading = "Optimiser")]
    pub opacity_lr: f64,
    /// Learning rate of the log-scales.
    #[arg(long, default_value_t = 5e-3, help_heading = "Optimiser")]
    pub scaling_lr: f64,
    /// Learning rate of the quaternions.
    #[arg(long, default_value_t = 1e-3, help_heading = "Optimiser")]
    pub rotation_lr: f64,
    /// Largest SH degree.
    #[arg(long, default_value_t = 3, help_heading = "Optimiser")]
    pub sh_degree: usize,
    /// The active SH degree rises by one every this many iterations.
    #[arg(long, default_value_t = 1000, help_heading = "Optimiser")]
    pub sh_degree_interval: usize,
    /// Learn a per-image exposure `exp(a) render + b` that the L1 term compares with the image
    /// (PGSR; for real captures, on in the tnt preset). Test views are rendered without it.
    /// Written to `OUT/exposure.json`.
    #[arg(long, help_heading = "Optimiser")]
    pub exposure: bool,
    /// Learning rate of the per-image exposure `a`, `b`.
    #[arg(long, default_value_t = 1e-3, help_heading = "Optimiser")]
    pub exposure_lr: f64,

    /// Screen-space dilation of every splat's 2D covariance, px^2. 3DGS/PGSR use 0.3, which
    /// fattens silhouettes and pulls surfaces about half a pixel inside; 0.1 measured better
    /// (BENCHMARKS.md, quality suite `bias`).
    #[arg(long, default_value_t = splat::RenderSettings::default().dilation,
          help_heading = "Losses")]
    pub screen_dilation: f32,
    /// Scale each splat's opacity by sqrt(det(cov) / det(cov + dilation I)) (Mip-Splatting,
    /// gsplat "antialiased"): the dilation then blurs without adding opacity, and edge-on
    /// surfels no longer draw a blob beyond the silhouette.
    #[arg(long, default_value_t = splat::RenderSettings::default().opacity_compensation,
          num_args = 0..=1, default_missing_value = "true", action = clap::ArgAction::Set,
          help_heading = "Losses")]
    pub opacity_compensation: bool,

    /// Weight of D-SSIM in the photometric loss (1 - w) L1 + w (1 - SSIM).
    #[arg(long, default_value_t = 0.2, help_heading = "Losses")]
    pub lambda_dssim: f64,
    /// Weight of the scale (flattening) loss.
    #[arg(long, default_value_t = 100.0, help_heading = "Losses")]
    pub scale_loss_weight: f64,
    /// Weight of the mask loss (binary cross-entropy of the render's alpha against each view's
    /// object mask; 0: off, as the paper trains). Needs a mask for every training view
    /// (Blender alpha, DTU `mask/`).
    #[arg(long, default_value_t = 0.0, help_heading = "Losses")]
    pub mask_loss_weight: f64,
    /// Weight of the single-view depth-normal consistency loss.
    #[arg(long, default_value_t = 0.015, help_heading = "Losses")]
    pub single_view_weight: f64,
    /// The single-view loss is on from this iteration.
    #[arg(long, default_value_t = 7000, help_heading = "Losses")]
    pub single_view_from: usize,
    /// Weight of PGSR's multi-view geometric (forward-backward reprojection) loss.
    #[arg(long, default_value_t = 0.03, help_heading = "Losses")]
    pub multi_view_geo_weight: f64,
    /// Weight of PGSR's multi-view photometric (patch NCC) loss.
    #[arg(long, default_value_t = 0.15, help_heading = "Losses")]
    pub multi_view_ncc_weight: f64,
    /// The multi-view losses are on from this iteration. The paper says 0; PGSR's released code
    /// starts them with the single-view term (7000 of 30000), once densification has settled,
    /// and so do the presets: from iteration 0 they wreck early training on dense rigs
    /// (BENCHMARKS.md, "Multi-view schedule").
    #[arg(long, default_value_t = 7000, help_heading = "Losses")]
    pub multi_view_from: usize,
    /// Multi-view pixels whose forward-backward reprojection error reaches this many pixels are
    /// masked out.
    #[arg(long, default_value_t = 1.0, help_heading = "Losses")]
    pub multi_view_max_error: f64,
    /// At most this many pixels per iteration enter the NCC loss.
    #[arg(long, default_value_t = 102_400, help_heading = "Losses")]
    pub multi_view_samples: usize,
    /// A view's multi-view neighbours are the nearest training cameras (at most 8) whose viewing
    /// directions differ from its own by less than this many degrees (PGSR: 30).
    #[arg(long, default_value_t = 30.0, help_heading = "Losses")]
    pub multi_view_max_angle: f64,
    /// ... and whose centres lie farther than this from its own, in scene units (PGSR: 0.01).
    #[arg(long, default_value_t = 0.01, help_heading = "Losses")]
    pub multi_view_min_distance: f64,
    /// ... and closer than this, in scene units (PGSR: 1.5, sized for DTU and NeRF-synthetic
    /// camera rigs; N views on a sphere of radius r are about 3.5 r / sqrt(N) apart).
    #[arg(long, default_value_t = 1.5, help_heading = "Losses")]
    pub multi_view_max_distance: f64,
    /// The NCC grey images are the training size divided by this (PGSR; DTU/TNT: 0.5). They are
    /// resampled from the training image.
    #[arg(long, default_value_t = 1.0, help_heading = "Losses")]
    pub ncc_scale: f64,

    /// Densify from this iteration.
    #[arg(long, default_value_t = 500, help_heading = "Densification")]
    pub densify_from: usize,
    /// Densify until this iteration.
    #[arg(long, default_value_t = 9000, help_heading = "Densification")]
    pub densify_until: usize,
    /// Densify every this many iterations.
    #[arg(long, default_value_t = 100, help_heading = "Densification")]
    pub densify_interval: usize,
    /// Clone/split when the mean screen-space gradient reaches this.
    #[arg(long, default_value_t = 2e-4, help_heading = "Densification")]
    pub densify_grad_threshold: f64,
    /// AbsGS: split when the mean absolute gradient reaches this (0 disables AbsGS).
    #[arg(long, default_value_t = 8e-4, help_heading = "Densification")]
    pub abs_grad_threshold: f64,
    /// AbsGS splits need a screen radius above this many pixels.
    #[arg(long, default_value_t = 20.0, help_heading = "Densification")]
    pub abs_split_min_radius: f64,
    /// At most this many AbsGS splits per densification.
    #[arg(long, default_value_t = 50_000, help_heading = "Densification")]
    pub max_abs_splits: usize,
    /// Surfels larger than this fraction of E are split, smaller ones cloned.
    #[arg(long, default_value_t = 0.001, help_heading = "Densification")]
    pub percent_dense: f64,
    /// Prune surfels with opacity below this.
    #[arg(long, default_value_t = 0.005, help_heading = "Densification")]
    pub opacity_cull: f64,
    /// Reset opacities to at most 0.01 every this many iterations (0 = never).
    #[arg(long, default_value_t = 3000, help_heading = "Densification")]
    pub opacity_reset_interval: usize,
    /// Never grow beyond this many surfels.
    #[arg(long, default_value_t = 6_000_000, help_heading = "Densification")]
    pub max_surfels: usize,
    /// Multi-view trim every this many iterations (0 = never): prune surfels seen in few views.
    #[arg(long, default_value_t = 1000, help_heading = "Densification")]
    pub trim_interval: usize,
    /// Multi-view trim only before this iteration.
    #[arg(long, default_value_t = 7000, help_heading = "Densification")]
    pub trim_until: usize,
    /// Multi-view trim keeps surfels observed (T > 0.5) in at least this many views.
    #[arg(long, default_value_t = 2, help_heading = "Densification")]
    pub trim_min_views: u32,

    /// Surfels drawn uniformly in the camera-visible bounds when the scene has no points.
    #[arg(long, default_value_t = 100_000, help_heading = "Initialisation")]
    pub random_init_count: usize,
    /// Initial opacity.
    #[arg(long, default_value_t = 0.1, help_heading = "Initialisation")]
    pub init_opacity: f64,

    /// Write a checkpoint (and surfel PLY) every this many iterations (0 = only at the end).
    #[arg(long, default_value_t = 1000, help_heading = "Output")]
    pub checkpoint_interval: usize,
    /// Append a line to log.jsonl every this many iterations.
    #[arg(long, default_value_t = 10, help_heading = "Output")]
    pub log_interval: usize,

    #[command(flatten)]
    pub mesh: MeshConfig,

    /// Stage 2: re-initialisation and the proxy-mesh co-evolution.
    #[command(flatten)]
    pub stage2: crate::stage2::Stage2Config,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            resolution: -1,
            white_background: false,
            eval: false,
            iterations: 10_000,
            seed: 0,
            position_lr_init: 1.6e-4,
            position_lr_final: 1.6e-6,
            sh_dc_lr: 2.5e-3,
            sh_rest_lr: 2.5e-3 / 20.0,
            opacity_lr: 5e-2,
            scaling_lr: 5e-3,
            rotation_lr: 1e-3,
            sh_degree: 3,
            sh_degree_interval: 1000,
            exposure: false,
            exposure_lr: 1e-3,
            screen_dilation: splat::RenderSettings::default().dilation,
            opacity_compensation: splat::RenderSettings::default().opacity_compensation,
            lambda_dssim: 0.2,
            scale_loss_weight: 100.0,
            mask_loss_weight: 0.0,
            single_view_weight: 0.015,
            single_view_from: 7000,
            multi_view_geo_weight: 0.03,
            multi_view_ncc_weight: 0.15,
            multi_view_from: 7000,
            multi_view_max_error: 1.0,
            multi_view_samples: 102_400,
            multi_view_max_angle: 30.0,
            multi_view_min_distance: 0.01,
            multi_view_max_distance: 1.5,
            ncc_scale: 1.0,
            densify_from: 500,
            densify_until: 9000,
            densify_interval: 100,
            densify_grad_threshold: 2e-4,
            abs_grad_threshold: 8e-4,
            abs_split_min_radius: 20.0,
            max_abs_splits: 50_000,
            percent_dense: 0.001,
            opacity_cull: 0.005,
            opacity_reset_interval: 3000,
            max_surfels: 6_000_000,
            trim_interval: 1000,
            trim_until: 7000,
            trim_min_views: 2,
            random_init_count: 100_000,
            init_opacity: 0.1,
            checkpoint_interval: 1000,
            log_interval: 10,
            mesh: MeshConfig::default(),
            stage2: crate::stage2::Stage2Config::default(),
        }
    }
}

/// Named starting points for the configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Sized for a 2-core CPU: 2500 warm-up and 1000 stage-2 iterations at 256 px width, 30k
    /// surfels at most, DPSR grid 96.
    Fast,
    /// NeRF-synthetic (Blender): 2x downscale, white background, TSDF voxel 0.01 with alpha masks.
    NerfSynthetic,
    /// DTU: 2x downscale, TSDF voxel 0.002, depth truncation 3, one component.
    Dtu,
    /// Tanks and Temples: 2x downscale, TSDF voxel E/2048, per-image exposure compensation.
    Tnt,
    /// Mip-NeRF 360: 4x downscale (outdoor), TSDF voxel E/2048.
    Mip360,
}

impl Preset {
    /// The configuration of this preset (the paper's warm-up values where it gives them).
    pub fn config(self) -> TrainConfig {
        let base = TrainConfig::default();
        match self {
            Preset::Fast => TrainConfig {
                resolution: 256,
                iterations: 2500,
                single_view_from: 1000,
                multi_view_from: 1000,
                densify_from: 300,
                densify_until: 2000,
                opacity_reset_interval: 0,
                max_surfels: 30_000,
                trim_interval: 500,
                trim_until: 2000,
                random_init_count: 10_000,
                sh_degree_interval: 500,
                checkpoint_interval: 500,
                mesh: MeshConfig {
                    voxel_divisor: 256.0,
                    ..base.mesh.clone()
                },
                stage2: crate::stage2::Stage2Config {
                    stage2_iterations: 1000,
                    mesh_loss_from: 200,
                    stage2_densify_until: 700,
                    dpsr_res: 96,
                    proxy_snapshot_interval: 250,
                    ..base.stage2.clone()
                },
                ..base
            },
            Preset::NerfSynthetic => TrainConfig {
                resolution: 2,
                white_background: true,
                mesh: MeshConfig {
                    voxel_size: 0.01,
                    ..base.mesh.clone()
                },
                ..base
            },
            Preset::Dtu => TrainConfig {
                resolution: 2,
                ncc_scale: 0.5,
                mesh: MeshConfig {
                    voxel_size: 0.002,
                    depth_trunc: 3.0,
                    clusters: Clusters::Largest(1),
                    ..base.mesh.clone()
                },
                ..base
            },
            Preset::Tnt => TrainConfig {
                resolution: 2,
                exposure: true,
                ncc_scale: 0.5,
                eval: false,
                mesh: MeshConfig {
                    voxel_divisor: 2048.0,
                    clusters: Clusters::All,
                    ..base.mesh.clone()
                },
                ..base
            },
            Preset::Mip360 => TrainConfig {
                resolution: 4,
                mesh: MeshConfig {
                    voxel_divisor: 2048.0,
                    clusters: Clusters::All,
                    ..base.mesh.clone()
                },
                ..base
            },
        }
    }
}

impl TrainConfig {
    /// The multi-view losses' weights and sampling.
    pub fn multi_view_settings(&self) -> splat::multiview::MultiViewSettings {
        splat::multiview::MultiViewSettings {
            geo_weight: self.multi_view_geo_weight as f32,
            ncc_weight: self.multi_view_ncc_weight as f32,
            max_error: self.multi_view_max_error as f32,
            max_samples: self.multi_view_samples,
            ncc_scale: self.ncc_scale,
        }
    }

    /// The neighbour selection of the multi-view losses.
    pub fn neighbour_params(&self) -> scene::NeighbourParams {
        scene::NeighbourParams {
            max_angle_deg: self.multi_view_max_angle,
            min_distance: self.multi_view_min_distance,
            max_distance: self.multi_view_max_distance,
            ..scene::NeighbourParams::default()
        }
    }

    /// The preset's values (or the defaults), overridden by the `parsed` value of every flag
    /// whose id is in `explicit` (the flags the user typed; clap ids are the field names).
    pub fn resolve(preset: Option<Preset>, parsed: &TrainConfig, explicit: &[String]) -> Self {
        let base = preset.map(Preset::config).unwrap_or_default();
        let (Ok(mut base_json), Ok(parsed_json)) =
            (serde_json::to_value(&base), serde_json::to_value(parsed))
        else {
            return parsed.clone();
        };
        for (section, value) in [
            (None, &parsed_json),
            (Some("mesh"), &parsed_json["mesh"]),
            (Some("stage2"), &parsed_json["stage2"]),
        ] {
            let Some(fields) = value.as_object() else {
                continue;
            };
            for (key, v) in fields {
                if explicit.iter().any(|e| e == key) {
                    let target = match section {
                        Some(s) => &mut base_json[s][key],
                        None => &mut base_json[key],
                    };
                    *target = v.clone();
                }
            }
        }
        serde_json::from_value(base_json).unwrap_or_else(|_| parsed.clone())
    }

    /// Checks values that would make training meaningless or crash.
    pub fn validate(&self) -> Result<(), crate::TrainError> {
        let bad = |what: String| Err(crate::TrainError::Config(what));
        if self.iterations == 0 {
            return bad("--iterations must be at least 1".into());
        }
        if !(self.screen_dilation.is_finite() && self.screen_dilation >= 0.0) {
            return bad(format!(
                "--screen-dilation must be a finite number >= 0 (px^2), got {}",
                self.screen_dilation
            ));
        }
        if self.sh_degree > 3 {
            return bad(format!("--sh-degree {} must be 0..=3", self.sh_degree));
        }
        let rates = [
            ("position-lr-init", self.position_lr_init),
            ("position-lr-final", self.position_lr_final),
            ("sh-dc-lr", self.sh_dc_lr),
            ("sh-rest-lr", self.sh_rest_lr),
            ("opacity-lr", self.opacity_lr),
            ("scaling-lr", self.scaling_lr),
            ("rotation-lr", self.rotation_lr),
            ("exposure-lr", self.exposure_lr),
            ("lambda-dssim", self.lambda_dssim),
            ("scale-loss-weight", self.scale_loss_weight),
            ("mask-loss-weight", self.mask_loss_weight),
            ("single-view-weight", self.single_view_weight),
            ("multi-view-geo-weight", self.multi_view_geo_weight),
            ("multi-view-ncc-weight", self.multi_view_ncc_weight),
            ("voxel-size", self.mesh.voxel_size),
            ("sdf-trunc", self.mesh.sdf_trunc),
            ("depth-trunc", self.mesh.depth_trunc),
        ];
        for (name, v) in rates {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("--{name} {v} must be finite and not negative"));
            }
        }
        if !(self.init_opacity > 0.0 && self.init_opacity < 1.0) {
            return bad(format!(
                "--init-opacity {} must be in (0, 1)",
                self.init_opacity
            ));
        }
        if !(self.multi_view_max_error.is_finite() && self.multi_view_max_error > 0.0) {
            return bad(format!(
                "--multi-view-max-error {} must be finite and positive",
                self.multi_view_max_error
            ));
        }
        if !(self.multi_view_max_angle > 0.0 && self.multi_view_max_angle <= 180.0) {
            return bad(format!(
                "--multi-view-max-angle {} must be in (0, 180] degrees",
                self.multi_view_max_angle
            ));
        }
        if !(self.multi_view_min_distance >= 0.0
            && self.multi_view_max_distance.is_finite()
            && self.multi_view_max_distance > self.multi_view_min_distance)
        {
            return bad(format!(
                "--multi-view-min-distance {} and --multi-view-max-distance {} must satisfy \
                 0 <= min < max (finite)",
                self.multi_view_min_distance, self.multi_view_max_distance
            ));
        }
        if !(self.ncc_scale.is_finite() && self.ncc_scale >= 0.125 && self.ncc_scale <= 8.0) {
            return bad(format!(
                "--ncc-scale {} must be in [0.125, 8]",
                self.ncc_scale
            ));
        }
        if self.log_interval == 0 {
            return bad("--log-interval must be at least 1".into());
        }
        self.stage2.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The flags' defaults (clap attributes) and `Default` are written separately; a run without
    /// flags must get exactly `Default`.
    #[test]
    fn flag_defaults_equal_the_default_config() {
        #[derive(clap::Parser)]
        struct Flags {
            #[command(flatten)]
            config: TrainConfig,
        }
        let parsed = <Flags as clap::Parser>::try_parse_from(["train"]).expect("no flags parse");
        assert_eq!(parsed.config, TrainConfig::default());
    }

    #[test]
    fn explicit_flags_override_the_preset_and_json_round_trips() {
        let mut parsed = TrainConfig {
            iterations: 123,
            ..TrainConfig::default()
        };
        parsed.mesh.clusters = Clusters::Largest(4);
        let explicit = vec!["iterations".to_string(), "clusters".to_string()];
        let c = TrainConfig::resolve(Some(Preset::NerfSynthetic), &parsed, &explicit);
        assert_eq!(c.iterations, 123);
        assert_eq!(c.mesh.clusters, Clusters::Largest(4));
        assert!(c.white_background);
        assert_eq!(c.mesh.voxel_size, 0.01);
        let json = serde_json::to_string(&c).expect("serialise");
        let back: TrainConfig = serde_json::from_str(&json).expect("parse");
        assert_eq!(back, c);
        // Missing keys take defaults.
        let partial: TrainConfig = serde_json::from_str(r#"{"iterations": 7}"#).expect("parse");
        assert_eq!(partial.iterations, 7);
        assert_eq!(partial.seed, 0);
        assert!(c.validate().is_ok());
        assert!(TrainConfig { iterations: 0, ..c }.validate().is_err());
    }

    #[test]
    fn component_rules_parse_and_old_configs_still_load() {
        assert_eq!(parse_clusters("auto"), Ok(Clusters::Supported));
        assert_eq!(parse_clusters("0"), Ok(Clusters::All));
        assert_eq!(parse_clusters("3"), Ok(Clusters::Largest(3)));
        assert!(parse_clusters("largest").is_err());
        // A config.json written before the rule existed: a count, masks off.
        let old: MeshConfig =
            serde_json::from_str(r#"{"clusters": 1, "mask_depth": false}"#).expect("parse");
        assert_eq!(old.clusters, Clusters::Largest(1));
        assert!(!old.mask_depth);
        let new = MeshConfig::default();
        assert_eq!((new.clusters, new.mask_depth), (Clusters::Supported, true));
        let json = serde_json::to_string(&new).expect("serialise");
        assert!(json.contains(r#""clusters":"auto""#), "{json}");
        assert_eq!(
            serde_json::from_str::<MeshConfig>(&json).expect("parse"),
            new
        );
        assert_eq!(Preset::Dtu.config().mesh.clusters, Clusters::Largest(1));
    }

    #[test]
    fn mesh_flags_override_only_what_was_typed() {
        let run = Preset::Fast.config().mesh;
        let parsed = MeshConfig {
            clusters: Clusters::All,
            ..MeshConfig::default()
        };
        let m = MeshConfig::resolve(&run, &parsed, &["clusters".to_string()]);
        assert_eq!(m.clusters, Clusters::All);
        assert_eq!(
            m.voxel_divisor, 256.0,
            "the run's own voxel, not the flag default"
        );
    }
}
