// The camera uniform of the projection forward and backward (filled by `project::camera_params`);
// the host prepends this file to both shaders.

struct Camera {
    // camera_from_world rotation rows (xyz), translation, centre in world coordinates.
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    trans: vec4<f32>,
    centre: vec4<f32>,
    fx: f32,
    fy: f32,
    px: f32,
    py: f32,
    tan_x: f32,
    tan_y: f32,
    near: f32,
    // Screen-space dilation of the 2D covariance, px^2 (RenderSettings::dilation).
    dilation: f32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    count: u32,
    degree: u32,
    // 1: scale opacities by sqrt(det(cov) / det(cov + dilation I))
    // (RenderSettings::opacity_compensation).
    compensate: u32,
}
