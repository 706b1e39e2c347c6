//! Files of a synthesised scene: Blender/NeRF-synthetic JSON and RGBA PNGs, float32 `.npy` depth
//! maps, and a COLMAP text model (PINHOLE camera, poses, surface points) with RGB images
//! composited over white (COLMAP images have no alpha).

use crate::error::EvalError;
use glam::{DMat3, DQuat};
use scene::Camera;
use std::fmt::Write as _;
use std::path::Path;

fn io_err(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::File {
        path: path.to_path_buf(),
        reason: format!("cannot write: {e}"),
    }
}

/// Creates `path`'s parent folders and writes `bytes`.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    std::fs::write(path, bytes).map_err(|e| io_err(path, e))
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Writes an RGBA image (straight alpha) as an 8-bit PNG.
pub fn write_rgba_png(path: &Path, w: u32, h: u32, rgba: &[f32]) -> Result<(), EvalError> {
    let bytes: Vec<u8> = rgba.iter().map(|&v| to_u8(v)).collect();
    let img =
        image::RgbaImage::from_raw(w, h, bytes).ok_or_else(|| io_err(path, "bad image size"))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    img.save(path).map_err(|e| io_err(path, e))
}

/// Writes the RGBA image composited over white as an 8-bit RGB PNG.
pub fn write_rgb_over_white_png(
    path: &Path,
    w: u32,
    h: u32,
    rgba: &[f32],
) -> Result<(), EvalError> {
    let bytes: Vec<u8> = rgba
        .chunks_exact(4)
        .flat_map(|p| {
            let a = p[3];
            [0, 1, 2].map(|k| to_u8(p[k] * a + (1.0 - a)))
        })
        .collect();
    let img =
        image::RgbImage::from_raw(w, h, bytes).ok_or_else(|| io_err(path, "bad image size"))?;
    img.save(path).map_err(|e| io_err(path, e))
}

/// A little-endian float32 `.npy` (format 1.0) of shape (h, w).
pub fn npy_f32(h: usize, w: usize, data: &[f32]) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({h}, {w}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Camera-to-world in Blender/OpenGL axes (x right, y up, z backward), row-major.
pub fn blender_transform(camera: &Camera) -> [[f64; 4]; 4] {
    let r_wc = camera.rotation.transpose();
    let flip = DMat3::from_diagonal(glam::DVec3::new(1.0, -1.0, -1.0));
    let m = r_wc * flip;
    let c = camera.centre();
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().take(3).enumerate() {
        *row = [m.col(0)[i], m.col(1)[i], m.col(2)[i], c[i]];
    }
    out[3] = [0.0, 0.0, 0.0, 1.0];
    out
}

/// `transforms_{split}.json` for cameras named like `r_0`, images under `./{split}/`.
pub fn transforms_json(split: &str, cameras: &[Camera], fov_x: f64) -> String {
    let frames: Vec<serde_json::Value> = cameras
        .iter()
        .map(|c| {
            serde_json::json!({
                "file_path": format!("./{split}/{}", c.name),
                "transform_matrix": blender_transform(c),
            })
        })
        .collect();
    let doc = serde_json::json!({ "camera_angle_x": fov_x, "frames": frames });
    serde_json::to_string_pretty(&doc).unwrap_or_default()
}

/// COLMAP `cameras.txt` with one shared PINHOLE camera (same intrinsics convention as ours).
pub fn colmap_cameras_txt(camera: &Camera) -> String {
    format!(
        "# Camera list with one line of data per camera:\n\
         #   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n\
         # Number of cameras: 1\n\
         1 PINHOLE {} {} {} {} {} {}\n",
        camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy
    )
}

/// COLMAP `images.txt`: world-to-camera qvec (w, x, y, z) and tvec per image, no 2D points.
pub fn colmap_images_txt(cameras: &[Camera]) -> String {
    let mut s = String::from(
        "# Image list with two lines of data per image:\n\
         #   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
         #   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    );
    let _ = writeln!(s, "# Number of images: {}", cameras.len());
    for (i, c) in cameras.iter().enumerate() {
        let mut q = DQuat::from_mat3(&c.rotation).normalize();
        if q.w < 0.0 {
            q = -q;
        }
        let t = c.translation;
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {} 1 {}.png\n",
            i + 1,
            q.w,
            q.x,
            q.y,
            q.z,
            t.x,
            t.y,
            t.z,
            c.name
        );
    }
    s
}

/// COLMAP `points3D.txt` with empty tracks.
pub fn colmap_points_txt(points: &[[f64; 3]], colors: &[[f64; 3]]) -> String {
    let mut s = String::from(
        "# 3D point list with one line of data per point:\n\
         #   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
    );
    let _ = writeln!(s, "# Number of points: {}", points.len());
    for (i, (p, c)) in points.iter().zip(colors).enumerate() {
        let [r, g, b] = c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        let _ = writeln!(s, "{} {} {} {} {r} {g} {b} 0", i + 1, p[0], p[1], p[2]);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_data_follows() {
        let bytes = npy_f32(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + hlen]).expect("ascii");
        assert!(header.contains("'shape': (2, 3)") && header.ends_with('\n'));
        assert_eq!(bytes.len(), 10 + hlen + 24);
        assert_eq!(&bytes[10 + hlen..10 + hlen + 4], &1.0f32.to_le_bytes());
    }
}
