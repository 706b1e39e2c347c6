//! The textured mesh as files a user can open (Blender, MeshLab, trimesh, three.js):
//! `mesh.obj` (`v`, one `vt` per atlas UV vertex, `f v/vt`), `mesh.mtl` (one material whose
//! `map_Kd` is `texture.png`, by a relative name so the folder can be moved) and `texture.png`
//! (8-bit RGB). OBJ's `vt` has v up with the image's first row at v = 1, so a texel coordinate
//! `(x, y)` (y down) is written as `(x / size, 1 - y / size)`. The material is unlit-friendly:
//! `Kd 1 1 1`, no specular, because the texture already holds the observed (shaded) colour.

use crate::atlas::Atlas;
use crate::fetch::Texture;
use crate::TextureError;
use std::fmt::Write as _;
use std::path::Path;

/// File names inside the output folder.
pub const OBJ_NAME: &str = "mesh.obj";
pub const MTL_NAME: &str = "mesh.mtl";
pub const PNG_NAME: &str = "texture.png";

fn write(path: &Path, bytes: &[u8]) -> Result<(), TextureError> {
    std::fs::write(path, bytes).map_err(|e| TextureError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// Writes an 8-bit RGB PNG of `texture`.
pub fn write_texture_png(path: &Path, texture: &Texture) -> Result<(), TextureError> {
    image::save_buffer(
        path,
        &texture.to_8bit(),
        texture.size,
        texture.size,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| TextureError::Write {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The OBJ text of a mesh with an atlas (see the module docs).
pub fn obj_text(positions: &[[f32; 3]], atlas: &Atlas) -> String {
    let size = atlas.size as f32;
    let mut s =
        String::with_capacity(32 * (positions.len() + atlas.uv.len() + atlas.face_uv.len()));
    let _ = writeln!(s, "# written by toposurfel texture");
    let _ = writeln!(s, "mtllib {MTL_NAME}");
    for p in positions {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    for uv in &atlas.uv {
        let _ = writeln!(s, "vt {} {}", uv[0] / size, 1.0 - uv[1] / size);
    }
    let _ = writeln!(s, "usemtl material0");
    for face in &atlas.face_uv {
        let _ = write!(s, "f");
        for &k in face {
            let v = atlas.position_from_uv[k as usize] + 1;
            let _ = write!(s, " {v}/{}", k + 1);
        }
        let _ = writeln!(s);
    }
    s
}

/// Writes `dir/mesh.obj`, `dir/mesh.mtl` and `dir/texture.png` (the folder must exist).
pub fn write_textured_mesh(
    dir: &Path,
    positions: &[[f32; 3]],
    atlas: &Atlas,
    texture: &Texture,
) -> Result<(), TextureError> {
    let _span = tracing::trace_span!("write_textured_mesh").entered();
    write(&dir.join(OBJ_NAME), obj_text(positions, atlas).as_bytes())?;
    let mtl = format!(
        "# written by toposurfel texture\nnewmtl material0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\n\
         d 1\nillum 1\nmap_Kd {PNG_NAME}\n"
    );
    write(&dir.join(MTL_NAME), mtl.as_bytes())?;
    write_texture_png(&dir.join(PNG_NAME), texture)
}
