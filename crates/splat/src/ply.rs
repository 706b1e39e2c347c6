//! Surfel PLY files in the 3DGS convention, so outputs open in the usual splat viewers and in
//! Python's plyfile: one `vertex` element of float32 properties
//! `x y z nx ny nz f_dc_0..2 f_rest_0..44 opacity scale_0..2 rot_0..3`, binary little-endian.
//!
//! Values are stored pre-activation, exactly as [`Surfels`] holds them (opacity logit, log
//! scales, unnormalised quaternion w x y z as `rot_0..3`), so a write/read round trip is lossless.
//! `f_rest` is channel-major: `f_rest[c * 15 + k]` is coefficient `k + 1` of channel `c`. Files of
//! lower SH degree (fewer `f_rest`, `3 * m` with m = 0, 3 or 8) are read by zero-filling the
//! missing coefficients; `nx ny nz` are written as zeros (3DGS does the same) and ignored on read.

use crate::surfels::{Surfels, SH_COEFFS};
use scene::ply::{read_ply, write_ply, Element, Format, PlyData, PlyError, Values};
use std::path::{Path, PathBuf};

/// Why a surfel PLY cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum SurfelPlyError {
    #[error(transparent)]
    Ply(#[from] PlyError),
    #[error("{}: {count} f_rest properties; a 3DGS file has 0, 9, 24 or 45 (3 channels x 0, 3, 8 or 15 coefficients)", path.display())]
    BadRestCount { path: PathBuf, count: usize },
}

const REST: usize = SH_COEFFS - 1;

/// Reads surfels from a 3DGS-convention PLY (any encoding; any property types and order).
pub fn read_surfels(path: &Path) -> Result<Surfels, SurfelPlyError> {
    surfels_from_ply(&read_ply(path)?)
}

/// Converts decoded PLY data (element `vertex`) to surfels.
pub fn surfels_from_ply(data: &PlyData) -> Result<Surfels, SurfelPlyError> {
    let path = &data.source;
    let v = data.require_element("vertex")?;
    let col = |name: &str| data.column_f32("vertex", name);
    let cols = |prefix: &str, n: usize| -> Result<Vec<Vec<f32>>, PlyError> {
        (0..n).map(|i| col(&format!("{prefix}{i}"))).collect()
    };
    let pos = [col("x")?, col("y")?, col("z")?];
    let dc = cols("f_dc_", 3)?;
    let opacity = col("opacity")?;
    let scale = cols("scale_", 3)?;
    let rot = cols("rot_", 4)?;
    let rest_count = (0..).take_while(|i| v.has(&format!("f_rest_{i}"))).count();
    if !matches!(rest_count, 0 | 9 | 24 | 45) {
        return Err(SurfelPlyError::BadRestCount {
            path: path.clone(),
            count: rest_count,
        });
    }
    let per_channel = rest_count / 3;
    let rest = cols("f_rest_", rest_count)?;

    let n = v.count;
    let mut s = Surfels {
        means: Vec::with_capacity(n),
        rotations: Vec::with_capacity(n),
        log_scales: Vec::with_capacity(n),
        opacity_logits: opacity,
        sh: vec![[0.0; 3]; n * SH_COEFFS],
    };
    for i in 0..n {
        s.means.push([pos[0][i], pos[1][i], pos[2][i]]);
        s.rotations
            .push([rot[0][i], rot[1][i], rot[2][i], rot[3][i]]);
        s.log_scales.push([scale[0][i], scale[1][i], scale[2][i]]);
        let sh = &mut s.sh[i * SH_COEFFS..(i + 1) * SH_COEFFS];
        sh[0] = [dc[0][i], dc[1][i], dc[2][i]];
        for c in 0..3 {
            for k in 0..per_channel {
                sh[k + 1][c] = rest[c * per_channel + k][i];
            }
        }
    }
    Ok(s)
}

/// Builds the 3DGS-convention PLY data for `surfels` (degree 3, 62 float properties).
pub fn surfels_to_ply(surfels: &Surfels) -> PlyData {
    let n = surfels.count();
    let mut columns: Vec<(String, Vec<f32>)> = Vec::with_capacity(62);
    let mut add = |name: String, f: &dyn Fn(usize) -> f32| {
        columns.push((name, (0..n).map(f).collect()));
    };
    let sh = |i: usize, k: usize, c: usize| surfels.sh.get(i * SH_COEFFS + k).map_or(0.0, |v| v[c]);
    for (a, name) in ["x", "y", "z"].into_iter().enumerate() {
        add(name.into(), &|i| surfels.means[i][a]);
    }
    for name in ["nx", "ny", "nz"] {
        add(name.into(), &|_| 0.0);
    }
    for c in 0..3 {
        add(format!("f_dc_{c}"), &|i| sh(i, 0, c));
    }
    for c in 0..3 {
        for k in 0..REST {
            add(format!("f_rest_{}", c * REST + k), &|i| sh(i, k + 1, c));
        }
    }
    add("opacity".into(), &|i| {
        surfels.opacity_logits.get(i).copied().unwrap_or(0.0)
    });
    for a in 0..3 {
        add(format!("scale_{a}"), &|i| {
            surfels.log_scales.get(i).map_or(0.0, |s| s[a])
        });
    }
    for a in 0..4 {
        add(format!("rot_{a}"), &|i| {
            surfels.rotations.get(i).map_or(0.0, |r| r[a])
        });
    }
    let element = columns
        .into_iter()
        .fold(Element::new("vertex"), |e, (name, v)| {
            e.with_scalar(name, Values::F32(v))
        });
    let mut data = PlyData::new();
    data.elements.push(element);
    data
}

/// Writes surfels as binary little-endian float32 PLY in the 3DGS convention.
pub fn write_surfels(path: &Path, surfels: &Surfels) -> Result<(), PlyError> {
    write_ply(path, &surfels_to_ply(surfels), Format::BinaryLittleEndian)
}

#[cfg(test)]
mod tests {
    use super::*;
    use scene::ply::{encode_ply, parse_ply};
    use scene::test_data::data_path;

    fn random_surfels(n: usize) -> Surfels {
        let mut seed = 12345u32;
        let mut r = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
        };
        let mut s = Surfels::default();
        for _ in 0..n {
            let mut sh = [[0.0; 3]; SH_COEFFS];
            for c in &mut sh {
                *c = [r(), r(), r()];
            }
            s.push(
                [r(), r(), r()],
                [r(), r(), r(), r()],
                [r(), r(), r()],
                r(),
                &sh,
            );
        }
        s
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let s = random_surfels(50);
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("p.ply");
        write_surfels(&path, &s).expect("writes");
        let back = read_surfels(&path).expect("reads");
        assert_eq!(back, s);
        // The header is the 3DGS one, in its order.
        let bytes = std::fs::read(&path).expect("bytes");
        let text = String::from_utf8_lossy(&bytes[..2000]);
        assert!(text.starts_with(
            "ply\nformat binary_little_endian 1.0\nelement vertex 50\nproperty float x\n"
        ));
        let order: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("property float "))
            .collect();
        assert_eq!(order.len(), 62);
        assert_eq!(&order[6..10], &["f_dc_0", "f_dc_1", "f_dc_2", "f_rest_0"]);
        assert_eq!(
            &order[54..],
            &["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
        );
        assert_eq!(
            bytes.len() - text.find("end_header\n").expect("end") - 11,
            50 * 62 * 4
        );
    }

    #[test]
    fn f_rest_is_channel_major() {
        let mut s = random_surfels(1);
        s.sh[5] = [10.0, 20.0, 30.0]; // coefficient 5, channels r g b
        let d = surfels_to_ply(&s);
        assert_eq!(d.column_f32("vertex", "f_rest_4").expect("r"), vec![10.0]);
        assert_eq!(d.column_f32("vertex", "f_rest_19").expect("g"), vec![20.0]);
        assert_eq!(d.column_f32("vertex", "f_rest_34").expect("b"), vec![30.0]);
    }

    #[test]
    fn lower_degree_files_are_zero_filled() {
        let s = random_surfels(3);
        let mut d = surfels_to_ply(&s);
        // Degree 1: keep f_rest_{c*15 + k} for k < 3 renumbered to c*3 + k.
        let e = &mut d.elements[0];
        let mut props = Vec::new();
        for p in e.properties.drain(..) {
            match p
                .name
                .strip_prefix("f_rest_")
                .and_then(|i| i.parse::<usize>().ok())
            {
                Some(i) if i % 15 < 3 => props.push(scene::ply::Property {
                    name: format!("f_rest_{}", (i / 15) * 3 + i % 15),
                    column: p.column,
                }),
                Some(_) => {}
                None => props.push(p),
            }
        }
        e.properties = props;
        let bytes = encode_ply(&d, Format::Ascii, Path::new("d1.ply")).expect("encodes");
        let back = surfels_from_ply(&parse_ply(&bytes, Path::new("d1.ply")).expect("parses"))
            .expect("reads");
        for i in 0..3 {
            for k in 0..SH_COEFFS {
                let want = if k < 4 { s.sh[i * 16 + k] } else { [0.0; 3] };
                assert_eq!(back.sh[i * 16 + k], want, "surfel {i} coefficient {k}");
            }
        }
        // 10 f_rest is not a valid count.
        d.elements[0].properties.retain(|p| p.name != "f_rest_8");
        let bytes = encode_ply(&d, Format::Ascii, Path::new("bad.ply")).expect("encodes");
        let e = surfels_from_ply(&parse_ply(&bytes, Path::new("bad.ply")).expect("parses"))
            .expect_err("bad count");
        assert!(
            e.to_string().contains("bad.ply") && e.to_string().contains("8 f_rest"),
            "{e}"
        );
    }

    #[test]
    fn missing_property_is_named() {
        let mut d = surfels_to_ply(&random_surfels(2));
        d.elements[0].properties.retain(|p| p.name != "opacity");
        d.source = PathBuf::from("no_opacity.ply");
        let e = surfels_from_ply(&d).expect_err("missing");
        assert!(e.to_string().contains("opacity") && e.to_string().contains("no_opacity.ply"));
    }

    #[test]
    fn reads_shared_reference_splats() {
        let Some(path) = data_path(
            "reads_shared_reference_splats",
            "reference_fixtures/render/splats.ply",
        ) else {
            return;
        };
        let s = read_surfels(&path).expect("reads");
        assert_eq!(s.count(), 600);
        assert!(s.is_consistent());
        // Inside the unit sphere, with real SH rest coefficients.
        assert!(s
            .means
            .iter()
            .all(|m| m.iter().map(|x| x * x).sum::<f32>() <= 1.0 + 1e-5));
        assert!(s
            .sh
            .iter()
            .enumerate()
            .any(|(i, c)| i % 16 == 15 && c[2] != 0.0));
        // Writing and reading again changes nothing.
        let dir = tempfile::tempdir().expect("tempdir");
        let out = dir.path().join("again.ply");
        write_surfels(&out, &s).expect("writes");
        assert_eq!(read_surfels(&out).expect("reads"), s);
    }
}
