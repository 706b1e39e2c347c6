//! `CameraF`: the per-call, precision-generic copy of a [`scene::Camera`] that the kernels read.
//!
//! Built once per render (a few dozen flops), so the kernels never touch f64 or re-derive
//! intrinsics. Pixel convention: the kernels work in *pixel-index* coordinates, in which the centre
//! of pixel (column i, row j) is exactly (i, j), as the 3DGS rasteriser does. `Camera` uses
//! continuous coordinates with pixel centres at i + 0.5, so the principal point in index coordinates
//! is `(cx - 0.5, cy - 0.5)`; a centred camera (cx = W/2) gives `(W - 1)/2`, the 3DGS value. A
//! camera-space point projects to `u = fx x/z + px`, `v = fy y/z + py` in index coordinates.

use num_traits::Float;
use scene::Camera;

/// Camera intrinsics and pose converted to the kernel precision `F`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraF<F> {
    pub width: usize,
    pub height: usize,
    pub fx: F,
    pub fy: F,
    /// Principal point in pixel-index coordinates (`cx - 0.5`, `cy - 0.5`).
    pub px: F,
    pub py: F,
    /// `camera_from_world` rotation, row-major: `rot[r][c]`.
    pub rot: [[F; 3]; 3],
    /// `camera_from_world` translation.
    pub trans: [F; 3],
    /// Camera centre in world coordinates (the origin of SH view directions).
    pub centre: [F; 3],
    /// `W / (2 fx)` and `H / (2 fy)`: tangents of the half fields of view (3DGS clamping).
    pub tan_half_fov_x: F,
    pub tan_half_fov_y: F,
}

/// Converts an f64 to the kernel precision (always representable for f32/f64).
pub(crate) fn cast<F: Float>(v: f64) -> F {
    F::from(v).unwrap_or_else(F::nan)
}

impl<F: Float> CameraF<F> {
    /// Converts a scene camera.
    pub fn new(camera: &Camera) -> Self {
        let r = camera.rotation;
        let rot = [0, 1, 2].map(|i| {
            let row = r.row(i);
            [cast(row.x), cast(row.y), cast(row.z)]
        });
        let t = camera.translation;
        let c = camera.centre();
        Self {
            width: camera.width as usize,
            height: camera.height as usize,
            fx: cast(camera.fx),
            fy: cast(camera.fy),
            px: cast(camera.cx - 0.5),
            py: cast(camera.cy - 0.5),
            rot,
            trans: [cast(t.x), cast(t.y), cast(t.z)],
            centre: [cast(c.x), cast(c.y), cast(c.z)],
            tan_half_fov_x: cast(0.5 * f64::from(camera.width) / camera.fx),
            tan_half_fov_y: cast(0.5 * f64::from(camera.height) / camera.fy),
        }
    }

    /// `p_cam = R p_world + t`.
    pub fn camera_from_world(&self, p: [F; 3]) -> [F; 3] {
        let r = &self.rot;
        [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + self.trans[i])
    }

    /// `R^T v`: a camera-space vector (or gradient) expressed in world axes.
    pub fn world_from_camera_vector(&self, v: [F; 3]) -> [F; 3] {
        let r = &self.rot;
        [0, 1, 2].map(|j| r[0][j] * v[0] + r[1][j] * v[1] + r[2][j] * v[2])
    }

    /// `R v`: a world vector in camera axes.
    pub fn camera_from_world_vector(&self, v: [F; 3]) -> [F; 3] {
        let r = &self.rot;
        [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
    }

    /// Camera-space ray with z = 1 through the centre of pixel (column `i`, row `j`): the rays the
    /// plane depth uses, consistent with where the splats are evaluated.
    pub fn pixel_ray(&self, i: usize, j: usize) -> [F; 2] {
        let u = cast::<F>(i as f64);
        let v = cast::<F>(j as f64);
        [(u - self.px) / self.fx, (v - self.py) / self.fy]
    }
}
