//! The one camera type of the project: an ideal pinhole in the OpenCV convention.
//!
//! Conventions, stated once for the whole workspace (every crate projects through here):
//! - Camera space: x right, y down, z forward (the camera looks along +z).
//! - `rotation`/`translation` map world to camera: `p_cam = R p_world + t` (`camera_from_world`).
//! - Continuous pixel coordinates follow COLMAP: the image origin is the top-left *corner* of the
//!   top-left pixel, so the centre of pixel (column i, row j) is at `(i + 0.5, j + 0.5)`.
//!   A camera point projects to `u = fx x/z + cx`, `v = fy y/z + cy` in those coordinates.
//!   A centred principal point is therefore `(W/2, H/2)`; in pixel-index coordinates (centre of
//!   pixel i at i, as the 3DGS rasteriser uses) it is `((W-1)/2, (H-1)/2)`.
//! - Depth is camera-space z (not ray length) everywhere unless a name says otherwise.
//! - Downscaling by a factor s maps continuous coordinates by `u / s`, so `fx, fy, cx, cy` are all
//!   divided by s (this keeps the corner convention exact for integer factors).
//!
//! Distortion never reaches this type: loaders undistort images to this ideal pinhole.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Ideal pinhole camera with a world-to-camera pose. See the module docs for conventions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Image name (file stem or COLMAP name), used to match outputs to inputs.
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `camera_from_world` rotation.
    pub rotation: DMat3,
    /// `camera_from_world` translation.
    pub translation: DVec3,
}

/// Why a camera cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("camera '{name}': image size {width}x{height} must be positive")]
    EmptyImage {
        name: String,
        width: u32,
        height: u32,
    },
    #[error("camera '{name}': focal lengths must be finite and positive (fx = {fx}, fy = {fy})")]
    BadFocal { name: String, fx: f64, fy: f64 },
    #[error("camera '{name}': principal point ({cx}, {cy}) is not finite")]
    BadPrincipalPoint { name: String, cx: f64, cy: f64 },
    #[error("camera '{name}': rotation is not orthonormal (|R^T R - I| = {error:.3e}) or pose is not finite")]
    BadPose { name: String, error: f64 },
}

impl Camera {
    /// Builds a camera and checks that it is usable (positive size and focal, finite values,
    /// orthonormal proper rotation).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: impl Into<String>,
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        rotation: DMat3,
        translation: DVec3,
    ) -> Result<Self, CameraError> {
        let name = name.into();
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage {
                name,
                width,
                height,
            });
        }
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(CameraError::BadFocal { name, fx, fy });
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(CameraError::BadPrincipalPoint { name, cx, cy });
        }
        let error = (rotation.transpose() * rotation - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let finite = rotation.is_finite() && translation.is_finite();
        // A NaN error fails too.
        if !finite
            || error.partial_cmp(&1e-4) != Some(std::cmp::Ordering::Less)
            || rotation.determinant() < 0.0
        {
            return Err(CameraError::BadPose { name, error });
        }
        Ok(Self {
            name,
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            rotation,
            translation,
        })
    }

    /// Builds a camera from a camera-to-world matrix in Blender/OpenGL axes (x right, y up,
    /// z backward), as NeRF-synthetic and instant-ngp files store it.
    #[allow(clippy::too_many_arguments)]
    pub fn from_blender_camera_to_world(
        name: impl Into<String>,
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        world_from_camera_gl: glam::DMat4,
    ) -> Result<Self, CameraError> {
        // OpenGL camera axes -> OpenCV camera axes: flip y and z.
        let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        let r_wc = DMat3::from_mat4(world_from_camera_gl) * flip;
        let centre = world_from_camera_gl.w_axis.truncate();
        let rotation = r_wc.transpose();
        let translation = -(rotation * centre);
        Self::new(name, width, height, fx, fy, cx, cy, rotation, translation)
    }

    /// Camera centre in world coordinates, `-R^T t`.
    pub fn centre(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// `p_cam = R p_world + t`.
    pub fn camera_from_world(&self, p_world: DVec3) -> DVec3 {
        self.rotation * p_world + self.translation
    }

    /// `p_world = R^T (p_cam - t)`.
    pub fn world_from_camera(&self, p_cam: DVec3) -> DVec3 {
        self.rotation.transpose() * (p_cam - self.translation)
    }

    /// Viewing direction (camera +z axis) in world coordinates.
    pub fn forward(&self) -> DVec3 {
        self.rotation.row(2)
    }

    /// Projects a camera-space point to continuous pixel coordinates (corner convention).
    /// Returns `None` for points with `z <= 0`.
    pub fn project_camera(&self, p_cam: DVec3) -> Option<[f64; 2]> {
        if p_cam.z <= 0.0 {
            return None;
        }
        Some([
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ])
    }

    /// Projects a world point to continuous pixel coordinates; `None` behind the camera.
    pub fn project(&self, p_world: DVec3) -> Option<[f64; 2]> {
        self.project_camera(self.camera_from_world(p_world))
    }

    /// Continuous coordinates of the centre of pixel (column `i`, row `j`).
    pub fn pixel_centre(i: u32, j: u32) -> [f64; 2] {
        [f64::from(i) + 0.5, f64::from(j) + 0.5]
    }

    /// Camera-space ray direction with z = 1 through continuous pixel coordinates (u, v):
    /// a point at depth z on it is `z * ray`.
    pub fn ray_camera(&self, u: f64, v: f64) -> DVec3 {
        DVec3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Back-projects continuous pixel coordinates at camera-space depth `z` to world coordinates.
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> DVec3 {
        self.world_from_camera(self.ray_camera(u, v) * z)
    }

    /// Horizontal field of view in radians.
    pub fn fov_x(&self) -> f64 {
        2.0 * (0.5 * f64::from(self.width) / self.fx).atan()
    }

    /// Vertical field of view in radians.
    pub fn fov_y(&self) -> f64 {
        2.0 * (0.5 * f64::from(self.height) / self.fy).atan()
    }

    /// The same camera for an image resized to `width` x `height` (continuous coordinates scale
    /// by the size ratio on each axis).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..self.clone()
        }
    }

    /// Intrinsics matrix `K` in continuous (corner) coordinates.
    pub fn intrinsics(&self) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.fx, 0.0, 0.0),
            DVec3::new(0.0, self.fy, 0.0),
            DVec3::new(self.cx, self.cy, 1.0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look_at(centre: DVec3, target: DVec3) -> Camera {
        // z toward the target, y roughly down (world -z up vector for this test).
        let z = (target - centre).normalize();
        let x = z.cross(DVec3::new(0.0, 0.0, -1.0)).normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        Camera::new(
            "t",
            64,
            48,
            50.0,
            50.0,
            32.0,
            24.0,
            rotation,
            -(rotation * centre),
        )
        .expect("valid camera")
    }

    #[test]
    fn centre_and_projection_round_trip() {
        let cam = look_at(DVec3::new(3.0, -2.0, 1.0), DVec3::ZERO);
        assert!((cam.centre() - DVec3::new(3.0, -2.0, 1.0)).length() < 1e-12);
        // The target sits on the optical axis: it projects to the principal point.
        let uv = cam.project(DVec3::ZERO).expect("in front");
        assert!((uv[0] - 32.0).abs() < 1e-9 && (uv[1] - 24.0).abs() < 1e-9);
        let p = DVec3::new(0.3, 0.1, -0.2);
        let uv = cam.project(p).expect("in front");
        let z = cam.camera_from_world(p).z;
        assert!((cam.unproject(uv[0], uv[1], z) - p).length() < 1e-12);
    }

    #[test]
    fn pixel_centres_and_resizing_keep_the_corner_convention() {
        let cam = look_at(DVec3::new(0.0, -3.0, 0.0), DVec3::ZERO);
        assert_eq!(Camera::pixel_centre(0, 0), [0.5, 0.5]);
        // Halving the image maps the corner (0,0) to itself and the far corner to the far corner.
        let half = cam.resized(32, 24);
        assert_eq!((half.cx, half.cy, half.fx), (16.0, 12.0, 25.0));
        let p = DVec3::new(0.2, 0.0, 0.3);
        let a = cam.project(p).expect("in front");
        let b = half.project(p).expect("in front");
        assert!((a[0] / 2.0 - b[0]).abs() < 1e-12 && (a[1] / 2.0 - b[1]).abs() < 1e-12);
    }

    #[test]
    fn blender_pose_converts_axes() {
        // A Blender camera at (0, 0, 4) looking down -z (its default orientation).
        let c2w = glam::DMat4::from_translation(DVec3::new(0.0, 0.0, 4.0));
        let cam = Camera::from_blender_camera_to_world("b", 10, 10, 10.0, 10.0, 5.0, 5.0, c2w)
            .expect("valid");
        assert!((cam.forward() - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
        // World +y (Blender up) must appear above the centre: smaller v.
        let uv = cam.project(DVec3::new(0.0, 1.0, 0.0)).expect("in front");
        assert!(uv[1] < 5.0 && (uv[0] - 5.0).abs() < 1e-12);
    }

    #[test]
    fn invalid_cameras_are_rejected() {
        let r = DMat3::IDENTITY;
        assert!(matches!(
            Camera::new("z", 10, 10, 0.0, 1.0, 5.0, 5.0, r, DVec3::ZERO),
            Err(CameraError::BadFocal { .. })
        ));
        assert!(matches!(
            Camera::new("z", 0, 10, 1.0, 1.0, 5.0, 5.0, r, DVec3::ZERO),
            Err(CameraError::EmptyImage { .. })
        ));
        assert!(matches!(
            Camera::new("z", 10, 10, 1.0, 1.0, 5.0, 5.0, r * 2.0, DVec3::ZERO),
            Err(CameraError::BadPose { .. })
        ));
    }
}
