//! Which ground-truth points a set of cameras can see: observation masks for the chamfer protocol,
//! in the spirit of DTU's `ObsMask`, so that completeness and recall count only the part of the
//! ground truth a reconstruction from those views could have recovered. Without one, a rig that
//! sees only a frontal cap (the synthesiser's `dtu` rig) scores mostly the unseen back side.
//!
//! A point is observed when at least one camera
//! 1. has it in front (camera-space `z > eps`),
//! 2. projects it inside the image (`0 <= u < width`, `0 <= v < height`, corner convention), and
//! 3. sees it unblocked: the segment from the camera centre to the point meets the ground truth
//!    nowhere farther than `eps` from the point (an exact ray cast through [`Bvh`]).
//!
//! `eps` is [`OCCLUSION_EPSILON`] times the ground truth's bounding-box diagonal, so the point's
//! own triangle (hit at the point itself, up to rounding) does not hide it. There is no normal
//! test: on a closed surface the front hides the back anyway, and an open surface seen from behind
//! is seen. Cameras are tried in order and the first that sees a point settles it, so a point
//! costs one ray cast when the first camera with it in view sees it.

use crate::error::EvalError;
use crate::sampling::validate_mesh;
use crate::synth::bvh::Bvh;
use glam::DVec3;
use mesh::Mesh;
use rayon::prelude::*;
use scene::Camera;
use serde::Serialize;

/// The occlusion tolerance and near distance, as a fraction of the ground truth's bounding-box
/// diagonal.
pub const OCCLUSION_EPSILON: f64 = 1e-4;

/// Why a set of observing cameras cannot be formed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VisibilityError {
    #[error("no cameras to decide which ground-truth points are observed (the list is empty)")]
    NoCameras,
}

/// A non-empty set of cameras whose views decide which ground-truth points count (see the module
/// docs for the rule).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Observers {
    cameras: Vec<Camera>,
}

impl Observers {
    /// The cameras a scene's training views use, for instance; at least one.
    pub fn new(cameras: Vec<Camera>) -> Result<Self, VisibilityError> {
        if cameras.is_empty() {
            return Err(VisibilityError::NoCameras);
        }
        Ok(Self { cameras })
    }

    pub fn cameras(&self) -> &[Camera] {
        &self.cameras
    }

    /// For each of `points`, whether a camera sees it past `surface` (the ground truth, named
    /// "ground-truth mesh" in errors).
    pub fn observed(&self, surface: &Mesh, points: &[[f64; 3]]) -> Result<Vec<bool>, EvalError> {
        let _span = tracing::trace_span!(
            "observed_points",
            points = points.len(),
            cameras = self.cameras.len()
        )
        .entered();
        validate_mesh(surface, "ground-truth mesh")?;
        let eps = OCCLUSION_EPSILON * bounding_box_diagonal(surface);
        let bvh = Bvh::build(surface);
        let centres: Vec<DVec3> = self.cameras.iter().map(Camera::centre).collect();
        Ok(points
            .par_iter()
            .map(|&p| {
                let p = DVec3::from_array(p);
                self.cameras
                    .iter()
                    .zip(&centres)
                    .any(|(camera, &centre)| sees(&bvh, camera, centre, p, eps))
            })
            .collect())
    }
}

/// Whether `camera` (centred at `centre`) sees the world point `p` (see the module docs).
fn sees(bvh: &Bvh, camera: &Camera, centre: DVec3, p: DVec3, eps: f64) -> bool {
    let p_cam = camera.camera_from_world(p);
    if p_cam.z <= eps {
        return false;
    }
    let Some([u, v]) = camera.project_camera(p_cam) else {
        return false;
    };
    let inside =
        (0.0..f64::from(camera.width)).contains(&u) && (0.0..f64::from(camera.height)).contains(&v);
    if !inside {
        return false;
    }
    // The segment is centre + t (p - centre), t in (0, 1); hits within eps of p do not count.
    // `|p - centre| >= z > eps`, so the upper limit is positive.
    let dir = p - centre;
    let t_max = 1.0 - eps / dir.length();
    bvh.intersect(centre.to_array(), dir.to_array(), 0.0, t_max)
        .is_none()
}

/// Length of the diagonal of the mesh's vertex bounding box.
fn bounding_box_diagonal(mesh: &Mesh) -> f64 {
    let mut lo = DVec3::INFINITY;
    let mut hi = DVec3::NEG_INFINITY;
    for p in &mesh.positions {
        let p = DVec3::from_array(p.map(f64::from));
        lo = lo.min(p);
        hi = hi.max(p);
    }
    (hi - lo).length()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::sampling::sample_surface_uniform;
    use glam::DMat3;

    /// A square pinhole of `res` pixels and horizontal fov `fov_deg` at `centre`, looking at the
    /// origin with world +y as "up" in the image (so `centre` must not lie on the y axis).
    pub(crate) fn looking_at_origin(centre: [f64; 3], fov_deg: f64, res: u32) -> Camera {
        let centre = DVec3::from_array(centre);
        let z = -centre.normalize();
        let x = z.cross(DVec3::Y).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        let f = 0.5 * f64::from(res) / (0.5 * fov_deg.to_radians()).tan();
        let c = 0.5 * f64::from(res);
        Camera::new("o", res, res, f, f, c, c, rotation, -(rotation * centre)).expect("valid")
    }

    fn merged(a: &Mesh, b: &Mesh) -> Mesh {
        let offset = a.positions.len() as u32;
        Mesh {
            positions: a.positions.iter().chain(&b.positions).copied().collect(),
            triangles: a
                .triangles
                .iter()
                .copied()
                .chain(b.triangles.iter().map(|t| t.map(|i| i + offset)))
                .collect(),
            ..Mesh::default()
        }
    }

    #[test]
    fn an_empty_camera_list_is_an_error() {
        assert_eq!(Observers::new(Vec::new()), Err(VisibilityError::NoCameras));
    }

    #[test]
    fn a_box_hidden_behind_another_is_not_observed_and_only_faces_in_sight_are() {
        // Box A, z in [0.5, 1], in front of box B, z in [-1, -0.5], for a camera on +z at 5.
        // B's top face, 0.3 across at distance 5.5, subtends 0.3 / 5.5 = 0.055 rad; A's front, at
        // distance 4, covers 0.5 / 4 = 0.125 rad about the axis, so A hides B entirely. From a
        // centre on the axis only A's z = 1 face is in sight: its sides and back face away.
        let a = Mesh::cuboid([-0.5, -0.5, 0.5], [0.5, 0.5, 1.0]);
        let b = Mesh::cuboid([-0.3, -0.3, -1.0], [0.3, 0.3, -0.5]);
        let gt = merged(&a, &b);
        let observers =
            Observers::new(vec![looking_at_origin([0.0, 0.0, 5.0], 30.0, 64)]).expect("one camera");
        let points = sample_surface_uniform(&gt, 20_000, 1);
        let seen = observers.observed(&gt, &points).expect("valid");
        // eps = 1e-4 x the diagonal sqrt(1 + 1 + 4): side samples closer than eps to A's front
        // edge count as seen (the front face cuts their ray within eps of them).
        let eps = OCCLUSION_EPSILON * 6.0f64.sqrt();
        let (mut front, mut hidden_b) = (0, 0);
        for (p, &s) in points.iter().zip(&seen) {
            if p[2] < 0.0 {
                hidden_b += 1;
                assert!(!s, "box B's sample {p:?} is hidden by box A");
            } else if p[2] > 1.0 - 1e-6 {
                front += 1;
                assert!(s, "A's front-face sample {p:?} is in plain view");
            } else {
                assert!(!s || p[2] > 1.0 - 2.0 * eps, "A's sample {p:?} faces away");
            }
        }
        // Areas: A's front 1 of A's 4, B's 1.92: both sets are well populated.
        assert!(front > 2_000 && hidden_b > 5_000, "{front} {hidden_b}");
    }

    #[test]
    fn a_camera_looking_away_or_aside_sees_nothing() {
        let gt = Mesh::cuboid([-0.5; 3], [0.5; 3]);
        let points = sample_surface_uniform(&gt, 2_000, 2);
        // Behind: a camera at +z looking at the origin, moved past it to z = -5 (looking along
        // -z, away from the box).
        let mut behind = looking_at_origin([0.0, 0.0, 5.0], 60.0, 32);
        behind.translation = -(behind.rotation * DVec3::new(0.0, 0.0, -5.0));
        // Aside: the principal point 200 px off a 32 px image, so everything in front projects
        // outside it.
        let mut aside = looking_at_origin([0.0, 0.0, 5.0], 10.0, 32);
        aside.cx += 200.0;
        for camera in [behind, aside] {
            let seen = Observers::new(vec![camera])
                .expect("one camera")
                .observed(&gt, &points)
                .expect("valid");
            assert!(seen.iter().all(|&s| !s));
        }
    }
}
