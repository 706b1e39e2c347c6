//! Wavefront OBJ: `v` (with the common `v x y z r g b` colour extension), `vt`, `vn`, `f` in the
//! `v`, `v/vt`, `v//vn`, `v/vt/vn` forms with positive or negative (relative) indices, polygons
//! fan-triangulated, per-corner UVs into `Mesh::corner_uvs`, and `mtllib` -> the first `map_Kd`
//! texture, resolved relative to the MTL file (itself relative to the OBJ). Other statements
//! (`o`, `g`, `s`, `usemtl`, `l`, ...) are ignored.
//!
//! Vertex normals are kept when every vertex gets one from some face corner (OBJ normals are per
//! corner; `Mesh` normals are per vertex). When the OBJ names no texture, a `<stem>_texture.png`
//! beside it is used if present (the shared `spot.obj` ships its texture that way).

use super::{check_finite, MeshIoError};
use crate::Mesh;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Reads an OBJ mesh.
pub fn read_mesh_obj(path: &Path) -> Result<Mesh, MeshIoError> {
    let io = |source| MeshIoError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let text = String::from_utf8_lossy(&bytes);
    let mut mesh = parse_obj(&text, path)?;
    mesh.texture = match &mesh.texture {
        Some(mtl) => texture_from_mtl(mtl),
        None => None,
    }
    .or_else(|| {
        let stem = path.file_stem()?.to_string_lossy();
        let candidate = path.with_file_name(format!("{stem}_texture.png"));
        candidate.is_file().then_some(candidate)
    });
    Ok(mesh)
}

/// The first `map_Kd` of an MTL file, resolved relative to it. A missing or unreadable MTL only
/// warns: the geometry is still usable.
fn texture_from_mtl(mtl: &Path) -> Option<PathBuf> {
    let text = match std::fs::read(mtl) {
        Ok(b) => String::from_utf8_lossy(&b).into_owned(),
        Err(e) => {
            tracing::warn!("{}: cannot read material library: {e}", mtl.display());
            return None;
        }
    };
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| l.split_whitespace().next() == Some("map_Kd"))?;
    // Options (`-s 1 1 1`, `-bm 0.5`) come before the file name, which is the last token.
    let name = line.split_whitespace().last().filter(|n| *n != "map_Kd")?;
    Some(mtl.parent().unwrap_or(Path::new("")).join(name))
}

/// Resolves a 1-based (or negative, relative) OBJ index against `count` items.
fn resolve(token: &str, count: usize) -> Result<usize, String> {
    let i: i64 = token
        .parse()
        .map_err(|_| format!("'{token}' is not an index"))?;
    let n = i64::try_from(count).unwrap_or(i64::MAX);
    let zero_based = if i > 0 { i - 1 } else { n + i };
    if i == 0 || zero_based < 0 || zero_based >= n {
        return Err(format!("index {i} out of range ({count} defined so far)"));
    }
    usize::try_from(zero_based).map_err(|_| format!("index {i} out of range"))
}

fn parse_floats<const N: usize>(
    words: &[&str],
    line: usize,
    path: &Path,
) -> Result<[f32; N], MeshIoError> {
    let mut out = [0.0f32; N];
    for (k, o) in out.iter_mut().enumerate() {
        let w = words.get(k).ok_or_else(|| MeshIoError::Obj {
            path: path.to_path_buf(),
            line,
            reason: format!("expected {N} numbers"),
        })?;
        *o = w.parse().map_err(|_| MeshIoError::Obj {
            path: path.to_path_buf(),
            line,
            reason: format!("'{w}' is not a number"),
        })?;
    }
    Ok(out)
}

/// Parses OBJ text; `Mesh::texture` is set to the `mtllib` path (resolved), not yet the image.
fn parse_obj(text: &str, path: &Path) -> Result<Mesh, MeshIoError> {
    let mut positions = Vec::new();
    let mut vertex_colours = Vec::new();
    let mut uvs: Vec<[f32; 2]> = Vec::new();
    let mut obj_normals: Vec<[f32; 3]> = Vec::new();
    let mut triangles = Vec::new();
    let mut corner_uvs: Vec<[[f32; 2]; 3]> = Vec::new();
    let mut any_uv = false;
    let mut normal_of: Vec<Option<[f32; 3]>> = Vec::new();
    let mut mtllib = None;
    let mut corners: Vec<(u32, Option<usize>)> = Vec::new();
    for (line_index, raw) in text.lines().enumerate() {
        let line = line_index + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        let words: Vec<&str> = content.split_whitespace().collect();
        let Some((&keyword, args)) = words.split_first() else {
            continue;
        };
        match keyword {
            "v" => {
                let p = parse_floats::<3>(args, line, path)?;
                positions.push(p);
                if args.len() >= 6 {
                    vertex_colours.push(parse_floats::<3>(&args[3..], line, path)?);
                }
                normal_of.push(None);
            }
            "vt" => {
                let t = parse_floats::<2>(args, line, path)
                    .or_else(|_| parse_floats::<1>(args, line, path).map(|[u]| [u, 0.0]))?;
                uvs.push(t);
            }
            "vn" => obj_normals.push(parse_floats::<3>(args, line, path)?),
            "f" => {
                let bad = |reason: String| MeshIoError::Obj {
                    path: path.to_path_buf(),
                    line,
                    reason,
                };
                if args.len() < 3 {
                    return Err(bad(format!(
                        "face with {} corners (at least 3 needed)",
                        args.len()
                    )));
                }
                corners.clear();
                for corner in args {
                    let mut parts = corner.split('/');
                    let v = resolve(parts.next().unwrap_or(""), positions.len()).map_err(&bad)?;
                    let t = match parts.next() {
                        Some("") | None => None,
                        Some(t) => Some(resolve(t, uvs.len()).map_err(&bad)?),
                    };
                    if let Some(n) = parts.next().filter(|n| !n.is_empty()) {
                        let n = resolve(n, obj_normals.len()).map_err(&bad)?;
                        normal_of[v] = obj_normals.get(n).copied();
                    }
                    let v = u32::try_from(v).map_err(|_| bad("too many vertices".into()))?;
                    corners.push((v, t));
                }
                let uv = |t: Option<usize>| t.and_then(|t| uvs.get(t).copied()).unwrap_or([0.0; 2]);
                any_uv |= corners.iter().any(|c| c.1.is_some());
                for k in 1..corners.len() - 1 {
                    let (a, b, c) = (corners[0], corners[k], corners[k + 1]);
                    triangles.push([a.0, b.0, c.0]);
                    corner_uvs.push([uv(a.1), uv(b.1), uv(c.1)]);
                }
            }
            "mtllib" => {
                let name = content.get("mtllib".len()..).unwrap_or("").trim();
                if !name.is_empty() {
                    mtllib = Some(path.parent().unwrap_or(Path::new("")).join(name));
                }
            }
            _ => {}
        }
    }
    check_finite(path, &positions)?;
    let normals = normal_of.iter().copied().collect::<Option<Vec<_>>>();
    let normals = normals.filter(|n| !n.is_empty());
    let colors = (vertex_colours.len() == positions.len() && !positions.is_empty())
        .then_some(vertex_colours);
    Ok(Mesh {
        positions,
        triangles,
        normals,
        colors,
        corner_uvs: any_uv.then_some(corner_uvs),
        texture: mtllib,
    })
}

/// Writes OBJ: `v` (with colours as `v x y z r g b` when present), `vn`, one `vt` per face
/// corner when the mesh has UVs, and `f` with matching indices. A mesh with a texture also gets
/// `NAME.mtl` beside the OBJ with `map_Kd` pointing at it.
pub fn write_mesh_obj(path: &Path, mesh: &Mesh) -> Result<(), MeshIoError> {
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| MeshIoError::Io { path: p, source }
    };
    let nv = mesh.positions.len();
    let normals = mesh.normals.as_ref().filter(|n| n.len() == nv);
    let colours = mesh.colors.as_ref().filter(|c| c.len() == nv);
    let uvs = mesh
        .corner_uvs
        .as_ref()
        .filter(|u| u.len() == mesh.triangles.len());
    let mut out = Vec::with_capacity(40 * (nv + mesh.triangles.len()));
    let w = &mut out;
    let _ = writeln!(w, "# written by toposurfel");
    if let Some(texture) = &mesh.texture {
        let mtl = path.with_extension("mtl");
        let name = mtl
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let absolute = std::path::absolute(texture).unwrap_or_else(|_| texture.clone());
        let text = format!(
            "newmtl material0\nKd 1 1 1\nmap_Kd {}\n",
            absolute.display()
        );
        std::fs::write(&mtl, text).map_err(io(&mtl))?;
        let _ = writeln!(w, "mtllib {name}\nusemtl material0");
    }
    for (i, p) in mesh.positions.iter().enumerate() {
        match colours {
            Some(c) => {
                let c = c[i];
                let _ = writeln!(w, "v {} {} {} {} {} {}", p[0], p[1], p[2], c[0], c[1], c[2]);
            }
            None => {
                let _ = writeln!(w, "v {} {} {}", p[0], p[1], p[2]);
            }
        }
    }
    for n in normals.into_iter().flatten() {
        let _ = writeln!(w, "vn {} {} {}", n[0], n[1], n[2]);
    }
    for t in uvs.into_iter().flatten().flatten() {
        let _ = writeln!(w, "vt {} {}", t[0], t[1]);
    }
    for (f, tri) in mesh.triangles.iter().enumerate() {
        let _ = write!(w, "f");
        for (k, &v) in tri.iter().enumerate() {
            let v = v + 1;
            let t = 3 * f + k + 1;
            let _ = match (uvs.is_some(), normals.is_some()) {
                (true, true) => write!(w, " {v}/{t}/{v}"),
                (true, false) => write!(w, " {v}/{t}"),
                (false, true) => write!(w, " {v}//{v}"),
                (false, false) => write!(w, " {v}"),
            };
        }
        let _ = writeln!(w);
    }
    std::fs::write(path, out).map_err(io(path))
}
