//! COLMAP's text model files (`cameras.txt`, `images.txt`, `points3D.txt`): whitespace-separated
//! records, `#` comments. `images.txt` has two lines per image, the second (possibly empty)
//! listing `X Y POINT3D_ID` triples with -1 for no point.

use super::{param_count, ColmapCamera, ColmapImage, ColmapPoint, Observation};
use crate::error::SceneError;
use std::path::Path;
use std::str::FromStr;

fn read_text(path: &Path) -> Result<String, SceneError> {
    std::fs::read_to_string(path).map_err(|e| SceneError::io(path, e))
}

/// Parses one token, or reports the file, line and field.
fn parse<T: FromStr>(
    path: &Path,
    line: usize,
    what: &str,
    token: Option<&str>,
) -> Result<T, SceneError> {
    let token = token.ok_or_else(|| SceneError::Parse {
        path: path.to_path_buf(),
        line,
        what: format!("missing {what}"),
    })?;
    token.parse().map_err(|_| SceneError::Parse {
        path: path.to_path_buf(),
        line,
        what: format!("{what} '{token}' is not a valid number"),
    })
}

/// Non-comment lines with their 1-based line numbers. With `keep_empty` blank lines are kept
/// (the observation line of an image may be empty).
fn records(text: &str, keep_empty: bool) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(move |(_, l)| !l.starts_with('#') && (keep_empty || !l.is_empty()))
}

/// Reads `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`.
pub fn read_cameras(path: &Path) -> Result<Vec<ColmapCamera>, SceneError> {
    parse_cameras(path, &read_text(path)?)
}

/// Parses the text of `cameras.txt`.
pub fn parse_cameras(path: &Path, text: &str) -> Result<Vec<ColmapCamera>, SceneError> {
    let mut cameras = Vec::new();
    for (line, l) in records(text, false) {
        let mut t = l.split_whitespace();
        let id = parse(path, line, "camera id", t.next())?;
        let model = t.next().unwrap_or_default().to_string();
        let width = parse(path, line, "width", t.next())?;
        let height = parse(path, line, "height", t.next())?;
        let params = t
            .map(|p| parse(path, line, "camera parameter", Some(p)))
            .collect::<Result<Vec<f64>, _>>()?;
        if let Some(n) = param_count(&model) {
            if n != params.len() {
                return Err(SceneError::Parse {
                    path: path.to_path_buf(),
                    line,
                    what: format!("{model} needs {n} parameters, found {}", params.len()),
                });
            }
        }
        cameras.push(ColmapCamera {
            id,
            model,
            width,
            height,
            params,
        });
    }
    Ok(cameras)
}

/// Reads `images.txt`.
pub fn read_images(path: &Path) -> Result<Vec<ColmapImage>, SceneError> {
    parse_images(path, &read_text(path)?)
}

/// Parses the text of `images.txt`.
pub fn parse_images(path: &Path, text: &str) -> Result<Vec<ColmapImage>, SceneError> {
    let mut images = Vec::new();
    let mut lines = records(text, true);
    while let Some((line, l)) = lines.next() {
        if l.is_empty() {
            continue;
        }
        let mut t = l.split_whitespace();
        let id = parse(path, line, "image id", t.next())?;
        let mut v = [0.0f64; 7];
        for (k, x) in v.iter_mut().enumerate() {
            *x = parse(
                path,
                line,
                ["QW", "QX", "QY", "QZ", "TX", "TY", "TZ"][k],
                t.next(),
            )?;
        }
        let camera_id = parse(path, line, "camera id", t.next())?;
        // Names may contain spaces: the rest of the line.
        let name = t.collect::<Vec<_>>().join(" ");
        if name.is_empty() {
            return Err(SceneError::Parse {
                path: path.to_path_buf(),
                line,
                what: "missing image name".into(),
            });
        }
        let (obs_line, obs) = lines.next().unwrap_or((line + 1, ""));
        let tokens: Vec<&str> = obs.split_whitespace().collect();
        // `is_multiple_of` needs Rust 1.87; the workspace supports 1.85.
        #[allow(clippy::manual_is_multiple_of)]
        let ragged = tokens.len() % 3 != 0;
        if ragged {
            return Err(SceneError::Parse {
                path: path.to_path_buf(),
                line: obs_line,
                what: format!("{} values do not form X Y POINT3D_ID triples", tokens.len()),
            });
        }
        let observations = tokens
            .chunks_exact(3)
            .map(|c| {
                let x = parse(path, obs_line, "observation x", Some(c[0]))?;
                let y = parse(path, obs_line, "observation y", Some(c[1]))?;
                let p: i64 = parse(path, obs_line, "point id", Some(c[2]))?;
                Ok(Observation {
                    xy: [x, y],
                    point3d_id: u64::try_from(p).ok(),
                })
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        images.push(ColmapImage {
            id,
            qvec: [v[0], v[1], v[2], v[3]],
            tvec: [v[4], v[5], v[6]],
            camera_id,
            name,
            observations,
        });
    }
    Ok(images)
}

/// Reads `points3D.txt`: `POINT3D_ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)...`.
pub fn read_points3d(path: &Path) -> Result<Vec<ColmapPoint>, SceneError> {
    parse_points3d(path, &read_text(path)?)
}

/// Parses the text of `points3D.txt`.
pub fn parse_points3d(path: &Path, text: &str) -> Result<Vec<ColmapPoint>, SceneError> {
    let mut points = Vec::new();
    for (line, l) in records(text, false) {
        let t: Vec<&str> = l.split_whitespace().collect();
        let f = |i: usize, what: &str| parse::<f64>(path, line, what, t.get(i).copied());
        let c = |i: usize, what: &str| parse::<u8>(path, line, what, t.get(i).copied());
        let id = parse(path, line, "point id", t.first().copied())?;
        let xyz = [f(1, "X")?, f(2, "Y")?, f(3, "Z")?];
        let rgb = [c(4, "R")?, c(5, "G")?, c(6, "B")?];
        let error = f(7, "ERROR")?;
        let rest = t.get(8..).unwrap_or_default();
        if rest.len() % 2 != 0 {
            return Err(SceneError::Parse {
                path: path.to_path_buf(),
                line,
                what: "track is not a list of IMAGE_ID POINT2D_IDX pairs".into(),
            });
        }
        let track = rest
            .chunks_exact(2)
            .map(|p| {
                Ok((
                    parse(path, line, "track image id", Some(p[0]))?,
                    parse(path, line, "track point index", Some(p[1]))?,
                ))
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        points.push(ColmapPoint {
            id,
            xyz,
            rgb,
            error,
            track,
        });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_layout() {
        let p = Path::new("t");
        let cams = parse_cameras(p, "# c\n1 PINHOLE 64 48 50 51 32 24\n").expect("valid");
        assert_eq!(cams[0].params, vec![50.0, 51.0, 32.0, 24.0]);
        let text = "# header\n1 1 0 0 0 0.1 0.2 3 1 my image.png\n10.5 20 5 1 2 -1\n2 1 0 0 0 0 0 1 1 b.png\n\n";
        let ims = parse_images(p, text).expect("valid");
        assert_eq!(ims.len(), 2);
        assert_eq!(ims[0].name, "my image.png");
        assert_eq!(ims[0].observations[0].point3d_id, Some(5));
        assert_eq!(ims[0].observations[1].point3d_id, None);
        assert!(ims[1].observations.is_empty());
        let pts = parse_points3d(p, "5 1 2 3 255 0 10 0.5 1 0 2 0\n").expect("valid");
        assert_eq!(pts[0].track, vec![(1, 0), (2, 0)]);
        assert_eq!(pts[0].rgb, [255, 0, 10]);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse_cameras(Path::new("cameras.txt"), "\n1 PINHOLE 64 x 1 1 1 1\n")
            .expect_err("bad height");
        assert!(
            e.to_string().starts_with("cameras.txt:2: height 'x'"),
            "{e}"
        );
        let e =
            parse_cameras(Path::new("cameras.txt"), "1 PINHOLE 64 48 1 1\n").expect_err("count");
        assert!(e.to_string().contains("needs 4 parameters"), "{e}");
    }
}
