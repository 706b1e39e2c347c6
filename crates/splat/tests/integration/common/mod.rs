//! Test helpers shared by the splat integration tests: a tiny `.npy` reader, the reference
//! fixture's cameras, and seeded random scenes.

use glam::{DMat4, DVec4};
use scene::Camera;
use std::path::Path;

/// Reads a little-endian float32 `.npy` array: (shape, values).
pub fn read_npy_f32(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).expect("npy readable");
    assert_eq!(
        &bytes[..6],
        b"\x93NUMPY",
        "{}: not an npy file",
        path.display()
    );
    let (header_len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )
    };
    let header = std::str::from_utf8(&bytes[start..start + header_len]).expect("ascii header");
    assert!(header.contains("'descr': '<f4'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    let shape_str = header
        .split("'shape': (")
        .nth(1)
        .expect("shape")
        .split(')')
        .next()
        .expect("shape");
    let shape: Vec<usize> = shape_str
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().expect("dim"))
        .collect();
    let data: Vec<f32> = bytes[start + header_len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>());
    (shape, data)
}

/// The fixture's cameras (Blender camera-to-world, centred principal point, square pixels).
pub fn fixture_cameras(dir: &Path) -> Vec<Camera> {
    let text = std::fs::read_to_string(dir.join("cameras.json")).expect("cameras.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let angle = v["camera_angle_x"].as_f64().expect("angle");
    let w = v["width"].as_u64().expect("width") as u32;
    let h = v["height"].as_u64().expect("height") as u32;
    let f = f64::from(w) / (2.0 * (0.5 * angle).tan());
    v["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .enumerate()
        .map(|(k, fr)| {
            let rows: Vec<Vec<f64>> = fr["transform_matrix"]
                .as_array()
                .expect("matrix")
                .iter()
                .map(|r| {
                    r.as_array()
                        .expect("row")
                        .iter()
                        .map(|x| x.as_f64().expect("num"))
                        .collect()
                })
                .collect();
            let col = |c: usize| DVec4::new(rows[0][c], rows[1][c], rows[2][c], rows[3][c]);
            let m = DMat4::from_cols(col(0), col(1), col(2), col(3));
            Camera::from_blender_camera_to_world(
                format!("view{k}"),
                w,
                h,
                f,
                f,
                f64::from(w) / 2.0,
                f64::from(h) / 2.0,
                m,
            )
            .expect("valid camera")
        })
        .collect()
}

/// Looks from `centre` at `target` with image y pointing along world -z-ish (OpenCV axes).
pub fn look_at(centre: glam::DVec3, target: glam::DVec3, w: u32, h: u32, f: f64) -> Camera {
    let z = (target - centre).normalize();
    let up = if z.z.abs() > 0.9 {
        glam::DVec3::Y
    } else {
        glam::DVec3::Z
    };
    let x = z.cross(-up).normalize();
    let y = z.cross(x);
    let rotation = glam::DMat3::from_cols(x, y, z).transpose();
    Camera::new(
        "c",
        w,
        h,
        f,
        f,
        f64::from(w) / 2.0,
        f64::from(h) / 2.0,
        rotation,
        -(rotation * centre),
    )
    .expect("valid camera")
}
