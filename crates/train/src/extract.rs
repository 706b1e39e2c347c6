//! The final mesh (ALGORITHM.md section 8): render the plane depth (and colour) of every
//! training view, fuse it in a sparse TSDF volume, run marching cubes and keep the connected
//! components the `--clusters` rule selects (by default every one the views support). With
//! `mask_depth`, depth outside each view's object mask is dropped; `tsdf_depth` picks the plane
//! depth or the median depth.

use crate::config::{Clusters, MeshConfig, TsdfDepth};
use crate::error::TrainError;
use mesh::tsdf::{DepthFrame, TsdfParams, TsdfVolume};
use mesh::Mesh;
use scene::Scene;
use splat::{RenderSettings, RenderState, Surfels};

/// A dropped component with at least this share of the kept faces is reported.
const LARGE_DROPPED_SHARE: f64 = 0.02;

/// Fuses the rendered depth of `surfels` over the scene's training views into a cleaned mesh.
pub fn tsdf_mesh(
    surfels: &Surfels,
    scene: &Scene,
    settings: &RenderSettings,
    config: &MeshConfig,
) -> Result<Mesh, TrainError> {
    let _span = tracing::trace_span!("tsdf_mesh", views = scene.train.len()).entered();
    let voxel = config.voxel(scene.extent);
    let params = TsdfParams {
        voxel_length: voxel as f32,
        sdf_trunc: config.truncation(voxel) as f32,
        depth_trunc: if config.depth_trunc > 0.0 {
            config.depth_trunc as f32
        } else {
            f32::INFINITY
        },
    };
    let mut volume = TsdfVolume::new(params).map_err(|e| TrainError::Mesh(e.to_string()))?;
    let mut state = RenderState::default();
    for view in &scene.train {
        let out = splat::render(surfels, &view.camera, settings, &mut state)?;
        let mask: Option<Vec<bool>> = if config.mask_depth {
            view.mask
                .as_ref()
                .map(|m| m.data.iter().map(|a| *a > 0.5).collect())
        } else {
            None
        };
        let rgb: Vec<f32> = out.rgb.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        let median;
        let depth = match config.tsdf_depth {
            TsdfDepth::Plane => &out.depth,
            TsdfDepth::Median => {
                median = state.median_depth();
                &median
            }
        };
        let frame = DepthFrame {
            camera: &view.camera,
            depth,
            color: Some(&rgb),
            mask: mask.as_deref(),
        };
        volume
            .integrate(&frame)
            .map_err(|e| TrainError::Mesh(e.to_string()))?;
    }
    let raw = volume.extract_mesh();
    clean_mesh(&raw, config.clusters, scene)
}

/// Degenerate faces dropped, then the components `clusters` selects (support judged from the
/// scene's training cameras), then unreferenced vertices.
pub fn clean_mesh(raw: &Mesh, clusters: Clusters, scene: &Scene) -> Result<Mesh, TrainError> {
    match clusters {
        Clusters::All => Ok(mesh::cleanup::clean_extracted(raw, 0)),
        Clusters::Largest(n) => Ok(mesh::cleanup::clean_extracted(raw, n)),
        Clusters::Supported => {
            let m = mesh::cleanup::remove_degenerate_faces(raw, 0.0);
            let cameras: Vec<&scene::Camera> = scene.train.iter().map(|v| &v.camera).collect();
            let (kept, s) = mesh::support::supported_components(
                &m,
                &cameras,
                &mesh::support::SupportRule::default(),
            )
            .map_err(|e| TrainError::Mesh(format!("component support: {e}")))?;
            // Specks and hidden shells are small; a large dropped piece is more likely a real
            // part the views saw little of, which the user should hear about.
            if s.largest_dropped_faces as f64 >= LARGE_DROPPED_SHARE * s.kept_faces as f64 {
                tracing::warn!(
                    "the mesh's component rule dropped {} of {} components ({} faces beside {} \
                     kept); the largest dropped has {} faces, {:.1}% of the best-covered \
                     component's screen coverage, in {} views: `--clusters 0` keeps it",
                    s.dropped,
                    s.kept + s.dropped,
                    s.dropped_faces,
                    s.kept_faces,
                    s.largest_dropped_faces,
                    100.0 * s.largest_dropped_share,
                    s.largest_dropped_views
                );
            }
            Ok(kept)
        }
    }
}
