//! COLMAP's binary model files (`cameras.bin`, `images.bin`, `points3D.bin`), little-endian, as
//! `colmap/scene/reconstruction_io.cc` writes them, plus a writer for the same layout (tests and
//! synthetic scenes).
//!
//! Reading never trusts a count: before reserving memory for N records the reader checks that the
//! rest of the file can hold N records of the smallest possible size, so a corrupt count is an
//! error naming it instead of an allocation failure.

use super::{
    param_count, ColmapCamera, ColmapImage, ColmapModel, ColmapPoint, Observation, MODELS,
};
use crate::error::SceneError;
use std::path::Path;

/// A little-endian reader over a whole file that reports truncation with the file and offset.
struct Reader<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], SceneError> {
        match self.bytes.get(self.pos..self.pos.saturating_add(n)) {
            Some(s) => {
                self.pos += n;
                Ok(s)
            }
            _ => Err(SceneError::Truncated {
                path: self.path.to_path_buf(),
                what: what.to_string(),
                offset: self.pos,
                needed: n,
                len: self.bytes.len(),
            }),
        }
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], SceneError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn u64(&mut self, what: &str) -> Result<u64, SceneError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn i64(&mut self, what: &str) -> Result<i64, SceneError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }

    fn u32(&mut self, what: &str) -> Result<u32, SceneError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn f64(&mut self, what: &str) -> Result<f64, SceneError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    fn u8(&mut self, what: &str) -> Result<u8, SceneError> {
        Ok(self.array::<1>(what)?[0])
    }

    /// A count of records of at least `min_size` bytes each, checked against the bytes left.
    fn count(&mut self, what: &str, min_size: usize) -> Result<usize, SceneError> {
        let n = self.u64(&format!("number of {what}"))?;
        let left = (self.bytes.len() - self.pos) as u128;
        let needed = u128::from(n) * min_size as u128;
        if needed > left {
            // Either the file is cut short or the count is corrupt: say both numbers.
            return Err(SceneError::Truncated {
                path: self.path.to_path_buf(),
                what: format!("{n} {what} (at least {min_size} bytes each)"),
                offset: self.pos,
                needed: usize::try_from(needed).unwrap_or(usize::MAX),
                len: self.bytes.len(),
            });
        }
        // Fits in usize: it is at most the file length.
        Ok(n as usize)
    }

    /// A NUL-terminated UTF-8 string.
    fn cstring(&mut self, what: &str) -> Result<String, SceneError> {
        let rest = self.bytes.get(self.pos..).unwrap_or_default();
        let end = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or_else(|| SceneError::Truncated {
                path: self.path.to_path_buf(),
                what: format!("{what} (no terminating NUL)"),
                offset: self.pos,
                needed: rest.len() + 1,
                len: self.bytes.len(),
            })?;
        let s = String::from_utf8(rest[..end].to_vec()).map_err(|_| {
            SceneError::corrupt(
                self.path,
                format!("{what} at offset {} is not UTF-8", self.pos),
            )
        })?;
        self.pos += end + 1;
        Ok(s)
    }

    fn finish(&self) -> Result<(), SceneError> {
        if self.pos == self.bytes.len() {
            Ok(())
        } else {
            Err(SceneError::corrupt(
                self.path,
                format!(
                    "{} unexpected bytes after the last record (offset {})",
                    self.bytes.len() - self.pos,
                    self.pos
                ),
            ))
        }
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>, SceneError> {
    std::fs::read(path).map_err(|e| SceneError::io(path, e))
}

/// Reads `cameras.bin`.
pub fn read_cameras(path: &Path) -> Result<Vec<ColmapCamera>, SceneError> {
    parse_cameras(path, &read_file(path)?)
}

/// Reads `images.bin`.
pub fn read_images(path: &Path) -> Result<Vec<ColmapImage>, SceneError> {
    parse_images(path, &read_file(path)?)
}

/// Reads `points3D.bin`.
pub fn read_points3d(path: &Path) -> Result<Vec<ColmapPoint>, SceneError> {
    parse_points3d(path, &read_file(path)?)
}

fn dimension(r: &mut Reader, what: &str, camera: u32) -> Result<u32, SceneError> {
    let v = r.u64(what)?;
    u32::try_from(v).map_err(|_| {
        SceneError::corrupt(
            r.path,
            format!("camera {camera}: {what} {v} is out of range"),
        )
    })
}

/// Parses the bytes of `cameras.bin`; `path` is only used in errors.
pub fn parse_cameras(path: &Path, bytes: &[u8]) -> Result<Vec<ColmapCamera>, SceneError> {
    let mut r = Reader {
        path,
        bytes,
        pos: 0,
    };
    // id, model, width, height and at least 3 parameters.
    let n = r.count("cameras", 4 + 4 + 8 + 8 + 3 * 8)?;
    let mut cameras = Vec::with_capacity(n);
    for i in 0..n {
        let id = r.u32(&format!("camera {i} id"))?;
        let model_id = r.u32(&format!("camera {id} model"))?;
        let (model, count) = MODELS.get(model_id as usize).copied().ok_or_else(|| {
            SceneError::UnsupportedCameraModel {
                path: path.to_path_buf(),
                model: format!("with unknown id {model_id} (camera {id})"),
            }
        })?;
        let width = dimension(&mut r, "width", id)?;
        let height = dimension(&mut r, "height", id)?;
        let params = (0..count)
            .map(|k| r.f64(&format!("camera {id} parameter {k}")))
            .collect::<Result<Vec<_>, _>>()?;
        cameras.push(ColmapCamera {
            id,
            model: model.to_string(),
            width,
            height,
            params,
        });
    }
    r.finish()?;
    Ok(cameras)
}

/// Parses the bytes of `images.bin`.
pub fn parse_images(path: &Path, bytes: &[u8]) -> Result<Vec<ColmapImage>, SceneError> {
    let mut r = Reader {
        path,
        bytes,
        pos: 0,
    };
    // id, 7 doubles, camera id, an empty name's NUL, the observation count.
    let n = r.count("images", 4 + 7 * 8 + 4 + 1 + 8)?;
    let mut images = Vec::with_capacity(n);
    for i in 0..n {
        let id = r.u32(&format!("image {i} id"))?;
        let mut pose = [0.0; 7];
        for (k, v) in pose.iter_mut().enumerate() {
            *v = r.f64(&format!("image {id} pose value {k}"))?;
        }
        let camera_id = r.u32(&format!("image {id} camera id"))?;
        let name = r.cstring(&format!("image {id} name"))?;
        let m = r.count(&format!("observations of image {id}"), 8 + 8 + 8)?;
        let mut observations = Vec::with_capacity(m);
        for _ in 0..m {
            let x = r.f64("observation x")?;
            let y = r.f64("observation y")?;
            let p = r.i64("observation point id")?;
            observations.push(Observation {
                xy: [x, y],
                point3d_id: u64::try_from(p).ok(),
            });
        }
        images.push(ColmapImage {
            id,
            qvec: [pose[0], pose[1], pose[2], pose[3]],
            tvec: [pose[4], pose[5], pose[6]],
            camera_id,
            name,
            observations,
        });
    }
    r.finish()?;
    Ok(images)
}

/// Parses the bytes of `points3D.bin`.
pub fn parse_points3d(path: &Path, bytes: &[u8]) -> Result<Vec<ColmapPoint>, SceneError> {
    let mut r = Reader {
        path,
        bytes,
        pos: 0,
    };
    // id, xyz, rgb, error, track length.
    let n = r.count("points", 8 + 24 + 3 + 8 + 8)?;
    let mut points = Vec::with_capacity(n);
    for i in 0..n {
        let id = r.u64(&format!("point {i} id"))?;
        let xyz = [r.f64("point x")?, r.f64("point y")?, r.f64("point z")?];
        let rgb = [
            r.u8("point red")?,
            r.u8("point green")?,
            r.u8("point blue")?,
        ];
        let error = r.f64("point error")?;
        let m = r.count(&format!("track entries of point {id}"), 8)?;
        let mut track = Vec::with_capacity(m);
        for _ in 0..m {
            track.push((r.u32("track image id")?, r.u32("track point index")?));
        }
        points.push(ColmapPoint {
            id,
            xyz,
            rgb,
            error,
            track,
        });
    }
    r.finish()?;
    Ok(points)
}

/// Serialises cameras in the `cameras.bin` layout. Cameras whose model is unknown to COLMAP or
/// whose parameter count does not match are an error (`path` names the destination).
pub fn encode_cameras(path: &Path, cameras: &[ColmapCamera]) -> Result<Vec<u8>, SceneError> {
    let mut out = Vec::new();
    out.extend_from_slice(&(cameras.len() as u64).to_le_bytes());
    for c in cameras {
        let model_id = MODELS
            .iter()
            .position(|(m, _)| *m == c.model)
            .filter(|_| param_count(&c.model) == Some(c.params.len()))
            .ok_or_else(|| SceneError::UnsupportedCameraModel {
                path: path.to_path_buf(),
                model: format!("{} with {} parameters", c.model, c.params.len()),
            })?;
        out.extend_from_slice(&c.id.to_le_bytes());
        out.extend_from_slice(&(model_id as u32).to_le_bytes());
        out.extend_from_slice(&u64::from(c.width).to_le_bytes());
        out.extend_from_slice(&u64::from(c.height).to_le_bytes());
        for p in &c.params {
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
    Ok(out)
}

/// Serialises images in the `images.bin` layout.
pub fn encode_images(images: &[ColmapImage]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&(images.len() as u64).to_le_bytes());
    for im in images {
        out.extend_from_slice(&im.id.to_le_bytes());
        for v in im.qvec.iter().chain(&im.tvec) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&im.camera_id.to_le_bytes());
        out.extend_from_slice(im.name.as_bytes());
        out.push(0);
        out.extend_from_slice(&(im.observations.len() as u64).to_le_bytes());
        for o in &im.observations {
            out.extend_from_slice(&o.xy[0].to_le_bytes());
            out.extend_from_slice(&o.xy[1].to_le_bytes());
            let id = o
                .point3d_id
                .and_then(|p| i64::try_from(p).ok())
                .unwrap_or(-1);
            out.extend_from_slice(&id.to_le_bytes());
        }
    }
    out
}

/// Serialises points in the `points3D.bin` layout.
pub fn encode_points3d(points: &[ColmapPoint]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        out.extend_from_slice(&p.id.to_le_bytes());
        for v in &p.xyz {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&p.rgb);
        out.extend_from_slice(&p.error.to_le_bytes());
        out.extend_from_slice(&(p.track.len() as u64).to_le_bytes());
        for (image, index) in &p.track {
            out.extend_from_slice(&image.to_le_bytes());
            out.extend_from_slice(&index.to_le_bytes());
        }
    }
    out
}

/// Writes the three binary files of `model` into `dir` (which must exist).
pub fn write_model(dir: &Path, model: &ColmapModel) -> Result<(), SceneError> {
    let write = |name: &str, bytes: Vec<u8>| {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| SceneError::io(&path, e))
    };
    write(
        "cameras.bin",
        encode_cameras(&dir.join("cameras.bin"), &model.cameras)?,
    )?;
    write("images.bin", encode_images(&model.images))?;
    write("points3D.bin", encode_points3d(&model.points))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> ColmapModel {
        ColmapModel {
            cameras: vec![ColmapCamera {
                id: 3,
                model: "SIMPLE_RADIAL".into(),
                width: 64,
                height: 48,
                params: vec![50.0, 32.0, 24.0, 0.01],
            }],
            images: vec![ColmapImage {
                id: 7,
                qvec: [1.0, 0.0, 0.0, 0.0],
                tvec: [0.1, 0.2, 3.0],
                camera_id: 3,
                name: "a.png".into(),
                observations: vec![
                    Observation {
                        xy: [10.5, 20.25],
                        point3d_id: Some(11),
                    },
                    Observation {
                        xy: [1.0, 2.0],
                        point3d_id: None,
                    },
                ],
            }],
            points: vec![ColmapPoint {
                id: 11,
                xyz: [0.0, 0.5, 1.0],
                rgb: [255, 128, 0],
                error: 0.5,
                track: vec![(7, 0)],
            }],
        }
    }

    #[test]
    fn round_trip_is_lossless() {
        let m = model();
        let p = Path::new("mem");
        let cams = encode_cameras(p, &m.cameras).expect("known model");
        assert_eq!(parse_cameras(p, &cams).expect("valid"), m.cameras);
        assert_eq!(
            parse_images(p, &encode_images(&m.images)).expect("valid"),
            m.images
        );
        assert_eq!(
            parse_points3d(p, &encode_points3d(&m.points)).expect("valid"),
            m.points
        );
    }

    /// `(offset, needed, len)` of a truncation error; panics on any other result.
    fn truncation(result: Result<Vec<ColmapImage>, SceneError>) -> (usize, usize, usize) {
        match result {
            Err(SceneError::Truncated {
                offset,
                needed,
                len,
                ..
            }) => (offset, needed, len),
            other => panic!("expected truncation, got {other:?}"),
        }
    }

    #[test]
    fn truncation_reports_offset_and_sizes() {
        let m = model();
        let bytes = encode_images(&m.images);
        // Cut inside the first record: the image count no longer fits (73 bytes at least).
        let cut = &bytes[..8 + 4 + 56 + 4 + 2];
        assert_eq!(
            truncation(parse_images(Path::new("images.bin"), cut)),
            (8, 73, cut.len())
        );
        // Cut inside the last observation: the observation count no longer fits.
        let cut = &bytes[..bytes.len() - 5];
        assert_eq!(
            truncation(parse_images(Path::new("images.bin"), cut)),
            (bytes.len() - 48, 48, bytes.len() - 5)
        );
    }

    #[test]
    fn huge_counts_are_rejected_before_allocating() {
        let mut bytes = encode_points3d(&model().points);
        bytes[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        let e = parse_points3d(Path::new("points3D.bin"), &bytes).expect_err("corrupt");
        assert!(matches!(e, SceneError::Truncated { .. }), "{e}");
        assert!(e.to_string().contains("points3D.bin"));
        assert!(e.to_string().contains(&u64::MAX.to_string()), "{e}");
    }
}
