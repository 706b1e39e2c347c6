//! How many training views the multi-view losses can use. PGSR's neighbour thresholds are in
//! absolute scene units, so a rig sparser than the one they were tuned on can leave every view
//! without a neighbour, which silently turns the losses off; the CLI reports this before training.

use crate::config::TrainConfig;
use scene::Scene;

/// The multi-view neighbour coverage of a scene under a configuration.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct NeighbourReport {
    /// Whether the configuration asks for a multi-view loss at all.
    pub requested: bool,
    pub views: usize,
    pub views_with_neighbours: usize,
    /// Median over views of the distance to the nearest other camera centre (scene units).
    pub median_nearest_distance: f64,
}

impl NeighbourReport {
    pub fn new(scene: &Scene, config: &TrainConfig) -> Self {
        let cameras: Vec<&scene::Camera> = scene.train.iter().map(|v| &v.camera).collect();
        let lists = scene::neighbours(cameras.iter().copied(), &config.neighbour_params());
        let centres: Vec<glam::DVec3> = cameras.iter().map(|c| c.centre()).collect();
        let mut nearest: Vec<f64> = centres
            .iter()
            .enumerate()
            .filter_map(|(i, a)| {
                centres
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, b)| a.distance(*b))
                    .min_by(f64::total_cmp)
            })
            .collect();
        nearest.sort_by(f64::total_cmp);
        Self {
            requested: config.multi_view_geo_weight > 0.0 || config.multi_view_ncc_weight > 0.0,
            views: lists.len(),
            views_with_neighbours: lists.iter().filter(|l| !l.is_empty()).count(),
            median_nearest_distance: nearest.get(nearest.len() / 2).copied().unwrap_or(0.0),
        }
    }

    /// A warning for the user when the losses are asked for but some views (or all) cannot use
    /// them, naming the flags that widen the selection.
    pub fn warning(&self, config: &TrainConfig) -> Option<String> {
        if !self.requested || self.views_with_neighbours == self.views || self.views < 2 {
            return None;
        }
        let what = if self.views_with_neighbours == 0 {
            "the multi-view losses are off".to_string()
        } else {
            format!(
                "only {} of {} training views get the multi-view losses",
                self.views_with_neighbours, self.views
            )
        };
        Some(format!(
            "{what}: a neighbour must lie within {} scene units and {} degrees of a view, and the \
             nearest camera centres are a median {:.3} apart; widen --multi-view-max-distance / \
             --multi-view-max-angle, or set both multi-view weights to 0 to silence this",
            config.multi_view_max_distance,
            config.multi_view_max_angle,
            self.median_nearest_distance
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::sphere_scene;

    #[test]
    fn a_sparse_rig_is_reported_and_wider_thresholds_cover_it() {
        // 16 views on a sphere of radius 3.5: centres about 3 apart, beyond PGSR's 1.5.
        let (scene, _) = sphere_scene(16, 16, 10, 1);
        let config = TrainConfig::default();
        let report = NeighbourReport::new(&scene, &config);
        assert!(report.requested);
        assert_eq!(report.views, scene.train.len());
        assert_eq!(report.views_with_neighbours, 0, "{report:?}");
        assert!(report.median_nearest_distance > 1.5, "{report:?}");
        let w = report.warning(&config).expect("a warning");
        assert!(w.contains("multi-view losses are off") && w.contains("--multi-view-max-distance"));
        let wide = TrainConfig {
            multi_view_max_distance: 6.0,
            multi_view_max_angle: 90.0,
            ..TrainConfig::default()
        };
        let report = NeighbourReport::new(&scene, &wide);
        assert_eq!(report.views_with_neighbours, report.views, "{report:?}");
        assert_eq!(report.warning(&wide), None);
        // No warning when the losses are not asked for.
        let off = TrainConfig {
            multi_view_geo_weight: 0.0,
            multi_view_ncc_weight: 0.0,
            ..TrainConfig::default()
        };
        assert_eq!(NeighbourReport::new(&scene, &off).warning(&off), None);
    }
}
