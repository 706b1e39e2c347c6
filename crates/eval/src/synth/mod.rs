//! The scene synthesiser: renders a mesh with known geometry into posed images, so that
//! reconstruction can be scored against exact ground truth.
//!
//! The mesh is normalised into the unit sphere (bounding-box centre to the origin, farthest
//! vertex at radius 1). Cameras sit on a sphere of radius `radius` around it on a Fibonacci
//! lattice (even coverage, every elevation), the test set on a second lattice rotated by a
//! seed-dependent angle, all looking at the origin with world +z up. Each view is ray cast exactly
//! (see `render`) with view-independent appearance (see `appearance`).
//!
//! Output folder `SCENE`:
//! - `transforms_train.json`, `transforms_test.json`, `train/r_N.png`, `test/r_N.png`: the
//!   Blender/NeRF-synthetic layout (RGBA, alpha = coverage);
//! - `gt_mesh.ply`: the normalised ground-truth mesh; `synth.json`: the normalisation and options;
//! - `depth_test/r_N.npy`: float32 camera-space z of the test views (0 where nothing is hit);
//! - `colmap/sparse/0/{cameras,images,points3D}.txt` and `colmap/images/r_N.png`: the training
//!   cameras as a COLMAP text model, points sampled on the surface with small noise, images
//!   composited over white (COLMAP images have no alpha). It is a separate folder so that the
//!   format of `SCENE` itself is unambiguous.

pub mod appearance;
pub mod bvh;
pub mod render;
pub mod shapes;
pub mod write;

use crate::error::EvalError;
use crate::rng::SplitMix64;
use crate::sampling::{sample_surface_uniform, validate_mesh};
use glam::{DMat3, DVec3};
use mesh::Mesh;
use scene::Camera;
use std::path::Path;

/// What to render.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub train_views: usize,
    pub test_views: usize,
    /// Image width and height in pixels (square images).
    pub resolution: u32,
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Camera distance from the origin; `None`: the unit sphere fills ~80% of the view.
    pub radius: Option<f64>,
    pub seed: u64,
    /// Sub-pixel rays per axis for colour and coverage (1 = centre only).
    pub antialias: u32,
    /// Points of the COLMAP model, and their noise (standard deviation, unit-sphere units).
    pub points: usize,
    pub point_noise: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            train_views: 100,
            test_views: 20,
            resolution: 256,
            fov_deg: 40.0,
            radius: None,
            seed: 0,
            antialias: 2,
            points: 10_000,
            point_noise: 0.005,
        }
    }
}

impl SynthOptions {
    /// The camera distance actually used.
    pub fn camera_radius(&self) -> f64 {
        self.radius
            .unwrap_or_else(|| 1.25 / (0.5 * self.fov_deg.to_radians()).sin())
    }
}

/// What `synthesize` did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SynthSummary {
    /// World point of the input mesh that became the origin.
    pub centre: [f64; 3],
    /// Scale applied after centring.
    pub scale: f64,
    pub train_views: usize,
    pub test_views: usize,
    pub resolution: u32,
    pub fov_deg: f64,
    pub radius: f64,
    pub seed: u64,
    pub textured: bool,
}

/// Centres the mesh's bounding box on the origin and scales its farthest vertex to radius 1.
/// Returns (centre, scale) of the map `p -> (p - centre) * scale`.
pub fn normalize_to_unit_sphere(mesh: &mut Mesh) -> ([f64; 3], f64) {
    let Some((lo, hi)) = mesh.bounds() else {
        return ([0.0; 3], 1.0);
    };
    let centre: [f64; 3] = std::array::from_fn(|k| 0.5 * (f64::from(lo[k]) + f64::from(hi[k])));
    let r = mesh
        .positions
        .iter()
        .map(|p| {
            (0..3)
                .map(|k| (f64::from(p[k]) - centre[k]).powi(2))
                .sum::<f64>()
        })
        .fold(0.0, f64::max)
        .sqrt();
    let scale = if r > 0.0 { 1.0 / r } else { 1.0 };
    for p in &mut mesh.positions {
        *p = std::array::from_fn(|k| ((f64::from(p[k]) - centre[k]) * scale) as f32);
    }
    (centre, scale)
}

/// A pinhole camera at `centre` looking at the origin, world +z up (x right, y down, z forward).
pub fn look_at_origin(
    name: String,
    centre: DVec3,
    resolution: u32,
    fov_deg: f64,
) -> Result<Camera, EvalError> {
    let forward = (-centre).normalize();
    let up = if forward.cross(DVec3::Z).length() > 1e-6 {
        DVec3::Z
    } else {
        DVec3::Y
    };
    let right = forward.cross(up).normalize();
    let down = forward.cross(right);
    let rotation = DMat3::from_cols(right, down, forward).transpose();
    let f = 0.5 * f64::from(resolution) / (0.5 * fov_deg.to_radians()).tan();
    let c = 0.5 * f64::from(resolution);
    Camera::new(
        name,
        resolution,
        resolution,
        f,
        f,
        c,
        c,
        rotation,
        -(rotation * centre),
    )
    .map_err(|e| EvalError::BadInput {
        what: "synth cameras".to_string(),
        reason: e.to_string(),
    })
}

/// `n` directions on a Fibonacci lattice of the sphere, rotated about z by `phase` radians.
pub fn fibonacci_sphere(n: usize, phase: f64) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5.0f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64 + phase;
            DVec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// The training and test cameras of `options`, named `r_N` per split.
pub fn synth_cameras(options: &SynthOptions) -> Result<(Vec<Camera>, Vec<Camera>), EvalError> {
    let radius = options.camera_radius();
    let phase = SplitMix64::new(options.seed).next_f64() * std::f64::consts::TAU;
    let make = |n: usize, phase: f64| -> Result<Vec<Camera>, EvalError> {
        fibonacci_sphere(n, phase)
            .into_iter()
            .enumerate()
            .map(|(i, d)| {
                look_at_origin(
                    format!("r_{i}"),
                    d * radius,
                    options.resolution,
                    options.fov_deg,
                )
            })
            .collect()
    };
    Ok((
        make(options.train_views, 0.0)?,
        make(options.test_views, phase)?,
    ))
}

fn check_options(options: &SynthOptions) -> Result<(), EvalError> {
    let bad = |reason: String| EvalError::BadInput {
        what: "synth".to_string(),
        reason,
    };
    if options.train_views == 0 || options.resolution == 0 {
        return Err(bad(
            "needs at least one training view and a positive resolution".to_string(),
        ));
    }
    if !(options.fov_deg > 1.0 && options.fov_deg < 170.0) {
        return Err(bad(format!(
            "field of view {} deg must be in (1, 170)",
            options.fov_deg
        )));
    }
    if options.camera_radius() <= 1.0 || !options.camera_radius().is_finite() {
        return Err(bad(format!(
            "camera radius {} must exceed the unit sphere's",
            options.camera_radius()
        )));
    }
    Ok(())
}

/// Renders `mesh` (any frame; it is normalised here) into the scene folder `out`.
pub fn synthesize(
    mesh: &Mesh,
    options: &SynthOptions,
    out: &Path,
) -> Result<SynthSummary, EvalError> {
    check_options(options)?;
    validate_mesh(mesh, "synth mesh")?;
    let mut mesh = mesh.clone();
    let (centre, scale) = normalize_to_unit_sphere(&mut mesh);
    mesh.normals = None;
    let albedo = appearance::Albedo::for_mesh(&mesh)?;
    let bvh = tracing::info_span!("synth_bvh").in_scope(|| bvh::Bvh::build(&mesh));
    let (train, test) = synth_cameras(options)?;
    let fov_x = options.fov_deg.to_radians();
    let res = options.resolution;
    let _span = tracing::info_span!("synth_render", views = train.len() + test.len()).entered();
    for (split, cameras) in [("train", &train), ("test", &test)] {
        for cam in cameras.iter() {
            let view = render::render_view(&bvh, &mesh, &albedo, cam, options.antialias);
            let name = format!("{}.png", cam.name);
            write::write_rgba_png(&out.join(split).join(&name), res, res, &view.rgba)?;
            if split == "train" {
                let path = out.join("colmap/images").join(&name);
                if let Some(dir) = path.parent() {
                    std::fs::create_dir_all(dir).map_err(|e| EvalError::File {
                        path: dir.to_path_buf(),
                        reason: format!("cannot create: {e}"),
                    })?;
                }
                write::write_rgb_over_white_png(&path, res, res, &view.rgba)?;
            } else {
                let depth = write::npy_f32(res as usize, res as usize, &view.depth);
                write::write_file(
                    &out.join("depth_test").join(format!("{}.npy", cam.name)),
                    &depth,
                )?;
            }
        }
        write::write_file(
            &out.join(format!("transforms_{split}.json")),
            write::transforms_json(split, cameras, fov_x).as_bytes(),
        )?;
    }
    drop(_span);

    let mut rng = SplitMix64::new(options.seed ^ 0x0C01_A0AB);
    let points: Vec<[f64; 3]> = sample_surface_uniform(&mesh, options.points, options.seed)
        .into_iter()
        .map(|p| p.map(|c| c + options.point_noise * rng.normal()))
        .collect();
    let colors: Vec<[f64; 3]> = points
        .iter()
        .map(|&p| appearance::procedural_albedo(p))
        .collect();
    let sparse = out.join("colmap/sparse/0");
    write::write_file(
        &sparse.join("cameras.txt"),
        write::colmap_cameras_txt(&train[0]).as_bytes(),
    )?;
    write::write_file(
        &sparse.join("images.txt"),
        write::colmap_images_txt(&train).as_bytes(),
    )?;
    write::write_file(
        &sparse.join("points3D.txt"),
        write::colmap_points_txt(&points, &colors).as_bytes(),
    )?;

    let mut gt = mesh.clone();
    gt.corner_uvs = None;
    gt.texture = None;
    mesh::io::write_mesh_ply(&out.join("gt_mesh.ply"), &gt)?;
    let summary = SynthSummary {
        centre,
        scale,
        train_views: train.len(),
        test_views: test.len(),
        resolution: res,
        fov_deg: options.fov_deg,
        radius: options.camera_radius(),
        seed: options.seed,
        textured: matches!(albedo, appearance::Albedo::Texture(_)),
    };
    let json = serde_json::to_string_pretty(&summary).unwrap_or_default();
    write::write_file(&out.join("synth.json"), json.as_bytes())?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(views: usize, test_views: usize, res: u32) -> SynthOptions {
        SynthOptions {
            train_views: views,
            test_views,
            resolution: res,
            points: 500,
            ..SynthOptions::default()
        }
    }

    fn read_npy(path: &Path) -> Vec<f32> {
        let bytes = std::fs::read(path).expect("npy");
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        bytes[10 + hlen..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }

    #[test]
    fn sphere_depth_matches_the_analytic_ray_sphere_depth() {
        let dir = tempfile::tempdir().expect("tempdir");
        let options = small(2, 3, 64);
        synthesize(&shapes::icosphere(5), &options, dir.path()).expect("renders");
        let (_, test) = synth_cameras(&options).expect("cameras");
        // Level-5 icosphere: flat triangles lie at most ~2e-4 inside the unit sphere.
        let (mut checked, mut coverage_mismatch) = (0, 0);
        for cam in &test {
            let depth = read_npy(&dir.path().join(format!("depth_test/{}.npy", cam.name)));
            assert_eq!(depth.len(), 64 * 64);
            let o = cam.centre();
            for j in 0..64u32 {
                for i in 0..64u32 {
                    let [u, v] = Camera::pixel_centre(i, j);
                    let d = cam.rotation.transpose() * cam.ray_camera(u, v);
                    // |o + t d| = 1; t is the camera z because d has camera z = 1.
                    let (a, b, c) = (d.dot(d), 2.0 * o.dot(d), o.dot(o) - 1.0);
                    let disc = b * b - 4.0 * a * c;
                    let got = f64::from(depth[(j * 64 + i) as usize]);
                    if disc <= 0.0 {
                        coverage_mismatch += usize::from(got != 0.0);
                        continue;
                    }
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    // Cosine of the incidence angle: the half chord over the radius (1).
                    let cos_incidence = disc.sqrt() / (2.0 * a.sqrt());
                    if cos_incidence < 0.3 {
                        continue;
                    }
                    assert!(got > 0.0, "missed the sphere at ({i}, {j})");
                    assert!((got - t).abs() < 2e-3, "({i}, {j}): {got} vs {t}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 3 * 1000, "{checked}");
        assert_eq!(coverage_mismatch, 0);
    }

    #[test]
    fn blender_and_colmap_layouts_load_to_the_same_cameras() {
        let dir = tempfile::tempdir().expect("tempdir");
        let options = small(10, 2, 48);
        let shape = shapes::builtin_shape("torus-knot").expect("shape");
        synthesize(&shape, &options, dir.path()).expect("renders");
        let load =
            |root: &Path| scene::load_cameras(root, &scene::LoadOptions::default()).expect("loads");
        let blender = load(dir.path());
        let colmap = load(&dir.path().join("colmap"));
        assert_eq!(blender.format, scene::SceneFormat::Blender);
        assert_eq!(colmap.format, scene::SceneFormat::Colmap);
        assert_eq!(blender.train.len(), 10);
        assert_eq!(colmap.train.len() + colmap.test.len(), 10);
        let (train, _) = synth_cameras(&options).expect("cameras");
        for cam in &train {
            let b = blender
                .train
                .iter()
                .find(|v| v.camera.name == cam.name)
                .expect("blender view");
            let c = colmap
                .train
                .iter()
                .chain(&colmap.test)
                .find(|v| v.camera.name.trim_end_matches(".png") == cam.name)
                .expect("colmap view");
            for other in [&b.camera, &c.camera] {
                assert_eq!((other.width, other.height), (48, 48));
                assert!((other.fx - cam.fx).abs() < 1e-6 && (other.cx - cam.cx).abs() < 1e-9);
                assert!((other.rotation - cam.rotation).abs_diff_eq(DMat3::ZERO, 1e-6));
                assert!((other.centre() - cam.centre()).length() < 1e-6);
            }
        }
        assert!(colmap.points.positions.len() == 500);
        let gt = mesh::io::read_mesh(&dir.path().join("gt_mesh.ply")).expect("gt mesh");
        assert_eq!(gt.face_count(), shape.face_count());
    }

    #[test]
    fn bad_options_are_rejected() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut options = small(2, 1, 16);
        options.radius = Some(0.5);
        let e = synthesize(&shapes::icosphere(1), &options, dir.path()).expect_err("inside");
        assert!(e.to_string().contains("radius"));
        let mut empty = shapes::icosphere(1);
        empty.triangles.clear();
        assert!(synthesize(&empty, &small(2, 1, 16), dir.path()).is_err());
    }
}
