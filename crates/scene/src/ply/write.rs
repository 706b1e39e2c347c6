//! PLY writing in any of the three encodings. Headers use the classic type names (`uchar`,
//! `float`), which every reader (MeshLab, Blender, Open3D, trimesh, plyfile, splat viewers)
//! accepts. ASCII floats are written in Rust's shortest round-trip form, so ascii is lossless too.

use super::types::{each_values, Column, Format, PlyData, PlyError, ScalarType, Values};
use std::io::Write;
use std::path::Path;

/// Encodes `data` in `format` and writes it to `path`.
pub fn write_ply(path: &Path, data: &PlyData, format: Format) -> Result<(), PlyError> {
    let bytes = encode_ply(data, format, path)?;
    std::fs::write(path, bytes).map_err(|source| PlyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Encodes `data` in `format`; `path` only names the destination in errors.
pub fn encode_ply(data: &PlyData, format: Format, path: &Path) -> Result<Vec<u8>, PlyError> {
    check(data, path)?;
    let mut out = Vec::new();
    write_header(&mut out, data, format);
    for e in &data.elements {
        for row in 0..e.count {
            for (i, p) in e.properties.iter().enumerate() {
                match &p.column {
                    Column::Scalar(v) => put(&mut out, v, row, format, i == 0),
                    Column::List {
                        count_type,
                        offsets,
                        values,
                    } => {
                        let (a, b) = (offsets[row], offsets[row + 1]);
                        let count = count_value(b - a, *count_type);
                        put(&mut out, &count, 0, format, i == 0);
                        for k in a..b {
                            put(&mut out, values, k, format, false);
                        }
                    }
                }
            }
            if format == Format::Ascii {
                out.push(b'\n');
            }
        }
    }
    Ok(out)
}

/// Checks that every column matches its element's count and that list offsets are valid and
/// fit their count type, so encoding can index freely.
fn check(data: &PlyData, path: &Path) -> Result<(), PlyError> {
    for e in &data.elements {
        for p in &e.properties {
            let bad = |reason: String| PlyError::BadValue {
                path: path.to_path_buf(),
                element: e.name.clone(),
                row: 0,
                property: p.name.clone(),
                reason,
            };
            if p.column.rows() != e.count {
                return Err(PlyError::Inconsistent {
                    path: path.to_path_buf(),
                    element: e.name.clone(),
                    property: p.name.clone(),
                    rows: p.column.rows(),
                    count: e.count,
                });
            }
            if let Column::List {
                count_type,
                offsets,
                values,
            } = &p.column
            {
                if !count_type.is_integer() {
                    return Err(bad("list count type must be an integer".into()));
                }
                let max_len: usize = match count_type {
                    ScalarType::I8 => 127,
                    ScalarType::U8 => 255,
                    ScalarType::I16 => 32_767,
                    ScalarType::U16 => 65_535,
                    _ => 2_147_483_647,
                };
                if offsets.first() != Some(&0) || offsets.last() != Some(&values.len()) {
                    return Err(bad("list offsets do not span the values".into()));
                }
                if offsets
                    .windows(2)
                    .any(|w| w[1] < w[0] || w[1] - w[0] > max_len)
                {
                    return Err(bad(format!(
                        "list offsets decrease or a list is longer than {max_len} (count type {})",
                        count_type.name()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// A one-value buffer holding list length `n` in type `t` (`n` fits: see [`check`]).
fn count_value(n: usize, t: ScalarType) -> Values {
    #[allow(clippy::cast_precision_loss)]
    let x = n as f64;
    let mut v = Values::with_capacity(t, 1);
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    match &mut v {
        Values::I8(b) => b.push(x as i8),
        Values::U8(b) => b.push(x as u8),
        Values::I16(b) => b.push(x as i16),
        Values::U16(b) => b.push(x as u16),
        Values::I32(b) => b.push(x as i32),
        Values::U32(b) => b.push(x as u32),
        Values::F32(b) => b.push(x as f32),
        Values::F64(b) => b.push(x),
    }
    v
}

fn write_header(out: &mut Vec<u8>, data: &PlyData, format: Format) {
    let mut h = format!("ply\nformat {} 1.0\n", format.name());
    for c in &data.comments {
        // A newline inside a comment would end the header line early.
        h.push_str(&format!("comment {}\n", c.replace(['\n', '\r'], " ")));
    }
    for e in &data.elements {
        h.push_str(&format!("element {} {}\n", e.name, e.count));
        for p in &e.properties {
            match &p.column {
                Column::Scalar(v) => {
                    h.push_str(&format!("property {} {}\n", v.scalar_type().name(), p.name));
                }
                Column::List {
                    count_type, values, ..
                } => h.push_str(&format!(
                    "property list {} {} {}\n",
                    count_type.name(),
                    values.scalar_type().name(),
                    p.name
                )),
            }
        }
    }
    h.push_str("end_header\n");
    out.extend_from_slice(h.as_bytes());
}

/// Appends value `i` of `v` (checked in range by [`check`]).
fn put(out: &mut Vec<u8>, v: &Values, i: usize, format: Format, first: bool) {
    match format {
        Format::BinaryLittleEndian => {
            each_values!(v, b => if let Some(x) = b.get(i) { out.extend_from_slice(&x.to_le_bytes()) })
        }
        Format::BinaryBigEndian => {
            each_values!(v, b => if let Some(x) = b.get(i) { out.extend_from_slice(&x.to_be_bytes()) })
        }
        Format::Ascii => {
            if !first {
                out.push(b' ');
            }
            each_values!(v, b => if let Some(x) = b.get(i) { let _ = write!(out, "{x}"); })
        }
    }
}
