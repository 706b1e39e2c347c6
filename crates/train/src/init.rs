//! Initial surfels: one per SfM point (3DGS: colour from the point, isotropic scale from the
//! root mean squared distance to the 3 nearest neighbours, identity rotation, opacity 0.1), or,
//! for scenes without points (Blender), points drawn uniformly in the region the cameras see:
//! the cube around the point the cameras look at ([`scene::camera_focus`]) whose half-size is the
//! farthest camera's distance, kept where at least half of the training cameras see them. The
//! cube around the camera centres' bounding sphere stands in when the axes have no focus; it is
//! the wrong region for a frontal cap (DTU), where it lies between the cameras and the object.

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use scene::rng::Xoshiro256PlusPlus;
use scene::{Camera, PointCloud};
use splat::surfels::{inverse_sigmoid, SH_C0};
use splat::{Surfels, SH_COEFFS};
use std::num::NonZero;

/// Surfels at `points`, scales from the 3 nearest neighbours.
pub fn from_points(points: &PointCloud, opacity: f32) -> Surfels {
    let n = points.positions.len();
    let mut s = Surfels::default();
    if n == 0 {
        return s;
    }
    let tree: ImmutableKdTree<f32, u64, 3, 32> = ImmutableKdTree::new_from_slice(&points.positions);
    let k = NonZero::new(4.min(n)).unwrap_or(NonZero::<usize>::MIN);
    let logit = inverse_sigmoid(opacity);
    for (i, p) in points.positions.iter().enumerate() {
        let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
        // Skip the point itself (distance 0, or a duplicate: also 0, as 3DGS's distCUDA2 counts).
        let others: Vec<f32> = nn.iter().skip(1).map(|x| x.distance).collect();
        let mean_sq = if others.is_empty() {
            1e-2
        } else {
            others.iter().sum::<f32>() / others.len() as f32
        };
        let log_scale = 0.5 * mean_sq.max(1e-7).ln();
        let c = points.colors.get(i).copied().unwrap_or([0.5; 3]);
        let mut sh = [[0.0f32; 3]; SH_COEFFS];
        sh[0] = c.map(|v| (v - 0.5) / SH_C0);
        s.push(*p, [1.0, 0.0, 0.0, 0.0], [log_scale; 3], logit, &sh);
    }
    s
}

/// `count` random points (random colours) in the region the cameras see; see the module docs.
/// Falls back to the whole cube when the rejection sampling finds too few visible points.
pub fn random_points(
    cameras: &[&Camera],
    count: usize,
    rng: &mut Xoshiro256PlusPlus,
) -> PointCloud {
    let (centre, radius) = match scene::camera_focus(cameras) {
        Some(focus) => {
            let reach = cameras
                .iter()
                .map(|c| (c.centre() - focus).length())
                .fold(0.0, f64::max);
            (focus, reach)
        }
        None => {
            let (centre, extent) = scene::camera_extent(cameras);
            (centre, extent / 1.1)
        }
    };
    let need = cameras.len().div_ceil(2).max(1);
    let mut cloud = PointCloud::default();
    let max_tries = count.saturating_mul(200).max(1000);
    let mut tries = 0;
    while cloud.positions.len() < count && tries < max_tries {
        tries += 1;
        let p = centre
            + glam::DVec3::new(
                rng.uniform() * 2.0 - 1.0,
                rng.uniform() * 2.0 - 1.0,
                rng.uniform() * 2.0 - 1.0,
            ) * radius;
        let seen = cameras
            .iter()
            .filter(|c| {
                let pc = c.camera_from_world(p);
                pc.z > 0.2
                    && c.project_camera(pc).is_some_and(|[u, v]| {
                        u >= 0.0 && v >= 0.0 && u < f64::from(c.width) && v < f64::from(c.height)
                    })
            })
            .count();
        let fallback = tries > max_tries / 2;
        if seen >= need || (fallback && seen > 0) {
            cloud.positions.push(p.as_vec3().to_array());
            cloud.colors.push([
                rng.uniform() as f32,
                rng.uniform() as f32,
                rng.uniform() as f32,
            ]);
        }
    }
    cloud
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DVec3};

    #[test]
    fn scales_follow_the_neighbour_spacing() {
        // A 5x5 grid with spacing 0.1: interior points have 4 neighbours at 0.1.
        let mut pc = PointCloud::default();
        for i in 0..5 {
            for j in 0..5 {
                pc.positions.push([i as f32 * 0.1, j as f32 * 0.1, 0.0]);
                pc.colors.push([1.0, 0.5, 0.0]);
            }
        }
        let s = from_points(&pc, 0.1);
        assert!(s.is_consistent() && s.count() == 25);
        let centre = 2 * 5 + 2;
        assert!((s.log_scales[centre][0].exp() - 0.1).abs() < 1e-5);
        assert!((splat::surfels::sigmoid(s.opacity_logits[0]) - 0.1).abs() < 1e-6);
        assert!((s.sh[0][0] * SH_C0 + 0.5 - 1.0).abs() < 1e-6);
        assert_eq!(from_points(&PointCloud::default(), 0.1).count(), 0);
    }

    #[test]
    fn random_points_are_seen_by_the_cameras() {
        // Four cameras on a circle of radius 3 looking at the origin.
        let cams: Vec<Camera> = (0..4)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_2;
                let c = DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 0.0);
                let z = (-c).normalize();
                let x = z.cross(DVec3::Z).normalize();
                let y = z.cross(x);
                let r = DMat3::from_cols(x, y, z).transpose();
                Camera::new("c", 32, 32, 30.0, 30.0, 16.0, 16.0, r, -(r * c)).expect("camera")
            })
            .collect();
        let refs: Vec<&Camera> = cams.iter().collect();
        let mut rng = Xoshiro256PlusPlus::new(1);
        let pc = random_points(&refs, 200, &mut rng);
        assert_eq!(pc.positions.len(), 200);
        for p in &pc.positions {
            let p = DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let seen = cams
                .iter()
                .filter(|c| c.camera_from_world(p).z > 0.2)
                .count();
            assert!(seen >= 2);
        }
    }

    #[test]
    fn random_points_of_a_frontal_cap_surround_the_object_not_the_cameras() {
        // A DTU-like cap: 16 cameras 2.75 from the origin within 30 degrees of the -y axis, 50
        // degree field of view. The cube around the centres' bounding sphere (centre about 2.5
        // from the origin, half-size about 1.4) misses the object; the focus-centred one holds it.
        let cams: Vec<Camera> = (0..16)
            .map(|k| {
                let az = k as f64 * std::f64::consts::TAU / 16.0;
                let tilt = (10.0 + 20.0 * (k % 2) as f64).to_radians();
                let c =
                    2.75 * DVec3::new(tilt.sin() * az.cos(), -tilt.cos(), tilt.sin() * az.sin());
                let z = (-c).normalize();
                let x = z.cross(DVec3::Z).normalize();
                let y = z.cross(x);
                let r = DMat3::from_cols(x, y, z).transpose();
                let f = 32.0 / 25f64.to_radians().tan();
                Camera::new("c", 64, 64, f, f, 32.0, 32.0, r, -(r * c)).expect("camera")
            })
            .collect();
        let refs: Vec<&Camera> = cams.iter().collect();
        let mut rng = Xoshiro256PlusPlus::new(3);
        let pc = random_points(&refs, 2000, &mut rng);
        assert_eq!(pc.positions.len(), 2000);
        let within = |r: f32| {
            pc.positions
                .iter()
                .filter(|p| p.iter().map(|v| v * v).sum::<f32>() < r * r)
                .count()
        };
        // The unit ball around the object holds its volume share of the visible region (about
        // a tenth), not the sliver the centres' sphere would give it.
        assert!(
            within(1.0) > 150,
            "{} of 2000 within the unit ball",
            within(1.0)
        );
        // The cube reaches the farthest camera and no farther.
        assert!(pc
            .positions
            .iter()
            .all(|p| p.iter().all(|v| v.abs() <= 2.75 * (1.0 + 1e-5))));
    }
}
