//! The report's images: a few views spread evenly over the test split (the training split when
//! there is none), each as the surfel panels and, when the run has a final mesh, the mesh shaded
//! and coloured by its error from the same camera. Files are `img/NN_KIND.png` (NN: the row).

use super::html::ViewRow;
use super::mesh_views::{error_mesh, shaded_mesh};
use super::picture::Picture;
use super::views::{surfel_panels, SURFEL_COLUMNS};
use crate::commands::render::LoadedRun;
use anyhow::Context;
use mesh::Mesh;
use splat::RenderState;
use std::path::{Path, PathBuf};

/// Views at most this wide are shown enlarged with square pixels.
const SMALL: u32 = 128;

/// The image table of the page.
pub struct Gallery {
    pub caption: String,
    pub columns: Vec<String>,
    pub rows: Vec<ViewRow>,
    pub small: bool,
    /// The stage-2 proxy snapshots from the first view: (caption, file).
    pub proxy_strip: Vec<(String, String)>,
}

/// The run's proxy snapshots `mesh/proxy_iteration_N.ply`, ordered by stage-2 iteration.
pub fn proxy_snapshots(run: &Path) -> Vec<(usize, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(run.join("mesh")) else {
        return Vec::new();
    };
    let mut found: Vec<(usize, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name
                .strip_prefix("proxy_iteration_")?
                .strip_suffix(".ply")?
                .parse()
                .ok()?;
            Some((n, e.path()))
        })
        .collect();
    found.sort();
    found
}

/// The final mesh and, when the scene has a ground truth, each vertex's signed distance with
/// the colour scale's saturation.
pub struct MeshInput<'a> {
    pub mesh: &'a Mesh,
    pub error: Option<(&'a [f64], f64)>,
}

/// `count` indices spread evenly over `0..len` (all of them when `count >= len`).
fn spread(len: usize, count: usize) -> Vec<usize> {
    let n = count.min(len);
    (0..n).map(|k| k * len / n).collect()
}

/// Renders and writes the panels of up to `count` views of `run` into `dir/img`.
pub fn write(
    run: LoadedRun,
    sh_degree: usize,
    count: usize,
    mesh: Option<&MeshInput>,
    proxies: &[(usize, PathBuf)],
    dir: &Path,
) -> anyhow::Result<Gallery> {
    let settings = run.settings(sh_degree);
    let mut cameras = run.cameras;
    let split = if cameras.test.is_empty() {
        "training"
    } else {
        "test"
    };
    let pool = if cameras.test.is_empty() {
        std::mem::take(&mut cameras.train)
    } else {
        cameras.train.clear();
        std::mem::take(&mut cameras.test)
    };
    let total = pool.len();
    let chosen = spread(total, count);
    cameras.test = chosen.iter().map(|&k| pool[k].clone()).collect();
    let scene = cameras
        .decode()
        .with_context(|| format!("decoding images of {}", run.source.display()))?;

    let img = dir.join("img");
    std::fs::create_dir_all(&img).with_context(|| format!("creating {}", img.display()))?;
    let mut columns: Vec<String> = SURFEL_COLUMNS.iter().map(|c| c.1.to_string()).collect();
    if let Some(m) = mesh {
        columns.push("mesh".into());
        if m.error.is_some() {
            columns.push("mesh error vs GT".into());
        }
    }
    let mut state = RenderState::default();
    let mut rows = Vec::with_capacity(scene.test.len());
    let mut small = true;
    for (row, view) in scene.test.iter().enumerate() {
        let cam = &view.camera;
        small &= cam.width <= SMALL;
        let mut pictures: Vec<(&str, Picture)> = SURFEL_COLUMNS
            .iter()
            .map(|c| c.0)
            .zip(surfel_panels(view, &run.surfels, &settings, &mut state)?)
            .collect();
        if let Some(m) = mesh {
            let shaded = shaded_mesh(m.mesh, cam)
                .with_context(|| format!("rasterising the final mesh into {}", cam.name))?;
            pictures.push(("mesh", shaded));
            if let Some((distance, scale)) = m.error {
                pictures.push(("mesh_error", error_mesh(m.mesh, distance, scale, cam)?));
            }
        }
        let mut files = Vec::with_capacity(pictures.len());
        for (kind, picture) in pictures {
            let name = format!("img/{row:02}_{kind}.png");
            picture.save(&dir.join(&name))?;
            files.push(name);
        }
        rows.push(ViewRow {
            name: cam.name.clone(),
            files,
        });
    }
    let mut proxy_strip = Vec::with_capacity(proxies.len());
    if let Some(view) = scene.test.first() {
        for (iteration, path) in proxies {
            let proxy = mesh::io::read_mesh(path)
                .with_context(|| format!("reading the proxy snapshot {}", path.display()))?;
            let name = format!("img/proxy_{iteration:06}.png");
            shaded_mesh(&proxy, &view.camera)
                .with_context(|| format!("rasterising {}", path.display()))?
                .save(&dir.join(&name))?;
            proxy_strip.push((format!("stage-2 iteration {iteration}"), name));
        }
    }
    Ok(Gallery {
        caption: format!("{} of {total} {split} views", rows.len()),
        columns,
        rows,
        small,
        proxy_strip,
    })
}

#[cfg(test)]
mod tests {
    use super::{proxy_snapshots, spread};

    #[test]
    fn report_views_spread_over_the_split() {
        assert_eq!(spread(10, 4), [0, 2, 5, 7]);
        assert_eq!(spread(3, 4), [0, 1, 2]);
        assert!(spread(0, 4).is_empty());
    }

    #[test]
    fn proxy_snapshots_are_found_in_iteration_order() {
        let dir = tempfile::tempdir().expect("tmp");
        let mesh = dir.path().join("mesh");
        std::fs::create_dir_all(&mesh).expect("mkdir");
        for name in [
            "proxy_iteration_1000.ply",
            "proxy_iteration_250.ply",
            "initial.ply",
            "proxy_iteration_x.ply",
        ] {
            std::fs::write(mesh.join(name), b"").expect("write");
        }
        let found: Vec<usize> = proxy_snapshots(dir.path()).iter().map(|p| p.0).collect();
        assert_eq!(found, [250, 1000]);
        assert!(proxy_snapshots(&dir.path().join("missing")).is_empty());
    }
}
