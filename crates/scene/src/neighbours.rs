//! Neighbour views for PGSR's multi-view loss (ALGORITHM.md section 2), as PGSR's
//! `scene/__init__.py` selects them: for each training camera, the other cameras sorted by the
//! distance between centres, ties broken by the angle between viewing directions (numpy
//! `lexsort((angle, distance))`), keeping those with angle < `max_angle_deg`, and
//! `min_distance < distance < max_distance`, at most `max_count` of them.
//!
//! Distances are in scene units as loaded (PGSR uses the raw COLMAP/Blender units, not the extent).
//! The angle is between the cameras' forward (+z) axes in world space. A camera is never its own
//! neighbour (distance 0 fails `min_distance`).

use crate::camera::Camera;

/// Selection thresholds; the defaults are PGSR's (`multi_view_num 8`, `max_angle 30`,
/// `min_dis 0.01`, `max_dis 1.5`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourParams {
    pub max_count: usize,
    pub max_angle_deg: f64,
    pub min_distance: f64,
    pub max_distance: f64,
}

impl Default for NeighbourParams {
    fn default() -> Self {
        Self {
            max_count: 8,
            max_angle_deg: 30.0,
            min_distance: 0.01,
            max_distance: 1.5,
        }
    }
}

/// For each camera, the indices of its neighbours, nearest first.
pub fn neighbours<'a>(
    cameras: impl IntoIterator<Item = &'a Camera>,
    params: &NeighbourParams,
) -> Vec<Vec<usize>> {
    let cams: Vec<(glam::DVec3, glam::DVec3)> = cameras
        .into_iter()
        .map(|c| (c.centre(), c.forward()))
        .collect();
    cams.iter()
        .map(|&(centre, forward)| {
            let mut candidates: Vec<(f64, f64, usize)> = cams
                .iter()
                .enumerate()
                .map(|(j, &(c, f))| {
                    let angle = forward.dot(f).clamp(-1.0, 1.0).acos().to_degrees();
                    ((c - centre).length(), angle, j)
                })
                .filter(|&(d, a, _)| {
                    a < params.max_angle_deg && d > params.min_distance && d < params.max_distance
                })
                .collect();
            candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
            candidates
                .into_iter()
                .take(params.max_count)
                .map(|(_, _, j)| j)
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};

    /// A camera at `centre` looking along world +z rotated by `yaw` degrees about y.
    fn cam(centre: DVec3, yaw: f64) -> Camera {
        let r = DMat3::from_rotation_y(yaw.to_radians()).transpose();
        Camera::new("c", 8, 8, 8.0, 8.0, 4.0, 4.0, r, -(r * centre)).expect("valid")
    }

    #[test]
    fn sorts_by_distance_and_applies_every_threshold() {
        let cams = vec![
            cam(DVec3::ZERO, 0.0),
            cam(DVec3::new(0.5, 0.0, 0.0), 0.0),   // 0.5 away
            cam(DVec3::new(0.2, 0.0, 0.0), 10.0),  // nearest
            cam(DVec3::new(0.3, 0.0, 0.0), 45.0),  // angle too large
            cam(DVec3::new(2.0, 0.0, 0.0), 0.0),   // too far
            cam(DVec3::new(0.005, 0.0, 0.0), 0.0), // too close
            cam(DVec3::new(-0.5, 0.0, 0.0), 5.0),  // ties 0.5 on distance, larger angle
        ];
        let n = neighbours(&cams, &NeighbourParams::default());
        assert_eq!(n[0], vec![2, 1, 6]);
        let capped = neighbours(
            &cams,
            &NeighbourParams {
                max_count: 1,
                ..NeighbourParams::default()
            },
        );
        assert_eq!(capped[0], vec![2]);
        assert!(n.iter().enumerate().all(|(i, v)| !v.contains(&i)));
    }
}
