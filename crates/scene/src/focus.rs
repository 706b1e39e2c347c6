//! The point a set of cameras looks at: the least-squares meeting point of their optical axes
//! (the point whose summed squared distance to every axis is smallest). Object captures (a
//! NeRF-synthetic hemisphere, a DTU frontal cap, a walk around a statue) converge on the object;
//! the camera centres' mean, which 3DGS's extent uses, lies on the cameras' side of it, far off
//! the object when the cameras cover only a cap. Forward-facing captures, whose axes are nearly
//! parallel, have no such point.

use crate::camera::Camera;
use glam::{DMat3, DVec3};

/// The axes must spread at least this much for a focus to exist: the smallest eigenvalue of
/// `sum (I - d d^T)` over the camera count, i.e. the mean squared sine between the axes and the
/// best common direction (1e-3 is about 1.8 degrees).
pub const MIN_AXIS_SPREAD: f64 = 1e-3;

/// The axes' least-squares meeting point, when they spread by at least [`MIN_AXIS_SPREAD`] and the
/// point lies in front of at least half of the cameras; `None` otherwise (fewer than two cameras,
/// parallel axes, or cameras looking away from the point).
pub fn camera_focus(cameras: &[&Camera]) -> Option<DVec3> {
    if cameras.len() < 2 {
        return None;
    }
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for cam in cameras {
        let d = cam.forward().normalize();
        let off_axis = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += off_axis;
        b += off_axis * cam.centre();
    }
    if smallest_eigenvalue(&a) / (cameras.len() as f64) < MIN_AXIS_SPREAD {
        return None;
    }
    let focus = a.inverse() * b;
    let in_front = cameras
        .iter()
        .filter(|c| c.camera_from_world(focus).z > 0.0)
        .count();
    (focus.is_finite() && 2 * in_front >= cameras.len()).then_some(focus)
}

/// The smallest eigenvalue of a symmetric 3x3 matrix, in closed form (the trigonometric solution
/// of the characteristic cubic).
fn smallest_eigenvalue(m: &DMat3) -> f64 {
    let [a00, a11, a22] = [m.x_axis.x, m.y_axis.y, m.z_axis.z];
    let (a01, a02, a12) = (m.y_axis.x, m.z_axis.x, m.z_axis.y);
    let off = a01 * a01 + a02 * a02 + a12 * a12;
    let q = (a00 + a11 + a22) / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * off;
    if p2 <= f64::EPSILON * q.abs().max(1.0) {
        return q;
    }
    let p = (p2 / 6.0).sqrt();
    let shifted = (*m - DMat3::from_diagonal(DVec3::splat(q))) * (1.0 / p);
    let r = (shifted.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn looking_at(centre: DVec3, target: DVec3) -> Camera {
        let z = (target - centre).normalize();
        let helper = if z.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
        let x = z.cross(helper).normalize();
        let y = z.cross(x);
        let r = DMat3::from_cols(x, y, z).transpose();
        Camera::new("c", 64, 64, 60.0, 60.0, 32.0, 32.0, r, -(r * centre)).expect("camera")
    }

    #[test]
    fn a_frontal_cap_converges_on_its_target_not_on_the_centres_mean() {
        // A DTU-like cap: 12 cameras 30 degrees around the -y axis, 2.75 from a target off the
        // origin; the centres' mean is about 2.5 from the target.
        let target = DVec3::new(0.3, -0.2, 0.1);
        let cams: Vec<Camera> = (0..12)
            .map(|k| {
                let az = k as f64 * std::f64::consts::TAU / 12.0;
                let tilt = 30f64.to_radians();
                let dir = DVec3::new(tilt.sin() * az.cos(), -tilt.cos(), tilt.sin() * az.sin());
                looking_at(target + 2.75 * dir, target)
            })
            .collect();
        let refs: Vec<&Camera> = cams.iter().collect();
        let focus = camera_focus(&refs).expect("the axes converge");
        assert!(
            (focus - target).length() < 1e-9,
            "focus {focus} vs {target}"
        );
        let (mean, _) = crate::camera_extent(&refs);
        assert!((mean - target).length() > 2.0);
    }

    #[test]
    fn parallel_axes_or_cameras_looking_away_have_no_focus() {
        let parallel: Vec<Camera> = (0..5)
            .map(|k| {
                let c = DVec3::new(k as f64 * 0.5, 0.0, 0.0);
                looking_at(c, c + DVec3::Y)
            })
            .collect();
        let refs: Vec<&Camera> = parallel.iter().collect();
        assert_eq!(camera_focus(&refs), None);
        // Cameras on a circle facing outwards: their axes meet behind all of them.
        let outward: Vec<Camera> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 6.0;
                let c = DVec3::new(a.cos(), a.sin(), 0.0);
                looking_at(c, 2.0 * c)
            })
            .collect();
        let refs: Vec<&Camera> = outward.iter().collect();
        assert_eq!(camera_focus(&refs), None);
        assert_eq!(camera_focus(&refs[..1]), None);
    }

    #[test]
    fn the_closed_form_eigenvalue_matches_a_known_spectrum() {
        // Q diag(0.25, 2, 5) Q^T with a generic rotation Q.
        let q = DMat3::from_quat(glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 0.7));
        let m = q * DMat3::from_diagonal(DVec3::new(2.0, 0.25, 5.0)) * q.transpose();
        assert!((smallest_eigenvalue(&m) - 0.25).abs() < 1e-12);
        assert!(
            (smallest_eigenvalue(&DMat3::from_diagonal(DVec3::splat(3.0))) - 3.0).abs() < 1e-12
        );
    }
}
